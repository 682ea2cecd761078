"""Plan one swing of the paper's robot with iLQR and plot it.

python diagrams/plan_swing.py --spacing 0.4 [--height 0] [--duration 0.66] [--torque-limit 1.2] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
from brach_drake.plotting import plot_plan


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.4, help="distance to the next bar [m]")
    ap.add_argument(
        "--height", type=float, default=0.0, help="height of the next bar above the holding bar [m]"
    )
    ap.add_argument("--duration", type=float, default=None, help="swing time T [s] (default 2 T_freefall)")
    ap.add_argument("--torque-limit", type=float, default=None, help="shoulder torque limit [N m]")
    ap.add_argument("--terminal-velocity-weight", type=float, default=1e-5)
    ap.add_argument("--out", type=Path, default=Path("out"))
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    args = ap.parse_args(argv)
    if not args.json:
        logging.basicConfig(level=logging.INFO, format="%(message)s")
    plan = plan_swing(
        PAPER_ROBOT,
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
    model = SwingModel(PAPER_ROBOT)
    summary = {
        "initial_cost": plan.initial_cost,
        "final_cost": plan.final_cost,
        "iterations": plan.iterations,
        "converged": plan.converged,
        "reason": plan.reason,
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
    return summary


if __name__ == "__main__":
    main()
