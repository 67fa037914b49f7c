"""CPU time of whole evaluation episodes: this tree against a base revision, side by side, same episodes.

    .venv/bin/python benchmarks/episode_cost.py [--base main] [--episodes 2] [--seed 0]
        [--runs SCENARIO:CONTROLLER[,CONTROLLER...] ... | --tables sensing fleets ...] [--greedy]

What ``hybridnav eval S --controller C --workers 1`` spends per episode, once with the code of
``--base`` (exported with ``git archive`` into a temporary folder) and once with this working tree
(uncommitted changes included), each in its own Python process, one after the other.  Each run
plays the evaluation seeds ``1,000,000 + seed + i`` through ``hybridnav.evaluation.play_episode``
(the call ``hybridnav eval`` makes in each worker), after one untimed episode of the same run
(world seed 999,999) that compiles or loads the numba kernels and fills the process's caches, as an
evaluation's first episode does: the base tree is a fresh export whose kernels are not compiled yet,
and a kernel first called after a find (the search posterior's) would otherwise be compiled inside a
timed episode.  Times are the process's CPU time
(``time.process_time``) per episode, so other jobs on a loaded machine count little; the ratio
here / base is the figure to read.  The records of the two trees are compared too: a speed-up must
leave every one of them as it was (``benchmarks/same_records.py`` compares whole trajectories).

The default runs are the costly ones of docs/beyond.md's ``sensing`` and ``fleets`` sections (each
row plays the oracle, the hybrid and the sweep or the policy alone on 200 episodes).  ``--greedy``
fills the learned slot with the hand-written greedy policy (the rows' greedy columns).  ``--tables``
plays every run of those sections of docs/beyond.md instead (``hybridnav.evaluation.beyond.row_requests``:
each row's oracle, hybrid, sweep or policy alone, and its baseline's hybrid; greedy runs use the greedy policy).
Prints one line per run and tree: episodes, cycles, mean CPU seconds per episode, the ratio, and
whether the records are the same; then the total over the runs.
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

from base_tree import ROOT, base_commit, export, parse_runs

#: (scenario, controllers): the sensing and fleet rows whose episodes cost most (docs/beyond.md)
RUNS: list[tuple[str, tuple[str, ...]]] = [
    ("search2d-fleet-16", ("hybrid", "sweep", "oracle")),
    ("search2d-groups-2-falloff", ("hybrid", "sweep", "oracle")),
    ("search2d-obstacles-groups-2-sensed", ("hybrid", "sweep", "oracle")),
    ("reach3d-fleet-16", ("hybrid", "learned", "oracle")),
    ("reach3d-obstacles-20", ("hybrid", "oracle")),
    ("reach3d-detour-obstacles-20", ("hybrid", "oracle")),
]

#: run inside each tree: argv[1] the runs (JSON: scenario, controller, greedy), argv[2] the seeds (JSON),
#: argv[3] the output file.  Only names that exist in every revision compared.
CHILD = r"""
import json, sys, time
from hybridnav.config import load_scenario
from hybridnav.evaluation import PolicySource, play_episode

runs, seeds, out = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
result = {}
for scenario, controller, greedy in runs:
    cfg = load_scenario(scenario)
    source = PolicySource(greedy=True) if greedy else PolicySource()
    policy = source.build(cfg) if controller in ("hybrid", "learned") else None
    play_episode(cfg, controller, 999_999, policy)
    times, records = [], []
    for seed in seeds:
        t = time.process_time()
        records.append(play_episode(cfg, controller, seed, policy))
        times.append(time.process_time() - t)
    name = f"{scenario} [{controller}{', greedy' if greedy else ''}]"
    result[name] = {"seconds": times, "records": records}
    print(f"  {name}: {sum(times) / len(times):.2f} s per episode", file=sys.stderr, flush=True)
with open(out, "w", encoding="utf-8") as f:
    json.dump(result, f)
"""


def time_in(tree: Path, runs: list[tuple[str, str, bool]], seeds: list[int]) -> dict[str, Any]:
    """The episode times and records of ``runs`` played by the code of ``tree`` (a fresh process)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="episode-cost-") as tmp:
        out = Path(tmp) / "times.json"
        proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(runs), json.dumps(seeds), str(out)],
                              cwd=tree, env=env)
        if proc.returncode:
            raise SystemExit(f"episode_cost: timing in {tree} failed (exit {proc.returncode})")
        return json.loads(out.read_text(encoding="utf-8"))


def table_runs(ap: argparse.ArgumentParser, tables: list[str]) -> list[tuple[str, str, bool]]:
    """Every run the sections ``tables`` of docs/beyond.md play (this tree's row_requests), each once."""
    sys.path.insert(0, str(ROOT))
    from hybridnav.errors import HybridnavError
    from hybridnav.evaluation.beyond import beyond_rows, beyond_table_keys, row_requests

    try:
        keys = beyond_table_keys(tables)
    except HybridnavError as e:
        ap.error(f"--tables: {e}")
    runs: dict[tuple[str, str, bool], None] = {}
    for r in beyond_rows(None):
        if r.table in keys:
            for q in row_requests(r):
                runs.setdefault((q.scenario, q.controller, bool(q.greedy)), None)
    return list(runs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="main", help="the revision to compare with (default main)")
    ap.add_argument("--episodes", type=int, default=2, help="timed episodes per run (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="world seeds 1,000,000 + SEED + i (default 0)")
    ap.add_argument("--runs", nargs="+", metavar="SCENARIO:CONTROLLERS",
                    help="runs instead of the default list, e.g. search2d-fleet-4:hybrid,sweep")
    ap.add_argument("--tables", nargs="+", metavar="TABLE",
                    help="every run of these sections of docs/beyond.md (sensing, fleets, ...) instead")
    ap.add_argument("--greedy", action="store_true", help="the greedy policy in the learned slot (with --runs "
                    "or the default list)")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.seed < 0:
        ap.error("--episodes must be >= 1 and --seed >= 0")
    commit = base_commit(ap, args.base)
    if args.runs and args.tables:
        ap.error("give --runs or --tables, not both")
    if args.tables:
        runs = table_runs(ap, args.tables)
    else:
        chosen = RUNS if not args.runs else [r for spec in args.runs for r in parse_runs(ap, spec)]
        runs = [(s, c, bool(args.greedy)) for s, cs in chosen for c in cs]
    seeds = [1_000_000 + args.seed + i for i in range(args.episodes)]
    with tempfile.TemporaryDirectory(prefix="episode-cost-base-") as tmp:
        export(commit, Path(tmp))
        print(f"base {args.base} ({commit[:10]})", file=sys.stderr)
        base = time_in(Path(tmp) / "tree", runs, seeds)
    print(f"here: {ROOT}", file=sys.stderr)
    here = time_in(ROOT, runs, seeds)
    print(f"world seeds {seeds[0]}-{seeds[-1]}, {args.episodes} episode(s) per run; CPU seconds per episode; "
          f"ratio here / base")
    print(f"{'run':54s} {'cycles':>7} {'base s':>8} {'here s':>8} {'ratio':>6}  same records")
    totals = [0.0, 0.0]
    for key in base:
        b, h = base[key], here[key]
        tb, th = sum(b["seconds"]) / len(b["seconds"]), sum(h["seconds"]) / len(h["seconds"])
        totals[0] += tb
        totals[1] += th
        cycles = sum(r["cycles"] for r in b["records"]) / len(b["records"])
        same = "yes" if b["records"] == h["records"] else "NO"
        print(f"{key:54s} {cycles:7.0f} {tb:8.2f} {th:8.2f} {th / tb:6.3f}  {same}")
    print(f"{'all runs, one episode each':54s} {'':7} {totals[0]:8.2f} {totals[1]:8.2f} {totals[1] / totals[0]:6.3f}")
    return 0 if all(base[k]["records"] == here[k]["records"] for k in base) else 1


if __name__ == "__main__":
    sys.exit(main())
