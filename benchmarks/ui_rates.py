"""The supervisor's rates, measured from the browser: scene updates while playing, history-jump latency.

    .venv/bin/python benchmarks/ui_rates.py [--seconds 6] [--speed 30] [--jumps 12] [--viewport 1280x800]
    .venv/bin/python benchmarks/ui_rates.py --checkpoint checkpoints/reach2d-obstacles.pt --screenshot docs/ui.png
    .venv/bin/python benchmarks/ui_rates.py --dpr 0.5      # the 3D view at half resolution (no GPU)
    .venv/bin/python benchmarks/ui_rates.py --proxy http   # (a) direct and through the token proxy, alternating

Set-up: ``reach2d-obstacles`` with 2 drones, 20 obstacles and 16 targets (scenario overrides), the
real server (``webui.app.App``) in this process, Debian's chromium driven by Playwright (software
WebGL, as in CI).  Measured in the page, on the frames the browser actually renders
(``requestAnimationFrame``), through ``window.__viserMutable``:

(a) scene update rate while playing: rendered frames in which a drone node's position changed,
    per second, over ``--seconds`` (with the render frame rate, the server's cycles/s and redraws/s
    beside it); the goal is >= 20 Hz;
(b) history-jump latency: from the click on *Back* / *Newest* (or the keystroke typing a frame
    number into the timeline's box) to the first rendered frame where a drone node stands at the
    restored state's position; the goal is < 100 ms.

With ``--screenshot PATH`` it then writes a screenshot of the UI (the figure in docs/ui.png).

With ``--proxy http`` (or ``https``, a self-signed certificate made here) it measures only (a),
directly on viser's port and through the token proxy of ``hybridnav serve --host``
(``webui.proxy.AuthProxy``, signed in with its cookie), a fresh page each, alternating for
``--rounds`` rounds, from the same mission start each time; then the same without a browser: a
websocket client in this process counting windows and their latency from viser's encoding
(``timestampSec``, this process's clock).  It prints the proxied/direct ratios and the CPU used
by the proxy's thread.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.session import Session  # noqa: E402
from webui.app import App  # noqa: E402
from webui.scene import DRONE_Z, to_scene  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
DRONES = ["/drones/d0", "/drones/d1"]

#: counts rendered frames, and frames where a drone node moved, for T seconds
SAMPLE_JS = """([names, T]) => new Promise((resolve) => {
  const m = window.__viserMutable;
  const key = () => names.map((n) => m.nodeRefFromName[n].position.toArray().join(',')).join(';');
  let last = key(), frames = 0, changes = 0;
  const stamps = [];
  const t0 = performance.now();
  function tick(now) {
    frames++;
    const k = key();
    if (k !== last) { changes++; stamps.push(now); last = k; }
    if (now - t0 < T * 1000) requestAnimationFrame(tick);
    else resolve({frames, changes, seconds: (now - t0) / 1000, stamps});
  }
  requestAnimationFrame(tick);
})"""

#: arms a watcher: time of the next click or keystroke in the page (the value typed into the
#: timeline's box applies as it is typed), then of the first rendered frame with the node at `want`
ARM_JS = """([name, want]) => {
  const m = window.__viserMutable;
  const w = {t0: null, t1: null, t2: null};
  window.__jump = w;
  const mark = (e) => { if (w.t0 === null) w.t0 = performance.now(); };
  const kinds = ['click', 'input', 'keydown'];
  for (const k of kinds) document.addEventListener(k, mark, {capture: true});
  w.cleanup = () => { for (const k of kinds) document.removeEventListener(k, mark, true); };
  function tick(now) {
    const p = m.nodeRefFromName[name].position;
    const ok = Math.abs(p.x - want[0]) < 1e-4 && Math.abs(p.y - want[1]) < 1e-4 && Math.abs(p.z - want[2]) < 1e-4;
    // Seen in this frame's callback: the frame drawn next shows it; its end is the next callback.
    if (w.t0 !== null && ok) { w.t1 = now; w.cleanup(); requestAnimationFrame((t) => { w.t2 = t; }); return; }
    if (w.t0 !== null && now - w.t0 > 5000) { w.t1 = -1; w.cleanup(); return; }
    requestAnimationFrame(tick);
  }
  requestAnimationFrame(tick);
}"""


def wait_for(pred, timeout: float, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not (got := pred()):
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.02)
    return got


def field_input(page, label: str):  # type: ignore[no-untyped-def]
    lab = page.get_by_text(label, exact=True).first
    return lab.locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]").locator("input").last


def measure_jump(page, session: Session, action, target_index: int):  # type: ignore[no-untyped-def]
    """(ms to the frame that draws the restored state, ms until that frame is painted) from the
    user's action; None when no drone moves between the two frames."""
    frames = session.frames()
    cur, nxt = frames[session.cursor], frames[target_index]
    moved = [i for i in range(len(cur.pos)) if not np.array_equal(cur.pos[i], nxt.pos[i]) and nxt.alive[i]]
    if not moved:
        return None
    i = moved[0]
    want = [float(v) for v in to_scene(session.config, nxt.pos[i], DRONE_Z)]
    page.evaluate(ARM_JS, [DRONES[i], want])
    action()
    wait_for(lambda: page.evaluate("window.__jump.t1 !== null && (window.__jump.t1 < 0 || window.__jump.t2 !== null)"),
             10, "the jump to render")
    wait_for(lambda: session.cursor == target_index, 5, "the session to reach the frame")
    r = page.evaluate("[window.__jump.t0, window.__jump.t1, window.__jump.t2]")
    if r[1] < 0:
        raise SystemExit("a history jump did not render within 5 s")
    return float(r[1] - r[0]), float(r[2] - r[0])


def open_ready(browser, url: str, viewport: dict[str, int], **options):  # type: ignore[no-untyped-def]
    """A new page (its own context) at ``url``, connected, past its first frames: (page, seconds to ready, idle fps)."""
    page = browser.new_page(viewport=viewport, **options)
    t0 = time.perf_counter()
    page.goto(url)
    page.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=60_000)
    page.wait_for_function("window.__viserMutable && window.__viserMutable.nodeRefFromName['/drones/d1']",
                           timeout=60_000)
    # Let the first frames (shader compilation in software WebGL) pass before timing.
    idle = page.evaluate(SAMPLE_JS, [DRONES, 1.0])
    while idle["frames"] < 20:
        idle = page.evaluate(SAMPLE_JS, [DRONES, 1.0])
    return page, time.perf_counter() - t0, float(idle["frames"])


def measure_rate(page, session: Session, app: App, seconds: float) -> dict:  # type: ignore[no-untyped-def]
    """(a): play for ``seconds`` and count the rendered frames in which a drone moved."""
    session.play()
    time.sleep(0.3)
    c1, r1, w0, cpu0 = session.cycle, app.redraws, time.perf_counter(), time.process_time()
    res = page.evaluate(SAMPLE_JS, [DRONES, seconds])
    c2, r2, w1, cpu1 = session.cycle, app.redraws, time.perf_counter(), time.process_time()
    session.pause()
    wait_for(lambda: not session.playing, 5, "pause")
    size = page.evaluate("(() => { const c = window.__viserMutable.canvas; "
                         "return [c.width, c.height, c.clientWidth, c.clientHeight]; })()")
    return {"seconds": res["seconds"], "updates_hz": res["changes"] / res["seconds"],
            "fps": res["frames"] / res["seconds"], "cycles_s": (c2 - c1) / (w1 - w0),
            "redraws_s": (r2 - r1) / (w1 - w0), "cpu_pct": 100 * (cpu1 - cpu0) / (w1 - w0), "size": size,
            "gaps": np.diff(res["stamps"]) if len(res["stamps"]) > 1 else np.array([np.nan])}


def thread_cpu_s(native_id: int) -> float:
    """CPU seconds (user + system) a thread of this process has used (Linux: /proc/self/task/ID/stat)."""
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_windows(proxy, app: App, session: Session, mode: str, seconds: float,  # type: ignore[no-untyped-def]
                    tls: bool) -> dict:
    """Windows a websocket client receives while playing, directly or through ``proxy`` (signed in
    with its cookie): per second, those with a drone's position in them, and their latency."""
    import http.client
    import ssl

    import msgspec
    import viser
    import zstandard
    from websockets.sync.client import connect
    from websockets.typing import Origin, Subprotocol

    headers: dict[str, str] = {}
    if mode == "direct":
        url, origin, ctx = f"ws://127.0.0.1:{app.port}/", None, None
    else:
        ctx = ssl._create_unverified_context() if tls else None
        conn = (http.client.HTTPSConnection("127.0.0.1", proxy.port, context=ctx) if tls
                else http.client.HTTPConnection("127.0.0.1", proxy.port))
        conn.request("GET", "/" + proxy.url().split("/", 3)[3])
        headers["Cookie"] = conn.getresponse().getheader("Set-Cookie").split(";")[0]
        conn.close()
        scheme = "https" if tls else "http"
        url, origin = f"{'wss' if tls else 'ws'}://127.0.0.1:{proxy.port}/", Origin(f"{scheme}://127.0.0.1:{proxy.port}")
    ws = connect(url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], additional_headers=headers,
                 origin=origin, ssl=ctx, max_size=None)
    unz = zstandard.ZstdDecompressor()
    try:
        t_end = time.perf_counter() + 1.0
        while time.perf_counter() < t_end:      # the connect-time replay, before timing
            try:
                ws.recv(timeout=0.2)
            except TimeoutError:
                pass
        session.play()
        time.sleep(0.3)
        windows = moves = 0
        lat: list[float] = []
        t0 = time.perf_counter()
        while (now := time.perf_counter()) < t0 + seconds:
            try:
                raw = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            got = time.perf_counter()
            assert isinstance(raw, bytes)
            n_inner, n_comp = int.from_bytes(raw[0:8], "little"), int.from_bytes(raw[8:16], "little")
            doc = msgspec.msgpack.decode(unz.decompress(raw[16:16 + n_comp], max_output_size=n_inner))
            windows += 1
            lat.append(1000 * (got - float(doc["timestampSec"])))
            if any(m.get("type") == "SetPositionMessage" and str(m.get("name", "")).startswith("/drones/d")
                   for m in doc["messages"]):
                moves += 1
        span = now - t0
        session.pause()
        wait_for(lambda: not session.playing, 5, "pause")
    finally:
        ws.close()
    return {"windows_hz": windows / span, "moves_hz": moves / span,
            "lat_ms": (float(np.median(lat)), float(np.percentile(lat, 95))) if lat else (np.nan, np.nan)}


def compare_proxy(browser, session: Session, app: App, args, viewport: dict[str, int]) -> None:  # type: ignore[no-untyped-def]
    """(a) directly (viser's own port) and through webui.proxy.AuthProxy (control token, cookie),
    alternating a fresh page of each for ``--rounds`` rounds: the same server, mission and browser."""
    import secrets
    import subprocess
    import tempfile

    from webui.proxy import AuthProxy, AuthSettings, tls_context

    tls = None
    if args.proxy == "https":
        # A self-signed certificate made here (the browser is told to accept it).
        tmp = Path(tempfile.mkdtemp(prefix="ui-rates-"))
        subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                        "-nodes", "-keyout", str(tmp / "key.pem"), "-out", str(tmp / "cert.pem"), "-days", "1",
                        "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"], check=True,
                       capture_output=True)
        tls = tls_context(str(tmp / "cert.pem"), str(tmp / "key.pem"))
    proxy = AuthProxy(app.port, AuthSettings(token=secrets.token_urlsafe(32), tls=tls), port=0)
    dpr = f"fixedDpr={args.dpr:g}" if args.dpr else ""
    urls = {"direct": app.url + (f"/?{dpr}" if dpr else ""),
            "proxied": proxy.url() + (f"&{dpr}" if dpr else "")}
    print(f"proxy {proxy.url().split('?')[0]} ({args.proxy}) in front of viser at {app.url}; "
          f"{args.rounds} rounds of {args.seconds:g} s each, alternating")
    got: dict[str, list[dict]] = {"direct": [], "proxied": []}
    try:
        for k in range(args.rounds):
            order = ("direct", "proxied") if k % 2 == 0 else ("proxied", "direct")
            for mode in order:
                session.reset(None, args.seed)     # each measure from the mission's start (same overrides)
                page, ready_s, _ = open_ready(browser, urls[mode], viewport, ignore_https_errors=True)
                # The proxy's own thread (its event loop: every byte relayed): CPU while measuring.
                tid = proxy.thread_id
                cpu0, w0 = thread_cpu_s(tid), time.perf_counter()
                r = measure_rate(page, session, app, args.seconds)
                r["proxy_cpu_pct"] = 100 * (thread_cpu_s(tid) - cpu0) / (time.perf_counter() - w0)
                page.close()
                got[mode].append(r)
                print(f"  round {k + 1} {mode:8s} scene updates rendered {r['updates_hz']:5.1f} Hz, render "
                      f"{r['fps']:5.1f} fps, server {r['cycles_s']:5.1f} cycles/s, {r['redraws_s']:4.1f} redraws/s, "
                      f"CPU {r['cpu_pct']:3.0f}% (of it the proxy's thread {r['proxy_cpu_pct']:.1f}%) "
                      f"(page ready in {ready_s:.1f} s; load average "
                      f"{os.getloadavg()[0]:.1f})")
    finally:
        proxy.close()
    # The same comparison without a browser: a websocket client in this process reads every window
    # (viser's encode time is in each one, on this process's clock) while the mission plays.
    ws_got: dict[str, list[dict]] = {"direct": [], "proxied": []}
    proxy = AuthProxy(app.port, AuthSettings(token=secrets.token_urlsafe(32), tls=tls), port=0)
    try:
        for k in range(args.rounds):
            for mode in (("direct", "proxied") if k % 2 == 0 else ("proxied", "direct")):
                session.reset(None, args.seed)
                r = measure_windows(proxy, app, session, mode, args.seconds, tls is not None)
                ws_got[mode].append(r)
                print(f"  round {k + 1} {mode:8s} websocket client: {r['windows_hz']:5.1f} windows/s, "
                      f"{r['moves_hz']:5.1f} with a drone moved /s, latency median {r['lat_ms'][0]:.1f} ms, "
                      f"p95 {r['lat_ms'][1]:.1f} ms")
    finally:
        proxy.close()
    for key, what in (("windows_hz", "windows/s"), ("moves_hz", "windows with a drone moved /s")):
        d = statistics.median(r[key] for r in ws_got["direct"])
        pr = statistics.median(r[key] for r in ws_got["proxied"])
        print(f"(a') websocket client, {what}, median of {args.rounds}: direct {d:.1f}, proxied {pr:.1f}: "
              f"ratio {pr / d:.3f}")
    lat = {m: statistics.median(r["lat_ms"][0] for r in rs) for m, rs in ws_got.items()}
    print(f"(a') window latency from viser's encoding to the client, median: direct {lat['direct']:.1f} ms, "
          f"proxied {lat['proxied']:.1f} ms (+{lat['proxied'] - lat['direct']:.1f} ms)")
    med = {m: statistics.median(r["updates_hz"] for r in rs) for m, rs in got.items()}
    fps = {m: statistics.median(r["fps"] for r in rs) for m, rs in got.items()}
    ratio = med["proxied"] / med["direct"]
    pcpu = statistics.median(r["proxy_cpu_pct"] for r in got["proxied"])
    print(f"(a) the proxy's thread while relaying to the page: median {pcpu:.1f}% of a core "
          f"(idle while the page was direct: {statistics.median(r['proxy_cpu_pct'] for r in got['direct']):.1f}%)")
    # Each round's pair ran back to back, under the same load: their ratios, less noisy than the medians.
    pairs = [p["updates_hz"] / d["updates_hz"] for d, p in zip(got["direct"], got["proxied"])]
    paired = float(np.exp(np.mean(np.log(pairs))))
    print(f"(a) scene updates rendered, median of {args.rounds}: direct {med['direct']:.1f} Hz, proxied "
          f"{med['proxied']:.1f} Hz: ratio {ratio:.3f} ({100 * (ratio - 1):+.1f}%; goal within 10%); render "
          f"{fps['direct']:.1f} / {fps['proxied']:.1f} fps")
    print(f"(a) per-round ratios proxied/direct {', '.join(f'{x:.2f}' for x in pairs)}: geometric mean "
          f"{paired:.3f} ({100 * (paired - 1):+.1f}%)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="length of the update-rate window")
    ap.add_argument("--speed", type=float, default=30.0, help="cycles per second while playing")
    ap.add_argument("--jumps", type=int, default=12, help="history jumps timed, of each kind")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--screenshot", default=None, help="write a screenshot of the UI here afterwards")
    ap.add_argument("--viewport", default="1280x800", help="browser window size, WIDTHxHEIGHT")
    ap.add_argument("--checkpoint", default=None, help="policy weights for the learned slot (default policy if none)")
    ap.add_argument("--dpr", type=float, default=None,
                    help="open the page with viser's ?fixedDpr=DPR (the 3D view's resolution; default: viser's own, "
                         "which lowers it to 0.75 while frames are slow)")
    ap.add_argument("--proxy", choices=("http", "https"), default=None,
                    help="instead: (a) directly and through the authenticating proxy of `serve --host` "
                         "(webui/proxy.py; https: with a self-signed certificate), side by side")
    ap.add_argument("--rounds", type=int, default=3, help="with --proxy: rounds of (direct, proxied)")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    session = Session("reach2d-obstacles", args.seed, speed=args.speed, checkpoint=args.checkpoint,
                      overrides={"n_obstacles": 20, "n_targets": 16})
    cfg = session.config
    app = App(session, port=0, state_dir=Path("states"))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.1f} at start; chromium {CHROMIUM} (software WebGL)")
    print(f"scenario {cfg.name} overrides: {cfg.n_drones} drones, {cfg.n_obstacles} obstacles, "
          f"{cfg.n_targets} targets; controller {session.controller_kind} ({type(session.policy).__name__}); "
          f"server {app.url}")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            vw, vh = (int(v) for v in args.viewport.lower().split("x"))
            if args.proxy:
                compare_proxy(browser, session, app, args, {"width": vw, "height": vh})
                browser.close()
                return
            page, ready_s, idle_fps = open_ready(browser, app.url + (f"/?fixedDpr={args.dpr:g}" if args.dpr else ""),
                                                 {"width": vw, "height": vh})
            print(f"page ready in {ready_s:.1f} s; idle render rate {idle_fps:.0f} fps")

            # (a) update rate while playing.
            r = measure_rate(page, session, app, args.seconds)
            print(f"(a) playing at {args.speed:g} cycles/s for {r['seconds']:.1f} s:")
            print(f"    scene updates rendered  {r['updates_hz']:6.1f} Hz   (goal >= 20 Hz)")
            dpr = f", ?fixedDpr={args.dpr:g}" if args.dpr else ""
            size = r["size"]
            print(f"    render frame rate       {r['fps']:6.1f} fps   "
                  f"(3D view {size[0]}x{size[1]} pixels drawn for {size[2]}x{size[3]} on screen{dpr})")
            print(f"    server cycles           {r['cycles_s']:6.1f} /s,  redraws {r['redraws_s']:.1f} /s, "
                  f"server CPU {r['cpu_pct']:.0f}% of a core")
            gaps = r["gaps"]
            print(f"    gap between updates     median {np.median(gaps):.0f} ms, p95 {np.percentile(gaps, 95):.0f} ms,"
                  f" max {np.max(gaps):.0f} ms")

            # (b) history jumps: Back, then the timeline's number box.
            wait_for(lambda: not session.playing, 5, "pause")
            time.sleep(0.3)
            back_ms = []
            for _ in range(args.jumps):
                target = session.cursor - 1
                ms = measure_jump(page, session, lambda: page.get_by_role("button", name="Back", exact=True).click(),
                                  target)
                if ms is not None:
                    back_ms.append(ms)
                time.sleep(0.1)
            # Far jumps: "Newest" (a click), then a one-digit frame typed into the timeline's box
            # (the selected text replaced by one keystroke: one jump, applied as typed).
            box = field_input(page, "Timeline")
            newest_ms, jump_ms = [], []
            for k in range(args.jumps):
                ms = measure_jump(page, session,
                                  lambda: page.get_by_role("button", name="Newest", exact=True).click(),
                                  session.history_len - 1)
                if ms is not None:
                    newest_ms.append(ms)
                time.sleep(0.1)
                box.click()
                box.press("Control+A")
                digit = k % 10
                ms = measure_jump(page, session, lambda d=digit: box.type(str(d)), digit)
                if ms is not None:
                    jump_ms.append(ms)
                time.sleep(0.1)
            for name, xs in (("Back button", back_ms), ("Newest button", newest_ms), ("timeline typed", jump_ms)):
                if xs:
                    seen, painted = [x[0] for x in xs], [x[1] for x in xs]
                    print(f"(b) {name:14s} drawn in frame after median {statistics.median(seen):4.0f} ms "
                          f"(max {max(seen):4.0f}); frame painted median {statistics.median(painted):4.0f} ms "
                          f"(max {max(painted):4.0f}); {len(xs)} jumps   (goal < 100 ms)")
            print(f"load average {os.getloadavg()[0]:.1f} at the end" if hasattr(os, "getloadavg") else "")
            if args.screenshot:
                take_screenshot(page, session, Path(args.screenshot))
            browser.close()
    finally:
        app.close()
        session.close()


def take_screenshot(page, session: Session, path: Path) -> None:  # type: ignore[no-untyped-def]
    """The UI mid-mission, paused: trails, lines to targets, and the Explain tab with LIME maps."""
    session.reset(None, 0)          # same scenario and overrides, seed 0
    session.step(45)
    page.set_viewport_size({"width": 1400, "height": 1000})
    for close in page.locator("button.mantine-Notification-closeButton, .mantine-Notification-root button").all():
        close.click()               # the "software WebGL" notice
    page.get_by_role("tab", name="Explain").click()
    page.get_by_role("button", name="LIME", exact=True).click()
    page.get_by_text("maps in").first.wait_for(timeout=120_000)
    page.get_by_text(re.compile(r"^LIME · ")).first.scroll_into_view_if_needed()
    time.sleep(1.5)
    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path))
    print(f"screenshot written to {path}")


if __name__ == "__main__":
    main()
