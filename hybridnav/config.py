"""Scenario configuration: one frozen, validated dataclass per mission.

A scenario is read from TOML (``hybridnav/scenarios/<name>.toml`` or any path) or built in code.
Every field has a default taken from the paper where it speaks, and a documented choice of ours
where it is silent (see ``FIELD_DOCS``).  Every way a user can get a value wrong raises
:class:`ConfigError` naming the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from hybridnav import checks
from hybridnav.errors import ConfigError

SCENARIO_DIR = Path(__file__).parent / "scenarios"

TASKS = ("reach", "search", "cross")
TARGET_MOTIONS = ("static", "flee")
DISTANCES = ("manhattan", "euclidean")
DRONE_STARTS = ("random", "corner")
#: imperfect sensing (world/sensing.py): what the drones know of the obstacles, how a search target is found
OBSTACLE_KNOWLEDGE = ("full", "sensed")
TARGET_DETECTIONS = ("certain", "falloff")
#: the sensing fields and their "off" values (today's full knowledge); at those values a config's
#: to_dict leaves them out, so snapshots and state files stay as they were
SENSING_OFF: dict[str, Any] = {"obstacle_knowledge": "full", "sensing_range": 8, "sensing_prob": 1.0,
                               "sensing_sure_range": 0, "target_detection": "certain"}
#: at most this many cells in a world (width x height x depth): 2000 x 2000 in 2D, 400 x 400 x 400 in 3D
MAX_CELLS = 2**26
#: scenario files larger than this are refused unread (the shipped ones are under 2 KB)
MAX_SCENARIO_BYTES = 1024 * 1024
#: fields that only mean something in 3D; a 2D scenario file that sets one is refused
THREE_D_ONLY = ("depth", "margin_z", "obs_levels", "obs_level_step")
#: fields that only mean something in 2D; a 3D scenario that sets one is refused
TWO_D_ONLY = ("obs_target_offset",)
#: the wind's fields (hybridnav/world/wind.py); all at their defaults, the wind is off
WIND_FIELDS = ("wind_speed", "wind_direction", "wind_gust_prob", "wind_gust_cells", "wind_gust_spread")


@dataclass(frozen=True)
class ScenarioConfig:
    """One mission: world size, objects, dynamics, rewards and episode limits.

    Coordinates are integer cells: x in [0, width), y in [0, height), z in [0, depth) (3D only).
    "Forward" is +y, "right" is +x, "up" is +z; targets flee toward y = 0 (the bottom edge).
    """

    name: str = "custom"
    description: str = ""
    task: str = "reach"
    dims: int = 2
    width: int = 200
    height: int = 200
    depth: int = 30
    margin: int = 10
    margin_z: int = 2
    n_drones: int = 2
    n_targets: int = 4
    n_obstacles: int = 0
    obstacle_radius: float = 7.0
    move_length: int = 2
    capture_radius: int = 1
    detect_radius: int = 5
    target_motion: str = "static"
    flee_period: int = 2
    flee_period_told: int = 0
    n_groups: int = 1
    group_frac: float = 0.2
    drone_start: str = "random"
    near_border_frac: float = 0.0
    reward_target: bool = True
    reward_obstacle: bool = True
    reward_distance: bool = True
    target_reward: float = 1.0
    obstacle_penalty: float = 1.0
    distance: str = "manhattan"
    distance_scale: float = 20.0
    obs_size: int = 20
    obs_levels: int = 3
    obs_level_step: int = 0
    obs_target_offset: bool = False
    max_cycles: int = 200
    wind_speed: float = 0.0
    wind_direction: float = 0.0
    wind_gust_prob: float = 0.0
    wind_gust_cells: int = 1
    wind_gust_spread: float = 45.0
    obstacle_knowledge: str = "full"
    sensing_range: int = 8
    sensing_prob: float = 1.0
    sensing_sure_range: int = 0
    target_detection: str = "certain"
    paper: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        _validate(self)

    # ----- derived quantities -------------------------------------------------------------
    @property
    def n_actions(self) -> int:
        """4 in 2D (forward, backward, left, right), 6 in 3D (plus up, down)."""
        return 4 if self.dims == 2 else 6

    @property
    def obs_level_channels(self) -> int:
        """The map channels: 1 in 2D; in 3D one per altitude level seen (``obs_levels``)."""
        return 1 if self.dims == 2 else self.obs_levels

    @property
    def obs_channels(self) -> int:
        """The map channels, then (2D, ``obs_target_offset``) the two planes of the focus's offset."""
        return self.obs_level_channels + (2 if self.obs_target_offset else 0)

    @property
    def level_step(self) -> int:
        """3D: altitude in cells between two observed levels (``obs_level_step``; 0 means ``move_length``)."""
        return self.obs_level_step or self.move_length

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        return (self.obs_channels, self.obs_size, self.obs_size)

    @property
    def shape(self) -> tuple[int, ...]:
        """World extent in cells: (width, height) or (width, height, depth)."""
        return (self.width, self.height) if self.dims == 2 else (self.width, self.height, self.depth)

    def replace(self, **overrides: Any) -> "ScenarioConfig":
        """A copy with some fields changed (validated like any config)."""
        unknown = sorted(set(overrides) - {f.name for f in fields(self)})
        if unknown:
            raise ConfigError(f"unknown scenario field {unknown[0]!r}; allowed: {', '.join(field_names())}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict (round-trips through :func:`from_mapping`)."""
        d = dataclasses.asdict(self)
        d["paper"] = dict(self.paper)
        if self.dims == 2:
            for key in THREE_D_ONLY:
                del d[key]
        # Off (the paper's view) is left out, so every card and record from before the field reads the same.
        for key in TWO_D_ONLY:
            if not d[key]:
                del d[key]
        if not self.wind_on:
            for key in WIND_FIELDS:   # a scenario without wind writes what it wrote before wind existed
                del d[key]
        for key, off in SENSING_OFF.items():
            if d[key] == off:
                del d[key]
        if not self.flee_period_told:   # the true period told, as before the field existed
            del d["flee_period_told"]
        return d

    @property
    def wind_on(self) -> bool:
        """Whether wind moves the drones after their actions (see hybridnav/world/wind.py)."""
        return self.wind_speed > 0 or self.wind_gust_prob > 0


FIELD_DOCS: dict[str, str] = {
    "name": "scenario name (the TOML file's stem for shipped scenarios)",
    "description": "one line shown by `hybridnav scenarios`",
    "task": "'reach' (targets known) or 'search' (targets unknown, found within detect_radius); 'cross': every "
            "drone starts on the bottom edge and must reach the top one, the targets' capture cells being forbidden "
            "(hybridnav/world/cross.py)",
    "dims": "2 or 3",
    "width": "cells along x (paper: 200)",
    "height": "cells along y (paper: 200)",
    "depth": "cells along z, 3D only (ours: 30; the paper does not give it)",
    "margin": "forbidden border margin in x and y, cells (ours: 10)",
    "margin_z": "forbidden margin at ground and ceiling, 3D only (ours: 2)",
    "n_drones": "drones (paper: 2)",
    "n_targets": "targets (paper: 4)",
    "n_obstacles": "obstacles, each a forbidden disc (2D) or ball (3D) — its security zone",
    "obstacle_radius": "security-zone radius in cells (ours: 7)",
    "move_length": "cells per action; calibrated so the oracle finishes reach2d in 200 cycles (ours: 2)",
    "capture_radius": "a target is reached when every coordinate is within this many cells (ours: 1)",
    "detect_radius": "search: a target is found when within this Chebyshev distance (ours: 5)",
    "target_motion": "'static' or 'flee' (toward y = 0; a target entering the bottom margin escapes)",
    "flee_period": "a fleeing target moves one cell every this many cycles (ours: 2)",
    "flee_period_told": "the flee period the drones' planner is told (0: the true flee_period); robustness rows "
                        "tell it another one than the world's",
    "n_groups": "search: groups of targets, each in a square zone of group_frac of the world (paper: 1-4)",
    "group_frac": "search: side of a group zone as a fraction of width/height (paper: 0.2)",
    "drone_start": "'random' free cells, or 'corner': a row at the bottom-left of the free area",
    "near_border_frac": "fraction of reach targets placed within 3 cells of the margin (training aid)",
    "reward_target": "reward term +T: target_reward per target reached/found",
    "reward_obstacle": "reward term -O: obstacle_penalty when the drone hits a forbidden cell",
    "reward_distance": "reward term -dD: minus the change of distance to the drone's focus / distance_scale",
    "target_reward": "value of T (paper: 1)",
    "obstacle_penalty": "value of O (paper: 1)",
    "distance": "'manhattan' (the paper's alternative paths) or 'euclidean'",
    "distance_scale": "cells of distance worth one unit of reward (ours: 20, the observation width)",
    "obs_size": "side of the local observation window (paper: 20)",
    "obs_levels": "3D: altitude levels seen, one channel each, spaced obs_level_step apart (ours: 3)",
    "obs_level_step": "3D: cells of altitude between observed levels; 0 = move_length, the paper's view (the levels "
                      "an up/down move lands on); 1 shows every altitude a vertical move passes, so its mask is exact",
    "obs_target_offset": "2D: two more observation planes, each cell the drone's offset to its focus along x and y "
                         "divided by the world's width and height (clipped to +-0.9): where the target lies beyond "
                         "the window, which the Manhattan map's quadrant does not say (ours; false = the paper's view)",
    "max_cycles": "episode limit in cycles (paper: 200 for reach)",
    "wind_speed": "steady wind in cells per cycle, applied after the drones' actions (0: none; at most 2); "
                  "a fraction is realised by rounding the wind's total drift, one cell at a time",
    "wind_direction": "where the wind blows to, degrees counter-clockwise from +x (0: toward +x, 90: toward +y); "
                      "horizontal in 3D",
    "wind_gust_prob": "probability per drone per cycle of a gust (seeded by the world's RNG); 0: no gusts",
    "wind_gust_cells": "a gust's push in cells (1-5), on top of the steady wind",
    "wind_gust_spread": "a gust blows within this many degrees either side of wind_direction (0-180, ours: 45)",
    "obstacle_knowledge": "'full' (every obstacle known from the start, the paper) or 'sensed': an obstacle is known "
                          "once a drone has sensed it, and the team shares what it sensed (a flight into an unsensed "
                          "zone is still a hit)",
    "sensing_range": "sensed knowledge: a drone senses an obstacle whose security zone is within this many cells "
                     "(Euclidean, from the zone's edge; ours: 8, 4 moves of 2 cells; 0.8 of the window's half-width)",
    "sensing_prob": "sensed knowledge, the weather: the chance per cycle that a drone senses an obstacle in range "
                    "(1: clear weather)",
    "sensing_sure_range": "sensed knowledge: a zone whose edge is within this many cells of a drone is sensed for "
                          "certain, whatever the weather (a close-range sensor; 0: none, every look is a chance; "
                          "ours: 2, one move, so no drone can enter a zone before it is known)",
    "target_detection": "search: 'certain' (found once within detect_radius, the paper) or 'falloff': found per "
                        "drone and cycle with chance 1 - d / (detect_radius + 1) at Chebyshev distance d",
    "paper": "the paper's figures for this row (informational, used by the report)",
}


def field_names() -> list[str]:
    return [f.name for f in fields(ScenarioConfig)]


def _check_int(cfg: ScenarioConfig, name: str, lo: int, hi: int) -> None:
    # A numpy integer (a field set from an array) is accepted and stored as a plain int.
    object.__setattr__(cfg, name, checks.integer(name, getattr(cfg, name), lo, hi, error=ConfigError))


def _check_float(cfg: ScenarioConfig, name: str, lo: float, hi: float, *, open_lo: bool = False) -> None:
    v = getattr(cfg, name)
    checks.number(name, v, lo, hi, open_lo=open_lo, error=ConfigError)
    if not isinstance(v, (int, float)):
        object.__setattr__(cfg, name, float(v))  # a numpy float, stored as a plain one


def _check_choice(cfg: ScenarioConfig, name: str, allowed: tuple[str, ...]) -> None:
    checks.choice(name, getattr(cfg, name), allowed, error=ConfigError)


def _validate(cfg: ScenarioConfig) -> None:
    for name in ("name", "description"):
        if not isinstance(getattr(cfg, name), str):
            raise ConfigError(f"{name} must be a string, got {getattr(cfg, name)!r}")
    _check_choice(cfg, "task", TASKS)
    _check_int(cfg, "dims", 2, 3)
    for name in ("width", "height"):
        _check_int(cfg, name, 8, 2000)
    _check_int(cfg, "depth", 1, 400)
    _check_int(cfg, "margin", 0, 500)
    _check_int(cfg, "margin_z", 0, 100)
    _check_int(cfg, "n_drones", 1, 64)
    _check_int(cfg, "n_targets", 1, 256)
    _check_int(cfg, "n_obstacles", 0, 256)
    _check_float(cfg, "obstacle_radius", 0.0, 200.0)
    _check_int(cfg, "move_length", 1, 10)
    _check_int(cfg, "capture_radius", 0, 20)
    _check_int(cfg, "detect_radius", 0, 100)
    _check_choice(cfg, "target_motion", TARGET_MOTIONS)
    _check_int(cfg, "flee_period", 1, 1000)
    _check_int(cfg, "flee_period_told", 0, 1000)
    _check_int(cfg, "n_groups", 1, 64)
    _check_float(cfg, "group_frac", 0.0, 1.0, open_lo=True)
    _check_choice(cfg, "drone_start", DRONE_STARTS)
    _check_float(cfg, "near_border_frac", 0.0, 1.0)
    for name in ("reward_target", "reward_obstacle", "reward_distance"):
        object.__setattr__(cfg, name, checks.boolean(name, getattr(cfg, name), error=ConfigError))
    _check_float(cfg, "target_reward", 0.0, 1000.0)
    _check_float(cfg, "obstacle_penalty", 0.0, 1000.0)
    _check_choice(cfg, "distance", DISTANCES)
    _check_float(cfg, "distance_scale", 0.0, 1e6, open_lo=True)
    _check_int(cfg, "obs_size", 4, 64)
    if cfg.obs_size % 2:
        raise ConfigError(f"obs_size must be even (the drone sits at index obs_size//2), got {cfg.obs_size}")
    _check_int(cfg, "obs_levels", 1, 9)
    if cfg.obs_levels % 2 == 0:
        raise ConfigError(f"obs_levels must be odd (the drone's own level in the middle), got {cfg.obs_levels}")
    _check_int(cfg, "obs_level_step", 0, cfg.move_length if isinstance(cfg.move_length, int) else 10)
    if cfg.obs_level_step and cfg.move_length % cfg.obs_level_step:
        raise ConfigError(f"obs_level_step must divide move_length {cfg.move_length} (so the level an up/down move "
                          f"lands on is in view) or be 0, got {cfg.obs_level_step}")
    if cfg.dims == 3 and (cfg.obs_levels // 2) * cfg.level_step < cfg.move_length:
        raise ConfigError(f"obs_levels {cfg.obs_levels} at obs_level_step {cfg.obs_level_step} do not reach the level "
                          f"an up/down move of {cfg.move_length} cells lands on: use obs_levels >= "
                          f"{2 * (cfg.move_length // cfg.level_step) + 1}")
    object.__setattr__(cfg, "obs_target_offset",
                       checks.boolean("obs_target_offset", cfg.obs_target_offset, error=ConfigError))
    if cfg.dims == 3 and cfg.obs_target_offset:
        raise ConfigError("obs_target_offset applies to 2D worlds only (3D sees its detours with obs_level_step); "
                          "set dims = 2 or remove it")
    _check_int(cfg, "max_cycles", 1, 1_000_000)
    _check_float(cfg, "wind_speed", 0.0, 2.0)
    _check_float(cfg, "wind_direction", 0.0, 360.0)
    _check_float(cfg, "wind_gust_prob", 0.0, 1.0)
    _check_int(cfg, "wind_gust_cells", 1, 5)
    _check_float(cfg, "wind_gust_spread", 0.0, 180.0)
    _check_choice(cfg, "obstacle_knowledge", OBSTACLE_KNOWLEDGE)
    _check_int(cfg, "sensing_range", 0, 2000)
    _check_float(cfg, "sensing_prob", 0.0, 1.0)
    _check_int(cfg, "sensing_sure_range", 0, 2000)
    if cfg.sensing_sure_range > cfg.sensing_range:
        raise ConfigError(f"sensing_sure_range {cfg.sensing_sure_range} must be <= sensing_range "
                          f"{cfg.sensing_range} (the certain range lies inside the sensing range)")
    _check_choice(cfg, "target_detection", TARGET_DETECTIONS)
    if not isinstance(cfg.paper, Mapping):
        raise ConfigError("paper must be a table of the paper's figures")
    # Cross-field checks: the free interior must exist and hold the drones.
    for name, size in (("width", cfg.width), ("height", cfg.height)):
        if size - 2 * cfg.margin < 1:
            raise ConfigError(f"margin {cfg.margin} leaves no free cells along {name} {size}; "
                              f"margin must be < {name}/2")
    cells = cfg.width * cfg.height * (cfg.depth if cfg.dims == 3 else 1)
    if cells > MAX_CELLS:
        # Each field is in range, but together they would need gigabytes (2000 x 2000 x 400 is 1.6 G
        # cells; the forbidden map alone is a byte per cell, rebuilt on every load and history jump).
        dims = f"{cfg.width} x {cfg.height}" + (f" x {cfg.depth}" if cfg.dims == 3 else "")
        raise ConfigError(f"a world of {dims} = {cells} cells is over the limit of {MAX_CELLS}; "
                          "use a smaller width, height or depth")
    free = (cfg.width - 2 * cfg.margin) * (cfg.height - 2 * cfg.margin)
    if cfg.dims == 3:
        if cfg.depth - 2 * cfg.margin_z < 1:
            raise ConfigError(f"margin_z {cfg.margin_z} leaves no free cells along depth {cfg.depth}; "
                              "margin_z must be < depth/2")
        free *= cfg.depth - 2 * cfg.margin_z
    if cfg.n_drones > free:
        raise ConfigError(f"n_drones {cfg.n_drones} is more than the {free} free cells of the world")
    if cfg.task == "search" and cfg.n_groups > cfg.n_targets:
        raise ConfigError(f"n_groups {cfg.n_groups} must be <= n_targets {cfg.n_targets}")
    if cfg.task == "cross":
        _check_crossing(cfg)


def crossing_rows(cfg: ScenarioConfig) -> tuple[int, int, int, int]:
    """The crossing task's rows along y: ``(start, goal, obstacle_lo, obstacle_hi)``.  Drones start on row
    ``start`` (the first free row); a drone has crossed once it is on a row >= ``goal`` (the last
    ``move_length`` free rows, so a forward move never jumps over them); obstacle centres lie in
    ``[obstacle_lo, obstacle_hi]``, so that no security zone touches the start row or the goal rows."""
    start, goal = cfg.margin, cfg.height - cfg.margin - cfg.move_length
    ri = int(cfg.obstacle_radius)
    return start, goal, start + ri + 1, goal - ri - 1


def _check_crossing(cfg: ScenarioConfig) -> None:
    """A crossing that can be posed: a start row below the goal rows, room on it for every drone, and
    room for obstacles whose zones leave both edges free (what a random world could still block is
    the middle: the oracle's success shows it)."""
    start, goal, lo, hi = crossing_rows(cfg)
    if goal <= start:
        raise ConfigError(f"task 'cross' needs a start row below the goal rows: height {cfg.height} less "
                          f"2 x margin {cfg.margin} must be more than move_length {cfg.move_length}")
    if cfg.n_drones > cfg.width - 2 * cfg.margin:
        raise ConfigError(f"task 'cross': n_drones {cfg.n_drones} do not fit on the start edge's "
                          f"{cfg.width - 2 * cfg.margin} free cells (width less 2 x margin)")
    if cfg.n_obstacles and lo > hi:
        raise ConfigError(f"task 'cross': obstacle_radius {cfg.obstacle_radius} leaves no free edge: a security "
                          f"zone between the start row {start} and the goal rows from {goal} would cover one of "
                          "them; use a smaller obstacle_radius or margin, or a larger height")


def from_mapping(data: Mapping[str, Any], *, source: str = "scenario") -> ScenarioConfig:
    """Build a config from a parsed TOML/JSON table, refusing unknown keys."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a table of scenario fields")
    allowed = set(field_names())
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown key {key!r}; allowed keys: {', '.join(field_names())}")
    if data.get("dims", 2) == 2:
        for key in THREE_D_ONLY:
            if key in data:
                raise ConfigError(f"{source}: {key} applies to 3D worlds only; set dims = 3 or remove it")
    try:
        return ScenarioConfig(**dict(data))
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def load_toml(path: str | Path) -> ScenarioConfig:
    """Read one scenario file; its name defaults to the file's stem."""
    p = Path(path)
    # is_file first: a pipe or a device (a "x.toml" FIFO, /dev/zero) would block or never end.
    if not p.is_file():
        raise ConfigError(f"cannot read scenario file {str(p)!r}: not an existing regular file")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_SCENARIO_BYTES + 1)
        if len(raw) > MAX_SCENARIO_BYTES:
            raise ConfigError(f"scenario file {str(p)!r} is over {MAX_SCENARIO_BYTES} bytes; a scenario is a few "
                              "lines of TOML")
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cannot read scenario file {str(p)!r}: {e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p.name}: not valid TOML: {e}") from None
    except RecursionError:   # tomllib parses nested arrays and tables recursively
        raise ConfigError(f"{p.name}: not valid TOML: arrays or tables nested too deeply") from None
    data.setdefault("name", p.stem)
    return from_mapping(data, source=p.name)


def scenario_names() -> list[str]:
    """Names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_file(scenario: "str | Path") -> Path:
    """The TOML file a scenario given as a shipped name or a path is read from (a name first)."""
    s = str(scenario)
    candidate = SCENARIO_DIR / f"{s}.toml"
    if candidate.is_file():
        return candidate
    if s.endswith(".toml") or Path(s).is_file():
        return Path(s)
    raise ConfigError(f"unknown scenario {s!r}; shipped scenarios: {', '.join(scenario_names())} "
                      "(or give a path to a .toml file)")


def load_scenario(scenario: "str | Path | ScenarioConfig", **overrides: Any) -> ScenarioConfig:
    """Resolve a scenario given as a shipped name, a TOML path, or a config; apply overrides."""
    if isinstance(scenario, ScenarioConfig):
        cfg = scenario
    elif isinstance(scenario, (str, Path)):
        cfg = load_toml(scenario_file(scenario))
    else:
        raise ConfigError(f"scenario must be a name, a path or a ScenarioConfig, got {type(scenario).__name__}")
    return cfg.replace(**overrides) if overrides else cfg
