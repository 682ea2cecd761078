"""TVLQR on the MCU against the Python TvlqrTracker under pushes: catch rates over seeded impulsive pushes.

    python benchmarks/hil_tvlqr_pushes.py [--seeds 20] [--out benchmarks/results/hil_tvlqr_pushes.json]

Each seed draws one impulsive push: at a swing time uniform in [0.1, 0.4] s the plant's joint velocities
jump by a normal draw (std 0.5 rad/s per joint). The same push hits (a) the host-built firmware in TVLQR mode
in the loop (its own state estimate, over the 115200-baud link) and (b) the Python TvlqrTracker on the exact
state, both on Drake's LQR gains along the paper's 0.4 m swing. A swing is caught when the hand is within the
capture radius of the bar at T (and, on the MCU, it ended in HOLD).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from brach_drake import cli
from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, TvlqrTracker, lqr_gain_schedule
from brach_drake.hardware.bridge import SilFirmware
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.kinematics import hand_position
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


def draw_push(seed: int) -> tuple[float, np.ndarray]:
    rng = np.random.default_rng(seed)
    return float(rng.uniform(0.1, 0.4)), rng.normal(0.0, 0.5, 3)


def python_run(plan, t_push: float, dv: np.ndarray) -> float:
    """Hand error (m) at T of the Python TvlqrTracker on the exact state, pushed at ``t_push``."""
    builder = DiagramBuilder()
    plant_diagram, plant, _ = build_swing_diagram(PAPER_ROBOT)
    plant_sys = builder.AddSystem(plant_diagram)
    ctl = builder.AddSystem(TvlqrTracker([plan], gains="lqr"))
    T = plan.duration_s
    clock = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0, T], [[0, 0], [0, T]])))
    builder.Connect(plant_sys.GetOutputPort("state"), ctl.GetInputPort("x_hat"))
    builder.Connect(clock.get_output_port(), ctl.GetInputPort("swing_clock"))
    builder.Connect(ctl.GetOutputPort("u"), plant_sys.GetInputPort("u"))
    sim = Simulator(builder.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetPositionsAndVelocities(pc, np.concatenate([plan.x[0, :3], np.zeros(3)]))
    t_k = round(t_push * 1000) / 1000  # on the 1 ms grid, as in the loop
    sim.AdvanceTo(t_k)
    x = plant.GetPositionsAndVelocities(pc).copy()
    x[3:] += dv
    plant.SetPositionsAndVelocities(pc, x)
    sim.AdvanceTo(T)
    q = plant.GetPositions(pc)
    return float(np.linalg.norm(hand_position(PAPER_ROBOT, q) - plan.target_bar))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=cli.integer(1, 1000), default=20, help="number of seeded pushes")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/hil_tvlqr_pushes.json"))
    args = ap.parse_args(argv)
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    schedule = lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)
    rows = []
    wall = time.perf_counter()
    for seed in range(args.seeds):
        t_push, dv = draw_push(seed)

        def disturb(t, x, t_push=t_push, dv=dv):
            if abs(t - round(t_push * 1000) / 1000) < 5e-4:
                return np.concatenate([x[:3], x[3:] + dv])
            return None

        with SilFirmware() as sil:
            run = run_swing_in_the_loop(plan, sil, settle_s=0.05, tvlqr_schedule=schedule, disturb=disturb)
        mcu = compare_runs(PAPER_ROBOT, plan, run, run["t"], run["x"])
        py_err = python_run(plan, t_push, dv)
        row = {
            "seed": seed,
            "push_time_s": t_push,
            "dv_radps": dv.tolist(),
            "mcu_caught": mcu["caught"],
            "mcu_hand_error_m": mcu["final_hand_error_m"],
            "python_caught": py_err <= PAPER_ROBOT.capture_radius_m,
            "python_hand_error_m": py_err,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {
        "seeds": args.seeds,
        "mcu_catch_rate": float(np.mean([r["mcu_caught"] for r in rows])),
        "python_catch_rate": float(np.mean([r["python_caught"] for r in rows])),
        "agree": int(sum(r["mcu_caught"] == r["python_caught"] for r in rows)),
        "capture_radius_m": PAPER_ROBOT.capture_radius_m,
        "wall_time_s": time.perf_counter() - wall,
        "runs": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    return summary


if __name__ == "__main__":
    cli.run(main)
