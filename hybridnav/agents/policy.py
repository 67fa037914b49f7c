"""Non-learned policies that fill the ``learned`` slot before (or beside) a trained network."""

from __future__ import annotations

import numpy as np

from hybridnav.world import ACTION_DELTAS


class GreedyPolicy:
    """Greedy ascent on the observation: the move whose landing cell reads highest.

    A move is ruled out when any cell along it reads -1 (forbidden), exactly the check the world
    makes.  Probabilities are a sharp softmax over the landing values (ties keep action order),
    so ``argmax`` is the greedy move.  This is the hand-written baseline every learned row is
    compared with.
    """

    def __init__(self, n_actions: int, move_length: int, obs_size: int = 20, sharpness: float = 200.0,
                 level_step: int | None = None):
        if n_actions not in (4, 6):
            raise ValueError(f"n_actions must be 4 or 6, got {n_actions}")
        self.n_actions = n_actions
        self.move_length = move_length
        self.obs_size = obs_size
        self.sharpness = sharpness
        #: 3D: altitude between observed levels (the scenario's ``level_step``; move_length in the paper's view)
        self.level_step = level_step or move_length

    def values(self, obs: np.ndarray) -> np.ndarray:
        """(M, A) landing value per action, -inf where the move crosses a forbidden cell."""
        obs = np.asarray(obs, dtype=np.float64)
        M = obs.shape[0]
        # The altitude levels: in 2D the map is channel 0 alone (any further planes, e.g. the target's
        # offset, are not cells); in 3D every channel is a level.
        C = 1 if self.n_actions == 4 else obs.shape[1]
        h = self.obs_size // 2
        mid = C // 2
        out = np.full((M, self.n_actions), -np.inf)
        for a in range(self.n_actions):
            dx, dy, dz = ACTION_DELTAS[a]
            ok = np.ones(M, dtype=bool)
            val = np.zeros(M)
            for s in range(1, self.move_length + 1):
                if dz:
                    # Only the altitudes on an observed level are checked: in the paper's view
                    # (level_step = move_length) that is the landing level alone.
                    if s % self.level_step:
                        continue
                    c = mid + dz * (s // self.level_step)
                    if c < 0 or c >= C:
                        ok[:] = False
                        break
                    v = obs[:, c, h, h]
                else:
                    v = obs[:, mid, h + dx * s, h + dy * s]
                ok &= v > -1.0
                val = v
            out[ok, a] = val[ok]
        return out

    def probs(self, obs: np.ndarray) -> np.ndarray:
        v = self.values(obs)
        finite = np.isfinite(v)
        safe = np.where(finite, v, 0.0)
        logits = np.where(finite, safe * self.sharpness, -1e9)
        # Tie-break in action order with a tiny decreasing bonus.
        logits = logits - 1e-6 * np.arange(self.n_actions)
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)
