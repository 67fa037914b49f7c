"""The crossing task (task = "cross"): its world, refusals, controllers, oracle and records."""

import json
import subprocess
import sys

import numpy as np
import pytest

import hybridnav
from hybridnav.agents import make_controllers
from hybridnav.agents.cross import CrossOracle, safe_actions
from hybridnav.config import ScenarioConfig, crossing_rows, load_scenario
from hybridnav.errors import ConfigError
from hybridnav.evaluation.runner import play_episode
from hybridnav.mission import run_episode
from hybridnav.world import ACTIVE, World, new_world, observe, step
from hybridnav.world.dynamics import step_numpy

SMALL = dict(name="small-cross", task="cross", width=60, height=60, margin=4, n_drones=2, n_targets=3,
             n_obstacles=2, obstacle_radius=4.0, max_cycles=80)


def small(**kw):
    return ScenarioConfig(**{**SMALL, **kw})


def test_start_edge_goal_and_targets_as_walls():
    cfg = small(n_targets=6)
    w = new_world(cfg, 5)
    start, goal, _, _ = crossing_rows(cfg)
    assert (w.pos[0, :, 1] == start).all() and w.alive[0].all() and not w.crossed[0].any()
    assert (w.waypoint[0, :, 1] == cfg.height - cfg.margin - 1).all() and w.waypoint_on[0].all()
    for t in w.targets[0]:
        assert w.is_forbidden(0, t) and w.is_forbidden(0, t + np.array([1, -1]))
    # Obstacle zones leave the start row and the goal rows free.
    free = w.free_mask(0)
    xs = slice(cfg.margin, cfg.width - cfg.margin)
    assert free[xs, start].all()
    # Observation: the target reads forbidden (-1), never +1 as a reach target would.
    w2 = new_world(cfg, 5)
    w2.pos[0, 0] = w2.targets[0, 0] + np.array([0, -3])
    obs = observe(w2, np.zeros(1, np.int64), np.zeros(1, np.int64))[0, 0]
    h = cfg.obs_size // 2
    assert obs[h, h + 3] == -1.0 and obs.max() < 1.0


def test_crossing_leaves_the_scene_with_the_target_reward_and_ends_the_episode():
    cfg = small(n_targets=1, n_obstacles=0)
    w = new_world(cfg, 1)
    w.targets[0, 0] = (cfg.margin + 1, cfg.height // 2)  # out of the way
    w.rebuild_forbidden(0)
    _, goal, _, _ = crossing_rows(cfg)
    w.pos[0, :, 1] = goal - 1
    ev = step(w, np.zeros((1, 2), np.int64))
    assert w.crossed[0].all() and not w.alive[0].any() and not ev.hit.any()
    assert np.all(ev.reward[0] > cfg.target_reward - 0.01)
    assert w.done()[0] and w.success()[0]
    obs = observe(new_world(cfg, 1), np.zeros(1, np.int64), np.zeros(1, np.int64))
    assert obs.shape == (1, *cfg.obs_shape)


@pytest.mark.parametrize("stepper", [step, step_numpy])
def test_a_moving_target_kills_the_drone_it_lands_on(stepper):
    cfg = small(n_targets=1, n_obstacles=0, target_motion="flee", flee_period=1)
    w = new_world(cfg, 2)
    w.targets[0, 0] = (30, 30)
    w.pos[0, 0] = (26, 26)     # below-left of the box [29, 31]^2; a right move lands at (28, 26)
    w.pos[0, 1] = (10, 10)
    w.rebuild_forbidden(0)
    ev = stepper(w, np.array([[3, 2]]))          # d0 right to (28, 26): free now
    assert w.alive[0, 0] and w.targets[0, 0, 1] == 29
    w.pos[0, 0] = (29, 25)                       # just below the box [28, 30] x [29 - 1, 29 + 1]
    ev = stepper(w, np.array([[2, 2]]))          # left to (27, 25): safe
    assert w.alive[0, 0]
    w.pos[0, 0] = (29, 24)
    # The box moves to y 27..29 after this cycle; landing at (29, 26) is free now but not then.
    assert not safe_actions(w, 0, 0)[0]
    ev = stepper(w, np.array([[0, 2]]))
    assert ev.hit[0, 0] and not w.alive[0, 0] and not w.crossed[0, 0]
    assert ev.reward[0, 0] <= -cfg.obstacle_penalty + 0.2


def test_no_free_edge_is_refused_naming_the_field(tmp_path):
    with pytest.raises(ConfigError, match="obstacle_radius 95.0 leaves no free edge"):
        ScenarioConfig(task="cross", n_obstacles=1, obstacle_radius=95.0)
    with pytest.raises(ConfigError, match="n_drones 30 do not fit on the start edge"):
        ScenarioConfig(task="cross", width=40, margin=10, n_drones=30)
    with pytest.raises(ConfigError, match="start row below the goal rows"):
        ScenarioConfig(task="cross", height=22, margin=10)
    p = tmp_path / "c.toml"
    p.write_text('task = "cross"\nn_obstacles = 3\nobstacle_radius = 95.0\n')
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "obstacle_radius" in lines[0] and "no free edge" in lines[0]


def test_oracle_crosses_in_the_fewest_moves_and_records_count_crossings():
    cfg = small(n_targets=1, n_obstacles=0)
    rec = play_episode(cfg, "oracle", 3)
    start, goal, _, _ = crossing_rows(cfg)
    assert rec["success"] and rec["crossed"] == 2 and rec["dead"] == 0
    assert rec["cycles"] <= -(-(goal - start) // cfg.move_length) + 2


@pytest.mark.parametrize("motion", ["static", "flee"])
def test_hybrid_and_oracle_cross_without_hits(motion):
    cfg = small(target_motion=motion, flee_period=1, n_targets=6)
    for kind in ("hybrid", "oracle"):
        for seed in range(3):
            rec = play_episode(cfg, kind, seed)
            assert rec["dead"] == 0, (kind, seed)
            assert rec["crossed"] + rec["dead"] <= cfg.n_drones


def test_oracle_is_memoryless_and_refuses_nothing_it_cannot_plan():
    cfg = small(target_motion="flee", flee_period=2, n_targets=6)
    w = new_world(cfg, 4)
    a = CrossOracle(cfg).action(w, 0, 0)
    planner = CrossOracle(cfg)
    for _ in range(3):
        step(w, np.array([[planner.action(w, 0, 0)[0], planner.action(w, 0, 1)[0]]]))
    fresh = CrossOracle(cfg).action(w, 0, 0)
    assert planner.action(w, 0, 0) == fresh
    assert a[1] > 0


def test_snapshots_carry_crossed_and_old_ones_load():
    cfg = small(target_motion="flee", flee_period=2)
    env = hybridnav.make_env(cfg)
    env.reset(seed=3)
    for _ in range(5):
        env.step({a: 0 for a in env.agents})
    snap = json.loads(json.dumps(env.snapshot()))
    assert "crossed" in snap["world"]["arrays"]
    env2 = hybridnav.make_env(cfg)
    env2.restore(snap)
    for _ in range(40):
        if not env.agents:
            break
        acts = {a: 0 for a in env.agents}
        o1, r1, t1, _, i1 = env.step(acts)
        o2, r2, t2, _, i2 = env2.step(acts)
        assert r1 == r2 and t1 == t2 and i1 == i2
    assert env.world.crossed.any() or not env.world.alive.any()
    # A snapshot from before the array (no "crossed") loads with no drone crossed.
    old = new_world(load_scenario("reach2d"), 1).to_dict()
    assert "crossed" not in old["arrays"]   # other tasks' snapshots are what they were
    assert not World.from_dict(old).crossed.any()
    del snap["world"]["arrays"]["crossed"]
    assert not World.from_dict(snap["world"]).crossed.any()


def test_env_reports_crossing_and_terminates_every_drone():
    cfg = small(n_targets=1, n_obstacles=0)
    env = hybridnav.make_env(cfg)
    env.reset(seed=0)
    env.world.targets[0, 0] = (cfg.margin + 1, cfg.height // 2)
    env.world.rebuild_forbidden(0)
    infos = {}
    while env.agents:
        _, _, terms, _, infos = env.step({a: 0 for a in env.agents})
    assert all(terms.values()) and all(i["crossed"] for i in infos.values())


def test_learned_alone_and_greedy_run_on_a_crossing():
    cfg = small()
    w = new_world(cfg, 0)
    r = run_episode(w, make_controllers(cfg, "learned"))
    assert r.crossed + r.dead <= cfg.n_drones and r.cycles <= cfg.max_cycles
    assert (w.t_state[0] != ACTIVE).sum() == 0  # static targets are never "reached" in a crossing
    with pytest.raises(hybridnav.HybridnavError, match="sweep"):
        make_controllers(cfg, "sweep")


def test_supervisor_draws_the_lines_and_says_a_drone_is_crossing():
    from hybridnav.palette import CROSS_GOAL_COLOR, CROSS_START_COLOR
    from hybridnav.session import Session
    from webui.cross import crossing_lines, drone_text, is_goal_waypoint, status_counts
    from webui.scene import to_scene

    cfg = small()
    segs, cols = crossing_lines(cfg, to_scene)
    assert segs.shape == (2, 2, 3) and {tuple(c) for c in cols} == {CROSS_START_COLOR, CROSS_GOAL_COLOR}
    segs3, _ = crossing_lines(small(dims=3, depth=12, margin_z=2, obstacle_radius=3.0), to_scene)
    assert segs3.shape == (8, 2, 3)
    s = Session(cfg, seed=0, start_thread=False)
    s.step(3)
    v = s.view()
    assert "is **crossing**" in drone_text(v, 0) and status_counts(v) == "crossed 0/2"
    assert is_goal_waypoint(cfg, v.waypoint).all()
    assert drone_text(Session("reach2d", seed=0, start_thread=False).view(), 0) is None
