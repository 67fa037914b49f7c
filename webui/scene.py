"""The 3D scene: a :class:`~hybridnav.session.SessionView` turned into viser scene nodes.

Scale: one scene unit is :data:`CELLS_PER_UNIT` cells, and the world's centre is the origin, so
the paper's 200 x 200 area is a 20 x 20 square that viser's default camera frames.  The x and y
axes keep the world's orientation (forward = +y, right = +x) and z is up.

Node names form a tree (docs/design.md):

=====================  ====================================================================
/world/lines/{k}       every static line, as thin quads in one mesh per colour (see
                       :func:`ribbons`, :func:`_batched_of_one`): the ground grid (a line every
                       25 cells, darker every 50),
                       the hatched border margin, each security zone's edge (a ring in 2D, three
                       great circles in 3D), the free volume's edges (3D)
/world/obstacles       one batched mesh for every obstacle centre
/targets               one batched mesh, coloured by target state
/wind, /wind/label     the scenario's wind: an arrow where it blows, its speed and gusts (webui/wind.py)
/drones/d{i}           the drone's transform gizmo (drag it to move the drone)
/drones/d{i}/body      the drone, a child of the gizmo so that it follows a drag at once
/drones/d{i}/label     "d0 · learned"
/trails/d{i}           drone i's recent path, a ribbon mesh updated in place
/links                 a bar from each drone to its current target (real or fictitious)
/fictitious            fictitious targets of drones that are avoiding an obstacle (a slot each)
/waypoints             points chosen by the supervisor (a slot per drone)
/lanes/d{i}            the sweep passes of drone i (search missions)
=====================  ====================================================================

Only what changed since the last draw is sent: every ``h.prop = value`` is one small message.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from hybridnav.config import ScenarioConfig
from hybridnav.palette import (  # the colours' one home, shared with the headless frames (hybridnav.render)
    DRONE_COLORS,
    FORBIDDEN_COLOR,
    GRID_COLOR,
    MODE_COLORS,
    OBSTACLE_COLOR,
    SECTION_COLOR,
    TARGET_COLORS,
)
from hybridnav.render import target_states as render_target_states
from hybridnav.session import TRAIL_FRAMES, SessionView
from webui.belief import BeliefLayer
from webui.cross import crossing_lines, is_goal_waypoint
from webui.sensing import SensingLayer
from webui.wind import draw_wind

CELLS_PER_UNIT = 10.0
DRONE_Z = 0.35      # height of 2D drones above the ground, scene units
TARGET_Z = 0.25
LINK_Z = 0.3


# ----- coordinates ------------------------------------------------------------------------------

def to_scene(cfg: ScenarioConfig, cells: np.ndarray, z2d: float = 0.0) -> np.ndarray:
    """Cell coordinates (..., D) -> scene points (..., 3): cell centres, world centred at the origin."""
    c = np.asarray(cells, dtype=np.float64)
    out = np.empty((*c.shape[:-1], 3))
    out[..., 0] = (c[..., 0] + 0.5 - cfg.width / 2) / CELLS_PER_UNIT
    out[..., 1] = (c[..., 1] + 0.5 - cfg.height / 2) / CELLS_PER_UNIT
    out[..., 2] = (c[..., 2] + 0.5) / CELLS_PER_UNIT if cfg.dims == 3 else z2d
    return out


def from_scene(cfg: ScenarioConfig, point: Any) -> np.ndarray:
    """A scene point (3,) -> the nearest cell's coordinates (D,) as floats (not range-checked)."""
    p = np.asarray(point, dtype=np.float64)
    cell = [p[0] * CELLS_PER_UNIT + cfg.width / 2 - 0.5, p[1] * CELLS_PER_UNIT + cfg.height / 2 - 0.5]
    if cfg.dims == 3:
        cell.append(p[2] * CELLS_PER_UNIT - 0.5)
    return np.round(np.array(cell))


def ground_hit(ray_origin: Any, ray_direction: Any, z: float = 0.0) -> np.ndarray | None:
    """Where a ray meets the horizontal plane at height z (scene units), or None if it never does."""
    o = np.asarray(ray_origin, dtype=np.float64)
    d = np.asarray(ray_direction, dtype=np.float64)
    if abs(d[2]) < 1e-9:
        return None
    t = (z - o[2]) / d[2]
    return None if t < 0 else o + t * d


def target_states(view: SessionView) -> list[str]:
    """Displayed state of each target: unseen, detected, assigned, reached or escaped (the rule
    lives in :func:`hybridnav.render.target_states`, so frames and the scene agree)."""
    return list(render_target_states(view.config.task, view.t_state, view.assigned, view.alive))


def drone_target(view: SessionView, i: int) -> tuple[np.ndarray | None, str]:
    """Where drone i heads now, in cells, and the mode that decided it.

    A fictitious target while avoiding (``Decision.target`` of an ``avoid`` decision), else the
    decision's target, else the world's focus (assigned target, local zone, waypoint).
    """
    d = view.latest.get(i)
    mode = d.mode if d is not None else "learned"
    if d is not None and d.target is not None and d.mode != "manual":
        return np.asarray(d.target, dtype=np.float64), mode
    if view.focus_valid[i]:
        return view.focus[i].astype(np.float64), mode
    return None, mode


# ----- meshes -----------------------------------------------------------------------------------

def cylinder_mesh(segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed unit cylinder (radius 1, z from 0 to 1): vertices (V, 3), faces (F, 3)."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    verts = np.concatenate([np.c_[ring, np.zeros(segments)], np.c_[ring, np.ones(segments)],
                            [[0, 0, 0], [0, 0, 1]]])
    b, t = 2 * segments, 2 * segments + 1
    faces = []
    for k in range(segments):
        k2 = (k + 1) % segments
        faces += [[k, k2, segments + k2], [k, segments + k2, segments + k], [b, k2, k],
                  [t, segments + k, segments + k2]]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def sphere_mesh(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: vertices (V, 3), faces (F, 3)."""
    p = (1 + 5 ** 0.5) / 2
    verts = [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
             [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
             [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
             [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    v = [np.array(x, dtype=np.float64) / np.linalg.norm(x) for x in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(i: int, j: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = v[i] + v[j]
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new
    return np.array(v, dtype=np.float32), np.array(faces, dtype=np.uint32)


def octahedron_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit diamond (the targets)."""
    verts = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32)
    faces = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
                     dtype=np.uint32)
    return verts, faces


#: ground grid spacing and the darker section lines, in cells: 25 keep the 200-cell world readable
#: with few long lines, each paid every frame in software WebGL (docs/drawing-costs.md)
GRID_CELLS, SECTION_CELLS = 25, 50


def ground_lines(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """Grid lines every GRID_CELLS, darker every SECTION_CELLS: segments (K, 2, 3) and colours (K, 3)."""
    W, H = cfg.width / CELLS_PER_UNIT, cfg.height / CELLS_PER_UNIT
    segs, cols = [], []
    for c in range(0, cfg.width + 1, GRID_CELLS):
        x = -W / 2 + c / CELLS_PER_UNIT
        segs.append([[x, -H / 2, 0.0], [x, H / 2, 0.0]])
        cols.append(SECTION_COLOR if c % SECTION_CELLS == 0 else GRID_COLOR)
    for c in range(0, cfg.height + 1, GRID_CELLS):
        y = -H / 2 + c / CELLS_PER_UNIT
        segs.append([[-W / 2, y, 0.0], [W / 2, y, 0.0]])
        cols.append(SECTION_COLOR if c % SECTION_CELLS == 0 else GRID_COLOR)
    return np.array(segs, dtype=np.float64), np.array(cols, dtype=np.uint8)


def margin_lines(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """The forbidden border band: its inner edge and a diagonal hatch."""
    W, H, m = cfg.width / CELLS_PER_UNIT, cfg.height / CELLS_PER_UNIT, cfg.margin / CELLS_PER_UNIT
    if m <= 0:
        return np.zeros((0, 2, 3)), np.zeros((0, 3), np.uint8)
    x0, y0, x1, y1 = -W / 2, -H / 2, W / 2, H / 2
    segs = [s for r in ((x0, y0, x1, y0 + m), (x0, y1 - m, x1, y1), (x0, y0 + m, x0 + m, y1 - m),
                        (x1 - m, y0 + m, x1, y1 - m)) for s in hatch(*r, step=1.0)]
    segs += [((x0 + m, y0 + m), (x1 - m, y0 + m)), ((x1 - m, y0 + m), (x1 - m, y1 - m)),
             ((x1 - m, y1 - m), (x0 + m, y1 - m)), ((x0 + m, y1 - m), (x0 + m, y0 + m))]
    pts = np.array([[[a[0], a[1], 0.01], [b[0], b[1], 0.01]] for a, b in segs], dtype=np.float64)
    return pts, np.tile(np.array(FORBIDDEN_COLOR, np.uint8), (len(pts), 1))


def zone_lines(cfg: ScenarioConfig, obstacles: np.ndarray, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Each security zone's edge: a ring on the ground (2D), three great circles (3D)."""
    if not len(obstacles):
        return np.zeros((0, 2, 3)), np.zeros((0, 3), np.uint8)
    r = cfg.obstacle_radius / CELLS_PER_UNIT
    a = np.linspace(0.0, 2 * np.pi, segments + 1)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1) * r
    if cfg.dims == 2:
        rings = [ring + c + (0, 0, 0.01) for c in to_scene(cfg, obstacles, 0.0)]
    else:
        rings = [rg + c for c in to_scene(cfg, obstacles) for rg in (ring, ring[:, [0, 2, 1]], ring[:, [2, 0, 1]])]
    pts = np.concatenate([np.stack([rg[:-1], rg[1:]], axis=1) for rg in rings])
    return pts, np.tile(np.array(FORBIDDEN_COLOR, np.uint8), (len(pts), 1))


def volume_lines(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """3D: the edges of the free volume (inside the margins)."""
    lo = to_scene(cfg, np.array([cfg.margin, cfg.margin, cfg.margin_z]) - 0.5)
    hi = to_scene(cfg, np.array([cfg.width - cfg.margin, cfg.height - cfg.margin, cfg.depth - cfg.margin_z]) - 0.5)
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
    pts = np.array([[c[a], c[b]] for a, b in edges], dtype=np.float64)
    return pts, np.tile(np.array(FORBIDDEN_COLOR, np.uint8), (len(pts), 1))


def hatch(x0: float, y0: float, x1: float, y1: float, step: float) -> list[tuple[tuple[float, float], ...]]:
    """Diagonal segments (x - y = c, c every ``step``) clipped to the rectangle [x0, x1] x [y0, y1]."""
    out: list[tuple[tuple[float, float], ...]] = []
    c = x0 - y1 + step / 2
    while c < x1 - y0:
        xa, xb = max(x0, y0 + c), min(x1, y1 + c)
        if xb > xa:
            out.append(((xa, xa - c), (xb, xb - c)))
        c += step
    return out


#: width of the static lines (grid, margin, zone edges), scene units: ~1.5 px at the default view
LINE_WIDTH = 0.04
#: width of a drone's trail, in scene units (a ribbon, like the static lines)
TRAIL_WIDTH = 0.07
#: size of a fictitious-target or waypoint marker, in scene units
MARKER_SCALE = 0.12
#: width of the bar from a drone to its target, in scene units
LINK_WIDTH = 0.05


def ribbons(segs: np.ndarray, width: float, crossed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (K, 2, 3) -> one triangle mesh of thin quads ``width`` wide: vertices, faces.

    Why not line segments: viser draws ``add_line_segments`` as an *instanced* mesh, one instance
    per segment, and software WebGL pays for every instance of every frame, where the quads of one
    plain mesh cost next to nothing each (docs/drawing-costs.md).  The price: the width is in scene
    units, so lines thicken when the camera zooms in.

    Quads lie flat (normal +z, seen from above) unless the segment is vertical; ``crossed`` adds a
    second quad at right angles to the first so that a line in 3D never vanishes edge-on.
    """
    a, b = segs[:, 0].astype(np.float64), segs[:, 1].astype(np.float64)
    d = b - a
    side = np.cross(d, [0.0, 0.0, 1.0])
    vertical = np.linalg.norm(side, axis=1) < 1e-9
    side[vertical] = [1.0, 0.0, 0.0]
    offsets = [side]
    if crossed:
        offsets.append(np.cross(d, side))
    n = len(a)
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for q, off in enumerate(offsets):
        off = off / np.maximum(np.linalg.norm(off, axis=1, keepdims=True), 1e-12) * (width / 2)
        verts.append(np.concatenate([a - off, a + off, b + off, b - off]))   # 4 corners, n each
        k = np.arange(n) + 4 * n * q
        faces += [np.stack([k, k + n, k + 2 * n], axis=1), np.stack([k, k + 2 * n, k + 3 * n], axis=1)]
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    # Both windings, on a copy of the vertices: seen from either side under front-face culling (the
    # solids' material), with normals that do not cancel out (shared vertices would shade black).
    v = np.concatenate([v, v])
    f = np.concatenate([f, f[:, ::-1] + len(v) // 2])
    return v.astype(np.float32), f.astype(np.uint32)


_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
#: settings shared by every solid: in software WebGL each distinct shader program drawn costs a
#: large fixed time per frame while more objects of one program cost little
#: (docs/drawing-costs.md), so all solids are batched meshes with identical material settings
_INSTANCED: dict[str, Any] = {"cast_shadow": False, "receive_shadow": False, "lod": "off"}


def bar_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit bar along +x from 0 to 1, 1 wide: two crossed quads (seen from any side)."""
    seg = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    return ribbons(seg, 1.0, crossed=True)


def _x_to(v: np.ndarray) -> np.ndarray:
    """The rotation (w, x, y, z) taking +x onto the direction of ``v`` (3,)."""
    u = np.asarray(v, dtype=np.float64) / np.linalg.norm(v)
    q = np.array([1.0 + u[0], 0.0, -u[2], u[1]])
    n = np.linalg.norm(q)
    if n < 1e-9:   # v along -x: half a turn about z
        return np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32)
    return (q / n).astype(np.float32)


def _batched_of_one(scene: viser.SceneApi, name: str, verts: np.ndarray, faces: np.ndarray, color: Any) -> Any:
    """A mesh drawn as a batched mesh of one instance at the origin.

    A batched mesh with the solids' settings shares their shader program, where a plain mesh adds
    one, and each program a frame uses has a fixed cost in software WebGL (docs/drawing-costs.md).
    """
    return scene.add_batched_meshes_simple(
        name, verts, faces, batched_wxyzs=_wxyzs(1), batched_positions=np.zeros((1, 3), np.float32),
        batched_scales=np.ones(1, dtype=np.float32), batched_colors=color, **_INSTANCED)


def _wxyzs(n: int) -> np.ndarray:
    return np.tile(_IDENTITY, (max(n, 1), 1))


# ----- the scene ----------------------------------------------------------------------------------

@dataclass
class _Drawn:
    """What is on screen now, to send only changes."""

    key: Any = None
    pos: np.ndarray | None = None
    alive: np.ndarray | None = None
    labels: list[str] | None = None
    handles: list[bool] | None = None
    target_pos: np.ndarray | None = None
    target_colors: np.ndarray | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)   # what each dynamic node last drew, by name

    def changed(self, name: str, arr: np.ndarray) -> bool:
        """Whether node ``name`` must be sent ``arr`` (it last drew something else); notes it if so."""
        old = self.arrays.get(name)
        if old is not None and old.shape == arr.shape and np.array_equal(old, arr):
            return False
        self.arrays[name] = arr
        return True


class SceneView:
    """Draws session views into a viser scene (``server.scene``: shared by every client).

    ``on_drag(i, phase, cell)`` is called when the supervisor drags drone i's gizmo (``phase`` is
    start, update or end; ``cell`` the cell under the gizmo); ``on_select(i)`` when a drone is
    clicked.
    """

    def __init__(self, scene: viser.SceneApi, *,
                 on_drag: Callable[[int, str, np.ndarray, Any], None] | None = None,
                 on_select: Callable[[int, Any], None] | None = None) -> None:
        self.scene = scene
        self.on_drag = on_drag
        self.on_select = on_select
        self._drawn = _Drawn()
        self._gizmos: list[Any] = []
        self._bodies: list[Any] = []
        self._labels: list[Any] = []
        self._nodes: dict[str, Any] = {}
        self.dragging: set[int] = set()
        self.selected = 0
        self._cfg: ScenarioConfig | None = None
        self._belief = BeliefLayer(scene)
        self._sensing = SensingLayer(scene)

    # ----- building --------------------------------------------------------------------------------
    def _static_key(self, view: SessionView) -> Any:
        return (view.config, view.obstacles.tobytes(), len(view.targets), len(view.pos))

    def build(self, view: SessionView) -> None:
        """(Re)create every node for the view's scenario and obstacles."""
        # Per-drone nodes (/trails/d{i}, /lanes/d{i}) have no parent node: removed one by one.
        names = ["/world", "/targets", "/drones", "/links", "/fictitious", "/waypoints",
                 *(k for k in self._nodes if k.startswith(("/trails/", "/lanes/")))]
        for name in names:
            self.scene.remove_by_name(name)
        self._nodes.clear()
        self._gizmos, self._bodies, self._labels = [], [], []
        self._belief.clear()
        self._sensing.clear()
        self.dragging.clear()
        cfg = view.config
        self._cfg = cfg
        # Everything static that is drawn as lines goes into one mesh per colour (see ribbons()): in
        # software WebGL (CI, machines without a GPU) each draw call costs milliseconds, and filled
        # areas (a ground plane, a translucent zone or margin, a texture of the lines) cost far more
        # per pixel than thin quads (benchmarks/ui_rates.py).  Lines on the ground are flat quads;
        # in 3D the zones' circles and the volume's edges are crossed quads, seen from any side.
        parts = [(ground_lines(cfg), False), (margin_lines(cfg), False),
                 # Under imperfect sensing the zones are drawn sensed or not by webui/sensing.py.
                 (zone_lines(cfg, view.obstacles if view.sensed is None else view.obstacles[:0]), cfg.dims == 3)]
        if cfg.dims == 3:
            parts.append((volume_lines(cfg), True))
        if cfg.task == "cross":
            parts.append((crossing_lines(cfg, to_scene), cfg.dims == 3))
        k = 0
        for crossed in (False, True):
            segs = [p[0] for p, c in parts if c == crossed and len(p[0])]
            if not segs:
                continue
            seg = np.concatenate(segs)
            cols = np.concatenate([p[1] for p, c in parts if c == crossed and len(p[0])]).astype(np.uint8)
            # One plain mesh per colour (a mesh has a single colour; there are three).
            for color in np.unique(cols, axis=0):
                verts, faces = ribbons(seg[(cols == color).all(axis=1)], LINE_WIDTH, crossed=crossed)
                _batched_of_one(self.scene, f"/world/lines/{k}", verts, faces, color)
                k += 1
        if len(view.obstacles) and view.sensed is None:
            self._obstacle_cores(view)
        draw_wind(self.scene, cfg)   # the scenario's wind, an arrow beside the world (webui/wind.py)
        verts, faces = octahedron_mesh()
        T = len(view.targets)
        self._nodes["targets"] = self.scene.add_batched_meshes_simple(
            "/targets", verts, faces, batched_wxyzs=_wxyzs(T),
            batched_positions=to_scene(cfg, view.targets, TARGET_Z).astype(np.float32),
            batched_scales=np.full(T, 0.3, dtype=np.float32),
            batched_colors=np.array([TARGET_COLORS[s] for s in target_states(view)], dtype=np.uint8),
            **_INSTANCED)
        mv, mf = sphere_mesh(1)
        n = len(view.pos)
        bv, bf = bar_mesh()
        self._nodes["/links"] = self.scene.add_batched_meshes_simple(
            "/links", bv, bf, batched_wxyzs=_wxyzs(n), batched_positions=np.zeros((n, 3), np.float32),
            batched_scales=np.zeros((n, 3), dtype=np.float32), batched_colors=np.zeros((n, 3), np.uint8),
            **_INSTANCED)
        for name, kind in (("/fictitious", "avoid"), ("/waypoints", "manual")):
            # A slot per drone, all hidden (scale 0) until _draw_markers shows them.
            self._nodes[name] = self.scene.add_batched_meshes_simple(
                name, mv, mf, batched_wxyzs=_wxyzs(n), batched_positions=np.zeros((n, 3), np.float32),
                batched_scales=np.zeros(n, dtype=np.float32), batched_colors=MODE_COLORS[kind], **_INSTANCED)
        sv, sf = sphere_mesh(2)
        for i in range(len(view.pos)):
            r, g, b = (int(c) for c in DRONE_COLORS[i % len(DRONE_COLORS)])
            p = to_scene(cfg, view.pos[i], DRONE_Z)
            handles = self._handles_wanted(view, i)
            gz = self.scene.add_transform_controls(
                f"/drones/d{i}", scale=1.4, disable_rotations=True, depth_test=False, opacity=0.75,
                active_axes=(True, True, cfg.dims == 3), position=tuple(p), visible=bool(view.alive[i]),
                disable_axes=not handles, disable_sliders=not handles)
            # A batched mesh of one: the same shader program as the obstacles and targets (see
            # _INSTANCED below), where a plain mesh would add a program to every frame.
            body = self.scene.add_batched_meshes_simple(
                f"/drones/d{i}/body", sv, sf, batched_wxyzs=_wxyzs(1), batched_positions=np.zeros((1, 3), np.float32),
                batched_scales=np.full(1, 0.28, dtype=np.float32), batched_colors=(r, g, b), **_INSTANCED)
            label = self.scene.add_label(f"/drones/d{i}/label", f"d{i}", position=(0.0, 0.0, 0.45),
                                         anchor="bottom-center", font_screen_scale=0.9)
            self._hook_drone(i, gz, body)
            self._gizmos.append(gz)
            self._bodies.append(body)
            self._labels.append(label)
        self._drawn = _Drawn(key=self._static_key(view))
        self._drawn.pos = view.pos.copy()
        self._drawn.alive = view.alive.copy()
        self._drawn.labels = [f"d{i}" for i in range(len(view.pos))]
        self._drawn.handles = [self._handles_wanted(view, i) for i in range(len(view.pos))]

    def _handles_wanted(self, view: SessionView, i: int) -> bool:
        """The gizmo's handles show on the selected drone while paused (the paper edits paused).

        Hidden handles also keep frames cheap while playing: a gizmo is a dozen draw calls.
        """
        return (not view.playing) and i == self.selected and bool(view.alive[i])

    def _obstacle_cores(self, view: SessionView) -> None:
        """Obstacle centres as small solids, one batched mesh (their zones are in /world/lines)."""
        cfg = view.config
        O = len(view.obstacles)
        if cfg.dims == 2:
            v, f = cylinder_mesh(8)
            scales = np.tile(np.array([0.12, 0.12, 0.6], dtype=np.float32), (O, 1))
            centres = to_scene(cfg, view.obstacles, 0.0)
        else:
            v, f = sphere_mesh(1)
            scales = np.full(O, 0.12, dtype=np.float32)
            centres = to_scene(cfg, view.obstacles)
        self.scene.add_batched_meshes_simple(
            "/world/obstacles", v, f, batched_wxyzs=_wxyzs(O), batched_positions=centres.astype(np.float32),
            batched_scales=scales, batched_colors=OBSTACLE_COLOR, **_INSTANCED)

    def _hook_drone(self, i: int, gizmo: Any, body: Any) -> None:
        cfg = self._cfg
        assert cfg is not None

        @gizmo.on_update
        async def _(event: viser.TransformControlsEvent) -> None:
            # async: phases arrive in order (start, updates, end).  Python-side position updates
            # do not fire this, so the redraw loop cannot echo into it.
            if event.client is None or self.on_drag is None:
                return
            if event.phase == "start":
                self.dragging.add(i)
            elif event.phase == "end":
                self.dragging.discard(i)
            self.on_drag(i, event.phase, from_scene(cfg, event.target.position), event.client)

        @body.on_click
        def _(event: Any) -> None:
            if self.on_select is not None:
                self.on_select(i, event.client)

    def snap_drone(self, i: int, view: SessionView) -> None:
        """Put drone i's gizmo back on the drone (after a refused drag)."""
        self._gizmos[i].position = tuple(to_scene(view.config, view.pos[i], DRONE_Z))
        if self._drawn.pos is not None:
            self._drawn.pos[i] = view.pos[i]

    # ----- drawing ------------------------------------------------------------------------------------
    def update(self, view: SessionView) -> None:
        """Send what changed since the last call (rebuilding when the scenario or obstacles changed)."""
        if self._drawn.key != self._static_key(view):
            self.build(view)
        cfg = view.config
        d = self._drawn
        for i in range(len(view.pos)):
            alive = bool(view.alive[i])
            if d.alive is not None and bool(d.alive[i]) != alive:
                self._gizmos[i].visible = alive
            if i not in self.dragging and (d.pos is None or not np.array_equal(d.pos[i], view.pos[i])):
                self._gizmos[i].position = tuple(to_scene(cfg, view.pos[i], DRONE_Z))
            handles = self._handles_wanted(view, i) or i in self.dragging
            if d.handles is not None and d.handles[i] != handles:
                self._gizmos[i].disable_axes = not handles
                self._gizmos[i].disable_sliders = not handles
                d.handles[i] = handles
            mode = view.mode(i)
            text = f"d{i}" + (f" · {mode}" if mode else "") + ("" if alive else " · lost")
            if d.labels is not None and d.labels[i] != text:
                self._labels[i].text = text
                d.labels[i] = text
        d.pos = view.pos.copy()
        d.alive = view.alive.copy()

        tpos = to_scene(cfg, view.targets, TARGET_Z).astype(np.float32)
        tcol = np.array([TARGET_COLORS[s] for s in target_states(view)], dtype=np.uint8)
        tgt = self._nodes["targets"]
        if d.target_pos is None or not np.array_equal(d.target_pos, tpos):
            tgt.batched_positions = tpos
            d.target_pos = tpos
        if d.target_colors is None or not np.array_equal(d.target_colors, tcol):
            tgt.batched_colors = tcol
            d.target_colors = tcol

        self._draw_trails(view)
        self._draw_links(view)
        self._draw_markers(view)
        self._draw_lanes(view)
        self._belief.update(view)
        self._sensing.update(view)

    def _draw_trails(self, view: SessionView) -> None:
        # One ribbon mesh per drone (see ribbons()), with room for a whole trail: a trail that grows
        # moves vertices (the unused quads collapse to a point) and keeps its faces, so each redraw
        # sends one array, and the frame draws one plain mesh per drone where line segments were
        # an instance per segment (docs/drawing-costs.md).
        cfg = view.config
        jump = cfg.move_length + 1
        z = DRONE_Z if cfg.dims == 2 else 0.0
        crossed = cfg.dims == 3
        for i, tr in enumerate(view.trails):
            seg = np.zeros((0, 2, 3), np.float32)
            if len(tr) >= 2:
                a, b = tr[:-1], tr[1:]
                # A manual move is a jump, not a path flown: leave it out of the trail.
                ok = np.abs(b - a).max(axis=1) <= jump
                seg = np.stack([to_scene(cfg, a[ok], z), to_scene(cfg, b[ok], z)], axis=1).astype(np.float32)
            name = f"/trails/d{i}"
            if not self._drawn.changed(name, seg):
                continue
            room = max(TRAIL_FRAMES - 1, len(seg))
            full = np.zeros((room, 2, 3), np.float32)
            full[: len(seg)] = seg
            if len(seg):
                full[len(seg):] = seg[-1, 1]
            elif len(tr):
                full[:] = to_scene(cfg, tr[-1], z)
            verts, faces = ribbons(full, TRAIL_WIDTH, crossed=crossed)
            h = self._nodes.get(name)
            if h is None or len(h.vertices) != len(verts):
                if h is not None:
                    h.remove()
                tint = (DRONE_COLORS[i % len(DRONE_COLORS)].astype(np.int64) + 255) // 2   # lighter than the drone
                self._nodes[name] = _batched_of_one(self.scene, name, verts, faces, tuple(int(c) for c in tint))
            else:
                h.vertices = verts

    def _draw_links(self, view: SessionView) -> None:
        # One instance of a unit bar per drone (made in build), stretched from the drone to its
        # target and tinted by mode; a drone without a target has scale 0.  Instances of the solids'
        # program, where line segments would add a shader program to every frame (see _batched_of_one).
        cfg = view.config
        n = len(view.pos)
        z = LINK_Z if cfg.dims == 2 else 0.0
        pos = np.zeros((n, 3), np.float32)
        quat = np.tile(_IDENTITY, (n, 1))
        scale = np.zeros((n, 3), np.float32)
        cols = np.zeros((n, 3), np.uint8)
        for i in range(n):
            tgt, mode = drone_target(view, i) if view.alive[i] else (None, "")
            if tgt is None:
                continue
            a, b = to_scene(cfg, view.pos[i], z), to_scene(cfg, tgt, z)
            length = float(np.linalg.norm(b - a))
            if length < 1e-9:
                continue
            pos[i], quat[i] = a, _x_to(b - a)
            scale[i] = (length, LINK_WIDTH, LINK_WIDTH)
            cols[i] = MODE_COLORS.get(mode, (120, 120, 120))
        drawn = np.concatenate([pos.ravel(), quat.ravel(), scale.ravel(), cols.ravel().astype(np.float32)])
        if not self._drawn.changed("/links", drawn):
            return
        h = self._nodes["/links"]
        h.batched_positions = pos
        h.batched_wxyzs = quat.astype(np.float32)
        h.batched_scales = scale
        h.batched_colors = cols

    def _draw_markers(self, view: SessionView) -> None:
        # One batched mesh per kind with a slot per drone, made once (build): a marker that moves
        # or goes changes instance positions and scales in place.  Made anew at every change (a
        # drone avoiding moves its fictitious target every cycle) it cost the browser a node, a
        # geometry and a material per redraw.
        cfg = view.config
        n = len(view.pos)
        fict = np.zeros((n, cfg.dims))
        on_f = np.zeros(n, dtype=bool)
        for i in range(n):
            d = view.latest.get(i)
            if view.alive[i] and d is not None and d.mode == "avoid" and d.target is not None:
                fict[i], on_f[i] = d.target, True
        on_w = view.alive & view.waypoint_on
        if cfg.task == "cross":
            on_w &= ~is_goal_waypoint(cfg, view.waypoint)  # the goal line shows it
        for name, pts, on in (("/fictitious", fict, on_f), ("/waypoints", view.waypoint, on_w)):
            arr = to_scene(cfg, np.asarray(pts, dtype=np.float64).reshape(n, cfg.dims), TARGET_Z).astype(np.float32)
            arr[~on] = 0.0
            scales = np.where(on, MARKER_SCALE, 0.0).astype(np.float32)
            if not self._drawn.changed(name, np.concatenate([arr.ravel(), scales])):
                continue
            h = self._nodes[name]
            h.batched_positions = arr
            h.batched_scales = scales

    def _draw_lanes(self, view: SessionView) -> None:
        cfg = view.config
        for i, lanes in enumerate(view.lanes):
            name = f"/lanes/d{i}"
            p = (to_scene(cfg, np.array(lanes, dtype=np.float64)[..., :cfg.dims], 0.03).astype(np.float32)
                 if lanes else np.zeros((0, 2, 3), np.float32))
            if not self._drawn.changed(name, p):
                continue
            h = self._nodes.pop(name, None)
            if h is not None:
                h.remove()
            if len(p):
                verts, faces = ribbons(p, LINE_WIDTH, crossed=cfg.dims == 3)
                color = tuple(int(c) for c in DRONE_COLORS[i % len(DRONE_COLORS)] // 2 + 100)
                self._nodes[name] = _batched_of_one(self.scene, name, verts, faces, color)
