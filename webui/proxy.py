"""Supervising from another machine: an authenticating reverse proxy in front of the viser server.

viser 1.1 cannot authenticate a connection (its HTTP and websocket handlers are closures inside its
server thread, ``on_client_connect`` sees no request).  So ``hybridnav serve --host H`` with a
non-loopback ``H`` starts viser on a loopback port nobody else can reach and puts this proxy
(aiohttp) on ``H``.  It follows Jupyter's model:

* a secret token in the printed URL (``--token``, ``$HYBRIDNAV_TOKEN`` or a random one); the first
  request with it gets an HttpOnly, SameSite=Strict cookie (Secure under HTTPS) and a redirect to
  the same address without the token;
* a page, an asset or a websocket upgrade without a valid cookie or token gets 403; the
  websocket's ``Origin`` must be the address the page was served from (a page of another site, or
  of another port of the same host, cannot use the cookie to drive the mission);
* wrong tokens are counted per client address: after ``max_failures`` in ``window_s`` seconds
  every token from that address gets 429 (the right one too) until the window has passed;
* ``--certfile`` / ``--keyfile``: HTTPS and WSS (an :class:`ssl.SSLContext`).

Two roles: the control token, and an optional watch token whose clients see everything and
change nothing.  How the server side learns which client is a watcher: it does not need to,
because the proxy is the only way in and it knows each connection's role.  viser's wire format is
plain (client -> server: one msgpack map per websocket message, its type in ``"type"``;
server -> client: windows of zstd-compressed msgpack, see :func:`read_only_window`), so for a
watcher's connection the proxy

* forwards only :data:`WATCH_MAY_SEND` from the browser (its own camera, which viser needs to
  count it as a client, and answers to requests the server makes of that client); every GUI
  update, button press, drag, click, upload or command is dropped before viser sees it;
* rewrites what viser sends it so that every GUI input arrives ``disabled`` and every drone
  gizmo without handles, and adds a notification saying the link is watch-only.

The control role's traffic is relayed byte for byte.
"""

from __future__ import annotations

import asyncio
import collections
import errno
import hashlib
import hmac
import html
import json
import logging
import os
import re
import secrets
import socket
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import aiohttp
import msgspec
import zstandard
from aiohttp import web

from hybridnav.errors import HybridnavError

log = logging.getLogger(__name__)

CONTROL, WATCH = "control", "watch"
TOKEN_ENV = "HYBRIDNAV_TOKEN"
#: a token goes into a URL unescaped: URL-safe characters, at least 16 of them
_TOKEN_RE = re.compile(r"^[A-Za-z0-9._~-]{16,256}$")
#: wrong tokens allowed per client address in FAILURE_WINDOW_S
MAX_FAILURES = 10
FAILURE_WINDOW_S = 60.0
#: viser's own websocket message limit
MAX_MESSAGE = 50 * 1024 * 1024
#: the message types a watcher's browser may send (everything else is dropped by the proxy)
WATCH_MAY_SEND = frozenset({"ViewerCameraMessage", "GetRenderResponseMessage", "LocalStorageGetItemResponseMessage"})
#: properties that, forced on, make a transform gizmo show no handles
_GIZMO_OFF = ("disable_axes", "disable_sliders", "disable_rotations")
_WATCH_NOTE = {"type": "NotificationShowMessage", "uuid": "hybridnav-watch-only",
               "props": {"title": "Watch only",
                         "body": "This link shows the mission; its controls are disabled and the server "
                                 "ignores commands from it.",
                         "loading": False, "with_close_button": True, "auto_close_seconds": None, "color": "gray"}}


# ----- settings (checked before anything starts) ----------------------------------------------------

@dataclass(frozen=True)
class AuthSettings:
    """What the proxy needs: the tokens, the optional TLS context, the rate limit."""

    token: str
    watch_token: str | None = None
    tls: ssl.SSLContext | None = None
    max_failures: int = MAX_FAILURES
    window_s: float = FAILURE_WINDOW_S


def check_token(token: str, flag: str) -> str:
    if not _TOKEN_RE.match(token):
        raise HybridnavError(f"{flag} must be 16 to 256 characters among letters, digits, '.', '_', '~' and '-' "
                             f"(it goes into a URL), got {len(token)} characters"
                             + ("" if len(token) < 16 else " with others"))
    return token


def tls_context(certfile: str, keyfile: str | None = None) -> ssl.SSLContext:
    """A server context from a PEM certificate (chain) and its private key (in ``certfile`` when no ``keyfile``)."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    files = f"--certfile {certfile}" + (f" --keyfile {keyfile}" if keyfile else "")
    try:
        # password: an encrypted key is refused rather than prompted for on the terminal
        ctx.load_cert_chain(certfile, keyfile, password=lambda: b"")
    except ssl.SSLError as e:
        raise HybridnavError(f"{files}: not a PEM certificate with its unencrypted private key "
                             f"({e.reason or e})") from None
    except OSError as e:
        raise HybridnavError(f"{files}: cannot read {e.filename or certfile} ({e.strerror or e})") from None
    return ctx


def auth_settings(token: str | None = None, watch_token: str | None = None, certfile: str | None = None,
                  keyfile: str | None = None) -> AuthSettings:
    """Settings from the command line: ``token`` or ``$HYBRIDNAV_TOKEN`` or a random token; checked."""
    if keyfile and not certfile:
        raise HybridnavError("--keyfile goes with --certfile (the certificate it is the key of)")
    flag = "--token"
    if token is None and os.environ.get(TOKEN_ENV):
        token, flag = os.environ[TOKEN_ENV], f"${TOKEN_ENV}"
    token = check_token(token, flag) if token is not None else secrets.token_urlsafe(32)
    if watch_token is not None:
        check_token(watch_token, "--watch-token")
        if hmac.compare_digest(watch_token, token):
            raise HybridnavError("--watch-token must differ from the control token")
    return AuthSettings(token=token, watch_token=watch_token, tls=tls_context(certfile, keyfile) if certfile else None)


def display_url(host: str, port: int, tls: bool, token: str | None = None) -> str:
    """The address to open: ``http(s)://HOST:PORT/`` (a wildcard host shows this machine's name)."""
    shown = socket.gethostname() if host in ("", "0.0.0.0", "::") else host
    if ":" in shown:
        shown = f"[{shown}]"
    return f"{'https' if tls else 'http'}://{shown}:{port}/" + (f"?token={token}" if token else "")


# ----- the rate limit ------------------------------------------------------------------------------------

class FailureLimiter:
    """Failed tries per client address in a sliding window: ``retry_after(addr) > 0`` once there were too many."""

    MAX_ADDRESSES = 4096

    def __init__(self, max_failures: int, window_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self.clock = clock
        self._fails: dict[str, collections.deque[float]] = {}

    def retry_after(self, addr: str) -> float:
        q = self._fails.get(addr)
        if q is None:
            return 0.0
        now = self.clock()
        while q and q[0] <= now - self.window_s:
            q.popleft()
        if not q:
            del self._fails[addr]
            return 0.0
        return q[0] + self.window_s - now if len(q) >= self.max_failures else 0.0

    def fail(self, addr: str) -> None:
        if addr not in self._fails and len(self._fails) >= self.MAX_ADDRESSES:
            # Forget the addresses whose tries have all expired (bounded memory under a spray of addresses).
            cutoff = self.clock() - self.window_s
            for a in [a for a, q in self._fails.items() if not q or q[-1] <= cutoff]:
                del self._fails[a]
            while len(self._fails) >= self.MAX_ADDRESSES:   # still full: the longest-known address goes
                del self._fails[next(iter(self._fails))]
        self._fails.setdefault(addr, collections.deque(maxlen=self.max_failures)).append(self.clock())


# ----- viser's wire format, for watchers --------------------------------------------------------------------

def watch_may_send(data: bytes) -> bool:
    """Whether a watcher's client -> server message is one of :data:`WATCH_MAY_SEND` (undecodable: no)."""
    try:
        msg = msgspec.msgpack.decode(data)
    except msgspec.DecodeError:
        return False
    return isinstance(msg, dict) and msg.get("type") in WATCH_MAY_SEND


def _read_only_message(m: Any) -> bool:
    """Force one server -> client message read-only in place; whether it changed."""
    if not isinstance(m, dict):
        return False
    changed = False
    props = m.get("props")
    if isinstance(props, dict):
        if "disabled" in props and props["disabled"] is not True:     # a GUI input being created
            props["disabled"] = True
            changed = True
        if m.get("type") == "TransformControlsMessage":
            for k in _GIZMO_OFF:
                if props.get(k) is not True:
                    props[k] = True
                    changed = True
    updates = m.get("updates")
    if isinstance(updates, dict):                                     # GuiUpdateMessage, SceneNodeUpdateMessage
        for k in ("disabled", *_GIZMO_OFF):
            if k in updates and updates[k] is not True:
                updates[k] = True
                changed = True
    return changed


def _buffers(raw: bytes, start: int, lengths: list[int]) -> list[bytes] | None:
    """The raw binary buffers after a window's msgpack part (each 8-byte aligned in the message)."""
    out, off = [], start
    for n in lengths:
        off += (8 - off % 8) % 8
        if not isinstance(n, int) or off + n > len(raw):
            return None
        out.append(raw[off:off + n])
        off += n
    return out


def read_only_window(raw: bytes, note: bool = False) -> bytes | None:
    """A server -> client window with every GUI input disabled and every gizmo handle off.

    viser's layout (``viser.infra._infra._message_producer``): 8 bytes decompressed size, 8 bytes
    compressed size (little endian), the zstd-compressed msgpack ``{"messages": [...],
    "binaryBufferLengths": [...], ...}``, then the binary buffers, each at an 8-byte-aligned offset.
    ``note`` appends the watch-only notification.  Returns ``raw`` itself when nothing needed
    changing, None when it is not such a window.
    """
    if len(raw) < 16:
        return None
    n_inner = int.from_bytes(raw[0:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    if 16 + n_comp > len(raw) or n_inner > MAX_MESSAGE * 4:
        return None
    try:
        doc = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp],
                                                                             max_output_size=n_inner))
    except (zstandard.ZstdError, msgspec.DecodeError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("messages"), list):
        return None
    changed = False
    for m in doc["messages"]:
        changed = _read_only_message(m) or changed
    if note:
        doc["messages"].append(dict(_WATCH_NOTE))
        changed = True
    if not changed:
        return raw
    bufs = _buffers(raw, 16 + n_comp, list(doc.get("binaryBufferLengths") or ()))
    if bufs is None:
        return None
    inner = msgspec.msgpack.encode(doc)
    comp = zstandard.ZstdCompressor(level=1).compress(inner)
    parts = [len(inner).to_bytes(8, "little"), len(comp).to_bytes(8, "little"), comp]
    off = 16 + len(comp)
    for b in bufs:
        pad = (8 - off % 8) % 8
        parts.append(b"\x00" * pad)
        parts.append(b)
        off += pad + len(b)
    return b"".join(parts)


# ----- the proxy -------------------------------------------------------------------------------------------

_SECURITY_HEADERS = {"Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff",
                     "Content-Security-Policy": "frame-ancestors 'none'"}


class AuthProxy:
    """The proxy on ``host:port`` (the next free port when taken; 0: any) in front of viser on
    ``127.0.0.1:upstream_port``; runs in a thread of its own from construction until :meth:`close`.

    ``AuthProxy.port`` is the port used; ``dropped`` counts watcher messages not forwarded.
    """

    def __init__(self, upstream_port: int, settings: AuthSettings, *, host: str = "127.0.0.1",
                 port: int = 8080) -> None:
        self.settings = settings
        self.host = host
        self.upstream = f"http://127.0.0.1:{upstream_port}"
        self.tls = settings.tls is not None
        self.limiter = FailureLimiter(settings.max_failures, settings.window_s)
        self.dropped = 0
        self.watchers = 0
        # Cookies are not kept apart by port: each server's cookie has its own name.  Its value is
        # a MAC of the role under a key of this process (a restart signs everyone out).
        self._key = secrets.token_bytes(32)
        self._tokens = {CONTROL: settings.token}
        if settings.watch_token is not None:
            self._tokens[WATCH] = settings.watch_token
        self._cookies = {role: hmac.new(self._key, role.encode(), hashlib.sha256).hexdigest() for role in self._tokens}
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stopped: asyncio.Event | None = None
        self.port = 0
        self._thread = threading.Thread(target=self._run, args=(port,), name="hybridnav-proxy", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            self._thread.join(timeout=5)
            raise self._error

    @property
    def thread_id(self) -> int:
        """The native id of the proxy's thread (its event loop relays every byte): for CPU accounting."""
        tid = self._thread.native_id
        assert tid is not None   # started in __init__
        return tid

    @property
    def cookie_name(self) -> str:
        return f"hybridnav-{self.port}"

    def url(self, role: str = CONTROL) -> str:
        """The address with the role's token, as printed."""
        return display_url(self.host, self.port, self.tls, self._tokens[role])

    def close(self) -> None:
        if self._stopped is not None:
            self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(timeout=10)

    # ----- the thread ------------------------------------------------------------------------------------
    def _run(self, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main(port))
        except BaseException as e:  # noqa: BLE001 - handed to the constructor's thread
            if not self._ready.is_set():
                self._error = e
        finally:
            self._ready.set()
            self._loop.close()

    async def _main(self, port: int) -> None:
        self._stopped = asyncio.Event()
        app = web.Application(client_max_size=1024 * 1024)
        app.router.add_route("GET", "/{tail:.*}", self._handle)
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        self._session = aiohttp.ClientSession(auto_decompress=False, connector=aiohttp.TCPConnector(limit=0))
        try:
            await self._bind(runner, port)
            self._ready.set()
            await self._stopped.wait()
        finally:
            await runner.cleanup()
            await self._session.close()

    async def _bind(self, runner: web.AppRunner, port: int) -> None:
        for attempt in range(100):
            site = web.TCPSite(runner, self.host, port + attempt if port else 0, ssl_context=self.settings.tls)
            try:
                await site.start()
            except OSError as e:
                if e.errno == errno.EADDRINUSE and port:
                    continue
                raise HybridnavError(f"cannot listen on --host {self.host} --port {port + attempt}: "
                                     f"{e.strerror or e}") from None
            server = site._server
            sockets = getattr(server, "sockets", None) or ()
            self.port = int(sockets[0].getsockname()[1]) if sockets else port + attempt
            return
        raise HybridnavError(f"ports {port} to {port + 99} on {self.host} are all taken")

    # ----- requests ----------------------------------------------------------------------------------------
    def _role_of(self, secret: str, table: dict[str, str]) -> str | None:
        role = None
        for r, want in table.items():     # every entry compared: the time says nothing about which matched
            if hmac.compare_digest(secret.encode(), want.encode()):
                role = r
        return role

    async def _handle(self, request: web.Request) -> web.StreamResponse:
        token = request.query.get("token")
        cookie = request.cookies.get(self.cookie_name)
        if token is not None:
            # Only tokens are rate-limited: they are what a guesser would try.  A cookie is a
            # 256-bit MAC nobody can guess, and a stale one (the server restarted) comes back with
            # every reconnect of an open tab; counting those would lock its owner out.
            addr = request.remote or "unknown"
            wait = self.limiter.retry_after(addr)
            if wait > 0:
                return self._refuse(429, f"too many wrong tokens from {addr}: try again in {wait:.0f} s",
                                    {"Retry-After": str(int(wait) + 1)})
            role = self._role_of(token, self._tokens)
            if role is None:
                self.limiter.fail(addr)
                return self._refuse(403, "wrong token: open the address hybridnav serve printed")
        elif cookie is not None:
            role = self._role_of(cookie, self._cookies)
            if role is None:
                return self._refuse(403, "this browser's sign-in is from an earlier run of the server: open the "
                                         "address hybridnav serve printed, with its ?token=")
        else:
            return self._refuse(403, "open the address hybridnav serve printed, with its ?token=")
        if request.headers.get("Upgrade", "").lower() == "websocket":
            origin = request.headers.get("Origin")
            expected = f"{'https' if self.tls else 'http'}://{request.host}"
            if origin is None or origin.lower() != expected.lower():
                return self._refuse(403, f"websocket from origin {origin!r} refused: only pages served by this "
                                         f"address ({expected}) may connect")
            return await self._relay_websocket(request, role)
        if token is not None:
            # The token leaves the address bar (and the history): the cookie carries it from now on.
            query = [(k, v) for k, v in request.query.items() if k != "token"]
            clean = str(request.rel_url.with_query(query))
            headers = {"Cache-Control": "no-store", **_SECURITY_HEADERS}
            if request.headers.get("Sec-Fetch-Site") == "cross-site":
                # The link was clicked on another site (a chat, a mail): a browser withholds a
                # SameSite=Strict cookie for the whole redirect chain of such a navigation, so a 302
                # would land on a 403.  A page of ours that moves on by itself starts a navigation
                # from this site instead, which carries the cookie.
                body = (f'<!doctype html><meta http-equiv="refresh" content="0; url={html.escape(clean)}">'
                        f'<script>location.replace({json.dumps(clean)})</script>'
                        f'<a href="{html.escape(clean)}">Continue to the supervisor</a>')
                resp = web.Response(status=200, text=body, content_type="text/html", headers=headers)
            else:
                resp = web.Response(status=302, headers={"Location": clean, **headers})
            resp.set_cookie(self.cookie_name, self._cookies[role], httponly=True, samesite="Strict",
                            secure=self.tls, path="/")
            return resp
        return await self._relay_http(request)

    @staticmethod
    def _refuse(status: int, text: str, headers: dict[str, str] | None = None) -> web.Response:
        return web.Response(status=status, text=f"hybridnav: {text}\n",
                            headers={"Cache-Control": "no-store", **_SECURITY_HEADERS, **(headers or {})})

    async def _relay_http(self, request: web.Request) -> web.StreamResponse:
        headers = {"Accept-Encoding": request.headers.get("Accept-Encoding", "identity")}
        try:
            async with self._session.request(request.method, self.upstream + str(request.rel_url), headers=headers,
                                             allow_redirects=False) as up:
                body = await up.read()
                out = {k: up.headers[k] for k in ("Content-Type", "Content-Encoding") if k in up.headers}
                return web.Response(status=up.status, body=body, headers={**out, **_SECURITY_HEADERS})
        except (aiohttp.ClientError, OSError) as e:
            return self._refuse(502, f"the supervisor behind this proxy did not answer ({e})")

    async def _relay_websocket(self, request: web.Request, role: str) -> web.StreamResponse:
        offered = [p.strip() for p in request.headers.get("Sec-WebSocket-Protocol", "").split(",") if p.strip()]
        try:
            up = await self._session.ws_connect(self.upstream + "/", protocols=offered, max_msg_size=MAX_MESSAGE,
                                                compress=0)
        except (aiohttp.ClientError, OSError) as e:
            return self._refuse(502, f"the supervisor behind this proxy did not answer ({e})")
        ws = web.WebSocketResponse(protocols=(up.protocol,) if up.protocol else (), max_msg_size=MAX_MESSAGE,
                                   compress=False)
        try:
            await ws.prepare(request)
        except Exception:
            await up.close()
            raise
        watch = role == WATCH
        if watch:
            self.watchers += 1

        async def downstream() -> None:
            first = True
            async for msg in up:
                if msg.type == aiohttp.WSMsgType.BINARY:
                    data = msg.data
                    if watch:
                        # A window the proxy cannot read is not passed on: it could enable a control.
                        ro = read_only_window(data, note=first)
                        if ro is None:
                            log.warning("dropped a window for a watcher that is not in viser's format")
                            continue
                        data, first = ro, False
                    await ws.send_bytes(data)
                elif msg.type == aiohttp.WSMsgType.TEXT and not watch:
                    await ws.send_str(msg.data)
                elif msg.type == aiohttp.WSMsgType.ERROR:
                    return

        async def upstream() -> None:
            async for msg in ws:
                if msg.type == aiohttp.WSMsgType.BINARY:
                    if watch and not watch_may_send(msg.data):
                        self.dropped += 1
                        continue
                    await up.send_bytes(msg.data)
                elif msg.type == aiohttp.WSMsgType.TEXT:
                    if watch:
                        self.dropped += 1
                        continue
                    await up.send_str(msg.data)
                elif msg.type == aiohttp.WSMsgType.ERROR:
                    return

        tasks = [asyncio.ensure_future(downstream()), asyncio.ensure_future(upstream())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            if watch:
                self.watchers -= 1
            # viser's own close code (e.g. 1002, a version mismatch) reaches the browser; codes that
            # only describe a lost connection cannot be sent.
            code = up.close_code or 1000
            if not 1000 <= code < 5000 or code in (1005, 1006, 1015):
                code = 1000
            await up.close()
            await ws.close(code=code)
        return ws
