"""Plan and track one swing of the paper's robot (no disturbance); prints the final hand error and the
peak torque.

    python diagrams/swing.py --spacing 0.4 [--alpha 1.0] [--torque-limit 1.2] [--json]
"""

from __future__ import annotations

import argparse
import json

from brach_drake.control import CascadedPidParams, simulate_tracked_swing
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, required=True, help="bar spacing (m), e.g. 0.4")
    ap.add_argument("--height", type=float, default=0.0, help="height of the next bar (m)")
    ap.add_argument("--alpha", type=float, default=1.0, help="weight of u_task (0: u_config alone)")
    ap.add_argument("--torque-limit", type=float, default=1.2, help="motor torque limit (N m); <= 0: none")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    plan = plan_swing(PAPER_ROBOT, args.spacing, args.height)
    pid = CascadedPidParams(torque_limit_nm=args.torque_limit if args.torque_limit > 0 else None)
    r = simulate_tracked_swing(PAPER_ROBOT, plan, alpha=args.alpha, pid_params=pid)
    summary = {
        "spacing_m": args.spacing,
        "height_m": args.height,
        "duration_s": plan.duration_s,
        "alpha": args.alpha,
        "final_hand_error_m": r.final_bar_distance_m,
        "final_tracking_error_m": r.final_error_m,
        "max_tracking_error_m": r.max_error_m,
        "peak_torque_nm": r.peak_torque_nm,
        "plan_peak_torque_nm": float(abs(plan.u).max()),
        "capture_radius_m": PAPER_ROBOT.capture_radius_m,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"swing over {args.spacing} m in {plan.duration_s:.3f} s (alpha {args.alpha}): hand ends "
            f"{1000 * r.final_bar_distance_m:.1f} mm from the bar (capture radius "
            f"{1000 * PAPER_ROBOT.capture_radius_m:.0f} mm); peak torque {r.peak_torque_nm:.3f} N m "
            f"(plan {summary['plan_peak_torque_nm']:.3f} N m)"
        )
    return summary


if __name__ == "__main__":
    main()
