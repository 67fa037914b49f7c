"""Sensed and unsensed obstacles: what the drones know of the map, drawn apart from what they do not.

Under imperfect sensing (``obstacle_knowledge = "sensed"``, hybridnav/world/sensing.py) a
:class:`~hybridnav.session.SessionView` carries ``sensed``, which obstacles the team has sensed. The
scene then leaves the security zones and obstacle centres out of its static lines and this layer
draws them instead: a sensed zone in the forbidden red and its centre solid, as in a mission with full
knowledge; an unsensed one pale (:data:`hybridnav.palette.UNSENSED_COLOR`), so that a person sees
at a glance what the drones know and where they may fly into a zone they have not seen.  The nodes
are rebuilt only when the set of sensed obstacles changes (a few times a mission); a history jump
shows the map of that frame, since the view is taken from the frame's world.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.palette import FORBIDDEN_COLOR, OBSTACLE_COLOR, UNSENSED_COLOR
from hybridnav.session import SessionView

NODE = "/sensing"


class SensingLayer:
    """The /sensing/{known,unknown}/{zones,cores} nodes, redrawn when the view's sensed set changes."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self._key: bytes | None = None
        #: obstacles drawn per part ("known", "unknown") since the last redraw
        self.drawn: dict[str, int] = {}

    def update(self, view: SessionView) -> None:
        if view.sensed is None:
            self.clear()
            return
        key = view.obstacles.tobytes() + np.asarray(view.sensed, dtype=bool).tobytes()
        if key == self._key:
            return
        self.clear()
        self._key = key
        for part, keep, zone_color, core_color in (("known", view.sensed, FORBIDDEN_COLOR, OBSTACLE_COLOR),
                                                   ("unknown", ~view.sensed, UNSENSED_COLOR, UNSENSED_COLOR)):
            if keep.any():
                self._draw(view, f"{NODE}/{part}", view.obstacles[keep], zone_color, core_color)
            self.drawn[part] = int(keep.sum())

    def _draw(self, view: SessionView, name: str, obstacles: np.ndarray, zone_color: Any, core_color: Any) -> None:
        from webui.scene import (  # here: scene imports this module
            _INSTANCED,
            LINE_WIDTH,
            _batched_of_one,
            _wxyzs,
            cylinder_mesh,
            ribbons,
            sphere_mesh,
            to_scene,
            zone_lines,
        )

        cfg = view.config
        segs, _ = zone_lines(cfg, obstacles)
        verts, faces = ribbons(segs, LINE_WIDTH, crossed=cfg.dims == 3)
        _batched_of_one(self.scene, f"{name}/zones", verts, faces, zone_color)
        O = len(obstacles)
        if cfg.dims == 2:
            v, f = cylinder_mesh(8)
            scales = np.tile(np.array([0.12, 0.12, 0.6], dtype=np.float32), (O, 1))
            centres = to_scene(cfg, obstacles, 0.0)
        else:
            v, f = sphere_mesh(1)
            scales = np.full(O, 0.12, dtype=np.float32)
            centres = to_scene(cfg, obstacles)
        self.scene.add_batched_meshes_simple(
            f"{name}/cores", v, f, batched_wxyzs=_wxyzs(O), batched_positions=centres.astype(np.float32),
            batched_scales=scales, batched_colors=core_color, **_INSTANCED)

    def clear(self) -> None:
        if self._key is not None:
            self.scene.remove_by_name(NODE)
        self._key = None
        self.drawn = {}
