"""The MCU's state estimate, computed on the host: the firmware's EKF (``embedded/firmware/ekf.c``, its
Python twin :class:`~brach_drake.ekf.OnboardEkf`) on the sensor readings the SIL/PIL bridge makes from the
plant state (:meth:`~brach_drake.hardware.bridge.FirmwareBridge.sensors`, with the same seeded IMU errors).

A Python controller fed this estimate sees the x_hat the MCU sees, so its run can be compared with the
firmware's sample for sample (tests/test_fw_tvlqr.py). As on the MCU (``firmware.c``): q2, q3, v2, v3 are the
encoders' and motor speeds', q1 and v1 the EKF's; the EKF steps every 1 ms on z = [q2, q3, gyro, f_x, f_z]
under the torque applied since the previous tick, with the held model over intervals the robot hung from
both bars (the release tick's included).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..ekf import EKF_STATE, N_STATE, OnboardEkf
from ..imu import ImuModel
from ..layout import SWING_INPUT, SWING_STATE, Layout
from ..params import PAPER_ROBOT, RobotParams
from .bridge import DEFAULT_IMU, SIL_SENSORS, TICK_S, FirmwareBridge, imu_error_table
from .protocol import Hand

_PI32 = np.float32(3.14159265358979)  # the firmware's BD_PI
HELD_STILL_TICKS = 100
"""The firmware's ``BD_HELD_STILL_MS``: the held model once the gyro has been still this long (1 ms ticks)."""
_TWIN_STATE = Layout("EstimateTwinState", x=N_STATE, P=N_STATE * N_STATE, initialised=1,
                     u_prev=SWING_INPUT.size, v_imu=2, valid=1)


class FirmwareEstimateTwin(LeafSystem):
    """Input ``state`` (6): the plant's x; input ``u`` (2): the joint torques applied from this tick on.
    Output ``x_hat`` (6): the MCU's estimate at this tick (direct feedthrough of ``state`` only: the estimate
    after this tick's reading, as the firmware computes it before its control law). Discrete state: the
    EKF's x and P, the torque of the last tick, the IMU point's velocity; updated every 1 ms from t = 0.

    The swing starts at t = 0 at firmware tick ``start_tick``: the MCU's EKF ran held (both hands on their
    bars, the robot at rest) on ticks 0 .. start_tick - 1, and so does the twin, on the readings of the
    plant's initial state with the IMU errors of those ticks (``imu``, the bridge's model).

    Input ports:
        ``state``: the plant's x
        ``u``: the shoulder torques the MCU applied at this tick (N m): the EKF's prediction input

    Output ports:
        ``x_hat``: the MCU's estimate at this tick (direct feedthrough)
    """

    def __init__(self, params: RobotParams = PAPER_ROBOT, holding_hand: int = Hand.LEFT, start_tick: int = 0,
                 imu: ImuModel | None = DEFAULT_IMU):
        super().__init__()
        if isinstance(start_tick, bool) or not isinstance(start_tick, (int, np.integer)) or start_tick < 0:
            raise ValueError(f"FirmwareEstimateTwin: start_tick = {start_tick!r} must be an integer >= 0")
        self.start_tick = int(start_tick)
        self._geometry = _SensorGeometry(params, holding_hand, imu)
        self._sensors = FirmwareBridge.sensors.__get__(self._geometry)
        self._ekf = OnboardEkf(params)
        self._hand = int(holding_hand)
        self._x = self.DeclareVectorInputPort("state", SWING_STATE.size)
        self._u = self.DeclareVectorInputPort("u", SWING_INPUT.size)
        self._xd = self.DeclareDiscreteState(_TWIN_STATE.size)
        self.DeclarePeriodicDiscreteUpdateEvent(TICK_S, 0.0, self._update)
        self.DeclareVectorOutputPort("x_hat", BasicVector(SWING_STATE.size), self._calc,
                                     {self.input_port_ticket(self._x.get_index()), self.xd_ticket()})

    def _z(self, s) -> np.ndarray:
        """z = [q2, q3, gyro, f_x, f_z] and (q2, q3, v2, v3) of one sensor vector, in binary32 as sent."""
        S, f32 = SIL_SENSORS, np.float32
        phi, phid = S.read(s, "motor_angle").astype(f32), S.read(s, "motor_speed").astype(f32)
        h, sw = self._hand, 1 - self._hand
        q2, q3 = f32(_PI32 - phi[h]), f32(phi[sw] - _PI32)
        v2, v3 = f32(-phid[h]), f32(phid[sw])
        z = np.array([q2, q3, f32(S.read(s, "gyro")), f32(S.read(s, "f_x")), f32(S.read(s, "f_z"))], float)
        return z, (q2, q3, v2, v3)

    def _step(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(new discrete state, x_hat) for this tick."""
        T = _TWIN_STATE
        d = context.get_discrete_state(self._xd).get_value()
        x = self._x.Eval(context)
        k = int(np.floor(context.get_time() / TICK_S + 1e-6))  # the tick whose interval this is
        ekf = self._ekf
        ekf.x, ekf.P = T.read(d, "x").copy(), T.read(d, "P").reshape(N_STATE, N_STATE).copy()
        ekf.initialised = T.read(d, "initialised") > 0.5
        valid = T.read(d, "valid") > 0.5
        v_imu_prev = T.read(d, "v_imu")
        if not valid:  # the hold before the swing, as the MCU saw it
            rest = SWING_STATE.zeros(q=SWING_STATE.read(x, "q"))
            for j in range(self.start_tick):  # at rest the gyro reads its bias: still from tick 0
                s, _ = self._sensors(rest, np.zeros(2), False, j)
                ekf.step(np.zeros(2), self._z(s)[0], held=j >= HELD_STILL_TICKS)
        s, v_imu = self._sensors(x, v_imu_prev, valid, self.start_tick + k)
        z, (q2, q3, v2, v3) = self._z(s)
        # the release tick predicts the held interval
        ekf.step(T.read(d, "u_prev"), z, held=not valid and self.start_tick >= HELD_STILL_TICKS)
        e = EKF_STATE.view(ekf.x)
        x_hat = SWING_STATE.zeros(q1=e.q1, q2=q2, q3=q3, v1=e.v1, v2=v2, v3=v3)
        new = T.zeros(x=ekf.x, P=ekf.P.ravel(), initialised=float(ekf.initialised), u_prev=np.zeros(2),
                      v_imu=v_imu, valid=1.0)
        return new, x_hat

    def _update(self, context, discrete_state):
        new = self._step(context)[0]
        new[_TWIN_STATE.slice("u_prev")] = self._u.Eval(context)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(new)

    def _calc(self, context, output):
        output.SetFromVector(self._step(context)[1])


class _SensorGeometry:
    """What :meth:`FirmwareBridge.sensors` reads of its bridge (no firmware attached)."""

    def __init__(self, params: RobotParams, holding_hand: int, imu: ImuModel | None):
        self.params = params
        self.h = int(holding_hand)
        self.temp = 35.0
        self.imu = imu
        self._imu_errors = imu_error_table(imu)
