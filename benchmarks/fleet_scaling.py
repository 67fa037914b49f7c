"""The cost of one cycle as the fleet grows (2, 4, 8, 16 drones), per drone, side by side in one run.

    .venv/bin/python benchmarks/fleet_scaling.py [--family reach2d|reach3d|search2d] [--seconds 3] [--cycles 60]
    .venv/bin/python benchmarks/fleet_scaling.py --family reach3d --rules default,paper --no-env

For each fleet size of a scenario family (the 2-drone row is the paper's scenario, the others the
``<family>-fleet-N`` scenarios of issue 22):

(a) env step through the PettingZoo parallel API (``hybridnav.make_env``), random actions, resets
    included: agent-steps per second and microseconds per drone-step (as benchmarks/env_throughput.py);
    ``replay``: the same, replaying the hybrid's own missions of (b) (same seeds and actions), so
    the drones live as in a real mission instead of dying within a few random moves;
(b) the hybrid controller's decision: the time of ``Controller.decide`` per drone, over the cycles
    of real hybrid episodes (evaluation seeds 1000000 + i), the world's own step excluded; and the
    slowest cycle's decisions of all drones together (where a reach plan is searched).  ``--rules``
    (reach families): ``default`` is the hybrid as shipped (the joint target plan and the detour on
    the known map), ``paper`` the paper's rules (``PAPER_REACH_RULES``), each a row of its own in the
    same rounds, so the plan's cost reads side by side.  ``--no-env`` skips (a).

Each figure is the best of ``--rounds`` interleaved rounds, printed with its ratio against the
2-drone row measured in the same run (a ratio near 1 in the per-drone columns means the cost
grows linearly with the fleet). The process is pinned to one core, like
benchmarks/env_throughput.py, and every time is this process's CPU time (as in
benchmarks/render_speed.py): on a shared machine other jobs then slow it less than wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav import make_env  # noqa: E402
from hybridnav.agents import default_policy, make_controllers  # noqa: E402
from hybridnav.agents.hybrid import PAPER_REACH_RULES, HybridReachController  # noqa: E402
from hybridnav.config import load_scenario  # noqa: E402
from hybridnav.world import new_world, step  # noqa: E402

#: the 2-drone baseline of each family (the paper's scenario) and its fleet scenarios
FAMILIES = {
    "reach2d": ["reach2d-obstacles", "reach2d-fleet-4", "reach2d-fleet-8", "reach2d-fleet-16"],
    "reach3d": ["reach3d-obstacles-20", "reach3d-fleet-4", "reach3d-fleet-8", "reach3d-fleet-16"],
    "search2d": ["search2d-obstacles-groups-1", "search2d-fleet-4", "search2d-fleet-8", "search2d-fleet-16"],
}
EVAL_SEED = 1_000_000


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})


def env_rate(name: str, seconds: float) -> float:
    """(a): agent-steps per second through the PettingZoo parallel API, random actions."""
    env = make_env(name)
    env.reset(seed=0)
    n_actions = env.action_space(env.possible_agents[0]).n
    table = np.random.default_rng(0).integers(0, n_actions, (4096, len(env.possible_agents))).tolist()
    i = 0

    def burst() -> int:
        nonlocal i
        done = 0
        for _ in range(200):
            if not env.agents:
                env.reset()
            row = table[i % 4096]
            i += 1
            acts = {a: row[k] for k, a in enumerate(env.agents)}
            env.step(acts)
            done += len(acts)
        return done

    burst()   # warm-up: numba kernels, caches
    done, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        done += burst()
    return done / (time.process_time() - t0)


def decision_time(name: str, cycles: int, rules: str = "default"
                  ) -> tuple[float, float, int, int, list[tuple[int, list[list[int]]]]]:
    """(b): (seconds per drone decision, seconds of the slowest cycle's decisions, decisions timed,
    hits, the missions played as (seed, each cycle's actions of every drone)) over ``cycles`` cycles
    of hybrid missions; a finished mission is followed by the next evaluation seed.  ``rules``
    ``paper``: the reach hybrid with the paper's rules."""
    cfg = load_scenario(name)
    if rules == "paper" and cfg.task == "reach":
        pol = default_policy(cfg)
        controllers = [HybridReachController(pol, **PAPER_REACH_RULES) for _ in range(cfg.n_drones)]
    else:
        controllers = make_controllers(cfg, "hybrid")
    seed = EVAL_SEED
    world = new_world(cfg, seed)
    missions: list[tuple[int, list[list[int]]]] = [(seed, [])]
    actions = np.zeros((1, cfg.n_drones), dtype=np.int64)
    spent, worst, decisions, hits, played = 0.0, 0.0, 0, 0, 0
    warm = 3   # the first cycles build plans and compile kernels; they are not timed
    while played < cycles + warm:
        if world.done()[0] or world.cycle[0] >= cfg.max_cycles:
            hits += int((~world.alive[0]).sum())
            seed += 1
            world = new_world(cfg, seed)
            missions.append((seed, []))
            for c in controllers:
                c.reset()
        t0 = time.process_time()
        live = np.flatnonzero(world.alive[0])
        for n in live:
            actions[0, n] = controllers[n].decide(world, int(n), 0).action
        dt = time.process_time() - t0
        if played >= warm:
            spent += dt
            worst = max(worst, dt)
            decisions += len(live)
        missions[-1][1].append(actions[0].tolist())
        step(world, actions)
        played += 1
    hits += int((~world.alive[0]).sum())
    return spent / max(decisions, 1), worst, decisions, hits, missions


def replay_rate(name: str, missions: list[tuple[int, list[list[int]]]], seconds: float) -> float:
    """(a'): agent-steps per second through the PettingZoo parallel API replaying the hybrid's own
    missions (same seeds, same actions, so the same trajectories): the drones live as long as they
    do in a real mission, where random actions kill most of them within a few cycles."""
    env = make_env(name)

    def once() -> int:
        done = 0
        for seed, rows in missions:
            env.reset(seed=seed)
            for row in rows:
                if not env.agents:
                    break
                acts = {a: row[int(a.split("_")[1])] for a in env.agents}
                env.step(acts)
                done += len(acts)
        return done

    once()
    done, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        done += once()
    return done / (time.process_time() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--family", choices=sorted(FAMILIES), default="reach2d")
    p.add_argument("--seconds", type=float, default=3.0, help="timing window of each env measurement")
    p.add_argument("--cycles", type=int, default=60, help="hybrid cycles timed per fleet size")
    p.add_argument("--rounds", type=int, default=3,
                   help="rounds over all fleet sizes; each figure is the best of its rounds (a shared machine "
                        "only ever adds time)")
    p.add_argument("--rules", default="default",
                   help="comma-separated: default (the hybrid as shipped), paper (the paper's reach rules)")
    p.add_argument("--no-env", action="store_true", help="time the hybrid's decisions only, not the env")
    args = p.parse_args()
    rule_sets = args.rules.split(",")
    if not rule_sets or any(r not in ("default", "paper") for r in rule_sets):
        p.error(f"--rules: comma-separated default and/or paper, got {args.rules!r}")
    if "paper" in rule_sets and args.family == "search2d":
        p.error("--rules paper: the paper's reach rules need a reach family (reach2d, reach3d)")
    pin_one_core()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"family {args.family}; one core, CPU time; load average {load:.1f} at start")
    names = [(n, r) for n in FAMILIES[args.family] for r in rule_sets]
    nan = float("nan")
    rates: dict[tuple[str, str], list[float]] = {n: [] for n in names}
    replays: dict[tuple[str, str], list[float]] = {n: [] for n in names}
    decs: dict[tuple[str, str], list[tuple[float, float, int, int]]] = {n: [] for n in names}
    for _ in range(args.rounds):
        for key in names:   # interleaved: a slow spell of the machine touches every size alike
            name, rules = key
            per_decision, worst, decisions, hits, missions = decision_time(name, args.cycles, rules)
            decs[key].append((per_decision, worst, decisions, hits))
            if not args.no_env and rules == rule_sets[0]:
                rates[key].append(env_rate(name, args.seconds))
                replays[key].append(replay_rate(name, missions, args.seconds))
    rows = []
    for key in names:
        per_decision, _, decisions, hits = min(decs[key])
        worst = min(d[1] for d in decs[key])
        rows.append((key, load_scenario(key[0]), max(rates[key], default=nan), max(replays[key], default=nan),
                     per_decision, worst, decisions, hits))
    base_rate, base_replay, base_dec = rows[0][2], rows[0][3], rows[0][4]
    base_of = {r[0][1]: r[4] for r in rows if r[0][0] == names[0][0]}
    print(f"{'scenario':<30}{'rules':>8}{'drones':>7}{'targets':>8}{'obst.':>6}{'world':>12}"
          f"{'random: steps/s':>16}{'us/drone':>9}{'x2-dr.':>7}"
          f"{'replay: steps/s':>16}{'us/drone':>9}{'x2-dr.':>7}"
          f"{'hybrid ms/drone':>16}{'x2-dr.':>7}{'x paper':>8}{'ms/cycle':>9}{'worst cycle ms':>15}"
          f"{'decisions':>10}{'hits':>5}")
    paper = {r[0][0]: r[4] for r in rows if r[0][1] == "paper"}
    for (name, rules), cfg, rate, replay, per_decision, worst, decisions, hits in rows:
        world = "x".join(str(v) for v in cfg.shape)
        vs_paper = per_decision / paper[name] if name in paper else nan
        print(f"{name:<30}{rules:>8}{cfg.n_drones:>7}{cfg.n_targets:>8}{cfg.n_obstacles:>6}{world:>12}"
              f"{rate:>16,.0f}{1e6 / rate:>9.1f}{base_rate / rate:>6.2f}x"
              f"{replay:>16,.0f}{1e6 / replay:>9.1f}{base_replay / replay:>6.2f}x"
              f"{1e3 * per_decision:>16.3f}{per_decision / base_of.get(rules, base_dec):>6.2f}x{vs_paper:>7.2f}x"
              f"{1e3 * per_decision * cfg.n_drones:>9.1f}{1e3 * worst:>15.1f}{decisions:>10}{hits:>5}")
    print(f"best of {args.rounds} rounds; load average {os.getloadavg()[0]:.1f} at the end" if hasattr(os, "getloadavg")
          else f"best of {args.rounds} rounds")
    print("x2-drone: cost per drone against the 2-drone row of the same rules (1.00x = grows linearly with the "
          "fleet); x paper: against the paper's rules on the same scenario; ms/cycle = hybrid ms/drone x drones; "
          "worst cycle: the slowest cycle's decisions of all drones (best of the rounds)")


if __name__ == "__main__":
    main()
