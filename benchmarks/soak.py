"""Soak: a mission at full speed, history recording, K connected clients, for M minutes.

    .venv/bin/python benchmarks/soak.py --minutes 30 --clients 5 [--browser 1] [--churn-every 60] [--json out.json]

Set-up: the real server (``webui.app.App`` on 127.0.0.1, a free port) showing a
``hybridnav.session.Session`` in this process, playing at the session's top speed
(:data:`hybridnav.session.MAX_SPEED` cycles/s) with every cycle recorded in the history ring
buffer (``--history`` frames, default 5000 as ``hybridnav serve``).  The mission is
``reach2d-obstacles`` with 64 targets and no cycle limit, so one mission lasts thousands of
cycles and the ring buffer fills and stays full; when a mission ends anyway, the next seed starts.

Clients: K websocket clients in a separate process (so that decoding their traffic does not take
the server's GIL, as remote browsers would not), each speaking viser's own protocol as its
browser client does: the ``viser-v<version>`` subprotocol, a ``ViewerCameraMessage`` first (viser
counts a client as connected from its first camera message), then reading every window the
server sends (zstd-compressed msgpack) and answering websocket pings.  ``--browser N`` adds N
real chromium pages (software WebGL: heavy on a small machine).  ``--churn-every S`` makes a
transient client connect every S seconds, alternately start dragging a drone and drop its
connection mid-drag, or press LIME and leave mid-explanation.

Reported: the server process's RSS at start (server and clients up, before the ring fills), when
the ring buffer first holds ``--history`` frames, and at the end; cycles/s; for every client
whether it stayed connected, its messages and the cycle it last saw.  Checks (exit status 1
when one fails): every client connected at the end and none dropped, RSS growth after the ring
filled within ``--rss-slack-mb``, and the mission still playing.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
CYCLE_RE = re.compile(r"Cycle (\d+)")
DEFAULT_OVERRIDES = {"n_targets": 64, "max_cycles": 1_000_000}


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size of a process in MiB (Linux /proc)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc status")


# ----- viser's wire protocol, client side -----------------------------------------------------------------

def encode(message: Any) -> bytes:
    """A client -> server message: plain msgpack of the message's dict (viser's ``Message.deserialize``)."""
    import msgspec

    return msgspec.msgpack.encode(message.as_serializable_dict())


def decode_window(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client window.

    Layout (viser.infra._infra._message_producer): 8 bytes decompressed size, 8 bytes compressed
    size (little endian), the zstd-compressed msgpack ``{"messages": [...], ...}``, then raw buffers.
    """
    import msgspec
    import zstandard

    n_inner = int.from_bytes(raw[0:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    if 16 + n_comp > len(raw):
        raise ValueError(f"window of {len(raw)} bytes announces {n_comp} compressed bytes")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
    doc = msgspec.msgpack.decode(inner)
    return list(doc["messages"])


def camera_message() -> Any:
    from viser import _messages as m

    return m.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -10.0, 10.0), fov=1.0, near=0.01,
                                 far=1000.0, image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.0),
                                 up_direction=(0.0, 0.0, 1.0))


def open_ws(url: str, timeout: float = 30.0) -> Any:
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    ws_url = url.replace("http://", "ws://", 1)
    # The browser client offers exactly this subprotocol; the server refuses a version mismatch.
    ws = connect(ws_url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None,
                 open_timeout=timeout, ping_interval=20, ping_timeout=60, close_timeout=5)
    ws.send(encode(camera_message()))
    return ws


def drop(ws: Any) -> None:
    """Lose the connection the way a crashed tab or a pulled cable does: no close frame."""
    try:
        ws.socket.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    ws.socket.close()


class WsClient(threading.Thread):
    """One viser client over a plain websocket: reads everything the server sends until stopped."""

    def __init__(self, url: str, name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.url = url
        self.stop_event = threading.Event()
        self.connected = threading.Event()
        self.messages = 0
        self.windows = 0
        self.bytes = 0
        self.last_cycle = -1
        self.cycle_changes = 0
        self.last_message_t = 0.0
        self.error: str | None = None
        self.closed_by_server = False

    def run(self) -> None:
        try:
            ws = open_ws(self.url)
        except Exception as e:  # noqa: BLE001 - reported, not raised: the soak's verdict says it
            self.error = f"connect: {type(e).__name__}: {e}"
            return
        self.connected.set()
        try:
            while not self.stop_event.is_set():
                try:
                    raw = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                self.on_window(raw)
        except Exception as e:  # noqa: BLE001
            self.closed_by_server = True
            self.error = f"{type(e).__name__}: {e}"
        finally:
            self.connected.clear()
            try:
                ws.close()
            except Exception:  # noqa: BLE001 - closing an already broken connection
                pass

    def on_window(self, raw: bytes | str) -> None:
        assert isinstance(raw, bytes), "viser sends binary windows only"
        msgs = decode_window(raw)
        self.windows += 1
        self.messages += len(msgs)
        self.bytes += len(raw)
        self.last_message_t = time.monotonic()
        for m in msgs:
            # The status line is a markdown element: created by GuiMarkdownMessage, then updated
            # by GuiUpdateMessage, its text under the wire name "_markdown".
            if m.get("type") == "GuiUpdateMessage":
                content = m.get("updates", {}).get("_markdown")
            elif m.get("type") == "GuiMarkdownMessage":
                content = m.get("props", {}).get("_markdown")
            else:
                continue
            if isinstance(content, str) and (hit := CYCLE_RE.search(content)):
                    c = int(hit.group(1))
                    if c != self.last_cycle:
                        self.cycle_changes += 1
                        self.last_cycle = c

    def status(self) -> dict[str, Any]:
        age = time.monotonic() - self.last_message_t if self.last_message_t else None
        return {"name": self.name, "connected": self.connected.is_set(), "error": self.error,
                "closed_by_server": self.closed_by_server, "windows": self.windows, "messages": self.messages,
                "bytes": self.bytes, "last_cycle": self.last_cycle, "cycle_changes": self.cycle_changes,
                "seconds_since_last_message": None if age is None else round(age, 2)}


def churn_drag(url: str, drone: int, position: tuple[float, float, float], hold_s: float = 0.3) -> None:
    """Connect, grab drone ``drone``'s gizmo, move it, and drop the connection mid-drag."""
    from viser import _messages as m

    ws = open_ws(url)
    time.sleep(0.3)   # the camera message makes it a connected client: let the server see it first
    name = f"/drones/d{drone}"
    ws.send(encode(m.TransformControlsDragStartMessage(name=name, owner="")))
    ws.send(encode(m.TransformControlsUpdateMessage(name=name, wxyz=(1.0, 0.0, 0.0, 0.0), position=position,
                                                    owner="")))
    time.sleep(hold_s)
    drop(ws)


def churn_explain(url: str, button_uuid: str, wait_s: float = 0.3, abrupt: bool = True) -> None:
    """Connect, press the LIME button, and leave while the explanation is computed."""
    from viser import _messages as m

    ws = open_ws(url)
    time.sleep(0.3)
    ws.send(encode(m.GuiUpdateMessage(uuid=button_uuid, updates={"value": "LIME"})))
    time.sleep(wait_s)
    if abrupt:
        drop(ws)
    else:
        ws.close()


def clients_main(url: str, k: int, button_uuid: str) -> int:
    """The client process: K clients; commands on stdin, one JSON status line per command on stdout.

    Commands: ``status``, ``churn-drag X Y Z``, ``churn-explain``, ``stop`` (prints the last status).
    """
    clients = [WsClient(url, f"ws{i}") for i in range(k)]
    for c in clients:
        c.start()
    for c in clients:
        c.connected.wait(60)

    def report(**extra: Any) -> None:
        print(json.dumps({"clients": [c.status() for c in clients], **extra}), flush=True)

    report(ready=all(c.connected.is_set() for c in clients))
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        try:
            if cmd[0] == "churn-drag":
                churn_drag(url, 0, (float(cmd[1]), float(cmd[2]), float(cmd[3])))
            elif cmd[0] == "churn-explain":
                churn_explain(url, button_uuid)
            elif cmd[0] == "stop":
                break
            report(done=cmd[0])
        except Exception as e:  # noqa: BLE001 - the parent sees it in the report
            report(done=cmd[0], error=f"{type(e).__name__}: {e}")
    for c in clients:
        c.stop_event.set()
    final = [c.status() for c in clients]   # before closing: 'connected' is the state at the end of the run
    for c in clients:
        c.join(timeout=10)
    print(json.dumps({"clients": final, "done": "stop"}), flush=True)
    return 0


class ClientProcess:
    """The parent's handle on :func:`clients_main` running in a child interpreter."""

    def __init__(self, url: str, k: int, button_uuid: str) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__, "--clients-only", url, "--clients", str(k),
                                      "--button-uuid", button_uuid],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)

    def read(self, timeout: float = 90.0) -> dict[str, Any]:
        try:
            return json.loads(self._lines.get(timeout=timeout))
        except queue.Empty:
            raise TimeoutError(f"the client process said nothing for {timeout} s") from None

    def command(self, cmd: str, timeout: float = 90.0) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
        return self.read(timeout)

    def close(self) -> dict[str, Any]:
        try:
            return self.command("stop", timeout=60)
        finally:
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


# ----- the soak -------------------------------------------------------------------------------------------

def _free_point(session: Any) -> tuple[float, float, float]:
    """A free cell near the map's centre, in scene coordinates (where a drag would drop the drone)."""
    import numpy as np

    from webui.scene import DRONE_Z, to_scene

    w = session.world_copy()
    free = np.argwhere(w.free_mask(0))
    centre = np.array(w.config.shape) // 2
    c = free[np.argmin(((free - centre) ** 2).sum(axis=1))]
    return tuple(float(v) for v in to_scene(w.config, c, DRONE_Z))  # type: ignore[return-value]


def run_soak(minutes: float = 1.0, clients: int = 5, *, browser: int = 0, history: int = 5000,
             scenario: str = "reach2d-obstacles", overrides: dict[str, Any] | None = None, seed: int = 0,
             sample_every: float = 10.0, churn_every: float = 0.0, rss_slack_mb: float = 24.0,
             log: Any = print) -> dict[str, Any]:
    """Run the soak; returns the figures and the verdict (``ok`` and ``failures``)."""
    from hybridnav.session import MAX_SPEED, Session
    from webui.app import App
    from webui.panels import widget_id

    overrides = dict(DEFAULT_OVERRIDES if overrides is None else overrides)
    session = Session(scenario, seed, speed=MAX_SPEED, history_size=history, overrides=overrides)
    state_dir = Path(tempfile.mkdtemp(prefix="soak-states-"))
    app = App(session, host="127.0.0.1", port=0, state_dir=state_dir)
    failures: list[str] = []
    samples: list[dict[str, Any]] = []
    churns: list[dict[str, Any]] = []
    pages: list[Any] = []
    pw = None
    cp: ClientProcess | None = None
    resets = 0
    counter = CycleCounter()
    session.subscribe(counter)
    try:
        cp = ClientProcess(app.url, clients, widget_id(app.panels.explain_ops))
        ready = cp.read(timeout=120)
        if not ready.get("ready"):
            failures.append(f"not every client connected: {ready}")
        if browser:
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for _ in range(browser):
                pg = b.new_page(viewport={"width": 1000, "height": 700})
                pg.set_default_timeout(60_000)
                pg.goto(app.url)
                pg.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=90_000)
                pages.append(pg)
        want_clients = clients + browser
        deadline = time.monotonic() + 30
        while len(app.server.get_clients()) < want_clients and time.monotonic() < deadline:
            time.sleep(0.1)
        rss_cold = rss_mb()
        if churn_every > 0:
            # The first LIME explanation of a process costs ~150 MiB once (LIME's and scikit-learn's
            # lazy imports and buffers; measured: later ones add < 1 MiB), and the first maps shown
            # in the panel load the image encoder: pay both before the start figure, through the
            # app's own path, so that growth during the soak means growth.  Twice: in a process that
            # already holds a large, fragmented heap (the test suite's, ~1.3 GB; malloc's trim and mmap
            # thresholds are raised for training, see the Makefile) the second explanation still
            # raised the allocator's high-water mark by ~50 MiB once (measured in CI); later ones add
            # nothing.  While the mission plays: the first explanation computed beside the running
            # simulation thread raised it by ~46 MiB once more (CI again, the soak's first churned
            # explanation), most likely a malloc arena made for the contended worker thread.
            session.play()
            for _ in range(2):
                app.explain(("lime",))
                if not app.wait_explained(timeout=180):
                    failures.append("the warm-up explanation did not finish in 180 s")
                    break
        session.play()
        t0 = time.monotonic()
        rss0 = rss_mb()
        played0 = counter.n
        log(f"soak: {scenario} {overrides} seed {seed}, history {history}, {clients} websocket clients"
            f"{f' + {browser} chromium' if browser else ''}, {minutes:g} min at {MAX_SPEED:g} cycles/s requested; "
            f"server {app.url}, RSS {rss0:.1f} MiB")
        rss_full: float | None = None
        t_full: float | None = None
        next_sample = t0
        next_churn = t0 + churn_every if churn_every > 0 else float("inf")
        churn_kind = 0
        end = t0 + 60.0 * minutes
        while (now := time.monotonic()) < end:
            if not session.playing:
                v = session.view()
                if v.finished is not None:
                    # The mission is over: the next one, so that the soak goes on at full speed.
                    resets += 1
                    session.reset(None, seed + resets)
                session.play()
            if rss_full is None and session.history_len >= history:
                rss_full, t_full = rss_mb(), now - t0
                log(f"soak: ring buffer full ({history} frames) after {t_full:.0f} s, RSS {rss_full:.1f} MiB")
            if now >= next_churn:
                churns.append(_churn(cp, session, churn_kind))
                churn_kind += 1
                next_churn = now + churn_every
            if now >= next_sample:
                st = cp.command("status")
                s = {"t": round(now - t0, 1), "rss_mb": round(rss_mb(), 1), "cycles": counter.n - played0,
                     "history": session.history_len, "server_clients": len(app.server.get_clients()),
                     "ws_connected": sum(c["connected"] for c in st["clients"])}
                samples.append(s)
                log(f"soak: t={s['t']:.0f}s RSS {s['rss_mb']:.1f} MiB, {s['cycles']} cycles, history {s['history']}, "
                    f"clients on the server {s['server_clients']}, websocket clients up {s['ws_connected']}")
                next_sample = now + sample_every
            time.sleep(0.2)
        elapsed = time.monotonic() - t0
        played = counter.n - played0
        rss_end = rss_mb()
        # A transient client that has just dropped its connection may still be listed for a moment.
        settle = time.monotonic() + 10
        while len(app.server.get_clients()) != want_clients and time.monotonic() < settle:
            time.sleep(0.1)
        server_clients = len(app.server.get_clients())
        page_cycles = []
        for pg in pages:
            text = pg.inner_text("body")
            m = CYCLE_RE.search(text)
            page_cycles.append(int(m.group(1)) if m else None)
            if "Connecting..." in text or m is None:
                failures.append("a chromium page lost its connection or shows no cycle counter")
        final = cp.close()
        cp = None
        for c in final["clients"]:
            if not c["connected"] or c["error"]:
                failures.append(f"client {c['name']} dropped: {c['error']}")
            elif c["seconds_since_last_message"] is None or c["seconds_since_last_message"] > 5.0:
                failures.append(f"client {c['name']} received nothing for {c['seconds_since_last_message']} s")
            if c["cycle_changes"] < 2:
                failures.append(f"client {c['name']} did not see the mission advance")
        if server_clients != want_clients:
            failures.append(f"the server lists {server_clients} clients at the end, expected {want_clients}")
        for ch in churns:
            if not ch["resumed"]:
                failures.append(f"the mission did not resume after a {ch['kind']} churn")
        if rss_full is None:
            failures.append(f"the ring buffer never filled ({session.history_len} of {history} frames): "
                            "run longer or with a smaller --history")
        elif rss_end - rss_full > rss_slack_mb:
            failures.append(f"RSS grew {rss_end - rss_full:.1f} MiB after the ring buffer filled "
                            f"(allowed {rss_slack_mb:g})")
        if session.history_len > history:
            failures.append(f"the history holds {session.history_len} frames, over its {history}")
        result = {
            "scenario": scenario, "overrides": overrides, "history_size": history, "minutes": round(elapsed / 60, 2),
            "clients": clients, "browser_pages": browser, "speed_requested": MAX_SPEED,
            "cycles": played, "cycles_per_s": round(played / elapsed, 1), "missions_started": resets + 1,
            "redraws_per_s": round(app.redraws / elapsed, 1),
            "rss_before_warmup_mb": round(rss_cold, 1), "rss_start_mb": round(rss0, 1),
            "rss_ring_full_mb": None if rss_full is None else round(rss_full, 1),
            "ring_full_after_s": None if t_full is None else round(t_full, 1), "rss_end_mb": round(rss_end, 1),
            "rss_max_mb": round(max([s["rss_mb"] for s in samples] + [rss_end]), 1),
            "history_end": session.history_len, "server_clients_end": server_clients,
            "ws_clients": final["clients"], "page_cycles": page_cycles, "churns": churns, "samples": samples,
            "failures": failures, "ok": not failures,
        }
        return result
    finally:
        if cp is not None:
            try:
                cp.close()
            except Exception:  # noqa: BLE001 - already failing; do not mask the first error
                pass
        for pg in pages:
            pg.close()
        if pw is not None:
            pw.stop()
        app.close()
        session.close()


class CycleCounter:
    """Counts the cycles the run loop plays (one ``cycle`` event each), across missions."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, event: Any) -> None:
        if event.kind == "cycle":
            self.n += 1


def _churn(cp: ClientProcess, session: Any, k: int) -> dict[str, Any]:
    """One transient client that leaves mid-drag (even k) or mid-explanation (odd k); did the rest go on?"""
    kind = "drag" if k % 2 == 0 else "explain"
    t = time.monotonic()
    if kind == "drag":
        x, y, z = _free_point(session)
        reply = cp.command(f"churn-drag {x} {y} {z}")
    else:
        reply = cp.command("churn-explain")
    # A drag pauses the mission; the dropped connection ends the drag and it plays on.
    deadline = time.monotonic() + 15
    while not session.playing and time.monotonic() < deadline:
        time.sleep(0.05)
    up = sum(c["connected"] for c in reply["clients"])
    return {"kind": kind, "t": round(t, 1), "resumed": session.playing, "error": reply.get("error"),
            "others_connected": up, "seconds": round(time.monotonic() - t, 2)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=1.0)
    p.add_argument("--clients", type=int, default=5, help="websocket clients speaking viser's protocol")
    p.add_argument("--browser", type=int, default=0, help="real chromium pages as well")
    p.add_argument("--history", type=int, default=5000, help="history ring buffer size (frames)")
    p.add_argument("--scenario", default="reach2d-obstacles")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample-every", type=float, default=30.0, help="seconds between RSS samples")
    p.add_argument("--churn-every", type=float, default=0.0, help="seconds between transient clients (0: none)")
    p.add_argument("--rss-slack-mb", type=float, default=24.0,
                   help="allowed RSS growth after the ring buffer filled")
    p.add_argument("--json", default=None, help="write the figures to this file")
    p.add_argument("--clients-only", default=None, metavar="URL", help=argparse.SUPPRESS)
    p.add_argument("--button-uuid", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.clients_only:
        return clients_main(args.clients_only, args.clients, args.button_uuid)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import torch

    torch.set_num_threads(1)
    r = run_soak(args.minutes, args.clients, browser=args.browser, history=args.history, scenario=args.scenario,
                 seed=args.seed, sample_every=args.sample_every, churn_every=args.churn_every,
                 rss_slack_mb=args.rss_slack_mb)
    summary = {k: v for k, v in r.items() if k not in ("samples", "ws_clients", "churns")}
    print(json.dumps(summary, indent=1))
    for c in r["ws_clients"]:
        print(f"  {c['name']}: connected {c['connected']}, {c['windows']} windows / {c['messages']} messages / "
              f"{c['bytes'] / 1e6:.1f} MB, last cycle seen {c['last_cycle']}, error {c['error']}")
    if r["churns"]:
        print(f"  churn: {len(r['churns'])} transient clients, resumed after each: "
              f"{all(c['resumed'] for c in r['churns'])}")
    if args.json:
        from hybridnav.atomic import write_json

        write_json(args.json, r, indent=1)
    print("soak: OK" if r["ok"] else "soak: FAILED: " + "; ".join(r["failures"]))
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
