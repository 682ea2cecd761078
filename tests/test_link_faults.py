"""Faults of the host side of the robot link: a firmware that stops answering, a serial port that vanishes.
Every blocking read has a time limit and ends in a ProtocolError that names the firmware or the port."""

from __future__ import annotations

import struct
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import serial
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import ACT_FMT, ACT_MAGIC, SENSOR_FMT, SilFirmware, build_sil_firmware
from brach_drake.hardware.interface import Connect, HardwareInterface, Upload
from brach_drake.hardware.link import SerialLink
from brach_drake.hardware.session import HardwareSession
from brach_drake.params import PAPER_ROBOT

# A stand-in for the SIL firmware: answers `answered` ticks correctly, then reads on but never answers
# (the firmware stuck inside its step, as the estimator's wrap_pi loop used to be).
STAND_IN = """
import os, struct, sys, time
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
sensor, act = int(args["--sensor-fd"]), int(args["--actuator-fd"])
answered = int(os.environ.get("STAND_IN_ANSWERS", "0"))
k = 0
while True:
    pkt = os.read(sensor, {size})
    if not pkt:
        break
    tick = struct.unpack_from("<I", pkt, 4)[0]
    if k < answered:
        os.write(act, struct.pack("{act_fmt}", {magic}, tick, 0, 0.0, 0.0, 1, 1, 0, 0))
    else:
        time.sleep(3600)
    k += 1
"""


def _call_with_limit(fn, limit_s: float):
    """Run fn() in a thread; fail (instead of hanging the suite) if it has not returned within limit_s."""
    out: dict = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed back to the test
            out["error"] = e

    th = threading.Thread(target=target, daemon=True)
    t0 = time.monotonic()
    th.start()
    th.join(limit_s)
    assert not th.is_alive(), f"call still blocked after {limit_s} s"
    return out, time.monotonic() - t0


@pytest.fixture
def stand_in(tmp_path):
    path = tmp_path / "stuck_firmware.py"
    path.write_text(
        f"#!{sys.executable}\n"
        + STAND_IN.format(size=struct.calcsize(SENSOR_FMT), act_fmt=ACT_FMT, magic=ACT_MAGIC)
    )
    path.chmod(0o755)
    return path


def test_a_firmware_that_stops_answering_raises_a_timeout_naming_it(stand_in, monkeypatch):
    monkeypatch.setenv("STAND_IN_ANSWERS", "3")
    sil = SilFirmware(stand_in, step_timeout_s=60.0)  # the interpreter may start slowly on a loaded machine
    try:
        for _ in range(3):  # the stand-in answers these
            tau, grip, enable = sil.step(np.zeros(9))
            assert not enable and list(grip) == [1.0, 1.0]
        sil.step_timeout_s = 0.5
        out, took = _call_with_limit(lambda: sil.step(np.zeros(9)), 10.0)
        err = out.get("error")
        assert isinstance(err, p.LinkTimeoutError), out
        assert "stuck_firmware.py" in str(err) and "did not answer tick 3 within 0.5 s" in str(err)
        assert 0.4 < took < 10.0
        assert sil.process.poll() is not None, "the stuck process is stopped"
    finally:
        sil.close()


def test_step_timeout_must_be_positive(stand_in):
    with pytest.raises(ValueError, match="step_timeout_s"):
        SilFirmware(stand_in, step_timeout_s=0.0)


def test_the_real_firmware_answers_a_huge_gyro_sample_at_once_and_faults():
    """End to end: the SIL firmware returns from every tick of a 1.4e11 rad/s gyro reading and holds."""
    sil = SilFirmware(build_sil_firmware(), step_timeout_s=10.0)
    try:
        rest = np.array([np.pi, np.pi - 2.0, 0.0, 0.0, 0.0, 0.0, 9.81, 30.0, 30.0])
        for _ in range(5):
            sil.step(rest)
        glitch = rest.copy()
        glitch[4] = 1.4e11
        for _ in range(50):
            tau, grip, _enable = sil.step(glitch)
            assert np.isfinite(tau).all() and list(grip) == [1.0, 1.0]
        for _ in range(20):
            sil.step(rest)
        frames = p.feed(p.DecoderState(), sil.link.read_available())[1].frames
        tele = [f.message for f in frames if isinstance(f.message, p.Telemetry)]
        assert tele and p.Fault.SENSOR in tele[-1].faults and tele[-1].mode == p.Mode.FAULT
        events = [f.message for f in frames if isinstance(f.message, p.Event)]
        assert any(e.code == p.Fault.SENSOR and e.value == 5.0 for e in events)  # reading 4 (gyro) + 1
    finally:
        sil.close()


class VanishingPort:
    """A pyserial-like port that works for `good_reads` reads, then fails as an unplugged adapter does."""

    def __init__(self, good_reads: int = 0, fail_writes: bool = False):
        self.good_reads = good_reads
        self.fail_writes = fail_writes
        self.timeout = 0
        self.written = bytearray()

    @property
    def in_waiting(self) -> int:
        if self.good_reads <= 0:
            raise serial.SerialException("ClearCommError failed (OSError(5, 'Input/output error'))")
        self.good_reads -= 1
        return 0

    def read(self, n: int) -> bytes:
        raise serial.SerialException("device reports readiness to read but returned no data")

    def write(self, data: bytes) -> int:
        if self.fail_writes:
            raise serial.SerialException("write failed: [Errno 5] Input/output error")
        self.written += data
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_serial_exception_on_read_is_a_link_lost_error_naming_the_port():
    link = SerialLink("/dev/rfcomm7", serial_port=VanishingPort())
    with pytest.raises(p.LinkLostError, match=r"'/dev/rfcomm7' lost while reading") as e:
        link.read_available()
    assert isinstance(e.value, p.ProtocolError) and isinstance(e.value.__cause__, serial.SerialException)


def test_a_serial_exception_on_write_is_a_link_lost_error_naming_the_port():
    link = SerialLink("/dev/rfcomm7", serial_port=VanishingPort(fail_writes=True))
    with pytest.raises(p.LinkLostError, match=r"'/dev/rfcomm7' lost while writing 4 bytes"):
        link.write(b"\x01\x02\x03\x00")
    assert link.tx_total == 0


def test_a_port_lost_mid_session_surfaces_from_the_simulator_as_link_lost():
    """Through HardwareInterface inside a running Simulator: the session call raises LinkLostError."""
    link = SerialLink("/dev/rfcomm7", serial_port=VanishingPort(good_reads=10))
    b = DiagramBuilder()
    hw = b.AddSystem(HardwareInterface(link))
    sim = Simulator(b.Build())
    sim.Initialize()
    session = HardwareSession(sim, hw, max_wait_s=1.0)
    with pytest.raises(p.LinkLostError, match="/dev/rfcomm7"):
        session.connect()
    assert link._ser.written.startswith(p.encode_frame(p.Hello(), 1))  # HELLO went out before the loss


def test_the_mcu_refuses_a_plan_for_another_robot_and_uses_the_hello_robot():
    """Protocol 2: HELLO names the robot, TRAJ_BEGIN the plan's robot; a plan for 0.36 m arms is refused on
    the paper robot, the same points tagged with the session's robot are accepted."""
    long_arms = replace(PAPER_ROBOT, arm_length_m=0.36)
    with SilFirmware(build_sil_firmware()) as sil:
        b = DiagramBuilder()
        hw = b.AddSystem(HardwareInterface(sil.link))
        sim = Simulator(b.Build())
        sim.Initialize()
        session = HardwareSession(sim, hw, max_wait_s=2.0)

        def tick_firmware(_s):  # no plant: the firmware runs at rest, in lockstep with the interface
            for _ in range(5):
                sil.step([np.pi, np.pi - 2.0, 0.0, 0.0, 0.0, 0.0, 9.81, 30.0, 30.0])

        session.on_step = tick_firmware
        with pytest.raises(p.NackError, match="RANGE.*robot value gravity_mps2"):  # g on the Moon
            session.request(Connect(robot=p.PAPER_MODEL[:6] + (1.62,)))
        session.connect(params=PAPER_ROBOT)
        t = np.linspace(0.0, 0.5, 11)
        plan = {"t": t, "q_d": np.zeros((11, 3)), "v_d": np.zeros((11, 3)), "params": long_arms}
        with pytest.raises(p.NackError, match="ROBOT_MISMATCH.*detail = 0; robot value arm_length_m"):
            session.upload(plan)  # tagged with the plan's own params
        session.request(Upload(session.points, robot=p.robot_model(PAPER_ROBOT)))
        session.run_for(0.05)
        assert session.status.telemetry.flags & p.TelemetryFlag.TRAJ_VALID


def test_session_buttons_refuse_out_of_range_values_before_sending():
    """A careless value never reaches the link: CommandError (a ValueError) names the field and the range."""
    link = SerialLink("/dev/rfcomm7", serial_port=VanishingPort(good_reads=10**6))
    b = DiagramBuilder()
    hw = b.AddSystem(HardwareInterface(link))
    sim = Simulator(b.Build())
    sim.Initialize()
    session = HardwareSession(sim, hw, max_wait_s=0.5)
    for call, field in (
        (lambda: session.start_swing(alpha=1.5), "alpha"),
        (lambda: session.start_swing(catch_lead_s=0.6), "catch_lead_s"),
        (lambda: session.move_to_initial(duration_s=20.0), "duration_s"),
        (lambda: session.connect(link_timeout_ms=20), "link_timeout_ms"),
        (lambda: session.gripper(hand=2, close=True), "hand"),
    ):
        with pytest.raises(p.CommandError, match=field):
            call()
    assert link._ser.written == b"" and session.time == 0.0
