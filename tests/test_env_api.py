"""The environments against PettingZoo's own test suite and our multi-step determinism checks."""

import json
import sys
import types

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test

import hybridnav
from hybridnav import env as env_module
from hybridnav.config import scenario_names
from hybridnav.errors import HybridnavError

# One 2D reach, one 3D, one search, one moving reach, one crossing scenario, one in wind, one with sensed
# obstacles: the suite runs on each kind of world.
SUITE = ["reach2d-obstacles", "reach3d-obstacles-8", "search2d-obstacles-groups-2", "reach2d-moving", "cross2d-moving",
         "reach2d-obstacles-wind",
         "search2d-obstacles-groups-2-sensed"]  # the last: sensed obstacles, targets found by chance


@pytest.mark.parametrize("name", SUITE)
def test_pettingzoo_parallel_api(name):
    parallel_api_test(hybridnav.make_env(name), num_cycles=300)


@pytest.mark.parametrize("name", SUITE)
def test_pettingzoo_aec_api(name):
    api_test(hybridnav.make_aec_env(name), num_cycles=200)


def _seeded_parallel(name, max_cycles):
    # max_cycles_test samples actions and resets unseeded, and takes the median of per-agent
    # step counts: with drones that may die, fix the randomness so the test is not flaky.
    e = env_module.parallel_env(name, max_cycles=max_cycles)
    e.reset(seed=1)
    for i, a in enumerate(e.possible_agents):
        e.action_space(a).seed(i)
    return e


@pytest.mark.parametrize("name", ["reach2d", "reach3d-obstacles-4"])
def test_pettingzoo_max_cycles(name):
    from pettingzoo.utils.conversions import parallel_to_aec

    mod = types.ModuleType(f"hybridnav_{name}")
    mod.parallel_env = lambda max_cycles: _seeded_parallel(name, max_cycles)
    mod.env = lambda max_cycles: parallel_to_aec(_seeded_parallel(name, max_cycles))
    max_cycles_test(mod)


def _rollout(env, seed, cycles, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    trace = []
    for _ in range(cycles):
        if not env.agents:
            break
        acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        trace.append((sorted(rew.items()), {a: o.copy() for a, o in obs.items()}, dict(term), dict(trunc)))
    return trace


def _same(t1, t2):
    assert len(t1) == len(t2)
    for (r1, o1, te1, tr1), (r2, o2, te2, tr2) in zip(t1, t2):
        assert r1 == r2 and te1 == te2 and tr1 == tr2
        assert o1.keys() == o2.keys()
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])


@pytest.mark.parametrize("name", SUITE)
def test_same_seed_same_trajectory_over_many_steps(name):
    # PettingZoo 1.27's parallel_seed_test compares one step only; this compares whole episodes.
    _same(_rollout(hybridnav.make_env(name), 7, 150), _rollout(hybridnav.make_env(name), 7, 150))


def test_different_seeds_differ():
    a = hybridnav.make_env("reach2d-obstacles")
    b = hybridnav.make_env("reach2d-obstacles")
    a.reset(seed=1)
    b.reset(seed=2)
    assert not np.array_equal(a.world.targets, b.world.targets)


@pytest.mark.parametrize("name", SUITE)
def test_snapshot_restore_continues_identically(name):
    env = hybridnav.make_env(name)
    env.reset(seed=3)
    rng = np.random.default_rng(5)
    for _ in range(20):
        if env.agents:
            env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
    snap = json.loads(json.dumps(env.snapshot()))   # through real JSON text
    # The original goes on ...
    cont = []
    acts = [{a: int(rng.integers(env.action_space(a).n)) for a in env.possible_agents} for _ in range(60)]
    for act in acts:
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: act[a] for a in env.agents})
        cont.append((rew, obs))
    # ... and a fresh env restored from the snapshot must do exactly the same.
    other = hybridnav.make_env(name)
    other.restore(snap)
    for (rew, obs), act in zip(cont, acts):
        o2, r2, *_ = other.step({a: act[a] for a in other.agents})
        assert r2 == rew
        for k in obs:
            np.testing.assert_array_equal(obs[k], o2[k])
    # Restoring also restores the RNG: the next episodes are the same.
    env2 = hybridnav.make_env(name)
    env2.restore(snap)
    env3 = hybridnav.make_env(name)
    env3.restore(snap)
    env2.reset()
    env3.reset()
    np.testing.assert_array_equal(env2.world.targets, env3.world.targets)


def test_snapshot_of_other_scenario_is_refused():
    env = hybridnav.make_env("reach3d-obstacles-4")
    env.reset(seed=0)
    flat = hybridnav.make_env("reach2d")
    with pytest.raises(HybridnavError, match="does not fit"):
        flat.restore(env.snapshot())
    with pytest.raises(HybridnavError, match="not an environment snapshot"):
        flat.restore({"format": "something else"})


def test_bad_actions_are_refused():
    env = hybridnav.make_env("reach2d")
    env.reset(seed=0)
    with pytest.raises(HybridnavError, match="out of range 0..3"):
        env.step({"drone_0": 4, "drone_1": 0})
    with pytest.raises(HybridnavError, match="no action for live agent 'drone_1'"):
        env.step({"drone_0": 1})


def test_aec_drones_act_in_order():
    aec = hybridnav.make_aec_env("reach2d")
    aec.reset(seed=0)
    order = [aec.agent_selection]
    aec.step(0)
    order.append(aec.agent_selection)
    assert order == ["drone_0", "drone_1"]


def test_every_scenario_steps():
    # Registry-style: a new scenario file is exercised automatically.
    for name in scenario_names():
        env = hybridnav.make_env(name)
        obs, _ = env.reset(seed=0)
        assert set(obs) == set(env.possible_agents)
        for o in obs.values():
            assert env.observation_space("drone_0").contains(o)
        env.step({a: 0 for a in env.agents})


def test_render_ansi():
    env = hybridnav.make_env("reach2d", render_mode="ansi")
    env.reset(seed=0)
    assert "cycle 0" in env.render()
    assert sys.getsizeof(env.render()) > 0
