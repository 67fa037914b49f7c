"""Training throughput in agent-steps/s: ``hybridnav``'s PPO training beside SB3's plain PPO, same machine, same run.

    .venv/bin/python benchmarks/train_throughput.py [--steps 65536] [--scenario reach2d-obstacles] [--repeats 1]

Three arms, each in a fresh process (so one's allocator state, imports and torch threads cannot help
another), all on the same batched environment (:class:`hybridnav.vecenv.HybridNavVecEnv`, 16 worlds)
and the paper's network (``sb3_policy_kwargs()``; SB3's own ``CnnPolicy`` needs 36x36 images and
the observation is 20x20):

* **ours**: ``hybridnav.training.train`` as ``hybridnav train`` runs it (one torch thread, the
  program's malloc settings, the progress callback; the held-out evaluation is pushed past the
  run and one 2-episode evaluation remains at the end);
* **sb3, our hyper-parameters**: ``stable_baselines3.PPO(...).learn()`` with the same rollout
  length, batch size and epochs, torch's default threads, glibc's default malloc: what a user
  writing plain SB3 code against our environment gets;
* **sb3 defaults**: the same with SB3's default hyper-parameters (``n_steps`` 2048, batch 64, 10
  epochs).

Each arm reports the agent-steps it ran (SB3 completes whole rollouts, so at least ``--steps``),
wall time, CPU time (user + system) of its process, and agent-steps per wall second and per CPU
second; then the ratios ours / each SB3 arm.  On a shared machine the per-CPU-second figure is the
stable one (wall time also counts waiting for a core).  Arms alternate when ``--repeats`` > 1.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARMS = {"ours": "ours (hybridnav train)", "sb3": "sb3 PPO, our hyper-parameters",
        "sb3-defaults": "sb3 PPO, SB3's defaults"}
N_WORLDS = 16


def _child(arm: str, scenario: str, steps: int, workdir: str) -> dict[str, float]:
    """One arm in this process; the timing starts after the imports."""
    import stable_baselines3  # noqa: F401  (import time is not training time)
    import torch  # noqa: F401

    from hybridnav.training import TrainConfig

    tc = TrainConfig(scenario=scenario, out=str(Path(workdir) / f"{arm}.pt"), steps=steps, n_worlds=N_WORLDS,
                     eval_every=10 * steps, eval_episodes=2)
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    if arm == "ours":
        from hybridnav.training import train

        train(tc, progress=False)
        done = steps
        # train() runs whole rollouts too: count what SB3 ran, read from the progress of its log.
        log = Path(workdir) / f"{arm}.logs" / "progress.csv"
        if log.is_file():
            import csv

            rows = list(csv.DictReader(log.open()))
            if rows and rows[-1].get("time/total_timesteps"):
                done = int(float(rows[-1]["time/total_timesteps"]))
    else:
        from stable_baselines3 import PPO

        from hybridnav.agents.learned import sb3_policy_kwargs
        from hybridnav.vecenv import HybridNavVecEnv

        env = HybridNavVecEnv(scenario, n_worlds=N_WORLDS, seed=0)
        hyper = ({} if arm == "sb3-defaults" else
                 {"n_steps": tc.n_steps, "batch_size": tc.batch_size, "n_epochs": tc.n_epochs,
                  "learning_rate": tc.learning_rate, "clip_range": tc.clip_range, "ent_coef": tc.ent_coef})
        model = PPO("MlpPolicy", env, policy_kwargs=sb3_policy_kwargs(), seed=0, verbose=0, device="cpu", **hyper)
        model.learn(total_timesteps=steps)
        done = int(model.num_timesteps)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"steps": float(done), "wall": wall, "cpu": cpu}


def one_run(arm: str, scenario: str, steps: int, workdir: Path) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, __file__, "--child", arm, "--scenario", scenario, "--steps", str(steps),
                          "--workdir", str(workdir)], env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=65_536, help="agent-steps per arm (at least; whole rollouts)")
    ap.add_argument("--scenario", default="reach2d-obstacles")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of {', '.join(ARMS)}")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--workdir", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, args.scenario, args.steps, args.workdir)))
        return
    arms = [a for a in args.arms.split(",") if a]
    bad = [a for a in arms if a not in ARMS]
    if bad or "ours" not in arms:
        ap.error(f"--arms must include 'ours' and name only {', '.join(ARMS)}, got {args.arms!r}")
    runs: dict[str, list[dict[str, float]]] = {a: [] for a in arms}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.repeats):
            for arm in arms:
                r = one_run(arm, args.scenario, args.steps, Path(d))
                runs[arm].append(r)
                print(f"  {ARMS[arm]:32s} {r['steps']:8.0f} agent-steps  wall {r['wall']:7.1f} s  "
                      f"cpu {r['cpu']:7.1f} s  {r['steps'] / r['wall']:7.0f} /s wall  "
                      f"{r['steps'] / r['cpu']:7.0f} /cpu-s", flush=True)
    rate = {a: (sum(r["steps"] for r in rs) / sum(r["wall"] for r in rs),
                sum(r["steps"] for r in rs) / sum(r["cpu"] for r in rs)) for a, rs in runs.items()}
    print(f"{args.scenario}, {N_WORLDS} worlds, {args.steps} agent-steps per arm, {args.repeats} run(s) each; "
          f"load average {os.getloadavg()[0]:.1f}")
    for arm in arms:
        line = f"  {ARMS[arm]:32s} {rate[arm][0]:7.0f} agent-steps/s wall, {rate[arm][1]:7.0f} per CPU-second"
        if arm != "ours":
            line += (f"; ours / this: {rate['ours'][0] / rate[arm][0]:.2f}x wall, "
                     f"{rate['ours'][1] / rate[arm][1]:.2f}x per CPU-second")
        print(line)


if __name__ == "__main__":
    main()
