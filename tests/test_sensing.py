"""Imperfect sensing (issue 22, item 2): the team's map of sensed obstacles, targets found by chance."""

import subprocess
import sys

import numpy as np
import pytest

from hybridnav.agents import make_controllers
from hybridnav.agents.policy import GreedyPolicy
from hybridnav.config import ScenarioConfig, from_mapping, load_scenario
from hybridnav.errors import ConfigError, HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import REACHED, World, new_world, observe, step
from hybridnav.world.generate import place

SENSED = dict(obstacle_knowledge="sensed", sensing_range=4, sensing_prob=1.0)


def _small(**kw) -> ScenarioConfig:
    base = dict(width=60, height=60, margin=5, n_obstacles=2, obstacle_radius=5.0, n_drones=1, n_targets=1)
    return ScenarioConfig(**{**base, **kw})


def _one_obstacle_world(cfg: ScenarioConfig, drone, obstacles) -> World:
    w = new_world(cfg, 0)
    place(w, drones=[drone], targets=[[50, 50] if cfg.dims == 2 else [50, 50, 10]], obstacles=obstacles)
    w.sensing.start(w, 0)
    return w


@pytest.mark.parametrize("field, value, words", [
    ("sensing_prob", 1.5, "sensing_prob must be a finite number in [0, 1], got 1.5"),
    ("sensing_range", -1, "sensing_range must be an integer in [0, 2000], got -1"),
    ("sensing_sure_range", -2, "sensing_sure_range must be an integer in [0, 2000], got -2"),
    ("obstacle_knowledge", "some", "obstacle_knowledge must be one of 'full', 'sensed', got 'some'"),
    ("target_detection", "maybe", "target_detection must be one of 'certain', 'falloff', got 'maybe'"),
])
def test_bad_sensing_fields_are_refused_naming_the_field(field, value, words):
    with pytest.raises(ConfigError) as e:
        ScenarioConfig(**{field: value})
    assert str(e.value) == words


def test_cli_refuses_a_probability_of_1_5_on_one_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('obstacle_knowledge = "sensed"\nsensing_prob = 1.5\n')
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "run", str(p)], capture_output=True, text=True)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert lines == ["hybridnav: error: s.toml: sensing_prob must be a finite number in [0, 1], got 1.5"]


def test_off_by_default_the_drones_know_the_true_map_and_snapshots_are_unchanged():
    cfg = load_scenario("reach2d-obstacles")
    w = new_world(cfg, 3)
    assert w.sensing is None and w.known is w.forbidden
    assert "sensing" not in w.to_dict()
    assert not {"obstacle_knowledge", "sensing_range", "sensing_prob", "sensing_sure_range",
                "target_detection"} & set(cfg.to_dict())
    sensed = load_scenario("reach2d-obstacles-sensed")
    assert from_mapping(sensed.to_dict()) == sensed and sensed.to_dict()["obstacle_knowledge"] == "sensed"


def test_a_sensing_scenario_plays_the_same_worlds_as_its_baseline():
    for name, base in (("reach2d-obstacles-sensed", "reach2d-obstacles"), ("reach3d-obstacles-8-sensed",
                                                                           "reach3d-obstacles-8")):
        a, b = new_world(load_scenario(name), 2_000_007), new_world(load_scenario(base), 2_000_007)
        for k in ("pos", "targets", "obstacles"):
            assert np.array_equal(getattr(a, k), getattr(b, k))
        assert a.rngs[0].bit_generator.state == b.rngs[0].bit_generator.state


def test_only_obstacles_within_range_are_sensed_and_seen():
    cfg = _small(**SENSED)
    # Obstacle 0's zone edge is 3 cells from the drone (in range 4), obstacle 1's far away.
    w = _one_obstacle_world(cfg, [20, 30], [[28, 30], [45, 15]])
    assert w.sensing.sensed[0].tolist() == [True, False]
    assert w.knows_forbidden(0, (23, 30)) and not w.knows_forbidden(0, (45, 15)) and w.is_forbidden(0, (45, 15))
    assert w.knows_forbidden(0, (2, 2))          # the border margin is always known
    # The observation (centre at index 10) reads the sensed zone as -1 and the unsensed one as free.
    obs = observe(w, np.array([0]), np.array([0]))[0, 0]
    assert obs[10 + 3, 10] == -1.0
    w.pos[0, 0] = [38, 15]                          # 2 cells from obstacle 1's zone, before the next look
    obs = observe(w, np.array([0]), np.array([0]))[0, 0]
    assert obs[10 + 3, 10] > -1.0 and w.is_forbidden(0, (41, 15))   # forbidden, not sensed yet


def test_flying_into_an_unsensed_zone_is_still_a_hit():
    cfg = _small(**{**SENSED, "sensing_range": 0})
    w = _one_obstacle_world(cfg, [20, 30], [[28, 30], [45, 15]])
    assert not w.sensing.sensed[0].any()
    ev = step(w, np.array([[3]]))                   # right: 22, then 2 more moves reach the zone at 23
    assert not ev.hit[0, 0]
    ev = step(w, np.array([[3]]))
    assert ev.hit[0, 0] and not w.alive[0, 0]


def test_the_team_shares_what_one_drone_sensed():
    # Drone 1 at (20, 40) is out of range of obstacle 0 (its zone's edge is 7.8 cells away) but sees
    # part of the zone in its window: it reads it as forbidden only when drone 0 has sensed it.
    cfg = _small(**SENSED, n_drones=2)
    w = new_world(cfg, 0)
    place(w, drones=[[20, 30], [20, 40]], targets=[[50, 10]], obstacles=[[28, 30], [10, 50]])
    w.sensing.start(w, 0)
    assert w.sensing.sensed[0].tolist() == [True, False]
    cell = (10 + 28 - 20, 10 + 34 - 40)             # zone cell (28, 34) in drone 1's window
    assert observe(w, np.array([0]), np.array([1]))[0, 0][cell] == -1.0
    alone = _one_obstacle_world(_small(**SENSED), [20, 40], [[28, 30], [10, 50]])
    assert not alone.sensing.sensed[0, 0]
    assert observe(alone, np.array([0]), np.array([0]))[0, 0][cell] > -1.0


def test_detection_chance_per_cycle_follows_sensing_prob():
    # 400 worlds, a drone in range of one obstacle each: after the first look about sensing_prob have it.
    cfg = _small(obstacle_knowledge="sensed", sensing_range=4, sensing_prob=0.3, n_obstacles=1)
    w = new_world(cfg, list(range(400)))
    for b in range(w.batch):
        place(w, drones=[[20, 30]], targets=[[50, 50]], obstacles=[[28, 30]], b=b)
        w.sensing.start(w, b)
    share = w.sensing.sensed.mean()
    assert abs(share - 0.3) < 4 * np.sqrt(0.3 * 0.7 / 400)


def test_a_certain_range_larger_than_the_sensing_range_is_refused():
    with pytest.raises(ConfigError) as e:
        ScenarioConfig(obstacle_knowledge="sensed", sensing_range=4, sensing_sure_range=6)
    assert str(e.value) == ("sensing_sure_range 6 must be <= sensing_range 4 "
                            "(the certain range lies inside the sensing range)")


def test_within_the_certain_range_a_zone_is_sensed_whatever_the_weather():
    # sensing_prob 0: no look ever succeeds by chance.  Obstacle 0's zone edge is 2 cells from the
    # drone (inside the certain range 2), obstacle 1's 3 cells (in range, outside the certain range).
    cfg = _small(obstacle_knowledge="sensed", sensing_range=4, sensing_prob=0.0, sensing_sure_range=2)
    w = _one_obstacle_world(cfg, [20, 30], [[27, 30], [20, 22]])
    assert w.sensing.sensed[0].tolist() == [True, False]
    none = _one_obstacle_world(cfg.replace(sensing_sure_range=0), [20, 30], [[27, 30], [20, 22]])
    assert not none.sensing.sensed[0].any()


def test_the_certain_range_leaves_every_other_look_and_the_rng_stream_as_they_were():
    # 300 worlds, one drone 6 cells from a zone's edge (outside the certain range 2): the same looks
    # succeed with and without it, and the sensing RNGs end in the same state.
    base = _small(obstacle_knowledge="sensed", sensing_range=8, sensing_prob=0.5, n_obstacles=1)
    out = {}
    for sure in (0, 2):
        w = new_world(base.replace(sensing_sure_range=sure), list(range(300)))
        for b in range(w.batch):
            place(w, drones=[[20, 30]], targets=[[50, 50]], obstacles=[[31, 30]], b=b)
            w.sensing.start(w, b)
        out[sure] = (w.sensing.sensed.copy(), [r.bit_generator.state for r in w.sensing.rngs])
    assert np.array_equal(out[0][0], out[2][0]) and out[0][1] == out[2][1]
    assert 0.3 < out[0][0].mean() < 0.7


def test_a_drone_starting_one_move_from_an_unsensed_zone_knows_it_before_it_moves():
    # The shipped sensed rows are certain within one move: a zone the first move could enter is known
    # after the look at reset, on every world, whatever the draws.
    for name in ("reach2d-obstacles-sensed", "reach3d-obstacles-20-sensed", "search2d-obstacles-groups-2-sensed"):
        cfg = load_scenario(name)
        assert cfg.sensing_sure_range == cfg.move_length
        w = new_world(cfg, list(range(2_000_000, 2_000_040)))
        for b in range(w.batch):
            for i, p in enumerate(w.pos[b]):
                d = np.sqrt(((w.obstacles[b] - p) ** 2).sum(axis=-1)) - cfg.obstacle_radius
                assert w.sensing.sensed[b][d <= cfg.move_length].all(), (name, b, i)


def test_targets_are_found_by_chance_falling_with_distance():
    cfg = ScenarioConfig(task="search", width=60, height=60, margin=5, n_drones=1, n_targets=1, move_length=1,
                         detect_radius=5, target_detection="falloff")
    n = 400
    found = {}
    for d in (0, 5):
        w = new_world(cfg, list(range(n)))
        for b in range(n):
            place(w, drones=[[30, 30]], targets=[[31 + d, 30]], b=b)
        step(w, np.full((n, 1), 3))                 # right: the drone lands d cells from the target
        found[d] = float((w.t_state[:, 0] == REACHED).mean())
    assert found[0] == 1.0
    assert abs(found[5] - 1 / 6) < 4 * np.sqrt((1 / 6) * (5 / 6) / n)


def test_snapshot_carries_the_team_map_and_rng_and_replays_exactly():
    cfg = load_scenario("search2d-obstacles-groups-2-sensed")
    w = new_world(cfg, 2_000_001)
    ctrls = make_controllers(cfg, "hybrid", GreedyPolicy(cfg.n_actions, cfg.move_length, cfg.obs_size))
    for _ in range(60):
        play_cycle(w, ctrls)
    snap = w.to_dict()
    assert len(snap["sensing"]["sensed"][0]) == cfg.n_obstacles
    mems = [c.state_dict() for c in ctrls]
    w2 = World.from_dict(snap)
    assert np.array_equal(w2.known, w.known) and np.array_equal(w2.sensing.sensed, w.sensing.sensed)
    ctrls2 = make_controllers(cfg, "hybrid", GreedyPolicy(cfg.n_actions, cfg.move_length, cfg.obs_size))
    for c, m in zip(ctrls2, mems):
        c.load_state_dict(m)
    for _ in range(60):
        play_cycle(w, ctrls)
        play_cycle(w2, ctrls2)
    assert w.to_dict() == w2.to_dict()


def test_a_snapshot_without_its_sensing_state_is_refused():
    w = new_world(load_scenario("reach2d-obstacles-sensed"), 1)
    snap = w.to_dict()
    bad = dict(snap)
    del bad["sensing"]
    with pytest.raises(HybridnavError, match="lacks its 'sensing' table"):
        World.from_dict(bad)
    bad = {**snap, "sensing": {**snap["sensing"], "sensed": [[1, 0, 0, 0]]}}
    with pytest.raises(HybridnavError, match="sensing.sensed"):
        World.from_dict(bad)
    bad = {**snap, "sensing": {**snap["sensing"], "rngs": [{"bit_generator": "MT19937"}]}}
    with pytest.raises(HybridnavError, match="not a PCG64 state"):
        World.from_dict(bad)


def test_session_state_files_and_history_carry_the_team_map(tmp_path):
    from hybridnav.session import Session

    s = Session("search2d-obstacles-groups-2-sensed", seed=3, start_thread=False)
    try:
        while not s.view().sensed.any():
            s.step(5)
        v = s.view()
        path = s.save_file(tmp_path / "m.json")
        s.goto(0)
        assert not s.view().sensed.any()            # the map as it was at the start
        s.load_file(path)
        assert np.array_equal(s.view().sensed, v.sensed) and s.view().cycle == v.cycle
    finally:
        s.close()


def test_supervisor_draws_sensed_and_unsensed_obstacles_apart():
    viser = pytest.importorskip("viser")
    from hybridnav.session import Session
    from webui.scene import SceneView

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    s = Session("search2d-obstacles-groups-2-sensed", seed=3, start_thread=False)
    try:
        scene = SceneView(server.scene)
        scene.update(s.view())
        assert scene._sensing.drawn == {"known": 0, "unknown": 5}
        while not s.view().sensed.any():
            s.step(5)
        scene.update(s.view())
        k = int(s.view().sensed.sum())
        assert scene._sensing.drawn == {"known": k, "unknown": 5 - k}
        full = Session("search2d-obstacles-groups-2", seed=3, start_thread=False)
        scene.update(full.view())                   # full knowledge: the scene's own zones, no layer
        assert full.view().sensed is None and scene._sensing.drawn == {}
        full.close()
    finally:
        s.close()
        server.stop()
