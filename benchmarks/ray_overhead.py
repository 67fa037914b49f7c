"""Ray against today's local worker pool, side by side on the same CPUs.

    python benchmarks/ray_overhead.py [--episodes 6] [--cpus 2] [--names reach2d reach2d-obstacles ...]

Runs itself inside a network namespace with only loopback (``unshare -n``, root), where Ray keeps
to 127.0.0.1 (see tests/test_cluster.py).  Measures, in one run:

1. a ``--paper``-like batch (every paper row of the named scenarios and their oracles, E episodes
   each) through ``hybridnav eval --paper``'s local path (``--workers CPUS``), then through
   ``--ray`` on a Ray instance of CPUS CPUs started in this process: wall time of each, their
   ratio, and Ray's start-up apart;
2. one small single evaluation (20 episodes) both ways, Ray's start-up included: whether Ray could
   replace the local pool for ``--workers``;
   (``--ray-first`` swaps the order of the two batches, to see what a busy machine's drift does)
3. Ray's per-task overhead: empty tasks, sequential round trips and a burst of 400.

The figures of both paths are checked equal (the tables of the two documents).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
DEFAULT_NAMES = ["reach2d", "reach2d-obstacles", "reach2d-obstacles-euclidean", "reach3d-obstacles-4",
                 "search2d-groups-1", "search2d-groups-2"]


def noop() -> int:
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--cpus", type=int, default=2)
    ap.add_argument("--names", nargs="+", default=DEFAULT_NAMES)
    ap.add_argument("--ray-first", action="store_true", help="play the batch on Ray first, then locally")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.inside:
        inner = " ".join([sys.executable, str(Path(__file__).resolve()), "--inside", "--episodes",
                          str(args.episodes), "--cpus", str(args.cpus), *(["--ray-first"] if args.ray_first else []),
                          "--names", *args.names])
        # Token authentication off (loopback only): a local ray.init would otherwise write ~/.ray/auth_token,
        # which turns it on for every later `ray start` on the machine.
        env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="disabled", PYTHONPATH=str(REPO))
        return subprocess.call(["unshare", "-n", "bash", "-c", f"ip link set lo up && exec {inner}"], env=env)

    from hybridnav import cluster
    from hybridnav import evaluation as ev

    ev.store.behaviour_key = lambda: None  # nothing read back: every run is played, both ways (RunStore reads it there)
    work = Path(tempfile.mkdtemp(prefix="hnbench-", dir="/tmp"))
    try:
        n_runs = len({(r.scenario, r.controller) for r in ev.paper_rows(args.names)}) + len(set(args.names))
        print(f"batch: {n_runs} runs ({', '.join(args.names)}), {args.episodes} episodes each, {args.cpus} CPUs")
        import ray

        def run_local() -> float:
            t = time.perf_counter()
            ev.paper_report(episodes=args.episodes, workers=args.cpus, out=work / "local.md",
                            reports_dir=work / "local", progress=False, names=args.names)
            return time.perf_counter() - t

        def run_ray() -> tuple[float, float]:
            t = time.perf_counter()
            ray.init(num_cpus=args.cpus, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
                     _temp_dir=str(work / "ray"), object_store_memory=100 * 2**20)
            start = time.perf_counter() - t
            t = time.perf_counter()
            ev.paper_report(episodes=args.episodes, out=work / "ray.md", reports_dir=work / "ray", progress=False,
                            names=args.names, ray="auto")
            return start, time.perf_counter() - t

        if args.ray_first:
            start, on_ray = run_ray()
            local = run_local()
        else:
            local = run_local()
            start, on_ray = run_ray()
        table = lambda p: [ln for ln in p.read_text().splitlines() if ln.startswith("| ")]  # noqa: E731
        same = table(work / "local.md") == table(work / "ray.md")

        # One small evaluation: the local pool against Ray with its start-up (a fresh Ray each time).
        t = time.perf_counter()
        ev.evaluate("reach2d-obstacles", "hybrid", 20, 0, workers=args.cpus, progress=False, compare_oracle=False)
        small_local = time.perf_counter() - t
        ray.shutdown()
        t = time.perf_counter()
        ray.init(num_cpus=args.cpus, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
                 _temp_dir=str(work / "ray"), object_store_memory=100 * 2**20)
        ev.evaluate("reach2d-obstacles", "hybrid", 20, 0, progress=False, compare_oracle=False, ray="auto")
        small_ray = time.perf_counter() - t

        # Per-task overhead: empty tasks on the warm instance.
        task = ray.remote(num_cpus=1)(noop)
        ray.get([task.remote() for _ in range(2 * args.cpus)])  # workers up
        t = time.perf_counter()
        for _ in range(100):
            ray.get(task.remote())
        round_trip = (time.perf_counter() - t) / 100
        t = time.perf_counter()
        ray.get([task.remote() for _ in range(400)])
        burst = (time.perf_counter() - t) / 400
        cluster.disconnect()

        print(f"{'':44} {'local pool':>11} {'Ray':>9} {'Ray / local':>12}")
        print(f"{'--paper-like batch, wall s':44} {local:11.1f} {on_ray:9.1f} {on_ray / local:12.3f}")
        print(f"{'  the same, Ray start-up added':44} {local:11.1f} {on_ray + start:9.1f} "
              f"{(on_ray + start) / local:12.3f}")
        print(f"{'one 20-episode eval, start-up included, s':44} {small_local:11.1f} {small_ray:9.1f} "
              f"{small_ray / small_local:12.3f}")
        print(f"Ray start-up (ray.init, {args.cpus} CPUs): {start:.2f} s")
        print(f"Ray per-task overhead: {1000 * round_trip:.2f} ms per sequential round trip, "
              f"{1000 * burst:.2f} ms per task in a burst of 400 ({args.cpus} CPUs)")
        print(f"tables of the two documents identical: {same}")
        return 0 if same else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
