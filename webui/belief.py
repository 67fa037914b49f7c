"""The belief heatmap: where the controllers think unfound targets can be, on the ground.

A :class:`~hybridnav.session.SessionView` carries the controllers' density of unfound targets per
cell when the supervisor asks for it (the Mission tab's *Belief heatmap*; the session's
``set_show_belief``).  It is drawn as one point cloud of flat squares, one per block of
:data:`BLOCK` x :data:`BLOCK` cells holding any mass, coloured from pale to deep by the block's mass
relative to the densest block: a single draw call, whatever the world's size.  A restored history
frame carries the belief of its own cycle (the session rebuilds it from that frame's controller
memory).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.session import SessionView

#: cells on a side of a heatmap square
BLOCK = 5
#: the colours of the least and the most mass shown (an empty block is not drawn)
LOW, HIGH = np.array([255, 236, 160], float), np.array([200, 30, 30], float)
#: height of the squares above the ground (below the lanes and trails), scene units
BELIEF_Z = 0.01
NODE = "/belief"


def heat_blocks(density: np.ndarray, block: int = BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) the lower-left cells of the blocks holding mass and (M,) their mass in [0, 1] of the largest."""
    W, H = density.shape
    bw, bh = -(-W // block), -(-H // block)
    pad = np.zeros((bw * block, bh * block))
    pad[:W, :H] = np.nan_to_num(np.maximum(density, 0.0))
    mass = pad.reshape(bw, block, bh, block).sum(axis=(1, 3))
    top = float(mass.max()) if mass.size else 0.0
    keep = mass > max(top * 1e-3, 1e-12)
    ij = np.argwhere(keep)
    return ij * block, (mass[keep] / top) if top > 0 else np.zeros(0)


def belief_text(view: SessionView) -> str:
    """The panel's line under the toggle: the belief's total, or why there is none."""
    if view.belief is None:
        return view.belief_note
    return (f"{float(view.belief.sum()):.2f} unfound targets expected (cycle {view.cycle}); "
            "pale to deep red: least to most per 5x5 cells")


def heat_colors(level: np.ndarray) -> np.ndarray:
    """(M, 3) uint8 colours for levels in [0, 1] (square root: the thin tail stays visible)."""
    t = np.sqrt(np.clip(level, 0.0, 1.0))[:, None]
    return (LOW * (1 - t) + HIGH * t).astype(np.uint8)


class BeliefLayer:
    """The /belief node: created, updated in place, or removed as the view's belief comes and goes."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.handle: Any = None
        self._key: bytes | None = None

    def update(self, view: SessionView) -> None:
        from webui.scene import CELLS_PER_UNIT, to_scene

        d = view.belief
        if d is None or view.config.dims != 2:
            self.clear()
            return
        cells, level = heat_blocks(d)
        key = cells.tobytes() + np.round(level, 3).tobytes()
        if key == self._key:
            return
        self._key = key
        centres = to_scene(view.config, cells + (BLOCK - 1) / 2.0, BELIEF_Z).astype(np.float32)
        if not len(centres):
            centres = np.zeros((0, 3), np.float32)
        colors = heat_colors(level)
        if self.handle is not None:
            self.handle.points = centres
            self.handle.colors = colors
            return
        self.handle = self.scene.add_point_cloud(NODE, centres, colors, point_size=BLOCK / CELLS_PER_UNIT,
                                                 point_shape="square", point_shading="flat")

    def clear(self) -> None:
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
        self._key = None
