"""Wind: after every drone has acted, a steady drift plus seeded gusts move each live drone.

A cycle's push of drone n in world b is the steady part plus, with probability ``wind_gust_prob``,
a gust; both are whole cells in x and y (the wind is horizontal, in 3D too):

- **steady**: the wind's total drift after c cycles is ``c * wind_speed`` cells along
  ``wind_direction``; each axis moves the drones by the change of that drift rounded to whole
  cells, ``round(c v) - round((c - 1) v)``.  A speed of 0.25 along x thus moves every drone one cell
  every 4 cycles, all on the same cycles.  Deterministic, and a function of the cycle counter alone,
  so it needs no state of its own (the accumulator is the world's ``cycle``).
- **gusts**: every cycle draws, from the world's own RNG (``World.rngs[b]``, saved in every
  snapshot), one uniform per drone for whether it gets a gust and one angle per drone within
  ``wind_gust_spread`` degrees of ``wind_direction``; the gust pushes ``wind_gust_cells`` cells
  that way, rounded per axis.  The draws are made for every drone, gust or not, alive or not, so
  the stream advances by the same amount each cycle.

A push moves a drone one cell at a time, x first, then y; the first forbidden cell it enters is a
hit, as for a move (the drone dies there, the obstacle penalty is paid).  A drone blown within
reach of a target takes it, as if it had flown there.  The distance reward term counts the
drone's own move only.  Nothing here runs unless the scenario has wind (``config.wind_on``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hybridnav.config import ScenarioConfig

if TYPE_CHECKING:
    from hybridnav.world.dynamics import StepEvents
    from hybridnav.world.state import World


def steady_velocity(cfg: ScenarioConfig) -> np.ndarray:
    """(2,) the steady wind in cells per cycle along x and y."""
    a = math.radians(cfg.wind_direction)
    return np.array([cfg.wind_speed * math.cos(a), cfg.wind_speed * math.sin(a)])


def steady_push(cfg: ScenarioConfig, cycle: np.ndarray) -> np.ndarray:
    """(B, 2) int64: the steady wind's push at the end of each world's cycle number ``cycle`` (1-based:
    the cycles completed once it is applied).  The rounded drift's change, so it sums to the drift."""
    c = np.asarray(cycle, dtype=np.float64)[:, None]
    v = steady_velocity(cfg)[None, :]
    return (np.floor(c * v + 0.5) - np.floor((c - 1) * v + 0.5)).astype(np.int64)


def draw_gusts(cfg: ScenarioConfig, rng: np.random.Generator, n_drones: int) -> np.ndarray:
    """(N, 2) int64: this cycle's gust of each drone of one world (zeros where none), from ``rng``."""
    u = rng.random(n_drones)
    spread = rng.uniform(-cfg.wind_gust_spread, cfg.wind_gust_spread, n_drones)
    ang = np.radians(cfg.wind_direction + spread)
    push = np.rint(cfg.wind_gust_cells * np.stack([np.cos(ang), np.sin(ang)], axis=1)).astype(np.int64)
    push[u >= cfg.wind_gust_prob] = 0
    return push


def pushes(world: "World", act: np.ndarray) -> np.ndarray:
    """(B, N, 2) int64: every drone's push this cycle, for the worlds in ``act`` (others: zeros);
    draws the gusts (advancing each active world's RNG)."""
    cfg = world.config
    B, N = world.alive.shape
    out = np.zeros((B, N, 2), dtype=np.int64)
    if cfg.wind_speed > 0:
        out += steady_push(cfg, world.cycle)[:, None, :]
    if cfg.wind_gust_prob > 0:
        for b in np.flatnonzero(act):
            out[b] += draw_gusts(cfg, world.rngs[b], N)
    out[~np.asarray(act, dtype=bool)] = 0
    return out


def _walk(world: "World", b: int, start: np.ndarray, push: np.ndarray) -> tuple[np.ndarray, bool]:
    """Move one cell at a time from ``start`` by ``push`` (x first, then y); stop in the first
    forbidden cell.  Returns (the cell it ends in, whether that is a hit)."""
    cell = start.copy()
    for axis in range(2):
        unit = 1 if push[axis] > 0 else -1
        for _ in range(abs(int(push[axis]))):
            cell[axis] += unit
            if world.is_forbidden(b, cell):
                return cell, True
    return cell, False


def blow(world: "World", events: "StepEvents", act: np.ndarray | None = None) -> None:
    """Apply this cycle's wind to the worlds in ``act`` (default: all), after the drones' actions:
    moves the live drones, marks hits and captures in ``events`` (rewards included), reassigns targets.
    Called by :func:`hybridnav.world.dynamics.step` once the cycle's moves are done."""
    from hybridnav.world.dynamics import _capture, assign_targets, refresh_focus  # dynamics imports this module

    cfg = world.config
    B, N = world.alive.shape
    act = np.ones(B, dtype=bool) if act is None else np.asarray(act, dtype=bool)
    push = pushes(world, act)
    moved = np.zeros((B, N), dtype=bool)
    changed = np.zeros(B, dtype=bool)
    for b, n in zip(*np.nonzero(world.alive & push.any(axis=2))):
        end, hit = _walk(world, int(b), world.pos[b, n], push[b, n])
        world.pos[b, n] = end
        if hit:
            world.alive[b, n] = False
            events.hit[b, n] = True
            if cfg.reward_obstacle:
                events.reward[b, n] -= cfg.obstacle_penalty
            changed[b] = True
        else:
            moved[b, n] = True
    for n in np.flatnonzero(moved.any(axis=0)):
        got = _capture(world, int(n), moved[:, n])
        if got.any():
            events.reached[:, n] += got
            if cfg.reward_target:
                events.reward[:, n] += cfg.target_reward * got
            changed |= got > 0
    for b in np.flatnonzero(changed):
        assign_targets(world, int(b))
    if changed.any():
        refresh_focus(world)
