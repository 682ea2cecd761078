"""Design study (paper Sec. VI-B): final iLQR cost against body length (Fig. 4) and against arm mass.

    python diagrams/design_study.py [--quick] [--out DIR] [--results FILE] [--json] [--workers N]
                                    [--fresh] [--wait]

Writes DIR/body_length.png, DIR/arm_mass.png, the resumable stream DIR/design_study.jsonl (rerun to resume
an interrupted sweep; --fresh starts over) and the summary (default DIR/design_study.json). The stream is
locked while a run uses it: a second run on the same DIR refuses (or queues with --wait).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from brach_drake import cli  # noqa: E402
from brach_drake.params import PAPER_ROBOT  # noqa: E402
from brach_drake.study import (  # noqa: E402
    ANIMAL_ARM_FRACTIONS,
    DEFAULT_SPACING_M,
    MIN_BODY_LENGTH_M,
    PAPER_ARM_WIDTH_M,
    PAPER_BODY_WIDTH_M,
    PAPER_MASS_CASES,
    arm_mass_designs,
    body_length_designs,
    plot_arm_mass_study,
    plot_body_length_study,
    run_sweep,
    study_summary,
    write_json_atomic,
)

FULL_LENGTHS_M = np.round(np.arange(0.0, 0.6 + 1e-9, 0.025), 4)
QUICK_LENGTHS_M = np.array([0.0, 0.2, 0.4, 0.6])
MARKED_FRACTIONS = [*ANIMAL_ARM_FRACTIONS.values(), PAPER_ROBOT.arm_mass_fraction]
FULL_FRACTIONS = np.unique(np.round(np.r_[np.arange(0.02, 0.46 + 1e-9, 0.02), MARKED_FRACTIONS], 4))
QUICK_FRACTIONS = np.array([0.05, 0.133, 0.3])


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="coarse grid (4 body lengths, 3 arm fractions)")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/design_study"),
                    help="directory for the plots and the result stream")
    ap.add_argument("--results", type=cli.out_file, default=None,
                    help="summary JSON file (default: OUT/design_study.json)")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--workers", type=cli.integer(1, 1024), default=None,
                    help="worker processes (default: all cores)")
    ap.add_argument("--spacing", type=cli.real(0.0, 100.0, lo_open=True), default=DEFAULT_SPACING_M,
                    help="bar spacing (m)")
    ap.add_argument("--arm-length", type=cli.real(0.0, 100.0, lo_open=True), default=PAPER_ROBOT.arm_length_m,
                    help="arm length (m)")
    ap.add_argument("--fresh", action="store_true", help="discard earlier results in OUT instead of resuming")
    ap.add_argument("--wait", action="store_true",
                    help="if another run is using OUT, wait for it to finish instead of refusing")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.results is None:
        args.results = args.out / "design_study.json"
        if args.results.is_dir():
            ap.error(f"argument --out: {args.results} is a directory; the summary file cannot be written "
                     "there (give --results FILE)")
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    lengths = QUICK_LENGTHS_M if args.quick else FULL_LENGTHS_M
    fractions = QUICK_FRACTIONS if args.quick else FULL_FRACTIONS
    body_designs = body_length_designs(lengths, arm_length_m=args.arm_length)
    arm_designs = arm_mass_designs(fractions, arm_length_m=args.arm_length)

    start = time.perf_counter()
    # One sweep (one pool, one lock) for both studies: worker start-up, i.e. importing Drake, is paid once.
    results = run_sweep(body_designs + arm_designs, args.spacing, output=out / "design_study.jsonl",
                        max_workers=args.workers, progress=not args.no_progress, fresh=args.fresh,
                        wait=args.wait)
    body, arm = results[: len(body_designs)], results[len(body_designs):]
    wall = time.perf_counter() - start

    summary = study_summary(body, arm)
    summary["settings"] = {
        "spacing_m": args.spacing,
        "arm_length_m": args.arm_length,
        "arm_width_m": PAPER_ARM_WIDTH_M,
        "body_width_m": PAPER_BODY_WIDTH_M,
        "min_body_length_m": MIN_BODY_LENGTH_M,
        "mass_cases": {c.name: {"body_mass_kg": c.body_mass_kg, "arm_mass_kg_each": c.arm_mass_kg,
                                "total_mass_kg": c.total_mass_kg} for c in PAPER_MASS_CASES},
        "arm_study_total_mass_kg": PAPER_ROBOT.total_mass_kg,
        "arm_study_body_length_m": PAPER_ROBOT.body_length_m,
        "duration": "T = 2 T_freefall of each design",
        "energy_j": "sum_i |u_i . qdot_shoulders,i| dt",
        "quick": args.quick,
        "workers": args.workers,
    }
    summary["wall_time_s"] = wall
    summary["num_designs"] = len(results)
    write_json_atomic(args.results, {**summary, "records": [r.to_record() for r in results]})

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    plot_body_length_study(body, ax)
    ax.set_title(f"Final cost vs body length (L = {args.arm_length:.3g} m, bars {args.spacing:.3g} m apart)")
    fig.tight_layout()
    fig.savefig(out / "body_length.png", dpi=120)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    plot_arm_mass_study(arm, ax)
    ax.set_title(f"Final cost vs arm mass (total {PAPER_ROBOT.total_mass_kg:.3f} kg)")
    fig.tight_layout()
    fig.savefig(out / "arm_mass.png", dpi=120)
    plt.close("all")

    if args.json:
        print(json.dumps(summary))
    else:
        print(f"design study: {summary['num_designs']} designs in {wall:.1f} s; results in {args.results}")
        for case, c in summary["body_length"].items():
            costs = [v for v, ok in zip(c["final_cost"], c["converged"], strict=True) if ok] or [float("nan")]
            bad = c["converged"].count(False)
            print(f"  {case}: optimum body length {c['optimum_m']} m, "
                  f"cost {min(costs):.4g} .. {max(costs):.4g}, {bad} not converged")
        a = summary["arm_mass"]
        points = [f"{100 * f:.1f} % -> " + ("-" if j is None else f"{j:.4g}") + ("" if ok else " (not conv.)")
                  for f, j, ok in zip(a["arm_fraction"], a["final_cost"], a["converged"], strict=True)]
        print("  arm mass: " + ", ".join(points))
    return summary


if __name__ == "__main__":
    cli.run(lambda: main(sys.argv[1:]))
