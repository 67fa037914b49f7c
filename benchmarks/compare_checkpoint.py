"""A checkpoint against the hand-written greedy policy on the same episodes, alone and in the hybrid.

    .venv/bin/python benchmarks/compare_checkpoint.py reach2d-obstacles --checkpoint PATH \\
        [--episodes 400] [--seed 1000000] [--controllers learned,hybrid] [--workers 1] [--set FIELD=VALUE]

For each controller both policies fly the learned slot on the evaluation worlds ``1000000 + SEED + i``
(``hybridnav eval``'s seeds; develop with ``--seed 1000000`` or more, never on ``--seed 0``'s episodes,
those of docs/learning.md).  Printed: success and any-hit rates, mean cycles, and the checkpoint's minus
greedy's with the 95 % paired bootstrap interval (``hybridnav.evaluation.paired_difference_interval``),
the interval docs/learning.md uses; then the per-move diagnostics of the policy alone
(``hybridnav diagnose``).  With ``--json FILE`` the figures are also written there.
"""

from __future__ import annotations

import argparse
import json
import time

from hybridnav import evaluation as ev
from hybridnav.agents import greedy_policy, load_policy
from hybridnav.cli import scenario_overrides
from hybridnav.config import load_scenario
from hybridnav.imitation import move_diagnostics


def _hits(records: list[dict]) -> list[dict]:  # type: ignore[type-arg]
    return [{"seed": r["seed"], "hit": r["dead"] > 0} for r in records]


def batched_alone(cfg, policy, seeds: list[int]) -> list[dict]:  # type: ignore[no-untyped-def, type-arg]
    """The policy alone (argmax, as the ``learned`` controller flies it) on every seed's world at once:
    one record per episode (seed, success, hit, cycles), the harness's worlds and decisions in a
    batch, many times faster than one episode at a time for a network (``--batched``)."""
    import numpy as np

    from hybridnav.world import new_world, observe, step

    w = new_world(cfg, list(seeds))
    running = np.ones(len(seeds), dtype=bool)
    actions = np.zeros(w.alive.shape, dtype=np.int64)
    while running.any():
        b, n = np.nonzero(w.alive & running[:, None])
        if b.size:
            actions[b, n] = np.asarray(policy.probs(observe(w, b, n))).argmax(axis=1)
        step(w, actions, running)
        running = ~w.done() & (w.cycle < cfg.max_cycles)
    ok, dead = w.success(), (~w.alive).sum(axis=1)
    return [{"seed": s, "success": bool(ok[i]), "dead": int(dead[i]), "cycles": int(w.cycle[i])}
            for i, s in enumerate(seeds)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--controllers", default="learned,hybrid")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--set", action="append", metavar="FIELD=VALUE",
                    help="scenario field override for both policies, e.g. --set obs_levels=5 --set obs_level_step=1")
    ap.add_argument("--no-diagnostics", action="store_true", help="skip the per-move diagnostics (slow in 3D)")
    ap.add_argument("--batched", action="store_true",
                    help="the policy alone only, all episodes in one batch (see batched_alone); no diagnostics")
    args = ap.parse_args()
    cfg = load_scenario(args.scenario, **scenario_overrides(args.set or []))
    if args.batched:
        seeds = ev.episode_seeds(args.seed, args.episodes)
        t = time.perf_counter()
        mine = batched_alone(cfg, load_policy(args.checkpoint, cfg), seeds)
        base = batched_alone(cfg, greedy_policy(cfg), seeds)
        s = ev.paired_difference_interval(mine, base, "success")
        h = ev.paired_difference_interval(_hits(mine), _hits(base), "hit")
        rate = {k: (100 * sum(r["success"] for r in v) / len(v), 100 * sum(r["dead"] > 0 for r in v) / len(v))
                for k, v in (("checkpoint", mine), ("greedy", base))}
        print(f"{cfg.name} [learned, batched] {args.episodes} episodes, seed {args.seed} "
              f"({time.perf_counter() - t:.0f} s)" + (f", overrides {' '.join(args.set)}" if args.set else ""))
        print(f"  success %   checkpoint {rate['checkpoint'][0]:.1f}  greedy {rate['greedy'][0]:.1f}  "
              f"difference {100 * s[0]:+.1f} points (95% {100 * s[1]:+.1f} to {100 * s[2]:+.1f})")
        print(f"  any hit %   checkpoint {rate['checkpoint'][1]:.1f}  greedy {rate['greedy'][1]:.1f}  "
              f"difference {100 * h[0]:+.1f} points (95% {100 * h[1]:+.1f} to {100 * h[2]:+.1f})", flush=True)
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"scenario": cfg.name, "overrides": args.set or [], "episodes": args.episodes,
                           "seed": args.seed, "checkpoint": mine, "greedy": base, "success_diff": s,
                           "hit_diff": h}, f, indent=1, default=float)
        return
    out: dict[str, object] = {"scenario": cfg.name, "checkpoint": args.checkpoint, "episodes": args.episodes,
                              "seed": args.seed, "overrides": args.set or []}
    for controller in args.controllers.split(","):
        t = time.perf_counter()
        mine = ev.evaluate(cfg, controller, args.episodes, args.seed, args.workers, checkpoint=args.checkpoint,
                           compare_oracle=False, progress=False)
        base = ev.evaluate(cfg, controller, args.episodes, args.seed, args.workers, greedy=True,
                           compare_oracle=False, progress=False)
        s = ev.paired_difference_interval(mine.records, base.records, "success")
        h = ev.paired_difference_interval(_hits(mine.records), _hits(base.records), "hit")
        c = ev.paired_difference_interval(mine.records, base.records, "cycles")
        m, g = mine.metrics, base.metrics
        print(f"{cfg.name} [{controller}] {args.episodes} episodes, seed {args.seed} ({time.perf_counter() - t:.0f} s)")
        print(f"  success %   checkpoint {100 * m['success_rate']:.1f}  greedy {100 * g['success_rate']:.1f}  "
              f"difference {100 * s[0]:+.1f} points (95% {100 * s[1]:+.1f} to {100 * s[2]:+.1f})")
        print(f"  any hit %   checkpoint {100 * m['any_hit_rate']:.1f}  greedy {100 * g['any_hit_rate']:.1f}  "
              f"difference {100 * h[0]:+.1f} points (95% {100 * h[1]:+.1f} to {100 * h[2]:+.1f})")
        print(f"  cycles      checkpoint {m['mean_cycles']:.1f}  greedy {g['mean_cycles']:.1f}  "
              f"difference {c[0]:+.1f} (95% {c[1]:+.1f} to {c[2]:+.1f})", flush=True)
        out[controller] = {"checkpoint": m, "greedy": g, "success_diff": s, "hit_diff": h, "cycles_diff": c}
    seed0 = ev.episode_seeds(args.seed, args.episodes)[0]
    judged = [] if args.no_diagnostics else [("checkpoint", load_policy(args.checkpoint, cfg)),
                                               ("greedy", greedy_policy(cfg))]
    for name, pol in judged:
        d = move_diagnostics(cfg, pol, args.episodes, seed0)
        out[f"diagnostics_{name}"] = d
        print(f"  moves of the {name} alone: oracle-optimal {100 * d['oracle_optimal']:.1f} %, worse than greedy's "
              f"best {100 * d['worse_than_greedy']:.1f} %, missed captures {100 * d['missed_capture']:.2f} %, "
              f"episodes with a hit {100 * d['any_hit_rate']:.1f} %", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, default=float)


if __name__ == "__main__":
    main()
