"""The reach hybrid's joint target plan: which drone takes which target, in which order (an expert rule).

The world assigns reach targets closest-first (:func:`hybridnav.world.assign_targets`): each drone
takes the nearest active target no other drone holds, and keeps it until it is taken.  Two kinds of
episode the oracle wins are lost to that rule alone, however well the drones fly
(``docs/design.md``, "reach plan"):

* **a far target left to the end**: both drones start on the near targets and the last one, in a
  far corner, is more than the cycles left away for either; a plan that sends one drone there
  early takes every target in time;
* **a target a drone cannot take**: moves of ``move_length`` cells keep each coordinate of a drone
  modulo ``move_length``, so a drone only ever stands on its own lattice.  A target whose security
  zone covers every cell of that lattice within the capture radius can never be taken by that
  drone, though another drone (another lattice) may take it; closest-first still gives it to the
  nearer one, which flies at it until the mission's cycles run out.

:func:`plan_targets` plans like the oracle's assignment (every split of the active targets among
the live drones and every visiting order, the latest capture first, then the total), but only from
what the drones know: their cells, the targets' cells and the map of forbidden cells they know
(``World.known``).  A leg's length is the obstacle-free count of moves that brings every axis
within the capture radius; a drone cannot take a target none of whose capture cells on its lattice
is free on the known map.  The obstacles' detours are left to whoever flies the plan (the learned
policy, the avoid rule).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from hybridnav.agents.oracle import Field, MoveGraph, capture_cells
from hybridnav.config import ScenarioConfig
from hybridnav.world import ACTION_DELTAS, ACTIVE, World

#: the plan's budget: above this many legs to add up (plans x live drones, :func:`plan_work`) the
#: world's closest-first assignment stands.  The search costs about 1 microsecond a leg in CPython,
#: so a plan takes at most ~20 ms; the paper's missions (2 drones, 4 targets: 120 plans, 240 legs)
#: are far inside it, the fleets (4-16 drones, 8-32 targets) outside until few targets are left
#: (4 drones and 4 targets: 3,360; 16 drones and 2 targets: 4,352; 16 and 3: 78,336, refused).
MAX_PLAN_WORK = 20_000


def leg_moves(cfg: ScenarioConfig, a: np.ndarray, b: np.ndarray) -> float:
    """Moves of ``move_length`` cells, one axis a move, that bring cell ``a`` within the capture
    radius of ``b`` on every axis, with no obstacle on the way."""
    r, L = cfg.capture_radius, cfg.move_length
    return float(sum(max(0, math.ceil((abs(int(x) - int(y)) - r) / L)) for x, y in zip(a, b, strict=True)))


def can_take(world: World, b: int, pos: np.ndarray, target: np.ndarray) -> bool:
    """Whether some cell within the capture radius of ``target``, on the lattice of a drone at
    ``pos`` (each coordinate congruent modulo ``move_length``; any cell in a scenario with wind, whose
    gusts move drones off their lattice), is free on the known map."""
    cfg = world.config
    r = cfg.capture_radius
    # The wind pushes a drone by single cells (gusts): it keeps no lattice then, every capture cell counts.
    L = 1 if cfg.wind_on else cfg.move_length
    axes = [[c for c in range(int(t) - r, int(t) + r + 1) if (c - int(p)) % L == 0] for t, p in zip(target, pos)]
    return any(not world.knows_forbidden(b, cell) for cell in itertools.product(*axes))


def plan_count(drones: int, targets: int) -> int:
    """How many (split, order) plans :func:`plan_targets` weighs."""
    if drones == 0 or targets == 0:
        return 0
    return math.factorial(targets) * math.comb(targets + drones - 1, drones - 1)


def plan_work(drones: int, targets: int) -> int:
    """The legs :func:`plan_targets` adds up (plans x drones), the quantity ``MAX_PLAN_WORK`` bounds."""
    return plan_count(drones, targets) * drones


def plan_applies(drones: int, targets: int) -> bool:
    """Whether a joint plan of this many live drones and active targets is within the budget."""
    return 0 < plan_work(drones, targets) <= MAX_PLAN_WORK


#: the last plan made, by what it was made from: every drone's controller asks for the same plan in
#: the same cycle (a pure function of the world), so a fleet pays for one search, not one per drone
_last: tuple[tuple[object, ...], dict[int, int] | None] | None = None


def human_held(world: World, b: int) -> np.ndarray:
    """(N,) bool: the live drones of world ``b`` a human flies, not the plan: sent to a waypoint (the
    supervisor's point, until it is reached or cleared) or pinned to a target (while it is active)."""
    return world.alive[b] & (world.waypoint_on[b] | world.pinned[b])


def plan_parties(world: World, b: int) -> tuple[list[int], list[int]]:
    """Who and what a joint plan of world ``b`` is for: the live drones no human flies (:func:`human_held`),
    and the active targets no live pinned drone holds.

    A pinned drone flies its own target, so that target is the human's, not the plan's (a pinned drone
    sent on a waypoint first goes back to it after).  A drone on a waypoint flies elsewhere: counted in
    the plan, it was given targets it did not fly to, which the others left, and when its waypoint ended
    the others kept the plan made from where it had been (the supervisor's reach2d-obstacles seed 11,
    drone 0 sent to (26, 25) at cycle 0: both drones then flew to target 1, and the mission ended with a
    target left).  Left out, the others share every target, the one the world assigned it included; when
    the waypoint is reached or cleared the parties change, so every drone plans again, with it."""
    alive = world.alive[b]
    pinned = alive & world.pinned[b]
    drones: list[int] = np.flatnonzero(alive & ~human_held(world, b)).tolist()
    active: list[int] = np.flatnonzero(world.t_state[b] == ACTIVE).tolist()
    if not pinned.any():
        return drones, active
    held = set(world.assigned[b][pinned].tolist())
    return drones, [j for j in active if j not in held]


def _plan_key(world: World, b: int) -> tuple[object, ...]:
    """Everything :func:`plan_targets` reads of world ``b``."""
    known = world.obstacles[b].tobytes() if world.known is world.forbidden else world.known[b].tobytes()
    return (world.config, world.pos[b].tobytes(), world.targets[b].tobytes(),
            world.t_state[b].tobytes(), world.alive[b].tobytes(), world.pinned[b].tobytes(),
            world.waypoint_on[b].tobytes(), world.assigned[b].tobytes(), known)


def plan_targets(world: World, b: int) -> dict[int, int] | None:
    """Each live drone's first target under the best joint plan (drone -> target index, -1: none
    for it), or None where the plan does not apply (no active target, too many plans, no target
    any drone can take): the world's assignment stands there.  Drones a human flies (on a waypoint, or
    pinned to a target: :func:`human_held`) are left out, and so are the pinned drones' targets
    (:func:`plan_parties`).

    Targets no live drone can take are left out of the plan; a drone is never planned onto a
    target it cannot take.  Ties go to the first plan in the order :func:`itertools.permutations`
    and the drones' order give, so every drone's controller computes the same plan from the same
    world, without talking (the last plan is kept: the other drones' controllers of the same cycle
    read it instead of searching again).  Over the budget (:func:`plan_applies`) there is no search.
    """
    global _last
    drones, active = plan_parties(world, b)
    if not plan_applies(len(drones), len(active)):
        return None
    key = _plan_key(world, b)
    if _last is None or _last[0] != key:
        _last = (key, _search(world, b, drones, active))
    plan = _last[1]
    return None if plan is None else dict(plan)


def _search(world: World, b: int, drones: list[int], active: list[int]) -> dict[int, int] | None:
    """:func:`plan_targets`'s search over every split and order."""
    cfg = world.config
    pos = world.pos[b]
    tgt = world.targets[b]
    able = {(n, j): can_take(world, b, pos[n], tgt[j]) for n in drones for j in active}
    targets = [j for j in active if any(able[n, j] for n in drones)]
    if not targets:
        return None
    start = {(n, j): leg_moves(cfg, pos[n], tgt[j]) if able[n, j] else math.inf for n in drones for j in targets}
    between = {(i, j): leg_moves(cfg, tgt[i], tgt[j]) for i in targets for j in targets if i != j}
    best: tuple[float, float] | None = None
    first: dict[int, int] = {}
    M = len(drones)
    for order in itertools.permutations(targets):
        for cuts in itertools.combinations_with_replacement(range(len(order) + 1), M - 1):
            bounds = (0, *cuts, len(order))
            finish = total = 0.0
            heads = {}
            for m, n in enumerate(drones):
                seq = order[bounds[m]:bounds[m + 1]]
                t = 0.0
                for k, j in enumerate(seq):
                    t += start[n, j] if k == 0 else (between[seq[k - 1], j] if able[n, j] else math.inf)
                heads[n] = seq[0] if seq else -1
                finish, total = max(finish, t), total + t
            if best is None or (finish, total) < best:
                best, first = (finish, total), heads
    if best is None or not math.isfinite(best[0]):
        return None
    return first


#: the last known map's move graph and its distance fields by goal cell, by what they were built from
_last_map: tuple[tuple[object, ...], MoveGraph, dict[tuple[int, ...], Field]] | None = None


class KnownMapDetour:
    """The stuck drone's way round, planned on the map of forbidden cells the drones know.

    The avoid rule of the paper goes round an obstacle on a circle at the drone's own altitude
    (:class:`~hybridnav.agents.rules.Avoider`).  In 3D a target under or over a ball, or in a
    pocket between balls, is not reached that way: the drone circles at its altitude until the
    mission's cycles run out (``docs/design.md``, "reach plan").  This rule instead takes the move
    that most shortens the breadth-first way to the goal over ``World.known`` (the forbidden map
    under full knowledge, the sensed cells under imperfect sensing), moves of ``move_length`` cells
    checked cell by cell as the world checks them, and says when the way left is straight: when it
    is no longer than the obstacle-free count :func:`leg_moves`, the policy can fly it again.

    Derived state only (the map the search runs on, its distances to each goal asked): a snapshot
    rebuilds it from the world.  The last map's search is shared by every drone's controller (a
    pure function of the known map): a fleet of 16 in 3D builds it once, not once per stuck drone.
    """

    def _field(self, world: World, b: int, goal: np.ndarray) -> tuple[MoveGraph, Field]:
        global _last_map
        cfg = world.config
        # Under full knowledge the known map is the forbidden map, fixed by the obstacles (and the crossing's
        # targets); a sensed map grows.
        known: tuple[bytes, ...]
        if world.known is world.forbidden:
            known = (world.obstacles[b].tobytes(), world.targets[b].tobytes(), world.t_state[b].tobytes())
        else:
            known = (world.known[b].tobytes(),)
        key = (cfg, *known)
        if _last_map is None or _last_map[0] != key:
            _last_map = (key, MoveGraph(world.known[b], cfg), {})
        _, graph, fields = _last_map
        cell = tuple(int(round(float(v))) for v in goal[: cfg.dims])
        f = fields.get(cell)
        if f is None:
            idx = graph.flat(capture_cells(cfg, np.asarray(cell)), world.pad)
            f = fields[cell] = Field(graph, idx[(idx >= 0) & (idx < graph.free.size)])
        return graph, f

    def moves_left(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> float:
        """Moves from ``pos`` to take ``goal`` on the known map (inf: no way there)."""
        g, f = self._field(world, b, goal)
        k = f.lookup_one(g.flat_one(pos, world.pad))
        return math.inf if k < 0 else float(k)

    def straight(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> bool:
        """Whether the known map adds nothing to the obstacle-free way from ``pos`` to ``goal``."""
        return self.moves_left(world, b, pos, goal) <= leg_moves(world.config, pos, goal)

    def move(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> tuple[int, float] | None:
        """(action, moves left after it) of the free move that most shortens the way to ``goal``
        (the first in action order on ties); None where the known map has no way there."""
        cfg = world.config
        g, f = self._field(world, b, goal)
        here = g.flat_one(pos, world.pad)
        r = cfg.capture_radius
        best: tuple[int, float] | None = None
        for a in range(cfg.n_actions):
            if not g.valid[a][here]:
                continue
            nxt = np.asarray(pos, dtype=np.int64) + cfg.move_length * ACTION_DELTAS[a, : cfg.dims]
            if np.abs(np.asarray(goal[: cfg.dims]) - nxt).max() <= r:
                return a, 0.0
            k = f.lookup_one(g.flat_one(nxt, world.pad))
            if k >= 0 and (best is None or k < best[1]):
                best = (a, float(k))
        return best
