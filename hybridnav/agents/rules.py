"""The expert rules of the paper (Sections 3.2.1-3.2.2): free moves, stuck detection, avoidance, sweep.

Every rule decides from what one drone may know: its own cell and the forbidden cells of its
observation window (read straight from the map the drones know around it, ``World.known``: the
forbidden map, or under imperfect sensing the team's sensed obstacles), the geofence
(``width``, ``height``, ``margin``) and security radius, its focus (reach) or its own finds
(search), and its own memory.  It never reads ``world.obstacles`` or another drone's state.

* :class:`StuckDetector` — ``window`` moves in a row without a new best distance: stuck.
* :class:`Avoider` — round the blocking obstacle (estimated from the window by
  :func:`local_obstacle`) through a fictitious target on a circle, ``angle`` further round at
  each step (Figures 7-8); the caller leaves avoidance once a straight path to the goal is free.
* :class:`StuckAvoidance` — the two together toward one goal, as both hybrids fly them (the reach
  target; a local-search waypoint).
* :class:`SweepRule` — one drone's exhaustive search: its passes (:mod:`hybridnav.agents.sweep_geometry`)
  flown with Figure 9's priority (onto the pass's line, along it, round whatever blocks both).

Target assignment is the world's (:func:`assign_targets`, re-exported).  Each memory is a dataclass
of :func:`hybridnav.agents.memory.memory_field` s: plain JSON, checked on load.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from hybridnav.agents.memory import (
    as_bool,
    as_choice,
    as_float,
    as_int,
    as_list,
    as_optional,
    as_point,
    as_segment,
    load_fields,
    memory_dict,
    memory_field,
    read_memory,
)
from hybridnav.agents.sweep_geometry import (
    SWEEP_PATTERNS,
    Segment,
    lane_plan,
    lane_split,
    lane_xs,
    nearer_end,
    ordered_plans,
    pass_axis,
    pass_band,
    pass_heading,
    snap_to_lattice,
    sweep_plans,
    warm_sweep_plans,
)
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_DELTAS, World, assign_targets, distance

__all__ = [
    "Avoider", "StuckAvoidance", "StuckDetector", "SweepRule", "assign_targets", "free_actions", "local_obstacle",
    "move_is_free", "real_distance", "rule_move", "segment_is_free", "window_forbidden",
    # Re-exported for their callers outside agents/ (session.py: sweep_plans, warm_sweep_plans; flee.py:
    # as_int, as_list, load_fields); their home is sweep_geometry.py and memory.py.
    "as_int", "as_list", "load_fields", "sweep_plans", "warm_sweep_plans",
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
    return np.asarray(world.known[sl])


def interior_window(cfg: ScenarioConfig, pos: np.ndarray) -> np.ndarray:
    """(S, S) bool: which window cells lie inside the geofence (not the border margin)."""
    h = cfg.obs_size // 2
    xs = np.arange(cfg.obs_size) - h + int(pos[0])
    ys = np.arange(cfg.obs_size) - h + int(pos[1])
    inx = (xs >= cfg.margin) & (xs < cfg.width - cfg.margin)
    iny = (ys >= cfg.margin) & (ys < cfg.height - cfg.margin)
    return inx[:, None] & iny[None, :]


@functools.lru_cache(maxsize=64)
def _move_offsets(dims: int, move_length: int, pad: tuple[int, ...]) -> np.ndarray:
    """(D, A, L) read-only: the padded-map coordinates, less the drone's, of every cell each action's
    move passes, in order (coordinate first: a lookup takes them as they are)."""
    steps = np.arange(1, move_length + 1)
    offs = ACTION_DELTAS[:, None, :dims] * steps[None, :, None] + np.asarray(pad, dtype=np.int64)
    offs = np.ascontiguousarray(np.moveaxis(offs, -1, 0))
    offs.setflags(write=False)
    return offs


def move_is_free(world: World, b: int, pos: np.ndarray, action: int) -> bool:
    """Whether ``action`` from ``pos`` crosses no forbidden cell (the world's own cell-by-cell check).

    The cells checked are within ``move_length`` of the drone, inside its window.
    """
    cfg = world.config
    offs = _move_offsets(cfg.dims, cfg.move_length, tuple(world.pad))[:, action]
    return not bool(world.known[(b, *(np.asarray(pos, dtype=np.int64)[:, None] + offs))].any())


def free_actions(world: World, b: int, pos: np.ndarray, horizontal_only: bool = False) -> np.ndarray:
    """(A,) bool: the actions whose move crosses no forbidden cell (:func:`move_is_free` of each,
    in one lookup: asked for every decision, action by action it was a tenth of a search's time)."""
    cfg = world.config
    n = 4 if horizontal_only else cfg.n_actions
    offs = _move_offsets(cfg.dims, cfg.move_length, tuple(world.pad))[:, :n]
    return ~world.known[(b, *(np.asarray(pos, dtype=np.int64)[:, None, None] + offs))].any(axis=1)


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


@nb.njit(cache=True)
def _components(mask: np.ndarray) -> np.ndarray:
    """4-connected component labels of a small 2D bool mask (0 = background, 1.. = components), each
    component numbered in the raster order of its first cell and filled breadth first.

    Compiled: in Python the search cost a third of a 16-drone sweep (:func:`_components_python`
    is the reference the tests hold it equal to)."""
    H, W = mask.shape
    labels = np.zeros((H, W), np.int32)
    qi = np.empty(H * W, np.int64)
    qj = np.empty(H * W, np.int64)
    nxt = 0
    for i in range(H):
        for j in range(W):
            if not mask[i, j] or labels[i, j]:
                continue
            nxt += 1
            labels[i, j] = nxt
            qi[0], qj[0] = i, j
            head, tail = 0, 1
            while head < tail:
                a, c = qi[head], qj[head]
                head += 1
                for k in range(4):
                    u = a + (1 if k == 0 else -1 if k == 1 else 0)
                    w = c + (1 if k == 2 else -1 if k == 3 else 0)
                    if 0 <= u < H and 0 <= w < W and mask[u, w] and not labels[u, w]:
                        labels[u, w] = nxt
                        qi[tail], qj[tail] = u, w
                        tail += 1
    return labels


def _components_python(mask: np.ndarray) -> np.ndarray:
    """:func:`_components` in plain Python (the reference)."""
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
def _jf(x: float) -> float | None:
    """JSON has no infinity: store it as null."""
    return None if math.isinf(x) else float(x)


@dataclass
class StuckDetector:
    """``window`` moves in a row without a new best distance to the same target means stuck.

    ``key`` identifies the target (its cell); a new key restarts the count.
    """

    window: int = memory_field(4, check=as_int(1, 10_000))
    #: the target the distances are to (None: none yet)
    key: list[float] | None = memory_field(None, check=as_point())
    #: the best distance to it so far (inf, saved as null: none yet), and the moves since
    best: float = memory_field(math.inf, check=as_float(0.0, none_is=math.inf), save=_jf)
    since_best: int = memory_field(0, check=as_int(0))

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
        return memory_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "StuckDetector":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written."""
        return cls(**read_memory(cls, d, "stuck"))


# ----- obstacle avoidance by fictitious targets ------------------------------------------------------
@dataclass
class Avoider:
    """Going around the blocking obstacle through fictitious targets on a circle (Figures 7-8).

    A drone that does not get round (blocked by the margin or another obstacle: too many failed
    moves, or no new best turn for ``stall_limit`` moves) turns back the other way; an obstacle met
    again is gone round the same way, so the drone does not swing back and forth.
    """

    #: the fictitious target's angle further round the circle (radians)
    angle: float = memory_field(math.radians(45.0), check=as_float(1e-6, math.pi))
    #: moves in a row that fail to get nearer the fictitious target before the side flips
    patience: int = memory_field(3, check=as_int(1, 10_000))
    #: moves without a new best turn before the side flips
    stall_limit: int = memory_field(8, check=as_int(1, 10_000))
    #: steps before avoidance gives up (:meth:`exhausted`)
    max_steps: int = memory_field(120, check=as_int(1, 1_000_000))
    active: bool = memory_field(False, check=as_bool)
    #: +1 counter-clockwise, -1 clockwise
    side: int = memory_field(1, check=as_choice(1, -1))
    #: the distance to the real goal when avoidance started (the caller's progress test)
    entry_dist: float = memory_field(0.0, check=as_float(0.0))
    steps: int = memory_field(0, check=as_int(0))
    #: moves in a row that did not get nearer the fictitious target
    failed: int = memory_field(0, check=as_int(0))
    #: side flips so far
    flips: int = memory_field(0, check=as_int(0))
    #: the angle gone round the obstacle, the best so far, the moves since it last grew
    turned: float = memory_field(0.0, check=as_float())
    best_turn: float = memory_field(0.0, check=as_float())
    stall: int = memory_field(0, check=as_int(0))
    #: the drone's last position (x, y), the obstacle's estimated centre, the fictitious target
    prev: list[float] | None = memory_field(None, check=as_point())
    centre: list[float] | None = memory_field(None, check=as_point())
    fict: list[float] | None = memory_field(None, check=as_point())
    #: the last avoidance's centre and side: an obstacle met again is gone round the same way
    last_centre: list[float] | None = memory_field(None, check=as_point())
    last_side: int = memory_field(0, check=as_choice(1, 0, -1))
    #: the last move (-1: none), whose reverse is taken only when nothing else is free
    last_action: int = memory_field(-1, check=as_int(-1, 5))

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
        return bool(inside) and not world.knows_forbidden(b, np.rint(t).astype(np.int64))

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
        return memory_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Avoider":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written."""
        return cls(**read_memory(cls, d, "avoider"))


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


# ----- stuck -> avoid -> back, toward one goal ------------------------------------------------------
@dataclass(frozen=True)
class StuckAvoidance:
    """The reach task's avoid rule toward one goal, on a drone's :class:`StuckDetector` and :class:`Avoider`.

    Each cycle :meth:`update` says whether the drone avoids (the caller flies :meth:`Avoider.step`)
    or flies its own policy.  Avoidance starts when the detector reports stuck; it ends when the
    goal changes, when the drone is nearer the goal than when it started with a free straight path
    to it, or when the avoider is exhausted (gave up).

    Args:
        rest: cycles the detector rests after avoidance gave up (the reach controller's cooldown);
            None: giving up ends avoidance like a goal change.
        keep_window: the detector's window names the goal avoided (it is not cleared when avoidance
            starts) and watches again in the cycle avoidance ends (local search); otherwise the goal
            avoided is kept by the caller and watching resumes at the next cycle (reach).
        clear_exit: avoidance ends when the drone is nearer than at the start with a free straight
            path (the paper's rule); False: only the caller ends it (the reach hybrid's detour on the
            known map has a rule of its own), or a goal change, or giving up.
    """

    rest: int | None = None
    keep_window: bool = False
    clear_exit: bool = True

    def update(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray, stuck: StuckDetector,
               avoider: Avoider, resting: int = 0, avoided: list[float] | None = None
               ) -> tuple[bool, int, list[float] | None]:
        """One cycle toward ``goal``: ``(avoid, resting, avoided)``, the last two the caller's new
        rest count and goal avoided (``avoided``: with ``keep_window``, ``stuck.key`` is used)."""
        key = [float(v) for v in goal]
        d = real_distance(world.config, pos, goal)
        if self.keep_window:
            avoided = stuck.key
        if avoider.active and key != avoided:
            # The goal changed (reached, reassigned, moved by a human, the next waypoint): start afresh.
            avoider.stop()
            stuck.clear()
        if avoider.active:
            if avoider.exhausted():
                avoider.stop()
                if self.rest is not None:
                    return False, self.rest, avoided
                stuck.clear()
            elif self.clear_exit and d < avoider.entry_dist and segment_is_free(world, b, pos, goal):
                avoider.stop()
                stuck.clear()
                if not self.keep_window:
                    return False, resting, avoided
            else:
                return True, resting, avoided
        elif resting > 0:
            return False, resting - 1, avoided
        if stuck.update(key, d):
            if not self.keep_window:
                stuck.clear()
                avoided = key
            avoider.start(world, b, pos, goal, d)
            return True, resting, avoided
        return False, resting, avoided


#: detours round obstacles allowed on one leg of the sweep before the leg is given up
MAX_DETOURS = 8


@dataclass
class SweepRule:
    """One drone's exhaustive search: its passes in order, then every lane again (a second pass).

    ``pattern`` orders the first pass (:data:`SWEEP_PATTERNS`): ``"lanes"`` is the paper's
    (vertical lanes, contiguous blocks, :func:`~hybridnav.agents.sweep_geometry.lane_split`);
    ``"core-first"`` sweeps the dense middle of the target prior before the rim
    (:func:`~hybridnav.agents.sweep_geometry.core_first_plans`); ``"prior-greedy"`` flies the passes
    :func:`hybridnav.agents.coverage.prior_greedy_plans` picks by the prior.

    The goal of every leg is a point; the moves toward it follow Figure 9's priority: first onto
    the pass's line, then along it, and when both are blocked, round the obstacle
    (:class:`Avoider`) until a free straight path to the goal exists again.
    """

    pattern: str = memory_field("lanes", check=as_choice(*SWEEP_PATTERNS))
    #: the passes ``[x0, y0, x1, y1]`` in order (empty until the first decision builds them)
    plan: list[Segment] = memory_field(factory=list, check=as_list(as_segment, max_len=100_000))
    #: the pass flown now
    cursor: int = memory_field(0, check=as_int(0))
    #: ``"to_lane"`` flying to the pass's start, ``"lane"`` along it, ``"resume"`` back to where it was left
    leg: str = memory_field("to_lane", check=as_choice("to_lane", "lane", "resume"))
    #: the farthest coordinate reached along the pass (where a local search left it; None: not on it yet)
    reach: int | None = memory_field(None, check=as_optional(as_int(-1_000_000, 1_000_000)))
    started: bool = memory_field(False, check=as_bool)
    avoider: Avoider = memory_field(factory=Avoider, check=lambda v, w: Avoider.from_dict(v), save=Avoider.to_dict)
    #: legs finished, and detours round obstacles on the current one (:data:`MAX_DETOURS`)
    legs_done: int = memory_field(0, check=as_int(0))
    detours: int = memory_field(0, check=as_int(0))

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
            self.plan = lane_plan(cfg, list(own), nearer_end(cfg, pos))
        if not self.plan:
            self._second_pass(cfg, pos)

    def _second_pass(self, cfg: ScenarioConfig, pos: np.ndarray) -> None:
        """All lanes again, from the end of the area nearer the drone (targets missed, drones lost)."""
        xs = lane_xs(cfg)
        order = list(range(len(xs)))
        if abs(xs[-1] - int(pos[0])) < abs(xs[0] - int(pos[0])):
            order.reverse()
        last = self.plan[-1] if self.plan else None
        direction = -pass_heading(last) if last is not None and pass_axis(last) == 1 else nearer_end(cfg, pos)
        self.plan.extend(lane_plan(cfg, order, direction))

    def segment(self) -> Segment:
        return self.plan[self.cursor]

    def goal(self, cfg: ScenarioConfig, pos: np.ndarray) -> np.ndarray:
        """(D,) the current leg's goal cell, on the drone's lattice (moves of L cells keep x, y mod L)."""
        seg = self.segment()
        a = pass_axis(seg)
        if self.leg == "to_lane":
            x, y = seg[0], seg[1]
        else:
            x, y = seg[2], seg[3]
            if self.leg == "resume" and self.reach is not None:
                x, y = (self.reach, y) if a == 0 else (x, self.reach)
        g = np.array(pos, dtype=np.int64).copy()
        g[0], g[1] = snap_to_lattice(x, int(pos[0]), cfg), snap_to_lattice(y, int(pos[1]), cfg)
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
            ax, head = pass_axis(seg), pass_heading(seg)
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

    def swept(self, cfg: ScenarioConfig, lo: np.ndarray | tuple[float, float], hi: np.ndarray | tuple[float, float]
              ) -> bool:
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
        bands = [pass_band(s, r) for s in self.plan[: self.cursor]]
        if self.cursor < len(self.plan) and self.leg in ("lane", "resume") and self.reach is not None:
            bands.append(pass_band(self.segment(), r, upto=self.reach))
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
        a_ax = pass_axis(seg)
        p_ax = 1 - a_ax
        line = snap_to_lattice(seg[p_ax], int(pos[p_ax]), cfg)
        if self.leg == "lane" and int(pos[p_ax]) == line:
            v = int(pos[a_ax])
            self.reach = v if self.reach is None else (max(self.reach, v) if pass_heading(seg) > 0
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
        a_ax = pass_axis(seg)
        p_ax = 1 - a_ax
        line = snap_to_lattice(seg[p_ax], int(pos[p_ax]), cfg)
        # The line on the obstacle's low side (-x for a vertical pass); a tie: the first pass goes
        # round on the low side (the geofence's side, with no band next to it), the others high.
        low = line < c[p_ax] or (line == round(c[p_ax]) and self.cursor == 0)
        # Heading +y, passing on the -x side is clockwise (-1); every other heading is a rotation
        # of that one: heading +x the low side (-y) is on the right, counter-clockwise.
        left_is_low = (a_ax == 1) == (pass_heading(seg) > 0)
        return -1 if low == left_is_low else 1

    def _arrived(self, cfg: ScenarioConfig, pos: np.ndarray, goal: np.ndarray) -> bool:
        L = cfg.move_length
        if self.leg == "lane":
            # A pass is done once its end is reached or passed (also round an obstacle that hides
            # the end: the end is then pulled back in front of it, see _adjust_goal).
            seg = self.segment()
            ax = pass_axis(seg)
            return (int(goal[ax]) - int(pos[ax])) * pass_heading(seg) < L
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
        ax = pass_axis(seg)
        head = pass_heading(seg)
        if np.abs(goal[:2] - pos[:2]).max() >= h or not world.knows_forbidden(b, goal):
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
            if np.abs(rel).max() >= h or not world.knows_forbidden(b, goal):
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
               and world.knows_forbidden(b, out)):
            out[ax] += step * cfg.move_length
        return out if lo <= int(out[ax]) <= hi else None

    def to_dict(self) -> dict[str, Any]:
        return memory_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SweepRule":
        """Refuses (HybridnavError) anything :meth:`to_dict` cannot have written.

        Whether the passes lie inside the scenario is checked at the first decision.
        """
        f = read_memory(cls, d, "sweep")
        if f["started"] and f["cursor"] >= len(f["plan"]):
            raise HybridnavError(f"controller memory sweep.cursor {f['cursor']} is past its plan of "
                                 f"{len(f['plan'])} passes")
        return cls(**f)


def real_distance(cfg: ScenarioConfig, a: np.ndarray, b: np.ndarray) -> float:
    """The scenario's distance (Manhattan or Euclidean) between two points."""
    return float(distance(cfg, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)))
