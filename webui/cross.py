"""The crossing task in the supervisor: its start and goal lines, and what the panels say of a crossing.

The lines join the scene's static line meshes (``webui/scene.py`` builds them once per scenario); the
texts are read by the Mission and Drone tabs (``webui/panels.py``).  Nothing here holds simulation logic.
"""

from __future__ import annotations

import numpy as np

from hybridnav.config import ScenarioConfig, crossing_rows
from hybridnav.palette import CROSS_GOAL_COLOR, CROSS_START_COLOR
from hybridnav.session import SessionView
from hybridnav.world.cross import goal_y


def crossing_lines(cfg: ScenarioConfig, to_scene) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """The start row's and the goal rows' lower edge across the free width (2D on the ground; 3D a
    rectangle across the free height): segments (K, 2, 3) and colours (K, 3)."""
    start, goal, _, _ = crossing_rows(cfg)
    x0, x1 = cfg.margin - 0.5, cfg.width - cfg.margin - 0.5
    segs, cols = [], []
    for y, color in ((start - 0.5, CROSS_START_COLOR), (goal - 0.5, CROSS_GOAL_COLOR)):
        if cfg.dims == 2:
            a, b = to_scene(cfg, np.array([[x0, y], [x1, y]]), 0.02)
            corners = [a, b]
        else:
            z0, z1 = cfg.margin_z - 0.5, cfg.depth - cfg.margin_z - 0.5
            corners = list(to_scene(cfg, np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1], [x0, y, z0]])))
        for p, q in zip(corners[:-1], corners[1:]):
            segs.append([p, q])
            cols.append(color)
    return np.array(segs, dtype=np.float64), np.array(cols, dtype=np.uint8)


def is_goal_waypoint(cfg: ScenarioConfig, waypoint: np.ndarray) -> np.ndarray:
    """(N,) whether each drone's waypoint is its crossing goal (drawn by the goal line, not as a marker)."""
    return np.asarray(waypoint)[:, 1] == goal_y(cfg)


def drone_text(v: SessionView, i: int) -> str | None:
    """The Drone tab's first line for a crossing drone, or None when the mission is no crossing."""
    if v.config.task != "cross":
        return None
    if v.crossed is not None and v.crossed[i]:
        return f"**d{i}** crossed: it reached the far edge and left the scene."
    if not v.alive[i]:
        return f"**d{i}** hit a security zone or a target's capture cells and left the scene."
    left = max(0, crossing_rows(v.config)[1] - int(v.pos[i, 1]))
    return f"**d{i}** is **crossing**: {left} rows to the goal line."


def status_counts(v: SessionView) -> str:
    """The status line's count: targets reached, or for a crossing drones crossed."""
    if v.config.task == "cross" and v.crossed is not None:
        return f"crossed {int(v.crossed.sum())}/{len(v.pos)}"
    return f"targets {v.reached}/{len(v.targets)}"
