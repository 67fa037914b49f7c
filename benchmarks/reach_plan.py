"""The reach hybrid with its joint target plan against today's hybrid, on the same episodes.

    .venv/bin/python benchmarks/reach_plan.py reach3d-obstacles-20 [--episodes 200] [--seed 1000000] \\
        [--greedy] [--oracle] [--json FILE]

Both fly the scenario's default policy (``--greedy``: the hand-written greedy policy as well, with and
without the plan) in :class:`~hybridnav.agents.hybrid.HybridReachController`, ``plan=False`` (the
world's closest-first assignment) and ``plan=True`` (:mod:`hybridnav.agents.reach_plan`), on the
evaluation worlds ``1000000 + SEED + i`` (``hybridnav eval``'s seeds: develop with ``--seed 1000000``
or more).  Printed per variant: success and any-hit rates, mean cycles, the learned share of all
decisions (mode ``learned`` against the rules' ``avoid``), and each one's success minus the baseline's
(plan off, same policy) with the 95 % paired bootstrap interval; ``--oracle`` adds the oracle on the
same worlds and lists the episodes it wins that a variant loses.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from typing import Any

from hybridnav import evaluation as ev
from hybridnav.agents import default_policy, greedy_policy, make_controllers
from hybridnav.agents.base import Policy
from hybridnav.agents.hybrid import HybridReachController
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.mission import run_episode
from hybridnav.world import new_world


def play(cfg: ScenarioConfig, seeds: list[int], policy: Policy | None, plan: bool) -> list[dict[str, Any]]:
    """One record per episode (seed, success, dead, cycles, modes); ``policy`` None: the oracle."""
    out = []
    for s in seeds:
        if policy is None:
            ctrls = make_controllers(cfg, "oracle")
        else:
            ctrls = [HybridReachController(policy, plan=plan) for _ in range(cfg.n_drones)]
        r = run_episode(new_world(cfg, s), ctrls, seed=s)
        out.append({"seed": s, "success": r.success, "dead": r.dead, "cycles": r.cycles, "modes": dict(r.modes)})
    return out


def summary(records: list[dict[str, Any]]) -> dict[str, float]:
    modes: Counter[str] = Counter()
    for r in records:
        modes.update(r["modes"])
    n = len(records)
    return {"success": 100 * sum(r["success"] for r in records) / n,
            "any_hit": 100 * sum(r["dead"] > 0 for r in records) / n,
            "cycles": sum(r["cycles"] for r in records) / n,
            "learned_share": 100 * modes["learned"] / max(sum(modes.values()), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--greedy", action="store_true", help="also the greedy policy in the learned slot, plan off and on")
    ap.add_argument("--oracle", action="store_true", help="also the oracle on the same worlds")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cfg = load_scenario(args.scenario)
    seeds = ev.episode_seeds(args.seed, args.episodes)
    policies = [("default", default_policy(cfg))] + ([("greedy", greedy_policy(cfg))] if args.greedy else [])
    runs: dict[str, list[dict[str, Any]]] = {}
    for name, pol in policies:
        for plan in (False, True):
            t = time.perf_counter()
            key = f"{name}, plan {'on' if plan else 'off'}"
            runs[key] = play(cfg, seeds, pol, plan)
            print(f"  ({key}: {time.perf_counter() - t:.0f} s)", flush=True)
    if args.oracle:
        runs["oracle"] = play(cfg, seeds, None, False)
    print(f"{cfg.name} [hybrid] {args.episodes} episodes, seed {args.seed}")
    out: dict[str, Any] = {"scenario": cfg.name, "episodes": args.episodes, "seed": args.seed, "runs": {}}
    for key, recs in runs.items():
        m = summary(recs)
        line = (f"  {key:22s} success {m['success']:5.1f} %  any hit {m['any_hit']:4.1f} %  cycles {m['cycles']:6.1f}"
                f"  learned share {m['learned_share']:5.1f} %")
        base = runs.get(key.replace("plan on", "plan off"))
        if key.endswith("plan on") and base is not None:
            d = ev.paired_difference_interval(recs, base, "success")
            m["success_diff"] = d
            line += f"  vs plan off {100 * d[0]:+.1f} points (95% {100 * d[1]:+.1f} to {100 * d[2]:+.1f})"
        if args.oracle and key != "oracle":
            lost = [r["seed"] for r, o in zip(recs, runs["oracle"], strict=True) if o["success"] and not r["success"]]
            m["oracle_wins"] = lost
            line += f"  oracle wins {len(lost)}"
        print(line, flush=True)
        out["runs"][key] = {"summary": m, "records": recs}
    if "greedy, plan on" in runs:
        d = ev.paired_difference_interval(runs["default, plan on"], runs["greedy, plan on"], "success")
        print(f"  plan on, default minus greedy: {100 * d[0]:+.1f} points (95% {100 * d[1]:+.1f} to {100 * d[2]:+.1f})")
        out["default_minus_greedy_plan_on"] = d
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=float)


if __name__ == "__main__":
    main()
