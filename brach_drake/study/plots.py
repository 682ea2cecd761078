"""The paper's study figures: Fig. 4 (final cost against body length) and the arm-mass study."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..params import PAPER_ROBOT
from .curves import StudyCurve, study_curves
from .designs import ANIMAL_ARM_FRACTIONS
from .evaluation import DesignResult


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


__all__ = ["plot_arm_mass_study", "plot_body_length_study"]
