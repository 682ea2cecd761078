"""TVLQR on the MCU under pushes: catch rates over seeded impulsive pushes, against the Python TvlqrTracker
and with the laptop-side MPC patching the MCU's knots over the 115200-baud link.

    python benchmarks/hil_tvlqr_pushes.py [--seeds 20 | --seeds A:B]
        [--variants tvlqr,onboard,tvlqr+mpc,python] [--baud 115200] [--grid-s 0.01] [--latency-s 0.05]
        [--terminal-cost hand|paper]
        [--out benchmarks/results/hil_tvlqr_pushes.json] [--json]

Each seed draws one impulsive push: at a swing time uniform in [0.1, 0.4] s the plant's joint velocities
jump by a normal draw (std 0.5 rad/s per joint). The same push hits, on Drake's LQR gains along the paper's
0.4 m swing:

* ``tvlqr``: the host-built firmware in TVLQR mode in the loop (its own state estimate, the 115200-baud link);
* ``onboard``: the MCU alone with its onboard estimator and MPC (EKF + the onboard re-plan along the uploaded
  knots, TRAJ_FLAG_MPC; no laptop patches: the link carries heartbeats and telemetry only);
* ``tvlqr+mpc``: the TVLQR firmware, with :class:`~brach_drake.hardware.link_mpc.LinkMpc` re-planning at 20 Hz
  from the telemetry and sending (x*, u*) on a 10 ms grid as TRAJ_PATCH (the MCU keeps the uploaded gains);
* ``python``: the Python TvlqrTracker on the exact state.

A swing is caught when the hand is within the capture radius of the bar at T (and, on the MCU, it ended in
HOLD). ``--baud`` sets the simulated link's rate (both MCU variants), ``--grid-s`` and ``--latency-s`` the
MPC's patch grid and latency (what a faster link buys), ``--terminal-cost`` its re-plans' terminal cost.
``--json`` prints only the summary.
"""

from __future__ import annotations

import argparse
import json
import os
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
from brach_drake.hardware.in_the_loop import compare_runs, draw_push, push_disturbance, run_swing_in_the_loop
from brach_drake.hardware.link_mpc import LinkMpc, LinkMpcOptions
from brach_drake.hardware.session import OnboardMpc
from brach_drake.kinematics import hand_position
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
from brach_drake.provenance import with_provenance
from brach_drake.replan import TERMINAL_COSTS

VARIANTS = ("tvlqr", "onboard", "tvlqr+mpc", "python")


def seeds_arg(text: str) -> range:
    """``--seeds``: a count N (the seeds 0 .. N - 1) or a range A:B (the seeds A .. B - 1, as in the
    campaign)."""
    if ":" in text:
        return cli.seed_range(text)
    return range(cli.integer(1, 100000)(text))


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


def mcu_run(plan, schedule, seed: int, baud: int, options: LinkMpcOptions | None = None,
            onboard: bool = False) -> dict:
    """One pushed swing of the firmware in the loop over a ``baud`` link; with ``options`` the link MPC
    patches the MCU's knots (its summary under ``link_mpc``); with ``onboard`` the MCU re-plans by itself."""
    mpc = LinkMpc(plan, schedule, options=options) if options is not None else None
    with SilFirmware(baudrate=baud) as sil:
        run = run_swing_in_the_loop(
            plan, sil, settle_s=0.05, tvlqr_schedule=OnboardMpc(schedule) if onboard else schedule,
            disturb=push_disturbance(seed), link_mpc=mpc
        )
    c = compare_runs(PAPER_ROBOT, plan, run, run["t"], run["x"])
    out = {
        "caught": c["caught"],
        "hand_error_m": c["final_hand_error_m"],
        "faults": run["faults"],
        "swing_tx_bytes_per_s": run["swing_tx_bytes_per_s"],
    }
    if mpc is not None:
        out["link_mpc"] = run["link_mpc"]
        out["solve_times_s"] = [r.solve_time_s for r in mpc.log]
    return out


def _variants(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in names if v not in VARIANTS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated subset of {', '.join(VARIANTS)}")
    return names


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=seeds_arg, default=range(20), help="seeds: a count N or a range A:B")
    ap.add_argument("--variants", type=_variants, default=VARIANTS, help=f"subset of {','.join(VARIANTS)}")
    ap.add_argument("--out", type=cli.out_file, default=Path("benchmarks/results/hil_tvlqr_pushes.json"))
    ap.add_argument("--baud", type=cli.integer(9600, 4_000_000), default=115200, help="link rate (bit/s)")
    grid = cli.real(0.0, 1.0, lo_open=True)
    ap.add_argument("--grid-s", type=grid, default=0.01, help="MPC patch grid (s)")
    ap.add_argument("--latency-s", type=cli.real(0.0, 1.0), default=0.05, help="MPC latency (s)")
    ap.add_argument("--terminal-cost", choices=TERMINAL_COSTS, default="hand", help="the MPC's terminal cost")
    ap.add_argument("--json", action="store_true", help="print only the summary as JSON")
    args = ap.parse_args(argv)
    options = LinkMpcOptions(
        grid_s=args.grid_s, latency_s=args.latency_s, baudrate=args.baud, terminal_cost=args.terminal_cost
    )
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    schedule = lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)
    budget = LinkMpc(plan, schedule, options=options).budget  # stops here if the link cannot carry it
    rows = []
    wall = time.perf_counter()
    load = os.getloadavg()
    for seed in args.seeds:
        t_push, dv = draw_push(seed)
        row = {"seed": seed, "push_time_s": t_push, "dv_radps": dv.tolist()}
        if "tvlqr" in args.variants:
            r = mcu_run(plan, schedule, seed, args.baud)
            row |= {"mcu_caught": r["caught"], "mcu_hand_error_m": r["hand_error_m"]}
        if "onboard" in args.variants:
            r = mcu_run(plan, schedule, seed, args.baud, onboard=True)
            row |= {"onboard_caught": r["caught"], "onboard_hand_error_m": r["hand_error_m"],
                    "onboard_faults": r["faults"], "onboard_swing_tx_bytes_per_s": r["swing_tx_bytes_per_s"]}
        if "tvlqr+mpc" in args.variants:
            r = mcu_run(plan, schedule, seed, args.baud, options)
            s = r["link_mpc"]
            row |= {
                "mpc_caught": r["caught"],
                "mpc_hand_error_m": r["hand_error_m"],
                "mpc_faults": r["faults"],
                "mpc_swing_tx_bytes_per_s": r["swing_tx_bytes_per_s"],
                "mpc_replans": s["replans"],
                "mpc_nacks": s["nacks"],
                "mpc_patch_latency_s": s["patch_latency_s"],
                "mpc_solve_times_s": r["solve_times_s"],
            }
        if "python" in args.variants:
            py_err = python_run(plan, t_push, dv)
            row |= {"python_caught": py_err <= PAPER_ROBOT.capture_radius_m, "python_hand_error_m": py_err}
        rows.append(row)
        if not args.json:
            print(json.dumps({k: v for k, v in row.items() if k != "mpc_solve_times_s"}), flush=True)
    seeds = f"{args.seeds.start}:{args.seeds.stop}"
    summary = {"seeds": seeds, "variants": list(args.variants), "baud": args.baud}
    summary["mpc_options"] = {
        "rate_hz": options.rate_hz,
        "grid_s": options.grid_s,
        "latency_s": options.latency_s,
        "terminal_cost": options.terminal_cost,
        "stride": budget.stride,
        "points_per_replan": budget.points,
        "frames": budget.frames,
    }
    summary["capture_radius_m"] = PAPER_ROBOT.capture_radius_m
    for key, name in (("mcu", "tvlqr"), ("onboard", "onboard"), ("mpc", "tvlqr+mpc"), ("python", "python")):
        if name in args.variants:
            summary[f"{key}_catch_rate"] = float(np.mean([r[f"{key}_caught"] for r in rows]))
            summary[f"{key}_caught"] = int(sum(r[f"{key}_caught"] for r in rows))
    if {"tvlqr", "python"} <= set(args.variants):
        summary["agree"] = int(sum(r["mcu_caught"] == r["python_caught"] for r in rows))
    if {"tvlqr", "tvlqr+mpc"} <= set(args.variants):
        summary["mpc_caught_tvlqr_missed"] = [r["seed"] for r in rows if r["mpc_caught"] > r["mcu_caught"]]
        summary["mpc_missed_tvlqr_caught"] = [r["seed"] for r in rows if r["mcu_caught"] > r["mpc_caught"]]
    if "tvlqr+mpc" in args.variants:
        solve = np.concatenate([r["mpc_solve_times_s"] for r in rows])
        tx = np.array([r["mpc_swing_tx_bytes_per_s"] for r in rows])
        lat = np.array([r["mpc_patch_latency_s"]["max"] for r in rows])
        summary["mpc_link"] = {
            "swing_tx_bytes_per_s_median": float(np.median(tx)),
            "swing_tx_bytes_per_s_max": float(tx.max()),
            "capacity_bytes_per_s": budget.capacity_bytes_per_s,
            "percent_of_capacity_max": float(100 * tx.max() / budget.capacity_bytes_per_s),
            "replans_median": float(np.median([r["mpc_replans"] for r in rows])),
            "nacks": int(sum(len(r["mpc_nacks"]) for r in rows)),
            "patch_latency_s_max": float(lat.max()),
            "solve_time_s_median": float(np.median(solve)),
            "solve_time_s_p95": float(np.percentile(solve, 95)),
            "solve_time_s_max": float(solve.max()),
            "solves_over_20ms": int((solve > 0.02).sum()),
            "solves": int(solve.size),
        }
    summary |= {"wall_time_s": time.perf_counter() - wall, "load_average_at_start": list(load), "runs": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(with_provenance(summary), indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    return summary


if __name__ == "__main__":
    cli.run(main)
