"""The batched SB3 VecEnv: shapes, seeding, terminal observations, truncation, real PPO on it."""

import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import VecMonitor

from hybridnav.vecenv import HybridNavVecEnv, make_vec_env
from hybridnav.world import ACTIVE


def test_spaces_and_shapes():
    v = make_vec_env("reach3d-obstacles-4", n_worlds=3, seed=0)
    assert v.num_envs == 6
    obs = v.reset()
    assert obs.shape == (6, 3, 20, 20) and obs.dtype == np.float32
    assert v.observation_space.contains(obs[0])
    obs, rew, done, infos = v.step(np.zeros(6, dtype=np.int64))
    assert rew.shape == (6,) and done.shape == (6,) and len(infos) == 6
    assert np.all(obs >= -1) and np.all(obs <= 1)


def _run(v, steps, seed):
    v.seed(seed)
    obs = [v.reset()]
    rng = np.random.default_rng(seed)
    rews = []
    for _ in range(steps):
        o, r, d, _ = v.step(rng.integers(0, v.action_space.n, v.num_envs))
        obs.append(o)
        rews.append(r)
    return np.array(obs), np.array(rews)


def test_seeded_runs_are_identical_and_seeds_matter():
    o1, r1 = _run(make_vec_env("reach2d-obstacles", 4), 250, seed=3)
    o2, r2 = _run(make_vec_env("reach2d-obstacles", 4), 250, seed=3)
    o3, _ = _run(make_vec_env("reach2d-obstacles", 4), 250, seed=4)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(o1, o3)


def test_time_limit_truncation_and_terminal_observation():
    v = make_vec_env("reach2d", n_worlds=2, seed=0, max_cycles=5)
    v.reset()
    # Keep drones alive by going forward and back: no target is reached in 5 cycles.
    w = v.world
    w.pos[:, :, :] = [[60, 60], [140, 140]]
    w.targets[:, :, :] = [[100, 100]] * 4
    for t in range(5):
        obs, rew, done, infos = v.step(np.full(4, t % 2))
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (1, 20, 20)
        assert info["is_success"] is False
        assert info["episode"]["l"] == 5
    # The worlds were regenerated: cycle counters start again.
    assert (v.world.cycle == 0).all()


def test_dead_drone_ends_its_slot_only():
    v = make_vec_env("reach2d", n_worlds=1, seed=0)
    v.reset()
    w = v.world
    w.pos[0] = [[11, 100], [100, 100]]
    w.targets[0] = [[150, 150]] * 4
    obs, rew, done, infos = v.step(np.array([2, 0]))       # drone 0 flies left into the margin
    assert done.tolist() == [True, False]
    assert infos[0]["TimeLimit.truncated"] is False
    assert rew[0] < 0
    # The drone respawned on a free cell; the world went on.
    assert w.alive[0].all() and w.cycle[0] == 1
    assert not w.is_forbidden(0, w.pos[0, 0])


def test_world_success_terminates_all_its_slots():
    v = make_vec_env("reach2d", n_worlds=1, seed=0, n_targets=1)
    v.reset()
    w = v.world
    w.pos[0] = [[100, 100], [150, 150]]
    w.targets[0] = [[100, 103]]
    w.t_state[0] = ACTIVE
    obs, rew, done, infos = v.step(np.array([0, 0]))
    assert done.all()
    assert all(i["is_success"] for i in infos)
    assert all(i["TimeLimit.truncated"] is False for i in infos)


def test_sb3_vec_env_checks():
    # SB3's own expectations of a VecEnv: attribute access, wrapper queries, VecMonitor on top.
    v = VecMonitor(make_vec_env("reach2d", n_worlds=2, seed=1))
    assert v.get_attr("render_mode") == [None] * 4
    assert v.env_is_wrapped(object) == [False] * 4
    v.reset()
    for _ in range(3):
        v.step(np.zeros(4, dtype=np.int64))
    assert isinstance(v.venv, HybridNavVecEnv)


def test_real_ppo_learns_on_the_vecenv_tiny_budget():
    from stable_baselines3 import PPO

    torch.manual_seed(0)
    v = VecMonitor(make_vec_env("reach2d", n_worlds=4, seed=0))
    model = PPO("MlpPolicy", v, n_steps=32, batch_size=128, n_epochs=1, seed=0, verbose=0,
                policy_kwargs={"net_arch": [32]})
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=512)
    changed = any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert changed, "the PPO update must change the weights"
    assert model.num_timesteps >= 512


@pytest.mark.parametrize("bad", [0, -2])
def test_bad_world_count(bad):
    with pytest.raises(ValueError, match="n_worlds must be >= 1"):
        make_vec_env("reach2d", n_worlds=bad)
