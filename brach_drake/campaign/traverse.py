"""The traverse campaign: seeded 5-swing traverses of the robot under one random push per swing, with
mass/inertia mismatch between the plant and the controller's model; the MPC retries a missed swing (at most
3 attempts), the other controllers' miss ends the traverse.

    python benchmarks/traverse_pushes.py [--controllers mpc,pid] [--seeds 0:40] [--force 2 6]
        [--mismatch 0.1] [--swings 5] [--spacing 0.4] [--robot FILE] [--plant FILE]
        [--workers 1 | --scheduler ADDRESS] [--true-state] [--out FILE.jsonl] [--fresh] [--wait] [--json]

Ladder: ``--swings`` + 2 bars at ``--spacing`` (default 0.4 m, the single-swing campaign's), one plan limited
to the motors' continuous torque (every swing of an equal-spacing ladder has the same geometry). Per swing k
of seed s one push on the swing hand (``--force`` N, 50-100 ms, random in-plane direction, starting in the
first 80 % of the swing, timed from its release, drawn from the seed sequence (s, k)); the plant's link
masses and in-plane inertias are the single-swing campaign's ``perturbed_robot(plant, s, --mismatch)``, the
controllers keep the model. The controllers read the MCU's state estimate (the one controller chain,
:data:`~brach_drake.control.chain.MCU_SENSING`: shoulder encoders in whole GM6020 counts, the IMU's gyro and
tilt, the 30 Hz observer, re-initialised at every role swap) and the swing torque reaches the plant 1 ms late,
as in the robustness campaign; ``--true-state`` gives them the true swing state without delay instead.
``--robot FILE`` / ``--plant FILE``: the controllers' model and the plant's nominal robot, as in
:mod:`brach_drake.campaign.robustness` (default the paper's robot).

One JSON line per (controller, seed) is streamed to ``--out`` (a rerun resumes); the summary goes to
``<out stem>.json`` next to it; ``--json`` prints it. ``--scheduler ADDRESS`` runs the traverses on a Dask
cluster.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from collections import Counter
from functools import lru_cache
from pathlib import Path

import numpy as np

from .. import cli
from ..control.chain import MCU_SENSING, TRUE_STATE
from ..control.wiring import CONTROLLERS
from ..disturbance import perturbed_robot, random_swing_pushes
from ..params import PAPER_ROBOT, Ladder, RobotParams
from ..provenance import with_provenance
from ..scripts import add_push_arguments
from ..sweep import add_sweep_arguments, run_tasks, sweep_options, task_key, write_json_atomic
from ..traverse import TraverseOptions, TraverseSimulator, plan_ladder
from .robots import add_robot_arguments, controller_robot, plant_robot, robot_fields
from .robustness import PUSH_WINDOW

SENSING = {"mcu": MCU_SENSING, "true_state": TRUE_STATE}
"""What the controllers read (a task's ``sensing``)."""
DEFAULT_OUT = Path("out/campaign/traverse_pushes.jsonl")
"""The traverse campaign's results stream (relative to the working directory)."""


@lru_cache(maxsize=4)
def traverse_plans(spacing_m: float, swings: int, robot: RobotParams = PAPER_ROBOT) -> tuple:
    """The traverse's plans on ``robot`` (one per worker process and ladder), within its motors' limit."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the planner's line search may overflow a trial
        return tuple(
            plan_ladder(robot, campaign_ladder(spacing_m, swings),
                        torque_limit_nm=robot.motor.continuous_torque_nm)
        )


def campaign_ladder(spacing_m: float, swings: int) -> Ladder:
    """``swings`` + 2 bars ``spacing_m`` apart."""
    return Ladder((spacing_m,) * (swings + 1))


def run_one(task: dict) -> dict:
    """Worker: one (controller, seed) traverse -> its record."""
    model = controller_robot(task)
    plans = traverse_plans(task["spacing_m"], task["swings"], model)
    plant = perturbed_robot(plant_robot(task), task["seed"], task["mismatch"])
    pushes = random_swing_pushes(
        task["seed"], [p.duration_s for p in plans], 1, tuple(task["force_n"]), PUSH_WINDOW
    )
    options = TraverseOptions(
        controller=task["controller"],
        controller_params=model,
        pushes=pushes,
        sensing=SENSING[task["sensing"]],
    )
    start = time.perf_counter()
    ladder = campaign_ladder(task["spacing_m"], task["swings"])
    r = TraverseSimulator(plant, ladder, list(plans), options).run()
    swings = []
    for s in r.swings:
        (push,) = pushes[s.index]
        swings.append(
            {
                "index": s.index,
                "caught": s.caught,
                "attempts": s.attempts,
                "early_misses": s.early_misses,
                "hand_error_m": s.hand_error_m,
                "duration_s": s.duration_s,
                "push_n": float(np.hypot(push.force_n[0], push.force_n[2])),
                "push_start_s": push.start_s,
            }
        )
    return {
        "controller": task["controller"],
        "seed": task["seed"],
        "completed": r.all_caught and len(r.swings) == task["swings"],
        "final_phase": r.phase_final.name,
        "max_attempts": r.max_attempts,
        "swings": swings,
        "sim_time_s": r.sim_time_s,
        "wall_time_s": time.perf_counter() - start,
    }


def summarize(records: list[dict], controllers) -> dict:
    """The campaign's summary (the ``--json`` object): per controller, traverses completed, swings caught
    on the first attempt and with retries (of the swings begun), the attempts histogram of the caught
    swings, and the failures (seed, swing, push)."""
    out = {}
    for name in controllers:
        rs = [r for r in records if r.get("controller") == name and "error" not in r]
        if not rs:
            continue
        swings = [s for r in rs for s in r["swings"]]
        caught_on = Counter(str(s["attempts"]) for s in swings if s["caught"])
        wall = np.array([r["wall_time_s"] for r in rs])
        sim = np.array([r["sim_time_s"] for r in rs])
        out[name] = {
            "num_traverses": len(rs),
            "completed_rate": float(np.mean([r["completed"] for r in rs])),
            "num_swings_begun": len(swings),
            "swings_caught_first_attempt": sum(1 for s in swings if s["caught"] and s["attempts"] == 1),
            "swings_caught_with_retries": sum(1 for s in swings if s["caught"] and s["attempts"] > 1),
            "swings_missed": sum(1 for s in swings if not s["caught"]),
            "caught_on_attempt": dict(sorted(caught_on.items())),
            "early_miss_reports": sum(s["early_misses"] for s in swings),
            "failures": [
                {
                    "seed": r["seed"],
                    "swing": s["index"],
                    "attempts": s["attempts"],
                    "hand_error_m": s["hand_error_m"],
                    "push_n": s["push_n"],
                    "push_start_s": s["push_start_s"],
                }
                for r in rs
                for s in r["swings"]
                if not s["caught"]
            ],
            "median_wall_time_s": float(np.median(wall)),
            "total_wall_time_s": float(wall.sum()),
            "wall_per_sim_s": float(wall.sum() / sim.sum()),
        }
    return {"controllers": out, "worker_errors": sum(1 for r in records if "error" in r)}


def campaign_args(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> argparse.Namespace:
    """The campaign's flags (see the module docstring), checked before any work; exits 2 naming a bad one."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--controllers",
        type=cli.names(CONTROLLERS),
        default=("mpc", "pid"),
        help=f"comma-separated, from {', '.join(CONTROLLERS)} (default mpc,pid)",
    )
    ap.add_argument(
        "--seeds", type=cli.seed_range, default=range(0, 40), help="seed range A:B (default 0:40)"
    )
    add_push_arguments(ap)
    ap.add_argument("--swings", type=cli.integer(1, 20), default=5, help="swings per traverse (default 5)")
    ap.add_argument("--spacing", type=cli.real(0.1, 0.6), default=0.4, help="bar spacing (m, default 0.4)")
    add_robot_arguments(ap)
    add_sweep_arguments(ap, workers=1)
    ap.add_argument(
        "--out",
        type=cli.out_file,
        default=default_out,
        help=f"streamed JSON-lines results (resumable; default {default_out})",
    )
    ap.add_argument(
        "--true-state",
        action="store_true",
        help="the controllers read the true swing state, no delay (default: the MCU's sensors and estimate)",
    )
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = ap.parse_args(argv)
    return args


def campaign_tasks(args: argparse.Namespace) -> list[dict]:
    """One task per (controller, seed); every option is a key field (the robots only when given)."""
    common = {
        "force_n": list(args.force),
        "mismatch": args.mismatch,
        "swings": args.swings,
        "spacing_m": args.spacing,
        "sensing": "true_state" if args.true_state else "mcu",
        **robot_fields(args),
    }
    return [dict(common, controller=c, seed=s) for c in args.controllers for s in args.seeds]


def main(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> dict:
    """Run the traverse campaign of ``argv`` (results stream default ``default_out``); returns its summary."""
    args = campaign_args(argv, default_out)
    tasks = campaign_tasks(args)
    start = time.perf_counter()
    records = run_tasks(tasks, run_one, key=task_key, desc="traverses", **sweep_options(args))
    result = summarize(records, args.controllers)
    result.update(
        seeds=[args.seeds.start, args.seeds.stop],
        swings_per_traverse=args.swings,
        spacing_m=args.spacing,
        push_force_range_n=list(args.force),
        push_window=PUSH_WINDOW,
        mass_inertia_mismatch=args.mismatch,
        controller_state=(
            "true swing state (no estimator, no actuator delay)"
            if args.true_state
            else "the MCU's estimate (encoders, IMU, 30 Hz observer) and 1 ms actuator delay"
        ),
        wall_time_s=time.perf_counter() - start,
        machine=platform.platform(),
        **robot_fields(args, summary=True),
        executor=args.scheduler or f"{args.workers} local worker processes",
    )
    summary_path = args.out.with_suffix(".json")
    write_json_atomic(summary_path, with_provenance(result), indent=2)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, s in result["controllers"].items():
            print(
                f"{name:8s} traverses completed {100 * s['completed_rate']:5.1f} % of {s['num_traverses']}; "
                f"swings begun {s['num_swings_begun']}: first attempt {s['swings_caught_first_attempt']}, "
                f"with retries {s['swings_caught_with_retries']}, missed {s['swings_missed']}; "
                f"caught on attempt {s['caught_on_attempt']}"
            )
        print(f"wrote {args.out} and {summary_path}")
    return result


__all__ = [
    "DEFAULT_OUT", "SENSING", "campaign_args", "campaign_ladder", "campaign_tasks", "main", "run_one",
    "summarize", "traverse_plans",
]
