"""World state: every array has a leading batch axis B (one slice per independent world).

A single mission is a batch of one; the SB3 VecEnv runs K worlds in one batch through the same
code.  Nothing here imports anything but numpy and the config.

Shapes (D = 2 or 3 spatial dims, N drones, T targets, O obstacles):

=============== ============== ==========================================================
pos             (B, N, D) i64  drone cells
alive           (B, N) bool    False once a drone entered a forbidden cell (it left the scene)
targets         (B, T, D) i64  target cells
t_state         (B, T) i8      ACTIVE, REACHED (found, in search) or ESCAPED
reached_by      (B, T) i64     drone that reached the target, -1 if none
fleeing         (B,) bool      targets are moving toward y = 0
assigned        (B, N) i64     reach: the drone's target index, -1 if none
pinned          (B, N) bool    reach: the assignment was chosen by a human, keep it while active
waypoint        (B, N, D) f64  a human-set point the drone heads to (valid where waypoint_on)
waypoint_on     (B, N) bool
zone_sum        (B, N, D) f64  search: sum of positions of targets found in the drone's zone
zone_count      (B, N) i64     search: number of them (0: no local zone)
focus           (B, N, D) f64  what the distance term measures to (derived, see refresh_focus)
focus_valid     (B, N) bool
obstacles       (B, O, D) i64  obstacle centres
forbidden       (B, *padded)   bool map of forbidden cells, padded by ``pad`` on every side
known           (B, *padded)   what the drones know of it: ``forbidden`` itself, or with imperfect sensing
                               the team's map of sensed obstacles (``sensing``, world/sensing.py)
cycle           (B,) i64       completed cycles
crossed         (B, N) bool    cross task: the drone reached the goal rows and left the scene (see world/cross.py)
=============== ============== ==========================================================
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hybridnav.config import ScenarioConfig, from_mapping
from hybridnav.errors import HybridnavError

if TYPE_CHECKING:
    from hybridnav.world.sensing import TeamMap

ACTIVE, REACHED, ESCAPED = 0, 1, 2
TARGET_STATES = ("active", "reached", "escaped")

ACTION_NAMES = ("forward", "backward", "left", "right", "up", "down")
#: unit move per action: forward +y, backward -y, left -x, right +x, up +z, down -z
ACTION_DELTAS = np.array(
    [[0, 1, 0], [0, -1, 0], [-1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)

SNAPSHOT_FORMAT = "hybridnav.world/1"
#: security zones up to this many cells ((2r+1)^D) are precomputed once and stamped (see forbidden_map)
ZONE_STAMP_CELLS = 2**16


def pad_widths(cfg: ScenarioConfig) -> tuple[int, ...]:
    """Forbidden padding around the world so that any window or move index stays in bounds."""
    pad_xy = cfg.obs_size // 2 + cfg.move_length + 1
    if cfg.dims == 2:
        return (pad_xy, pad_xy)
    pad_z = (cfg.obs_levels // 2) * cfg.level_step + cfg.move_length + 1
    return (pad_xy, pad_xy, pad_z)


@dataclass
class World:
    """A batch of B worlds of one scenario.  See the module docstring for the arrays."""

    config: ScenarioConfig
    pos: np.ndarray
    alive: np.ndarray
    targets: np.ndarray
    t_state: np.ndarray
    reached_by: np.ndarray
    fleeing: np.ndarray
    assigned: np.ndarray
    pinned: np.ndarray
    waypoint: np.ndarray
    waypoint_on: np.ndarray
    zone_sum: np.ndarray
    zone_count: np.ndarray
    obstacles: np.ndarray
    cycle: np.ndarray
    rngs: list[np.random.Generator]
    crossed: np.ndarray = None  # type: ignore[assignment]  # (B, N) bool; None: none yet (zeros)
    focus: np.ndarray = field(init=False)
    focus_valid: np.ndarray = field(init=False)
    forbidden: np.ndarray = field(init=False)
    known: np.ndarray = field(init=False)
    sensing: "TeamMap | None" = field(init=False)

    def __post_init__(self) -> None:
        cfg = self.config
        if self.crossed is None:
            self.crossed = np.zeros(self.alive.shape, dtype=bool)
        self.pad = pad_widths(cfg)
        shape = tuple(s + 2 * p for s, p in zip(cfg.shape, self.pad))
        self.forbidden = np.ones((self.batch, *shape), dtype=bool)
        self.sensing = None
        for b in range(self.batch):
            self.rebuild_forbidden(b)
        from hybridnav.world.sensing import TeamMap, sensing_on  # here: sensing imports this module

        self.sensing = TeamMap(self) if sensing_on(cfg) else None
        self.known = self.forbidden if self.sensing is None else self.sensing.known
        self.focus = np.zeros(self.pos.shape, dtype=np.float64)
        self.focus_valid = np.zeros(self.alive.shape, dtype=bool)
        # Imported here: dynamics depends on this module.
        from hybridnav.world.dynamics import refresh_focus

        refresh_focus(self)

    def kernel_args(self) -> "KernelArgs":
        """Constant arguments of the compiled kernels, built once per world (see _kernels.py)."""
        k = self.__dict__.get("_kernel_args")
        if k is None or k.source is not self.forbidden:
            k = KernelArgs.build(self)
            self.__dict__["_kernel_args"] = k
        return k

    # ----- sizes ---------------------------------------------------------------------------
    @property
    def batch(self) -> int:
        return int(self.pos.shape[0])

    @property
    def n_drones(self) -> int:
        return int(self.pos.shape[1])

    @property
    def dims(self) -> int:
        return self.config.dims

    # ----- the forbidden map ----------------------------------------------------------------
    def rebuild_forbidden(self, b: int) -> None:
        """Recompute world b's forbidden cells: margins, outside, and obstacle security zones."""
        if self.config.task == "cross":
            from hybridnav.world.cross import crossing_forbidden  # the crossing's targets are walls too

            self.forbidden[b] = crossing_forbidden(self.config, self.obstacles[b], self.targets[b], self.t_state[b],
                                                   self.pad)
            return
        self.forbidden[b] = forbidden_map(self.config, self.obstacles[b], self.pad)
        if self.sensing is not None:
            self.sensing.rebuild(self, b)

    def is_forbidden(self, b: int, cell: np.ndarray | tuple[int, ...]) -> bool:
        """Whether a cell (unpadded coordinates) of world b is forbidden; outside the map is."""
        c = np.asarray(cell, dtype=np.int64)
        idx = c + np.asarray(self.pad)
        if np.any(idx < 0) or np.any(idx >= np.asarray(self.forbidden.shape[1:])):
            return True
        return bool(self.forbidden[(b, *idx)])

    def knows_forbidden(self, b: int, cell: np.ndarray | tuple[int, ...]) -> bool:
        """Whether the drones of world b know a cell (unpadded) to be forbidden (:attr:`known`); outside the map is."""
        c = np.asarray(cell, dtype=np.int64)
        idx = c + np.asarray(self.pad)
        if np.any(idx < 0) or np.any(idx >= np.asarray(self.known.shape[1:])):
            return True
        return bool(self.known[(b, *idx)])

    def free_mask(self, b: int) -> np.ndarray:
        """Unpadded boolean map of world b's free cells, shape ``config.shape``."""
        sl: tuple[Any, ...] = (b, *(slice(p, p + s) for p, s in zip(self.pad, self.config.shape)))
        return ~self.forbidden[sl]

    # ----- state queries --------------------------------------------------------------------
    def done(self) -> np.ndarray:
        """(B,) episode over: no active target, or no live drone (cross: no live drone)."""
        if self.config.task == "cross":
            from hybridnav.world.cross import done

            return done(self)
        return ~(self.t_state == ACTIVE).any(axis=1) | ~self.alive.any(axis=1)

    def success(self) -> np.ndarray:
        """(B,) every target reached (found); cross: every drone crossed."""
        if self.config.task == "cross":
            from hybridnav.world.cross import success

            return success(self)
        return (self.t_state == REACHED).all(axis=1)

    # ----- snapshots ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly, as plain JSON types (RNG state included)."""
        out = {
            "format": SNAPSHOT_FORMAT,
            "config": self.config.to_dict(),
            # "crossed" only where it can be set: other snapshots stay byte for byte what they were.
            "arrays": {name: getattr(self, name).tolist() for name in _STATE_ARRAYS
                       if name != "crossed" or self.config.task == "cross"},
            "rngs": [rng.bit_generator.state for rng in self.rngs],
        }
        if self.sensing is not None:
            out["sensing"] = self.sensing.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Any) -> "World":
        """Rebuild a world from :meth:`to_dict` output; refuses anything malformed."""
        if not isinstance(data, dict) or data.get("format") != SNAPSHOT_FORMAT:
            raise HybridnavError(f"not a world snapshot: expected format {SNAPSHOT_FORMAT!r}")
        cfg = from_mapping(data.get("config") or {}, source="snapshot config")
        arrays = data.get("arrays")
        if not isinstance(arrays, dict):
            raise HybridnavError("world snapshot has no 'arrays' table")
        values = check_state_arrays(arrays, cfg)
        B = values["cycle"].shape[0]
        N = cfg.n_drones
        rngs = rngs_from_states(data.get("rngs"), B, "world snapshot")
        world = cls(config=cfg, rngs=rngs, **values)
        if world.sensing is not None:
            world.sensing.load(data.get("sensing"), world)
        pad = np.asarray(world.pad)
        live = values["pos"][values["alive"]]
        if live.size:
            idx = live + pad
            inside = np.all((idx >= 0) & (idx < np.asarray(world.forbidden.shape[1:])), axis=-1)
            if not inside.all():
                raise HybridnavError("world snapshot has a live drone outside the world")
        for b in range(B):
            for n in range(N):
                if world.alive[b, n] and world.is_forbidden(b, world.pos[b, n]):
                    raise HybridnavError(f"world snapshot has live drone {n} inside a forbidden cell")
        return world

    def copy(self) -> "World":
        return World.from_dict(self.to_dict())


def check_state_arrays(arrays: dict[str, Any], cfg: ScenarioConfig) -> dict[str, np.ndarray]:
    """A snapshot's arrays table as numpy arrays of B >= 1 worlds of ``cfg``, refused (HybridnavError)
    unless every array is there with its dtype and shape and values in range (a world's other checks,
    such as live drones on free cells, need its forbidden map: :meth:`World.from_dict`)."""
    values: dict[str, np.ndarray] = {}
    for name, (dtype, _tail) in _STATE_ARRAYS.items():
        if name in _NEWER_ARRAYS and name not in arrays:
            continue  # a snapshot from before the array: filled below, once B is known
        if name not in arrays:
            raise HybridnavError(f"world snapshot lacks array {name!r}")
        try:
            a = np.asarray(arrays[name], dtype=dtype)
        except (TypeError, ValueError, OverflowError):
            raise HybridnavError(f"world snapshot array {name!r} is not numeric") from None
        values[name] = a
    B = values["cycle"].shape[0] if values["cycle"].ndim == 1 else -1
    N, T, O, D = cfg.n_drones, cfg.n_targets, cfg.n_obstacles, cfg.dims
    sizes = {"B": B, "N": N, "T": T, "O": O, "D": D}
    for name, fill in _NEWER_ARRAYS.items():
        if name not in values:
            values[name] = np.full(tuple(max(sizes[t], 0) for t in _STATE_ARRAYS[name][1]), fill,
                                   dtype=_STATE_ARRAYS[name][0])
    for name, (_dtype, tail) in _STATE_ARRAYS.items():
        want = tuple(sizes[t] for t in tail)
        if values[name].size == 0 and B >= 1 and 0 in want:
            # JSON keeps no shape for empty arrays ([[], []] for B worlds without obstacles).
            values[name] = values[name].reshape(want)
        if B < 1 or values[name].shape != want:
            raise HybridnavError(f"world snapshot array {name!r} has shape {values[name].shape}, "
                                 f"expected {want} for this scenario")
    if not np.all(np.isfinite(values["waypoint"])) or not np.all(np.isfinite(values["zone_sum"])):
        raise HybridnavError("world snapshot holds non-finite coordinates")
    if np.any((values["t_state"] < 0) | (values["t_state"] > 2)):
        raise HybridnavError("world snapshot target state must be 0, 1 or 2")
    if np.any(values["assigned"] >= T) or np.any(values["assigned"] < -1):
        raise HybridnavError(f"world snapshot assigned target must be -1..{T - 1}")
    return values


@dataclass(frozen=True)
class KernelArgs:
    """Views and packed parameters the compiled kernels take (numba's call cost grows per argument)."""

    source: np.ndarray        # the world's forbidden array these were built from
    fb: np.ndarray            # forbidden map as (B, X, Y, Z): a view, Z = 1 in 2D
    known_fb: np.ndarray      # what the drones know of it (World.known; fb itself under full knowledge), as fb
    pad: np.ndarray           # (3,) int64
    obs_iparams: np.ndarray   # S, C (map channels), L, capture radius, show targets, manhattan, distance term on,
    #                           offset planes on
    obs_fparams: np.ndarray   # distance scale, term limit, 1 / width, 1 / height
    step_iparams: np.ndarray  # see step_kernel
    step_fparams: np.ndarray  # target reward, obstacle penalty, distance scale
    fused_iparams: np.ndarray  # pad, step_iparams, obs_iparams (step_observe_kernel)
    fused_fparams: np.ndarray  # step_fparams, obs_fparams

    @staticmethod
    def build(world: "World") -> "KernelArgs":
        from hybridnav.world.observe import TERM_LIMIT

        cfg = world.config
        fb = world.forbidden if cfg.dims == 3 else world.forbidden[..., None]
        known_fb = fb if world.known is world.forbidden else world.known if cfg.dims == 3 else world.known[..., None]
        pad = np.array(tuple(world.pad) + ((0,) if cfg.dims == 2 else ()), dtype=np.int64)
        # The observation kernel's "L" is the altitude between its levels (move_length in the paper's view).
        ip = np.array([cfg.obs_size, cfg.obs_level_channels, cfg.level_step, cfg.capture_radius,
                       cfg.task == "reach", cfg.distance == "manhattan", cfg.reward_distance, cfg.obs_target_offset],
                      dtype=np.int64)
        fp = np.array([cfg.distance_scale, TERM_LIMIT, 1.0 / cfg.width, 1.0 / cfg.height], dtype=np.float64)
        sp = np.array([cfg.n_actions, cfg.move_length,
                       cfg.detect_radius if cfg.task == "search" else cfg.capture_radius, cfg.capture_radius,
                       # "search" tells the kernel not to assign targets: a crossing drone flies to its goal
                       cfg.task != "reach", cfg.target_motion == "flee", cfg.flee_period, cfg.margin,
                       cfg.distance == "manhattan", cfg.reward_target, cfg.reward_obstacle, cfg.reward_distance],
                      dtype=np.int64)
        sf = np.array([cfg.target_reward, cfg.obstacle_penalty, cfg.distance_scale], dtype=np.float64)
        return KernelArgs(source=world.forbidden, fb=fb, known_fb=known_fb, pad=pad, obs_iparams=ip, obs_fparams=fp,
                          step_iparams=sp, step_fparams=sf, fused_iparams=np.concatenate([pad, sp, ip]),
                          fused_fparams=np.concatenate([sf, fp]))


#: state arrays that a snapshot stores: name -> (dtype, shape in symbols)
_STATE_ARRAYS: dict[str, tuple[Any, tuple[str, ...]]] = {
    "pos": (np.int64, ("B", "N", "D")),
    "alive": (bool, ("B", "N")),
    "targets": (np.int64, ("B", "T", "D")),
    "t_state": (np.int8, ("B", "T")),
    "reached_by": (np.int64, ("B", "T")),
    "fleeing": (bool, ("B",)),
    "assigned": (np.int64, ("B", "N")),
    "pinned": (bool, ("B", "N")),
    "waypoint": (np.float64, ("B", "N", "D")),
    "waypoint_on": (bool, ("B", "N")),
    "zone_sum": (np.float64, ("B", "N", "D")),
    "zone_count": (np.int64, ("B", "N")),
    "obstacles": (np.int64, ("B", "O", "D")),
    "cycle": (np.int64, ("B",)),
    "crossed": (bool, ("B", "N")),
}
#: arrays added after snapshots were first written, and the value an older snapshot without one meant
_NEWER_ARRAYS: dict[str, Any] = {"crossed": False}


@functools.lru_cache(maxsize=32)
def _zone_stamp(r: float, dims: int) -> np.ndarray:
    """The disc (2D) or ball (3D) of radius r as a boolean (2 floor(r) + 1)^dims block (read-only)."""
    ri = int(np.floor(r))
    offs = np.arange(-ri, ri + 1)
    grids = np.meshgrid(*([offs] * dims), indexing="ij")
    zone = np.asarray(sum(g * g for g in grids) <= r * r)
    zone.flags.writeable = False
    return zone


def rngs_from_states(states: Any, B: int, where: str) -> list[np.random.Generator]:
    """One generator per world from the PCG64 states a snapshot holds; anything else is refused,
    naming ``where`` (e.g. "world snapshot", "world snapshot 'sensing.rngs'")."""
    if not isinstance(states, list) or len(states) != B:
        raise HybridnavError(f"{where} needs one RNG state per world")
    rngs = []
    for st in states:
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = st
        except (TypeError, ValueError, KeyError, OverflowError):
            raise HybridnavError(f"{where} holds an RNG state that is not a PCG64 state") from None
        rngs.append(rng)
    return rngs


def forbidden_map(cfg: ScenarioConfig, obstacles: np.ndarray, pad: tuple[int, ...]) -> np.ndarray:
    """Padded boolean map: True outside the world, in the margins and in every security zone."""
    shape = tuple(s + 2 * p for s, p in zip(cfg.shape, pad))
    fb = np.ones(shape, dtype=bool)
    inner = [slice(p + cfg.margin, p + s - cfg.margin) for p, s in zip(pad[:2], cfg.shape[:2])]
    if cfg.dims == 3:
        inner.append(slice(pad[2] + cfg.margin_z, pad[2] + cfg.depth - cfg.margin_z))
    fb[tuple(inner)] = False
    r = cfg.obstacle_radius
    ri = int(np.floor(r))
    # Small zones (every shipped scenario): one disc/ball stamped at each obstacle.  A large one is
    # computed over each obstacle's clipped window instead: the full (2r+1)^D grid of a 3D radius
    # of 200 is 64 M cells (seconds and gigabytes per obstacle, for a ball mostly outside the map).
    zone = _zone_stamp(r, cfg.dims) if (2 * ri + 1) ** cfg.dims <= ZONE_STAMP_CELLS else None
    from hybridnav.world import _kernels  # here: _kernels imports this module

    if zone is not None and _kernels.HAVE_NUMBA and len(obstacles):
        # One compiled pass (a VecEnv reset spent ~80 us per world in the per-obstacle slicing).
        centres = np.zeros((len(obstacles), 3), dtype=np.int64)
        centres[:, : cfg.dims] = np.asarray(obstacles, dtype=np.int64)[:, : cfg.dims] + np.asarray(pad[: cfg.dims])
        _kernels.stamp_zones_kernel(fb if cfg.dims == 3 else fb[..., None], centres,
                                    zone if cfg.dims == 3 else zone[..., None])
        return fb
    for c in obstacles:
        centre = [int(c[i]) + pad[i] for i in range(cfg.dims)]
        # Clip the disc/ball where it would leave the padded map (a large radius near an edge).
        dst = tuple(slice(max(m - ri, 0), min(m + ri + 1, shape[i])) for i, m in enumerate(centre))
        if not all(d.stop > d.start for d in dst):
            continue
        if zone is not None:
            fb[dst] |= zone[tuple(slice(d.start - m + ri, d.stop - m + ri) for d, m in zip(dst, centre))]
        else:
            # Squared distance from per-axis offsets broadcast against each other (an open grid).
            d2 = sum((np.arange(d.start, d.stop) - m).reshape([-1 if a == i else 1 for a in range(cfg.dims)]) ** 2
                     for i, (d, m) in enumerate(zip(dst, centre)))
            fb[dst] |= d2 <= r * r
    return fb
