"""The MCU catches by itself: a pushed TVLQR swing with the onboard EKF and MPC (TRAJ_FLAG_MPC), the
firmware's host build in the loop, with the link cut at the release for 2.5 s (a Bluetooth dropout longer
than the MCU's link timeout). The swing completes and the hand reaches the bar; LINK_LOST is latched and
deferred, and after the catch the MCU holds safely (FAULT: both grippers closed, torques ramped to zero).
The same push without the onboard MPC misses (the test can fail)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware, add_firmware_in_the_loop
from brach_drake.hardware.interface import Send
from brach_drake.hardware.session import HardwareSession, OnboardMpc
from brach_drake.kinematics import hand_position
from brach_drake.layout import SWING_STATE
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing

DROPOUT_S = 2.5
PUSH_T_S, PUSH_DV = 0.126, np.array([-1.28, 0.21, -0.28])  # rad/s on v1, v2, v3: TVLQR alone misses it


@pytest.fixture(scope="module")
def plan_and_schedule():
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    return plan, lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)


def dropout_swing(plan, schedule) -> dict:
    """The swing, the link cut from the release for DROPOUT_S; returns the hand error at T and the MCU's
    telemetry once the link is back."""
    with SilFirmware() as sil:
        b = DiagramBuilder()
        plant_d, plant, _ = build_swing_diagram(PAPER_ROBOT)
        ps = b.AddSystem(plant_d)
        bridge, hw = add_firmware_in_the_loop(b, ps.GetOutputPort("state"), ps.GetInputPort("u"), sil,
                                              PAPER_ROBOT, interface_period_s=1e-3)
        sim = Simulator(b.Build())
        root = sim.get_mutable_context()
        pc, bc = plant.GetMyMutableContextFromRoot(root), bridge.GetMyContextFromRoot(root)
        x0 = np.concatenate([plan.x[0, :3], np.zeros(3)])
        plant.SetPositionsAndVelocities(pc, x0)
        sim.Initialize()
        rig = {"released": None, "pushed": False, "x_T": None}

        def on_step(s):
            if rig["released"] is None:
                if bridge.GetOutputPort("gripper_close").Eval(bc)[p.Hand.RIGHT] < 0.5:
                    rig["released"] = s.time - 1e-3  # swing time 0: the tick that opened the gripper
                    sil.link.connected = False  # the laptop is gone from the release on
                else:
                    plant.SetPositionsAndVelocities(pc, x0)  # both bars hold the robot
                return
            t = s.time - rig["released"]
            if not rig["pushed"] and t >= PUSH_T_S - 1e-9:
                x = plant.GetPositionsAndVelocities(pc).copy()
                x[SWING_STATE.slice("v")] += PUSH_DV
                plant.SetPositionsAndVelocities(pc, x)
                rig["pushed"] = True
            if rig["x_T"] is None and t >= plan.duration_s - 1e-9:
                rig["x_T"] = plant.GetPositionsAndVelocities(pc).copy()
            if rig["x_T"] is not None:  # the catch: a hand near the bar holds it, the robot hangs still
                q_T = rig["x_T"][:3]
                gap = np.linalg.norm(hand_position(PAPER_ROBOT, q_T) - plan.target_bar)
                if gap <= PAPER_ROBOT.capture_radius_m:
                    plant.SetPositionsAndVelocities(pc, np.concatenate([q_T, np.zeros(3)]))

        s = HardwareSession(sim, hw, on_step=on_step)
        s.connect(params=PAPER_ROBOT)
        s.upload_tvlqr(schedule, PAPER_ROBOT)
        s.move_to_initial(0.2, p.Hand.RIGHT)
        s.run_for(0.05)
        s.submit(Send(p.StartSwing(0.0, 0.0)))  # its ACK is lost with the link
        s.run_for(DROPOUT_S)
        sil.link.connected = True
        s.run_for(0.1)
        err = float(np.linalg.norm(hand_position(PAPER_ROBOT, rig["x_T"][:3]) - plan.target_bar))
        return {"hand_error_m": err, "telemetry": s.status.telemetry, "tx": sil.link.tx_total}


def test_the_catch_survives_a_dropout_from_the_release(plan_and_schedule):
    plan, schedule = plan_and_schedule
    out = dropout_swing(plan, OnboardMpc(schedule))
    t = out["telemetry"]
    print(f"onboard MPC, link cut at the release for {DROPOUT_S} s: hand error at T "
          f"{1e3 * out['hand_error_m']:.1f} mm, mode {p.Mode(t.mode).name}, "
          f"faults {[f.name for f in t.faults]}")
    assert out["hand_error_m"] <= PAPER_ROBOT.capture_radius_m
    assert t.mode == p.Mode.FAULT and t.faults == [p.Fault.LINK_LOST]  # deferred until after the catch
    assert t.gripper_states == (p.GripperState.CLOSED, p.GripperState.CLOSED)
    assert np.all(t.tau == 0.0) and not t.flags & p.TelemetryFlag.MOTORS  # then it holds safely
    # the same push on the uploaded TVLQR alone misses the bar
    alone = dropout_swing(plan, schedule)
    print(f"TVLQR alone: hand error at T {1e3 * alone['hand_error_m']:.1f} mm")
    assert alone["hand_error_m"] > PAPER_ROBOT.capture_radius_m
