"""PPO training with and without the program's own malloc settings (hybridnav/allocator.py), side by side.

    .venv/bin/python benchmarks/train_allocator.py [--steps 20000] [--scenario reach2d-obstacles] [--repeats 1]

Each run is a fresh ``python -m hybridnav.cli train`` process (what the README shows), with every
glibc ``MALLOC_*`` variable removed from its environment so that a Makefile's exports cannot help
either side: *tuned* is the program as shipped, *glibc defaults* the same with
``HYBRIDNAV_MALLOC_TUNING=0``; ``--with-make-env`` adds a third arm, the program's settings off and
the environment the Makefile exported before (what ``make train`` ran with).  Reported per run: wall
time, user and system CPU time of the child process, and the ratios to *tuned*.  Runs alternate
(defaults, tuned, defaults, ...) so load from other processes falls on each arm.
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


#: what the Makefile exported to every target before the program set its own
MAKE_ENV = {"MALLOC_MMAP_THRESHOLD_": "2000000000", "MALLOC_TRIM_THRESHOLD_": "4000000000", "MALLOC_ARENA_MAX": "2"}
LABELS = {"defaults": "glibc defaults", "tuned": "tuned (program sets mallopt)", "make": "Makefile's old exports"}


def one_run(scenario: str, steps: int, arm: str, workdir: Path) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["HYBRIDNAV_MALLOC_TUNING"] = "1" if arm == "tuned" else "0"
    if arm == "make":
        env.update(MAKE_ENV)
    out = workdir / f"{arm}-{time.monotonic_ns()}.pt"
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
    ap.add_argument("--with-make-env", action="store_true", help="also time the Makefile's old exports")
    args = ap.parse_args()
    arms = ["defaults", "tuned"] + (["make"] if args.with_make_env else [])
    runs: dict[str, list[dict[str, float]]] = {a: [] for a in arms}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.repeats):
            for arm in arms:
                r = one_run(args.scenario, args.steps, arm, Path(d))
                runs[arm].append(r)
                print(f"{LABELS[arm]:<30} wall {r['wall']:6.1f} s  user {r['user']:6.1f} s  sys {r['sys']:6.1f} s",
                      flush=True)

    def mean(arm: str, key: str) -> float:
        return sum(r[key] for r in runs[arm]) / len(runs[arm])

    print(f"\n{args.steps} agent-steps of {args.scenario}, mean of {args.repeats} run(s) each:")
    print(f"{'':<30} {'wall s':>8} {'user s':>8} {'sys s':>8}")
    for arm in arms:
        print(f"{LABELS[arm]:<30} {mean(arm, 'wall'):8.1f} {mean(arm, 'user'):8.1f} {mean(arm, 'sys'):8.1f}")
    cpu = {a: mean(a, "user") + mean(a, "sys") for a in arms}
    # On a shared machine wall time also holds the waits for a core; CPU time (user + system) does not.
    for arm in arms:
        if arm != "tuned":
            print(f"ratio {arm} / tuned: wall {mean(arm, 'wall') / mean('tuned', 'wall'):.2f}x, "
                  f"CPU (user + system) {cpu[arm] / cpu['tuned']:.2f}x, "
                  f"system time {mean(arm, 'sys') / max(mean('tuned', 'sys'), 1e-9):.1f}x")


if __name__ == "__main__":
    main()
