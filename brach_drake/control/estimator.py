"""The swing state estimate from what the MCU measures (mirrors ``embedded/firmware/estimator.c``).

The MCU has the shoulders' encoder angles (q2, q3; the GM6020's 8192 counts/rev) and the body IMU. The IMU
gives the body's absolute angle beta = q1 + q2: the accelerometer's tilt at rest initialises it, the gyro
(d beta / dt) integrates it (trapezoidal rule). Then, as in the firmware,

    q1 = beta - q2,     v1 = gyro - v2.

The firmware's complementary filter also pulls beta toward the accelerometer's tilt with the weight
dt / 2 s; during a swing that tilt is dominated by the swing's own accelerations (which this simulation
does not model as an accelerometer reading), so here the accelerometer is read only at rest, for the
initial angle, and beta is then the gyro's integral.

The shoulder rates come from a third-order observer on the encoder angles (triple pole at -w):
qh' = vh + 3 w e, vh' = a + dh + 3 w^2 e, dh' = w^3 e with e = z - qh, where a is the shoulders'
acceleration the nominal model predicts under the torque being commanded (a = 0 without a model) and dh
estimates the acceleration it misses (a push, model error), so neither a push nor the model's error
leaves a lasting rate error.

:class:`ImuEncoderSensors` makes the measurements from the plant's true state (quantization, gyro noise
and bias, seeded); :class:`SwingStateEstimator` sees only them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from ..disturbance import GM6020_COUNTS_PER_REV
from ..layout import SWING_STATE, Layout
from ..params import RobotParams, check_positive, check_real
from ..symbolic_dynamics import compiled_swing_dynamics

__all__ = ["SensorModel", "MEASUREMENTS", "ImuEncoderSensors", "SwingStateEstimator"]

_Q, _V, _QA = SWING_STATE.slice("q"), SWING_STATE.slice("v"), SWING_STATE.slice("q_actuated")
_Q1, _Q2, _V1, _V2 = (SWING_STATE.index(f) for f in ("q1", "q2", "v1", "v2"))


@dataclass(frozen=True)
class SensorModel:
    """What the MCU's sensors add to the truth.

    Attributes:
        counts_per_rev: shoulder encoder resolution (None: exact angles).
        gyro_noise_std_radps: white noise per 1 kHz sample of the gyro (rad/s).
        gyro_bias_radps: constant gyro bias (rad/s).
        tilt_error_rad: error of the accelerometer's tilt at rest (initial body angle, rad).
        seed: the noise seed; period_s: the sample period (s).
    """

    counts_per_rev: int | None = GM6020_COUNTS_PER_REV
    gyro_noise_std_radps: float = 0.0
    gyro_bias_radps: float = 0.0
    tilt_error_rad: float = 0.0
    seed: int = 0
    period_s: float = 1e-3

    def __post_init__(self) -> None:
        c = self.counts_per_rev
        if c is not None and (isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c <= 0):
            raise ValueError(f"SensorModel: counts_per_rev = {c!r} must be an integer > 0 or None")
        check_real("SensorModel", "gyro_noise_std_radps", self.gyro_noise_std_radps, 0.0, unit="rad/s")
        check_real("SensorModel", "gyro_bias_radps", self.gyro_bias_radps, unit="rad/s")
        check_real("SensorModel", "tilt_error_rad", self.tilt_error_rad, unit="rad")
        check_positive("SensorModel", "period_s", self.period_s, "s")


MEASUREMENTS = Layout("Measurements", encoder_angles=2, gyro=1, tilt_at_rest=1)
"""What the MCU measures: ``encoder_angles`` (q2, q3 in whole counts), ``gyro`` (d(q1 + q2)/dt + bias +
noise, rad/s), ``tilt_at_rest`` (beta + tilt error, rad: the accelerometer's tilt, read at rest)."""
_ENC = MEASUREMENTS.slice("encoder_angles")
_GYRO_M, _TILT = MEASUREMENTS.index("gyro"), MEASUREMENTS.index("tilt_at_rest")


class ImuEncoderSensors(LeafSystem):
    """Input ``state`` (6, the plant's true x). Output ``measurements`` (:data:`MEASUREMENTS`, 4).

    Input ports:
        ``state``: the plant's true x

    Output ports:
        ``measurements``: MEASUREMENTS: q2, q3 in whole encoder counts, d(q1 + q2)/dt + bias + noise (rad/s),
            beta + tilt error (rad)
    """

    def __init__(self, model: SensorModel | None = None):
        super().__init__()
        self.model = model or SensorModel()
        if not isinstance(self.model, SensorModel):
            raise ValueError(f"ImuEncoderSensors: model must be a SensorModel, got {type(model).__name__}")
        c = self.model.counts_per_rev
        self.resolution_rad = None if c is None else 2.0 * math.pi / c
        self._x = self.DeclareVectorInputPort("state", 6)
        # one port for all (one Python call per sample instead of three)
        self.DeclareVectorOutputPort("measurements", BasicVector(MEASUREMENTS.size), self._calc)

    def _calc(self, context, output) -> None:
        x = self._x.Eval(context)
        m = self.model
        q = x[_QA].tolist()
        r = self.resolution_rad
        if r is not None:  # round() is numpy's round half to even
            q = [r * float(round(qj / r)) for qj in q]
        noise = 0.0
        if m.gyro_noise_std_radps > 0:
            k = max(int(math.floor(context.get_time() / m.period_s + 1e-9)), 0)
            noise = m.gyro_noise_std_radps * float(np.random.default_rng([m.seed, 7, k]).standard_normal())
        gyro = x[_V1] + x[_V2] + m.gyro_bias_radps + noise  # the body's rate
        tilt = x[_Q1] + x[_Q2] + m.tilt_error_rad  # the body's angle
        output.SetFromVector([q[0], q[1], gyro, tilt])  # MEASUREMENTS


# Discrete state layout of SwingStateEstimator.
_BETA, _QH, _VH, _INIT, _GYRO, _DH, _ROLE = 0, slice(1, 3), slice(3, 5), 5, 6, slice(7, 9), 9


class SwingStateEstimator(LeafSystem):
    """x_hat from encoders and IMU at ``rate_hz`` (see the module docstring).

    Inputs: ``measurements`` (:data:`MEASUREMENTS`, 4), ``u`` (2, optional: the torque
    command being applied; with ``model_params`` its nominal-model acceleration is fed forward in the rate
    filter, which removes the filter's lag behind accelerations), ``role`` (1, optional: the holding hand
    of a traverse; a change means new swing coordinates, and the estimate starts afresh from that sample's
    measurements, as at the first).
    Output: ``x_hat`` (6) = [q1, q2, q3, v1, v2, v3], the estimate at the current sample (it includes that
    sample's measurements); zero before the first sample.
    Discrete state (10): beta, filtered q2, q3, filtered v2, v3, initialised flag, gyro, unmodelled
    accelerations (2), role, at the last sample.

    Args:
        velocity_bandwidth_hz: w / 2 pi of the observer (default 30 Hz; see ``docs/control.md``).
        model_params: the controller's nominal model, for the acceleration feedforward (None: none).

    Input ports:
        ``measurements``: MEASUREMENTS: the encoders' q2, q3, the IMU's body rate (rad/s) and tilt at rest
            (rad)
        ``u``: optional: the torque command being applied, for the model's acceleration feedforward (N m)
        ``role``: optional: a traverse's holding hand; a change restarts the estimate (new swing coordinates)

    Output ports:
        ``x_hat``: the estimate [q1, q2, q3, v1, v2, v3] at the current sample; zero before the first
    """

    def __init__(
        self,
        rate_hz: float = 1000.0,
        velocity_bandwidth_hz: float = 30.0,
        model_params: RobotParams | None = None,
    ):
        super().__init__()
        for name, v in (("rate_hz", rate_hz), ("velocity_bandwidth_hz", velocity_bandwidth_hz)):
            check_positive("SwingStateEstimator", name, v, "Hz")
        if model_params is not None and not isinstance(model_params, RobotParams):
            raise ValueError(
                f"SwingStateEstimator: model_params must be RobotParams or None, got {model_params!r}"
            )
        self.period_s = 1.0 / rate_hz
        w = 2.0 * math.pi * velocity_bandwidth_hz
        if w * self.period_s > 0.3:
            raise ValueError(
                f"SwingStateEstimator: velocity_bandwidth_hz = {velocity_bandwidth_hz!r} is too high for "
                f"rate_hz = {rate_hz!r} (need 2 pi bandwidth / rate <= 0.3)"
            )
        self.omega = w
        # the nominal model's accelerations kernel and constants (called with floats: no conversions)
        self._acc = None
        if model_params is not None:
            dynamics = compiled_swing_dynamics(model_params)
            self._acc = (dynamics.kernels.accelerations, dynamics.constants)
        self._meas = self.DeclareVectorInputPort("measurements", MEASUREMENTS.size)
        self._u = self.DeclareVectorInputPort("u", 2)
        self._role = self.DeclareVectorInputPort("role", 1)
        self._s = self.DeclareDiscreteState(10)
        # The filter's step at this sample is read twice per sample (by the controller through x_hat, and by
        # this update), from the same context: computed once, as a cache entry of everything it reads.
        self._step = self.DeclareCacheEntry(
            "corrected_state",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(10)),
                calc=lambda context, value: value.set_value(self._corrected(context)),
            ),
            {self.all_sources_ticket()},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self.period_s, 0.0, self._update)
        self.DeclareVectorOutputPort("x_hat", BasicVector(6), self._calc)

    def _corrected(self, context) -> np.ndarray:
        """The state after this sample's measurements (the filter's step from the last sample)."""
        s = np.array(context.get_discrete_state(self._s).get_value())
        m = self._meas.Eval(context)
        z, gyro = np.asarray(m[_ENC], float), float(m[_GYRO_M])
        dt, w = self.period_s, self.omega
        role = float(self._role.Eval(context)[0]) if self._role.HasValue(context) else 0.0
        if s[_INIT] < 0.5 or role != s[_ROLE]:  # first sample (at rest on the bar), or new coordinates
            s[_BETA] = float(m[_TILT])
            s[_QH], s[_VH], s[_DH], s[_INIT], s[_GYRO], s[_ROLE] = z, 0.0, 0.0, 1.0, gyro, role
            return s
        # A traverse's swing coordinates are wrapped to its reference's branch: an encoder angle that jumps by
        # a whole turn between samples changed branch (a real encoder never does); the filter follows it,
        # and the body angle with the offset angle q2 (q1 = beta - q2 keeps its branch).
        # Per joint in Python floats: numpy's elementwise operations in the same order, without the cost of
        # ~20 small numpy calls per sample (round() is numpy's round half to even).
        two_pi = 2.0 * math.pi
        qh, vh, dh = s[_QH].tolist(), s[_VH].tolist(), s[_DH].tolist()
        zl = z.tolist()
        turns = [float(round((zl[j] - qh[j]) / two_pi)) for j in (0, 1)]
        if turns[0] != 0.0 or turns[1] != 0.0:
            qh = [qh[j] + two_pi * turns[j] for j in (0, 1)]
            s[_BETA] += two_pi * turns[0]
        s[_BETA] += 0.5 * (s[_GYRO] + gyro) * dt  # trapezoidal integral of the gyro
        s[_GYRO] = gyro
        a = (0.0, 0.0)
        if self._acc is not None and self._u.HasValue(context):
            # the estimate after the gyro's integral (as _estimate, in floats): q1 = beta - q2, v1 = gyro - v2
            accelerations, c = self._acc
            u = self._u.Eval(context)
            beta = float(s[_BETA])
            a = accelerations(c, beta - zl[0], zl[0], zl[1], gyro - vh[0], vh[0], vh[1], float(u[0]),
                              float(u[1]))[_QA]
        # Semi-implicit step of the third-order observer (triple pole at -w):
        #   qh' = vh + 3 w e,  vh' = a + dh + 3 w^2 e,  dh' = w^3 e,  e = z - qh
        # dh estimates the acceleration the model misses (a push, model error).
        k_d, k_v, k_q = dt * w**3, 3.0 * w * w, 3.0 * w * dt
        for j in (0, 1):
            e = zl[j] - (qh[j] + dt * vh[j])
            dh[j] = dh[j] + k_d * e
            vh[j] = vh[j] + dt * (a[j] + dh[j] + k_v * e)
            qh[j] = qh[j] + dt * vh[j] + k_q * e
        s[_QH], s[_VH], s[_DH] = qh, vh, dh
        return s

    @staticmethod
    def _estimate(s: np.ndarray, z: np.ndarray, gyro: float) -> np.ndarray:
        # Angles as the MCU reads them (the encoders); rates from the filter; q1 = beta - q2, v1 = gyro - v2
        # (in SWING_STATE's order).
        return np.array([s[_BETA] - z[0], z[0], z[1], gyro - s[_VH][0], s[_VH][0], s[_VH][1]])

    def _update(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._s).SetFromVector(self._step.Eval(context))

    def _calc(self, context, output) -> None:
        if context.get_time() < 0:
            output.SetFromVector(np.zeros(6))
            return
        s, m = self._step.Eval(context), self._meas.Eval(context)
        output.SetFromVector(self._estimate(s, np.asarray(m[_ENC], float), float(m[_GYRO_M])))
