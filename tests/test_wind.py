"""Wind (issue 22): the scenario fields, the push after the actions, the snapshot, the drones' estimate
and the hybrid's downwind margin."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hybridnav.agents import GreedyPolicy, make_controllers
from hybridnav.agents.base import Decision
from hybridnav.agents.hybrid import HybridReachController
from hybridnav.agents.wind_estimate import WARMUP, WindEstimate, guarded
from hybridnav.config import load_scenario
from hybridnav.errors import ConfigError, HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import World, new_world
from hybridnav.world.dynamics import step, step_numpy
from hybridnav.world.generate import place
from hybridnav.world.wind import steady_push

WINDY = {"wind_speed": 0.25, "wind_direction": 30.0, "wind_gust_prob": 0.3}


@pytest.mark.parametrize("field, value, words", [
    ("wind_speed", -0.25, "wind_speed must be a finite number in [0, 2], got -0.25"),
    ("wind_gust_prob", 1.5, "wind_gust_prob must be a finite number in [0, 1], got 1.5"),
    ("wind_direction", 400, "wind_direction must be a finite number in [0, 360], got 400"),
    ("wind_gust_cells", 0, "wind_gust_cells must be an integer in [1, 5], got 0"),
    ("wind_gust_spread", float("nan"), "wind_gust_spread must be a finite number in [0, 180]"),
])
def test_bad_wind_values_are_refused_naming_the_field(field, value, words):
    with pytest.raises(ConfigError) as e:
        load_scenario("reach2d-obstacles", **{field: value})
    assert words in str(e.value)


def test_cli_refuses_negative_wind_on_one_line_with_status_2(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('task = "reach"\nwind_speed = -1\n')
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    want = "hybridnav: error: s.toml: wind_speed must be a finite number in [0, 2], got -1"
    assert r.stderr.strip().splitlines() == [want]


def test_a_scenario_without_wind_writes_no_wind_fields():
    assert "wind_speed" not in load_scenario("reach2d-obstacles").to_dict()
    windy = load_scenario("reach2d-obstacles-wind")
    assert windy.wind_on and windy.to_dict()["wind_speed"] == 0.25


@pytest.mark.parametrize("direction", [0.0, 30.0, 135.0, 270.0])
def test_the_steady_push_sums_to_the_rounded_drift(direction):
    cfg = load_scenario("reach2d", wind_speed=0.25, wind_direction=direction)
    cycles = np.arange(1, 101)
    pushes = np.stack([steady_push(cfg, np.array([c]))[0] for c in cycles])
    assert np.abs(pushes).max() <= 1
    v = 0.25 * np.array([np.cos(np.radians(direction)), np.sin(np.radians(direction))])
    np.testing.assert_array_equal(pushes.cumsum(axis=0), np.floor(cycles[:, None] * v + 0.5))


def test_steady_wind_moves_a_drone_after_its_action_one_cell_every_4_cycles():
    cfg = load_scenario("reach2d", wind_speed=0.25, wind_direction=0.0, n_targets=1)
    w = place(new_world(cfg, 0), drones=[[60, 60], [150, 150]], targets=[[20, 180]])
    xs = []
    for _ in range(8):
        step(w, np.array([[0, 0]]))       # forward (+y) 2 cells; the wind adds +x
        xs.append(int(w.pos[0, 0, 0]))
    assert xs == [60, 61, 61, 61, 61, 62, 62, 62]
    assert w.pos[0, 0, 1] == 60 + 16


def test_the_wind_blows_a_drone_into_a_forbidden_cell_a_hit_with_the_penalty():
    obstacles = [[100, 100], [150, 50], [50, 150], [150, 150]]
    for speed, hit in ((0.0, False), (1.0, True)):
        cfg = load_scenario("reach2d-obstacles", wind_speed=speed, wind_direction=0.0)
        # Forward lands at (92, 100), 8 cells left of the obstacle (its zone reaches 7): free; a cell of wind is not.
        w = place(new_world(cfg, 0), drones=[[92, 98], [20, 20]], obstacles=obstacles)
        ev = step(w, np.array([[0, 0]]))
        assert bool(ev.hit[0, 0]) is hit and bool(w.alive[0, 0]) is not hit
        assert w.pos[0, 0].tolist() == ([93, 100] if hit else [92, 100])
    assert ev.reward[0, 0] < -0.5 * cfg.obstacle_penalty and w.is_forbidden(0, w.pos[0, 0])


def test_compiled_and_numpy_steps_blow_alike_and_the_gusts_are_seeded():
    cfg = load_scenario("reach2d-obstacles", **WINDY)
    a, b, c = new_world(cfg, 2_000_001), new_world(cfg, 2_000_001), new_world(cfg, 2_000_001)
    rng = np.random.default_rng(0)
    for _ in range(60):
        acts = rng.integers(0, 4, (1, 2))
        ea, eb = step(a, acts), step_numpy(b, acts)
        step(c, acts)
        assert a.pos.tolist() == b.pos.tolist() == c.pos.tolist()
        assert ea.hit.tolist() == eb.hit.tolist() and np.allclose(ea.reward, eb.reward)


def test_the_wind_rng_travels_in_the_world_snapshot():
    cfg = load_scenario("reach2d-obstacles", **WINDY)
    w = new_world(cfg, 2_000_002)
    rng = np.random.default_rng(1)
    for _ in range(10):
        step(w, rng.integers(0, 4, (1, 2)))
    copy = World.from_dict(json.loads(json.dumps(w.to_dict())))
    for _ in range(40):
        acts = rng.integers(0, 4, (1, 2))
        step(w, acts)
        step(copy, acts)
        assert w.pos.tolist() == copy.pos.tolist() and w.alive.tolist() == copy.alive.tolist()


def test_controllers_without_wind_keep_no_estimate():
    cfg = load_scenario("reach2d-obstacles")
    w = new_world(cfg, 2_000_003)
    ctrls = make_controllers(cfg, "hybrid", GreedyPolicy(4, 2))
    for _ in range(5):
        play_cycle(w, ctrls)
    assert all("wind" not in c.state_dict() for c in ctrls)


def test_the_drones_estimate_the_drift_from_their_own_displacements():
    cfg = load_scenario("reach2d", wind_speed=0.5, wind_direction=90.0, n_targets=1, max_cycles=400)
    w = place(new_world(cfg, 0), drones=[[60, 100], [140, 100]], targets=[[100, 30]])
    ctrls = make_controllers(cfg, "hybrid", GreedyPolicy(4, 2))
    for _ in range(21):
        play_cycle(w, ctrls)
    est = ctrls[0].wind
    assert est.seen == 20 and est.drift(2) == pytest.approx([0.0, 0.5])
    np.testing.assert_array_equal(est.margin(2), [[0, 0], [2, 0]])   # 1 cell more than the push, downwind only


def test_a_windy_memory_round_trips_and_the_mission_replays():
    cfg = load_scenario("reach2d-obstacles-wind")
    w = new_world(cfg, 2_000_004)
    ctrls = make_controllers(cfg, "hybrid", GreedyPolicy(4, 2))
    for _ in range(15):
        play_cycle(w, ctrls)
    w2 = World.from_dict(json.loads(json.dumps(w.to_dict())))
    ctrls2 = make_controllers(cfg, "hybrid", GreedyPolicy(4, 2))
    for c, c2 in zip(ctrls, ctrls2):
        c2.load_state_dict(json.loads(json.dumps(c.state_dict())))
        assert c2.state_dict() == c.state_dict() and "wind" in c.state_dict()
    for _ in range(30):
        d1, d2 = play_cycle(w, ctrls).decisions, play_cycle(w2, ctrls2).decisions
        assert {n: x.to_dict() for n, x in d1.items()} == {n: x.to_dict() for n, x in d2.items()}
    bad = ctrls[0].state_dict()
    bad["wind"] = {**bad["wind"], "most": [1, 2, 3]}
    with pytest.raises(HybridnavError, match="wind"):
        HybridReachController(GreedyPolicy(4, 2)).load_state_dict(bad)


def test_the_guard_keeps_a_downwind_margin_and_says_why():
    cfg = load_scenario("reach2d", wind_speed=0.25, wind_direction=0.0, n_targets=1)
    w = place(new_world(cfg, 0), drones=[[100, 100], [40, 40]], targets=[[100, 180]])
    est = WindEstimate(seen=WARMUP, total=[2.0, 0.0, 0.0], pushes=2, most=[1, 0, 0, 0, 0, 0])
    # Forward lands at (100, 102): a forbidden cell two cells downwind (+x) of it is inside the margin.
    w.forbidden[0, 102 + w.pad[0], 102 + w.pad[1]] = True
    d = guarded(est, w, 0, 0, Decision(0, "learned", (100.0, 180.0), "policy p=0.90"))
    assert d.action != 0 and d.mode == "avoid" and "wind" in d.reason and "estimated wind drift (+0.25" in d.reason
    # Upwind of the landing nothing is kept clear: the same cell on the -x side changes nothing.
    w.forbidden[0, 102 + w.pad[0], 102 + w.pad[1]] = False
    w.forbidden[0, 98 + w.pad[0], 102 + w.pad[1]] = True
    d = guarded(est, w, 0, 0, Decision(0, "learned", (100.0, 180.0), "policy p=0.90"))
    assert d.action == 0 and d.reason == "policy p=0.90"
    assert est.landing == [100, 102] and est.at == 0
