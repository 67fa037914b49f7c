"""How the hybrid's success and hits depend on the sensing range (imperfect sensing, issue 22).

    .venv/bin/python benchmarks/sensing_range.py [--scenario reach2d-obstacles-sensed] [--ranges 0 1 2 4 6 8]
                                                 [--episodes 100] [--seed 1000000] [--workers 1]

Plays the hybrid on the scenario with ``sensing_range`` set to each value (everything else, the
detection chance ``sensing_prob`` included, as the scenario says) and, side by side on the same
episodes, on the same scenario with full knowledge (``obstacle_knowledge = "full"``): one line per
range with success %, any-hit % and mean cycles, and the difference to full knowledge.  The default
seeds are development seeds (world seeds 2,000,000+), not the held-out ones of ``hybridnav eval``.
Why it matters: a straight approach at ``move_length`` cells per cycle gets about
``ceil(range / move_length)`` looks before it would enter a zone, each missing with chance
``1 - sensing_prob``.
"""

from __future__ import annotations

import argparse
import sys

from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.evaluation import evaluate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="reach2d-obstacles-sensed")
    ap.add_argument("--ranges", type=int, nargs="+", default=[0, 1, 2, 4, 6, 8])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        cfg = load_scenario(args.scenario)
        full = cfg.replace(obstacle_knowledge="full")
        runs = [("full knowledge", full)] + [(f"range {r}", cfg.replace(sensing_range=r)) for r in args.ranges]
        base = None
        print(f"{cfg.name}: hybrid, {args.episodes} episodes from seed offset {args.seed}, "
              f"sensing_prob {cfg.sensing_prob}, move_length {cfg.move_length}, obs_size {cfg.obs_size}")
        for label, c in runs:
            m = evaluate(c, "hybrid", episodes=args.episodes, seed=args.seed, workers=args.workers,
                         compare_oracle=False, progress=False).metrics
            if base is None:
                base = m["success_rate"]
            print(f"  {label:15s} success {100 * m['success_rate']:5.1f} %  any hit {100 * m['any_hit_rate']:5.1f} %  "
                  f"mean cycles {m['mean_cycles']:6.1f}  success - full {100 * (m['success_rate'] - base):+5.1f}")
    except HybridnavError as e:
        print(f"sensing_range: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
