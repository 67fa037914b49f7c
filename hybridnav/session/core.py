"""The :class:`Session`: one supervised mission behind a lock, its run loop and its commands.

The class composes the session's parts, each in its own module: the history of frames
(:mod:`~hybridnav.session.history`), the full state and its validation
(:mod:`~hybridnav.session.state`), named saves (:mod:`~hybridnav.session.saves`), state files
(:mod:`~hybridnav.session.files`), manual edits (:mod:`~hybridnav.session.edits`), views
(:mod:`~hybridnav.session.view`) and explanations (:mod:`~hybridnav.session.explaining`).
Here live only the lock, the current mission, the run loop, and each command's order of
check, change, record and notify.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.agents import CONTROLLER_KINDS, Controller, Decision, Policy, default_policy
from hybridnav.agents.base import drone_observation
from hybridnav.checks import boolean, integer, number
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.session import edits
from hybridnav.session.explaining import EXPLAIN_METHODS, ExplainResult, check_methods, load_explain_module
from hybridnav.session.files import (
    SESSION_FORMAT,
    check_file_history,
    history_entries,
    read_state_document,
    write_state_file,
)
from hybridnav.session.history import Frame, History
from hybridnav.session.saves import NamedSaves, Save, read_file_saves
from hybridnav.session.state import (
    ParsedState,
    build_mission,
    check_kind,
    check_seed,
    load_controllers,
    new_counters,
    parse_state,
    state_dict,
)
from hybridnav.session.view import TRAIL_FRAMES, SessionView, SweepLanes, belief_of, trails, world_arrays
from hybridnav.world import ESCAPED, World

log = logging.getLogger(__name__)

#: speeds a run loop accepts, cycles per second
MIN_SPEED, MAX_SPEED = 0.1, 200.0
#: at most this many cycles per :meth:`Session.step` call (the lock is held meanwhile)
MAX_STEP = 1000


def default_controller_kind() -> str:
    """The hybrid navigator where it exists, else the first registered kind."""
    return "hybrid" if "hybrid" in CONTROLLER_KINDS else CONTROLLER_KINDS[0]


@dataclass(frozen=True)
class SessionEvent:
    """What changed: ``cycle``, ``edit``, ``history``, ``reset``, ``load``, ``save``, ``play``,
    ``pause``, ``speed``, ``belief`` (shown or hidden) or ``finished`` (the mission paused itself;
    ``message`` says why)."""

    kind: str
    message: str = ""


def _check_speed(value: Any) -> float:
    return number("speed (cycles per second)", value, MIN_SPEED, MAX_SPEED)


class Session:
    """One supervised mission.  Every public method is thread safe.

    Commands validate their arguments and raise :class:`~hybridnav.errors.HybridnavError` with the
    reason when they refuse; a refused command changes nothing.  Subscribers are called after every
    change (outside the lock, from the thread that made the change) so a UI can redraw.

    Args:
        scenario: shipped scenario name, TOML path or config.
        seed: episode seed.
        controller: a kind of :data:`hybridnav.agents.CONTROLLER_KINDS`; default the hybrid one.
        checkpoint: policy weights for the learned slot (default: the scenario's default policy).
        speed: cycles per second while playing.
        history_size: frames kept in the ring buffer (the oldest are dropped first).
        overrides: scenario fields to change, e.g. ``{"n_obstacles": 20}``.
        start_thread: start the run loop now (``False`` for tests that only step).
    """

    # The current mission, set by _swap (the first time from __init__).
    _world: World
    _controllers: list[Controller]
    _policy: Policy
    _kind: str
    _seed: int
    _counters: dict[str, Any]
    _config_dict: dict[str, Any]   # the config every frame of the history shares

    def __init__(self, scenario: str | Path | ScenarioConfig = "reach2d-obstacles", seed: int = 0, *,
                 controller: str | None = None, checkpoint: str | Path | None = None, speed: float = 5.0,
                 history_size: int = 5000, overrides: Mapping[str, Any] | None = None,
                 start_thread: bool = True) -> None:
        history_size = integer("history_size", history_size, 2, 10**6)
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._subscribers: list[Callable[[SessionEvent], None]] = []
        self._checkpoint = None if checkpoint is None else str(checkpoint)
        self._policies: dict[ScenarioConfig, Policy] = {}
        self._lanes = SweepLanes()
        self._history = History(history_size)
        self._saves = NamedSaves()
        self._version = 0
        self._playing = False
        self._closed = False
        self._speed = _check_speed(speed)
        self._show_belief = False
        cfg = load_scenario(scenario, **dict(overrides or {}))
        kind = check_kind(controller if controller is not None else default_controller_kind())
        seed = check_seed(seed)
        world, controllers, policy = self._build(cfg, seed, kind)
        with self._lock:
            self._swap(world, controllers, policy, kind, seed, new_counters(), clear=True, kind_of_frame="start",
                       note=f"{cfg.name} seed {seed}")
        self._thread: threading.Thread | None = None
        if start_thread:
            self._thread = threading.Thread(target=self._run_loop, name="hybridnav-session", daemon=True)
            self._thread.start()

    # ----- read-only properties ------------------------------------------------------------
    @property
    def config(self) -> ScenarioConfig:
        with self._lock:
            return self._world.config

    @property
    def seed(self) -> int:
        with self._lock:
            return self._seed

    @property
    def controller_kind(self) -> str:
        with self._lock:
            return self._kind

    @property
    def playing(self) -> bool:
        with self._lock:
            return self._playing

    @property
    def speed(self) -> float:
        with self._lock:
            return self._speed

    @property
    def cycle(self) -> int:
        with self._lock:
            return int(self._world.cycle[0])

    @property
    def cursor(self) -> int:
        """Index of the current frame in the history (0 = the oldest kept)."""
        with self._lock:
            return self._history.cursor

    @property
    def history_len(self) -> int:
        with self._lock:
            return len(self._history)

    @property
    def policy(self) -> Policy:
        """The policy in the controllers' learned slot (what :meth:`explain` explains)."""
        with self._lock:
            return self._policy

    def world_copy(self) -> World:
        """An independent copy of the current world (for tests and tools; never the live one)."""
        with self._lock:
            return self._world.copy()

    def frames(self) -> list[Frame]:
        """The history, oldest first (frames are immutable)."""
        with self._lock:
            return list(self._history)

    def saves(self) -> list[str]:
        """Names of the saved states, in the order they were saved."""
        with self._lock:
            return self._saves.names()

    def full_state(self) -> dict[str, Any]:
        """The current full state as plain JSON types (see :meth:`save_file` for the file form)."""
        with self._lock:
            return self._state_dict()

    # ----- subscribers ----------------------------------------------------------------------
    def subscribe(self, callback: Callable[[SessionEvent], None]) -> Callable[[], None]:
        """Call ``callback(event)`` after every change; returns a function that unsubscribes.

        Callbacks run in the thread that made the change (the run loop while playing) and must be
        quick: a UI should only note that it has to redraw.
        """
        with self._lock:
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)

        return unsubscribe

    def _notify(self, events: Iterable[SessionEvent]) -> None:
        with self._lock:
            subs = list(self._subscribers)
        for ev in events:
            for cb in subs:
                try:
                    cb(ev)
                except Exception:  # a broken subscriber must not stop the mission
                    log.exception("session subscriber failed on %s", ev.kind)

    # ----- running --------------------------------------------------------------------------
    def play(self) -> None:
        """Run cycles in the background at :attr:`speed` until paused or the mission is over."""
        with self._lock:
            self._ensure_open()
            self._refuse_if_over()
            if self._playing:
                return
            self._playing = True
            self._changed()
            self._wake.notify_all()
        self._notify([SessionEvent("play")])

    def pause(self) -> None:
        """Stop the run loop after the cycle in progress (a no-op when paused)."""
        with self._lock:
            if not self._playing:
                return
            self._playing = False
            self._changed()
            self._wake.notify_all()
        self._notify([SessionEvent("pause")])

    def set_speed(self, cycles_per_second: float) -> None:
        """Playing speed in cycles per second, in [0.1, 200]."""
        speed = _check_speed(cycles_per_second)
        with self._lock:
            self._speed = speed
            self._changed()
            self._wake.notify_all()
        self._notify([SessionEvent("speed")])

    def set_show_belief(self, on: bool) -> None:
        """Put the controllers' belief (where unfound targets can be) in every view, or stop."""
        on = boolean("show_belief", on)
        with self._lock:
            self._show_belief = on
            self._changed()
        self._notify([SessionEvent("belief", "shown" if on else "hidden")])

    def step(self, n: int = 1) -> int:
        """Pause, then play ``n`` cycles (1..1000) now; returns how many were played.

        Fewer are played when the mission ends first; none (an error) when it is already over.
        """
        count = integer("step count", n, 1, MAX_STEP)
        events: list[SessionEvent] = []
        with self._lock:
            self._ensure_open()
            self._refuse_if_over()
            if self._playing:
                self._playing = False
                events.append(SessionEvent("pause"))
            played = 0
            for _ in range(count):
                if self._over_reason() is not None:
                    break
                self._advance()
                played += 1
            self._changed()
            self._wake.notify_all()
        events.append(SessionEvent("cycle", f"{played} cycle(s)"))
        self._notify(events)
        return played

    def _run_loop(self) -> None:
        next_t = time.perf_counter()
        while True:
            with self._lock:
                while not self._closed and not self._playing:
                    self._wake.wait()
                    next_t = time.perf_counter()
                if self._closed:
                    return
                period = 1.0 / self._speed
                now = time.perf_counter()
                if now < next_t:
                    # Woken early by pause, speed or close: re-check before acting.
                    self._wake.wait(timeout=min(next_t - now, period))
                    continue
                # No bursts to catch up after a slow cycle: at most one period behind.
                next_t = max(next_t + period, now - period)
                events = [SessionEvent("cycle")]
                try:
                    self._advance()
                except Exception as e:  # keep the server alive; show why it stopped
                    log.exception("cycle failed")
                    self._playing = False
                    events = [SessionEvent("finished", f"the mission stopped: {e}")]
                else:
                    reason = self._over_reason()
                    if reason is not None:
                        self._playing = False
                        events.append(SessionEvent("finished", f"mission over: {reason}"))
                    elif int(self._world.cycle[0]) == self._world.config.max_cycles:
                        self._playing = False
                        events.append(SessionEvent(
                            "finished", f"paused at the scenario's limit of {self._world.config.max_cycles} "
                            "cycles; press Play to go on beyond it"))
                self._changed()
            self._notify(events)
            # Let a waiting command take the lock between cycles even at full speed (a lock is
            # not fair: this loop would otherwise re-acquire it at once).
            time.sleep(0)

    def _advance(self) -> None:
        """Play one cycle (lock held) and record it, dropping any frames after the cursor."""
        self._history.truncate_future()
        rec = play_cycle(self._world, self._controllers)
        modes = self._counters["modes"]
        for d in rec.decisions.values():
            modes[d.mode] = modes.get(d.mode, 0) + 1
        self._counters["cycles_played"] += 1
        latest = dict(self._history.current.latest)
        latest.update(rec.decisions)
        self._record("cycle", rec.decisions, latest)

    def _over_reason(self) -> str | None:
        w = self._world
        if not w.done()[0]:
            return None
        if not w.alive[0].any():
            return "no live drone left"
        if w.success()[0]:
            return "all targets reached"
        lost = int((w.t_state[0] == ESCAPED).sum())
        return f"no target left to reach ({lost} escaped)"

    def _refuse_if_over(self) -> None:
        reason = self._over_reason()
        if reason is not None:
            raise HybridnavError(f"the mission is over ({reason}); reset it or go back in the history")

    # ----- episodes ---------------------------------------------------------------------------
    def reset(self, scenario: str | Path | ScenarioConfig | None = None, seed: int | None = None, *,
              controller: str | None = None, **overrides: Any) -> None:
        """Start a new mission: another scenario and/or seed (default: the current ones).

        The history starts again from the new mission; named saves are kept.
        """
        with self._lock:
            cur_cfg, cur_seed, cur_kind = self._world.config, self._seed, self._kind
        if scenario is None:
            cfg = cur_cfg.replace(**overrides) if overrides else cur_cfg
        else:
            cfg = load_scenario(scenario, **overrides)
        seed_v = cur_seed if seed is None else check_seed(seed)
        kind = cur_kind if controller is None else check_kind(controller)
        world, controllers, policy = self._build(cfg, seed_v, kind)   # may refuse: nothing changed yet
        with self._lock:
            self._ensure_open()
            was_playing = self._playing
            self._playing = False
            self._swap(world, controllers, policy, kind, seed_v, new_counters(), clear=True, kind_of_frame="start",
                       note=f"{cfg.name} seed {seed_v}")
        events = [SessionEvent("reset", f"{cfg.name} seed {seed_v} [{kind}]")]
        if was_playing:
            events.insert(0, SessionEvent("pause"))
        self._notify(events)

    def _policy_for(self, cfg: ScenarioConfig) -> Policy:
        with self._lock:
            pol = self._policies.get(cfg)
        if pol is not None:
            return pol
        if self._checkpoint is None:
            pol = default_policy(cfg)
        else:
            try:
                from hybridnav.agents.learned import load_policy
            except ImportError as e:
                raise HybridnavError(f"a checkpoint needs the learned-policy module (torch): {e}") from None
            pol = load_policy(self._checkpoint, cfg)
        with self._lock:
            self._policies[cfg] = pol
        return pol

    def _build(self, cfg: ScenarioConfig, seed: int, kind: str) -> tuple[World, list[Controller], Policy]:
        policy = self._policy_for(cfg)
        world, controllers = build_mission(cfg, seed, kind, policy)
        return world, controllers, policy

    def _swap(self, world: World, controllers: list[Controller], policy: Policy, kind: str, seed: int,
              counters: dict[str, Any], *, clear: bool, kind_of_frame: str, note: str) -> None:
        """Install a new current state (lock held) and record it as a frame."""
        # Frames of one history share a config and a controller kind (goto loads their memories into
        # the live controllers), so a state of another scenario or kind starts a new history.
        same = hasattr(self, "_world") and self._kind == kind and self._config_dict == world.config.to_dict()
        if clear or not same:
            self._history.clear()
            self._config_dict = world.config.to_dict()
        else:
            self._history.truncate_future()
        self._world = world
        self._controllers = controllers
        self._policy = policy
        self._kind = kind
        self._seed = seed
        self._counters = counters
        self._record(kind_of_frame, {}, {}, note)

    # ----- the history --------------------------------------------------------------------------
    def _record(self, kind: str, decisions: dict[int, Decision], latest: dict[int, Decision],
                note: str = "") -> None:
        w = self._world
        state = self._state_dict(include_config=False)
        frame = Frame(seq=self._history.next_seq(), cycle=int(w.cycle[0]), kind=kind, state=json.dumps(state),
                      config=self._config_dict, pos=w.pos[0].copy(), alive=w.alive[0].copy(),
                      decisions=dict(decisions), latest=latest, note=note,
                      arrays=json.dumps(state["world"]["arrays"], separators=(",", ":")))
        self._history.append(frame)
        self._changed()

    def _state_dict(self, include_config: bool = True) -> dict[str, Any]:
        return state_dict(self._world, self._controllers, self._kind, self._counters, self._seed, include_config)

    def goto(self, index: int) -> None:
        """Pause and restore history frame ``index`` (0 = oldest kept; negative counts from the end)."""
        with self._lock:
            i = self._history.check_index(index)
            was_playing = self._playing
            self._playing = False
            self._restore_frame(self._history[i])
            self._history.cursor = i
            self._changed()
        self._notify(([SessionEvent("pause")] if was_playing else []) + [SessionEvent("history", f"frame {i}")])

    def back(self) -> None:
        """One frame back in the history (refused at the oldest frame kept)."""
        with self._lock:
            if self._history.cursor == 0:
                raise HybridnavError("already at the oldest state kept in the history")
            target = self._history.cursor - 1
        self.goto(target)

    def forward(self) -> None:
        """One frame forward in the history (refused at the newest frame)."""
        with self._lock:
            if self._history.cursor >= len(self._history) - 1:
                raise HybridnavError("already at the newest state; press Step or Play to go on")
            target = self._history.cursor + 1
        self.goto(target)

    def _restore_frame(self, frame: Frame) -> None:
        state = json.loads(frame.state)
        state["world"]["config"] = frame.config
        # Our own frames: a failure here is a bug, not a user error, so let it raise as is.
        world = World.from_dict(state["world"])
        for c, sd in zip(self._controllers, state["controllers"]):
            c.load_state_dict(sd)
        self._world = world
        self._kind = state["controller"]
        self._seed = state["seed"]
        self._counters = state["counters"]

    # ----- named saves and files ---------------------------------------------------------------
    def save(self, name: str | None = None) -> str:
        """Keep the current full state under ``name`` (default ``cycle N``); returns the name used.

        Saving again under a name replaces that save.
        """
        with self._lock:
            name = self._saves.free_name(int(self._world.cycle[0])) if name is None else NamedSaves.check_name(name)
            self._saves.put(name, (self._history.current.state, self._config_dict))
            self._changed()
        self._notify([SessionEvent("save", name)])
        return name

    def restore(self, name: str) -> None:
        """Pause and continue from a named save (a new frame in the history)."""
        with self._lock:
            state = self._saves.full_state(name)
        self._install_state(state, source=f"save {name!r}", frame_kind="restore", note=f"restored {name!r}")

    def delete_save(self, name: str) -> None:
        """Forget the save called ``name`` (refused when there is none)."""
        with self._lock:
            self._saves.delete(name)
            self._changed()
        self._notify([SessionEvent("save", f"deleted {name}")])

    def save_file(self, path: str | Path) -> Path:
        """Write the current state, the named saves and the history up to the current frame to a
        JSON state file, atomically (an interrupted save leaves any previous file intact).

        The format is described in :mod:`hybridnav.session.files`; :meth:`load_file` reads it back
        (the history it only checks).  Returns ``path``.
        """
        with self._lock:
            doc = {"format": SESSION_FORMAT, "scenario": self._world.config.name, **self._state_dict(),
                   "saves": self._saves.full_states()}
            frames = self._history.up_to_cursor()
        doc["history"] = history_entries(frames)
        return write_state_file(path, doc)

    def load_file(self, path: str | Path) -> None:
        """Pause and continue from a state file written by :meth:`save_file` (its saves are added).

        Refuses, changing nothing, a file that is missing, too large, truncated, not JSON, of
        another format, or whose world, controller memory, saves or history do not validate.
        """
        p = Path(path)
        doc = read_state_document(p)
        check_file_history(doc, p.name)
        # The state's own checks before the saves' trial cycles: the cheap refusals come first.
        state = parse_state(doc, p.name)
        saves = read_file_saves(doc, p.name, self._policy_for)
        self._install_state(state, source=p.name, frame_kind="load", note=f"loaded {p.name}", extra_saves=saves)

    def _install_state(self, state: Any, *, source: str, frame_kind: str, note: str,
                       extra_saves: dict[str, Save] | None = None) -> None:
        """Install a full state (JSON, or already validated by :func:`parse_state`) once its controllers'
        memories play on (:func:`load_controllers`)."""
        s = state if isinstance(state, ParsedState) else parse_state(state, source)
        policy = self._policy_for(s.world.config)
        controllers = load_controllers(s.world, s.kind, s.memories, policy, source)
        with self._lock:
            self._ensure_open()
            was_playing = self._playing
            self._playing = False
            self._swap(s.world, controllers, policy, s.kind, s.seed, s.counters, clear=False,
                       kind_of_frame=frame_kind, note=note)
            if extra_saves:
                self._saves.update(extra_saves)
        self._notify(([SessionEvent("pause")] if was_playing else []) + [SessionEvent("load", note)])

    # ----- manual edits -------------------------------------------------------------------------
    def move_drone(self, drone: int, position: Sequence[float]) -> None:
        """Put a drone on a free cell (coordinates are rounded to the nearest cell).

        Refused for a drone that does not exist or has been lost, and for a position outside the
        world, in the border margin or in an obstacle's security zone.  The drone's controller
        memory is reset: its stuck window and avoidance targets were about the old place.
        """
        with self._lock:
            self._ensure_open()
            i = edits.check_drone(self._world, drone)
            dec = edits.move_drone(self._world, i, position)
            self._record_edit(i, dec)
        self._notify([SessionEvent("edit", dec.reason)])

    def set_target(self, drone: int, target: int | Sequence[float] | None) -> None:
        """Choose where a drone heads: a target index (reach), a free point, or ``None`` (automatic).

        A target index pins the assignment while the target is active; a point is a waypoint
        the drone heads to until it is within ``capture_radius`` of it.  ``None`` drops both.
        The drone's controller memory is reset.
        """
        with self._lock:
            self._ensure_open()
            i = edits.check_drone(self._world, drone)
            dec = edits.set_target(self._world, i, target)
            self._record_edit(i, dec)
        self._notify([SessionEvent("edit", dec.reason)])

    def _record_edit(self, drone: int, dec: Decision) -> None:
        self._controllers[drone].reset()
        latest = dict(self._history.current.latest)
        latest[drone] = dec
        self._counters["edits"] += 1
        self._history.truncate_future()
        self._record("edit", {drone: dec}, latest, dec.reason)

    # ----- explanations -------------------------------------------------------------------------
    def observation(self, drone: int) -> np.ndarray:
        """The (C, S, S) observation of a live drone in the current state."""
        with self._lock:
            i = edits.check_drone(self._world, drone)
            return drone_observation(self._world, i)

    def explain(self, drone: int, methods: Sequence[str] = EXPLAIN_METHODS) -> ExplainResult:
        """LIME and/or SHAP contributions of each cell of a drone's observation, per action.

        Runs in the caller's thread (seconds): call it off any UI thread.  The state is copied under
        the lock first, so the mission may go on meanwhile.
        """
        methods = check_methods(methods)
        with self._lock:
            i = edits.check_drone(self._world, drone)
            obs = drone_observation(self._world, i)
            cycle = int(self._world.cycle[0])
            policy = self._policy
            context = {"scenario": self._world.config.name, "seed": self._seed, "cycle": cycle, "drone": i,
                       "controller": self._kind}
        xai = load_explain_module()
        explanation = xai.explain(policy, obs, methods=methods, context=context)
        return ExplainResult(drone=i, cycle=cycle, observation=obs, explanation=explanation)

    # ----- the view -------------------------------------------------------------------------------
    def view(self) -> SessionView:
        """A consistent copy of the current state for drawing."""
        with self._lock:
            w = self._world
            h = self._history
            belief, note = belief_of(w, self._controllers, self._kind) if self._show_belief else (None, "")
            return SessionView(
                version=self._version, config=w.config, seed=self._seed, controller=self._kind,
                playing=self._playing, speed=self._speed, cycle=int(w.cycle[0]), **world_arrays(w),
                latest=dict(h.current.latest), trails=trails(h.up_to_cursor(TRAIL_FRAMES), w.n_drones, w.dims),
                history_len=len(h), cursor=h.cursor, frame_kind=h.current.kind, frame_note=h.current.note,
                saves=tuple(self._saves.names()), finished=self._over_reason(),
                mode_counts=dict(self._counters["modes"]), lanes=self._lanes.of(w.config, self._controllers),
                belief=belief, belief_note=note)

    # ----- lifecycle ------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the run loop (idempotent)."""
        with self._lock:
            self._closed = True
            self._playing = False
            self._wake.notify_all()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=5)

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _ensure_open(self) -> None:
        if self._closed:
            raise HybridnavError("this session is closed")

    def _changed(self) -> None:
        self._version += 1
