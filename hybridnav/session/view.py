"""What a user interface draws: :class:`SessionView`, and the parts of it computed from the state.

A view is a copy taken under the session's lock, so a UI may read it at leisure while the
mission plays on.  Besides the world's arrays it carries the drones' recent trails, the sweep
lanes of a search and, when asked for, the controllers' belief of where unfound targets are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridnav.agents import Controller, Decision
from hybridnav.agents.base import RULE_MODES
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.session.history import Frame
from hybridnav.world import REACHED, World

#: frames of each drone's trail in a :class:`SessionView`
TRAIL_FRAMES = 80
#: modes counted as decided by the learned policy ("DL" in the paper's Table 2)
LEARNED_MODES = ("learned", "local")

#: per drone, the (start, end) cells of each sweep lane
Lanes = list[list[tuple[tuple[float, ...], tuple[float, ...]]]]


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
    lanes: Lanes   # search: per drone, (start, end) of each lane
    #: search, when asked for (:meth:`Session.set_show_belief`): (W, H) expected unfound targets per
    #: cell in the controllers' picture; None when not asked for or none is kept
    belief: np.ndarray | None = None
    #: why there is no belief while one is asked for ("" otherwise)
    belief_note: str = ""
    #: imperfect sensing: (O,) which obstacles the drones have sensed; None when they know the whole map
    sensed: np.ndarray | None = None
    #: cross task: drones that reached the far edge and left the scene (None: a view without it)
    crossed: np.ndarray | None = None

    @property
    def reached(self) -> int:
        return int((self.t_state == REACHED).sum())

    @property
    def hits(self) -> int:
        """Drones that entered a forbidden cell (each hit destroys the drone)."""
        gone = ~self.alive if self.crossed is None else ~self.alive & ~self.crossed
        return int(gone.sum())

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


def world_arrays(world: World) -> dict[str, Any]:
    """Copies of the world's arrays a view holds, by their :class:`SessionView` field names."""
    out: dict[str, Any] = {
        name: getattr(world, name)[0].copy()
        for name in ("pos", "alive", "targets", "t_state", "reached_by", "assigned", "pinned", "waypoint",
                     "waypoint_on", "focus", "focus_valid", "obstacles", "crossed")}
    sensing = world.sensing
    out["sensed"] = sensing.sensed[0].copy() if sensing is not None and sensing.obstacles_sensed else None
    return out


def trails(recent: Sequence[Frame], n_drones: int, dims: int) -> list[np.ndarray]:
    """Each drone's cells in the ``recent`` frames (oldest first) while it was alive, (K, dims) each."""
    return [np.array([f.pos[i] for f in recent if f.alive[i]]).reshape(-1, dims) for i in range(n_drones)]


def belief_of(world: World, controllers: Sequence[Controller], kind: str) -> tuple[np.ndarray | None, str]:
    """The first controller's belief density (W, H) of unfound targets and, where it has none, why."""
    if world.config.task != "search":
        return None, "no belief: targets are known in a reach mission"
    get = getattr(controllers[0], "belief_density", None) if controllers else None
    if not callable(get):
        return None, f"no belief: the {kind} controller plans without one"
    try:
        d = get(world, 0)
    except HybridnavError as e:
        return None, f"no belief: {e}"
    if d is None:
        return None, "no belief: this controller searches this scenario on the prior alone"
    return np.asarray(d, dtype=np.float64).copy(), ""


class SweepLanes:
    """Search: each drone's first-pass sweep as (start, end) cell pairs (the rule engine's plan;
    after a posterior detour, the drone's plan from there).  Reach missions have none.

    The first-pass plan depends on the scenario and the controllers' sweep pattern only
    (``hybridnav.agents.rules.sweep_plans``), so it is computed once per pair and kept.
    """

    def __init__(self) -> None:
        self._cache: dict[tuple[ScenarioConfig, str], Lanes] = {}

    def of(self, cfg: ScenarioConfig, controllers: Sequence[Controller]) -> Lanes:
        if cfg.task != "search":
            return [[] for _ in range(cfg.n_drones)]
        sweep = getattr(controllers[0], "sweep", None) if controllers else None
        pattern = str(getattr(sweep, "pattern", "lanes"))
        cached = self._cache.get((cfg, pattern))
        if cached is None:
            try:
                from hybridnav.agents.rules import sweep_plans
            except ImportError:  # a display aid: without the rule engine there is nothing to show
                return [[] for _ in range(cfg.n_drones)]
            cached = [_as_lanes(cfg, plan) for plan in sweep_plans(cfg, pattern)]
            self._cache[(cfg, pattern)] = cached
        # A posterior detour replaces a drone's plan from where it was chosen: show that one.
        current = getattr(controllers[0], "team_plans", None) if controllers else None
        plans = current() if callable(current) else None
        if plans is None:
            return cached
        return [_as_lanes(cfg, plans[i]) if i < len(plans) else lanes for i, lanes in enumerate(cached)]


def _as_lanes(cfg: ScenarioConfig, plan: Any) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    z = (cfg.depth // 2,) if cfg.dims == 3 else ()
    return [((float(x0), float(y0), *z), (float(x1), float(y1), *z)) for x0, y0, x1, y1 in plan]
