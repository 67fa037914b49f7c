"""The rule engine on hand-built worlds: assignment, stuck detection, avoidance, the sweep's coverage."""

import json
import math

import numpy as np
import pytest

from hybridnav.agents import GreedyPolicy, PolicyController
from hybridnav.agents.hybrid import HybridReachController, SweepController
from hybridnav.agents.rules import (
    Avoider,
    StuckDetector,
    SweepRule,
    _components,
    _components_python,
    free_actions,
    local_obstacle,
    move_is_free,
    segment_is_free,
)
from hybridnav.agents.sweep_geometry import SWEEP_PATTERNS, lane_ends, lane_split, lane_xs, spiral_offsets, sweep_plans
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import ACTIVE, REACHED, assign_targets, new_world, step
from hybridnav.world.generate import place

FWD, BACK, LEFT, RIGHT = range(4)



def fly(world, controllers, cycles):
    """Play up to ``cycles`` cycles; returns the decisions' modes and whether anyone died."""
    modes = []
    for _ in range(cycles):
        if world.done()[0]:
            break
        rec = play_cycle(world, controllers)
        modes += [d.mode for d in rec.decisions.values()]
    return modes


# ----- assignment --------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_assignment_is_distinct_while_targets_outnumber_drones(seed):
    cfg = ScenarioConfig(n_drones=3, n_targets=5)
    w = new_world(cfg, seed)
    rng = np.random.default_rng(seed)
    while (w.t_state[0] == ACTIVE).sum() >= w.alive[0].sum():
        a = w.assigned[0][w.alive[0]]
        assert (a >= 0).all() and len(set(a.tolist())) == len(a), a
        # Each drone has the closest target not taken by a drone before it.
        j = int(rng.choice(np.flatnonzero(w.t_state[0] == ACTIVE)))
        w.t_state[0, j] = REACHED
        assign_targets(w, 0)
        if (w.t_state[0] == ACTIVE).sum() == 0:
            break
    assert (w.assigned[0][w.alive[0]] >= 0).all() or (w.t_state[0] == ACTIVE).sum() == 0


def test_assignment_picks_the_closest_target():
    w = place(new_world(load_scenario("reach2d"), 0), drones=[[50, 50], [150, 150]],
              targets=[[140, 150], [60, 50], [100, 100], [20, 180]])
    assert w.assigned[0].tolist() == [1, 0]


# ----- stuck detection ---------------------------------------------------------------------------
def test_stuck_detector_counts_moves_without_a_new_best():
    s = StuckDetector(window=3)
    key = [5.0, 5.0]
    assert not s.update(key, 10.0)
    assert not s.update(key, 8.0)          # a new best: counter reset
    assert not s.update(key, 10.0)         # 1
    assert not s.update(key, 8.0)          # 2 (equal is no progress)
    assert s.update(key, 10.0)             # 3 -> stuck
    assert not s.update([6.0, 6.0], 10.0)  # another target starts afresh
    back = StuckDetector.from_dict(s.to_dict())
    assert back == s


# ----- seeing and moving -------------------------------------------------------------------------
def test_move_checks_match_the_world():
    cfg = ScenarioConfig(n_obstacles=4)
    for seed in range(5):
        w = new_world(cfg, seed)
        rng = np.random.default_rng(seed)
        free = np.argwhere(w.free_mask(0))
        for cell in free[rng.choice(len(free), 40)]:
            for a in range(4):
                probe = w.copy()
                probe.pos[0, 0] = cell
                ev = step(probe, np.array([[a, 0]]), active=None)
                assert move_is_free(w, 0, cell, a) == (not ev.hit[0, 0])


def test_segment_free_and_obstacle_estimate():
    cfg = load_scenario("reach2d-obstacles")
    w = place(new_world(cfg, 0), drones=[[100, 90], [30, 30]], targets=[[100, 150]] * 4,
              obstacles=[[100, 100], [150, 40], [40, 150], [160, 160]])
    assert not segment_is_free(w, 0, w.pos[0, 0], w.targets[0, 0])
    assert segment_is_free(w, 0, np.array([120, 100]), np.array([120, 160]))
    c = local_obstacle(w, 0, w.pos[0, 0], w.targets[0, 0])
    assert c is not None and np.hypot(*(c - [100, 100])) < 1.5
    # Seen from the side, the estimate is still the disc's centre.
    c = local_obstacle(w, 0, np.array([91, 100]), w.targets[0, 0])
    assert c is not None and np.hypot(*(c - [100, 100])) < 1.5


# ----- avoidance ---------------------------------------------------------------------------------
def _wall_world():
    """A wall of three merged discs straight between the drone and its target."""
    cfg = ScenarioConfig(name="wall", n_drones=1, n_targets=1, n_obstacles=3, obstacle_radius=7.0)
    return place(new_world(cfg, 0), drones=[[100, 60]], targets=[[100, 150]],
                 obstacles=[[88, 100], [100, 100], [112, 100]])


def test_a_wall_between_drone_and_target_is_walked_around():
    pol = GreedyPolicy(4, 2)
    # The policy alone walks into the wall's face and stays there.
    w = _wall_world()
    fly(w, [PolicyController(pol)], 150)
    assert w.t_state[0, 0] == ACTIVE and w.alive[0, 0]
    # With the rules the drone goes round the wall and takes the target, without touching it.
    w = _wall_world()
    modes = fly(w, [HybridReachController(pol)], 150)
    assert w.t_state[0, 0] == REACHED and w.alive[0, 0]
    assert "avoid" in modes and "learned" in modes


def test_avoidance_circles_the_obstacle_at_a_safe_distance():
    cfg = load_scenario("reach2d-obstacles")
    w = place(new_world(cfg, 0), drones=[[100, 88], [20, 20]], targets=[[100, 130]] + [[20, 24]] * 3,
              obstacles=[[100, 100], [160, 40], [40, 160], [170, 170]])
    av = Avoider()
    pos = w.pos[0, 0]
    av.start(w, 0, pos, w.targets[0, 0], 42.0)
    radii, angles = [], []
    for _ in range(12):
        a, fict, _why = av.step(w, 0, w.pos[0, 0], w.targets[0, 0])
        assert move_is_free(w, 0, w.pos[0, 0], a)
        # The fictitious target is on a circle round the obstacle, clear of its zone.
        assert np.hypot(*(fict[:2] - [100, 100])) > cfg.obstacle_radius + 1
        step(w, np.array([[a, FWD]]))
        rel = w.pos[0, 0] - [100, 100]
        radii.append(np.hypot(*rel))
        angles.append(math.atan2(rel[1], rel[0]))
    assert w.alive[0, 0]
    assert min(radii) > cfg.obstacle_radius and max(radii) < 3 * cfg.obstacle_radius
    # It turned steadily one way round.
    turn = np.diff(np.unwrap(angles))
    assert (np.sign(turn[np.abs(turn) > 1e-9]) == np.sign(turn.sum())).mean() > 0.8
    assert abs(sum(turn)) > math.radians(60)


def test_avoider_state_round_trips():
    av = Avoider(active=True, side=-1, entry_dist=12.5, steps=3, centre=[1.5, 2.5], fict=[3.0, 4.0])
    assert Avoider.from_dict(av.to_dict()) == av
    with pytest.raises(HybridnavError, match="unknown nope"):
        Avoider.from_dict({**av.to_dict(), "nope": 1})
    with pytest.raises(HybridnavError, match="avoider.side must be one of 1, -1"):
        Avoider.from_dict({**av.to_dict(), "side": True})
    with pytest.raises(HybridnavError, match="avoider.centre"):
        Avoider.from_dict({**av.to_dict(), "centre": [1.0, float("nan")]})


# ----- the sweep ---------------------------------------------------------------------------------
def test_lanes_cover_every_column_and_split_contiguously():
    for cfg in (load_scenario("search2d-groups-1"), ScenarioConfig(task="search", width=97, n_drones=3,
                                                                    detect_radius=3, move_length=1)):
        xs = lane_xs(cfg)
        r = cfg.detect_radius
        for x in range(cfg.margin, cfg.width - cfg.margin):
            assert min(abs(x - lx) for lx in xs) <= r
        split = lane_split(cfg)
        assert len(split) == cfg.n_drones
        assert sum(split, []) == list(range(len(xs)))
        sizes = [len(s) for s in split]
        assert max(sizes) - min(sizes) <= 2


def _covered(cfg, positions, shape):
    cov = np.zeros(shape, dtype=bool)
    r = cfg.detect_radius
    for x, y in positions:
        cov[max(x - r, 0):x + r + 1, max(y - r, 0):y + r + 1] = True
    return cov


def _reachable(world, start):
    """Free cells reachable from ``start`` with unit moves (the sweep's move_length is 1)."""
    free = world.free_mask(0)
    seen = np.zeros_like(free)
    stack = [tuple(start)]
    seen[stack[0]] = True
    while stack:
        x, y = stack.pop()
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            u, v = x + dx, y + dy
            if 0 <= u < free.shape[0] and 0 <= v < free.shape[1] and free[u, v] and not seen[u, v]:
                seen[u, v] = True
                stack.append((u, v))
    return seen


def _sweep_once(world, cycles, pattern="lanes"):
    """Fly two sweep controllers until both finished their first pass; return every cell visited."""
    cfg = world.config
    ctrls = [SweepController(), SweepController()]
    for c in ctrls:
        c.sweep = SweepRule(pattern=pattern)
    world.t_state[0] = REACHED      # nothing to find: the sweep just flies (the episode never ends)
    visited = [tuple(p) for p in world.pos[0]]
    own = [len(s) for s in sweep_plans(cfg, pattern)]
    for _ in range(cycles):
        play_cycle(world, ctrls)
        assert world.alive[0].all()
        visited += [tuple(p) for p in world.pos[0]]
        if all(c.sweep.cursor >= n for c, n in zip(ctrls, own)):
            break
    else:
        pytest.fail("the sweep did not finish its lanes")
    return visited


@pytest.mark.parametrize("pattern", SWEEP_PATTERNS)
def test_sweep_covers_every_cell_without_obstacles(pattern):
    cfg = ScenarioConfig(task="search", width=70, height=60, margin=5, detect_radius=3, move_length=1,
                         drone_start="corner", max_cycles=5000)
    w = new_world(cfg, 0)
    visited = _sweep_once(w, 3000, pattern)
    cov = _covered(cfg, visited, cfg.shape)
    assert cov[w.free_mask(0)].all()


@pytest.mark.parametrize("pattern", SWEEP_PATTERNS)
@pytest.mark.parametrize("centre", [(26, 30), (31, 22), (45, 40), (8, 30), (35, 53)])
def test_sweep_covers_every_reachable_cell_round_an_obstacle(centre, pattern):
    cfg = ScenarioConfig(task="search", width=70, height=60, margin=5, detect_radius=3, move_length=1,
                         n_obstacles=1, obstacle_radius=5.0, drone_start="corner", max_cycles=5000)
    w = new_world(cfg, 0)
    w.obstacles[0] = [centre]
    w.rebuild_forbidden(0)
    visited = _sweep_once(w, 4000, pattern)
    cov = _covered(cfg, visited, cfg.shape)
    reach = _reachable(w, w.pos[0, 0])
    missing = np.argwhere(reach & ~cov)
    assert missing.size == 0, missing[:10]


@pytest.mark.parametrize("pattern", SWEEP_PATTERNS)
def test_sweep_rule_state_round_trips(pattern):
    cfg = load_scenario("search2d-obstacles-groups-1")
    w = new_world(cfg, 3)
    rule = SweepRule(pattern=pattern)
    for _ in range(30):
        a, _why = rule.decide(w, 0, 0)
        step(w, np.array([[a, 0]]))
    back = SweepRule.from_dict(json.loads(json.dumps(rule.to_dict())))
    assert back == rule
    with pytest.raises(HybridnavError, match=r"sweep\.plan\[0\] must be a pass along x or along y"):
        SweepRule.from_dict({**rule.to_dict(), "plan": [[1, 2, 3, 4]]})
    with pytest.raises(HybridnavError,
                       match="sweep.pattern must be one of 'lanes', 'core-first', 'prior-greedy', 'auto'"):
        SweepRule.from_dict({**rule.to_dict(), "pattern": "spiral"})


@pytest.mark.parametrize("n_drones", [1, 2, 3])
def test_core_first_plan_covers_the_area_with_the_core_before_the_rim(n_drones):
    cfg = ScenarioConfig(task="search", width=200, height=160, margin=10, detect_radius=5, move_length=1,
                         n_drones=n_drones, drone_start="corner", max_cycles=9000)
    plans = sweep_plans(cfg, "core-first")
    assert len(plans) == n_drones
    r, s = cfg.detect_radius, 2 * cfg.detect_radius + 1
    inner = np.zeros(cfg.shape, dtype=bool)
    inner[cfg.margin:cfg.width - cfg.margin, cfg.margin:cfg.height - cfg.margin] = True
    cov = np.zeros(cfg.shape, dtype=bool)
    lengths = []
    for plan in plans:
        first_rim = None
        for k, (x0, y0, x1, y1) in enumerate(plan):
            assert x0 == x1 or y0 == y1
            cov[min(x0, x1) - r:max(x0, x1) + r + 1, min(y0, y1) - r:max(y0, y1) + r + 1] = True
            on_rim = min(x0, x1) < cfg.margin + s or max(x0, x1) >= cfg.width - cfg.margin - s \
                or min(y0, y1) < cfg.margin + s or max(y0, y1) >= cfg.height - cfg.margin - s
            if on_rim and first_rim is None:
                first_rim = k
            if first_rim is not None:
                assert on_rim, f"pass {k} {plan[k]} is in the core after the rim began"
        lengths.append(sum(abs(x1 - x0) + abs(y1 - y0) for x0, y0, x1, y1 in plan))
    assert cov[inner].all()
    # Each drone's share of the plan is balanced; the whole is at most 10% longer than the lanes.
    lanes = sum(abs(x1 - x0) + abs(y1 - y0) for plan in sweep_plans(cfg, "lanes") for x0, y0, x1, y1 in plan)
    assert sum(lengths) <= 1.10 * lanes
    assert max(lengths) <= 1.25 * min(lengths)


def test_core_first_falls_back_to_lanes_in_a_small_world():
    cfg = ScenarioConfig(task="search", width=30, height=30, margin=5, detect_radius=5, move_length=1,
                         drone_start="corner", max_cycles=3000)
    assert sweep_plans(cfg, "core-first") == sweep_plans(cfg, "lanes")
    with pytest.raises(HybridnavError,
                       match="sweep pattern must be one of lanes, core-first, prior-greedy, auto, got 'zigzag'"):
        sweep_plans(cfg, "zigzag")


def test_auto_pattern_orders_by_the_prior_for_static_targets_and_flies_lanes_for_fleeing_ones():
    static, moving = load_scenario("search2d-groups-4"), load_scenario("search2d-moving-groups-4")
    assert sweep_plans(static, "auto") == sweep_plans(static, "prior-greedy")
    assert sweep_plans(static, "prior-greedy") != sweep_plans(static, "core-first")
    assert sweep_plans(moving, "auto") == sweep_plans(moving, "lanes")
    # Where the prior-greedy plan does not apply (random starts), it falls back to core-first.
    scattered = static.replace(drone_start="random")
    assert sweep_plans(scattered, "prior-greedy") == sweep_plans(scattered, "core-first")


def test_free_actions_and_spiral():
    cfg = load_scenario("reach2d")
    w = place(new_world(cfg, 0), drones=[[10, 10], [100, 100]], targets=[[50, 50]] * 4)
    assert free_actions(w, 0, w.pos[0, 0]).tolist() == [True, False, False, True]
    offs = spiral_offsets(11, 2)
    assert offs[0] == (0, 0) and len(offs) == 1 + 8 + 16
    assert len(set(offs)) == len(offs)
    assert max(max(abs(a), abs(b)) for a, b in offs[1:9]) == 11
    y_lo, y_hi = lane_ends(load_scenario("search2d-groups-1"))
    assert (y_lo, y_hi) == (15, 184)


def test_sweep_gets_past_an_obstacle_that_closes_the_bottom_row():
    # Drone 1 flies along the bottom row to its first lane; a zone touching the margin blocks the
    # row and there is no way round it on the margin's side: it must go over it, not grope along
    # the margin.  (Turning toward the margin first and back after stalling took twice as long.)
    cfg = ScenarioConfig(task="search", width=100, height=80, margin=5, detect_radius=3, move_length=1,
                         n_obstacles=1, obstacle_radius=6.0, drone_start="corner", max_cycles=5000)
    w = new_world(cfg, 0)
    w.obstacles[0] = [[30, 8]]
    w.rebuild_forbidden(0)
    w.t_state[0] = REACHED
    ctrls = [SweepController(), SweepController()]
    first_lane = lane_xs(cfg)[lane_split(cfg)[1][0]]
    for _ in range(100):
        play_cycle(w, ctrls)
        if ctrls[1].sweep.leg == "lane":
            break
    assert ctrls[1].sweep.leg == "lane" and ctrls[1].sweep.cursor == 0
    assert abs(int(w.pos[0, 1, 0]) - first_lane) <= 1 and w.alive[0].all()
    # The evaluation episode where this was found: drone 1 lost its whole sweep to the trap.
    cfg = load_scenario("search2d-obstacles-groups-1")
    w = new_world(cfg, 1_000_036)
    ctrls = [SweepController(), SweepController()]
    for _ in range(400):
        play_cycle(w, ctrls)
    assert ctrls[1].sweep.cursor >= 1


def test_corner_starts_are_never_dead_ends():
    # Seed 1_000_118 put drone 0 in a one-cell pocket between a zone and the margin: with no
    # "stay" action it died at its first move under every controller (the oracle included).
    cfg = load_scenario("search2d-obstacles-groups-1")
    for seed in (1_000_118, *range(40)):
        w = new_world(cfg, seed)
        for n in range(cfg.n_drones):
            assert free_actions(w, 0, w.pos[0, n]).any(), (seed, n, w.pos[0, n])


def test_a_pass_the_sweep_cannot_get_past_is_cut_not_dropped():
    # Round an obstacle cluster the avoidance gives up: the pass goes on one window further along
    # (the drone flies round to there), so its far side is still seen; a short rest is dropped.
    cfg = ScenarioConfig(task="search", width=100, height=60, margin=5, detect_radius=3, move_length=1,
                         drone_start="corner", max_cycles=3000)
    rule = SweepRule(plan=[[10, 20, 90, 20], [90, 30, 10, 30]], cursor=0, leg="lane", reach=30, started=True)
    rule._give_up_leg(cfg, np.array([28, 24]))
    assert rule.plan[0] == [30 + cfg.obs_size, 20, 90, 20] and rule.cursor == 0 and rule.leg == "to_lane"
    # Heading -x: "further along" is lower x; the drone's own position counts when it is farther.
    rule = SweepRule(plan=[[90, 30, 10, 30]], cursor=0, leg="lane", reach=70, started=True)
    rule._give_up_leg(cfg, np.array([64, 33]))
    assert rule.plan[0] == [64 - cfg.obs_size, 30, 10, 30]
    rule = SweepRule(plan=[[10, 20, 90, 20], [90, 30, 10, 30]], cursor=0, leg="lane", reach=80, started=True)
    rule._give_up_leg(cfg, np.array([80, 20]))
    assert rule.cursor == 1 and rule.plan[0] == [10, 20, 90, 20]
    # A drone that never got onto the pass's line (stuck in a pocket between zones short of it)
    # drops the pass and heads elsewhere; cutting would send it back at the same pocket.
    rule = SweepRule(plan=[[26, 160, 26, 15], [37, 15, 37, 184]], cursor=0, leg="lane", started=True)
    rule._give_up_leg(cfg, np.array([18, 180]))
    assert rule.cursor == 1 and rule.plan[0] == [26, 160, 26, 15]
    # Cut again after some progress: the start moves on past both the old start and the drone.
    rule = SweepRule(plan=[[26, 160, 26, 15]], cursor=0, leg="lane", reach=150, started=True)
    rule._give_up_leg(cfg, np.array([24, 170]))
    assert rule.plan[0] == [26, 150 - cfg.obs_size, 26, 15]


def test_compiled_window_components_equal_the_python_search():
    """The obstacle groups of a window (local_obstacle's): the compiled labelling gives every mask
    the same labels as the breadth-first search in Python, a lone cell, touching corners (two
    groups: 4-connected) and a full window included."""
    rng = np.random.default_rng(11)
    masks = [rng.random((20, 20)) < rng.random() for _ in range(300)]
    diag = np.zeros((20, 20), dtype=bool)
    diag[[3, 4], [3, 4]] = True
    masks += [np.zeros((20, 20), dtype=bool), np.ones((20, 20), dtype=bool), diag]
    for m in masks:
        assert np.array_equal(_components(m), _components_python(m))
    assert _components(diag).max() == 2 and _components(np.ones((20, 20), dtype=bool)).max() == 1
