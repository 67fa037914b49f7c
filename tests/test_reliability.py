"""Reliability and security, measured: nothing lost, nothing unpickled, loopback by default, clients come and go.

* Nothing lost: a process writing a large state file in a loop is SIGKILLed in the middle of a
  write; the previous file is intact and loads.  Truncated, foreign and special files (a pipe,
  /dev/zero, a directory, a file over the size limit) are refused quickly with a message that
  names the problem.
* No unpickling: a crafted pickle in a checkpoint whose model card looks valid (its SHA-256
  matches) is refused without running it; no module reads a user's file with an unpickler.
* Network: the server binds 127.0.0.1 unless told otherwise (read from the kernel's socket
  table), and ``hybridnav serve --host 0.0.0.0`` warns that anyone on the network can control the
  mission.  viser 1.1 has no hook to authenticate a websocket, so there is no ``--token``.
* Clients: on the real server, clients that leave mid-drag or mid-explanation, or send garbage,
  do not disturb the others (websocket clients speaking viser's protocol, plus a chromium page when
  Debian's chromium is installed).  A one-minute soak (``benchmarks/soak.py``) runs as a slow test.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import io
import json
import logging
import os
import pickle
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import torch
from waiting import wait_until

from hybridnav import cli
from hybridnav.agents.learned import card_path, load_policy, make_card, random_policy_net, save_checkpoint
from hybridnav.config import load_scenario, load_toml
from hybridnav.errors import HybridnavError
from hybridnav.session import MAX_FILE_BYTES, Session
from hybridnav.world import new_world

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def _load_soak() -> Any:
    spec = importlib.util.spec_from_file_location("hybridnav_soak", ROOT / "benchmarks" / "soak.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["hybridnav_soak"] = mod
    spec.loader.exec_module(mod)
    return mod


soak = _load_soak()




def call_with_timeout(fn: Callable[[], Any], timeout: float = 10.0) -> BaseException | None:
    """Run ``fn`` in a thread; the exception it raised (None if none), or fail if it hangs."""
    box: list[BaseException | None] = []

    def run() -> None:
        try:
            fn()
            box.append(None)
        except BaseException as e:  # noqa: BLE001 - handed to the caller to check
            box.append(e)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout)
    assert box, f"still running after {timeout} s: a hang"
    return box[0]


def _snapshot(s: Session) -> tuple[Any, ...]:
    return json.dumps(s.full_state(), sort_keys=True), s.history_len, s.cursor, tuple(s.saves())


# ----- nothing lost ----------------------------------------------------------------------------------------

#: a process that saves a large session state (many named saves) to argv[1] over and over
WRITER = r"""
import sys
from hybridnav.session import Session

path, n_saves = sys.argv[1], int(sys.argv[2])
s = Session("reach2d-obstacles", 1, start_thread=False, overrides={"n_targets": 256, "n_obstacles": 60})
for k in range(n_saves):
    s.save(f"s{k}")
while True:
    s.step(1)
    s.save_file(path)
    print(f"saved {s.cycle}", flush=True)
"""


def _start_writer(path: Path, n_saves: int) -> tuple[subprocess.Popen[str], list[str]]:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(n_saves)], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines: list[str] = []

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.strip())

    threading.Thread(target=pump, daemon=True).start()
    return proc, lines


def _temp_files(path: Path) -> list[Path]:
    return [p for p in path.parent.iterdir() if p.name.startswith(f".{path.name}.") and p.name.endswith(".tmp")]


@pytest.mark.parametrize("when", ["mid-write", "any time"])
def test_sigkill_while_saving_keeps_the_previous_file(tmp_path: Path, when: str) -> None:
    path = tmp_path / "state.json"
    proc, lines = _start_writer(path, 300)
    try:
        wait_until(lambda: len(lines) >= 2, timeout=120, what="two completed saves")
        if when == "mid-write":
            # Kill while a temporary file exists: between mkstemp and the rename, i.e. inside save_file's
            # write.  Poll the directory tightly; a save of this ~2 MB state is written every ~0.1 s.
            deadline = time.monotonic() + 60
            while not _temp_files(path):
                assert time.monotonic() < deadline, "never saw a save in progress"
            os.kill(proc.pid, signal.SIGKILL)
        else:
            time.sleep(random.Random(7).uniform(0.0, 0.3))
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    time.sleep(0.2)   # the pump thread reads the last lines the child printed
    saved = [int(m.group(1)) for line in lines if (m := re.fullmatch(r"saved (\d+)", line))]
    assert saved, lines
    leftovers = _temp_files(path)
    if when == "mid-write":
        assert leftovers, "the kill did not land inside a save"
    s = Session(start_thread=False)
    s.load_file(path)                        # the previous file is intact and loads
    # It is the last save the child finished (or, killed between the rename and the print, the one after).
    assert s.cycle in (saved[-1], saved[-1] + 1), (s.cycle, saved[-3:])
    assert len(s.saves()) == 300
    # The interrupted temporary file is never mistaken for a state: refused if incomplete.
    full = path.stat().st_size
    for tmp in leftovers:
        if tmp.stat().st_size < full - 1000:
            with pytest.raises(HybridnavError, match="not a complete JSON document"):
                s.load_file(tmp)
    s.close()


def _sparse_file(p: Path) -> None:
    """A file one byte over the state-file limit, without writing 64 MB (a sparse file)."""
    p.write_bytes(b"{")
    os.truncate(p, MAX_FILE_BYTES + 1)


def test_truncated_foreign_and_special_files_are_refused_clearly(tmp_path: Path) -> None:
    s = Session("reach2d-obstacles", 3, start_thread=False)
    s.step(5)
    good = s.save_file(tmp_path / "good.json")
    text = good.read_bytes()
    marker = tmp_path / "ran"
    net = random_policy_net(s.config)
    ckpt = save_checkpoint(tmp_path / "pol.pt", net, make_card(s.config))
    cases: dict[str, tuple[Callable[[Path], Any], str]] = {}
    for frac in (0.0001, 0.1, 0.5, 0.99):
        cases[f"cut{frac}.json"] = (lambda p, f=frac: p.write_bytes(text[: max(1, int(len(text) * f))]),
                                    r"not a complete JSON document \(truncated or not a state file\?\)")
    cases["cut-last-byte.json"] = (lambda p: p.write_bytes(text[:-1]), r"not a complete JSON document")
    cases["world.json"] = (lambda p: p.write_text(json.dumps(new_world(s.config, 0).to_dict())),
                           r"not a hybridnav session file: expected format 'hybridnav.session/1', found "
                           r"'hybridnav.world/1'")
    cases["card.json"] = (lambda p: p.write_bytes(card_path(ckpt).read_bytes()), r"found 'hybridnav.checkpoint/1'")
    cases["weights.json"] = (lambda p: p.write_bytes(ckpt.read_bytes()), r"not a JSON state file \(not UTF-8 text\)")
    cases["scenario.json"] = (lambda p: p.write_bytes((ROOT / "hybridnav/scenarios/reach2d.toml").read_bytes()),
                              r"not a complete JSON document")
    cases["image.json"] = (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256))), r"not UTF-8")
    cases["pickle.json"] = (lambda p: p.write_bytes(pickle.dumps(_Payload(marker), protocol=0)),
                            r"not a complete JSON document")
    cases["null.json"] = (lambda p: p.write_text("null"), r"found 'NoneType'")
    cases["deep.json"] = (lambda p: p.write_text("[" * 100_000 + "]" * 100_000), r"nested too deeply|not a hybridnav")
    cases["huge.json"] = (_sparse_file, rf"is {MAX_FILE_BYTES + 1} bytes; at most {MAX_FILE_BYTES}")
    cases["directory.json"] = (lambda p: p.mkdir(), r"not a regular file")
    cases["fifo.json"] = (lambda p: os.mkfifo(p), r"not a regular file")
    before = _snapshot(s)
    for name, (make, why) in cases.items():
        p = tmp_path / name
        make(p)
        err = call_with_timeout(lambda p=p: s.load_file(p), timeout=20)
        assert isinstance(err, HybridnavError), (name, err)
        assert re.search(why, str(err)), (name, str(err))
        assert _snapshot(s) == before, name
    for special in ("/dev/zero", "/dev/urandom"):
        err = call_with_timeout(lambda sp=special: s.load_file(sp))
        assert isinstance(err, HybridnavError) and "not a regular file" in str(err), err
    assert not marker.exists()
    # Deep nesting is refused by the scenario and card readers too (their parsers recurse).
    (tmp_path / "deep.toml").write_text("name = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(HybridnavError, match="nested too deeply"):
        load_toml(tmp_path / "deep.toml")
    shutil.copy(ckpt, tmp_path / "deepcard.pt")
    (tmp_path / "deepcard.json").write_text("[" * 100_000 + "]" * 100_000)   # the card of deepcard.pt
    with pytest.raises(HybridnavError, match="not readable JSON: RecursionError"):
        load_policy(tmp_path / "deepcard.pt", s.config)
    # The other loaders of user files refuse pipes and devices too, instead of blocking on them.
    os.mkfifo(tmp_path / "pipe.toml")
    for target in (tmp_path / "pipe.toml", Path("/dev/zero")):
        err = call_with_timeout(lambda t=target: load_toml(t))
        assert isinstance(err, HybridnavError) and "regular file" in str(err), err
        err = call_with_timeout(lambda t=target: load_scenario(str(t)))
        assert isinstance(err, HybridnavError), err
    os.mkfifo(tmp_path / "piped.json")
    shutil.copy(ckpt, tmp_path / "piped.pt")
    err = call_with_timeout(lambda: load_policy(tmp_path / "piped.pt", s.config))
    assert isinstance(err, HybridnavError) and "no model card" in str(err), err
    s.close()


def test_a_state_whose_memory_does_not_fit_its_world_is_refused_at_load(tmp_path: Path) -> None:
    """A sweep pass at x = 999 passes the controller's own field checks but fails at the first Step:
    the session's trial cycles (on copies) refuse it at load, for the state and for a named save in it."""
    s = Session("search2d-obstacles-groups-2", 5, start_thread=False)
    s.step(45)
    s.save("mark")
    doc = json.loads(s.save_file(tmp_path / "ok.json").read_text())
    before = _snapshot(s)
    for where in ("state", "save"):
        bad = json.loads(json.dumps(doc))
        target = bad if where == "state" else bad["saves"]["mark"]
        target["controllers"][0]["sweep"]["plan"] = [[999, 15, 999, 184]]
        target["controllers"][0]["sweep"]["cursor"] = 0
        p = tmp_path / f"bad-{where}.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(HybridnavError,
                           match=r"does not play on: controller memory sweep\.plan pass 0 "
                                 r"\[999, 15, 999, 184\] lies outside this 200x200 world"):
            s.load_file(p)
        assert _snapshot(s) == before
    s.close()


def test_a_world_too_large_for_memory_is_refused_at_once() -> None:
    # Every field in range, together 1.6 G cells (gigabytes of forbidden map): refused by the config.
    t = time.perf_counter()
    with pytest.raises(HybridnavError, match=r"2000 x 2000 x 400 = 1600000000 cells is over the limit"):
        load_scenario("reach3d-obstacles-4").replace(width=2000, height=2000, depth=400)
    # A security zone far larger than the map is computed over the map only: bounded time and memory.
    cfg = load_scenario("reach3d-obstacles-4").replace(obstacle_radius=200.0, n_obstacles=64)
    with pytest.raises(HybridnavError, match="free cells"):
        new_world(cfg, 0)
    assert time.perf_counter() - t < 10.0


# ----- no unpickling ---------------------------------------------------------------------------------------

class _Payload:
    """Unpickling this creates the marker file: proof that a loader ran code from the file."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (self.marker, "w"))


def test_a_pickle_payload_with_a_valid_looking_card_is_refused_without_running(tmp_path: Path) -> None:
    """tests/test_learned.py refuses payloads under a card without a hash; here the card vouches for them."""
    cfg = load_scenario("reach2d-obstacles")
    net = random_policy_net(cfg)
    good = save_checkpoint(tmp_path / "good.pt", net, make_card(cfg, steps=1000, seed=0))
    card = json.loads(card_path(good).read_text())
    marker = tmp_path / "marker"
    state = dict(net.state_dict())
    state["features.0.weight"] = _Payload(marker)
    zipped = io.BytesIO()
    torch.save(state, zipped)
    whole = io.BytesIO()
    torch.save(net, whole)          # a pickled nn.Module: classes, not tensors, so not weights-only
    payloads = {"bare-pickle": pickle.dumps({"features.0.weight": _Payload(marker)}),
                "bare-pickle-v0": pickle.dumps(_Payload(marker), protocol=0),
                "torch-zip-payload": zipped.getvalue(), "pickled-module": whole.getvalue()}
    # The payload is real: a plain unpickler runs it.
    pickle.loads(payloads["bare-pickle"])["features.0.weight"].close()
    assert marker.exists()
    marker.unlink()
    for name, raw in payloads.items():
        p = tmp_path / f"{name}.pt"
        p.write_bytes(raw)
        forged = dict(card, weights_file=p.name, weights_sha256=hashlib.sha256(raw).hexdigest(), weights_bytes=len(raw))
        card_path(p).write_text(json.dumps(forged))
        with pytest.raises(HybridnavError, match="pickled objects are never loaded|not a weights-only state dict"):
            load_policy(p, cfg)
        # The same file handed to a session (hybridnav serve --checkpoint): refused, not run.
        with pytest.raises(HybridnavError, match="pickled objects|weights-only"):
            Session(cfg, 0, checkpoint=p, start_thread=False)
        assert not marker.exists(), f"{name}: the payload ran"


_UNPICKLERS = {("pickle", "load"), ("pickle", "loads"), ("pickle", "Unpickler"), ("dill", "load"), ("dill", "loads"),
               ("joblib", "load"), ("cloudpickle", "load"), ("cloudpickle", "loads"), ("marshal", "loads"),
               ("shelve", "open"), ("yaml", "load"), ("yaml", "unsafe_load")}


def test_no_module_reads_user_files_with_an_unpickler() -> None:
    """Static: no unpickler call anywhere; torch.load only weights-only; np.load never with allow_pickle."""
    found = []
    for path in sorted([*(ROOT / "hybridnav").rglob("*.py"), *(ROOT / "webui").rglob("*.py")]):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            owner = node.func.value.id if isinstance(node.func.value, ast.Name) else None
            name, kw = node.func.attr, {k.arg: k.value for k in node.keywords}
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if (owner, name) in _UNPICKLERS:
                found.append(f"{where}: {owner}.{name}")
            elif (owner, name) == ("torch", "load"):
                wo = kw.get("weights_only")
                if not (isinstance(wo, ast.Constant) and wo.value is True):
                    found.append(f"{where}: torch.load without weights_only=True")
            elif (owner, name) == ("np", "load") or (owner, name) == ("numpy", "load"):
                ap = kw.get("allow_pickle")
                if ap is not None and not (isinstance(ap, ast.Constant) and ap.value is False):
                    found.append(f"{where}: np.load with allow_pickle")
    assert not found, found
    # ...and the scan sees the reads it must see (it is not vacuous).
    src = (ROOT / "hybridnav/agents/learned.py").read_text()
    assert "torch.load(io.BytesIO(raw), map_location=\"cpu\", weights_only=True)" in src


# ----- network exposure --------------------------------------------------------------------------------------

def _listening(port: int) -> list[str]:
    """Local addresses of the sockets listening on ``port``, from the kernel's tables (/proc/net/tcp, tcp6)."""
    out = []
    for table, fam in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            addr_hex, port_hex = local.split(":")
            if state != "0A" or int(port_hex, 16) != port:    # 0A: LISTEN
                continue
            raw = bytes.fromhex(addr_hex)
            # The kernel prints each 32-bit word in host (little-endian) order.
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            out.append(socket.inet_ntop(fam, raw))
    return out


def _non_loopback_address() -> str | None:
    """An address of this machine that is not loopback (no packet is sent), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        try:
            u.connect(("10.255.255.255", 1))
            ip = str(u.getsockname()[0])
        except OSError:
            return None
    return None if ip.startswith("127.") or ip == "0.0.0.0" else ip


def test_the_server_listens_on_loopback_by_default() -> None:
    from webui.app import App

    session = Session("reach2d-obstacles", 0, start_thread=False)
    app = App(session, port=0)            # no host given: the default
    try:
        addrs = _listening(app.port)
        assert addrs and all(a in ("127.0.0.1", "::1") for a in addrs), addrs
        ip = _non_loopback_address()
        if ip is not None:                 # reachable from this machine's own network address? It must not be.
            with socket.socket() as c:
                c.settimeout(3)
                with pytest.raises(OSError):
                    c.connect((ip, app.port))
    finally:
        app.close()
        session.close()


def test_hybridnav_serve_binds_loopback_by_default(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "hybridnav.cli", "serve", "--port", "0", "--paused",
                             "--state-dir", str(tmp_path)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            url = re.search(r"at (http://[^\s]+)", line)
        assert url, "hybridnav serve printed no URL"
        port = int(url.group(1).rsplit(":", 1)[1])
        assert url.group(1).startswith("http://127.0.0.1:")
        addrs = _listening(port)
        assert addrs and all(a == "127.0.0.1" for a in addrs), addrs
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    assert "warning" not in err


@pytest.mark.parametrize("host,warned", [("0.0.0.0", True), ("::", True), ("192.168.1.4", True),
                                         ("example.org", True), ("127.0.0.1", False), ("localhost", False),
                                         ("::1", False)])
def test_serve_warns_when_the_mission_is_exposed(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                                 host: str, warned: bool) -> None:
    import webui.app

    got: dict[str, Any] = {}
    monkeypatch.setattr(webui.app, "serve", lambda *a, **kw: got.update(kw))   # do not open the port
    assert cli.main(["serve", "--host", host, "--port", "8765"]) == 0
    err = capsys.readouterr().err
    assert got["host"] == host
    if warned:
        # Off the loopback a token is required (the proxy, tests/test_proxy.py); over plain HTTP
        # the command says it travels in clear text and how to tunnel instead.
        assert got["auth"] is not None
        assert f"warning: --host {host} serves plain HTTP: the token and the mission travel in clear text" in err
        assert "--certfile" in err and "ssh -N -L 8765:127.0.0.1:8765" in err
    else:
        assert got["auth"] is None
        assert "warning" not in err


# ----- clients come and go (the real server) -------------------------------------------------------------------

@pytest.fixture()
def live(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> Iterator[dict[str, Any]]:
    """The real server playing a mission, three websocket clients and (when installed) a chromium page."""
    from webui.app import App

    caplog.set_level(logging.WARNING)
    # 64 targets and no cycle limit: the mission outlasts the test (4 targets end it in ~130 cycles).
    session = Session("reach2d-obstacles", 0, speed=20.0, overrides=soak.DEFAULT_OVERRIDES)
    app = App(session, host="127.0.0.1", port=0, state_dir=tmp_path)
    clients = [soak.WsClient(app.url, f"steady{i}") for i in range(3)]
    for c in clients:
        c.start()
    pw = browser = page = None
    try:
        for c in clients:
            assert c.connected.wait(60), c.error
        if shutil.which(CHROMIUM) and importlib.util.find_spec("playwright"):
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1000, "height": 700})
            page.set_default_timeout(60_000)
            page.goto(app.url)
            page.wait_for_function("!document.body.innerText.includes('Connecting...')", timeout=90_000)
        steady = len(clients) + (page is not None)
        wait_until(lambda: len(app.server.get_clients()) == steady, timeout=30, what="every client connected")
        session.play()
        yield {"app": app, "session": session, "clients": clients, "page": page, "steady": steady}
    finally:
        for c in clients:
            c.stop_event.set()
        if page is not None:
            page.close()
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        app.close()
        session.close()
        for c in clients:
            c.join(10)


def _others_undisturbed(live: dict[str, Any], since: dict[str, int]) -> dict[str, int]:
    """The steady clients are connected and got new frames (the cycle moving on) after ``since``."""
    for c in live["clients"]:
        assert c.connected.is_set() and c.error is None, c.status()
        wait_until(lambda c=c: c.cycle_changes > since.get(c.name, 0) + 2, timeout=20,
                   what=f"{c.name} to see the mission go on")
    page = live["page"]
    if page is not None:
        text = page.inner_text("body")
        assert "Connecting..." not in text
        first = int(re.search(r"Cycle (\d+)", text).group(1))   # type: ignore[union-attr]
        wait_until(lambda: int(re.search(r"Cycle (\d+)", page.inner_text("body")).group(1)) != first,
                   timeout=20, what="the chromium page to show the mission going on")
    app = live["app"]
    wait_until(lambda: len(app.server.get_clients()) == live["steady"], timeout=15,
               what="the departed client to be gone from the server")
    return {c.name: c.cycle_changes for c in live["clients"]}


def _scene_point(session: Session, cell: list[int]) -> tuple[float, float, float]:
    from webui.scene import DRONE_Z, to_scene

    return tuple(float(v) for v in to_scene(session.config, np.array(cell), DRONE_Z))  # type: ignore[return-value]


def _free_cell(session: Session) -> list[int]:
    w = session.world_copy()
    free = np.argwhere(w.free_mask(0))
    c = free[np.argmin(((free - np.array([60, 140])) ** 2).sum(axis=1))]
    return [int(v) for v in c]


def test_clients_leaving_mid_drag_or_mid_explanation_do_not_disturb_the_others(
        live: dict[str, Any], caplog: pytest.LogCaptureFixture) -> None:
    from viser import _messages as m

    from webui.panels import widget_id

    app, s = live["app"], live["session"]
    seen = _others_undisturbed(live, {})

    # 1. Grab drone 0, move it to a free cell, lose the connection mid-drag.  viser ends the drag
    #    for the departed client: the drop is applied and the mission plays on.
    cell = _free_cell(s)
    ws = soak.open_ws(app.url)
    wait_until(lambda: len(app.server.get_clients()) == live["steady"] + 1, what="the transient client")
    ws.send(soak.encode(m.TransformControlsDragStartMessage(name="/drones/d0", owner="")))
    wait_until(lambda: not s.playing, what="the drag to pause the mission")
    ws.send(soak.encode(m.TransformControlsUpdateMessage(name="/drones/d0", wxyz=(1.0, 0.0, 0.0, 0.0),
                                                         position=_scene_point(s, cell), owner="")))
    time.sleep(0.3)
    soak.drop(ws)
    wait_until(lambda: s.playing, timeout=15, what="the mission to resume after the dropped drag")
    notes = [f.note for f in s.frames() if f.kind == "edit"]
    assert f"moved by the supervisor to ({cell[0]}, {cell[1]})" in notes, notes
    seen = _others_undisturbed(live, seen)

    # 2. The same into the border margin: the move is refused (to a client that is gone), nothing breaks.
    edits = sum(f.kind == "edit" for f in s.frames())
    ws = soak.open_ws(app.url)
    wait_until(lambda: len(app.server.get_clients()) == live["steady"] + 1, what="the transient client")
    ws.send(soak.encode(m.TransformControlsDragStartMessage(name="/drones/d1", owner="")))
    wait_until(lambda: not s.playing, what="the drag to pause the mission")
    ws.send(soak.encode(m.TransformControlsUpdateMessage(name="/drones/d1", wxyz=(1.0, 0.0, 0.0, 0.0),
                                                         position=_scene_point(s, [2, 2]), owner="")))
    time.sleep(0.3)
    ws.close()            # this time a clean close (a tab closed), not a dropped connection
    wait_until(lambda: s.playing, timeout=15, what="the mission to resume after the refused drop")
    assert sum(f.kind == "edit" for f in s.frames()) == edits
    seen = _others_undisturbed(live, seen)

    # 3. Press LIME and leave at once: the explanation completes, and the next one is accepted.
    button = widget_id(app.panels.explain_ops)
    soak.churn_explain(app.url, button, wait_s=0.2, abrupt=True)
    wait_until(lambda: "maps in" in app.panels.explain_status.content, timeout=120,
               what="the orphaned explanation to finish")
    first = app.panels.explain_status.content
    assert s.playing, "an explanation must not stop the mission"
    steady_ws = soak.open_ws(app.url)   # a client that stays asks for another one
    try:
        time.sleep(0.5)
        steady_ws.send(soak.encode(m.GuiUpdateMessage(uuid=button, updates={"value": "LIME"})))
        status = app.panels.explain_status
        wait_until(lambda: "maps in" in status.content and status.content != first,
                   timeout=120, what="a second explanation after the first client left")
    finally:
        steady_ws.close()
    seen = _others_undisturbed(live, seen)

    # 4. A burst of clients that connect and vanish.
    for k in range(12):
        ws = soak.open_ws(app.url)
        time.sleep(0.05)
        soak.drop(ws) if k % 2 else ws.close()
    _others_undisturbed(live, seen)
    assert s.playing
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not errors, [r.getMessage() for r in errors]


def test_garbage_from_a_client_is_dropped_and_the_others_go_on(live: dict[str, Any]) -> None:
    """200 malformed messages, each on a fresh connection: the sender is dropped or ignored, never the server."""
    from viser import _messages as m

    from webui.panels import widget_id

    app, s = live["app"], live["session"]
    seen = _others_undisturbed(live, {})
    pos_uuid = widget_id(app.panels.position)
    rnd = random.Random(11)
    kinds = ["bytes", "text", "msgpack-scalar", "no-type", "unknown-type", "bad-fields", "position", "uuid"]
    for k in range(200):
        kind = kinds[k % len(kinds)]
        if kind == "bytes":
            payload: bytes | str = rnd.randbytes(rnd.randrange(1, 200))
        elif kind == "text":
            payload = "x" * rnd.randrange(1, 50)
        elif kind == "msgpack-scalar":
            payload = msgspec.msgpack.encode(rnd.choice([1, "a", None, [1, 2], 3.5]))
        elif kind == "no-type":
            payload = msgspec.msgpack.encode({"uuid": "x", "updates": {}})
        elif kind == "unknown-type":
            payload = msgspec.msgpack.encode({"type": "RemoveEverythingMessage", "x": 1})
        elif kind == "bad-fields":
            payload = msgspec.msgpack.encode({"type": "TransformControlsUpdateMessage", "name": 5})
        elif kind == "position":
            value = rnd.choice([[float("nan"), 100.0, 0.0], [1e308, 1e308, 0.0], [5.0, 5.0, 0.0],
                                ["a", "b", "c"], [1.0], [None, None, None]])
            payload = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": pos_uuid,
                                              "updates": {"value": value}})
        else:
            payload = soak.encode(m.GuiUpdateMessage(uuid=f"no-such-{k}", updates={"value": 1}))
        ws = soak.open_ws(app.url)
        try:
            ws.send(payload)
            time.sleep(0.01)
        finally:
            soak.drop(ws)
    # Every position above is refused (not finite, not numbers, in the margin, wrong length): drones stay on free cells.
    w = s.world_copy()
    for d in np.flatnonzero(w.alive[0]):
        assert not w.is_forbidden(0, w.pos[0, d])
    assert not any("(5, 5)" in f.note for f in s.frames())
    assert s.playing
    _others_undisturbed(live, seen)


# ----- the soak, short --------------------------------------------------------------------------------------

@pytest.mark.slow
def test_soak_one_minute() -> None:
    """benchmarks/soak.py for one minute: 5 websocket clients (+1 chromium page), churn every 20 s."""
    browser = 1 if shutil.which(CHROMIUM) and importlib.util.find_spec("playwright") else 0
    r = soak.run_soak(minutes=1.0, clients=5, browser=browser, history=1500, churn_every=20.0, sample_every=15.0)
    print(json.dumps({k: v for k, v in r.items() if k not in ("samples", "ws_clients")}, indent=1))
    assert r["ok"], r["failures"]
    assert r["cycles_per_s"] >= 20, r["cycles_per_s"]
    assert r["history_end"] == 1500 and r["ring_full_after_s"] is not None
    assert all(c["connected"] for c in r["ws_clients"]) and len(r["churns"]) >= 2
