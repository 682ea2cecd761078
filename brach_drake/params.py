"""Physical parameters of the brachiation robot and of the ladder of bars it swings along.

Units are SI throughout (m, kg, kg m^2, s). Conventions (see ``docs/model.md``):

* The swing is planar in the world X-Z plane (rotation about Y). Each link is a body whose
  long axis is its local z. Of the paper's inertia table, the X value is used as the link's in-plane
  moment of inertia about its centre of mass (rotation about the world Y axis, i.e. the swing) and the
  Z value as the moment about the link's long axis. The third principal moment, which the planar
  motion never excites, is set equal to the in-plane one (a link with a square-ish cross section).
* Centres of mass sit at link midpoints.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, replace

import numpy as np

GRAVITY_MPS2 = 9.81

_RPM_TO_RAD_PER_S = 2.0 * math.pi / 60.0
# the GM6020's datasheet values (the one literal of each): rated torque 1.2 N m, the torque-speed line's
# end at 200 rpm; the line is taken to start at the rated torque (no stall-torque margin is assumed)
_GM6020_TORQUE_NM = 1.2
_GM6020_NO_LOAD_RPM = 200.0


def interval(lo=None, hi=None, lo_open: bool = False, hi_open: bool = False) -> str:
    """The range [lo, hi] as text, ``(`` / ``)`` for open or missing ends (e.g. ``(0, inf)``)."""
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    return f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"


def in_interval(x: float, lo=None, hi=None, lo_open: bool = False, hi_open: bool = False) -> bool:
    """Whether ``x`` lies in the range of :func:`interval`."""
    above = lo is None or (x > lo if lo_open else x >= lo)
    return above and (hi is None or (x < hi if hi_open else x <= hi))


def check_real(
    owner: str,
    name: str,
    value,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a float if it is a finite real number in the range (:func:`interval`), else ValueError
    naming ``owner.name``, the value and the range. The one number check of the library (``cli`` checks
    its flags with the same range). A bool is never a number here; numpy scalars are."""
    is_real = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not is_real or not math.isfinite(value) or not in_interval(value, lo, hi, lo_open, hi_open):
        where = f"{owner}.{name}" if owner else name
        units = f" ({unit})" if unit else ""
        bounds = _bounds(lo, hi, lo_open, hi_open)
        raise ValueError(f"{where} = {value!r}: must be a finite number{bounds}{units}")
    return float(value)


def _bounds(lo, hi, lo_open: bool, hi_open: bool) -> str:
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f" {'<' if hi_open else '<='} {hi:g}"
    return f" in {interval(lo, hi, lo_open, hi_open)}"


def check_positive(owner: str, name: str, value, unit: str = "") -> float:
    """:func:`check_real` for a finite number > 0."""
    return check_real(owner, name, value, 0.0, lo_open=True, unit=unit)


@dataclass(frozen=True)
class MotorParams:
    """A shoulder motor: the one source of the torque and speed limits (planner, controllers, firmware).

    The torque-speed line is a DC motor's: the torque available at joint speed ``w`` falls linearly from
    ``stall_torque_nm`` at rest to zero at ``no_load_speed_rad_s``, and never exceeds the continuous torque:
    ``tau_max(w) = min(continuous_torque_nm, stall_torque_nm * (1 - |w| / no_load_speed_rad_s))``.

    Attributes:
        continuous_torque_nm: torque the motor holds indefinitely, |tau| <= this (N m).
        no_load_speed_rad_s: speed at which the available torque reaches zero (rad/s).
        stall_torque_nm: the line's torque at rest (N m); >= the continuous torque.
        viscous_friction_left_nms, viscous_friction_right_nms: viscous joint friction of the shoulder_left
            (q2) and shoulder_right (q3) motors, tau_f = b v (N m s/rad, >= 0); zero for the ideal motor, set
            by identification.
        coulomb_friction_left_nm, coulomb_friction_right_nm: Coulomb joint friction, tau_f = f_c tanh(v / v_s)
            (N m, >= 0; ``v_s`` is ``brach_drake.identify.COULOMB_SMOOTHING_RAD_S``); zero for the ideal
            motor.
        torque_scale_left, torque_scale_right: applied torque per commanded torque (torque-constant error,
            > 0); 1 for the ideal motor.
        name: the motor's model (a label, not physics).

    The two shoulders share the limits; friction and torque scale are per motor (shoulder_left drives q2,
    shoulder_right q3), read as pairs (left, right) by ``viscous_friction_nms``, ``coulomb_friction_nm``,
    ``torque_scale``.
    """

    continuous_torque_nm: float = _GM6020_TORQUE_NM
    no_load_speed_rad_s: float = _GM6020_NO_LOAD_RPM * _RPM_TO_RAD_PER_S
    stall_torque_nm: float = _GM6020_TORQUE_NM
    viscous_friction_left_nms: float = 0.0
    viscous_friction_right_nms: float = 0.0
    coulomb_friction_left_nm: float = 0.0
    coulomb_friction_right_nm: float = 0.0
    torque_scale_left: float = 1.0
    torque_scale_right: float = 1.0
    name: str = field(default="GM6020", compare=False)

    def __post_init__(self) -> None:
        for f in ("continuous_torque_nm", "no_load_speed_rad_s", "stall_torque_nm"):
            check_positive("MotorParams", f, getattr(self, f))
        for f in ("torque_scale_left", "torque_scale_right"):
            check_positive("MotorParams", f, getattr(self, f))
        for f in ("viscous_friction_left_nms", "viscous_friction_right_nms", "coulomb_friction_left_nm",
                  "coulomb_friction_right_nm"):
            check_real("MotorParams", f, getattr(self, f), 0.0)
        if self.stall_torque_nm < self.continuous_torque_nm:
            raise ValueError(
                f"MotorParams.stall_torque_nm = {self.stall_torque_nm!r} is below continuous_torque_nm = "
                f"{self.continuous_torque_nm!r}: the torque-speed line must start at or above the continuous "
                "torque"
            )

    @property
    def viscous_friction_nms(self) -> tuple[float, float]:
        """(shoulder_left, shoulder_right) viscous friction (N m s/rad)."""
        return (self.viscous_friction_left_nms, self.viscous_friction_right_nms)

    @property
    def coulomb_friction_nm(self) -> tuple[float, float]:
        """(shoulder_left, shoulder_right) Coulomb friction (N m)."""
        return (self.coulomb_friction_left_nm, self.coulomb_friction_right_nm)

    @property
    def torque_scale(self) -> tuple[float, float]:
        """(shoulder_left, shoulder_right) torque scale."""
        return (self.torque_scale_left, self.torque_scale_right)

    def torque_limit_nm(self, speed_rad_s):
        """The largest |tau| (N m) available at joint speed ``speed_rad_s`` (scalar or array), >= 0."""
        line = self.stall_torque_nm * (1.0 - np.abs(speed_rad_s) / self.no_load_speed_rad_s)
        return np.clip(line, 0.0, self.continuous_torque_nm)


GM6020 = MotorParams()
"""DJI RoboMaster GM6020, the paper robot's shoulder motor: 1.2 N m continuous, 200 rpm (20.9 rad/s)."""


@dataclass(frozen=True)
class RobotParams:
    """Geometry and mass properties of the three-link robot (arms are identical).

    Attributes:
        arm_length_m: bar (gripper centre) to shoulder axis, L.
        arm_mass_kg: mass of one arm including its gripper.
        arm_inertia_inplane_kgm2: arm's moment of inertia about its COM for the swing rotation (table "X").
        arm_inertia_axial_kgm2: arm's moment of inertia about its long axis (table "Z").
        body_length_m: shoulder axis to the lower end of the body, L_b.
        body_mass_kg, body_inertia_inplane_kgm2, body_inertia_axial_kgm2: as for the arm.
        bar_radius_m: radius of a monkey bar.
        capture_radius_m: largest distance between gripper centre and bar axis at which a closing gripper
            still catches the bar (set by the jaw opening of the four-bar gripper).
        gripper_width_m: extent of a gripper along the ladder; two hands cannot hold bars closer than this.
        motor: the two shoulder motors (identical), :class:`MotorParams`; the paper's GM6020 by default.
    """

    arm_length_m: float
    arm_mass_kg: float
    arm_inertia_inplane_kgm2: float
    arm_inertia_axial_kgm2: float
    body_length_m: float
    body_mass_kg: float
    body_inertia_inplane_kgm2: float
    body_inertia_axial_kgm2: float
    bar_radius_m: float = 0.0125
    capture_radius_m: float = 0.02
    gripper_width_m: float = 0.06
    motor: MotorParams = GM6020
    name: str = field(default="robot", compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.motor, dict):  # from to_dict() / a parameter file
            object.__setattr__(self, "motor", MotorParams(**self.motor))
        if not isinstance(self.motor, MotorParams):
            raise ValueError(f"RobotParams.motor = {self.motor!r}: must be a MotorParams (or its dict)")
        for f in (
            "arm_length_m", "arm_mass_kg", "arm_inertia_inplane_kgm2", "arm_inertia_axial_kgm2",
            "body_length_m", "body_mass_kg", "body_inertia_inplane_kgm2", "body_inertia_axial_kgm2",
            "bar_radius_m", "capture_radius_m", "gripper_width_m",
        ):
            check_positive("RobotParams", f, getattr(self, f))
        # A rigid body's principal moments obey the triangle inequality I_a + I_b >= I_c. With the third
        # moment equal to the in-plane one, that leaves: axial <= 2 * in-plane.
        for link in ("arm", "body"):
            inplane = getattr(self, f"{link}_inertia_inplane_kgm2")
            axial = getattr(self, f"{link}_inertia_axial_kgm2")
            if axial > 2.0 * inplane:
                raise ValueError(
                    f"RobotParams.{link}_inertia_axial_kgm2 = {axial!r} exceeds "
                    f"2 * {link}_inertia_inplane_kgm2 = {2 * inplane!r}: no rigid body has such inertia "
                    "(allowed range: 0 < axial <= 2 * in-plane)"
                )
        if self.capture_radius_m >= self.arm_length_m:
            raise ValueError(
                f"RobotParams.capture_radius_m = {self.capture_radius_m!r} must be smaller than the arm "
                f"length {self.arm_length_m!r}"
            )

    @property
    def total_mass_kg(self) -> float:
        return 2.0 * self.arm_mass_kg + self.body_mass_kg

    @property
    def arm_mass_fraction(self) -> float:
        """Share of the total mass in one arm (the paper's 13.3 %)."""
        return self.arm_mass_kg / self.total_mass_kg

    def replace(self, **changes) -> RobotParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


def cuboid_link_inertia(mass_kg: float, length_m: float, width_m: float) -> tuple[float, float]:
    """(in-plane, axial) moments of a uniform cuboid link of square cross section ``width_m``.

    The design study's body model: I_inplane = m (l^2 + w^2) / 12, I_axial = m w^2 / 6.
    """
    if mass_kg <= 0 or length_m < 0 or width_m <= 0:
        raise ValueError(
            f"cuboid_link_inertia(mass={mass_kg}, length={length_m}, width={width_m}): need mass > 0, "
            "length >= 0, width > 0"
        )
    return mass_kg * (length_m**2 + width_m**2) / 12.0, mass_kg * width_m**2 / 6.0


PAPER_ROBOT = RobotParams(
    arm_length_m=0.3098,
    arm_mass_kg=0.384,
    arm_inertia_inplane_kgm2=0.001694,
    arm_inertia_axial_kgm2=0.0002355,
    body_length_m=0.08182,
    body_mass_kg=2.111,
    body_inertia_inplane_kgm2=0.01712,
    body_inertia_axial_kgm2=0.01230,
    name="paper_robot",
)
"""The hardware robot of the paper's parameter table."""


def _disturbance_robot() -> RobotParams:
    # 9 kg in all with 2 kg per arm (the paper's disturbance experiment). The paper gives no lengths; these
    # are the paper robot's proportions scaled up until T = 2 T_freefall = 1.2 s over bars spaced
    # 1.3 L apart (the paper robot's 0.4 m / 0.31 m): L = 1.0 m, L_b = 0.25 m. Links are uniform cuboids.
    arm_length, body_length = 1.0, 0.25
    arm_inplane, arm_axial = cuboid_link_inertia(2.0, arm_length, 0.06)
    body_inplane, body_axial = cuboid_link_inertia(5.0, body_length, 0.25)
    return RobotParams(
        arm_length_m=arm_length,
        arm_mass_kg=2.0,
        arm_inertia_inplane_kgm2=arm_inplane,
        arm_inertia_axial_kgm2=arm_axial,
        body_length_m=body_length,
        body_mass_kg=5.0,
        body_inertia_inplane_kgm2=body_inplane,
        body_inertia_axial_kgm2=body_axial,
        capture_radius_m=0.04,
        gripper_width_m=0.12,
        name="disturbance_robot",
    )


DISTURBANCE_ROBOT = _disturbance_robot()
"""The 9 kg robot with 2 kg arms of the paper's disturbance experiment (lengths chosen here, see above)."""

DISTURBANCE_SPACING_M = 1.3
"""Bar spacing of the disturbance experiment (1.3 arm lengths, as for the paper robot at 0.4 m)."""


@dataclass(frozen=True)
class Ladder:
    """A row of bars: bar 0 at the origin, bar i+1 at bar i + (spacings[i], heights[i]).

    Attributes:
        spacings_m: horizontal distance to the next bar, one per gap (> 0).
        heights_m: vertical rise to the next bar, one per gap (default all 0).
    """

    spacings_m: tuple[float, ...]
    heights_m: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        spacings = tuple(float(s) for s in self.spacings_m)
        if len(spacings) < 1:
            raise ValueError("Ladder.spacings_m: need at least one gap (two bars)")
        heights = (
            (0.0,) * len(spacings) if self.heights_m is None else tuple(float(h) for h in self.heights_m)
        )
        if len(heights) != len(spacings):
            raise ValueError(
                f"Ladder.heights_m has {len(heights)} entries but spacings_m has {len(spacings)}: "
                "one height per gap"
            )
        for i, s in enumerate(spacings):
            check_positive("Ladder", f"spacings_m[{i}]", s, "m")
        for i, h in enumerate(heights):
            check_real("Ladder", f"heights_m[{i}]", h, unit="m")
        object.__setattr__(self, "spacings_m", spacings)
        object.__setattr__(self, "heights_m", heights)

    @property
    def num_bars(self) -> int:
        return len(self.spacings_m) + 1

    @property
    def bar_positions(self) -> np.ndarray:
        """(num_bars, 2) world (x, z) of each bar's axis."""
        steps = np.column_stack([self.spacings_m, self.heights_m])
        return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])
