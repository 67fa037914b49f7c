"""The wind as one drone sees it: estimated from its own displacements, and a guard that keeps a margin.

The controllers are not told the wind's speed, direction or gusts (``hybridnav/world/wind.py``).
What a drone knows is where its last action was to take it (its cell plus ``move_length`` cells
along the action) and where it is now; the difference is what the wind did to it.  A
:class:`WindEstimate` keeps those differences: their mean (the steady drift, cells per cycle) and,
per axis and side, the largest push seen.

:func:`guarded` checks a controller's decision against it: the cell the move lands on must have
no forbidden cell within the *downwind margin* — per axis and side, one cell more than the
largest push seen there (a steady push and a gust can come in the same cycle), nothing on a side
no push has come from.  Until ``WARMUP`` displacements are seen, the margin is ``move_length``
cells on every side (the wind is not known yet: assume it may move the drone as far as a move does).
A move whose margin holds a forbidden cell is replaced by the
free move with a clear margin that lands nearest the decision's goal, shifted by the estimated
drift (the drift the wind adds next cycle is corrected for); when none is clear, the free move
with the widest clearance, then the fewest forbidden cells in its margin.  The replaced decision
is rule-based (``avoid``) and its reason names the estimate.

A controller keeps an estimate only in a world whose scenario has wind (``config.wind_on``): the
mission's weather is known to be windy, nothing about the wind itself.  Without wind a controller's
decisions and memory are what they were before wind existed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybridnav.agents.base import Decision
from hybridnav.agents.memory import as_float, as_int, as_list, as_point, load_fields
from hybridnav.agents.rules import free_actions
from hybridnav.errors import HybridnavError
from hybridnav.world import World
from hybridnav.world.state import ACTION_DELTAS, ACTION_NAMES

#: displacements seen before the margin follows them (until then: move_length cells on every side)
WARMUP = 8
#: a displacement larger than this many cells along an axis is no wind's (a supervisor moved the drone)
MAX_PUSH = 12


@dataclass
class WindEstimate:
    """One drone's wind estimate (a controller memory part, plain JSON through ``to_dict``)."""

    #: the cell the drone's last action was to land on, and the cycle it was taken in (None / -1: none)
    landing: list[int] | None = None
    at: int = -1
    #: displacements seen, their sum per axis (the mean is the steady drift), pushes that were not zero
    seen: int = 0
    total: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    pushes: int = 0
    #: the largest push seen per axis and side: [+x, -x, +y, -y, +z, -z]
    most: list[int] = field(default_factory=lambda: [0] * 6)

    # ----- what the drone saw -----------------------------------------------------------------
    def observe(self, world: World, b: int, drone: int) -> None:
        """Compare where the last action was to land with where the drone is (the cycle after it)."""
        if self.landing is not None and int(world.cycle[b]) == self.at + 1:
            d = world.pos[b, drone] - np.asarray(self.landing, dtype=np.int64)
            if np.abs(d).max() <= MAX_PUSH:
                self.seen += 1
                for axis, v in enumerate(int(x) for x in d):
                    self.total[axis] += v
                    side = 2 * axis + (0 if v > 0 else 1)
                    self.most[side] = max(self.most[side], abs(v))
                self.pushes += bool(d.any())
        self.landing, self.at = None, -1

    def expect(self, world: World, b: int, drone: int, action: int) -> None:
        """Remember where ``action`` lands, to compare with where the drone is next cycle."""
        D = world.config.dims
        self.landing = [int(v) for v in world.pos[b, drone] + world.config.move_length * ACTION_DELTAS[action, :D]]
        self.at = int(world.cycle[b])

    # ----- what the drone concludes -----------------------------------------------------------
    def drift(self, dims: int) -> np.ndarray:
        """(D,) the mean displacement per cycle (the steady wind, gusts averaged in)."""
        return np.asarray(self.total[:dims]) / max(self.seen, 1)

    def margin(self, dims: int, prior: int = 1) -> np.ndarray:
        """(D, 2) cells to keep clear of forbidden cells on the (+, -) side of each axis of a landing;
        at least ``prior`` on every side until ``WARMUP`` displacements are seen."""
        m = np.array(self.most[: 2 * dims], dtype=np.int64).reshape(dims, 2)
        m = np.where(m > 0, m + 1, 0)
        return np.maximum(m, prior) if self.seen < WARMUP else m

    def describe(self, dims: int, prior: int = 1) -> str:
        """The estimate in words, for a decision's reason."""
        drift = ", ".join(f"{x:+.2f}" for x in self.drift(dims))
        if self.seen < WARMUP:
            return (f"wind not known yet ({self.seen} of {WARMUP} cycles seen, drift so far ({drift})): "
                    f"a margin of {int(self.margin(dims, prior).min())} cells all round")
        return (f"estimated wind drift ({drift}) cells/cycle over {self.seen} cycles, "
                f"downwind margin up to {int(self.margin(dims).max())} cells")

    # ----- JSON -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"landing": None if self.landing is None else list(self.landing), "at": self.at, "seen": self.seen,
                "total": list(self.total), "pushes": self.pushes, "most": list(self.most)}

    @classmethod
    def from_dict(cls, d: Any) -> "WindEstimate":
        v = load_fields("wind", d, {"landing": as_point(), "at": as_int(-1), "seen": as_int(0),
                                    "total": as_list(as_float(), 3), "pushes": as_int(0),
                                    "most": as_list(as_int(0, MAX_PUSH), 6)})
        if len(v["total"]) != 3 or len(v["most"]) != 6 or v["pushes"] > v["seen"]:
            raise HybridnavError("controller memory wind must hold 3 drift sums, 6 pushes and pushes <= seen")
        landing = None if v["landing"] is None else [int(round(x)) for x in v["landing"]]
        if landing is not None and any(round(x) != x for x in v["landing"]):
            raise HybridnavError("controller memory wind.landing must be a cell (whole numbers)")
        return cls(landing=landing, at=v["at"], seen=v["seen"], total=v["total"], pushes=v["pushes"], most=v["most"])


def as_wind(v: Any, where: str) -> WindEstimate | None:
    """Memory converter: an estimate, or null (no wind)."""
    return None if v is None else WindEstimate.from_dict(v)


def save_wind(w: WindEstimate | None) -> dict[str, Any] | None:
    return None if w is None else w.to_dict()


def observed(estimate: WindEstimate | None, world: World, b: int, drone: int) -> WindEstimate | None:
    """The controller's estimate after this cycle's look (a new one in a windy world; None without wind)."""
    if not world.config.wind_on:
        return None
    est = estimate if estimate is not None else WindEstimate()
    est.observe(world, b, drone)
    return est


def forbidden_in_margin(world: World, b: int, cell: np.ndarray, margin: np.ndarray) -> int:
    """Forbidden cells in the box around ``cell`` that ``margin`` spans (outside the map counts)."""
    pad = np.asarray(world.pad)
    lo = cell + pad - margin[:, 1]
    hi = cell + pad + margin[:, 0] + 1
    shape = np.asarray(world.forbidden.shape[1:])
    outside = int(np.prod(hi - lo) - np.prod(np.minimum(hi, shape) - np.maximum(lo, 0)))
    lo, hi = np.maximum(lo, 0), np.minimum(hi, shape)
    index: tuple[Any, ...] = (b, *(slice(int(a), int(z)) for a, z in zip(lo, hi)))
    box = world.forbidden[index]
    return outside + int(box.sum())


def clearance(world: World, b: int, cell: np.ndarray, margin: np.ndarray) -> int:
    """The largest k <= the margin's widest side such that the margin cut to k cells a side holds no
    forbidden cell round ``cell`` (the margin itself clear: its widest side)."""
    widest = int(margin.max())
    for k in range(1, widest + 1):
        if forbidden_in_margin(world, b, cell, np.minimum(margin, k)):
            return k - 1
    return widest


def guarded(estimate: WindEstimate | None, world: World, b: int, drone: int, decision: Decision) -> Decision:
    """``decision``, or a move with a clear downwind margin instead (see the module docstring);
    records where the move taken lands.  Without an estimate (no wind) the decision itself."""
    if estimate is None:
        return decision
    cfg = world.config
    D, L = cfg.dims, cfg.move_length
    pos = world.pos[b, drone]
    margin = estimate.margin(D, L)

    def landing(a: int) -> np.ndarray:
        return pos + L * ACTION_DELTAS[a, :D]

    out = decision
    if forbidden_in_margin(world, b, landing(decision.action), margin):
        free = np.flatnonzero(free_actions(world, b, pos))
        goal = np.asarray(decision.target if decision.target is not None else pos, dtype=np.float64)[:D]
        drift = estimate.drift(D)
        # Clear margins first, nearest the goal; else the widest clearance (a small push is likelier than a
        # large one), then the fewest forbidden cells in the margin.
        ranked = sorted((-clearance(world, b, landing(int(a)), margin), forbidden_in_margin(world, b, landing(int(a)),
                         margin), float(np.linalg.norm(landing(int(a)) + drift - goal)), int(a)) for a in free)
        if ranked and ranked[0][3] != decision.action:
            bad, a = ranked[0][1], ranked[0][3]
            why = (f"wind: {ACTION_NAMES[decision.action]} would land within the downwind margin of a forbidden "
                   f"cell, {ACTION_NAMES[a]} instead{' (the least close)' if bad else ''}; {estimate.describe(D, L)}")
            out = Decision(a, "avoid", decision.target, why)
    estimate.expect(world, b, drone, out.action)
    return out
