"""The flee planner (hybridnav.agents.flee): the moving belief against enumeration, the controller."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from placements import all_placements

from hybridnav.agents import flee, greedy_policy
from hybridnav.agents.coverage import pass_lines
from hybridnav.agents.flee import FleeTeam, flee_steps
from hybridnav.agents.hybrid import HybridSearchController
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import World, new_world
from hybridnav.world.dynamics import step
from hybridnav.world.state import ESCAPED, REACHED

#: small enough to enumerate every placement: 3 targets in groups of 2 and 1, zones 2 x 2 in a 6 x 6 area
SMALL = ScenarioConfig(task="search", width=8, height=8, margin=1, detect_radius=1, move_length=1, n_targets=3,
                       n_groups=2, group_frac=0.25, drone_start="corner", target_motion="flee", flee_period=3,
                       obs_size=4, max_cycles=500)


def _all_placements(cfg: ScenarioConfig) -> np.ndarray:
    """(P, T, 2) every labelled placement of the targets, each as likely as the next under the generator."""
    return np.array(list(all_placements(cfg)), dtype=np.int64)


def _batch(cfg: ScenarioConfig, targets: np.ndarray) -> World:
    """One real world per placement (the generator's drones, no obstacles)."""
    one = new_world(cfg, 0)
    B = len(targets)
    arrays = {k: np.repeat(getattr(one, k), B, axis=0) for k in
              ("pos", "alive", "targets", "t_state", "reached_by", "fleeing", "assigned", "pinned", "waypoint",
               "waypoint_on", "zone_sum", "zone_count", "obstacles", "cycle")}
    arrays["targets"] = targets.copy()
    return World(config=cfg, rngs=[one.rngs[0]] * B, **arrays)


def _events(world: World, known: list[set]) -> list[tuple]:
    """Per world, what a controller learns this cycle: the cells of the targets newly found or escaped."""
    out = []
    for b in range(world.batch):
        new = []
        for t in range(world.targets.shape[1]):
            s = int(world.t_state[b, t])
            if s in (REACHED, ESCAPED) and t not in known[b]:
                known[b].add(t)
                new.append((s, int(world.targets[b, t, 0]), int(world.targets[b, t, 1])))
        out.append(tuple(sorted(new)))
    return out


def test_moving_belief_matches_enumeration() -> None:
    """Every placement played by the real dynamics; those that tell the controller the same story
    (the same finds and escapes, at the same cells and cycles) give the density of the active
    targets, cell by cell, before and after the flee starts."""
    cfg = SMALL
    placements = _all_placements(cfg)
    world = _batch(cfg, placements)
    truth = 5327          # a placement whose first find comes at cycle 3 and whose last target goes at 9
    # two boustrophedons (U, D, L, R: actions 0-3) inside the geofence; the flee starts mid-way
    moves = {"U": 0, "D": 1, "L": 2, "R": 3}
    acts = list(zip([moves[c] for c in "UUUURRRDDDDRUUUUDDDD"], [moves[c] for c in "RRRRUUUUULLDDDDDUUUU"]))
    team = FleeTeam(cfg, cfg.flee_period)
    known: list[set] = [set() for _ in range(world.batch)]
    story: list[tuple] = []
    consistent = np.ones(world.batch, dtype=bool)
    checked_fleeing = checked_static = 0
    for t, a in enumerate(acts):
        step(world, np.tile(np.array(a, dtype=np.int64), (world.batch, 1)))
        ev = _events(world, known)
        story.append(ev[truth])
        consistent &= np.array([e == ev[truth] for e in ev])
        cycle = t + 1
        pos = {n: (int(world.pos[truth, n, 0]), int(world.pos[truth, n, 1])) for n in range(cfg.n_drones)}
        st = world.t_state[truth]
        team.observe(pos, cycle,
                     {int(i): (int(world.targets[truth, i, 0]), int(world.targets[truth, i, 1]), 0)
                      for i in np.flatnonzero(st == REACHED)},
                     {int(i): (int(world.targets[truth, i, 0]), int(world.targets[truth, i, 1]))
                      for i in np.flatnonzero(st == ESCAPED)})
        assert team.k(cycle) == flee_steps(cycle, team.t0, cfg.flee_period)
        if (world.t_state[truth] != 0).all():
            break
        # the enumeration: expected active targets per cell over the consistent placements
        expect = np.zeros((cfg.width, cfg.height))
        sel = np.flatnonzero(consistent)
        for b in sel:
            for i in np.flatnonzero(world.t_state[b] == 0):
                expect[world.targets[b, i, 0], world.targets[b, i, 1]] += 1.0
        expect /= len(sel)
        got = team.density(cycle)
        assert got is not None
        np.testing.assert_allclose(got, expect, atol=1e-9, err_msg=f"cycle {cycle}")
        if team.t0 is None:
            checked_static += 1
        else:
            checked_fleeing += 1
    # the story really had both phases, with finds, and the flee moved the targets several times
    assert checked_static >= 2 and checked_fleeing >= 5
    assert team.k(9) >= 2 and sum(1 for e in story if e) >= 2


@pytest.mark.parametrize("route", [0.0, None])
def test_controller_memory_round_trips_mid_flee(route: float | None) -> None:
    """A controller saved mid-flee and loaded into a fresh one flies on exactly as the original (the
    greedy planner, and the route planner -- the default with 3 groups -- whose passes the panel names
    as a route's)."""
    cfg = load_scenario("search2d-moving-groups-3")
    pol = greedy_policy(cfg)
    a = [HybridSearchController(pol, flee_route=route) for _ in range(cfg.n_drones)]
    w = new_world(cfg, 2_000_007)
    while not (w.t_state[0] == REACHED).any() and int(w.cycle[0]) < 1500:
        play_cycle(w, a)
    for _ in range(40):
        play_cycle(w, a)
    assert a[0].flee is not None and a[0].flee.t0 is not None
    b = [HybridSearchController(pol, flee_route=route) for _ in range(cfg.n_drones)]
    for src, dst in zip(a, b):
        dst.load_state_dict(json.loads(json.dumps(src.state_dict())))
    w2 = World.from_dict(json.loads(json.dumps(w.to_dict())))
    for _ in range(60):
        ra = play_cycle(w, a)
        rb = play_cycle(w2, b)
        assert {n: d.action for n, d in ra.decisions.items()} == {n: d.action for n, d in rb.decisions.items()}
    reason = ra.decisions[0].reason
    assert "flee planner" in reason and "in expectation" in reason
    assert ("route over its block of strips" in reason) == (route is None)
    assert a[0].route_penalty(cfg) == (flee.ROUTE if route is None else 0.0)
    # 2 groups keep the greedy planner by default
    assert a[0].route_penalty(load_scenario("search2d-moving-groups-2")) == (0.0 if route is None else route)


def test_until_the_first_find_the_drones_fly_the_static_prior_ordered_plan() -> None:
    """Fleeing targets are static until the first find: the hybrid flies exactly the cells the static
    search's prior-ordered sweep flies (the same plan, Tables 3 and 5), and its memory saved during
    that opening, loaded into fresh controllers, flies on identically through the first find."""
    cfg = load_scenario("search2d-moving-groups-4")
    pol = greedy_policy(cfg)
    seed = 2_000_004     # first find after a few hundred cycles
    a = [HybridSearchController(pol, flee_opening=True) for _ in range(cfg.n_drones)]
    w = new_world(cfg, seed)
    static = [HybridSearchController(pol) for _ in range(cfg.n_drones)]
    ws = new_world(cfg.replace(target_motion="static"), seed)
    for _ in range(120):
        ra = play_cycle(w, a)
        play_cycle(ws, static)
        assert np.array_equal(w.pos, ws.pos)
    assert not (w.t_state[0] == REACHED).any() and a[0].opening is not None
    assert "prior-ordered sweep" in ra.decisions[0].reason
    assert a[0].flee is not None and a[0].flee.seen.any()      # the picture saw what the opening flew
    b = [HybridSearchController(pol, flee_opening=True) for _ in range(cfg.n_drones)]
    for src, dst in zip(a, b):
        dst.load_state_dict(json.loads(json.dumps(src.state_dict())))
    w2 = World.from_dict(json.loads(json.dumps(w.to_dict())))
    while not (w.t_state[0] == REACHED).any():
        assert int(w.cycle[0]) < 1500
        play_cycle(w, a)
        play_cycle(w2, b)
        assert np.array_equal(w.pos, w2.pos)
    for _ in range(20):
        ra, rb = play_cycle(w, a), play_cycle(w2, b)
        assert {n: d.action for n, d in ra.decisions.items()} == {n: d.action for n, d in rb.decisions.items()}
    assert "in expectation" in ra.decisions[0].reason
    # without the opening (the default), the planner's own passes (bands by urgency) fly elsewhere
    c = [HybridSearchController(pol) for _ in range(cfg.n_drones)]
    w3 = new_world(cfg, seed)
    for _ in range(120):
        play_cycle(w3, c)
    assert c[0].opening is None and "opening" not in c[0].state_dict()
    assert not np.array_equal(w3.pos, ws.pos)
    state = a[0].state_dict()
    state["opening"] = 5
    with pytest.raises(HybridnavError, match="opening"):
        HybridSearchController(pol, flee_opening=True).load_state_dict(state)


def test_the_planner_starts_from_the_period_the_scenario_tells() -> None:
    """A robustness row's world flees every 8 cycles while its drones are told 16: the planner starts
    from 16 (re-estimating from what it sees); Table 4's rows tell the true period (the field is off)."""
    cfg = load_scenario("search2d-moving-groups-3-period8")
    assert (cfg.flee_period, cfg.flee_period_told) == (8, 16)
    c = HybridSearchController(greedy_policy(cfg))
    team = c.flee_team(cfg)
    assert team.period == team.assumed == 16 and 8 in team.alts
    table4 = load_scenario("search2d-moving-groups-3")
    assert table4.flee_period_told == 0 and "flee_period_told" not in table4.to_dict()
    assert HybridSearchController(greedy_policy(table4)).flee_team(table4).period == 16
    with pytest.raises(HybridnavError, match="flee_period_told must be an integer in"):
        cfg.replace(flee_period_told=-1)
    # the four robustness rows are docs/beyond.md's flee-period table, each beside the sweep
    from hybridnav.evaluation import beyond

    rows = [r for r in beyond.beyond_rows() if r.table == "beyond_flee_period"]
    assert [r.row for r in rows] == [f"{g} groups, period {p}" for g in (3, 4) for p in (8, 32)]
    assert all("sweep" in {q.controller for q in beyond.row_requests(r)} for r in rows)


def test_flee_parameters_are_checked() -> None:
    with pytest.raises(HybridnavError, match="flee_period"):
        HybridSearchController(greedy_policy(load_scenario("search2d-moving-groups-2")), flee_period=0)
    with pytest.raises(HybridnavError, match="urgency"):
        HybridSearchController(greedy_policy(load_scenario("search2d-moving-groups-2")), urgency=-1.0)
    with pytest.raises(HybridnavError, match="flee_route"):
        HybridSearchController(greedy_policy(load_scenario("search2d-moving-groups-2")), flee_route=-5.0)
    c = HybridSearchController(greedy_policy(load_scenario("search2d-moving-groups-2")))
    state = c.state_dict()
    state["flee"] = {"period": 16, "seen": "", "t0": None, "cycle": 0, "stall": 0, "known": [], "tasks": [[0, 1, 2]]}
    c.load_state_dict(state)
    cfg = load_scenario("search2d-moving-groups-2")
    with pytest.raises(HybridnavError, match="flee"):
        c.decide(new_world(cfg, 0), 0)


@pytest.mark.parametrize("name", ["search2d-moving-groups-3", "search2d-groups-2"])
def test_history_jump_shows_the_belief_of_that_cycle(name: str) -> None:
    """The supervisor's belief comes from the frame's own controller memory: after a jump back it is
    the belief that was shown at that cycle, not the newest one."""
    from hybridnav.session import Session

    s = Session(name, 3, controller="hybrid", start_thread=False)
    try:
        assert s.view().belief is None
        s.set_show_belief(True)
        s.step(1)
        v0 = s.view()
        assert v0.belief is not None and v0.belief.sum() == pytest.approx(s.config.n_targets, abs=0.01)
        while s.view().reached == 0:
            s.step(20)
        s.step(10)
        then = s.view()
        assert then.belief is not None
        frame = s.cursor
        s.step(40)
        later = s.view().belief
        assert later is not None and not np.allclose(later, then.belief)
        s.goto(frame)
        back = s.view()
        assert back.cycle == then.cycle
        np.testing.assert_array_equal(back.belief, then.belief)
        # fewer unfound targets expected than at the start, and none where the drones have just looked
        assert back.belief.sum() < s.config.n_targets - 0.5
        x, y = (int(v) for v in back.pos[0][:2])
        assert back.belief[x, y] == 0.0
        s.set_show_belief(False)
        assert s.view().belief is None
    finally:
        s.close()


def test_a_find_where_the_picture_saw_nothing_resets_it() -> None:
    """A target found in a start cell the picture had seen empty (the world's flee period is not the
    one assumed) makes a picture without other periods to take forget what it saw, so the passes
    cover the strips again."""
    cfg = load_scenario("search2d-moving-groups-2")
    team = FleeTeam(cfg, 16, estimate=False)
    team.observe({0: (40, 60)}, 1, {}, {})
    assert team.seen[40, 60]
    team.observe({0: (40, 61)}, 2, {0: (41, 60, 0)}, {})        # the flee starts: no clash yet
    assert team.t0 == 1 and team.seen[40, 60]
    for c in range(3, 200):
        team.observe({0: (40, 61)}, c, {0: (41, 60, 0)}, {})
    assert team.seen[40, 61 + 5 + team.k(199)]
    # a second target turns up at (40, 50) now: start cell 50 + k, seen empty at cycle 1 already
    y = 60 - team.k(200)
    team.observe({0: (100, 100)}, 200, {0: (41, 60, 0), 1: (40, y, 0)}, {})
    assert not team.seen[40, 60] and team.seen[100, 100 + team.k(199)]


def test_a_find_the_assumed_period_cannot_explain_switches_the_period() -> None:
    """The same find as above, with the picture also kept under the other flee periods: it takes a
    period under which that start cell was never seen (slower than the one assumed), and keeps what
    that picture saw instead of forgetting."""
    cfg = load_scenario("search2d-moving-groups-2")
    team = FleeTeam(cfg, 16)
    assert sorted(team.alts) == [4, 6, 8, 11, 23, 32, 45, 64]
    team.observe({0: (40, 60)}, 1, {}, {})
    team.observe({0: (40, 61)}, 2, {0: (47, 60, 0)}, {})
    for c in range(3, 200):
        team.observe({0: (40, 61)}, c, {0: (47, 60, 0)}, {})
    assert team.period == 16
    y = 60 - team.k(200)
    team.observe({0: (100, 100)}, 200, {0: (47, 60, 0), 1: (40, y, 0)}, {})
    # under 4..23 that start cell was seen empty; under 32, 45 and 64 it never was
    assert team.period in (32, 45, 64) and team.clashes == 0 and team.assumed == 16
    assert team.alts[16].clashes == 1
    assert team.seen[40, 60] and team.known[1] == (40, y + team.k(199))
    # the memory keeps every picture
    back = FleeTeam.from_dict(cfg, json.loads(json.dumps(team.to_dict())), "flee")
    assert back.period == team.period and sorted(back.alts) == sorted(team.alts)
    np.testing.assert_array_equal(back.alts[16].seen, team.alts[16].seen)


def _one_strip_pass(cfg: ScenarioConfig, rows: np.ndarray, pos: tuple[int, int], x: int, k_now: float,
                    fleeing: bool, period: int, scale: float, up: bool, lost: bool):  # type: ignore[no-untyped-def]
    """One vertical pass worked out alone, as the planner did before it took every strip at once:
    (urgent mass, cycles, [x0, y0, x1, y1], travel, mass caught), or None."""
    m, r, H = cfg.margin, cfg.detect_radius, cfg.height
    idx = np.flatnonzero(rows > flee.EPS)
    if not len(idx):
        return None
    lo_now, hi_now = int(idx[0]) - k_now, int(idx[-1]) - k_now
    guess = min(max((lo_now + r) if up else (hi_now - r), m), H - m - 1)
    drift = (abs(pos[0] - x) + abs(pos[1] - guess)) / period if fleeing else 0.0
    y_at = idx.astype(np.float64) - k_now - drift
    alive = y_at - m >= 0
    if not alive.any():
        return None
    lo, hi = float(y_at[alive].min()), float(y_at[alive].max())
    if up:
        ys = int(min(max(math.floor(lo) + r, m), H - m - 1))
        rise = max(hi - r - ys, 0.0)
        ye = int(min(ys + math.ceil(rise / (1.0 + 1.0 / period) if fleeing else rise), H - m - 1))
        caught = alive
    else:
        ys = int(min(max(math.ceil(hi) - r, m), H - m - 1))
        if fleeing:
            j = np.maximum((ys - r - y_at) / (1.0 - 1.0 / period), 0.0)
            caught = alive & (y_at - j / period >= m)
            if not caught.any():
                return None
            length = float(j[caught].max())
        else:
            caught, length = alive, max(ys - (lo + r), 0.0)
        ye = int(max(ys - math.ceil(length), m))
    travel = abs(pos[0] - x) + abs(pos[1] - ys)
    got = rows[idx][caught]
    u = flee._urgency(y_at[caught] - m, period, scale, lost)
    return float((got * u).sum()), float(travel + abs(ye - ys) + 1), [x, ys, x, ye], travel, float(got.sum())


def _one_band_pass(cfg: ScenarioConfig, cols: np.ndarray, pos: tuple[int, int], y: int, period: int, scale: float,
                   right: bool, lost: bool):  # type: ignore[no-untyped-def]
    """One horizontal pass worked out alone (static targets), or None."""
    m, r, W = cfg.margin, cfg.detect_radius, cfg.width
    idx = np.flatnonzero(cols > flee.EPS)
    if not len(idx):
        return None
    x0, x1 = int(idx[0]), int(idx[-1])
    xs = max(min(x0 + r, W - m - 1), m) if right else min(max(x1 - r, m), W - m - 1)
    xe = max(min(x1 - r, W - m - 1), xs) if right else min(max(x0 + r, m), xs)
    travel = abs(pos[0] - xs) + abs(pos[1] - y)
    got = float(cols.sum())
    mass = got * float(flee._urgency(np.array(max(y - m, 0)), period, scale, lost))
    return mass, float(travel + abs(xe - xs) + 1), [xs, y, xe, y], travel, got


@pytest.mark.parametrize("fleeing", [False, True])
def test_passes_for_all_strips_at_once_match_each_pass_worked_out_alone(fleeing: bool) -> None:
    """The planner weighs every strip's runs (and bands) in one go: each candidate pass -- its mass,
    cycles, segment, travel -- and their order must be those of the passes worked out one by one."""
    cfg = load_scenario("search2d-moving-groups-4")
    xs, cols = flee.strip_columns(cfg)
    lines = pass_lines(cfg.margin, cfg.height - cfg.margin - 1, cfg.detect_radius)
    rng = np.random.default_rng(7)
    compared = 0
    for trial in range(12):
        d0 = rng.random((cfg.width, cfg.height)) ** 8 * (rng.random((cfg.width, 1)) < 0.6)
        d0[:, rng.integers(0, cfg.height, 60)] = 0.0           # rows seen empty split strips into runs
        strips = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
        bands = None if fleeing else np.stack([d0[:, max(y - cfg.detect_radius, 0): y + cfg.detect_radius + 1]
                                               .sum(axis=1) for y in lines])
        pos = (int(rng.integers(cfg.margin, cfg.width - cfg.margin)), int(rng.integers(cfg.margin, 60)))
        k_now = float(rng.integers(0, 12)) + (0.37 if trial % 3 == 0 else 0.0) if fleeing else 0.0
        period, lost = int(rng.choice([4, 16, 32])), bool(trial % 2)
        taken = {(0, int(i)) for i in rng.choice(len(xs), 3, replace=False)} | {(1, 2)}
        want = []
        for i, x in enumerate(xs):
            if (0, i) in taken:
                continue
            for rows in flee._row_runs(strips[i], 2 * cfg.detect_radius + 1):
                for up in (True, False):
                    p = _one_strip_pass(cfg, rows, pos, x, k_now, fleeing, period, 1600.0, up, lost)
                    if p is not None and p[0] > 0:
                        want.append((p, 0, i))
        if bands is not None:
            for j, y in enumerate(lines):
                for right in (True, False):
                    p = _one_band_pass(cfg, bands[j], pos, y, period, 1600.0, right, lost)
                    if (1, j) not in taken and p is not None and p[0] > 0:
                        want.append((p, 1, j))
        got = flee._options(cfg, flee._strip_runs(cfg, strips), bands, pos, k_now, fleeing, period, 1600.0, lost,
                            taken)
        assert len(got.mass) == len(want) > 10
        for n, (p, kind, index) in enumerate(want):
            assert (got.kind[n], got.index[n]) == (kind, index)
            assert got.seg[n].tolist() == p[2] and got.travel[n] == p[3] and got.cycles[n] == p[1]
            assert got.mass[n] == pytest.approx(p[0], rel=1e-12) and got.got[n] == pytest.approx(p[4], rel=1e-12)
        compared += len(want)
    assert compared > 200


def test_split_drones_one_weighs_urgency_the_other_plain_mass_rate() -> None:
    """``split``: once the flee has started the first drone chooses as without it; the second takes,
    among the passes left to it, the one with the most mass per cycle under a flat weight."""
    cfg = load_scenario("search2d-moving-groups-3")
    ctrls = [HybridSearchController(greedy_policy(cfg)) for _ in range(cfg.n_drones)]
    w = new_world(cfg, 2_000_007)
    while not (w.t_state[0] == REACHED).any() and int(w.cycle[0]) < 1500:
        play_cycle(w, ctrls)
    for _ in range(61):      # a picture where the second drone's choice changes with the split
        play_cycle(w, ctrls)
    team, cycle = ctrls[0].flee, int(w.cycle[0])
    assert team is not None and team.t0 is not None
    positions = {n: (int(w.pos[0, n, 0]), int(w.pos[0, n, 1])) for n in range(cfg.n_drones)}
    plain = flee.choose_passes(cfg, team, positions, cycle)
    split = flee.choose_passes(cfg, team, positions, cycle, split=True)
    assert split[0].seg == plain[0].seg and split[1].seg != plain[1].seg
    xs, cols = flee.strip_columns(cfg)
    d0 = team.start_density(cycle)
    runs = flee._strip_runs(cfg, np.stack([d0[a:b].sum(axis=0) for a, b in cols]))
    opts = flee._options(cfg, runs, None, positions[1], team.k(cycle), True, team.period, flee.SPLIT_SCALE,
                         flee.LOST and bool(team.escapes), {(0, xs.index(split[0].seg[0]))})
    assert split[1].seg == [int(c) for c in opts.seg[int(np.argmax(opts.mass / opts.cycles))]]
    # before the flee the split changes nothing
    static = FleeTeam(cfg, 16)
    assert ({d: t.seg for d, t in flee.choose_passes(cfg, static, positions, 0, split=True).items()}
            == {d: t.seg for d, t in flee.choose_passes(cfg, static, positions, 0).items()})


def _one_route(cfg: ScenarioConfig, strips: np.ndarray, order: list[int], pos: tuple[int, int], k_now: float,
               period: int, penalty: float, schedule: list | None = None,
               fold: int | None = None) -> tuple[float, list[int] | None]:
    """A drone's route over the strips ``order``, one pass after the other, each flown up or down as
    the route planner says (the cheaper for this strip and all after it): (its cost, its first pass).
    ``schedule``: a list that gets each strip's (pass start, pass end, mass caught, mass escaped).
    ``fold`` (a start row): the block folded there -- every strip's rows below it in ``order``, then
    every strip's rows from it up, back the other way."""
    xs, _ = flee.strip_columns(cfg)
    rows = np.arange(strips.shape[1])
    if fold is None:
        steps = [(i, strips[i]) for i in order]
    else:
        steps = ([(i, np.where(rows < fold, strips[i], 0.0)) for i in order]
                 + [(i, np.where(rows >= fold, strips[i], 0.0)) for i in order[::-1]])
    t, cost, first = 0.0, 0.0, None
    for j, (i, mass) in enumerate(steps):
        rest = sum(float(m.sum()) for _, m in steps[j + 1:])
        best = None
        for up in (True, False):
            p = _one_strip_pass(cfg, mass, pos, xs[i], k_now + t / period, True, period, 1.0, up, False)
            got, cyc, travel = (p[4], p[1], p[3]) if p is not None else (0.0, 0.0, 0.0)
            here = got * (t + travel + (cyc - travel) / 2) + penalty * (float(mass.sum()) - got)
            if best is None or here + cyc * rest < best[0]:
                best = (here + cyc * rest, here, cyc, p)
        _, here, cyc, p = best
        if schedule is not None:
            got = p[4] if p is not None else 0.0
            schedule.append((t + (p[3] if p is not None else 0.0), t + cyc, got, float(mass.sum()) - got))
        cost, t = cost + here, t + cyc
        if p is not None:
            pos = (p[2][2], p[2][3])
            first = p[2] if first is None else first
    return cost, first


def test_route_planner_takes_the_cheapest_pair_of_block_routes() -> None:
    """``route``: the strips with mass split into a left and a right block, one per drone, each flown
    from one end to the other; every route's cost worked out alone (pass by pass) must match the
    planner's, and the passes it gives are the first of the cheapest pair."""
    cfg = load_scenario("search2d-moving-groups-3")
    xs, cols = flee.strip_columns(cfg)
    rng = np.random.default_rng(11)
    for _trial in range(4):
        d0 = rng.random((cfg.width, cfg.height)) ** 8 * (rng.random((cfg.width, 1)) < 0.3)
        d0[:, : cfg.margin + 20] = 0.0
        strips = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
        live = [i for i in range(len(xs)) if strips[i].sum() > flee.EPS]
        positions = {d: (int(rng.integers(cfg.margin, cfg.width - cfg.margin)),
                         int(rng.integers(cfg.margin, cfg.height - cfg.margin))) for d in (0, 1)}
        k_now, period, penalty = float(rng.integers(0, 30)), int(rng.choice([8, 16])), float(rng.choice([1e3, 6e3]))
        n = len(live)
        assert n >= 3
        tables = {d: flee._block_routes(cfg, strips, live, positions[d], k_now, period, penalty)[0] for d in (0, 1)}
        want = None
        for left, right in ((0, 1), (1, 0)):
            for s in range(1, n):
                for li, lo in enumerate((live[:s], live[:s][::-1])):
                    a = _one_route(cfg, strips, lo, positions[left], k_now, period, penalty)
                    assert tables[left][li, s] == pytest.approx(a[0], rel=1e-9)
                    for ri, ro in enumerate((live[s:], live[s:][::-1])):
                        b = _one_route(cfg, strips, ro, positions[right], k_now, period, penalty)
                        assert tables[right][2 + ri, s] == pytest.approx(b[0], rel=1e-9)
                        if want is None or a[0] + b[0] < want[0] - 1e-9:
                            want = (a[0] + b[0], {left: a[1], right: b[1]})
        got = flee.route_choice(cfg, strips, positions, k_now, period, penalty)
        assert want is not None and {d: t.seg for d, t in got.items()} == want[1]
        assert {xs.index(t.seg[0]) for t in got.values()} <= set(live) and len(got) == 2


def test_a_route_may_fold_its_block_out_along_the_low_rows_and_back_along_the_high_ones() -> None:
    """``folds``: every block may also be flown folded at a start row -- the rows below it strip after
    strip, then the rows above it on the way back.  Each entry of the routes' table is the cheaper of the
    two ways, each worked out alone pass by pass; and where the low rows of far strips are about to
    escape, the drones fly out along them first (the passes say so: kind ``"fold"``)."""
    cfg = load_scenario("search2d-moving-groups-4")
    m = cfg.margin
    xs, cols = flee.strip_columns(cfg)
    fold = m + 40
    rng = np.random.default_rng(3)
    folded = 0
    for _trial in range(3):
        d0 = rng.random((cfg.width, cfg.height)) ** 8 * (rng.random((cfg.width, 1)) < 0.4)
        strips = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
        live = [i for i in range(len(xs)) if strips[i].sum() > flee.EPS]
        pos = (int(rng.integers(m, cfg.width - m)), int(rng.integers(m, 60)))
        k_now, period, penalty = float(rng.integers(0, 10)), 16, 3000.0
        routes = flee._team_routes(cfg, strips, live, [pos], k_now, period, penalty, folds=(fold,))
        n = len(live)
        for row, order in ((0, live[:n - 1]), (1, live[:n - 1][::-1]), (2, live[1:]), (3, live[1:][::-1])):
            s = n - 1 if row < 2 else 1
            plain = _one_route(cfg, strips, order, pos, k_now, period, penalty)
            bent = _one_route(cfg, strips, order, pos, k_now, period, penalty, fold=fold)
            assert routes.table[0, row, s] == pytest.approx(min(plain[0], bent[0]), rel=1e-9)
            entry = row * (n + 1) + s
            assert bool(routes.folded[0, entry]) == (bent[0] < plain[0])
            task = routes.task(0, entry)
            assert task is not None and task.seg == (bent[1] if bent[0] < plain[0] else plain[1])
            assert task.kind == ("fold" if bent[0] < plain[0] else "route")
            folded += bent[0] < plain[0]
    assert folded > 0
    # a picture made for it: half a target's mass low down across the width (escaping within 16 * 12 cycles)
    # and half high up; drones at both ends fly out along the low row first, and without folds strips whole
    strips = np.zeros((len(xs), cfg.height))
    strips[:, m + 12] = strips[:, m + 150] = 0.5 / len(xs)
    positions = {0: (xs[0], m), 1: (xs[-1], m)}
    got = flee.route_choice(cfg, strips, positions, 0.0, 16, 3000.0, folds=(fold,))
    assert {t.kind for t in got.values()} == {"fold"}
    assert all(max(t.seg[1], t.seg[3]) < fold for t in got.values())
    plain = flee.route_choice(cfg, strips, positions, 0.0, 16, 3000.0)
    assert {t.kind for t in plain.values()} == {"route"}
    assert all(max(t.seg[1], t.seg[3]) > m + 100 for t in plain.values())     # up to the high mass, sinking


def test_the_routes_fleeing_passes_from_row_tables_match_the_passes_weighed_row_by_row() -> None:
    """The routes work out their passes from tables of each run's rows (:func:`flee._fleeing_passes`, a few
    operations per pass); every pass must be the one :func:`flee._strip_passes` finds weighing each row:
    the same extent, travel and cycles, the same mass caught -- up and down, at flee periods whose steps
    are not whole binary fractions too."""
    cfg = load_scenario("search2d-moving-groups-4")
    m, H = cfg.margin, cfg.height
    rng = np.random.default_rng(8)
    passes = 0
    for _trial in range(40):
        n = 60
        rows = rng.random((n, H)) ** 6 * (rng.random((n, H)) < rng.random())
        rows[:, : m + int(rng.integers(0, 60))] = 0.0
        rows[rng.random(n) < 0.1] = 0.0
        xs = rng.integers(m, cfg.width - m, n)
        pos = (rng.integers(m, cfg.width - m, n), rng.integers(m, H - m, n))
        period = int(rng.choice([8, 11, 16, 23, 32]))
        k = rng.integers(0, 40, n) + rng.integers(0, 400, n) / period
        tables = flee._RowTables.of(rows)
        for up in (True, False):
            want = flee._strip_passes(cfg, rows, xs, pos, k, True, period, None, up)
            got = flee._fleeing_passes(cfg, tables, np.arange(n), xs, pos, k, period, up)
            ok = want["ok"]
            assert np.array_equal(got["ok"], ok)
            for name in ("cycles", "travel", "seg"):
                assert np.array_equal(got[name][ok], want[name][ok]), name
            assert got["got"][ok] == pytest.approx(want["got"][ok], rel=1e-9, abs=1e-12)
            passes += int(ok.sum())
    assert passes > 2000


def test_the_default_controller_folds_its_routes_and_the_drone_panel_says_so() -> None:
    """In a real 4-group episode the default controller (routes from the start, folds at flee.FOLDS) comes
    to fly a folded route after the first find: the pass stays below the highest fold row, the drone
    panel's reason says the route is folded, and the controller memory keeps the pass's kind."""
    cfg = load_scenario("search2d-moving-groups-4")
    ctrls = [HybridSearchController(greedy_policy(cfg)) for _ in range(cfg.n_drones)]
    w = new_world(cfg, 0)
    while int(w.cycle[0]) < 600:
        rec = play_cycle(w, ctrls)
        team = ctrls[0].flee
        folded = {d: t for d, t in team.tasks.items() if t.kind == "fold"} if team is not None else {}
        if folded:
            break
    assert team is not None and team.t0 is not None and folded, "no folded route in the first 600 cycles"
    assert all(max(t.seg[1], t.seg[3]) < cfg.margin + max(flee.FOLDS) for t in folded.values())
    reasons = [rec.decisions[d].reason for d in folded if d in rec.decisions]
    assert reasons and all("folded: out along the low rows" in r for r in reasons)
    back = FleeTeam.from_dict(cfg, json.loads(json.dumps(team.to_dict())), "flee")
    assert {d: (t.kind, t.seg) for d, t in back.tasks.items()} == {d: (t.kind, t.seg) for d, t in team.tasks.items()}


def test_the_routes_hedge_with_what_a_slower_flee_would_still_keep_out(monkeypatch: pytest.MonkeyPatch) -> None:
    """``hedge``: the start rows the picture counts as escaped (a target there would have escaped at its
    period, and none was seen) may still hold targets if the flee is slower; the slower picture's mass
    there, times the weight, goes to the start row whose deadline at the picture's period is the slower
    picture's, and the routes plan on it; 0 (the default) leaves the routes as they were."""
    cfg = load_scenario("search2d-moving-groups-4")
    m = cfg.margin
    team = FleeTeam(cfg, 16)
    team.observe({0: (40, 60)}, 1, {}, {})
    for c in range(2, 401):      # one find at cycle 2, then a drone that looks at the same cells
        team.observe({0: (40, 61)}, c, {0: (47, 60, 0)}, {})
    assert team.period == 16 and 32 in team.alts
    k, ks = team.k(400), team.alts[32].k(400)
    assert (k, ks) == (400 // 16 - 1 // 16, 400 // 32 - 1 // 32) and ks < k
    assert flee.hedge_density(team, 400, 0.0) is None and flee.hedge_density(FleeTeam(cfg, 16, False), 400, 1.0) is None
    hedge = flee.hedge_density(team, 400, 0.5)
    assert hedge is not None and hedge.min() >= 0.0
    slow = team.alts[32].start_density(400)
    assert slow is not None and (team.start_density(400)[:, m + ks: m + k] == 0).all()   # dropped here, kept there
    # the slower picture's row h above the margin now goes to start row m + k + 2 h (same deadline at 16)
    for h in range(k - ks):
        np.testing.assert_allclose(hedge[:, m + k + 2 * h], 0.5 * slow[:, m + ks + h], rtol=1e-12)
    assert hedge.sum() == pytest.approx(0.5 * slow[:, m + ks: m + k].sum(), rel=1e-12) and hedge.sum() > 0
    # the routes plan on the picture plus the hedge (and on the picture alone with 0)
    _, cols = flee.strip_columns(cfg)
    planned: list[np.ndarray] = []
    real = flee.route_choice
    monkeypatch.setattr(flee, "route_choice",
                        lambda cfg, strips, *a, **kw: planned.append(strips) or real(cfg, strips, *a, **kw))
    for w in (0.5, 0.0):
        flee.choose_passes(cfg, team, {0: (30, 15), 1: (170, 15)}, 400, route=3000.0, hedge=w)
    d0 = team.start_density(400)
    np.testing.assert_allclose(planned[0], np.stack([(d0 + hedge)[a:b].sum(axis=0) for a, b in cols]), rtol=1e-12)
    np.testing.assert_array_equal(planned[1], np.stack([d0[a:b].sum(axis=0) for a, b in cols]))
    assert flee.hedge_density(FleeTeam(cfg, 16), 0, 1.0) is None        # no flee yet: nothing dropped
    with pytest.raises(HybridnavError, match="flee_hedge"):
        HybridSearchController(greedy_policy(cfg), flee_hedge=1.5)


def test_a_route_leaves_a_hedge_that_costs_more_than_it_saves() -> None:
    """With the strips' own mass (``plain``) beside the hedged strips, a route may fly each strip over its
    own rows only: a hedge too small to pay for the rows it adds is left (the same first passes as
    planning without it), while passes that must cover every row with mass fly lower for it."""
    cfg = load_scenario("search2d-moving-groups-4")
    m = cfg.margin
    _, cols = flee.strip_columns(cfg)
    rng = np.random.default_rng(5)
    lower = 0
    for _trial in range(3):
        d0 = rng.random((cfg.width, cfg.height)) ** 8
        d0[:, : m + 25] = 0.0
        plain = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
        hedged = plain.copy()
        hedged[:, m: m + 10] += 2e-6          # just above what counts as mass, in rows the strips lack
        positions = {0: (int(rng.integers(m, 60)), int(rng.integers(m, 190))), 1: (150, int(rng.integers(m, 190)))}
        k_now = float(rng.integers(0, 20))
        want = {d: t.seg for d, t in flee.route_choice(cfg, plain, positions, k_now, 16, 3000.0).items()}
        got = {d: t.seg for d, t in flee.route_choice(cfg, hedged, positions, k_now, 16, 3000.0, plain).items()}
        assert got == want
        full = {d: t.seg for d, t in flee.route_choice(cfg, hedged, positions, k_now, 16, 3000.0).items()}
        lower += sum(min(s[1], s[3]) < min(want[d][1], want[d][3]) for d, s in full.items())
    assert lower > 0


def test_before_the_first_find_the_static_knobs_choose_and_after_it_change_nothing() -> None:
    """``static_urgency`` weighs the passes before the first find only; ``static="routes"`` flies the
    routes then (planned as if the flee started now, each first pass over all its strip's rows with
    mass), after the bands ``static_bands`` rows above the margin that are still mostly unseen."""
    cfg = load_scenario("search2d-moving-groups-4")
    m, r = cfg.margin, cfg.detect_radius
    xs, cols = flee.strip_columns(cfg)
    positions = {0: (10, 10), 1: (11, 10)}
    team = FleeTeam(cfg, 16)

    def segs(**kw: object) -> dict[int, list[int]]:
        kw = {"static": "passes", **kw}
        return {d: t.seg for d, t in flee.choose_passes(cfg, team, positions, 0, route=3000.0, **kw).items()}

    plain = flee.choose_passes(cfg, team, positions, 0, route=3000.0, static="passes")
    assert {t.kind for t in plain.values()} == {"band"}
    # the default (flee.STATIC): the routes from the start
    assert flee.choose_passes(cfg, team, positions, 0, route=3000.0) == flee.choose_passes(
        cfg, team, positions, 0, route=3000.0, static="routes")
    # the static scale is the urgency before the flee
    assert segs(static_urgency=300.0) == segs(urgency=300.0) != segs()
    # routes: vertical passes over whole strips, the strips the route planner's first passes take
    routes = flee.choose_passes(cfg, team, positions, 0, route=3000.0, static="routes")
    d0 = team.start_density(0)
    assert d0 is not None
    strips = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
    first = flee.route_choice(cfg, strips, positions, 0, 16, 3000.0)
    assert {d: t.seg[:3] for d, t in routes.items()} == {d: t.seg[:3] for d, t in first.items()}
    for t in routes.values():
        x0, y0, x1, y1 = t.seg
        rows = np.flatnonzero(strips[xs.index(x0)] > flee.EPS)
        assert t.kind == "route" and x0 == x1 and {y0, y1} == {rows[0] + r, rows[-1] - r}
    # the low bands first, each while most of it is unseen; none left: the routes
    low = flee.choose_passes(cfg, team, positions, 0, route=3000.0, static="routes", static_bands=(0, 38))
    assert all(t.kind == "band" and t.seg[1] - m <= 38 for t in low.values())
    window = flee.choose_passes(cfg, team, positions, 0, route=3000.0, static="routes", static_bands=(20, 30))
    assert window[0].kind == "band" and window[0].seg[1] - m == 27 and window[1].kind == "route"
    lines = pass_lines(m, cfg.height - m - 1, r)
    team.seen[:, : m + 38 + r + 1] = True
    assert sum(y - m <= 38 for y in lines) == 4       # the four low bands are now seen
    assert {t.kind for t in flee.choose_passes(cfg, team, positions, 0, route=3000.0, static="routes",
                                               static_bands=(0, 38)).values()} == {"route"}
    # once fleeing, none of them changes a choice
    team.seen[:] = False
    team.t0, team.known = 0, {0: (100, 100)}
    after = segs()
    assert segs(static_urgency=300.0) == segs(static="routes", static_bands=(0, 38)) == after
    for bad in ({"flee_static": "sweep"}, {"flee_static_bands": (5, 2)}, {"flee_static_bands": 3},
                {"flee_static_urgency": 0.0}, {"flee_folds": 32}, {"flee_folds": (32, 0)},
                {"flee_folds": (8, 16, 32, 64, 128)}):
        with pytest.raises(HybridnavError, match=next(iter(bad))):
            HybridSearchController(greedy_policy(cfg), **bad)  # type: ignore[arg-type]


def _last_by_sampling(schedule: list, out: int, rng: np.random.Generator, samples: int = 40_000) -> float:
    """The mean cycle of the last of ``out`` independent targets, each drawn from the mass of a pair's
    passes (``schedule``: (start, end, caught, escaped) per pass): caught at a uniform time within its
    pass, or done at the pass's start where it escapes before it."""
    sched = np.array(schedule, dtype=np.float64)
    w = np.r_[sched[:, 2], sched[:, 3]]
    pick = rng.choice(len(w), size=(samples, out), p=w / w.sum())
    n = len(sched)
    caught = pick < n
    row = np.where(caught, pick, pick - n)
    a, b = sched[row, 0], sched[row, 1]
    when = np.where(caught, a + rng.random((samples, out)) * (b - a), a)
    return float(when.max(axis=1).mean())


def test_routes_price_the_episode_length() -> None:
    """``length``: each pair of block routes also costs ``length`` times the episode's length it prices --
    the later route's end (``end``) or the expected cycle of the last catch (``last``, by sampling the
    targets one by one from the routes' passes); the planner takes the least such cost, and with 0 the
    pair it took before."""
    cfg = load_scenario("search2d-moving-groups-3")
    xs, cols = flee.strip_columns(cfg)
    rng = np.random.default_rng(23)
    shorter = 0
    for _trial in range(3):
        d0 = rng.random((cfg.width, cfg.height)) ** 8 * (rng.random((cfg.width, 1)) < 0.3)
        d0[:, : cfg.margin + 20] = 0.0
        strips = np.stack([d0[a:b].sum(axis=0) for a, b in cols])
        strips *= 3.0 / strips.sum()                     # 3 targets out
        live = [i for i in range(len(xs)) if strips[i].sum() > flee.EPS]
        positions = {d: (int(rng.integers(cfg.margin, cfg.width - cfg.margin)),
                         int(rng.integers(cfg.margin, cfg.height - cfg.margin))) for d in (0, 1)}
        k_now, period, penalty = float(rng.integers(0, 30)), 16, 3000.0
        n = len(live)
        routes = flee._team_routes(cfg, strips, live, [positions[0], positions[1]], k_now, period, penalty)
        pairs = []
        for left, right in ((0, 1), (1, 0)):
            for s in range(1, n):
                for li, lo in enumerate((live[:s], live[:s][::-1])):
                    sl: list = []
                    a = _one_route(cfg, strips, lo, positions[left], k_now, period, penalty, sl)
                    for ri, ro in enumerate((live[s:], live[s:][::-1])):
                        sr: list = []
                        b = _one_route(cfg, strips, ro, positions[right], k_now, period, penalty, sr)
                        at = [(left, li * (n + 1) + s), (right, (2 + ri) * (n + 1) + s)]
                        # each route's end and passes as the planner simulated them
                        for (d, e), sch in zip(at, (sl, sr)):
                            assert routes.end[d, e] == pytest.approx(sch[-1][1], rel=1e-12)
                            np.testing.assert_allclose(np.array([routes.start[d, e], routes.stop[d, e],
                                                                 routes.caught[d, e], routes.escaped[d, e]])
                                                       [:, : len(sch)].T, np.array(sch), rtol=1e-12, atol=1e-12)
                        pairs.append((a[0] + b[0], max(sl[-1][1], sr[-1][1]), at, {left: a[1], right: b[1]},
                                      sl + sr))
        last = flee._last_catch(routes, [p[2] for p in pairs], float(strips[live].sum()), 3)
        for i in rng.choice(len(pairs), 3, replace=False):
            assert last[i] == pytest.approx(_last_by_sampling(pairs[i][4], 3, rng), rel=0.02)
        # one target out: the last catch is the mean catch
        one = flee._last_catch(routes, [pairs[0][2]], float(strips[live].sum()), 1)[0]
        mean = sum(g * (a + b) / 2 + e * a for a, b, g, e in pairs[0][4]) / float(strips[live].sum())
        assert one == pytest.approx(mean, rel=1e-3)
        for lam, form in ((0.0, "end"), (2.0, "end"), (50.0, "end"), (3.0, "last")):
            extra = [p[1] for p in pairs] if form == "end" else list(last)
            want = min(range(len(pairs)), key=lambda i: pairs[i][0] + lam * extra[i])
            got = flee.route_choice(cfg, strips, positions, k_now, period, penalty, length=lam, length_form=form,
                                    out=3)
            assert {d: t.seg for d, t in got.items()} == pairs[want][3]
        base = min(range(len(pairs)), key=lambda i: pairs[i][0])
        long = min(range(len(pairs)), key=lambda i: pairs[i][0] + 50.0 * pairs[i][1])
        shorter += pairs[long][1] < pairs[base][1]
    assert shorter > 0
    with pytest.raises(HybridnavError, match="flee_length_form"):
        HybridSearchController(greedy_policy(cfg), flee_length=1.0, flee_length_form="mean")
    with pytest.raises(HybridnavError, match="flee_length"):
        HybridSearchController(greedy_policy(cfg), flee_length=-1.0)


#: a band of 11 targets, one per column pair, on every start row of a drift pass's 5-row window (line y = 20)
_BAND_CFG = ScenarioConfig(task="search", width=40, height=40, margin=2, detect_radius=2, move_length=1, n_targets=11,
                           n_groups=11, group_frac=0.25, drone_start="corner", target_motion="flee", flee_period=3,
                           obs_size=4, max_cycles=500)


def _fly_band_pass(kind: str) -> tuple[World, FleeTeam]:
    """One drone flies a pass of ``kind`` along line y = 20 from x = 2 to 37 in the real world, the flee (a
    step every 3 cycles) started by its first find; the other drone parks out of reach.  The picture sees
    what the drones see, cycle by cycle."""
    from hybridnav.agents.flee import Task
    from hybridnav.agents.hybrid import _pass_move

    cfg = _BAND_CFG
    w = new_world(cfg, 0)
    xs = np.arange(3, 36, 3)
    w.targets[0] = np.stack([xs, 18 + np.arange(len(xs)) % 5], axis=1)     # start rows 18..22, the window's
    w.t_state[0] = 0
    w.pos[0] = [[2, 20], [37, 2]]
    task = Task(seg=[2, 20, 37, 20], kind=kind)
    team = FleeTeam(cfg, cfg.flee_period, estimate=False)
    for cycle in range(200):
        st = w.t_state[0]
        pos = {n: (int(w.pos[0, n, 0]), int(w.pos[0, n, 1])) for n in range(2)}
        team.observe(pos, cycle, {int(t): (int(w.targets[0, t, 0]), int(w.targets[0, t, 1]), 0)
                                  for t in np.flatnonzero(st == REACHED)},
                     {int(t): (int(w.targets[0, t, 0]), int(w.targets[0, t, 1]))
                      for t in np.flatnonzero(st == ESCAPED)})
        k = team.k(cycle)
        if pos[0] == tuple(task.at(k)[:2]):
            task.on_pass = True
        if task.done(pos[0], k):
            break
        a, _ = _pass_move(task, pos[0], k)
        step(w, np.array([[a, 1]], dtype=np.int64))        # the parked drone pushes on the geofence's floor
    return w, team


def test_a_drift_pass_sinks_with_the_flee_and_sees_its_whole_band_of_start_rows() -> None:
    """A horizontal pass whose line is a start row (kind ``drift``) steps down a row at every flee step: in
    the real world it finds every target of its 5 start rows across the width, and the picture counts those
    start rows seen; the same pass on a fixed row (kind ``band``) lets the targets drift out of its window."""
    w, team = _fly_band_pass("drift")
    assert (w.t_state[0] == REACHED).all()
    assert team.t0 is not None and team.k(team.cycle) >= 10       # the flee went on all along the pass
    m, r = _BAND_CFG.margin, _BAND_CFG.detect_radius
    assert team.seen[m: _BAND_CFG.width - m, 20 - r: 20 + r + 1].all()
    # rows above the window were seen only where the drone stood at a flee step, not across the band
    assert not team.seen[m: _BAND_CFG.width - m, 20 + r + 1].all()
    w_fixed, _ = _fly_band_pass("band")
    assert (w_fixed.t_state[0] != REACHED).sum() >= 3
    # a drift pass in the controller's memory keeps its start rows: loaded, it sits where it was
    from hybridnav.agents.flee import Task
    team.tasks = {0: Task(seg=[2, 20, 37, 20], on_pass=True, saves=0.5, kind="drift")}
    back = FleeTeam.from_dict(_BAND_CFG, json.loads(json.dumps(team.to_dict())), "flee")
    k = team.k(team.cycle)
    assert back.tasks[0].kind == "drift" and back.k(back.cycle) == k and back.tasks[0].at(k) == [2, 20 - k, 37, 20 - k]


def test_the_static_switch_flies_main_s_passes_until_its_cycle_then_the_routes() -> None:
    """``flee_static_switch=T``: before the first find the drones fly main's greedy passes (the low bands
    first) until cycle T, exactly as the default does, and at T they replan mid-pass onto the routes
    (vertical passes over whole strips), as ``flee_static="routes"`` would plan them then; with ``"strip"``
    the routes come where the greedy choice would fly a strip, not before."""
    cfg = load_scenario("search2d-moving-groups-3")
    pol = greedy_policy(cfg)
    T, seed = 40, 2_000_004
    a = [HybridSearchController(pol, flee_static="passes", flee_static_switch=T) for _ in range(cfg.n_drones)]
    main = [HybridSearchController(pol, flee_static="passes") for _ in range(cfg.n_drones)]
    w, wm = new_world(cfg, seed), new_world(cfg, seed)
    while int(w.cycle[0]) < T:
        play_cycle(w, a)
        play_cycle(wm, main)
        assert np.array_equal(w.pos, wm.pos)
        assert a[0].flee is not None and {t.kind for t in a[0].flee.tasks.values()} == {"band"}
    before = dict(a[0].flee.tasks)
    assert main[0].flee is not None and not any(t.done(tuple(wm.pos[0, d]), 0) for d, t in before.items())
    positions = {n: (int(w.pos[0, n, 0]), int(w.pos[0, n, 1])) for n in range(cfg.n_drones)}
    play_cycle(w, a)
    play_cycle(wm, main)
    team = a[0].flee
    assert team.t0 is None and not (w.t_state[0] == REACHED).any()
    assert {t.kind for t in main[0].flee.tasks.values()} == {"band"}
    planned = flee.choose_passes(cfg, team, positions, T, route=a[0].route_penalty(cfg), static="routes")
    assert {d: t.seg for d, t in team.tasks.items()} == {d: t.seg for d, t in planned.items()}
    assert all(t.kind == "route" and t.seg[0] == t.seg[2] for t in team.tasks.values())
    # "strip": the greedy choice while it flies bands, the routes where it would fly a strip
    fresh, corner = FleeTeam(cfg, 16), {0: (10, 10), 1: (11, 10)}
    kw = {"route": 3000.0, "static": "passes", "static_switch": flee.STRIP_SWITCH}
    start = flee.choose_passes(cfg, fresh, corner, 0, **kw)
    assert start == flee.choose_passes(cfg, fresh, corner, 0, route=3000.0, static="passes")
    assert {t.kind for t in start.values()} == {"band"}
    _, cols = flee.strip_columns(cfg)
    fresh.seen[:] = True
    for i in (2, 5):                                   # two strips left unseen: the greedy choice flies strips
        fresh.seen[cols[i][0]:cols[i][1]] = False
    assert {t.kind for t in flee.choose_passes(cfg, fresh, corner, 0, route=3000.0,
                                               static="passes").values()} == {"strip"}
    switched = flee.choose_passes(cfg, fresh, corner, 0, **kw)
    assert {t.kind for t in switched.values()} == {"route"}
    assert switched == flee.choose_passes(cfg, fresh, corner, 0, route=3000.0, static="routes")
    for bad in (-1, "band"):
        with pytest.raises(HybridnavError, match="flee_static_switch"):
            HybridSearchController(pol, flee_static_switch=bad)
