"""Wall time and catch residuals of the multi-phase AL-iLQR planner on the issue's two problems: the
4-swing continuous plan of the demo ladder (``diagrams/continuous.py``'s default spacings) and the 0.7 m leap
from the 0.4 m start (default options). Each is solved ``--repeats`` times after one warm-up solve (the
numba kernels load from the cache then); the load average is recorded beside the times.

    python benchmarks/multiphase_bench.py [--repeats 3] [--out benchmarks/results/multiphase.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from brach_drake import cli
from brach_drake.hybrid.continuous import plan_continuous
from brach_drake.hybrid.ricochetal import plan_ricochetal
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.provenance import with_provenance
from brach_drake.scripts import CONTINUOUS_SPACINGS_M

RESULTS = Path(__file__).resolve().parent / "results" / "multiphase.json"
LEAP_M = 0.7


def _record(plan, walls: list[float]) -> dict:
    return {"wall_time_s": walls, "best_wall_time_s": min(walls), "success": plan.success,
            "message": plan.message, "iterations": plan.iterations,
            "catch_residuals_m": [float(e) for e in plan.catch_errors_m],
            "catch_speeds_mps": [float(s) for s in plan.catch_speeds_mps],
            "durations_s": [float(d) for d in plan.durations_s], "max_abs_torque_nm": plan.max_abs_torque_nm}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=cli.integer(1, 20), default=3, help="timed solves per problem")
    ap.add_argument("--out", type=cli.out_file, default=RESULTS, help="results file (JSON)")
    args = ap.parse_args()
    problems = {
        "continuous_4_swings": lambda: plan_continuous(PAPER_ROBOT, Ladder(CONTINUOUS_SPACINGS_M)),
        f"leap_{LEAP_M}_m": lambda: plan_ricochetal(PAPER_ROBOT, LEAP_M),
    }
    record = {"robot": PAPER_ROBOT.name, "solver": "multi-phase AL-iLQR (brach_drake.multiphase)",
              "load_average_start": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    for name, solve in problems.items():
        solve()  # warm-up: loads the compiled kernels
        walls = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            plan = solve()
            walls.append(time.perf_counter() - start)
        record[name] = _record(plan, walls)
        print(name, json.dumps(record[name]), flush=True)
    record["load_average_end"] = os.getloadavg()[0]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(with_provenance(record), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
