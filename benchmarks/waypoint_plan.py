"""A human's waypoint and the reach plan: supervised missions where a human sends drone 0 to a point at the
start, played by the code of REV and by this tree on the same worlds and points.

    .venv/bin/python benchmarks/waypoint_plan.py --base REV [--scenario reach2d-obstacles] [--missions 30]
        [--seed 0]

Each mission is the supervisor's (``hybridnav.session.Session``: the default controller and shipped policy)
at world seed ``seed + k``: before the first cycle drone 0 is sent (``Session.set_target``) to the first
free cell drawn from ``numpy.random.default_rng(seed + k)``, as a person clicking the map would, and the
mission plays to its end.  Until issue 19's fix the reach plan counted that drone as available: it was
given targets it did not fly to, and when its waypoint ended the others still flew the plan made from where
it had been.  Prints each tree's success rate and mean cycles, the paired difference (this tree minus REV,
95 % paired bootstrap interval) and the missions won and lost.  Each tree plays in its own process with
that tree first on the path (REV's files by ``git archive``); the first run in a fresh tree compiles the
numba kernels (a minute or two on the shared cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from base_tree import ROOT, base_commit, export

#: run inside each tree: argv[1] scenario, argv[2] first seed, argv[3] missions, argv[4] output file.  Only
#: names every revision compared has (Session, set_target, step, world_copy, HybridnavError).
CHILD = r"""
import json, sys
import numpy as np
from hybridnav.errors import HybridnavError
from hybridnav.session import Session

scenario, seed0, missions, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
records = []
for seed in range(seed0, seed0 + missions):
    s = Session(scenario, seed, start_thread=False)
    cfg = s.world_copy().config
    rng = np.random.default_rng(seed)
    while True:
        point = [int(rng.integers(0, size)) for size in cfg.shape]
        try:
            s.set_target(0, point)
            break
        except HybridnavError:
            continue
    while True:
        w = s.world_copy()
        if w.done()[0] or w.cycle[0] >= cfg.max_cycles:
            break
        s.step(10)
    records.append({"seed": seed, "point": point, "success": bool(w.success()[0]), "cycles": int(w.cycle[0]),
                    "reached": int((w.t_state[0] != 0).sum())})
    s.close()
with open(out, "w", encoding="utf-8") as f:
    json.dump(records, f)
"""


def play_in(tree: Path, scenario: str, seed: int, missions: int) -> list[dict[str, Any]]:
    """The missions' records played by the code of ``tree`` (a fresh process)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="waypoint-plan-") as tmp:
        out = Path(tmp) / "records.json"
        proc = subprocess.run([sys.executable, "-c", CHILD, scenario, str(seed), str(missions), str(out)],
                              cwd=tree, env=env)
        if proc.returncode:
            raise SystemExit(f"waypoint_plan: playing in {tree} failed (exit {proc.returncode})")
        return list(json.loads(out.read_text(encoding="utf-8")))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the revision to compare with (a commit, branch or tag)")
    ap.add_argument("--scenario", default="reach2d-obstacles", help="a shipped reach scenario (default "
                    "reach2d-obstacles, the supervisor's default mission)")
    ap.add_argument("--missions", type=int, default=30, help="missions per tree (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="first world seed (default 0)")
    args = ap.parse_args(argv)
    if args.missions < 1 or args.seed < 0:
        ap.error("--missions must be >= 1 and --seed >= 0")
    sys.path.insert(0, str(ROOT))
    from hybridnav.config import load_scenario, scenario_names
    from hybridnav.evaluation import paired_difference_interval

    if args.scenario not in scenario_names() or load_scenario(args.scenario).task != "reach":
        ap.error(f"--scenario {args.scenario!r}: expected a shipped reach scenario")
    commit = base_commit(ap, args.base)
    with tempfile.TemporaryDirectory(prefix="waypoint-plan-base-") as tmp:
        export(commit, Path(tmp))
        print(f"base {args.base} ({commit[:10]})", file=sys.stderr, flush=True)
        base = play_in(Path(tmp) / "tree", args.scenario, args.seed, args.missions)
    print(f"here: {ROOT}", file=sys.stderr, flush=True)
    here = play_in(ROOT, args.scenario, args.seed, args.missions)
    n = len(here)
    for name, recs in ((f"{args.base} ({commit[:10]})", base), ("here", here)):
        print(f"{name:24s} success {100 * sum(r['success'] for r in recs) / n:5.1f} %, "
              f"mean cycles {sum(r['cycles'] for r in recs) / n:6.1f}")
    for key, scale, unit in (("success", 100.0, " points"), ("cycles", 1.0, " cycles")):
        d, lo, hi = paired_difference_interval(here, base, key=key)
        print(f"here - base, {key}: {scale * d:+.1f}{unit} "
              f"(95 % paired interval {scale * lo:+.1f} to {scale * hi:+.1f})")
    won = [r["seed"] for r, b in zip(here, base, strict=True) if r["success"] and not b["success"]]
    lost = [r["seed"] for r, b in zip(here, base, strict=True) if b["success"] and not r["success"]]
    print(f"{args.scenario}, seeds {args.seed}-{args.seed + n - 1}, drone 0 sent to a random point at cycle 0: "
          f"missions won here and lost at base {won or 'none'}; lost here and won at base {lost or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
