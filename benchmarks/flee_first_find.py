"""The first find of a fleeing-target search: where it comes, what it leaves, what the routes expect then.

    .venv/bin/python benchmarks/flee_first_find.py [--groups 3] [--episodes 100] [--seed 1000000]
        [--workers 2] [--rescue J] [--no-folds]

Before the first detection the targets are static; the first find starts the flee.  This plays
``search2d-moving-groups-G`` on world seeds ``1,000,000 + seed + i`` (the default gives development
seeds 2,000,000+) with two hybrid controllers on the same worlds: ``passes`` (``flee_static="passes"``: the
greedy passes before the first find) and ``routes`` (``flee_static="routes"``: the routes from the start, the
default since 9c4984f; with ``--rescue J`` also ``flee_rescue=J``).  Both fly the controller's default folds
after the first find (``flee_folds``; ``--no-folds``: none, as before 9c4984f).  It prints

* per arm: found % (every target found), the mean cycle of the first find, the mean cycles after
  it, and the mean cycles of the episodes the arm solved;
* the episodes ``routes`` lost and ``passes`` solved: each escaped target's start height above the
  margin and column, and the height of the first find (its start row above the margin); then, per arm,
  every target that escaped: the span of their heights, and how many started in the outer thirds of
  the width;
* for ``routes``: the route planner's expected escapes at the first find (the pair of block routes it
  picks then, :func:`hybridnav.agents.flee.route_choice`'s own cost, both drones) in bands, against the
  share of those episodes that lost a target -- whether the planner's expectation tells the episodes
  that will lose a target from the others.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.agents import default_policy, flee  # noqa: E402
from hybridnav.agents.hybrid import HybridSearchController  # noqa: E402
from hybridnav.config import load_scenario  # noqa: E402
from hybridnav.mission import run_episode  # noqa: E402
from hybridnav.world import ESCAPED, REACHED, new_world  # noqa: E402

#: the bands of expected escapes the calibration is printed in
BANDS = ((0.0, 0.05), (0.05, 0.15), (0.15, 0.30), (0.30, float("inf")))


def expected_escapes(cfg, team: flee.FleeTeam, positions: dict[int, tuple[int, int]], cycle: int) -> float:  # type: ignore[no-untyped-def]
    """The expected escapes of the pair of block routes the planner picks now (two drones)."""
    d0 = team.start_density(cycle)
    if d0 is None or len(positions) != 2:
        return float("nan")
    strips = flee.strip_mass(cfg, d0)
    live = [i for i in range(len(strips)) if strips[i].sum() > flee.EPS]
    if not live:
        return 0.0
    drones = sorted(positions)
    # the planner's own tables (private: no public call returns a route's expected escapes)
    routes = flee._team_routes(cfg, strips, live, [positions[d] for d in drones], team.k(cycle), team.period,
                               flee.ROUTE)
    _, pick = flee._best(flee._pairs(routes, len(live), (0, 1)))
    return sum(float(routes.escaped[r, e].sum()) for r, e in (at for at in pick.values() if at is not None))


def episode(job: tuple[int, int, str, int, bool]) -> dict:
    """One episode of one arm: outcome, cycles, first find (cycle, heights), escaped heights, expectation."""
    groups, seed, arm, rescue, folds = job
    cfg = load_scenario(f"search2d-moving-groups-{groups}")
    kw: dict = {"flee_static": arm, **({} if folds else {"flee_folds": ()})}
    if arm == "routes" and rescue:
        kw["flee_rescue"] = rescue
    ctrls = [HybridSearchController(default_policy(cfg), **kw) for _ in range(cfg.n_drones)]
    world = new_world(cfg, seed)
    start = world.targets[0, :, :2].copy()
    m = cfg.margin
    first: dict = {}

    def on_cycle(_rec) -> None:  # type: ignore[no-untyped-def]
        team = ctrls[0].flee
        if first or team is None or team.t0 is None:
            return
        cycle = int(world.cycle[0])
        first["cycle"] = cycle
        first["heights"] = [int(start[t][1]) - m for t in np.flatnonzero(world.t_state[0] == REACHED)]
        if arm == "routes":
            pos = {d: (int(world.pos[0, d, 0]), int(world.pos[0, d, 1]))
                   for d in range(cfg.n_drones) if world.alive[0, d]}
            first["expect"] = expected_escapes(cfg, team, pos, cycle)

    r = run_episode(world, ctrls, seed=seed, on_cycle=on_cycle)
    escaped = [int(start[t][1]) - m for t in np.flatnonzero(world.t_state[0] == ESCAPED)]
    escaped_x = [int(start[t][0]) for t in np.flatnonzero(world.t_state[0] == ESCAPED)]
    return {"seed": seed, "arm": arm, "success": bool(r.success), "cycles": int(r.cycles),
            "first": first.get("cycle"), "first_h": first.get("heights", []), "escaped_h": escaped,
            "escaped_x": escaped_x, "expect": first.get("expect")}


def mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if xs else float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--groups", type=int, choices=(2, 3, 4), default=3)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1_000_000, help="world seeds 1,000,000 + seed + i")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--rescue", type=int, default=0, help="the routes arm's flee_rescue (default 0: none)")
    p.add_argument("--no-folds", action="store_true", help="both arms without folds (flee_folds=(), as before 9c4984f)")
    a = p.parse_args()
    if a.episodes < 1 or a.workers < 1 or a.seed < 0 or a.rescue < 0:
        p.error(f"--episodes and --workers must be at least 1, --seed and --rescue 0 or more; got {a.episodes}, "
                f"{a.workers}, {a.seed}, {a.rescue}")
    seeds = [1_000_000 + a.seed + i for i in range(a.episodes)]
    jobs = [(a.groups, s, arm, a.rescue, not a.no_folds) for arm in ("passes", "routes") for s in seeds]
    with Pool(a.workers) as pool:
        rows = pool.map(episode, jobs)
    by = {arm: {r["seed"]: r for r in rows if r["arm"] == arm} for arm in ("passes", "routes")}
    print(f"search2d-moving-groups-{a.groups}, {a.episodes} episodes, world seeds {seeds[0]}+"
          f"{f', routes with flee_rescue={a.rescue}' if a.rescue else ''}")
    print(f"{'arm':8} {'found %':>8} {'first find':>11} {'after it':>9} {'solved: cycles':>15}")
    for arm, eps in by.items():
        rs = list(eps.values())
        found = [r for r in rs if r["first"] is not None]
        print(f"{arm:8} {100 * mean([r['success'] for r in rs]):8.1f} {mean([r['first'] for r in found]):11.1f} "
              f"{mean([r['cycles'] - r['first'] for r in found]):9.1f} "
              f"{mean([r['cycles'] for r in rs if r['success']]):15.1f}")
    lost = [s for s in seeds if by["passes"][s]["success"] and not by["routes"][s]["success"]]
    won = [s for s in seeds if by["routes"][s]["success"] and not by["passes"][s]["success"]]
    print(f"routes lost and passes solved: {len(lost)} episodes; the other way: {len(won)}")
    for s in lost:
        r = by["routes"][s]
        print(f"  {s}: escaped from {r['escaped_h']} rows above the margin (columns {r['escaped_x']}), "
              f"first find at {r['first_h']}")
    cfg = load_scenario(f"search2d-moving-groups-{a.groups}")
    third = (cfg.width - 2 * cfg.margin) / 3
    for arm, eps in by.items():
        gone = [(x, h) for r in eps.values() for x, h in zip(r["escaped_x"], r["escaped_h"])]
        if gone:
            outer = sum(1 for x, _ in gone if not cfg.margin + third <= x < cfg.margin + 2 * third)
            print(f"{arm}, every escape: {len(gone)} targets, {min(h for _, h in gone)}-{max(h for _, h in gone)} "
                  f"rows above the margin, {outer} in the outer thirds of the width")
    ex = [(r["expect"], bool(r["escaped_h"])) for r in by["routes"].values()
          if r["expect"] is not None and not np.isnan(r["expect"])]
    if ex:
        print(f"routes, at the first find: expected escapes {mean([e for e, _ in ex]):.2f} per episode, "
              f"came {mean([len(r['escaped_h']) for r in by['routes'].values()]):.2f}")
        for lo, hi in BANDS:
            inside = [lost_one for e, lost_one in ex if lo <= e < hi]
            if inside:
                print(f"  expected {lo:.2f}-{hi:.2f}: {len(inside):3} episodes, a target lost in "
                      f"{100 * mean(inside):.0f} %")


if __name__ == "__main__":
    main()
