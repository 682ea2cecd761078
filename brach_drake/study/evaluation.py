"""One design's evaluation: plan its swing, record the metrics (:class:`DesignResult`)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from ..layout import SWING_STATE
from ..sweep import describe_exception
from .designs import STATUSES, Design, _finite_positive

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

    - ``final_cost``, ``initial_cost``: J of the last and of the first (zero-torque) iterate.
    - ``peak_torque_nm``: max abs(u_i) over both shoulders and all knots.
    - ``energy_j``: absolute mechanical work, sum_i abs(u_i . qdot_shoulders,i) dt (qdot at the start of each
      zero-order-hold interval, as in the explicit-Euler rollout).
    - ``effort_n2m2s``: integral of u^T u dt (the R-weighted term of the cost without R).
    - ``final_hand_error_m``: distance of the planned swing hand from the next bar at T (a converged plan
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
    shoulder_rates = x[:-1, SWING_STATE.slice("v_actuated")]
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


__all__ = ["DesignResult", "evaluate_design", "plan_metrics", "sweep_key"]
