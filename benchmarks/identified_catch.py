"""The catch with a plan on the identified robot against the nominal plan, on hidden robots.

Per hidden robot (``identify.hidden.hidden_robot`` of each seed) and per log length (``--cycles``, 4 s
periods of the stored excitation): identify in simulation (``identify.hidden.identify_hidden``), then
``identify.catch.catch_comparison`` (PID + IOL, the robot's sensing) gives the hand error at T of the plan on
the identified robot and of the nominal plan, both tracked on the hidden robot, and with the hidden robot
itself as the model (``exact``: the tracking's floor). The holding arm's combination's error comes along.

    python benchmarks/identified_catch.py [--seeds 0:5] [--cycles 1,3]
        [--out benchmarks/results/identified_catch.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from brach_drake import cli
from brach_drake.identify.catch import (
    CATCH_CONTROLLER,
    PLAN_DISCRETIZATION,
    catch_comparison,
    track_on_true_robot,
)
from brach_drake.identify.hidden import DEFAULT_SPACING_M, hidden_robot, identify_hidden, load_excitation
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
from brach_drake.provenance import with_provenance
from brach_drake.scripts import hidden_robot_sweep_args

RESULTS = Path(__file__).parent / "results"


def parse_args(argv=None) -> argparse.Namespace:
    return hidden_robot_sweep_args(argv, __doc__, RESULTS / "identified_catch.json")


def exact_model(true_robot) -> dict:
    """The hidden robot itself as the model: the tracking's floor."""
    plan = plan_swing(true_robot, DEFAULT_SPACING_M, torque_limit_nm=true_robot.motor.continuous_torque_nm,
                      discretization=PLAN_DISCRETIZATION)
    return track_on_true_robot(true_robot, true_robot, plan).to_dict()


def main(argv=None) -> dict:
    args = parse_args(argv)
    start = time.perf_counter()
    rows = []
    for seed in args.seeds:
        hidden = hidden_robot(PAPER_ROBOT, seed)
        row = {"seed": seed, "exact": exact_model(hidden)}
        for cycles in args.cycles:
            summary, _, fit = identify_hidden(hidden, PAPER_ROBOT, replace(load_excitation(), cycles=cycles))
            catch = catch_comparison(hidden, fit.robot, PAPER_ROBOT, DEFAULT_SPACING_M)
            row[f"cycles_{cycles}"] = {
                "relative_error": summary["relative_error"],
                "wrist_rate_source": fit.wrist_rate_source,
                **{k: catch[k] for k in ("catch_identified", "catch_nominal", "improvement")},
            }
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {
        "seeds": [args.seeds.start, args.seeds.stop],
        "cycles": list(args.cycles),
        "spacing_m": DEFAULT_SPACING_M,
        "controller": CATCH_CONTROLLER,
        "rows": rows,
        "wall_time_s": time.perf_counter() - start,
    }
    args.out.write_text(json.dumps(with_provenance(result), indent=2) + "\n")
    return result


if __name__ == "__main__":
    cli.run(main)
