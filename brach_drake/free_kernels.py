"""Compiled per-knot kernels of the free robot (a flight) and of its swing pinned at the base hand: the RK4
step, the closed-loop rollout of a phase and the RK4 step's exact Jacobians (numba, ``cache=True``).

This file is a template, not imported as a module: :mod:`brach_drake.symbolic_dynamics` writes one module
per generated model: the code it generates from Drake's symbolic M(q), h(q, v) = C + G of the free robot
(coordinates [x, z, q1, q2, q3] of ``brach_drake.traverse.plant.LADDER_STATE``) and their derivatives
(``mass_and_bias(c, q0, .., q4, v0, .., v4)`` -> 20 values: M's upper triangle row by row, then h;
``derivatives(c, q0, .., v4, d)`` writes 145 values into d: those 20, dM/dq_k (k = 0..4, 15 each), dh_i/dq_k
at 95 + 5 i + k, dh_i/dv_k at 120 + 5 i + k), then this text.

The model is qdd = M^-1 (B u - h) (eq. 1 of the free robot) with the torques on the shoulders q2, q3 (B =
[e_3, e_4]). Pinned (a swing: the base hand holds, x and z fixed), the accelerations of x, z are zero and the
wrist and shoulders follow the lower 3x3 block: qdd[2:] = M[2:, 2:]^-1 (B u - h)[2:]. The torque is held over
each RK4 step (zero-order hold). The step's Jacobians d x+/d (x, u, h) are the chain rule through the four
stages, with d qdd/dq_k = -M^-1 (dM/dq_k qdd + dh/dq_k), d qdd/dv = -M^-1 dh/dv, d qdd/du = M^-1 B (exact: no
difference is taken).
"""

# ruff: noqa: F821  (mass_and_bias and derivatives are defined by the generated code this text follows)

import math

import numpy as np
from numba import njit

_N = 5
_NX = 10
_NT = 13  # tangent columns: d/dx (10), d/du (2), d/dh (1)
_DIVERGED = 1e8
"""A rollout whose state leaves |x_i| < this (m, rad, m/s, rad/s) has diverged (rejected as not finite)."""


@njit(cache=True, inline="always")
def _upper(i, j):
    """Index of M[i, j] (i <= j) in the row-by-row upper triangle of the 5x5 M."""
    return i * _N - (i * (i - 1)) // 2 + (j - i)


@njit(cache=True)
def _factor(M, s, L):
    """Cholesky L L^T = M[s:, s:] into L[s:, s:] (lower); False if M is not positive definite there."""
    for i in range(s, _N):
        for j in range(s, i + 1):
            acc = M[i, j]
            for k in range(s, j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not (acc > 0.0):
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@njit(cache=True)
def _solve(L, s, b):
    """b[s:] <- M[s:, s:]^-1 b[s:] in place (L from :func:`_factor`)."""
    for i in range(s, _N):
        acc = b[i]
        for k in range(s, i):
            acc -= L[i, k] * b[k]
        b[i] = acc / L[i, i]
    for i in range(_N - 1, s - 1, -1):
        acc = b[i]
        for k in range(i + 1, _N):
            acc -= L[k, i] * b[k]
        b[i] = acc / L[i, i]


@njit(cache=True)
def _fill_mass(vals, M):
    for i in range(_N):
        for j in range(i, _N):
            M[i, j] = vals[_upper(i, j)]
            M[j, i] = M[i, j]


@njit(cache=True)
def state_derivative(c, x, u0, u1, pinned, M, L, out):
    """xdot = f(x, u) (10) into ``out``; False if M is not positive definite (scratch M, L (5, 5))."""
    vals = mass_and_bias(c, x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9])
    s = 2 if pinned else 0
    qdd = np.empty(_N)
    for i in range(_N):
        M[i, i] = vals[_upper(i, i)]
        for j in range(i + 1, _N):
            M[i, j] = M[j, i] = vals[_upper(i, j)]
        qdd[i] = -vals[15 + i]
    qdd[3] += u0
    qdd[4] += u1
    if not _factor(M, s, L):
        return False
    _solve(L, s, qdd)
    for i in range(_N):
        moving = i >= s
        out[i] = x[_N + i] if moving else 0.0
        out[_N + i] = qdd[i] if moving else 0.0
    return True


@njit(cache=True)
def rk4_step(c, x, u0, u1, h, pinned, M, L, k, out):
    """One RK4 step of length h (s) with the torque (u0, u1) held (N m) into ``out``; scratch k (4, 10).
    False if a stage's M is not positive definite."""
    xs = np.empty(_NX)
    if not state_derivative(c, x, u0, u1, pinned, M, L, k[0]):
        return False
    for stage, frac in ((1, 0.5), (2, 0.5), (3, 1.0)):
        for r in range(_NX):
            xs[r] = x[r] + frac * h * k[stage - 1, r]
        if not state_derivative(c, xs, u0, u1, pinned, M, L, k[stage]):
            return False
    for r in range(_NX):
        out[r] = x[r] + h / 6.0 * (k[0, r] + 2.0 * k[1, r] + 2.0 * k[2, r] + k[3, r])
    return True


@njit(cache=True)
def rollout(c, pinned, x0, h, x_nom, u_nom, kff, K, Kh, h_nom, lo, hi, xs, us):
    """Closed-loop rollout u_i = clamp(u_nom_i + k_i + K_i (x_i - x_nom_i) + Kh_i (h - h_nom), lo, hi) from
    x0 into xs (N+1, 10), us (N, 2); False as soon as a state is not finite or diverges (the rest of xs,
    us is then undefined)."""
    N = u_nom.shape[0]
    M = np.empty((_N, _N))
    L = np.zeros((_N, _N))
    k = np.empty((4, _NX))
    for r in range(_NX):
        xs[0, r] = x0[r]
    for i in range(N):
        ua = np.empty(2)
        for a in range(2):
            acc = u_nom[i, a] + kff[i, a] + Kh[i, a] * (h - h_nom)
            for r in range(_NX):
                acc += K[i, a, r] * (xs[i, r] - x_nom[i, r])
            ua[a] = min(max(acc, lo[a]), hi[a])
            us[i, a] = ua[a]
        if not rk4_step(c, xs[i], ua[0], ua[1], h, pinned, M, L, k, xs[i + 1]):
            return False
        for r in range(_NX):
            if not (abs(xs[i + 1, r]) < _DIVERGED):  # also False for NaN
                return False
    return True


@njit(cache=True)
def _derivative_jacobian(c, x, u0, u1, pinned, d, M, L, qdd, col, f, F, G):
    """f (10), F = df/dx (10, 10), G = df/du (10, 2) at one state (scratch d (145,), M, L (5, 5), qdd, col
    (5,)); False if M is not positive definite. Only F's acceleration rows are written: its position rows are
    the identity on the moving coordinates' velocities (:func:`linearize` uses them so)."""
    derivatives(c, x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], d)
    s = 2 if pinned else 0
    _fill_mass(d, M)
    for i in range(_N):
        qdd[i] = -d[15 + i]
    qdd[3] += u0
    qdd[4] += u1
    if not _factor(M, s, L):
        return False
    _solve(L, s, qdd)
    for i in range(s):
        qdd[i] = 0.0
    F[_N:] = 0.0
    G[_N:] = 0.0
    for i in range(_N):
        f[i] = x[_N + i] if i >= s else 0.0
        f[_N + i] = qdd[i]
    for kq in range(_N):
        o = 20 + 15 * kq
        for i in range(_N):
            acc = d[95 + 5 * i + kq]
            for j in range(s, _N):
                acc += d[o + (_upper(i, j) if i <= j else _upper(j, i))] * qdd[j]
            col[i] = acc
        _solve(L, s, col)
        for i in range(s, _N):
            F[_N + i, kq] = -col[i]
        for i in range(_N):
            col[i] = d[120 + 5 * i + kq]
        _solve(L, s, col)
        for i in range(s, _N):
            F[_N + i, _N + kq] = -col[i]
    for a in range(2):
        for i in range(_N):
            col[i] = 0.0
        col[3 + a] = 1.0
        _solve(L, s, col)
        for i in range(s, _N):
            G[_N + i, a] = col[i]
    return True


@njit(cache=True)
def linearize(c, pinned, xs, us, h, A, B, Fh):
    """A (N, 10, 10) = d x+/dx, B (N, 10, 2) = d x+/du, Fh (N, 10) = d x+/dh of the RK4 step at every knot
    (chain rule through the stages, module docstring); False if a stage's M is not positive definite."""
    N = us.shape[0]
    s = 2 if pinned else 0
    d = np.empty(145)
    M = np.empty((_N, _N))
    L = np.zeros((_N, _N))
    qdd, col = np.empty(_N), np.empty(_N)
    f = np.empty(_NX)
    F = np.empty((_NX, _NX))
    G = np.empty((_NX, 2))
    ks = np.empty((4, _NX))
    dk = np.empty((4, _NX, _NT))
    T = np.empty((_NX, _NT))  # d (stage state) / d (x, u, h)
    xst = np.empty(_NX)
    for i in range(N):
        x = xs[i]
        u0, u1 = us[i, 0], us[i, 1]
        for r in range(_NX):
            xst[r] = x[r]
        T[:] = 0.0
        for r in range(_NX):
            T[r, r] = 1.0
        for stage in range(4):
            if not _derivative_jacobian(c, xst, u0, u1, pinned, d, M, L, qdd, col, f, F, G):
                return False
            ks[stage] = f
            dks = dk[stage]
            for r in range(_N):  # d qdot = d v (moving coordinates), zero for the pinned ones
                for j in range(_NT):
                    dks[r, j] = T[_N + r, j] if r >= s else 0.0
            for r in range(_N, _NX):
                for j in range(_NT):
                    acc = 0.0
                    if r - _N >= s:
                        for m in range(_NX):
                            acc += F[r, m] * T[m, j]
                    dks[r, j] = acc
                dks[r, 10] += G[r, 0]
                dks[r, 11] += G[r, 1]
            if stage < 3:
                frac = 1.0 if stage == 2 else 0.5
                for r in range(_NX):
                    xst[r] = x[r] + frac * h * f[r]
                    for j in range(_NT):
                        T[r, j] = frac * h * dks[r, j]
                    T[r, r] += 1.0
                    T[r, 12] += frac * f[r]
        for r in range(_NX):
            S = ks[0, r] + 2.0 * ks[1, r] + 2.0 * ks[2, r] + ks[3, r]
            for j in range(_NT):
                D = h / 6.0 * (dk[0, r, j] + 2.0 * dk[1, r, j] + 2.0 * dk[2, r, j] + dk[3, r, j])
                if j < _NX:
                    A[i, r, j] = D + (1.0 if j == r else 0.0)
                elif j < 12:
                    B[i, r, j - _NX] = D
                else:
                    Fh[i, r] = S / 6.0 + D
    return True
