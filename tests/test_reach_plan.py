"""The reach hybrid's joint target plan and map detour (hybridnav/agents/reach_plan.py, HybridReachController's
defaults since issue 19; ``PAPER_REACH_RULES`` the paper's closest-first targets and circle)."""

import json

import numpy as np
import pytest

from hybridnav.agents import greedy_policy, make_controllers
from hybridnav.agents.hybrid import PAPER_REACH_RULES, HybridReachController
from hybridnav.agents.reach_plan import KnownMapDetour, can_take, leg_moves, plan_applies, plan_targets, plan_work
from hybridnav.agents.rules import move_is_free
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle, run_episode
from hybridnav.world import ACTION_DELTAS, ACTIVE, REACHED, World, assign_targets, new_world


def _world(name, drones, targets, **overrides):
    """A world of ``name`` with the drones and targets put where a test wants them."""
    cfg = load_scenario(name, **overrides)
    w = new_world(cfg, 1)
    w.pos[0] = np.asarray(drones)
    w.targets[0] = np.asarray(targets)
    w.assigned[0] = -1
    return w


def test_a_far_target_is_sent_a_drone_first_where_closest_first_leaves_it_to_the_end():
    # Three targets to the east in a row, one far to the west: closest-first gives both drones an eastern one
    # and the western one to whoever finishes first (about 14 + 95 moves); the plan sends drone 0 west at
    # at once (80 cells) while drone 1 takes the row (19).
    w = _world("reach2d", [[100, 100], [101, 100]], [[110, 100], [115, 100], [120, 100], [20, 100]], n_obstacles=0)
    assert plan_targets(w, 0) == {0: 3, 1: 0}
    assign_targets(w, 0)
    assert w.assigned[0].tolist() == [0, 1]
    # 80 cells, the last within the capture radius (1), 2 cells a move.
    assert (w.config.capture_radius, w.config.move_length) == (1, 2)
    assert leg_moves(w.config, w.pos[0, 0], w.targets[0, 3]) == 40
    # A human pins drone 0 to the nearest target: it flies that one, and the plan is drone 1's alone, the
    # other three in the order that ends soonest (120, 115, then west: 9 + 2 + 47 moves; 115 first: 7 + 2 + 50).
    w.assigned[0, 0], w.pinned[0, 0] = 0, True
    assert plan_targets(w, 0) == {1: 2}


def test_a_target_off_a_drones_lattice_goes_to_a_drone_that_can_take_it():
    # Moves of 2 cells keep a drone on its lattice: drone 0 (even x) stands next to target 0, but every cell on
    # its lattice within the capture radius is made forbidden; drone 1 (odd x) can take it.
    w = _world("reach3d-obstacles-4", [[100, 100, 10], [141, 100, 10]], [[103, 100, 10], [140, 120, 10]],
               n_targets=2, n_obstacles=0)   # no ball: only the geofence and the cells set below are forbidden
    t = w.targets[0, 0]
    pad = np.asarray(w.pad)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (t[0] + dx) % 2 == 0:
                    w.known[(0, *(t + [dx, dy, dz] + pad))] = True
    assert not can_take(w, 0, w.pos[0, 0], t) and can_take(w, 0, w.pos[0, 1], t)
    assign_targets(w, 0)
    assert w.assigned[0, 0] == 0          # closest-first: drone 0, which can never take it
    # Drone 1 takes it (19 moves) and drone 0 the other target (30 moves): the latest capture is soonest so.
    assert plan_targets(w, 0) == {0: 1, 1: 0}


@pytest.mark.parametrize("scenario,seed,cycles", [
    ("reach3d-obstacles-20", 2_000_181, 110),   # the far target in a corner, left to the end by closest-first
    ("reach3d-obstacles-16", 2_000_173, 118),   # a target off the lattice of the drone closest-first gives it
])
def test_the_plan_wins_episodes_closest_first_loses(scenario, seed, cycles):
    """Development worlds the oracle wins and the paper's hybrid loses: flown by the same (greedy) policy, the
    plan takes every target in time, every decision the policy's own."""
    cfg = load_scenario(scenario)
    pol = greedy_policy(cfg)
    off = run_episode(new_world(cfg, seed), [HybridReachController(pol, **PAPER_REACH_RULES)
                                             for _ in range(cfg.n_drones)])
    on = run_episode(new_world(cfg, seed), [HybridReachController(pol, plan=True, detour="circle")
                                            for _ in range(cfg.n_drones)])
    assert not off.success and off.cycles == cfg.max_cycles and off.reached == 3
    assert on.success and on.cycles == cycles and on.dead == 0
    assert set(on.modes) == {"learned"}


def test_the_plan_travels_in_the_memory_and_the_option_off_writes_nothing_new():
    cfg = load_scenario("reach3d-obstacles-20")
    pol = greedy_policy(cfg)
    default = make_controllers(cfg, "hybrid", policy=pol)
    assert all(c.joint_plan and c.detour_kind == "map" for c in default)
    w = new_world(cfg, 2_000_181)
    off = [HybridReachController(pol, **PAPER_REACH_RULES) for _ in range(cfg.n_drones)]
    play_cycle(w, off)
    assert all("plan" not in c.state_dict() for c in off)
    w = new_world(cfg, 2_000_181)
    ctrls = [HybridReachController(pol, plan=True) for _ in range(cfg.n_drones)]
    for _ in range(40):               # past the first capture (cycle 34): planned again for targets 1-3
        play_cycle(w, ctrls)
    snapshot = json.loads(json.dumps(w.to_dict()))
    saved = [json.loads(json.dumps(c.state_dict())) for c in ctrls]
    assert [m["plan"][1:] for m in saved] == [[1, 2, 3, -1, 0, 1]] * 2
    want = [play_cycle(w, ctrls).decisions for _ in range(30)]
    # A snapshot goes on with the same decisions (through the next capture, cycle 44: planned again).
    w2 = World.from_dict(snapshot)
    back = [HybridReachController(pol, plan=True) for _ in range(cfg.n_drones)]
    for c, m in zip(back, saved, strict=True):
        c.load_state_dict(m)
    assert [c.state_dict() for c in back] == saved
    assert [play_cycle(w2, back).decisions for _ in range(30)] == want
    assert [c.state_dict() for c in back] == [c.state_dict() for c in ctrls]
    for bad in ([5], [0, 1, 2], [-2, 1, -1, 0], "x", [0, True, -1, 0]):
        with pytest.raises(HybridnavError, match="controller memory hybrid-reach.plan must be"):
            HybridReachController(pol, plan=True).load_state_dict({**saved[0], "plan": bad})


def test_the_detour_on_the_known_map_goes_round_a_roof_the_circle_cannot():
    # A roof of forbidden cells between a drone and the target straight below it: the obstacle-free way is
    # 8 moves down; the way the drones know goes round the roof's edge, and following the detour's moves takes
    # the target in exactly that many moves, never across a known forbidden cell.
    w = _world("reach3d-obstacles-4", [[100, 100, 20], [40, 40, 20]], [[100, 100, 4], [40, 160, 20], [160, 40, 20],
                                                                       [160, 160, 20]], n_obstacles=0)
    pad = np.asarray(w.pad)
    w.known[0, 90 + pad[0]:111 + pad[0], 90 + pad[1]:111 + pad[1], 10 + pad[2]:13 + pad[2]] = True
    cfg, goal = w.config, w.targets[0, 0].astype(np.float64)
    det = KnownMapDetour()
    pos = w.pos[0, 0].copy()
    assert leg_moves(cfg, pos, goal) == 8 and not det.straight(w, 0, pos, goal)
    left = det.moves_left(w, 0, pos, goal)
    assert left > 8
    for k in range(int(left)):
        a, after = det.move(w, 0, pos, goal)
        assert after == left - k - 1
        assert move_is_free(w, 0, pos, a)
        pos = pos + cfg.move_length * ACTION_DELTAS[a, :3]
    assert np.abs(pos - goal).max() <= cfg.capture_radius
    # Past the roof's edge the way left is straight again: the policy may fly it.
    side = np.array([112, 100, 12])
    assert det.straight(w, 0, side, goal) and det.moves_left(w, 0, side, goal) == leg_moves(cfg, side, goal)


def test_the_map_detour_wins_an_episode_the_circle_loses_and_hands_back_to_the_policy():
    """A development world the oracle wins (20 obstacles): the paper's circle keeps a stuck drone going
    round at its altitude until the cycles run out; the detour on the known map takes it round in a
    few moves and the policy flies the rest."""
    cfg = load_scenario("reach3d-obstacles-20")
    pol = greedy_policy(cfg)
    seed = 2_000_698
    circle = run_episode(new_world(cfg, seed), [HybridReachController(pol, detour="circle")
                                                for _ in range(cfg.n_drones)])
    mapped = run_episode(new_world(cfg, seed), [HybridReachController(pol) for _ in range(cfg.n_drones)])
    assert not circle.success and circle.modes["avoid"] > 100
    assert mapped.success and mapped.cycles == 105 and mapped.dead == 0
    assert 0 < mapped.modes["avoid"] <= 10 and mapped.modes["learned"] > 190
    with pytest.raises(HybridnavError, match="detour"):
        HybridReachController(pol, detour="bfs")


def test_in_wind_the_detour_stays_the_circle():
    """The wind guard refuses the known map's moves along the zones' edges: with wind the map detour is not
    flown, and the avoid decisions are the circle's (the same episode, move for move)."""
    cfg = load_scenario("reach3d-obstacles-8-wind")
    pol = greedy_policy(cfg)

    def reasons(detour):
        w = new_world(cfg, 2_000_008)    # 129 cycles, 15 of the avoid decisions the circle's
        ctrls = [HybridReachController(pol, plan=True, detour=detour) for _ in range(cfg.n_drones)]
        return [{n: (d.action, d.reason) for n, d in play_cycle(w, ctrls).decisions.items()} for _ in range(129)]

    circle = reasons("circle")
    assert any("stuck: round obstacle" in r for c in circle for _, r in c.values())
    assert reasons("map") == circle


def test_the_plan_is_bounded_a_fleet_keeps_the_worlds_assignment_until_few_targets_are_left():
    """The search over every split and order is refused above ``MAX_PLAN_WORK`` legs (plans x drones): a fleet
    of 16 drones and 32 targets flies the world's closest-first assignment, and is planned once few are left."""
    assert (plan_work(2, 4), plan_work(4, 4), plan_work(16, 2), plan_work(16, 3)) == (240, 3_360, 4_352, 78_336)
    assert plan_applies(2, 4) and plan_applies(4, 4) and plan_applies(16, 2)
    assert not plan_applies(16, 3) and not plan_applies(16, 32) and not plan_applies(2, 0) and not plan_applies(0, 4)
    assert plan_applies(2, 6) and not plan_applies(2, 7)      # 10,080 and 80,640 legs
    cfg = load_scenario("reach2d-fleet-16")
    w = new_world(cfg, 1_000_000)
    assert plan_targets(w, 0) is None
    ctrls = make_controllers(cfg, "hybrid", policy=greedy_policy(cfg))
    play_cycle(w, ctrls)
    assert all(c.plan is not None and c.plan[0] == -1 for c in ctrls)    # the world's assignment stands
    # Two targets left: planned, every drone the same plan, the kept search equal to a fresh one.
    w.t_state[0, 2:] = REACHED
    w.t_state[0, :2] = ACTIVE
    first = plan_targets(w, 0)
    assert first is not None and set(first) == set(range(16)) and set(first.values()) <= {-1, 0, 1}
    first[0] = 99                                                      # the caller's copy, not the kept plan
    again = plan_targets(w, 0)
    assert again is not None and again[0] != 99
    w.pos[0, 0] += 2                                                   # another world: searched again
    moved = plan_targets(w, 0)
    w.pos[0, 0] -= 2
    assert plan_targets(w, 0) == again and moved is not None


def test_a_drone_on_a_humans_waypoint_is_left_out_of_the_plan_and_planned_for_again_when_it_is_cleared():
    # The world of the first test: the plan sends drone 0 west (target 3) and drone 1 along the eastern row.  A
    # human sends drone 0 south instead (the supervisor's edit): the plan is drone 1's alone, every target its
    # own, the one the world still assigns drone 0 (target 0) included.
    from hybridnav.agents.reach_plan import plan_parties
    from hybridnav.session.edits import set_target

    w = _world("reach2d", [[100, 100], [101, 100]], [[110, 100], [115, 100], [120, 100], [20, 100]], n_obstacles=0)
    assign_targets(w, 0)
    assert plan_targets(w, 0) == {0: 3, 1: 0} and w.assigned[0].tolist() == [0, 1]
    set_target(w, 0, [100, 20])
    assert plan_parties(w, 0) == ([1], [0, 1, 2, 3])
    assert plan_targets(w, 0) == {1: 0}            # the row first (0, 1, 2), then west

    # The controllers on that world: drone 0 flies the waypoint, drone 1 the plan made without it, and the
    # reasons the drone panel shows say so.
    pol = greedy_policy(w.config)
    ctrls = [HybridReachController(pol) for _ in range(2)]
    d = play_cycle(w, ctrls).decisions
    assert d[0].target == (100.0, 20.0) and d[0].reason.endswith("· on a human's waypoint: out of the fleet's plan")
    assert d[1].target == (110.0, 100.0) and d[1].reason.endswith("· planned without d0 (on a human's waypoint)")
    assert ctrls[1].plan == [0, 0, 1, 2, 3, -1, 1]
    # The human clears the waypoint (the supervisor's "auto"): both drones are planned for again, as at the
    # start, and no reason names a human any more.
    set_target(w, 0, None)
    d = play_cycle(w, ctrls).decisions
    assert [c.plan[1:] for c in ctrls] == [[0, 1, 2, 3, -1, 0, 1]] * 2
    assert d[0].target == (20.0, 100.0) and d[1].target == (110.0, 100.0)
    assert not any("human" in x.reason for x in d.values())
    # Without a plan (the paper's rules) nothing is added: the world's assignment counts every drone.
    set_target(w, 0, [100, 20])
    paper = [HybridReachController(pol, **PAPER_REACH_RULES) for _ in range(2)]
    assert not any("human" in x.reason for x in play_cycle(w, paper).decisions.values())
    # Pinned to a target, then sent on a waypoint first: its target stays out of the plan too (it goes there
    # after the waypoint), and the reason names the waypoint.
    set_target(w, 0, 2)
    set_target(w, 0, [100, 30])
    assert w.pinned[0, 0] and plan_parties(w, 0) == ([1], [0, 1, 3])
    assert play_cycle(w, ctrls).decisions[0].reason.endswith("on a human's waypoint: out of the fleet's plan")


def test_in_the_supervisor_a_waypoint_no_longer_leaves_the_drones_on_one_target():
    """The supervisor's reach2d-obstacles, seed 11, the shipped policy: a human sends drone 0 to (26, 25) at
    the start.  Counted in the plan while it flew there, drone 0 was given targets it did not fly to; when it
    arrived (cycle 125) drone 1 still flew the plan made from where drone 0 had been, drone 0 planned afresh,
    and both went for target 1: the mission ended with a target left.  Left out, the drones split the targets
    and take all four."""
    from hybridnav.session import Session
    from webui.panels import Panels

    s = Session("reach2d-obstacles", 11, start_thread=False)
    s.set_target(0, [26, 25])
    s.step(1)
    v = s.view()
    assert "planned without d0 (on a human's waypoint)" in Panels._drone_text(v, 1)
    assert "on a human's waypoint: out of the fleet's plan" in Panels._drone_text(v, 0)
    while s.world_copy().waypoint_on[0, 0]:
        s.step(1)
    s.step(1)
    v = s.view()
    assert v.latest[0].target != v.latest[1].target
    assert not any("human" in v.latest[n].reason for n in (0, 1))
    while not s.world_copy().done()[0] and s.cycle < s.config.max_cycles:
        s.step(10)
    w = s.world_copy()
    assert w.success()[0] and w.cycle[0] < w.config.max_cycles
    s.close()
