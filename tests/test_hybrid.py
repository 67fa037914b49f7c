"""The hybrid state machines: modes, the shield, the search phases, and memory that round-trips."""

import json

import numpy as np
import pytest

from hybridnav.agents import CONTROLLER_KINDS, GreedyPolicy, PolicyController, make_controllers
from hybridnav.agents.hybrid import HybridReachController, HybridSearchController, SweepController, _assign_zones
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle, run_episode
from hybridnav.world import ACTIVE, World, assign_targets, new_world, refresh_focus


class AlwaysForward:
    """A policy that always wants to go forward (+y), walls or not."""

    n_actions = 4

    def probs(self, obs):
        p = np.zeros((len(obs), 4))
        p[:, 0] = 0.7
        p[:, 1:] = 0.1
        return p


def test_controller_kinds_and_errors():
    assert CONTROLLER_KINDS[0] == "hybrid"
    reach, search = load_scenario("reach2d-obstacles"), load_scenario("search2d-groups-1")
    assert all(isinstance(c, HybridReachController) for c in make_controllers(reach))
    assert all(isinstance(c, HybridSearchController) for c in make_controllers(search))
    assert all(isinstance(c, SweepController) for c in make_controllers(search, "sweep"))
    assert all(isinstance(c, PolicyController) for c in make_controllers(reach, "learned"))
    assert len(make_controllers(reach, "oracle")) == reach.n_drones
    with pytest.raises(HybridnavError, match="search scenario"):
        make_controllers(reach, "sweep")
    with pytest.raises(HybridnavError, match="controller must be one of"):
        make_controllers(reach, "bogus")


def test_shield_keeps_a_careless_policy_out_of_the_margin():
    cfg = load_scenario("reach2d")
    # Target straight ahead beyond the top margin's reach: forward would kill the drone at y = 189.
    w = new_world(cfg, 0)
    w.pos[0] = [[100, 185], [50, 50]]
    w.targets[0] = [[100, 20]] * 4
    w.assigned[0] = -1
    assign_targets(w, 0)
    refresh_focus(w)
    alone = w.copy()
    play_cycle(alone, [PolicyController(AlwaysForward()), PolicyController(AlwaysForward())])
    play_cycle(alone, [PolicyController(AlwaysForward()), PolicyController(AlwaysForward())])
    play_cycle(alone, [PolicyController(AlwaysForward()), PolicyController(AlwaysForward())])
    assert not alone.alive[0, 0]
    ctrls = [HybridReachController(AlwaysForward()), HybridReachController(AlwaysForward())]
    modes = []
    for _ in range(20):
        rec = play_cycle(w, ctrls)
        modes += [d.mode for d in rec.decisions.values()]
    assert w.alive[0].all()
    assert "avoid" in modes


def test_hybrid_beats_the_policy_alone_and_never_hits():
    cfg = load_scenario("reach2d-obstacles")
    pol = GreedyPolicy(4, cfg.move_length)
    seeds = range(2_000_000, 2_000_012)
    hyb = [run_episode(new_world(cfg, s), make_controllers(cfg, "hybrid", pol)) for s in seeds]
    alone = [run_episode(new_world(cfg, s), make_controllers(cfg, "learned", pol)) for s in seeds]
    assert all(r.dead == 0 for r in hyb)
    assert sum(r.success for r in hyb) >= sum(r.success for r in alone)
    assert sum(r.modes["avoid"] for r in hyb) > 0


def _search_world():
    """Two drones at the corner; a group of 3 targets right on drone 1's first lane, one far away."""
    cfg = ScenarioConfig(task="search", width=100, height=100, margin=5, n_targets=4, n_groups=2,
                         detect_radius=3, move_length=1, drone_start="corner", max_cycles=4000, group_frac=0.2)
    w = new_world(cfg, 0)
    w.targets[0] = [[60, 30], [66, 36], [64, 26], [20, 90]]
    w.t_state[0] = ACTIVE
    return cfg, w


def test_search_state_machine_local_then_back_to_sweep():
    cfg, w = _search_world()
    pol = GreedyPolicy(4, 1)
    # Groups of 2 searched locally before the endgame (min_group_size 2), on the paper's lanes.
    ctrls = [HybridSearchController(pol, local_timeout=60, min_group_size=2, sweep_pattern="lanes")
             for _ in range(2)]
    history = []
    while not w.done()[0] and w.cycle[0] < 3000:
        rec = play_cycle(w, ctrls)
        history.append({n: d.mode for n, d in rec.decisions.items()})
    assert w.success()[0]
    finder = int(w.reached_by[0, 0])
    other = 1 - finder
    modes = [h.get(finder) for h in history]
    first_local = modes.index("local")
    # While the finder searched locally the other drone kept sweeping.
    assert all(h.get(other) == "sweep" for h in history[first_local:first_local + 30])
    # The finder took its zone's targets (the local search, then its own lanes) ...
    assert set(w.reached_by[0, :3].tolist()) == {finder}
    # ... and went back to the sweep once the zone held a full group (4 targets in 2 groups: 2).
    back = modes.index("sweep", first_local)
    assert sum(w.reached_by[0] == finder) >= 2 and back > first_local
    assert int(w.reached_by[0, 3]) in (0, 1)


def test_search_hybrid_is_faster_than_the_sweep_on_one_group():
    cfg = load_scenario("search2d-groups-1")
    # Episodes vary by 4x (where the group lies against the sweep's order): 36 of them.
    seeds = range(2_000_000, 2_000_036)
    hyb = [run_episode(new_world(cfg, s), make_controllers(cfg, "hybrid")) for s in seeds]
    swp = [run_episode(new_world(cfg, s), make_controllers(cfg, "sweep")) for s in seeds]
    assert all(r.success for r in hyb + swp)
    assert sum(r.cycles for r in hyb) < 0.9 * sum(r.cycles for r in swp)
    # The phases of a search episode add up to its cycles.
    for r in hyb:
        ph = r.phase_cycles
        assert ph["initial_sweep"] + ph["local"] + ph["posterior_sweep"] == ph["total"] == r.cycles
        assert ph["local"] > 0


@pytest.mark.parametrize("scenario,kind,split", [
    ("reach2d-obstacles", "hybrid", 12),
    ("search2d-obstacles-groups-2", "hybrid", 400),
    ("search2d-groups-1", "sweep", 150),
    ("reach2d-obstacles", "oracle", 20),
])
def test_snapshot_continues_identically(scenario, kind, split):
    """Restore world + controller memory from JSON mid-mission: the rest is the same trajectory."""
    cfg = load_scenario(scenario)
    seed = 1_000_003
    w = new_world(cfg, seed)
    ctrls = make_controllers(cfg, kind)
    for _ in range(split):
        play_cycle(w, ctrls)
    snap = json.loads(json.dumps({"world": w.to_dict(), "controllers": [c.state_dict() for c in ctrls]}))
    w2 = World.from_dict(snap["world"])
    ctrls2 = make_controllers(cfg, kind)
    for c, s in zip(ctrls2, snap["controllers"]):
        c.load_state_dict(s)
    for _ in range(150):
        if w.done()[0]:
            break
        a = play_cycle(w, ctrls)
        b = play_cycle(w2, ctrls2)
        assert {n: d.to_dict() for n, d in a.decisions.items()} == {n: d.to_dict() for n, d in b.decisions.items()}
        assert np.array_equal(w.pos, w2.pos)
    assert [c.state_dict() for c in ctrls] == [c.state_dict() for c in ctrls2]


def test_load_state_dict_refuses_malformed_state():
    c = HybridReachController(GreedyPolicy(4, 2))
    with pytest.raises(HybridnavError, match="expected a 'hybrid-reach'"):
        c.load_state_dict({"kind": "sweep"})
    bad = c.state_dict()
    del bad["stuck"]
    with pytest.raises(HybridnavError, match="missing stuck"):
        c.load_state_dict(bad)
    s = HybridSearchController(GreedyPolicy(4, 1))
    bad = s.state_dict()
    bad["mode"] = "dancing"
    with pytest.raises(HybridnavError, match="mode must be one of"):
        s.load_state_dict(bad)


def _mutations(value):
    """Values of other types and out-of-range ones for a field, the way a hand-edited file goes wrong."""
    out = ["x", None, -7, 10**12, 2.5, True, [], [1], {}, float("nan")]
    if isinstance(value, list) and value:
        out += [value[:1], value + value, ["a"] * len(value)]
    return out


def _leaves(d, path=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, (*path, k))
        else:
            yield (*path, k), v


@pytest.mark.parametrize("scenario,kind,cycles", [("reach2d-obstacles", "hybrid", 40),
                                                   ("search2d-obstacles-groups-1", "hybrid", 300),
                                                   ("search2d-groups-3", "hybrid", 400),
                                                   ("search2d-moving-groups-3", "hybrid", 200),
                                                   ("search2d-groups-1", "sweep", 60)])
def test_a_corrupted_memory_is_refused_or_flies_on(scenario, kind, cycles):
    """Every field set to a wrong value: load_state_dict refuses it with our error, or the mission
    plays on (a value that is merely unusual, a counter, an angle); never another exception."""
    cfg = load_scenario(scenario)
    w = new_world(cfg, 1_000_005)
    ctrls = make_controllers(cfg, kind)
    for _ in range(cycles):
        play_cycle(w, ctrls)
    good = ctrls[0].state_dict()
    refused = 0
    for path, value in _leaves(good):
        for bad in _mutations(value):
            state = json.loads(json.dumps(good))
            node = state
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = bad
            fresh = make_controllers(cfg, kind)
            try:
                fresh[0].load_state_dict(state)
            except HybridnavError:
                refused += 1
                continue
            trial = World.from_dict(w.to_dict())
            try:
                for _ in range(5):
                    play_cycle(trial, [fresh[0], *ctrls[1:]])
            except HybridnavError:
                refused += 1
    assert refused > 0


def test_reset_clears_memory():
    cfg = load_scenario("search2d-groups-1")
    w = new_world(cfg, 1)
    ctrls = make_controllers(cfg, "hybrid")
    fresh = [c.state_dict() for c in ctrls]
    for _ in range(50):
        play_cycle(w, ctrls)
    assert [c.state_dict() for c in ctrls] != fresh
    for c in ctrls:
        c.reset()
    assert [c.state_dict() for c in ctrls] == fresh


def test_no_local_search_when_groups_are_single_targets():
    # 4 targets in 4 groups: a find says nothing about where the others are.
    cfg = load_scenario("search2d-groups-4")
    w = new_world(cfg, 1_000_000)
    ctrls = make_controllers(cfg, "hybrid")
    modes = set()
    while not w.done()[0] and w.cycle[0] < cfg.max_cycles:
        modes |= {d.mode for d in play_cycle(w, ctrls).decisions.values()}
    assert w.success()[0] and modes == {"sweep"}


def test_one_group_endgame_brings_every_drone_to_the_zone():
    """With a single group, the first find locates every remaining target's zone: the other
    drone stops sweeping and searches it too, from the outside in."""
    cfg = load_scenario("search2d-groups-1")
    w = new_world(cfg, 2_000_001)
    ctrls = make_controllers(cfg, "hybrid")
    history = []
    while not w.done()[0] and w.cycle[0] < cfg.max_cycles:
        rec = play_cycle(w, ctrls)
        history.append((int((w.t_state[0] != ACTIVE).sum()), {n: d.mode for n, d in rec.decisions.items()}))
    assert w.success()[0]
    first = next(i for i, (found, _) in enumerate(history) if found)
    # From the cycle after the first detection both drones are in the zone's local search.
    after = [modes for _, modes in history[first + 1:first + 40]]
    assert all(set(m.values()) <= {"local", "avoid"} for m in after), after[:5]
    ranks = sorted(c.share[0] for c in ctrls)
    assert ranks == [0, 1]


def test_endgame_sends_each_drone_to_the_zone_it_reaches_first():
    cfg = load_scenario("search2d-groups-2")
    w = new_world(cfg, 0)
    w.pos[0] = [[20, 20], [180, 180]]
    zones = [[[170.0, 170.0]], [[30.0, 25.0]]]
    assert _assign_zones(w, 0, [0, 1], zones) == [1, 0]
    # One zone: both drones go (the nearer walks it inside out); one drone, two zones: the nearer zone.
    assert _assign_zones(w, 0, [0, 1], zones[:1]) == [0, 0]
    assert _assign_zones(w, 0, [1], zones) == [0]


@pytest.mark.parametrize("n_actions,move_length,level_step,levels", [
    (4, 1, None, 1), (4, 2, None, 1), (6, 2, None, 3), (6, 2, 1, 5), (6, 2, 3, 3), (6, 3, 1, 1)])
def test_greedy_reads_every_cell_a_move_passes(n_actions, move_length, level_step, levels):
    """GreedyPolicy.values (all actions in one gather) against the move read step by step: a wall
    anywhere along the move rules it out, else the landing cell's value; a vertical move reads only
    the observed levels it lands on (none: value 0), and off the levels it is ruled out."""
    pol = GreedyPolicy(n_actions, move_length, obs_size=20, level_step=level_step)
    step = level_step or move_length
    rng = np.random.default_rng(7)
    obs = rng.choice(np.array([-1.0, 1.0, 0.25, -0.5], dtype=np.float32), size=(64, levels, 20, 20))
    got = pol.values(obs)
    deltas = [(0, 1, 0), (0, -1, 0), (-1, 0, 0), (1, 0, 0), (0, 0, 1), (0, 0, -1)]
    mid, h = levels // 2, 10
    for m in range(len(obs)):
        for a in range(n_actions):
            dx, dy, dz = deltas[a]
            value, ok = 0.0, True
            for s in range(1, move_length + 1):
                if dz and s % step:
                    continue
                c = mid + dz * (s // step) if dz else mid
                if not 0 <= c < levels:
                    ok = False
                    break
                cell = float(obs[m, c, h + dx * s, h + dy * s])
                ok = ok and cell > -1.0
                value = cell
            assert got[m, a] == (value if ok else -np.inf), (m, a)
    assert (pol.probs(obs).argmax(axis=1) == got.argmax(axis=1)).all()
