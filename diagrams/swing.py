"""Plan and track one swing of the paper's robot (no disturbance); print the hand's final error, peak torque.

The plan is made with the same torque limit the controller then tracks with; exit 1 if the hand ends
farther from the bar than the capture radius. ``--controller`` chooses the tracker: the paper's PID + IOL
(default, weight --alpha; alpha 0 or ``pid`` is u_config alone), or ``tvlqr`` / ``mpc``, which run with
the MCU's state estimate and close the gripper at the predicted nearest approach (hand error = the gap
when closing ended).

    python diagrams/swing.py --spacing 0.4 [--controller pid|pid_iol|tvlqr|mpc] [--alpha 1.0]
        [--torque-limit 1.2] [--json]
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
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing

MAX_TORQUE_NM = 100.0


def main(argv=None) -> int:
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
        default=1.2,
        help=f"motor torque limit (N m) in [0, {MAX_TORQUE_NM:g}], used by plan and controller; 0: none",
    )
    ap.add_argument(
        "--controller",
        choices=SWING_CONTROLLERS,
        default="pid_iol",
        help="tracking controller (default pid_iol: the paper's u_config + alpha u_task)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    limit = args.torque_limit if args.torque_limit > 0 else None
    try:
        plan = plan_swing(PAPER_ROBOT, args.spacing, args.height, torque_limit_nm=limit)
    except ValueError as err:
        ap.error(f"argument --spacing/--height: {err}")
    summary = {
        "spacing_m": args.spacing,
        "height_m": args.height,
        "duration_s": plan.duration_s,
        "controller": args.controller,
        "alpha": args.alpha if args.controller == "pid_iol" else 0.0,
        "plan_peak_torque_nm": float(abs(plan.u).max()),
        "capture_radius_m": PAPER_ROBOT.capture_radius_m,
    }
    if args.controller in ("pid", "pid_iol"):
        pid = CascadedPidParams(torque_limit_nm=limit)
        alpha = args.alpha if args.controller == "pid_iol" else None
        options = TrackedSwingOptions(args.controller, SwingControllerOptions(pid, alpha=alpha))
        r = simulate_tracked_swing(PAPER_ROBOT, plan, options)
        summary.update(
            final_hand_error_m=r.final_bar_distance_m,
            final_tracking_error_m=r.final_error_m,
            max_tracking_error_m=r.max_error_m,
            peak_torque_nm=r.peak_torque_nm,
        )
    else:
        if limit is None:
            ap.error(f"argument --torque-limit: controller {args.controller} needs a motor limit > 0")
        opts = RobustSwingOptions(
            controller=args.controller,
            controller_options=SwingControllerOptions(CascadedPidParams(torque_limit_nm=limit)),
            sensing=replace(MCU_SENSING, actuator_delay_s=0.0),
        )
        r = simulate_robust_swing(PAPER_ROBOT, plan, (), opts)
        summary.update(
            final_hand_error_m=r.final_distance_m,
            attempts=r.attempts,
            peak_torque_nm=float(abs(r.u).max()),
        )
    summary["caught"] = summary["final_hand_error_m"] <= PAPER_ROBOT.capture_radius_m
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"swing over {args.spacing} m in {plan.duration_s:.3f} s ({args.controller}): hand ends "
            f"{1000 * summary['final_hand_error_m']:.1f} mm from the bar (capture radius "
            f"{1000 * PAPER_ROBOT.capture_radius_m:.0f} mm); peak torque {summary['peak_torque_nm']:.3f} N m "
            f"(plan {summary['plan_peak_torque_nm']:.3f} N m)"
        )
    return 0 if summary["caught"] else 1


if __name__ == "__main__":
    cli.run(main)
