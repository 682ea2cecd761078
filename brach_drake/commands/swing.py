"""Plan and track one swing (no disturbance); print the hand's final error, peak torque.

The plan is made with the same torque limit the controller then tracks with; exit 1 if the hand ends
farther from the bar than the capture radius. ``--controller`` chooses the tracker: the paper's PID + IOL
(default, weight --alpha; alpha 0 or ``pid`` is u_config alone), or ``tvlqr`` / ``mpc``, which run with
the MCU's state estimate and close the gripper at the predicted nearest approach (hand error = the gap
when closing ended). ``--robot FILE`` (an identified robot) is the robot planned for, simulated and
modelled by the controllers; the default is the paper's robot.

    brach-drake swing --spacing 0.4 [--controller pid|pid_iol|tvlqr|mpc] [--alpha 1.0]
        [--torque-limit N_M] [--robot FILE] [--json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

from brach_drake import cli
from brach_drake.control import CascadedPidParams, SwingControllerOptions, simulate_tracked_swing
from brach_drake.control.chain import MCU_SENSING
from brach_drake.control.robust_swing import SWING_CONTROLLERS, RobustSwingOptions, simulate_robust_swing
from brach_drake.control.tracking import TrackedSwingOptions
from brach_drake.kinematics import swing_configurations
from brach_drake.params import GM6020
from brach_drake.planning import plan_swing
from brach_drake.scripts import add_robot_argument

MAX_TORQUE_NM = 100.0


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--spacing", type=cli.real(0.0, None, lo_open=True), required=True, help="bar spacing (m), e.g. 0.4"
    )
    ap.add_argument("--height", type=cli.real(), default=0.0, help="height of the next bar (m)")
    ap.add_argument(
        "--alpha", type=cli.real(0.0, 1.0), default=1.0, help="weight of u_task in [0, 1] (0: u_config alone)"
    )
    ap.add_argument(
        "--torque-limit",
        type=cli.real(0.0, MAX_TORQUE_NM),
        default=None,
        help=f"motor torque limit (N m) in [0, {MAX_TORQUE_NM:g}], used by plan and controller; 0: none "
             f"(default: the robot's continuous motor torque, {GM6020.continuous_torque_nm:g} N m for the "
             "paper's GM6020)",
    )
    ap.add_argument(
        "--controller",
        choices=SWING_CONTROLLERS,
        default="pid_iol",
        help="tracking controller (default pid_iol: the paper's u_config + alpha u_task)",
    )
    add_robot_argument(ap)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.torque_limit is None:
        args.torque_limit = args.robot.motor.continuous_torque_nm
    args.limit = args.torque_limit if args.torque_limit > 0 else None
    if args.limit is None and args.controller not in ("pid", "pid_iol"):
        ap.error(f"argument --torque-limit: controller {args.controller} needs a motor limit > 0")
    try:
        swing_configurations(args.robot, args.spacing, args.height)
    except ValueError as err:
        ap.error(f"argument --spacing/--height: {err}")
    return args


def main(argv=None) -> int:
    """Plan, track and summarize; exit 1 if the hand ends beyond the capture radius."""
    args = parse_args(argv)
    robot, limit = args.robot, args.limit
    plan = plan_swing(robot, args.spacing, args.height, torque_limit_nm=limit)
    summary = {
        "robot": robot.name,
        "spacing_m": args.spacing,
        "height_m": args.height,
        "duration_s": plan.duration_s,
        "controller": args.controller,
        "alpha": args.alpha if args.controller == "pid_iol" else 0.0,
        "plan_peak_torque_nm": float(abs(plan.u).max()),
        "capture_radius_m": robot.capture_radius_m,
    }
    if args.controller in ("pid", "pid_iol"):
        pid = CascadedPidParams(torque_limit_nm=limit)
        alpha = args.alpha if args.controller == "pid_iol" else None
        options = TrackedSwingOptions(args.controller, SwingControllerOptions(pid, alpha=alpha))
        r = simulate_tracked_swing(robot, plan, options)
        summary.update(
            final_hand_error_m=r.final_bar_distance_m,
            final_tracking_error_m=r.final_error_m,
            max_tracking_error_m=r.max_error_m,
            peak_torque_nm=r.peak_torque_nm,
        )
    else:
        opts = RobustSwingOptions(
            controller=args.controller,
            controller_options=SwingControllerOptions(CascadedPidParams(torque_limit_nm=limit)),
            sensing=replace(MCU_SENSING, actuator_delay_s=0.0),
        )
        r = simulate_robust_swing(robot, plan, (), opts)
        summary.update(
            final_hand_error_m=r.final_distance_m,
            attempts=r.attempts,
            peak_torque_nm=float(abs(r.u).max()),
        )
    summary["caught"] = summary["final_hand_error_m"] <= robot.capture_radius_m
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"swing over {args.spacing} m in {plan.duration_s:.3f} s ({args.controller}, {robot.name}): hand "
            f"ends {1000 * summary['final_hand_error_m']:.1f} mm from the bar (capture radius "
            f"{1000 * robot.capture_radius_m:.0f} mm); peak torque {summary['peak_torque_nm']:.3f} N m "
            f"(plan {summary['plan_peak_torque_nm']:.3f} N m)"
        )
    return 0 if summary["caught"] else 1
