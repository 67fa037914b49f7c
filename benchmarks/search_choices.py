"""What the search's shared choice expects to save, on model states, with and without new plans.

    .venv/bin/python benchmarks/search_choices.py [--states 40] [--seed 3000000] [SCENARIO]
        (default: search2d-groups-3)

A state is the scenario's shipped plan flown from the start until its k-th find, for targets
placed by the scenario's generator (world seeds from ``--seed``); at that cycle the drones'
positions, the cells seen, the finds and the rest of each plan are what a controller would
have.  For k = 1 .. targets - 1, the mean of :func:`hybridnav.agents.posterior.choose_flights`'s
expected saving (cycles against flying on as planned; 0 when nothing pays) over the states, and
the seconds per choice, with new plans from the posterior tried (the default) and without.
The saving is the posterior's own expectation, exact under the prior, so it has none of the
noise of an episode's length: a way to compare candidate sets before running whole episodes.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.agents import coverage as cov  # noqa: E402
from hybridnav.agents import posterior as po  # noqa: E402
from hybridnav.config import load_scenario  # noqa: E402
from hybridnav.world import new_world  # noqa: E402


def states(cfg, k: int, n: int, seed: int) -> list[tuple]:
    """n states at the k-th find of the shipped plan (seeds where the k-th and next finds tie skipped)."""
    starts = cov.start_cells(cfg)
    plans = cov.shipped_plan(cfg)
    if plans is None:
        raise SystemExit(f"{cfg.name} has no shipped plan")
    cells = [np.asarray(list(cov.flown_cells(s, p)), dtype=np.int64) for s, p in zip(starts, plans)]
    seen = cov.seen_times(cfg, starts, plans)
    m = cfg.margin
    out: list[tuple] = []
    s = seed
    while len(out) < n:
        targets = new_world(cfg, s).targets[0, :, :2].astype(np.int64)
        s += 1
        t = seen[targets[:, 0], targets[:, 1]]
        order = np.argsort(t, kind="stable")
        tk = int(t[order[k - 1]])
        if t[order[k]] == tk:
            continue
        finds = [(int(targets[i, 0]), int(targets[i, 1])) for i in order[:k]]
        unseen = np.zeros(seen.shape, dtype=bool)
        unseen[m:-m, m:-m] = seen[m:-m, m:-m] > tk
        positions = {d: (int(c[min(tk, len(c) - 1), 0]), int(c[min(tk, len(c) - 1), 1])) for d, c in enumerate(cells)}
        futures = {d: c[tk + 1:] for d, c in enumerate(cells)}
        out.append((finds, unseen, positions, futures))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default="search2d-groups-3")
    ap.add_argument("--states", type=int, default=40)
    ap.add_argument("--seed", type=int, default=3_000_000)
    args = ap.parse_args()
    cfg = load_scenario(args.scenario)
    post = po.SearchPosterior(cfg)
    print(f"{cfg.name}: {args.states} states per find count, world seeds {args.seed}+; expected cycles saved")
    print(f"{'finds':>5} {'without plans':>13} {'with plans':>10} {'s/choice without':>16} {'with':>6}  "
          f"choices made (with)")
    default = po.REPLAN_FINDS
    for k in range(1, cfg.n_targets):
        batch = states(cfg, k, args.states, args.seed)
        row = []
        kinds: Counter = Counter()
        for replan in (False, True):
            po.REPLAN_FINDS = default if replan else cfg.n_targets + 1
            t0 = time.perf_counter()
            gains = []
            for finds, unseen, positions, futures in batch:
                c = po.choose_flights(cfg, post, finds, unseen, positions, futures)
                gains.append(0.0 if c is None else c.gain)
                if replan:
                    kinds[c.kind if c else "none"] += 1
            row.append((float(np.mean(gains)), (time.perf_counter() - t0) / len(batch)))
        po.REPLAN_FINDS = default
        print(f"{k:5d} {row[0][0]:13.2f} {row[1][0]:10.2f} {row[0][1]:16.3f} {row[1][1]:6.3f}  "
              + ", ".join(f"{kind} {n}" for kind, n in kinds.most_common()), flush=True)


if __name__ == "__main__":
    main()
