"""Larger fleets (issue 22): the 4-, 8- and 16-drone scenarios through PettingZoo's own tests, a
multi-step seeded determinism check, a short hybrid mission of 16 drones, and bad fleet values."""

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import hybridnav
from hybridnav.agents import make_controllers
from hybridnav.config import load_scenario, scenario_names
from hybridnav.mission import play_cycle
from hybridnav.world import ACTIVE, REACHED, new_world

FAMILIES = ("reach2d", "reach3d", "search2d")
LARGEST = [f"{f}-fleet-16" for f in FAMILIES]


def test_every_family_ships_4_8_and_16_drones_with_more_targets_and_obstacles():
    names = set(scenario_names())
    for family in FAMILIES:
        sizes = []
        for n in (4, 8, 16):
            cfg = load_scenario(f"{family}-fleet-{n}")
            assert cfg.n_drones == n and cfg.n_targets == 2 * n
            sizes.append((cfg.n_obstacles, cfg.width))
        assert f"{family}-fleet-16" in names
        assert sizes == sorted(sizes) and sizes[0][0] < sizes[-1][0]
    big = load_scenario("reach2d-fleet-16")
    assert (big.n_drones, big.n_targets, big.n_obstacles) == (16, 32, 40) and big.width > 200


@pytest.mark.parametrize("name", LARGEST)
def test_pettingzoo_parallel_api_with_16_drones(name):
    parallel_api_test(hybridnav.make_env(name), num_cycles=100)


def _rollout(name, seed, cycles):
    env = hybridnav.make_env(name)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    trace = [{a: o.copy() for a, o in obs.items()}]
    for _ in range(cycles):
        if not env.agents:
            break
        acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        trace.append((sorted(rew.items()), dict(term), dict(trunc), {a: o.copy() for a, o in obs.items()}))
    return trace, env.world.pos.copy(), env.world.t_state.copy()


@pytest.mark.parametrize("name", LARGEST)
def test_same_seed_same_fleet_trajectory_over_many_steps(name):
    (t1, pos1, ts1), (t2, pos2, ts2) = _rollout(name, 11, 80), _rollout(name, 11, 80)
    assert len(t1) == len(t2) > 10
    for s1, s2 in zip(t1[1:], t2[1:]):
        assert s1[:3] == s2[:3]
        assert s1[3].keys() == s2[3].keys()
        for k in s1[3]:
            np.testing.assert_array_equal(s1[3][k], s2[3][k])
    np.testing.assert_array_equal(pos1, pos2)
    np.testing.assert_array_equal(ts1, ts2)
    # A different seed is a different mission.
    other, _, _ = _rollout(name, 12, 1)
    assert any(not np.array_equal(t1[0][a], other[0][a]) for a in t1[0])


@pytest.mark.parametrize("name, cycles", [("reach2d-fleet-16", 40), ("search2d-fleet-16", 60)])
def test_short_hybrid_mission_of_16_drones_has_no_hits(name, cycles):
    cfg = load_scenario(name)
    world = new_world(cfg, 1_000_000)
    controllers = make_controllers(cfg, "hybrid")
    moved = np.zeros(cfg.n_drones, dtype=bool)
    start = world.pos[0].copy()
    shared = 0
    for _ in range(cycles):
        play_cycle(world, controllers)
        moved |= (world.pos[0] != start).any(axis=1)
        # While active targets are at least as many as the drones, no two drones share one.
        if cfg.task == "reach" and (world.t_state[0] == ACTIVE).sum() >= world.alive[0].sum():
            assigned = world.assigned[0][world.alive[0]]
            shared += len(assigned) - len(set(assigned.tolist()))
    assert world.alive[0].all(), f"drones hit: {np.flatnonzero(~world.alive[0]).tolist()}"
    assert moved.all()   # every drone flies (none blocked by the others at the start)
    if cfg.task == "reach":
        assert (world.t_state[0] == REACHED).sum() >= 1
        assert shared == 0


@pytest.mark.parametrize("lines, words", [
    ("n_drones = 0\n", "n_drones must be an integer in [1, 64], got 0"),
    ("n_drones = 65\n", "n_drones must be an integer in [1, 64], got 65"),
    ("n_drones = 16.5\n", "n_drones must be an integer in [1, 64], got 16.5"),
    ('n_drones = "16"\n', "n_drones must be an integer in [1, 64], got '16'"),
    ("n_targets = 0\n", "n_targets must be an integer in [1, 256], got 0"),
    ("n_obstacles = 300\n", "n_obstacles must be an integer in [0, 256], got 300"),
    ("width = 26\nheight = 26\nmargin = 12\n", "n_drones 16 is more than the 4 free cells"),
])
def test_bad_fleet_values_are_refused_on_one_line(tmp_path, lines, words):
    # The 16-drone search scenario with one field made wrong, through the CLI a user runs.
    base = (hybridnav.config.SCENARIO_DIR / "search2d-fleet-16.toml").read_text()
    kept = [line for line in base.splitlines() if line.split(" = ")[0] not in
            {line.split(" = ")[0] for line in lines.splitlines()}]
    p = tmp_path / "fleet.toml"
    # The wrong lines go before the first table ([paper]), where the scenario's own fields are.
    first_table = next(i for i, line in enumerate(kept) if line.startswith("["))
    p.write_text("\n".join(kept[:first_table]) + "\n" + lines + "\n".join(kept[first_table:]) + "\n")
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    out = r.stderr.strip().splitlines()
    assert len(out) == 1 and words in out[0], out
