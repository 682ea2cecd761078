"""Wall time, catch residuals and energy of the multi-phase AL-iLQR planner on the issue's two problems: the
4-swing continuous plan of the demo ladder (``diagrams/continuous.py``'s default spacings, warm-started from
its swings planned one by one) and the 0.7 m leap from the 0.4 m start (default options, from zero torques).
Each is solved ``--repeats`` times after one warm-up solve (the numba kernels load from the cache then); the
medians are the figures, the load average is recorded beside them (the machine is shared), and so is each
solve's process CPU time (about what an unshared core would take).

Then (unless ``--no-search``) a search over the continuous plan's first guesses and costs: every
swing-duration guess of ``SWING_GUESSES_S`` with every catch-speed weight of ``CATCH_SPEED_WEIGHTS``. For
each: the plan's cost, its motor energy int |tau qdot| dt per metre, its cost of transport E / (m g d) beside
RicMonk's published 0.276, its catch speeds and the kinetic energy the plastic impacts take
(``impact_energy_loss``).

    python benchmarks/multiphase_bench.py [--repeats 5] [--no-search] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.hybrid.continuous import ContinuousOptions, plan_continuous
from brach_drake.hybrid.impact import impact_energy_loss
from brach_drake.hybrid.ricochetal import plan_ricochetal
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, Ladder
from brach_drake.provenance import with_provenance
from brach_drake.scripts import CONTINUOUS_SPACINGS_M

RESULTS = Path(__file__).resolve().parent / "results" / "multiphase.json"
LEAP_M = 0.7
SWING_GUESSES_S = (0.5, 0.6, 0.7)
CATCH_SPEED_WEIGHTS = (0.1, 1.0, 10.0)
RICMONK_COST_OF_TRANSPORT = 0.276
"""RicMonk's published cost of transport (E / (m g d), its ricochetal brachiation)."""


def _record(plan, walls: list[float], solve_times: list[float], cpus: list[float]) -> dict:
    return {"wall_time_s": walls, "median_wall_time_s": float(np.median(walls)),
            "cpu_time_s": cpus, "median_cpu_time_s": float(np.median(cpus)),
            "plan_solve_time_s": solve_times, "median_plan_solve_time_s": float(np.median(solve_times)),
            "success": plan.success, "message": plan.message, "iterations": plan.iterations,
            "catch_residuals_m": [float(e) for e in plan.catch_errors_m],
            "catch_speeds_mps": [float(s) for s in plan.catch_speeds_mps],
            "durations_s": [float(d) for d in plan.durations_s], "max_abs_torque_nm": plan.max_abs_torque_nm}


def energy_figures(plan, distance_m: float) -> dict:
    """The plan's motor energy per metre, cost of transport and impact losses (SI)."""
    weight_n = PAPER_ROBOT.total_mass_kg * GRAVITY_MPS2
    losses = [impact_energy_loss(PAPER_ROBOT, p.x[-1]) for p in plan.phases if p.spec.catch_bar is not None]
    return {"motor_work_j": plan.motor_work_j, "energy_per_m_j": plan.motor_work_j / distance_m,
            "cost_of_transport": plan.motor_work_j / (weight_n * distance_m),
            "ricmonk_cost_of_transport": RICMONK_COST_OF_TRANSPORT,
            "impact_losses_j": [float(e) for e in losses], "total_time_s": float(np.sum(plan.durations_s))}


def search(ladder: Ladder) -> list[dict]:
    distance = float(ladder.bar_positions[-1, 0] - ladder.bar_positions[1, 0])
    rows = []
    for guess in SWING_GUESSES_S:
        for weight in CATCH_SPEED_WEIGHTS:
            options = ContinuousOptions(swing_time_guess_s=guess, catch_speed_weight=weight)
            plan = plan_continuous(PAPER_ROBOT, ladder, options)
            effort = sum(float(np.sum(p.u[:-1] ** 2 * np.diff(p.t)[:, None])) for p in plan.phases)
            row = {"swing_time_guess_s": guess, "catch_speed_weight": weight, "success": plan.success,
                   "effort_n2m2s": effort, "plan_solve_time_s": plan.solve_time_s,
                   "catch_speeds_mps": [float(s) for s in plan.catch_speeds_mps],
                   "catch_residuals_m": [float(e) for e in plan.catch_errors_m],
                   "durations_s": [float(d) for d in plan.durations_s], **energy_figures(plan, distance)}
            rows.append(row)
            print("search", json.dumps(row), flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=cli.integer(1, 20), default=5, help="timed solves per problem")
    ap.add_argument("--no-search", action="store_true", help="skip the search over guesses and weights")
    ap.add_argument("--out", type=cli.out_file, default=RESULTS, help="results file (JSON)")
    args = ap.parse_args()
    ladder = Ladder(CONTINUOUS_SPACINGS_M)
    problems = {
        "continuous_4_swings": lambda: plan_continuous(PAPER_ROBOT, ladder),
        f"leap_{LEAP_M}_m": lambda: plan_ricochetal(PAPER_ROBOT, LEAP_M),
    }
    record = {"robot": PAPER_ROBOT.name, "solver": "multi-phase AL-iLQR (brach_drake.multiphase)",
              "load_average_start": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    for name, solve in problems.items():
        solve()  # warm-up: loads the compiled kernels
        walls, solves, cpus = [], [], []
        for _ in range(args.repeats):
            start, cpu = time.perf_counter(), time.process_time()
            plan = solve()
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
            solves.append(plan.solve_time_s)
        record[name] = _record(plan, walls, solves, cpus)
        print(name, json.dumps(record[name]), flush=True)
    distance = float(ladder.bar_positions[-1, 0] - ladder.bar_positions[1, 0])
    record["continuous_4_swings"].update(energy_figures(plan_continuous(PAPER_ROBOT, ladder), distance))
    if not args.no_search:
        record["search"] = search(ladder)
    record["load_average_end"] = os.getloadavg()[0]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(with_provenance(record), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
