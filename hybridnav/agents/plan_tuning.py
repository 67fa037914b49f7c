"""Offline tuning of a search plan: simulated annealing of the passes on the exact objective.

The greedy plan of :mod:`hybridnav.agents.coverage` is short-sighted.  :func:`anneal_tasks`
improves it by trial and error on the objective itself
(:func:`hybridnav.agents.coverage.expected_last_seen` of the flight the sweep rule really flies):
a move changes the plan a little (moves, reverses, swaps, shifts, drops or splits passes), the new
plan is scored and kept if better, or worse by little at a temperature that falls over the run;
a plan that leaves a cell unseen is never kept.  :func:`tune_plan` (``hybridnav plan``, ``make
plans``) takes minutes to hours, so tuned plans are shipped as JSON in ``checkpoints/plans/``
(:func:`hybridnav.agents.coverage.shipped_plan`).  Numba is required here, not at mission time.
What the runs gained and cost: ``docs/search.md``.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hybridnav import checks
from hybridnav.agents.coverage import (
    Segment,
    best_greedy_tasks,
    expected_last_seen,
    prior_density,
    seen_times,
    start_cells,
    task_plans,
)
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

_nb: Any
try:
    import numba as _nb
except ImportError:  # pragma: no cover - numba is a dependency; the message says what to install
    _nb = None

#: a seen time that means "never"
_NEVER = 1 << 40


def _require_numba() -> Any:
    if _nb is None:
        raise HybridnavError("plan tuning needs numba (pip install numba): it scores ~10^6 plans")
    return _nb


def _kernels() -> tuple[Callable[..., Any], Callable[..., Any]]:
    """The two compiled scoring kernels (compiled on first use, cached on disk by numba)."""
    global _SEEN, _VALUE
    if _SEEN is not None and _VALUE is not None:
        return _SEEN, _VALUE
    nb = _require_numba()

    @nb.njit(cache=True)
    def mark(seen: np.ndarray, x: int, y: int, t: int, r: int) -> None:
        W, H = seen.shape
        for i in range(max(x - r, 0), min(x + r + 1, W)):
            for j in range(max(y - r, 0), min(y + r + 1, H)):
                if seen[i, j] > t:
                    seen[i, j] = t

    @nb.njit(cache=True)
    def seen_map(W: int, H: int, r: int, starts: np.ndarray, segs: np.ndarray, owner: np.ndarray) -> np.ndarray:
        # coverage.flown_cells, cell by cycle: onto the pass's line, along it to its start, along it.
        seen = np.full((W, H), _NEVER, np.int64)
        for d in range(starts.shape[0]):
            x, y, t = starts[d, 0], starts[d, 1], 0
            mark(seen, x, y, t, r)
            for k in range(segs.shape[0]):
                if owner[k] != d:
                    continue
                x0, y0, x1, y1 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
                along_x = y0 == y1 and x0 != x1
                for leg in range(4):
                    if leg == 0:
                        gx, gy = (-1, y0) if along_x else (x0, -1)
                    elif leg == 1:
                        gx, gy = (x0, -1) if along_x else (-1, y0)
                    elif leg == 2:
                        gx, gy = x1, -1
                    else:
                        gx, gy = -1, y1
                    if gx >= 0:
                        while x != gx:
                            x += 1 if gx > x else -1
                            t += 1
                            mark(seen, x, y, t, r)
                    if gy >= 0:
                        while y != gy:
                            y += 1 if gy > y else -1
                            t += 1
                            mark(seen, x, y, t, r)
        return seen

    @nb.njit(cache=True)
    def value(seen: np.ndarray, density: np.ndarray, n: int, lo: int, hi_x: int, hi_y: int) -> tuple[float, int]:
        # coverage.expected_last_seen, and how many cells of the area are never seen.
        W, H = seen.shape
        last = -1
        for i in range(W):
            for j in range(H):
                if seen[i, j] < _NEVER and seen[i, j] > last:
                    last = seen[i, j]
        horizon = last + 2 if last >= 0 else 1
        mass = np.zeros(horizon)
        total = 0.0
        missed = 0
        for i in range(W):
            for j in range(H):
                s = seen[i, j]
                if s >= _NEVER:
                    s = horizon - 1
                    if lo <= i <= hi_x and lo <= j <= hi_y:
                        missed += 1
                mass[s] += density[i, j]
                total += density[i, j]
        F = 0.0
        out = 0.0
        for t in range(horizon):
            F += mass[t]
            out += 1.0 - min(F / max(total, 1e-300), 1.0) ** n
        return out, missed

    _SEEN, _VALUE = seen_map, value
    return seen_map, value


_SEEN: Callable[..., Any] | None = None
_VALUE: Callable[..., Any] | None = None


def score_tasks(cfg: ScenarioConfig, starts: np.ndarray, density: np.ndarray, tasks: Sequence[Sequence[Segment]],
                n: int) -> tuple[float, int]:
    """(expected cycle the last of ``n`` targets is seen, cells of the area never seen) for ``tasks``
    flown from ``starts``: the same figure as ``expected_last_seen(seen_times(...))``, fast."""
    seen_map, value = _kernels()
    segs = np.array([s for mine in tasks for s in mine], dtype=np.int64).reshape(-1, 4)
    owner = np.array([d for d, mine in enumerate(tasks) for _ in mine], dtype=np.int64)
    seen = seen_map(cfg.width, cfg.height, cfg.detect_radius, np.asarray(starts, dtype=np.int64)[:, :2], segs, owner)
    v, missed = value(seen, density, int(n), cfg.margin, cfg.width - cfg.margin - 1, cfg.height - cfg.margin - 1)
    return float(v), int(missed)


def _neighbour(rng: np.random.Generator, tasks: list[list[Segment]],
               cfg: ScenarioConfig) -> tuple[str, list[list[Segment]]] | None:
    """A small random change of ``tasks`` (a new list; ``tasks`` is not touched), or None."""
    # bounds of a segment's coordinate k: x for even k, y for odd k
    bounds = ((cfg.margin, cfg.width - cfg.margin - 1), (cfg.margin, cfg.height - cfg.margin - 1))
    new = [list(mine) for mine in tasks]          # segments are replaced, never changed in place
    where = [(d, i) for d, mine in enumerate(new) for i in range(len(mine))]
    if not where:
        return None
    d, i = where[int(rng.integers(len(where)))]
    seg = list(new[d][i])
    along_x = seg[1] == seg[3] and seg[0] != seg[2]
    u = rng.random()
    if u < 0.30:
        kind = "move"
        new[d].pop(i)
        if rng.random() < 0.5:
            seg = [seg[2], seg[3], seg[0], seg[1]]
        d2 = int(rng.integers(len(new))) if rng.random() < 0.3 else d
        near = rng.random() < 0.6
        j = int(np.clip(i + rng.integers(-4, 5), 0, len(new[d2]))) if near else int(rng.integers(len(new[d2]) + 1))
        new[d2].insert(j, seg)
    elif u < 0.45:
        kind = "reverse"
        new[d][i] = [seg[2], seg[3], seg[0], seg[1]]
    elif u < 0.60:
        kind = "reverse run"
        j = min(len(new[d]), i + int(rng.integers(2, 9)))
        new[d][i:j] = [[s[2], s[3], s[0], s[1]] for s in new[d][i:j][::-1]]
    elif u < 0.70:
        kind = "swap"
        d2, i2 = where[int(rng.integers(len(where)))]
        new[d][i], new[d2][i2] = new[d2][i2], new[d][i]
    elif u < 0.88:
        kind = "shift"
        delta = int(rng.choice([-11, -5, -3, -2, -1, 1, 2, 3, 5, 11]))
        w = rng.random()
        if w < 0.7:                                   # one end, along the pass
            k = (0 if along_x else 1) if w < 0.35 else (2 if along_x else 3)
            seg[k] = int(np.clip(seg[k] + delta, *bounds[k % 2]))
        else:                                         # the whole pass, across
            ka, kb = (1, 3) if along_x else (0, 2)
            seg[ka] = seg[kb] = int(np.clip(seg[ka] + delta, *bounds[ka % 2]))
        if seg[0] == seg[2] and seg[1] == seg[3]:
            new[d].pop(i)
        else:
            new[d][i] = seg
    elif u < 0.93:
        kind = "drop"
        new[d].pop(i)
    else:
        kind = "split"
        k = 0 if along_x else 1
        a, b = seg[k], seg[k + 2]
        if abs(a - b) < 4:
            return None
        c = int(rng.integers(min(a, b) + 1, max(a, b)))
        first, rest = list(seg), list(seg)
        first[k + 2], rest[k] = c, c
        new[d][i] = first
        if rng.random() < 0.5:
            rest = [rest[2], rest[3], rest[0], rest[1]]
        d2 = int(rng.integers(len(new)))
        new[d2].insert(int(rng.integers(len(new[d2]) + 1)), rest)
    return kind, new


def anneal_tasks(cfg: ScenarioConfig, starts: np.ndarray, density: np.ndarray, tasks: Sequence[Sequence[Segment]],
                 n: int, moves: int, seed: int = 0, t_start: float = 1.0, t_end: float = 0.01,
                 progress: Callable[[int, float, float], None] | None = None
                 ) -> tuple[list[list[Segment]], float, dict[str, int]]:
    """(best tasks, their value, improving moves kept per kind) after ``moves`` tries from ``tasks``.

    The temperature (in cycles of the objective) falls geometrically from ``t_start`` to
    ``t_end`` over the tries; the same arguments give the same plan (the tries are seeded and
    counted, not timed).  ``tasks`` must already see every cell of the area.
    """
    moves = checks.integer("moves", moves, 0)
    t_start = checks.number("t_start (temperature)", t_start, 0.0, open_lo=True)
    t_end = checks.number("t_end (temperature)", t_end, 0.0, open_lo=True)
    rng = np.random.default_rng(seed)
    cur = [list(map(list, mine)) for mine in tasks]
    cur_v, missed = score_tasks(cfg, starts, density, cur, n)
    if missed:
        raise HybridnavError(f"the starting plan leaves {missed} cells unseen: anneal a plan that sees them all")
    best_v, best = cur_v, copy.deepcopy(cur)
    kept: dict[str, int] = {}
    for it in range(moves):
        if progress is not None and it % 20000 == 0:
            progress(it, cur_v, best_v)
        step = _neighbour(rng, cur, cfg)
        if step is None:
            continue
        kind, new = step
        v, missed = score_tasks(cfg, starts, density, new, n)
        if missed:
            continue
        temp = t_start * (t_end / t_start) ** (it / max(moves, 1))
        if v < cur_v or rng.random() < math.exp(-(v - cur_v) / temp):
            if v < cur_v:
                kept[kind] = kept.get(kind, 0) + 1
            cur, cur_v = new, v
            if v < best_v - 1e-9:
                best_v, best = v, copy.deepcopy(new)
    return best, best_v, kept


def tune_plan(cfg: ScenarioConfig, moves: int, seed: int = 0, n: int | None = None,
              progress: Callable[[int, float, float], None] | None = None,
              start: Sequence[Sequence[Segment]] | None = None, t_start: float = 1.0) -> dict[str, Any]:
    """The best greedy plan of ``cfg`` (or ``start``: a plan to go on from, each drone's passes)
    annealed for ``moves`` tries from temperature ``t_start``, as a plan file's record.

    ``n`` (default ``n_groups``) is how many independent targets the objective waits for, as the
    greedy's choice among its variants does.
    """
    from hybridnav.agents.coverage import PLAN_FORMAT, plan_applies, plan_fields

    if not plan_applies(cfg):
        raise HybridnavError(f"scenario {cfg.name!r} has no prior-greedy plan to tune: it needs a 2D search "
                             f"world, drones that start at the corner and moves of one cell")
    n = max(int(cfg.n_groups if n is None else n), 1)
    starts, density = start_cells(cfg), prior_density(cfg)
    t0 = time.perf_counter()
    greedy_v, tasks, alpha, ties = best_greedy_tasks(cfg, n=n)
    started = {"from": "greedy", "expected_last_seen": round(greedy_v, 3)}
    if start is not None:
        if len(start) != cfg.n_drones:
            raise HybridnavError(f"the plan to start from has {len(start)} drone plans; {cfg.name!r} has "
                                 f"{cfg.n_drones} drones")
        tasks = [[list(s) for s in mine] for mine in start]
        started = {"from": "plan", "expected_last_seen": round(score_tasks(cfg, starts, density, tasks, n)[0], 3)}
    tuned, tuned_v, kept = anneal_tasks(cfg, starts, density, tasks, n, moves, seed, t_start=t_start,
                                        progress=progress)
    plans = task_plans(starts, tuned)
    exact = expected_last_seen(density, seen_times(cfg, starts, plans), n)
    return {"format": PLAN_FORMAT, "fields": plan_fields(cfg),
            "objective": {"targets_waited_for": n, "expected_last_seen": round(exact, 3),
                          "greedy_expected_last_seen": round(greedy_v, 3), "greedy_alpha": alpha,
                          "greedy_ties": ties},
            "tuning": {"moves": moves, "seed": seed, "temperature": t_start,
                       "wall_seconds": round(time.perf_counter() - t0, 1), "started": started,
                       "improving_moves_kept": kept},
            "plans": plans}
