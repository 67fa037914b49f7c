"""The prior-greedy sweep plan (hybridnav.agents.coverage): its prior, its model of the flight, its worth."""

from __future__ import annotations

import numpy as np
import pytest

from hybridnav.agents import coverage as cv
from hybridnav.agents.hybrid import SweepController
from hybridnav.agents.rules import SweepRule
from hybridnav.agents.sweep_geometry import sweep_plans
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.mission import play_cycle
from hybridnav.world import REACHED, new_world
from hybridnav.world.generate import generate_arrays

SMALL = ScenarioConfig(task="search", width=70, height=60, margin=5, detect_radius=3, move_length=1,
                       n_targets=2, n_groups=2, group_frac=0.3, drone_start="corner", max_cycles=5000)


def test_prior_density_is_the_generators_target_distribution():
    f = cv.prior_density(SMALL)
    assert f.sum() == pytest.approx(1.0)
    m = SMALL.margin
    assert f[:m].sum() == f[-m:].sum() == f[:, :m].sum() == f[:, -m:].sum() == 0.0
    rng = np.random.default_rng(0)
    pts = np.concatenate([generate_arrays(SMALL, rng)["targets"][:, :2] for _ in range(5000)])
    for ax in (0, 1):
        hist = np.bincount(pts[:, ax], minlength=SMALL.shape[ax]) / len(pts)
        # 10,000 samples: a cell's sampling error is about 0.0015 at the marginal's peak (0.024).
        assert np.abs(hist - f.sum(axis=1 - ax)).max() < 0.006


def test_expected_last_seen_is_the_expectation_of_the_last_sighting():
    density = np.zeros((3, 3))
    density[0, 0] = density[2, 2] = 0.5
    seen = np.full((3, 3), 9.0)
    seen[0, 0], seen[2, 2] = 2, 6
    # One target: seen at 2 or 6, each with probability 1/2.
    assert cv.expected_last_seen(density, seen, 1) == pytest.approx(4.0)
    # The later of two: 2 with probability 1/4, else 6.
    assert cv.expected_last_seen(density, seen, 2) == pytest.approx(5.0)
    # Mass never seen is charged as seen after the last sighting, never excused.
    seen[2, 2] = np.inf
    assert cv.expected_last_seen(density, seen, 1) == pytest.approx(0.5 * 2 + 0.5 * 10)


def test_merge_passes_joins_passes_that_continue_each_other():
    plan = [[5, 0, 5, 4], [5, 4, 5, 9], [5, 9, 5, 9], [5, 9, 8, 9], [8, 9, 2, 9], [2, 3, 2, 3]]
    assert cv.merge_passes(plan) == [[5, 0, 5, 9], [5, 9, 8, 9], [8, 9, 2, 9], [2, 3, 2, 3]]


def test_the_plans_model_of_the_flight_is_the_sweep_rules():
    # The greedy scores passes by the flight flown_cells describes: check it against the real rule.
    w = new_world(SMALL, 0)
    w.t_state[0] = REACHED               # nothing to find: the sweep flies its plan
    plans = sweep_plans(SMALL, "prior-greedy")
    ctrls = [SweepController() for _ in range(SMALL.n_drones)]
    for c in ctrls:
        c.sweep = SweepRule(pattern="prior-greedy")
    want = [list(cv.flown_cells(w.pos[0, d, :2], plans[d])) for d in range(SMALL.n_drones)]
    flown: list[list[tuple[int, int]]] = [[tuple(int(v) for v in w.pos[0, d, :2])] for d in range(SMALL.n_drones)]
    for _ in range(min(len(p) for p in want) - 1):
        play_cycle(w, ctrls)
        for d in range(SMALL.n_drones):
            flown[d].append(tuple(int(v) for v in w.pos[0, d, :2]))
    for d in range(SMALL.n_drones):
        assert flown[d] == want[d][: len(flown[d])]


@pytest.mark.parametrize("alpha, ties", [(1.0, 0), (1.4, 1), (1.2, 2), (1.3, 3)])
def test_each_greedy_pick_is_a_pass_of_the_most_unseen_mass_per_cycle(alpha, ties):
    """The compiled pick against brute force: every pass of the lattice, both ways, from where the drone is."""
    rng = np.random.default_rng(ties)
    density = rng.random((SMALL.width, SMALL.height)) * cv.prior_density(SMALL)
    starts = np.array([[5, 5], [6, 5]])
    tasks = cv.greedy_tasks(SMALL, starts, density, alpha, ties)
    r, m = SMALL.detect_radius, SMALL.margin
    weight = np.round((density / density.max() + cv.EPS) * 1e9)
    unseen = np.zeros(density.shape, dtype=bool)
    unseen[m: SMALL.width - m, m: SMALL.height - m] = True
    xs = cv.pass_lines(m, SMALL.width - m - 1, r)
    ys = cv.pass_lines(m, SMALL.height - m - 1, r)

    def fly(start, seg):
        cells = list(cv.flown_cells(start, [seg]))
        for x, y in cells:
            unseen[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1] = False
        return len(cells) - 1

    pos, busy, taken = [tuple(int(v) for v in p) for p in starts], [0, 0], [0, 0]
    for p in pos:
        fly(p, [p[0], p[1], p[0], p[1]])
    for _ in range(10):
        d = int(np.argmin(busy))
        (x, y), uw = pos[d], np.where(unseen, weight, 0.0)
        scores = {}
        for along_y, lines, ends in ((True, xs, ys), (False, ys, xs)):
            for line in lines:
                for a in ends:
                    for b in ends:
                        band = (slice(line - r, line + r + 1), slice(min(a, b) - r, max(a, b) + r + 1))
                        mass = float(uw[band if along_y else band[::-1]].sum())
                        travel = abs(line - x) + abs(a - y) if along_y else abs(a - x) + abs(line - y)
                        seg = (line, a, line, b) if along_y else (a, line, b, line)
                        scores[seg] = mass / (travel + abs(a - b) + 1.0) ** alpha
        seg = tasks[d][taken[d]]
        assert scores[tuple(seg)] == pytest.approx(max(scores.values()), rel=1e-12)
        taken[d] += 1
        busy[d] += fly(pos[d], seg)
        pos[d] = (seg[2], seg[3])


@pytest.mark.parametrize("n_drones", [1, 2, 3])
def test_prior_greedy_plan_sees_every_cell_and_is_the_same_every_time(n_drones):
    cfg = SMALL.replace(n_drones=n_drones)
    plans = cv.prior_greedy_plans(cfg)
    assert plans is not None and len(plans) == n_drones
    seen = cv.seen_times(cfg, cv.start_cells(cfg), plans)
    m = cfg.margin
    assert np.isfinite(seen[m:cfg.width - m, m:cfg.height - m]).all()
    # Built from the scenario alone (every drone computes the same): built afresh, it is the same.
    cv._cached.cache_clear()
    assert cv.prior_greedy_plans(cfg.replace(name="other", n_obstacles=3, n_targets=6)) == plans
    # Cached, and handed out as a copy.
    plans[0].clear()
    assert cv.prior_greedy_plans(cfg)[0]


def test_a_plan_being_built_in_the_background_is_waited_for_not_built_twice():
    cfg = SMALL.replace(n_drones=2)
    cv._cached.cache_clear()
    t = cv.warm_prior_greedy_plans(cfg)
    plans = cv.prior_greedy_plans(cfg)           # comes while the thread builds: waits for it
    t.join(timeout=60)
    assert not t.is_alive()
    info = cv._cached.cache_info()
    assert info.misses == 1 and info.hits == 1
    cv._cached.cache_clear()
    assert cv.prior_greedy_plans(cfg) == plans


def test_a_search_session_builds_its_plan_before_the_first_cycle():
    from waiting import wait_until

    from hybridnav.session import Session

    cv._cached.cache_clear()
    # A world no tuned plan is shipped for (checkpoints/plans/), so the greedy builds one.
    with Session("search2d-groups-4", start_thread=False, overrides={"width": 150, "height": 150}) as s:
        # Nothing stepped: the supervisor's set-up started the build in the background.
        wait_until(lambda: cv._cached.cache_info().currsize == 1, timeout=60, what="the plan to be built")
        assert s.cycle == 0
        s.step(1)
        assert cv._cached.cache_info().misses == 1


def test_prior_greedy_finds_the_last_target_sooner_than_core_first_and_the_lanes():
    # The paper's world, 4 groups of one target: what the hybrid's search time mostly is.
    cfg = load_scenario("search2d-groups-4")
    f, starts = cv.prior_density(cfg), cv.start_cells(cfg)
    got = {p: cv.expected_last_seen(f, cv.seen_times(cfg, starts, sweep_plans(cfg, p)), 4)
           for p in ("lanes", "core-first", "prior-greedy")}
    # Measured: 1236, 1034 and 925 cycles (the shipped tuned plan; the greedy alone: 962).
    assert got["prior-greedy"] < 0.95 * got["core-first"] < 0.9 * got["lanes"]


def test_prior_greedy_plan_sees_every_reachable_cell_round_the_paper_obstacles():
    # Seed 1000007 of the paper's 5-obstacle search: a zone near the top rim.  When the plan left the
    # flights between its passes to the rule, a detour there left 355 free cells unseen at cycle 2500.
    cfg = load_scenario("search2d-obstacles-groups-4")
    w = new_world(cfg, 1000007)
    w.t_state[0] = REACHED
    ctrls = [SweepController() for _ in range(cfg.n_drones)]
    for c in ctrls:
        c.sweep = SweepRule(pattern="prior-greedy")
    r = cfg.detect_radius
    seen = np.zeros(cfg.shape, dtype=bool)
    own = [len(p) for p in sweep_plans(cfg, "prior-greedy")]
    for _ in range(3000):
        for x, y in w.pos[0][w.alive[0]][:, :2]:
            seen[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1] = True
        if all(c.sweep.cursor >= n for c, n in zip(ctrls, own)):
            break
        play_cycle(w, ctrls)
    else:
        pytest.fail("the sweep did not finish its plan in 3000 cycles")
    assert w.alive[0].all()
    assert int((w.free_mask(0) & ~seen).sum()) == 0


def test_prior_greedy_does_not_apply_where_its_model_does_not():
    assert cv.prior_greedy_plans(SMALL.replace(drone_start="random")) is None
    assert cv.prior_greedy_plans(SMALL.replace(move_length=2)) is None
    # Too large to build quickly: refused from its size, before any work.
    big = SMALL.replace(width=1200, height=1200, margin=10, detect_radius=2)
    assert cv.plan_cost(big) * len(cv.ALPHAS) > cv.PLAN_BUDGET
    assert cv.prior_greedy_plans(big) is None
    cube = ScenarioConfig(task="search", dims=3, width=40, height=40, depth=10, margin=4, drone_start="corner")
    assert cv.prior_greedy_plans(cube) is None


def test_flown_path_is_the_cells_flown_one_by_one():
    """flown_path (a leg at a time) against flown_cells (a cell per cycle): the same cells in the
    same order, for random plans of passes along x and y, single-cell passes and a plan of none."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        start = [int(v) for v in rng.integers(0, 60, 2)]
        plan = []
        for _ in range(int(rng.integers(0, 6))):
            x, y = (int(v) for v in rng.integers(0, 60, 2))
            end = int(rng.integers(0, 60))
            kind = int(rng.integers(0, 3))
            plan.append([x, y, end, y] if kind == 0 else [x, y, x, end] if kind == 1 else [x, y, x, y])
        want = np.array(list(cv.flown_cells(start, plan)), dtype=np.int64).reshape(-1, 2)
        got = cv.flown_path(start, plan)
        assert got.dtype == np.int64 and np.array_equal(got, want)
