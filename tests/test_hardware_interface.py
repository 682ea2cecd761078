"""HardwareInterface, the session API and the software-in-the-loop bridge: the host-built firmware runs as
its own process, in lockstep with a Drake swing plant, and talks to HardwareInterface over a pty."""

from __future__ import annotations

import math
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import FirmwareBridge, SilFirmware, build_sil_firmware
from brach_drake.hardware.interface import Connect, HardwareInterface, Send, Upload
from brach_drake.hardware.session import HardwareSession, LivePlot, plan_to_points
from brach_drake.kinematics import hand_position, swing_configurations
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def firmware():
    return build_sil_firmware()


class Rig:
    """Plant + bridge + HardwareInterface in one diagram, the firmware process, and a session."""

    def __init__(self, firmware, sensor_status: int | None = None):
        self.sil = SilFirmware(firmware)
        b = DiagramBuilder()
        plant_d, self.plant, _ = build_swing_diagram(PAPER_ROBOT)
        pl = b.AddSystem(plant_d)
        self.bridge = b.AddSystem(FirmwareBridge(self.sil))
        self.hw = b.AddSystem(HardwareInterface(self.sil.link))
        b.Connect(pl.GetOutputPort("state"), self.bridge.GetInputPort("state"))
        b.Connect(self.bridge.GetOutputPort("torque"), pl.GetInputPort("u"))
        if sensor_status is not None:
            src = b.AddSystem(ConstantVectorSource([0.0]))
            b.Connect(src.get_output_port(), self.bridge.GetInputPort("sensor_status"))
            self.status_source = src
        self.diagram = b.Build()
        self.sim = Simulator(self.diagram)
        self.q0, self.qT = swing_configurations(PAPER_ROBOT, 0.3)
        ctx = self.sim.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(ctx)
        self.plant.SetPositions(self.plant_context, self.q0)
        self.sim.Initialize()
        self.session = HardwareSession(self.sim, self.hw, on_step=self._hang_after_the_catch)
        self._pinned = None

    def _hang_after_the_catch(self, session):
        """After a swing (HOLD) both hands hold their bars: the plant hangs still where the swing ended (the
        MCU's estimator models that; a plant left swinging with both grippers closed is not a robot)."""
        t = session.status.telemetry
        if t is None or t.mode != p.Mode.HOLD:
            self._pinned = None
            return
        if self._pinned is None:
            self._pinned = self.plant.GetPositions(self.plant_context).copy()
        self.plant.SetPositionsAndVelocities(self.plant_context, np.concatenate([self._pinned, np.zeros(3)]))

    def set_sensor_status(self, bits: int):
        ctx = self.status_source.GetMyMutableContextFromRoot(self.sim.get_mutable_context())
        self.status_source.get_mutable_source_value(ctx).SetFromVector([float(bits)])

    def plan(self, T=0.6, n=121):
        t = np.linspace(0.0, T, n)
        x = t / T
        sm, dsm = x * x * (3 - 2 * x), 6 * x * (1 - x) / T
        return {
            "t": t,
            "q_d": self.q0 + np.outer(sm, self.qT - self.q0),
            "v_d": np.outer(dsm, self.qT - self.q0),
        }

    def ready(self):
        s = self.session
        s.connect()
        s.upload(self.plan())
        s.move_to_initial(0.2)
        return s

    def close(self):
        self.sil.close()


@pytest.fixture
def rig(firmware):
    r = Rig(firmware)
    yield r
    r.close()


def _swing(firmware):
    r = Rig(firmware)
    try:
        s = r.ready()
        s.start_swing(alpha=0.0, catch_lead_s=0.05)
        s.run_for(0.8)
        return r, s.swing_log(), s.status, s.telemetry_rate_hz(), r.plant.GetPositions(r.plant_context)
    finally:
        r.close()


def test_sil_swing_session_is_complete_and_reproducible(firmware):
    r, log, status, rate, q_end = _swing(firmware)
    t = status.telemetry
    assert t.mode == p.Mode.HOLD and t.fault_flags == 0
    assert t.gripper_states == (p.GripperState.CLOSED, p.GripperState.CLOSED)
    assert status.frames_dropped == 0 and status.crc_errors == 0 and status.retries == 0
    assert rate == pytest.approx(100.0, rel=0.02)
    assert len(log["t"]) >= 55 and log["t"][-1] == pytest.approx(0.6, abs=0.011)
    np.testing.assert_allclose(log["q"][-1], q_end, atol=0.02)  # telemetry (estimated q1) vs the plant
    # the same run again gives the same bytes: lockstep makes SIL runs reproducible
    _, log2, status2, _, q_end2 = _swing(firmware)
    np.testing.assert_array_equal(log["q"], log2["q"])
    np.testing.assert_array_equal(q_end, q_end2)
    assert status2.telemetry == status.telemetry


def test_output_ports_mirror_telemetry(rig):
    s = rig.ready()
    ctx = rig.hw.GetMyContextFromRoot(rig.sim.get_context())
    t = s.status.telemetry
    np.testing.assert_array_equal(rig.hw.GetOutputPort("state").Eval(ctx), np.concatenate([t.q, t.v]))
    assert rig.hw.GetOutputPort("mode").Eval(ctx)[0] == p.Mode.READY
    np.testing.assert_array_equal(rig.hw.GetOutputPort("gripper_states").Eval(ctx), [1, 1])
    np.testing.assert_allclose(rig.hw.GetOutputPort("torque").Eval(ctx), t.tau)
    assert rig.hw.GetOutputPort("telemetry").Eval(ctx) == t
    # the MCU's PID has no integrator: a joint holds with an offset tau / (kp_pos kp_vel), at most
    # tau_max / 20 = 0.06 rad while the unpinned body swings (the phase depends on the link's timing)
    np.testing.assert_allclose(t.q[1:], rig.q0[1:], atol=1.2 / 20.0 + 0.005)


def test_link_sustains_about_192_telemetry_frames_per_second(rig):
    s = rig.session
    s.connect(telemetry_period_ms=1)
    s.run_for(0.3)  # let the MCU's transmit buffer fill up: steady state
    start = s.time
    s.run_for(1.0)
    rate = s.telemetry_rate_hz(since_s=start)
    assert 180 < rate < 193.5, rate  # 11520 bytes/s / 60 bytes per frame = 192
    assert s.status.mcu_tx_dropped > 700  # the rest is dropped (and counted) by the MCU
    assert s.status.mcu_uart_dropped == 0  # ... before the UART: the SIL UART takes all it offers room for


def test_wrong_protocol_version(rig):
    with pytest.raises(p.VersionMismatchError, match=f"speaks version {p.PROTOCOL_VERSION}"):
        rig.session.request(Connect(version=7))


def test_requests_need_a_session(rig):
    with pytest.raises(p.NackError, match="connect"):
        rig.session.start_swing()


def test_bad_trajectories_are_refused_on_both_sides(rig):
    s = rig.session
    s.connect()
    plan = {
        **rig.plan(),
        "p_d": np.zeros((121, 2)),
        "pdot_d": np.zeros((121, 2)),
        "pddot_d": np.zeros((121, 2)),
    }
    plan["q_d"] = plan["q_d"].copy()
    plan["q_d"][7, 2] = math.nan
    with pytest.raises(p.TrajectoryError, match="point 7: q3_d is nan"):
        s.upload(plan)
    with pytest.raises(p.TrajectoryError, match="2..1500"):  # protocol 5
        Upload(np.zeros((1501, 15)))
    # the MCU checks again: bypass the host's validation
    with pytest.raises(p.NackError, match=f"TOO_MANY_POINTS.*detail = {p.MAX_TRAJ_POINTS}"):
        s.request(Send(p.TrajBegin(5000)))
    s.request(Send(p.TrajBegin(8)))
    bad = [(0.0,) + (0.0,) * 14, (0.1, math.nan) + (0.0,) * 13]
    with pytest.raises(p.NackError, match="NOT_FINITE.*detail = 1"):
        s.request(Send(p.TrajChunk(0, tuple(bad))))
    with pytest.raises(p.NackError, match="RANGE"):
        s.request(Send(p.TrajChunk(0, ((0.0, 9.0) + (0.0,) * 13,))))
    with pytest.raises(p.NackError, match="CHUNK_ORDER.*detail = 0"):
        s.request(Send(p.TrajChunk(4, ((0.4,) + (0.0,) * 14,))))
    with pytest.raises(p.NackError, match="NO_TRAJECTORY"):
        s.move_to_initial(0.5)


def test_retry_after_a_short_link_drop_during_upload(rig):
    s = rig.session
    s.connect()
    serial = s.submit(Upload(plan_to_points(rig.plan())))
    s.run_for(0.1)
    rig.sil.link.connected = False
    s.run_for(0.3)
    rig.sil.link.connected = True
    s.wait(serial, 10.0)
    s.run_for(0.03)
    assert s.status.retries >= 1 and s.status.telemetry.flags & p.TelemetryFlag.TRAJ_VALID


def test_link_drop_mid_swing_completes_the_catch_then_faults(rig):
    s = rig.ready()
    s.start_swing(catch_lead_s=0.05)
    s.run_for(0.1)
    rig.sil.link.connected = False
    s.run_for(1.5)
    rig.sil.link.connected = True
    s.run_for(0.05)
    t = s.status.telemetry
    assert t.mode == p.Mode.FAULT and p.Fault.LINK_LOST in t.faults
    assert t.gripper_states == (p.GripperState.CLOSED, p.GripperState.CLOSED)  # caught, nothing opened
    assert np.all(t.tau == 0.0) and not t.flags & p.TelemetryFlag.MOTORS  # torques ramped to zero
    done = [e for _, e in s.status.events if e.code == p.EventCode.SWING_DONE]
    assert not done  # the link was down when the swing finished: only telemetry tells (fault flags)
    with pytest.raises(p.NackError, match="UNSAFE"):
        s.gripper(p.Hand.LEFT, close=False)
    s.clear_fault()
    s.run_for(0.02)
    assert s.status.telemetry.mode == p.Mode.IDLE and s.status.telemetry.fault_flags == 0


def test_link_drop_while_ready_ramps_torques_to_zero(rig):
    s = rig.ready()
    rig.sil.link.connected = False
    s.run_for(0.8)
    rig.sil.link.connected = True
    s.run_for(0.05)
    t = s.status.telemetry
    assert p.Fault.LINK_LOST in t.faults  # its EVENT was lost with the link; the latched flag is not
    assert t.mode == p.Mode.FAULT and np.all(t.tau == 0.0) and t.grippers == 0b0101


def test_sensor_fault_mid_swing_stops_at_once(firmware):
    r = Rig(firmware, sensor_status=0)
    try:
        s = r.ready()
        s.start_swing()
        s.run_for(0.1)
        r.set_sensor_status(2)  # left motor feedback lost
        s.run_for(0.05)
        t = s.status.telemetry
        assert t.mode == p.Mode.FAULT and p.Fault.MOTOR_FEEDBACK in t.faults
        assert t.gripper_states[0] == p.GripperState.CLOSED  # the holding hand keeps holding
    finally:
        r.close()


def test_mcu_reset_is_detected_and_recovered(rig):
    s = rig.ready()
    rig.sil.reset_mcu()
    s.run_for(0.05)
    assert s.status.mcu_resets == 1 and not s.status.session
    with pytest.raises(p.NackError, match="connect"):
        s.move_to_initial(0.2)
    s.connect()
    s.run_for(0.02)
    t = s.status.telemetry
    assert not t.flags & p.TelemetryFlag.TRAJ_VALID and t.mode == p.Mode.IDLE  # gone after a reset
    s.upload(rig.plan())  # (the motors are off after the reset: the unpinned arm of the swing model falls)
    s.run_for(0.02)
    assert s.status.telemetry.flags & p.TelemetryFlag.TRAJ_VALID and s.status.mcu_resets == 1


def test_garbage_on_the_link_is_counted_and_harmless(rig):
    s = rig.session
    s.connect()
    rig.sil.link.write(b"\x05\x11\x22\x00" + bytes(range(1, 255)) * 2 + b"\x00" + b"\x02\x01\x07\x00")
    s.run_for(0.2)
    assert s.status.telemetry.rx_errors >= 3
    s.upload(rig.plan())  # still works


def test_plan_to_points_accepts_duck_typed_plans():
    t = np.linspace(0, 0.5, 11)
    q0, qT = swing_configurations(PAPER_ROBOT, 0.3)
    x = np.column_stack([q0 + np.outer(t / 0.5, qT - q0), np.tile((qT - q0) / 0.5, (11, 1))])
    plan = SimpleNamespace(t=t, x=x, u=np.full((10, 2), 0.1))  # SwingPlan-like: t, x, u
    pts = plan_to_points(plan)
    assert pts.shape == (11, 15) and pts.dtype == np.float32
    np.testing.assert_allclose(pts[:, 7:9], [hand_position(PAPER_ROBOT, q) for q in x[:, :3]], atol=1e-6)
    np.testing.assert_allclose(pts[:, 13:], 0.1, atol=1e-7)
    arrays = plan_to_points(
        {"t": t, "q_d": x[:, :3], "v_d": x[:, 3:], "p_d": np.zeros((11, 2))}, use_uff=False
    )
    assert np.all(arrays[:, 7:9] == 0) and np.all(arrays[:, 13:] == 0)
    h = 1e-6  # pdot_d = J v_d
    fd = (hand_position(PAPER_ROBOT, x[3, :3] + h * x[3, 3:]) - hand_position(PAPER_ROBOT, x[3, :3])) / h
    np.testing.assert_allclose(pts[3, 9:11], fd, atol=1e-4)
    with pytest.raises(p.TrajectoryError, match="q_d and v_d"):
        plan_to_points({"t": t})


def test_live_plot_draws_desired_and_actual(rig):
    s = rig.ready()
    plot = LivePlot(s.points)
    s.start_swing()
    s.run_for(0.3)
    plot.update(s)
    assert len(plot.actual[0].get_xdata()) > 20


def test_hil_diagram_catches_and_matches_the_python_controller(firmware):
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, str(root / "diagrams" / "hil.py"), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=root,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["caught"] and out["final_hand_error_m"] < 0.02
    assert out["max_joint_difference_rad"] < 1e-3  # firmware (float32, linear refs) vs Python controller
    assert out["frames_dropped"] == 0 and out["crc_errors"] == 0
    assert 95 < out["telemetry_rate_hz"] < 105
