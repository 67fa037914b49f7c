"""Hypothesis properties of the world over generated scenarios, seeds and action sequences."""

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridnav.config import ScenarioConfig
from hybridnav.world import World, new_world, observe, step

scenarios = st.builds(
    ScenarioConfig,
    task=st.sampled_from(["reach", "search"]),
    dims=st.sampled_from([2, 3]),
    width=st.integers(40, 120),
    height=st.integers(40, 120),
    depth=st.integers(10, 30),
    margin=st.integers(0, 8),
    n_drones=st.integers(1, 4),
    n_targets=st.integers(1, 6),
    n_obstacles=st.integers(0, 8),
    obstacle_radius=st.floats(0, 9),
    move_length=st.integers(1, 3),
    capture_radius=st.integers(0, 2),
    detect_radius=st.integers(0, 6),
    target_motion=st.sampled_from(["static", "flee"]),
    flee_period=st.integers(1, 3),
    distance=st.sampled_from(["manhattan", "euclidean"]),
    reward_target=st.booleans(),
    reward_obstacle=st.booleans(),
    reward_distance=st.booleans(),
    max_cycles=st.just(60),
)

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _actions(cfg, seed, cycles):
    return np.random.default_rng(seed).integers(0, cfg.n_actions, (cycles, 1, cfg.n_drones))


@SETTINGS
@given(cfg=scenarios, seed=st.integers(0, 2**31), act_seed=st.integers(0, 1000))
def test_alive_drones_never_in_forbidden_cells(cfg, seed, act_seed):
    w = new_world(cfg, seed)
    for a in _actions(cfg, act_seed, 40):
        step(w, a)
        for n in np.flatnonzero(w.alive[0]):
            assert not w.is_forbidden(0, w.pos[0, n])


@SETTINGS
@given(cfg=scenarios, seed=st.integers(0, 2**31), act_seed=st.integers(0, 1000))
def test_rewards_are_the_sum_of_switched_on_terms(cfg, seed, act_seed):
    w = new_world(cfg, seed)
    for a in _actions(cfg, act_seed, 40):
        ev = step(w, a)
        want = np.zeros_like(ev.reward)
        if cfg.reward_target:
            want += cfg.target_reward * ev.reached
        if cfg.reward_obstacle:
            want -= cfg.obstacle_penalty * ev.hit
        if cfg.reward_distance:
            want += ev.distance_gain / cfg.distance_scale
        np.testing.assert_allclose(ev.reward, want, atol=1e-12)
        assert np.all(ev.distance_gain[ev.hit] == 0)
        # One move changes the distance by at most move_length cells.
        assert np.all(np.abs(ev.distance_gain) <= cfg.move_length + 1e-9)


@SETTINGS
@given(cfg=scenarios, seed=st.integers(0, 2**31), act_seed=st.integers(0, 1000))
def test_observations_are_in_range_and_walls_read_minus_one(cfg, seed, act_seed):
    w = new_world(cfg, seed)
    h = cfg.obs_size // 2
    for a in _actions(cfg, act_seed, 15):
        b, n = np.nonzero(w.alive)
        if b.size:
            o = observe(w, b, n)
            assert o.dtype == np.float32 and np.all(o >= -1) and np.all(o <= 1)
            # The drone's own cell is free (it is alive), so the centre never reads -1.
            assert np.all(o[:, cfg.obs_channels // 2, h, h] > -1)
        step(w, a)


@SETTINGS
@given(cfg=scenarios, seed=st.integers(0, 2**31), act_seed=st.integers(0, 1000), k=st.integers(0, 30))
def test_snapshot_round_trip_then_identical_future(cfg, seed, act_seed, k):
    w = new_world(cfg, seed)
    acts = _actions(cfg, act_seed, 40)
    for a in acts[:k]:
        step(w, a)
    w2 = World.from_dict(json.loads(json.dumps(w.to_dict())))
    for a in acts[k:]:
        e1, e2 = step(w, a), step(w2, a)
        np.testing.assert_array_equal(e1.reward, e2.reward)
        np.testing.assert_array_equal(w.pos, w2.pos)
        np.testing.assert_array_equal(w.t_state, w2.t_state)
