"""Disturbances and sensor/actuator imperfections, as small systems placed around the plant.

* :class:`SpatialForceDisturbance` pushes a body of a MultibodyPlant at a point with world forces during
  time windows (connect to ``plant.get_applied_spatial_force_input_port()``); by default the swing hand
  (body ``arm_right`` at the origin of frame ``hand_right``). :func:`random_pushes` draws a seeded schedule.
* :func:`add_actuator_delay` puts a sampled delay between the controller and the actuation input. The
  sensors the controller reads are the MCU's (:class:`brach_drake.control.estimator.SensorModel`), placed
  with the estimator by :func:`brach_drake.control.chain.add_controller_chain`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, InputPort, LeafSystem
from pydrake.systems.primitives import DiscreteTimeDelay, ZeroOrderHold

from .params import RobotParams, check_positive, check_real

__all__ = [
    "Push",
    "random_pushes",
    "random_swing_pushes",
    "MASS_FIELDS",
    "perturbed_robot",
    "SpatialForceDisturbance",
    "add_actuator_delay",
    "GM6020_COUNTS_PER_REV",
]

GM6020_COUNTS_PER_REV = 8192
"""The GM6020's absolute encoder: 13 bit per mechanical revolution."""


@dataclass(frozen=True)
class Push:
    """A constant world force (N) on a body point during [start_s, start_s + duration_s).

    Attributes:
        start_s, duration_s: the window (s; duration > 0).
        force_n: world force (fx, fy, fz); the paper's planar robot uses fx, fz.
        body: name of the body pushed; point_m: the point in that body's frame, or None for the origin of
            the frame ``frame`` (default: the swing hand's gripper centre).
    """

    start_s: float
    duration_s: float
    force_n: tuple[float, float, float]
    body: str = "arm_right"
    frame: str | None = "hand_right"
    point_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        check_real("Push", "start_s", self.start_s, unit="s")
        check_positive("Push", "duration_s", self.duration_s, "s")
        f = np.asarray(self.force_n, float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(
                f"Push.force_n = {self.force_n!r}: must be a finite world force (fx, fy, fz) in N"
            )
        object.__setattr__(self, "force_n", tuple(float(c) for c in f))
        if self.point_m is not None:
            p = np.asarray(self.point_m, float)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(f"Push.point_m = {self.point_m!r}: must be a finite point (x, y, z) in m")
            object.__setattr__(self, "point_m", tuple(float(c) for c in p))

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


def random_pushes(
    seed: int,
    horizon_s: float,
    count: int = 1,
    force_range_n: tuple[float, float] = (5.0, 20.0),
    duration_range_s: tuple[float, float] = (0.05, 0.1),
    body: str = "arm_right",
    frame: str | None = "hand_right",
) -> tuple[Push, ...]:
    """``count`` pushes at uniform random times in [0, horizon - duration), random in-plane directions and
    magnitudes uniform in ``force_range_n``; reproducible from ``seed``."""
    if count < 0 or not horizon_s > 0:
        raise ValueError(f"random_pushes(count={count}, horizon_s={horizon_s}): need count >= 0, horizon > 0")
    lo, hi = force_range_n
    dlo, dhi = duration_range_s
    if not (0 <= lo <= hi and 0 < dlo <= dhi < horizon_s):
        raise ValueError(
            f"random_pushes: need 0 <= force_range_n[0] <= [1] (got {force_range_n}) and "
            f"0 < duration_range_s[0] <= [1] < horizon (got {duration_range_s})"
        )
    rng = np.random.default_rng(seed)
    pushes = []
    for _ in range(count):
        duration = rng.uniform(dlo, dhi)
        start = rng.uniform(0.0, horizon_s - duration)
        angle = rng.uniform(0.0, 2.0 * math.pi)
        magnitude = rng.uniform(lo, hi)
        force = (magnitude * math.cos(angle), 0.0, magnitude * math.sin(angle))
        pushes.append(Push(start, duration, force, body, frame))
    return tuple(pushes)


def random_swing_pushes(
    seed: int,
    durations_s,
    count: int,
    force_range_n: tuple[float, float],
    horizon_fraction: float = 1.0,
) -> tuple[tuple[Push, ...], ...]:
    """Per swing k of a traverse (its duration ``durations_s[k]``), ``count`` :func:`random_pushes` on the
    swing hand within the first ``horizon_fraction`` of the swing, timed from its release; swing k's
    pushes come from the seed sequence (seed, k). For ``TraverseOptions.pushes``."""
    if not 0.0 < horizon_fraction <= 1.0:
        raise ValueError(f"random_swing_pushes: horizon_fraction = {horizon_fraction!r} must be in (0, 1]")
    return tuple(
        random_pushes(
            int(np.random.SeedSequence([seed, k]).generate_state(1)[0]),
            horizon_fraction * float(duration),
            count,
            force_range_n,
        )
        for k, duration in enumerate(durations_s)
    )


MASS_FIELDS = ("arm_mass_kg", "body_mass_kg", "arm_inertia_inplane_kgm2", "body_inertia_inplane_kgm2")
"""The fields :func:`perturbed_robot` scales."""


def perturbed_robot(params: RobotParams, seed: int, spread: float) -> RobotParams:
    """Model mismatch: ``params`` with each link's mass and in-plane inertia scaled by U(1 - spread,
    1 + spread), reproducible from ``seed`` (the robustness campaign's plant)."""
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"perturbed_robot: spread = {spread!r} must be in [0, 1)")
    rng = np.random.default_rng([seed, 1])
    changes = {f: getattr(params, f) * rng.uniform(1 - spread, 1 + spread) for f in MASS_FIELDS}
    # keep the axial moments valid (axial <= 2 in-plane)
    changes["arm_inertia_axial_kgm2"] = min(
        params.arm_inertia_axial_kgm2, 2 * changes["arm_inertia_inplane_kgm2"]
    )
    changes["body_inertia_axial_kgm2"] = min(
        params.body_inertia_axial_kgm2, 2 * changes["body_inertia_inplane_kgm2"]
    )
    return params.replace(**changes)


def _resolve_push(plant: MultibodyPlant, push: Push) -> tuple:
    """(body index, point in the body frame, world force) of ``push`` in ``plant``; ValueError naming what
    exists for a wrong body or frame name."""
    if not isinstance(push, Push):
        raise ValueError(f"{push!r} is not a Push")
    if not plant.HasBodyNamed(push.body):
        robot = "brachiation_robot"
        names = (
            [plant.get_body(i).name() for i in plant.GetBodyIndices(plant.GetModelInstanceByName(robot))]
            if plant.HasModelInstanceNamed(robot)
            else []
        )
        raise ValueError(f"Push.body = {push.body!r}: no such body in the plant (bodies: {names})")
    body = plant.GetBodyByName(push.body)
    if push.point_m is not None:
        p_BoBq_B = np.asarray(push.point_m)
    elif push.frame is not None:
        if not plant.HasFrameNamed(push.frame):
            raise ValueError(f"Push.frame = {push.frame!r}: no such frame in the plant")
        frame = plant.GetFrameByName(push.frame)
        if frame.body().index() != body.index():
            raise ValueError(
                f"Push.frame = {push.frame!r} is on body {frame.body().name()!r}, "
                f"not on Push.body = {push.body!r}"
            )
        p_BoBq_B = frame.GetFixedPoseInBodyFrame().translation()
    else:
        p_BoBq_B = np.zeros(3)
    return body.index(), np.array(p_BoBq_B, float), np.array(push.force_n)


def _active_forces(pushes, resolved, t: float) -> list:
    out = []
    for push, (index, p, f) in zip(pushes, resolved, strict=True):
        if push.active(t):
            force = ExternallyAppliedSpatialForce()
            force.body_index = index
            force.p_BoBq_B = p
            force.F_Bq_W = SpatialForce(np.zeros(3), f)
            out.append(force)
    return out


def _check_plant(owner: str, plant: MultibodyPlant) -> None:
    if not plant.is_finalized():
        raise ValueError(f"{owner}: finalize the plant first")


class SpatialForceDisturbance(LeafSystem):
    """Output ``spatial_forces``: the list of ExternallyAppliedSpatialForce of the pushes active at t.

    Resolves body and point names against ``plant`` (finalized) at construction, so a wrong name fails
    early with the names that exist.
    """

    def __init__(self, plant: MultibodyPlant, pushes):
        super().__init__()
        _check_plant("SpatialForceDisturbance", plant)
        self.pushes = tuple(pushes)
        try:
            self._resolved = [_resolve_push(plant, push) for push in self.pushes]
        except ValueError as err:
            raise ValueError(f"SpatialForceDisturbance: {err}") from None
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: Value[list[ExternallyAppliedSpatialForce]](),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def forces_at(self, t: float) -> list:
        return _active_forces(self.pushes, self._resolved, t)

    def _calc(self, context, output) -> None:
        output.set_value(self.forces_at(context.get_time()))


class SwingPushes(LeafSystem):
    """Pushes timed from each swing's release, for traverses whose swing start times are known only as
    they happen.

    Input ``swing_clock`` (2: [swing index, time since its release (s)], index -1 outside swings); output
    ``spatial_forces``: the pushes of ``pushes_by_swing[k]`` active at that swing time while swing k runs
    (a Push's ``start_s`` counts from the swing's release).
    """

    def __init__(self, plant: MultibodyPlant, pushes_by_swing):
        super().__init__()
        _check_plant("SwingPushes", plant)
        self.pushes_by_swing = tuple(tuple(p) for p in pushes_by_swing)
        try:
            self._resolved = [[_resolve_push(plant, p) for p in pushes] for pushes in self.pushes_by_swing]
        except ValueError as err:
            raise ValueError(f"SwingPushes: {err}") from None
        self._clock = self.DeclareVectorInputPort("swing_clock", 2)
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: Value[list[ExternallyAppliedSpatialForce]](), self._calc
        )

    def forces_at(self, swing_index: int, t_swing_s: float) -> list:
        if not 0 <= swing_index < len(self.pushes_by_swing):
            return []
        return _active_forces(self.pushes_by_swing[swing_index], self._resolved[swing_index], t_swing_s)

    def _calc(self, context, output) -> None:
        index, t_swing = self._clock.Eval(context)
        output.set_value(self.forces_at(int(round(index)), float(t_swing)))


def add_actuator_delay(
    builder: DiagramBuilder,
    actuation_port: InputPort,
    delay_s: float,
    period_s: float = 1e-3,
    size: int = 2,
    name: str = "actuator_delay",
) -> InputPort:
    """Put a transport delay of ``delay_s`` (a whole number of ``period_s``, >= 0) before
    ``actuation_port``; returns the port the controller should drive (``actuation_port`` itself without
    delay).

    The delay is counted relative to a controller sampled every ``period_s`` at the same instants (the
    cascaded PID): a discrete system reading it at a shared sample sees the value from the previous sample,
    so one period of delay is a sample-and-hold and n periods a hold plus n - 1 delay steps.
    """
    check_real("add_actuator_delay", "delay_s", delay_s, 0.0, unit="s")
    check_positive("add_actuator_delay", "period_s", period_s, "s")
    steps = delay_s / period_s
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(
            f"add_actuator_delay: delay_s = {delay_s!r}: must be a whole number of periods of {period_s} s"
        )
    steps = int(round(steps))
    if steps == 0:
        return actuation_port
    if steps == 1:
        delay = builder.AddNamedSystem(name, ZeroOrderHold(period_s, size))
    else:
        delay = builder.AddNamedSystem(name, DiscreteTimeDelay(period_s, steps - 1, size))
    builder.Connect(delay.get_output_port(), actuation_port)
    return delay.get_input_port()
