"""Hardware in the loop: one swing of the paper's robot with the MCU firmware (host build, its own process)
in lockstep with the Drake swing plant, driven through HardwareInterface over a 115200-baud pty, compared
with the pure-Python tracking controller on the same plan.

    python diagrams/hil.py [--spacing 0.4] [--duration 0.62] [--alpha 0] [--plan out/plan.npz] [--json]
                           [--allow-robot-mismatch]

The session mirrors the paper's GUI: connect, upload the plan, move to the initial configuration, start
the swing. The MCU is told the robot it runs on (HELLO) and the robot the plan was made for (TRAJ_BEGIN), and
refuses a plan for another robot; a --plan for another robot than the one run here is refused before any work
(exit 2) unless --allow-robot-mismatch. Until the firmware opens the swing hand, the previous bar holds the
robot at q0 (the plant is kept there); the swing starts at that tick in both runs.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from brach_drake import cli
from brach_drake.control.tracking import simulate_tracked_swing
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware, add_firmware_in_the_loop
from brach_drake.hardware.interface import Send
from brach_drake.hardware.session import HardwareSession
from brach_drake.kinematics import hand_position
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import SwingPlan, plan_swing


def run_hil(
    plan,
    alpha: float = 0.0,
    catch_lead_s: float = 0.0,
    params=PAPER_ROBOT,
    settle_s: float = 0.3,
    allow_robot_mismatch: bool = False,
):
    """The swing with the firmware in the loop; returns a dict of arrays and link statistics.

    The MCU runs ``params``; the plan is uploaded as made for ``plan.params`` (so the MCU refuses it if those
    differ), or for ``params`` with ``allow_robot_mismatch``."""
    with SilFirmware() as sil:
        builder = DiagramBuilder()
        plant_diagram, plant, _ = build_swing_diagram(params)
        plant_sys = builder.AddSystem(plant_diagram)
        # The interface runs at the MCU's 1 kHz so the plant can be held still between the bars every tick
        # (at 5 ms the held plant jumps, which the IMU-based q1 estimate reads as accelerations).
        bridge, hw = add_firmware_in_the_loop(
            builder,
            plant_sys.GetOutputPort("state"),
            plant_sys.GetInputPort("u"),
            sil,
            params,
            interface_period_s=1e-3,
        )
        diagram = builder.Build()
        sim = Simulator(diagram)
        root = sim.get_mutable_context()
        pc = plant.GetMyMutableContextFromRoot(root)
        x0 = np.concatenate([plan.x[0, :3], np.zeros(3)])
        plant.SetPositionsAndVelocities(pc, x0)
        sim.Initialize()
        bctx = bridge.GetMyContextFromRoot(root)
        released = [False]  # the two bars hold the robot at q0 until the firmware lets the swing hand go

        def hold(_session):
            if not released[0]:
                if bridge.GetOutputPort("gripper_close").Eval(bctx)[p.Hand.RIGHT] < 0.5:
                    released[0] = True  # opened in the step just simulated: the plant moved freely in it
                else:
                    plant.SetPositionsAndVelocities(pc, x0)

        session = HardwareSession(sim, hw, on_step=hold)
        wall = time.perf_counter()
        session.connect(params=params)
        t_up = session.time
        session.upload(plan, params if allow_robot_mismatch else plan.params)
        upload_s = session.time - t_up
        session.move_to_initial(0.2, p.Hand.RIGHT)
        rate_start = session.time
        session.run_for(settle_s)
        serial = session.submit(Send(p.StartSwing(alpha, catch_lead_s)))
        limit = session.time + 1.0
        while not released[0]:
            session.step(1e-3)
            if session.time > limit:
                session.wait(serial)  # raises the MCU's refusal, if that is why
                raise p.ProtocolError(
                    f"the firmware did not release the swing hand: {session.status.telemetry}"
                )
        t0 = session.time - 1e-3  # the firmware's swing time 0 is the tick that opened the gripper
        T = plan.duration_s
        ts, xs = [0.0], [x0]
        while session.time < t0 + T + 0.2 - 1e-9:
            ts.append(session.time - t0)
            xs.append(plant.GetPositionsAndVelocities(pc).copy())
            session.step(1e-3)
        session.wait(serial)  # START_SWING's acknowledgement arrived long ago: raises only on a refusal
        status = session.status
        result = {
            "t": np.array(ts),
            "x": np.array(xs),
            "telemetry": session.swing_log(),
            "telemetry_rate_hz": session.telemetry_rate_hz(since_s=rate_start),
            "frames_dropped": status.frames_dropped,
            "crc_errors": status.crc_errors,
            "retries": status.retries,
            "upload_s": upload_s,
            "mode": p.Mode(status.telemetry.mode).name,
            "faults": [f.name for f in status.telemetry.faults],
            "sim_time_s": session.time,
            "wall_time_s": time.perf_counter() - wall,
        }
        return result


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--spacing", type=cli.real(0.0, None, lo_open=True), default=0.4, help="distance to the next bar [m]"
    )
    ap.add_argument(
        "--duration",
        type=cli.real(0.0, p.TRAJ_T_MAX_S, lo_open=True),
        default=None,
        help="swing time T [s] (default 2 T_freefall)",
    )
    ap.add_argument(
        "--alpha",
        type=cli.real(0.0, p.ALPHA_MAX),
        default=0.0,
        help="weight of the IOL task term on both controllers",
    )
    ap.add_argument(
        "--catch-lead",
        type=cli.real(0.0, p.CATCH_LEAD_MAX_S),
        default=0.0,
        help="close the gripper this long before T [s]",
    )
    ap.add_argument(
        "--plan", type=cli.existing_file, default=None, help="a saved SwingPlan (.npz) instead of planning"
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    ap.add_argument(
        "--allow-robot-mismatch",
        action="store_true",
        help="run a --plan made for another robot than the paper robot run here (it will miss the bar)",
    )
    args = ap.parse_args(argv)
    params = PAPER_ROBOT
    if args.plan is not None:
        try:  # refuses a plan for another robot than the one run here, unless asked
            plan = SwingPlan.load(args.plan, params, allow_robot_mismatch=args.allow_robot_mismatch)
        except ValueError as e:
            ap.error(f"argument --plan: {e} (--allow-robot-mismatch runs it anyway)")
    else:
        plan = plan_swing(params, args.spacing, duration_s=args.duration, torque_limit_nm=1.2)
    hil = run_hil(plan, args.alpha, args.catch_lead, params, allow_robot_mismatch=args.allow_robot_mismatch)
    ref = simulate_tracked_swing(params, plan, alpha=args.alpha, duration_s=plan.duration_s + 0.2)
    T = plan.duration_s
    inside = hil["t"] <= T + 1e-9
    q_py = np.array([np.interp(hil["t"][inside], ref.t, ref.x[:, j]) for j in range(3)]).T
    diff = np.abs(hil["x"][inside, :3] - q_py)
    k_T = int(np.argmin(np.abs(hil["t"] - T)))
    bar = plan.target_bar
    hand_T = hand_position(params, hil["x"][k_T, :3])
    err = float(np.linalg.norm(hand_T - bar))
    py_T = int(np.argmin(np.abs(ref.t - T)))
    summary = {
        "caught": bool(err <= params.capture_radius_m and hil["mode"] == "HOLD"),
        "final_hand_error_m": err,
        "python_final_hand_error_m": float(np.linalg.norm(hand_position(params, ref.x[py_T, :3]) - bar)),
        "max_joint_difference_rad": float(diff.max()),
        "max_joint_difference_per_joint_rad": diff.max(axis=0).tolist(),
        "telemetry_rate_hz": hil["telemetry_rate_hz"],
        "frames_dropped": int(hil["frames_dropped"]),
        "crc_errors": int(hil["crc_errors"]),
        "retries": int(hil["retries"]),
        "upload_time_s": hil["upload_s"],
        "mcu_mode_after": hil["mode"],
        "faults": hil["faults"],
        "swing_T_s": T,
        "spacing_m": plan.spacing_m,
        "alpha": args.alpha,
        "sim_time_s": hil["sim_time_s"],
        "wall_time_s": hil["wall_time_s"],
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:36s} {v}")
    return summary


if __name__ == "__main__":
    cli.run(main)
