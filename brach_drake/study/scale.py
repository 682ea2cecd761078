"""The body-length study across scale: where does the paper's interior optimum (Fig. 4) appear?

Grid: arm length L (0.3 - 2.5 m) x body length L_b (0 - 0.6 m) for the paper's three mass cases, with the
bars ``ratio * L`` apart (ratios 1.29, the paper robot's 0.4 m / 0.31 m, and 1.6). Masses and cross sections
are those of :mod:`.designs` (fixed per case; only lengths change).

One task of the sweep is a **column**: one case, arm length and spacing ratio, every body length. Inside
a column each design is planned from several initial torques, and the lowest converged cost is the
design's cost (a guard against iLQR's local minima):

1. zero torque (the paper's start);
2. the best plan of the next shorter body (continuation upwards), then of the next longer body
   (continuation downwards): "warm starts from neighbouring designs";
3. ``random_starts`` seeded smooth random torque profiles (three sine modes per shoulder, amplitude the
   peak torque of the best plan so far), the seed derived from the design so any column reproduces alone;
   each gets :data:`RANDOM_MAX_ITERATIONS` iterations.

Each design records every start's outcome, so the summary can say how often the zero start landed in a
worse minimum (converged, but more than :data:`WORSE_RELATIVE` above the best) or did not converge.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor
from pathlib import Path

import numpy as np

from ..sweep import describe_exception, run_tasks
from .designs import MIN_BODY_LENGTH_M, PAPER_MASS_CASES, MassCase, body_length_designs
from .evaluation import plan_metrics

SCALE_ARM_LENGTHS_M = (0.3, 0.45, 0.6, 0.8, 0.9, 1.0, 1.2, 1.4, 1.6, 2.0, 2.5)
SCALE_BODY_LENGTHS_M = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
SCALE_SPACING_RATIOS = (1.29, 1.6)
"""The full grid: 11 arm lengths (denser where the optimum leaves the no-body end) x 7 body lengths x 2
spacing ratios x 3 cases = 462 designs, each planned from up to 5 starts."""

QUICK_ARM_LENGTHS_M = (0.3, 1.0, 2.5)
QUICK_BODY_FRACTIONS = (0.0, 0.16, 0.32)
QUICK_SPACING_RATIOS = (1.29,)
"""The --quick grid (still the smallest and the largest arm length): 27 designs. Its body lengths scale with
each column's arm length (``QUICK_BODY_FRACTIONS`` x L): where the full grid finds an interior optimum it is
0.12 - 0.3 L (``docs/design_study.md``), so the middle point sits among them and the top one beyond them. A
fixed 0, 0.3, 0.6 m grid put case 2's optimum at 2.5 m arms (0.4 m) between its points and reported the grid's
edge, 0.6 m."""

OPTIMUM_LOCATIONS = ("shortest_body", "interior", "grid_edge")
"""Where a column's best body length lies on its grid: at the shortest body (the no-body end), strictly
inside, or at the longest body (the grid's edge: the optimum may lie beyond the grid, which then does not
bracket it)."""

RANDOM_STARTS = 2
"""Seeded random initial torques per design (besides the zero start and the two warm starts)."""

RANDOM_MAX_ITERATIONS = 50
"""iLQR iteration budget of a random start (half the default 100): random starts probe for other basins;
most that converge at all do so in well under 50 iterations, and the ones that do not cost the most."""

WORSE_RELATIVE = 1e-3
"""A start 'landed in a worse minimum' if its converged cost is this much (relative) above the best."""


def column_tasks(
    arm_lengths_m: Iterable[float] = SCALE_ARM_LENGTHS_M,
    body_lengths_m: Iterable[float] | None = None,
    spacing_ratios: Iterable[float] = SCALE_SPACING_RATIOS,
    cases: Sequence[MassCase] = PAPER_MASS_CASES,
    *,
    body_length_fractions: Iterable[float] | None = None,
    random_starts: int = RANDOM_STARTS,
    random_max_iterations: int = RANDOM_MAX_ITERATIONS,
    seed: int = 0,
    plan_options: dict | None = None,
) -> list[dict]:
    """The tasks of a scale sweep, one per (case, arm length, spacing ratio); JSON values only.

    Body lengths: ``body_lengths_m`` (m, the same in every column; default ``SCALE_BODY_LENGTHS_M``) or
    ``body_length_fractions`` (of each column's arm length, e.g. ``QUICK_BODY_FRACTIONS``), not both."""
    arms = _checked("arm_lengths_m", arm_lengths_m, lo=0.0)
    if body_length_fractions is not None:
        if body_lengths_m is not None:
            raise ValueError("column_tasks: give body_lengths_m or body_length_fractions, not both")
        fractions = sorted(set(_checked("body_length_fractions", body_length_fractions, lo=0.0,
                                        allow_zero=True)))
        bodies_of = {arm: [f * arm for f in fractions] for arm in arms}
    else:
        bodies = sorted(set(_checked("body_lengths_m", SCALE_BODY_LENGTHS_M if body_lengths_m is None
                                     else body_lengths_m, lo=0.0, allow_zero=True)))
        bodies_of = {arm: bodies for arm in arms}
    ratios = _checked("spacing_ratios", spacing_ratios, lo=0.0)
    if isinstance(random_starts, bool) or not isinstance(random_starts, int) or random_starts < 0:
        raise ValueError(f"column_tasks: random_starts = {random_starts!r}: must be an integer >= 0")
    options = dict(plan_options or {})
    json.dumps(options)
    return [
        {"case": c.name, "body_mass_kg": c.body_mass_kg, "arm_mass_kg": c.arm_mass_kg, "arm_length_m": arm,
         "spacing_ratio": ratio, "body_lengths_m": bodies_of[arm], "random_starts": random_starts,
         "random_max_iterations": int(random_max_iterations), "seed": int(seed),
         "plan_options": options}
        for c in cases for ratio in ratios for arm in arms
    ]


def _checked(name: str, values, lo: float, allow_zero: bool = False) -> list[float]:
    values = [float(v) for v in values]
    if not values:
        raise ValueError(f"column_tasks: {name} is empty")
    for v in values:
        if not math.isfinite(v) or v < lo or (v == lo and not allow_zero):
            raise ValueError(f"column_tasks: {name} has {v!r}; values must be finite and "
                             f"{'>=' if allow_zero else '>'} {lo:g}")
    return values


def column_key(task: dict) -> str:
    """Identity of a column in a results file: the whole task."""
    return json.dumps(task, sort_keys=True)


def _random_torque(rng: np.random.Generator, n: int, amplitude: float) -> np.ndarray:
    """A smooth random torque profile (n, 2): three sine modes per shoulder, random amplitudes and phases."""
    s = (np.arange(n) + 0.5) / n
    u = np.zeros((n, 2))
    for j in range(1, 4):
        a = rng.normal(0.0, amplitude / 2.0, size=2)
        phase = rng.uniform(0.0, 2.0 * np.pi, size=2)
        u += a * np.sin(np.pi * j * s[:, None] + phase)
    return u


def _seed(task: dict, body_length_m: float, k: int) -> list[int]:
    text = f"{task['case']}|{task['arm_length_m']!r}|{task['spacing_ratio']!r}|{body_length_m!r}|{k}"
    return [int(task["seed"]), zlib.crc32(text.encode())]


def plan_column(task: dict) -> dict:
    """run_tasks worker: plan every body length of one column from every start (see the module docstring).

    Returns ``{"designs": [...]}``, one entry per body length: the best converged plan's metrics
    (``final_cost`` None if no start converged), ``best_start`` and every start's cost and status.
    """
    from ..kinematics import swing_configurations
    from ..planning import plan_swing

    case = MassCase(task["case"], task["body_mass_kg"], task["arm_mass_kg"])
    designs = body_length_designs(task["body_lengths_m"], [case], arm_length_m=task["arm_length_m"])
    spacing = task["spacing_ratio"] * task["arm_length_m"]
    options = dict(task["plan_options"])
    n = len(designs)
    entries = [{"body_length_m": d.body_length_m, "starts": {}} for d in designs]
    best = [None] * n
    feasible = [True] * n

    for i, d in enumerate(designs):
        try:
            swing_configurations(d.to_params(), spacing, 0.0)
        except ValueError as exc:
            feasible[i] = False
            entries[i]["message"] = str(exc)

    def attempt(i: int, start: str, u_init, **budget) -> None:
        if not feasible[i]:
            return
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                plan = plan_swing(designs[i].to_params(), spacing, 0.0, u_init=u_init,
                                  **{**options, **budget})
        except Exception as exc:  # noqa: BLE001 - one failed start does not end the column
            entries[i]["starts"][start] = {"status": "error", "message": describe_exception(exc)}
            return
        ok = bool(plan.converged) and math.isfinite(plan.final_cost)
        cost = plan.final_cost if math.isfinite(plan.final_cost) else None
        entries[i]["starts"][start] = {"status": "converged" if ok else "not_converged", "final_cost": cost,
                                       "iterations": int(plan.iterations)}
        if ok and (best[i] is None or plan.final_cost < best[i][1].final_cost):
            best[i] = (start, plan)

    for i in range(n):
        attempt(i, "zero", None)
    for i in range(1, n):
        if best[i - 1] is not None:
            attempt(i, "warm_shorter_body", best[i - 1][1].u)
    for i in range(n - 2, -1, -1):
        if best[i + 1] is not None:
            attempt(i, "warm_longer_body", best[i + 1][1].u)
    for i, d in enumerate(designs):
        for k in range(task["random_starts"]):
            if best[i] is not None:
                amplitude = float(np.max(np.abs(best[i][1].u)))
            else:
                amplitude = 0.1 * 9.81 * d.total_mass_kg * d.arm_length_m
            rng = np.random.default_rng(_seed(task, d.body_length_m, k))
            attempt(i, f"random_{k}", _random_torque(rng, int(options.get("num_steps", 300)), amplitude),
                    max_iterations=task["random_max_iterations"])

    for i, entry in enumerate(entries):
        if not feasible[i]:
            entry.update(status="infeasible", final_cost=None)
            continue
        if best[i] is None:
            entry.update(status="not_converged", final_cost=None)
            continue
        start, plan = best[i]
        m = plan_metrics(plan)
        entry.update(status="converged", best_start=start, final_cost=m["final_cost"],
                     iterations=m["iterations"], duration_s=m["duration_s"], energy_j=m["energy_j"],
                     peak_torque_nm=m["peak_torque_nm"], final_hand_error_m=m["final_hand_error_m"])
    return {"designs": entries}


def validate_column(record: dict) -> None:
    """Raise ValueError for a damaged column record (used when resuming)."""
    designs = record["designs"]
    if not isinstance(designs, list) or not designs:
        raise ValueError("designs must be a non-empty list")
    task = json.loads(record["key"])
    if len(designs) != len(task["body_lengths_m"]):
        raise ValueError(f"{len(designs)} designs for {len(task['body_lengths_m'])} body lengths")
    for entry in designs:
        if entry["status"] not in ("converged", "not_converged", "infeasible"):
            raise ValueError(f"status {entry['status']!r}")
        cost = entry["final_cost"]
        if entry["status"] == "converged":
            if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost):
                raise ValueError(f"final_cost {cost!r} of a converged design: must be a finite number")
        elif cost is not None:
            raise ValueError(f"final_cost {cost!r} of a design with no converged plan: must be null")
        if not isinstance(entry["starts"], dict):
            raise ValueError("starts must be an object")


def run_scale_study(
    tasks: Sequence[dict],
    out: str | Path | None,
    *,
    executor: Executor | None = None,
    max_workers: int | None = None,
    fresh: bool = False,
    wait: bool = False,
    progress: bool = True,
) -> list[dict]:
    """Plan every column (:func:`plan_column`) through :func:`brach_drake.sweep.run_tasks`; records in
    task order (resumable in ``out``; any executor, e.g. a Dask ``Client.get_executor()``)."""
    return run_tasks(tasks, plan_column, out, executor=executor, key=column_key, desc="scale columns",
                     fresh=fresh, wait=wait, max_workers=max_workers, validate=validate_column,
                     progress=progress)


# ----------------------------------------------------------------------------------------------------------
# Summary and plots
# ----------------------------------------------------------------------------------------------------------


def optimum_location(index: int, num_body_lengths: int) -> str:
    """Where the best of ``num_body_lengths`` body lengths (sorted, at ``index``) lies: one of
    :data:`OPTIMUM_LOCATIONS`."""
    if not 0 <= index < num_body_lengths:
        raise ValueError(f"optimum_location: index {index} is not in [0, {num_body_lengths})")
    if index == 0:
        return "shortest_body"
    return "grid_edge" if index == num_body_lengths - 1 else "interior"


def _row_summary(row: list[dict | None], body_lengths: list[float]) -> dict:
    """Optimum, its location, interior flag and J(best)/J(no body) of one (case, ratio, arm length) row."""
    costs = [None if e is None else e["final_cost"] for e in row]
    valid = [(j, i) for i, j in enumerate(costs) if j is not None]
    if not valid:
        return {"costs": costs, "optimum": None, "location": None, "interior": False, "ratio": None}
    j_best, i_best = min(valid)
    no_body = costs[0]
    location = optimum_location(i_best, len(body_lengths))
    interior = bool(location == "interior" and no_body is not None and j_best < no_body)
    return {"costs": costs, "optimum": body_lengths[i_best], "location": location, "interior": interior,
            "ratio": None if no_body is None else j_best / no_body}


def scale_summary(tasks: Sequence[dict], records: Sequence[dict], primary_ratio: float | None = None) -> dict:
    """The ``scale`` part of the --json summary, keyed by case.

    Per case at the primary spacing ratio (default: the first of the tasks): ``arm_lengths_m``,
    ``body_lengths_m`` (0 stands for the 1 mm body; None if the columns' grids differ, as the scaled
    --quick grid's do), ``body_lengths_by_arm_m`` (per arm length), ``optimum_m`` (per arm length, None
    where no design converged), ``optimum_location`` (per arm length, one of :data:`OPTIMUM_LOCATIONS`;
    None where no design converged), ``interior`` (per arm length: the optimum lies strictly inside
    0 < L_b < the largest body length and below the no-body cost), ``cost_ratio`` (J(best body) /
    J(no body)), ``final_cost`` (per arm length, per body length), ``interior_from_arm_length_m`` (the
    smallest arm length from which every larger one has an interior optimum, None if the largest has
    none); the same for every ratio under
    ``by_spacing_ratio``; and ``local_minima``: designs, how often the zero start converged to a worse
    minimum or not at all, and which start was best.
    """
    if len(tasks) != len(records):
        raise ValueError(f"scale_summary: {len(tasks)} tasks but {len(records)} records")
    ratios = list(dict.fromkeys(t["spacing_ratio"] for t in tasks))
    primary = ratios[0] if primary_ratio is None else float(primary_ratio)
    summary: dict = {}
    for case in dict.fromkeys(t["case"] for t in tasks):
        by_ratio = {}
        minima = {"designs": 0, "zero_start_worse": 0, "zero_start_not_converged": 0, "best_start": {}}
        for ratio in ratios:
            cols = [(t, r) for t, r in zip(tasks, records, strict=True)
                    if t["case"] == case and t["spacing_ratio"] == ratio]
            cols.sort(key=lambda tr: tr[0]["arm_length_m"])
            if not cols:
                continue
            bodies_by_arm = [[max(b, MIN_BODY_LENGTH_M) for b in t["body_lengths_m"]] for t, _ in cols]
            rows = [_row_summary(r.get("designs") or [None] * len(bodies), bodies)
                    for (_, r), bodies in zip(cols, bodies_by_arm, strict=True)]
            shared = all(b == bodies_by_arm[0] for b in bodies_by_arm)
            arms = [t["arm_length_m"] for t, _ in cols]
            interior = [row["interior"] for row in rows]
            start_from = None
            for k in range(len(arms) - 1, -1, -1):
                if not interior[k]:
                    break
                start_from = arms[k]
            by_ratio[f"{ratio:g}"] = {
                "spacing_ratio": ratio, "arm_lengths_m": arms,
                "body_lengths_m": bodies_by_arm[0] if shared else None,
                "body_lengths_by_arm_m": bodies_by_arm,
                "optimum_m": [row["optimum"] for row in rows], "interior": interior,
                "optimum_location": [row["location"] for row in rows],
                "cost_ratio": [row["ratio"] for row in rows], "final_cost": [row["costs"] for row in rows],
                "interior_from_arm_length_m": start_from,
                "errors": [r["error"] for _, r in cols if "error" in r],
            }
            for _, r in cols:
                for e in r.get("designs") or []:
                    _count_starts(e, minima)
        main = by_ratio.get(f"{primary:g}") or next(iter(by_ratio.values()))
        summary[case] = {**main, "by_spacing_ratio": by_ratio, "local_minima": minima}
    return summary


def _count_starts(entry: dict, minima: dict) -> None:
    if entry["status"] != "converged":
        return
    minima["designs"] += 1
    minima["best_start"][_start_kind(entry["best_start"])] = (
        minima["best_start"].get(_start_kind(entry["best_start"]), 0) + 1)
    zero = entry["starts"].get("zero", {})
    if zero.get("status") != "converged":
        minima["zero_start_not_converged"] += 1
    elif zero["final_cost"] > entry["final_cost"] * (1.0 + WORSE_RELATIVE):
        minima["zero_start_worse"] += 1


def _start_kind(start: str) -> str:
    return "random" if start.startswith("random") else start


def plot_scale_map(scale: dict, fig=None):
    """Per case (columns): the optimal body length (top) and J(best body) / J(no body) (bottom) against arm
    length, one line per spacing ratio; filled markers where the optimum is interior. Returns the Figure."""
    import matplotlib.pyplot as plt

    cases = list(scale)
    if fig is None:
        fig, axes = plt.subplots(2, len(cases), figsize=(4.0 * len(cases), 6.4), sharex=True, squeeze=False)
    else:
        axes = np.array(fig.subplots(2, len(cases), sharex=True, squeeze=False))
    for c, case in enumerate(cases):
        top, bottom = axes[0, c], axes[1, c]
        for key, row in scale[case]["by_spacing_ratio"].items():
            arms = np.array(row["arm_lengths_m"])
            opt = np.array([np.nan if v is None else v for v in row["optimum_m"]])
            ratio = np.array([np.nan if v is None else v for v in row["cost_ratio"]])
            inner = np.array(row["interior"], bool)
            (line,) = top.plot(arms, opt, "-", label=f"bars {key} L apart", gid=f"optimum:{case}:{key}")
            top.plot(arms[inner], opt[inner], "o", color=line.get_color())
            top.plot(arms[~inner], opt[~inner], "o", mfc="none", color=line.get_color())
            bottom.plot(arms, ratio, "-", color=line.get_color(), gid=f"ratio:{case}:{key}")
            bottom.plot(arms[inner], ratio[inner], "o", color=line.get_color())
            bottom.plot(arms[~inner], ratio[~inner], "o", mfc="none", color=line.get_color())
        top.set_title(case)
        top.set_ylabel("optimal body length $L_b^*$ (m)")
        bottom.axhline(1.0, color="0.5", lw=0.8)
        bottom.set_ylabel("$J(L_b^*) / J(L_b = 0)$")
        bottom.set_xlabel("arm length $L$ (m)")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
        top.legend(fontsize=8)
    fig.suptitle("Body-length optimum across scale (filled: interior optimum)")
    fig.tight_layout()
    return fig


def plot_scale_fig4(scale: dict, arm_length_m: float, spacing_ratio: float | None = None, ax=None):
    """Fig. 4 at one scale: best final cost against body length per case (from the scale summary), the
    optimum starred. Returns the Axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2))
    for case, data in scale.items():
        row = data if spacing_ratio is None else data["by_spacing_ratio"][f"{spacing_ratio:g}"]
        if arm_length_m not in row["arm_lengths_m"]:
            raise ValueError(f"plot_scale_fig4: arm length {arm_length_m} m is not in the grid "
                             f"{row['arm_lengths_m']}")
        k = row["arm_lengths_m"].index(arm_length_m)
        x = np.array(row["body_lengths_by_arm_m"][k])
        j = np.array([np.nan if v is None else v for v in row["final_cost"][k]])
        (line,) = ax.plot(x, j, "o-", label=case, gid=f"curve:{case}")
        if row["optimum_m"][k] is not None:
            ax.plot([row["optimum_m"][k]], [np.nanmin(j)], "*", ms=14, color=line.get_color(),
                    gid=f"optimum:{case}")
    ax.set_xlabel("body length $L_b$ (m)")
    ax.set_ylabel("final iLQR cost $J$ (best of all starts)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return ax


__all__ = [
    "OPTIMUM_LOCATIONS", "QUICK_ARM_LENGTHS_M", "QUICK_BODY_FRACTIONS", "QUICK_SPACING_RATIOS",
    "RANDOM_MAX_ITERATIONS", "optimum_location",
    "RANDOM_STARTS", "SCALE_ARM_LENGTHS_M", "SCALE_BODY_LENGTHS_M", "SCALE_SPACING_RATIOS", "WORSE_RELATIVE",
    "column_key", "column_tasks", "plan_column", "plot_scale_fig4", "plot_scale_map", "run_scale_study",
    "scale_summary", "validate_column",
]
