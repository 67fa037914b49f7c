"""Supervising from another machine (issue 24): the token-checking proxy in front of the real server.

Everything runs on 127.0.0.1 with the proxy forced on (as ``hybridnav serve --auth`` does): the
real viser server of ``webui.app.App`` on a free loopback port, ``webui.proxy.AuthProxy`` in front
of it, plain HTTP and websocket clients, and Debian's chromium through Playwright as in
``tests/test_browser.py`` (one browser and one server for the module).
"""

from __future__ import annotations

import http.client
import shutil
import ssl
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from test_browser import click, field_inputs, free_cell, page_cycle
from waiting import wait_until

from hybridnav import cli
from hybridnav.session import Session
from webui.app import App
from webui.panels import widget_id
from webui.proxy import AuthProxy, AuthSettings, read_only_window, tls_context

CONTROL_TOKEN = "control-token-0123456789"
WATCH_TOKEN = "watch-token-0123456789ab"
SUBPROTOCOL = f"viser-v{viser.__version__}"


# ----- helpers -------------------------------------------------------------------------------------

def get(port: int, path: str, cookie: str | None = None, tls: bool = False,
        origin: str | None = None) -> tuple[int, http.client.HTTPResponse, bytes]:
    """One GET, redirects not followed: (status, response, body)."""
    if tls:
        conn: http.client.HTTPConnection = http.client.HTTPSConnection(
            "127.0.0.1", port, timeout=20, context=ssl._create_unverified_context())
    else:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=20)
    headers = {"Accept-Encoding": "gzip"}
    if cookie:
        headers["Cookie"] = cookie
    if origin:
        headers["Origin"] = origin
    try:
        conn.request("GET", path, headers=headers)
        r = conn.getresponse()
        return r.status, r, r.read()
    finally:
        conn.close()


def sign_in(proxy: AuthProxy, token: str) -> str:
    """The ``name=value`` cookie the proxy gives for ``token``."""
    status, r, _ = get(proxy.port, f"/?token={token}")
    assert status == 302, status
    return r.getheader("Set-Cookie").split(";")[0]


def open_ws(port: int, cookie: str | None, origin: str | None = "same") -> Any:
    """A websocket to the proxy as viser's browser client opens it (its subprotocol, the cookie, an Origin)."""
    from websockets.sync.client import connect
    from websockets.typing import Origin, Subprotocol

    headers = {"Cookie": cookie} if cookie else {}
    return connect(f"ws://127.0.0.1:{port}/", subprotocols=[Subprotocol(SUBPROTOCOL)], additional_headers=headers,
                   origin=Origin(f"http://127.0.0.1:{port}") if origin == "same" else origin,
                   max_size=None, open_timeout=20)


def ws_status(port: int, cookie: str | None, origin: str | None = "same") -> int:
    """The HTTP status the websocket upgrade gets (101 when it opens)."""
    from websockets.exceptions import InvalidStatus

    try:
        ws = open_ws(port, cookie, origin)
    except InvalidStatus as e:
        return int(e.response.status_code)
    ws.close()
    return 101


def decode_window(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client window (8 + 8 bytes of sizes, zstd msgpack, buffers)."""
    import zstandard

    n_inner, n_comp = int.from_bytes(raw[0:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
    return list(msgspec.msgpack.decode(inner)["messages"])


def encode(message: Any) -> bytes:
    return msgspec.msgpack.encode(message.as_serializable_dict())


def camera() -> Any:
    from viser import _messages as m

    return m.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -10.0, 10.0), fov=1.0, near=0.01,
                                 far=1000.0, image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.0),
                                 up_direction=(0.0, 0.0, 1.0))


class Reader:
    """Reads a client's windows in the background and keeps their decoded messages."""

    def __init__(self, ws: Any) -> None:
        import threading

        self.ws = ws
        self.messages: list[dict[str, Any]] = []
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        try:
            for raw in self.ws:
                self.messages.extend(decode_window(raw))
        except Exception:  # noqa: BLE001 - the connection closed
            pass

    def find(self, kind: str, **where: Any) -> list[dict[str, Any]]:
        return [m for m in list(self.messages) if m.get("type") == kind
                and all(m.get(k) == v for k, v in where.items())]


def commands(app: App, cell: list[int]) -> list[bytes]:
    """What a supervisor's browser sends to play, step, move a drone (field and drag) and pick a drone."""
    from viser import _messages as m

    run = widget_id(app.panels.run)
    pos = widget_id(app.panels.position)
    p = (float(cell[0]), float(cell[1]), 0.0)
    from webui.scene import DRONE_Z, to_scene

    scene_p = tuple(float(v) for v in to_scene(app.session.config, np.array(cell), DRONE_Z))
    return [encode(m.GuiUpdateMessage(uuid=run, updates={"value": "Step"})),
            encode(m.GuiUpdateMessage(uuid=run, updates={"value": "Play"})),
            encode(m.GuiUpdateMessage(uuid=pos, updates={"value": p})),
            encode(m.TransformControlsDragStartMessage(name="/drones/d1", owner="")),
            encode(m.TransformControlsUpdateMessage(name="/drones/d1", wxyz=(1.0, 0.0, 0.0, 0.0),
                                                    position=scene_p, owner="")),  # type: ignore[arg-type]
            encode(m.TransformControlsDragEndMessage(name="/drones/d1", owner=""))]


# ----- fixtures ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[App, AuthProxy]]:
    session = Session("reach2d-obstacles", 0, speed=8.0)
    app = App(session, host="127.0.0.1", port=0, state_dir=tmp_path_factory.mktemp("states"))
    proxy = AuthProxy(app.port, AuthSettings(token=CONTROL_TOKEN, watch_token=WATCH_TOKEN), host="127.0.0.1", port=0)
    yield app, proxy
    proxy.close()
    app.close()
    session.close()


@pytest.fixture()
def paused(served: tuple[App, AuthProxy]) -> Session:
    s = served[0].session
    s.reset("reach2d-obstacles", 0)
    return s


def open_page(context: Any, url: str) -> Any:
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    pg.goto(url)
    pg.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=60_000)
    pg.wait_for_function("window.__viserMutable && window.__viserMutable.nodeRefFromName['/drones/d1']",
                         timeout=60_000)
    time.sleep(0.5)
    return pg


# ----- HTTP and websocket, no browser --------------------------------------------------------------------

def test_without_a_cookie_pages_assets_and_the_websocket_get_403(served: tuple[App, AuthProxy]) -> None:
    app, proxy = served
    # viser itself (on its loopback port) serves these: the proxy's 403 is the refusal, not a missing file.
    assert get(app.port, "/")[0] == 200 and get(app.port, "/index.html")[0] == 200
    for path in ("/", "/index.html", "/?fixedDpr=0.5", "/no/such/file.js"):
        status, _, body = get(proxy.port, path)
        assert status == 403 and b"token" in body, (path, status)
    assert ws_status(proxy.port, None) == 403
    # A cookie the proxy did not make is refused the same way.
    assert get(proxy.port, "/", cookie=f"{proxy.cookie_name}={'0' * 64}")[0] == 403
    assert ws_status(proxy.port, f"{proxy.cookie_name}={'0' * 64}") == 403


def test_the_right_token_redirects_without_it_and_sets_a_strict_cookie(served: tuple[App, AuthProxy]) -> None:
    app, proxy = served
    status, r, _ = get(proxy.port, f"/?fixedDpr=0.5&token={CONTROL_TOKEN}")
    assert status == 302
    assert r.getheader("Location") == "/?fixedDpr=0.5"          # the token dropped, the rest kept
    cookie = r.getheader("Set-Cookie")
    attrs = [a.strip().lower() for a in cookie.split(";")]
    assert "httponly" in attrs and "samesite=strict" in attrs and "path=/" in attrs and "secure" not in attrs
    assert CONTROL_TOKEN not in cookie
    # With the cookie: the page and assets are viser's own bytes.
    pair = cookie.split(";")[0]
    for path in ("/", "/index.html", "/no/such/file.js"):
        s_direct, r_direct, b_direct = get(app.port, path)
        s_proxy, r_proxy, b_proxy = get(proxy.port, path, cookie=pair)
        assert (s_proxy, b_proxy) == (s_direct, b_direct), path
        assert r_proxy.getheader("Content-Encoding") == r_direct.getheader("Content-Encoding")
    assert ws_status(proxy.port, pair) == 101
    # The websocket takes the token itself too (a script's client; no redirect there).
    from websockets.sync.client import connect
    from websockets.typing import Origin, Subprotocol

    ws = connect(f"ws://127.0.0.1:{proxy.port}/?token={CONTROL_TOKEN}", subprotocols=[Subprotocol(SUBPROTOCOL)],
                 origin=Origin(f"http://127.0.0.1:{proxy.port}"), open_timeout=20)
    ws.close()


def test_wrong_tokens_get_403_then_429_until_the_window_passes(served: tuple[App, AuthProxy]) -> None:
    app, _ = served
    proxy = AuthProxy(app.port, AuthSettings(token=CONTROL_TOKEN, max_failures=3, window_s=2.0), port=0)
    try:
        cookie = sign_in(proxy, CONTROL_TOKEN)
        t0 = time.monotonic()
        for k in range(3):
            assert get(proxy.port, f"/?token=wrong-token-guess-{k:04d}")[0] == 403
        status, r, body = get(proxy.port, "/?token=wrong-token-guess-9999")
        assert status == 429 and int(r.getheader("Retry-After")) >= 1 and b"too many" in body
        # Locked: the right token too (a guesser cannot tell), the websocket with a token too.
        assert get(proxy.port, f"/?token={CONTROL_TOKEN}")[0] == 429
        # A signed-in browser is not locked out (its cookie is not a guess).
        assert get(proxy.port, "/", cookie=cookie)[0] == 200
        assert ws_status(proxy.port, cookie) == 101
        time.sleep(max(0.0, t0 + 2.1 - time.monotonic()))
        assert get(proxy.port, f"/?token={CONTROL_TOKEN}")[0] == 302
    finally:
        proxy.close()


def test_a_foreign_origin_cannot_open_the_websocket(served: tuple[App, AuthProxy]) -> None:
    _, proxy = served
    cookie = sign_in(proxy, CONTROL_TOKEN)
    other_port = proxy.port + 1 if proxy.port < 65535 else proxy.port - 1
    for origin in ("http://evil.example", f"http://127.0.0.1:{other_port}", f"https://127.0.0.1:{proxy.port}",
                   "null", None):
        assert ws_status(proxy.port, cookie, origin) == 403, origin
    assert ws_status(proxy.port, cookie, "same") == 101


def test_a_watch_clients_commands_change_nothing(served: tuple[App, AuthProxy], paused: Session) -> None:
    app, proxy = served
    s = paused
    cell = free_cell(s)
    before = s.world_copy().pos[0].copy()
    n0 = len(app.server.get_clients())
    watch = open_ws(proxy.port, sign_in(proxy, WATCH_TOKEN))
    control = None
    try:
        seen = Reader(watch)
        watch.send(encode(camera()))
        wait_until(lambda: len(app.server.get_clients()) == n0 + 1, what="the watcher counted as a client")
        dropped = proxy.dropped
        for raw in commands(app, cell):
            watch.send(raw)
            time.sleep(0.05)
        time.sleep(1.0)
        assert s.cycle == 0 and not s.playing and s.frames()[-1].kind == "start"
        np.testing.assert_array_equal(s.world_copy().pos[0], before)
        assert proxy.dropped == dropped + 6
        # What it was sent: every input disabled, the gizmos without handles, the watch-only note.
        run = seen.find("GuiButtonGroupMessage", uuid=widget_id(app.panels.run))
        assert run and all(m["props"]["disabled"] is True for m in run)
        inputs = [m for m in seen.messages if isinstance(m.get("props"), dict) and "disabled" in m["props"]]
        assert len(inputs) >= 15 and all(m["props"]["disabled"] is True for m in inputs)
        gizmos = seen.find("TransformControlsMessage")
        assert gizmos and all(m["props"]["disable_axes"] and m["props"]["disable_sliders"] for m in gizmos)
        assert seen.find("NotificationShowMessage", uuid="hybridnav-watch-only")
        # ... and it still sees the mission: a step by the server reaches it.
        s.step(1)
        wait_until(lambda: any("Cycle 1**" in str(m.get("updates", {}).get("_markdown", ""))
                               for m in seen.find("GuiUpdateMessage")), what="the watcher to see cycle 1")

        # The same messages from a control client do act (the test above could fail).
        control = open_ws(proxy.port, sign_in(proxy, CONTROL_TOKEN))
        ctrl_seen = Reader(control)
        control.send(encode(camera()))
        wait_until(lambda: len(app.server.get_clients()) == n0 + 2, what="the control client counted")
        assert all(m["props"]["disabled"] is False for m in ctrl_seen.find("GuiButtonGroupMessage",
                                                                           uuid=widget_id(app.panels.run)))
        control.send(commands(app, cell)[0])      # Step
        wait_until(lambda: s.cycle == 2, what="a control client's Step")
        control.send(commands(app, cell)[2])      # the position field
        wait_until(lambda: s.world_copy().pos[0, 0].tolist() == cell, what="a control client's move")
    finally:
        watch.close()
        if control is not None:
            control.close()


def test_the_read_only_rewrite_keeps_binary_buffers_aligned() -> None:
    """A window with binary buffers (a point cloud's arrays) keeps them byte for byte at 8-byte offsets."""
    import zstandard

    bufs = [bytes(range(13)), np.arange(7, dtype=np.float32).tobytes()]
    doc = {"messages": [{"type": "GuiButtonMessage", "uuid": "b", "props": {"disabled": False}},
                        {"type": "PointCloudMessage", "name": "/p",
                         "props": {"points": {"__binary_index": 1, "dtype": "<f4"}}}],
           "timestampSec": 1.0, "binaryBufferLengths": [len(b) for b in bufs]}
    inner = msgspec.msgpack.encode(doc)
    comp = zstandard.ZstdCompressor(level=1).compress(inner)
    raw = bytearray(len(inner).to_bytes(8, "little") + len(comp).to_bytes(8, "little") + comp)
    for b in bufs:
        raw += b"\0" * ((8 - len(raw) % 8) % 8) + b
    out = read_only_window(bytes(raw), note=True)
    assert out is not None and out != bytes(raw)
    msgs = decode_window(out)
    assert msgs[0]["props"]["disabled"] is True and msgs[-1]["type"] == "NotificationShowMessage"
    n_comp = int.from_bytes(out[8:16], "little")
    off = 16 + n_comp
    for b in bufs:
        off += (8 - off % 8) % 8
        assert out[off:off + len(b)] == b and off % 8 == 0
        off += len(b)
    assert read_only_window(b"not a window") is None


# ----- chromium through the proxy --------------------------------------------------------------------

@pytest.mark.browser
def test_the_page_connects_through_the_proxy_and_its_controls_work(served: tuple[App, AuthProxy], paused: Session,
                                                                   browser: Any) -> None:
    _, proxy = served
    s = paused
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        # The printed address clicked on a page of another site (a chat, a mail), where a browser
        # withholds SameSite=Strict cookies along the redirect chain; typed in, it is a plain 302
        # (the HTTPS test below).
        link = ctx.new_page()
        link.goto(f"data:text/html,<a id=go href='{proxy.url()}&fixedDpr=0.5'>supervise</a>")
        link.click("#go")
        page = link
        page.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=60_000)
        page.wait_for_function("window.__viserMutable && window.__viserMutable.nodeRefFromName['/drones/d1']",
                               timeout=60_000)
        time.sleep(0.5)
        assert page.url == f"http://127.0.0.1:{proxy.port}/?fixedDpr=0.5"           # the token dropped
        (c,) = [c for c in ctx.cookies() if c["name"] == proxy.cookie_name]
        assert c["httpOnly"] and c["sameSite"] == "Strict"
        assert page.evaluate("document.cookie") == ""              # HttpOnly: no script can read it
        wait_until(lambda: page_cycle(page) == 0, what="the page to show the mission")
        click(page, "Step")
        wait_until(lambda: page_cycle(page) == 1 and s.cycle == 1, what="Step through the proxy")
        click(page, "Play")
        wait_until(lambda: page_cycle(page) >= 4, timeout=15, what="the cycle counter to run")
        click(page, "Pause")
        wait_until(lambda: not s.playing, what="the session to pause")
        time.sleep(0.3)
        assert page_cycle(page) == s.cycle
    finally:
        ctx.close()


@pytest.mark.browser
def test_a_watch_page_sees_everything_with_its_controls_disabled(served: tuple[App, AuthProxy], paused: Session,
                                                                 browser: Any) -> None:
    _, proxy = served
    s = paused
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        page = open_page(ctx, proxy.url("watch"))
        page.get_by_text("Watch only").first.wait_for(timeout=10_000)
        for name in ("Play", "Pause", "Step", "Back", "Newest"):
            assert page.get_by_role("button", name=name, exact=True).first.is_disabled(), name
        page.get_by_role("tab", name="Drone").click()           # tabs are the browser's own: they still work
        inputs = field_inputs(page, "Position (cells)")
        assert inputs.count() == 3 and all(inputs.nth(k).is_disabled() for k in range(3))
        s.step(3)
        wait_until(lambda: page_cycle(page) == 3, what="the watch page to see the server's steps")
        dropped = proxy.dropped
        page.get_by_role("button", name="Step", exact=True).first.click(force=True)   # a disabled button
        time.sleep(1.0)
        assert s.cycle == 3 and page_cycle(page) == 3 and proxy.dropped == dropped
    finally:
        ctx.close()


@pytest.mark.browser
def test_https_with_a_self_signed_certificate_connects_over_wss(served: tuple[App, AuthProxy], paused: Session,
                                                                browser: Any, tmp_path: Path) -> None:
    if not shutil.which("openssl"):
        pytest.skip("no openssl command to make the certificate")
    app, _ = served
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                    "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    proxy = AuthProxy(app.port, AuthSettings(token=CONTROL_TOKEN, tls=tls_context(str(cert), str(key))), port=0)
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, ignore_https_errors=True)
    try:
        assert proxy.url().startswith(f"https://127.0.0.1:{proxy.port}/?token=")
        assert get(proxy.port, "/", tls=True)[0] == 403
        status, r, _ = get(proxy.port, f"/?token={CONTROL_TOKEN}", tls=True)
        assert status == 302 and "secure" in [a.strip().lower() for a in r.getheader("Set-Cookie").split(";")]
        sockets: list[str] = []
        ctx.on("page", lambda pg: pg.on("websocket", lambda ws: sockets.append(ws.url)))
        page = open_page(ctx, proxy.url())
        assert page.url.startswith("https://") and "token" not in page.url
        assert sockets and all(u.startswith(f"wss://127.0.0.1:{proxy.port}") for u in sockets), sockets
        (c,) = [c for c in ctx.cookies() if c["name"] == proxy.cookie_name]
        assert c["secure"] and c["httpOnly"]
        click(page, "Step")
        wait_until(lambda: app.session.cycle == 1 and page_cycle(page) == 1, what="Step over wss://")
    finally:
        ctx.close()
        proxy.close()


# ----- the command line ----------------------------------------------------------------------------------

def test_serve_turns_the_proxy_on_off_the_loopback_and_refuses_bad_options(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    import webui.app

    got: dict[str, Any] = {}
    monkeypatch.setattr(webui.app, "serve", lambda *a, **kw: got.update(kw))   # do not open the port
    monkeypatch.delenv("HYBRIDNAV_TOKEN", raising=False)
    assert cli.main(["serve"]) == 0 and got["auth"] is None                  # loopback: as before
    assert cli.main(["serve", "--host", "0.0.0.0"]) == 0
    auth = got["auth"]
    assert auth is not None and len(auth.token) >= 32 and auth.tls is None and auth.watch_token is None
    err = capsys.readouterr().err
    assert "clear text" in err and "ssh -N -L 8080:127.0.0.1:8080" in err
    assert cli.main(["serve", "--auth"]) == 0 and got["auth"] is not None
    assert "warning" not in capsys.readouterr().err                           # loopback: nothing travels
    monkeypatch.setenv("HYBRIDNAV_TOKEN", CONTROL_TOKEN)
    assert cli.main(["serve", "--host", "0.0.0.0", "--watch-token", WATCH_TOKEN]) == 0
    assert got["auth"].token == CONTROL_TOKEN and got["auth"].watch_token == WATCH_TOKEN
    assert cli.main(["serve", "--auth", "--token", "another-token-0123456789"]) == 0
    assert got["auth"].token == "another-token-0123456789"                   # --token before the variable
    capsys.readouterr()

    garbage = tmp_path / "garbage.pem"
    garbage.write_text("-----BEGIN CERTIFICATE-----\nnot base64\n-----END CERTIFICATE-----\n")
    bad = {("--certfile", str(tmp_path / "missing.pem")): "cannot read",
           ("--certfile", str(garbage)): "not a PEM certificate",
           ("--certfile", str(tmp_path)): "cannot read",
           ("--keyfile", str(garbage)): "--keyfile goes with --certfile",
           ("--token", "short"): "--token must be 16 to 256",
           ("--token", "has spaces and / slashes!"): "--token must be",
           ("--watch-token", CONTROL_TOKEN): "must differ"}
    for args, says in bad.items():
        got.clear()
        assert cli.main(["serve", "--host", "0.0.0.0", *args]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("hybridnav: error: ") and says in err[0], (args, err)
        assert not got, "serve ran despite the error"
    monkeypatch.setenv("HYBRIDNAV_TOKEN", "x")
    assert cli.main(["serve", "--auth"]) == 2
    assert "$HYBRIDNAV_TOKEN must be" in capsys.readouterr().err


def test_hybridnav_serve_auth_prints_the_token_once_and_refuses_without_it(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """The whole command in this process: ``hybridnav serve --auth`` until its Ctrl-C, which comes
    from its wait (``time.sleep(3600)``) once the checks against the running server are done."""
    import re
    import time as real_time

    import webui.app

    monkeypatch.setenv("HYBRIDNAV_TOKEN", CONTROL_TOKEN)
    seen: dict[str, Any] = {}

    class Clock:
        perf_counter = staticmethod(real_time.perf_counter)

        @staticmethod
        def sleep(seconds: float) -> None:
            if seconds < 60:                       # the redraw loop's pacing
                real_time.sleep(seconds)
                return
            out = capsys.readouterr().out
            url = re.search(r"at (http://127\.0\.0\.1:(\d+)/\?token=(\S+))", out)
            seen.update(out=out, url=url)
            if url:
                port = int(url.group(2))
                seen["codes"] = (get(port, "/")[0], get(port, f"/?token={CONTROL_TOKEN}")[0])
            raise KeyboardInterrupt

    monkeypatch.setattr(webui.app, "time", Clock)
    assert cli.main(["serve", "--auth", "--port", "0", "--paused", "--state-dir", str(tmp_path)]) == 0
    url = seen["url"]
    assert url and url.group(3) == CONTROL_TOKEN, seen["out"]
    assert seen["out"].count(CONTROL_TOKEN) == 1
    assert seen["codes"] == (403, 302)
    err = capsys.readouterr().err
    assert "warning" not in err and "Traceback" not in err


def test_the_failure_window_slides_and_the_address_table_stays_bounded() -> None:
    from webui.proxy import FailureLimiter

    now = [0.0]
    lim = FailureLimiter(3, 10.0, clock=lambda: now[0])
    for t in (0.0, 1.0, 2.0):
        now[0] = t
        assert lim.retry_after("a") == 0.0
        lim.fail("a")
    assert lim.retry_after("a") == pytest.approx(8.0)       # until the first failure is 10 s old
    assert lim.retry_after("b") == 0.0                      # per address
    now[0] = 10.5
    assert lim.retry_after("a") == 0.0                      # two left in the window: below the limit
    # A spray of addresses: expired ones are forgotten once the table is full.
    now[0] = 100.0
    for k in range(FailureLimiter.MAX_ADDRESSES + 10):
        lim.fail(f"10.0.{k // 256}.{k % 256}")
        now[0] += 0.01
    assert len(lim._fails) <= FailureLimiter.MAX_ADDRESSES
    now[0] = 200.0                                          # ... and live ones too, past the cap
    for k in range(FailureLimiter.MAX_ADDRESSES + 10):
        lim.fail(f"10.1.{k // 256}.{k % 256}")
    assert len(lim._fails) == FailureLimiter.MAX_ADDRESSES


def test_the_printed_address() -> None:
    import socket

    from webui.proxy import display_url

    assert display_url("127.0.0.1", 8080, False, "t" * 16) == f"http://127.0.0.1:8080/?token={'t' * 16}"
    assert display_url("::1", 8443, True) == "https://[::1]:8443/"
    assert display_url("0.0.0.0", 8080, False) == f"http://{socket.gethostname()}:8080/"
