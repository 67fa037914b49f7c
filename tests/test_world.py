"""World dynamics on hand-built situations, and the compiled kernels against the numpy reference."""

import re

import numpy as np
import pytest

from hybridnav.config import ScenarioConfig, load_scenario, scenario_names
from hybridnav.world import (
    ACTIVE,
    ESCAPED,
    REACHED,
    World,
    _kernels,
    assign_targets,
    new_world,
    observe,
    refresh_focus,
    step,
)
from hybridnav.world.dynamics import assign_targets_numpy, step_numpy, step_observe
from hybridnav.world.generate import place
from hybridnav.world.observe import TERM_LIMIT, observe_numpy

FWD, BACK, LEFT, RIGHT, UP, DOWN = range(6)



def test_move_length_and_directions():
    w = place(new_world(load_scenario("reach2d"), 0), drones=[[50, 50], [150, 150]],
              targets=[[100, 100]] * 4)
    step(w, np.array([[FWD, RIGHT]]))
    assert w.pos[0].tolist() == [[50, 52], [152, 150]]
    step(w, np.array([[BACK, LEFT]]))
    assert w.pos[0].tolist() == [[50, 50], [150, 150]]
    assert w.cycle[0] == 2


def test_a_move_cannot_jump_over_a_forbidden_cell():
    # Margin 10: x = 10 is free, x = 9 forbidden.  From x = 11 a 2-cell move left lands on 9.
    cfg = load_scenario("reach2d")
    w = place(new_world(cfg, 0), drones=[[11, 100], [100, 100]], targets=[[150, 150]] * 4)
    ev = step(w, np.array([[LEFT, FWD]]))
    assert ev.hit[0].tolist() == [True, False] and not w.alive[0, 0]
    # A thin wall (one forbidden cell) between two free cells, crossed by one move, also kills.
    thin = ScenarioConfig(n_obstacles=1, obstacle_radius=0.0, move_length=3)
    w = place(new_world(thin, 0), drones=[[50, 50], [100, 100]], targets=[[150, 150]] * 4,
              obstacles=[[50, 52]])
    ev = step(w, np.array([[FWD, FWD]]))
    assert ev.hit[0, 0] and w.pos[0, 0].tolist() == [50, 52]


def test_rewards_match_events():
    cfg = load_scenario("reach2d")
    w = place(new_world(cfg, 0), drones=[[50, 50], [150, 150]],
              targets=[[50, 53], [150, 120], [30, 30], [170, 30]])
    ev = step(w, np.array([[FWD, BACK]]))
    # drone 0 moves 2 toward (50,53): 1 cell away, within capture radius 1 -> reached.
    assert ev.reached[0].tolist() == [1, 0]
    assert w.t_state[0, 0] == REACHED and w.reached_by[0, 0] == 0
    assert ev.reward[0, 0] == pytest.approx(cfg.target_reward + 2 / cfg.distance_scale)
    assert ev.reward[0, 1] == pytest.approx(2 / cfg.distance_scale)
    # Drone 0 was reassigned to the closest active target not held by drone 1.
    assert w.assigned[0, 0] == 2 and w.assigned[0, 1] == 1


def test_reward_terms_switch_off():
    cfg = load_scenario("reach2d", reward_distance=False, reward_obstacle=False)
    w = place(new_world(cfg, 0), drones=[[11, 50], [150, 150]], targets=[[100, 100]] * 4)
    ev = step(w, np.array([[LEFT, BACK]]))
    assert ev.hit[0, 0] and ev.reward[0].tolist() == [0.0, 0.0]
    assert np.all(observe(w, [0], [1]) [0][observe(w, [0], [1])[0] > -1] == 0.0)


def test_assignment_distinct_while_targets_outnumber_drones():
    cfg = load_scenario("reach2d")
    w = place(new_world(cfg, 0), drones=[[50, 50], [52, 50]],
              targets=[[50, 60], [150, 150], [160, 160], [170, 170]])
    assert w.assigned[0, 0] == 0 and w.assigned[0, 1] != 0
    # With one target left, both drones go for it.
    w.t_state[0, 1:] = REACHED
    w.assigned[0] = -1
    assign_targets(w, 0)
    assert w.assigned[0].tolist() == [0, 0]


def test_search_detection_zone_focus_and_fleeing():
    cfg = load_scenario("search2d-moving-groups-1", drone_start="random")
    w = place(new_world(cfg, 0), drones=[[60, 60], [150, 150]],
              targets=[[60, 66], [64, 80], [66, 90], [62, 95]])
    assert not w.focus_valid[0].any() and not w.fleeing[0]
    ev = step(w, np.array([[FWD, FWD]]))       # (60, 61): target at (60, 66) is 5 away -> found
    assert ev.reached[0, 0] == 1 and w.fleeing[0]
    assert w.focus_valid[0].tolist() == [True, False]
    np.testing.assert_array_equal(w.focus[0, 0], [60, 66])
    # Other targets flee toward y = 0 by one cell every flee_period cycles.
    y0 = w.targets[0, 1:, 1].copy()
    for _ in range(cfg.flee_period * 3):
        step(w, np.array([[RIGHT, BACK]]))
    assert np.all(w.targets[0, 1:, 1] < y0)


def test_fleeing_target_escapes_at_bottom_margin():
    cfg = load_scenario("reach2d-moving", flee_period=1)
    w = place(new_world(cfg, 0), drones=[[150, 150], [160, 160]],
              targets=[[50, 11], [100, 100], [110, 110], [120, 120]])
    ev = step(w, np.array([[FWD, FWD]]))
    ev = step(w, np.array([[FWD, FWD]]))
    assert w.t_state[0, 0] == ESCAPED and ev.escaped[0] == 1
    assert not w.success()[0]


def test_episode_ends_when_all_drones_dead():
    w = place(new_world(load_scenario("reach2d"), 0), drones=[[11, 50], [11, 60]], targets=[[100, 100]] * 4)
    step(w, np.array([[LEFT, LEFT]]))
    assert w.done()[0] and not w.success()[0]


def test_observation_values():
    cfg = load_scenario("reach2d")
    w = place(new_world(cfg, 0), drones=[[15, 100], [100, 100]], targets=[[18, 104], [150, 150], [160, 160],
                                                                          [170, 170]])
    o = observe(w, [0], [0])[0, 0]
    h = cfg.obs_size // 2
    assert o.shape == (20, 20)
    # Row i is x = 15 + i - 10: rows 0..4 are the margin (x < 10), row 5 (x = 10) is free.
    assert np.all(o[:5] == -1.0) and np.all(o[5] > -1.0)
    assert o[h + 3, h + 4] == 1.0                          # the target cell
    assert o[h + 2, h + 3] == 1.0                          # within capture radius 1
    # One move toward the target reads the distance gain / scale.
    assert o[h, h + 2] == pytest.approx(2 / cfg.distance_scale)
    assert o.max() <= 1.0 and o.min() >= -1.0
    far = observe(w, [0], [1])[0, 0]
    assert np.abs(far).max() <= TERM_LIMIT


def test_3d_observation_levels_are_altitudes():
    cfg = load_scenario("reach3d-obstacles-4")
    w = new_world(cfg, 1)
    w.pos[0, 0] = [100, 100, cfg.margin_z + 1]      # one move down is the ground margin
    o = observe(w, [0], [0])[0]
    assert o.shape == (3, 20, 20)
    assert np.all(o[0] == -1.0)                      # level below: forbidden
    assert np.any(o[1] > -1.0)


def test_snapshot_round_trip_exact():
    w = new_world(load_scenario("reach3d-obstacles-8"), 4, batch=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        step(w, rng.integers(0, 6, (3, 2)))
    w2 = World.from_dict(w.to_dict())
    for name in ("pos", "alive", "targets", "t_state", "assigned", "cycle", "focus", "focus_valid"):
        np.testing.assert_array_equal(getattr(w, name), getattr(w2, name))
    np.testing.assert_array_equal(w.forbidden, w2.forbidden)
    assert [r.bit_generator.state for r in w.rngs] == [r.bit_generator.state for r in w2.rngs]


def _drive(world, rng, t):
    """Random actions one cycle in three, else toward a target, so targets get reached."""
    cfg = world.config
    a = rng.integers(0, cfg.n_actions, world.alive.shape)
    if t % 3 != 0:
        first = np.argmax(world.t_state == ACTIVE, axis=1)                   # (B,)
        goal = world.targets[np.arange(world.batch), first][:, None, :]
        d = goal - world.pos
        ax = np.abs(d[..., 0]) > np.abs(d[..., 1])
        a = np.where(ax, np.where(d[..., 0] > 0, RIGHT, LEFT), np.where(d[..., 1] > 0, FWD, BACK))
    return a


@pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not installed: only the numpy path exists")
def _kernel_cases() -> list[str]:
    """Every scenario, but of a family that differs only in counts (the fleets, the 3D obstacle rows in
    either view, with or without sensing) its largest member: the kernels take the same paths for its
    smaller ones.  The wind is not in the kernels (both paths call world/wind.py after the move), so
    one windy scenario stands for all."""
    names = scenario_names()
    keep = []
    for n in names:
        if "-fleet-" in n and not n.endswith("-16"):
            continue
        if re.fullmatch(r"reach3d-(detour-)?obstacles-\d+(-sensed)?", n) and "-20" not in n:
            continue
        if n.startswith("reach3d-") and n.endswith("-wind"):
            continue
        keep.append(n)
    return keep


@pytest.mark.parametrize("name", _kernel_cases())
def test_compiled_kernels_equal_numpy_reference(name):
    overrides = {"drone_start": "random"} if name.startswith("search") else {}
    cfg = load_scenario(name, **overrides)
    w1 = new_world(cfg, 11, batch=12)
    # Waypoints on a few drones exercise the override path too.
    w1.waypoint[0, 0, :2] = [100, 100]
    w1.waypoint_on[0, 0] = True
    refresh_focus(w1)
    w2 = w1.copy()
    w2.waypoint[:] = w1.waypoint
    w2.waypoint_on[:] = w1.waypoint_on
    refresh_focus(w2)
    rng = np.random.default_rng(0)
    for t in range(200):
        a = _drive(w1, rng, t)
        act = rng.random(12) < 0.9
        e1, e2 = step(w1, a, act), step_numpy(w2, a, act)
        for f in ("reward", "reached", "hit", "distance_gain", "escaped"):
            np.testing.assert_allclose(getattr(e1, f), getattr(e2, f), err_msg=f"{name} t={t} {f}")
        for f in ("pos", "alive", "targets", "t_state", "reached_by", "fleeing", "assigned", "zone_sum",
                  "zone_count", "cycle", "focus", "focus_valid", "waypoint_on", "crossed", "forbidden"):
            np.testing.assert_array_equal(getattr(w1, f), getattr(w2, f), err_msg=f"{name} t={t} {f}")
        b, n = np.nonzero(w1.alive)
        np.testing.assert_array_equal(observe(w1, b, n), observe_numpy(w2, b, n))
    if cfg.task == "cross":  # a crossing's targets are never reached: a drone driven at one is hit
        assert (~w1.alive & ~w1.crossed).any(), "the drive should send some drones into targets"
    else:
        assert (w1.t_state != ACTIVE).any(), "the drive should reach some targets"


@pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not installed: only the numpy path exists")
@pytest.mark.parametrize("name", ["reach2d-obstacles", "reach2d-detour-obstacles", "reach2d-moving",
                                  "reach3d-obstacles-8", "search2d-moving-groups-2", "reach2d-obstacles-euclidean"])
def test_fused_env_step_equals_numpy_reference(name):
    """The PettingZoo env's one-call step + observe gives the reference's events and views."""
    cfg = load_scenario(name, drone_start="random")
    rng = np.random.default_rng(1)
    for seed in range(3):
        w1 = new_world(cfg, seed)
        w2 = w1.copy()
        for t in range(150):
            live = np.flatnonzero(w1.alive[0]).astype(np.int64)
            a = np.ascontiguousarray(_drive(w1, rng, t), dtype=np.int64)
            obs, rows = step_observe(w1, a, live)
            ev = step_numpy(w2, a)
            np.testing.assert_array_equal(obs, observe_numpy(w2, np.zeros_like(live), live))
            for n in range(cfg.n_drones):
                assert rows[n] == pytest.approx([ev.reward[0, n], ev.reached[0, n], float(ev.hit[0, n]),
                                                 float(w2.alive[0, n])]), f"{name} t={t} drone {n}"
            assert rows[-1][:3] == [float((w2.t_state[0] == ACTIVE).any()), float(w2.cycle[0]),
                                    float(ev.escaped[0])]
            if not w1.alive.any():
                break


@pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not installed: only the numpy path exists")
def test_compiled_assignment_equals_numpy_reference():
    rng = np.random.default_rng(5)
    for trial in range(300):
        cfg = load_scenario("reach2d", n_drones=int(rng.integers(1, 5)), n_targets=int(rng.integers(1, 7)),
                            distance=str(rng.choice(["manhattan", "euclidean"])))
        w1 = new_world(cfg, trial)
        w1.t_state[0] = rng.choice([ACTIVE, REACHED, ESCAPED], size=cfg.n_targets, p=[0.6, 0.3, 0.1])
        w1.alive[0] = rng.random(cfg.n_drones) < 0.8
        w1.assigned[0] = rng.integers(-1, cfg.n_targets, cfg.n_drones)
        w2 = w1.copy()
        assign_targets(w1, 0)
        assign_targets_numpy(w2, 0)
        np.testing.assert_array_equal(w1.assigned, w2.assigned, err_msg=f"trial {trial}")
        np.testing.assert_array_equal(w1.pinned, w2.pinned, err_msg=f"trial {trial}")
