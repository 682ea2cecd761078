"""Disturbances and sensor/actuator imperfections, as small systems placed around the plant.

* :class:`SpatialForceDisturbance` pushes a body of a MultibodyPlant at a point with world forces during
  time windows (connect to ``plant.get_applied_spatial_force_input_port()``); by default the swing hand
  (body ``arm_right`` at the origin of frame ``hand_right``). :func:`random_pushes` draws a seeded schedule.
* :func:`add_actuator_delay` puts a sampled delay between the controller and the actuation input. The
  sensors the swing controllers read are the MCU's (:class:`brach_drake.control.estimator.SensorModel`),
  placed with the estimator by :func:`brach_drake.control.chain.add_controller_chain`.
* :class:`EncoderQuantizer`, :class:`SensorNoise` (:func:`add_sensor_chain`, :class:`SensorOptions`) act on
  a whole state vector, for the identification's simulated measurements (``identify/simulate.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, DiagramBuilder, InputPort, LeafSystem, OutputPort
from pydrake.systems.primitives import DiscreteTimeDelay, ZeroOrderHold

from .params import RobotParams, check_positive, check_real

__all__ = [
    "Push",
    "random_pushes",
    "random_swing_pushes",
    "MASS_FIELDS",
    "perturbed_robot",
    "SpatialForceDisturbance",
    "EncoderQuantizer",
    "SensorNoise",
    "SensorOptions",
    "add_sensor_chain",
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


def _spatial_force(resolved: tuple) -> ExternallyAppliedSpatialForce:
    """The ExternallyAppliedSpatialForce of a resolved push (body index, point, world force)."""
    index, p, f = resolved
    force = ExternallyAppliedSpatialForce()
    force.body_index = index
    force.p_BoBq_B = p
    force.F_Bq_W = SpatialForce(np.zeros(3), f)
    return force


def _active_forces(pushes, resolved, t: float) -> list:
    return [_spatial_force(r) for push, r in zip(pushes, resolved, strict=True) if push.active(t)]


def _check_plant(owner: str, plant: MultibodyPlant) -> None:
    if not plant.is_finalized():
        raise ValueError(f"{owner}: finalize the plant first")


class SpatialForceDisturbance(LeafSystem):
    """Output ``spatial_forces``: the list of ExternallyAppliedSpatialForce of the pushes active at t.

    Resolves body and point names against ``plant`` (finalized) at construction, so a wrong name fails
    early with the names that exist.

    ``switched=False`` (default): the output is computed from the context's time at every evaluation
    (every integrator stage of a continuous plant). ``switched=True`` (the robust swing's continuous plant):
    which pushes act is discrete state (one flag per push), set at the simulator's initialization and by
    events at each window's start and end, so the force is piecewise constant between events: it is
    computed once per change, and the integrator steps to each window's edges instead of across them.
    Outside a simulator (a context whose time was set by hand), :meth:`set_active` sets the flags for the
    context's time. (With the hybrid closed loop's discrete ladder plant the switched pushes changed a
    test's outcome, not investigated: it keeps the default.)

    Output ports:
        ``spatial_forces``: the ExternallyAppliedSpatialForce of the pushes active at t
    """

    def __init__(self, plant: MultibodyPlant, pushes, switched: bool = False):
        super().__init__()
        _check_plant("SpatialForceDisturbance", plant)
        self.pushes = tuple(pushes)
        try:
            self._resolved = [_resolve_push(plant, push) for push in self.pushes]
        except ValueError as err:
            raise ValueError(f"SpatialForceDisturbance: {err}") from None
        if not isinstance(switched, bool):
            raise ValueError(f"SpatialForceDisturbance: switched = {switched!r} must be True or False")
        self.switched = switched
        self._forces = [_spatial_force(r) for r in self._resolved]
        self._active = None
        if switched:
            self._active = self.DeclareDiscreteState(len(self.pushes))
            self.DeclareInitializationDiscreteUpdateEvent(self._update)
            for push in self.pushes:
                # events at the window's first edge at t >= 0 and every duration after it (its end among
                # them: start_s + 1 * duration_s is end_s to the bit); later ones change nothing
                edge = push.start_s if push.start_s >= 0 else push.end_s
                if edge >= 0:
                    self.DeclarePeriodicDiscreteUpdateEvent(push.duration_s, edge, self._update)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: Value[list[ExternallyAppliedSpatialForce]](),
            self._calc,
            prerequisites_of_calc={self.xd_ticket() if switched else self.time_ticket()},
        )

    def forces_at(self, t: float) -> list:
        return _active_forces(self.pushes, self._resolved, t)

    def _flags(self, t: float) -> list[float]:
        return [1.0 if push.active(t) else 0.0 for push in self.pushes]

    def set_active(self, context) -> None:
        """Set the flags (``switched``) in this system's ``context`` to the pushes active at its time."""
        if self._active is not None:
            context.get_mutable_discrete_state(self._active).SetFromVector(self._flags(context.get_time()))

    def _update(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._active).SetFromVector(self._flags(context.get_time()))

    def _calc(self, context, output) -> None:
        if self._active is None:
            flags = self._flags(context.get_time())
        else:
            flags = context.get_discrete_state(self._active).get_value()
        output.set_value([f for f, on in zip(self._forces, flags, strict=True) if on > 0.5])


class SwingPushes(LeafSystem):
    """Pushes timed from each swing's release, for traverses whose swing start times are known only as
    they happen.

    Input ``swing_clock`` (2: [swing index, time since its release (s)], index -1 outside swings); output
    ``spatial_forces``: the pushes of ``pushes_by_swing[k]`` active at that swing time while swing k runs
    (a Push's ``start_s`` counts from the swing's release).

    Input ports:
        ``swing_clock``: [swing index, time since its release (s)]; index -1 outside swings

    Output ports:
        ``spatial_forces``: the pushes of the running swing active at that swing time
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


class EncoderQuantizer(LeafSystem):
    """Rounds the joint angles of a state [q, v] to whole encoder counts (velocities pass through).

    ``counts_per_rev`` (default the GM6020's 8192) and which angles are quantized (default all three; on
    the robot the passive wrist angle is estimated, not read from an encoder, so exclude it if wanted).

    Input ports:
        ``state``: a state [q, v]

    Output ports:
        ``state_measured``: the same with the chosen angles rounded to whole encoder counts
    """

    def __init__(
        self,
        counts_per_rev: int = GM6020_COUNTS_PER_REV,
        num_positions: int = 3,
        joints: tuple[int, ...] | None = None,
    ):
        super().__init__()
        if not (isinstance(counts_per_rev, (int, np.integer)) and counts_per_rev > 0):
            raise ValueError(f"EncoderQuantizer(counts_per_rev={counts_per_rev!r}): must be an integer > 0")
        joints = tuple(range(num_positions)) if joints is None else tuple(joints)
        if any(not 0 <= j < num_positions for j in joints):
            raise ValueError(f"EncoderQuantizer(joints={joints}): indices must be in [0, {num_positions})")
        self.resolution_rad = 2.0 * math.pi / counts_per_rev
        self._joints = list(joints)
        n = 2 * num_positions
        self._in = self.DeclareVectorInputPort("state", n)
        self.DeclareVectorOutputPort("state_measured", BasicVector(n), self._calc)

    def _calc(self, context, output) -> None:
        x = np.array(self._in.Eval(context), float)
        x[self._joints] = self.resolution_rad * np.round(x[self._joints] / self.resolution_rad)
        output.SetFromVector(x)


class SensorNoise(LeafSystem):
    """Adds zero-mean Gaussian noise to a vector, redrawn every ``period_s`` (held in between).

    Sample k's noise is a pure function of (seed, k), so runs are reproducible and no generator state is
    kept outside the context.

    Input ports:
        ``in``: the vector to disturb

    Output ports:
        ``out``: it plus zero-mean Gaussian noise, redrawn every period_s
    """

    def __init__(self, std, seed: int, period_s: float = 1e-3):
        super().__init__()
        self.std = np.asarray(std, float).ravel()
        if self.std.size == 0 or not np.all(np.isfinite(self.std)) or np.any(self.std < 0):
            raise ValueError(f"SensorNoise(std={std!r}): need a vector of finite standard deviations >= 0")
        if not period_s > 0:
            raise ValueError(f"SensorNoise(period_s={period_s!r}): must be > 0 (s)")
        self.seed, self.period_s = int(seed), float(period_s)
        n = self.std.size
        self._in = self.DeclareVectorInputPort("in", n)
        self.DeclareVectorOutputPort("out", BasicVector(n), self._calc)

    def noise(self, t: float) -> np.ndarray:
        k = int(math.floor(t / self.period_s + 1e-9))
        return self.std * np.random.default_rng([self.seed, max(k, 0)]).standard_normal(self.std.size)

    def _calc(self, context, output) -> None:
        output.SetFromVector(self._in.Eval(context) + self.noise(context.get_time()))


@dataclass(frozen=True)
class SensorOptions:
    """Imperfections of the controller's inputs and outputs, as on the real robot.

    Attributes:
        counts_per_rev: encoder quantization of the joint angles (None: exact angles).
        quantized_joints: which of q1, q2, q3 are quantized.
        noise_std_rad, noise_std_radps: Gaussian noise on angles and rates (0: none), seeded by ``seed``.
        actuator_delay_s: transport delay of the torque command (0: none), a whole number of ``period_s``.
        period_s: sample period of noise and delay (the controller's).
    """

    counts_per_rev: int | None = None
    quantized_joints: tuple[int, ...] = (0, 1, 2)
    noise_std_rad: float = 0.0
    noise_std_radps: float = 0.0
    actuator_delay_s: float = 0.0
    seed: int = 0
    period_s: float = 1e-3

    def __post_init__(self) -> None:
        if self.actuator_delay_s < 0 or not math.isfinite(self.actuator_delay_s):
            raise ValueError(f"SensorOptions.actuator_delay_s = {self.actuator_delay_s!r}: must be >= 0 (s)")
        steps = self.actuator_delay_s / self.period_s
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"SensorOptions.actuator_delay_s = {self.actuator_delay_s!r}: must be a whole "
                f"number of periods of {self.period_s} s"
            )
        if self.noise_std_rad < 0 or self.noise_std_radps < 0:
            raise ValueError("SensorOptions: noise standard deviations must be >= 0")

    @property
    def delay_steps(self) -> int:
        return int(round(self.actuator_delay_s / self.period_s))


def add_sensor_chain(builder: DiagramBuilder, state_port: OutputPort, options: SensorOptions) -> OutputPort:
    """Insert quantization and noise after ``state_port`` (size 6); returns the port the controller reads."""
    port = state_port
    if options.counts_per_rev is not None:
        q = builder.AddNamedSystem(
            "encoder_quantizer", EncoderQuantizer(options.counts_per_rev, 3, options.quantized_joints)
        )
        builder.Connect(port, q.get_input_port())
        port = q.get_output_port()
    if options.noise_std_rad > 0 or options.noise_std_radps > 0:
        std = [options.noise_std_rad] * 3 + [options.noise_std_radps] * 3
        n = builder.AddNamedSystem("sensor_noise", SensorNoise(std, options.seed, options.period_s))
        builder.Connect(port, n.get_input_port())
        port = n.get_output_port()
    return port


def add_actuator_delay(
    builder: DiagramBuilder,
    actuation_port: InputPort,
    delay,
    size: int = 2,
    *,
    period_s: float = 1e-3,
    name: str = "actuator_delay",
) -> InputPort:
    """Put a transport delay before ``actuation_port``; returns the port the controller should drive
    (``actuation_port`` itself without delay). ``delay``: the delay in s (a whole number of ``period_s``,
    >= 0), or a :class:`SensorOptions` (its ``actuator_delay_s`` and ``period_s``).

    The delay is counted relative to a controller sampled every ``period_s`` at the same instants (the
    cascaded PID): a discrete system reading it at a shared sample sees the value from the previous sample,
    so one period of delay is a sample-and-hold and n periods a hold plus n - 1 delay steps.
    """
    if isinstance(delay, SensorOptions):
        delay_s, period_s = delay.actuator_delay_s, delay.period_s
    else:
        delay_s = delay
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
