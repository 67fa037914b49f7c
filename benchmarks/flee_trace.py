"""Where the cycles of a fleeing-target search go: finds, escapes and the drones' travel, per episode.

    .venv/bin/python benchmarks/flee_trace.py [--groups 3] [--episodes 6] [--seed 1000000] [--route R]
        [--scenario NAME]

Plays ``search2d-moving-groups-G`` on world seeds ``1,000,000 + seed + i`` (the default, 1,000,000,
gives development seeds 2,000,000+), once with the lane sweep and once with the hybrid
(``--route R`` sets ``HybridSearchController(flee_route=R)``; 0 is the greedy pass-at-a-time
planner, left out the controller's default), and prints for each episode: its cycles and outcome,
the cycle of the first find (when the targets start to flee), each target's find (``F``) or escape
(``E``) with its cycle and starting cell, and the hybrid's drone-cycles by phase (before / after the
flee starts) and by what the drone panel says the drone does: ``pass`` (on a pass), ``travel``
(flying to one), ``other`` (the local search, the endgame, an avoid move).  The last line sums the
hybrid's counts over the episodes: the travel share after the flee starts is the figure docs/search.md
quotes ("Routes over several strips").

``--scenario NAME`` plays another fleeing-target scenario instead (e.g. the robustness row
``search2d-moving-groups-4-period32``, whose world flees every 32 cycles while the drones are told 16).
The hybrid's line also gives, for every target, the cycle at which its picture first counted the
target's start cell as holding no target while the target was still out (``L``: the picture lost it;
a wrong flee period does that), and the period the picture ends with.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.agents import default_policy, make_controllers  # noqa: E402
from hybridnav.agents.hybrid import HybridSearchController  # noqa: E402
from hybridnav.config import load_scenario  # noqa: E402
from hybridnav.errors import HybridnavError  # noqa: E402
from hybridnav.mission import CycleRecord, run_episode  # noqa: E402
from hybridnav.world import REACHED, new_world  # noqa: E402


def trace(scenario: str, seed: int, controller: str, route: float | None) -> tuple[str, Counter]:
    """One episode: its line and, for the hybrid, its drone-cycles by phase and activity."""
    cfg = load_scenario(scenario)
    if controller == "sweep":
        ctrls = make_controllers(cfg, "sweep")
    else:
        kw = {} if route is None else {"flee_route": route}
        ctrls = [HybridSearchController(default_policy(cfg), **kw) for _ in range(cfg.n_drones)]
    world = new_world(cfg, seed)
    start = world.targets[0, :, :2].copy()
    events: dict[int, tuple[int, str]] = {}
    first: list[int] = []
    counts: Counter = Counter()
    lost: dict[int, int] = {}
    m = cfg.margin

    def on_cycle(rec: CycleRecord) -> None:
        state = world.t_state[0]
        for t in range(cfg.n_targets):
            if state[t] != 0 and t not in events:
                events[t] = (int(world.cycle[0]), "F" if state[t] == REACHED else "E")
                if not first:
                    first.append(int(world.cycle[0]))
        if controller == "sweep":
            return
        team = ctrls[0].flee   # type: ignore[attr-defined]
        phase = "before" if team is None or team.t0 is None else "after"
        if team is not None and team.t0 is not None:
            low = m + team.k(int(world.cycle[0]))     # start rows below: counted escaped by the picture
            for t in range(cfg.n_targets):
                x, y = int(start[t][0]), int(start[t][1])
                if t not in events and t not in lost and (y < low or team.seen[x, y]):
                    lost[t] = int(world.cycle[0])
        for d in rec.decisions.values():
            what = "travel" if "flying to it" in d.reason else "pass" if "on the pass" in d.reason else "other"
            counts[f"{phase} {what}"] += 1

    r = run_episode(world, ctrls, seed=seed, on_cycle=on_cycle)
    finds = " ".join(f"{k}{c}@{int(start[t][0])},{int(start[t][1])}"
                     for t, (c, k) in sorted(events.items(), key=lambda e: e[1]))
    line = (f"{seed} {controller:6} cycles {r.cycles:5} success {int(r.success)} "
            f"first find {first[0] if first else '-'}  {finds}")
    if controller != "sweep":
        team = ctrls[0].flee   # type: ignore[attr-defined]
        line += "  lost " + (" ".join(f"L{c}@{int(start[t][0])},{int(start[t][1])}" for t, c in sorted(lost.items()))
                             or "none")
        line += f"  period {team.period if team is not None else '-'}"
    return line + (f"  {dict(counts)}" if counts else ""), counts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--groups", type=int, choices=(1, 2, 3, 4), default=3)
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--seed", type=int, default=1_000_000, help="world seeds 1,000,000 + seed + i")
    p.add_argument("--scenario", default=None, help="a fleeing-target scenario (default search2d-moving-groups-G)")
    p.add_argument("--route", type=float, default=None,
                   help="the hybrid's flee_route (0: the greedy planner); default: the controller's own")
    a = p.parse_args()
    if a.episodes < 1:
        p.error(f"--episodes must be at least 1, got {a.episodes}")
    if a.route is not None and a.route < 0:
        p.error(f"--route must be 0 or more, got {a.route}")
    scenario = a.scenario or f"search2d-moving-groups-{a.groups}"
    try:
        cfg = load_scenario(scenario)
    except HybridnavError as e:
        p.error(str(e))
    if cfg.target_motion != "flee":
        p.error(f"--scenario must be a scenario with fleeing targets (target_motion = \"flee\"), got {scenario}")
    total: Counter = Counter()
    for i in range(a.episodes):
        seed = 1_000_000 + a.seed + i
        for controller in ("sweep", "hybrid"):
            line, counts = trace(scenario, seed, controller, a.route)
            print(line, flush=True)
            total.update(counts)
    after = sum(v for k, v in total.items() if k.startswith("after"))
    print(f"hybrid, {a.episodes} episodes: {dict(total)}")
    if after:
        print(f"after the first find: travel {total['after travel']} of {after} drone-cycles "
              f"({100 * total['after travel'] / after:.0f} %)")


if __name__ == "__main__":
    main()
