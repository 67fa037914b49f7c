"""The reach hybrid with its joint target plan against the paper's hybrid, on the same episodes.

    .venv/bin/python benchmarks/reach_plan.py reach3d-obstacles-20 [--episodes 200] [--seed 1000000] \\
        [--variants default:off,default:plan,default:plan+map,greedy:off,greedy:plan+map] [--oracle] [--json FILE]

Each variant is a policy in the learned slot of :class:`~hybridnav.agents.hybrid.HybridReachController`
(``default``: the scenario's default policy; ``greedy``: the hand-written greedy policy) and its options:
``off`` is the paper's hybrid (``PAPER_REACH_RULES``: the world's closest-first assignment, the paper's
circle round a stuck drone's obstacle), ``plan`` the joint target plan (``plan=True``,
:mod:`hybridnav.agents.reach_plan`), ``plan+map`` the plan and the detour on the known map
(``detour="map"``: the controller's default since issue 19), ``map`` the detour alone.
They fly the evaluation worlds ``1000000 + SEED + i`` (``hybridnav eval``'s seeds: develop with
``--seed 1000000`` or more).  Printed per variant: success and any-hit rates, mean cycles, the learned
share of all decisions (mode ``learned``; the rest are the rules' ``avoid``), and its success minus
the same policy's ``off`` with the 95 % paired bootstrap interval; then the default policy minus the
greedy one under the same options.  ``--oracle`` adds the oracle on the same worlds and counts the
episodes it wins that a variant loses.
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
from hybridnav.agents.hybrid import PAPER_REACH_RULES, HybridReachController
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.mission import run_episode
from hybridnav.world import new_world

#: the controller options of each variant's name
OPTIONS = {"off": PAPER_REACH_RULES, "plan": {"plan": True, "detour": "circle"},
           "map": {"plan": False, "detour": "map"}, "plan+map": {"plan": True, "detour": "map"}}


def play(cfg: ScenarioConfig, seeds: list[int], policy: Policy | None, options: dict[str, Any]
         ) -> list[dict[str, Any]]:
    """One record per episode (seed, success, dead, cycles, modes); ``policy`` None: the oracle."""
    out = []
    for s in seeds:
        if policy is None:
            ctrls = make_controllers(cfg, "oracle")
        else:
            ctrls = [HybridReachController(policy, **options) for _ in range(cfg.n_drones)]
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
    ap.add_argument("--variants", default="default:off,default:plan,default:plan+map,greedy:off,greedy:plan+map",
                    help="POLICY:OPTIONS, comma-separated; POLICY default or greedy, OPTIONS one of "
                         + ", ".join(OPTIONS))
    ap.add_argument("--oracle", action="store_true", help="also the oracle on the same worlds")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cfg = load_scenario(args.scenario)
    seeds = ev.episode_seeds(args.seed, args.episodes)
    variants = [v.split(":") for v in args.variants.split(",")]
    if any(len(v) != 2 or v[0] not in ("default", "greedy") or v[1] not in OPTIONS for v in variants):
        ap.error(f"--variants: each is POLICY:OPTIONS, POLICY default or greedy, OPTIONS one of {', '.join(OPTIONS)}")
    policies = {"default": default_policy(cfg), "greedy": greedy_policy(cfg)}
    runs: dict[str, list[dict[str, Any]]] = {}
    for name, opts in variants:
        t = time.perf_counter()
        key = f"{name}:{opts}"
        runs[key] = play(cfg, seeds, policies[name], OPTIONS[opts])
        print(f"  ({key}: {time.perf_counter() - t:.0f} s)", flush=True)
    if args.oracle:
        runs["oracle"] = play(cfg, seeds, None, {})
    print(f"{cfg.name} [hybrid] {args.episodes} episodes, seed {args.seed}")
    out: dict[str, Any] = {"scenario": cfg.name, "episodes": args.episodes, "seed": args.seed, "runs": {}}
    for key, recs in runs.items():
        m = summary(recs)
        line = (f"  {key:18s} success {m['success']:5.1f} %  any hit {m['any_hit']:4.1f} %  cycles {m['cycles']:6.1f}"
                f"  learned share {m['learned_share']:5.1f} %")
        base = runs.get(key.split(":")[0] + ":off")
        if not key.endswith(":off") and base is not None:
            d = ev.paired_difference_interval(recs, base, "success")
            m["success_diff"] = d
            line += f"  vs off {100 * d[0]:+.1f} points (95% {100 * d[1]:+.1f} to {100 * d[2]:+.1f})"
        if args.oracle and key != "oracle":
            lost = [r["seed"] for r, o in zip(recs, runs["oracle"], strict=True) if o["success"] and not r["success"]]
            m["oracle_wins"] = lost
            line += f"  oracle wins {len(lost)}"
        print(line, flush=True)
        out["runs"][key] = {"summary": m, "records": recs}
    for opts in OPTIONS:
        if f"default:{opts}" in runs and f"greedy:{opts}" in runs:
            d = ev.paired_difference_interval(runs[f"default:{opts}"], runs[f"greedy:{opts}"], "success")
            print(f"  {opts}: default minus greedy {100 * d[0]:+.1f} points "
                  f"(95% {100 * d[1]:+.1f} to {100 * d[2]:+.1f})")
            out[f"default_minus_greedy_{opts}"] = d
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=float)


if __name__ == "__main__":
    main()
