"""Same behaviour before and after a change: per-episode records of REV against the current tree.

    .venv/bin/python benchmarks/same_records.py --base REV [--episodes 3] [--seed 1005000] [--keep]
        [--runs SCENARIO:CONTROLLER[,CONTROLLER...] ... | --runs costly] [--cycles N]

A refactor must not change what a controller does.  This plays a fixed short list of runs (below:
one scenario per task kind, each with the controllers that apply) on the same world seeds twice:
in a temporary ``git worktree`` of ``REV`` and in this working tree (uncommitted changes included),
each in its own Python process with that tree first on the path.  It then compares, episode for
episode, the record ``hybridnav.evaluation.play_episode`` returns (the one ``hybridnav eval``
keeps) and a digest of the whole trajectory (every cycle's actions and modes, the drones' and
targets' positions and states after it).  Timings and revision stamps are not compared (records
hold none today; the keys in ``IGNORED`` are dropped should one appear).

``--runs`` plays other runs instead (``costly``: :data:`COSTLY_RUNS`, the sensing and fleet rows whose
episodes ``benchmarks/episode_cost.py`` times); ``--cycles N`` ends every episode after at most N
cycles (the scenario's ``max_cycles`` lowered, in both trees alike), so long episodes stay cheap to compare.

The seeds default to 1,005,000+ (the development episodes the search was tuned on; ``hybridnav
eval`` reports on 1,000,000+).  Prints one line per run, then ``identical`` or the first
difference; exit status 0 when every record is identical, 1 otherwise, 2 on bad arguments.
Cost on 2 shared cores: about 2 minutes per tree, most of it numba compiling in a fresh tree.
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

from base_tree import ROOT, base_commit, parse_runs

#: (scenario, controllers): one scenario per task kind, the controllers that apply to it
RUNS: list[tuple[str, tuple[str, ...]]] = [
    ("reach2d", ("hybrid", "learned")),
    ("reach2d-obstacles", ("hybrid", "learned")),
    ("reach3d-obstacles-8", ("hybrid", "learned")),
    ("search2d-groups-3", ("hybrid", "learned", "sweep")),
    ("search2d-moving-groups-3", ("hybrid", "learned", "sweep")),
]
#: ``--runs costly``: the imperfect-sensing and fleet rows of docs/beyond.md, each with the controllers its
#: row plays (the oracle, the hybrid, the sweep or the policy alone); with ``--cycles`` to keep them short
COSTLY_RUNS: list[tuple[str, tuple[str, ...]]] = [
    ("search2d-groups-2-falloff", ("hybrid", "sweep", "oracle")),
    ("search2d-obstacles-groups-2-sensed", ("hybrid", "sweep", "oracle")),
    ("search2d-fleet-4", ("hybrid", "sweep", "oracle")),
    ("reach3d-obstacles-20", ("hybrid", "learned", "oracle")),
    ("reach3d-obstacles-20-sensed", ("hybrid", "learned", "oracle")),
    ("reach3d-detour-obstacles-20", ("hybrid", "oracle")),
    ("reach3d-fleet-4", ("hybrid", "learned", "oracle")),
    ("reach2d-obstacles-sensed", ("hybrid", "learned", "oracle")),
]
#: record keys that may differ between two identical behaviours
IGNORED = frozenset({"wall_seconds", "seconds", "revision", "behaviour", "command"})

#: run inside each tree: argv[1] the runs (JSON), argv[2] the seeds (JSON), argv[3] the output file,
#: argv[4] the cycle cap (0: none).
#: It uses only names that exist in every revision compared (evaluation.play_episode and
#: PolicySource, mission.run_episode, agents.make_controllers, world.new_world).
CHILD = r"""
import dataclasses, hashlib, json, sys
import numpy as np
from hybridnav.agents import make_controllers
from hybridnav.config import load_scenario
from hybridnav.evaluation import PolicySource, play_episode
from hybridnav.mission import run_episode
from hybridnav.world import new_world

runs, seeds, out, cycles = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3], int(sys.argv[4])
result = {}
for scenario, controller in runs:
    cfg = load_scenario(scenario)
    if 0 < cycles < cfg.max_cycles:
        cfg = dataclasses.replace(cfg, max_cycles=cycles)
    policy = PolicySource().build(cfg) if controller in ("hybrid", "learned") else None
    episodes = []
    for seed in seeds:
        record = play_episode(cfg, controller, seed, policy)
        digest = hashlib.sha256()
        world = new_world(cfg, seed)

        def on_cycle(rec, world=world, digest=digest):
            for n in sorted(rec.decisions):
                d = rec.decisions[n]
                digest.update(f"{rec.cycle}:{n}:{int(d.action)}:{d.mode};".encode())
            for arr in (world.pos, world.targets, world.t_state, world.alive, world.assigned):
                digest.update(np.ascontiguousarray(arr).tobytes())

        run_episode(world, make_controllers(cfg, controller, policy=policy), seed=seed, on_cycle=on_cycle)
        episodes.append({"record": record, "trajectory": digest.hexdigest()})
    result[f"{scenario} [{controller}]"] = episodes
    print(f"  {scenario} [{controller}]: {len(episodes)} episode(s)", file=sys.stderr, flush=True)
with open(out, "w", encoding="utf-8") as f:
    json.dump(result, f)
"""


def play_in(tree: Path, runs: list[tuple[str, str]], seeds: list[int], cycles: int = 0) -> dict[str, Any]:
    """The records of ``runs`` on ``seeds`` played by the code of ``tree`` (a fresh process);
    ``cycles`` > 0 caps every episode's cycles."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="same-records-") as tmp:
        out = Path(tmp) / "records.json"
        proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(runs), json.dumps(seeds), str(out),
                               str(cycles)], cwd=tree, env=env)
        if proc.returncode:
            raise SystemExit(f"same_records: playing in {tree} failed (exit {proc.returncode})")
        return json.loads(out.read_text(encoding="utf-8"))


def first_difference(a: dict[str, Any], b: dict[str, Any]) -> str | None:
    """The first key on which two episode entries differ (IGNORED keys left out), else None."""
    ra = {k: v for k, v in a["record"].items() if k not in IGNORED}
    rb = {k: v for k, v in b["record"].items() if k not in IGNORED}
    for k in sorted(set(ra) | set(rb)):
        if ra.get(k) != rb.get(k):
            return f"seed {ra.get('seed', rb.get('seed'))}: {k} {ra.get(k)!r} (base) != {rb.get(k)!r} (here)"
    if a["trajectory"] != b["trajectory"]:
        return f"seed {ra.get('seed')}: same record, different trajectory"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the revision to compare with (a commit, branch or tag)")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per run (default 3)")
    ap.add_argument("--seed", type=int, default=1_005_000, help="first world seed (default 1005000)")
    ap.add_argument("--keep", action="store_true", help="leave the base worktree in place (its path is printed)")
    ap.add_argument("--runs", nargs="+", metavar="SCENARIO:CONTROLLERS",
                    help="runs to play instead of the default list, e.g. search2d-fleet-4:hybrid,sweep; "
                         "'costly' for the sensing and fleet rows (COSTLY_RUNS)")
    ap.add_argument("--cycles", type=int, default=0, help="end every episode after at most this many cycles "
                    "(default 0: the scenario's max_cycles)")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.seed < 0 or args.cycles < 0:
        ap.error("--episodes must be >= 1, --seed and --cycles >= 0")
    chosen = RUNS if not args.runs else [r for spec in args.runs for r in parse_runs(ap, spec, {"costly": COSTLY_RUNS})]
    commit = base_commit(ap, args.base)
    runs = [(s, c) for s, cs in chosen for c in cs]
    seeds = list(range(args.seed, args.seed + args.episodes))
    base_tree = Path(tempfile.mkdtemp(prefix="same-records-base-")) / "tree"
    subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(base_tree), commit], cwd=ROOT, check=True)
    try:
        print(f"base {args.base} ({commit[:10]}) in {base_tree}", file=sys.stderr)
        base = play_in(base_tree, runs, seeds, args.cycles)
        print(f"here: {ROOT}", file=sys.stderr)
        here = play_in(ROOT, runs, seeds, args.cycles)
    finally:
        if not args.keep:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_tree)], cwd=ROOT, check=False)
            base_tree.parent.rmdir()
    differ = 0
    for name in base:
        diffs = [d for a, b in zip(base[name], here.get(name, [])) if (d := first_difference(a, b))]
        if len(here.get(name, [])) != len(base[name]):
            diffs.insert(0, "a different number of episodes")
        differ += bool(diffs)
        print(f"{name:40s} {len(base[name])} episodes: " + ("identical" if not diffs else "DIFFERENT, " + diffs[0]))
    capped = f", at most {args.cycles} cycles each" if args.cycles else ""
    print(f"{len(base) - differ} of {len(base)} runs identical to {args.base} ({commit[:10]}) on world seeds "
          f"{seeds[0]}-{seeds[-1]}{capped}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
