"""The robustness campaign: seeded swings of the robot under one random push each, with mass/inertia mismatch
between plant and controller model, GM6020 encoder quantization (8192 counts/rev), the IMU-based state
estimate and an actuator delay, for every controller; the gripper closes at the predicted nearest approach,
and the MPC retries after a miss.

    brach-drake campaign [--controllers pid,pid_iol,tvlqr,mpc,oracle,mcu] [--seeds 0:200]
        [--force 2 6] [--push-body arm_right] [--mismatch 0.1] [--delay-s 0.001] [--spacing 0.4]
        [--robot FILE] [--plant FILE] [--board sil|pil] [--workers 2 | --scheduler ADDRESS]
        [--out FILE.jsonl]
        [--plots DIR] [--fresh] [--wait] [--json]

(``python benchmarks/robustness.py`` is the same command, its results under ``benchmarks/results/``.)

``oracle`` is the MPC given the plant's true model and state, with no delay or compute latency. ``mcu`` is
the host-built firmware in lockstep with the Drake plant
(:func:`~brach_drake.hardware.in_the_loop.run_swing_in_the_loop`): its onboard EKF and iLQR MPC along the
uploaded TVLQR knots (Drake's LQR gains),
the same perturbed plant, push, encoder counts and actuator delay, its IMU the bridge's ICM-20602 model
seeded per seed; the firmware closes the gripper itself at its predicted nearest approach, and swings back
and retries after a miss; each closing counts as a catch as in the simulation (the gripper centre within the
capture radius when the closing ends). ``--board pil`` runs the mcu's ARM build on an emulated Cortex-M4F
(QEMU, :class:`~brach_drake.hardware.pil.PilFirmware`) instead of the host build: minutes per seed, for a
few seeds.

``--robot FILE`` (a robot file, :mod:`brach_drake.identify.robot_file`) is the controllers' model: the swing
is planned on it, the controllers' gains and MPC use it, and the MCU gets it in its HELLO. The plant is
``--plant FILE`` (default: the ``--robot`` robot, else the paper's) with each seed's mass/inertia mismatch;
``--robot identified.json --plant true.json`` runs an identified model against the robot it came from.

One JSON line per (controller, seed) is streamed to ``--out`` (a rerun resumes; the file is locked while a
run uses it); the summary goes to ``<out stem>.json`` next to it; ``--json`` prints it. ``--scheduler
ADDRESS`` runs the swings on a Dask cluster instead of ``--workers`` local processes.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from .. import cli
from ..control.catch import CatchParams
from ..control.chain import SensingOptions
from ..control.mpc import MpcOptions
from ..control.robust_swing import SWING_CONTROLLERS, RobustSwingOptions, simulate_robust_swing
from ..control.tvlqr import lqr_gain_schedule
from ..control.wiring import SwingControllerOptions
from ..disturbance import perturbed_robot, random_pushes
from ..params import PAPER_ROBOT, RobotParams
from ..planning import SwingPlan, plan_swing
from ..provenance import with_provenance
from ..replan import TERMINAL_COSTS
from ..scripts import add_push_arguments
from ..sweep import add_sweep_arguments, run_tasks, sweep_options, task_key, write_json_atomic
from .robots import add_robot_arguments, controller_robot, plant_robot, robot_fields

CAMPAIGN_CONTROLLERS = (*SWING_CONTROLLERS, "oracle", "mcu")
BOARDS = ("sil", "pil")
"""The ``mcu`` controller's firmware builds: the host build, or the ARM build in QEMU."""
MCU_TAIL_S = 3.0
"""How long the in-the-loop run may go on after T (s): past the firmware's last retry (2 retries of 1.6 T
and their closings); a run stops 0.05 s after the firmware's swing ended."""
PUSH_BODIES = ("arm_right", "arm_left", "body")
PUSH_WINDOW = 0.8
"""Pushes start within this fraction of the swing's planned duration."""
DEFAULT_OUT = Path("out/campaign/robustness.jsonl")
"""``brach-drake campaign``'s results stream (relative to the working directory)."""


def perturbed_plant(seed: int, spread: float, robot: RobotParams = PAPER_ROBOT) -> RobotParams:
    """``robot`` with each link's mass and in-plane inertia scaled by U(1 - spread, 1 + spread)."""
    return perturbed_robot(robot, seed, spread)


@lru_cache(maxsize=4)
def campaign_plan(spacing: float, robot: RobotParams = PAPER_ROBOT) -> SwingPlan:
    """The swing all controllers track, planned on ``robot`` within its motors' limit (one per worker
    process)."""
    return plan_swing(robot, spacing, torque_limit_nm=robot.motor.continuous_torque_nm)


def swing_pushes(task: dict, duration_s: float):
    """The seed's one push (``task``: seed, force_n, push_body) in the first 80 % of the swing."""
    body = task["push_body"]
    return random_pushes(
        task["seed"],
        PUSH_WINDOW * duration_s,
        1,
        tuple(task["force_n"]),
        body=body,
        frame="hand_right" if body == "arm_right" else None,
    )


@lru_cache(maxsize=4)
def _schedule(spacing: float, robot: RobotParams):
    """The TVLQR knots uploaded to the MCU: Drake's LQR gains along the plan with the campaign's weights."""
    return lqr_gain_schedule(campaign_plan(spacing, robot), SwingControllerOptions().tvlqr_weights)


def mcu_swing(task: dict, plant: RobotParams, pushes) -> tuple[dict, dict]:
    """One swing of the MCU alone (:func:`~brach_drake.hardware.in_the_loop.onboard_catch_swing`) with the
    campaign's plan, TVLQR knots, sensing and delay, planned on the controllers' robot: (its run, its
    catch)."""
    from ..hardware.in_the_loop import onboard_catch_swing

    robot = controller_robot(task)
    return onboard_catch_swing(
        campaign_plan(task["spacing_m"], robot),
        _schedule(task["spacing_m"], robot),
        plant,
        pushes,
        seed=task["seed"],
        counts_per_rev=SensingOptions().sensors.counts_per_rev,
        actuator_delay_s=task["delay_s"],
        closing_time_s=CatchParams().closing_time_s,
        tail_s=MCU_TAIL_S,
        params=robot,
        board=task.get("board", "sil"),
    )


def run_mcu(task: dict, plant: RobotParams, pushes) -> dict:
    """Worker for ``mcu``: :func:`mcu_swing` -> its record."""
    start = time.perf_counter()
    run, c = mcu_swing(task, plant, pushes)
    return {
        "controller": "mcu",
        "seed": task["seed"],
        "push_n": float(np.linalg.norm(pushes[0].force_n)),
        "push_start_s": pushes[0].start_s,
        "final_distance_m": c["final_distance_m"],
        "caught_first_attempt": bool(c["caught_first_attempt"]),
        "caught": bool(c["caught"]),  # on some attempt: the firmware's own swing-back retries
        "attempts": c["attempts"],
        "misses": c["attempts"] - 1 if c["caught"] else c["attempts"],
        "close_command_s": c["close_command_s"],
        "close_commands_s": c["close_commands_s"],
        "gaps_m": c["gaps_m"],
        "faults": run["faults"],
        "solve_times_s": [],
        "wall_time_s": time.perf_counter() - start,
    }


def run_one(task: dict) -> dict:
    """Worker: one (controller, seed) swing -> its record."""
    plan = campaign_plan(task["spacing_m"], controller_robot(task))
    plant = perturbed_plant(task["seed"], task["mismatch"], plant_robot(task))
    pushes = swing_pushes(task, plan.duration_s)
    name = task["controller"]
    if name == "mcu":
        return run_mcu(task, plant, pushes)
    controller_options = SwingControllerOptions(
        tvlqr_gains=task["tvlqr_gains"],
        mpc=MpcOptions(
            rate_hz=task["mpc_rate_hz"],
            latency_s=task["mpc_latency_s"],
            max_iterations=task["mpc_iterations"],
            terminal_cost=task["mpc_terminal_cost"],
        ),
    )
    options = RobustSwingOptions(
        controller="mpc" if name == "oracle" else name,
        controller_options=controller_options,
        sensing=SensingOptions(
            actuator_delay_s=task["delay_s"], estimator_bandwidth_hz=task["estimator_bandwidth_hz"]
        ),
        oracle=name == "oracle",
    )
    start = time.perf_counter()
    r = simulate_robust_swing(plant, plan, pushes, options)
    return {
        "controller": name,
        "seed": task["seed"],
        "push_n": float(np.linalg.norm(pushes[0].force_n)),
        "push_start_s": pushes[0].start_s,
        "final_distance_m": r.final_distance_m,
        "caught_first_attempt": r.caught_first_attempt,
        "caught": r.caught,
        "attempts": r.attempts,
        "misses": r.misses,
        "solve_times_s": list(r.solve_times_s),
        "wall_time_s": time.perf_counter() - start,
    }


def summarize(records: list[dict], controllers, radius_m: float, latency_s: float | None = None) -> dict:
    """The campaign's summary (the ``--json`` object); with the MPC's fixed ``latency_s``, also the fraction
    of its solves that took longer (the latency model is honest only if that is small)."""
    out, solve = {}, []
    for name in controllers:
        rs = [r for r in records if r.get("controller") == name and "error" not in r]
        if not rs:
            continue
        d = np.array([r["final_distance_m"] for r in rs])
        out[name] = {
            "num_swings": len(rs),
            "success_rate": float(np.mean([r["caught_first_attempt"] for r in rs])),
            "success_rate_with_retries": float(np.mean([r["caught"] for r in rs])),
            "median_final_distance_m": float(np.median(d)),
            "p90_final_distance_m": float(np.percentile(d, 90)),
            "max_final_distance_m": float(d.max()),
            "mean_attempts": float(np.mean([r["attempts"] for r in rs])),
        }
        if name == "mpc":
            solve = [s for r in rs for s in r["solve_times_s"]]
    errors = sum(1 for r in records if "error" in r)
    result = {
        "num_swings": int(max((v["num_swings"] for v in out.values()), default=0)),
        "controllers": out,
        "capture_radius_m": radius_m,
        "worker_errors": errors,
    }
    if solve:
        result["mpc_solve_time_s"] = {
            "median": float(np.median(solve)),
            "p95": float(np.percentile(solve, 95)),
            "max": float(np.max(solve)),
            "count": len(solve),
        }
        if latency_s is not None:
            over = float(np.mean(np.asarray(solve) > latency_s))
            result["mpc_solve_time_s"]["fraction_over_latency"] = over
    return result


def plot(records: list[dict], controllers, radius_m: float, folder: Path) -> None:
    """Success (first attempt and with retries) against push magnitude, and final-distance histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    edges = np.arange(0.0, 10.01, 1.0)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in controllers:
        rs = [r for r in records if r.get("controller") == name and "error" not in r]
        f = np.array([r["push_n"] for r in rs])
        ok = np.array([r["caught_first_attempt"] for r in rs], float)
        centers, rates = [], []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            m = (f >= lo) & (f < hi)
            if m.sum():
                centers.append(0.5 * (lo + hi))
                rates.append(100 * ok[m].mean())
        ax.plot(centers, rates, "o-", label=name)
    ax.set_xlim(0, 10)
    ax.set_xlabel("push magnitude (N)")
    ax.set_ylabel("caught on the first attempt (%)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "success_vs_push.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(len(controllers), 1, sharex=True, figsize=(7, 1.6 * len(controllers) + 0.8))
    axes = np.atleast_1d(axes)
    bins = np.linspace(0, 100, 41)
    for ax, name in zip(axes, controllers, strict=True):
        d = [
            1000 * r["final_distance_m"] for r in records if r.get("controller") == name and "error" not in r
        ]
        ax.hist(np.clip(d, 0, 100), bins=bins)
        ax.axvline(1000 * radius_m, color="k", ls="--")
        ax.set_ylabel(name)
    axes[-1].set_xlabel("final distance from the bar, first attempt (mm; clipped at 100)")
    fig.tight_layout()
    fig.savefig(folder / "final_distance_hist.png", dpi=120)
    plt.close(fig)


def campaign_args(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> argparse.Namespace:
    """The campaign's flags (see the module docstring), checked before any work; exits 2 naming a bad one."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--controllers",
        type=cli.names(CAMPAIGN_CONTROLLERS),
        default=CAMPAIGN_CONTROLLERS,
        help=f"comma-separated, from {', '.join(CAMPAIGN_CONTROLLERS)} (default all)",
    )
    ap.add_argument(
        "--seeds", type=cli.seed_range, default=range(0, 200), help="seed range A:B (default 0:200)"
    )
    add_push_arguments(ap)
    ap.add_argument(
        "--push-body",
        choices=PUSH_BODIES,
        default="arm_right",
        help="body pushed (arm_right: at the swing hand; others at the body origin)",
    )
    ap.add_argument(
        "--delay-s",
        type=cli.real(0.0, 0.01),
        default=1e-3,
        help="actuator delay (s, whole ms, default 0.001)",
    )
    ap.add_argument("--spacing", type=cli.real(0.1, 0.6), default=0.4, help="bar spacing (m)")
    ap.add_argument(
        "--tvlqr-gains",
        choices=("lqr", "ilqr"),
        default="lqr",
        help="TVLQR gain source: Drake's FHLQR with tracking weights (default) or the plan's iLQR K",
    )
    ap.add_argument(
        "--estimator-bandwidth-hz",
        type=cli.real(0.1, 47.0),
        default=30.0,
        help="bandwidth of the state estimate's rate observer (Hz, default 30)",
    )
    ap.add_argument("--mpc-rate", type=cli.real(1.0, 1000.0), default=50.0, help="MPC re-plan rate (Hz)")
    ap.add_argument(
        "--mpc-latency-s",
        type=cli.real(0.0, 1.0),
        default=0.01,
        help="MPC fixed compute latency (s, whole ms, default 0.01)",
    )
    ap.add_argument(
        "--mpc-terminal-cost",
        choices=TERMINAL_COSTS,
        default="hand",
        help="the re-plans' terminal cost: the hand's distance from the bar (default) or the paper's Qf",
    )
    ap.add_argument(
        "--mpc-iterations",
        type=cli.integer(1, 100),
        default=10,
        help="iLQR iterations per re-plan (default 10)",
    )
    ap.add_argument(
        "--board",
        choices=BOARDS,
        default="sil",
        help="the mcu controller's firmware: the host build (sil, default) or the ARM build on an emulated "
        "Cortex-M4F in QEMU (pil: minutes per seed, for a few seeds)",
    )
    add_robot_arguments(ap)
    add_sweep_arguments(ap, workers=2)
    ap.add_argument(
        "--out",
        type=cli.out_file,
        default=default_out,
        help=f"streamed JSON-lines results (resumable; default {default_out})",
    )
    ap.add_argument("--plots", type=cli.out_dir, default=None, help="folder for the plots")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = ap.parse_args(argv)
    if abs(args.delay_s * 1000 - round(args.delay_s * 1000)) > 1e-9:
        ap.error(f"argument --delay-s: {args.delay_s} must be a whole number of ms")
    if "mcu" in args.controllers and args.tvlqr_gains != "lqr":
        ap.error(f"argument --tvlqr-gains: {args.tvlqr_gains!r}: the mcu controller takes only lqr gains")
    try:
        MpcOptions(rate_hz=args.mpc_rate, latency_s=args.mpc_latency_s, max_iterations=args.mpc_iterations)
    except ValueError as err:
        ap.error(f"argument --mpc-rate/--mpc-latency-s/--mpc-iterations: {err}")
    return args


def campaign_tasks(args: argparse.Namespace) -> list[dict]:
    """One task per (seed, controller). Every option is a key field: a resumed run reuses only records of
    the same settings (the robots only when given, so the default's keys stay those of earlier runs)."""
    common = {
        "force_n": list(args.force),
        "push_body": args.push_body,
        "mismatch": args.mismatch,
        "delay_s": args.delay_s,
        "spacing_m": args.spacing,
        "tvlqr_gains": args.tvlqr_gains,
        "estimator_bandwidth_hz": args.estimator_bandwidth_hz,
        "mpc_rate_hz": args.mpc_rate,
        "mpc_latency_s": args.mpc_latency_s,
        "mpc_iterations": args.mpc_iterations,
        "mpc_terminal_cost": args.mpc_terminal_cost,
        **robot_fields(args),
    }
    # the board only when not the default, so the default's keys stay those of earlier runs
    board = {"board": args.board} if args.board != "sil" else {}
    return [dict(common, controller=c, seed=s, **(board if c == "mcu" else {}))
            for s in args.seeds for c in args.controllers]


def main(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> dict:
    """Run the campaign of ``argv`` (results stream default ``default_out``); returns its summary."""
    args = campaign_args(argv, default_out)
    tasks = campaign_tasks(args)
    robot = controller_robot(tasks[0])
    start = time.perf_counter()
    records = run_tasks(tasks, run_one, key=task_key, desc="swings", **sweep_options(args))
    result = summarize(records, args.controllers, robot.capture_radius_m, args.mpc_latency_s)
    result.update(
        seeds=[args.seeds.start, args.seeds.stop],
        push_force_range_n=list(args.force),
        push_body=args.push_body,
        mass_inertia_mismatch=args.mismatch,
        actuator_delay_s=args.delay_s,
        spacing_m=args.spacing,
        encoder_counts_per_rev=SensingOptions().sensors.counts_per_rev,
        wall_time_s=time.perf_counter() - start,
        machine=platform.platform(),
        **robot_fields(args, summary=True),
        mcu_board=args.board,
        executor=args.scheduler or f"{args.workers} local worker processes",
    )
    summary_path = args.out.with_suffix(".json")
    write_json_atomic(summary_path, with_provenance(result), indent=2)
    if args.plots is not None:
        plot(records, args.controllers, robot.capture_radius_m, args.plots)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, s in result["controllers"].items():
            print(
                f"{name:8s} first attempt {100 * s['success_rate']:5.1f} %, with retries "
                f"{100 * s['success_rate_with_retries']:5.1f} %, "
                f"median {1000 * s['median_final_distance_m']:.1f} mm,"
                f" p90 {1000 * s['p90_final_distance_m']:.1f} mm"
            )
        print(f"wrote {args.out} and {summary_path}")
    return result


__all__ = [
    "BOARDS", "CAMPAIGN_CONTROLLERS", "DEFAULT_OUT", "MCU_TAIL_S", "PUSH_BODIES", "PUSH_WINDOW",
    "campaign_args", "campaign_plan", "campaign_tasks", "main", "mcu_swing", "perturbed_plant", "plot",
    "run_mcu", "run_one", "summarize", "swing_pushes",
]
