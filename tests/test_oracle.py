"""The oracle: exact move distances, the best assignment, interception of fleeing targets."""

import itertools
from collections import deque

import numpy as np
import pytest

from hybridnav.agents import make_controllers
from hybridnav.agents.oracle import Field, MoveGraph, OraclePlanner, capture_cells
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.mission import run_episode
from hybridnav.world import new_world, step
from hybridnav.world.generate import place


def _reference_moves(world, start, goal_cells):
    """Plain BFS over moves of move_length that cross only free cells."""
    cfg = world.config
    goals = {tuple(c) for c in goal_cells}
    free = world.free_mask(0)
    seen = {tuple(start): 0}
    queue = deque([tuple(start)])
    while queue:
        c = queue.popleft()
        if c in goals:
            return seen[c]
        for d in ((0, 1), (0, -1), (-1, 0), (1, 0)):
            path = [(c[0] + d[0] * s, c[1] + d[1] * s) for s in range(1, cfg.move_length + 1)]
            if all(0 <= p[0] < free.shape[0] and 0 <= p[1] < free.shape[1] and free[p] for p in path):
                n = path[-1]
                if n not in seen:
                    seen[n] = seen[c] + 1
                    queue.append(n)
    return None


def test_move_graph_agrees_with_the_world_and_a_plain_bfs():
    cfg = ScenarioConfig(width=60, height=50, margin=4, n_obstacles=3, obstacle_radius=5.0)
    w = new_world(cfg, 4)
    g = MoveGraph(w.forbidden[0], cfg)
    rng = np.random.default_rng(0)
    free = np.argwhere(w.free_mask(0))
    # Move validity is the world's own check.
    for cell in free[rng.choice(len(free), 60)]:
        for a in range(4):
            probe = w.copy()
            probe.pos[0, 0] = cell
            ev = step(probe, np.array([[a, 0]]))
            assert bool(g.valid[a][g.flat(cell, w.pad)[0]]) == (not ev.hit[0, 0])
    # Distances are shortest paths.
    target = free[rng.integers(len(free))]
    goal = capture_cells(cfg, target)
    dist = g.bfs(g.flat(goal, w.pad))
    for cell in free[rng.choice(len(free), 25)]:
        ref = _reference_moves(w, cell, [c for c in goal if w.free_mask(0)[tuple(c)]])
        got = int(dist[g.flat(cell, w.pad)[0]])
        assert got == (-1 if ref is None else ref)
    # The lazy field gives the same numbers as the full search.
    f = Field(g, g.flat(goal, w.pad))
    idx = g.flat(free[:200], w.pad)
    assert np.array_equal(f.lookup(idx), dist[idx])


def test_assignment_minimises_the_last_capture():
    # Nearest-first gives drone 0 the target between the drones (then the far left one, 48 moves in
    # all) and drone 1 the far right one; the best plan sends drone 0 left and drone 1 through the
    # middle target to the right: both are done after 41 moves.
    cfg = ScenarioConfig(n_targets=3, max_cycles=300)
    w = place(new_world(cfg, 0), drones=[[100, 100], [110, 100]], targets=[[108, 100], [20, 100], [188, 100]])
    assert w.assigned[0].tolist() == [0, 2]          # the world's nearest-first assignment
    assert OraclePlanner(cfg).plan(w, 0) == {0: 1, 1: 0}

    def moves(p, q):
        return sum(max(0, -(-(abs(int(a) - int(b)) - 1) // 2)) for a, b in zip(p, q))
    best = np.inf
    for order in itertools.permutations(range(3)):
        for cut in range(4):
            times = []
            for n, seq in ((0, order[:cut]), (1, order[cut:])):
                t, p = 0, w.pos[0, n]
                for j in seq:
                    t, p = t + moves(p, w.targets[0, j]), w.targets[0, j]
                times.append(t)
            best = min(best, max(times))
    assert best == 41
    r = run_episode(w, make_controllers(cfg, "oracle"))
    assert r.success and r.cycles <= best + 1


@pytest.mark.parametrize("scenario", ["reach2d", "reach2d-obstacles"])
def test_oracle_solves_reach_without_hits(scenario):
    cfg = load_scenario(scenario)
    results = [run_episode(new_world(cfg, s), make_controllers(cfg, "oracle")) for s in range(2_000_000, 2_000_006)]
    assert all(r.dead == 0 for r in results)
    if scenario == "reach2d":
        assert all(r.success for r in results)
    assert all(r.modes.keys() == {"oracle"} for r in results)


def test_oracle_walks_the_shortest_way_round_a_wall():
    cfg = ScenarioConfig(n_drones=1, n_targets=1, n_obstacles=3, obstacle_radius=7.0)
    w = place(new_world(cfg, 0), drones=[[100, 60]], targets=[[100, 150]], obstacles=[[88, 100], [100, 100],
                                                                                       [112, 100]])
    g = MoveGraph(w.forbidden[0], cfg)
    want = int(g.bfs(g.flat(capture_cells(cfg, w.targets[0, 0]), w.pad))[g.flat(w.pos[0, 0], w.pad)[0]])
    r = run_episode(w, make_controllers(cfg, "oracle"))
    assert r.success and r.cycles == want and r.dead == 0


def test_oracle_intercepts_a_fleeing_target():
    # The target flees down one cell every 4 cycles; the drone above it must dive and meet it.
    cfg = ScenarioConfig(n_drones=1, n_targets=1, target_motion="flee", flee_period=4)
    w = place(new_world(cfg, 0), drones=[[60, 150]], targets=[[140, 120]])
    planner = OraclePlanner(cfg)
    k = planner.moves_to(w, 0, w.pos[0, 0], 0, 0)
    r = run_episode(w, make_controllers(cfg, "oracle"))
    assert r.success and r.cycles == k
    # A target that escapes before any drone can get there is unreachable.
    w = place(new_world(cfg, 0), drones=[[20, 180]], targets=[[180, 14]])
    assert planner.moves_to(w, 0, w.pos[0, 0], 0, 0) == np.inf


def test_search_oracle_takes_hidden_targets_within_detection():
    cfg = load_scenario("search2d-obstacles-groups-2")
    r = run_episode(new_world(cfg, 2_000_001), make_controllers(cfg, "oracle"))
    assert r.dead == 0
    sweep = run_episode(new_world(cfg, 2_000_001), make_controllers(cfg, "sweep"))
    assert r.cycles <= sweep.cycles


@pytest.mark.parametrize("cfg", [
    ScenarioConfig(width=60, height=50, margin=4, n_obstacles=3, obstacle_radius=5.0),
    ScenarioConfig(dims=3, width=40, height=40, depth=12, margin=3, n_obstacles=4, obstacle_radius=4.0,
                   move_length=2)], ids=["2d", "3d"])
def test_compiled_rings_label_the_cells_the_numpy_rings_do(cfg):
    """Field.expand (the compiled ring) against Field.expand_numpy: after every ring the same cells
    carry the same distances, the frontier holds the same cells, and both end on the same ring."""
    w = new_world(cfg, 2)
    g = MoveGraph(w.forbidden[0], cfg)
    goal = g.flat(capture_cells(cfg, w.targets[0, 0]), w.pad)
    fast, ref = Field(g, goal), Field(g, goal)
    rings = 0
    while not ref.done:
        fast.expand()
        ref.expand_numpy()
        rings += 1
        assert np.array_equal(fast.dist, ref.dist) and fast.done == ref.done
        assert np.array_equal(np.sort(fast.frontier), np.sort(ref.frontier))
    assert fast.done and rings > 10 and (fast.dist > 0).sum() > 1000
