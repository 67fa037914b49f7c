"""Agent-steps per second on one core, measured side by side in one run.

    make bench            # or: .venv/bin/python benchmarks/env_throughput.py [--seconds 3]

(a) hybridnav through the PettingZoo parallel API, random actions;
(b) hybridnav's batched SB3 VecEnv (K worlds x 2 drones), random actions;
(c) the naive baseline: the same world stepped one world at a time with the pure-numpy
    reference implementation, each drone observed separately (what the compiled, batched path
    replaces);
(d) the closest peer, DSSE (PyPI ``dsse``, a PettingZoo drone search env), 2 drones, random
    actions (skipped with a note when it is not installed: ``pip install dsse``).
All on ``reach2d-obstacles`` except DSSE; the process is pinned to one core.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})


def timed(fn, seconds: float) -> float:
    """Run ``fn()`` (returns agent-steps done) repeatedly for ``seconds``; agent-steps per second."""
    fn()  # warm-up (numba compile / caches)
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        done += fn()
    return done / (time.perf_counter() - start)


def bench_parallel(seconds: float) -> float:
    import hybridnav

    env = hybridnav.make_env("reach2d-obstacles")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    table = rng.integers(0, 4, (4096, 2)).tolist()
    state = {"i": 0}

    def run() -> int:
        n = 0
        for _ in range(1000):
            if not env.agents:
                env.reset()
            row = table[state["i"] % 4096]
            state["i"] += 1
            acts = {a: row[k] for k, a in enumerate(env.agents)}
            env.step(acts)
            n += len(acts)
        return n

    return timed(run, seconds)


def bench_vecenv(seconds: float, n_worlds: int) -> float:
    from hybridnav.vecenv import make_vec_env

    v = make_vec_env("reach2d-obstacles", n_worlds=n_worlds, seed=0)
    v.reset()
    acts = np.random.default_rng(0).integers(0, 4, (64, v.num_envs))
    state = {"i": 0}

    def run() -> int:
        for _ in range(10):
            v.step(acts[state["i"] % 64])
            state["i"] += 1
        return 10 * v.num_envs

    return timed(run, seconds)


def bench_naive(seconds: float) -> float:
    from hybridnav.config import load_scenario
    from hybridnav.world import new_world, reset_world
    from hybridnav.world.dynamics import step_numpy
    from hybridnav.world.observe import observe_numpy

    cfg = load_scenario("reach2d-obstacles")
    w = new_world(cfg, 0)
    rng = np.random.default_rng(0)

    def run() -> int:
        n = 0
        for _ in range(200):
            if w.done()[0] or w.cycle[0] >= cfg.max_cycles:
                reset_world(w, 0)
            step_numpy(w, rng.integers(0, 4, (1, cfg.n_drones)))
            for d in np.flatnonzero(w.alive[0]):
                observe_numpy(w, [0], [d])
            n += cfg.n_drones
        return n

    return timed(run, seconds)


def bench_dsse(seconds: float) -> float | None:
    try:
        from DSSE import DroneSwarmSearch
    except ImportError:
        return None
    env = DroneSwarmSearch(grid_size=40, render_mode="ansi", drone_amount=2, timestep_limit=200,
                           person_amount=1, person_initial_position=(20, 20))
    opts = {"drones_positions": [(10, 10), (30, 30)]}
    env.reset(options=opts)
    rng = np.random.default_rng(0)

    def run() -> int:
        n = 0
        for _ in range(200):
            if not env.agents:
                env.reset(options=opts)
            acts = {a: int(rng.integers(0, 5)) for a in env.agents}
            env.step(acts)
            n += len(acts)
        return n

    return timed(run, seconds)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0, help="timing window per measurement")
    p.add_argument("--worlds", type=int, default=1024, help="K worlds in the batched VecEnv")
    args = p.parse_args()
    pin_one_core()
    rows = [
        ("(a) hybridnav PettingZoo parallel API", bench_parallel(args.seconds)),
        (f"(b) hybridnav batched VecEnv, K={args.worlds}", bench_vecenv(args.seconds, args.worlds)),
        ("(c) naive per-drone numpy loop (same world)", bench_naive(args.seconds)),
        ("(d) DSSE 1.1 parallel API, 2 drones", bench_dsse(args.seconds)),
    ]
    naive = rows[2][1]
    dsse = rows[3][1]
    print(f"{'agent-steps/s on one core':<48}{'rate':>12}{'x naive':>10}{'x DSSE':>9}")
    for name, rate in rows:
        if rate is None:
            print(f"{name:<48}{'not installed (pip install dsse)':>31}")
            continue
        vs_dsse = f"{rate / dsse:8.1f}x" if dsse else "      -"
        print(f"{name:<48}{rate:12,.0f}{rate / naive:9.1f}x{vs_dsse}")


if __name__ == "__main__":
    main()
