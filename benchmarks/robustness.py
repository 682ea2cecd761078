"""Robustness campaign (not a test): many seeded swings of the paper's robot under random pushes, +-10 %
mass and inertia mismatch between the controller's model and the plant, GM6020 encoder quantization
(8192 counts/rev) and a 1 ms actuator delay. Prints the share of swings whose hand ends within the
gripper's capture radius of the bar, for u_config alone and for u_config + alpha u_task, and writes
benchmarks/results/robustness.json.

    python benchmarks/robustness.py [--num 100] [--alpha 1.0] [--spacing 0.4] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from brach_drake.control import CascadedPidParams, IolParams, simulate_tracked_swing
from brach_drake.disturbance import GM6020_COUNTS_PER_REV, SensorOptions, random_pushes
from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT, RobotParams
from brach_drake.planning import plan_swing

MASS_FIELDS = ("arm_mass_kg", "body_mass_kg", "arm_inertia_inplane_kgm2", "body_inertia_inplane_kgm2")


def perturbed_plant(seed: int, spread: float) -> RobotParams:
    """The nominal robot with each link's mass and in-plane inertia scaled by U(1 - spread, 1 + spread)."""
    rng = np.random.default_rng([seed, 1])
    changes = {f: getattr(PAPER_ROBOT, f) * rng.uniform(1 - spread, 1 + spread) for f in MASS_FIELDS}
    # keep the axial moments valid (axial <= 2 in-plane)
    changes["arm_inertia_axial_kgm2"] = min(
        PAPER_ROBOT.arm_inertia_axial_kgm2, 2 * changes["arm_inertia_inplane_kgm2"]
    )
    changes["body_inertia_axial_kgm2"] = min(
        PAPER_ROBOT.body_inertia_axial_kgm2, 2 * changes["body_inertia_inplane_kgm2"]
    )
    return PAPER_ROBOT.replace(**changes)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num", type=int, default=100, help="number of seeded swings")
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--spacing", type=float, default=0.4)
    ap.add_argument("--mismatch", type=float, default=0.10, help="relative mass/inertia spread")
    ap.add_argument("--force", type=float, nargs=2, default=(2.0, 6.0), help="push magnitude range (N)")
    ap.add_argument("--iol-kp", type=float, default=IolParams().kp, help="IOL Kp (1/s^2)")
    ap.add_argument("--iol-kd", type=float, default=IolParams().kd, help="IOL Kd (1/s)")
    ap.add_argument(
        "--plan-torque-limit", type=float, default=None,
        help="plan with |u| <= this (N m), leaving the motors' headroom to the feedback; default: the paper's"
        " unlimited problem",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "robustness.json")
    args = ap.parse_args(argv)

    plan = plan_swing(PAPER_ROBOT, args.spacing, torque_limit_nm=args.plan_torque_limit)
    controller_model = SwingModel(PAPER_ROBOT)
    pid, iol = CascadedPidParams(), IolParams(args.iol_kp, args.iol_kd)
    T = plan.duration_s
    radius = PAPER_ROBOT.capture_radius_m
    runs = {"config_only": [], "config_plus_task": []}
    start = time.perf_counter()
    for seed in tqdm(range(args.num), desc="swings"):
        plant = perturbed_plant(seed, args.mismatch)
        pushes = random_pushes(seed, 0.8 * T, count=1, force_range_n=tuple(args.force))
        sensors = SensorOptions(counts_per_rev=GM6020_COUNTS_PER_REV, actuator_delay_s=1e-3, seed=seed)
        for key, alpha in (("config_only", 0.0), ("config_plus_task", args.alpha)):
            r = simulate_tracked_swing(
                plant,
                plan,
                controller_model,
                alpha=alpha,
                pid_params=pid,
                iol_params=iol,
                pushes=pushes,
                sensors=sensors,
            )
            runs[key].append(r.final_bar_distance_m)
    wall = time.perf_counter() - start
    result = {
        "robot": PAPER_ROBOT.name,
        "spacing_m": args.spacing,
        "plan_duration_s": T,
        "num_swings": args.num,
        "alpha": args.alpha,
        "plan_torque_limit_nm": args.plan_torque_limit,
        "mass_inertia_mismatch": args.mismatch,
        "push_force_range_n": list(args.force),
        "push_duration_range_s": [0.05, 0.1],
        "encoder_counts_per_rev": GM6020_COUNTS_PER_REV,
        "actuator_delay_s": 1e-3,
        "capture_radius_m": radius,
        "pid": asdict(pid),
        "iol": asdict(iol),
        "wall_time_s": wall,
        "machine": platform.platform(),
    }
    for key, d in runs.items():
        d = np.array(d)
        result[key] = {
            "success_rate": float(np.mean(d <= radius)),
            "median_final_distance_m": float(np.median(d)),
            "p90_final_distance_m": float(np.percentile(d, 90)),
            "max_final_distance_m": float(d.max()),
        }
        print(
            f"{key:17s}: {100 * result[key]['success_rate']:5.1f} % within {1000 * radius:.0f} mm "
            f"(median {1000 * np.median(d):.1f} mm, 90 % {1000 * np.percentile(d, 90):.1f} mm)"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out} ({wall:.0f} s)")
    return result


if __name__ == "__main__":
    main()
