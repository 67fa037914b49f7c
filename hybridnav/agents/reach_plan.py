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

from hybridnav.config import ScenarioConfig
from hybridnav.world import ACTIVE, World

#: above this many (split, order) plans the world's closest-first assignment stands (the paper's
#: missions have 2 drones and 4 targets: 120 plans)
MAX_PLANS = 50_000


def leg_moves(cfg: ScenarioConfig, a: np.ndarray, b: np.ndarray) -> float:
    """Moves of ``move_length`` cells, one axis a move, that bring cell ``a`` within the capture
    radius of ``b`` on every axis, with no obstacle on the way."""
    r, L = cfg.capture_radius, cfg.move_length
    return float(sum(max(0, math.ceil((abs(int(x) - int(y)) - r) / L)) for x, y in zip(a, b, strict=True)))


def can_take(world: World, b: int, pos: np.ndarray, target: np.ndarray) -> bool:
    """Whether some cell within the capture radius of ``target``, on the lattice of a drone at
    ``pos`` (each coordinate congruent modulo ``move_length``), is free on the known map."""
    cfg = world.config
    r, L = cfg.capture_radius, cfg.move_length
    axes = [[c for c in range(int(t) - r, int(t) + r + 1) if (c - int(p)) % L == 0] for t, p in zip(target, pos)]
    return any(not world.knows_forbidden(b, cell) for cell in itertools.product(*axes))


def plan_count(drones: int, targets: int) -> int:
    """How many (split, order) plans :func:`plan_targets` weighs."""
    if drones == 0 or targets == 0:
        return 0
    return math.factorial(targets) * math.comb(targets + drones - 1, drones - 1)


def plan_targets(world: World, b: int) -> dict[int, int] | None:
    """Each live drone's first target under the best joint plan (drone -> target index, -1: none
    for it), or None where the plan does not apply (no active target, too many plans, no target
    any drone can take): the world's assignment stands there.

    Targets no live drone can take are left out of the plan; a drone is never planned onto a
    target it cannot take.  Ties go to the first plan in the order :func:`itertools.permutations`
    and the drones' order give, so every drone's controller computes the same plan from the same
    world, without talking.
    """
    cfg = world.config
    drones = [int(n) for n in np.flatnonzero(world.alive[b])]
    active = [int(j) for j in np.flatnonzero(world.t_state[b] == ACTIVE)]
    if not drones or not active or plan_count(len(drones), len(active)) > MAX_PLANS:
        return None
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
