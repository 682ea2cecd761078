"""TVLQR on the MCU under pushes: catch rates over seeded impulsive pushes, against the Python TvlqrTracker
and with the laptop-side MPC patching the MCU's knots over the 115200-baud link.

    python benchmarks/hil_tvlqr_pushes.py [--seeds 20 | --seeds A:B]
        [--variants tvlqr,onboard,tvlqr+mpc,python] [--baud 115200] [--grid-s 0.01] [--latency-s 0.05]
        [--terminal-cost hand|paper] [--workers 1 | --scheduler ADDRESS] [--fresh] [--wait]
        [--out FILE.json] [--json]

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
One seed is one task of a resumable, locked sweep (:mod:`brach_drake.sweep`): its row is streamed to
``<out stem>.jsonl`` (a rerun resumes), on ``--workers`` local processes or a Dask cluster (``--scheduler``);
the summary with every row goes to ``--out``. ``--json`` prints only the summary.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from .. import cli
from ..layout import SWING_STATE
from ..params import PAPER_ROBOT
from ..provenance import with_provenance
from ..replan import TERMINAL_COSTS
from ..sweep import add_sweep_arguments, run_tasks, sweep_options, task_key, write_json_atomic

VARIANTS = ("tvlqr", "onboard", "tvlqr+mpc", "python")
SPACING_M = 0.4
"""The pushed swing's bar spacing (the paper's)."""
DEFAULT_OUT = Path("out/campaign/hil_tvlqr_pushes.json")
"""The summary's default path (relative to the working directory; the benchmarks script's is its results)."""


def seeds_arg(text: str) -> range:
    """``--seeds``: a count N (the seeds 0 .. N - 1) or a range A:B (the seeds A .. B - 1, as in the
    campaign)."""
    if ":" in text:
        return cli.seed_range(text)
    return range(cli.integer(1, 100000)(text))


def draw_push(seed: int) -> tuple[float, np.ndarray]:
    """(swing time of the push (s), the joint velocities' jump (rad/s)) of ``seed``."""
    rng = np.random.default_rng(seed)
    return float(rng.uniform(0.1, 0.4)), rng.normal(0.0, 0.5, 3)


def push_disturbance(seed: int):
    """``disturb(t_swing_s, x)`` for :func:`run_swing_in_the_loop`: seed's push on the 1 ms grid."""
    t_push, dv = draw_push(seed)
    t_k = round(t_push * 1000) / 1000
    v = SWING_STATE.slice("v")

    def disturb(t, x):
        if abs(t - t_k) < 5e-4:
            x = np.array(x, dtype=float)
            x[v] += dv
            return x
        return None

    return disturb


@lru_cache(maxsize=1)
def pushed_plan():
    """(the swing, its TVLQR schedule on Drake's LQR gains), within the motors' limit (one per process)."""
    from ..control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
    from ..planning import plan_swing

    plan = plan_swing(PAPER_ROBOT, SPACING_M, torque_limit_nm=PAPER_ROBOT.motor.continuous_torque_nm)
    return plan, lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)


def python_run(plan, t_push: float, dv: np.ndarray) -> float:
    """Hand error (m) at T of the Python TvlqrTracker on the exact state, pushed at ``t_push``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from ..control.tvlqr import TvlqrTracker
    from ..kinematics import hand_position
    from ..model import build_swing_diagram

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
    x0 = np.zeros(SWING_STATE.size)
    x0[SWING_STATE.slice("q")] = SWING_STATE.read(plan.x[0], "q")
    plant.SetPositionsAndVelocities(pc, x0)
    t_k = round(t_push * 1000) / 1000  # on the 1 ms grid, as in the loop
    sim.AdvanceTo(t_k)
    x = plant.GetPositionsAndVelocities(pc).copy()
    x[SWING_STATE.slice("v")] += dv
    plant.SetPositionsAndVelocities(pc, x)
    sim.AdvanceTo(T)
    q = plant.GetPositions(pc)
    return float(np.linalg.norm(hand_position(PAPER_ROBOT, q) - plan.target_bar))


def mcu_run(plan, schedule, seed: int, baud: int, options=None, onboard: bool = False) -> dict:
    """One pushed swing of the firmware in the loop over a ``baud`` link; with ``options``
    (:class:`~brach_drake.hardware.link_mpc.LinkMpcOptions`) the link MPC patches the MCU's knots (its
    summary under ``link_mpc``); with ``onboard`` the MCU re-plans by itself."""
    from ..hardware.bridge import SilFirmware
    from ..hardware.in_the_loop import compare_runs, run_swing_in_the_loop
    from ..hardware.link_mpc import LinkMpc
    from ..hardware.session import OnboardMpc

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


def link_mpc_options(task: dict):
    """The task's :class:`~brach_drake.hardware.link_mpc.LinkMpcOptions`."""
    from ..hardware.link_mpc import LinkMpcOptions

    return LinkMpcOptions(grid_s=task["grid_s"], latency_s=task["latency_s"], baudrate=task["baud"],
                          terminal_cost=task["terminal_cost"])


def run_one(task: dict) -> dict:
    """Worker: one seed's push through every variant of ``task`` -> its row."""
    plan, schedule = pushed_plan()
    seed, variants, baud = task["seed"], task["variants"], task["baud"]
    t_push, dv = draw_push(seed)
    row = {"seed": seed, "push_time_s": t_push, "dv_radps": dv.tolist()}
    if "tvlqr" in variants:
        r = mcu_run(plan, schedule, seed, baud)
        row |= {"mcu_caught": r["caught"], "mcu_hand_error_m": r["hand_error_m"]}
    if "onboard" in variants:
        r = mcu_run(plan, schedule, seed, baud, onboard=True)
        row |= {"onboard_caught": r["caught"], "onboard_hand_error_m": r["hand_error_m"],
                "onboard_faults": r["faults"], "onboard_swing_tx_bytes_per_s": r["swing_tx_bytes_per_s"]}
    if "tvlqr+mpc" in variants:
        r = mcu_run(plan, schedule, seed, baud, link_mpc_options(task))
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
    if "python" in variants:
        py_err = python_run(plan, t_push, dv)
        row |= {"python_caught": py_err <= PAPER_ROBOT.capture_radius_m, "python_hand_error_m": py_err}
    return row


def summarize(rows: list[dict], variants, budget, options) -> dict:
    """The summary of the rows (one per seed) of ``variants``, with the link MPC's ``options`` and
    ``budget``."""
    summary: dict = {}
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
        if name in variants:
            summary[f"{key}_catch_rate"] = float(np.mean([r[f"{key}_caught"] for r in rows]))
            summary[f"{key}_caught"] = int(sum(r[f"{key}_caught"] for r in rows))
    if {"tvlqr", "python"} <= set(variants):
        summary["agree"] = int(sum(r["mcu_caught"] == r["python_caught"] for r in rows))
    if {"tvlqr", "tvlqr+mpc"} <= set(variants):
        summary["mpc_caught_tvlqr_missed"] = [r["seed"] for r in rows if r["mpc_caught"] > r["mcu_caught"]]
        summary["mpc_missed_tvlqr_caught"] = [r["seed"] for r in rows if r["mcu_caught"] > r["mpc_caught"]]
    if "tvlqr+mpc" in variants:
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
    return summary


def campaign_args(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> argparse.Namespace:
    """The campaign's flags (see the module docstring); exits 2 naming a bad one."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=seeds_arg, default=range(20), help="seeds: a count N or a range A:B")
    ap.add_argument("--variants", type=cli.names(VARIANTS), default=VARIANTS,
                    help=f"subset of {','.join(VARIANTS)}")
    ap.add_argument("--out", type=cli.out_file, default=default_out,
                    help=f"summary JSON (default {default_out}); the rows stream to its .jsonl")
    ap.add_argument("--baud", type=cli.integer(9600, 4_000_000), default=115200, help="link rate (bit/s)")
    grid = cli.real(0.0, 1.0, lo_open=True)
    ap.add_argument("--grid-s", type=grid, default=0.01, help="MPC patch grid (s)")
    ap.add_argument("--latency-s", type=cli.real(0.0, 1.0), default=0.05, help="MPC latency (s)")
    ap.add_argument("--terminal-cost", choices=TERMINAL_COSTS, default="hand", help="the MPC's terminal cost")
    add_sweep_arguments(ap, workers=1)
    ap.add_argument("--json", action="store_true", help="print only the summary as JSON")
    args = ap.parse_args(argv)
    if args.out.suffix == ".jsonl":
        ap.error(f"argument --out: {args.out}: the summary is JSON (.json); its rows go to the .jsonl")
    return args


def main(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> dict:
    """Run the campaign of ``argv``; returns its summary (with every row under ``runs``)."""
    from ..hardware.link_mpc import LinkMpc

    args = campaign_args(argv, default_out)
    common = {"variants": list(args.variants), "baud": args.baud, "grid_s": args.grid_s,
              "latency_s": args.latency_s, "terminal_cost": args.terminal_cost}
    options = link_mpc_options(common)
    plan, schedule = pushed_plan()
    budget = LinkMpc(plan, schedule, options=options).budget  # stops here if the link cannot carry it
    tasks = [dict(common, seed=s) for s in args.seeds]
    wall = time.perf_counter()
    load = os.getloadavg()
    stream = args.out.with_suffix(".jsonl")
    records = run_tasks(tasks, run_one, key=task_key, desc="seeds", **sweep_options(args, out=stream))
    failed = [r for r in records if "error" in r]
    if failed:
        raise ValueError(f"{len(failed)} of {len(records)} seeds failed (first: {failed[0]['error']}); "
                         f"rerun to retry them ({stream} keeps the finished ones)")
    rows = [{k: v for k, v in r.items() if k != "key"} for r in records]
    if not args.json:
        for row in rows:
            print(json.dumps({k: v for k, v in row.items() if k != "mpc_solve_times_s"}), flush=True)
    summary = {"seeds": f"{args.seeds.start}:{args.seeds.stop}", "variants": list(args.variants),
               "baud": args.baud, **summarize(rows, args.variants, budget, options)}
    summary |= {"wall_time_s": time.perf_counter() - wall, "load_average_at_start": list(load),
                "executor": args.scheduler or f"{args.workers} local worker processes", "runs": rows}
    write_json_atomic(args.out, with_provenance(summary))
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    return summary


__all__ = [
    "DEFAULT_OUT", "SPACING_M", "VARIANTS", "campaign_args", "draw_push", "link_mpc_options", "main",
    "mcu_run", "push_disturbance", "pushed_plan", "python_run", "run_one", "seeds_arg", "summarize",
]
