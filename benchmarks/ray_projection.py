"""How long ``make results`` would take on N cores: measured per-episode costs, simulated schedule.

    python benchmarks/ray_projection.py [--measure 3] [--episodes 200] [--chunk 10] [--task-ms 5]

For every run of ``make results`` (``hybridnav eval --paper`` then ``--learning``: each paper row,
each scenario's oracle, every reach row with its checkpoint and with ``--greedy``, alone and in the
hybrid) it plays one warm-up episode and then ``--measure`` timed ones in this process (one core,
one torch thread), giving that run's seconds per episode.  Then it schedules the job as
``hybridnav eval --ray`` does (each run cut into chunks of ``--chunk`` episodes; oracles first, then
the run with the most work left first; a free core takes the next chunk) over 1, 2, 8, 64 and 256
cores, each chunk costing its episodes plus ``--task-ms`` of Ray overhead (measure it with
benchmarks/ray_overhead.py), and prints the makespan beside the bound ``max(total / cores,
longest chunk)``.  The two documents are scheduled as one job (``make results`` runs them one
after another; together is what a cluster would do with both).

The machine a projection is measured on may be busy (a shared 2-core machine runs several times
slower than a quiet one): ``--scale-to-min M`` also prints the times scaled so that the 2-core
schedule takes M minutes, the wall time ``make results`` was measured at (165.7 + 19.7 min for
docs/results.md and docs/learning.md).  ``--save FILE`` keeps the measured costs, ``--costs FILE``
schedules saved ones without playing.

A few episodes per run give its cost to within the spread of its episodes' lengths (a search
episode varies threefold): the projection is an estimate, the schedule itself is exact.
"""

from __future__ import annotations

import argparse
import heapq
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def make_results_runs() -> list[tuple[str, str, bool]]:
    """(scenario, controller, greedy) of every run ``make results`` plays."""
    from hybridnav.agents import default_checkpoint
    from hybridnav.config import load_scenario
    from hybridnav.evaluation import paper_rows
    from hybridnav.learning_report import CONTROLLERS, reach_scenarios

    runs: list[tuple[str, str, bool]] = []
    rows = paper_rows()
    for r in rows:
        if (r.scenario, "oracle", False) not in runs:
            runs.append((r.scenario, "oracle", False))
    for r in rows:
        if (r.scenario, r.controller, False) not in runs:
            runs.append((r.scenario, r.controller, False))
    learning = []
    for scen in reach_scenarios():
        if default_checkpoint(load_scenario(scen)) is None:
            continue
        for c in CONTROLLERS:
            learning += [(scen, c, False), (scen, c, True)]
    # --learning plays some of --paper's runs again (its own reports folder): count them twice, as it does.
    return runs + learning


def measure(run: tuple[str, str, bool], k: int) -> float:
    from hybridnav.config import load_scenario
    from hybridnav.evaluation import EVAL_SEED_BASE, PolicySource, play_episode

    scen, controller, greedy = run
    cfg = load_scenario(scen)
    policy = PolicySource(greedy=greedy).build(cfg) if controller in ("hybrid", "learned") else None
    play_episode(cfg, controller, EVAL_SEED_BASE + 10_000, policy)  # warm-up: JIT, caches
    t = time.perf_counter()
    for i in range(k):
        play_episode(cfg, controller, EVAL_SEED_BASE + i, policy)
    return (time.perf_counter() - t) / k


def schedule(costs: list[tuple[str, float]], episodes: int, chunk: int, cores: int, task_s: float) -> float:
    """Makespan of the chunks on ``cores`` in :func:`hybridnav.cluster.play_runs`'s order."""
    order = sorted(costs, key=lambda c: (c[0] != "oracle", -c[1]))
    chunks = []
    for _, per_episode in order:
        left = episodes
        while left > 0:
            n = min(chunk, left)
            chunks.append(n * per_episode + task_s)
            left -= n
    free = [0.0] * cores
    heapq.heapify(free)
    end = 0.0
    for c in chunks:
        t = heapq.heappop(free) + c
        end = max(end, t)
        heapq.heappush(free, t)
    return end


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--measure", type=int, default=3, help="timed episodes per run")
    ap.add_argument("--episodes", type=int, default=200, help="episodes per run in the projection")
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--task-ms", type=float, default=5.0, help="Ray's overhead per task")
    ap.add_argument("--scale-to-min", type=float, default=None,
                    help="also scale the costs so that 2 cores take this many minutes (make results' measured wall)")
    ap.add_argument("--save", default=None, help="write the measured costs (JSON) here")
    ap.add_argument("--costs", default=None, help="schedule the costs an earlier --save wrote, without playing")
    args = ap.parse_args()
    costs: list[tuple[str, float]] = []
    if args.costs:
        saved = json.loads(Path(args.costs).read_text())
        costs = [(c["controller"], float(c["seconds_per_episode"])) for c in saved]
        print(f"{len(costs)} runs of make results, costs from {args.costs}")
    else:
        import torch

        torch.set_num_threads(1)
        runs = make_results_runs()
        print(f"{len(runs)} runs of make results; {args.measure} timed episodes each (after one warm-up), one core")
        saved = []
        for run in runs:
            sec = measure(run, args.measure)
            costs.append((run[1], sec))
            saved.append({"scenario": run[0], "controller": run[1], "greedy": run[2], "seconds_per_episode": sec})
            label = f"{run[0]} [{run[1]}{' --greedy' if run[2] else ''}]"
            print(f"  {label:58} {sec:7.3f} s/episode  -> {sec * args.episodes / 60:6.1f} min per {args.episodes}",
                  flush=True)
        if args.save:
            Path(args.save).write_text(json.dumps(saved, indent=1) + "\n")
    total = sum(c for _, c in costs) * args.episodes
    longest = max(c for _, c in costs) * min(args.chunk, args.episodes)
    print(f"\none core, all runs: {total / 60:.1f} min of episodes ({args.episodes} per run, chunks of {args.chunk}, "
          f"{args.task_ms:g} ms per task)")
    task_s = args.task_ms / 1000
    scale = 1.0
    if args.scale_to_min:
        # Costs (not the per-task overhead) scaled so that the 2-core schedule takes the given wall time.
        two = schedule(costs, args.episodes, args.chunk, 2, 0.0)
        scale = args.scale_to_min * 60 / two
        print(f"scaled: costs x {scale:.3f}, so that 2 cores take {args.scale_to_min:g} min")
    scaled = [(c, s * scale) for c, s in costs]
    print(f"{'cores':>6} {'simulated min':>14} {'bound min':>10} {'speed-up':>9}"
          + (f" {'scaled min':>11}" if args.scale_to_min else ""))
    one = schedule(costs, args.episodes, args.chunk, 1, task_s)
    for cores in (1, 2, 8, 64, 256):
        t = schedule(costs, args.episodes, args.chunk, cores, task_s)
        bound = max(total / cores, longest)
        line = f"{cores:>6} {t / 60:14.2f} {bound / 60:10.2f} {one / t:9.1f}"
        if args.scale_to_min:
            line += f" {schedule(scaled, args.episodes, args.chunk, cores, task_s) / 60:11.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
