"""Pictures of a mission: one world's state drawn as an RGB frame, pure numpy, no display server.

What a frame shows, coloured like the web supervisor (:mod:`hybridnav.palette`): the ground grid,
the border margin (hatched) and every security zone (filled, with its edge) exactly as the cells a
drone dies in, the obstacle centres, each drone's trail (its last cycles) and a line from it to
where it heads (coloured by the mode that decided), the targets by state (unseen, assigned,
reached, escaped, detected), the drones (a lost drone is a cross where it was lost), and the
cycle number in the top-left corner.  Forward (+y) is up and right (+x) is right.  Under imperfect
sensing (``obstacle_knowledge = "sensed"``) a zone the drones have not sensed yet is drawn pale, as
the supervisor draws it: the frame shows what the drones know beside what they do not.

3D worlds get the top-down view (x, y; a zone column is shaded by how much of its free height is
forbidden) with a side view (x, z) below it, z stretched :data:`Z_STRETCH` times so that the
30-cell height stays readable beside a 200-cell width.

Numpy, not matplotlib, for speed (docs/drawing-costs.md, ``benchmarks/render_speed.py``):
everything static (grid, margin, zones) is drawn once per obstacle layout and copied.  The same
:class:`Picture` always gives the same pixels (no randomness, no machine-dependent anti-aliasing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridnav.checks import integer
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.palette import (
    FORBIDDEN_COLOR,
    GRID_COLOR,
    MODE_COLORS,
    OBSTACLE_COLOR,
    OTHER_MODE_COLOR,
    SECTION_COLOR,
    TARGET_COLORS,
    UNSENSED_COLOR,
    drone_color,
    trail_color,
)
from hybridnav.world.state import ACTIVE, ESCAPED, REACHED, World, forbidden_map, pad_widths

#: default side of a frame's top-down view, pixels
DEFAULT_SIZE = 400
#: accepted frame sizes, pixels
MIN_SIZE, MAX_SIZE = 64, 2048
#: cycles of a drone's trail
TRAIL_CYCLES = 80
#: 3D side view: z drawn this many times the x scale
Z_STRETCH = 2.0
#: pixels between the top-down and the side view (3D)
SIDE_GAP = 6
#: ground grid spacing and the darker section lines, cells (as in the supervisor)
GRID_CELLS, SECTION_CELLS = 25, 50

BACKGROUND = (255, 255, 255)
OUTLINE = (40, 40, 40)
TEXT_COLOR = (60, 60, 60)
GAP_COLOR = (200, 200, 200)


def check_size(value: Any, what: str = "render_size") -> int:
    """A frame size in pixels, refused unless an integer in [MIN_SIZE, MAX_SIZE]; ``what`` names it."""
    return integer(f"{what} (pixels)", value, MIN_SIZE, MAX_SIZE)


# ----- what a frame shows ------------------------------------------------------------------------

@dataclass(frozen=True)
class Picture:
    """One world's state as drawn: arrays without a batch axis.

    ``heading[i]`` is where drone i heads, in cells (NaN: nowhere); ``modes[i]`` the mode that
    decided it (a key of :data:`~hybridnav.palette.MODE_COLORS`); ``trails[i]`` drone i's recent
    cells, oldest first (K, D); ``target_states[t]`` a key of
    :data:`~hybridnav.palette.TARGET_COLORS`; ``highlight``: a drone to ring (a VecEnv slot's own).
    """

    config: ScenarioConfig
    cycle: int
    obstacles: np.ndarray
    pos: np.ndarray
    alive: np.ndarray
    targets: np.ndarray
    target_states: tuple[str, ...]
    heading: np.ndarray
    modes: tuple[str, ...]
    trails: tuple[np.ndarray, ...]
    highlight: int | None = None
    #: imperfect sensing: (O,) which obstacles the drones have sensed; None when they know the whole map
    sensed: np.ndarray | None = None


def target_states(task: str, t_state: np.ndarray, assigned: np.ndarray, alive: np.ndarray) -> tuple[str, ...]:
    """Displayed state of each target, the supervisor's rule: in reach missions an active target is
    ``assigned`` while a live drone heads to it; in search missions a found target is ``detected``
    and an active one is ``unseen`` (targets are unknown until found)."""
    search = task == "search"
    heading = {int(t) for t, a in zip(assigned, alive) if a and t >= 0}
    out = []
    for t, st in enumerate(t_state):
        if st == REACHED:
            out.append("detected" if search else "reached")
        elif st == ESCAPED:
            out.append("escaped")
        elif st == ACTIVE and not search and t in heading:
            out.append("assigned")
        else:
            out.append("unseen")
    return tuple(out)


def trails_of(history_pos: Sequence[np.ndarray], history_alive: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Each drone's trail from per-cycle positions (N, D) and alive flags (N,), oldest first."""
    if not len(history_pos):
        return ()
    pos = np.stack(history_pos)          # (K, N, D)
    alive = np.stack(history_alive)      # (K, N)
    return tuple(pos[alive[:, i], i] for i in range(pos.shape[1]))


def picture_of(world: World, b: int = 0, *, trails: Sequence[np.ndarray] | None = None,
               modes: Sequence[str] | None = None, heading: np.ndarray | None = None,
               highlight: int | None = None) -> Picture:
    """World ``b`` as a :class:`Picture`.

    Without ``heading`` a live drone heads to its focus (its assigned target, local zone or
    waypoint); without ``modes`` every line is the learned policy's colour (an environment is
    flown by an outside policy).
    """
    cfg = world.config
    n = world.n_drones
    alive = world.alive[b].copy()
    if heading is None:
        heading = np.where((world.focus_valid[b] & alive)[:, None], world.focus[b], np.nan)
    team = world.sensing
    sensed = team.sensed[b].copy() if team is not None and team.obstacles_sensed else None
    return Picture(
        config=cfg, cycle=int(world.cycle[b]), obstacles=world.obstacles[b].copy(), pos=world.pos[b].copy(),
        alive=alive, targets=world.targets[b].copy(),
        target_states=target_states(cfg.task, world.t_state[b], world.assigned[b], alive),
        heading=np.asarray(heading, dtype=np.float64).reshape(n, cfg.dims),
        modes=tuple(modes) if modes is not None else ("learned",) * n,
        trails=tuple(trails) if trails is not None else tuple(world.pos[b, i:i + 1] for i in range(n)),
        highlight=highlight, sensed=sensed)


# ----- pixel stamps --------------------------------------------------------------------------------

def _disc(r: float) -> tuple[np.ndarray, np.ndarray]:
    k = int(np.ceil(r))
    dr, dc = np.mgrid[-k:k + 1, -k:k + 1]
    m = dr * dr + dc * dc <= r * r
    return dr[m], dc[m]


def _ring(r: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    k = int(np.ceil(r + width))
    dr, dc = np.mgrid[-k:k + 1, -k:k + 1]
    d = np.sqrt(dr * dr + dc * dc)
    m = (d >= r) & (d < r + width)
    return dr[m], dc[m]


def _diamond(r: int) -> tuple[np.ndarray, np.ndarray]:
    dr, dc = np.mgrid[-r:r + 1, -r:r + 1]
    m = np.abs(dr) + np.abs(dc) <= r
    return dr[m], dc[m]


def _cross(r: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(-r, r + 1)
    dr = np.concatenate([k, k, k[1:], k[1:]])
    dc = np.concatenate([k, -k, k[:-1], -k[:-1]])       # both diagonals, two pixels thick
    return dr, dc


#: 3 x 5 digits for the cycle counter (rows top to bottom, 3 bits each)
_DIGITS = {
    "0": (7, 5, 5, 5, 7), "1": (2, 6, 2, 2, 7), "2": (7, 1, 7, 4, 7), "3": (7, 1, 7, 1, 7),
    "4": (5, 5, 7, 1, 1), "5": (7, 4, 7, 1, 7), "6": (7, 4, 7, 5, 7), "7": (7, 1, 1, 1, 1),
    "8": (7, 5, 7, 5, 7), "9": (7, 5, 7, 1, 7),
}


@dataclass(frozen=True)
class _Panel:
    """A view of the world: which axes it shows and where it lies in the frame."""

    row0: int
    height: int
    width: int
    axes: tuple[int, int]        # world axes drawn across (right) and up
    scale_u: float               # pixels per cell across
    scale_v: float               # pixels per cell up
    extent_v: int                # cells along the up axis

    def to_px(self, cells: np.ndarray) -> np.ndarray:
        """Cell coordinates (..., D) -> pixel coordinates (..., 2) as (column, row), floats.

        Clamped to a few panel sizes around the panel: a point far outside the world (a state file's
        odd value) then costs a bounded line, not one pixel sample per pixel to it.
        """
        c = np.asarray(cells, dtype=np.float64)
        u = (c[..., self.axes[0]] + 0.5) * self.scale_u
        v = self.row0 + (self.extent_v - (c[..., self.axes[1]] + 0.5)) * self.scale_v
        u = np.clip(u, -2.0 * self.width, 3.0 * self.width)
        v = np.clip(v, self.row0 - 2.0 * self.height, self.row0 + 3.0 * self.height)
        return np.stack([u, v], axis=-1)


class FrameRenderer:
    """Draws :class:`Picture` s of one scenario as ``(H, W, 3)`` uint8 frames.

    ``size`` is the top-down view's longer side in pixels (a 200 x 200 world at 400 gives a
    400 x 400 frame; a 3D world adds the side view below, see the module docstring).
    """

    def __init__(self, config: ScenarioConfig, size: int = DEFAULT_SIZE) -> None:
        self.config = config
        self.size = check_size(size)
        s = self.size / max(config.width, config.height)
        self.scale = s
        W, H = round(config.width * s), round(config.height * s)
        self.panels = [_Panel(0, H, W, (0, 1), s, s, config.height)]
        if config.dims == 3:
            hs = round(config.depth * s * Z_STRETCH)
            self.panels.append(_Panel(H + SIDE_GAP, hs, W, (0, 2), s, s * Z_STRETCH, config.depth))
        last = self.panels[-1]
        self.shape = (last.row0 + last.height, W, 3)
        self._backgrounds: dict[bytes, np.ndarray] = {}
        self._bases: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._blank = np.zeros(0, dtype=np.uint8)
        r_drone = max(2.5, 2.8 * s)
        self._drone = _disc(r_drone)
        self._drone_edge = _disc(r_drone + 1.0)
        self._highlight = _ring(r_drone + 2.0, 2.0)
        self._lost = _cross(max(2, round(2.0 * s)))
        rt = max(3, round(3.0 * s))
        self._target = _diamond(rt)
        self._target_edge = _diamond(rt + 1)
        self._core = _disc(max(1.5, 1.2 * s))
        self._trail_w = max(1, round(1.0 * s))
        self._link_w = max(1, round(0.8 * s))
        self._font = max(1, round(s))
        self._glyphs = {ch: _glyph(bits, self._font) for ch, bits in _DIGITS.items()}
        k = np.arange(max(self._trail_w, self._link_w) + 1)
        self._squares = {w: (np.repeat(k[:w], w), np.tile(k[:w], w)) for w in range(1, len(k))}

    # ----- the static part ----------------------------------------------------------------------
    def background(self, obstacles: np.ndarray, sensed: np.ndarray | None = None) -> np.ndarray:
        """Grid, margin, security zones and obstacle centres for this obstacle layout and, under
        imperfect sensing, this set of sensed obstacles (cached: it changes a few times a mission)."""
        obstacles = np.asarray(obstacles, dtype=np.int64).reshape(-1, self.config.dims)
        if sensed is not None:
            sensed = np.asarray(sensed, dtype=bool).reshape(-1)
            if sensed.shape != (len(obstacles),):
                raise HybridnavError(f"a picture's sensed flags cover {sensed.size} obstacles, "
                                     f"its world has {len(obstacles)}")
        key = obstacles.tobytes() + (b"" if sensed is None else b"|" + sensed.tobytes())
        bg = self._backgrounds.get(key)
        if bg is None:
            bg = self._draw_background(obstacles, sensed)
            if len(self._backgrounds) >= 8:
                self._backgrounds.pop(next(iter(self._backgrounds)))
            self._backgrounds[key] = bg
            bg.flags.writeable = False
        return bg

    def _draw_background(self, obstacles: np.ndarray, sensed: np.ndarray | None) -> np.ndarray:
        cfg = self.config
        if self._bases is None:
            self._bases = [self._panel_base(p) for p in self.panels]
            self._blank = np.tile(np.asarray(GAP_COLOR, dtype=np.uint8), (self.shape[0], self.shape[1], 1))
        img = self._blank.copy()
        # The exact forbidden cells (margins and zones), unpadded: what kills a drone is what is shaded.
        # Under imperfect sensing the unsensed zones are a pale layer of their own, under the known map.
        pad = pad_widths(cfg)
        inner = tuple(slice(p, p + n) for p, n in zip(pad, cfg.shape))
        known = obstacles if sensed is None else obstacles[sensed]
        fb = forbidden_map(cfg, known, pad)[inner]
        layers = []
        if sensed is not None and not sensed.all():
            layers.append((forbidden_map(cfg, obstacles[~sensed], pad)[inner] & ~fb, UNSENSED_COLOR))
        layers.append((fb, FORBIDDEN_COLOR))
        flats = [base.reshape(-1, 3).copy() for base, _, _, _ in self._bases]
        for cells, color in layers:
            for p, share, flat, (_, hatch, cu, cv) in zip(self.panels, self._shares(cells), flats, self._bases):
                self._tint(flat, p, share.take(cu, axis=0).take(cv, axis=1).T.ravel(), hatch, color)
        for p, flat in zip(self.panels, flats):
            img[p.row0:p.row0 + p.height, :p.width] = flat.reshape(p.height, p.width, 3)
        for p in self.panels:
            if len(known):
                self._stamp(img, p, p.to_px(known), self._core, OBSTACLE_COLOR)
            if sensed is not None and not sensed.all():
                self._stamp(img, p, p.to_px(obstacles[~sensed]), self._core, UNSENSED_COLOR)
        return img

    def _shares(self, cells: np.ndarray) -> list[np.ndarray]:
        """Per panel, the share of each drawn cell that ``cells`` (a boolean map of the world) covers: the
        cell itself in 2D; in 3D the share of each column's free height (top-down view) and of each
        free y-depth (side view)."""
        cfg = self.config
        if cfg.dims == 2:
            return [cells.astype(np.float32)]
        z_free = slice(cfg.margin_z, cfg.depth - cfg.margin_z)
        y_free = slice(cfg.margin, cfg.height - cfg.margin)
        top = cells[:, :, z_free].mean(axis=2) if z_free.stop > z_free.start else np.ones(cells.shape[:2])
        side = (cells[:, y_free, :].mean(axis=1) if y_free.stop > y_free.start
                else np.ones((cells.shape[0], cells.shape[2])))
        return [top.astype(np.float32), side.astype(np.float32)]

    @staticmethod
    def _tint(flat: np.ndarray, p: _Panel, a: np.ndarray, hatch: np.ndarray, color: Any) -> None:
        """Shade, in place, the pixels of ``flat`` (a panel's (H*W, 3) pixels) whose cell has a share
        ``a > 0``: the hatch over a wash in ``color``, and the region's edge solid."""
        # Flat pixel indices: boolean-mask writes to (H, W, 3) cost far more (docs/drawing-costs.md).
        f = a > 0
        idx = np.flatnonzero(f)
        alpha = hatch.ravel()[idx] + np.float32(0.14) * a[idx]
        px = flat[idx].astype(np.float32)
        flat[idx] = np.round(px + alpha[:, None] * (np.asarray(color, dtype=np.float32) - px)).astype(np.uint8)
        # The region's edge: a pixel whose cell differs from its right or lower neighbour's.
        f2 = f.reshape(p.height, p.width)
        edge = np.zeros_like(f2)
        edge[:, :-1] |= f2[:, :-1] != f2[:, 1:]
        edge[:-1, :] |= f2[:-1, :] != f2[1:, :]
        flat[np.flatnonzero(edge)] = color

    def _panel_base(self, p: _Panel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What every layout shares in a view: the grid on white, the hatch pattern, and the cell
        (across, up) under each pixel column and row."""
        extent_u = self.config.shape[p.axes[0]]
        rows = np.arange(p.height)
        cols = np.arange(p.width)
        cu = np.clip(((cols + 0.5) / p.scale_u).astype(np.int64), 0, extent_u - 1)
        cv = np.clip((p.extent_v - (rows + 0.5) / p.scale_v).astype(np.int64), 0, p.extent_v - 1)
        base = np.empty((p.height, p.width, 3), dtype=np.uint8)
        base[:] = BACKGROUND
        for c in range(0, extent_u + 1, GRID_CELLS):
            base[:, min(int(c * p.scale_u), p.width - 1)] = SECTION_COLOR if c % SECTION_CELLS == 0 else GRID_COLOR
        step_v = GRID_CELLS if p.axes[1] == 1 else 10      # z: a line every 10 cells of the 30
        for c in range(0, p.extent_v + 1, step_v):
            y = min(int((p.extent_v - c) * p.scale_v), p.height - 1)
            base[y, :] = SECTION_COLOR if c % SECTION_CELLS == 0 else GRID_COLOR
        # Opacity of the forbidden tint: diagonal hatch lines over a light wash.
        hatch = np.where(((cols[None, :] - rows[:, None]) % 8) < 2, np.float32(0.45), np.float32(0.16))
        return base, hatch, cu, cv

    # ----- one frame ------------------------------------------------------------------------------
    def render(self, pic: Picture) -> np.ndarray:
        """The frame of ``pic``: a new ``(H, W, 3)`` uint8 array."""
        cfg = self.config
        if pic.config.shape != cfg.shape or pic.config.dims != cfg.dims:
            raise HybridnavError(f"a picture of a {pic.config.shape} world given to a renderer of {cfg.shape}")
        img = self.background(pic.obstacles, pic.sensed).copy()
        jump = cfg.move_length + 1
        n = len(pic.pos)
        # Everything of a kind in one call (a numpy call costs microseconds whatever its size).
        seg_a, seg_b, seg_c = [], [], []
        for i, tr in enumerate(pic.trails):
            if len(tr) >= 2:
                ok = np.abs(tr[1:] - tr[:-1]).max(axis=1) <= jump     # a manual move or a respawn is a jump
                seg_a.append(tr[:-1][ok])
                seg_b.append(tr[1:][ok])
                seg_c.append(np.tile(np.array(trail_color(i), np.uint8), (int(ok.sum()), 1)))
        links = [i for i in range(n) if pic.alive[i] and np.all(np.isfinite(pic.heading[i]))]
        link_c = np.array([MODE_COLORS.get(pic.modes[i], OTHER_MODE_COLOR) for i in links], np.uint8).reshape(-1, 3)
        alive = np.flatnonzero(pic.alive)
        lost = np.flatnonzero(~pic.alive)
        colors = np.array([drone_color(i) for i in range(n)], np.uint8).reshape(-1, 3)
        tcol = np.array([TARGET_COLORS[s] for s in pic.target_states], np.uint8).reshape(-1, 3)
        for p in self.panels:
            if seg_a:
                self._segments(img, p, p.to_px(np.concatenate(seg_a)), p.to_px(np.concatenate(seg_b)), self._trail_w,
                               np.concatenate(seg_c))
            if links:
                self._segments(img, p, p.to_px(pic.pos[links]), p.to_px(pic.heading[links]), self._link_w, link_c)
            if len(pic.targets):
                tpx = p.to_px(pic.targets)
                self._stamp(img, p, tpx, self._target_edge, OUTLINE)
                self._stamp(img, p, tpx, self._target, tcol)
            dpx = p.to_px(pic.pos)
            if len(alive):
                self._stamp(img, p, dpx[alive], self._drone_edge, OUTLINE)
                self._stamp(img, p, dpx[alive], self._drone, colors[alive])
            if len(lost):
                self._stamp(img, p, dpx[lost], self._lost, colors[lost])
            if pic.highlight is not None and 0 <= pic.highlight < n:
                self._stamp(img, p, dpx[pic.highlight:pic.highlight + 1], self._highlight, OUTLINE)
        self._text(img, str(int(pic.cycle)), 4, 4)
        return img

    def _stamp(self, img: np.ndarray, p: _Panel, px: np.ndarray, shape: tuple[np.ndarray, np.ndarray],
               color: Any) -> None:
        """Put ``shape`` (pixel offsets) at each pixel position of ``px`` (K, 2), clipped to the panel."""
        if not len(px):
            return
        dr, dc = shape
        c0 = np.floor(px[:, 0]).astype(np.int64)
        r0 = np.floor(px[:, 1]).astype(np.int64)
        r = (r0[:, None] + dr[None, :]).ravel()
        c = (c0[:, None] + dc[None, :]).ravel()
        ok = (r >= p.row0) & (r < p.row0 + p.height) & (c >= 0) & (c < p.width)
        col = np.asarray(color, dtype=np.uint8)
        if col.ndim == 2:
            col = np.repeat(col, len(dr), axis=0)[ok]
        # Flat pixel indices: a row-and-column fancy write into (H, W, 3) costs several times more.
        img.reshape(-1, 3)[r[ok] * img.shape[1] + c[ok]] = col

    def _segments(self, img: np.ndarray, p: _Panel, a: np.ndarray, b: np.ndarray, width: int, color: Any) -> None:
        """Straight lines ``width`` pixels thick from each a[k] to b[k] (pixel positions); ``color`` is
        one colour or one per line (K, 3)."""
        if not len(a):
            return
        d = b - a
        steps = np.ceil(np.abs(d).max(axis=1)).astype(np.int64) + 1       # a sample per pixel along
        seg = np.repeat(np.arange(len(a)), steps)
        first = np.repeat(np.cumsum(steps) - steps, steps)
        t = (np.arange(int(steps.sum())) - first) / np.maximum(np.repeat(steps - 1, steps), 1)
        pts = a[seg] + d[seg] * t[:, None] - (width - 1) / 2.0
        col = np.asarray(color, dtype=np.uint8)
        self._stamp(img, p, pts, self._squares[width], col[seg] if col.ndim == 2 else col)

    def _text(self, img: np.ndarray, text: str, row: int, col: int) -> None:
        offsets = [(self._glyphs[ch][0], self._glyphs[ch][1] + 4 * self._font * k)
                   for k, ch in enumerate(text) if ch in self._glyphs]
        if offsets:
            dr = np.concatenate([o[0] for o in offsets])
            dc = np.concatenate([o[1] for o in offsets])
            self._stamp(img, self.panels[0], np.array([[col, row]], np.float64), (dr, dc), TEXT_COLOR)


def _glyph(bits: tuple[int, ...], k: int) -> tuple[np.ndarray, np.ndarray]:
    """A 3 x 5 digit as pixel offsets from its top-left corner, each font pixel k x k."""
    on = np.array([[b >> (2 - c) & 1 for c in range(3)] for b in bits], dtype=bool)
    rr, cc = np.nonzero(np.kron(on, np.ones((k, k), dtype=bool)))
    return rr.astype(np.int64), cc.astype(np.int64)


__all__ = ["DEFAULT_SIZE", "MAX_SIZE", "MIN_SIZE", "TRAIL_CYCLES", "FrameRenderer", "Picture", "check_size",
           "picture_of", "target_states", "trails_of"]
