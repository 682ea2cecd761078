"""The shoulder motors of the simulated robot on the ladder: the commanded torque, limited to the motor's
torque-speed line at the joint's present speed (``RobotParams.motor.torque_limit_nm``: the GM6020 gives its
1.2 N m at rest, falling linearly to zero at 20.9 rad/s)."""

from __future__ import annotations

import numpy as np
from pydrake.all import BasicVector, LeafSystem

from ..params import RobotParams
from ..traverse.plant import LADDER_STATE

_SHOULDER_RATES = LADDER_STATE.slice("shoulder_velocities")


class ShoulderMotors(LeafSystem):
    """Applied shoulder torques = the command clipped to +-tau_max(w) of each shoulder's speed w (with
    ``speed_limit`` False, to the continuous torque alone: an ideal motor, for comparisons).

    Input ports:
        ``command`` (2): physical shoulder torques [left, right] commanded (N m).
        ``ladder_state`` (10): the physical ladder state (:data:`~brach_drake.traverse.plant.LADDER_STATE`).

    Output ports:
        ``torque`` (2): the torques the motors apply (N m), direct feedthrough of both inputs.
    """

    def __init__(self, params: RobotParams, speed_limit: bool = True):
        super().__init__()
        self._motor = params.motor
        self._speed_limit = bool(speed_limit)
        self._u = self.DeclareVectorInputPort("command", 2)
        self._x = self.DeclareVectorInputPort("ladder_state", LADDER_STATE.size)
        self.DeclareVectorOutputPort("torque", BasicVector(2), self._calc)

    def torque(self, command, x_ladder) -> np.ndarray:
        """The applied torques (N m) for ``command`` at the physical ladder state ``x_ladder``."""
        w = np.asarray(x_ladder, float)[_SHOULDER_RATES]
        limit = self._motor.torque_limit_nm(w if self._speed_limit else np.zeros_like(w))
        return np.clip(np.asarray(command, float), -limit, limit)

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.torque(self._u.Eval(context), self._x.Eval(context)))


__all__ = ["ShoulderMotors"]
