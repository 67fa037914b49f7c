"""One cycle of the world: every live drone acts once, in order; then targets flee.

All of it is numpy over the batch axis; the only Python loops run over the N drones of a cycle
(their order matters: a target taken by drone 0 is gone for drone 1) and over the rare worlds
that need a new target assignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridnav.config import ScenarioConfig
from hybridnav.world import _kernels, cross, wind
from hybridnav.world.observe import observe, observe_numpy
from hybridnav.world.state import ACTION_DELTAS, ACTIVE, ESCAPED, REACHED, World


@dataclass
class StepEvents:
    """What happened in one cycle, per world and drone (arrays of shape (B, N) unless noted)."""

    reward: np.ndarray        # float64: the reward terms that are switched on
    reached: np.ndarray       # int64: targets this drone reached (found) this cycle
    hit: np.ndarray           # bool: the drone entered a forbidden cell and died
    distance_gain: np.ndarray  # float64: decrease of distance to the focus (cells), 0 if none
    escaped: np.ndarray       # (B,) int64: targets that escaped this cycle


def distance(cfg: ScenarioConfig, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance along the last axis: Manhattan (the paper's alternative paths) or Euclidean."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if cfg.distance == "manhattan":
        return np.abs(d).sum(axis=-1)
    return np.sqrt((d * d).sum(axis=-1))


def refresh_focus(world: World, b: int | None = None) -> None:
    """Recompute what each drone's distance term measures to, in world ``b`` (default: all).

    Priority: a human-set waypoint; else the assigned target (reach) or the mean of the targets
    found in the drone's current local zone (search); else nothing (the term is zero).
    """
    cfg = world.config
    if b is not None and _kernels.HAVE_NUMBA:
        # One world of a large batch (a VecEnv reset): the whole-batch numpy pass costs ~100x more.
        _kernels._refresh_focus_one(b, cfg.task == "reach", world.targets, world.assigned, world.zone_sum,
                                    world.zone_count, world.waypoint, world.waypoint_on, world.focus,
                                    world.focus_valid)
        return
    if cfg.task == "reach":
        idx = np.maximum(world.assigned, 0)
        focus = np.take_along_axis(world.targets, idx[..., None], axis=1).astype(np.float64)
        valid = world.assigned >= 0
    else:
        cnt = world.zone_count
        focus = world.zone_sum / np.maximum(cnt, 1)[..., None]
        valid = cnt > 0
    wp = world.waypoint_on
    if wp.any():
        focus = np.where(wp[..., None], world.waypoint, focus)
        valid = valid | wp
    # In place: the compiled kernels and cached views hold these arrays.
    world.focus[...] = focus
    world.focus_valid[...] = valid


def assign_targets(world: World, b: int) -> None:
    """Reach task: give every live drone without a usable target the closest active one.

    While active targets are at least as many as live drones, drones get distinct targets (the
    paper parallelises the task that way); after that, several drones may share the last ones.
    A human-pinned assignment is kept while its target is active.
    """
    cfg = world.config
    if cfg.task != "reach":
        return
    if _kernels.HAVE_NUMBA:
        # The compiled twin the step kernel uses (same rule, same tie-breaking: first closest).
        _kernels._assign_one(b, world.targets, world.t_state, world.alive, world.assigned, world.pinned,
                             world.pos, cfg.distance == "manhattan")
        return
    assign_targets_numpy(world, b)


def assign_targets_numpy(world: World, b: int) -> None:
    """Pure-numpy :func:`assign_targets` (the reference implementation)."""
    cfg = world.config
    if cfg.task != "reach":
        return
    active = world.t_state[b] == ACTIVE
    alive = world.alive[b]
    assigned = world.assigned[b]
    for n in range(world.n_drones):
        if not alive[n] or (assigned[n] >= 0 and not active[assigned[n]]):
            assigned[n] = -1
            world.pinned[b, n] = False
    n_active = int(active.sum())
    n_alive = int(alive.sum())
    distinct = n_active >= n_alive
    for n in range(world.n_drones):
        if not alive[n] or assigned[n] >= 0:
            continue
        candidates = active.copy()
        if distinct:
            others = assigned[(assigned >= 0) & alive]
            candidates[others] = False
        if not candidates.any():
            continue
        d = distance(cfg, world.targets[b], world.pos[b, n])
        d[~candidates] = np.inf
        assigned[n] = int(np.argmin(d))


def _capture(world: World, n: int, movers: np.ndarray) -> np.ndarray:
    """Mark active targets within reach of drone n (in worlds ``movers``); returns (B,) counts."""
    cfg = world.config
    radius = cfg.detect_radius if cfg.task == "search" else cfg.capture_radius
    rel = np.abs(world.targets - world.pos[:, n, None, :])          # (B, T, D)
    near = (rel.max(axis=-1) <= radius) & (world.t_state == ACTIVE) & movers[:, None]
    if world.sensing is not None and cfg.task == "search":
        near = world.sensing.detect(rel, near)    # target_detection = "falloff": found by chance
    counts = near.sum(axis=1)
    if counts.any():
        world.t_state[near] = REACHED
        world.reached_by[near] = n
        if cfg.task == "search":
            found = near[..., None] * world.targets                  # (B, T, D)
            world.zone_sum[:, n] += found.sum(axis=1)
            world.zone_count[:, n] += counts
            if cfg.target_motion == "flee":
                world.fleeing |= counts > 0
    return counts


def step(world: World, actions: np.ndarray, active: np.ndarray | None = None) -> StepEvents:
    """Advance every world in ``active`` (default: all) by one cycle.

    ``actions`` is (B, N) int; entries of dead drones are ignored.  Each move is ``move_length``
    unit steps along one axis, checked cell by cell, so a drone cannot jump over a forbidden
    cell; the first forbidden cell it enters kills it (it stays there, not alive).

    Runs the compiled kernel when numba is present; :func:`step_numpy` is the reference
    implementation the tests hold it to, event for event.
    """
    if not _kernels.HAVE_NUMBA or (world.sensing is not None and world.sensing.chance_targets):
        return step_numpy(world, actions, active)   # targets found by chance draw from the sensing RNG
    B, N = world.alive.shape
    acts = actions if (isinstance(actions, np.ndarray) and actions.dtype == np.int64 and actions.shape == (B, N)
                       and actions.flags.c_contiguous) else np.ascontiguousarray(actions, dtype=np.int64).reshape(B, N)
    act = _all_true(B) if active is None else np.ascontiguousarray(active, dtype=bool).reshape(B)
    reward = np.zeros((B, N))
    reached = np.zeros((B, N), dtype=np.int64)
    hit = np.zeros((B, N), dtype=bool)
    gain = np.zeros((B, N))
    escaped = np.zeros(B, dtype=np.int64)
    k = world.kernel_args()
    _kernels.step_kernel(
        k.fb, k.pad, world.pos, world.alive, world.targets, world.t_state, world.reached_by, world.fleeing,
        world.assigned, world.pinned, world.waypoint, world.waypoint_on, world.zone_sum, world.zone_count,
        world.focus, world.focus_valid, world.cycle, acts, act, ACTION_DELTAS, k.step_iparams, k.step_fparams,
        reward, reached, hit, gain, escaped)
    events = StepEvents(reward=reward, reached=reached, hit=hit, distance_gain=gain, escaped=escaped)
    if world.config.wind_on:
        wind.blow(world, events, act)
    if world.config.task == "cross":   # after the wind: a drone blown onto the far edge has crossed
        cross.after_step(world, events, active)
    if world.sensing is not None:   # last: a drone senses from where it ends the cycle
        world.sensing.sense(world, act)
    return events


def step_observe(world: World, actions: np.ndarray, n_idx: np.ndarray) -> tuple[np.ndarray, list[list[float]]]:
    """One cycle of a single world (batch of one), then the observations of drones ``n_idx``.

    The PettingZoo env's step: ``actions`` is a C-contiguous (1, N) int64 array, ``n_idx`` a 1-D
    int64 array.  Returns the observations (len(n_idx), C, S, S) and, as Python lists (the env
    puts them in dicts, and numpy scalars cost more to read than the step takes), one row per
    drone ``[reward, reached, hit, alive]`` and a last row ``[any target active, cycle, escaped, 0]``.
    """
    cfg = world.config
    N = world.pos.shape[1]
    obs = np.empty((n_idx.shape[0], *cfg.obs_shape), dtype=np.float32)
    if not _kernels.HAVE_NUMBA or cfg.wind_on or world.sensing is not None or cfg.task == "cross":
        # The fused kernel has neither wind, nor the team's sensed map, nor a crossing's end of cycle
        # (world/cross.py): step, then observe.
        ev = step(world, actions) if _kernels.HAVE_NUMBA else step_numpy(world, actions)
        obs[:] = (observe if _kernels.HAVE_NUMBA else observe_numpy)(world, np.zeros_like(n_idx), n_idx)
        rows = [[float(ev.reward[0, n]), float(ev.reached[0, n]), float(ev.hit[0, n]), float(world.alive[0, n])]
                for n in range(N)]
        # "any target active" reads "any drone still flying" in a crossing.
        going = world.alive[0].any() if cfg.task == "cross" else (world.t_state[0] == ACTIVE).any()
        rows.append([float(going), float(world.cycle[0]), float(ev.escaped[0]), 0.0])
        return obs, rows
    events = np.empty((N + 1, 4))
    k = world.kernel_args()
    _kernels.step_observe_kernel(
        k.fb, world.pos, world.alive, world.targets, world.t_state, world.reached_by, world.fleeing,
        world.assigned, world.pinned, world.waypoint, world.waypoint_on, world.zone_sum, world.zone_count,
        world.focus, world.focus_valid, world.cycle, actions, k.fused_iparams, k.fused_fparams, n_idx, obs, events)
    return obs, events.tolist()


_ALL_TRUE: dict[int, np.ndarray] = {}


def _all_true(B: int) -> np.ndarray:
    a = _ALL_TRUE.get(B)
    if a is None:
        a = _ALL_TRUE[B] = np.ones(B, dtype=bool)
        a.flags.writeable = False
    return a


def step_numpy(world: World, actions: np.ndarray, active: np.ndarray | None = None) -> StepEvents:
    """Pure-numpy :func:`step` (the reference implementation)."""
    cfg = world.config
    B, N, D = world.pos.shape
    actions = np.asarray(actions, dtype=np.int64).reshape(B, N)
    act = np.ones(B, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    reward = np.zeros((B, N))
    reached = np.zeros((B, N), dtype=np.int64)
    hit = np.zeros((B, N), dtype=bool)
    gain = np.zeros((B, N))
    pad = np.asarray(world.pad)
    deltas = ACTION_DELTAS[:, :D]
    bidx = np.arange(B)
    for n in range(N):
        movers = act & world.alive[:, n]
        if not movers.any():
            continue
        delta = deltas[np.clip(actions[:, n], 0, cfg.n_actions - 1)]          # (B, D)
        start = world.pos[:, n].copy()
        had_focus = world.focus_valid[:, n] & movers
        d_before = distance(cfg, start, world.focus[:, n])
        new = start.copy()
        dead = np.zeros(B, dtype=bool)
        for s in range(1, cfg.move_length + 1):
            cell = start + delta * s
            blocked = world.forbidden[(bidx, *(cell + pad).T)] & movers & ~dead
            new = np.where((movers & ~dead)[:, None], cell, new)
            dead |= blocked
        world.pos[:, n] = new
        world.alive[:, n] &= ~dead
        hit[:, n] = dead
        got = _capture(world, n, movers & ~dead)
        reached[:, n] = got
        g = np.where(had_focus & ~dead, d_before - distance(cfg, new, world.focus[:, n]), 0.0)
        gain[:, n] = g
        r = np.zeros(B)
        if cfg.reward_target:
            r += cfg.target_reward * got
        if cfg.reward_obstacle:
            r -= cfg.obstacle_penalty * dead
        if cfg.reward_distance:
            r += g / cfg.distance_scale
        reward[:, n] = r
        # A waypoint is done once reached.
        wp_done = world.waypoint_on[:, n] & movers & ~dead & (
            np.abs(world.waypoint[:, n] - new).max(axis=-1) <= cfg.capture_radius)
        world.waypoint_on[:, n] &= ~wp_done
        changed = (got > 0) | dead | wp_done
        if changed.any():
            for b in np.flatnonzero(changed):
                assign_targets_numpy(world, int(b))
            refresh_focus(world)
    escaped, caught = _flee(world, act)
    if caught.any():
        reached += caught
        if cfg.reward_target:
            reward += cfg.target_reward * caught
    for b in np.flatnonzero((escaped > 0) | caught.any(axis=1)):
        assign_targets_numpy(world, int(b))
    if cfg.target_motion == "flee" and world.fleeing.any():
        refresh_focus(world)
    world.cycle += act
    events = StepEvents(reward=reward, reached=reached, hit=hit, distance_gain=gain, escaped=escaped)
    if cfg.wind_on:
        wind.blow(world, events, act)
    if cfg.task == "cross":   # after the wind: a drone blown onto the far edge has crossed
        cross.after_step(world, events, active)
    if world.sensing is not None:   # last: a drone senses from where it ends the cycle
        world.sensing.sense(world, act)
    return events


def _flee(world: World, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fleeing targets move one cell toward y = 0 every ``flee_period`` cycles.

    Returns (B,) targets escaped (entered the bottom margin) and (B, N) targets that moved into
    a drone's reach and were taken by it.
    """
    cfg = world.config
    B, N = world.alive.shape
    caught = np.zeros((B, N), dtype=np.int64)
    if cfg.target_motion != "flee":
        return np.zeros(B, dtype=np.int64), caught
    moving = act & world.fleeing & ((world.cycle + 1) % cfg.flee_period == 0)
    if not moving.any():
        return np.zeros(B, dtype=np.int64), caught
    m = moving[:, None] & (world.t_state == ACTIVE)
    world.targets[..., 1] -= m
    gone = m & (world.targets[..., 1] < cfg.margin)
    world.t_state[gone] = ESCAPED
    # A target fleeing into a drone's reach is taken by the first such drone.
    for n in range(N):
        caught[:, n] = _capture(world, n, moving & world.alive[:, n])
    return gone.sum(axis=1), caught
