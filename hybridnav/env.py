"""PettingZoo adapter over one world (a batch of one).

## Description
N drones on a 200x200 grid (or a 200x200x30 volume) reach known targets or search for unknown
ones while avoiding obstacles' security zones.  One ``step`` is one *cycle*: every live drone
acts once, in the fixed order ``drone_0, drone_1, ...``.

## Action space
``Discrete(4)`` in 2D: forward (+y), backward (-y), left (-x), right (+x); ``Discrete(6)`` in 3D
adds up (+z) and down (-z).  Each action moves ``move_length`` cells.

## Observation
``Box(-1, 1, (C, 20, 20), float32)``: the reward map around the drone (see
:mod:`hybridnav.world.observe`).

## Rewards
``+T`` per target reached (found), ``-O`` for entering a forbidden cell (the drone dies),
``+(D_before - D_after) / distance_scale`` toward the drone's focus; each term switchable.

## Termination
A drone terminates when it dies; all terminate when no target is left active (all reached or
escaped).  All are truncated after ``max_cycles`` cycles.  Crossing task (``task = "cross"``): a
drone terminates when it reaches the far edge (``+T``, info ``crossed``) or is hit; the targets'
capture cells are forbidden cells there.
"""

from __future__ import annotations

import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv

from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.render import DEFAULT_SIZE, TRAIL_CYCLES, FrameRenderer, check_size, picture_of, trails_of
from hybridnav.world import ACTION_NAMES, World, new_world, observe, reset_world
from hybridnav.world.dynamics import step_observe
from hybridnav.world.state import REACHED

ENV_SNAPSHOT_FORMAT = "hybridnav.env/1"
#: ``human`` needs no display server: the frame is drawn in the terminal with 24-bit colour
RENDER_MODES = ("ansi", "rgb_array", "human")
#: frames per second a video of the environment plays at (Gymnasium's and SB3's recorders read it)
RENDER_FPS = 10
#: columns of the terminal picture (``human``)
TERMINAL_COLUMNS = 80


def terminal_picture(frame: np.ndarray, columns: int = TERMINAL_COLUMNS, clear: bool = False) -> str:
    """An RGB frame as text for a 24-bit colour terminal: each character is two pixels, the upper
    half block in the foreground colour over the lower one in the background colour."""
    h, w = frame.shape[:2]
    cols = min(columns, w)
    rows = max(2, round(h * cols / w / 2) * 2)
    small = frame[(np.arange(rows) * h // rows)[:, None], (np.arange(cols) * w // cols)[None, :]]
    lines = []
    for r in range(0, rows, 2):
        top, bottom = small[r], small[r + 1]
        lines.append("".join(f"\x1b[38;2;{a[0]};{a[1]};{a[2]}m\x1b[48;2;{b[0]};{b[1]};{b[2]}m\u2580"
                             for a, b in zip(top, bottom)) + "\x1b[0m")
    return ("\x1b[H" if clear else "") + "\n".join(lines) + "\n"


class HybridNavParallelEnv(ParallelEnv):
    """The hybridnav world as a PettingZoo ``ParallelEnv`` (see the module docstring)."""

    metadata = {"name": "hybridnav_v0", "render_modes": list(RENDER_MODES), "is_parallelizable": True,
                "render_fps": RENDER_FPS}

    def __init__(self, config: ScenarioConfig, render_mode: str | None = None,
                 render_size: int = DEFAULT_SIZE) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise HybridnavError(f"render_mode must be None or one of {', '.join(map(repr, RENDER_MODES))}, "
                                 f"got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.render_size = check_size(render_size)
        self._renderer: FrameRenderer | None = None
        # Each cycle's positions, for the drones' trails (kept only when frames are drawn).
        self._trail: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=TRAIL_CYCLES)
        self.possible_agents = [f"drone_{i}" for i in range(config.n_drones)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        obs_space = spaces.Box(-1.0, 1.0, config.obs_shape, dtype=np.float32)
        act_space = spaces.Discrete(config.n_actions)
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: act_space for a in self.possible_agents}
        self.agents: list[str] = []
        self.world: World = new_world(config, None)
        self._actions = np.zeros((1, config.n_drones), dtype=np.int64)
        self._zeros = np.zeros(config.n_drones, dtype=np.int64)
        self._idx_key: tuple[str, ...] = ()
        self._idx = np.zeros(0, dtype=np.int64)

    # PettingZoo requires the same space object on every call.
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    @property
    def max_cycles(self) -> int:
        return self.config.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        # PettingZoo's parallel_api_test overwrites this attribute.
        self.config = self.config.replace(max_cycles=int(value))
        self.world.config = self.config


    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            self.world = new_world(self.config, int(seed))
        else:
            reset_world(self.world, 0)
        self.agents = list(self.possible_agents)
        self._trail.clear()
        self._note_trail()
        return self._observations_for(self.agents), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):  # type: ignore[override]
        if not self.agents:
            raise HybridnavError("step() called on a finished episode; call reset() first")
        acts = self._actions
        n_actions = self.config.n_actions
        index = self.agent_name_mapping
        for a in self.agents:
            v = actions.get(a)
            if v is None:
                raise HybridnavError(f"no action for live agent {a!r}; every live drone acts each cycle")
            v = int(v)
            if not 0 <= v < n_actions:
                raise HybridnavError(f"action {v} for {a!r} is out of range 0..{n_actions - 1} "
                                     f"({', '.join(ACTION_NAMES[:n_actions])})")
            acts[0, index[a]] = v
        # The agents that were live before the step get an observation (PettingZoo's rule).
        agents = self.agents
        obs_arr, ev = step_observe(self.world, acts, self._live_index(agents))
        self._note_trail()
        any_active, cycle, _, _ = ev[-1]
        all_done = not any_active
        cycle = int(cycle)
        truncated = cycle >= self.config.max_cycles
        rewards, terms, truncs, infos = {}, {}, {}, {}
        any_end = all_done or truncated
        for a in agents:
            reward, reached, hit, alive = ev[index[a]]
            rewards[a] = reward
            term = all_done or not alive
            any_end = any_end or term
            terms[a] = term
            truncs[a] = truncated and not term
            infos[a] = {"reached": int(reached), "hit": hit != 0.0, "cycle": cycle}
            if self.config.task == "cross":
                infos[a]["crossed"] = bool(self.world.crossed[0, index[a]])
        obs = dict(zip(agents, obs_arr))
        if any_end:
            self.agents = [a for a in agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def _live_index(self, agents: list[str]) -> np.ndarray:
        key = tuple(agents)
        if key != self._idx_key:
            # The live set changes a few times per episode; the index array is reused in between.
            self._idx_key = key
            self._idx = np.array([self.agent_name_mapping[a] for a in agents], dtype=np.int64)
        return self._idx

    def _observations_for(self, agents: list[str]) -> dict[str, np.ndarray]:
        obs = observe(self.world, self._zeros[:len(agents)], self._live_index(agents))
        return dict(zip(agents, obs))

    # ----- snapshots ----------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Plain JSON-serialisable state; :meth:`restore` continues exactly from it."""
        return {"format": ENV_SNAPSHOT_FORMAT, "world": self.world.to_dict(), "agents": list(self.agents)}

    def restore(self, data: dict[str, Any]) -> None:
        if not isinstance(data, dict) or data.get("format") != ENV_SNAPSHOT_FORMAT:
            raise HybridnavError(f"not an environment snapshot: expected format {ENV_SNAPSHOT_FORMAT!r}")
        world = World.from_dict(data.get("world"))
        if world.batch != 1:
            raise HybridnavError("an environment snapshot holds exactly one world")
        c = world.config
        if (c.n_drones, c.n_actions, c.obs_shape) != (self.config.n_drones, self.config.n_actions,
                                                       self.config.obs_shape):
            raise HybridnavError(
                f"snapshot of scenario {c.name!r} ({c.n_drones} drones, {c.dims}D) does not fit this "
                f"environment ({self.config.n_drones} drones, {self.config.dims}D)")
        agents = data.get("agents")
        if not isinstance(agents, list) or any(a not in self.possible_agents for a in agents):
            raise HybridnavError(f"snapshot agents must be a list drawn from {self.possible_agents}")
        self.world = world
        self.config = world.config
        self.agents = [a for a in self.possible_agents if a in agents]
        self._trail.clear()
        self._note_trail()

    # ----- rendering ----------------------------------------------------------------------
    def _note_trail(self) -> None:
        if self.render_mode in ("rgb_array", "human"):
            self._trail.append((self.world.pos[0].copy(), self.world.alive[0].copy()))

    def render(self) -> Any:
        """``ansi``: a one-line summary; ``rgb_array``: the frame (H, W, 3) uint8 (see
        :mod:`hybridnav.render`); ``human``: that frame drawn in the terminal (None returned)."""
        if self.render_mode == "ansi":
            return self._render_ansi()
        if self.render_mode in ("rgb_array", "human"):
            frame = self.render_frame()
            if self.render_mode == "rgb_array":
                return frame
            sys.stdout.write(terminal_picture(frame, clear=sys.stdout.isatty()))
            sys.stdout.flush()
        return None

    def render_frame(self) -> np.ndarray:
        """The current state as an RGB frame, whatever the render mode."""
        if self._renderer is None or self._renderer.config != self.config:
            self._renderer = FrameRenderer(self.config, self.render_size)
        trail = trails_of([p for p, _ in self._trail], [a for _, a in self._trail]) if self._trail else None
        return self._renderer.render(picture_of(self.world, trails=trail))

    def _render_ansi(self) -> str:
        w = self.world
        parts = [f"cycle {int(w.cycle[0])}"]
        for n in range(w.n_drones):
            state = "alive" if w.alive[0, n] else "dead"
            parts.append(f"{self.possible_agents[n]}@{tuple(int(v) for v in w.pos[0, n])} {state}")
        parts.append(f"targets reached {int((w.t_state[0] == REACHED).sum())}/{w.t_state.shape[1]}")
        return " | ".join(parts)

    def close(self) -> None:
        pass


def parallel_env(scenario: str | Path | ScenarioConfig = "reach2d", *, render_mode: str | None = None,
                 render_size: int = DEFAULT_SIZE, **overrides: Any) -> HybridNavParallelEnv:
    """The environment of ``scenario`` (a shipped name, a TOML path or a config) with scenario
    fields ``overrides`` (each validated: a :class:`~hybridnav.errors.ConfigError` names a bad one).

    ``render_mode``: None or one of :data:`RENDER_MODES`; ``render_size``: the frame's side in pixels.
    PettingZoo-style module function (``max_cycles_test`` uses it)."""
    return HybridNavParallelEnv(load_scenario(scenario, **overrides), render_mode=render_mode,
                                render_size=render_size)


def env(scenario: str | Path | ScenarioConfig = "reach2d", *, render_mode: str | None = None,
        render_size: int = DEFAULT_SIZE, **overrides: Any) -> AECEnv:
    """The same environment through PettingZoo's AEC API (its conversion of :func:`parallel_env`;
    drones act in turn, a cycle ends after the last live one)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, render_mode=render_mode, render_size=render_size, **overrides))
