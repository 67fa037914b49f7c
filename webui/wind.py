"""The wind in the scene: an arrow beyond the world's top-left corner, pointing where the wind blows.

Its length grows with the steady speed (a gust-only wind keeps a short arrow); its label gives the
speed and the gusts.  This is the scenario's true wind, which the supervisor is shown and the
drones are not: what each drone estimated is in its reason in the Drone tab, when it changed a move.
Static: drawn once per scenario, as ``/wind`` (the arrow) and ``/wind/label``.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from hybridnav.config import ScenarioConfig

#: scene units of arrow per cell-per-cycle of steady wind, and the shortest arrow
ARROW_UNITS_PER_SPEED = 8.0
MIN_ARROW = 1.0
ARROW_COLOR = (70, 110, 200)
ARROW_WIDTH = 0.12


def wind_text(cfg: ScenarioConfig) -> str:
    """The label: ``wind 0.25 cells/cycle toward 30° · gusts 10 % of cycles, 1 cell ±45°``."""
    parts = [f"wind {cfg.wind_speed:g} cells/cycle toward {cfg.wind_direction:g}°"]
    if cfg.wind_gust_prob > 0:
        parts.append(f"gusts {100 * cfg.wind_gust_prob:g} % of cycles, {cfg.wind_gust_cells} cell"
                     f"{'s' if cfg.wind_gust_cells > 1 else ''} ±{cfg.wind_gust_spread:g}°")
    return " · ".join(parts)


def arrow_segments(cfg: ScenarioConfig, units_per_cell: float) -> tuple[np.ndarray, np.ndarray]:
    """The arrow as ground segments (3, 2, 3) in scene units (shaft and two barbs), and where its label
    goes (just above the world's top-left corner, below the arrow)."""
    W, H = cfg.width / units_per_cell, cfg.height / units_per_cell
    length = max(MIN_ARROW, ARROW_UNITS_PER_SPEED * cfg.wind_speed)
    a = math.radians(cfg.wind_direction)
    u = np.array([math.cos(a), math.sin(a), 0.0])
    centre = np.array([-W / 2 + length / 2 + 0.5, H / 2 + length / 2 + 1.0, 0.02])
    tail, head = centre - u * length / 2, centre + u * length / 2
    barbs = []
    for turn in (math.radians(150), math.radians(-150)):
        b = np.array([math.cos(a + turn), math.sin(a + turn), 0.0])
        barbs.append([head, head + b * min(0.6, length / 3)])
    return np.array([[tail, head], *barbs]), np.array([-W / 2 + 0.2, H / 2 + 0.3, 0.02])


def draw_wind(scene: viser.SceneApi, cfg: ScenarioConfig) -> None:
    """Add the arrow and its label, shown when the scenario has wind.  Added (hidden) without wind
    too: a node added under the same name replaces the last scenario's on every client, where a
    removal needs the handle that added it."""
    from webui.scene import CELLS_PER_UNIT, _batched_of_one, ribbons  # scene.py imports this module

    segs, at = arrow_segments(cfg, CELLS_PER_UNIT)
    verts, faces = ribbons(segs, ARROW_WIDTH)
    arrow = _batched_of_one(scene, "/wind", verts, faces, ARROW_COLOR)
    arrow.visible = cfg.wind_on
    scene.add_label("/wind/label", wind_text(cfg) if cfg.wind_on else "", position=at, anchor="bottom-left",
                    font_screen_scale=0.8, visible=cfg.wind_on)
