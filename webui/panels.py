"""The GUI: transport and timeline on top, then tabs (Mission, Drone, States, Explain).

Every control is shared by all clients (``server.gui``), so several tabs watching one mission
see the same controls and values.  Handlers turn clicks into :class:`~hybridnav.session.Session`
commands; a refused command becomes a notification for the client that asked.  The redraw loop
sets values from Python, which viser echoes as ``on_update`` events with ``event.client is
None``: every handler ignores those, so a refresh never re-enters the session.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

from hybridnav.agents import CONTROLLER_KINDS
from hybridnav.config import scenario_names
from hybridnav.errors import HybridnavError
from hybridnav.session import MAX_SPEED, Session, SessionView
from hybridnav.world import ACTIVE
from webui.belief import belief_text
from webui.cross import drone_text, status_counts
from webui.scene import MODE_COLORS, TARGET_COLORS, drone_target

log = logging.getLogger(__name__)

Notify = Callable[[Any, str, str, bool], None]
_FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
#: pixels per observation cell in the Explain tab
CELL_PX = 12


# ----- images -------------------------------------------------------------------------------------

def _grid_to_image(grid: np.ndarray) -> np.ndarray:
    """(S, S) indexed [x, y] -> (S, S) image rows top to bottom = y descending, columns = x."""
    return np.asarray(grid).T[::-1]


def _upscale(img: np.ndarray, k: int = CELL_PX) -> np.ndarray:
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def _side_by_side(levels: list[np.ndarray]) -> np.ndarray:
    """Several (H, W, 3) images in a row, 4 white pixels apart (3D: one per altitude level)."""
    if len(levels) == 1:
        return levels[0]
    gap = np.full((levels[0].shape[0], 4, 3), 255, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for k, im in enumerate(levels):
        if k:
            parts.append(gap)
        parts.append(im)
    return np.concatenate(parts, axis=1)


def observation_image(obs: np.ndarray) -> np.ndarray:
    """(C, S, S) observation -> (H, W, 3) uint8: forbidden dark red, target green, the distance
    term orange (closer to the focus) to blue (farther); the drone's cell outlined in black."""
    obs = np.asarray(obs, dtype=np.float64)
    C, S, _ = obs.shape
    levels = []
    for c in range(C):
        g = _grid_to_image(obs[c])
        img = np.empty((S, S, 3))
        t = np.clip(g / 0.9, -1, 1)[..., None]
        white = np.array([250.0, 250.0, 250.0])
        orange = np.array([245.0, 140.0, 30.0])
        blue = np.array([60.0, 120.0, 220.0])
        img[:] = np.where(t >= 0, white + t * (orange - white), white - t * (blue - white))
        img[g <= -1.0] = (120, 20, 20)
        img[g >= 1.0] = (40, 170, 60)
        big = _upscale(img.astype(np.uint8))
        h = S // 2
        r0, c0 = (S - 1 - h) * CELL_PX, h * CELL_PX
        big[r0:r0 + CELL_PX, c0:c0 + 2] = 0
        big[r0:r0 + CELL_PX, c0 + CELL_PX - 2:c0 + CELL_PX] = 0
        big[r0:r0 + 2, c0:c0 + CELL_PX] = 0
        big[r0 + CELL_PX - 2:r0 + CELL_PX, c0:c0 + CELL_PX] = 0
        levels.append(big)
    return _side_by_side(levels)


def observation_parts(config: Any, channels: int) -> str:
    """What the images of an observation are, left to right, when there are several: the altitude
    levels in 3D; in 2D the map, then the target's offset planes of the detour view (``obs_target_offset``)."""
    if config is None or channels == 1:
        return ""
    if config.dims == 3:
        step, h = config.level_step, channels // 2
        levels = ", ".join(f"z{(k - h) * step:+d}" if k != h else "z (its own)" for k in range(channels))
        return f"; one image per altitude level, left to right: {levels}"
    return ("; left, the map; then the target's offset beyond the window along x, then along y "
            "(each a constant plane: orange toward +, blue toward −)")


#: colours of contributions: (for, against), as in the paper's Figures 12 (LIME) and 13 (SHAP)
CONTRIB_COLORS = {"lime": ((40, 170, 60), (215, 40, 40)), "shap": ((255, 0, 128), (0, 138, 255))}


def contribution_image(grid: np.ndarray, vmax: float, method: str) -> np.ndarray:
    """(C, S, S) contributions -> (H, W, 3): colour by sign, intensity by |value| / vmax."""
    pos, neg = (np.array(c, dtype=np.float64) for c in CONTRIB_COLORS[method])
    white = np.array([255.0, 255.0, 255.0])
    levels = []
    for c in range(grid.shape[0]):
        g = _grid_to_image(np.asarray(grid[c], dtype=np.float64))
        a = np.clip(np.abs(g) / max(vmax, 1e-12), 0, 1)[..., None]
        img = np.where(g[..., None] >= 0, white + a * (pos - white), white + a * (neg - white))
        levels.append(_upscale(img.astype(np.uint8), 8))
    return _side_by_side(levels)


def explanation_panels(explanation: Any) -> list[tuple[str, np.ndarray]]:
    """(title, image) per method and action of a :class:`hybridnav.explain.Explanation`.

    Actions come from the most to the least probable (the paper's Figure 13 order); one colour
    scale per method, shared by its actions, so their maps compare.
    """
    probs = np.asarray(explanation.probs, dtype=np.float64)
    names = explanation.action_names
    out: list[tuple[str, np.ndarray]] = []
    for method in ("lime", "shap"):
        grids = explanation.contributions.get(method)
        if grids is None:
            continue
        grids = np.asarray(grids, dtype=np.float64)
        vmax = float(np.max(np.abs(grids))) if grids.size else 1.0
        for a in explanation.order():
            title = f"{method.upper()} · {names[a]} (p={probs[a]:.2f})"
            out.append((title, contribution_image(grids[a], vmax, method)))
    return out


# ----- the panels -----------------------------------------------------------------------------------

def widget_id(handle: Any) -> str:
    """The id viser's messages carry for a GUI widget (what a client sends when it is used): for
    clients that speak viser's protocol themselves (``benchmarks/soak.py``, the tests)."""
    return str(handle._impl.uuid)   # viser 1.1 keeps it in the handle's private state only


class Panels:
    """Builds the GUI once and refreshes it from session views.

    Args:
        server: the viser server (its shared ``gui``).
        session: the mission.
        notify: ``notify(client, title, body, is_error)``.
        on_select: called with the drone index when the selected drone changes.
        on_explain: called with the methods and the client when LIME / SHAP is asked for.
        state_dir: where "Save file" / "Load file" read and write (file names only).
    """

    def __init__(self, server: viser.ViserServer, session: Session, *, notify: Notify,
                 on_select: Callable[[int], None], on_explain: Callable[[tuple[str, ...], Any], None],
                 state_dir: Path) -> None:
        self.server = server
        self.session = session
        self.notify = notify
        self.on_select = on_select
        self.on_explain = on_explain
        self.state_dir = state_dir
        self.selected = 0
        self._shown: dict[str, Any] = {}
        gui = server.gui
        v = session.view()

        self.status = gui.add_markdown(self._status_text(v))
        self.run = gui.add_button_group("Run", ("Play", "Pause", "Step"))
        self.speed = gui.add_slider("Speed (cycles/s)", min=0.5, max=min(60.0, MAX_SPEED), step=0.5,
                                    initial_value=min(60.0, max(0.5, v.speed)))
        self.timeline = gui.add_slider("Timeline", min=0, max=max(1, v.history_len - 1), step=1,
                                       initial_value=v.cursor)
        self.travel = gui.add_button_group("History", ("Back", "Forward", "Newest"))
        self.frame_info = gui.add_markdown("")

        tabs = gui.add_tab_group()
        with tabs.add_tab("Mission", viser.Icon.MAP):
            names = scenario_names()
            if v.config.name not in names:
                names = [v.config.name, *names]
            self.scenario = gui.add_dropdown("Scenario", tuple(names), initial_value=v.config.name)
            self.controller = gui.add_dropdown("Controller", tuple(CONTROLLER_KINDS), initial_value=v.controller)
            self.seed = gui.add_number("Seed", initial_value=v.seed, min=0, step=1)
            self.reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
            self.metrics = gui.add_markdown("")
            self.belief = gui.add_checkbox("Belief heatmap", initial_value=False,
                                           hint="Where the drones think unfound targets can be (search)")
            self.belief_info = gui.add_markdown("")
            gui.add_html(_legend_html())
        with tabs.add_tab("Drone", viser.Icon.DRONE):
            self.drone = gui.add_dropdown("Drone", tuple(f"d{i}" for i in range(len(v.pos))), initial_value="d0")
            self.drone_info = gui.add_markdown("")
            self.position = gui.add_vector3("Position (cells)", initial_value=self._pos3(v, 0), step=1.0)
            self.target = gui.add_dropdown("Target", self._target_options(v), initial_value="auto")
            gui.add_markdown("Drag a drone's gizmo to move it; **shift-click** the ground to send the selected "
                             "drone there (or to the target under the click). *auto* lets the navigator choose.")
            self.drones_table = gui.add_markdown("")
        with tabs.add_tab("States", viser.Icon.DEVICE_FLOPPY):
            self.save_name = gui.add_text("Save name", initial_value="")
            self.save_btn = gui.add_button("Save state")
            self.saved = gui.add_dropdown("Saved states", ("(none)",), initial_value="(none)")
            self.saved_ops = gui.add_button_group("Saved state", ("Restore", "Delete"))
            self.file_name = gui.add_text("File name", initial_value="mission.json")
            self.file_ops = gui.add_button_group("File", ("Save file", "Load file"))
            gui.add_markdown(f"Files are kept in `{state_dir}` on the server.")
        with tabs.add_tab("Explain", viser.Icon.BULB):
            self.explain_info = gui.add_markdown("")
            self.obs_image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Observation",
                                           format="png")
            self.explain_ops = gui.add_button_group("Explain", ("LIME", "SHAP", "Both"))
            self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
            self.explain_status = gui.add_markdown("")
            self.explain_folder = gui.add_folder("Contributions per action (most probable first)")
        self._explain_images: list[Any] = []
        self._hook()

    # ----- handlers -----------------------------------------------------------------------------------
    def _guard(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def handler(event: Any) -> None:
            if event.client is None:   # our own refresh, echoed by viser
                return
            try:
                fn(event)
            except HybridnavError as e:
                self.notify(event.client, "Refused", str(e), True)
            except Exception as e:  # the server keeps running; the user sees why nothing happened
                log.exception("GUI handler failed")
                self.notify(event.client, "Internal error", f"{type(e).__name__}: {e}", True)
        return handler

    def _hook(self) -> None:
        s = self.session
        g = self._guard

        def run(event: Any) -> None:
            {"Play": s.play, "Pause": s.pause, "Step": lambda: s.step(1)}[event.target.value]()

        def travel(event: Any) -> None:
            {"Back": s.back, "Forward": s.forward, "Newest": lambda: s.goto(-1)}[event.target.value]()

        def timeline(event: Any) -> None:
            idx = int(round(event.target.value))
            if idx != s.cursor:
                s.goto(idx)

        def reset(event: Any) -> None:
            name = self.scenario.value
            seed = int(self.seed.value)
            if name == s.config.name:   # keep the current scenario's overrides (e.g. more obstacles)
                s.reset(None, seed, controller=self.controller.value)
            else:
                s.reset(name, seed, controller=self.controller.value)

        def select(event: Any) -> None:
            self.select(int(event.target.value[1:]))

        def move(event: Any) -> None:
            D = s.config.dims
            try:
                s.move_drone(self.selected, list(event.target.value)[:D])
            except HybridnavError:
                self._refresh_drone(s.view(), force=True)   # show where the drone really is
                raise

        def target(event: Any) -> None:
            val = event.target.value
            if val == "auto":
                s.set_target(self.selected, None)
            elif val.startswith("T"):
                s.set_target(self.selected, int(val[1:].split()[0]))
            else:
                self._refresh_drone(s.view(), force=True)
                raise HybridnavError("to head to a point, shift-click it on the ground")

        def save(event: Any) -> None:
            name = self.save_name.value.strip() or None
            used = s.save(name)
            self.notify(event.client, "Saved", f"state saved as {used!r}", False)

        def saved_ops(event: Any) -> None:
            name = self.saved.value
            if name == "(none)":
                raise HybridnavError("no state saved yet: press Save state first")
            if event.target.value == "Restore":
                s.restore(name)
            else:
                s.delete_save(name)

        def file_ops(event: Any) -> None:
            path = self._state_path(self.file_name.value)
            if event.target.value == "Save file":
                s.save_file(path)
                self.notify(event.client, "Saved", f"mission written to {path}", False)
            else:
                s.load_file(path)
                self.notify(event.client, "Loaded", f"mission read from {path}", False)

        def explain(event: Any) -> None:
            methods = {"LIME": ("lime",), "SHAP": ("shap",), "Both": ("lime", "shap")}[event.target.value]
            self.on_explain(methods, event.client)

        self.run.on_click(g(run))
        self.travel.on_click(g(travel))
        self.timeline.on_update(g(timeline))
        self.speed.on_update(g(lambda e: s.set_speed(float(e.target.value))))
        self.belief.on_update(g(lambda e: s.set_show_belief(bool(e.target.value))))
        self.reset.on_click(g(reset))
        self.drone.on_update(g(select))
        self.position.on_update(g(move))
        self.target.on_update(g(target))
        self.save_btn.on_click(g(save))
        self.saved_ops.on_click(g(saved_ops))
        self.file_ops.on_click(g(file_ops))
        self.explain_ops.on_click(g(explain))

    def _state_path(self, name: str) -> Path:
        """A file name inside the state directory: never a path a remote client could aim elsewhere."""
        name = name.strip()
        if not _FILE_NAME.match(name):
            raise HybridnavError(f"file name must be 1 to 64 letters, digits, '.', '_' or '-' (no folders), "
                                 f"got {name!r}")
        if not name.endswith(".json"):
            name += ".json"
        self.state_dir.mkdir(parents=True, exist_ok=True)
        return self.state_dir / name

    def select(self, i: int) -> None:
        n = self.session.config.n_drones
        if not 0 <= i < n:
            raise HybridnavError(f"drone must be d0..d{n - 1}")
        self.selected = i
        self.drone.value = f"d{i}"  # type: ignore[misc]  # viser types hide the setter
        self.on_select(i)

    # ----- refresh ---------------------------------------------------------------------------------------
    def _set(self, key: str, handle: Any, attr: str, value: Any) -> None:
        """Assign only when the value differs from the last one sent (each assignment is a message)."""
        if self._shown.get(key) != value:
            self._shown[key] = value
            setattr(handle, attr, value)

    def update(self, v: SessionView) -> None:
        self._set("status", self.status, "content", self._status_text(v))
        self._set("tl_max", self.timeline, "max", max(1, v.history_len - 1))
        self._set("tl", self.timeline, "value", v.cursor)
        self._set("tl_disabled", self.timeline, "disabled", v.history_len < 2)
        self._set("speed", self.speed, "value", min(60.0, max(0.5, v.speed)))
        self._set("frame", self.frame_info, "content",
                  f"frame {v.cursor + 1} of {v.history_len} · {v.frame_kind}" + (f" · {v.frame_note}"
                                                                                 if v.frame_note else ""))
        names = tuple(self.scenario.options)
        if v.config.name not in names:
            self.scenario.options = (v.config.name, *names)
        self._set("scenario", self.scenario, "value", v.config.name)
        self._set("controller", self.controller, "value", v.controller)
        self._set("seed", self.seed, "value", v.seed)
        self._set("metrics", self.metrics, "content", self._metrics_text(v))
        self._set("belief_info", self.belief_info, "content", belief_text(v))
        drones = tuple(f"d{i}" for i in range(len(v.pos)))
        if tuple(self.drone.options) != drones:
            self.drone.options = drones
            if self.selected >= len(drones):
                self.selected = 0
            self.drone.value = f"d{self.selected}"  # type: ignore[misc]  # viser types hide the setter
        self._refresh_drone(v)
        saves = tuple(v.saves) or ("(none)",)
        if tuple(self.saved.options) != saves:
            current = self.saved.value
            self.saved.options = saves
            self.saved.value = current if current in saves else saves[-1]  # type: ignore[misc]  # viser types hide the setter

    def _refresh_drone(self, v: SessionView, force: bool = False) -> None:
        i = self.selected
        if force:
            self._shown.pop("pos", None)
            self._shown.pop("target", None)
        self._set("pos", self.position, "value", self._pos3(v, i))
        opts = self._target_options(v)
        if tuple(self.target.options) != opts:
            self.target.options = opts
            self._shown.pop("target", None)
        self._set("target", self.target, "value", self._target_value(v, i))
        self._set("drone_info", self.drone_info, "content", self._drone_text(v, i))
        self._set("drones_table", self.drones_table, "content", self._drones_table(v))

    # ----- texts ------------------------------------------------------------------------------------------
    @staticmethod
    def _pos3(v: SessionView, i: int) -> tuple[float, float, float]:
        p = [float(x) for x in v.pos[i]]
        return (p[0], p[1], p[2] if len(p) > 2 else 0.0)

    @staticmethod
    def _target_options(v: SessionView) -> tuple[str, ...]:
        opts = ["auto"]
        if v.config.task == "reach":
            opts += [f"T{t}" for t in range(len(v.targets)) if v.t_state[t] == ACTIVE]
        opts.append("point (shift-click)")
        return tuple(opts)

    @staticmethod
    def _target_value(v: SessionView, i: int) -> str:
        if v.waypoint_on[i]:
            return "point (shift-click)"
        if v.pinned[i] and v.assigned[i] >= 0 and v.t_state[v.assigned[i]] == ACTIVE:
            return f"T{int(v.assigned[i])}"
        return "auto"

    @staticmethod
    def _status_text(v: SessionView) -> str:
        state = "playing" if v.playing else "paused"
        if v.finished:
            state = f"over: {v.finished}"
        learned, rules = v.mode_shares()
        # Imperfect sensing: how many obstacles the drones know (the pale ones they have not sensed).
        sensed = "" if v.sensed is None else f"obstacles sensed {int(v.sensed.sum())}/{len(v.sensed)} · "
        return (f"**Cycle {v.cycle}** / {v.config.max_cycles} · {status_counts(v)} · "
                f"hits {v.hits} · {sensed}learned {100 * learned:.0f}% · rules {100 * rules:.0f}% · *{state}*")

    @staticmethod
    def _metrics_text(v: SessionView) -> str:
        total = sum(v.mode_counts.values())
        mix = ", ".join(f"{m} {100 * c / total:.0f}%" for m, c in sorted(v.mode_counts.items(), key=lambda x: -x[1]))
        c = v.config
        return (f"**{c.name}** · seed {v.seed} · controller *{v.controller}*\n\n"
                f"{c.task}, {c.dims}D, {c.width}×{c.height} cells: {len(v.pos)} drones, {len(v.obstacles)} obstacles "
                f"(zone radius {c.obstacle_radius:g}), {len(v.targets)} targets, {c.max_cycles} cycles\n\n"
                f"Decisions so far: {mix or 'none yet'} ({total} drone-cycles)")

    @staticmethod
    def _drone_text(v: SessionView, i: int) -> str:
        crossing = drone_text(v, i)
        if crossing is not None and not v.alive[i]:
            return crossing
        if not v.alive[i]:
            return f"**d{i}** hit an obstacle and left the scene."
        d = v.latest.get(i)
        tgt, mode = drone_target(v, i)
        where = "—" if tgt is None else "(" + ", ".join(f"{x:.0f}" for x in tgt) + ")"
        assigned = f"T{int(v.assigned[i])}" if v.assigned[i] >= 0 else "none"
        reason = d.reason if d is not None else ""
        head = "" if crossing is None else crossing + "\n\n"
        return (f"{head}**d{i}** · mode **{mode if d is not None else '—'}** · heading to {where} · "
                f"assigned {assigned}\n\n{reason}")

    @staticmethod
    def _drones_table(v: SessionView) -> str:
        rows = ["| drone | mode | x, y" + (", z" if v.config.dims == 3 else "") + " | target |",
                "|---|---|---|---|"]
        for i in range(len(v.pos)):
            mode = v.mode(i) or "—"
            if not v.alive[i]:
                mode = "lost"
            tgt = f"T{int(v.assigned[i])}" if v.assigned[i] >= 0 else "—"
            if v.waypoint_on[i]:
                tgt = "point"
            rows.append(f"| d{i} | {mode} | {', '.join(str(int(x)) for x in v.pos[i])} | {tgt} |")
        return "\n".join(rows)

    # ----- the Explain tab ------------------------------------------------------------------------------------
    def show_observation(self, drone: int, cycle: int, obs: np.ndarray | None, config: Any = None) -> None:
        if obs is None:
            self._set("explain_info", self.explain_info, "content", f"**d{drone}** has left the scene.")
            return
        self._set("explain_info", self.explain_info, "content",
                  f"**d{drone}**, cycle {cycle}: what the drone sees, a {obs.shape[-1]}×{obs.shape[-1]} window "
                  "(dark red forbidden, green target, orange closer to its goal, blue farther)"
                  + observation_parts(config, obs.shape[0]) + ".")
        self.obs_image.image = observation_image(obs)

    def explain_started(self, methods: tuple[str, ...], drone: int, cycle: int) -> None:
        self.progress.value = 0.0  # type: ignore[misc]  # viser types hide the setter
        self.progress.visible = True
        names = " + ".join(m.upper() for m in methods)
        self.explain_status.content = f"Computing {names} for d{drone} at cycle {cycle}…"

    def explain_failed(self, message: str) -> None:
        self.progress.visible = False
        self.explain_status.content = f"Explanation failed: {message}"

    def explain_done(self, result: Any, images: list[tuple[str, np.ndarray]], seconds: float) -> None:
        """Replace the per-action maps with ``images`` ((title, HxWx3) pairs, see :func:`explanation_panels`)."""
        for h in self._explain_images:
            h.remove()
        self._explain_images = []
        with self.explain_folder:
            for title, img in images:
                self._explain_images.append(self.server.gui.add_image(img, label=title, format="png"))
        self.progress.value = 100.0  # type: ignore[misc]  # viser types hide the setter
        self.progress.visible = False
        self.explain_status.content = (f"d{result.drone} at cycle {result.cycle}: {len(images)} maps in "
                                       f"{seconds:.1f} s, actions from most to least probable. LIME: green for "
                                       "the action, red against; SHAP: pink for, blue against.")


def _legend_html() -> str:
    def chip(rgb: tuple[int, int, int], text: str) -> str:
        r, g, b = rgb
        return (f'<span style="display:inline-block;width:10px;height:10px;background:rgb({r},{g},{b});'
                f'margin:0 4px 0 8px;border-radius:2px"></span>{text}')
    targets = "".join(chip(c, n) for n, c in TARGET_COLORS.items())
    modes = "".join(chip(c, n) for n, c in MODE_COLORS.items())
    return (f'<div style="font-size:0.8em;line-height:1.8">Targets:{targets}<br>Line to target, by mode:{modes}'
            f'<br>{chip((220, 60, 60), "forbidden: margin and security zones")}</div>')
