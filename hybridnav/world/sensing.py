"""Imperfect sensing (issue 22, item 2): the team's map of sensed obstacles, and targets found by chance.

The paper's drones know every obstacle from the start and find a search target for certain once
within ``detect_radius``.  With ``obstacle_knowledge = "sensed"`` an obstacle is known only once a
drone has sensed it: after every cycle, each live drone whose distance to an unsensed obstacle's
security zone is at most ``sensing_range`` cells (Euclidean, from the zone's edge) senses it with
chance ``sensing_prob`` (the weather), and for certain within ``sensing_sure_range`` cells (a close-range
sensor: with a range of one move no drone can fly into a zone it could not have known).  What one
drone senses the whole team knows (a shared map).
With ``target_detection = "falloff"`` a search target within ``detect_radius`` of a drone after its
move is found with chance ``1 - d / (detect_radius + 1)`` at Chebyshev distance ``d`` (certain on
the target's own cell, one in ``detect_radius + 1`` at the rim).

:class:`TeamMap` holds, per world of a batch, which obstacles are sensed, the padded map the drones
know (``known``: the margins and the sensed obstacles' zones, shaped like ``World.forbidden``) and
its own RNG, seeded from the world's generator without drawing from it, so that a scenario with
sensing plays the same obstacles, drones and targets as the same scenario without it.  The world
moves by the true forbidden map (a flight into an unsensed zone is a hit); the observation and the
rules read ``World.known``.  All of it goes into the world's snapshot.

Only numpy and the world's own modules are imported (the world layer's rule).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

if TYPE_CHECKING:  # state.py imports this module lazily; only the type is needed here
    from hybridnav.world.state import World

#: mixed into the sensing RNG's seed so that its stream differs from the world's own
SENSING_STREAM = 0x5E45


def sensing_on(cfg: ScenarioConfig) -> bool:
    """Whether a scenario senses imperfectly (any sensing field away from its full-knowledge value)."""
    return cfg.obstacle_knowledge == "sensed" or (cfg.task == "search" and cfg.target_detection == "falloff")


def _seeded(rng: np.random.Generator) -> np.random.Generator:
    """A generator seeded from ``rng``'s current state (read, not drawn from: the world's stream is untouched)."""
    state = rng.bit_generator.state["state"]
    return np.random.default_rng(np.random.SeedSequence([int(state["state"]), int(state["inc"]), SENSING_STREAM]))


class TeamMap:
    """What the drones of each world have sensed (see the module docstring).

    ``sensed`` (B, O) bool: the obstacles the team knows; ``known``: the padded forbidden map they
    know, updated in place (the compiled kernels hold views of it); ``rngs``: one generator per world.
    """

    def __init__(self, world: "World") -> None:
        cfg = world.config
        self.config = cfg
        self.obstacles_sensed = cfg.obstacle_knowledge == "sensed"
        self.chance_targets = cfg.task == "search" and cfg.target_detection == "falloff"
        self.sensed = np.zeros((world.batch, cfg.n_obstacles), dtype=bool)
        self.rngs = [_seeded(r) for r in world.rngs]
        # Under full obstacle knowledge the drones know the true map: the same array, not a copy.
        self.known = np.ones_like(world.forbidden) if self.obstacles_sensed else world.forbidden
        if self.obstacles_sensed:
            for b in range(world.batch):
                self.rebuild(world, b)

    # ----- the map -------------------------------------------------------------------------------
    def rebuild(self, world: "World", b: int) -> None:
        """Recompute world b's known map from its sensed obstacles (the margins are always known)."""
        if not self.obstacles_sensed:
            return
        from hybridnav.world.state import forbidden_map  # here: state imports this module

        self.known[b] = forbidden_map(self.config, world.obstacles[b][self.sensed[b]], world.pad)

    def start(self, world: "World", b: int) -> None:
        """A new episode in world b: nothing sensed, the RNG reseeded from the world's, then a first look."""
        self.sensed[b] = False
        self.rngs[b] = _seeded(world.rngs[b])
        self.rebuild(world, b)
        self.sense(world, np.arange(world.batch) == b)

    def sense(self, world: "World", active: np.ndarray | None = None) -> None:
        """After a cycle: every live drone of the worlds ``active`` (default: all) looks for obstacles."""
        cfg = self.config
        if not self.obstacles_sensed or not cfg.n_obstacles:
            return
        reach = cfg.obstacle_radius + cfg.sensing_range
        certain = cfg.obstacle_radius + cfg.sensing_sure_range
        for b in range(world.batch):
            if active is not None and not active[b]:
                continue
            unsensed = ~self.sensed[b]
            if not unsensed.any():
                continue
            rel = world.pos[b][:, None, :] - world.obstacles[b][None, :, :]          # (N, O, D)
            d2 = (rel * rel).sum(axis=-1)
            near = d2 <= reach * reach
            cand = near & world.alive[b][:, None] & unsensed[None, :]               # (N, O)
            if not cand.any():
                continue
            # Within the certain range a zone is sensed whatever the draw says; the draws are still made for
            # every pair in range, so the RNG stream (and every other pair's outcome) is the one without it.
            sure = cand & (d2 <= certain * certain) if cfg.sensing_sure_range else None
            if cfg.sensing_prob < 1.0:
                # One draw per (drone, obstacle) pair in range, in drone-major order.
                cand[cand] = self.rngs[b].random(int(cand.sum())) < cfg.sensing_prob
            if sure is not None:
                cand |= sure
            new = cand.any(axis=0)
            if new.any():
                self.sensed[b] |= new
                self.rebuild(world, b)

    # ----- search targets ------------------------------------------------------------------------
    def detect(self, rel: np.ndarray, near: np.ndarray) -> np.ndarray:
        """Of the targets ``near`` (B, T) a drone's move brought within ``detect_radius`` (``rel`` (B, T, D):
        target - drone), those it finds this time (one draw per such target)."""
        if not self.chance_targets or not near.any():
            return near
        d = np.abs(rel).max(axis=-1)
        chance = 1.0 - d / (self.config.detect_radius + 1.0)
        out = near.copy()
        for b in np.flatnonzero(near.any(axis=1)):
            idx = np.flatnonzero(near[b])
            out[b, idx] = self.rngs[b].random(len(idx)) < chance[b, idx]
        return out

    # ----- snapshots -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"sensed": self.sensed.tolist(), "rngs": [r.bit_generator.state for r in self.rngs]}

    def load(self, data: Any, world: "World") -> None:
        """Take the state :meth:`to_dict` wrote (a snapshot's ``sensing`` entry); refuses anything malformed."""
        if not isinstance(data, dict):
            raise HybridnavError("world snapshot of a sensing scenario lacks its 'sensing' table "
                                 "(sensed obstacles and sensing RNG states)")
        B, O = self.sensed.shape
        try:
            sensed = np.asarray(data.get("sensed"), dtype=object)
        except (TypeError, ValueError):
            sensed = np.zeros(0, dtype=object)
        if sensed.size == 0 and B >= 1 and O == 0:
            sensed = sensed.reshape(B, 0)
        if sensed.shape != (B, O) or not all(isinstance(v, bool) for v in sensed.ravel()):
            raise HybridnavError(f"world snapshot 'sensing.sensed' must be {B} lists of {O} true/false values")
        from hybridnav.world.state import rngs_from_states  # here: state imports this module

        rngs = rngs_from_states(data.get("rngs"), B, "world snapshot 'sensing.rngs'")
        self.sensed[...] = sensed.astype(bool)
        self.rngs = rngs
        for b in range(B):
            self.rebuild(world, b)
