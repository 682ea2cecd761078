"""The MCU's state estimate, computed on the host: the firmware's complementary filter
(``embedded/firmware/estimator.c``) on the sensor readings the SIL/PIL bridge makes from the plant state
(:meth:`~brach_drake.hardware.bridge.FirmwareBridge.sensors`).

A Python controller fed this estimate sees the x_hat the MCU sees, so its run can be compared with the
firmware's sample for sample (tests/test_fw_tvlqr.py). The filter: beta += gyro dt, then
beta += (dt / 2 s) wrap(atan2(f_x, f_z) - beta); q1 = beta - q2, v1 = gyro - v2; q2, q3, v2, v3 exact (the
bridge's encoders are). The arithmetic is the MCU's: binary32, in the firmware's order of operations, on the
binary32 readings of the sensor packet.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..layout import SWING_STATE
from ..params import PAPER_ROBOT, RobotParams
from .bridge import SIL_SENSORS, TICK_S, FirmwareBridge
from .protocol import Hand

EST_TAU_S = 2.0
"""The filter's time constant (firmware ``BD_EST_TAU_S``)."""
_PI32 = np.float32(3.14159265358979)  # the firmware's BD_PI


class FirmwareEstimateTwin(LeafSystem):
    """Input ``state`` (6): the plant's x. Output ``x_hat`` (6): the MCU's estimate at this tick (direct
    feedthrough: the estimate after this tick's reading, as the firmware computes it before its control law).
    Discrete state (4): beta, the IMU point's velocity (2), a valid flag; updated every 1 ms from t = 0.
    The plant is at rest at t = 0: the filter starts from the accelerometer's tilt there plus
    ``initial_offset_rad`` (the MCU's estimate error when the swing starts, e.g. from its telemetry)."""

    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        holding_hand: int = Hand.LEFT,
        initial_offset_rad: float = 0.0,
    ):
        super().__init__()
        self.initial_offset_rad = float(initial_offset_rad)
        self._sensors = FirmwareBridge.sensors.__get__(_SensorGeometry(params, holding_hand))
        self._hand = int(holding_hand)
        self._x = self.DeclareVectorInputPort("state", SWING_STATE.size)
        self._xd = self.DeclareDiscreteState(4)
        self.DeclarePeriodicDiscreteUpdateEvent(TICK_S, 0.0, self._update)
        self.DeclareVectorOutputPort("x_hat", BasicVector(SWING_STATE.size), self._calc)

    def _step(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(new discrete state, x_hat) for this tick."""
        f32 = np.float32
        x = self._x.Eval(context)
        beta, vx, vz, valid = context.get_discrete_state(self._xd).get_value()
        beta = f32(beta)
        s, v_imu = self._sensors(x, np.array([vx, vz]), valid > 0.5)
        S = SIL_SENSORS
        phi, phid = S.read(s, "motor_angle").astype(f32), S.read(s, "motor_speed").astype(f32)
        gyro, fx, fz = f32(S.read(s, "gyro")), f32(S.read(s, "f_x")), f32(S.read(s, "f_z"))
        tilt = np.arctan2(fx, fz)  # binary32 in, binary32 out
        dt = f32(1.0) / f32(round(1.0 / TICK_S))
        if valid > 0.5:
            beta = f32(beta + f32(gyro * dt))
            k_acc = f32(dt / f32(EST_TAU_S))
            wrapped = f32(math.remainder(float(f32(tilt - beta)), float(f32(2.0) * _PI32)))
            beta = f32(beta + f32(k_acc * wrapped))
        else:
            beta = f32(tilt + f32(self.initial_offset_rad))
        h, sw = self._hand, 1 - self._hand
        q2, q3 = f32(_PI32 - phi[h]), f32(phi[sw] - _PI32)
        v2, v3 = f32(-phid[h]), f32(phid[sw])
        x_hat = SWING_STATE.zeros(q1=f32(beta - q2), q2=q2, q3=q3, v1=f32(gyro - v2), v2=v2, v3=v3)
        return np.array([float(beta), v_imu[0], v_imu[1], 1.0]), x_hat

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self._step(context)[0])

    def _calc(self, context, output):
        output.SetFromVector(self._step(context)[1])


class _SensorGeometry:
    """What :meth:`FirmwareBridge.sensors` reads of its bridge (no firmware attached)."""

    def __init__(self, params: RobotParams, holding_hand: int):
        self.params = params
        self.h = int(holding_hand)
        self.temp = 35.0
