"""The supervisor's manual edits on a world: move a drone, choose where it heads.

Each edit checks its arguments against the world first (a refused edit changes nothing, and the
refusal says what is allowed), then changes the world and returns the ``manual``
:class:`~hybridnav.agents.Decision` the history records for it.  Resetting the drone's controller
memory and recording the frame are the :class:`~hybridnav.session.Session`'s part.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from hybridnav.agents import Decision
from hybridnav.checks import integer, is_integer
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTIVE, REACHED, World, refresh_focus


def fmt_cell(cell: Iterable[Any]) -> str:
    return "(" + ", ".join(f"{int(v)}" for v in cell) + ")"


def check_drone(world: World, drone: Any) -> int:
    """``drone`` as the index of a live drone of ``world`` (a lost one cannot be edited)."""
    i = integer("drone", drone, 0, world.n_drones - 1)
    if not world.alive[0, i]:
        raise HybridnavError(f"drone {i} hit an obstacle and left the scene; go back in the history "
                             "to a state before the hit to edit it")
    return i


def check_free_cell(world: World, value: Any, what: str) -> np.ndarray:
    """``value`` (D numbers, rounded to the nearest cell) as a cell a drone may stand on: inside the
    world, outside the border margin and every security zone.  ``what`` names it in a refusal."""
    cfg = world.config
    D = cfg.dims
    wanted = f"{what} must be {D} numbers (x, y{', z' if D == 3 else ''}), got {value!r}"
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise HybridnavError(wanted)
    try:
        coords = [float(v) for v in value]
    except (TypeError, ValueError):
        raise HybridnavError(wanted) from None
    if len(coords) != D or any(isinstance(v, bool) for v in value):
        raise HybridnavError(wanted)
    if not all(math.isfinite(v) for v in coords):
        raise HybridnavError(f"{what} must be finite numbers, got {value!r}")
    ints = [int(round(v)) for v in coords]
    names = "xyz"
    # Range-check the Python ints first: a huge finite value (9.2e18) does not fit an int64.
    for a, size in enumerate(cfg.shape):
        if not 0 <= ints[a] < size:
            shown = "(" + ", ".join(f"{v:g}" for v in coords) + ")"
            raise HybridnavError(f"{what} {shown} is outside the world: {names[a]} must be in [0, {size - 1}]")
    cell = np.array(ints, dtype=np.int64)
    for a in range(D):
        m = cfg.margin if a < 2 else cfg.margin_z
        size = cfg.shape[a]
        if not m <= cell[a] < size - m:
            raise HybridnavError(f"{what} {fmt_cell(cell)} is in the forbidden border margin: {names[a]} must be "
                                 f"in [{m}, {size - m - 1}]")
    if world.is_forbidden(0, cell):
        obs = world.obstacles[0]
        k = int(np.argmin(((obs - cell) ** 2).sum(axis=1))) if len(obs) else -1
        where = f" of obstacle {k} at {fmt_cell(obs[k])}" if k >= 0 else ""
        raise HybridnavError(f"{what} {fmt_cell(cell)} is inside the security zone{where} "
                             f"(radius {cfg.obstacle_radius:g}); choose a free cell")
    return cell


def move_drone(world: World, drone: int, position: Sequence[float]) -> Decision:
    """Put live drone ``drone`` on the free cell nearest ``position``."""
    cell = check_free_cell(world, position, "position")
    world.pos[0, drone] = cell
    refresh_focus(world)
    return Decision(-1, "manual", tuple(float(v) for v in cell), f"moved by the supervisor to {fmt_cell(cell)}")


def set_target(world: World, drone: int, target: int | Sequence[float] | None) -> Decision:
    """Where live drone ``drone`` heads: an active target's index (reach: pinned while it is
    active), a free point (a waypoint until within ``capture_radius``), or ``None`` (the navigator
    chooses again)."""
    cfg = world.config
    tgt: tuple[float, ...] | None
    if target is None:
        world.pinned[0, drone] = False
        world.waypoint_on[0, drone] = False
        reason = "target choice handed back to the navigator"
        tgt = None
    elif is_integer(target):
        t = int(target)  # type: ignore[arg-type]
        if cfg.task != "reach":
            raise HybridnavError("in a search mission targets are unknown: choose a point to head to, "
                                 "not a target index")
        if not 0 <= t < cfg.n_targets:
            raise HybridnavError(f"target index must be in [0, {cfg.n_targets - 1}], got {t}")
        state = int(world.t_state[0, t])
        if state != ACTIVE:
            raise HybridnavError(f"target {t} is already {'reached' if state == REACHED else 'escaped'}; "
                                 "choose an active target")
        world.assigned[0, drone] = t
        world.pinned[0, drone] = True
        world.waypoint_on[0, drone] = False
        tgt = tuple(float(v) for v in world.targets[0, t])
        reason = f"target T{t} chosen by the supervisor"
    else:
        cell = check_free_cell(world, target, "target point")
        world.waypoint[0, drone] = cell
        world.waypoint_on[0, drone] = True
        tgt = tuple(float(v) for v in cell)
        reason = f"heading to {fmt_cell(cell)}, chosen by the supervisor"
    refresh_focus(world)
    return Decision(-1, "manual", tgt, reason)
