"""The sweep's geometry: the paper's lanes, the core-first loop, and which passes a pattern flies.

Pure functions of the scenario (no world, no memory), so every drone computes the same plan
without talking: :func:`lane_xs` / :func:`lane_ends` / :func:`lane_split` (Figure 10's vertical
lanes ``2 * detect_radius + 1`` apart, in contiguous blocks per drone), :func:`core_first_plans`
(the prior's dense core before the rim), :func:`ordered_plans` / :func:`sweep_plans` (the passes of
a :data:`SWEEP_PATTERNS` entry; ``prior-greedy`` comes from :mod:`hybridnav.agents.coverage`),
:func:`spiral_offsets` (the local search's rings) and the helpers on one pass ``[x0, y0, x1, y1]``
(its axis, heading, seen band; a coordinate snapped to a drone's lattice).  The drone that flies
them is :class:`hybridnav.agents.rules.SweepRule`; measurements are in ``docs/search.md``.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from hybridnav.agents.coverage import Segment, pass_lines, prior_greedy_plans, warm_prior_greedy_plans
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

__all__ = [
    "SWEEP_PATTERNS", "core_first_plans", "lane_ends", "lane_plan", "lane_segment", "lane_split", "lane_xs",
    "nearer_end", "ordered_plans", "pass_axis", "pass_band", "pass_heading", "resolve_pattern",
    "snap_to_lattice", "spiral_offsets", "sweep_plans", "warm_sweep_plans",
]


# ----- the paper's lanes ----------------------------------------------------------------------------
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
    core-first sweep gets there, so they get the lanes (measured: ``docs/search.md``).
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


def nearer_end(cfg: ScenarioConfig, pos: np.ndarray) -> int:
    """1 when the lanes' lower end is the nearer to ``pos`` (fly up first), else -1."""
    y_lo, y_hi = lane_ends(cfg)
    return 1 if abs(int(pos[1]) - y_lo) <= abs(int(pos[1]) - y_hi) else -1


def pass_axis(seg: Segment) -> int:
    """0 for a pass along x, 1 along y (a point counts as along y)."""
    return 0 if seg[1] == seg[3] and seg[0] != seg[2] else 1


def pass_heading(seg: Segment) -> int:
    """+1 or -1: the sign of the pass along its axis (a point: +1)."""
    a = pass_axis(seg)
    d = seg[2 + a] - seg[a]
    return 1 if d >= 0 else -1


def pass_band(seg: Segment, r: int, upto: int | None = None) -> tuple[int, int, int, int]:
    """(x0, x1, y0, y1) inclusive: the cells within ``r`` of the pass (of its part up to ``upto``)."""
    a = pass_axis(seg)
    p0, p1 = [seg[0], seg[1]], [seg[2], seg[3]]
    if upto is not None:
        p1[a] = upto
    return (min(p0[0], p1[0]) - r, max(p0[0], p1[0]) + r, min(p0[1], p1[1]) - r, max(p0[1], p1[1]) + r)


def snap_to_lattice(v: int, ref: int, cfg: ScenarioConfig) -> int:
    """``v`` moved to the nearest value ``== ref (mod move_length)``, the cells a drone at ref reaches."""
    L = cfg.move_length
    if L == 1:
        return int(v)
    k = round((v - ref) / L)
    return int(ref + k * L)
