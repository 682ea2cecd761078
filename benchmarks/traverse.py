"""Speed and step-independence of the demo traverse (diagrams/ladder.py's ladder), for docs/ladder.md.

    python benchmarks/traverse.py [--steps 1e-3,2.5e-4] [--repeats 3] [--out benchmarks/results/traverse.json]

For each plant step: wall time and process (CPU) time per simulated second of the whole traverse (plans
made first, not timed; the default path, the fused core of ``traverse/core.py``), and each swing's catch
error; the machine's load average is recorded too (the machine is shared: wall time under load overstates
the cost, CPU time less so). The traverse is run
``--repeats`` times (reset in between; the results are the same sample for sample): the minimum is the
least disturbed run, the median is reported too.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import warnings
from pathlib import Path

from brach_drake import cli
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.provenance import with_provenance
from brach_drake.traverse import TraverseOptions, TraverseSimulator, plan_ladder

DEMO_SPACINGS_M = (0.3, 0.3, 0.4, 0.35, 0.3)


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=cli.real_list(0.0, 0.01, lo_open=True), default=(1e-3, 2.5e-4))
    ap.add_argument("--repeats", type=cli.integer(1, 20), default=3, help="runs per step (min and median)")
    ap.add_argument("--out", type=cli.out_file, default=Path("benchmarks/results/traverse.json"))
    args = ap.parse_args()
    ladder = Ladder(DEMO_SPACINGS_M)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plans = plan_ladder(PAPER_ROBOT, ladder)
    runs = []
    for dt in args.steps:
        traverse = TraverseSimulator(PAPER_ROBOT, ladder, plans, TraverseOptions(time_step_s=dt))
        load = os.getloadavg()[0]
        cpu, wall = [], []
        for _ in range(args.repeats):
            traverse.reset()
            c0, w0 = time.process_time(), time.perf_counter()
            r = traverse.run()
            cpu.append((time.process_time() - c0) / r.sim_time_s)
            wall.append((time.perf_counter() - w0) / r.sim_time_s)
        runs.append(
            {
                "time_step_s": dt,
                "fused_core": traverse.options.runs_fused,
                "all_caught": r.all_caught,
                "hand_error_m": [s.hand_error_m for s in r.swings],
                "sim_time_s": r.sim_time_s,
                "repeats": args.repeats,
                "wall_per_sim_s": min(wall),
                "cpu_per_sim_s": min(cpu),
                "wall_per_sim_s_median": statistics.median(wall),
                "cpu_per_sim_s_median": statistics.median(cpu),
                "load_average_1min": load,
            }
        )
        print(json.dumps(runs[-1]))
    base = runs[0]["hand_error_m"]
    summary = {
        "ladder_spacings_m": DEMO_SPACINGS_M,
        "cpu_count": os.cpu_count(),
        "runs": runs,
        "max_catch_error_difference_m": max(
            abs(a - b) for run in runs[1:] for a, b in zip(base, run["hand_error_m"], strict=True)
        )
        if len(runs) > 1
        else 0.0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(with_provenance(summary), indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    return summary


if __name__ == "__main__":
    cli.run(main)
