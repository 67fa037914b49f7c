"""How fast a coverage order can find every search target: the sweep patterns against a bound.

    .venv/bin/python benchmarks/search_coverage.py [--samples 4000] [--seed 0]

Search without local search is pure coverage: a target is found when a drone first comes within
``detect_radius`` of it, and the episode ends with the last one.  This script flies the real sweep
rule (:class:`hybridnav.agents.rules.SweepRule`) on an empty ``search2d-groups-*`` world with
nothing to find, records when each cell is first seen, then draws target sets from the scenario's
own generator (``hybridnav.world.generate``) and reads off, for each group count:

* ``all``: the expected cycle at which the last target is seen (the episode's length for a
  controller that only sweeps), and ``first``: when the first one is;
* for each pattern (``lanes``, the paper's; ``core-first``; ``prior-greedy``, the hybrid's: the tuned
  plan shipped in ``checkpoints/plans/``; ``greedy``, the plan prior-greedy builds where none is
  shipped), the ratio of ``all`` to the lanes'.

Then a bound no coverage order can beat: cells covered in order of falling target density at
the most new cells per cycle any sensor footprint allows (each drone's ``2 * detect_radius + 1``
per unit move), with no travel, no turns and no overlap.  For independent targets (one per group)
``E[all] = integral of (1 - M(t) ** n)`` where ``M(t)`` is the target mass covered by cycle ``t``.
It shows how far an order is from the best any controller could do without local search.
Last, for 4 groups: the prior-greedy plan with its end (from 80% or 90% of the prior seen)
replaced by that ideal, to show how much any better end of the plan could still give.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.agents import coverage  # noqa: E402
from hybridnav.agents.coverage import prior_density  # noqa: E402
from hybridnav.agents.hybrid import SweepController  # noqa: E402
from hybridnav.agents.rules import SweepRule  # noqa: E402
from hybridnav.agents.sweep_geometry import SWEEP_PATTERNS  # noqa: E402
from hybridnav.config import ScenarioConfig, load_scenario  # noqa: E402
from hybridnav.mission import play_cycle  # noqa: E402
from hybridnav.world import REACHED, new_world  # noqa: E402
from hybridnav.world.generate import generate_arrays  # noqa: E402


def first_seen(cfg: ScenarioConfig, pattern: str) -> np.ndarray:
    """(W, H) cycle at which each cell is first within detection of a drone (inf: never).

    ``greedy``: prior-greedy with no shipped plan (the plan it builds itself).
    """
    if pattern == "greedy":
        shipped = coverage.PLANS_DIR
        coverage.PLANS_DIR = Path("/nonexistent/no-shipped-plans")
        try:
            return first_seen(cfg, "prior-greedy")
        finally:
            coverage.PLANS_DIR = shipped
    w = new_world(cfg, 0)
    w.t_state[0] = REACHED            # nothing to find: the sweep flies its whole plan
    ctrls = [SweepController() for _ in range(cfg.n_drones)]
    for c in ctrls:
        c.sweep = SweepRule(pattern=pattern)
    r = cfg.detect_radius
    seen = np.full((cfg.width, cfg.height), np.inf)
    m = cfg.margin
    inner = (slice(m, cfg.width - m), slice(m, cfg.height - m))

    def mark(t: int) -> None:
        for x, y in w.pos[0][w.alive[0]][:, :2]:
            win = seen[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1]
            np.minimum(win, t, out=win)

    mark(0)
    t = 0
    while np.isinf(seen[inner]).any() and t < 4 * cfg.max_cycles:
        play_cycle(w, ctrls)
        t += 1
        mark(t)
    return seen


def target_sets(cfg: ScenarioConfig, samples: int, seed: int) -> np.ndarray:
    """(samples, T, 2) target cells drawn by the scenario's generator."""
    rng = np.random.default_rng(seed)
    return np.stack([generate_arrays(cfg, rng)["targets"][:, :2] for _ in range(samples)])


def check_density(cfg: ScenarioConfig, f: np.ndarray, samples: int, seed: int) -> float:
    """Largest gap between the exact x marginal and the generator's sampled one (per cell)."""
    pts = target_sets(cfg, samples, seed).reshape(-1, 2)
    hist = np.bincount(pts[:, 0], minlength=cfg.width) / len(pts)
    return float(np.abs(hist - f.sum(axis=1)).max())


def ordered_bound(f: np.ndarray, rate: float, n: int) -> float:
    """E[cycle the last of n independent targets of density f is seen], cells seen in density order."""
    mass = np.cumsum(np.sort(f.ravel())[::-1])
    t = np.arange(1, len(mass) + 1) / rate
    return float(np.trapezoid(1.0 - mass ** n, t))


def ideal_tail(f: np.ndarray, seen: np.ndarray, rate: float, n: int, from_mass: float) -> tuple[int, float]:
    """(cycle, E[last of n seen]) for a plan flown until it has seen ``from_mass`` of the prior, then
    the rest seen in density order at ``rate`` cells per cycle: what a perfect end of that plan gives."""
    ok = np.isfinite(seen)
    tv, fl = seen[ok].astype(np.int64), f[ok]
    F = np.cumsum(np.bincount(tv, weights=fl, minlength=int(tv.max()) + 2))
    t0 = int(np.searchsorted(F, from_mass))
    rest = np.sort(fl[tv > t0])[::-1]
    head = float(np.sum(1.0 - F[: t0 + 1] ** n))
    tail = F[t0] + np.cumsum(rest)
    return t0, head + float(np.trapezoid(1.0 - tail ** n, t0 + np.arange(1, len(rest) + 1) / rate))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=4000, help="target sets drawn per group count")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    base = load_scenario("search2d-groups-1")
    patterns = [p for p in SWEEP_PATTERNS if p != "auto"] + ["greedy"]     # auto is one of the others
    # The prior-greedy plan is chosen for the scenario's group count: a map per count.
    groups = {g: load_scenario(f"search2d-groups-{g}") for g in (1, 2, 3, 4)}
    maps = {g: {p: first_seen(cfg, p) for p in patterns} for g, cfg in groups.items()}
    m0 = base.margin
    for p in patterns:
        last = sorted({int(maps[g][p][m0:base.width - m0, m0:base.height - m0].max()) for g in groups})
        print(f"{p:>12}: every cell seen by cycle {' / '.join(map(str, last))} (one value: the same for 1-4 groups)"
              if len(last) == 1 else f"{p:>12}: every cell seen by cycle {' / '.join(map(str, last))} (1-4 groups)")
    others = [p for p in patterns if p != "lanes"]
    print(f"\n{'groups':>6} | " + " | ".join(f"{p} all / first" for p in patterns)
          + " | " + " | ".join(f"{p} / lanes" for p in others) + " | bound (all) / lanes")
    rate = base.n_drones * (2 * base.detect_radius + 1)
    tails = []
    for g, cfg in groups.items():
        ts = target_sets(cfg, args.samples, args.seed + g)
        res = {}
        for p, m in maps[g].items():
            t = m[ts[..., 0], ts[..., 1]]
            res[p] = (float(t.max(axis=1).mean()), float(t.min(axis=1).mean()))
        cells = " | ".join(f"{res[p][0]:7.1f} / {res[p][1]:6.1f}" for p in patterns)
        ratio = " | ".join(f"{res[p][0] / res['lanes'][0]:.3f}" for p in others)
        bound = ""
        if cfg.n_targets == cfg.n_groups:
            # One target per group: independent, each of the one-group density.
            f = prior_density(cfg)
            gap = check_density(cfg, f, args.samples, args.seed + 100)
            b = ordered_bound(f, rate, cfg.n_targets)
            print(f"       (exact density vs the generator's samples: largest x-marginal gap {gap:.5f}"
                  f" per cell, marginal peak {f.sum(axis=1).max():.5f})")
            bound = f"{b:7.1f} ({b / res['lanes'][0]:.3f})"
            tails.append((g, f, maps[g]["prior-greedy"], res["lanes"][0]))
        print(f"{g:>6} | {cells} | {ratio} | {bound}")
    # How much a better end of the prior-greedy plan could still give (exact under the prior).
    for g, f, seen, lanes in tails:
        for q in (0.8, 0.9):
            t0, e = ideal_tail(f, seen, rate, g, q)
            print(f"{g} groups: prior-greedy until it has seen {q:.0%} of the prior (cycle {t0}), then the rest in "
                  f"density order with no travel: {e:.1f} ({e / lanes:.3f} of the lanes)")


if __name__ == "__main__":
    main()
