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
        self._cell_cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def values(self, obs: np.ndarray) -> np.ndarray:
        """(M, A) landing value per action, -inf where the move crosses a forbidden cell."""
        obs = np.asarray(obs)
        # The altitude levels: in 2D the map is channel 0 alone (any further planes, e.g. the target's
        # offset, are not cells); in 3D every channel is a level.
        C = 1 if self.n_actions == 4 else obs.shape[1]
        cells, empty, blocked = self._cells(C)
        # Every checked cell of every action in one gather (action by action it was most of the
        # policy's cost in a search): (M, A, K), each action's cells in step order, its landing last.
        v = obs[:, cells[0], cells[1], cells[2]]
        ok = ((v > -1.0).all(axis=2) | empty) & ~blocked
        landing = np.where(empty, 0.0, v[:, :, -1].astype(np.float64))
        return np.where(ok, landing, -np.inf)

    def _cells(self, C: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which observation cells each action's move is checked on, for a map of C levels (kept per C).

        Returns ``cells`` (3, A, K): (channel, row, column) of each action's checked cells in step
        order, the landing cell repeated to fill K (a repeat changes neither test); ``empty`` (A,) an
        action with no cell checked (its value is 0); ``blocked`` (A,) a move off the observed levels.
        """
        cached = self._cell_cache.get(C)
        if cached is not None:
            return cached
        h = self.obs_size // 2
        mid = C // 2
        per_action: list[list[tuple[int, int, int]]] = []
        blocked = []
        for a in range(self.n_actions):
            dx, dy, dz = (int(d) for d in ACTION_DELTAS[a])
            checked: list[tuple[int, int, int]] = []
            off = False
            for s in range(1, self.move_length + 1):
                if dz:
                    # Only the altitudes on an observed level are checked: in the paper's view
                    # (level_step = move_length) that is the landing level alone.
                    if s % self.level_step:
                        continue
                    c = mid + dz * (s // self.level_step)
                    if c < 0 or c >= C:
                        off = True
                        break
                    checked.append((c, h, h))
                else:
                    checked.append((mid, h + dx * s, h + dy * s))
            per_action.append(checked)
            blocked.append(off)
        K = max(1, max(len(c) for c in per_action))
        # an action with no cell checked reads the drone's own cell (ignored: ``empty``)
        rows = [c + [c[-1]] * (K - len(c)) if c else [(mid, h, h)] * K for c in per_action]
        cells = (np.moveaxis(np.array(rows, dtype=np.int64), -1, 0), np.array([not c for c in per_action]),
                 np.array(blocked, dtype=bool))
        self._cell_cache[C] = cells
        return cells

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
