"""The designs of the paper's studies at one scale (Sec. VI-B): a design, the mass cases, the families.

The paper (Sec. VI-B, Fig. 4 and the arm-mass study) varies the body length and the distribution of mass
between body and arms at fixed total mass and arm length, plans one swing per design with iLQR
(T = 2 T_freefall of that design, Q, R, Qf as in Sec. VI-A) and compares the final costs. A design is
evaluated by :mod:`.evaluation`, swept by :mod:`.design_sweep`, summarized by :mod:`.curves` and drawn by
:mod:`.plots`.

Body model of a varied design (stated once, used for every design): each link is a uniform cuboid of
fixed square cross section (:func:`brach_drake.params.cuboid_link_inertia`), centre of mass at its
midpoint. The cross sections are the paper robot's, from its table's axial ("Z") inertias,
w = sqrt(6 I_z / m): arm 0.0607 m, body 0.187 m. Changing a link's length or mass at fixed cross
section changes its density.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..params import PAPER_ROBOT, RobotParams, cuboid_link_inertia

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


__all__ = [
    "ANIMAL_ARM_FRACTIONS", "DEFAULT_SPACING_M", "Design", "MIN_BODY_LENGTH_M", "MassCase",
    "PAPER_ARM_WIDTH_M", "PAPER_BODY_WIDTH_M", "PAPER_MASS_CASES", "arm_mass_designs", "body_length_designs",
]
