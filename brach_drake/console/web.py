"""The console in the browser: the console's own page and server, and Meshcat behind it as the view only.

* **The console's server** (``http://HOST:PORT/?token=...``, tornado in a thread of its own) serves the page
  with every control (the buttons that act now, ``Stop`` first and always there, the ``Spacing`` and
  ``alpha`` sliders), ``/state.json`` (the link banner, mode, faults, grippers, the session log and the
  live plots of the current swing, polled 7 times a second) and ``POST /command``, the one way to act on
  the robot. Every request and websocket is checked (:class:`Guard`): ``Host`` must name this server
  (127.0.0.1, localhost or ``--host``, and its port: no DNS rebinding), ``Origin``, when a browser sends
  one, must be the console's own, and everything but the static page and scripts must carry the session's
  token (``secrets.token_urlsafe``, compared with ``hmac.compare_digest``). A refused request gets 403,
  a ``refused`` line in the session log, and does nothing.
* **Meshcat** (:mod:`~brach_drake.console.view`, a process of its own on 127.0.0.1) draws the robot from
  telemetry, its ghost and the bars. The page shows it in a frame from ``/meshcat/``, whose websocket the
  console proxies after the same checks; the proxy relays the scene to the browser and drops every
  message from it (the view needs none), so no frame reaches Meshcat's parser through the console.
* Values are checked where they enter (:func:`check_field`): a slider value outside the range the page
  offers, not a number, NaN or infinite is refused with a message on the page and in the log.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import queue
import secrets
import socket
import sys
import threading
import time
from concurrent.futures import Future

import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.web
import tornado.websocket

from ..params import RobotParams
from .logic import ALPHA_RANGE, BUTTONS, STOP, OperatorConsole, strict_json
from .view import VIEW_HOST, MeshcatView

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
SPACING_RANGE_M = (0.25, 0.55, 0.01)
"""The spacing slider: lowest, highest, step (m); the paper's robot reaches up to 2 L = 0.62 m."""
FIELDS = {"spacing_m": SPACING_RANGE_M, "alpha": ALPHA_RANGE}
"""The page's sliders: field -> (lowest, highest, step); the only values a command may select."""
DRAW_PERIOD_S = 0.04
"""The scene and the page's state are refreshed at most 25 times a second (commands are read every loop)."""
COMMAND_TIMEOUT_S = 5.0
VIEW_RESTART_S, VIEW_RESTART_MAX_S = 2.0, 60.0
"""A dead view is restarted after 2 s, then 4 s, 8 s, ... up to a minute after each further death."""
MAX_BODY_BYTES = 4096
MAX_VIEW_MESSAGE_BYTES = 64 * 1024
"""The largest message the view's websocket reads from a browser (then drops); a larger one closes it."""
TOKEN_HEADER = "X-Console-Token"


def bind_warning(host: str) -> str | None:
    """The warning printed when the console listens beyond this machine (None on the loopback)."""
    if host in LOCAL_HOSTS:
        return None
    return (
        f"WARNING: the console listens on {host!r}: anyone who reaches this address and holds the printed "
        "URL (its token travels in clear over plain HTTP) can drive the robot. Prefer the default 127.0.0.1 "
        "with an SSH tunnel (docs/console.md)."
    )


def _clip(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _shown(value, limit: int = 40) -> str:
    """A value from the network as it may appear in a message: its repr, clipped."""
    return _clip(repr(value), limit)


def check_field(name, value) -> float:
    """A slider's value as it enters: ``name`` one of :data:`FIELDS`, ``value`` a finite number within the
    range the page offers; else ValueError naming the field, the value and the range."""
    if not isinstance(name, str) or name not in FIELDS:
        raise ValueError(f"unknown field {_shown(name)}; the fields are {', '.join(FIELDS)}")
    lo, hi, _ = FIELDS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {_shown(value)}: a number {lo}..{hi} is required")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} = {_shown(value)}: the page offers {lo}..{hi}")
    return float(value)


def parse_command(body: bytes) -> dict:
    """``{"button": name}`` or ``{"field": name, "value": number}``, checked (ValueError says why)."""
    try:
        cmd = json.loads(body)
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"the command is not JSON ({e})") from None
    if not isinstance(cmd, dict):
        raise ValueError('a command is {"button": name} or {"field": name, "value": number}')
    if "button" in cmd:
        b = cmd["button"]
        if not isinstance(b, str) or b not in BUTTONS:
            raise ValueError(f"unknown button {_shown(b)}; the buttons are {', '.join(BUTTONS)}")
        return {"button": b}
    if "field" in cmd:
        return {"field": cmd["field"], "value": check_field(cmd["field"], cmd.get("value"))}
    raise ValueError('a command is {"button": name} or {"field": name, "value": number}')


def _split_host(header: str) -> tuple[str, int | None]:
    """``Host``/netloc ``name[:port]`` (IPv6 in brackets) -> (lower-case name, port or None)."""
    header = header.strip().lower()
    if header.startswith("["):
        name, _, rest = header[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    else:
        name, _, port = header.rpartition(":") if ":" in header else (header, "", "")
    try:
        return name, int(port) if port else None
    except ValueError:
        return name, -1


class Guard:
    """Who may talk to the console: the checks on every request (see the module docstring).

    Args:
        host: the interface given (``--host``); a wildcard (0.0.0.0, ::) also admits this machine's name
            and its addresses, as the operator's browser names them.
        port: the console's port.
        token: the session's secret (default: a fresh ``secrets.token_urlsafe(32)``).
    """

    def __init__(self, host: str, port: int, token: str | None = None):
        self.port = port
        self.token = token or secrets.token_urlsafe(32)
        names = {*LOCAL_HOSTS, host.lower()}
        if host in WILDCARD_HOSTS:
            names |= _machine_names()
        names.discard("")
        self.hosts = frozenset(names)
        self.origins = frozenset(
            f"http://{f'[{h}]' if ':' in h else h}:{port}" for h in self.hosts
        )

    def check(self, headers, query_token: str | None, need_token: bool) -> str | None:
        """None if the request may go on, else the reason it may not."""
        name, port = _split_host(headers.get("Host", ""))
        if name not in self.hosts or port != self.port:
            return f"foreign Host {_shown(headers.get('Host', ''))}"
        origin = headers.get("Origin")
        if origin is not None and origin.lower() not in self.origins:
            return f"foreign Origin {_shown(origin)}"
        if need_token:
            given = headers.get(TOKEN_HEADER) or query_token or ""
            if not hmac.compare_digest(given.encode("utf-8", "replace"), self.token.encode()):
                return "missing token" if not given else "wrong token"
        return None


def _machine_names() -> set[str]:
    names = {socket.gethostname().lower(), socket.getfqdn().lower()}
    try:
        names |= {info[4][0].lower() for info in socket.getaddrinfo(socket.gethostname(), None)}
    except OSError:
        pass
    return names


class _Checked(tornado.web.RequestHandler):
    """A handler whose every request passes the :class:`Guard` first (403 and a log line if not)."""

    NEEDS_TOKEN = True

    def initialize(self, server: ConsoleServer, body: bytes = b"", kind: str = "") -> None:
        self.server, self.body, self.kind = server, body, kind

    def set_default_headers(self) -> None:
        self.set_header("Cache-Control", "no-store")
        self.set_header("X-Content-Type-Options", "nosniff")
        self.set_header("Referrer-Policy", "no-referrer")  # the token in the address stays here
        self.set_header("X-Frame-Options", "SAMEORIGIN")

    def prepare(self) -> None:
        why = self.server.guard.check(self.request.headers, self.get_query_argument("token", None),
                                      self.NEEDS_TOKEN)
        if why is not None:
            self.server.refuse(self.request, why)
            self.set_status(403)
            self.set_header("Content-Type", "text/plain; charset=utf-8")
            self.finish(f"forbidden: {why}\n")

    def reply(self, obj, status: int = 200) -> None:
        self.set_status(status)
        self.set_header("Content-Type", "application/json")
        self.finish(strict_json(obj))


class _Static(_Checked):
    """The page and Meshcat's page and script: no secret in them, Host and Origin checked."""

    NEEDS_TOKEN = False

    def get(self) -> None:
        self.set_header("Content-Type", self.kind)
        self.finish(self.body)


class _NotFound(_Checked):
    NEEDS_TOKEN = False

    def get(self) -> None:
        self.set_status(404)
        self.finish("not found\n")


class _State(_Checked):
    def get(self) -> None:
        self.set_header("Content-Type", "application/json")
        self.finish(self.server.state_json)


class _Command(_Checked):
    async def post(self) -> None:
        c = self.server.console
        try:
            cmd = parse_command(self.request.body)
        except ValueError as e:
            c.log.write("refused", c.time_s, source="page", reason=str(e))
            self.reply({"ok": False, "message": str(e)}, 400)
            return
        future = self.server.submit(cmd)
        try:
            result = await asyncio.wait_for(asyncio.wrap_future(future), COMMAND_TIMEOUT_S)
        except asyncio.TimeoutError:
            why = f"the console's loop did not answer in {COMMAND_TIMEOUT_S} s"
            self.reply({"ok": False, "message": why}, 503)
            return
        self.reply(result)

    def options(self) -> None:  # a preflight: never the console's own page (same origin)
        self.set_status(405)


class _ViewSocket(_Checked, tornado.websocket.WebSocketHandler):
    """``/meshcat/``: the view's websocket, proxied to Meshcat (see the module docstring)."""

    def check_origin(self, origin: str) -> bool:
        return True  # checked in prepare(), with Host and the token, and logged when refused

    async def open(self) -> None:
        self.upstream = None
        self.dropped = 0
        view = self.server.view
        if view is None or view.down is not None or view.port is None:
            self.close(1011, "the 3D view is not running")
            return
        try:
            upstream = await tornado.websocket.websocket_connect(f"ws://{VIEW_HOST}:{view.port}/")
        except Exception:  # noqa: BLE001 - any failure to reach the view closes this socket, nothing else
            self.close(1011, "the 3D view is not reachable")
            return
        if self.close_code is not None or self.ws_connection is None:  # the browser left meanwhile
            upstream.close()
            return
        self.upstream = upstream
        self.server.sockets.add(self)
        tornado.ioloop.IOLoop.current().spawn_callback(self._relay)

    async def _relay(self) -> None:
        while True:
            msg = await self.upstream.read_message()
            if msg is None:
                break
            try:
                await self.write_message(msg, binary=isinstance(msg, bytes))
            except tornado.websocket.WebSocketClosedError:
                break
        self.close()

    def on_message(self, message) -> None:
        self.dropped += 1  # the view sends nothing the console needs: nothing goes on to Meshcat

    def on_close(self) -> None:
        self.server.sockets.discard(self)
        if getattr(self, "upstream", None) is not None:
            self.upstream.close()
        if getattr(self, "dropped", 0):
            c = self.server.console
            c.log.write("view", c.time_s, state="socket closed",
                        message=f"{self.dropped} message(s) from the browser dropped (the view takes none)")


class ConsoleServer:
    """The console's server and the Meshcat view, and the loop that runs the console.

    Args:
        console: the logic.
        params: the robot (drawing).
        host: interface the console's server listens on; not the loopback prints :func:`bind_warning`.
            Meshcat listens on 127.0.0.1 whatever it is.
        http_port: the console's port (0: any free port).
        token: the session's secret (default: a fresh random one; tests pass their own).
        view: start the Meshcat view (False: the page without the 3D scene).
    """

    def __init__(self, console: OperatorConsole, params: RobotParams, host: str = "127.0.0.1",
                 http_port: int = 7080, token: str | None = None, view: bool = True):
        warning = bind_warning(host)
        if warning:
            print(warning, file=sys.stderr)
        self.console = console
        try:
            socks = tornado.netutil.bind_sockets(http_port, address=host or None)
        except OSError as e:
            raise ValueError(f"the console cannot listen on {host}:{http_port}: {e}; choose another "
                             "--http-port or --host") from e
        self.host, self.port = host, socks[0].getsockname()[1]
        self.guard = Guard(host, self.port, token)
        self.params = params
        self.view = MeshcatView(params) if view else None
        self._view_restart_at: float | None = None
        self._view_backoff_s = VIEW_RESTART_S
        self.sockets: set = set()
        self.state_json = "{}"
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self.stop_event = threading.Event()
        self._next_draw = 0.0
        self._loop = asyncio.new_event_loop()
        ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(socks, ready), daemon=True,
                                        name="console-http")
        self._thread.start()
        ready.wait()
        self.sync()

    def _routes(self) -> list:
        from pydrake.common import FindResourceOrThrow

        def static(path: str, body: bytes, kind: str):
            return (path, _Static, {"server": self, "body": body, "kind": kind})

        meshcat = {name: open(FindResourceOrThrow(f"drake/geometry/{name}"), "rb").read()  # noqa: SIM115
                   for name in ("meshcat.html", "meshcat.js")}
        page = (PAGE.replace("__BUTTONS__", json.dumps(list(BUTTONS)))
                .replace("__FIELDS__", json.dumps({k: [FIELD_LABELS[k], *v] for k, v in FIELDS.items()})))
        return [
            static(r"/", page.encode(), "text/html; charset=utf-8"),
            static(r"/meshcat/index.html", meshcat["meshcat.html"], "text/html; charset=utf-8"),
            static(r"/meshcat/meshcat.js", meshcat["meshcat.js"], "text/javascript"),
            (r"/state\.json", _State, {"server": self}),
            (r"/command", _Command, {"server": self}),
            (r"/meshcat/", _ViewSocket, {"server": self}),
            (r".*", _NotFound, {"server": self}),
        ]

    def _serve(self, socks, ready: threading.Event) -> None:
        asyncio.set_event_loop(self._loop)
        app = tornado.web.Application(self._routes(), websocket_max_message_size=MAX_VIEW_MESSAGE_BYTES,
                                      log_function=lambda handler: None)  # refusals go to the session log
        httpd = tornado.httpserver.HTTPServer(app, max_body_size=MAX_BODY_BYTES)
        httpd.add_sockets(socks)
        ready.set()
        try:
            self._loop.run_forever()
        finally:
            httpd.stop()
            for ws in list(self.sockets):
                ws.close()
            self._loop.run_until_complete(asyncio.sleep(0.05))
            self._loop.close()

    @property
    def url(self) -> str:
        """The address to open: the page, with the session's token."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.guard.token}"

    def refuse(self, request, why: str) -> None:
        """Log a request the guard refused (from the HTTP thread)."""
        upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
        fields = {"source": "websocket" if upgrade else "http",
                  "method": request.method, "path": _clip(request.path),
                  "origin": _clip(request.headers.get("Origin", "")), "reason": why}
        try:
            body = json.loads(request.body) if request.body else None
            if isinstance(body, dict) and isinstance(body.get("button"), str):
                fields["button"] = _clip(body["button"])
        except (ValueError, UnicodeDecodeError):
            pass
        self.console.log.write("refused", self.console.time_s, **fields)

    def submit(self, cmd: dict) -> Future:
        """Hand a checked command to the console's loop (from the HTTP thread); its reply comes back in the
        future."""
        future: Future = Future()
        self._commands.put((cmd, future))
        return future

    def _act(self, cmd: dict) -> dict:
        c = self.console
        mark = c.log.count
        if "button" in cmd:
            ok = c.press(cmd["button"])
        else:
            c.select(**{cmd["field"]: cmd["value"]})
            ok = True
        return {"ok": ok, "log": c.log.tail(c.log.count - mark)}

    def sync(self, force: bool = True) -> None:
        """The commands received into the console, every call: in their order, but a ``Stop`` after the
        others that arrived with it, so it is the last word; the scene and the page's state at most every
        ``DRAW_PERIOD_S`` of wall-clock time unless ``force``."""
        c = self.console
        batch = []
        while True:
            try:
                batch.append(self._commands.get_nowait())
            except queue.Empty:
                break
        batch.sort(key=lambda item: item[0].get("button") == STOP)
        for cmd, future in batch:
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(self._act(cmd))
            except Exception as e:  # noqa: BLE001 - a command never ends the loop
                c.log.write("error", c.time_s, command=cmd, message=f"{type(e).__name__}: {e}")
                future.set_result({"ok": False, "message": f"{type(e).__name__}: {e}"})
        now = time.monotonic()
        if not force and now < self._next_draw:
            return
        self._next_draw = now + DRAW_PERIOD_S
        view_up = self._keep_view(now)
        if view_up:
            shown = c.uploaded.spacing_m if c.uploaded is not None else c.spacing_m
            self.view.set_bars(float(shown))
            t = c.telemetry
            self.view.draw("robot", None if t is None else t.q)
            self.view.draw("ghost", c.desired_configuration() if c.link_ok else None)
        state = c.view()
        state["view"] = {"up": view_up, "port": None if self.view is None else self.view.port,
                         "message": None if view_up or self.view is None else
                         f"{self.view.down}: the console and its commands go on (Stop works); the view "
                         f"restarts in {max(0.0, (self._view_restart_at or now) - now):.0f} s"}
        self.state_json = strict_json(state)

    def _keep_view(self, now: float) -> bool:
        """Whether the view runs; a dead one is reported once and restarted after a delay that doubles
        with each death (up to a minute), so a page that keeps killing it cannot keep the CPU busy."""
        if self.view is None:
            return False
        if self.view.alive():
            return True
        c = self.console
        if self._view_restart_at is None:
            self._view_restart_at = now + self._view_backoff_s
            c.log.write("view", c.time_s, state="down", message=f"{self.view.down}: the console and its "
                        f"commands go on; the view restarts in {self._view_backoff_s:.0f} s")
        elif now >= self._view_restart_at:
            self.view.close()
            self.view = MeshcatView(self.params)
            self._view_restart_at = None
            self._view_backoff_s = min(2 * self._view_backoff_s, VIEW_RESTART_MAX_S)
            c.log.write("view", c.time_s, state="restarted")
            return self.view.alive()
        return False

    def run(self, advance, max_wall_s: float | None = None) -> None:
        """Until ``stop_event`` is set (or for ``max_wall_s``): ``advance()`` the robot, tick, sync."""
        end = None if max_wall_s is None else time.monotonic() + max_wall_s
        while not self.stop_event.is_set() and (end is None or time.monotonic() < end):
            if self.console.driver.is_open:
                advance()
            else:
                time.sleep(0.02)
            self.console.tick()
            self.sync(force=False)

    def close(self) -> None:
        self.stop_event.set()
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
        if self.view is not None:
            self.view.close()


FIELD_LABELS = {"spacing_m": "Spacing (m)", "alpha": "alpha (u_task weight)"}


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>brach-drake operator console</title>
<style>
body{margin:0;font:13px system-ui,sans-serif;display:flex;height:100vh;background:#f4f4f4}
#view{flex:1 1 60%;border:0;height:100vh}
#side{flex:0 0 430px;overflow:auto;padding:8px 10px;box-sizing:border-box}
#banner,#viewdown{display:none;color:#fff;padding:8px;font-weight:bold;margin-bottom:6px}
#banner{background:#c62828}#viewdown{background:#8d6e00}
#banner.on,#viewdown.on{display:block}
#buttons button{margin:0 4px 4px 0;padding:5px 9px;font:13px system-ui,sans-serif}
#buttons button.stop{background:#c62828;color:#fff;font-weight:bold;padding:5px 18px}
.field{display:flex;align-items:center;gap:6px;margin:2px 0}.field input{flex:1}
#message{min-height:1.3em;margin:3px 0 6px}
table{border-collapse:collapse}td{padding:1px 6px 1px 0;vertical-align:top}
canvas{background:#fff;border:1px solid #ccc;margin-top:4px}
#log{font:11px monospace;white-space:pre-wrap;background:#fff;border:1px solid #ccc;padding:4px;
max-height:230px;overflow:auto}
.ok{color:#1b5e20;font-weight:bold}.bad{color:#c62828;font-weight:bold}
</style></head><body>
<iframe id="view" title="Meshcat"></iframe>
<div id="side">
<div id="banner"></div><div id="viewdown"></div>
<div id="buttons"></div>
<div id="fields"></div>
<div id="message"></div>
<table>
<tr><td>link</td><td id="link"></td></tr>
<tr><td>mode</td><td id="mode"></td></tr>
<tr><td>faults</td><td id="faults"></td></tr>
<tr><td>grippers</td><td id="grippers"></td></tr>
<tr><td>motors</td><td id="motors"></td></tr>
<tr><td>selected</td><td id="selected"></td></tr>
<tr><td>on the MCU</td><td id="uploaded"></td></tr>
<tr><td>last swing</td><td id="outcome"></td></tr>
<tr><td>buttons</td><td id="enabled"></td></tr>
</table>
<div>joint angles q (rad): desired dashed, actual solid</div>
<canvas id="pq" width="410" height="150"></canvas>
<div>joint rates v (rad/s)</div><canvas id="pv" width="410" height="150"></canvas>
<div>session log</div><div id="log"></div>
</div>
<script>
const TOKEN = new URLSearchParams(location.search).get("token") || "";
const BUTTONS = __BUTTONS__, FIELDS = __FIELDS__;
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c"];
document.getElementById("view").src = "meshcat/index.html?token=" + encodeURIComponent(TOKEN);
function set(id, text, cls) { const e = document.getElementById(id); e.textContent = text;
  e.className = cls || ""; }
async function command(body) {
  let reply;
  try {
    const r = await fetch("command", {method: "POST", cache: "no-store", body: JSON.stringify(body),
      headers: {"Content-Type": "application/json", "X-Console-Token": TOKEN}});
    const text = await r.text();
    try { reply = JSON.parse(text); } catch (e) { reply = {ok: false, message: r.status + " " + text}; }
  } catch (err) { reply = {ok: false, message: "the console is not reachable: " + err}; }
  const last = (reply.log || []).filter(e => e.event == "refused" || e.event == "result").pop();
  const what = body.button || (body.field + " = " + body.value);
  set("message", reply.ok ? what + ": sent" : what + ": " + (reply.message ||
      (last ? (last.reason || last.message || last.reply) : "refused")), reply.ok ? "ok" : "bad");
}
for (const name of BUTTONS) {
  const b = document.createElement("button");
  b.textContent = name; b.dataset.button = name; b.className = name == "Stop" ? "stop" : "";
  b.hidden = name != "Stop";
  b.onclick = () => command({button: name});
  document.getElementById("buttons").appendChild(b);
}
for (const [field, [label, lo, hi, step]] of Object.entries(FIELDS)) {
  const d = document.createElement("div"); d.className = "field";
  d.innerHTML = "<label></label><input type=range><span></span>";
  d.querySelector("label").textContent = label;
  const input = d.querySelector("input"), shown = d.querySelector("span");
  Object.assign(input, {id: field, min: lo, max: hi, step: step});
  input.oninput = () => { shown.textContent = input.value; };
  input.onchange = () => command({field: field, value: parseFloat(input.value)});
  document.getElementById("fields").appendChild(d);
}
function plot(id, td, yd, t, y) {
  const c = document.getElementById(id), g = c.getContext("2d"), W = c.width, H = c.height, m = 30;
  g.clearRect(0, 0, W, H);
  if (!td || !td.length) return;
  let lo = Infinity, hi = -Infinity;
  for (const r of yd.concat(y)) for (const v of r) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (hi - lo < 1e-6) { hi += 1; lo -= 1; }
  const T = td[td.length - 1] * 1.05, X = s => m + (W - m - 5) * s / T;
  const Y = v => 5 + (H - 20) * (hi - v) / (hi - lo);
  g.strokeStyle = "#999"; g.beginPath(); g.moveTo(m, Y(0)); g.lineTo(W - 5, Y(0)); g.stroke();
  g.fillStyle = "#333"; g.font = "10px sans-serif";
  g.fillText(hi.toFixed(1), 2, 12); g.fillText(lo.toFixed(1), 2, H - 14);
  g.fillText(T.toFixed(2) + " s", W - 40, H - 3);
  for (let j = 0; j < 3; j++) {
    g.strokeStyle = COLORS[j];
    g.setLineDash([4, 3]); g.beginPath();
    td.forEach((s, i) => i ? g.lineTo(X(s), Y(yd[i][j])) : g.moveTo(X(s), Y(yd[i][j]))); g.stroke();
    g.setLineDash([]); g.lineWidth = 2; g.beginPath();
    t.forEach((s, i) => i ? g.lineTo(X(s), Y(y[i][j])) : g.moveTo(X(s), Y(y[i][j]))); g.stroke();
    g.lineWidth = 1;
    g.fillStyle = COLORS[j]; g.fillText((id == "pq" ? "q" : "v") + (j + 1), m + 5 + 25 * j, H - 3);
  }
}
async function refresh() {
  try {
    const r = await fetch("state.json", {cache: "no-store", headers: {"X-Console-Token": TOKEN}});
    if (!r.ok) throw (r.status + " " + (await r.text()) +
                      (TOKEN ? "" : " (open the address the console printed)"));
    const s = await r.json();
    const b = document.getElementById("banner");
    b.textContent = s.banner || ""; b.className = s.banner ? "on" : "";
    const v = document.getElementById("viewdown");
    v.textContent = s.view.message || ""; v.className = s.view.message ? "on" : "";
    for (const e of document.querySelectorAll("#buttons button"))
      e.hidden = !s.enabled.includes(e.dataset.button);
    for (const field of Object.keys(FIELDS)) {
      const input = document.getElementById(field);
      if (document.activeElement !== input) {
        input.value = s.selected[field]; input.nextElementSibling.textContent = s.selected[field];
      }
    }
    set("link", s.link + (s.link_message ? " (" + s.link_message + ")" : ""), s.link == "up" ? "ok" : "bad");
    set("mode", s.mode || "-", s.mode == "FAULT" ? "bad" : "");
    set("faults", s.faults.length ? s.faults.join(", ") : "none", s.faults.length ? "bad" : "");
    set("grippers", s.grippers.length ? "left " + s.grippers[0] + ", right " + s.grippers[1] : "-");
    set("motors", s.motors_on === null ? "-" : (s.motors_on ? "on" : "off"));
    set("selected", s.selected.spacing_m.toFixed(2) + " m, " + s.selected.controller +
        " (alpha " + s.selected.alpha.toFixed(2) + ")" + (s.planning ? ", planning..." : ""));
    set("uploaded", s.uploaded ? s.uploaded.spacing_m.toFixed(2) + " m swing, T " +
        s.uploaded.duration_s.toFixed(3) + " s" : "no trajectory");
    const o = s.swing && s.swing.outcome;
    set("outcome", o ? (o.caught ? "CAUGHT" : "MISSED") + ", hand " + (1000 * o.hand_error_m).toFixed(1) +
        " mm from the bar" : (s.swing ? "running" : "-"), o ? (o.caught ? "ok" : "bad") : "");
    set("enabled", s.enabled.join(" | "));
    if (s.swing) { plot("pq", s.swing.t_d, s.swing.q_d, s.swing.t, s.swing.q);
                   plot("pv", s.swing.t_d, s.swing.v_d, s.swing.t, s.swing.v); }
    document.getElementById("log").textContent = s.log.slice().reverse().map(e => {
      const {wall_time, time_s, event, ...rest} = e;
      return time_s.toFixed(3) + " " + event + " " + JSON.stringify(rest); }).join("\\n");
  } catch (err) {
    const b = document.getElementById("banner");
    b.textContent = "CONSOLE NOT REACHABLE: " + err; b.className = "on";
  }
}
setInterval(refresh, 150); refresh();
</script></body></html>
"""
