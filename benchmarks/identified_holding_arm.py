"""The holding arm's combination I_arm_left - L mz_arm_left on hidden robots: the fit's inverse-dynamics
least squares against its output-error refinement on the wrist's angle (``fit(..., wrist_output_error=True)``,
``identify.wrist``), per hidden robot and log length; the other targets' worst beside it.

    python benchmarks/identified_holding_arm.py [--seeds 0:5] [--cycles 1,3]
        [--out benchmarks/results/identified_holding_arm.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from brach_drake import cli
from brach_drake.identify.estimate import fit
from brach_drake.identify.hidden import compare, hidden_robot, identify_hidden, load_excitation, true_base
from brach_drake.identify.simulate import ACTUATOR_DELAY_S
from brach_drake.params import PAPER_ROBOT
from brach_drake.provenance import with_provenance
from brach_drake.scripts import hidden_robot_sweep_args

RESULTS = Path(__file__).parent / "results"
METHODS = {"least_squares": False, "output_error": True}


def parse_args(argv=None) -> argparse.Namespace:
    return hidden_robot_sweep_args(argv, __doc__, RESULTS / "identified_holding_arm.json")


def _worst(errors: dict, prefixes: tuple[str, ...], keep: bool) -> float:
    return max(e for k, e in errors.items() if k.startswith(prefixes) == keep)


def main(argv=None) -> dict:
    args = parse_args(argv)
    start = time.perf_counter()
    rows = []
    for seed in args.seeds:
        hidden = hidden_robot(PAPER_ROBOT, seed)
        for cycles in args.cycles:
            row = {"seed": seed, "cycles": cycles}
            excitation = replace(load_excitation(), cycles=cycles)
            _, log, least_squares = identify_hidden(hidden, PAPER_ROBOT, excitation)
            truth = true_base(PAPER_ROBOT, hidden)
            for method, output_error in METHODS.items():  # the same log, both ways
                result = least_squares if not output_error else fit(
                    PAPER_ROBOT, log.t, log.q, log.u, actuator_delay_s=ACTUATOR_DELAY_S, gyro=log.gyro,
                    wrist_output_error=True,
                )
                rows_ = compare(result, truth).values()
                errors = {k: v["relative_error"] for k, v in zip(result.base_names, rows_, strict=True)
                          if "relative_error" in v}
                holding = next(k for k in errors if k.startswith("I_arm_left"))
                row[method] = {
                    "holding_arm": errors.pop(holding),
                    "other_inertial_worst": _worst(errors, ("b_", "fc_", "torque_scale"), False),
                    "friction_worst": _worst(errors, ("b_", "fc_"), True),
                    "wrist_output_error": None
                    if result.wrist_refinement is None
                    else result.wrist_refinement.__dict__,
                }
            rows.append(row)
            print(json.dumps(row), flush=True)
    result = {"seeds": [args.seeds.start, args.seeds.stop], "cycles": list(args.cycles), "rows": rows,
              "wall_time_s": time.perf_counter() - start}
    args.out.write_text(json.dumps(with_provenance(result), indent=2) + "\n")
    return result


if __name__ == "__main__":
    cli.run(main)
