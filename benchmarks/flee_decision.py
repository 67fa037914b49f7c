"""Decision time of the flee planner: this tree against a base revision, side by side, same episodes.

    .venv/bin/python benchmarks/flee_decision.py [--base main] [--groups 3 4] [--episodes 3]
        [--seed 1000000] [--lookahead 0 6] [--length L --length-form last] [--static routes]
        [--rescue J] [--rescue-penalty Rr] [--static-switch T|strip]

The supervisor asks every live drone for a decision each cycle (``mission.play_cycle``); with
fleeing targets the first drone's decision after a find, an escape or the end of a pass replans
every drone's pass (``hybridnav.agents.flee.choose_passes``), the others reuse it.  This times
each cycle's decisions, all drones together, on ``search2d-moving-groups-G`` (world seeds
``1,000,000 + seed + i``), for each ``--lookahead`` value (the module's ``LOOKAHEAD``: the passes
weighed with the one after them), once with the code of ``--base`` (exported with ``git archive``
into a temporary folder) and once with this working tree (uncommitted changes included), each in
its own Python process, one after the other.  The first episode of each process is played once
untimed (numba compiles the world's step), and the planner's shared cache is emptied before each
timed episode.  Times are the process's CPU time (``time.process_time``), so that other jobs on a
loaded machine do not count.  Where both trees make the same choices (the planner
only got faster) the two processes time the same decisions.

Prints per tree and setting: the cycles timed, the replanning cycles, the median and the largest
cycle of the replanning ones (ms), the mean cycle (ms), and the ratio of this tree's to the
base's (median and largest replanning cycle), with the episodes' outcome so a change of choices
shows; then the three largest replanning cycles of each, split by part (the flee period's estimate,
the picture's density, the passes' or routes' choice, the rest), each part's time without the parts
it calls.  CPU times still depend on the machine; the ratio is the figure to read.  ``--length L`` times this
tree's controllers with ``flee_length=L`` and ``flee_length_form`` (the routes' price of the episode's
length; the base's keep their defaults); ``--static routes`` with ``flee_static="routes"`` (routes from the
start), ``--rescue J`` with ``flee_rescue=J`` and ``--rescue-penalty Rr`` with ``flee_rescue_penalty=Rr`` (the
routes' rescue of a low band after the first find), ``--static-switch T|strip`` with ``flee_static_switch`` (main's
static passes until cycle T, then the routes until the first find).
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

#: run inside each tree: argv[1] the settings (JSON: groups, seeds, lookaheads), argv[2] the output file
CHILD = r"""
import json, sys, time
import numpy as np
from hybridnav.agents import default_policy, flee
from hybridnav.agents.hybrid import HybridSearchController
from hybridnav.config import load_scenario
from hybridnav.mission import run_episode
from hybridnav.world import new_world

spec, out = json.loads(sys.argv[1]), sys.argv[2]
result = {}
replans = [0]
real = flee.choose_passes

def counting(*args, **kwargs):
    replans[0] += 1
    return real(*args, **kwargs)

flee.choose_passes = counting
import hybridnav.agents.hybrid as hybrid
hybrid.choose_passes = counting

# each cycle's CPU time by part, exclusive (a part's time leaves out the parts it calls)
parts, stack = {}, []

def timed_part(owner, name, label):
    real = getattr(owner, name, None)
    if real is None:            # an older tree without this part
        return

    def part(*args, **kwargs):
        t = time.process_time()
        stack.append(0.0)
        try:
            return real(*args, **kwargs)
        finally:
            dt = time.process_time() - t
            inner = stack.pop()
            parts[label] = parts.get(label, 0.0) + dt - inner
            if stack:
                stack[-1] += dt
    setattr(owner, name, part)

timed_part(flee.FleeTeam, "estimate_period", "estimate")
timed_part(flee.FleeTeam, "start_density", "density")
timed_part(flee, "_route_passes", "plan")
timed_part(flee, "_choose_passes", "plan")
for groups in spec["groups"]:
    cfg = load_scenario(f"search2d-moving-groups-{groups}")
    policy = default_policy(cfg)
    run_episode(new_world(cfg, spec["seeds"][0]), [HybridSearchController(policy, **spec["kwargs"])
                                              for _ in range(cfg.n_drones)], seed=spec["seeds"][0])
    for lookahead in spec["lookaheads"]:
        flee.LOOKAHEAD = lookahead
        cycles, planned, outcome, splits = [], [], [], []
        for seed in spec["seeds"]:
            flee._SHARED.clear()          # the untimed episode's pictures would be reused
            ctrls = [HybridSearchController(policy, **spec["kwargs"]) for _ in range(cfg.n_drones)]
            timed = []

            class Timed:
                def __init__(self, c):
                    self.c = c

                def __getattr__(self, name):
                    return getattr(self.c, name)

                def decide(self, world, n, b=0):
                    before = replans[0]
                    if n == 0:
                        parts.clear()
                    t = time.process_time()
                    d = self.c.decide(world, n, b)
                    timed.append((n, time.process_time() - t, replans[0] > before, dict(parts)))
                    return d

            r = run_episode(new_world(cfg, seed), [Timed(c) for c in ctrls], seed=seed)
            outcome.append([r.cycles, bool(r.success), r.reached])
            # one cycle: every drone's decision, from drone 0's on
            per, plan, split = [], [], []
            for n, dt, re, by in timed:
                if n == 0 or not per:
                    per.append(0.0)
                    plan.append(False)
                    split.append({})
                per[-1] += dt
                plan[-1] = plan[-1] or re
                split[-1] = by          # the parts so far this cycle (cleared at drone 0)
            cycles += per
            planned += plan
            splits += split
        c, p = np.array(cycles), np.array(planned)
        top = [int(i) for i in np.argsort(-np.where(p, c, -1.0), kind="stable")[:min(3, int(p.sum()))]]
        result[f"{groups}/{lookahead}"] = {"cycles": len(c), "replans": int(p.sum()),
                                           "median_ms": 1e3 * float(np.median(c[p])) if p.any() else 0.0,
                                           "max_ms": 1e3 * float(c[p].max()) if p.any() else 0.0,
                                           "mean_ms": 1e3 * float(c.mean()), "outcome": outcome,
                                           "largest": [[1e3 * float(c[i]), {k: 1e3 * v for k, v in splits[i].items()}]
                                                       for i in top]}
        print(f"  groups {groups}, lookahead {lookahead}: {len(c)} cycles", file=sys.stderr, flush=True)
with open(out, "w", encoding="utf-8") as f:
    json.dump(result, f)
"""


def time_in(tree: Path, spec: dict[str, Any]) -> dict[str, Any]:
    """The decision times of ``spec`` played by the code of ``tree`` (a fresh process)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="flee-decision-") as tmp:
        out = Path(tmp) / "times.json"
        proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec), str(out)], cwd=tree, env=env)
        if proc.returncode:
            raise SystemExit(f"flee_decision: timing in {tree} failed (exit {proc.returncode})")
        return json.loads(out.read_text(encoding="utf-8"))


def this_tree(name: str) -> tuple[str, ...]:
    """A tuple of allowed values from this tree's flee module (the flags' choices are the controller's)."""
    sys.path.insert(0, str(ROOT))
    from hybridnav.agents import flee
    return tuple(getattr(flee, name))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="main", help="the revision to compare with (default main)")
    ap.add_argument("--groups", type=int, nargs="+", default=[3, 4], choices=[2, 3, 4])
    ap.add_argument("--episodes", type=int, default=3, help="episodes per setting (default 3)")
    ap.add_argument("--seed", type=int, default=1_000_000, help="world seeds 1,000,000 + SEED + i (default 1000000)")
    ap.add_argument("--lookahead", type=int, nargs="+", default=[0, 6], help="LOOKAHEAD values (default 0 6)")
    ap.add_argument("--length", type=float, default=None, help="this tree's flee_length (default: its default)")
    ap.add_argument("--length-form", default="last", choices=this_tree("LENGTH_FORMS"),
                    help="this tree's flee_length_form")
    ap.add_argument("--static", default=None, choices=this_tree("STATIC_PLANS"), help="this tree's flee_static")
    ap.add_argument("--rescue", type=int, default=None, help="this tree's flee_rescue (bands; 0: off)")
    ap.add_argument("--rescue-penalty", type=float, default=None, help="this tree's flee_rescue_penalty (cycles)")
    ap.add_argument("--static-switch", default=None, help="this tree's flee_static_switch (a cycle or strip)")
    args = ap.parse_args(argv)
    if (args.rescue or 0) < 0 or (args.rescue_penalty or 0) < 0:
        ap.error("--rescue and --rescue-penalty must be >= 0")
    if args.static_switch is not None and args.static_switch != "strip":
        if not args.static_switch.isdigit():
            ap.error(f"--static-switch must be a cycle >= 0 or strip, got {args.static_switch!r}")
        args.static_switch = int(args.static_switch)
    if args.episodes < 1 or args.seed < 0 or min(args.lookahead) < 0 or (args.length or 0) < 0:
        ap.error("--episodes must be >= 1, --seed, --lookahead and --length >= 0")
    commit = base_commit(ap, args.base)
    spec = {"groups": args.groups, "lookaheads": args.lookahead,
            "seeds": [1_000_000 + args.seed + i for i in range(args.episodes)], "kwargs": {}}
    with tempfile.TemporaryDirectory(prefix="flee-decision-base-") as tmp:
        export(commit, Path(tmp))
        print(f"base {args.base} ({commit[:10]})", file=sys.stderr)
        base = time_in(Path(tmp) / "tree", spec)
    print(f"here: {ROOT}", file=sys.stderr)
    if args.length is not None:
        spec["kwargs"] = {"flee_length": args.length, "flee_length_form": args.length_form}
    for name, value in (("flee_static", args.static), ("flee_rescue", args.rescue),
                        ("flee_rescue_penalty", args.rescue_penalty), ("flee_static_switch", args.static_switch)):
        if value is not None:
            spec["kwargs"][name] = value
    here = time_in(ROOT, spec)
    print(f"world seeds {spec['seeds'][0]}+, {args.episodes} episodes per setting; replanning cycles: median / "
          f"largest ms; ratio here / base")
    print(f"{'groups':>6} {'lookahead':>9} {'tree':>5} {'cycles':>7} {'replans':>7} {'median':>7} {'max':>7} "
          f"{'mean':>6} {'ratio med':>9} {'ratio max':>9}  same outcome")
    for key in base:
        g, la = key.split("/")
        b, h = base[key], here[key]
        for name, row in (("base", b), ("here", h)):
            ratio = (f"{h['median_ms'] / b['median_ms']:9.3f} {h['max_ms'] / b['max_ms']:9.3f}"
                     if name == "here" and b["median_ms"] > 0 else f"{'':9} {'':9}")
            same = ("yes" if h["outcome"] == b["outcome"] else "NO") if name == "here" else ""
            print(f"{g:>6} {la:>9} {name:>5} {row['cycles']:7d} {row['replans']:7d} {row['median_ms']:7.1f} "
                  f"{row['max_ms']:7.1f} {row['mean_ms']:6.2f} {ratio}  {same}")
    print("the largest replanning cycles (ms) by part: estimate = the flee period's estimate (every period's "
          "picture weighed), density = the picture's unfound density, plan = the passes or routes chosen, "
          "other = the rest (the pictures' updates, the moves)")
    for key in base:
        g, la = key.split("/")
        for name, row in (("base", base[key]), ("here", here[key])):
            cells = []
            for total, by in row.get("largest", []):
                named = " ".join(f"{k} {by[k]:.1f}" for k in ("estimate", "density", "plan") if k in by)
                cells.append(f"{total:.1f} ({named} other {total - sum(by.values()):.1f})")
            print(f"{g:>6} {la:>9} {name:>5}  " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
