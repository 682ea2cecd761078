"""Design study (paper Sec. VI-B): final iLQR cost against body length (Fig. 4) and against arm mass,
and (--scale) the body-length study across arm lengths.

    brach-drake study [--quick] [--out DIR] [--results FILE] [--json] [--workers N] [--fresh] [--wait]
    brach-drake study --scale [--quick] [--scheduler ADDRESS] [--json] ...

Writes DIR/body_length.png, DIR/arm_mass.png, the resumable stream DIR/design_study.jsonl (rerun to resume
an interrupted sweep; --fresh starts over) and the summary (default DIR/design_study.json). With --scale:
DIR/scale_map.png, DIR/scale_fig4.png, the stream DIR/design_study_scale.jsonl and the summary (default
DIR/design_study_scale.json). A stream is locked while a run uses it: a second run on the same DIR refuses
(or queues with --wait). --scheduler ADDRESS runs the sweep on a Dask distributed cluster (e.g.
tcp://10.0.0.5:8786) instead of local worker processes.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from brach_drake.params import PAPER_ROBOT  # noqa: E402
from brach_drake.scripts import design_study_args  # noqa: E402
from brach_drake.study import (  # noqa: E402
    ANIMAL_ARM_FRACTIONS,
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
from brach_drake.study import scale as scale_study  # noqa: E402

from ..provenance import with_provenance
from ..sweep import dask_executor

FULL_LENGTHS_M = np.round(np.arange(0.0, 0.6 + 1e-9, 0.025), 4)
QUICK_LENGTHS_M = np.array([0.0, 0.2, 0.4, 0.6])
MARKED_FRACTIONS = [*ANIMAL_ARM_FRACTIONS.values(), PAPER_ROBOT.arm_mass_fraction]
FULL_FRACTIONS = np.unique(np.round(np.r_[np.arange(0.02, 0.46 + 1e-9, 0.02), MARKED_FRACTIONS], 4))
QUICK_FRACTIONS = np.array([0.05, 0.133, 0.3])


def main(argv: list[str] | None = None) -> dict:
    args = design_study_args(argv, __doc__)
    return run_scale(args) if args.scale else run_paper(args)


def run_paper(args: argparse.Namespace) -> dict:
    """The paper's two studies at one scale."""
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    lengths = QUICK_LENGTHS_M if args.quick else FULL_LENGTHS_M
    fractions = QUICK_FRACTIONS if args.quick else FULL_FRACTIONS
    body_designs = body_length_designs(lengths, arm_length_m=args.arm_length)
    arm_designs = arm_mass_designs(fractions, arm_length_m=args.arm_length)

    load_before = os.getloadavg()[0]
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
    summary["load_average_1min"] = [load_before, os.getloadavg()[0]]  # machine load around the sweep
    summary["num_designs"] = len(results)
    write_json_atomic(args.results, with_provenance({**summary, "records": [r.to_record() for r in results]}))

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


def _executor(args: argparse.Namespace, stack):
    """A Dask cluster's executor (--scheduler), else None (run_tasks' local process pool)."""
    return None if args.scheduler is None else stack.enter_context(dask_executor(args.scheduler))


def _fig4_arm_length(args: argparse.Namespace, scale: dict) -> float:
    arms = next(iter(scale.values()))["arm_lengths_m"]
    if args.fig4_arm_length is not None:
        if args.fig4_arm_length not in arms:
            raise ValueError(f"--fig4-arm-length {args.fig4_arm_length}: not in the grid {arms}")
        return args.fig4_arm_length
    for k, arm in enumerate(arms):
        if all(c["interior"][k] for c in scale.values()):
            return arm
    return arms[-1]


def run_scale(args: argparse.Namespace) -> dict:
    """The body-length study across arm lengths (brach_drake.study.scale)."""
    import contextlib

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    s, q = scale_study, args.quick
    grid = dict(
        arm_lengths_m=args.arm_lengths or (s.QUICK_ARM_LENGTHS_M if q else s.SCALE_ARM_LENGTHS_M),
        spacing_ratios=args.spacing_ratios or (s.QUICK_SPACING_RATIOS if q else s.SCALE_SPACING_RATIOS),
    )
    if args.body_lengths or not q:  # --quick: body lengths scaled to each column's arm length
        grid["body_lengths_m"] = args.body_lengths or s.SCALE_BODY_LENGTHS_M
    else:
        grid["body_length_fractions"] = s.QUICK_BODY_FRACTIONS
    cases = args.cases or PAPER_MASS_CASES
    options = {} if args.num_steps is None else {"num_steps": args.num_steps}
    tasks = scale_study.column_tasks(**grid, cases=cases,
                                     random_starts=args.random_starts, plan_options=options)
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        records = scale_study.run_scale_study(
            tasks, out / "design_study_scale.jsonl", executor=_executor(args, stack),
            max_workers=args.workers, fresh=args.fresh, wait=args.wait, progress=not args.no_progress)
    wall = time.perf_counter() - start
    scale = scale_study.scale_summary(tasks, records)
    fig4_arm = _fig4_arm_length(args, scale)
    summary = {
        "scale": scale,
        "scale_settings": {
            **{k: list(v) for k, v in grid.items()},
            "cases": {c.name: {"body_mass_kg": c.body_mass_kg, "arm_mass_kg_each": c.arm_mass_kg}
                      for c in cases},
            "spacing": "spacing_ratio * arm_length_m", "random_starts": args.random_starts,
            "random_max_iterations": scale_study.RANDOM_MAX_ITERATIONS, "plan_options": options,
            "worse_relative": scale_study.WORSE_RELATIVE, "quick": q, "workers": args.workers,
            "scheduler": args.scheduler, "fig4_arm_length_m": fig4_arm,
        },
        "wall_time_s": wall,
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "num_designs": sum(len(t["body_lengths_m"]) for t in tasks),
        "num_errors": sum("error" in r for r in records),
    }
    write_json_atomic(args.results, with_provenance({**summary, "records": records}))

    fig = scale_study.plot_scale_map(scale)
    fig.savefig(out / "scale_map.png", dpi=100)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ratio = next(iter(scale.values()))["spacing_ratio"]
    scale_study.plot_scale_fig4(scale, fig4_arm, ax=ax)
    ax.set_title(f"Fig. 4 at arm length {fig4_arm:g} m (bars {ratio:g} L = {ratio * fig4_arm:.3g} m apart)")
    fig.tight_layout()
    fig.savefig(out / "scale_fig4.png", dpi=100)
    plt.close("all")

    if args.json:
        print(json.dumps(summary))
    else:
        print(f"scale study: {summary['num_designs']} designs in {len(tasks)} columns, {wall:.1f} s; "
              f"results in {args.results}")
        for case, c in scale.items():
            m = c["local_minima"]
            optima = zip(c["arm_lengths_m"], c["optimum_m"], strict=True)
            print(f"  {case} (bars {c['spacing_ratio']:g} L): optimum per arm length "
                  + ", ".join(f"{a:g} m -> {o}" for a, o in optima)
                  + f"; interior from L = {c['interior_from_arm_length_m']} m"
                  + "".join(f"; at the grid's edge at L = {a:g} m (the grid does not bracket it)"
                            for a, where in zip(c["arm_lengths_m"], c["optimum_location"], strict=True)
                            if where == "grid_edge")
                  + "; zero start worse in "
                  f"{m['zero_start_worse']} / not converged in {m['zero_start_not_converged']} of "
                  f"{m['designs']} designs")
    return summary

