"""The local observation: a (C, S, S) map of the reward a drone would get by moving to each cell.

``obs[c, i, j]`` is the cell ``(x + i - S/2, y + j - S/2)`` (3D: at altitude
``z + (c - C//2) * level_step``; ``level_step`` is ``move_length`` by default, so the channels are the
levels the drone reaches with up/down, and 1 with ``obs_level_step = 1``: every altitude a vertical
move passes through).
Values, in priority order:

* ``-1``  forbidden (margin, security zone, outside the world) — entering it kills the drone; with
  imperfect sensing only what the team has sensed (``World.known``, world/sensing.py);
* ``+1``  within ``capture_radius`` of an active known target (reach task only: in search the
  targets are unknown until found);
* otherwise the shaped distance term ``(D(drone) - D(cell)) / distance_scale`` toward the
  drone's focus, clipped to ``[-TERM_LIMIT, TERM_LIMIT]`` so it never reads as a wall or a
  target; 0 when the drone has no focus or the distance reward is switched off (the paper's
  reward = T ablation sees only walls and targets).

With ``obs_target_offset`` (2D, ours) two constant planes follow the map: every cell of plane 1 holds
the focus's offset along x divided by the world's width, plane 2 along y by its height, clipped to
``[-TERM_LIMIT, TERM_LIMIT]`` (0 without a focus).  With Manhattan distance the map alone shows only
the quadrant of a target beyond the window; the planes say how far it lies on each axis, which decides
on which side of an obstacle the shorter detour goes.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from hybridnav.config import crossing_rows
from hybridnav.world import _kernels
from hybridnav.world.state import ACTIVE, World

TERM_LIMIT = 0.9


def observe(world: World, b_idx: np.ndarray, n_idx: np.ndarray,
            focus: np.ndarray | None = None, focus_valid: np.ndarray | None = None) -> np.ndarray:
    """Observations of drones ``(b_idx[k], n_idx[k])``, shape (M, C, S, S) float32.

    ``focus``/``focus_valid`` (M, D)/(M,) override the world's focus, e.g. for a fictitious
    target during obstacle avoidance.  Uses the compiled kernel when numba is present; the
    numpy version (:func:`observe_numpy`) is the reference the tests compare it with.
    """
    if not _kernels.HAVE_NUMBA:
        return observe_numpy(world, b_idx, n_idx, focus, focus_valid)
    cfg = world.config
    if not (isinstance(b_idx, np.ndarray) and b_idx.dtype == np.int64 and b_idx.ndim == 1):
        b_idx = np.asarray(b_idx, dtype=np.int64).reshape(-1)
    if not (isinstance(n_idx, np.ndarray) and n_idx.dtype == np.int64 and n_idx.ndim == 1):
        n_idx = np.asarray(n_idx, dtype=np.int64).reshape(-1)
    M = b_idx.size
    if n_idx.size != M:
        raise ValueError(f"b_idx and n_idx must have the same length, got {M} and {n_idx.size}")
    if focus is None:
        ovr, ovr_valid = _NO_FOCUS, _NO_VALID
    else:
        ovr = np.ascontiguousarray(focus, dtype=np.float64).reshape(M, cfg.dims)
        ovr_valid = np.ones(M, dtype=bool) if focus_valid is None else np.asarray(focus_valid, bool).reshape(M)
    k = world.kernel_args()
    out = np.empty((M, cfg.obs_channels, cfg.obs_size, cfg.obs_size), dtype=np.float32)
    _kernels.observe_kernel(k.known_fb, k.pad, b_idx, n_idx, world.pos, world.focus, world.focus_valid, ovr, ovr_valid,
                            focus is not None, world.targets, world.t_state, k.obs_iparams, k.obs_fparams, out)
    if cfg.task == "cross":
        mark_goal_rows(world, b_idx, n_idx, out)
    return out


_NO_FOCUS = np.zeros((0, 3))
_NO_VALID = np.zeros(0, dtype=bool)


def observe_numpy(world: World, b_idx: np.ndarray, n_idx: np.ndarray,
                  focus: np.ndarray | None = None, focus_valid: np.ndarray | None = None) -> np.ndarray:
    """Pure-numpy :func:`observe` (the reference implementation)."""
    cfg = world.config
    b_idx = np.asarray(b_idx, dtype=np.int64).reshape(-1)
    n_idx = np.asarray(n_idx, dtype=np.int64).reshape(-1)
    M = b_idx.size
    S, C, L = cfg.obs_size, cfg.obs_level_channels, cfg.level_step
    h = S // 2
    pos = world.pos[b_idx, n_idx]                                        # (M, D)
    offs = np.arange(S) - h                                               # (S,)
    lev = (np.arange(C) - C // 2) * L                                     # (C,)
    pad = world.pad

    # Forbidden cells: one strided window per drone and level.
    start = pos + np.asarray(pad) - np.array([h, h] + ([0] if cfg.dims == 3 else []))
    win = sliding_window_view(world.known, (S, S), axis=(1, 2))
    if cfg.dims == 2:
        forb = win[b_idx, start[:, 0], start[:, 1]][:, None]              # (M, 1, S, S)
    else:
        zi = start[:, 2, None] + lev[None, :]                             # (M, C)
        forb = win[b_idx[:, None], start[:, 0, None], start[:, 1, None], zi]  # (M, C, S, S)

    # Distance term toward the focus.
    if focus is None:
        f = world.focus[b_idx, n_idx]
        fv = world.focus_valid[b_idx, n_idx]
    else:
        f = np.asarray(focus, dtype=np.float64).reshape(M, cfg.dims)
        fv = np.ones(M, dtype=bool) if focus_valid is None else np.asarray(focus_valid, bool).reshape(M)
    if cfg.reward_distance and fv.any():
        rel = f - pos                                                     # (M, D) focus - drone
        ax = rel[:, 0, None] - offs[None, :]                              # (M, S) focus - cell, x
        ay = rel[:, 1, None] - offs[None, :]
        if cfg.dims == 3:
            az = rel[:, 2, None] - lev[None, :]                           # (M, C)
        if cfg.distance == "manhattan":
            dcell = np.abs(ax)[:, None, :, None] + np.abs(ay)[:, None, None, :]
            dcur = np.abs(rel).sum(axis=1)
            if cfg.dims == 3:
                dcell = dcell + np.abs(az)[:, :, None, None]
        else:
            sq = (ax * ax)[:, None, :, None] + (ay * ay)[:, None, None, :]
            if cfg.dims == 3:
                sq = sq + (az * az)[:, :, None, None]
            dcell = np.sqrt(sq)
            dcur = np.sqrt((rel * rel).sum(axis=1))
        term = (dcur[:, None, None, None] - dcell) * (1.0 / cfg.distance_scale)
        np.clip(term, -TERM_LIMIT, TERM_LIMIT, out=term)
        term[~fv] = 0.0
        obs = np.broadcast_to(term, (M, C, S, S)).astype(np.float32)
    else:
        obs = np.zeros((M, C, S, S), dtype=np.float32)

    # Known targets in view (reach only).
    if cfg.task == "reach":
        r = cfg.capture_radius
        trel = world.targets[b_idx] - pos[:, None, :]                     # (M, T, D)
        inview = (world.t_state[b_idx] == ACTIVE) & (np.abs(trel[..., :2]) <= h + r).all(axis=-1)
        if cfg.dims == 3:
            inview &= np.abs(trel[..., 2]) <= lev[-1] + r
        for m, t in zip(*np.nonzero(inview)):
            tx, ty = trel[m, t, 0], trel[m, t, 1]
            xs = slice(max(tx - r + h, 0), max(min(tx + r + h + 1, S), 0))
            ys = slice(max(ty - r + h, 0), max(min(ty + r + h + 1, S), 0))
            levels = np.arange(C) if cfg.dims == 2 else np.flatnonzero(np.abs(trel[m, t, 2] - lev) <= r)
            for c in levels:
                obs[m, c, xs, ys] = 1.0
    obs[forb] = -1.0
    if cfg.task == "cross":
        mark_goal_rows(world, b_idx, n_idx, obs)
    if cfg.obs_target_offset:
        off = np.zeros((M, 2), dtype=np.float64)
        rel = (f - pos)[:, :2] * np.array([1.0 / cfg.width, 1.0 / cfg.height])   # as the kernel: times 1/size
        off[fv] = np.clip(rel[fv], -TERM_LIMIT, TERM_LIMIT)
        planes = np.broadcast_to(off[:, :, None, None], (M, 2, S, S)).astype(np.float32)
        obs = np.concatenate([obs, planes], axis=1)
    return obs


def mark_goal_rows(world: World, b_idx: np.ndarray, n_idx: np.ndarray, obs: np.ndarray) -> None:
    """Cross task: the free cells of the goal rows in view read +1, the reward of crossing (as a reach
    target's capture cells do), in place."""
    cfg = world.config
    goal = crossing_rows(cfg)[1]
    ys = world.pos[b_idx, n_idx, 1][:, None] + np.arange(cfg.obs_size)[None, :] - cfg.obs_size // 2  # (M, S)
    rows = (ys >= goal) & (ys < cfg.height - cfg.margin)
    if rows.any():
        maps = obs[:, :cfg.obs_level_channels]   # the map's channels only (not a view's extra planes)
        sel = np.broadcast_to(rows[:, None, None, :], maps.shape) & (maps > -1.0)
        maps[sel] = 1.0


def observe_all(world: World) -> np.ndarray:
    """Observations of every drone slot, shape (B, N, C, S, S); dead drones see zeros."""
    B, N = world.alive.shape
    b, n = np.divmod(np.arange(B * N), N)
    out = observe(world, b, n).reshape(B, N, *world.config.obs_shape)
    out[~world.alive] = 0.0
    return out
