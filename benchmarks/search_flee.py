"""The flee planner against the lane sweep on the same episodes (Table 4's rows, and robustness).

    .venv/bin/python benchmarks/search_flee.py [--episodes 50] [--seed 1000000] [--groups 2 3 4]
        [--urgency 1600 ...] [--alpha 1.0] [--true-period 16] [--assumed-period 16] [--workers 1]
        [--no-estimate] [--no-lost] [--lookahead 0] [--opening] [--split] [--route 0 ...] [--hedge 0 ...]
        [--hedge-cover W ...] [--static-urgency S ...] [--static-routes [LO:HI ...]] [--length L ...]
        [--length-form last end ...] [--rescue J ...] [--rescue-passes] [--rescue-penalty Rr ...]
        [--routes-only] [--static-switch T|strip ...] [--folds H,H|none ...]

World seeds are ``1,000,000 + seed + i`` for episode i, as ``hybridnav eval --seed`` plays them.
For each group count and each planner setting (``--urgency`` values: the planner's knob): the
share of episodes with every target found, the mean cycles, and the cycle ratio against the lane
sweep on the same worlds (``--true-period``: the flee period the world runs; ``--assumed-period``
the one the planner is told, default the world's).  ``--no-estimate``: the planner keeps the period
it is told (no estimate from what the drones see); ``--no-lost``: after an escape it weighs mass as
before one; ``--lookahead N``: its N best passes are weighed with the pass after them
(hybridnav.agents.flee's PERIOD_RATIOS, LOST and LOOKAHEAD); ``--opening``: before the first find the static
prior-ordered sweep instead of the planner's own passes (``HybridSearchController(flee_opening=True)``);
``--split``: after the first find every other drone sweeps by plain mass rate (``flee_split=True``);
``--route R ...``: after the first find (until an escape) each drone flies the first pass of a route
over a block of strips, an escape costing R cycles (``flee_route=R``; 0: the greedy planner; without
the flag the controller's default, flee.ROUTE from 3 groups on); ``--hedge W ...``: the routes also
weigh, by W, the targets a flee twice as slow would still keep out (``flee_hedge=W``; 0: off; without
the flag the controller's default, flee.HEDGE), each strip flown over the hedge's rows only where that
pays; ``--hedge-cover W ...``: the same, every pass covering them (flee.HEDGE_SKIP off);
``--static-urgency S ...``: the urgency scale of the passes before the first find, while the targets are
static (``flee_static_urgency=S``; without the flag the controller's default, the same as ``--urgency``);
``--static-routes [LO:HI ...]``: one more row per (urgency, R, hedge) and band range (none given: one row
without bands), the routes flown before the first find too (``flee_static="routes"``), after the bands whose
lines are LO to HI rows above the margin (``flee_static_bands=(LO, HI)``; HI alone: 0 to HI); one row per
(urgency, R, hedge, static urgency);
``--length L ...``:
the routes also price the episode's length, L times the cycles of the form ``--length-form`` gives
(``flee_length=L``, ``flee_length_form``: ``last``, the expected cycle of the last catch; ``end``, the later
route's end; 0: off; without the flag the controller's default, flee.LENGTH); one row per (urgency, R, hedge,
static phase, length form, L), L = 0 once.
``--rescue J ...``: one row per J for every row of the routes from the start (``--static-routes``; with
``--rescue-passes`` for main's static passes too): after the first find (until an escape) one drone may first
fly a drift pass along one of the J lowest bands of start rows with unseen mass, sinking with the flee, where the
routes' own cost says it pays (``flee_rescue=J``; 0: off, the row without it); ``--rescue-penalty Rr ...``: one
row per Rr, an expected escape costing Rr cycles in that choice (``flee_rescue_penalty``; without it the routes' R).
``--routes-only`` (with ``--static-routes``): leave out the rows of the greedy static passes (the first planner
row is then the first of the routes from the start).  The routes from the start are the controller's default
(flee.STATIC); the rows without ``--static-routes`` fly the greedy passes before the first find (``passes`` in
their name).
``--static-switch T ...``: one more row per T, main's greedy passes before the first find until cycle T and the
routes (as ``--static-routes`` flies them) from T until the find (``flee_static_switch=T``); ``strip``: the routes
at every replan where the greedy choice would fly a strip.
``--folds H,H ...``: one row per list of heights above the margin (``none``: the empty list), each route's block
also flown folded at one of them once the flee is on, out along the rows below and back along the rows above,
where the route's cost says it pays (``flee_folds``; without the flag the controller's default, flee.FOLDS).
Each row also gives the mean targets found per episode, the planner's and the sweep's, the cycle
ratio over the episodes both controllers solved (``both``: where the savings are not rescues), and,
episode by episode, how many it solved that the sweep did not and the other way (``+/- sweep``), and
the same against the group's first planner row with the ratio of their total cycles (``+/- first``).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def bands_arg(text: str) -> tuple[int, int]:
    """``LO:HI`` (or ``HI``: 0 to HI) rows above the margin, for ``--static-routes``."""
    try:
        lo, hi = (int(v) for v in text.split(":")) if ":" in text else (0, int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a band range must be LO:HI or HI (whole rows), got {text!r}") from None
    if not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"a band range must have 0 <= LO <= HI, got {text!r}")
    return lo, hi


def switch_arg(text: str) -> int | str:
    """A cycle (whole, >= 0) or ``strip``, for ``--static-switch``."""
    if text == "strip":
        return text
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"a switch must be a cycle >= 0 or 'strip', got {text!r}")
    return int(text)


def episode(args: tuple) -> tuple[int, bool, int, float]:
    """(cycles, every target found, targets found, wall seconds) of one episode."""
    (groups, kind, seed, true_period, assumed, urgency, alpha, design, opening, split, route, hedge, static,
     length, rescue, folds) = args
    rescue, rescue_penalty = rescue
    static, static_plan, static_bands, static_switch = static
    from hybridnav.agents import default_policy, flee, make_controllers
    from hybridnav.agents.hybrid import HybridSearchController
    from hybridnav.config import load_scenario
    from hybridnav.mission import run_episode
    from hybridnav.world import new_world

    flee.PERIOD_RATIOS, flee.LOST, flee.LOOKAHEAD = design
    hedge, flee.HEDGE_SKIP = hedge if hedge is not None else (None, True)
    cfg = load_scenario(f"search2d-moving-groups-{groups}")
    if true_period is not None:
        cfg = cfg.replace(flee_period=true_period)
    if kind == "sweep":
        ctrls = make_controllers(cfg, "sweep")
    else:
        pol = default_policy(cfg)
        ctrls = [HybridSearchController(pol, flee_period=assumed, urgency=urgency, flee_alpha=alpha,
                                        flee_opening=opening, flee_split=split,
                                        flee_route=route, flee_hedge=flee.HEDGE if hedge is None else hedge,
                                        flee_static_urgency=static, flee_static=static_plan,
                                        flee_static_bands=static_bands, flee_rescue=rescue,
                                        flee_rescue_penalty=rescue_penalty, flee_static_switch=static_switch,
                                        **({} if folds is None else {"flee_folds": folds}),
                                        **({} if length is None else {"flee_length": length[0],
                                                                      "flee_length_form": length[1]}))
                 for _ in range(cfg.n_drones)]
    t0 = time.perf_counter()
    r = run_episode(new_world(cfg, seed), ctrls, seed=seed)
    return r.cycles, r.success, r.reached, time.perf_counter() - t0


def folds_arg(text: str) -> tuple[int, ...]:
    """Heights above the margin, comma-separated (``none``: no fold), for ``--folds``: checked here, as the
    controller checks ``flee_folds``, so a bad list is a usage error, not a traceback in a worker."""
    from hybridnav.agents import flee
    if text == "none":
        return ()
    try:
        hs = tuple(int(v) for v in text.split(","))
    except ValueError:
        hs = ()
    if not hs or len(hs) > flee.MAX_FOLDS or any(not 1 <= h <= 10_000 for h in hs):
        raise argparse.ArgumentTypeError(f"{text!r}: give 1 to {flee.MAX_FOLDS} heights above the margin (rows, 1 "
                                         f"to 10000) separated by commas, e.g. 32,64, or none")
    return hs


def flee_forms() -> tuple[str, ...]:
    from hybridnav.agents import flee
    return flee.LENGTH_FORMS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--groups", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--urgency", type=float, nargs="+", default=[1600.0])
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--true-period", type=int, default=None)
    ap.add_argument("--assumed-period", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-estimate", action="store_true")
    ap.add_argument("--no-lost", action="store_true")
    ap.add_argument("--lookahead", type=int, default=None)
    ap.add_argument("--opening", action="store_true")
    ap.add_argument("--split", action="store_true")
    ap.add_argument("--route", type=float, nargs="+", default=[None])
    ap.add_argument("--hedge", type=float, nargs="+", default=[None])
    ap.add_argument("--hedge-cover", type=float, nargs="+", default=[])
    ap.add_argument("--static-urgency", type=float, nargs="+", default=[None])
    ap.add_argument("--static-routes", nargs="*", default=None, type=bands_arg)
    ap.add_argument("--length", type=float, nargs="+", default=[None])
    ap.add_argument("--length-form", nargs="+", choices=flee_forms(), default=["last"])
    ap.add_argument("--rescue", type=int, nargs="+", default=[])
    ap.add_argument("--rescue-passes", action="store_true")
    ap.add_argument("--rescue-penalty", type=float, nargs="+", default=[None])
    ap.add_argument("--routes-only", action="store_true")
    ap.add_argument("--static-switch", type=switch_arg, nargs="+", default=[])
    ap.add_argument("--folds", type=folds_arg, nargs="+", default=[None])
    args = ap.parse_args()
    if any(w is not None and not 0 <= w <= 1e3 for w in args.length):
        ap.error("--length must be between 0 and 1000")
    if any(not 0 <= j <= 100 for j in args.rescue):
        ap.error("--rescue must be between 0 and 100 (bands)")
    if any(rp is not None and not 0 <= rp <= 1e6 for rp in args.rescue_penalty):
        ap.error("--rescue-penalty must be between 0 and 1000000 (cycles an escape costs)")
    if args.routes_only and args.static_routes is None:
        ap.error("--routes-only needs --static-routes (it leaves out the static passes' rows)")
    from hybridnav.agents import flee
    design = ((1.0,) if args.no_estimate else flee.PERIOD_RATIOS, flee.LOST and not args.no_lost,
              flee.LOOKAHEAD if args.lookahead is None else args.lookahead)
    # (weight, skip the hedge's rows where they do not pay); None: the controller's default
    hedges = [None if w is None else (w, True) for w in args.hedge] + [(w, False) for w in args.hedge_cover]
    if args.hedge == [None] and args.hedge_cover:
        hedges = hedges[1:]
    # (weight, form); None: the controller's default; a weight of 0 is played once (the form does not matter)
    lengths: list[tuple[float, str] | None] = []
    for w in args.length:
        for form in ([args.length_form[0]] if w is None or w == 0 else args.length_form):
            lengths.append(None if w is None else (w, form))
    seeds = [1_000_000 + args.seed + i for i in range(args.episodes)]
    print(f"{args.episodes} episodes, world seeds {seeds[0]}+, true period {args.true_period or 'scenario'}, "
          f"assumed {args.assumed_period or 'true'}, alpha {args.alpha}, periods x{design[0]}, lost {design[1]}, "
          f"lookahead {design[2]}, "
          f"opening {'prior-ordered sweep' if args.opening else 'planner'}, split {args.split}")
    print(f"{'groups':>6} {'planner':>20} {'found %':>8} {'cycles':>8} {'ratio':>6} {'targets':>7} {'s/ep':>6} "
          f"{'both':>9} {'+/- sweep':>9} {'+/- first, cycles':>17}")
    pool = mp.Pool(args.workers) if args.workers > 1 else None
    run = pool.map if pool else (lambda f, xs: list(map(f, xs)))
    for g in args.groups:
        sweep = run(episode, [(g, "sweep", s, args.true_period, None, 0.0, 0.0, design, False, False, 0.0, None,
                               (None, "passes", None, None), None, (0, None), None) for s in seeds])
        sc = np.array([r[0] for r in sweep], float)
        print(f"{g:>6} {'lane sweep':>20} {100 * np.mean([r[1] for r in sweep]):8.1f} {sc.mean():8.1f} "
              f"{1.0:6.3f} {np.mean([r[2] for r in sweep]):7.2f} {np.mean([r[3] for r in sweep]):6.2f}", flush=True)
        first = None
        lows = [] if args.static_routes is None else args.static_routes or [None]
        statics = ([] if args.routes_only else [(st, "passes", None, None) for st in args.static_urgency]) + [
            (None, "routes", low, None) for low in lows] + [(None, "passes", None, t) for t in args.static_switch]
        # (static phase, rescue): without --rescue, the rescue off (the controller's default, flee.RESCUE)
        rescued = [j for j in args.rescue if j > 0]
        phases = [(st, (j, rp)) for st in statics
                  for j in [0] + (rescued if st[1] == "routes" or args.rescue_passes else [])
                  for rp in ([None] if j == 0 else args.rescue_penalty)]
        for u, route, hedge, (static, rescue), length, folds in [
                (u, r, w, ph, ln, fo) for u in args.urgency for r in args.route for w in hedges for ph in phases
                for ln in lengths for fo in args.folds]:
            rows = run(episode, [(g, "hybrid", s, args.true_period, args.assumed_period, u, args.alpha, design,
                                  args.opening, args.split, route, hedge, static, length, rescue, folds)
                                 for s in seeds])
            hc = np.array([r[0] for r in rows], float)
            both = np.array([r[1] and s[1] for r, s in zip(rows, sweep)], bool)
            both_ratio = f"{hc[both].sum() / sc[both].sum():.3f} ({int(both.sum())})" if both.any() else "-"
            name = (f"S={u:g}" + (f" R={route:g}" if route is not None else "")
                    + (f" W={hedge[0]:g}{'' if hedge[1] else ' cover'}" if hedge is not None else "")
                    + (f" Ss={static[0]:g}" if static[0] is not None else "")
                    + (f" static routes{f' bands {static[2][0]}:{static[2][1]}' if static[2] else ''}"
                       if static[1] == "routes" else " passes" if flee.STATIC != "passes" and static[3] is None
                       else "")
                    + (f" switch {static[3]}" if static[3] is not None else "")
                    + (f" L={length[0]:g}{'' if length[0] == 0 else ' ' + length[1]}" if length is not None else "")
                    + (f" rescue {rescue[0]}" + (f" Rr={rescue[1]:g}" if rescue[1] is not None else "")
                       if rescue[0] else "")
                    + ("" if folds is None else f" folds {','.join(map(str, folds)) or 'none'}"))
            # paired, episode by episode: found where the sweep (the first planner row) did not, and the other way
            ok, sok = np.array([r[1] for r in rows]), np.array([r[1] for r in sweep])
            first = (ok, hc) if first is None else first
            vs = f"+{int((ok & ~first[0]).sum())}/-{int((first[0] & ~ok).sum())} {hc.sum() / first[1].sum():.3f}"
            print(f"{g:>6} {name:>20} {100 * np.mean([r[1] for r in rows]):8.1f} {hc.mean():8.1f} "
                  f"{hc.sum() / sc.sum():6.3f} {np.mean([r[2] for r in rows]):7.2f} "
                  f"{np.mean([r[3] for r in rows]):6.2f} {both_ratio:>9} "
                  f"{f'+{int((ok & ~sok).sum())}/-{int((sok & ~ok).sum())}':>9} {vs:>17}", flush=True)
    if pool:
        pool.close()


if __name__ == "__main__":
    main()
