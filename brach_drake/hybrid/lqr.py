"""Time-varying LQR along a hybrid plan, through its events: feedback gains that aim at every catch.

Each phase's RK4 map is linearized along the plan (central differences of the compiled step), a swing in its
six pinned coordinates [q1, q2, q3, v1, v2, v3], a flight in all ten. The discrete Riccati recursion runs
backwards over all phases; at an event the cost-to-go is pulled back through the event's Jacobian (the
identity embedding at a release, the plastic impact with re-rooting at a catch), and every catch adds a
terminal cost on the leading hand's position and velocity error, so the swing before a release already
steers the flight's landing point:

    K_i = (R + B_i^T S_{i+1} B_i)^-1 B_i^T S_{i+1} A_i,   S_i = Q + A_i^T S_{i+1} (A_i - B_i K_i),
    u = u*_i - K_i (x - x*_i).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .flight import hand_right_jacobian, model_vector, rk4_step
from .impact import SWAP, catch_jacobian
from .shooting import HybridPlan

PINNED = np.array([2, 3, 4, 7, 8, 9])
"""Indices of the pinned (swing) coordinates in the free state."""


@dataclass(frozen=True)
class LqrWeights:
    """Weights of the tracking cost: running Q on angles (1/rad^2) and rates, R (1/(N m)^2), and each
    catch's terminal weights on the hand's position (1/m^2) and velocity error ((s/m)^2)."""

    angle: float = 1.0
    rate: float = 0.01
    position: float = 1.0
    torque: float = 1.0
    catch_position: float = 1e5
    catch_velocity: float = 10.0


@njit(cache=True)
def _step_jacobians(prm, x, u0, u1, h, pinned, eps):
    A = np.zeros((10, 10))
    B = np.zeros((10, 2))
    for i in range(10):
        dx = np.zeros(10)
        dx[i] = eps
        A[:, i] = (rk4_step(prm, x + dx, u0, u1, h, pinned)
                   - rk4_step(prm, x - dx, u0, u1, h, pinned)) / (2 * eps)
    for i in range(2):
        du = np.zeros(2)
        du[i] = eps
        B[:, i] = (rk4_step(prm, x, u0 + du, u1 + du, h, pinned)
                   - rk4_step(prm, x, u0 - du, u1 - du, h, pinned)) / (2 * eps)
    return A, B


def _reset_jacobian(params, x, event):
    """The reset map's Jacobian: the catch's exact one (:func:`.impact.catch_jacobian`), else identity."""
    if event == "catch":
        return catch_jacobian(model_vector(params), np.ascontiguousarray(x, dtype=float), SWAP)[1]
    return np.eye(10)


def _catch_cost(prm, x, dims, w: LqrWeights):
    Jh = hand_right_jacobian(prm, x[:5])
    Qf = np.zeros((10, 10))
    Qf[:5, :5] = w.catch_position * Jh.T @ Jh
    Qf[5:, 5:] = w.catch_velocity * Jh.T @ Jh
    return Qf[np.ix_(dims, dims)]


def tvlqr_gains(plan: HybridPlan, weights: LqrWeights | None = None) -> list[np.ndarray]:
    """Per phase, gains K (N, 2, n) on the deviation of the phase's coordinates (6 pinned or 10 free)."""
    w = weights or LqrWeights()
    prm = model_vector(plan.params)
    gains: list[np.ndarray] = [None] * len(plan.phases)
    S_next, dims_next = None, None
    for j in reversed(range(len(plan.phases))):
        ph = plan.phases[j]
        dims = PINNED if ph.spec.pinned else np.arange(10)
        n = len(dims)
        S = np.zeros((n, n))
        if ph.spec.catch_bar is not None:
            S += _catch_cost(prm, ph.x[-1], dims, w)
        if S_next is not None:
            E = np.zeros((10, n))
            E[dims, np.arange(n)] = 1.0
            R = _reset_jacobian(plan.params, ph.x[-1], ph.spec.event)[dims_next] @ E
            S += R.T @ S_next @ R
        Q = np.diag([w.position] * (n // 2 - 3) + [w.angle] * 3 + [0.0] * (n // 2 - 3) + [w.rate] * 3)
        Rm = w.torque * np.eye(2)
        N = len(ph.t) - 1
        h = (ph.t[-1] - ph.t[0]) / N
        K = np.zeros((N, 2, n))
        for i in reversed(range(N)):
            A, B = _step_jacobians(prm, ph.x[i], ph.u[i], ph.u[i + 1], h, ph.spec.pinned, 1e-6)
            A, B = A[np.ix_(dims, dims)], B[dims]
            K[i] = np.linalg.solve(Rm + B.T @ S @ B, B.T @ S @ A)
            S = Q + A.T @ S @ (A - B @ K[i])
            S = 0.5 * (S + S.T)
        gains[j] = K
        S_next, dims_next = S, dims
    return gains


__all__ = ["LqrWeights", "PINNED", "tvlqr_gains"]
