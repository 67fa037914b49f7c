"""The web supervisor in a real browser: Debian's chromium driven by Playwright against the real server.

One server (in this process, on a free port) and one page serve the whole module: a page costs
seconds of shader compilation in software WebGL, so the tests share it and each test sets the
state it needs through the session first.  The tests without the ``browser`` mark exercise the
UI's Python side (coordinates, dragging, picking) without chromium.
"""

from __future__ import annotations

import io
import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from waiting import wait_until

from hybridnav.errors import HybridnavError
from hybridnav.session import Session
from webui.app import App, is_loopback
from webui.scene import DRONE_Z, from_scene, ground_hit, to_scene

# ----- helpers -------------------------------------------------------------------------------------

NODE_POS_JS = """(name) => {
  const o = window.__viserMutable && window.__viserMutable.nodeRefFromName[name];
  return o ? [o.position.x, o.position.y, o.position.z] : null;
}"""




def page_cycle(page: Any) -> int:
    m = re.search(r"Cycle (\d+)", page.inner_text("body"))
    assert m, "no cycle counter on the page"
    return int(m.group(1))


def node_pos(page: Any, name: str) -> np.ndarray | None:
    p = page.evaluate(NODE_POS_JS, name)
    return None if p is None else np.array(p)


def drone_scene_pos(session: Session, i: int) -> np.ndarray:
    v = session.view()
    return to_scene(v.config, v.pos[i], DRONE_Z)


def wait_drone_drawn(page: Any, session: Session, i: int, timeout: float = 10.0) -> None:
    want = drone_scene_pos(session, i)
    wait_until(lambda: (p := node_pos(page, f"/drones/d{i}")) is not None and np.allclose(p, want, atol=1e-4),
               timeout, what=f"drone {i} drawn at {want}")


def field_inputs(page: Any, label: str) -> Any:
    """The <input>s of a viser GUI field: they sit in the label's nearest Flex-root ancestor."""
    lab = page.get_by_text(label, exact=True).first
    return lab.locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]").locator("input")


def click(page: Any, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).first.click()


def free_cell(session: Session) -> list[int]:
    w = session.world_copy()
    free = np.argwhere(w.free_mask(0))
    centre = np.array(w.config.shape) // 2 + 17
    k = np.argsort(((free - centre) ** 2).sum(axis=1))
    for c in free[k]:
        if not any((c == p).all() for p in w.pos[0]) and not any((c == t).all() for t in w.targets[0]):
            return [int(v) for v in c]
    raise AssertionError("no free cell")


# ----- fixtures ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[App]:
    session = Session("reach2d-obstacles", 0, speed=8.0)
    a = App(session, host="127.0.0.1", port=0, state_dir=tmp_path_factory.mktemp("states"))
    yield a
    a.close()
    session.close()


@pytest.fixture(scope="module")
def page(app: App, browser: Any) -> Iterator[Any]:
    pg = browser.new_page(viewport={"width": 1280, "height": 800})
    pg.set_default_timeout(20_000)
    pg.goto(app.url)
    pg.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=60_000)
    pg.wait_for_function("window.__viserMutable && window.__viserMutable.nodeRefFromName['/drones/d1']",
                         timeout=60_000)
    time.sleep(0.5)
    yield pg
    pg.close()


@pytest.fixture()
def session(app: App, page: Any) -> Session:
    """The app's session, paused at a fresh mission (seed 0), drawn on the page."""
    s = app.session
    s.reset("reach2d-obstacles", 0)
    wait_until(lambda: page_cycle(page) == 0, what="the page to show the new mission")
    page.get_by_role("tab", name="Mission").click()
    return s


# ----- browser tests ------------------------------------------------------------------------------------

@pytest.mark.browser
def test_page_connects_and_draws_the_scene(page: Any, session: Session) -> None:
    names = page.evaluate("Object.keys(window.__viserMutable.nodeRefFromName)")
    for n in ("/world/lines", "/world/obstacles", "/targets", "/drones/d0/body", "/drones/d1/label"):
        assert n in names
    wait_drone_drawn(page, session, 0)
    from PIL import Image

    canvas = max(page.locator("canvas").all(), key=lambda c: (c.bounding_box() or {"width": 0})["width"])
    box = canvas.bounding_box()
    assert box and box["width"] > 400

    def drawn() -> bool:
        # The client fades the scene in after connecting: poll until it is fully drawn.
        img = np.asarray(Image.open(io.BytesIO(page.screenshot(clip=box))).convert("RGB"), dtype=np.float64)
        # Not blank, and the border margin's hatch and the security zones (red lines) are on screen.
        reddish = (img[..., 0] > img[..., 1] + 25) & (img[..., 0] > img[..., 2] + 25)
        return img.std() > 8.0 and reddish.mean() > 0.003

    wait_until(drawn, timeout=40, every=0.5, what="a drawn 3D canvas (not blank, margin and zones visible)")


@pytest.mark.browser
def test_belief_heatmap_toggles_on_the_ground(page: Any, session: Session) -> None:
    """The Mission tab's toggle draws the controllers' belief (a fleeing search) as one ground node."""
    session.reset("search2d-moving-groups-2", 1, controller="hybrid")
    session.step(150)
    wait_until(lambda: page_cycle(page) == 150, what="cycle 150 on the page")
    has = "(n) => !!(window.__viserMutable && window.__viserMutable.nodeRefFromName[n])"
    assert not page.evaluate(has, "/belief")
    page.get_by_text("Belief heatmap", exact=True).first.click()
    wait_until(lambda: page.evaluate(has, "/belief"), timeout=15, what="the /belief node drawn")
    wait_until(lambda: "unfound targets expected" in page.inner_text("body"), what="the belief's line in the panel")
    page.get_by_text("Belief heatmap", exact=True).first.click()
    wait_until(lambda: not page.evaluate(has, "/belief"), timeout=15, what="the /belief node removed")


@pytest.mark.browser
def test_a_windy_mission_draws_the_wind_arrow_and_the_drone_tab_names_the_estimate(page: Any, session: Session,
                                                                                  app: App) -> None:
    """Wind (issue 22): the scenario's wind is an arrow with its label beside the world, and a move the
    drone's wind estimate changed says so in the Drone tab (seed 0: drone 1's first move)."""
    shown = "(n) => { const o = window.__viserMutable && window.__viserMutable.nodeRefFromName[n]; " \
            "return !!(o && o.visible); }"
    names = "Object.keys(window.__viserMutable.nodeRefFromName)"
    assert not page.evaluate(shown, "/wind")   # without wind the arrow is there, hidden
    session.reset("reach2d-obstacles-wind", 0)
    session.step(1)
    wait_until(lambda: page_cycle(page) == 1 and "reach2d-obstacles-wind" in page.inner_text("body"), timeout=30,
               what="the windy mission on the page")
    wait_until(lambda: page.evaluate(shown, "/wind") and "/wind/label" in page.evaluate(names),
               timeout=30, what="the wind arrow shown, with its label")
    app.panels.select(1)
    page.get_by_role("tab", name="Drone").click()
    wait_until(lambda: "d1** · mode **avoid**" in app.panels.drone_info.content, what="the Drone tab to show d1")
    assert "wind: " in app.panels.drone_info.content and "margin" in app.panels.drone_info.content
    wait_until(lambda: "within the downwind margin" in page.inner_text("body"), what="the reason on the page")
    app.panels.select(0)


@pytest.mark.browser
def test_pause_stops_the_cycle_counter(page: Any, session: Session) -> None:
    click(page, "Play")
    wait_until(lambda: page_cycle(page) >= 3, timeout=15, what="the cycle counter to run")
    click(page, "Pause")
    wait_until(lambda: not session.playing, what="the session to pause")
    time.sleep(0.3)   # the last cycle's redraw
    c = page_cycle(page)
    assert c == session.cycle
    time.sleep(1.0)
    assert page_cycle(page) == c and session.cycle == c, "cycles went on after Pause"


@pytest.mark.browser
def test_step_advances_exactly_one_cycle(page: Any, session: Session) -> None:
    c = session.cycle
    click(page, "Step")
    wait_until(lambda: page_cycle(page) == c + 1, what="the page to show one more cycle")
    assert session.cycle == c + 1
    time.sleep(0.5)
    assert session.cycle == c + 1 and not session.playing
    wait_drone_drawn(page, session, 0)


@pytest.mark.browser
def test_timeline_goes_back_to_an_earlier_state(page: Any, session: Session) -> None:
    session.step(12)
    early = session.frames()[4].pos.copy()
    wait_until(lambda: page_cycle(page) == 12, what="cycle 12 on the page")
    click(page, "Back")
    wait_until(lambda: session.cursor == 11 and page_cycle(page) == 11, what="Back to cycle 11")
    # The timeline's number box: type a frame, press Enter.
    box = field_inputs(page, "Timeline").last
    box.fill("4")
    box.press("Enter")
    wait_until(lambda: session.cursor == 4, what="the timeline to restore frame 4")
    np.testing.assert_array_equal(session.world_copy().pos[0], early)
    wait_until(lambda: page_cycle(page) == 4, what="cycle 4 on the page")
    wait_drone_drawn(page, session, 0)
    wait_drone_drawn(page, session, 1)


@pytest.mark.browser
def test_editing_coordinates_moves_the_drone(page: Any, session: Session) -> None:
    page.get_by_role("tab", name="Drone").click()
    cell = free_cell(session)
    inputs = field_inputs(page, "Position (cells)")
    assert inputs.count() == 3
    inputs.nth(0).fill(str(cell[0]))
    inputs.nth(0).press("Enter")
    inputs.nth(1).fill(str(cell[1]))
    inputs.nth(1).press("Enter")
    wait_until(lambda: session.world_copy().pos[0, 0].tolist() == cell, what=f"drone 0 at {cell} in the session")
    assert session.view().mode(0) == "manual"
    wait_drone_drawn(page, session, 0)
    # A refused position is a notification; the drone stays, the server goes on.
    inputs.nth(0).fill("2")
    inputs.nth(0).press("Enter")
    page.get_by_text("Refused").first.wait_for(timeout=10_000)
    assert session.world_copy().pos[0, 0].tolist() == cell
    click(page, "Step")
    wait_until(lambda: session.cycle == 1, what="the mission to go on after a refusal")


SCREEN_XY_JS = """([x, y, z]) => {
  const m = window.__viserMutable;
  const g = m.nodeRefFromName['/world/lines'];
  const v = g.position.clone().set(x, y, z);
  g.parent.localToWorld(v);     // scene coordinates (z up) -> three.js world
  v.project(m.camera);
  const r = m.canvas.getBoundingClientRect();
  return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
}"""


@pytest.mark.browser
def test_clicking_a_drone_selects_it(page: Any, session: Session, app: App) -> None:
    wait_drone_drawn(page, session, 1)
    assert app.panels.selected == 0
    xy = page.evaluate(SCREEN_XY_JS, [float(v) for v in drone_scene_pos(session, 1)])
    page.mouse.click(xy[0], xy[1])
    wait_until(lambda: app.panels.selected == 1, what="drone 1 selected by a click on it")
    page.get_by_role("tab", name="Drone").click()
    wait_until(lambda: "d1** · mode" in app.panels.drone_info.content, what="the Drone tab to show d1")
    app.panels.select(0)


@pytest.mark.browser
def test_shift_click_on_the_ground_sends_the_selected_drone_there(page: Any, session: Session) -> None:
    cell = free_cell(session)
    cfg = session.config
    ground = to_scene(cfg, np.array(cell), 0.0)
    xy = page.evaluate(SCREEN_XY_JS, [float(v) for v in ground])
    page.keyboard.down("Shift")
    page.mouse.click(xy[0], xy[1])
    page.keyboard.up("Shift")
    w = wait_until(lambda: (w := session.world_copy()).waypoint_on[0, 0] and w, what="a waypoint for drone 0")
    # The click lands within a cell or two of the aimed cell (pixel rounding of the projection).
    assert np.abs(w.waypoint[0, 0] - cell).max() <= 2


@pytest.mark.browser
def test_two_tabs_see_the_same_mission(page: Any, session: Session, browser: Any, app: App) -> None:
    other = browser.new_page(viewport={"width": 1000, "height": 700})
    try:
        other.goto(app.url)
        other.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=60_000)
        other.wait_for_function("window.__viserMutable && window.__viserMutable.nodeRefFromName['/drones/d0']",
                                timeout=60_000)
        wait_until(lambda: page_cycle(other) == session.cycle, what="the second tab to show the mission")
        other.get_by_role("button", name="Step", exact=True).first.click()
        wait_until(lambda: page_cycle(page) == 1, what="the first tab to see the second tab's step")
        wait_drone_drawn(other, session, 0)
        wait_drone_drawn(page, session, 0)
    finally:
        other.close()


@pytest.mark.browser
def test_lime_run_shows_images(page: Any, session: Session) -> None:
    try:
        import hybridnav.explain  # noqa: F401
    except ImportError:
        pytest.skip("hybridnav.explain is not in this build")
    session.step(3)
    page.get_by_role("tab", name="Explain").click()
    n_before = page.locator("img").count()
    click(page, "LIME")
    n_actions = session.config.n_actions
    page.get_by_text(re.compile(r"LIME · \w+ \(p=")).first.wait_for(timeout=90_000)
    wait_until(lambda: page.locator("img").count() >= n_before + n_actions, timeout=20,
               what=f"{n_actions} LIME images")
    titles = page.get_by_text(re.compile(r"^LIME · ")).all_inner_texts()
    assert len(titles) == n_actions
    assert "maps in" in page.inner_text("body")


# ----- the UI's Python side, no browser ---------------------------------------------------------------------

def test_scene_coordinates_round_trip() -> None:
    from hybridnav.config import load_scenario

    for name in ("reach2d", "reach3d-obstacles-4"):
        cfg = load_scenario(name)
        cells = np.array([[0] * cfg.dims, [c - 1 for c in cfg.shape], [17, 123] + ([9] if cfg.dims == 3 else [])])
        for c in cells:
            p = to_scene(cfg, c)
            np.testing.assert_array_equal(from_scene(cfg, p), c)
        # The 200 x 200 area spans 20 x 20 scene units around the origin.
        lo, hi = to_scene(cfg, cells[0]), to_scene(cfg, cells[1])
        assert -10 < lo[0] < -9.9 and 9.9 < hi[0] < 10


def test_ground_hit() -> None:
    hit = ground_hit((0.0, -10.0, 10.0), (0.0, 1.0, -1.0))
    assert hit is not None
    np.testing.assert_allclose(hit, [0.0, 0.0, 0.0])
    assert ground_hit((0, 0, 5), (1, 0, 0)) is None        # parallel to the ground
    assert ground_hit((0, 0, 5), (0, 0, 1)) is None        # pointing away from it


def test_loopback_detection() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4") and not is_loopback("example.org")


def test_dragging_a_drone_pauses_moves_and_resumes(app: App) -> None:
    s = app.session
    s.reset("reach2d-obstacles", 0)
    s.play()
    app._on_drag(0, "start", np.array([0.0, 0.0]), None)
    assert not s.playing
    cell = free_cell(s)
    app._on_drag(0, "end", np.array(cell, dtype=float), None)
    assert s.world_copy().pos[0, 0].tolist() == cell
    assert s.playing
    s.pause()
    # A drop into the margin is refused and the drone stays.
    app._on_drag(1, "start", np.array([0.0, 0.0]), None)
    before = s.world_copy().pos[0, 1].tolist()
    app._on_drag(1, "end", np.array([1.0, 1.0]), None)
    assert s.world_copy().pos[0, 1].tolist() == before


def test_panel_commands_refuse_paths_outside_the_state_dir(app: App) -> None:
    for bad in ("../x.json", "/etc/passwd", "a/b.json", ".hidden", ""):
        with pytest.raises(HybridnavError, match="file name"):
            app.panels._state_path(bad)
    p = app.panels._state_path("mission")
    assert p.name == "mission.json" and p.parent == app.panels.state_dir
