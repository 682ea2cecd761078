"""Plan one swing with iLQR and plot it: of the paper's robot, or of the robot in ``--robot FILE`` (an
identified robot's parameter file); the saved plan records the robot it was made for.

brach-drake plan --spacing 0.4 [--height 0] [--duration 0.66] [--torque-limit 1.2] [--robot FILE] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.kinematics import swing_configurations
from brach_drake.model import SwingModel
from brach_drake.planning import plan_swing
from brach_drake.plotting import plot_plan
from brach_drake.scripts import add_robot_argument

MAX_SWING_TIME_S = 10.0  # far beyond any swing (T = 2 T_freefall is 0.6 s for the paper's robot)
MAX_TORQUE_NM = 100.0


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=cli.real(0.0, None, lo_open=True), default=0.4,
                    help="distance to the next bar [m] (default 0.4)")
    ap.add_argument("--height", type=cli.real(), default=0.0,
                    help="height of the next bar above the holding bar [m] (default 0)")
    ap.add_argument("--duration", type=cli.real(0.0, MAX_SWING_TIME_S, lo_open=True), default=None,
                    help=f"swing time T [s] in (0, {MAX_SWING_TIME_S:g}] (default 2 T_freefall)")
    ap.add_argument("--torque-limit", type=cli.real(0.0, MAX_TORQUE_NM, lo_open=True), default=None,
                    help=f"shoulder torque limit [N m] in (0, {MAX_TORQUE_NM:g}] (default: none)")
    ap.add_argument("--terminal-velocity-weight", type=cli.real(0.0), default=1e-5,
                    help="Qf on the joint rates (default the paper's 1e-5)")
    add_robot_argument(ap)
    ap.add_argument("--out", type=cli.out_dir, default=Path("out"), help="output directory (default out/)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    args = ap.parse_args(argv)
    try:
        swing_configurations(args.robot, args.spacing, args.height)
    except ValueError as err:
        ap.error(f"argument --spacing/--height: {err}")
    return args


def main(argv=None) -> int:
    """Plan, save, plot and summarize; exit 1 if the plan does not bring the hand to the bar."""
    args = parse_args(argv)
    if not args.json:
        logging.basicConfig(level=logging.INFO, format="%(message)s")
    robot = args.robot
    plan = plan_swing(
        robot,
        args.spacing,
        args.height,
        duration_s=args.duration,
        torque_limit_nm=args.torque_limit,
        terminal_velocity_weight=args.terminal_velocity_weight,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"plan_{args.spacing:g}_{args.height:g}"
    plan.save(args.out / stem)
    plot_plan(plan).savefig(args.out / f"{stem}.png", dpi=110)
    model = SwingModel(robot)
    converged, reason = plan.converged, plan.reason
    if not plan.reaches_bar:
        converged = False
        reason = (f"the planned hand ends {1e3 * plan.final_hand_error_m:.1f} mm from the bar, beyond the "
                  f"capture radius {1e3 * robot.capture_radius_m:.0f} mm ({plan.reason})")
    summary = {
        "robot": robot.name,
        "initial_cost": plan.initial_cost,
        "final_cost": plan.final_cost,
        "iterations": plan.iterations,
        "converged": converged,
        "reason": reason,
        "solve_time_s": plan.solve_time_s,
        "final_hand_error_m": plan.final_hand_error_m,
        "final_speed": float(np.linalg.norm(plan.x[-1, 3:])),
        "final_hand_speed_mps": float(np.linalg.norm(model.hand_jacobian(plan.x[-1, :3]) @ plan.x[-1, 3:])),
        "max_abs_torque_nm": float(np.abs(plan.u).max()),
        "T_s": plan.duration_s,
        "N": int(len(plan.u)),
        "plot": str(args.out / f"{stem}.png"),
        "plan": str(args.out / f"{stem}.npz"),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:>22}: {v:.6g}" if isinstance(v, float) else f"{k:>22}: {v}")
    return 0 if converged else 1

