"""Hardware in the loop: one swing of the paper's robot with the MCU firmware (host build, its own process)
in lockstep with the Drake swing plant, driven through HardwareInterface over a 115200-baud pty, compared
with the pure-Python tracking controller on the same plan.

    brach-drake hil [--spacing 0.4] [--duration 0.62] [--alpha 0] [--plan out/plan.npz] [--robot FILE]
                    [--json] [--allow-robot-mismatch]

The session mirrors the paper's GUI: connect, upload the plan, move to the initial configuration, start
the swing. The MCU is told the robot it runs on (HELLO) and the robot the plan was made for (TRAJ_BEGIN), and
refuses a plan for another robot; a --plan for another robot than the one run here is refused before any work
(exit 2) unless --allow-robot-mismatch. Until the firmware opens the swing hand, the previous bar holds the
robot at q0 (the plant is kept there); the swing starts at that tick in both runs. The robot (``--robot``) is
the plant's, the Python controller's and the one HELLO gives the MCU.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil

import numpy as np

from brach_drake import cli
from brach_drake.control.tracking import TrackedSwingOptions, simulate_tracked_swing
from brach_drake.control.wiring import SwingControllerOptions
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import SwingPlan, plan_swing
from brach_drake.scripts import add_robot_argument

SIL_BUILD_TOOLS = ("make", "gcc")
"""What ``make -C embedded sil`` needs on PATH (embedded/Makefile: ``CC ?= gcc``, overridden by ``$CC``)."""


def require_sil_build_tools() -> None:
    """A missing build tool of the SIL firmware is a user error naming it (exit 2 through ``cli.run``), before
    any work; nothing is needed when ``$BD_SIL_FIRMWARE`` names a prebuilt firmware."""
    if os.environ.get("BD_SIL_FIRMWARE"):
        return
    make, cc = SIL_BUILD_TOOLS
    for tool in (make, os.environ.get("CC") or cc):
        if shutil.which(tool) is None:
            raise ValueError(f"{tool} is not on PATH: the software-in-the-loop firmware is built "
                             "with it (e.g. apt-get install make gcc)")


def run_hil(
    plan,
    alpha: float = 0.0,
    catch_lead_s: float = 0.0,
    params=PAPER_ROBOT,
    settle_s: float = 0.3,
    allow_robot_mismatch: bool = False,
):
    """The swing with the host-built firmware in the loop
    (:func:`~brach_drake.hardware.in_the_loop.run_swing_in_the_loop`)."""
    with SilFirmware() as sil:
        return run_swing_in_the_loop(plan, sil, alpha, catch_lead_s, params, settle_s, allow_robot_mismatch)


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
    add_robot_argument(ap)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    ap.add_argument(
        "--allow-robot-mismatch",
        action="store_true",
        help="run a --plan made for another robot than the one run here (--robot; it will miss the bar)",
    )
    args = ap.parse_args(argv)
    require_sil_build_tools()
    params = args.robot
    if args.plan is not None:
        try:  # refuses a plan for another robot than the one run here, unless asked
            plan = SwingPlan.load(args.plan, params, allow_robot_mismatch=args.allow_robot_mismatch)
        except ValueError as e:
            ap.error(f"argument --plan: {e} (--allow-robot-mismatch runs it anyway)")
    else:
        plan = plan_swing(params, args.spacing, duration_s=args.duration,
                          torque_limit_nm=params.motor.continuous_torque_nm)
    hil = run_hil(plan, args.alpha, args.catch_lead, params, allow_robot_mismatch=args.allow_robot_mismatch)
    # the MCU's law: u_config + alpha u_task, alpha 0 being u_config alone ('pid')
    law = TrackedSwingOptions(
        "pid_iol" if args.alpha > 0 else "pid",
        SwingControllerOptions(alpha=args.alpha if args.alpha > 0 else None),
        duration_s=plan.duration_s + 0.2,
    )
    ref = simulate_tracked_swing(params, plan, law)
    T = plan.duration_s
    bar = plan.target_bar
    py_T = int(np.argmin(np.abs(ref.t - T)))
    summary = {
        **compare_runs(params, plan, hil, ref.t, ref.x),
        "python_final_hand_error_m": float(np.linalg.norm(hand_position(params, ref.x[py_T, :3]) - bar)),
        "telemetry_rate_hz": hil["telemetry_rate_hz"],
        "frames_dropped": int(hil["frames_dropped"]),
        "crc_errors": int(hil["crc_errors"]),
        "retries": int(hil["retries"]),
        "upload_time_s": hil["upload_s"],
        "mcu_mode_after": hil["mode"],
        "faults": hil["faults"],
        "robot": params.name,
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

