"""Posterior detours (hybridnav.agents.posterior): the belief's sums, the flights, the shared choice."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from placements import all_placements

from hybridnav.agents import coverage as cv
from hybridnav.agents import posterior as po
from hybridnav.agents.hybrid import DETOUR_KINDS, HybridSearchController
from hybridnav.agents.policy import GreedyPolicy
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle, run_episode
from hybridnav.world import new_world
from hybridnav.world.state import ACTIVE

#: a world small enough to enumerate every placement of the targets: 3 targets in 2 groups (2, 1)
TINY = ScenarioConfig(task="search", width=9, height=8, margin=1, detect_radius=1, move_length=1,
                      n_targets=3, n_groups=2, group_frac=0.3, drone_start="corner", max_cycles=500)


def _random_flight(cfg, rng, unseen):
    """Seen times from now for a random order of the unseen cells (a few left never seen)."""
    seen_at = np.full(unseen.shape, po.NEVER, dtype=np.int64)
    cells = np.argwhere(unseen)
    order = rng.permutation(len(cells))
    for t, k in enumerate(order[: len(order) - 2], start=1):
        seen_at[tuple(cells[k])] = t // 2 + 1         # two cells a cycle, so ties occur
    return seen_at


def _placements(cfg, finds, unseen):
    """Every placement of the targets (each group a corner and its targets' cells, labelled) that
    the finds allow: the targets outside the unseen cells are exactly the finds."""
    want = sorted(tuple(f) for f in finds)
    for targets in all_placements(cfg):
        if sorted(c for c in targets if not unseen[c]) == want:
            yield targets


def _brute_force(cfg, finds, unseen, seen_at):
    """E[cycles left] by enumerating every placement of the targets."""
    finite = seen_at[unseen & (seen_at < po.NEVER)]
    horizon = int(finite.max()) + 2
    t_at = np.where(seen_at < po.NEVER, seen_at, horizon - 1)
    done_by = np.zeros(horizon)
    total = 0
    for targets in _placements(cfg, finds, unseen):
        last = max((t_at[c] for c in targets if unseen[c]), default=0)
        total += 1
        done_by[last:] += 1
    return float(np.sum(1.0 - done_by / total))


def _tiny_unseen():
    """TINY's area less its two left columns (seen: the finds lie there)."""
    m = TINY.margin
    unseen = np.zeros((TINY.width, TINY.height), dtype=bool)
    unseen[m: TINY.width - m, m: TINY.height - m] = True
    unseen[m: m + 2, :] = False
    return unseen


@pytest.mark.parametrize("n_finds", [0, 1, 2])
def test_the_belief_is_the_exact_expectation_by_enumeration(n_finds):
    rng = np.random.default_rng(n_finds)
    unseen = _tiny_unseen()
    finds = [(1, 2), (2, 4)][:n_finds]
    seen_at = _random_flight(TINY, rng, unseen)
    post = po.SearchPosterior(TINY, stride=1)
    assert post.expected_remaining(finds, unseen, seen_at) == pytest.approx(
        _brute_force(TINY, finds, unseen, seen_at), rel=1e-9)


@pytest.mark.parametrize("finds", [[], [(1, 2)], [(1, 2), (2, 4)], [(1, 1), (2, 6)]])
def test_the_cells_that_can_hold_a_target_are_those_of_the_enumeration(finds):
    unseen = _tiny_unseen()
    support = np.zeros_like(unseen)
    for targets in _placements(TINY, finds, unseen):
        for c in targets:
            support[c] |= bool(unseen[c])
    possible = po.SearchPosterior(TINY).given(finds, unseen).possible
    assert (possible == support).all()
    if finds == [(1, 1), (2, 6)]:
        # too far apart for one zone: both groups are located, the pair's partner lies beside one
        assert support.sum() < unseen.sum()


@pytest.mark.parametrize("finds", [[], [(1, 2)], [(1, 2), (2, 4)], [(1, 1), (2, 6)]])
def test_where_the_unfound_targets_are_is_the_enumeration_s(finds):
    unseen = _tiny_unseen()
    count = np.zeros(unseen.shape)
    n = 0
    for targets in _placements(TINY, finds, unseen):
        n += 1
        for c in targets:
            count[c] += unseen[c]
    got = po.SearchPosterior(TINY).given(finds, unseen).unfound_density()
    np.testing.assert_allclose(got, count / n, rtol=1e-9, atol=1e-12)
    assert got.sum() == pytest.approx(3 - len(finds))


def test_the_weight_of_what_was_seen_counts_the_placements_that_agree():
    """``Belief.weight`` (the flee planner compares flee periods by it) is the number of placements
    the finds and the unseen cells allow, times one constant: the same ratio for every picture,
    with groups of one and of two targets left unfound."""
    base = _tiny_unseen()
    more = base.copy()
    more[3:5, 3:6] = False                      # a block seen as well (nothing found there)
    ratios = []
    for unseen in (base, more):
        for finds in ([], [(1, 2)], [(1, 2), (2, 4)], [(1, 1), (2, 6)]):
            n = sum(1 for _ in _placements(TINY, finds, unseen))
            assert n > 0
            ratios.append(po.SearchPosterior(TINY).given(finds, unseen).weight() / n)
    assert ratios == pytest.approx([ratios[0]] * len(ratios), rel=1e-12)


@pytest.mark.parametrize("m,stride", [(2, 3), (2, 1), (3, 2)])
def test_the_zone_power_sums_are_those_counted_zone_by_zone(m, stride):
    # Cells seen as strips along x and y (a drone's new cells), single cells and, at the end, a
    # block of every cell left (more than the kernel sorts by insertion).
    rng = np.random.default_rng(m * 10 + stride)
    W = H = 40
    cells, times = [], []
    for t in range(1, 60):
        for _ in range(int(rng.integers(0, 3))):
            x, y = int(rng.integers(0, W - 7)), int(rng.integers(0, H - 7))
            strip = [(x, y + i) for i in range(7)] if rng.random() < 0.5 else [(x + i, y) for i in range(7)]
            cells += strip
            times += [t] * len(strip)
        cells.append((int(rng.integers(0, W)), int(rng.integers(0, H))))
        times.append(t)
    first: dict[tuple[int, int], int] = {}
    for c, t in zip(cells, times):
        first.setdefault(c, t)
    for c in itertools.product(range(W), range(H)):
        first.setdefault(c, 70)
    order = sorted(first, key=lambda c: first[c])
    xs, ys = (np.array([c[k] for c in order], dtype=np.int64) for k in (0, 1))
    ts = np.array([first[c] for c in order], dtype=np.int64)
    side_x, side_y, cx0, cx1, cy0, cy1, horizon = 9, 7, 2, 30, 1, 32, 72
    got = po._power_curve(xs, ys, ts, side_x, side_y, cx0, cx1, cy0, cy1, stride, m, horizon)
    seen_by = np.zeros((W, H), dtype=np.int64)
    want = []
    for t in range(horizon):
        seen_by[xs[ts == t], ys[ts == t]] = 1
        want.append(sum(int(seen_by[cx: cx + side_x, cy: cy + side_y].sum()) ** m
                        for cx in range(cx0, cx1 + 1, stride) for cy in range(cy0, cy1 + 1, stride)))
    assert got.tolist() == [float(w) for w in want]


def test_a_plan_from_the_middle_of_a_search_sees_where_the_density_is_and_no_more():
    cfg = load_scenario("search2d-groups-3")
    unseen = np.zeros((cfg.width, cfg.height), dtype=bool)
    unseen[60:130, 40:100] = True
    density = np.zeros(unseen.shape)
    density[70:90, 50:60] = 1.0
    density[120:130, 90:100] = 3.0
    here = np.array([[20, 20], [180, 180]])
    plans = cv.task_plans(here, cv.greedy_tasks(cfg, here, density, 1.4, 0, unseen=unseen))
    seen = cv.seen_times(cfg, here, plans)
    assert np.isfinite(seen[density > 0]).all()
    # only the two patches, not the rest of the unseen cells, nor the area as a whole plan would
    def flown(plans):
        return sum(len(list(cv.flown_cells(h, p))) for h, p in zip(here, plans))

    whole = cv.task_plans(here, cv.greedy_tasks(cfg, here, density, 1.4, 0))
    covering = cv.task_plans(here, cv.greedy_tasks(cfg, here, unseen.astype(float), 1.4, 0, unseen=unseen))
    assert flown(plans) < flown(covering) < flown(whole) / 4


def test_with_single_target_groups_and_no_finds_it_is_expected_last_seen():
    cfg = load_scenario("search2d-groups-4")
    starts = cv.start_cells(cfg)
    plans = cv.prior_greedy_plans(cfg)
    seen = cv.seen_times(cfg, starts, plans)
    m = cfg.margin
    unseen = np.zeros(seen.shape, dtype=bool)
    unseen[m:-m, m:-m] = True
    unseen &= seen > 0
    seen_at = np.where(np.isfinite(seen), seen, po.NEVER).astype(np.int64)
    got = po.SearchPosterior(cfg).expected_remaining([], unseen, seen_at)
    # expected_last_seen also counts the cells seen at cycle 0 (the start), which are mass seen "by 0"
    density = cv.prior_density(cfg) * unseen
    assert got == pytest.approx(cv.expected_last_seen(density, np.where(unseen, seen, 0), 4), rel=1e-9)


def test_the_zone_stride_changes_the_expectation_little():
    cfg = load_scenario("search2d-groups-3")
    starts = cv.start_cells(cfg)
    seen = cv.seen_times(cfg, starts, cv.prior_greedy_plans(cfg))
    m = cfg.margin
    unseen = np.zeros(seen.shape, dtype=bool)
    unseen[m:-m, m:-m] = True
    unseen &= seen > 0
    seen_at = np.where(np.isfinite(seen), seen, po.NEVER).astype(np.int64)
    exact = po.SearchPosterior(cfg, stride=1).expected_remaining([], unseen, seen_at)
    fast = po.SearchPosterior(cfg).expected_remaining([], unseen, seen_at)
    assert abs(fast - exact) < 1.0                     # cycles, of about 900


def test_path_segments_fly_the_path_they_were_made_from():
    rng = np.random.default_rng(3)
    cells = [(10, 10)]
    for _ in range(300):
        dx, dy = [(1, 0), (-1, 0), (0, 1), (0, -1)][rng.integers(4)]
        cells.append((cells[-1][0] + dx, cells[-1][1] + dy))
    segs = po.path_segments(cells)
    assert all(s[0] == s[2] or s[1] == s[3] for s in segs)
    assert list(cv.flown_cells(cells[0], segs)) == cells


def test_a_trimmed_path_is_connected_sees_everything_new_and_is_never_longer():
    cfg = load_scenario("search2d-groups-3")
    starts = cv.start_cells(cfg)
    plan = cv.prior_greedy_plans(cfg)[0]
    path = np.asarray(list(cv.flown_cells(starts[0], plan))[1:], dtype=np.int64)
    rng = np.random.default_rng(0)
    r = cfg.detect_radius
    unseen = np.zeros((cfg.width, cfg.height), dtype=bool)
    m = cfg.margin
    unseen[m:-m, m:-m] = rng.random((cfg.width - 2 * m, cfg.height - 2 * m)) < 0.001
    start = (40, 40)                     # not on the path: the trimmed path first flies to it
    out = po.trimmed_path(start, path, unseen, r)
    steps = np.abs(np.diff(np.vstack([start, out]), axis=0)).sum(axis=1)
    assert (steps == 1).all()
    assert len(out) <= len(path) + abs(path[0][0] - 40) + abs(path[0][1] - 40)

    def seen_by(p):
        s = np.zeros_like(unseen)
        for x, y in p:
            s[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1] = True
        return s & unseen

    assert (seen_by(out) == seen_by(path)).all()
    # 0.1% of cells unseen: the corners between useful stretches are cut (a straight stretch stays)
    assert len(out) < 0.85 * len(path)


def _episode(cfg, seed, **kw):
    ctrls = [HybridSearchController(GreedyPolicy(4, 2), **kw) for _ in range(cfg.n_drones)]
    return run_episode(new_world(cfg, seed), ctrls, seed=seed), ctrls


def test_every_drone_makes_the_same_choice_and_the_new_flight_is_flown_as_planned():
    cfg = load_scenario("search2d-groups-3")
    # a tuning seed where new plans from the posterior pay (1229 cycles without, 1131 with)
    seed = 1_005_009
    w = new_world(cfg, seed)
    ctrls = [HybridSearchController(GreedyPolicy(4, 2)) for _ in range(cfg.n_drones)]
    detoured = set()
    reasons = set()
    while (w.t_state[0] == ACTIVE).any() and w.cycle[0] < cfg.max_cycles:
        rec = play_cycle(w, ctrls)
        reasons |= {d.reason.split("; ", 1)[1] for d in rec.decisions.values() if "; " in d.reason}
        a, b = (c.team for c in ctrls)
        assert a.plans == b.plans and a.index == b.index and (a.seen == b.seen).all()
        for d, c in enumerate(ctrls):
            if c.detour[0] > int(w.cycle[0]):
                detoured.add((d, c.detour[2]))
                # on its flight: the team's picture of where it is, is where it is (no obstacles)
                # (the picture was updated before this cycle's move)
                assert tuple(a.cells(d)[a.index[d] + 1]) == tuple(w.pos[0, d, :2])
                assert c.sweep.plan == a.plans[d] or c.sweep.cursor > 0
    # both drones fly a new plan (and, on the way, one takes over the end of the other's)
    assert {d for d, kind in detoured if kind == "replan"} == {0, 1}
    assert {kind for _, kind in detoured} <= set(DETOUR_KINDS)
    # the drone panel says why: "searching where the targets left can be (saves 23 cycles in expectation)"
    assert any(r.startswith("searching where the targets left can be (saves ") for r in reasons), reasons
    plain, _ = _episode(cfg, seed, detours=False)
    assert int(w.cycle[0]) < plain.cycles


def test_a_drone_with_nothing_left_takes_over_the_end_of_another_s_flight():
    cfg = load_scenario("search2d-groups-3")
    unseen = np.zeros((cfg.width, cfg.height), dtype=bool)
    unseen[40:106, 40:106] = True
    # drone 1 sweeps the block in six passes along y; drone 0, beside it, has nothing to fly
    cells = [(45, 40)]
    for k, x in enumerate(range(45, 106, 11)):
        ys = range(40, 106) if k % 2 == 0 else range(105, 39, -1)
        cells += [(x - 11 + i, cells[-1][1]) for i in range(1, 12)] if k else []
        cells += [(x, y) for y in ys][1:]
    flight = np.array(cells[1:], dtype=np.int64)
    positions = {0: (110, 100), 1: cells[0]}
    choice = po.choose_flights(cfg, po.SearchPosterior(cfg), [], unseen, positions,
                               {0: np.empty((0, 2), np.int64), 1: flight})
    assert choice is not None and choice.kind == "handover" and (choice.drone, choice.other) == (0, 1)
    assert choice.gain > 50
    mine, theirs = choice.paths[0], choice.paths[1]
    # drone 1 stops short; drone 0 flies there and back along the rest of drone 1's flight
    assert (theirs == flight[: len(theirs)]).all()
    rest = flight[len(theirs):][::-1]
    assert (mine[-len(rest) + 1:] == rest[1:]).all() and choice.length == len(rest)


def test_the_detour_memory_round_trips_and_old_states_load():
    cfg = load_scenario("search2d-groups-3")
    w = new_world(cfg, 1_005_009)
    ctrls = [HybridSearchController(GreedyPolicy(4, 2)) for _ in range(cfg.n_drones)]
    for _ in range(300):
        play_cycle(w, ctrls)
    state = json.loads(json.dumps(ctrls[0].state_dict()))
    assert state["team"] is not None and len(state["team"]["seen"]) < 4000
    again = HybridSearchController(GreedyPolicy(4, 2))
    again.load_state_dict(state)
    assert again.state_dict() == state
    # a state saved before detours existed: loads, and the picture starts afresh at the next cycle
    old = {k: v for k, v in state.items() if k not in ("team", "detour")}
    again.load_state_dict(old)
    assert again.team is None
    # ... and one saved before handovers and replans: its detour was round the finds
    again.load_state_dict({**state, "detour": [310, 12.5]})
    assert again.detour == [310, 12.5, "detour", -1]
    with pytest.raises(HybridnavError, match="detour, handover, replan"):
        again.load_state_dict({**state, "detour": [310, 12.5, "teleport", -1]})
    bad = json.loads(json.dumps(state))
    bad["team"]["seen"] = "bm90IGEgbWFw"
    again.load_state_dict(bad)
    with pytest.raises(HybridnavError, match="seen"):
        play_cycle(w, [again, ctrls[1]])
    bad = json.loads(json.dumps(state))
    bad["team"]["plans"][0][0] = [0, 0, 5000, 0]
    again.load_state_dict(bad)
    with pytest.raises(HybridnavError, match="outside"):
        play_cycle(w, [again, ctrls[1]])


def test_no_detours_where_a_local_search_runs_or_targets_are_alone():
    for name in ("search2d-groups-1", "search2d-groups-4"):
        c = HybridSearchController(GreedyPolicy(4, 2))
        assert not c._detours_apply(load_scenario(name))
    assert HybridSearchController(GreedyPolicy(4, 2))._detours_apply(load_scenario("search2d-groups-3"))
    # random starts: the picture could not follow the drones along plans built for the corner
    anywhere = load_scenario("search2d-groups-3").replace(drone_start="random")
    assert not HybridSearchController(GreedyPolicy(4, 2))._detours_apply(anywhere)
    with pytest.raises(HybridnavError, match="redecide_every"):
        HybridSearchController(GreedyPolicy(4, 2), redecide_every=-1)


def test_the_supervisor_shows_a_detour_and_goes_back_to_before_it(tmp_path):
    from hybridnav.session import Session

    s = Session("search2d-groups-3", 1_005_009, start_thread=False, history_size=3000)
    try:
        before = s.view().lanes
        detour_cycle = None
        for _ in range(60):
            s.step(25)
            c = s._controllers
            d = next((i for i, ctrl in enumerate(c) if ctrl.detour[0] > 0), None)
            if d is not None:
                detour_cycle = s.view().cycle
                break
        assert detour_cycle is not None
        view = s.view()
        team = s._controllers[0].team
        # the detouring drone's lines are its new plan, from where the detour was chosen
        assert view.lanes[d] != before[d]
        drawn = [[int(v) for v in (*a[:2], *b[:2])] for a, b in view.lanes[d]]
        assert drawn == team.plans[d]
        # back in the history to before the detour: the lines are the plan as it was then
        s.goto(0)
        assert s.view().lanes == before
        # saved to a file and loaded: the detour (and the picture behind it) comes back
        s.goto(-1)
        path = tmp_path / "mission.json"
        s.save_file(str(path))
        s.load_file(str(path))
        assert s.view().lanes[d] == view.lanes[d]
    finally:
        s.close()
