"""The operator console's logic against a scripted MCU (fast), its drawing, and one SIL session (the real
firmware and plant) without a browser. The browser itself: tests/test_console_browser.py."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from brach_drake.console import logic as lg
from brach_drake.console.logic import DriverUpdate, OperatorConsole, SessionLog
from brach_drake.console.view import link_frames
from brach_drake.console.web import bind_warning
from brach_drake.hardware import protocol as p
from brach_drake.hardware.interface import Result
from brach_drake.kinematics import hand_position, swing_configurations
from brach_drake.params import PAPER_ROBOT

P = PAPER_ROBOT
ALL_BUT_START = {lg.CONNECT, lg.UPLOAD, lg.MOVE, lg.STOP, *lg.GRIPPERS}


@dataclass
class LinePlan:
    """A swing whose joints move on a straight line from q0 to qT (the bar geometry of the paper's robot)."""

    spacing_m: float
    duration_s: float = 0.6

    def __post_init__(self):
        self.q0, self.qT = swing_configurations(P, self.spacing_m)
        self.t = np.linspace(0.0, self.duration_s, 61)
        s = self.t[:, None] / self.duration_s
        q = self.q0 + s * (self.qT - self.q0)
        v = np.repeat(((self.qT - self.q0) / self.duration_s)[None], len(self.t), axis=0)
        self.x = np.hstack([q, v])
        self.u = np.zeros((len(self.t) - 1, 2))

    @property
    def target_bar(self):
        return np.array([self.spacing_m, 0.0])


class ScriptedMcu:
    """The MCU's mode rules of embedded/PROTOCOL.md in a few lines, telemetry every 10 ms, replies after
    one poll. ``q_error`` is added to the joints the swing ends at (a miss when large)."""

    def __init__(self):
        self.is_open = False
        self.fail_open = False
        self.silent = False
        self.unsafe_grippers = False
        self.q_error = np.zeros(3)
        self.time_s = 0.0
        self.sent: list[str] = []
        self._serial = 0
        self._results: list[Result] = []
        self._frames: list[p.Telemetry] = []
        self._error = None
        self.mode = p.Mode.IDLE
        self.session = self.traj = False
        self.points = None
        self.q = np.zeros(3)
        self._t_mode = 0.0
        self._stop_after = False
        self._next_frame = 0.0

    # requests
    def open(self):
        if self.fail_open:
            raise p.LinkLostError("cannot open serial port '/dev/rfcomm0'")
        self.is_open = True

    def close(self):
        self.is_open = False

    def _reply(self, name, ok=True, error="", message=""):
        self._serial += 1
        self.sent.append(name)
        self._results.append(Result(self._serial, ok, error, message, self.time_s))
        return self._serial

    def _nack(self, name, why):
        return self._reply(name, False, "NackError", f"MCU refused {name}: {why}")

    def connect(self):
        self.session = True
        return self._reply("HELLO")

    def upload(self, points, plan):
        if self.mode in (p.Mode.HOMING, p.Mode.SWING):
            return self._nack("TRAJ_BEGIN", "BAD_MODE")
        self.points, self.traj = points, True
        return self._reply("TRAJ")

    def move_to_initial(self, duration_s, swing_hand):
        if self.mode not in (p.Mode.IDLE, p.Mode.READY, p.Mode.HOLD) or not self.traj:
            return self._nack("MOVE_TO_INITIAL", "BAD_MODE")
        self.mode, self._t_mode, self._homing_s = p.Mode.HOMING, self.time_s, duration_s
        return self._reply("MOVE_TO_INITIAL")

    def start_swing(self, alpha):
        if self.mode != p.Mode.READY:
            return self._nack("START_SWING", "BAD_MODE")
        self.mode, self._t_mode = p.Mode.SWING, self.time_s
        return self._reply("START_SWING")

    def stop(self):
        if self.mode == p.Mode.SWING:
            self._stop_after = True
        else:
            self.mode = p.Mode.IDLE
        return self._reply("STOP")

    def gripper(self, hand, close):
        if not close and (self.unsafe_grippers or self.mode not in (p.Mode.IDLE, p.Mode.READY, p.Mode.HOLD)):
            return self._nack("GRIPPER", "UNSAFE")
        return self._reply("GRIPPER")

    def clear_fault(self):
        self.mode = p.Mode.IDLE
        return self._reply("CLEAR_FAULT")

    def lose_port(self):
        self._error = "LinkLostError: serial link to the MCU on '/dev/rfcomm0' lost while reading"
        self.is_open = False

    # time
    def advance(self, dt_s=0.01):
        self.time_s += dt_s
        pts = self.points
        if self.mode == p.Mode.HOMING and self.time_s - self._t_mode >= self._homing_s - 1e-9:
            self.mode = p.Mode.READY
            self.q = pts[0, 1:4].astype(float)
        swing_t = 0.0
        if self.mode == p.Mode.SWING:
            swing_t = self.time_s - self._t_mode
            T = float(pts[-1, 0])
            if swing_t >= T - 1e-9:
                self.q = pts[-1, 1:4] + self.q_error
                self.mode = p.Mode.IDLE if self._stop_after else p.Mode.HOLD
                self._stop_after = False
            else:
                self.q = np.array([np.interp(swing_t, pts[:, 0], pts[:, 1 + j]) for j in range(3)])
        if self.time_s >= self._next_frame - 1e-9 and not self.silent:
            self._next_frame = self.time_s + 0.01
            motors = self.mode != p.Mode.IDLE
            flags = (1 if self.session else 0) | (2 if self.traj else 0) | (8 if motors else 0)
            self._frames.append(
                p.Telemetry(int(1000 * self.time_s), *self.q, 0, 0, 0, 0, 0, mode=int(self.mode),
                            grippers=1 | 4, flags=flags, swing_time_s=swing_t)
            )

    def poll(self):
        if not self.is_open:
            err, self._error = self._error, None
            return DriverUpdate(self.time_s, error=err)
        up = DriverUpdate(self.time_s, tuple(self._frames), tuple(self._results))
        self._frames, self._results = [], []
        return up


@pytest.fixture
def rig(tmp_path):
    mcu = ScriptedMcu()
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(mcu, log, LinePlan, params=P, spacing_m=0.4, homing_s=0.2)
    yield mcu, console, tmp_path / "session.jsonl"
    log.close()


def run(mcu, console, seconds):
    for _ in range(int(round(seconds / 0.01))):
        mcu.advance(0.01)
        console.tick()


def lines(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def press_ok(mcu, console, button, settle_s=0.05):
    assert console.press(button), f"{button} refused: {lines(console.log.path)[-1]}"
    run(mcu, console, settle_s)


def ready(mcu, console):
    press_ok(mcu, console, lg.CONNECT)
    press_ok(mcu, console, lg.UPLOAD)
    press_ok(mcu, console, lg.MOVE, 0.3)
    assert console.mode == p.Mode.READY


def test_buttons_follow_the_session(rig):
    mcu, console, _ = rig
    assert console.enabled() == {lg.CONNECT, lg.STOP}
    press_ok(mcu, console, lg.CONNECT)
    assert console.enabled() == {lg.CONNECT, lg.UPLOAD, lg.STOP, *lg.GRIPPERS}  # no trajectory yet
    press_ok(mcu, console, lg.UPLOAD)
    assert console.enabled() == ALL_BUT_START
    press_ok(mcu, console, lg.MOVE, 0.02)
    assert console.mode == p.Mode.HOMING
    assert console.enabled() == {lg.STOP, *(b for b, (_, close) in lg.GRIPPERS.items() if close)}
    run(mcu, console, 0.3)
    assert console.enabled() == ALL_BUT_START | {lg.START}
    press_ok(mcu, console, lg.START, 0.05)
    assert console.mode == p.Mode.SWING and console.enabled() == {lg.STOP}
    run(mcu, console, 0.7)
    assert console.mode == p.Mode.HOLD and lg.START not in console.enabled() and lg.MOVE in console.enabled()


def test_catch_and_miss_are_judged_from_the_joint_angles(rig):
    mcu, console, path = rig
    ready(mcu, console)
    press_ok(mcu, console, lg.START, 0.8)
    swing = [e for e in lines(path) if e["event"] == "swing"]
    assert len(swing) == 1 and swing[0]["caught"] is True and swing[0]["hand_error_m"] < 1e-4
    assert swing[0]["controller"] == "pid" and swing[0]["spacing_m"] == 0.4
    # the same swing ending 0.1 rad off in q1: the hand is 2 L sin(0.05) ~ 31 mm from the bar, beyond 20 mm
    mcu.q_error = np.array([0.1, 0.0, 0.0])
    console.select(alpha=0.5)
    press_ok(mcu, console, lg.MOVE, 0.3)
    press_ok(mcu, console, lg.START, 0.8)
    swing = [e for e in lines(path) if e["event"] == "swing"]
    qT = LinePlan(0.4).qT + mcu.q_error
    expected = np.linalg.norm(hand_position(P, qT) - [0.4, 0.0])
    assert swing[1]["caught"] is False and swing[1]["hand_error_m"] == pytest.approx(expected, abs=1e-4)
    assert swing[1]["controller"] == "pid_iol" and swing[1]["alpha"] == 0.5
    plot = console.view()["swing"]
    assert len(plot["t"]) > 50 and np.allclose(np.array(plot["q_d"])[0], LinePlan(0.4).q0, atol=1e-4)


def test_a_second_start_is_refused_while_a_swing_runs(rig):
    mcu, console, path = rig
    ready(mcu, console)
    assert console.press(lg.START)
    assert not console.press(lg.START)  # a second tab's click, before the first start is acknowledged
    run(mcu, console, 0.1)
    assert not console.press(lg.START)  # and during the swing
    refused = [e for e in lines(path) if e["event"] == "refused"]
    assert [e["reason"] for e in refused] == ["a swing is already running"] * 2
    assert mcu.sent.count("START_SWING") == 1


def test_stop_always_works(rig):
    mcu, console, path = rig
    ready(mcu, console)
    press_ok(mcu, console, lg.START, 0.2)
    assert console.mode == p.Mode.SWING
    press_ok(mcu, console, lg.STOP, 0.6)  # mid-swing: the catch completes, then IDLE
    assert console.mode == p.Mode.IDLE and not console.telemetry.flags & p.TelemetryFlag.MOTORS
    assert [e["caught"] for e in lines(path) if e["event"] == "swing"] == [True]
    mcu.lose_port()
    run(mcu, console, 0.02)
    assert console.enabled() == {lg.CONNECT, lg.STOP}
    down = [e for e in lines(path) if e["event"] == "link"]
    assert len(down) == 1 and down[0]["message"].startswith("LinkLostError")
    assert "LINK DOWN" in console.banner()
    assert not console.press(lg.STOP)  # nothing to send it on: logged, the MCU's own timeout stops it
    last = lines(path)[-1]
    assert last["button"] == lg.STOP and last["reply"] == "NO_LINK" and "link timeout" in last["message"]


def test_a_silent_link_disables_all_but_connect_and_stop_until_reconnect(rig):
    mcu, console, path = rig
    ready(mcu, console)
    mcu.silent = True
    run(mcu, console, 0.45)
    assert console.link_ok and console.banner() is None
    run(mcu, console, 0.1)
    assert not console.link_ok and console.enabled() == {lg.CONNECT, lg.STOP}
    assert console.banner().startswith("LINK DOWN") and console.view()["link"] == "down"
    assert not console.press(lg.START)
    assert [e for e in lines(path) if e["event"] == "refused"][-1]["reason"].startswith("link down")
    mcu.silent = False
    run(mcu, console, 0.1)
    assert console.enabled() == {lg.CONNECT, lg.STOP}  # telemetry again, but no session until Connect
    press_ok(mcu, console, lg.CONNECT)
    assert lg.START in console.enabled() and console.banner() is None
    links = [e for e in lines(path) if e["event"] == "link"]
    assert links[0]["state"] == "down" and "no telemetry" in links[0]["message"]


def test_a_port_that_cannot_open_is_reported_not_raised(rig):
    mcu, console, path = rig
    mcu.fail_open = True
    assert not console.press(lg.CONNECT)
    last = lines(path)[-1]
    assert last["ok"] is False and last["reply"] == "LinkLostError" and "/dev/rfcomm0" in last["message"]
    assert console.banner().startswith("LINK DOWN")
    mcu.fail_open = False
    press_ok(mcu, console, lg.CONNECT)
    assert console.link_ok


def test_nacks_and_plan_changes_are_logged(rig):
    mcu, console, path = rig
    ready(mcu, console)
    console.select(spacing_m=0.35)
    assert lg.START not in console.enabled()  # the MCU holds the 0.4 m swing
    press_ok(mcu, console, lg.UPLOAD)
    press_ok(mcu, console, lg.MOVE, 0.3)
    assert lg.START in console.enabled() and console.uploaded.spacing_m == 0.35
    mcu.unsafe_grippers = True  # as when the other hand does not hold a bar
    press_ok(mcu, console, "Open right gripper")
    events = lines(path)
    assert any(e["event"] == "select" and e.get("spacing_m") == 0.35 for e in events)
    nack = [e for e in events if e["event"] == "result" and e["button"] == "Open right gripper"][-1]
    assert nack["ok"] is False and nack["reply"] == "NACK" and "UNSAFE" in nack["message"]
    assert all(set(e) >= {"wall_time", "time_s", "event"} for e in events)
    with pytest.raises(ValueError, match="unknown button 'Go'"):
        console.press("Go")


def test_ghost_is_the_desired_configuration(rig):
    mcu, console, _ = rig
    assert console.desired_configuration() is None
    ready(mcu, console)
    plan = LinePlan(0.4)
    assert np.allclose(console.desired_configuration(), plan.q0, atol=1e-6)
    press_ok(mcu, console, lg.START, 0.3)
    s = console.telemetry.swing_time_s
    want = plan.q0 + s / plan.duration_s * (plan.qT - plan.q0)
    assert np.allclose(console.desired_configuration(), want, atol=1e-5)


def test_drawn_links_end_at_the_kinematics_hand():
    q = np.array([0.3, -0.4, 2.0])
    c, phi, length = link_frames(P, q)["arm2"]
    end = c + 0.5 * length * np.array([np.sin(phi), -np.cos(phi)])
    assert np.allclose(end, hand_position(P, q))
    c1, phi1, l1 = link_frames(P, q)["arm1"]
    assert np.allclose(c1 - 0.5 * l1 * np.array([np.sin(phi1), -np.cos(phi1)]), 0.0)  # the holding bar


def test_binding_beyond_loopback_warns():
    assert bind_warning("127.0.0.1") is None
    assert "anyone who reaches" in bind_warning("0.0.0.0") and "SSH tunnel" in bind_warning("0.0.0.0")


def test_script_rejects_bad_flags(capsys):
    # diagrams/console.py is this command (tests/test_cli.py reads every wrapper's syntax tree)
    from brach_drake.commands import console as script

    cases = ((["--sil", "--spacing", "0.9"], "--spacing"), (["--sil", "--port", "/dev/x"], "--port"),
             (["--sil", "--http-port", "70000"], "--http-port"))
    for argv, flag in cases:
        with pytest.raises(SystemExit) as e:
            script.main(argv)
        assert e.value.code == 2 and f"argument {flag}" in capsys.readouterr().err


def test_sil_session_catches_and_survives_a_dropped_link(tmp_path):
    """The real firmware (host build) and the Drake plant behind the console: a caught swing judged alike
    from telemetry and from the plant, then a Bluetooth-like drop: banner, MCU in FAULT, reconnect."""
    import time

    from brach_drake.console.driver import SilDriver
    from brach_drake.planning import plan_swing

    plan = plan_swing(P, 0.4, torque_limit_nm=1.2)
    driver = SilDriver(P, q0=plan.x[0, :3], realtime_rate=0.0)
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(driver, log, lambda s: plan, params=P, known_plans={0.4: plan})

    def until(cond, limit_s):
        end, wall_end = console.time_s + limit_s, time.monotonic() + 60.0
        while not cond():
            assert console.time_s < end and time.monotonic() < wall_end, (
                f"not within {limit_s} s: {console.link_message}; {lines(log.path)[-3:]}"
            )
            driver.advance()
            console.tick()

    try:
        for button, cond, limit in (
            (lg.CONNECT, lambda: console.link_ok and console.mode is not None, 1.0),
            (lg.UPLOAD, lambda: console.uploaded is not None and lg.MOVE in console.enabled(), 4.0),
            (lg.MOVE, lambda: console.mode == p.Mode.READY, 2.0),
            (lg.START, lambda: console.swing is not None and console.swing.outcome is not None, 2.0),
        ):
            assert console.press(button), lines(log.path)[-1]
            until(cond, limit)
        out = console.swing.outcome
        assert out["caught"] and out["sil_plant_caught"] and out["mode_after"] == "HOLD"
        # the firmware's estimate of q1 and the plant agree on where the hand is, to a few mm
        assert abs(out["hand_error_m"] - out["sil_plant_hand_error_m"]) < 0.005
        assert len(console.swing.t) > 55  # telemetry at 100 Hz through the 0.62 s swing

        driver.drop_link()
        until(lambda: not console.link_ok, 1.0)
        assert console.banner().startswith("LINK DOWN") and console.enabled() == {lg.CONNECT, lg.STOP}
        driver.advance(0.5)  # past the MCU's 500 ms link timeout
        driver.drop_link(False)
        assert console.press(lg.CONNECT)
        until(lambda: console.link_ok, 1.0)
        until(lambda: console.mode == p.Mode.FAULT, 0.1)
        assert "LINK_LOST" in console.view()["faults"] and console.telemetry.gripper_states == (
            p.GripperState.CLOSED, p.GripperState.CLOSED)
        assert lg.CLEAR_FAULT in console.enabled() and console.press(lg.CLEAR_FAULT)
        until(lambda: console.mode == p.Mode.IDLE, 1.0)
        events = lines(log.path)
        assert [e["to"] for e in events if e["event"] == "mode"][-2:] == ["FAULT", "IDLE"]
        assert [e["state"] for e in events if e["event"] == "link"] == ["down"]

        # the firmware process dies: the driver closes, the console says why; Connect starts a new one
        driver.sil.process.kill()
        until(lambda: not driver.is_open and not console.session_open, 0.5)
        # the pty closes with the process (LinkLostError) or the tick goes unanswered (LinkTimeoutError)
        assert console.link_message.startswith(("LinkLostError", "LinkTimeoutError")), console.link_message
        assert console.enabled() == {lg.CONNECT, lg.STOP}
        t_dead = console.time_s
        assert console.press(lg.CONNECT)
        until(lambda: console.link_ok and console.telemetry.time_ms < 1000, 1.0)  # a fresh MCU
        assert console.mode == p.Mode.IDLE and console.time_s >= t_dead  # the log's clock goes on
        times = [e["time_s"] for e in lines(log.path)]
        assert times == sorted(times)
    finally:
        driver.close()
        log.close()
    assert driver.sil is None


def test_meshcat_is_the_view_only():
    """The scene registers no button and no slider: nothing reaching Meshcat's websocket acts on the robot."""
    from pydrake.geometry import Meshcat, MeshcatParams

    from brach_drake.console.view import ConsoleScene

    meshcat = Meshcat(MeshcatParams(host="127.0.0.1"))
    scene = ConsoleScene(meshcat, P)
    scene.set_bars(0.4)
    scene.draw("robot", np.zeros(3))
    assert meshcat.GetButtonNames() == [] and meshcat.GetSliderNames() == []
    meshcat.AddButton("probe")  # the check can fail
    assert meshcat.GetButtonNames() == ["probe"]


def test_serial_driver_reports_a_missing_port(tmp_path):
    from brach_drake.console.driver import SerialDriver

    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(SerialDriver("/dev/bd-no-such-port"), log, LinePlan, params=P)
    assert not console.press(lg.CONNECT)
    last = lines(log.path)[-1]
    assert last["ok"] is False and "/dev/bd-no-such-port" in last["message"]
    assert console.enabled() == {lg.CONNECT, lg.STOP} and "LINK DOWN" in console.banner()
    log.close()


def test_console_app_serves_its_page_and_closes_cleanly(tmp_path):
    """ConsoleApp: the page and its state over HTTP, the loop, a clean close; a second console on the same
    port is a clear error."""
    import urllib.request

    from brach_drake.console.app import ConsoleApp

    plan = LinePlan(0.4)
    app = ConsoleApp.sil(tmp_path, plan=plan, http_port=0)
    try:
        app.run(max_wall_s=0.3)
        page = urllib.request.urlopen(app.url, timeout=5).read().decode()
        assert "meshcat/index.html" in page and "session log" in page
        assert all(json.dumps(b) in page for b in lg.BUTTONS)  # every control is on the console's page
        state = json.loads(urllib.request.urlopen(app.url.replace("/?", "/state.json?"), timeout=5).read())
        assert state["link"] == "down" and state["enabled"] == [lg.STOP, lg.CONNECT]
        assert state["banner"].startswith("LINK DOWN") and state["selected"]["controller"] == "pid"
        port = app.server.port
        with pytest.raises(ValueError, match="cannot listen"):
            ConsoleApp.sil(tmp_path / "second", plan=plan, http_port=port)
    finally:
        app.close()
    assert app.driver.sil is None
    assert [e["event"] for e in lines(tmp_path / "session.jsonl")] == ["start", "end"]


def test_serial_driver_times_out_on_a_port_that_never_answers(tmp_path):
    """A port that only echoes the host's bytes (pyserial's loop://): the HELLO gets no reply, the interface
    retries 5 x 0.2 s at real time, the console logs TIMEOUT and keeps the link down."""
    import time

    import serial

    from brach_drake.console.driver import SerialDriver

    driver = SerialDriver("loop://", open_port=lambda: serial.serial_for_url("loop://", timeout=0))
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(driver, log, LinePlan, params=P)
    try:
        wall = time.monotonic()
        assert console.press(lg.CONNECT)
        while console.pending and time.monotonic() - wall < 5.0:
            driver.advance()
            console.tick()
        result = lines(log.path)[-1]
        assert result["reply"] == "TIMEOUT" and "HELLO" in result["message"], result
        assert 0.95 <= console.time_s <= 1.3 and time.monotonic() - wall >= 0.9  # 5 attempts, real time
        assert console.enabled() == {lg.CONNECT, lg.STOP}
        assert [e["message"] for e in lines(log.path) if e["event"] == "link"] == [
            "no reply from the MCU: " + result["message"]]
    finally:
        driver.close()
        log.close()


class ManualExecutor(lg.Executor):
    """Futures the test completes itself (a planner that takes its time)."""

    def __init__(self):
        self.jobs = []

    def submit(self, fn, *args):
        f = lg.Future()
        self.jobs.append((f, fn, args))
        return f

    def finish_all(self):
        for f, fn, args in self.jobs:
            try:
                f.set_result(fn(*args))
            except ValueError as e:
                f.set_exception(e)
        self.jobs.clear()


def test_plans_are_solved_at_upload_in_the_background(tmp_path):
    mcu = ScriptedMcu()
    log = SessionLog(tmp_path / "session.jsonl")
    ex = ManualExecutor()

    def planner(spacing):
        if spacing > 0.5:
            raise ValueError(f"the {spacing} m plan misses the bar")
        return LinePlan(spacing)

    console = OperatorConsole(mcu, log, planner, ex, params=P, known_plans={0.4: LinePlan(0.4)})
    assert ex.jobs == []  # the initial plan was known
    press_ok(mcu, console, lg.CONNECT)
    for s in (0.41, 0.42, 0.35):  # a dragged slider plans nothing
        console.select(spacing_m=s)
    assert ex.jobs == []
    assert console.press(lg.UPLOAD) and len(ex.jobs) == 1
    run(mcu, console, 0.5)  # the link stays alive while the plan is solved
    assert console.link_ok and console.view()["planning"] and lg.UPLOAD not in console.enabled()
    ex.finish_all()
    run(mcu, console, 0.05)
    assert console.uploaded.spacing_m == 0.35 and not console.view()["planning"]
    console.select(spacing_m=0.55)
    assert console.press(lg.UPLOAD)
    ex.finish_all()
    run(mcu, console, 0.05)
    failed = lines(log.path)[-1]
    assert failed["reply"] == "PLAN_FAILED" and "misses the bar" in failed["message"]
    assert console.uploaded.spacing_m == 0.35 and lg.UPLOAD in console.enabled()
    log.close()



def test_the_console_offers_the_controllers_the_firmware_runs(rig):
    from brach_drake.control.wiring import CONTROLLERS

    _, console, path = rig
    assert set(lg.MCU_CONTROLLERS) <= set(CONTROLLERS) and lg.MCU_CONTROLLERS[0] == "pid"
    assert console.controller == "pid"
    console.select(alpha=0.25)
    assert console.controller == "pid_iol" and console.alpha == 0.25
    assert lines(path)[-1] == {**lines(path)[-1], "event": "select", "alpha": 0.25, "controller": "pid_iol"}
    with pytest.raises(ValueError, match="0 <= alpha <= 1"):
        console.select(alpha=1.5)
