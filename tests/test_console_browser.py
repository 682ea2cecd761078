"""The operator console in a real browser: Debian's chromium, headless, driven by Playwright, against
``diagrams/console.py --sil`` (the host-built firmware and the Drake plant behind it).

The first test clicks Connect, Upload trajectory, Move to initial and Start swing on the console's own page,
waits for the session log to report the catch, checks from screenshots that the robot is drawn in the
Meshcat view behind the console's proxy (its arm colours appear only once telemetry arrives), then starts a
second swing and stops it mid-swing: the catch completes and the MCU ends in IDLE with the motors off. A
second tab sees the same state. The second test opens a page of another origin (a second local HTTP
server) in the same browser, which tries every button by fetch and over every websocket: nothing acts and
each attempt the console sees is logged as refused. ``make test`` installs chromium (``make browser``);
without it the tests are skipped outside CI and fail in CI.

BD_CONSOLE_SCREENSHOT=path saves the screenshot taken during the first swing, and BD_CONSOLE_RATE=r runs
the simulation at r times real time (docs/figures/console.png: BD_CONSOLE_RATE=0.2).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]  # headless chromium renders Meshcat's WebGL scene on the CPU (SwiftShader) with these
ROOT = Path(__file__).resolve().parents[1]
VIEWPORT = {"width": 1200, "height": 720}  # small: SwiftShader renders every pixel on the CPU
SIDE_PANEL_PX, MESHCAT_PANEL_PX = 430, 260
HOST = "127.0.0.2"  # another loopback address (nothing leaves the machine): also checks the --host warning

if not CHROMIUM.exists():
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} is missing: `make browser` installs it (apt-get install chromium)",
                    pytrace=False)
    pytest.skip(f"{CHROMIUM} is missing: `make browser` installs it", allow_module_level=True)
if os.environ.get("CI"):
    import playwright.sync_api as playwright  # in the test extra: missing in CI is an error, not a skip
else:
    playwright = pytest.importorskip("playwright.sync_api")
START_THEN_STOP = """async () => {
  await command({button: "Start swing"});
  await command({button: "Stop"});
  return "ok";
}"""


def robot_pixels(png: bytes) -> dict[str, int]:
    """Pixels of the live robot's blue holding arm and orange swing arm in the 3D view (left of Meshcat's
    control panel), from a page screenshot."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    view = img[:, : VIEWPORT["width"] - SIDE_PANEL_PX - MESHCAT_PANEL_PX]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    return {
        "blue": int(np.sum((b > 150) & (r < 80) & (g < 120))),
        "orange": int(np.sum((r > 170) & (g > 60) & (g < 160) & (b < 70))),
    }


class Console:
    """``diagrams/console.py --sil`` as a subprocess."""

    def __init__(self, out: Path):
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, str(ROOT / "diagrams" / "console.py"), "--sil", "--http-port", "0",
             "--host", HOST,
             "--out", str(out), "--max-seconds", "170", "--json",
             "--realtime-rate", os.environ.get("BD_CONSOLE_RATE", "2")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        self.url = None

        def read_url():
            for line in self.proc.stdout:
                if line.startswith("console: "):
                    self.url = line.split()[1]
                    return

        reader = threading.Thread(target=read_url, daemon=True)
        reader.start()
        reader.join(timeout=90)
        if self.url is None:
            self.close()
            raise AssertionError(f"the console did not start within 90 s: {self.proc.stderr.read()}")

    def log(self) -> list[dict]:
        path = self.out / "session.jsonl"
        return [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []

    def wait_log(self, pred, timeout_s: float, what: str) -> dict:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            hits = [e for e in self.log() if pred(e)]
            if hits:
                return hits[-1]
            time.sleep(0.1)
        raise AssertionError(f"no {what} in the session log within {timeout_s} s: {self.log()[-6:]}")

    def close(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


@pytest.fixture
def console(tmp_path):
    c = Console(tmp_path)
    yield c
    c.close()


def browser(pw):
    return pw.chromium.launch_persistent_context(
        tempfile.mkdtemp(prefix="bd-chromium-"), executable_path=str(CHROMIUM), headless=True,
        args=FLAGS, viewport=VIEWPORT,
    )


def button(page, label):
    return page.locator(f'#buttons button[data-button="{label}"]')


def set_slider(page, field, value):
    """Drag a slider of the page to ``value`` (as the operator's release does: input, then change)."""
    page.locator(f"#{field}").evaluate(
        "(e, v) => { e.value = v; e.dispatchEvent(new Event('input'));"
        " e.dispatchEvent(new Event('change')); }",
        str(value))


def test_console_in_a_browser_swings_catches_and_stops(console):
    with playwright.sync_playwright() as pw:
        ctx = browser(pw)
        try:
            page = ctx.new_page()
            page.goto(console.url)
            page.frame_locator("#view").get_by_text("Open Controls").wait_for(timeout=30_000)  # the view
            button(page, "Stop").wait_for(timeout=10_000)
            page.locator("#banner.on", has_text="LINK DOWN").wait_for(timeout=5_000)
            assert page.locator("#buttons button:visible").all_inner_texts() == ["Stop", "Connect"]
            before = robot_pixels(page.screenshot())
            assert before == {"blue": 0, "orange": 0}, before  # no telemetry: no robot

            def click(label):
                button(page, label).click(timeout=20_000)

            click("Connect")
            page.locator("#link.ok").wait_for(timeout=10_000)
            page.locator("#mode", has_text="IDLE").wait_for(timeout=5_000)
            assert not page.locator("#banner").is_visible()
            page.wait_for_timeout(500)  # the scene's next frame
            drawn = robot_pixels(page.screenshot())
            assert drawn["blue"] > 400 and drawn["orange"] > 400, drawn  # the robot, from telemetry
            # the sliders: a value is taken, one the page never offers is refused on the page and in the log
            set_slider(page, "spacing_m", 0.35)
            page.locator("#selected", has_text="0.35 m").wait_for(timeout=5_000)
            set_slider(page, "spacing_m", 0.4)
            page.locator("#selected", has_text="0.40 m").wait_for(timeout=5_000)
            page.evaluate("() => command({field: 'alpha', value: 5})")
            refusal = "alpha = 5: the page offers 0.0..1.0"
            page.locator("#message.bad", has_text=refusal).wait_for(timeout=5_000)
            assert console.wait_log(lambda e: e["event"] == "refused" and "alpha = 5" in e["reason"], 5,
                                    "refused alpha")
            click("Upload trajectory")
            console.wait_log(lambda e: e["event"] == "result" and e["button"] == "Upload trajectory",
                             15, "upload result")
            click("Move to initial")
            page.locator("#mode", has_text="READY").wait_for(timeout=10_000)
            click("Start swing")
            try:
                page.locator("#mode", has_text="SWING").wait_for(timeout=3_000)
                during = page.screenshot()
                if os.environ.get("BD_CONSOLE_SCREENSHOT"):
                    Path(os.environ["BD_CONSOLE_SCREENSHOT"]).write_bytes(during)
            except playwright.TimeoutError:
                pass  # the swing (0.62 s) can be over before the page's next poll
            swing = console.wait_log(lambda e: e["event"] == "swing", 15, "swing outcome")
            assert swing["caught"] is True and swing["sil_plant_caught"] is True, swing
            page.locator("#outcome", has_text="CAUGHT").wait_for(timeout=5_000)

            # a second swing, stopped mid-swing: the catch completes, then IDLE with the motors off
            click("Move to initial")
            page.locator("#mode", has_text="READY").wait_for(timeout=10_000)
            # Start swing and, as soon as the console has sent it, Stop: two commands of the page in one
            # script, so Stop lands inside the 0.62 s swing on a loaded machine too
            button(page, "Start swing").wait_for(timeout=10_000)
            assert page.evaluate(START_THEN_STOP) == "ok"
            stop = console.wait_log(lambda e: e["event"] == "result" and e["button"] == "Stop", 10,
                                    "Stop result")
            assert stop["ok"] is True
            page.locator("#mode", has_text="IDLE").wait_for(timeout=10_000)
            page.locator("#motors", has_text="off").wait_for(timeout=5_000)
            events = console.log()
            modes = [(e["time_s"], e["from"], e["to"]) for e in events if e["event"] == "mode"]
            started = [e for e in events if e["event"] == "result" and e["button"] == "Start swing"][-1]
            t_end = max(t for t, fr, _ in modes if fr == "SWING")
            # acknowledged after the start and before the swing's end (the telemetry's SWING -> IDLE)
            assert started["ok"] and started["time_s"] <= stop["time_s"] < t_end, (modes, started, stop)
            assert modes[-1][2] == "IDLE"
            second = [e for e in events if e["event"] == "swing"]
            assert len(second) == 2 and second[1]["caught"] is True and second[1]["mode_after"] == "IDLE"
            assert page.locator("#grippers").inner_text() == "left CLOSED, right CLOSED"

            # a second tab sees the same state, and the same buttons
            other = ctx.new_page()
            other.route("**/meshcat/index.html*", lambda route: route.abort())  # the state, not the scene
            other.goto(console.url)
            other.locator("#mode", has_text="IDLE").wait_for(timeout=10_000)
            assert other.locator("#outcome").inner_text() == page.locator("#outcome").inner_text()
            assert other.locator("#enabled").inner_text() == page.locator("#enabled").inner_text()
            # the page without the token (a bookmark of the bare address) shows why it cannot act
            bare = ctx.new_page()
            bare.route("**/meshcat/index.html*", lambda route: route.abort())
            bare.goto(console.url.split("?")[0])
            bare.locator("#banner.on", has_text="missing token").wait_for(timeout=10_000)
        finally:
            ctx.close()
    assert console.close() == 0
    assert console.log()[-1]["event"] == "end"
    summary = json.loads(console.proc.stdout.read().strip().splitlines()[-1])
    assert summary["swings"] == 2 and summary["caught"] == 2 and summary["missed"] == 0, summary
    assert console.url.startswith(f"http://{HOST}:") and "?token=" in console.url
    stderr = console.proc.stderr.read()
    assert f"WARNING: the console listens on '{HOST}'" in stderr and "SSH tunnel" in stderr
    assert "Meshcat listening for connections at http://127.0.0.1:" in stderr  # the view: loopback only


EVIL_PAGE = """<!doctype html><html><body><script>
const CONSOLE = "__CONSOLE__", VIEW_PORT = __VIEW_PORT__, BUTTONS = __BUTTONS__;
function str(s) { const b = new TextEncoder().encode(s); return [0xd9, b.length, ...b]; }
function press(name) {  // msgpack {"type": "button", "name": name}: Meshcat's own click message
  return new Uint8Array([0x82, ...str("type"), ...str("button"), ...str("name"), ...str(name)]); }
function socket(url, name) {
  return new Promise(done => {
    let ws;
    try { ws = new WebSocket(url); } catch (e) { done("throw"); return; }
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { ws.send(press(name)); setTimeout(() => { ws.close(); done("open"); }, 50); };
    ws.onerror = () => done("error");
  });
}
window.results = {};
(async () => {
  const r = window.results, host = CONSOLE.replace("http://", "ws://");
  for (const name of BUTTONS) {
    r["simple " + name] = await fetch(CONSOLE + "/command", {method: "POST", mode: "no-cors",
        headers: {"Content-Type": "text/plain"}, body: JSON.stringify({button: name})})
      .then(x => "type " + x.type, e => "error");
    r["preflight " + name] = await fetch(CONSOLE + "/command", {method: "POST",
        headers: {"Content-Type": "application/json", "X-Console-Token": "guess"},
        body: JSON.stringify({button: name})}).then(x => "status " + x.status, e => "error");
    r["ws view " + name] = await socket(host + "/meshcat/?token=guess", name);
    r["ws root " + name] = await socket(host + "/", name);
    r["ws meshcat " + name] = await socket("ws://127.0.0.1:" + VIEW_PORT + "/", name);
  }
  window.done = true;
})();
</script></body></html>"""


def serve_once(html: str):
    """A second local HTTP server (another origin: 127.0.0.1 on its own port) serving ``html``."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            body = html.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def test_a_page_of_another_origin_drives_nothing(console):
    from brach_drake.console.logic import BUTTONS

    base = console.url.split("/?")[0]
    with playwright.sync_playwright() as pw:
        ctx = browser(pw)
        try:
            page = ctx.new_page()
            page.route("**/meshcat/index.html*", lambda route: route.abort())  # no 3D view needed: faster
            page.goto(console.url)
            button(page, "Connect").click(timeout=20_000)
            page.locator("#mode", has_text="IDLE").wait_for(timeout=10_000)
            button(page, "Upload trajectory").wait_for(timeout=5_000)  # a session: the buttons act now
            state = json.loads(page.evaluate("async () => JSON.stringify(await (await fetch('state.json', "
                                             "{headers: {'X-Console-Token': TOKEN}})).json())"))
            assert state["mode"] == "IDLE" and state["view"]["port"], state
            n_before = len(console.log())

            evil = serve_once(EVIL_PAGE.replace("__CONSOLE__", base)
                              .replace("__VIEW_PORT__", str(state["view"]["port"]))
                              .replace("__BUTTONS__", json.dumps(list(BUTTONS))))
            try:
                attacker = ctx.new_page()
                evil_origin = f"http://127.0.0.1:{evil.server_address[1]}"
                attacker.goto(evil_origin + "/")
                attacker.wait_for_function("() => window.done === true", timeout=60_000)
                results = attacker.evaluate("() => window.results")
            finally:
                evil.shutdown()
            time.sleep(0.5)
            page.locator("#mode", has_text="IDLE").wait_for(timeout=5_000)
            after = console.log()[n_before:]
            # no command reached the console's logic (it logs a "press" even for a button it refuses)
            assert [e for e in after if e["event"] in ("press", "result", "mode", "select")] == [], after
            refused = [e for e in after if e["event"] == "refused"]
            assert all(e["origin"] == evil_origin and e["reason"].startswith("foreign Origin")
                       for e in refused)
            n = len(BUTTONS)
            # the console saw n no-cors POSTs, n preflights and 2 n websocket handshakes: each refused
            assert len(refused) == 4 * n, (len(refused), results)
            assert {e["button"] for e in refused if e["method"] == "POST"} == set(BUTTONS)
            assert sum(e["method"] == "OPTIONS" for e in refused) == n
            assert sum(e["source"] == "websocket" for e in refused) == 2 * n
            assert all(results[f"ws view {b}"] == "error" and results[f"ws root {b}"] == "error"
                       and results[f"preflight {b}"] == "error" for b in BUTTONS), results
            # Meshcat's own port took the well-formed clicks: it has no control, so none reached the robot
            assert {results[f"ws meshcat {b}"] for b in BUTTONS} == {"open"}, results
            # and the operator's page still drives it
            button(page, "Stop").click(timeout=10_000)
            stop = console.wait_log(lambda e: e["event"] == "result" and e["button"] == "Stop", 10, "Stop")
            assert stop["ok"] is True and stop["reply"] == "ACK"
        finally:
            ctx.close()
    assert console.close() == 0
