"""The rule engine of the paper (Sections 3.2.1-3.2.2): assignment, stuck detection, avoidance, sweep.

Everything here decides from what one drone may know:

* its own cell and the forbidden cells of its local window (the ``-1`` cells of its observation,
  read here straight from the world's forbidden map around the drone: the same cells, without
  building the whole observation);
* the mission's geofence (``width``, ``height``, ``margin`` of the scenario), so a rule can tell the
  border margin from an obstacle's security zone, and the security-zone radius;
* its assigned target or focus (reach), or the targets it found itself (search);
* its own memory, kept in small classes whose ``to_dict``/``from_dict`` are plain JSON.

It never reads ``world.obstacles`` or another drone's state.

Rules
-----
* **Target assignment** — closest active target, distinct while active targets are at least as
  many as live drones: the world does it (:func:`assign_targets`, re-exported here) because the
  observation and the reward depend on it.
* **Stuck detection** (:class:`StuckDetector`) — ``window`` moves in a row without a new best
  distance to the target ("repeats several movements ... without decreasing the distance").
* **Obstacle avoidance** (:class:`Avoider`) — the blocking obstacle is estimated from the window;
  a fictitious target is placed on a circle around it, at ``angle`` from the drone's bearing on
  that circle, on the side that turns toward the real target.  It is re-placed at every step
  (Figure 8: the check runs at each step), so the drone describes the circle of Figure 7; the
  caller leaves avoidance once a free straight path to the real target exists.
* **Exhaustive search** (:class:`SweepRule`) — vertical lanes ``2 * detect_radius + 1`` apart so
  that every cell is within detection of a lane, split among drones in contiguous blocks balanced
  for the travel from the start corner (Figure 10); the movement priority of Figure 9 (back to the
  lane first, then along it, then around whatever blocks both) with the same avoidance.  The
  hybrid covers the same area in another order: passes picked for the most prior target mass seen
  per cycle (:mod:`hybridnav.agents.coverage`), or the dense core of the prior before the rim
  (:func:`core_first_plans`).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from hybridnav.agents.coverage import Segment, pass_lines, prior_greedy_plans, warm_prior_greedy_plans
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_DELTAS, World, assign_targets, distance

# ----- controller memory from JSON: checked field by field -------------------------------------------
Conv = Callable[[Any, str], Any]


def _bad(where: str, want: str, got: Any) -> HybridnavError:
    return HybridnavError(f"controller memory {where} must be {want}, got {got!r:.60}")


def as_int(lo: int | None = None, hi: int | None = None) -> Conv:
    def conv(v: Any, where: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo) or (hi is not None and v > hi):
            raise _bad(where, f"an integer in [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]",
                       v)
        return int(v)
    return conv


def as_float(lo: float = -math.inf, hi: float = math.inf, *, none_is: float | None = None) -> Conv:
    def conv(v: Any, where: str) -> float:
        if v is None and none_is is not None:
            return none_is
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise _bad(where, f"a finite number in [{lo}, {hi}]", v)
        return float(v)
    return conv


def as_choice(*allowed: Any) -> Conv:
    def conv(v: Any, where: str) -> Any:
        if isinstance(v, bool) and not any(isinstance(a, bool) for a in allowed) or v not in allowed:
            raise _bad(where, "one of " + ", ".join(repr(a) for a in allowed), v)
        return v
    return conv


def as_bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise _bad(where, "true or false", v)
    return v


def as_point(optional: bool = True) -> Conv:
    """A point: a list of 2 or 3 finite numbers (or null when optional)."""
    num = as_float()

    def conv(v: Any, where: str) -> list[float] | None:
        if v is None and optional:
            return None
        if not isinstance(v, list) or not 2 <= len(v) <= 3:
            raise _bad(where, "a list of 2 or 3 numbers" + (" or null" if optional else ""), v)
        return [num(x, where) for x in v]
    return conv


def as_list(item: Conv, max_len: int = 100_000) -> Conv:
    def conv(v: Any, where: str) -> list[Any]:
        if not isinstance(v, list) or len(v) > max_len:
            raise _bad(where, f"a list of at most {max_len} items", v)
        return [item(x, f"{where}[{i}]") for i, x in enumerate(v)]
    return conv


def load_fields(name: str, d: Any, spec: dict[str, Conv]) -> dict[str, Any]:
    """Check a memory dict against ``spec`` (field -> converter): every field, nothing else."""
    if not isinstance(d, dict):
        raise HybridnavError(f"controller memory {name} must be a JSON object, got {type(d).__name__}")
    missing = sorted(set(spec) - set(d))
    unknown = sorted(set(d) - set(spec))
    if missing or unknown:
        raise HybridnavError(f"controller memory {name}: " + "; ".join(
            ([f"missing {', '.join(missing)}"] if missing else []) + ([f"unknown {', '.join(unknown)}"] if unknown
                                                                       else [])))
    return {k: conv(d[k], f"{name}.{k}") for k, conv in spec.items()}


__all__ = [
    "SWEEP_PATTERNS", "Avoider", "StuckDetector", "SweepRule", "assign_targets", "core_first_plans", "resolve_pattern",
    "free_actions", "lane_plan", "lane_xs", "lane_split", "local_obstacle", "move_is_free", "rule_move",
    "segment_is_free", "spiral_offsets", "sweep_plans", "window_forbidden",
]


# ----- what the drone sees around itself ---------------------------------------------------------
def window_forbidden(world: World, b: int, pos: np.ndarray) -> np.ndarray:
    """(S, S) bool: the forbidden cells of the drone's observation window at its altitude.

    ``out[i, j]`` is cell ``(x + i - S/2, y + j - S/2)``, as in :func:`hybridnav.world.observe`.
    """
    cfg = world.config
    h = cfg.obs_size // 2
    p = np.asarray(pos, dtype=np.int64) + np.asarray(world.pad)
    sl: tuple[Any, ...] = (b, slice(p[0] - h, p[0] + h), slice(p[1] - h, p[1] + h))
    if cfg.dims == 3:
        sl = (*sl, int(p[2]))
    return np.asarray(world.forbidden[sl])


def interior_window(cfg: ScenarioConfig, pos: np.ndarray) -> np.ndarray:
    """(S, S) bool: which window cells lie inside the geofence (not the border margin)."""
    h = cfg.obs_size // 2
    xs = np.arange(cfg.obs_size) - h + int(pos[0])
    ys = np.arange(cfg.obs_size) - h + int(pos[1])
    inx = (xs >= cfg.margin) & (xs < cfg.width - cfg.margin)
    iny = (ys >= cfg.margin) & (ys < cfg.height - cfg.margin)
    return inx[:, None] & iny[None, :]


def move_is_free(world: World, b: int, pos: np.ndarray, action: int) -> bool:
    """Whether ``action`` from ``pos`` crosses no forbidden cell (the world's own cell-by-cell check).

    The cells checked are within ``move_length`` of the drone, inside its window.
    """
    cfg = world.config
    delta = ACTION_DELTAS[action, : cfg.dims]
    cells = np.asarray(pos, dtype=np.int64)[None, :] + delta[None, :] * np.arange(1, cfg.move_length + 1)[:, None]
    idx = cells + np.asarray(world.pad)
    return not bool(world.forbidden[(b, *idx.T)].any())


def free_actions(world: World, b: int, pos: np.ndarray, horizontal_only: bool = False) -> np.ndarray:
    """(A,) bool: the actions whose move crosses no forbidden cell."""
    cfg = world.config
    n = 4 if horizontal_only else cfg.n_actions
    return np.array([move_is_free(world, b, pos, a) for a in range(n)], dtype=bool)


def rule_move(world: World, b: int, pos: np.ndarray, point: np.ndarray, forbid: int | None = None,
              horizontal_only: bool = False) -> tuple[int, bool]:
    """The free move that lands closest (Euclidean) to ``point``; ties in action order.

    ``forbid`` (an action, usually the reverse of the last one) is only taken when nothing else is
    free.  Returns ``(action, improved)``: whether the landing is closer to ``point`` than ``pos``.
    When no move at all is free (cannot happen to a drone that got where it is) action 0 is
    returned with ``improved`` False.
    """
    cfg = world.config
    L = cfg.move_length
    D = cfg.dims
    free = free_actions(world, b, pos, horizontal_only)
    p = np.asarray(pos, dtype=np.float64)
    q = np.asarray(point, dtype=np.float64)[:D]
    here = float(np.linalg.norm(q - p))
    best, best_d = -1, math.inf
    for pass_ in (0, 1):
        for a in np.flatnonzero(free):
            if pass_ == 0 and forbid is not None and a == forbid:
                continue
            d = float(np.linalg.norm(q - (p + L * ACTION_DELTAS[a, :D])))
            if d < best_d - 1e-9:
                best, best_d = int(a), d
        if best >= 0:
            break
    if best < 0:
        return 0, False
    return best, best_d < here - 1e-9


def reverse_action(action: int) -> int:
    """The action that undoes ``action`` (forward<->backward, left<->right, up<->down)."""
    return action ^ 1


def segment_is_free(world: World, b: int, pos: np.ndarray, goal: np.ndarray, clearance: int = 1) -> bool:
    """Whether the straight segment drone -> goal is free in the drone's window.

    The part of the segment inside the window is sampled every half cell; a sample fails when a
    forbidden cell lies within ``clearance`` cells (Chebyshev) of it.  Beyond the window nothing
    is known and the path counts as free.
    """
    cfg = world.config
    fw = window_forbidden(world, b, pos)
    if clearance > 0:
        fw = _dilate(fw, clearance)
    h = cfg.obs_size // 2
    p = np.asarray(pos[:2], dtype=np.float64)
    q = np.asarray(goal[:2], dtype=np.float64)
    v = q - p
    length = float(np.abs(v).max())
    if length < 1e-9:
        return not bool(fw[h, h])
    # Stop at the window's edge: samples with |offset| <= h - 1 per axis.
    t_max = min(1.0, (h - 1) / length)
    n = max(2, int(math.ceil(2 * length * t_max)) + 1)
    t = np.linspace(0.0, t_max, n)
    pts = np.rint(v[None, :] * t[:, None]).astype(np.int64) + h
    pts = pts[(pts >= 0).all(axis=1) & (pts < cfg.obs_size).all(axis=1)]
    # The drone's own cell is free; a clearance ring around it must not make the check fail at once.
    pts = pts[np.abs(pts - h).max(axis=1) > clearance]
    return not bool(fw[pts[:, 0], pts[:, 1]].any())


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """Chebyshev dilation of a 2D bool mask by ``r`` cells (separable max filter)."""
    out = mask.copy()
    for axis in (0, 1):
        acc = out.copy()
        for s in range(1, r + 1):
            fwd = np.zeros_like(out)
            bwd = np.zeros_like(out)
            if axis == 0:
                fwd[s:] = out[:-s]
                bwd[:-s] = out[s:]
            else:
                fwd[:, s:] = out[:, :-s]
                bwd[:, :-s] = out[:, s:]
            acc |= fwd | bwd
        out = acc
    return out


def _components(mask: np.ndarray) -> np.ndarray:
    """4-connected component labels of a small 2D bool mask (0 = background, 1.. = components)."""
    labels = np.zeros(mask.shape, dtype=np.int32)
    nxt = 0
    H, W = mask.shape
    for i, j in zip(*np.nonzero(mask)):
        if labels[i, j]:
            continue
        nxt += 1
        labels[i, j] = nxt
        queue = deque([(int(i), int(j))])
        while queue:
            a, c = queue.popleft()
            for da, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                u, w = a + da, c + dc
                if 0 <= u < H and 0 <= w < W and mask[u, w] and not labels[u, w]:
                    labels[u, w] = nxt
                    queue.append((u, w))
    return labels


def local_obstacle(world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
    """Estimated centre (x, y) of the obstacle that blocks the way to ``goal``, from the window only.

    Obstacle cells are the forbidden window cells inside the geofence (the border margin is a
    known wall, not an obstacle to go around).  The blocking one is the connected group of them
    that the straight segment to the goal meets first, else the group nearest the drone.  Its
    centre is put one security radius beyond the group's nearest cell, in the direction of the
    group's visible centroid: exact for a lone disc seen from outside, and for merged zones a point
    behind the visible boundary that makes the circle follow it.  ``None`` when no obstacle is in view.
    """
    cfg = world.config
    h = cfg.obs_size // 2
    obst = window_forbidden(world, b, pos) & interior_window(cfg, pos)
    if not obst.any():
        return None
    labels = _components(obst)
    p = np.asarray(pos[:2], dtype=np.float64)
    v = np.asarray(goal[:2], dtype=np.float64) - p
    length = float(np.abs(v).max())
    chosen = 0
    if length > 1e-9:
        t = np.linspace(0.0, min(1.0, (h - 1) / length), 4 * h)
        pts = np.rint(v[None, :] * t[:, None]).astype(np.int64) + h
        for i, j in pts:
            if 0 <= i < cfg.obs_size and 0 <= j < cfg.obs_size and labels[i, j]:
                chosen = int(labels[i, j])
                break
    cells = np.argwhere(labels > 0)
    d2 = ((cells - h) ** 2).sum(axis=1)
    if not chosen:
        chosen = int(labels[tuple(cells[int(np.argmin(d2))])])
    mine = labels[cells[:, 0], cells[:, 1]] == chosen
    comp = cells[mine].astype(np.float64) - h                     # offsets from the drone
    gap = float(np.sqrt(d2[mine].min()))
    centroid = comp.mean(axis=0)
    norm = float(np.linalg.norm(centroid))
    u = centroid / norm if norm > 1e-9 else comp[int(np.argmin(d2[mine]))] / max(gap, 1e-9)
    return p + u * (gap + cfg.obstacle_radius)


# ----- stuck detection ------------------------------------------------------------------------------
@dataclass
class StuckDetector:
    """``window`` moves in a row without a new best distance to the same target means stuck.

    ``key`` identifies the target (its cell); a new key restarts the count.
    """

    window: int = 4
    key: list[float] | None = None
    best: float = math.inf
    since_best: int = 0

    def update(self, key: list[float], dist: float) -> bool:
        """Record the distance before this move; True when the drone is stuck."""
        if self.key != key:
            self.key, self.best, self.since_best = list(key), dist, 0
            return False
        if dist < self.best - 1e-9:
            self.best, self.since_best = dist, 0
            return False
        self.since_best += 1
        return self.since_best >= self.window

    def clear(self) -> None:
        self.key, self.best, self.since_best = None, math.inf, 0

    def to_dict(self) -> dict[str, Any]:
        return {"window": self.window, "key": self.key, "best": _jf(self.best), "since_best": self.since_best}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "StuckDetector":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written."""
        return cls(**load_fields("stuck", d, {"window": as_int(1, 10_000), "key": as_point(),
                                               "best": as_float(0.0, none_is=math.inf),
                                               "since_best": as_int(0)}))


def _jf(x: float) -> float | None:
    """JSON has no infinity: store it as null."""
    return None if math.isinf(x) else float(x)


# ----- obstacle avoidance by fictitious targets ------------------------------------------------------
@dataclass
class Avoider:
    """Going around the blocking obstacle through fictitious targets on a circle (Figures 7-8).

    Memory (all JSON): whether avoidance is on, the side (+1 counter-clockwise, -1 clockwise), the
    distance to the real goal when it started (the caller's progress test), the steps taken, the
    angle gone round the obstacle (and the best so far, and the moves since it last grew: a
    drone that does not get round, blocked by the margin or another obstacle, turns back the
    other way), how many moves in a row failed to get nearer the fictitious target, the side
    flips, and the last centre and side (an obstacle met again is gone around the same way, so
    the drone does not swing back and forth).
    """

    angle: float = math.radians(45.0)
    patience: int = 3
    stall_limit: int = 8
    max_steps: int = 120
    active: bool = False
    side: int = 1
    entry_dist: float = 0.0
    steps: int = 0
    failed: int = 0
    flips: int = 0
    turned: float = 0.0
    best_turn: float = 0.0
    stall: int = 0
    prev: list[float] | None = None
    centre: list[float] | None = None
    fict: list[float] | None = None
    last_centre: list[float] | None = None
    last_side: int = 0
    last_action: int = -1

    def start(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray, dist: float,
              side: int | None = None) -> None:
        """Switch avoidance on toward ``goal``; ``side`` forces the way round (else: toward the goal).

        A side whose first fictitious target lies outside the geofence or in a forbidden cell is
        not taken when the other side's is free.
        """
        cfg = world.config
        self.active, self.entry_dist, self.steps, self.failed, self.flips = True, float(dist), 0, 0, 0
        self.turned, self.best_turn, self.stall, self.prev = 0.0, 0.0, 0, None
        self.last_action = -1
        c = local_obstacle(world, b, pos, goal)
        self.centre = None if c is None else [float(v) for v in c]
        if side is not None:
            self.side = 1 if side >= 0 else -1
        elif c is not None and self.last_centre is not None and self.last_side and \
                float(np.hypot(*(c - np.asarray(self.last_centre)))) < 2 * cfg.obstacle_radius:
            self.side = self.last_side
        elif c is not None:
            self.side = _turn_side(world, b, pos, goal, c)
        else:
            self.side = 1
        if c is not None:
            ok = {s: self._feasible(world, b, pos, c, s) for s in (1, -1)}
            if not ok[self.side] and ok[-self.side]:
                self.side = -self.side

    def _fictitious(self, cfg: ScenarioConfig, pos: np.ndarray, c: np.ndarray, side: int) -> np.ndarray:
        """The fictitious target ``angle`` further round the circle through the drone (D,)."""
        p = np.asarray(pos, dtype=np.float64)
        rel = p[:2] - c
        radius = max(float(np.hypot(*rel)), cfg.obstacle_radius + cfg.move_length + 1.0)
        theta = math.atan2(rel[1], rel[0]) + side * self.angle
        target = p.copy()
        target[0] = c[0] + radius * math.cos(theta)
        target[1] = c[1] + radius * math.sin(theta)
        return target

    def _feasible(self, world: World, b: int, pos: np.ndarray, c: np.ndarray, side: int) -> bool:
        cfg = world.config
        t = self._fictitious(cfg, pos, c, side)
        inside = cfg.margin <= t[0] < cfg.width - cfg.margin and cfg.margin <= t[1] < cfg.height - cfg.margin
        return bool(inside) and not world.is_forbidden(b, np.rint(t).astype(np.int64))

    def stop(self) -> None:
        if self.centre is not None:
            self.last_centre, self.last_side = list(self.centre), self.side
        self.active, self.fict, self.steps, self.failed, self.prev = False, None, 0, 0, None

    def step(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> tuple[int, np.ndarray, str]:
        """One avoidance move: (action, fictitious target (D,), reason).

        The obstacle is re-estimated from the current window; the fictitious target sits on the
        circle through the drone (at least ``obstacle_radius + move_length + 1`` from the centre,
        so the chord to it clears the zone) ``angle`` further round on the chosen side.
        """
        cfg = world.config
        D = cfg.dims
        self.steps += 1
        p = np.asarray(pos, dtype=np.float64)
        c = local_obstacle(world, b, pos, goal)
        note = ""
        if c is not None and self.prev is not None:
            # Angle gone round the obstacle since the last move, in the chosen direction.
            a0 = math.atan2(self.prev[1] - c[1], self.prev[0] - c[0])
            a1 = math.atan2(p[1] - c[1], p[0] - c[0])
            self.turned += self.side * ((a1 - a0 + math.pi) % (2 * math.pi) - math.pi)
            if self.turned > self.best_turn + 1e-6:
                self.best_turn, self.stall = self.turned, 0
            else:
                self.stall += 1
        self.prev = [float(v) for v in p[:2]]
        if c is not None and (self.stall >= self.stall_limit or self.failed >= self.patience):
            # This side is blocked (the margin, another obstacle): go round the other way.
            self.side, self.failed, self.flips = -self.side, 0, self.flips + 1
            self.turned, self.best_turn, self.stall = 0.0, 0.0, 0
            note = "; side blocked, turning back"
        if c is None:
            # Nothing in view: the fictitious target is the goal itself.
            target = np.asarray(goal, dtype=np.float64)[:D].copy()
            self.centre = None
            reason = "no obstacle in view: straight to the goal"
        else:
            self.centre = [float(v) for v in c]
            target = self._fictitious(cfg, pos, c, self.side)
            reason = (f"round obstacle near ({c[0]:.0f}, {c[1]:.0f}) "
                      f"{'counter-clockwise' if self.side > 0 else 'clockwise'}")
        forbid = reverse_action(self.last_action) if self.last_action >= 0 and not note else None
        action, improved = rule_move(world, b, pos, target, forbid=forbid, horizontal_only=True)
        self.failed = 0 if improved else self.failed + 1
        self.last_action = action
        self.fict = [float(v) for v in target]
        return action, target, reason + note

    def exhausted(self) -> bool:
        """Gone round too long or turned back too often: the caller should give up for a while."""
        return self.steps >= self.max_steps or self.flips > 2

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Avoider":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written."""
        return cls(**load_fields("avoider", d, {
            "angle": as_float(1e-6, math.pi), "patience": as_int(1, 10_000), "stall_limit": as_int(1, 10_000),
            "max_steps": as_int(1, 1_000_000), "active": as_bool, "side": as_choice(1, -1),
            "entry_dist": as_float(0.0), "steps": as_int(0), "failed": as_int(0), "flips": as_int(0),
            "turned": as_float(), "best_turn": as_float(), "stall": as_int(0), "prev": as_point(),
            "centre": as_point(), "fict": as_point(), "last_centre": as_point(), "last_side": as_choice(1, 0, -1),
            "last_action": as_int(-1, 5)}))


def _turn_side(world: World, b: int, pos: np.ndarray, goal: np.ndarray, centre: np.ndarray) -> int:
    """+1 (counter-clockwise) or -1: the way round the obstacle that turns toward the goal.

    When the goal is (nearly) straight behind the obstacle, the side with more free cells in view.
    """
    p = np.asarray(pos[:2], dtype=np.float64) - centre
    g = np.asarray(goal[:2], dtype=np.float64) - centre
    diff = math.atan2(g[1], g[0]) - math.atan2(p[1], p[0])
    diff = (diff + math.pi) % (2 * math.pi) - math.pi
    if abs(diff) < math.pi - 0.35:
        return 1 if diff > 0 else -1
    cfg = world.config
    h = cfg.obs_size // 2
    free = ~window_forbidden(world, b, pos) & interior_window(cfg, pos)
    offs = np.argwhere(free) - h
    # Sign of the cross product (centre - drone) x (cell - drone): > 0 on the counter-clockwise side.
    to_c = -p
    cross = to_c[0] * offs[:, 1] - to_c[1] * offs[:, 0]
    # Going counter-clockwise round the centre moves the drone to the right of the drone->centre line.
    return 1 if (cross < 0).sum() >= (cross > 0).sum() else -1


# ----- exhaustive search: vertical lanes ------------------------------------------------------------
def lane_xs(cfg: ScenarioConfig) -> list[int]:
    """x of every lane: ``2 * detect_radius + 1`` apart, so each interior column is within detection."""
    return pass_lines(cfg.margin, cfg.width - cfg.margin - 1, cfg.detect_radius)


def lane_ends(cfg: ScenarioConfig) -> tuple[int, int]:
    """(y_low, y_high): lane ends, ``detect_radius`` inside the geofence so its edge rows are seen."""
    lo, hi = cfg.margin, cfg.height - cfg.margin
    y_lo = min(lo + cfg.detect_radius, (lo + hi - 1) // 2)
    y_hi = max(hi - 1 - cfg.detect_radius, y_lo)
    return y_lo, y_hi


def lane_split(cfg: ScenarioConfig) -> list[list[int]]:
    """Lanes (indices into :func:`lane_xs`) of each drone: contiguous blocks, left to right.

    The blocks balance each drone's work: its lanes, plus the flight from the start corner
    (x = margin, all drones start there) to its first lane.  The plan depends only on the
    scenario, so every drone computes the same split without talking to the others.
    """
    xs = lane_xs(cfg)
    y_lo, y_hi = lane_ends(cfg)
    lane_cost = (y_hi - y_lo) + (2 * cfg.detect_radius + 1)
    n = len(xs)
    N = cfg.n_drones

    def fits(limit: float) -> list[list[int]] | None:
        blocks, k = [], 0
        for _ in range(N):
            start = k
            while k < n and (xs[start] - cfg.margin) + (k - start + 1) * lane_cost <= limit:
                k += 1
            blocks.append(list(range(start, k)))
        return blocks if k == n else None

    lo, hi = 0.0, float((cfg.width + n * lane_cost) * 2)
    best = fits(hi)
    for _ in range(60):
        mid = (lo + hi) / 2
        got = fits(mid)
        if got is not None:
            best, hi = got, mid
        else:
            lo = mid
    assert best is not None
    return best


def spiral_offsets(step: int, rings: int) -> list[tuple[int, int]]:
    """Square rings of waypoints around a point, ``step`` apart, ring by ring outward (ring 1 first).

    Ring k is the square of half-side ``k * step``, walked counter-clockwise from its lower-left
    corner in ``step`` increments (8k points).
    """
    out: list[tuple[int, int]] = [(0, 0)]
    for k in range(1, rings + 1):
        a = k * step
        pts = []
        for i in range(2 * k):
            pts.append((-a + i * step, -a))
        for i in range(2 * k):
            pts.append((a, -a + i * step))
        for i in range(2 * k):
            pts.append((a - i * step, a))
        for i in range(2 * k):
            pts.append((-a, a - i * step))
        out.extend(pts)
    return out


# ----- sweep plans: straight passes (segments) each drone flies in order ------------------------------

#: how a sweep orders its passes: the paper's lanes; the dense core of the target prior first;
#: passes picked one by one for the most target mass seen per cycle (``prior-greedy``,
#: :mod:`hybridnav.agents.coverage`; the plan tuned offline where one is shipped for the scenario's
#: plan fields, ``checkpoints/plans/``); or "auto" (prior-greedy for static targets, lanes for
#: fleeing ones: see :func:`resolve_pattern`)
SWEEP_PATTERNS = ("lanes", "core-first", "prior-greedy", "auto")


def resolve_pattern(cfg: ScenarioConfig, pattern: str) -> str:
    """``"auto"`` made concrete for a scenario.

    Targets that flee once detected leave the prior's dense core and escape over the rim before a
    core-first sweep gets there (``search2d-moving-groups-4``, 200 episodes: 58.5% of the targets
    found against 68.5% with the lanes), so they get the lanes.
    """
    if pattern != "auto":
        return pattern
    return "lanes" if cfg.target_motion == "flee" else "prior-greedy"


def ordered_plans(cfg: ScenarioConfig, pattern: str) -> list[list[Segment]] | None:
    """Every drone's passes for a pattern other than the lanes; ``None`` for the lanes.

    A pattern that does not apply to the scenario falls back: ``prior-greedy`` to ``core-first``
    (3D, random starts, moves of several cells), ``core-first`` to the lanes (a world too small
    for a core).
    """
    concrete = resolve_pattern(cfg, pattern)
    if concrete == "prior-greedy":
        plans = prior_greedy_plans(cfg)
        if plans is not None:
            return plans
        concrete = "core-first"
    if concrete == "core-first":
        return core_first_plans(cfg)
    return None


def lane_segment(cfg: ScenarioConfig, k: int, direction: int) -> Segment:
    """Lane ``k`` of :func:`lane_xs`, flown up (``direction`` 1) or down (-1)."""
    x = lane_xs(cfg)[k]
    y_lo, y_hi = lane_ends(cfg)
    return [x, y_lo, x, y_hi] if direction > 0 else [x, y_hi, x, y_lo]


def lane_plan(cfg: ScenarioConfig, lanes: list[int], direction: int) -> list[Segment]:
    """The lanes ``lanes`` in order, alternating direction (a boustrophedon), the first one ``direction``."""
    out = []
    for k in lanes:
        out.append(lane_segment(cfg, k, direction))
        direction = -direction
    return out


def _loop_point(corners: list[tuple[int, int]], t: float) -> tuple[int, int]:
    """The point at arc length ``t`` along the closed polyline ``corners``."""
    n = len(corners)
    for i in range(n):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % n]
        seg = abs(bx - ax) + abs(by - ay)
        if t <= seg:
            f = t / seg if seg else 0.0
            return int(round(ax + (bx - ax) * f)), int(round(ay + (by - ay) * f))
        t -= seg
    return corners[0]


def _loop_arc(corners: list[tuple[int, int]], t0: float, length: float) -> list[Segment]:
    """The passes along the closed polyline ``corners`` from arc length ``t0``, ``length`` long."""
    n = len(corners)
    cum = [0.0]
    for i in range(n):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % n]
        cum.append(cum[-1] + abs(bx - ax) + abs(by - ay))
    P = cum[-1]
    if P == 0 or length <= 0:
        return []
    pts = [_loop_point(corners, t0)]
    # The corners passed on the way (twice round covers a start late in the loop), then the end.
    for k in range(1, 2 * n + 1):
        c = cum[k % n] + P * (k // n)
        if t0 < c < t0 + length:
            pts.append(corners[k % n])
    pts.append(_loop_point(corners, (t0 + length) % P))
    return [[a[0], a[1], b[0], b[1]] for a, b in zip(pts, pts[1:]) if a != b]


def _loop_param(corners: list[tuple[int, int]], p: tuple[int, int]) -> float:
    """Arc length of the point of the closed polyline nearest to ``p`` (first such, from corner 0)."""
    best, best_t, t = math.inf, 0.0, 0.0
    n = len(corners)
    for i in range(n):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % n]
        seg = abs(bx - ax) + abs(by - ay)
        # Axis-aligned: clamp p onto the segment.
        qx = min(max(p[0], min(ax, bx)), max(ax, bx))
        qy = min(max(p[1], min(ay, by)), max(ay, by))
        d = abs(qx - p[0]) + abs(qy - p[1])
        if d < best:
            best, best_t = d, t + abs(qx - ax) + abs(qy - ay)
        t += seg
    return best_t


def core_first_plans(cfg: ScenarioConfig) -> list[list[Segment]] | None:
    """Each drone's first pass when the dense core of the target prior is swept before the rim.

    A search group's zone is a square of side ``group_frac`` placed uniformly inside the
    geofence, so a target's density along each axis is a trapezoid: flat in the middle and
    falling linearly toward the geofence (in the paper's world, zones of 40 cells: the outermost
    band of ``2 * detect_radius + 1`` = 11 cells has 15% of the middle's density on average).
    The plan sweeps the core (everything but that outer band) with vertical lanes, split among
    the drones in contiguous blocks, each block flown from its end nearest the world's centre
    column outward; then the rim as one closed loop of passes cut in as many equal arcs as there
    are drones, placed so that the longest flight from a block's end to its drone's arc is
    shortest.  It covers every cell inside the geofence, like the lanes.

    ``None`` when the world is too small for a core (the lanes are used then).  The plan depends
    on the scenario only, so every drone computes the same one.
    """
    r = cfg.detect_radius
    s = 2 * r + 1
    x_lo, x_hi = cfg.margin, cfg.width - cfg.margin - 1
    y_lo, y_hi = cfg.margin, cfg.height - cfg.margin - 1
    cx_lo, cx_hi, cy_lo, cy_hi = x_lo + s, x_hi - s, y_lo + s, y_hi - s
    N = cfg.n_drones
    if cx_hi - cx_lo + 1 < s * N or cy_hi - cy_lo + 1 < s:
        return None
    xs = pass_lines(cx_lo, cx_hi, r)
    ys = pass_lines(cy_lo, cy_hi, r)
    ya, yb = ys[0], ys[-1]
    n = len(xs)
    sizes = [n // N + (1 if k < n % N else 0) for k in range(N)]
    centre = (x_lo + x_hi) / 2
    plans: list[list[Segment]] = []
    ends: list[tuple[int, int]] = []
    k0 = 0
    for size in sizes:
        block = xs[k0: k0 + size]
        k0 += size
        if block and abs(block[-1] - centre) < abs(block[0] - centre):
            block = block[::-1]
        segs, up = [], True
        for x in block:
            segs.append([x, ya, x, yb] if up else [x, yb, x, ya])
            up = not up
        plans.append(segs)
        ends.append((segs[-1][2], segs[-1][3]) if segs else (x_lo, y_lo))
    # The rim: one loop of passes detect_radius inside the geofence, counter-clockwise.
    fx0, fx1 = x_lo + r, max(x_hi - r, x_lo + r)
    fy0, fy1 = y_lo + r, max(y_hi - r, y_lo + r)
    corners = [(fx0, fy0), (fx1, fy0), (fx1, fy1), (fx0, fy1)]
    P = 2.0 * ((fx1 - fx0) + (fy1 - fy0))
    cuts = [_loop_param(corners, e) for e in ends]
    best: list[list[Segment]] = []
    best_cost = (math.inf, math.inf)
    for rotation in (1, -1):
        # Clockwise is the counter-clockwise loop walked backwards: mirror the arc lengths.
        loop = corners if rotation > 0 else [corners[0], *corners[:0:-1]]
        cut = [c if rotation > 0 else (P - c) % P for c in cuts]
        for first in range(N):
            # N equal arcs from drone `first`'s cut; the drones take them in their order round the loop.
            seq = sorted(range(N), key=lambda i: ((cut[i] - cut[first]) % P, i))
            arcs: list[list[Segment]] = [[] for _ in range(N)]
            travel = []
            for j, i in enumerate(seq):
                arc = _loop_arc(loop, cut[first] + j * P / N, P / N)
                if arc:
                    # Flown from whichever end is nearer to where the drone finished its block.
                    d0 = abs(arc[0][0] - ends[i][0]) + abs(arc[0][1] - ends[i][1])
                    d1 = abs(arc[-1][2] - ends[i][0]) + abs(arc[-1][3] - ends[i][1])
                    if d1 < d0:
                        arc = [[x1, y1, x0, y0] for x0, y0, x1, y1 in reversed(arc)]
                    travel.append(min(d0, d1))
                arcs[i] = arc
            cost = (max(travel, default=0.0), sum(travel))
            if cost < best_cost:
                best, best_cost = arcs, cost
    return [plan + arc for plan, arc in zip(plans, best)]


def warm_sweep_plans(cfg: ScenarioConfig, pattern: str) -> threading.Thread | None:
    """Start building the sweep's plan in the background where it takes long (``prior-greedy``:
    about a second on the paper's world); the thread, or ``None`` where there is nothing to build."""
    if cfg.task != "search" or resolve_pattern(cfg, pattern) != "prior-greedy":
        return None
    return warm_prior_greedy_plans(cfg)


def sweep_plans(cfg: ScenarioConfig, pattern: str = "lanes") -> list[list[Segment]]:
    """Every drone's first pass of the sweep ``pattern`` (see :data:`SWEEP_PATTERNS`).

    Lanes are shown flown up first; a drone flies its first lane from the end nearer to it.
    """
    if pattern not in SWEEP_PATTERNS:
        raise HybridnavError(f"sweep pattern must be one of {', '.join(SWEEP_PATTERNS)}, got {pattern!r}")
    plans = ordered_plans(cfg, pattern)
    if plans is not None:
        return plans
    split = lane_split(cfg)
    return [lane_plan(cfg, split[d] if d < len(split) else [], 1) for d in range(cfg.n_drones)]


def _nearer_end(cfg: ScenarioConfig, pos: np.ndarray) -> int:
    """1 when the lanes' lower end is the nearer to ``pos`` (fly up first), else -1."""
    y_lo, y_hi = lane_ends(cfg)
    return 1 if abs(int(pos[1]) - y_lo) <= abs(int(pos[1]) - y_hi) else -1


def _axis(seg: Segment) -> int:
    """0 for a pass along x, 1 along y (a point counts as along y)."""
    return 0 if seg[1] == seg[3] and seg[0] != seg[2] else 1


def _heading(seg: Segment) -> int:
    """+1 or -1: the sign of the pass along its axis (a point: +1)."""
    a = _axis(seg)
    d = seg[2 + a] - seg[a]
    return 1 if d >= 0 else -1


def _band(seg: Segment, r: int, upto: int | None = None) -> tuple[int, int, int, int]:
    """(x0, x1, y0, y1) inclusive: the cells within ``r`` of the pass (of its part up to ``upto``)."""
    a = _axis(seg)
    p0, p1 = [seg[0], seg[1]], [seg[2], seg[3]]
    if upto is not None:
        p1[a] = upto
    return (min(p0[0], p1[0]) - r, max(p0[0], p1[0]) + r, min(p0[1], p1[1]) - r, max(p0[1], p1[1]) + r)


#: detours round obstacles allowed on one leg of the sweep before the leg is given up
MAX_DETOURS = 8


@dataclass
class SweepRule:
    """One drone's exhaustive search: its passes in order, then every lane again (a second pass).

    ``pattern`` orders the first pass (:data:`SWEEP_PATTERNS`): ``"lanes"`` is the paper's
    (vertical lanes, contiguous blocks, :func:`lane_split`); ``"core-first"`` sweeps the dense
    middle of the target prior before the rim (:func:`core_first_plans`); ``"prior-greedy"``
    flies the passes :func:`hybridnav.agents.coverage.prior_greedy_plans` picks by the prior.

    Memory (JSON): the plan (passes ``[x0, y0, x1, y1]``), the position in it, the leg
    (``"to_lane"`` flying to the start of a pass, ``"lane"`` along it, ``"resume"`` back to where
    the pass was left), the farthest coordinate reached along the pass (where a local search left
    it) and the avoidance state.  The goal of every leg is a point; the moves toward it follow
    Figure 9's priority: first onto the pass's line, then along it, and when both are blocked,
    round the obstacle (:class:`Avoider`) until a free straight path to the goal exists again.
    """

    pattern: str = "lanes"
    plan: list[Segment] = field(default_factory=list)
    cursor: int = 0
    leg: str = "to_lane"
    reach: int | None = None
    started: bool = False
    avoider: Avoider = field(default_factory=Avoider)
    legs_done: int = 0
    detours: int = 0

    # -- the plan --------------------------------------------------------------------------
    def _begin(self, cfg: ScenarioConfig, drone: int, pos: np.ndarray) -> None:
        self.cursor, self.leg, self.started, self.reach = 0, "to_lane", True, None
        plans = ordered_plans(cfg, self.pattern)
        if plans is not None:
            self.plan = [list(s) for s in plans[drone]] if drone < len(plans) else []
        else:
            split = lane_split(cfg)
            own = split[drone] if drone < len(split) else []
            # Start with the lane end nearest to the drone (corner starts: the bottom).
            self.plan = lane_plan(cfg, list(own), _nearer_end(cfg, pos))
        if not self.plan:
            self._second_pass(cfg, pos)

    def _second_pass(self, cfg: ScenarioConfig, pos: np.ndarray) -> None:
        """All lanes again, from the end of the area nearer the drone (targets missed, drones lost)."""
        xs = lane_xs(cfg)
        order = list(range(len(xs)))
        if abs(xs[-1] - int(pos[0])) < abs(xs[0] - int(pos[0])):
            order.reverse()
        last = self.plan[-1] if self.plan else None
        direction = -_heading(last) if last is not None and _axis(last) == 1 else _nearer_end(cfg, pos)
        self.plan.extend(lane_plan(cfg, order, direction))

    def segment(self) -> Segment:
        return self.plan[self.cursor]

    def goal(self, cfg: ScenarioConfig, pos: np.ndarray) -> np.ndarray:
        """(D,) the current leg's goal cell, on the drone's lattice (moves of L cells keep x, y mod L)."""
        seg = self.segment()
        a = _axis(seg)
        if self.leg == "to_lane":
            x, y = seg[0], seg[1]
        else:
            x, y = seg[2], seg[3]
            if self.leg == "resume" and self.reach is not None:
                x, y = (self.reach, y) if a == 0 else (x, self.reach)
        g = np.array(pos, dtype=np.int64).copy()
        g[0], g[1] = _snap(x, int(pos[0]), cfg), _snap(y, int(pos[1]), cfg)
        return g

    def _next_leg(self, cfg: ScenarioConfig, pos: np.ndarray) -> None:
        self.legs_done += 1
        self.detours = 0
        if self.leg in ("to_lane", "resume"):
            self.leg = "lane"
            return
        # A pass is done: on to the next one.
        self.cursor += 1
        self.reach = None
        if self.cursor >= len(self.plan):
            self._second_pass(cfg, pos)
        self.leg = "to_lane"

    def _give_up_leg(self, cfg: ScenarioConfig, pos: np.ndarray) -> None:
        """The current leg cannot be flown from here.  Along a pass, only the blocked part is
        skipped: the pass starts again one window (``obs_size``) beyond the farthest point reached,
        and the drone flies round to there, so the rest of the pass is still seen (a long pass cut
        by a cluster of zones lost all of its far side before).  A shorter rest, a pass the drone
        never got onto, or any other leg, is given up."""
        seg = self.segment()
        # Only once the drone has flown part of the pass on its line: one stuck in a pocket short of
        # the pass (it never got onto the line) drops the pass, as before, and heads elsewhere.
        if self.leg in ("lane", "resume") and self.reach is not None:
            ax, head = _axis(seg), _heading(seg)
            # The farthest of the drone, the farthest point reached and the pass's start: each cut
            # moves the start on, so a drone that cannot get anywhere near the pass ends it.
            along = [int(pos[ax]), int(seg[ax]), self.reach]
            here = max(along) if head > 0 else min(along)
            start = here + head * cfg.obs_size
            if (seg[2 + ax] - start) * head > 0:
                rest = list(seg)
                rest[ax] = start
                self.plan[self.cursor] = rest
                self.leg, self.reach, self.detours = "to_lane", None, 0
                self.legs_done += 1
                return
        self._next_leg(cfg, pos)

    def swept(self, cfg: ScenarioConfig, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether this drone's own sweep has already seen every cell of the box [lo, hi] (x, y).

        Seen: the band of ``detect_radius`` round each pass it finished, and round the current
        pass between its start and the farthest point reached.  (Detours leave the band seen too,
        as the coverage tests check; the other drones' progress is not known.)
        """
        if not self.started:
            return False
        r = cfg.detect_radius
        x0, x1, y0, y1 = int(lo[0]), int(hi[0]), int(lo[1]), int(hi[1])
        if x1 < x0 or y1 < y0:
            return True
        seen = np.zeros((x1 - x0 + 1, y1 - y0 + 1), dtype=bool)
        bands = [_band(s, r) for s in self.plan[: self.cursor]]
        if self.cursor < len(self.plan) and self.leg in ("lane", "resume") and self.reach is not None:
            bands.append(_band(self.segment(), r, upto=self.reach))
        for bx0, bx1, by0, by1 in bands:
            if bx1 < x0 or bx0 > x1 or by1 < y0 or by0 > y1:
                continue
            seen[max(bx0 - x0, 0): bx1 - x0 + 1, max(by0 - y0, 0): by1 - y0 + 1] = True
        return bool(seen.all())

    def replace_plan(self, plan: list[Segment]) -> None:
        """Fly ``plan`` from here on (a detour and the rest of the sweep, see
        :mod:`hybridnav.agents.posterior`); the lanes' second pass still follows it."""
        self.plan = [list(map(int, s)) for s in plan]
        self.cursor, self.leg, self.reach, self.started, self.detours = 0, "to_lane", None, True, 0
        if not self.plan:
            raise HybridnavError("a sweep plan needs at least one pass")
        self.avoider.stop()

    def resume(self) -> None:
        """After a local search: fly back to where the pass was left, then go on along it."""
        if self.leg == "lane":
            self.leg = "resume"
        self.avoider.stop()

    # -- one move ---------------------------------------------------------------------------
    def decide(self, world: World, drone: int, b: int) -> tuple[int, str]:
        """(action, reason) of the sweep for drone ``drone`` of world ``b``."""
        cfg = world.config
        pos = world.pos[b, drone]
        if not self.started:
            self._begin(cfg, drone, pos)
        seg = self.segment()
        if not (0 <= min(seg[0], seg[2]) and max(seg[0], seg[2]) < cfg.width
                and 0 <= min(seg[1], seg[3]) and max(seg[1], seg[3]) < cfg.height):
            raise HybridnavError(f"controller memory sweep.plan pass {self.cursor} {seg} lies outside this "
                                 f"{cfg.width}x{cfg.height} world")
        for _ in range(4):
            goal = self._adjust_goal(world, b, pos)
            if self._arrived(cfg, pos, goal):
                self._next_leg(cfg, pos)
                self.avoider.stop()
                continue
            break
        else:
            goal = self.goal(cfg, pos)
        L = cfg.move_length
        seg = self.segment()
        a_ax = _axis(seg)
        p_ax = 1 - a_ax
        line = _snap(seg[p_ax], int(pos[p_ax]), cfg)
        if self.leg == "lane" and int(pos[p_ax]) == line:
            v = int(pos[a_ax])
            self.reach = v if self.reach is None else (max(self.reach, v) if _heading(seg) > 0
                                                       else min(self.reach, v))
        dist = float(np.abs(goal[:2] - pos[:2]).sum())
        if self.avoider.active:
            if self.avoider.exhausted() or self.detours > MAX_DETOURS:
                # Unreachable from here (a pocket, a goal inside a zone): give the leg up.
                self.avoider.stop()
                self._give_up_leg(cfg, pos)
                return self.decide(world, drone, b)
            if (self.avoider.steps > 0 and dist < self.avoider.entry_dist
                    and segment_is_free(world, b, pos, goal, clearance=0)):
                self.avoider.stop()
            else:
                a, _, why = self.avoider.step(world, b, pos, goal)
                return a, f"sweep pass {self.cursor}: {why}"
        # Figure 9's priority: onto the pass's line, then along it.
        d = [int(goal[0] - pos[0]), int(goal[1] - pos[1])]
        moves = ((3, 2), (0, 1))   # (+, -) actions along x, along y
        cands = []
        for ax in (p_ax, a_ax):
            if abs(d[ax]) >= L:
                cands.append(moves[ax][0] if d[ax] > 0 else moves[ax][1])
        for a in cands:
            if move_is_free(world, b, pos, a):
                along = (a in (0, 1)) == (a_ax == 1)
                what = ("along pass" if self.leg == "lane" else "to pass end") if along else "to pass"
                return a, f"sweep pass {self.cursor} ({self.leg}): {what}"
        # Both blocked: round the obstacle toward the goal.
        self.detours += 1
        if self.detours > MAX_DETOURS:
            # Round and back again and again (a goal tucked behind an obstacle): give the leg up.
            self._give_up_leg(cfg, pos)
            return self.decide(world, drone, b)
        self.avoider.start(world, b, pos, goal, dist, side=self._detour_side(cfg, world, b, pos, goal))
        a, _, why = self.avoider.step(world, b, pos, goal)
        return a, f"sweep pass {self.cursor}: {why}"

    def _detour_side(self, cfg: ScenarioConfig, world: World, b: int, pos: np.ndarray,
                     goal: np.ndarray) -> int | None:
        """Round an obstacle on a pass on the side the pass's line runs past it, so its band is seen."""
        c = local_obstacle(world, b, pos, goal)
        if c is None or self.leg != "lane":
            return None
        seg = self.segment()
        a_ax = _axis(seg)
        p_ax = 1 - a_ax
        line = _snap(seg[p_ax], int(pos[p_ax]), cfg)
        # The line on the obstacle's low side (-x for a vertical pass); a tie: the first pass goes
        # round on the low side (the geofence's side, with no band next to it), the others high.
        low = line < c[p_ax] or (line == round(c[p_ax]) and self.cursor == 0)
        # Heading +y, passing on the -x side is clockwise (-1); every other heading is a rotation
        # of that one: heading +x the low side (-y) is on the right, counter-clockwise.
        left_is_low = (a_ax == 1) == (_heading(seg) > 0)
        return -1 if low == left_is_low else 1

    def _arrived(self, cfg: ScenarioConfig, pos: np.ndarray, goal: np.ndarray) -> bool:
        L = cfg.move_length
        if self.leg == "lane":
            # A pass is done once its end is reached or passed (also round an obstacle that hides
            # the end: the end is then pulled back in front of it, see _adjust_goal).
            seg = self.segment()
            ax = _axis(seg)
            return (int(goal[ax]) - int(pos[ax])) * _heading(seg) < L
        return abs(int(goal[0]) - int(pos[0])) < L and abs(int(goal[1]) - int(pos[1])) < L

    def _adjust_goal(self, world: World, b: int, pos: np.ndarray) -> np.ndarray:
        """The leg's goal; one seen inside a security zone is moved along the pass to a free cell.

        A pass's start that lies short of the geofence behind it (not a lane's) is moved back in
        front of the zone, so that the drone flies the whole pass and round the zone; any other
        start is pushed on along the pass.  Its end (or a resume point) is pulled back in front of
        the zone — except the end of a pass that stops short of the geofence (core-first's lanes,
        the prior-greedy plan's passes), which is pushed on past the zone, so the cells behind it
        are seen too.  Cells beyond the drone's window count as free (it cannot see them yet).
        """
        cfg = world.config
        goal = self.goal(cfg, pos)
        h = cfg.obs_size // 2
        seg = self.segment()
        ax = _axis(seg)
        head = _heading(seg)
        if np.abs(goal[:2] - pos[:2]).max() >= h or not world.is_forbidden(b, goal):
            return goal
        lo, hi = cfg.margin, (cfg.width, cfg.height)[ax] - cfg.margin - 1
        point = seg[0] == seg[2] and seg[1] == seg[3]
        if self.leg == "to_lane" and not point:
            behind = lo if head > 0 else hi
            if (int(goal[ax]) - behind) * head > cfg.detect_radius:
                # A pass that starts inside a zone, short of the geofence (core-first's lanes, the
                # prior-greedy plan's passes): start it in front of the zone instead, so that the
                # drone flies round the zone and sees the cells beside it, as a lane does.
                back = self._walk_out(world, b, pos, goal, ax, -head, lo, hi)
                if back is not None:
                    return back
        if self.leg == "lane":
            edge = hi if head > 0 else lo
            if (edge - int(goal[ax])) * head > cfg.detect_radius:
                ahead = self._walk_out(world, b, pos, goal, ax, head, lo, hi)
                if ahead is not None:
                    return ahead
        step = head if self.leg == "to_lane" else -head
        for _ in range(max(cfg.width, cfg.height)):
            rel = goal[:2] - pos[:2]
            if np.abs(rel).max() >= h or not world.is_forbidden(b, goal):
                break
            goal = goal.copy()
            goal[ax] += step * cfg.move_length
        return goal

    @staticmethod
    def _walk_out(world: World, b: int, pos: np.ndarray, goal: np.ndarray, ax: int, step: int, lo: int,
                  hi: int) -> np.ndarray | None:
        """The first cell from ``goal`` along axis ``ax`` (``step`` +1 or -1) out of the zone, within
        the geofence (lo..hi); None if the geofence comes first.  Only what the drone's window shows
        counts: a cell beyond it is taken as free for now."""
        cfg = world.config
        h = cfg.obs_size // 2
        out = goal.copy()
        while (lo <= int(out[ax]) <= hi and np.abs(out[:2] - pos[:2]).max() < h
               and world.is_forbidden(b, out)):
            out[ax] += step * cfg.move_length
        return out if lo <= int(out[ax]) <= hi else None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["avoider"] = self.avoider.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SweepRule":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written.

        Whether the passes lie inside the scenario is checked at the first decision.
        """
        f = load_fields("sweep", d, {
            "pattern": as_choice(*SWEEP_PATTERNS),
            "plan": as_list(as_segment, max_len=100_000), "cursor": as_int(0),
            "leg": as_choice("to_lane", "lane", "resume"),
            "reach": lambda v, w: None if v is None else as_int(-1_000_000, 1_000_000)(v, w),
            "started": as_bool,
            "avoider": lambda v, w: Avoider.from_dict(v), "legs_done": as_int(0), "detours": as_int(0)})
        if f["started"] and f["cursor"] >= len(f["plan"]):
            raise HybridnavError(f"controller memory sweep.cursor {f['cursor']} is past its plan of "
                                 f"{len(f['plan'])} passes")
        return cls(**f)


def as_segment(v: Any, where: str) -> Segment:
    """A pass ``[x0, y0, x1, y1]`` of integers, along x or along y."""
    if not isinstance(v, list | tuple) or len(v) != 4:
        raise _bad(where, "a pass [x0, y0, x1, y1]", v)
    seg = [as_int(-1_000_000, 1_000_000)(c, f"{where}[{i}]") for i, c in enumerate(v)]
    if seg[0] != seg[2] and seg[1] != seg[3]:
        raise _bad(where, "a pass along x or along y (x0 == x1 or y0 == y1)", v)
    return seg

def _snap(v: int, ref: int, cfg: ScenarioConfig) -> int:
    """``v`` moved to the nearest value ``== ref (mod move_length)``, the cells a drone at ref reaches."""
    L = cfg.move_length
    if L == 1:
        return int(v)
    k = round((v - ref) / L)
    return int(ref + k * L)


def real_distance(cfg: ScenarioConfig, a: np.ndarray, b: np.ndarray) -> float:
    """The scenario's distance (Manhattan or Euclidean) between two points."""
    return float(distance(cfg, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)))
