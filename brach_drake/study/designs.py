"""The paper's design studies at one scale: designs, their evaluation, the sweep, curves and plots.

The paper (Sec. VI-B, Fig. 4 and the arm-mass study) varies the body length and the distribution of mass
between body and arms at fixed total mass and arm length, plans one swing per design with iLQR
(T = 2 T_freefall of that design, Q, R, Qf as in Sec. VI-A) and compares the final costs.

Body model of a varied design (stated once, used for every design): each link is a uniform cuboid of
fixed square cross section (:func:`brach_drake.params.cuboid_link_inertia`), centre of mass at its
midpoint. The cross sections are the paper robot's, from its table's axial ("Z") inertias,
w = sqrt(6 I_z / m): arm 0.0607 m, body 0.187 m. Changing a link's length or mass at fixed cross
section changes its density.

Sweeps are :func:`brach_drake.sweep.run_tasks` (one task per design): any
:class:`concurrent.futures.Executor` (default: a local process pool over all cores; a Dask cluster through
``distributed.Client.get_executor()``), results streamed to a locked JSON-lines file, one flushed line per
finished design; rerunning with the same file resumes and skips the designs already there (damaged lines
are reported and their designs evaluated again).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from ..params import PAPER_ROBOT, RobotParams, cuboid_link_inertia
from ..sweep import describe_exception, run_tasks

PAPER_ARM_WIDTH_M = math.sqrt(6.0 * PAPER_ROBOT.arm_inertia_axial_kgm2 / PAPER_ROBOT.arm_mass_kg)
"""Cross section of a study arm (0.0607 m): the paper robot's arm as a cuboid, I_z = m w^2 / 6."""

PAPER_BODY_WIDTH_M = math.sqrt(6.0 * PAPER_ROBOT.body_inertia_axial_kgm2 / PAPER_ROBOT.body_mass_kg)
"""Cross section of a study body (0.187 m): the paper robot's body as a cuboid, I_z = m w^2 / 6."""

DEFAULT_SPACING_M = 0.4
"""Bar spacing of every study swing: the paper robot's 0.4 m (Sec. VI-B), 1.29 arm lengths."""

MIN_BODY_LENGTH_M = 1e-3
"""Stand-in for the paper's body length 0 (RobotParams needs a length > 0): a 1 mm body."""

ANIMAL_ARM_FRACTIONS = {"siamang": 0.091, "gibbon": 0.119}
"""One arm's share of the total mass in animals (paper, Sec. VI-B: Michilsens 2011; Bertram 1999)."""

STATUSES = ("converged", "not_converged", "infeasible", "error")


def _finite_positive(owner: str, name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{owner}.{name} = {value!r}: must be a finite number > 0")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{owner}.{name} = {value!r}: must be a finite number > 0")
    return value


@dataclass(frozen=True)
class Design:
    """One robot design of a study: masses and body length vary; arm length and cross sections are fixed.

    Attributes:
        name: unique label of the design in its sweep (the resume key includes it).
        case: the study and curve it belongs to ("case1", "case2", "case3", "arm_mass", ...).
        body_length_m: shoulder axis to the lower end of the body.
        body_mass_kg: body mass.
        arm_mass_kg: mass of ONE arm (as RobotParams.arm_mass_kg).
        arm_length_m: bar to shoulder (default: the paper robot's 0.3098 m).
        arm_width_m, body_width_m: square cross sections of the cuboid links (see the module docstring).
    """

    name: str
    case: str
    body_length_m: float
    body_mass_kg: float
    arm_mass_kg: float
    arm_length_m: float = PAPER_ROBOT.arm_length_m
    arm_width_m: float = PAPER_ARM_WIDTH_M
    body_width_m: float = PAPER_BODY_WIDTH_M

    def __post_init__(self) -> None:
        for f in ("name", "case"):
            if not isinstance(getattr(self, f), str) or not getattr(self, f):
                raise ValueError(f"Design.{f} = {getattr(self, f)!r}: must be a non-empty string")
        for f in ("body_length_m", "body_mass_kg", "arm_mass_kg", "arm_length_m", "arm_width_m",
                  "body_width_m"):
            object.__setattr__(self, f, _finite_positive("Design", f, getattr(self, f)))

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + 2.0 * self.arm_mass_kg

    @property
    def arm_mass_fraction(self) -> float:
        """One arm's share of the total mass (the paper's 13.3 % for its robot)."""
        return self.arm_mass_kg / self.total_mass_kg

    def to_params(self) -> RobotParams:
        """The RobotParams of this design, link inertias from the cuboid body model."""
        arm_inplane, arm_axial = cuboid_link_inertia(self.arm_mass_kg, self.arm_length_m, self.arm_width_m)
        body_inplane, body_axial = cuboid_link_inertia(
            self.body_mass_kg, self.body_length_m, self.body_width_m
        )
        return RobotParams(
            arm_length_m=self.arm_length_m,
            arm_mass_kg=self.arm_mass_kg,
            arm_inertia_inplane_kgm2=arm_inplane,
            arm_inertia_axial_kgm2=arm_axial,
            body_length_m=self.body_length_m,
            body_mass_kg=self.body_mass_kg,
            body_inertia_inplane_kgm2=body_inplane,
            body_inertia_axial_kgm2=body_axial,
            name=self.name,
        )


@dataclass(frozen=True)
class MassCase:
    """A mass distribution of the body-length study: body mass and the mass of ONE arm."""

    name: str
    body_mass_kg: float
    arm_mass_kg: float

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + 2.0 * self.arm_mass_kg


PAPER_MASS_CASES = (
    MassCase("case1", 3.5, 2.025),
    MassCase("case2", 3.0, 3.025),
    MassCase("case3", 3.0675, 3.0675),
)
"""The three mass cases of the paper's Fig. 4, "arm mass" read as the mass of one arm (total 7.55, 9.05,
9.2025 kg): the paper's parameter table uses "arm mass" per arm (0.384 kg = 13.3 % of 2.879 kg), and these
totals match the ~9 kg robot with 2 kg arms the paper simulates in Sec. V."""


def body_length_designs(
    lengths_m: Iterable[float], cases: Sequence[MassCase] = PAPER_MASS_CASES, **design_kwargs
) -> list[Design]:
    """Designs of the body-length study (Fig. 4): every case at every length, masses fixed per case.

    A length of 0 stands for "no body" and becomes :data:`MIN_BODY_LENGTH_M` (the body's mass stays, at the
    shoulder, with its fixed cross section).
    """
    lengths = [float(x) for x in lengths_m]
    if not lengths:
        raise ValueError("body_length_designs: lengths_m is empty; give at least one body length (m)")
    for x in lengths:
        if not math.isfinite(x) or x < 0.0:
            raise ValueError(
                f"body_length_designs: length {x!r} m is not allowed; lengths must be finite and >= 0"
            )
    designs = []
    for case in cases:
        for x in lengths:
            length = max(x, MIN_BODY_LENGTH_M)
            designs.append(Design(f"{case.name}_Lb{length:.4f}", case.name, length, case.body_mass_kg,
                                  case.arm_mass_kg, **design_kwargs))
    return designs


def arm_mass_designs(
    arm_fractions: Iterable[float],
    total_mass_kg: float = PAPER_ROBOT.total_mass_kg,
    body_length_m: float = PAPER_ROBOT.body_length_m,
    case: str = "arm_mass",
    **design_kwargs,
) -> list[Design]:
    """Designs of the arm-mass study: one arm takes ``fraction`` of a fixed total mass, the body the rest.

    Defaults: the paper robot's total mass (2.879 kg) and body length (0.0818 m).
    """
    fractions = [float(f) for f in arm_fractions]
    if not fractions:
        raise ValueError("arm_mass_designs: arm_fractions is empty; give at least one fraction in (0, 0.5)")
    total = _finite_positive("arm_mass_designs", "total_mass_kg", total_mass_kg)
    designs = []
    for f in fractions:
        if not (math.isfinite(f) and 0.0 < f < 0.5):
            raise ValueError(f"arm_mass_designs: arm fraction {f!r} is not allowed; one arm's share of the "
                             "total mass must be in (0, 0.5) so that the body keeps some mass")
        designs.append(Design(f"{case}_f{f:.4f}", case, body_length_m, total * (1.0 - 2.0 * f), total * f,
                              **design_kwargs))
    return designs


_METRICS = ("final_cost", "initial_cost", "duration_s", "peak_torque_nm", "energy_j", "effort_n2m2s",
            "solve_time_s", "final_hand_error_m")


def _number_or_none(name: str, value) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"DesignResult.{name} = {value!r}: must be a finite number or None")
    if not math.isfinite(value):
        raise ValueError(f"DesignResult.{name} = {value!r}: must be finite (None where there is no plan)")
    return float(value)


@dataclass(frozen=True)
class DesignResult:
    """The outcome of planning one design's swing.

    status: "converged"; "not_converged" (the plan ended at max_iterations or by regularization); "infeasible"
    (the bars are out of reach, ``message`` says why); "error" (any other exception, ``message`` has it).
    Metrics (None unless a plan exists; finite where given):
        final_cost, initial_cost: J of the last and of the first (zero-torque) iterate.
        peak_torque_nm: max |u_i| over both shoulders and all knots.
        energy_j: absolute mechanical work, sum_i |u_i . qdot_shoulders,i| dt (qdot at the start of each
            zero-order-hold interval, as in the explicit-Euler rollout).
        effort_n2m2s: integral of u^T u dt (the R-weighted term of the cost without R).
        final_hand_error_m: distance of the planned swing hand from the next bar at T (a converged plan
            far from the bar is a poor local minimum of iLQR, not a swing).
    Every field is type-checked on construction, so a damaged record of a results file is refused.
    """

    design: Design
    spacing_m: float
    height_m: float
    options: dict
    status: str
    message: str = ""
    final_cost: float | None = None
    initial_cost: float | None = None
    iterations: int | None = None
    converged: bool = False
    duration_s: float | None = None
    peak_torque_nm: float | None = None
    energy_j: float | None = None
    effort_n2m2s: float | None = None
    solve_time_s: float | None = None
    final_hand_error_m: float | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.design, Design):
            raise ValueError(f"DesignResult.design = {self.design!r}: must be a Design")
        if self.status not in STATUSES:
            raise ValueError(f"DesignResult.status = {self.status!r}: must be one of {STATUSES}")
        object.__setattr__(self, "spacing_m", _finite_positive("DesignResult", "spacing_m", self.spacing_m))
        height = _number_or_none("height_m", self.height_m)
        if height is None:
            raise ValueError("DesignResult.height_m = None: must be a finite number (m)")
        object.__setattr__(self, "height_m", height)
        for name, kind in (("options", dict), ("extra", dict), ("message", str), ("converged", bool)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"DesignResult.{name} = {getattr(self, name)!r}: must be a {kind.__name__}")
        for name in _METRICS:
            object.__setattr__(self, name, _number_or_none(name, getattr(self, name)))
        it = self.iterations
        if it is not None and (isinstance(it, bool) or not isinstance(it, (int, np.integer)) or it < 0):
            raise ValueError(f"DesignResult.iterations = {it!r}: must be an integer >= 0 or None")
        if self.status == "converged" and (self.final_cost is None or not self.converged):
            raise ValueError("DesignResult: status 'converged' needs converged=True and a final_cost")

    @property
    def valid(self) -> bool:
        """True for a converged plan: the only results plotted as design points."""
        return self.status == "converged"

    @property
    def key(self) -> str:
        return sweep_key(self.design, self.spacing_m, self.height_m, self.options)

    def to_record(self) -> dict:
        record = asdict(self)
        record["key"] = self.key
        return record

    @classmethod
    def from_record(cls, record: dict) -> DesignResult:
        """The result of a results-file record; ValueError (or TypeError, KeyError) if it is damaged: wrong
        types, missing or unknown fields, non-finite metrics, or a ``key`` that does not match its content."""
        if not isinstance(record, dict):
            raise ValueError(f"a record must be a JSON object, not {type(record).__name__}")
        record = dict(record)
        key = record.pop("key", None)
        missing = sorted({f.name for f in fields(cls)} - set(record) - {"extra"})
        if missing:
            raise ValueError(f"record lacks {missing}")
        if not isinstance(record["design"], dict):
            raise ValueError(f"record design = {record['design']!r}: must be an object")
        record["design"] = Design(**record["design"])
        result = cls(**record)
        if key is not None and key != result.key:
            raise ValueError("record key does not match its design, bars and options (edited by hand?)")
        return result


def sweep_key(design: Design, spacing_m: float, height_m: float, options: dict) -> str:
    """Identity of one evaluation in a results file: the design, the bars and the planner options."""
    return json.dumps({"design": asdict(design), "spacing_m": float(spacing_m), "height_m": float(height_m),
                       "options": options}, sort_keys=True)


def plan_metrics(plan) -> dict:
    """Final/initial cost, iterations, T, peak torque, energy, effort and final hand error of a SwingPlan
    (see DesignResult)."""
    u = np.asarray(plan.u, float)
    x = np.asarray(plan.x, float)
    dt = np.diff(np.asarray(plan.t, float))
    shoulder_rates = x[:-1, 4:6]
    power = np.einsum("ij,ij->i", u, shoulder_rates)
    return {
        "final_cost": float(plan.cost_history[-1]),
        "initial_cost": float(plan.cost_history[0]),
        "iterations": int(plan.iterations),
        "converged": bool(plan.converged),
        "duration_s": float(plan.t[-1] - plan.t[0]),
        "peak_torque_nm": float(np.max(np.abs(u))) if u.size else 0.0,
        "energy_j": float(np.sum(np.abs(power) * dt)),
        "effort_n2m2s": float(np.sum(np.einsum("ij,ij->i", u, u) * dt)),
        "solve_time_s": float(plan.solve_time_s),
        "final_hand_error_m": float(np.linalg.norm(np.asarray(plan.hand_path, float)[-1]
                                                   - np.array([plan.spacing_m, plan.height_m]))),
    }


def evaluate_design(design: Design, spacing_m: float, height_m: float, options: dict) -> DesignResult:
    """Plan the paper's swing for ``design`` with :func:`brach_drake.planning.plan_swing` (``**options``).

    Never raises for a bad design: out-of-reach bars give status "infeasible", other failures "error"; a
    plan with a non-finite metric is "not_converged" with that metric None.
    """
    from ..kinematics import swing_configurations

    common = dict(design=design, spacing_m=float(spacing_m), height_m=float(height_m), options=dict(options))
    try:
        params = design.to_params()
        swing_configurations(params, spacing_m, height_m)
    except ValueError as exc:
        return DesignResult(status="infeasible", message=str(exc), **common)
    from ..planning import plan_swing

    try:
        # Rejected line-search rollouts may overflow; the solver discards them, so stay quiet about it.
        with np.errstate(over="ignore", invalid="ignore"):
            plan = plan_swing(params, spacing_m, height_m, **options)
    except Exception as exc:  # noqa: BLE001 - recorded, so that one bad design does not end the sweep
        return DesignResult(status="error", message=describe_exception(exc), **common)
    metrics = plan_metrics(plan)
    bad = sorted(k for k in _METRICS if not math.isfinite(metrics[k]))
    for k in bad:
        metrics[k] = None
    status = "converged" if metrics["converged"] and not bad else "not_converged"
    message = "" if status == "converged" else f"not converged after {metrics['iterations']} iterations"
    if bad:
        metrics["converged"] = False
        message += f"; non-finite {bad}"
    return DesignResult(status=status, message=message, **common, **metrics)


def _design_task(design: Design, spacing_m: float, height_m: float, options: dict) -> dict:
    return {"design": asdict(design), "spacing_m": float(spacing_m), "height_m": float(height_m),
            "options": options}


def _task_key(task: dict) -> str:
    return json.dumps(task, sort_keys=True)  # = sweep_key of the task's design, bars and options


@dataclass(frozen=True)
class DesignWorker:
    """run_tasks worker: ``evaluate`` one design task, return its record (picklable if ``evaluate`` is)."""

    evaluate: Callable[[Design, float, float, dict], DesignResult] = evaluate_design

    def __call__(self, task: dict) -> dict:
        result = self.evaluate(Design(**task["design"]), task["spacing_m"], task["height_m"], task["options"])
        if not isinstance(result, DesignResult):
            raise TypeError(f"evaluate returned {type(result).__name__}, not a DesignResult")
        return result.to_record()


def run_sweep(
    designs: Sequence[Design],
    spacing_m: float = DEFAULT_SPACING_M,
    height_m: float = 0.0,
    *,
    output: str | os.PathLike | None = None,
    executor: Executor | None = None,
    max_workers: int | None = None,
    evaluate: Callable[[Design, float, float, dict], DesignResult] = evaluate_design,
    plan_options: dict | None = None,
    progress: bool = True,
    fresh: bool = False,
    wait: bool = False,
) -> list[DesignResult]:
    """Evaluate every design (``evaluate(design, spacing_m, height_m, plan_options)``) and return the
    results in the order of ``designs``: :func:`brach_drake.sweep.run_tasks` with one task per design.

    executor: any concurrent.futures.Executor (not shut down here); None makes a local process pool
        with ``max_workers`` processes (default: all cores; ``max_workers=1`` runs serially in this process).
    output: JSON-lines file, locked for the run; each result is appended as one flushed line as soon as it
        finishes. Designs whose result is already in the file (same design, bars and options) are not
        evaluated again; a damaged line is reported and its design evaluated again.
    evaluate: a picklable top-level callable (default: the paper's planner, :func:`evaluate_design`); an
        exception it raises is recorded as status "error".
    fresh, wait: see run_tasks (discard earlier results; wait for another run holding ``output``).
    """
    designs = list(designs)
    if not designs:
        raise ValueError("run_sweep: designs is empty; give at least one Design")
    for d in designs:
        if not isinstance(d, Design):
            raise ValueError(f"run_sweep: {d!r} is not a Design")
    if not (isinstance(spacing_m, (int, float)) and math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"run_sweep: spacing_m = {spacing_m!r}: must be a finite distance > 0 (m)")
    if not (isinstance(height_m, (int, float)) and math.isfinite(height_m)):
        raise ValueError(f"run_sweep: height_m = {height_m!r}: must be a finite number (m)")
    options = dict(plan_options or {})
    json.dumps(options)  # options travel in the results file: they must be JSON values
    tasks = [_design_task(d, spacing_m, height_m, options) for d in designs]
    keys = [_task_key(t) for t in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({d.name for d, k in zip(designs, keys, strict=True) if keys.count(k) > 1})
        raise ValueError(f"run_sweep: duplicate designs {dup}; every design of a sweep must be distinct")
    records = run_tasks(tasks, DesignWorker(evaluate), output, executor=executor, key=_task_key,
                        desc="designs", fresh=fresh, wait=wait, max_workers=max_workers,
                        validate=DesignResult.from_record, progress=progress)
    results = []
    for d, t, record in zip(designs, tasks, records, strict=True):
        if "error" in record:
            results.append(DesignResult(design=d, spacing_m=t["spacing_m"], height_m=t["height_m"],
                                        options=options, status="error", message=record["error"]))
        else:
            results.append(DesignResult.from_record(record))
    return results


# ----------------------------------------------------------------------------------------------------------
# Curves, summaries and plots
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyCurve:
    """One curve of a study, sorted by ``x``: every design (status, cost) and the converged ones only."""

    case: str
    x: np.ndarray               # body length (m) or arm fraction, every design of the case
    final_cost: np.ndarray      # NaN where no plan exists (infeasible, error)
    converged: np.ndarray       # bool
    status: tuple[str, ...]

    @property
    def valid_x(self) -> np.ndarray:
        return self.x[self.converged]

    @property
    def valid_cost(self) -> np.ndarray:
        return self.final_cost[self.converged]

    @property
    def optimum(self) -> float | None:
        """x of the lowest final cost among the converged designs (None if there is none)."""
        if not self.converged.any():
            return None
        return float(self.valid_x[int(np.argmin(self.valid_cost))])


def study_curves(results: Iterable[DesignResult], quantity: str = "body_length") -> dict[str, StudyCurve]:
    """Group results by case into curves of ``quantity``: "body_length" (m) or "arm_fraction"."""
    if quantity not in ("body_length", "arm_fraction"):
        raise ValueError(f"study_curves: quantity = {quantity!r}; allowed: 'body_length', 'arm_fraction'")
    by_case: dict[str, list[DesignResult]] = {}
    for r in results:
        by_case.setdefault(r.design.case, []).append(r)
    curves = {}
    for case, rs in by_case.items():
        xs = np.array([r.design.body_length_m if quantity == "body_length" else r.design.arm_mass_fraction
                       for r in rs])
        order = np.argsort(xs, kind="stable")
        rs = [rs[i] for i in order]
        curves[case] = StudyCurve(
            case=case,
            x=xs[order],
            final_cost=np.array([np.nan if r.final_cost is None else r.final_cost for r in rs]),
            converged=np.array([r.valid for r in rs], bool),
            status=tuple(r.status for r in rs),
        )
    return curves


def _nan_to_none(values: np.ndarray) -> list:
    return [None if not np.isfinite(v) else float(v) for v in values]


def study_summary(body_results: Iterable[DesignResult], arm_results: Iterable[DesignResult]) -> dict:
    """The --json summary: per body-length case lengths_m, final_cost, converged, optimum_m; the arm-mass
    curve's arm_fraction, final_cost, converged (final_cost None where no plan exists)."""
    body = {
        case: {
            "lengths_m": c.x.tolist(),
            "final_cost": _nan_to_none(c.final_cost),
            "converged": c.converged.tolist(),
            "status": list(c.status),
            "optimum_m": c.optimum,
        }
        for case, c in sorted(study_curves(body_results, "body_length").items())
    }
    arm_curves = list(study_curves(arm_results, "arm_fraction").values())
    if len(arm_curves) > 1:
        raise ValueError(f"study_summary: the arm-mass results hold {len(arm_curves)} cases; expected one")
    arm = {}
    if arm_curves:
        c = arm_curves[0]
        arm = {"arm_fraction": c.x.tolist(), "final_cost": _nan_to_none(c.final_cost),
               "converged": c.converged.tolist(), "status": list(c.status), "optimum_fraction": c.optimum}
    return {"body_length": body, "arm_mass": arm}


def _not_converged_marks(ax, curve: StudyCurve, color, scale: float = 1.0) -> None:
    """Designs without a valid point, drawn on the x axis (axes coordinates in y), never as cost points:
    x for a plan that did not converge, v for an infeasible design or a failed plan."""
    status = np.array(curve.status)
    for gid, mask, marker, what in (
        ("not_converged", status == "not_converged", "x", "not converged"),
        ("failed", (status == "infeasible") | (status == "error"), "v", "infeasible / failed"),
    ):
        if mask.any():
            ax.plot(curve.x[mask] * scale, np.zeros(int(mask.sum())), marker, color=color, clip_on=False,
                    transform=ax.get_xaxis_transform(), label=f"{curve.case}: {what}", gid=gid)


def plot_body_length_study(results: Iterable[DesignResult], ax=None):
    """Fig. 4: final cost against body length, one curve per mass case; converged designs only (the others
    are marked on the x axis). Returns the Axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2))
    for case, curve in sorted(study_curves(results, "body_length").items()):
        (line,) = ax.plot(curve.valid_x, curve.valid_cost, "o-", label=case, gid=f"curve:{case}")
        if curve.optimum is not None:
            ax.plot([curve.optimum], [curve.valid_cost.min()], "*", ms=14, color=line.get_color(),
                    gid=f"optimum:{case}")
        _not_converged_marks(ax, curve, line.get_color())
    ax.set_xlabel("body length $L_b$ (m)")
    ax.set_ylabel("final iLQR cost $J$")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return ax


def plot_arm_mass_study(results: Iterable[DesignResult], ax=None, robot_fraction: float | None = None):
    """Final cost against one arm's share of the total mass (converged designs only), with the paper
    robot's share (13.3 %) and the animals' (siamang 9.1 %, gibbon 11.9 %) marked. Returns the Axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2))
    robot_fraction = PAPER_ROBOT.arm_mass_fraction if robot_fraction is None else robot_fraction
    for case, curve in sorted(study_curves(results, "arm_fraction").items()):
        (line,) = ax.plot(100 * curve.valid_x, curve.valid_cost, "o-", label=case, gid=f"curve:{case}")
        _not_converged_marks(ax, curve, line.get_color(), scale=100.0)
    marks = {**ANIMAL_ARM_FRACTIONS, "paper robot": robot_fraction}
    for (label, f), style in zip(marks.items(), (":", "--", "-"), strict=True):
        ax.axvline(100 * f, color="0.4", ls=style, lw=1)
        ax.text(100 * f, 0.98, f" {label} {100 * f:.1f} %", rotation=90, va="top", ha="right", fontsize=8,
                transform=ax.get_xaxis_transform())
    ax.set_xlabel("one arm's share of total mass (%)")
    ax.set_ylabel("final iLQR cost $J$")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right")
    return ax


__all__ = [
    "ANIMAL_ARM_FRACTIONS", "DEFAULT_SPACING_M", "Design", "DesignResult", "DesignWorker",
    "MIN_BODY_LENGTH_M", "MassCase", "PAPER_ARM_WIDTH_M", "PAPER_BODY_WIDTH_M", "PAPER_MASS_CASES",
    "StudyCurve", "arm_mass_designs", "body_length_designs", "evaluate_design", "plan_metrics",
    "plot_arm_mass_study", "plot_body_length_study", "run_sweep", "study_curves", "study_summary",
    "sweep_key",
]
