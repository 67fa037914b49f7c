"""The colours of a mission picture: one home for the web supervisor (``webui/scene.py``) and the
headless frames of :mod:`hybridnav.render`, so that a video looks like the supervisor's view.

Colours are 8-bit RGB.  Only numpy here: anything may import it.
"""

from __future__ import annotations

import numpy as np

#: drone colours, one per drone index (cycled)
DRONE_COLORS = np.array([(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
                         (227, 119, 194), (23, 190, 207), (188, 189, 34)], dtype=np.uint8)
#: target colours by displayed state (unseen, detected, assigned, reached, escaped)
TARGET_COLORS = {
    "unseen": (110, 125, 200),
    "detected": (30, 200, 200),
    "assigned": (245, 170, 20),
    "reached": (60, 180, 75),
    "escaped": (190, 60, 190),
}
#: line from a drone to where it heads, by the mode that decided (kept apart from drone colours)
MODE_COLORS = {
    "learned": (0, 150, 255),
    "local": (0, 190, 170),
    "avoid": (255, 0, 150),
    "sweep": (120, 120, 120),
    "oracle": (140, 90, 30),
    "manual": (150, 0, 230),
}
#: a mode this table does not know
OTHER_MODE_COLOR = (120, 120, 120)
#: the border margin and the security zones (cells a drone dies in)
FORBIDDEN_COLOR = (220, 60, 60)
#: obstacle centres
OBSTACLE_COLOR = (70, 70, 80)
#: imperfect sensing: an obstacle the drones have not sensed yet, its zone and centre (pale: unknown to them)
UNSENSED_COLOR = (240, 200, 200)
#: cross task: the start line and the goal line
CROSS_START_COLOR, CROSS_GOAL_COLOR = (40, 170, 90), (235, 165, 0)
#: the ground grid, and its darker section lines
GRID_COLOR, SECTION_COLOR = (215, 215, 215), (150, 150, 150)


def drone_color(i: int) -> tuple[int, int, int]:
    r, g, b = (int(c) for c in DRONE_COLORS[i % len(DRONE_COLORS)])
    return r, g, b


def trail_color(i: int) -> tuple[int, int, int]:
    """Drone i's trail: halfway between its colour and white."""
    r, g, b = ((int(c) + 255) // 2 for c in DRONE_COLORS[i % len(DRONE_COLORS)])
    return r, g, b


__all__ = ["DRONE_COLORS", "FORBIDDEN_COLOR", "GRID_COLOR", "MODE_COLORS", "OBSTACLE_COLOR", "OTHER_MODE_COLOR",
           "SECTION_COLOR", "TARGET_COLORS", "UNSENSED_COLOR", "drone_color", "trail_color"]
