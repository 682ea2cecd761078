"""The operator console in a real browser: Debian's chromium, headless, driven by Playwright, against
``diagrams/console.py --sil`` (the host-built firmware and the Drake plant behind it).

The test clicks Connect, Upload trajectory, Move to initial and Start swing in Meshcat's panel, waits for the
session log to report the catch, checks from screenshots that the robot is drawn (its arm colours appear
only once telemetry arrives), then starts a second swing and stops it mid-swing: the catch completes and the
MCU ends in IDLE with the motors off. A second tab sees the same state. ``make test`` installs chromium
(``make browser``); without it the test is skipped outside CI and fails in CI.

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
START_THEN_STOP = """() => {
  const find = t => [...document.querySelectorAll(".property-name")].find(e => e.textContent === t);
  find("Start swing").click();
  find("Stop").click();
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


def test_console_in_a_browser_swings_catches_and_stops(console):
    with playwright.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            tempfile.mkdtemp(prefix="bd-chromium-"), executable_path=str(CHROMIUM), headless=True,
            args=FLAGS, viewport=VIEWPORT,
        )
        try:
            page = ctx.new_page()
            page.goto(console.url)
            panel = page.frame_locator("#view")
            panel.get_by_text("Open Controls").click(timeout=30_000)
            panel.get_by_text("Stop", exact=True).wait_for(timeout=10_000)
            assert panel.get_by_text("Start swing", exact=True).count() == 0  # not before a session
            before = robot_pixels(page.screenshot())
            assert before == {"blue": 0, "orange": 0}, before  # no telemetry: no robot
            page.locator("#banner.on", has_text="LINK DOWN").wait_for(timeout=5_000)

            def click(label):
                panel.get_by_text(label, exact=True).click(timeout=20_000)

            click("Connect")
            page.locator("#link.ok").wait_for(timeout=10_000)
            page.locator("#mode", has_text="IDLE").wait_for(timeout=5_000)
            assert not page.locator("#banner").is_visible()
            drawn = robot_pixels(page.screenshot())
            assert drawn["blue"] > 400 and drawn["orange"] > 400, drawn  # the robot, from telemetry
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
            # Start swing and, at once, Stop: a click each on Meshcat's buttons, in one script, so Stop lands
            # inside the 0.62 s swing on a loaded machine too (the console acts on a Stop after any button
            # clicked with it: START is sent, then STOP)
            panel.get_by_text("Start swing", exact=True).wait_for(timeout=10_000)
            frame = page.locator("#view").element_handle().content_frame()
            assert frame.evaluate(START_THEN_STOP) == "ok"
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
            other.goto(console.url)
            other.locator("#mode", has_text="IDLE").wait_for(timeout=10_000)
            assert other.locator("#outcome").inner_text() == page.locator("#outcome").inner_text()
            assert other.locator("#enabled").inner_text() == page.locator("#enabled").inner_text()
        finally:
            ctx.close()
    assert console.close() == 0
    assert console.log()[-1]["event"] == "end"
    summary = json.loads(console.proc.stdout.read().strip().splitlines()[-1])
    assert summary["swings"] == 2 and summary["caught"] == 2 and summary["missed"] == 0, summary
    assert console.url.startswith(f"http://{HOST}:")
    stderr = console.proc.stderr.read()
    assert f"WARNING: the console listens on '{HOST}'" in stderr and "SSH tunnel" in stderr
    assert f"Meshcat listening for connections at http://{HOST}:" in stderr
