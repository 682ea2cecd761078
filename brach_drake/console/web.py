"""The console in the browser: Meshcat's buttons, sliders and 3D view, and a small page beside it.

* **Meshcat** (its own port) carries the controls and the live robot: the robot drawn from telemetry, a
  translucent ghost at the desired configuration, and the bars. Meshcat has no disabled state for a
  button, so the panel shows only the buttons that act now (``Stop`` always); any tab's click on a button
  goes to the one :class:`~brach_drake.console.logic.OperatorConsole`, and every tab sees the same scene.
* **The console page** (``http://HOST:PORT/``) holds Meshcat in a frame and, beside it, what Meshcat cannot
  show: the link banner, mode, faults, grippers, the session log and the live plots of desired against
  actual q and v of the current swing, drawn on canvases from ``/state.json`` (polled 7 times a second).
  2D plots in the 3D scene would turn with the camera and carry no axis labels or text; a page of its own
  reads like the paper's GUI and costs no dependency.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba
from pydrake.math import RigidTransform, RotationMatrix

from ..kinematics import shoulder_position, unit
from ..params import RobotParams
from .logic import BUTTONS, OperatorConsole

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
SPACING_SLIDER = "Spacing (m)"
SPACING_RANGE_M = (0.25, 0.55, 0.01)
"""The spacing slider: lowest, highest, step (m); the paper's robot reaches up to 2 L = 0.62 m."""
ALPHA_SLIDER = "alpha (u_task weight)"
ROBOT_RGBA = {"arm1": Rgba(0.15, 0.35, 0.9, 1.0), "body": Rgba(0.3, 0.3, 0.3, 1.0),
              "arm2": Rgba(0.95, 0.5, 0.1, 1.0)}
GHOST_ALPHA = 0.3
DRAW_PERIOD_S = 0.04
"""The scene and the page's state are refreshed at most 25 times a second (clicks are read every loop)."""
LINK_WIDTH_M = 0.03


def bind_warning(host: str) -> str | None:
    """The warning printed when the console listens beyond this machine (None on the loopback)."""
    if host in LOCAL_HOSTS:
        return None
    return (
        f"WARNING: the console listens on {host!r}: anyone who reaches this address can drive the robot. "
        "Prefer the default 127.0.0.1 with an SSH tunnel (docs/console.md)."
    )


def link_frames(params: RobotParams, q) -> dict[str, tuple[np.ndarray, float, float]]:
    """Each link's (centre (x, z) m, direction angle phi of u(phi) along it, length m) at ``q``."""
    L, Lb = params.arm_length_m, params.body_length_m
    s = shoulder_position(params, q)
    phi1, beta, phi3 = q[0], q[0] + q[1], q[0] + q[1] + q[2] + np.pi
    return {
        "arm1": (0.5 * s, phi1, L),
        "body": (s + 0.5 * Lb * unit(beta), beta, Lb),
        "arm2": (s + 0.5 * L * unit(phi3), phi3, L),
    }


class ConsoleScene:
    """The robot, its ghost and the bars in Meshcat (paths under ``/console``)."""

    def __init__(self, meshcat: Meshcat, params: RobotParams):
        self.meshcat, self.params = meshcat, params
        for name, (_, _, length) in link_frames(params, np.zeros(3)).items():
            box = Box(LINK_WIDTH_M, LINK_WIDTH_M, length)
            c = ROBOT_RGBA[name]
            meshcat.SetObject(f"/console/robot/{name}", box, c)
            meshcat.SetObject(f"/console/ghost/{name}", box, Rgba(c.r(), c.g(), c.b(), GHOST_ALPHA))
        self._shown = {"robot": None, "ghost": None}
        self._bars: tuple | None = None
        for which in self._shown:
            meshcat.SetProperty(f"/console/{which}", "visible", False)
        # the bars and the hanging robot left of Meshcat's control panel
        meshcat.Set2dRenderMode(xmin=-1.0, xmax=1.0, ymin=-0.825, ymax=0.825)
        meshcat.SetCameraPose([0.45, -1.0, -0.375], [0.45, 0.0, -0.375])

    def set_bars(self, spacing_m: float) -> None:
        bars = (-spacing_m, 0.0, spacing_m)
        if bars == self._bars:
            return
        self._bars = bars
        r = self.params.bar_radius_m
        for i, x in enumerate(bars):
            path = f"/console/bars/{i}"
            self.meshcat.SetObject(path, Cylinder(r, 0.2), Rgba(0.55, 0.55, 0.6, 1.0))
            X = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [x, 0.0, 0.0])
            self.meshcat.SetTransform(path, X)

    def draw(self, which: str, q) -> None:
        """Pose ``which`` ("robot" or "ghost") at ``q`` (hidden for None)."""
        if q is None:
            if self._shown[which] is not None:
                self.meshcat.SetProperty(f"/console/{which}", "visible", False)
                self._shown[which] = None
            return
        q = tuple(round(float(x), 5) for x in q)
        if q == self._shown[which]:
            return
        if self._shown[which] is None:
            self.meshcat.SetProperty(f"/console/{which}", "visible", True)
        self._shown[which] = q
        y = 0.02 if which == "ghost" else 0.0  # the ghost a little behind the robot (the camera is at -y)
        for name, (c, phi, _) in link_frames(self.params, np.array(q)).items():
            # the box's axis is z; R_y(-phi) turns -z into u(phi) = (sin phi, -cos phi) in x-z
            X = RigidTransform(RotationMatrix.MakeYRotation(-phi), [c[0], y, c[1]])
            self.meshcat.SetTransform(f"/console/{which}/{name}", X)


class ConsoleButtons:
    """The Meshcat panel: sliders first, then the enabled buttons in :data:`BUTTONS` order."""

    def __init__(self, meshcat: Meshcat, spacing_m: float, alpha: float):
        self.meshcat = meshcat
        lo, hi, step = SPACING_RANGE_M
        if not lo <= spacing_m <= hi:
            raise ValueError(f"spacing {spacing_m} m: the console's slider covers {lo}..{hi} m")
        meshcat.AddSlider(SPACING_SLIDER, lo, hi, step, spacing_m)
        meshcat.AddSlider(ALPHA_SLIDER, 0.0, 1.0, 0.05, alpha)
        self.shown: tuple[str, ...] = ()
        self._clicks: dict[str, int] = {}

    def clicks(self) -> list[str]:
        """The buttons clicked since the last call, once per click: in panel order, but ``Stop`` last, so a
        Stop clicked together with another button (Meshcat only counts clicks) is the last word."""
        out = []
        for name in self.shown[1:] + self.shown[:1]:
            n = self.meshcat.GetButtonClicks(name)
            out += [name] * (n - self._clicks[name])
            self._clicks[name] = n
        return out

    def sliders(self) -> tuple[float, float]:
        return self.meshcat.GetSliderValue(SPACING_SLIDER), self.meshcat.GetSliderValue(ALPHA_SLIDER)

    def show(self, enabled) -> None:
        want = tuple(b for b in BUTTONS if b in enabled)
        if want == self.shown:
            return
        keep = 0  # Meshcat appends a new button at the end: keep the common prefix, redo the rest
        while keep < min(len(want), len(self.shown)) and want[keep] == self.shown[keep]:
            keep += 1
        for name in self.shown[keep:]:
            self.meshcat.DeleteButton(name)
        for name in want[keep:]:
            self.meshcat.AddButton(name)
            self._clicks[name] = 0
        self.shown = want


class _State:
    """The latest view as JSON text, handed from the console loop to the HTTP threads."""

    def __init__(self):
        self.json = "{}"


def _handler(page: str, state: _State):
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            if self.path in ("/", "/index.html"):
                body, kind = page.encode(), "text/html; charset=utf-8"
            elif self.path.startswith("/state.json"):
                body, kind = state.json.encode(), "application/json"
            else:
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Cache-Control", "no-store")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    return Handler


class ConsoleServer:
    """Meshcat plus the console page, and the loop that runs the console.

    Args:
        console: the logic.
        params: the robot (drawing).
        host: interface to listen on (both servers); not the loopback prints :func:`bind_warning`.
        http_port: the console page's port (0: any free port); Meshcat listens on ``http_port + 1`` (0: the
            first free port from 7000).
    """

    def __init__(self, console: OperatorConsole, params: RobotParams, host: str = "127.0.0.1",
                 http_port: int = 7080):
        warning = bind_warning(host)
        if warning:
            print(warning, file=sys.stderr)
        self.console = console
        meshcat_port = http_port + 1 if http_port else None
        try:
            self.meshcat = Meshcat(MeshcatParams(host=host, port=meshcat_port))
        except RuntimeError as e:
            raise ValueError(
                f"Meshcat cannot listen on {host}:{meshcat_port or '7000..7099'} ({e}): is another console "
                "running? Choose another --http-port (Meshcat takes the next port)"
            ) from e
        self.scene = ConsoleScene(self.meshcat, params)
        self.buttons = ConsoleButtons(self.meshcat, console.spacing_m, console.alpha)
        self._state = _State()
        page = PAGE.replace("__MESHCAT_PORT__", str(self.meshcat.port()))
        try:
            self.httpd = ThreadingHTTPServer((host, http_port), _handler(page, self._state))
        except OSError as e:
            raise ValueError(f"the console page cannot listen on {host}:{http_port}: {e}; choose another "
                             "--http-port or --host") from e
        self.httpd.daemon_threads = True
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()
        self.stop_event = threading.Event()
        self._next_draw = 0.0
        self.sync()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def sync(self, force: bool = True) -> None:
        """Clicks and sliders into the console and its enabled buttons into the panel, every call; the
        scene and the page's state at most every ``DRAW_PERIOD_S`` of wall-clock time unless ``force``."""
        c = self.console
        for name in self.buttons.clicks():
            c.press(name)
        spacing, alpha = self.buttons.sliders()
        c.select(spacing_m=spacing, alpha=alpha)
        self.buttons.show(c.enabled())
        now = time.monotonic()
        if not force and now < self._next_draw:
            return
        self._next_draw = now + DRAW_PERIOD_S
        shown = c.uploaded.spacing_m if c.uploaded is not None else c.spacing_m
        self.scene.set_bars(float(shown))
        t = c.telemetry
        self.scene.draw("robot", None if t is None else t.q)
        self.scene.draw("ghost", c.desired_configuration() if c.link_ok else None)
        view = c.view()
        view["meshcat_port"] = self.meshcat.port()
        self._state.json = json.dumps(view)

    def run(self, advance, max_wall_s: float | None = None) -> None:
        """Until :attr:`stop_event` (or ``max_wall_s``): ``advance()`` the robot, tick the console, sync."""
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
        self.httpd.shutdown()
        self.httpd.server_close()


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>brach-drake operator console</title>
<style>
body{margin:0;font:13px system-ui,sans-serif;display:flex;height:100vh;background:#f4f4f4}
#view{flex:1 1 60%;border:0;height:100vh}
#side{flex:0 0 430px;overflow:auto;padding:8px 10px;box-sizing:border-box}
#banner{display:none;background:#c62828;color:#fff;padding:8px;font-weight:bold;margin-bottom:6px}
#banner.on{display:block}
table{border-collapse:collapse}td{padding:1px 6px 1px 0;vertical-align:top}
canvas{background:#fff;border:1px solid #ccc;margin-top:4px}
#log{font:11px monospace;white-space:pre-wrap;background:#fff;border:1px solid #ccc;padding:4px;
max-height:230px;overflow:auto}
.ok{color:#1b5e20;font-weight:bold}.bad{color:#c62828;font-weight:bold}
</style></head><body>
<iframe id="view" title="Meshcat"></iframe>
<div id="side">
<div id="banner"></div>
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
const MESHCAT = location.protocol + "//" + location.hostname + ":__MESHCAT_PORT__/";
document.getElementById("view").src = MESHCAT;
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c"];
function set(id, text, cls) { const e = document.getElementById(id); e.textContent = text;
  e.className = cls || ""; }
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
    const s = await (await fetch("state.json", {cache: "no-store"})).json();
    const b = document.getElementById("banner");
    b.textContent = s.banner || ""; b.className = s.banner ? "on" : "";
    set("link", s.link + (s.link_message ? " (" + s.link_message + ")" : ""), s.link == "up" ? "ok" : "bad");
    set("mode", s.mode || "-", s.mode == "FAULT" ? "bad" : "");
    set("faults", s.faults.length ? s.faults.join(", ") : "none", s.faults.length ? "bad" : "");
    set("grippers", s.grippers.length ? "left " + s.grippers[0] + ", right " + s.grippers[1] : "-");
    set("motors", s.motors_on === null ? "-" : (s.motors_on ? "on" : "off"));
    set("selected", s.selected.spacing_m.toFixed(2) + " m, " + s.selected.controller +
        " (alpha " + s.selected.alpha.toFixed(1) + ")" + (s.planning ? ", planning..." : ""));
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
