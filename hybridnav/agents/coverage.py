"""Search coverage ordered by the target prior: the ``prior-greedy`` sweep plan.

:func:`prior_density` is the probability of a target in each cell under the scenario's group model
(each group's zone a square of side ``group_frac`` placed uniformly inside the geofence, its targets
uniform in it); :func:`expected_last_seen` the exact expected cycle at which the last of ``n_groups``
targets is seen, for a flight.  :func:`prior_greedy_plans` builds each drone's passes on the sweep's
lattice: the drone free first takes the pass that sees the most unseen mass per cycle, ``mass /
(travel + length + 1) ** alpha``, for a few ``alpha`` values, and keeps the plan with the smallest
:func:`expected_last_seen`.  The plan depends only on the scenario, so every drone computes the same
one (cached); where a plan tuned offline is shipped for the scenario's plan fields
(``checkpoints/plans/*.json``, :mod:`hybridnav.agents.plan_tuning`) it is flown instead, checked by
:func:`load_plan_file`.  What the orders measured: ``docs/search.md``.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import numba as nb
import numpy as np

from hybridnav.config import ScenarioConfig

#: ``alpha`` values :func:`prior_greedy_plans` tries, each with the 4 tie orders of
#: :func:`greedy_tasks`: the plan is sensitive to small choices, so several are built and the best
#: is kept (their spread: ``docs/search.md``)
ALPHAS = (1.2, 1.3, 1.4, 1.5)
#: the weight of a cell with no prior mass, relative to the densest cell's
EPS = 1e-3

#: A pass of a sweep: ``[x0, y0, x1, y1]``, flown from (x0, y0) to (x1, y1); axis-aligned.
Segment = list[int]


def prior_density(cfg: ScenarioConfig) -> np.ndarray:
    """(W, H) the probability that one target lies in each cell, exactly, under the group model.

    ``hybridnav.world.generate._group_cells``: a zone's corner is uniform over the cells that keep
    the zone inside the geofence and a target uniform inside the zone, independently per axis.
    """
    from hybridnav.world.generate import group_side

    lo = np.array([cfg.margin, cfg.margin])
    hi = np.array([cfg.width - cfg.margin, cfg.height - cfg.margin])
    side = group_side(cfg)
    marginals = []
    for ax, n in enumerate((cfg.width, cfg.height)):
        g = np.zeros(n)
        corners = range(int(lo[ax]), int(hi[ax] - side[ax]) + 1)
        for c in corners:
            g[c: c + side[ax]] += 1.0 / (len(corners) * side[ax])
        marginals.append(g)
    return np.outer(marginals[0], marginals[1])


def pass_lines(lo: int, hi: int, r: int) -> list[int]:
    """Centres of bands ``2r + 1`` wide that cover the cells lo..hi (inclusive), low to high."""
    s = 2 * r + 1
    n = max(1, math.ceil((hi - lo + 1) / s))
    last = max(lo, hi - r)
    return [min(lo + r + k * s, last) for k in range(n)]


def flown_cells(start: Sequence[int], plan: Sequence[Segment]) -> Iterator[tuple[int, int]]:
    """Every cell a drone occupies flying ``plan`` from ``start``, one per cycle (start first).

    The flight to each pass is the sweep rule's (:class:`hybridnav.agents.rules.SweepRule`):
    onto the pass's line first, then along it to the pass's start, then along the pass.
    """
    x, y = int(start[0]), int(start[1])
    yield x, y
    for x0, y0, x1, y1 in plan:
        along_x = y0 == y1 and x0 != x1
        legs = [(None, y0), (x0, None)] if along_x else [(x0, None), (None, y0)]
        legs += [(x1, None), (None, y1)]
        for gx, gy in legs:
            while gx is not None and x != gx:
                x += 1 if gx > x else -1
                yield x, y
            while gy is not None and y != gy:
                y += 1 if gy > y else -1
                yield x, y


def flown_path(start: Sequence[int], plan: Sequence[Segment]) -> np.ndarray:
    """(n, 2) int64: the cells of :func:`flown_cells`, start first, built a leg at a time (the search
    posterior turns every candidate plan into its cells; cell by cell in Python it was a tenth of a
    choice's time)."""
    x, y = int(start[0]), int(start[1])
    parts = [np.array([[x, y]], dtype=np.int64)]
    for x0, y0, x1, y1 in plan:
        along_x = y0 == y1 and x0 != x1
        legs = [(None, y0), (x0, None)] if along_x else [(x0, None), (None, y0)]
        legs += [(x1, None), (None, y1)]
        for gx, gy in legs:
            # One leg moves one coordinate, the other held (flown_cells's x loop or its y loop).
            if gx is not None and x != int(gx):
                g = int(gx)
                xs = np.arange(x + 1, g + 1) if g > x else np.arange(x - 1, g - 1, -1)
                parts.append(np.stack([xs, np.full(len(xs), y)], axis=1))
                x = g
            if gy is not None and y != int(gy):
                g = int(gy)
                ys = np.arange(y + 1, g + 1) if g > y else np.arange(y - 1, g - 1, -1)
                parts.append(np.stack([np.full(len(ys), x), ys], axis=1))
                y = g
    return np.concatenate(parts).astype(np.int64, copy=False)


def flight_passes(start: Sequence[int], seg: Segment) -> list[Segment]:
    """The flight of :func:`flown_cells` to and along ``seg`` from ``start``, as explicit passes.

    A plan of such passes is flown exactly as modelled: each pass starts where the drone is, and a
    detour round an obstacle comes back to the pass's line (the sweep rule's lane logic), where a
    flight *to* a pass would head straight for its start from wherever the detour left it.
    """
    x, y = int(start[0]), int(start[1])
    x0, y0, x1, y1 = (int(v) for v in seg)
    if y0 == y1 and x0 != x1:
        corner = (x, y0)          # onto the pass's line (along y), then along x to its start
    else:
        corner = (x0, y)          # onto the pass's line (along x), then along y to its start
    legs = [[x, y, corner[0], corner[1]], [corner[0], corner[1], x0, y0], [x0, y0, x1, y1]]
    return [leg for leg in legs if (leg[0], leg[1]) != (leg[2], leg[3])]


def seen_times(cfg: ScenarioConfig, starts: np.ndarray, plans: Sequence[Sequence[Segment]]) -> np.ndarray:
    """(W, H) the cycle each cell is first within ``detect_radius`` of a drone flying its plan (inf: never)."""
    r = cfg.detect_radius
    seen = np.full((cfg.width, cfg.height), np.inf)
    for start, plan in zip(starts, plans):
        for t, (x, y) in enumerate(flown_cells(start, plan)):
            win = seen[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1]
            np.minimum(win, t, out=win)
    return seen


def expected_last_seen(density: np.ndarray, seen: np.ndarray, n: int) -> float:
    """E[cycle the last of ``n`` independent targets of ``density`` is seen]: sum over t of 1 - F(t)^n.

    ``F(t)`` is the target mass seen by cycle t; a cell never seen counts as seen at the end of
    ``seen``'s finite times plus one (a plan that misses mass is charged for it, not excused).
    """
    finite = np.isfinite(seen)
    horizon = int(seen[finite].max()) + 2 if finite.any() else 1
    t = np.where(finite, seen, horizon - 1).astype(np.int64).ravel()
    mass_at = np.bincount(t, weights=density.ravel(), minlength=horizon)[:horizon]
    F = np.cumsum(mass_at) / max(float(density.sum()), 1e-300)
    return float(np.sum(1.0 - np.minimum(F, 1.0) ** n))


def start_cells(cfg: ScenarioConfig) -> np.ndarray:
    """(N, 2) where the drones of a corner-start scenario begin (the generator's row at the corner)."""
    from hybridnav.world import new_world

    return new_world(cfg.replace(n_obstacles=0, n_targets=max(cfg.n_groups, 1)), 0).pos[0][:, :2].copy()


def task_plans(starts: np.ndarray, tasks: Sequence[Sequence[Segment]]) -> list[list[Segment]]:
    """Each drone's flight of its ``tasks`` (passes to fly, in order, from ``starts``), with the
    flight to each pass's start made explicit (:func:`flight_passes`)."""
    plans = []
    for start, mine in zip(starts, tasks):
        pos, plan = (int(start[0]), int(start[1])), []
        for seg in mine:
            plan += flight_passes(pos, seg)
            pos = (int(seg[2]), int(seg[3]))
        plans.append(merge_passes(plan))
    return plans


@nb.njit(cache=True)
def _best_pass(band: np.ndarray, along_y: bool, lines: np.ndarray, a: np.ndarray, b: np.ndarray,
               g_lo: np.ndarray, g_hi: np.ndarray, length: np.ndarray, x: int, y: int,
               cost: np.ndarray) -> tuple[float, int, int, int]:
    """One pick of :func:`greedy_tasks` among the passes of one orientation: (best score, line
    index, pass index, 1 if flown from b to a), the first best in (line, pass, direction) order.

    ``band[l, v]``: the unseen mass within r of line l at coordinate v along it.  The masses are
    integers held in float64, so every sum is exact whatever its order.  ``cost[n]``: ``n ** alpha``
    (a table: the power was most of a pick's time).
    """
    n_along = band.shape[1]
    best, bl, bp, br = -np.inf, 0, 0, 0
    along = np.zeros(n_along + 1)
    for li in range(len(lines)):
        acc = 0.0
        for v in range(n_along):
            acc += band[li, v]
            along[v + 1] = acc
        line = lines[li]
        for pj in range(len(a)):
            gain = along[g_hi[pj]] - along[g_lo[pj]]
            if not gain > 0:
                continue
            for rev in range(2):
                e = a[pj] if rev == 0 else b[pj]
                travel = (abs(line - x) + abs(e - y)) if along_y else (abs(e - x) + abs(line - y))
                score = gain / cost[travel + length[pj] + 1]
                if score > best:
                    best, bl, bp, br = score, li, pj, rev
    return best, bl, bp, br


@nb.njit(cache=True)
def _mark_pass(unseen: np.ndarray, uw: np.ndarray, x: int, y: int, seg: np.ndarray, r: int,
               near_x: np.ndarray, band_x: np.ndarray, near_y: np.ndarray, band_y: np.ndarray) -> int:
    """Fly ``seg`` from (x, y) as :func:`flown_cells` does, clearing what it sees from ``unseen``,
    ``uw`` and the bands of the lines along y (``near_x``: the x rows within r of each, (L, 2);
    ``band_x[l, y]``) and along x (``near_y``, ``band_y[l, x]``); returns the cycles flown."""
    W, H = unseen.shape
    x0, y0, x1, y1 = seg[0], seg[1], seg[2], seg[3]
    along_x = y0 == y1 and x0 != x1
    n = 0
    for leg in range(5):
        if leg == 0:
            gx, gy = x, y                      # the cell it starts from is seen too
        elif leg == 1:
            gx, gy = (x, y0) if along_x else (x0, y)
        elif leg == 2:
            gx, gy = (x0, y) if along_x else (x, y0)
        elif leg == 3:
            gx, gy = x1, y
        else:
            gx, gy = x, y1
        while True:
            for i in range(max(x - r, 0), min(x + r + 1, W)):
                for j in range(max(y - r, 0), min(y + r + 1, H)):
                    if not unseen[i, j]:
                        continue
                    w = uw[i, j]
                    if w != 0.0:
                        for k in range(near_x.shape[0]):
                            if near_x[k, 0] <= i < near_x[k, 1]:
                                band_x[k, j] -= w
                        for k in range(near_y.shape[0]):
                            if near_y[k, 0] <= j < near_y[k, 1]:
                                band_y[k, i] -= w
                    unseen[i, j] = False
                    uw[i, j] = 0.0
            if x != gx:
                x += 1 if gx > x else -1
            elif y != gy:
                y += 1 if gy > y else -1
            else:
                break
            n += 1
    return n


def greedy_tasks(cfg: ScenarioConfig, starts: np.ndarray, density: np.ndarray, alpha: float,
                 ties: int = 0, unseen: np.ndarray | None = None) -> list[list[Segment]]:
    """Each drone's passes, chosen one at a time by the drone free first (see the module's doc).

    ``unseen`` (W, H): the cells still to see, for a plan from the middle of a search (drones at
    ``starts`` now); only cells of some ``density`` are then worth flying to.  By default the whole
    area is, every cell worth a little, so that the plan covers every cell.

    Ties go to the first candidate in a fixed order, so the plan is a function of the scenario
    alone: ``ties`` 0, passes along y before passes along x, lower lines and ends first; 1, along x
    first; 2 and 3, the same with higher lines and ends first.  (Ties are common, since passes
    whose extra cells are already seen see the same mass, and which one is taken changes the rest
    of the plan: :func:`prior_greedy_plans` tries each order.)
    """
    r = cfg.detect_radius
    x_lo, x_hi = cfg.margin, cfg.width - cfg.margin - 1
    y_lo, y_hi = cfg.margin, cfg.height - cfg.margin - 1
    xs = np.array(pass_lines(x_lo, x_hi, r))
    ys = np.array(pass_lines(y_lo, y_hi, r))
    # Integer weights, so that sums are exact and equal passes tie exactly (float round-off would
    # break ties at random, and the plan is sensitive to them).  Cells of no prior mass are still
    # worth a little in a whole plan, so that it covers every cell.
    if unseen is None:
        unseen = np.zeros((cfg.width, cfg.height), dtype=bool)
        unseen[x_lo: x_hi + 1, y_lo: y_hi + 1] = True
        floor = EPS
    else:
        unseen, floor = np.array(unseen, dtype=bool), 0.0
    weight = np.round((density / max(float(density.max()), 1e-300) + floor) * 1e9).astype(np.int64)
    pos = [(int(p[0]), int(p[1])) for p in starts]
    busy = [0] * len(pos)
    tasks: list[list[Segment]] = [[] for _ in pos]
    # Weights are integers held in float64: every sum is exact (under 2**53).  ``uw``: the weight
    # of each cell still unseen; per line, the band of unseen mass within r of it at each point
    # along it, kept up to date as the plan's flights see cells (so a pick reads, not sums, them).
    uw = np.where(unseen, weight.astype(np.float64), 0.0)
    bands = {}
    for along_y, lines, n_across in ((True, xs, cfg.width), (False, ys, cfg.height)):
        near = np.stack([np.maximum(lines - r, 0), np.minimum(lines + r + 1, n_across)], axis=1).astype(np.int64)
        rows = np.zeros((n_across + 1, uw.shape[1] if along_y else uw.shape[0]))
        np.cumsum(uw if along_y else uw.T, axis=0, out=rows[1:])
        bands[along_y] = (near, rows[near[:, 1]] - rows[near[:, 0]])

    def fly(p: tuple[int, int], seg: Segment) -> int:
        return int(_mark_pass(unseen, uw, p[0], p[1], np.array(seg, dtype=np.int64), r, *bands[True], *bands[False]))

    for p in pos:
        fly(p, [p[0], p[1], p[0], p[1]])
    # Per orientation, fixed for the whole plan: the lines the passes run along and every pass (a
    # pair of ends on the lattice across) with the cells along it that it sees.
    order = slice(None, None, -1) if ties >= 2 else slice(None)
    spec = ((xs, ys, True), (ys, xs, False)) if ties % 2 == 0 else ((ys, xs, False), (xs, ys, True))
    orient = []
    for lines, ends, along_y in spec:
        n_along = cfg.height if along_y else cfg.width
        ends = ends[order]
        ai, bi = np.triu_indices(len(ends))
        a, b = ends[ai].astype(np.int64), ends[bi].astype(np.int64)
        lo_end, hi_end = np.minimum(a, b), np.maximum(a, b)
        # the lines in tie order (idx: their rows in the bands)
        idx = np.arange(len(lines))[order]
        orient.append((along_y, lines[idx].astype(np.int64), idx, a, b, np.maximum(lo_end - r, 0),
                       np.minimum(hi_end + r + 1, n_along), (hi_end - lo_end).astype(np.int64)))
    # every flight to a pass and along it is shorter than this
    cost = np.arange(2 * (cfg.width + cfg.height) + 2, dtype=np.float64) ** float(alpha)
    while unseen.any():
        d = int(np.argmin(busy))
        x, y = pos[d]
        best: tuple[float, Segment] | None = None
        for along_y, lines, idx, a, b, g_lo, g_hi, length in orient:
            band = bands[along_y][1][idx]
            score, li, pj, rev = _best_pass(band, along_y, lines, a, b, g_lo, g_hi, length, x, y, cost)
            if best is None or score > best[0]:
                line = int(lines[li])
                s0, s1 = (int(a[pj]), int(b[pj])) if rev == 0 else (int(b[pj]), int(a[pj]))
                seg = [line, s0, line, s1] if along_y else [s0, line, s1, line]
                best = (float(score), seg)
        if best is None or not math.isfinite(best[0]):
            break
        seg = best[1]
        busy[d] += fly(pos[d], seg)
        tasks[d].append(seg)
        pos[d] = (seg[2], seg[3])
    return tasks


def merge_passes(plan: Sequence[Segment]) -> list[Segment]:
    """The same flight with passes that continue one another joined (a pass, then the next one
    starting where it ended along the same line and heading), and empty passes flown onto folded in."""
    out: list[Segment] = []
    for seg in plan:
        seg = list(seg)
        if out:
            x0, y0, x1, y1 = out[-1]
            if (seg[0], seg[1]) == (x1, y1):
                if seg[0] == seg[2] and seg[1] == seg[3]:
                    continue
                same_x = x0 == x1 == seg[0] == seg[2] and (y1 - y0) * (seg[3] - seg[1]) >= 0
                same_y = y0 == y1 == seg[1] == seg[3] and (x1 - x0) * (seg[2] - seg[0]) >= 0
                if same_x or same_y:
                    out[-1] = [x0, y0, seg[2], seg[3]]
                    continue
        out.append(seg)
    return out


#: the work :func:`prior_greedy_plans` may spend on one scenario, in units of :func:`plan_cost`
#: (the paper's world: 3.9e8 a plan; its 16 plans, with two other processes on the 2 cores, in 3.1 s
#: where they took 15.9 before the pick was compiled); beyond it fewer tie orders are tried, and
#: a world where one plan would cost more gets no prior-greedy plan (core-first is flown instead)
PLAN_BUDGET = 8e9


def plan_cost(cfg: ScenarioConfig) -> float:
    """Rough work of one :func:`greedy_tasks` run: each choice reads every line's band over the world
    (cells x lines), and there are about as many choices as lattice points."""
    r = cfg.detect_radius
    nx = len(pass_lines(cfg.margin, cfg.width - cfg.margin - 1, r))
    ny = len(pass_lines(cfg.margin, cfg.height - cfg.margin - 1, r))
    return float(cfg.width * cfg.height * (nx + ny) * nx * ny)


def best_greedy_tasks(cfg: ScenarioConfig, orders: Sequence[int] = (0, 2, 1, 3), n: int | None = None
                      ) -> tuple[float, list[list[Segment]], float, int]:
    """(value, tasks, alpha, ties) of the best greedy variant (:data:`ALPHAS` x tie ``orders``): the
    one whose flight sees the last of ``n`` (default ``n_groups``) targets soonest, in expectation."""
    n = max(int(cfg.n_groups if n is None else n), 1)
    starts, density = start_cells(cfg), prior_density(cfg)
    best: tuple[float, list[list[Segment]], float, int] | None = None
    for alpha in ALPHAS:
        for ties in orders:
            tasks = greedy_tasks(cfg, starts, density, alpha, ties)
            value = expected_last_seen(density, seen_times(cfg, starts, task_plans(starts, tasks)), n)
            if best is None or value < best[0]:
                best = (value, tasks, alpha, ties)
    if best is None:
        raise ValueError("no tie order to try")
    return best


def _plan_config(fields: dict) -> ScenarioConfig:
    # The plan does not depend on how many targets there are, only on the groups' prior.
    return ScenarioConfig(task="search", n_targets=max(int(fields["n_groups"]), 1), **fields)


@functools.lru_cache(maxsize=32)
def _cached(key: tuple) -> tuple[tuple[tuple[int, ...], ...], ...] | None:
    cfg = _plan_config(dict(key))
    cost = plan_cost(cfg)
    if cost * len(ALPHAS) > PLAN_BUDGET:
        return None
    # Tie orders 0 and 2 (lattice directions) differ most; 1 and 3 only in which axis goes first.
    orders = (0, 2, 1, 3)[: max(1, min(4, int(PLAN_BUDGET // (cost * len(ALPHAS)))))]
    tasks = best_greedy_tasks(cfg, orders)[1]
    return tuple(tuple(tuple(s) for s in plan) for plan in task_plans(start_cells(cfg), tasks))


#: the scenario fields the prior-greedy plan depends on
PLAN_FIELDS = ("width", "height", "margin", "detect_radius", "n_drones", "move_length", "group_frac",
               "n_groups", "drone_start")


def prior_greedy_plans(cfg: ScenarioConfig) -> list[list[Segment]] | None:
    """Each drone's passes ordered by the target prior (see the module's doc): the shipped tuned plan
    for ``cfg``'s plan fields if there is one, else the best greedy plan.  ``None`` where the plan
    does not apply: 3D worlds, drones that start at random cells (the plan is built from the start),
    moves longer than one cell (the plan's lattice is not the drones'), and worlds too large (or
    detection too short) to build it quickly (:data:`PLAN_BUDGET`)."""
    if not plan_applies(cfg):
        return None
    tuned = shipped_plan(cfg)
    if tuned is not None:
        return tuned
    key = _plan_key(plan_fields(cfg))
    # One build at a time: a caller that comes while the plan is being built (the first decision,
    # while warm_prior_greedy_plans runs) waits for it instead of building it a second time.
    with _BUILD_LOCK:
        plans = _cached(key)
    return None if plans is None else [[list(s) for s in plan] for plan in plans]


_BUILD_LOCK = threading.Lock()


def warm_prior_greedy_plans(cfg: ScenarioConfig) -> threading.Thread:
    """Build (and cache) ``cfg``'s plan in a background thread, now; returns the started thread.

    The paper's world takes about a second.  A long-running process (the web supervisor) starts
    it when a search mission is set up, so that the mission's first cycle does not stall on it.
    A failure is left for the first real call to report, where the caller handles it.
    """
    def build() -> None:
        try:
            prior_greedy_plans(cfg)
        except Exception:  # noqa: BLE001 - reported by the mission's own call, not a stray thread
            pass

    t = threading.Thread(target=build, name="hybridnav-plan", daemon=True)
    t.start()
    return t


# ----- tuned plans, shipped as files -------------------------------------------------------------
#: the ``format`` of a plan file (``checkpoints/plans/*.json``, written by ``hybridnav plan``)
PLAN_FORMAT = "hybridnav-search-plan-1"
#: where shipped plan files are looked for
PLANS_DIR = Path(__file__).resolve().parents[2] / "checkpoints" / "plans"
#: the largest plan file read (a plan of the paper's world is ~20 kB)
PLAN_FILE_MAX_BYTES = 2_000_000


def plan_applies(cfg: ScenarioConfig) -> bool:
    """Whether a prior-greedy plan can be built for ``cfg``: a 2D world, drones that start at the
    corner (the plan is built from there) and moves of one cell (the plan's lattice is the drones')."""
    return cfg.dims == 2 and cfg.drone_start == "corner" and cfg.move_length == 1


def plan_fields(cfg: ScenarioConfig) -> dict:
    """The scenario fields a plan depends on (:data:`PLAN_FIELDS`), as a plan file gives them."""
    return {f: getattr(cfg, f) for f in PLAN_FIELDS}


def _plan_key(fields: dict) -> tuple:
    return tuple((f, fields[f]) for f in PLAN_FIELDS)


def load_plan_file(path: str | Path) -> tuple[dict, list[list[Segment]]]:
    """(scenario fields, each drone's passes) of a plan file, checked: its format, its fields, every
    pass axis-aligned inside the geofence, one plan per drone, and every cell of the area seen.

    A file that fails a check is refused with a :class:`~hybridnav.errors.HybridnavError` naming
    the file and what is wrong.  The file is JSON (never unpickled).
    """
    import json

    from hybridnav.errors import HybridnavError

    p = Path(path)
    where = f"plan file {p}"
    try:
        size = p.stat().st_size
        if size > PLAN_FILE_MAX_BYTES:
            raise HybridnavError(f"{where} is {size} bytes; a plan file is at most {PLAN_FILE_MAX_BYTES}")
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise HybridnavError(f"{where} cannot be read: {e.strerror or e}") from None
    except (UnicodeDecodeError, ValueError) as e:
        raise HybridnavError(f"{where} is not JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise HybridnavError(f"{where}: format must be {PLAN_FORMAT!r}, got {got!r}")
    fields = doc.get("fields")
    if not isinstance(fields, dict) or set(fields) != set(PLAN_FIELDS):
        raise HybridnavError(f"{where}: 'fields' must give exactly {', '.join(PLAN_FIELDS)}")
    try:
        cfg = _plan_config(fields)
    except (TypeError, ValueError, HybridnavError) as e:
        raise HybridnavError(f"{where}: its scenario fields are not valid: {e}") from None
    if not plan_applies(cfg):
        raise HybridnavError(f"{where}: a plan is for a 2D world, corner starts and moves of one cell")
    plans = doc.get("plans")
    if not isinstance(plans, list) or len(plans) != cfg.n_drones:
        raise HybridnavError(f"{where}: 'plans' must be a list of {cfg.n_drones} plans (one per drone)")
    lo = (cfg.margin, cfg.margin)
    hi = (cfg.width - cfg.margin - 1, cfg.height - cfg.margin - 1)
    for d, plan in enumerate(plans):
        if not isinstance(plan, list):
            raise HybridnavError(f"{where}: plan {d} must be a list of passes [x0, y0, x1, y1]")
        for k, seg in enumerate(plan):
            ok = (isinstance(seg, list) and len(seg) == 4
                  and all(isinstance(v, int) and not isinstance(v, bool) for v in seg))
            if not ok:
                raise HybridnavError(f"{where}: plan {d} pass {k} must be 4 integers [x0, y0, x1, y1], got {seg!r}")
            if not (seg[0] == seg[2] or seg[1] == seg[3]):
                raise HybridnavError(f"{where}: plan {d} pass {k} {seg} is not along x or y")
            if not all(lo[i % 2] <= v <= hi[i % 2] for i, v in enumerate(seg)):
                raise HybridnavError(f"{where}: plan {d} pass {k} {seg} leaves the geofence "
                                     f"(x in {lo[0]}..{hi[0]}, y in {lo[1]}..{hi[1]})")
    seen = seen_times(cfg, start_cells(cfg), plans)
    missed = int(np.isinf(seen[lo[0]: hi[0] + 1, lo[1]: hi[1] + 1]).sum())
    if missed:
        raise HybridnavError(f"{where}: the plan never sees {missed} cells of the area (a plan must see them all)")
    return fields, plans


@functools.lru_cache(maxsize=4)
def _shipped_index(folder: str) -> dict[tuple, str]:
    """Scenario key -> plan file, for the files of ``folder`` (read once per process)."""
    import json

    index: dict[tuple, str] = {}
    for f in sorted(Path(folder).glob("*.json")):
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
            index[_plan_key(doc["fields"])] = str(f)
        except (OSError, ValueError, KeyError, TypeError) as e:
            # Which scenario it is for cannot be told, so no mission can be refused for it: say so
            # once, and fly the greedy plan there.  (A file whose fields can be read is checked in
            # full, and refused with the reason, by the first mission it fits.)
            logging.getLogger(__name__).warning("ignoring %s: not a readable plan file (%s)", f, e)
    return index


@functools.lru_cache(maxsize=32)
def _shipped(path: str) -> tuple[tuple[tuple[int, ...], ...], ...]:
    return tuple(tuple(tuple(s) for s in plan) for plan in load_plan_file(path)[1])


def shipped_plan(cfg: ScenarioConfig, folder: str | Path | None = None) -> list[list[Segment]] | None:
    """The tuned plan shipped for ``cfg``'s plan fields (``checkpoints/plans/``), or None."""
    key = _plan_key(plan_fields(cfg))
    path = _shipped_index(str(PLANS_DIR if folder is None else folder)).get(key)
    if path is None:
        return None
    return [[list(s) for s in plan] for plan in _shipped(path)]
