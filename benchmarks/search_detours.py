"""Posterior detours on and off: the hybrid search on the same episodes, side by side with the sweep.

    .venv/bin/python benchmarks/search_detours.py [--episodes 200] [--seed 1005000] [--workers 2]
        [SCENARIO ...]   (default: search2d-groups-2, -3 and their 5-obstacle rows)

For each scenario: the mean cycles to find every target of the lane sweep (the paper's), of the
hybrid without posterior detours (``HybridSearchController(detours=False)``, as before them) and
with them (the default), the ratios hybrid / sweep, how many episodes the detours made shorter or
longer, the share of targets found, and the wall time per episode of each.  The seeds default to
1,005,000+, the episodes the search was tuned on; ``hybridnav eval`` holds out 1,000,000+.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT = ["search2d-groups-2", "search2d-groups-3", "search2d-obstacles-groups-2", "search2d-obstacles-groups-3"]


def episode(args: tuple[str, str, int]) -> tuple[int, float, float]:
    """(cycles, share of targets found, wall seconds) of one episode."""
    name, kind, seed = args
    import torch

    torch.set_num_threads(1)
    from hybridnav.agents import default_policy, make_controllers
    from hybridnav.agents.hybrid import HybridSearchController
    from hybridnav.config import load_scenario
    from hybridnav.mission import run_episode
    from hybridnav.world import new_world

    cfg = load_scenario(name)
    if kind == "sweep":
        ctrls = make_controllers(cfg, "sweep")
    else:
        pol = default_policy(cfg)
        ctrls = [HybridSearchController(pol, detours=kind == "detours") for _ in range(cfg.n_drones)]
    t0 = time.perf_counter()
    r = run_episode(new_world(cfg, seed), ctrls, seed=seed)
    return r.cycles, r.reached / max(r.targets, 1), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="*", default=DEFAULT)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1_005_000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    seeds = range(args.seed, args.seed + args.episodes)
    print(f"{args.episodes} episodes per scenario, seeds {args.seed}+; cycles to find every target")
    print(f"{'scenario':30} {'sweep':>7} {'plain':>7} {'detours':>7} {'plain/sw':>8} {'det/sw':>7} "
          f"{'shorter':>7} {'longer':>6} {'found':>6} {'s/ep plain':>10} {'s/ep det':>8}")
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for name in args.scenarios:
            res = {k: np.array(pool.map(episode, [(name, k, s) for s in seeds], chunksize=4))
                   for k in ("sweep", "plain", "detours")}
            sw, pl, de = (res[k][:, 0].mean() for k in ("sweep", "plain", "detours"))
            print(f"{name:30} {sw:7.1f} {pl:7.1f} {de:7.1f} {pl / sw:8.3f} {de / sw:7.3f} "
                  f"{int((res['detours'][:, 0] < res['plain'][:, 0]).sum()):7d} "
                  f"{int((res['detours'][:, 0] > res['plain'][:, 0]).sum()):6d} "
                  f"{res['detours'][:, 1].mean():6.3f} {res['plain'][:, 2].mean():10.2f} "
                  f"{res['detours'][:, 2].mean():8.2f}",
                  flush=True)


if __name__ == "__main__":
    main()
