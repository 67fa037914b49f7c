"""An upper bound on the share of episodes of Table 4's worlds in which every target can be found.

    .venv/bin/python benchmarks/flee_bound.py [--episodes 200] [--seed 0] [--groups 1 2 3 4]

World seeds are ``1,000,000 + seed + i``, the episodes ``hybridnav eval --seed`` plays.  The bound
is an oracle that knows every target's cell and is given more than any drone has:

* before the first find the drones stand wherever they like, for free (the targets are static
  until then, so only where each drone is when the flee starts matters for what escapes);
* a find leaves the drone anywhere inside the detection window it made the find from;
* the flee's first move comes as late as the phase allows (``flee_period`` cycles after the find).

After the first find the targets flee by the world's rules (1 cell every ``flee_period`` cycles
toward y = 0, escape below the margin) and a drone moves 1 cell a cycle.  For every split of the
targets between the drones and every order, each drone's finds come as early as they can; the
episode counts as possible when some split and orders find every target before it escapes.  No
navigator can do better, so a controller's found % is at most this.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

Box = tuple[int, int, int, int]


def _gap(box: Box, x: int, y: int, r: int) -> int:
    """Cycles from anywhere in ``box`` to within ``r`` (Chebyshev) of (x, y), Manhattan moves."""
    x0, x1, y0, y1 = box
    gx = max(x0 - (x + r), (x - r) - x1, 0)
    gy = max(y0 - (y + r), (y - r) - y1, 0)
    return gx + gy


def _catch(box: Box, t: int, target: tuple[int, int], r: int, period: int, margin: int) -> tuple[int, Box] | None:
    """The earliest cycle (from the flee's start) a drone in ``box`` at ``t`` finds the target, and
    the box it is then in; None when the target escapes first."""
    x, y0 = target
    escape = period * (y0 - margin + 1)           # the move that takes it below the margin
    tau = t
    while tau < escape:
        y = y0 - tau // period
        if _gap(box, x, y, r) <= tau - t:
            return tau, (x - r, x + r, y - r, y + r)
        tau += 1
    return None


def possible(targets: list[tuple[int, int]], drones: int, r: int, period: int, margin: int) -> bool:
    """Whether some split of the targets among the drones, and some order for each, finds them all."""
    n = len(targets)
    for split in itertools.product(range(drones), repeat=n):
        ok = True
        for d in range(drones):
            mine = [targets[i] for i in range(n) if split[i] == d]
            if not mine:
                continue
            if not any(_route(list(order), r, period, margin) for order in itertools.permutations(mine)):
                ok = False
                break
        if ok:
            return True
    return False


def _route(order: list[tuple[int, int]], r: int, period: int, margin: int) -> bool:
    first = order[0]
    # stood at the first target's window when the flee starts: found at cycle 0
    box: Box = (first[0] - r, first[0] + r, first[1] - r, first[1] + r)
    t = 0
    for target in order[1:]:
        got = _catch(box, t, target, r, period, margin)
        if got is None:
            return False
        t, box = got
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--groups", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--period", type=int, default=None, help="the world's flee period (default: the scenario's)")
    args = ap.parse_args()
    from hybridnav.config import load_scenario
    from hybridnav.world import new_world

    print(f"{args.episodes} episodes, world seeds {1_000_000 + args.seed}+")
    for g in args.groups:
        cfg = load_scenario(f"search2d-moving-groups-{g}")
        if args.period is not None:
            cfg = cfg.replace(flee_period=args.period)
        ok = 0
        for i in range(args.episodes):
            w = new_world(cfg, 1_000_000 + args.seed + i)
            ts = [(int(x), int(y)) for x, y in w.targets[0][:, :2]]
            ok += possible(ts, cfg.n_drones, cfg.detect_radius, cfg.flee_period, cfg.margin)
        print(f"groups {g}: every target findable in at most {100 * ok / args.episodes:.1f}% of episodes "
              f"(flee period {cfg.flee_period})", flush=True)


if __name__ == "__main__":
    main()
