"""The oracle (ours, not the paper's): full-map planning, the upper bound every navigator is measured by.

It reads what no drone may know — the whole forbidden map (every security zone, grown by the
world into forbidden cells), the true target positions and the targets' flight rule — and plans:

* **distances**: exact shortest paths in moves.  With obstacles, a breadth-first search over the
  move graph (moves of ``move_length`` cells, checked cell by cell exactly as the world does; the
  graph is undirected, so one search from a target's capture cells gives every cell's distance to
  it).  Without obstacles the free area is a box and the distance has a closed form, which also
  covers targets fleeing toward y = 0 (the earliest interception, solved per target);
* **assignment**: brute force over every split of the active targets among the live drones and
  every visiting order (120 plans for 2 drones and 4 targets), minimising the time the last
  target is taken (the mission's limit is on cycles), then the total; more than
  :data:`MAX_BRUTE_FORCE` plans falls back to nearest-first;
* **moves**: each drone takes the move that most shortens the way to its first target.

Reach targets are taken within ``capture_radius``; in search the oracle knows where the hidden
targets are and takes them within ``detect_radius`` (its search row is therefore the ceiling of
success and the floor of cycles; the full sweep is the separate ``sweep`` baseline).  It replans
every cycle from the world alone, so it has no memory: a snapshot continues it exactly.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numba as nb
import numpy as np

from hybridnav.agents.base import Decision
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_DELTAS, ACTIVE, World

#: above this many (split, order) plans the assignment is nearest-first instead of exhaustive
MAX_BRUTE_FORCE = 50_000
INF = math.inf


class MoveGraph:
    """The moves of one world as a graph over the padded forbidden map's flat cell indices.

    ``valid[a]`` (flat bool, one per cell) says the move ``a`` from that cell crosses no forbidden
    cell; a move's reverse checks the same cells, so the graph is undirected.
    """

    def __init__(self, forbidden: np.ndarray, cfg: ScenarioConfig) -> None:
        self.shape = forbidden.shape
        self.free = ~forbidden.reshape(-1)
        strides = np.array([int(np.prod(self.shape[i + 1:])) for i in range(len(self.shape))], dtype=np.int64)
        self.strides = strides
        self._strides = tuple(int(v) for v in strides)
        self.L = cfg.move_length
        self.offsets = np.array([int(ACTION_DELTAS[a, : cfg.dims] @ strides) for a in range(cfg.n_actions)])
        n = self.free.size
        self._scratch = np.zeros(n, dtype=np.int64)
        #: (A, cells) the moves' validity, one row per action (``valid[a]`` is a row: a view)
        self.valid_rows = np.zeros((len(self.offsets), n), dtype=bool)
        #: the flat index change of each action's move
        self.steps = self.offsets.astype(np.int64) * self.L
        for k, off in enumerate(self.offsets):
            v = self.valid_rows[k]
            v[:] = self.free
            for s in range(1, self.L + 1):
                shift = int(off) * s
                # Cells whose move would leave the array are all forbidden padding: mark them invalid.
                moved = np.zeros(n, dtype=bool)
                if shift > 0:
                    moved[:-shift] = self.free[shift:]
                else:
                    moved[-shift:] = self.free[:shift]
                v &= moved
        self.valid = list(self.valid_rows)

    def flat(self, cells: np.ndarray, pad: Sequence[int]) -> np.ndarray:
        """Flat indices of unpadded cells (K, D)."""
        return (np.asarray(cells, dtype=np.int64).reshape(-1, len(self.shape)) + np.asarray(pad)) @ self.strides

    def flat_one(self, cell: np.ndarray, pad: Sequence[int]) -> int:
        """:meth:`flat` of one cell, in plain integers (asked for every move weighed, every cycle)."""
        c = cell.tolist() if isinstance(cell, np.ndarray) else list(cell)
        if len(c) != len(self._strides):
            raise ValueError(f"a cell of {len(c)} coordinates in a {len(self._strides)}-dimensional map")
        i = 0
        for x, p, st in zip(c, pad, self._strides):
            i += (int(x) + int(p)) * st
        return i

    def bfs(self, sources: np.ndarray) -> np.ndarray:
        """Moves from every cell to the nearest source (flat int32 array; -1 where unreachable)."""
        f = Field(self, sources)
        while not f.done:
            f.expand()
        return f.dist


class Field:
    """Moves to a goal set (flat cell indices), by a breadth-first search expanded only as far as asked.

    A drone following the field only visits cells nearer the goal than where it is, so the
    search never needs to go further than the farthest cell looked up (plus one move).
    """

    def __init__(self, graph: MoveGraph, sources: np.ndarray) -> None:
        self.graph = graph
        self.dist = np.full(graph.free.size, -1, dtype=np.int32)
        src = np.unique(sources[graph.free[sources]])  # a handful of cells: sorting is cheap here
        self.dist[src] = 0
        self.frontier = src
        self.d = 0
        self.done = src.size == 0

    def expand(self) -> None:
        """Label the next ring of cells (compiled: in numpy the rings were most of a 3D oracle's time)."""
        g = self.graph
        self.d += 1
        n = _expand_ring(self.frontier, g.valid_rows, g.steps, self.dist, self.d, g._scratch)
        self.frontier = g._scratch[:n].copy()
        self.done = n == 0

    def expand_numpy(self) -> None:
        """:meth:`expand` in numpy (the reference: the same cells get the same distances, in another order)."""
        g = self.graph
        self.d += 1
        nxt = [self.frontier[g.valid[a][self.frontier]] + int(off) * g.L for a, off in enumerate(g.offsets)]
        cand = np.concatenate(nxt)
        cand = cand[self.dist[cand] < 0]
        # Drop repeats without sorting: each cell keeps the last slot that wrote it.
        slot = np.arange(cand.size)
        g._scratch[cand] = slot
        cand = cand[g._scratch[cand] == slot]
        self.dist[cand] = self.d
        self.frontier = cand
        self.done = cand.size == 0

    def lookup(self, idx: np.ndarray) -> np.ndarray:
        """Moves from each flat cell (-1: forbidden or unreachable)."""
        idx = np.asarray(idx, dtype=np.int64)
        free = idx[self.graph.free[idx]]
        while not self.done and (self.dist[free] < 0).any():
            self.expand()
        return self.dist[idx]

    def lookup_one(self, i: int) -> int:
        """:meth:`lookup` of one flat cell (expanded just as far), without numpy's per-call cost."""
        if self.graph.free[i]:
            while not self.done and self.dist[i] < 0:
                self.expand()
        return int(self.dist[i])


@nb.njit(cache=True)
def _expand_ring(frontier: np.ndarray, valid: np.ndarray, steps: np.ndarray, dist: np.ndarray, d: int,
                 out: np.ndarray) -> int:
    """The kernel of :meth:`Field.expand`: every cell one valid move from the frontier and not yet
    labelled gets distance ``d`` and goes to ``out``; returns how many did."""
    n = 0
    for a in range(valid.shape[0]):
        va = valid[a]
        s = steps[a]
        for k in range(frontier.size):
            c = frontier[k]
            if va[c]:
                m = c + s
                if dist[m] < 0:
                    dist[m] = d
                    out[n] = m
                    n += 1
    return n


def capture_cells(cfg: ScenarioConfig, target: np.ndarray) -> np.ndarray:
    """(K, D) cells from which a drone takes ``target``: within the capture (reach) or detect (search) radius."""
    r = cfg.detect_radius if cfg.task == "search" else cfg.capture_radius
    offs = np.array(list(itertools.product(range(-r, r + 1), repeat=cfg.dims)), dtype=np.int64)
    return np.asarray(target, dtype=np.int64)[None, :] + offs


class OraclePlanner:
    """Shared by the drones of one mission: plans them all from the world, once per cycle."""

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        self._graph_key: tuple[Any, ...] | None = None
        self._graph: MoveGraph | None = None
        self._fields: dict[tuple[int, ...], Field] = {}
        self._between: dict[tuple[tuple[int, ...], tuple[int, ...]], float] = {}
        self._plan_key: tuple[Any, ...] | None = None
        self._first: dict[int, int] = {}

    # -- distances ----------------------------------------------------------------------------
    def _prepare(self, world: World, b: int) -> None:
        # The forbidden map derives from the scenario and the obstacles alone (rebuild_forbidden).
        key = (id(world), b, world.obstacles[b].tobytes())
        if key != self._graph_key:
            self._graph_key = key
            self._graph = MoveGraph(world.forbidden[b], world.config)
            self._fields = {}
            self._between = {}

    def _field(self, world: World, target: np.ndarray) -> Field:
        """Moves to take ``target`` from every cell; cached per target cell."""
        k = tuple(np.asarray(target, dtype=np.int64).tolist())
        f = self._fields.get(k)
        if f is None:
            assert self._graph is not None
            cells = capture_cells(self.config, target)
            idx = self._graph.flat(cells, world.pad)
            idx = idx[(idx >= 0) & (idx < self._graph.free.size)]
            f = Field(self._graph, idx)
            self._fields[k] = f
        return f

    def _moves_between(self, world: World, here: np.ndarray, j: int, target: np.ndarray) -> float:
        """Fewest moves from any capture cell of ``here`` to take target j (static, with obstacles)."""
        key = (tuple(int(v) for v in here), tuple(int(v) for v in target))
        got = self._between.get(key)
        if got is None:
            f = self._field(world, target)
            assert self._graph is not None
            idx = self._graph.flat(capture_cells(self.config, here), world.pad)
            idx = idx[(idx >= 0) & (idx < f.dist.size)]
            vals = f.lookup(idx)
            vals = vals[vals >= 0]
            got = float(vals.min()) if vals.size else INF
            self._between[key] = got
        return got

    def _analytic(self) -> bool:
        """No obstacles: the free area is a box, and distances have a closed form."""
        return self.config.n_obstacles == 0

    def moves_to(self, world: World, b: int, pos: np.ndarray, j: int, cycle: int) -> float:
        """Moves for a drone at ``pos`` (making its next move in cycle ``cycle``) to take target j."""
        cfg = self.config
        target = world.targets[b, j]
        if not self._analytic():
            f = self._field(world, target)
            assert self._graph is not None
            v = f.lookup_one(self._graph.flat_one(pos, world.pad))
            return INF if v < 0 else float(v)
        r = cfg.detect_radius if cfg.task == "search" else cfg.capture_radius
        L = cfg.move_length
        fleeing = cfg.target_motion == "flee" and bool(world.fleeing[b])
        rel = np.abs(np.asarray(target, dtype=np.int64) - np.asarray(pos, dtype=np.int64))
        fixed = sum(_axis_moves(int(rel[i]), r, L) for i in range(cfg.dims) if i != 1)
        if not fleeing:
            return float(fixed + _axis_moves(int(rel[1]), r, L))
        P = cfg.flee_period
        now = int(world.cycle[b])
        ty0, py = int(target[1]), int(pos[1])

        def ty(k: int) -> int:
            # The target's y when the drone makes its k-th move (in cycle cycle + k - 1), before it flees.
            return ty0 - ((cycle + k - 1) // P - now // P)

        def ok(k: int) -> bool:
            return ty(k) >= cfg.margin and fixed + _axis_moves(abs(ty(k) - py), r, L) <= k

        # k - (moves needed at k) never decreases (the target moves at most a cell a cycle): the
        # earliest feasible k is found by doubling then bisection; the target must not have escaped.
        def feasible(k: int) -> bool:
            return fixed + _axis_moves(abs(ty(k) - py), r, L) <= k

        limit = 4 * (cfg.width + cfg.height + cfg.max_cycles)
        hi = 1
        while not feasible(hi):
            hi *= 2
            if hi > limit:
                return INF
        lo = hi // 2
        while lo + 1 < hi:
            mid = (lo + hi) // 2
            if feasible(mid):
                hi = mid
            else:
                lo = mid
        # hi is feasible and lo is not (or 0): hi is the earliest interception.
        return INF if ty(hi) < cfg.margin else float(hi)

    def _where_taken(self, world: World, b: int, pos: np.ndarray, j: int, cycle: int, k: float) -> np.ndarray:
        """Where the drone is (about) when it takes target j: the target's cell at that time."""
        cfg = self.config
        t = np.array(world.targets[b, j], dtype=np.int64)
        if cfg.target_motion == "flee" and bool(world.fleeing[b]) and math.isfinite(k):
            P = cfg.flee_period
            now = int(world.cycle[b])
            t[1] -= (cycle + int(k) - 1) // P - now // P
        return t

    # -- assignment ---------------------------------------------------------------------------
    def plan(self, world: World, b: int) -> dict[int, int]:
        """First target of every live drone under the best plan (drone -> target index, -1: none)."""
        key = (id(world), b, int(world.cycle[b]), world.pos[b].tobytes(), world.targets[b].tobytes(),
               world.t_state[b].tobytes(), world.alive[b].tobytes())
        if key == self._plan_key:
            return self._first
        self._prepare(world, b)
        live = {tuple(int(v) for v in world.targets[b, j]) for j in np.flatnonzero(world.t_state[b] == ACTIVE)}
        self._fields = {k: f for k, f in self._fields.items() if k in live}
        drones = [int(n) for n in np.flatnonzero(world.alive[b])]
        targets = [int(j) for j in np.flatnonzero(world.t_state[b] == ACTIVE)]
        now = int(world.cycle[b])
        first: dict[int, int] = {n: -1 for n in range(world.n_drones)}
        if drones and targets:
            n_plans = math.factorial(len(targets)) * math.comb(len(targets) + len(drones) - 1, len(drones) - 1)
            if n_plans <= MAX_BRUTE_FORCE:
                first.update(self._brute_force(world, b, drones, targets, now))
            else:
                first.update(self._nearest_first(world, b, drones, targets, now))
        self._plan_key, self._first = key, first
        return first

    def _leg(self, world: World, b: int, memo: dict[Any, tuple[float, np.ndarray]], start: Any,
             pos: np.ndarray, j: int, cycle: int) -> tuple[float, np.ndarray]:
        """(moves, where taken) for the leg from ``start`` (a drone, or the target taken before) to j."""
        fleeing = self.config.target_motion == "flee" and bool(world.fleeing[b])
        key = (start, j, cycle if fleeing else 0)
        got = memo.get(key)
        if got is None:
            if start[0] == "target" and not self._analytic():
                # After taking a target the drone is on one of its capture cells (the target's own
                # cell may lie in a zone): the best of them.
                k = self._moves_between(world, pos, j, world.targets[b, j])
            else:
                k = self.moves_to(world, b, pos, j, cycle)
            got = (k, self._where_taken(world, b, pos, j, cycle, k))
            memo[key] = got
        return got

    def _brute_force(self, world: World, b: int, drones: list[int], targets: list[int], now: int
                     ) -> dict[int, int]:
        if not (self.config.target_motion == "flee" and bool(world.fleeing[b])):
            return self._brute_force_static(world, b, drones, targets, now)
        memo: dict[Any, tuple[float, np.ndarray]] = {}
        best: tuple[float, float] = (INF, INF)
        best_first: dict[int, int] = {}
        N = len(drones)
        for order in itertools.permutations(targets):
            # Cut the order into N consecutive (possibly empty) sequences, one per drone.
            for cuts in itertools.combinations_with_replacement(range(len(order) + 1), N - 1):
                bounds = (0, *cuts, len(order))
                finish, total = 0.0, 0.0
                firsts = {}
                for i, n in enumerate(drones):
                    seq = order[bounds[i]:bounds[i + 1]]
                    t, pos, start = 0.0, world.pos[b, n], ("drone", n)
                    for j in seq:
                        k, pos = self._leg(world, b, memo, start, pos, j, now + int(t))
                        t += k
                        if not math.isfinite(t):
                            break
                        start = ("target", j)
                    firsts[n] = seq[0] if seq else -1
                    finish, total = max(finish, t), total + t
                    if finish > best[0]:
                        break
                cost = (finish, total)
                if cost < best:
                    best, best_first = cost, firsts
        if not best_first:
            return self._nearest_first(world, b, drones, targets, now)
        return best_first

    def _brute_force_static(self, world: World, b: int, drones: list[int], targets: list[int], now: int
                            ) -> dict[int, int]:
        """The same search as the fleeing case's, as array arithmetic: static legs do not depend on time."""
        M, K = len(drones), len(targets)
        seqs = _plan_sequences(M, K)                                   # (P, M, K) local target indices
        memo: dict[Any, tuple[float, np.ndarray]] = {}
        from_drone = np.array([[self._leg(world, b, memo, ("drone", n), world.pos[b, n], j, now)[0]
                                for j in targets] for n in drones])    # (M, K)
        between = np.full((K, K), INF)
        for i, ti in enumerate(targets):
            for k, tk in enumerate(targets):
                if i != k:
                    between[i, k] = self._leg(world, b, memo, ("target", ti), world.targets[b, ti], tk, now)[0]
        valid = seqs >= 0
        s = np.where(valid, seqs, 0)
        legs = np.zeros(seqs.shape)
        legs[:, :, 0] = from_drone[np.arange(M)[None, :], s[:, :, 0]]
        legs[:, :, 1:] = between[s[:, :, :-1], s[:, :, 1:]]
        legs = np.where(valid, legs, 0.0)
        per_drone = legs.sum(axis=2)                                   # (P, M)
        finish, total = per_drone.max(axis=1), per_drone.sum(axis=1)
        if not np.isfinite(finish).any():
            return self._nearest_first(world, b, drones, targets, now)
        # Lexicographic (finish, total); the first plan in enumeration order wins ties.
        p = int(np.lexsort((np.arange(len(finish)), total, finish))[0])
        return {n: (targets[int(seqs[p, m, 0])] if seqs[p, m, 0] >= 0 else -1) for m, n in enumerate(drones)}

    def _nearest_first(self, world: World, b: int, drones: list[int], targets: list[int], now: int
                       ) -> dict[int, int]:
        left = list(targets)
        out = {}
        graph = self._graph if not self._analytic() else None
        for n in drones:
            if not left:
                out[n] = -1
                continue
            if graph is not None:
                # moves_to's field lookups, the drone's cell found once for all its targets
                here = graph.flat_one(world.pos[b, n], world.pad)
                ks = [INF if (v := self._field(world, world.targets[b, j]).lookup_one(here)) < 0 else float(v)
                      for j in left]
            else:
                ks = [self.moves_to(world, b, world.pos[b, n], j, now) for j in left]
            j = left[int(np.argmin(ks))]
            out[n] = j
            if len(left) > len(drones) - 1:
                left.remove(j)
        return out

    # -- moves --------------------------------------------------------------------------------
    def action(self, world: World, b: int, drone: int) -> tuple[int, int, float]:
        """(action, target index or -1, moves left to it) for one drone this cycle."""
        cfg = self.config
        j = self.plan(world, b).get(drone, -1)
        pos = world.pos[b, drone]
        assert self._graph is not None
        pflat = self._graph.flat_one(pos, world.pad)
        valid = [a for a in range(cfg.n_actions) if self._graph.valid[a][pflat]]
        if not valid:
            return 0, j, INF
        if j < 0:
            # Nothing left to take (or nothing reachable): any safe move.
            return valid[0], j, INF
        now = int(world.cycle[b])
        best_a, best_k = valid[0], INF
        r = cfg.detect_radius if cfg.task == "search" else cfg.capture_radius
        taken_at = self._where_taken(world, b, pos, j, now, 1.0)
        for a in valid:
            nxt = pos + cfg.move_length * ACTION_DELTAS[a, : cfg.dims]
            # A move that lands within reach takes the target now.
            if np.abs(taken_at - nxt).max() <= r:
                return a, j, 1.0
            k = self.moves_to(world, b, nxt, j, now + 1)
            if k < best_k:
                best_a, best_k = a, k
        return best_a, j, best_k + 1


    def move_costs(self, world: World, b: int, drone: int, j: int) -> np.ndarray:
        """(A,) moves the drone would still need to take target j after each action now: 0 where the
        move takes it, inf where the move crosses a forbidden cell or j cannot be reached from where
        it lands.  The actions of least cost are the optimal ones (the imitation's soft labels)."""
        cfg = self.config
        self._prepare(world, b)
        assert self._graph is not None
        pos = world.pos[b, drone]
        pflat = int(self._graph.flat(pos, world.pad)[0])
        now = int(world.cycle[b])
        r = cfg.detect_radius if cfg.task == "search" else cfg.capture_radius
        taken_at = self._where_taken(world, b, pos, j, now, 1.0)
        out = np.full(cfg.n_actions, INF)
        for a in range(cfg.n_actions):
            if not self._graph.valid[a][pflat]:
                continue
            nxt = pos + cfg.move_length * ACTION_DELTAS[a, : cfg.dims]
            out[a] = 0.0 if np.abs(taken_at - nxt).max() <= r else self.moves_to(world, b, nxt, j, now + 1)
        return out


_SEQUENCES: dict[tuple[int, int], np.ndarray] = {}


def _plan_sequences(M: int, K: int) -> np.ndarray:
    """(P, M, K) every split of K targets into M ordered sequences (-1 padded), in the search order."""
    got = _SEQUENCES.get((M, K))
    if got is None:
        plans = []
        for order in itertools.permutations(range(K)):
            for cuts in itertools.combinations_with_replacement(range(K + 1), M - 1):
                bounds = (0, *cuts, K)
                row = np.full((M, K), -1, dtype=np.int64)
                for m in range(M):
                    seq = order[bounds[m]:bounds[m + 1]]
                    row[m, : len(seq)] = seq
                plans.append(row)
        got = _SEQUENCES[(M, K)] = np.stack(plans)
    return got


def _axis_moves(gap: int, r: int, L: int) -> int:
    """Moves of L cells along one axis to bring a gap of ``gap`` cells within ``r``."""
    return max(0, math.ceil((gap - r) / L))


class OracleController:
    """One drone's oracle: its share of the shared :class:`OraclePlanner`'s plan (mode ``oracle``)."""

    kind = "oracle"

    def __init__(self, planner: OraclePlanner) -> None:
        self.planner = planner

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        a, j, k = self.planner.action(world, b, drone)
        if j < 0:
            return Decision(a, "oracle", None, "oracle: no reachable target left, safe move")
        tgt = tuple(float(v) for v in world.targets[b, j])
        left = "unreachable" if not math.isfinite(k) else f"{int(k)} moves"
        return Decision(a, "oracle", tgt, f"oracle: target {j}, {left} by the full-map plan")

    def reset(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        # The plan is recomputed from the world every cycle: there is nothing to remember.
        return {"kind": self.kind}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not isinstance(state, dict) or state.get("kind") != self.kind:
            raise HybridnavError("controller state is not an oracle controller's state")


def make_oracle_controllers(config: ScenarioConfig) -> list[OracleController]:
    """One oracle controller per drone, sharing one planner (the plan is joint)."""
    planner = OraclePlanner(config)
    return [OracleController(planner) for _ in range(config.n_drones)]
