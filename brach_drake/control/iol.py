"""The paper's task-space term u_task: input-output linearization of the swing hand's position error.

Output y = p_d(t) - FK(q) (paper, Sec. V-A). Differentiating twice,

    ydot = pdot_d - J qdot,     yddot = pddot_d - J qddot - Jdot qdot,

and with equation (1), qddot = M^-1 (B u - C - G):

    yddot = pddot_d - J M^-1 B u + J M^-1 (C + G) - Jdot qdot.

Setting yddot = v and solving for u with A = -J M^-1 B (2 x 2 for the planar hand):

    u_task = A^+ (v - pddot_d - J M^-1 (C + G) + Jdot qdot),     v = -Kp y - Kd ydot,

which is the paper's formula (its p-ddot is the desired hand acceleration). Where A is well conditioned
A^+ = A^-1 and the closed loop obeys yddot = v exactly. Near a singular A a damped inverse
A^T (A A^T + lambda^2 I)^-1 is used, with the damping chosen from A's own singular values so that it is
scale free (the 9 kg robot's A is ~10x smaller than the paper robot's):

    lambda^2 = max(0, (r sigma_max)^2 - sigma_min^2),     r = ``IolParams.singular_value_ratio``.

For sigma_min >= r sigma_max (condition number <= 1/r) there is no damping (exact in the range space);
below it the gain along the weak direction, sigma / (sigma^2 + lambda^2) = sigma_min / (r sigma_max)^2,
is continuous at the threshold and falls to zero at the singularity instead of growing without bound.

The system is direct feedthrough (no state): it is sampled by whatever reads it; in the tracking controller
the cascaded PID reads it at every one of its samples, so u_task is sampled at the PID's rate with no
extra delay, as on the MCU, where both terms are computed in the same control tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..layout import SWING_STATE
from ..model import B_ACTUATION, SwingModel

__all__ = ["IolParams", "TaskSpaceIol", "IolTerms", "iol_law", "damped_inverse"]

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")


def _as_gain(name: str, value) -> np.ndarray:
    g = np.broadcast_to(np.asarray(value, float), (2,)).copy() if np.ndim(value) <= 1 else None
    if g is None or g.shape != (2,) or not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ValueError(
            f"IolParams.{name} = {value!r}: must be a number or a 2-vector, finite and > 0 "
            "(diagonal gain on the hand's x and z error)"
        )
    return g


@dataclass(frozen=True)
class IolParams:
    """Gains of v = -Kp y - Kd ydot (diagonal, per world axis x, z) and the inverse's damping rule.

    Defaults equal ``BD_IOL_KP``, ``BD_IOL_KD`` of the firmware header (critically damped, 10 rad/s).
    """

    kp: float | tuple[float, float] = 100.0  # 1/s^2
    kd: float | tuple[float, float] = 20.0  # 1/s
    singular_value_ratio: float = 0.1

    def __post_init__(self) -> None:
        _as_gain("kp", self.kp)
        _as_gain("kd", self.kd)
        r = self.singular_value_ratio
        if not (isinstance(r, (int, float)) and 0.0 <= r < 1.0):
            raise ValueError(f"IolParams.singular_value_ratio = {r!r}: must be in [0, 1) (0: plain inverse)")

    @property
    def kp_vec(self) -> np.ndarray:
        return _as_gain("kp", self.kp)

    @property
    def kd_vec(self) -> np.ndarray:
        return _as_gain("kd", self.kd)


def damped_inverse(A: np.ndarray, ratio: float) -> tuple[np.ndarray, float]:
    """(A^T (A A^T + lambda^2 I)^-1, lambda) with lambda^2 = max(0, (ratio sigma_max)^2 - sigma_min^2)."""
    U, s, Vt = np.linalg.svd(A)
    lam2 = max(0.0, (ratio * s[0]) ** 2 - s[-1] ** 2)
    if s[0] == 0.0:
        return np.zeros(A.T.shape), 0.0
    inv_s = s / (s**2 + lam2)
    return (Vt.T * inv_s) @ U.T, math.sqrt(lam2)


@dataclass(frozen=True)
class IolTerms:
    """Everything the law computed at one state (for tests and plots)."""

    u_task: np.ndarray  # (2,) N m
    y: np.ndarray  # (2,) p_d - FK(q), m
    ydot: np.ndarray  # (2,) m/s
    v: np.ndarray  # (2,) commanded yddot, m/s^2
    A: np.ndarray  # (2, 2) -J M^-1 B
    damping: float  # lambda used


def iol_law(model: SwingModel, params: IolParams, x, p_d, pdot_d, pddot_d) -> IolTerms:
    """u_task at state ``x`` for the hand references (paper, Sec. V-A; see the module docstring)."""
    x = np.asarray(x, float)
    q, qd = x[_Q], x[_V]
    M = model.mass_matrix(q)
    J = model.hand_jacobian(q)
    Jdv = model.hand_jacobian_dot_times_v(q, qd)
    CG = model.bias(q, qd) + model.gravity(q)
    y = np.asarray(p_d, float) - model.hand_position(q)
    ydot = np.asarray(pdot_d, float) - J @ qd
    v = -params.kp_vec * y - params.kd_vec * ydot
    Minv = np.linalg.solve(M, np.column_stack([B_ACTUATION, CG]))
    A = -J @ Minv[:, :2]
    b = v - np.asarray(pddot_d, float) - J @ Minv[:, 2] + Jdv
    A_inv, lam = damped_inverse(A, params.singular_value_ratio)
    return IolTerms(A_inv @ b, y, ydot, v, A, lam)


class TaskSpaceIol(LeafSystem):
    """u_task of the paper for a controller model that may differ from the plant (model mismatch).

    Input ports: ``state`` (6), ``p_desired`` (2), ``pdot_desired`` (2), ``pddot_desired`` (2): the swing
    hand's desired world (x, z) position, velocity and acceleration.
    Output ports: ``u_task`` (2, N m), ``hand_error`` (2, y = p_d - FK(q), m). Direct feedthrough.

    Input ports:
        ``state``: the swing state x
        ``p_desired``: the swing hand's desired world (x, z) position (m)
        ``pdot_desired``: its desired velocity (m/s)
        ``pddot_desired``: its desired acceleration (m/s^2)

    Output ports:
        ``u_task``: the task-space torque u_task (N m)
        ``hand_error``: y = p_d - FK(q) (m)
    """

    def __init__(self, model: SwingModel, params: IolParams | None = None):
        super().__init__()
        if not isinstance(model, SwingModel):
            raise ValueError(
                f"TaskSpaceIol(model={model!r}): model must be a brach_drake.model.SwingModel "
                "(the controller's own model, e.g. SwingModel(params_controller))"
            )
        self.model = model
        self.params = params or IolParams()
        if not isinstance(self.params, IolParams):
            raise ValueError(f"TaskSpaceIol(params={params!r}): params must be an IolParams")
        self._ports = [
            self.DeclareVectorInputPort(name, n)
            for name, n in (("state", 6), ("p_desired", 2), ("pdot_desired", 2), ("pddot_desired", 2))
        ]
        self.DeclareVectorOutputPort("u_task", BasicVector(2), self._calc_u)
        self.DeclareVectorOutputPort("hand_error", BasicVector(2), self._calc_y)

    def terms(self, context) -> IolTerms:
        x, p, pd, pdd = (port.Eval(context) for port in self._ports)
        return iol_law(self.model, self.params, x, p, pd, pdd)

    def _calc_u(self, context, output) -> None:
        output.SetFromVector(self.terms(context).u_task)

    def _calc_y(self, context, output) -> None:
        x, p = self._ports[0].Eval(context), self._ports[1].Eval(context)
        output.SetFromVector(np.asarray(p) - self.model.hand_position(np.asarray(x)[_Q]))
