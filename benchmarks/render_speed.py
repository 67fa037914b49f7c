"""Frames per second of the rgb_array renderer beside the cost of the env step, on one core.

    .venv/bin/python benchmarks/render_speed.py [--seconds 3] [--size 400]

For each scenario, one PettingZoo parallel env (render_mode="rgb_array", random actions that
avoid forbidden cells, so that episodes last; reset when one ends) is timed two ways in the same
run, on the same states:
  step    env.step alone (the baseline: what training pays per cycle without frames);
  render  env.render() after each step (the frame of a changing state, trails included; a new
          episode's first frame also draws its obstacle layout, counted in).
The ratio says how many steps one frame costs.  ``layout ms`` is the cost of drawing a new
obstacle layout (once per episode).  The last row is SB3's path: the batched VecEnv's
get_images() (a frame per slot, 8 worlds x 2 drones) beside its step().
Times are the process's CPU time (time.process_time), so that other jobs on a shared machine do
not count; the process is pinned to one core.  The issue asks for >= 200 frames/s at 400 x 400
for a 2D world.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

SCENARIOS = ("reach2d-obstacles", "search2d-obstacles-groups-2", "reach3d-obstacles-8")


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})


clock = time.process_time


def safe_random(env, rng: np.random.Generator) -> dict[str, int]:  # type: ignore[no-untyped-def]
    """A random action per live drone among those that do not enter a forbidden cell (if any)."""
    from hybridnav.world import ACTION_DELTAS

    w, cfg = env.world, env.config
    acts = {}
    for a in env.agents:
        i = env.agent_name_mapping[a]
        ok = [k for k in range(cfg.n_actions)
              if not w.is_forbidden(0, w.pos[0, i] + ACTION_DELTAS[k, :cfg.dims] * cfg.move_length)]
        acts[a] = int(rng.choice(ok)) if ok else int(rng.integers(cfg.n_actions))
    return acts


def bench_env(scenario: str, size: int, seconds: float) -> tuple[float, float, float, tuple[int, ...]]:
    """(steps per second, frames per second, ms per new layout, frame shape) for one scenario."""
    import hybridnav
    from hybridnav.render import FrameRenderer
    from hybridnav.world import new_world

    env = hybridnav.make_env(scenario, render_mode="rgb_array", render_size=size)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t_step = t_render = 0.0
    steps = frames = 0
    shape: tuple[int, ...] = ()
    env.render()   # warm-up: numba kernels, the first layout
    start = clock()
    while clock() - start < seconds:
        if not env.agents:
            env.reset()
        acts = safe_random(env, rng)
        t0 = clock()
        env.step(acts)
        t1 = clock()
        frame = env.render()
        t2 = clock()
        t_step += t1 - t0
        t_render += t2 - t1
        steps += 1
        frames += 1
        shape = frame.shape
    r = FrameRenderer(env.config, size)
    layouts = [new_world(env.config, s).obstacles[0] for s in range(20)]
    t0 = clock()
    for obstacles in layouts:
        r.background(obstacles)
    return steps / t_step, frames / t_render, (clock() - t0) / len(layouts) * 1e3, shape


def bench_vecenv(size: int, seconds: float) -> tuple[float, float]:
    """(VecEnv steps per second, get_images calls per second), 8 worlds x 2 drones."""
    from hybridnav.vecenv import make_vec_env

    venv = make_vec_env("reach2d-obstacles", 8, seed=0, render_mode="rgb_array", render_size=size)
    venv.reset()
    rng = np.random.default_rng(0)
    venv.get_images()
    t_step = t_img = 0.0
    n = 0
    start = clock()
    while clock() - start < seconds:
        t0 = clock()
        venv.step(rng.integers(0, 4, venv.num_envs))
        t1 = clock()
        venv.get_images()
        t2 = clock()
        t_step += t1 - t0
        t_img += t2 - t1
        n += 1
    return n / t_step, n / t_img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds of measurement per row")
    ap.add_argument("--size", type=int, default=400, help="frame size in pixels")
    args = ap.parse_args()
    pin_one_core()
    print(f"one core, frame size {args.size}, {args.seconds:g} s CPU per row (load average "
          f"{os.getloadavg()[0]:.1f})")
    print(f"{'scenario':<30} {'frame':>11} {'steps/s':>9} {'frames/s':>9} {'us/step':>8} {'us/frame':>9} "
          f"{'frame/step':>10} {'layout ms':>9}")
    for name in SCENARIOS:
        sps, fps, layout_ms, shape = bench_env(name, args.size, args.seconds)
        print(f"{name:<30} {f'{shape[1]}x{shape[0]}':>11} {sps:>9.0f} {fps:>9.0f} {1e6 / sps:>8.1f} "
              f"{1e6 / fps:>9.1f} {sps / fps:>10.2f} {layout_ms:>9.2f}")
    vsps, ips = bench_vecenv(args.size, args.seconds)
    print(f"{'VecEnv 8x2 get_images (16 fr)':<30} {f'{args.size}x{args.size}':>11} {vsps:>9.0f} {ips * 16:>9.0f} "
          f"{1e6 / vsps:>8.1f} {1e6 / (ips * 16):>9.1f} {vsps / ips:>10.2f}")
    print("(VecEnv row: steps/s of step() for all 16 slots; frames/s counts each slot's frame; frame/step is "
          "one get_images() call against one step())")


if __name__ == "__main__":
    main()
