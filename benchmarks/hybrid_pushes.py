"""Hybrid push campaign (not a test): continuous traverses and ricochetal leaps of the paper's robot in closed
loop (:mod:`brach_drake.hybrid.closed_loop`: MPC through the phases, the adaptive catch, the stop-and-go
fallback) under one random push per swing, with mass/inertia mismatch between the plant and the controller.

    python benchmarks/hybrid_pushes.py --mode continuous|ricochetal [--seeds 0:50] [--force 2 6]
        [--mismatch 0.1] [--bars 5] [--spacing 0.3] [--leap 0.7] [--open-loop]
        [--workers 2 | --scheduler ADDRESS] [--out benchmarks/results/hybrid_pushes_<mode>.jsonl] [--fresh]
        [--wait] [--json]

The robustness campaign's disturbance models (``benchmarks/robustness.py``): per swing k of seed s one push
on the swing hand (``--force`` N, 50-100 ms, random in-plane direction, starting within the first 80 % of
the swing's planned duration, drawn from the seed sequence (s, k) by
:func:`~brach_drake.disturbance.random_swing_pushes`), and the plant's link masses and in-plane inertias
scaled by U(1 -+ ``--mismatch``) (:func:`~brach_drake.disturbance.perturbed_robot`); the controller keeps
the nominal robot. A "swing" is the motion from one bar to the next: a continuous swing, or the leap's
swing and flight. The controller reads the shoulder encoders in whole GM6020 counts and drives the plant
1 ms late (the campaign's :class:`~brach_drake.control.chain.SensingOptions`).

``continuous``: ``--bars`` bars ``--spacing`` apart, one continuous plan from bar 1 (:data:`CONTINUOUS`).
``ricochetal``: the leap from the 0.4 m start to the bar ``--leap`` ahead (:data:`RICOCHETAL`). The limits
(all in the JSON's ``limits``): the plans keep the library's 1 cm bar clearance
(:data:`~brach_drake.hybrid.clearance.DEFAULT_BAR_CLEARANCE_M`) and, with ``--planner-speed-line on`` (the
continuous default), the motors' torque-speed line; the 0.7 m leap from the 0.4 m start does not plan
under the line (``docs/beyond.md``), so the ricochetal default is ``off`` (the torque box alone in the
planner). The simulated motors (:class:`~brach_drake.hybrid.motors.ShoulderMotors`) apply the plant
robot's torque-speed line (``--motor-speed-line off``: the continuous torque alone, for comparison with the
runs before the line), and every plan, re-plan and run is checked for link-bar contact (a
contact fails the run; ``contacts`` counts them). ``--release planned``: the leap releases at the plan's
time instead of the adaptive release (``HybridMpcOptions.adaptive_release``). ``--open-loop``: the plan's
TVLQR with the gripper closing and the hand letting go at the planned times and no re-plan or fallback
(the baseline). ``success_rate``: the fraction of runs with every catch of the traverse or the leap and no
contact (a continuous traverse may recover a miss by its stop-and-go fallback;
``success_rate_without_fallback`` counts only runs with none).

One JSON line per seed is streamed to ``--out`` (a rerun resumes; every option is a key field); the summary
goes to ``<out stem>.json`` next to it (with provenance); ``--json`` prints it.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.control.chain import SensingOptions
from brach_drake.disturbance import perturbed_robot, random_swing_pushes
from brach_drake.hybrid.clearance import DEFAULT_BAR_CLEARANCE_M
from brach_drake.hybrid.closed_loop import HybridMpcOptions, simulate_closed_loop
from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem, plan_continuous
from brach_drake.hybrid.ricochetal import RicochetalOptions, plan_ricochetal, ricochetal_problem
from brach_drake.multiphase import MultiPhaseOptions
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.provenance import with_provenance
from brach_drake.scripts import add_push_arguments
from brach_drake.sweep import (
    add_sweep_arguments,
    read_results,
    run_tasks,
    sweep_options,
    task_key,
    write_json_atomic,
)

MODES = ("continuous", "ricochetal")
RESULTS = Path(__file__).parent / "results"
PUSH_WINDOW = 0.8
"""Pushes start within this fraction of the swing's planned duration (as in ``benchmarks/robustness.py``)."""
CONTINUOUS = ContinuousOptions(swing_steps=50)
RICOCHETAL = RicochetalOptions(swing_steps=60, flight_steps=20, swing_time_bounds_s=(0.2, 1.2))
"""The campaigns' plans: the library's limits (the speed line and the bar clearance), coarser grids, and
for the leap a one-swing plan from zero torques (its swing at most 1.2 s: the pumping leaps of
:func:`~brach_drake.hybrid.ricochetal.plan_ricochetal` are not in these campaigns); the speed line is
switched by ``--planner-speed-line`` (:func:`_plan`)."""
PLANNER_SPEED_LINE = {"continuous": True, "ricochetal": False}
"""``--planner-speed-line``'s default per mode (the 0.7 m leap does not plan under the line)."""


def ladder_of(task: dict) -> tuple[Ladder, int]:
    """The task's ladder and the bar the plan starts from."""
    if task["mode"] == "continuous":
        return Ladder((task["spacing_m"],) * (task["bars"] - 1)), 1
    return Ladder((RICOCHETAL.previous_spacing_m, task["leap_m"])), 1


@lru_cache(maxsize=4)
def _plan(mode: str, bars: int, spacing_m: float, leap_m: float, speed_line: bool,
          leap_plan: str = "one-swing"):
    """(problem, plan) of the task's motion, planned for the nominal robot (one per worker process); a plan
    that does not converge or passes through a bar is refused. ``leap_plan`` "pumping": the library's leap
    (:func:`~brach_drake.hybrid.ricochetal.plan_ricochetal` with its default options: pumping first
    guesses, the swing up to 3 s)."""
    if mode == "continuous":
        ladder, options = Ladder((spacing_m,) * (bars - 1)), replace(CONTINUOUS, speed_limit=speed_line)
        problem = continuous_problem(PAPER_ROBOT, ladder, options)
        plan = plan_continuous(PAPER_ROBOT, ladder, options)
    elif leap_plan == "pumping":
        options = RicochetalOptions(speed_limit=speed_line)
        problem = ricochetal_problem(PAPER_ROBOT, leap_m, options)
        plan = plan_ricochetal(PAPER_ROBOT, leap_m, options)
    else:
        options = replace(RICOCHETAL, speed_limit=speed_line)
        problem = ricochetal_problem(PAPER_ROBOT, leap_m, options)
        plan = problem.solve(None, MultiPhaseOptions(max_iterations=options.max_iterations))
    if not plan.success or not plan.min_bar_clearance_m > 0:
        raise RuntimeError(f"hybrid_pushes: the {mode} plan did not converge ({plan.message}; "
                           f"bar clearance {plan.min_bar_clearance_m:.4f} m)")
    return problem, plan


def segments(plan) -> tuple[np.ndarray, np.ndarray]:
    """(start times, durations) (s) of the plan's swings: from the start or a catch to the next catch."""
    ends = [float(p.t[-1]) for p in plan.phases if p.spec.catch_bar is not None]
    starts = [0.0, *ends[:-1]]
    return np.array(starts), np.array(ends) - np.array(starts)


def task_pushes(task: dict, plan) -> tuple:
    """One push per swing, timed from the swing's planned start (world time)."""
    starts, durations = segments(plan)
    per_swing = random_swing_pushes(task["seed"], durations, 1, tuple(task["force_n"]), PUSH_WINDOW)
    return tuple(replace(p, start_s=p.start_s + s0) for ps, s0 in zip(per_swing, starts, strict=True)
                 for p in ps)


def run_one(task: dict) -> dict:
    """Worker: one seed's traverse or leap -> its record."""
    problem, plan = _plan(task["mode"], task["bars"], task["spacing_m"], task["leap_m"],
                          task["planner_speed_line"], task.get("leap_plan", "one-swing"))
    ladder, start_bar = ladder_of(task)
    plant = perturbed_robot(PAPER_ROBOT, task["seed"], task["mismatch"])
    pushes = task_pushes(task, plan)
    closed = not task["open_loop"]
    options = HybridMpcOptions(rate_hz=task["mpc_rate_hz"], latency_s=task["mpc_latency_s"],
                               max_iterations=task["mpc_iterations"], replan=closed, adaptive_catch=closed,
                               fallback=closed, adaptive_release=closed and task["release"] == "adaptive")
    start = time.perf_counter()
    r = simulate_closed_loop(problem, plan, ladder, start_bar, options, plant_params=plant, pushes=pushes,
                             sensing=SensingOptions(actuator_delay_s=task["delay_s"]),
                             motor_speed_limit=task["motor_speed_line"])
    return {
        "mode": task["mode"],
        "seed": task["seed"],
        "push_n": [float(np.linalg.norm(p.force_n)) for p in pushes],
        "push_start_s": [p.start_s for p in pushes],
        "completed": r.completed,
        "completed_without_fallback": r.completed_without_fallback,
        "stage": r.stage,
        "fallbacks": r.fallbacks,
        "catches": [{"bar": c.bar, "hand": c.hand, "time_s": c.time_s, "caught": c.caught,
                     "gap_m": None if not np.isfinite(c.gap_m) else c.gap_m} for c in r.catches],
        "replans": r.replans,
        "rejected_replans": r.rejected,
        "contact": None if r.contact is None else {"time_s": r.contact.time_s, "link": r.contact.link,
                                                   "bar": r.contact.bar, "gap_m": r.contact.gap_m},
        "min_bar_clearance_m": r.min_bar_clearance_m,
        "plan_min_bar_clearance_m": plan.min_bar_clearance_m,
        "release_s": r.release_s,
        "planned_release_s": next((float(p.t[-1]) for p in plan.phases if p.spec.event == "release"), None),
        "solve_times_s": r.solve_times_s,
        "wall_time_s": time.perf_counter() - start,
    }


def summarize(records: list[dict], latency_s: float) -> dict:
    rs = [r for r in records if "error" not in r]
    out = {"num_runs": len(rs), "worker_errors": len(records) - len(rs)}
    if not rs:
        return out
    gaps = [c["gap_m"] for r in rs for c in r["catches"] if c["caught"] and c["gap_m"] is not None]
    out.update(
        success_rate=float(np.mean([r["completed"] for r in rs])),
        success_rate_without_fallback=float(np.mean([r["completed_without_fallback"] for r in rs])),
        mean_fallbacks=float(np.mean([r["fallbacks"] for r in rs])),
        failed_seeds=[r["seed"] for r in rs if not r["completed"]],
        median_catch_gap_m=float(np.median(gaps)) if gaps else None,
        replans_accepted=int(sum(r["replans"] for r in rs)),
        replans_rejected=int(sum(r["rejected_replans"] for r in rs)),
        contacts=int(sum(r["contact"] is not None for r in rs)),
        contact_seeds=[r["seed"] for r in rs if r["contact"] is not None],
        min_bar_clearance_m=float(min(r["min_bar_clearance_m"] for r in rs)),
        plan_min_bar_clearance_m=float(min(r["plan_min_bar_clearance_m"] for r in rs)),
    )
    shifts = [r["release_s"] - r["planned_release_s"] for r in rs
              if r.get("release_s") is not None and r.get("planned_release_s") is not None]
    if shifts:
        out["release_shift_s"] = {"median": float(np.median(shifts)), "min": float(np.min(shifts)),
                                  "max": float(np.max(shifts))}
    solve = np.array([s for r in rs for s in r["solve_times_s"]])
    if solve.size:
        out["solve_time_s"] = {"median": float(np.median(solve)), "p95": float(np.percentile(solve, 95)),
                               "max": float(solve.max()), "count": int(solve.size),
                               "fraction_over_latency": float(np.mean(solve > latency_s))}
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=MODES, required=True, help="continuous traverse or ricochetal leap")
    ap.add_argument("--seeds", type=cli.seed_range, default=range(0, 50),
                    help="seed range A:B (default 0:50)")
    add_push_arguments(ap)
    ap.add_argument("--delay-s", type=cli.real(0.0, 0.01), default=1e-3,
                    help="actuator delay (s, whole ms, default 0.001)")
    ap.add_argument("--bars", type=cli.integer(3, 12), default=5, help="continuous: bars (default 5)")
    ap.add_argument("--spacing", type=cli.real(0.1, 0.6), default=0.3, help="continuous: bar spacing (m)")
    ap.add_argument("--leap", type=cli.real(0.3, 1.0), default=0.7, help="ricochetal: leap distance (m)")
    ap.add_argument("--open-loop", action="store_true",
                    help="the plan's TVLQR and planned close time, no re-plan or fallback (baseline)")
    ap.add_argument("--planner-speed-line", choices=("on", "off"), default=None,
                    help="the motors' torque-speed line in the plans (default: on for continuous, off for "
                    "ricochetal, where the 0.7 m leap does not plan under it)")
    ap.add_argument("--motor-speed-line", choices=("on", "off"), default="on",
                    help="the simulated motors' torque-speed line (default on; off: the continuous torque "
                    "alone, an ideal motor, for comparison with runs before the line)")
    ap.add_argument("--leap-plan", choices=("one-swing", "pumping"), default="one-swing",
                    help="ricochetal: the one-swing leap from zero torques (default; swing <= 1.2 s) or the "
                    "library's pumping leap (plan_ricochetal's defaults; with --planner-speed-line on)")
    ap.add_argument("--release", choices=("adaptive", "planned"), default="adaptive",
                    help="ricochetal: release at the predicted best time (default) or the planned time")
    ap.add_argument("--mpc-rate", type=cli.real(1.0, 1000.0), default=HybridMpcOptions().rate_hz,
                    help="re-plan rate (Hz)")
    ap.add_argument("--mpc-latency-s", type=cli.real(0.0, 1.0), default=HybridMpcOptions().latency_s,
                    help="a re-plan drives from its state's time plus this (s)")
    ap.add_argument("--mpc-iterations", type=cli.integer(1, 100), default=HybridMpcOptions().max_iterations,
                    help="iLQR iterations per re-plan")
    add_sweep_arguments(ap, workers=2)
    ap.add_argument("--out", type=cli.out_file, default=None,
                    help="streamed JSON-lines results (resumable; default "
                    "results/hybrid_pushes_<mode>.jsonl)")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--summary-only", action="store_true",
                    help="summarize the records of these tasks already in --out (e.g. of a sweep still "
                    "running) without running any; the summary says how many of the seeds it has")
    args = ap.parse_args(argv)
    try:
        HybridMpcOptions(rate_hz=args.mpc_rate, latency_s=args.mpc_latency_s,
                         max_iterations=args.mpc_iterations)
        SensingOptions(actuator_delay_s=args.delay_s)
    except ValueError as err:
        ap.error(str(err))
    out = args.out or RESULTS / f"hybrid_pushes_{args.mode}.jsonl"
    common = {
        "mode": args.mode,
        "force_n": list(args.force),
        "mismatch": args.mismatch,
        "delay_s": args.delay_s,
        "bars": args.bars if args.mode == "continuous" else 0,
        "spacing_m": args.spacing if args.mode == "continuous" else 0.0,
        "leap_m": args.leap if args.mode == "ricochetal" else 0.0,
        "open_loop": args.open_loop,
        "planner_speed_line": (PLANNER_SPEED_LINE[args.mode] if args.planner_speed_line is None
                               else args.planner_speed_line == "on"),
        "release": args.release if args.mode == "ricochetal" else "none",
        **({"leap_plan": args.leap_plan} if args.leap_plan != "one-swing" else {}),  # old records' keys kept
        "motor_speed_line": args.motor_speed_line == "on",
        "mpc_rate_hz": args.mpc_rate,
        "mpc_latency_s": args.mpc_latency_s,
        "mpc_iterations": args.mpc_iterations,
    }
    tasks = [dict(common, seed=s) for s in args.seeds]
    start = time.perf_counter()
    if args.summary_only:
        wanted = {task_key(t) for t in tasks}
        records = [r for r in read_results(out, repair=False) if r.get("key") in wanted]
        summary_path = out.with_name(out.stem + "_partial.json")
    else:
        records = run_tasks(tasks, run_one, key=task_key, desc=args.mode, **sweep_options(args, out))
        summary_path = out.with_suffix(".json")
    result = summarize(records, args.mpc_latency_s)
    result.update(
        common,
        limits={"planner_speed_line": common["planner_speed_line"],
                "planner_bar_clearance_m": DEFAULT_BAR_CLEARANCE_M,
                "motor_speed_line": common["motor_speed_line"],
                "contact_check": "every plan, re-plan and simulated sample"},
        seeds=[args.seeds.start, args.seeds.stop],
        seeds_run=len(records),
        wall_time_s=time.perf_counter() - start,
        machine=platform.platform(),
    )
    write_json_atomic(summary_path, with_provenance(result), indent=2)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.mode}: {100 * result.get('success_rate', float('nan')):.1f} % complete "
              f"({result['num_runs']} runs); wrote {out} and {summary_path}")
    return result


if __name__ == "__main__":
    cli.run(main)
