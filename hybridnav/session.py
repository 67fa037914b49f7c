"""A supervised mission, headless: run/pause/step, a history to travel in, saves, manual edits.

The paper's human-interaction strategies (section 3.5) as one thread-safe object that a user
interface drives (``webui/`` renders it with viser; tests and scripts drive it directly):

* run the mission in a background thread at a chosen speed (cycles per second), pause it,
  advance it cycle by cycle;
* every state is kept in a bounded history (a ring buffer of frames); :meth:`Session.goto`,
  :meth:`~Session.back` and :meth:`~Session.forward` restore any of them exactly — world, RNG
  and every controller's memory — so playing on from a restored frame continues identically;
* named saves (the paper's "several states can be stored in sequence") and JSON state files;
* move a drone, choose its target (a target or any free point); a manual edit is a frame of
  its own whose decision is marked ``manual``;
* LIME / SHAP explanations of one drone's observation (``hybridnav.explain``).

Commands validate their arguments and raise :class:`~hybridnav.errors.HybridnavError` with the
reason when they refuse; a refused command changes nothing.  Subscribers are called after every
change (outside the lock, from the thread that made the change) so a UI can redraw; nothing here
knows about any UI.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import re
import stat
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.agents import CONTROLLER_KINDS, Controller, Decision, Policy, default_policy, make_controllers
from hybridnav.agents.base import RULE_MODES, drone_observation
from hybridnav.config import ScenarioConfig, from_mapping, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import ACTIVE, ESCAPED, REACHED, World, new_world, refresh_focus
from hybridnav.world.generate import warm_kernels
from hybridnav.world.state import check_state_arrays

log = logging.getLogger(__name__)

#: the ``format`` key of a session state file; ``hybridnav explain STATE.json`` reads its "world"
SESSION_FORMAT = "hybridnav.session/1"
#: speeds a run loop accepts, cycles per second
MIN_SPEED, MAX_SPEED = 0.1, 200.0
#: at most this many cycles per :meth:`Session.step` call (the lock is held meanwhile)
MAX_STEP = 1000
#: state files larger than this are refused before parsing (a session state is a few KB per save)
MAX_FILE_BYTES = 64 * 1024 * 1024
#: cycles a loaded state plays on copies before it is accepted (see Session._load_controllers)
TRIAL_CYCLES = 3
#: frames of each drone's trail in a :class:`SessionView`
TRAIL_FRAMES = 80
#: a state file keeps at most this many history frames (the newest up to the current one), and
#: at most HISTORY_FILE_BYTES of them, so that it stays far below MAX_FILE_BYTES
HISTORY_FILE_FRAMES = 5000
HISTORY_FILE_BYTES = 16 * 1024 * 1024
#: modes counted as decided by the learned policy ("DL" in the paper's Table 2)
LEARNED_MODES = ("learned", "local")
EXPLAIN_METHODS = ("lime", "shap")

_SAVE_NAME = re.compile(r"^[^\x00-\x1f]{1,64}$")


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


@dataclass(frozen=True)
class Frame:
    """One entry of the history: the full state after a cycle (or an edit, a reset, a load).

    ``state`` is the JSON text of ``{"world": World.to_dict() without "config", "controllers":
    [...], "controller": kind, "counters": {...}, "seed": seed}``; the config dict is shared by
    the frames of one scenario (``config``) instead of being repeated in each.  JSON text keeps a
    frame immutable and small (about 1 KB for 2 drones, 20 obstacles, 16 targets).
    """

    seq: int
    cycle: int
    kind: str                      # "start", "cycle", "edit", "restore", "load"
    state: str
    config: dict[str, Any] = field(repr=False)
    pos: np.ndarray = field(repr=False)        # (N, D) drone cells, for trails
    alive: np.ndarray = field(repr=False)      # (N,)
    decisions: dict[int, Decision] = field(default_factory=dict)   # taken in this frame
    latest: dict[int, Decision] = field(default_factory=dict)      # each drone's last decision so far
    note: str = ""
    arrays: str = field(default="", repr=False)   # JSON of the world's arrays alone (a state file's history)


@dataclass(frozen=True)
class SessionView:
    """A consistent copy of everything a UI draws, taken under the session lock.

    Arrays have no batch axis: ``pos`` (N, D), ``targets`` (T, D), ``obstacles`` (O, D),
    ``focus``/``waypoint`` (N, D); ``trails[i]`` is (K, D), drone i's recent cells (oldest first).
    """

    version: int
    config: ScenarioConfig
    seed: int
    controller: str
    playing: bool
    speed: float
    cycle: int
    pos: np.ndarray
    alive: np.ndarray
    targets: np.ndarray
    t_state: np.ndarray
    reached_by: np.ndarray
    assigned: np.ndarray
    pinned: np.ndarray
    waypoint: np.ndarray
    waypoint_on: np.ndarray
    focus: np.ndarray
    focus_valid: np.ndarray
    obstacles: np.ndarray
    latest: dict[int, Decision]
    trails: list[np.ndarray]
    history_len: int
    cursor: int
    frame_kind: str
    frame_note: str
    saves: tuple[str, ...]
    finished: str | None
    mode_counts: dict[str, int]
    lanes: list[list[tuple[tuple[float, ...], tuple[float, ...]]]]   # search: per drone, (start, end) of each lane
    #: search, when asked for (:meth:`Session.set_show_belief`): (W, H) expected unfound targets per
    #: cell in the controllers' picture; None when not asked for or none is kept
    belief: np.ndarray | None = None
    #: why there is no belief while one is asked for ("" otherwise)
    belief_note: str = ""

    @property
    def reached(self) -> int:
        return int((self.t_state == REACHED).sum())

    @property
    def hits(self) -> int:
        """Drones that entered a forbidden cell (each hit destroys the drone)."""
        return int((~self.alive).sum())

    def mode(self, drone: int) -> str | None:
        d = self.latest.get(drone)
        return None if d is None else d.mode

    def mode_shares(self) -> tuple[float, float]:
        """(learned, rules) shares of the drone decisions taken so far on this branch, in [0, 1]."""
        total = sum(self.mode_counts.values())
        if not total:
            return 0.0, 0.0
        learned = sum(self.mode_counts.get(m, 0) for m in LEARNED_MODES)
        rules = sum(self.mode_counts.get(m, 0) for m in RULE_MODES)
        return learned / total, rules / total


@dataclass(frozen=True)
class ExplainResult:
    """An explanation of one drone's decision, with the observation it explains."""

    drone: int
    cycle: int
    observation: np.ndarray     # (C, S, S)
    explanation: Any            # hybridnav.explain.Explanation


class Session:
    """One supervised mission.  Every public method is thread safe.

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

    # Set by _swap (the first time from __init__).
    _world: World
    _controllers: list[Controller]
    _policy: Policy
    _kind: str
    _seed: int
    _counters: dict[str, Any]
    _config_dict: dict[str, Any]
    _cursor: int

    def __init__(self, scenario: str | Path | ScenarioConfig = "reach2d-obstacles", seed: int = 0, *,
                 controller: str | None = None, checkpoint: str | Path | None = None, speed: float = 5.0,
                 history_size: int = 5000, overrides: Mapping[str, Any] | None = None,
                 start_thread: bool = True) -> None:
        if isinstance(history_size, bool) or not isinstance(history_size, int) or not 2 <= history_size <= 10**6:
            raise HybridnavError(f"history_size must be an integer in [2, 1000000], got {history_size!r}")
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._subscribers: list[Callable[[SessionEvent], None]] = []
        self._checkpoint = None if checkpoint is None else str(checkpoint)
        self._policies: dict[ScenarioConfig, Policy] = {}
        self._lanes_cache: dict[tuple[ScenarioConfig, str], list[Any]] = {}
        self._history: deque[Frame] = deque(maxlen=history_size)
        self._saves: dict[str, tuple[str, dict[str, Any]]] = {}
        self._seq = itertools.count()
        self._version = 0
        self._playing = False
        self._closed = False
        self._speed = _check_speed(speed)
        self._show_belief = False
        cfg = load_scenario(scenario, **dict(overrides or {}))
        kind = _check_kind(controller if controller is not None else default_controller_kind())
        seed = _check_seed(seed)
        self._install_new(cfg, seed, kind)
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
            return self._cursor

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
            return list(self._saves)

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
            reason = self._over_reason()
            if reason is not None:
                raise HybridnavError(f"the mission is over ({reason}); reset it or go back in the history")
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
        if not isinstance(on, bool):
            raise HybridnavError(f"show_belief must be true or false, got {on!r}")
        with self._lock:
            self._show_belief = on
            self._changed()
        self._notify([SessionEvent("belief", "shown" if on else "hidden")])

    def _belief(self) -> tuple[np.ndarray | None, str]:
        """The first controller's belief density and, where it has none, why."""
        w = self._world
        if not self._show_belief:
            return None, ""
        if w.config.task != "search":
            return None, "no belief: targets are known in a reach mission"
        get = getattr(self._controllers[0], "belief_density", None) if self._controllers else None
        if not callable(get):
            return None, f"no belief: the {self._kind} controller plans without one"
        try:
            d = get(w, 0)
        except HybridnavError as e:
            return None, f"no belief: {e}"
        if d is None:
            return None, "no belief: this controller searches this scenario on the prior alone"
        return np.asarray(d, dtype=np.float64).copy(), ""

    def step(self, n: int = 1) -> int:
        """Pause, then play ``n`` cycles (1..1000) now; returns how many were played.

        Fewer are played when the mission ends first; none (an error) when it is already over.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= int(n) <= MAX_STEP:
            raise HybridnavError(f"step count must be an integer in [1, {MAX_STEP}], got {n!r}")
        events: list[SessionEvent] = []
        with self._lock:
            self._ensure_open()
            reason = self._over_reason()
            if reason is not None:
                raise HybridnavError(f"the mission is over ({reason}); reset it or go back in the history")
            if self._playing:
                self._playing = False
                events.append(SessionEvent("pause"))
            played = 0
            for _ in range(int(n)):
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
        self._truncate_future()
        rec = play_cycle(self._world, self._controllers)
        modes = self._counters["modes"]
        for d in rec.decisions.values():
            modes[d.mode] = modes.get(d.mode, 0) + 1
        self._counters["cycles_played"] += 1
        latest = dict(self._current().latest)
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
        seed_v = cur_seed if seed is None else _check_seed(seed)
        kind = cur_kind if controller is None else _check_kind(controller)
        world, controllers, policy = self._build(cfg, seed_v, kind)   # may refuse: nothing changed yet
        with self._lock:
            self._ensure_open()
            was_playing = self._playing
            self._playing = False
            self._swap(world, controllers, policy, kind, seed_v, _new_counters(), clear=True, kind_of_frame="start",
                       note=f"{cfg.name} seed {seed_v}")
        events = [SessionEvent("reset", f"{cfg.name} seed {seed_v} [{kind}]")]
        if was_playing:
            events.insert(0, SessionEvent("pause"))
        self._notify(events)

    def _install_new(self, cfg: ScenarioConfig, seed: int, kind: str) -> None:
        world, controllers, policy = self._build(cfg, seed, kind)
        with self._lock:
            self._swap(world, controllers, policy, kind, seed, _new_counters(), clear=True, kind_of_frame="start",
                       note=f"{cfg.name} seed {seed}")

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
        controllers = make_controllers(cfg, kind, policy=policy)
        warm_kernels(cfg)
        sweep = getattr(controllers[0], "sweep", None) if controllers else None
        if sweep is not None:
            # The prior-greedy plan takes about a second: built while the supervisor looks at the
            # new mission, not at its first cycle (which waits for it if it comes sooner).
            from hybridnav.agents.rules import warm_sweep_plans

            warm_sweep_plans(cfg, str(sweep.pattern))
        world = new_world(cfg, seed)
        return world, controllers, policy

    def _swap(self, world: World, controllers: list[Controller], policy: Policy, kind: str, seed: int,
              counters: dict[str, Any], *, clear: bool, kind_of_frame: str, note: str,
              latest: dict[int, Decision] | None = None) -> None:
        """Install a new current state (lock held) and record it as a frame."""
        # Frames of one history share a config and a controller kind (goto loads their memories into
        # the live controllers), so a state of another scenario or kind starts a new history.
        same = hasattr(self, "_world") and self._kind == kind and self._config_dict == world.config.to_dict()
        if clear or not same:
            self._history.clear()
            self._config_dict = world.config.to_dict()
        else:
            self._truncate_future()
        self._world = world
        self._controllers = controllers
        self._policy = policy
        self._kind = kind
        self._seed = seed
        self._counters = counters
        self._record(kind_of_frame, {}, dict(latest or {}), note)

    # ----- the history --------------------------------------------------------------------------
    def _current(self) -> Frame:
        return self._history[self._cursor]

    def _truncate_future(self) -> None:
        """Acting from a past frame starts a new branch: the frames after it are dropped."""
        while len(self._history) > self._cursor + 1:
            self._history.pop()

    def _record(self, kind: str, decisions: dict[int, Decision], latest: dict[int, Decision],
                note: str = "") -> None:
        w = self._world
        state = self._state_dict(include_config=False)
        frame = Frame(seq=next(self._seq), cycle=int(w.cycle[0]), kind=kind, state=json.dumps(state),
                      config=self._config_dict, pos=w.pos[0].copy(), alive=w.alive[0].copy(),
                      decisions=dict(decisions), latest=latest, note=note,
                      arrays=json.dumps(state["world"]["arrays"], separators=(",", ":")))
        self._history.append(frame)
        self._cursor = len(self._history) - 1
        self._changed()

    def _state_dict(self, include_config: bool = True) -> dict[str, Any]:
        world = self._world.to_dict()
        if not include_config:
            del world["config"]
        return {
            "world": world,
            "controllers": [_json_copy(c.state_dict(), f"controller {i} memory")
                            for i, c in enumerate(self._controllers)],
            "controller": self._kind,
            "counters": _json_copy(self._counters, "counters"),
            "seed": self._seed,
        }

    def goto(self, index: int) -> None:
        """Pause and restore history frame ``index`` (0 = oldest kept; negative counts from the end)."""
        with self._lock:
            n = len(self._history)
            if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not -n <= int(index) < n:
                raise HybridnavError(f"history index must be an integer in [0, {n - 1}] "
                                     f"(or -{n}..-1 from the end), got {index!r}")
            i = int(index) % n
            was_playing = self._playing
            self._playing = False
            self._restore_frame(self._history[i])
            self._cursor = i
            self._changed()
        self._notify(([SessionEvent("pause")] if was_playing else []) + [SessionEvent("history", f"frame {i}")])

    def back(self) -> None:
        """One frame back in the history (refused at the oldest frame kept)."""
        with self._lock:
            if self._cursor == 0:
                raise HybridnavError("already at the oldest state kept in the history")
            target = self._cursor - 1
        self.goto(target)

    def forward(self) -> None:
        """One frame forward in the history (refused at the newest frame)."""
        with self._lock:
            if self._cursor >= len(self._history) - 1:
                raise HybridnavError("already at the newest state; press Step or Play to go on")
            target = self._cursor + 1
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
            if name is None:
                base = f"cycle {int(self._world.cycle[0])}"
                name = base
                for k in itertools.count(2):
                    if name not in self._saves:
                        break
                    name = f"{base} ({k})"
            elif not isinstance(name, str) or not _SAVE_NAME.match(name) or not name.strip():
                raise HybridnavError(f"save name must be 1 to 64 printable characters, got {name!r}")
            self._saves[name] = (self._current().state, self._config_dict)
            self._changed()
        self._notify([SessionEvent("save", name)])
        return name

    def restore(self, name: str) -> None:
        """Pause and continue from a named save (a new frame in the history)."""
        with self._lock:
            # isinstance first: an unhashable name (a list, a dict) would raise TypeError in the lookup.
            if not isinstance(name, str) or name not in self._saves:
                known = ", ".join(repr(s) for s in self._saves) or "none yet"
                raise HybridnavError(f"no saved state named {name!r}; saved: {known}")
            text, config = self._saves[name]
        state = json.loads(text)
        state["world"]["config"] = config
        self._install_state(state, source=f"save {name!r}", frame_kind="restore", note=f"restored {name!r}")

    def delete_save(self, name: str) -> None:
        with self._lock:
            if not isinstance(name, str) or name not in self._saves:
                raise HybridnavError(f"no saved state named {name!r}")
            del self._saves[name]
            self._changed()
        self._notify([SessionEvent("save", f"deleted {name}")])

    def save_file(self, path: str | Path) -> Path:
        """Write the current state and the named saves to a JSON file, atomically.

        The file is ``{"format": "hybridnav.session/1", "scenario": ..., "world": ...,
        "controllers": [...], "controller": kind, "counters": {...}, "seed": N, "saves": {name:
        state}, "history": [frame, ...]}``; ``history`` is what a video of the mission plays back
        (``hybridnav video``, see :func:`history_entries`), and :meth:`load_file` does not read it.
        It is written to a temporary file in the same directory and renamed over
        ``path``, so an interrupted save leaves any previous file intact.
        """
        p = Path(path)
        with self._lock:
            doc = self._state_dict()
            doc = {"format": SESSION_FORMAT, "scenario": self._world.config.name, **doc, "saves": {}}
            for name, (text, config) in self._saves.items():
                st = json.loads(text)
                st["world"]["config"] = config
                doc["saves"][name] = st
            frames = list(itertools.islice(self._history, 0, self._cursor + 1))
        doc["history"] = history_entries(frames)
        if not p.parent.is_dir():
            raise HybridnavError(f"cannot save to {str(p)!r}: directory {str(p.parent)!r} does not exist")
        text = json.dumps(doc, separators=(",", ":"))
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, p)
        except OSError as e:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise HybridnavError(f"cannot save to {str(p)!r}: {e}") from None
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return p

    def load_file(self, path: str | Path) -> None:
        """Pause and continue from a state file written by :meth:`save_file` (its saves are added).

        Refuses, changing nothing, a file that is missing, too large, truncated, not JSON, of
        another format, or whose world or controller memory does not validate.
        """
        p = Path(path)
        doc = read_state_document(p)
        if "history" in doc and isinstance(doc.get("world"), dict):
            # Not restored (the frames hold no controller memories), but checked like the rest: a
            # file whose history `hybridnav video` would refuse is refused here too.
            try:
                cfg = from_mapping(doc["world"].get("config") or {}, source="snapshot config")
            except HybridnavError as e:
                raise HybridnavError(f"{p.name}: {e}") from None
            read_history(doc["history"], cfg, p.name)
        saves = doc.get("saves", {})
        if not isinstance(saves, dict):
            raise HybridnavError(f"{p.name}: 'saves' must be a table of named states")
        # Validate every named save before changing anything.
        parsed_saves: dict[str, tuple[str, dict[str, Any]]] = {}
        for name, st in saves.items():
            if not isinstance(name, str) or not _SAVE_NAME.match(name):
                raise HybridnavError(f"{p.name}: save name {name!r} is not 1 to 64 printable characters")
            s_world, s_kind, s_mem, _, _ = self._parse_state(st, source=f"{p.name} save {name!r}")
            # A save is restored later: refuse its controller memories now, not at Restore.
            self._load_controllers(s_world, s_kind, s_mem, self._policy_for(s_world.config),
                                   f"{p.name} save {name!r}")
            config = st["world"]["config"]
            st_wo = dict(st)
            st_wo["world"] = {k: v for k, v in st["world"].items() if k != "config"}
            parsed_saves[name] = (json.dumps(st_wo), config)
        self._install_state(doc, source=p.name, frame_kind="load", note=f"loaded {p.name}",
                            extra_saves=parsed_saves)

    def _parse_state(self, state: Any, source: str) -> tuple[World, str, list[dict[str, Any]], dict[str, Any], int]:
        """Validate a full state; returns (world, controller kind, controller memories, counters, seed)."""
        if not isinstance(state, dict):
            raise HybridnavError(f"{source}: a state must be a JSON object")
        for key in ("world", "controllers", "controller", "counters", "seed"):
            if key not in state:
                raise HybridnavError(f"{source}: state lacks {key!r}")
        try:
            world = World.from_dict(state["world"])
        except HybridnavError as e:
            raise HybridnavError(f"{source}: {e}") from None
        if world.batch != 1:
            raise HybridnavError(f"{source}: a session world holds one mission, found a batch of {world.batch}")
        kind = state["controller"]
        if kind not in CONTROLLER_KINDS:
            raise HybridnavError(f"{source}: controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
        mem = state["controllers"]
        if not isinstance(mem, list) or len(mem) != world.n_drones or not all(isinstance(m, dict) for m in mem):
            raise HybridnavError(f"{source}: 'controllers' must be a list of {world.n_drones} objects, "
                                 "one per drone")
        counters = state["counters"]
        ok = (isinstance(counters, dict) and isinstance(counters.get("modes"), dict)
              and all(isinstance(k, str) and _is_count(v) for k, v in counters["modes"].items())
              and _is_count(counters.get("cycles_played")) and _is_count(counters.get("edits", 0)))
        if not ok:
            raise HybridnavError(f"{source}: 'counters' must be {{'modes': {{mode: count}}, 'cycles_played': count, "
                                 "'edits': count}}")
        try:
            seed = _check_seed(state["seed"])
        except HybridnavError as e:
            raise HybridnavError(f"{source}: {e}") from None
        return world, kind, mem, {"modes": dict(counters["modes"]), "cycles_played": counters["cycles_played"],
                                  "edits": counters.get("edits", 0)}, seed

    def _load_controllers(self, world: World, kind: str, mem: list[dict[str, Any]], policy: Policy,
                          source: str) -> list[Controller]:
        """Controllers of ``kind`` holding the memories ``mem``, refused unless they can fly ``world``.

        A controller's ``load_state_dict`` checks the shape of its memory, not every value's type
        or range (a lane index, a counter that is a string), and a bad value only fails once a
        cycle uses it.  So the loaded state also plays :data:`TRIAL_CYCLES` cycles on copies of
        the world and of the controllers: a state file that would stop the mission at its first
        Step is refused here, with the reason, and nothing changes.
        """
        def build(memories: list[dict[str, Any]]) -> list[Controller]:
            controllers = make_controllers(world.config, kind, policy=policy)
            for i, (c, sd) in enumerate(zip(controllers, memories)):
                try:
                    c.load_state_dict(sd)
                except HybridnavError as e:
                    raise HybridnavError(f"{source}: controller {i} memory: {e}") from None
                except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as e:
                    raise HybridnavError(f"{source}: controller {i} memory is not valid for the {kind!r} "
                                         f"controller ({type(e).__name__}: {e})") from None
            return controllers

        controllers = build(mem)
        # Independent copies: a controller may keep (and later mutate) lists of the dict it loaded.
        trial_world = World.from_dict(world.to_dict())
        trial = build([_json_copy(m, "controller memory") for m in mem])
        try:
            for _ in range(TRIAL_CYCLES):
                if trial_world.done()[0]:
                    break
                play_cycle(trial_world, trial)
        except HybridnavError as e:
            raise HybridnavError(f"{source}: the state does not play on: {e}") from None
        except Exception as e:  # noqa: BLE001 - any failure here comes from the file's values
            raise HybridnavError(f"{source}: the controllers' memory does not fit this world; playing on "
                                 f"fails with {type(e).__name__}: {e}") from None
        return controllers

    def _install_state(self, state: Any, *, source: str, frame_kind: str, note: str,
                       extra_saves: dict[str, tuple[str, dict[str, Any]]] | None = None) -> None:
        world, kind, mem, counters, seed = self._parse_state(state, source)
        policy = self._policy_for(world.config)
        controllers = self._load_controllers(world, kind, mem, policy, source)
        with self._lock:
            self._ensure_open()
            was_playing = self._playing
            self._playing = False
            self._swap(world, controllers, policy, kind, seed, counters, clear=False, kind_of_frame=frame_kind,
                       note=note)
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
            i = self._check_drone(drone)
            cell = self._check_free_cell(position, "position")
            w = self._world
            w.pos[0, i] = cell
            refresh_focus(w)
            self._controllers[i].reset()
            dec = Decision(-1, "manual", tuple(float(v) for v in cell), f"moved by the supervisor to {_fmt(cell)}")
            self._record_edit(i, dec)
        self._notify([SessionEvent("edit", dec.reason)])

    def set_target(self, drone: int, target: int | Sequence[float] | None) -> None:
        """Choose where a drone heads: a target index (reach), a free point, or ``None`` (automatic).

        A target index pins the assignment while the target is active; a point is a waypoint
        the drone heads to until it is within ``capture_radius`` of it.  ``None`` drops both.
        """
        with self._lock:
            self._ensure_open()
            i = self._check_drone(drone)
            w = self._world
            cfg = w.config
            if target is None:
                w.pinned[0, i] = False
                w.waypoint_on[0, i] = False
                reason = "target choice handed back to the navigator"
                tgt: tuple[float, ...] | None = None
            elif isinstance(target, (int, np.integer)) and not isinstance(target, bool):
                t = int(target)
                if cfg.task != "reach":
                    raise HybridnavError("in a search mission targets are unknown: choose a point to head to, "
                                         "not a target index")
                if not 0 <= t < cfg.n_targets:
                    raise HybridnavError(f"target index must be in [0, {cfg.n_targets - 1}], got {t}")
                state = int(w.t_state[0, t])
                if state != ACTIVE:
                    raise HybridnavError(f"target {t} is already {'reached' if state == REACHED else 'escaped'}; "
                                         "choose an active target")
                w.assigned[0, i] = t
                w.pinned[0, i] = True
                w.waypoint_on[0, i] = False
                tgt = tuple(float(v) for v in w.targets[0, t])
                reason = f"target T{t} chosen by the supervisor"
            else:
                cell = self._check_free_cell(target, "target point")
                w.waypoint[0, i] = cell
                w.waypoint_on[0, i] = True
                tgt = tuple(float(v) for v in cell)
                reason = f"heading to {_fmt(cell)}, chosen by the supervisor"
            refresh_focus(w)
            self._controllers[i].reset()
            dec = Decision(-1, "manual", tgt, reason)
            self._record_edit(i, dec)
        self._notify([SessionEvent("edit", reason)])

    def _record_edit(self, drone: int, dec: Decision) -> None:
        latest = dict(self._current().latest)
        latest[drone] = dec
        self._counters["edits"] += 1
        self._truncate_future()
        self._record("edit", {drone: dec}, latest, dec.reason)

    def _check_drone(self, drone: Any) -> int:
        n = self._world.n_drones
        if isinstance(drone, bool) or not isinstance(drone, (int, np.integer)) or not 0 <= int(drone) < n:
            raise HybridnavError(f"drone must be an index in [0, {n - 1}], got {drone!r}")
        i = int(drone)
        if not self._world.alive[0, i]:
            raise HybridnavError(f"drone {i} hit an obstacle and left the scene; go back in the history "
                                 "to a state before the hit to edit it")
        return i

    def _check_free_cell(self, value: Any, what: str) -> np.ndarray:
        cfg = self._world.config
        D = cfg.dims
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise HybridnavError(f"{what} must be {D} numbers (x, y{', z' if D == 3 else ''}), got {value!r}")
        try:
            coords = [float(v) for v in value]
        except (TypeError, ValueError):
            raise HybridnavError(f"{what} must be {D} numbers (x, y{', z' if D == 3 else ''}), got {value!r}") from None
        if len(coords) != D or any(isinstance(v, bool) for v in value):
            raise HybridnavError(f"{what} must be {D} numbers (x, y{', z' if D == 3 else ''}), got {value!r}")
        if not all(math.isfinite(v) for v in coords):
            raise HybridnavError(f"{what} must be finite numbers, got {value!r}")
        ints = [int(round(v)) for v in coords]
        names = "xyz"
        # Range-check the Python ints first: a huge finite value (9.2e18) does not fit an int64.
        for a, size in enumerate(cfg.shape):
            if not 0 <= ints[a] < size:
                shown = "(" + ", ".join(f"{v:g}" for v in coords) + ")"
                raise HybridnavError(f"{what} {shown} is outside the world: {names[a]} must be in [0, {size - 1}]")
        cell = np.array(ints, dtype=np.int64)
        for a in range(D):
            m = cfg.margin if a < 2 else cfg.margin_z
            size = cfg.shape[a]
            if not m <= cell[a] < size - m:
                raise HybridnavError(f"{what} {_fmt(cell)} is in the forbidden border margin: {names[a]} must be "
                                     f"in [{m}, {size - m - 1}]")
        w = self._world
        if w.is_forbidden(0, cell):
            obs = w.obstacles[0]
            k = int(np.argmin(((obs - cell) ** 2).sum(axis=1))) if len(obs) else -1
            where = f" of obstacle {k} at {_fmt(obs[k])}" if k >= 0 else ""
            raise HybridnavError(f"{what} {_fmt(cell)} is inside the security zone{where} "
                                 f"(radius {cfg.obstacle_radius:g}); choose a free cell")
        return cell

    # ----- explanations -------------------------------------------------------------------------
    def observation(self, drone: int) -> np.ndarray:
        """The (C, S, S) observation of a live drone in the current state."""
        with self._lock:
            i = self._check_drone(drone)
            return drone_observation(self._world, i)

    def explain(self, drone: int, methods: Sequence[str] = EXPLAIN_METHODS) -> ExplainResult:
        """LIME and/or SHAP contributions of each cell of a drone's observation, per action.

        Runs in the caller's thread (seconds): call it off any UI thread.  The state is copied under
        the lock first, so the mission may go on meanwhile.
        """
        # A non-iterable (a number) or non-string items (arrays compare elementwise) are refused too.
        given: tuple[Any, ...] = tuple(methods) if isinstance(methods, (list, tuple)) else (methods,)
        if not given or not all(isinstance(m, str) and m in EXPLAIN_METHODS for m in given):
            raise HybridnavError(f"methods must be a non-empty subset of {', '.join(EXPLAIN_METHODS)}, "
                                 f"got {given!r}")
        methods = tuple(str(m) for m in given)
        with self._lock:
            i = self._check_drone(drone)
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
            frame = self._current()
            start = max(0, self._cursor - TRAIL_FRAMES + 1)
            recent = list(itertools.islice(self._history, start, self._cursor + 1))
            trails = [np.array([f.pos[i] for f in recent if f.alive[i]]).reshape(-1, w.dims)
                      for i in range(w.n_drones)]
            belief, note = self._belief()
            return SessionView(
                version=self._version, config=w.config, seed=self._seed, controller=self._kind,
                playing=self._playing, speed=self._speed, cycle=int(w.cycle[0]),
                pos=w.pos[0].copy(), alive=w.alive[0].copy(), targets=w.targets[0].copy(),
                t_state=w.t_state[0].copy(), reached_by=w.reached_by[0].copy(), assigned=w.assigned[0].copy(),
                pinned=w.pinned[0].copy(), waypoint=w.waypoint[0].copy(), waypoint_on=w.waypoint_on[0].copy(),
                focus=w.focus[0].copy(), focus_valid=w.focus_valid[0].copy(), obstacles=w.obstacles[0].copy(),
                latest=dict(frame.latest), trails=trails, history_len=len(self._history), cursor=self._cursor,
                frame_kind=frame.kind, frame_note=frame.note, saves=tuple(self._saves),
                finished=self._over_reason(), mode_counts=dict(self._counters["modes"]),
                lanes=self._lanes(), belief=belief, belief_note=note)

    def _lanes(self) -> list[list[tuple[tuple[float, ...], tuple[float, ...]]]]:
        """Search: each drone's first-pass sweep as (start, end) cell pairs (the rule engine's plan;
        after a posterior detour, the drone's plan from there).

        The plan depends on the scenario and the controllers' sweep pattern only
        (``hybridnav.agents.rules.sweep_plans``), so it is computed once per pair.  Reach
        missions have none.
        """
        cfg = self._world.config
        if cfg.task != "search":
            return [[] for _ in range(cfg.n_drones)]
        sweep = getattr(self._controllers[0], "sweep", None) if self._controllers else None
        pattern = str(getattr(sweep, "pattern", "lanes"))
        cached = self._lanes_cache.get((cfg, pattern))
        if cached is None:
            try:
                from hybridnav.agents.rules import sweep_plans
            except ImportError:  # a display aid: without the rule engine there is nothing to show
                return [[] for _ in range(cfg.n_drones)]
            z = (cfg.depth // 2,) if cfg.dims == 3 else ()
            cached = [[((float(x0), float(y0), *z), (float(x1), float(y1), *z)) for x0, y0, x1, y1 in plan]
                      for plan in sweep_plans(cfg, pattern)]
            self._lanes_cache[(cfg, pattern)] = cached
        # A posterior detour replaces a drone's plan from where it was chosen: show that one.
        current = getattr(self._controllers[0], "team_plans", None) if self._controllers else None
        plans = current() if callable(current) else None
        if plans is None:
            return cached
        z = (cfg.depth // 2,) if cfg.dims == 3 else ()
        return [[((float(x0), float(y0), *z), (float(x1), float(y1), *z)) for x0, y0, x1, y1 in plans[i]]
                if i < len(plans) else lanes for i, lanes in enumerate(cached)]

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


def history_entries(frames: Sequence[Frame]) -> list[dict[str, Any]]:
    """The newest frames (at most HISTORY_FILE_FRAMES and HISTORY_FILE_BYTES of them), oldest first,
    as a state file stores them: ``{"arrays": the world's arrays, "latest": [[mode, target or null]
    or null, one per drone]}`` (what a picture of it needs: the configuration and RNG states are
    the file's own)."""
    out: list[dict[str, Any]] = []
    size = 0
    for frame in reversed(frames[-HISTORY_FILE_FRAMES:]):
        # The arrays' own text: parsing the whole state (controller memories, plans) cost ~1 ms a frame.
        arrays = json.loads(frame.arrays) if frame.arrays else json.loads(frame.state)["world"]["arrays"]
        n = len(frame.alive)
        latest = [None if (d := frame.latest.get(i)) is None else
                  [d.mode, None if d.target is None else [float(v) for v in d.target]] for i in range(n)]
        entry = {"arrays": arrays, "latest": latest}
        size += len(frame.arrays) + 80 * n + 40    # about its JSON size (the decisions are short)
        if size > HISTORY_FILE_BYTES:
            break
        out.append(entry)
    out.reverse()
    return out


#: a history frame's decision as stored: (mode, target cell or None)
ShownDecision = tuple[str, tuple[float, ...] | None]


def read_history(history: Any, cfg: ScenarioConfig, source: str) -> list[tuple[dict[str, np.ndarray],
                                                                               list[ShownDecision | None]]]:
    """A state file's ``history`` (see :func:`history_entries`) as (world arrays of one world, each
    drone's latest decision) per frame, refused (HybridnavError naming the frame) unless every frame
    holds arrays of ``cfg`` and a decision per drone that is null or a mode with a target inside the world."""
    if not isinstance(history, list):
        raise HybridnavError(f"{source}: 'history' must be a list of frames")
    out = []
    n, shape = cfg.n_drones, cfg.shape
    for k, entry in enumerate(history):
        where = f"{source}: history frame {k}"
        if not isinstance(entry, dict) or set(entry) != {"arrays", "latest"} or not isinstance(entry["arrays"], dict):
            raise HybridnavError(f"{where} must be an object of the world's 'arrays' and each drone's "
                                 "'latest' decision, nothing else")
        try:
            arrays = check_state_arrays(entry["arrays"], cfg)
        except HybridnavError as e:
            raise HybridnavError(f"{where}: {e}") from None
        if arrays["cycle"].shape[0] != 1:
            raise HybridnavError(f"{where}: a session world holds one mission, found a batch of "
                                 f"{arrays['cycle'].shape[0]}")
        latest = entry.get("latest")
        if not isinstance(latest, list) or len(latest) != n:
            raise HybridnavError(f"{where}: 'latest' must be a list of {n} entries, one per drone")
        shown: list[ShownDecision | None] = []
        for i, d in enumerate(latest):
            ok = d is None or (isinstance(d, list) and len(d) == 2 and isinstance(d[0], str) and len(d[0]) <= 32)
            target = d[1] if ok and d is not None else None
            if ok and target is not None:
                ok = (isinstance(target, list) and len(target) == len(shape)
                      and all(isinstance(v, (int, float)) and not isinstance(v, bool) and -1 <= v <= size
                              for v, size in zip(target, shape)))
            if not ok:
                raise HybridnavError(f"{where}: drone {i}'s decision must be null or [mode, null or "
                                     f"{len(shape)} numbers inside the world {shape}]")
            shown.append(None if d is None else (d[0], None if target is None else tuple(float(v) for v in target)))
        out.append((arrays, shown))
    return out


def read_state_document(path: str | Path) -> dict[str, Any]:
    """The JSON object of a session state file, refused (HybridnavError) unless it is a regular file of
    at most MAX_FILE_BYTES of UTF-8 JSON with this format; its content is not validated here."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as e:
        raise HybridnavError(f"cannot read state file {str(p)!r}: {e.strerror or e}") from None
    # A pipe or a device (/dev/zero) has no size and never ends: reading it would hang.
    if not stat.S_ISREG(st.st_mode):
        raise HybridnavError(f"{str(p)!r} is not a regular file (a directory, pipe or device); give a state "
                             "file written by Save file")
    if st.st_size > MAX_FILE_BYTES:
        raise HybridnavError(f"state file {str(p)!r} is {st.st_size} bytes; at most {MAX_FILE_BYTES} are "
                             "accepted")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)   # bounded even if the file grows meanwhile
        if len(raw) > MAX_FILE_BYTES:
            raise HybridnavError(f"state file {str(p)!r} is over {MAX_FILE_BYTES} bytes")
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise HybridnavError(f"{p.name} is not a JSON state file (not UTF-8 text)") from None
    except OSError as e:
        raise HybridnavError(f"cannot read state file {str(p)!r}: {e.strerror or e}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise HybridnavError(f"{p.name} is not a complete JSON document (truncated or not a state file?): "
                             f"{e.msg} at line {e.lineno}") from None
    except RecursionError:
        raise HybridnavError(f"{p.name}: JSON nested too deeply") from None
    if not isinstance(doc, dict) or doc.get("format") != SESSION_FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise HybridnavError(f"{p.name} is not a hybridnav session file: expected format "
                             f"{SESSION_FORMAT!r}, found {found!r}")
    return doc


def load_explain_module() -> Any:
    """``hybridnav.explain``, imported on first use (it pulls in LIME, SHAP and torch)."""
    try:
        from hybridnav import explain as xai  # type: ignore[attr-defined]
    except ImportError as e:
        raise HybridnavError(f"explanations need hybridnav.explain (LIME and SHAP), which cannot be imported "
                             f"in this build: {e}") from None
    if not callable(getattr(xai, "explain", None)):
        raise HybridnavError("hybridnav.explain has no explain() function in this build")
    return xai


def _new_counters() -> dict[str, Any]:
    return {"modes": {}, "cycles_played": 0, "edits": 0}


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _json_copy(obj: Any, what: str) -> Any:
    """A deep copy through JSON: proves the object is plain JSON and shares nothing with it."""
    try:
        return json.loads(json.dumps(obj))
    except (TypeError, ValueError) as e:
        raise TypeError(f"{what} is not plain JSON: {e}") from None


def _check_speed(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) \
            or not MIN_SPEED <= float(v) <= MAX_SPEED:
        raise HybridnavError(f"speed must be a number of cycles per second in [{MIN_SPEED:g}, {MAX_SPEED:g}], "
                             f"got {v!r}")
    return float(v)


def _check_seed(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) < 2**63:
        raise HybridnavError(f"seed must be an integer in [0, 2**63), got {v!r}")
    return int(v)


def _check_kind(kind: Any) -> str:
    if kind not in CONTROLLER_KINDS:
        raise HybridnavError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    return str(kind)


def _fmt(cell: Iterable[Any]) -> str:
    return "(" + ", ".join(f"{int(v)}" for v in cell) + ")"


__all__ = ["EXPLAIN_METHODS", "SESSION_FORMAT", "ExplainResult", "Frame", "Session", "SessionEvent",
           "SessionView", "default_controller_kind", "history_entries", "load_explain_module", "read_history",
           "read_state_document"]
