"""The free robot in closed form: planar three-body flight with actuated shoulders, and its pinned swing.

Coordinates are the ladder plant's (``brach_drake.traverse.plant.LADDER_STATE``): q = [x, z, q1, q2, q3],
the world (x, z) of the left gripper centre, the left wrist angle and the two shoulders, velocities in the
same order. With the left hand holding (x, z fixed) the last three are the swing coordinates of
:mod:`brach_drake.model`. The dynamics follow from the Lagrangian in s = [x, z, phi1, phi2, phi3] with
the absolute link angles phi = A q (``docs/model.md``, "Independent check"); with link COMs
r_i = p + sum_k c_ik u(phi_k),

    M_s = [[m I, a_k u'(phi_k)], [., D_kl cos(phi_k - phi_l) + delta_kl I_k]],   a_k = sum_i m_i c_ik
    C_s = [-sum_k a_k u(phi_k) w_k^2 ;  sum_l D_kl sin(phi_k - phi_l) w_l^2]
    G_s = [0, m g, g a_k sin phi_k]

and M = T^T M_s T etc. with T = blkdiag(I2, A) (the paper's eq. 1 for the free robot). In flight the only
external force is gravity, so the centre of mass follows a parabola and the angular momentum about it is
conserved whatever the shoulder torques (they are internal). Kernels are compiled with numba; the
multi-phase planner calls them in its inner loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..params import GRAVITY_MPS2, RobotParams

NQ = 5
"""Positions of the free robot: [x, z, q1, q2, q3] (m, m, rad, rad, rad)."""
NX = 10


def model_vector(params: RobotParams) -> np.ndarray:
    """The parameters the kernels take: [L, L_b, m_a, m_b, I_a, I_b, g] (SI)."""
    return np.array([
        params.arm_length_m, params.body_length_m, params.arm_mass_kg, params.body_mass_kg,
        params.arm_inertia_inplane_kgm2, params.body_inertia_inplane_kgm2, GRAVITY_MPS2,
    ])


@njit(cache=True)
def _link_coefficients(prm):
    L, Lb, ma, mb, Ia, Ib = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    c = np.array([[L / 2, 0.0, 0.0], [L, Lb / 2, 0.0], [L, 0.0, -L / 2]])  # COM of link i along u(phi_k)
    m = np.array([ma, mb, ma])
    inertia = np.array([Ia, Ib, Ia])
    return c, m, inertia


@njit(cache=True)
def terms(prm, q, v):
    """(M 5x5, C + G 5) of the free robot in q = [x, z, q1, q2, q3]: M qdd + C + G = B u."""
    c, m, inertia = _link_coefficients(prm)
    g = prm[6]
    phi = np.array([q[2], q[2] + q[3], q[2] + q[3] + q[4]])
    w = np.array([v[2], v[2] + v[3], v[2] + v[3] + v[4]])
    a = np.zeros(3)
    D = np.zeros((3, 3))
    for k in range(3):
        for i in range(3):
            a[k] += m[i] * c[i, k]
        for l in range(3):
            for i in range(3):
                D[k, l] += m[i] * c[i, k] * c[i, l]
    mt = m.sum()
    Ms = np.zeros((5, 5), dtype=q.dtype)  # q.dtype: float, or complex for complex-step derivatives
    Ms[0, 0] = mt
    Ms[1, 1] = mt
    hs = np.zeros(5, dtype=q.dtype)
    for k in range(3):
        Ms[0, 2 + k] = Ms[2 + k, 0] = a[k] * np.cos(phi[k])
        Ms[1, 2 + k] = Ms[2 + k, 1] = a[k] * np.sin(phi[k])
        for l in range(3):
            Ms[2 + k, 2 + l] = D[k, l] * np.cos(phi[k] - phi[l])
            hs[2 + k] += D[k, l] * np.sin(phi[k] - phi[l]) * w[l] ** 2
        Ms[2 + k, 2 + k] += inertia[k]
        hs[0] -= a[k] * np.sin(phi[k]) * w[k] ** 2  # -a_k u(phi_k) w_k^2, u = (sin, -cos)
        hs[1] += a[k] * np.cos(phi[k]) * w[k] ** 2
        hs[2 + k] += g * a[k] * np.sin(phi[k])
    hs[1] += mt * g
    # M = T^T M_s T, h = T^T h_s with T = blkdiag(I2, A): suffix sums of the angle columns, then rows
    for r in range(5):
        Ms[r, 3] += Ms[r, 4]
        Ms[r, 2] += Ms[r, 3]
    for c in range(5):
        Ms[3, c] += Ms[4, c]
        Ms[2, c] += Ms[3, c]
    hs[3] += hs[4]
    hs[2] += hs[3]
    return Ms, hs


@njit(cache=True)
def _solve_spd(M, b, start):
    """x[start:] = M[start:, start:]^-1 b[start:] (M symmetric positive definite: Gaussian elimination
    without pivoting), zeros before ``start``; any dtype."""
    n = M.shape[0]
    A = M.copy()
    x = b.copy()
    for i in range(start):
        x[i] = 0.0
    for k in range(start, n):
        for r in range(k + 1, n):
            f = A[r, k] / A[k, k]
            for c in range(k, n):
                A[r, c] -= f * A[k, c]
            x[r] -= f * x[k]
    for k in range(n - 1, start - 1, -1):
        s = x[k]
        for c in range(k + 1, n):
            s -= A[k, c] * x[c]
        x[k] = s / A[k, k]
    return x


@njit(cache=True)
def acceleration(prm, q, v, u, pinned):
    """qdd (5) of the free robot (``pinned`` False) or of the swing with the left hand pinned (x, z fixed)."""
    M, h = terms(prm, q, v)
    rhs = -h
    rhs[3] += u[0]
    rhs[4] += u[1]
    return _solve_spd(M, rhs, 2 if pinned else 0)


@njit(cache=True)
def state_derivative(prm, x, u, pinned):
    out = np.empty(10, dtype=x.dtype)
    out[:5] = x[5:]
    out[5:] = acceleration(prm, x[:5], x[5:], u, pinned)
    if pinned:
        out[0] = out[1] = 0.0
    return out


@njit(cache=True)
def rk4_step(prm, x, u0, u1, h, pinned):
    """One RK4 step of length h (s) with the torque linear from u0 to u1 over the step (N m)."""
    um = 0.5 * (u0 + u1)
    k1 = state_derivative(prm, x, u0, pinned)
    k2 = state_derivative(prm, x + 0.5 * h * k1, um, pinned)
    k3 = state_derivative(prm, x + 0.5 * h * k2, um, pinned)
    k4 = state_derivative(prm, x + h * k3, u1, pinned)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True)
def hand_right(prm, q):
    """World (x, z) of the right gripper centre: p + L u(phi1) - L u(phi3)."""
    L = prm[0]
    p1, p3 = q[2], q[2] + q[3] + q[4]
    return np.array([q[0] + L * (np.sin(p1) - np.sin(p3)), q[1] + L * (-np.cos(p1) + np.cos(p3))])


@njit(cache=True)
def hand_right_jacobian(prm, q):
    """d hand_right / d q (2x5)."""
    L = prm[0]
    p1, p3 = q[2], q[2] + q[3] + q[4]
    J = np.zeros((2, 5), dtype=q.dtype)
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    J[0, 2] = L * (np.cos(p1) - np.cos(p3))
    J[1, 2] = L * (np.sin(p1) - np.sin(p3))
    J[0, 3] = J[0, 4] = -L * np.cos(p3)
    J[1, 3] = J[1, 4] = -L * np.sin(p3)
    return J


def _com_points(prm, q):
    c, m, _ = _link_coefficients(prm)
    phi = np.array([q[2], q[2] + q[3], q[2] + q[3] + q[4]])
    U = np.array([np.sin(phi), -np.cos(phi)])  # 2x3, column k = u(phi_k)
    return np.asarray(q[:2])[:, None] + U @ c.T, m  # 2x3 column i = COM of link i


def center_of_mass(params: RobotParams, q) -> np.ndarray:
    """World (x, z) of the robot's centre of mass (m)."""
    r, m = _com_points(model_vector(params), np.asarray(q, float))
    return r @ m / m.sum()


def angular_momentum(params: RobotParams, x, point=None) -> float:
    """Angular momentum (kg m^2/s) in the X-Z plane about ``point`` (default the COM), counter-clockwise
    positive (about -Y, the joints' sense): sum_i m_i (r_i - p) x v_i + I_i w_i."""
    prm = model_vector(params)
    x = np.asarray(x, float)
    q, v = x[:5], x[5:]
    c, m, inertia = _link_coefficients(prm)
    phi = np.array([q[2], q[2] + q[3], q[2] + q[3] + q[4]])
    w = np.array([v[2], v[2] + v[3], v[2] + v[3] + v[4]])
    r, _ = _com_points(prm, q)
    dU = np.array([np.cos(phi), np.sin(phi)])
    vel = np.asarray(v[:2])[:, None] + (dU * w) @ c.T
    p = r @ m / m.sum() if point is None else np.asarray(point, float)
    d = r - p[:, None]
    return float(np.sum(m * (d[0] * vel[1] - d[1] * vel[0])) + inertia @ w)


def energy(params: RobotParams, x) -> float:
    """Kinetic plus potential energy (J), potential zero at z = 0."""
    prm = model_vector(params)
    x = np.asarray(x, float)
    M, _ = terms(prm, x[:5], np.zeros(5))
    r, m = _com_points(prm, x[:5])
    return float(0.5 * x[5:] @ M @ x[5:] + prm[6] * m @ r[1])


__all__ = [
    "NQ", "NX", "model_vector", "terms", "acceleration", "state_derivative", "rk4_step", "hand_right",
    "hand_right_jacobian", "center_of_mass", "angular_momentum", "energy",
]
