"""PPO training with and without the program's own malloc settings (hybridnav/allocator.py), side by side.

    .venv/bin/python benchmarks/train_allocator.py [--steps 20000] [--scenario reach2d-obstacles] [--repeats 1]

Each run is a fresh ``python -m hybridnav.cli train`` process (what the README shows), with every
glibc ``MALLOC_*`` variable removed from its environment so that a Makefile's exports cannot help
either side: *tuned* is the program as shipped, *glibc defaults* the same with
``HYBRIDNAV_MALLOC_TUNING=0``.  Reported per run: wall time, user and system CPU time of the child
process, and the ratio defaults / tuned.  Runs alternate (defaults, tuned, defaults, ...) so load
from other processes falls on both.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one_run(scenario: str, steps: int, tuned: bool, workdir: Path) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["HYBRIDNAV_MALLOC_TUNING"] = "1" if tuned else "0"
    out = workdir / f"{'tuned' if tuned else 'default'}-{time.monotonic_ns()}.pt"
    # One held-out evaluation at the end only: the benchmark times training, not evaluation.
    cmd = [sys.executable, "-m", "hybridnav.cli", "train", scenario, "--steps", str(steps), "--out", str(out),
           "--eval-every", str(10 * steps), "--eval-episodes", "2", "--quiet"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"wall": wall, "user": after.ru_utime - before.ru_utime, "sys": after.ru_stime - before.ru_stime}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--scenario", default="reach2d-obstacles")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.repeats):
            for tuned in (False, True):
                r = one_run(args.scenario, args.steps, tuned, Path(d))
                runs[tuned].append(r)
                print(f"{'tuned (program sets mallopt)' if tuned else 'glibc defaults':<30} wall {r['wall']:6.1f} s  "
                      f"user {r['user']:6.1f} s  sys {r['sys']:6.1f} s", flush=True)

    def mean(tuned: bool, key: str) -> float:
        return sum(r[key] for r in runs[tuned]) / len(runs[tuned])

    print(f"\n{args.steps} agent-steps of {args.scenario}, mean of {args.repeats} run(s) each:")
    print(f"{'':<30} {'wall s':>8} {'user s':>8} {'sys s':>8}")
    for tuned, label in ((False, "glibc defaults"), (True, "tuned (program sets mallopt)")):
        print(f"{label:<30} {mean(tuned, 'wall'):8.1f} {mean(tuned, 'user'):8.1f} {mean(tuned, 'sys'):8.1f}")
    cpu = {t: mean(t, "user") + mean(t, "sys") for t in (False, True)}
    # On a shared machine wall time also holds the waits for a core; CPU time (user + system) does not.
    print(f"ratio defaults / tuned: wall {mean(False, 'wall') / mean(True, 'wall'):.2f}x, "
          f"CPU (user + system) {cpu[False] / cpu[True]:.2f}x, "
          f"system time {mean(False, 'sys') / max(mean(True, 'sys'), 1e-9):.1f}x")


if __name__ == "__main__":
    main()
