"""The crossing task (``task = "cross"``): every drone starts on the bottom edge and must reach the top one.

The targets are things to avoid here: each one's capture cells (every cell within ``capture_radius``
in each coordinate) are stamped into the forbidden map beside the security zones, so the world's own
move check, the observation (-1) and every rule that reads the map treat them as walls.  With
``target_motion = "flee"`` they move as in the reach task (one cell toward y = 0 every
``flee_period`` cycles, escaping into the bottom margin), and a target whose capture cells move onto
a drone kills it (a hit).

One cycle of a crossing world (:func:`after_step`, called by ``dynamics.step`` after the drones moved):

1. a live drone on a goal row (``crossing_rows``) has crossed: it leaves the scene (not alive, crossed)
   with the target reward ``T``;
2. the targets move (on their cycles), the forbidden map is stamped again;
3. a live drone now inside a forbidden cell is hit (the obstacle penalty ``O``);
4. a live drone without a waypoint gets its goal again: the point above it on the last free row, the
   focus of its distance term and of its observation.

Nothing here imports an agent: the controllers (``hybridnav/agents/cross.py``) only read the world.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hybridnav.config import ScenarioConfig, crossing_rows
from hybridnav.errors import HybridnavError
from hybridnav.world.state import ACTIVE, ESCAPED, World, forbidden_map, pad_widths

if TYPE_CHECKING:
    from hybridnav.world.dynamics import StepEvents


def goal_y(cfg: ScenarioConfig) -> int:
    """The row a crossing drone's waypoint lies on: the last free row below the top margin."""
    return cfg.height - cfg.margin - 1


def capture_boxes(cfg: ScenarioConfig, targets: np.ndarray, active: np.ndarray, fb: np.ndarray,
                  pad: tuple[int, ...]) -> None:
    """Stamp, in place, the capture cells of every active target into the padded map ``fb``."""
    r = cfg.capture_radius
    for t in np.flatnonzero(active):
        c = np.asarray(targets[t], dtype=np.int64) + np.asarray(pad[: cfg.dims])
        fb[tuple(slice(max(int(v) - r, 0), max(int(v) + r + 1, 0)) for v in c)] = True


def crossing_forbidden(cfg: ScenarioConfig, obstacles: np.ndarray, targets: np.ndarray, t_state: np.ndarray,
                       pad: tuple[int, ...]) -> np.ndarray:
    """The padded forbidden map of a crossing world: margins, security zones and active capture cells."""
    fb = forbidden_map(cfg, obstacles, pad)
    capture_boxes(cfg, targets, t_state == ACTIVE, fb, pad)
    return fb


def targets_after(cfg: ScenarioConfig, targets: np.ndarray, t_state: np.ndarray, cycle: int, k: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Where the targets of one world are, and which are active, after ``k`` more cycles from ``cycle``
    completed ones (the world's own rule, :func:`move_targets`; what a drone that sees them can predict)."""
    tg = np.array(targets, dtype=np.int64, copy=True)
    active = np.asarray(t_state) == ACTIVE
    if cfg.target_motion != "flee" or k <= 0:
        return tg, active
    # Moves happen at the end of cycles c (0-based) with (c + 1) % flee_period == 0.
    moves = (cycle + k) // cfg.flee_period - cycle // cfg.flee_period
    tg[active, 1] -= moves
    return tg, active & (tg[:, 1] >= cfg.margin)


def generate_arrays(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One crossing episode's arrays (no batch axis) and its padded forbidden map.

    Obstacle centres lie in the rows ``crossing_rows`` allows (no zone on the start row or the goal
    rows), targets above the start row's first move, drones on distinct free cells of the start row
    (3D: at any free altitude), each drone's waypoint straight above it on the last free row.
    """
    from hybridnav.world.generate import _movable  # here: generate dispatches to this module

    start, goal, olo, ohi = crossing_rows(cfg)
    m, L, D = cfg.margin, cfg.move_length, cfg.dims
    lo = np.array([m, olo] + ([cfg.margin_z] if D == 3 else []))
    hi = np.array([cfg.width - m, ohi + 1] + ([cfg.depth - cfg.margin_z] if D == 3 else []))
    pad = pad_widths(cfg)
    obstacles = (lo + (rng.random((cfg.n_obstacles, D)) * (hi - lo)).astype(np.int64)) if cfg.n_obstacles \
        else np.zeros((0, D), np.int64)
    tlo = lo.copy()
    thi = hi.copy()
    tlo[1] = min(start + L + cfg.capture_radius + 1, cfg.height - m - 1)
    thi[1] = cfg.height - m
    targets = tlo + (rng.random((cfg.n_targets, D)) * (thi - tlo)).astype(np.int64)
    t_state = np.full(cfg.n_targets, ACTIVE, dtype=np.int8)
    fb = crossing_forbidden(cfg, obstacles, targets, t_state, pad)
    # The start row's usable cells (free, with a free move), drawn without replacement.
    xs = np.arange(m, cfg.width - m)
    if D == 2:
        cells = np.stack([xs, np.full_like(xs, start)], axis=1)
    else:
        zs = np.arange(cfg.margin_z, cfg.depth - cfg.margin_z)
        gx, gz = np.meshgrid(xs, zs, indexing="ij")
        cells = np.stack([gx.ravel(), np.full(gx.size, start), gz.ravel()], axis=1)
    cells = cells[_movable(cfg, fb, cells + np.asarray(pad[:D]))]
    if len(cells) < cfg.n_drones:
        raise HybridnavError(f"scenario {cfg.name!r}: only {len(cells)} usable cells on the start edge for "
                             f"{cfg.n_drones} drones")
    pos = cells[rng.choice(len(cells), size=cfg.n_drones, replace=False)].astype(np.int64)
    waypoint = pos.astype(np.float64)
    waypoint[:, 1] = goal_y(cfg)
    N, T = cfg.n_drones, cfg.n_targets
    arrays = {
        "pos": pos,
        "alive": np.ones(N, dtype=bool),
        "targets": targets,
        "t_state": t_state,
        "reached_by": np.full(T, -1, dtype=np.int64),
        # The kernels never move a crossing world's targets: after_step does, then stamps them again.
        "fleeing": np.array(False),
        "assigned": np.full(N, -1, dtype=np.int64),
        "pinned": np.zeros(N, dtype=bool),
        "waypoint": waypoint,
        "waypoint_on": np.ones(N, dtype=bool),
        "zone_sum": np.zeros((N, D)),
        "zone_count": np.zeros(N, dtype=np.int64),
        "obstacles": obstacles,
        "cycle": np.array(0, dtype=np.int64),
        "crossed": np.zeros(N, dtype=bool),
    }
    return arrays, fb


def after_step(world: World, events: "StepEvents", active: np.ndarray | None) -> None:
    """The crossing's part of a cycle, after the drones moved (see the module docstring)."""
    from hybridnav.world.dynamics import refresh_focus  # here: dynamics imports this module

    cfg = world.config
    _, goal, _, _ = crossing_rows(cfg)
    pad = np.asarray(world.pad)
    for b in range(world.batch) if active is None else np.flatnonzero(active):
        b = int(b)
        done = world.alive[b] & (world.pos[b, :, 1] >= goal)
        if done.any():
            world.alive[b, done] = False
            world.crossed[b, done] = True
            if cfg.reward_target:
                events.reward[b, done] += cfg.target_reward
        if cfg.target_motion == "flee" and int(world.cycle[b]) % cfg.flee_period == 0:
            events.escaped[b] += move_targets(world, b)
            live = np.flatnonzero(world.alive[b])
            if live.size:
                idx = world.pos[b, live] + pad
                hit = world.forbidden[(b, *idx.T)]
                dead = live[hit]
                if dead.size:
                    world.alive[b, dead] = False
                    events.hit[b, dead] = True
                    if cfg.reward_obstacle:
                        events.reward[b, dead] -= cfg.obstacle_penalty
        lost = world.alive[b] & ~world.waypoint_on[b]
        if lost.any():
            world.waypoint[b, lost] = world.pos[b, lost]
            world.waypoint[b, lost, 1] = goal_y(cfg)
            world.waypoint_on[b, lost] = True
        refresh_focus(world, b)


def move_targets(world: World, b: int) -> int:
    """Every active target of world b one cell toward y = 0; those entering the bottom margin escape.
    The forbidden map is stamped again; returns the targets escaped."""
    cfg = world.config
    act = world.t_state[b] == ACTIVE
    world.targets[b, act, 1] -= 1
    gone = act & (world.targets[b, :, 1] < cfg.margin)
    world.t_state[b, gone] = ESCAPED
    world.rebuild_forbidden(b)
    return int(gone.sum())


def done(world: World) -> np.ndarray:
    """(B,) a crossing is over when no drone is left flying (each crossed or was hit)."""
    return np.asarray(~world.alive.any(axis=1))


def success(world: World) -> np.ndarray:
    """(B,) every drone crossed."""
    return np.asarray(world.crossed.all(axis=1))


def describe(world: World, b: int = 0) -> dict[str, Any]:
    """The crossing's lines and counts for a user interface: rows, crossed and hit drones."""
    cfg = world.config
    start, goal, _, _ = crossing_rows(cfg)
    crossed = int(world.crossed[b].sum())
    return {"start_y": start, "goal_y": goal, "crossed": crossed,
            "flying": int(world.alive[b].sum()), "lost": cfg.n_drones - crossed - int(world.alive[b].sum())}
