"""The supervisor in the browser: a viser server that renders one :class:`~hybridnav.session.Session`.

Threads: the session's run loop plays cycles and only sets a flag (its subscriber); one redraw
thread here takes a view of the session at most :data:`MAX_REDRAW_HZ` times a second and sends
what changed inside ``server.atomic()``; viser's own threads run the GUI handlers, which call
session commands; explanations run in a worker thread of their own.  The simulation never waits
for the browser.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from hybridnav.errors import HybridnavError
from hybridnav.session import Session, SessionEvent
from hybridnav.world import ACTIVE
from webui.panels import Panels, explanation_panels
from webui.scene import CELLS_PER_UNIT, SceneView, from_scene, ground_hit, to_scene

if TYPE_CHECKING:
    from webui.proxy import AuthSettings

log = logging.getLogger(__name__)

MAX_REDRAW_HZ = 30.0
#: the panel's refresh rate while playing (texts, timeline); the scene keeps MAX_REDRAW_HZ.  Each
#: refresh re-renders markdown in the browser's main thread (its cost: docs/drawing-costs.md);
#: 4 Hz still reads as a running counter
PANEL_HZ = 4.0
#: the observation image in the Explain tab is re-encoded at most this often
OBS_IMAGE_HZ = 4.0
#: a shift-click within this many cells of an active target (reach) picks that target
PICK_RADIUS = 4


class App:
    """A viser server bound to ``host:port`` (port 0: any free port) showing ``session``.

    ``App.port`` is the port actually used (viser moves to the next one when it is taken).
    """

    def __init__(self, session: Session, *, host: str = "127.0.0.1", port: int = 8080,
                 state_dir: str | Path = "states", verbose: bool = False) -> None:
        self.session = session
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(show_share_button=False, control_width="large", dark_mode=False)
        # The panel docked on the right rather than floating over the 3D view: the canvas then
        # covers only the area left of it, and software WebGL (CI, no GPU) pays every canvas pixel
        # several times a frame whether or not the panel hides it (docs/drawing-costs.md).
        self.server.gui.main_panel.dock_right()
        # No shadows or environment map: a large share of a software-rendered frame for little
        # information on a flat map (docs/drawing-costs.md).
        self.server.scene.configure_default_lights(True, cast_shadow=False)
        self.server.scene.configure_environment_map(None)
        self.host = host
        self._events: deque[SessionEvent] = deque(maxlen=100)
        self._dirty = threading.Event()
        self._closed = False
        self._explaining = threading.Lock()
        self._drag_resume: dict[int, bool] = {}
        self._obs_key: Any = None
        self._obs_t = 0.0
        self._panel_t = 0.0
        self.redraws = 0
        self.scene = SceneView(self.server.scene, on_drag=self._on_drag, on_select=self._on_scene_select)
        self.panels = Panels(self.server, session, notify=self._notify, on_select=self._on_select,
                             on_explain=self.explain, state_dir=Path(state_dir))
        self.scene.update(session.view())
        self.server.scene.on_click(modifier="shift")(self._on_shift_click)
        self.server.on_client_connect(self._on_connect)
        self._unsubscribe = session.subscribe(self._on_session_event)
        self._thread = threading.Thread(target=self._redraw_loop, name="hybridnav-redraw", daemon=True)
        self._thread.start()
        self._dirty.set()

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::") else "127.0.0.1"
        return f"http://{host}:{self.port}"

    def close(self) -> None:
        self._closed = True
        self._unsubscribe()
        self._dirty.set()
        self._thread.join(timeout=5)
        self.server.stop()

    # ----- redraw -----------------------------------------------------------------------------------
    def _on_session_event(self, event: SessionEvent) -> None:
        # Called from the session's threads: note it and return at once.
        if event.kind == "finished":
            self._events.append(event)
        self._dirty.set()

    def _redraw_loop(self) -> None:
        period = 1.0 / MAX_REDRAW_HZ
        while not self._closed:
            # Wake on a change; and every half second anyway for the throttled observation image.
            self._dirty.wait(timeout=0.5)
            if self._closed:
                return
            self._dirty.clear()
            t0 = time.perf_counter()
            try:
                self.redraw()
            except Exception:  # a bad frame must not end the UI
                log.exception("redraw failed")
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))

    def redraw(self) -> None:
        """Send the current state to every client (what changed since the last redraw)."""
        view = self.session.view()
        # The scene first, sent at once (not in viser's next 1/60 s window), so that a client can
        # draw it before it works through the panel's updates.
        with self.server.atomic():
            self.scene.selected = self.panels.selected
            self.scene.update(view)
        self.server.flush()
        # While playing, the panel (React, in the browser's main thread) refreshes at most
        # PANEL_HZ: at the scene's rate it takes frames from the 3D view on a slow client.
        now = time.perf_counter()
        if not view.playing or now - self._panel_t >= 1.0 / PANEL_HZ:
            self._panel_t = now
            with self.server.atomic():
                self.panels.update(view)
        else:
            self._dirty.set()   # the panel is due later: come back
        self.redraws += 1
        while self._events:
            ev = self._events.popleft()
            for client in self.server.get_clients().values():
                client.add_notification("Mission", ev.message, auto_close_seconds=6.0, color="blue")
        self._refresh_observation(view)

    def _refresh_observation(self, view: Any) -> None:
        i = self.panels.selected
        key = (view.version, i)
        now = time.perf_counter()
        if key == self._obs_key or now - self._obs_t < 1.0 / OBS_IMAGE_HZ:
            return
        self._obs_key, self._obs_t = key, now
        try:
            obs = self.session.observation(i) if view.alive[i] else None
        except HybridnavError:   # lost since the view was taken (or the mission changed)
            obs = None
        self.panels.show_observation(i, view.cycle, obs, view.config)

    # ----- clients and notifications -------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        cfg = self.session.config
        span = max(cfg.width, cfg.height) / CELLS_PER_UNIT
        # From the south, above, aimed at the centre (the panel is docked beside the view).
        client.camera.position = (0.0, -0.42 * span, 0.95 * span)
        client.camera.look_at = (0.0, 0.04 * span, 0.0)

    def _notify(self, client: Any, title: str, body: str, error: bool) -> None:
        if client is None:
            log.warning("%s: %s", title, body)
            return
        client.add_notification(title, body, auto_close_seconds=8.0 if error else 3.0,
                                color="red" if error else "green")

    # ----- selection, dragging, picking -------------------------------------------------------------------
    def _on_select(self, i: int) -> None:
        self.scene.selected = i
        self._obs_key = None
        self._dirty.set()

    def _on_scene_select(self, i: int, client: Any) -> None:
        try:
            self.panels.select(i)
        except HybridnavError as e:
            self._notify(client, "Refused", str(e), True)

    def _on_drag(self, i: int, phase: str, cell: np.ndarray, client: Any) -> None:
        s = self.session
        if phase == "start":
            # The paper's edits happen paused; resume after the drop if it was playing.
            self._drag_resume[i] = s.playing
            s.pause()
            return
        if phase != "end":
            return
        resume = self._drag_resume.pop(i, False)
        try:
            s.move_drone(i, list(cell[: s.config.dims]))
        except HybridnavError as e:
            self._notify(client, "Refused", str(e), True)
            self.scene.snap_drone(i, s.view())   # put the gizmo back where the drone is
        if resume:
            try:
                s.play()
            except HybridnavError:
                pass
        self._dirty.set()

    def _on_shift_click(self, event: Any) -> None:
        s = self.session
        i = self.panels.selected
        view = s.view()
        cfg = view.config
        z = 0.0
        if cfg.dims == 3:
            z = float(to_scene(cfg, view.pos[i])[2])
        hit = ground_hit(event.ray_origin, event.ray_direction, z)
        if hit is None:
            self._notify(event.client, "Refused", "click on the ground to choose where the drone goes", True)
            return
        cell = from_scene(cfg, hit)
        if cfg.dims == 3:
            cell[2] = view.pos[i][2]
        try:
            if cfg.task == "reach" and len(view.targets):
                d = np.abs(view.targets[:, :2] - cell[:2]).max(axis=1).astype(float)
                d[view.t_state != ACTIVE] = np.inf
                t = int(np.argmin(d))
                if d[t] <= PICK_RADIUS:
                    s.set_target(i, t)
                    return
            s.set_target(i, [float(v) for v in cell])
        except HybridnavError as e:
            self._notify(event.client, "Refused", str(e), True)

    # ----- explanations ---------------------------------------------------------------------------------------
    def explain(self, methods: tuple[str, ...], client: Any = None) -> None:
        """Explain the selected drone's decision in a worker thread (the Explain tab's buttons).

        Refused (HybridnavError) while another explanation runs or when the drone is lost; the
        result, or why it failed, goes to the Explain tab and a notification to ``client``
        (``None``: logged only).  :meth:`wait_explained` waits for it.

        Args:
            methods: names of :data:`hybridnav.session.EXPLAIN_METHODS`.
            client: the viser client that asked, or None.
        """
        if not self._explaining.acquire(blocking=False):
            raise HybridnavError("an explanation is already being computed; wait for it to finish")
        i = self.panels.selected
        try:
            cycle = self.session.cycle
            self.session.observation(i)   # refuse a lost drone now, not in the worker
        except BaseException:
            self._explaining.release()
            raise
        self.panels.explain_started(methods, i, cycle)

        def work() -> None:
            t0 = time.perf_counter()
            try:
                result = self.session.explain(i, methods)
                images = explanation_panels(result.explanation)
                self.panels.explain_done(result, images, time.perf_counter() - t0)
            except HybridnavError as e:
                self.panels.explain_failed(str(e))
                self._notify(client, "Explanation refused", str(e), True)
            except Exception as e:
                log.exception("explanation failed")
                self.panels.explain_failed(f"{type(e).__name__}: {e}")
                self._notify(client, "Explanation failed", f"{type(e).__name__}: {e}", True)
            finally:
                self._explaining.release()

        threading.Thread(target=work, name="hybridnav-explain", daemon=True).start()

    def wait_explained(self, timeout: float) -> bool:
        """Wait until no explanation is being computed; False if one still runs after ``timeout`` s."""
        if not self._explaining.acquire(timeout=timeout):
            return False
        self._explaining.release()
        return True


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(scenario: str = "reach2d-obstacles", seed: int = 0, *, host: str = "127.0.0.1", port: int = 8080,
          checkpoint: str | None = None, play: bool = True, state_dir: str | Path = "states",
          auth: AuthSettings | None = None) -> None:
    """Run the supervisor until Ctrl-C (``hybridnav serve``).

    With ``auth`` (``hybridnav serve`` gives it for a non-loopback host, or with ``--auth``) viser
    listens on a free loopback port and :class:`webui.proxy.AuthProxy` on ``host:port`` lets in
    only the holders of a token; without it the server is viser alone on ``host:port``, as before.
    """
    session = Session(scenario, seed, checkpoint=checkpoint)
    proxy = None
    try:
        if auth is None:
            app = App(session, host=host, port=port, state_dir=state_dir)
            url = app.url
        else:
            from webui.proxy import AuthProxy  # aiohttp: only when a token is asked for

            app = App(session, host="127.0.0.1", port=0, state_dir=state_dir)
            try:
                proxy = AuthProxy(app.port, auth, host=host, port=port)
            except BaseException:
                app.close()
                raise
            url = proxy.url()
    except BaseException:
        session.close()
        raise
    # The token is printed here only (the proxy logs no request addresses).
    fast = "with &fixedDpr=0.5 added to the address" if proxy else f"at {url}/?fixedDpr=0.5"
    print(f"hybridnav: supervising {session.config.name} (seed {seed}, {session.controller_kind}) at {url}\n"
          f"  (a browser without GPU acceleration renders faster {fast}: the 3D view "
          f"at half resolution)", flush=True)
    if proxy is not None and auth is not None and auth.watch_token is not None:
        print(f"  watch only (sees everything, changes nothing): {proxy.url('watch')}", flush=True)
    if play:
        session.play()
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        if proxy is not None:
            proxy.close()
        app.close()
        session.close()
