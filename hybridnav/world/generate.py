"""Random episodes: obstacles, drones, targets (uniform, near the border, or in search groups).

All randomness of an episode comes from the world's own ``np.random.Generator``; generation is
the only random part (the dynamics are deterministic), so a seed fixes the whole episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import _kernels
from hybridnav.world.dynamics import assign_targets, refresh_focus
from hybridnav.world.state import ACTION_DELTAS, ACTIVE, World, forbidden_map, pad_widths


def _interior_bounds(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive-exclusive bounds [lo, hi) of the cells inside the margins, per axis."""
    lo = [cfg.margin, cfg.margin]
    hi = [cfg.width - cfg.margin, cfg.height - cfg.margin]
    if cfg.dims == 3:
        lo.append(cfg.margin_z)
        hi.append(cfg.depth - cfg.margin_z)
    return np.array(lo), np.array(hi)


def _uniform_cells(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """n cells uniform in [lo, hi) per axis.  From floats: ``rng.integers`` with per-axis bounds
    costs ~8 us a call (a quarter of a reset), ``rng.random`` ~1 us; the bias is below 2^-50."""
    if not n:
        return np.zeros((0, len(lo)), np.int64)
    return lo + (rng.random((n, len(lo))) * (hi - lo)).astype(np.int64)


def _sample_free(rng: np.random.Generator, cfg: ScenarioConfig, fb: np.ndarray, pad: tuple[int, ...],
                 n: int, taken: list[tuple[int, ...]]) -> np.ndarray:
    """n distinct free cells, none in ``taken`` and none a dead end (see :func:`_movable`).

    Rejection sampling in chunks (one RNG call per chunk: drawing cell by cell cost ~50 us per
    drone, a third of a VecEnv reset); an exact draw over all usable cells when they are rare.
    """
    lo, hi = _interior_bounds(cfg)
    padv = np.asarray(pad[: cfg.dims])
    out: list[tuple[int, ...]] = []
    used = set(taken)
    for _ in range(8):
        cand = _uniform_cells(rng, lo, hi, 4 * n + 4)
        ok = _movable(cfg, fb, cand + padv)
        for c in map(tuple, cand[ok].tolist()):
            if c not in used:
                out.append(c)
                used.add(c)
                if len(out) == n:
                    return np.array(out, dtype=np.int64).reshape(n, cfg.dims)
    sl = tuple(slice(p, p + s) for p, s in zip(pad, cfg.shape))
    free = np.argwhere(~fb[sl])
    free = free[_movable(cfg, fb, free + padv)]
    free = np.array([f for f in free.tolist() if tuple(f) not in used], dtype=np.int64).reshape(-1, cfg.dims)
    if len(free) < n - len(out):
        raise HybridnavError(
            f"scenario {cfg.name!r}: only {len(free) + len(out)} usable free cells for {n} drones; "
            "use fewer obstacles, a smaller obstacle_radius or fewer drones")
    pick = rng.choice(len(free), size=n - len(out), replace=False)
    out.extend(tuple(int(v) for v in free[i]) for i in pick)
    return np.array(out, dtype=np.int64).reshape(n, cfg.dims)


def _movable(cfg: ScenarioConfig, fb: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(M,) bool: padded cells that are free and have a move crossing no forbidden cell (there is
    no "stay": a drone in a one-cell pocket between a security zone and the margin would die at
    its first move)."""
    if _kernels.HAVE_NUMBA:
        fb3 = fb if cfg.dims == 3 else fb[..., None]
        c3 = cells if cfg.dims == 3 else np.concatenate([cells, np.zeros((len(cells), 1), np.int64)], axis=1)
        out = np.empty(len(cells), dtype=bool)
        _kernels.movable_kernel(fb3, np.ascontiguousarray(c3, dtype=np.int64), cfg.n_actions, cfg.move_length, out)
        return out
    idx = tuple(cells.T)
    ok = ~fb[idx]
    can = np.zeros(len(cells), dtype=bool)
    for delta in ACTION_DELTAS[: cfg.n_actions, : cfg.dims]:
        clear = ok.copy()
        for s in range(1, cfg.move_length + 1):
            clear &= ~fb[tuple((cells + delta * s).T)]
        can |= clear
    return ok & can


def _corner_cells(cfg: ScenarioConfig, fb: np.ndarray, pad: tuple[int, ...]) -> np.ndarray:
    """A row of drones at the bottom-left of the free area, skipping forbidden cells and dead ends."""
    lo, hi = _interior_bounds(cfg)
    cells = []
    x = int(lo[0])
    z = int((lo[2] + hi[2]) // 2) if cfg.dims == 3 else None
    for y in range(int(lo[1]), int(hi[1])):
        for x in range(int(lo[0]), int(hi[0])):
            c = (x, y) if z is None else (x, y, z)
            if _movable(cfg, fb, np.array([c]) + np.asarray(pad[: cfg.dims]))[0]:
                cells.append(c)
                if len(cells) == cfg.n_drones:
                    return np.array(cells, dtype=np.int64)
    raise HybridnavError(f"scenario {cfg.name!r}: no room for {cfg.n_drones} drones at the corner")


def _near_border_cells(rng: np.random.Generator, cfg: ScenarioConfig, n: int) -> np.ndarray:
    """Cells within 3 of the margin on a random side (the failure mode seen when training)."""
    lo, hi = _interior_bounds(cfg)
    cells = _uniform_cells(rng, lo, hi, n)
    for i in range(n):
        axis = int(rng.integers(0, 2))
        side_low = bool(rng.integers(0, 2))
        cells[i, axis] = lo[axis] + rng.integers(0, 3) if side_low else hi[axis] - 1 - rng.integers(0, 3)
    return cells


def group_side(cfg: ScenarioConfig) -> np.ndarray:
    """(2,) cells on each side of a search group's zone: ``group_frac`` of the world, at least one
    cell and at most the area inside the margins (the controllers' local zones use the same)."""
    lo, hi = _interior_bounds(cfg)
    side = np.maximum(1, np.round(np.array(cfg.shape[:2]) * cfg.group_frac).astype(np.int64))
    return np.minimum(side, hi[:2] - lo[:2])


def group_counts(cfg: ScenarioConfig) -> list[int]:
    """Targets per search group, split as evenly as they go (4 in 3 groups: 2, 1, 1)."""
    g = max(cfg.n_groups, 1)
    return [cfg.n_targets // g + (1 if i < cfg.n_targets % g else 0) for i in range(g)]


def _group_cells(rng: np.random.Generator, cfg: ScenarioConfig) -> np.ndarray:
    """Search targets: n_groups square zones of group_frac of the world; targets split evenly."""
    lo, hi = _interior_bounds(cfg)
    side = group_side(cfg)
    counts = group_counts(cfg)
    cells = []
    for count in counts:
        corner = rng.integers(lo[:2], hi[:2] - side + 1)
        for _ in range(count):
            xy = rng.integers(corner, corner + side)
            c = list(int(v) for v in xy)
            if cfg.dims == 3:
                c.append(int(rng.integers(lo[2], hi[2])))
            cells.append(c)
    return np.array(cells, dtype=np.int64)


def generate_arrays(cfg: ScenarioConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One episode's arrays (no batch axis)."""
    return _generate(cfg, rng)[0]


def _generate(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One episode's arrays (no batch axis) and its padded forbidden map.

    Targets may fall inside a security zone, as in the paper: such an episode cannot be solved by
    any navigator and bounds the success rate (the oracle's success shows the ceiling).
    """
    if cfg.task == "cross":
        from hybridnav.world.cross import generate_arrays as crossing_arrays  # here: it imports this module

        return crossing_arrays(cfg, rng)
    lo, hi = _interior_bounds(cfg)
    pad = pad_widths(cfg)
    obstacles = _uniform_cells(rng, lo, hi, cfg.n_obstacles)
    fb = forbidden_map(cfg, obstacles, pad)
    if cfg.drone_start == "corner":
        pos = _corner_cells(cfg, fb, pad)
    else:
        pos = _sample_free(rng, cfg, fb, pad, cfg.n_drones, [])
    if cfg.task == "search":
        targets = _group_cells(rng, cfg)
    else:
        n_border = int(rng.binomial(cfg.n_targets, cfg.near_border_frac)) if cfg.near_border_frac else 0
        targets = np.concatenate([_near_border_cells(rng, cfg, n_border),
                                  _uniform_cells(rng, lo, hi, cfg.n_targets - n_border)])
        targets = targets[rng.permutation(cfg.n_targets)]
    N, T, D = cfg.n_drones, cfg.n_targets, cfg.dims
    arrays = {
        "pos": pos,
        "alive": np.ones(N, dtype=bool),
        "targets": targets,
        "t_state": np.full(T, ACTIVE, dtype=np.int8),
        "reached_by": np.full(T, -1, dtype=np.int64),
        "fleeing": np.array(cfg.task == "reach" and cfg.target_motion == "flee"),
        "assigned": np.full(N, -1, dtype=np.int64),
        "pinned": np.zeros(N, dtype=bool),
        "waypoint": np.zeros((N, D)),
        "waypoint_on": np.zeros(N, dtype=bool),
        "zone_sum": np.zeros((N, D)),
        "zone_count": np.zeros(N, dtype=np.int64),
        "obstacles": obstacles,
        "cycle": np.array(0, dtype=np.int64),
    }
    return arrays, fb


def new_world(cfg: ScenarioConfig, seeds: list[int | None] | int | None = None, batch: int = 1) -> World:
    """A batch of freshly generated worlds; ``seeds`` is one seed, a list of B seeds, or None."""
    if isinstance(seeds, list):
        batch = len(seeds)
        seed_list = seeds
    elif seeds is None:
        seed_list = [None] * batch
    else:
        # One seed for a batch: derive B independent streams from it.
        seed_list = [int(s) for s in np.random.SeedSequence(int(seeds)).generate_state(batch)] \
            if batch > 1 else [int(seeds)]
    rngs = [np.random.default_rng(s) for s in seed_list]
    parts = [generate_arrays(cfg, rng) for rng in rngs]
    stacked: dict[str, Any] = {k: np.stack([p[k] for p in parts]) for k in parts[0]}
    world = World(config=cfg, rngs=rngs, **stacked)
    for b in range(world.batch):
        if world.sensing is not None:
            world.sensing.start(world, b)
        assign_targets(world, b)
    refresh_focus(world)
    return world


def reset_world(world: World, b: int, seed: int | None = None) -> None:
    """Regenerate world b of a batch in place (a new episode), optionally reseeding it."""
    if seed is not None:
        world.rngs[b] = np.random.default_rng(seed)
    arrays, fb = _generate(world.config, world.rngs[b])
    for k, v in arrays.items():
        getattr(world, k)[b] = v
    world.forbidden[b] = fb
    if world.sensing is not None:
        world.sensing.start(world, b)
    assign_targets(world, b)
    refresh_focus(world, b)


def respawn_drone(world: World, b: int, n: int) -> None:
    """Training only: put dead drone n of world b back on a random free cell with no memory.

    The batched VecEnv treats each drone slot as its own stream of episodes; a drone that dies
    ends its episode and starts a new one here while its world goes on.
    """
    cfg = world.config
    taken = [tuple(int(v) for v in world.pos[b, m]) for m in range(world.n_drones) if world.alive[b, m]]
    cell = _sample_free(world.rngs[b], cfg, world.forbidden[b], world.pad, 1, taken)[0]
    world.pos[b, n] = cell
    world.alive[b, n] = True
    world.assigned[b, n] = -1
    world.pinned[b, n] = False
    world.waypoint_on[b, n] = False
    world.zone_sum[b, n] = 0.0
    world.zone_count[b, n] = 0
    assign_targets(world, b)
    refresh_focus(world, b)


def place(world: World, drones: Any = None, targets: Any = None, obstacles: Any = None, b: int = 0) -> World:
    """Overwrite world b's drones, targets (made active) and/or obstacles, and recompute what
    derives from them (forbidden map, assignment, focus).  For hand-built situations: tests,
    benchmarks, a supervisor's what-if.  Returns the world."""
    if drones is not None:
        world.pos[b] = drones
    if targets is not None:
        world.targets[b] = targets
        world.t_state[b] = ACTIVE
    if obstacles is not None:
        world.obstacles[b] = obstacles
        world.rebuild_forbidden(b)
    world.assigned[b] = -1
    assign_targets(world, b)
    refresh_focus(world)
    return world


_WARM: set[tuple[int, str, str]] = set()


def warm_kernels(cfg: ScenarioConfig) -> None:
    """Compile (or load from numba's on-disk cache) every kernel a mission on ``cfg`` calls, now.

    A long-running process (the web supervisor) should pay numba's compile time and memory (tens of
    MB of LLVM state) when it starts, not at the first new episode an hour later.  Runs on a scratch
    world: the caller's worlds and RNG streams are untouched.
    """
    key = (cfg.dims, cfg.task, cfg.distance)
    if not _kernels.HAVE_NUMBA or key in _WARM:
        return
    from hybridnav.world.dynamics import step
    from hybridnav.world.observe import observe

    w = new_world(cfg, 0)
    reset_world(w, 0)
    step(w, np.zeros((1, cfg.n_drones), dtype=np.int64))
    observe(w, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    _WARM.add(key)
