"""A study's results as curves (cost against body length or arm fraction) and its JSON summary."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .evaluation import DesignResult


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


__all__ = ["StudyCurve", "study_curves", "study_summary"]
