"""Compiled per-knot kernels of the swing model: the Euler step, the closed-loop rollout and the
linearization (numba, ``cache=True``).

This file is a template, not imported as a module: :mod:`brach_drake.symbolic_dynamics` writes one module
per generated model: the code it generates from Drake's symbolic M(q), h(q, v) = C + G and their
derivatives (``mass_and_bias(c, q0, q1, q2, v0, v1, v2)`` -> 9 values, ``derivatives(c, q0, ..., v2, d)``
writes 45 values into d; the numeric constants of the design are the vector ``c``), then this text.
Numba compiles and caches that module, so every design whose symbolic structure is the same shares one
compiled module.

The model's qdd = M^-1 (B u - h) (eq. 1) with B = [[0, 0], [1, 0], [0, 1]]; M is solved by Cholesky.
"""

# ruff: noqa: F821  (mass_and_bias and derivatives are defined by the generated code this text follows)

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _chol3(m00, m01, m02, m11, m12, m22):
    """Cholesky factor L of the 3x3 SPD M (lower, row-major entries)."""
    l00 = math.sqrt(m00)
    l10 = m01 / l00
    l20 = m02 / l00
    l11 = math.sqrt(m11 - l10 * l10)
    l21 = (m12 - l20 * l10) / l11
    l22 = math.sqrt(m22 - l20 * l20 - l21 * l21)
    return l00, l10, l20, l11, l21, l22


@njit(cache=True, inline="always")
def _chol3_solve(L, b0, b1, b2):
    """M^-1 b for M = L L^T."""
    l00, l10, l20, l11, l21, l22 = L
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    a2 = y2 / l22
    a1 = (y1 - l21 * a2) / l11
    a0 = (y0 - l10 * a1 - l20 * a2) / l00
    return a0, a1, a2


@njit(cache=True)
def accelerations(c, q0, q1, q2, v0, v1, v2, u0, u1):
    """qdd = M^-1 (B u - h) for one state (NaN if M is not positive definite there)."""
    m00, m01, m02, m11, m12, m22, h0, h1, h2 = mass_and_bias(c, q0, q1, q2, v0, v1, v2)
    if not (m00 > 0.0):
        return np.nan, np.nan, np.nan
    L = _chol3(m00, m01, m02, m11, m12, m22)
    return _chol3_solve(L, -h0, u0 - h1, u1 - h2)


@njit(cache=True, inline="always")
def _step(c, dt, semi, x, u0, u1, out):
    """One Euler step of x (6,) under torques (u0, u1) into out (6,): explicit (eq. 3) or semi-implicit."""
    a0, a1, a2 = accelerations(c, x[0], x[1], x[2], x[3], x[4], x[5], u0, u1)
    w0 = x[3] + dt * a0
    w1 = x[4] + dt * a1
    w2 = x[5] + dt * a2
    if semi:
        out[0] = x[0] + dt * w0
        out[1] = x[1] + dt * w1
        out[2] = x[2] + dt * w2
    else:
        out[0] = x[0] + dt * x[3]
        out[1] = x[1] + dt * x[4]
        out[2] = x[2] + dt * x[5]
    out[3] = w0
    out[4] = w1
    out[5] = w2


@njit(cache=True)
def step_batch(c, dt, semi, x, u, out):
    """One step for each row of x (B, 6), u (B, 2) into out (B, 6)."""
    for b in range(x.shape[0]):
        _step(c, dt, semi, x[b], u[b, 0], u[b, 1], out[b])


@njit(cache=True)
def rollout(c, dt, semi, x0, x_nom, u_nom, k, K, alpha, box, lo, hi, xs, us):
    """Closed-loop rollout u_i = clamp(u_nom_i + alpha k_i + K_i (x_i - x_nom_i)) from x0 into xs (N+1, 6),
    us (N, 2); the box [lo, hi] applies if ``box``. Returns False as soon as a state is not finite (the
    rest of xs, us is then undefined)."""
    N = u_nom.shape[0]
    for j in range(6):
        xs[0, j] = x0[j]
    dx = np.empty(6)
    for i in range(N):
        xi = xs[i]
        for j in range(6):
            dx[j] = xi[j] - x_nom[i, j]
        u0 = u_nom[i, 0] + alpha * k[i, 0]
        u1 = u_nom[i, 1] + alpha * k[i, 1]
        for j in range(6):
            u0 += K[i, 0, j] * dx[j]
            u1 += K[i, 1, j] * dx[j]
        if box:
            u0 = min(max(u0, lo[0]), hi[0])
            u1 = min(max(u1, lo[1]), hi[1])
        us[i, 0] = u0
        us[i, 1] = u1
        _step(c, dt, semi, xi, u0, u1, xs[i + 1])
        xn = xs[i + 1]
        s = xn[0] + xn[1] + xn[2] + xn[3] + xn[4] + xn[5]
        if not math.isfinite(s):
            return False
    return True


@njit(cache=True, inline="always")
def _continuous_jacobians(c, x, u0, u1, d, qdd, dqdd_dq, dqdd_dv, dqdd_du):
    """qdd (3,), d qdd/dq (3, 3), d qdd/dv (3, 3), d qdd/du (3, 2) at one state, from the symbolic
    derivatives: d qdd/dq_k = -M^-1 (dM/dq_k qdd + dh/dq_k), d qdd/dv = -M^-1 dh/dv, d qdd/du = M^-1 B."""
    derivatives(c, x[0], x[1], x[2], x[3], x[4], x[5], d)  # into the scratch d (45,)
    m00, m01, m02, m11, m12, m22, h0, h1, h2 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8]
    L = _chol3(m00, m01, m02, m11, m12, m22)
    a0, a1, a2 = _chol3_solve(L, -h0, u0 - h1, u1 - h2)
    qdd[0] = a0
    qdd[1] = a1
    qdd[2] = a2
    for kq in range(3):
        o = 9 + 6 * kq  # dM/dq_k, upper triangle (00, 01, 02, 11, 12, 22)
        d00, d01, d02, d11, d12, d22 = d[o], d[o + 1], d[o + 2], d[o + 3], d[o + 4], d[o + 5]
        r0 = d00 * a0 + d01 * a1 + d02 * a2 + d[27 + kq]  # dh_i/dq_k at 27 + 3 i + k
        r1 = d01 * a0 + d11 * a1 + d12 * a2 + d[30 + kq]
        r2 = d02 * a0 + d12 * a1 + d22 * a2 + d[33 + kq]
        s0, s1, s2 = _chol3_solve(L, r0, r1, r2)
        dqdd_dq[0, kq] = -s0
        dqdd_dq[1, kq] = -s1
        dqdd_dq[2, kq] = -s2
        s0, s1, s2 = _chol3_solve(L, d[36 + kq], d[39 + kq], d[42 + kq])  # dh_i/dv_k at 36 + 3 i + k
        dqdd_dv[0, kq] = -s0
        dqdd_dv[1, kq] = -s1
        dqdd_dv[2, kq] = -s2
    for ku in range(2):
        s0, s1, s2 = _chol3_solve(L, 0.0, 1.0 - ku, 1.0 * ku)
        dqdd_du[0, ku] = s0
        dqdd_du[1, ku] = s1
        dqdd_du[2, ku] = s2


@njit(cache=True)
def jacobians(c, x, u, f, fx, fu):
    """Continuous f (N, 6), df/dx (N, 6, 6), df/du (N, 6, 2) for states x (N, 6) and torques u (N, 2)."""
    qdd = np.empty(3)
    dq = np.empty((3, 3))
    dv = np.empty((3, 3))
    du = np.empty((3, 2))
    d = np.empty(45)
    fx[:] = 0.0
    fu[:] = 0.0
    for i in range(x.shape[0]):
        _continuous_jacobians(c, x[i], u[i, 0], u[i, 1], d, qdd, dq, dv, du)
        for r in range(3):
            f[i, r] = x[i, 3 + r]
            f[i, 3 + r] = qdd[r]
            fx[i, r, 3 + r] = 1.0
            for j in range(3):
                fx[i, 3 + r, j] = dq[r, j]
                fx[i, 3 + r, 3 + j] = dv[r, j]
            fu[i, 3 + r, 0] = du[r, 0]
            fu[i, 3 + r, 1] = du[r, 1]


@njit(cache=True)
def linearize(c, dt, semi, x, u, A, B):
    """A (N, 6, 6) = d step/dx, B (N, 6, 2) = d step/du of the Euler step at x (N, 6), u (N, 2).

    Explicit: A = I + dt df/dx, B = dt df/du. Semi-implicit (q+ = q + dt v+): the rows of v+ as explicit,
    the rows of q+ are [I, 0] + dt (rows of v+). Returns False if any entry is not finite."""
    qdd = np.empty(3)
    dq = np.empty((3, 3))
    dv = np.empty((3, 3))
    du = np.empty((3, 2))
    d = np.empty(45)
    ok = True
    for i in range(x.shape[0]):
        _continuous_jacobians(c, x[i], u[i, 0], u[i, 1], d, qdd, dq, dv, du)
        Ai = A[i]
        Bi = B[i]
        for r in range(3):
            for j in range(3):
                Ai[3 + r, j] = dt * dq[r, j]
                Ai[3 + r, 3 + j] = dt * dv[r, j]
            Ai[3 + r, 3 + r] += 1.0
            Bi[3 + r, 0] = dt * du[r, 0]
            Bi[3 + r, 1] = dt * du[r, 1]
        for r in range(3):
            if semi:
                for j in range(6):
                    Ai[r, j] = dt * Ai[3 + r, j]
                Bi[r, 0] = dt * Bi[3 + r, 0]
                Bi[r, 1] = dt * Bi[3 + r, 1]
            else:
                for j in range(6):
                    Ai[r, j] = 0.0
                Ai[r, 3 + r] = dt
                Bi[r, 0] = 0.0
                Bi[r, 1] = 0.0
            Ai[r, r] += 1.0
        for r in range(6):
            s = Bi[r, 0] + Bi[r, 1]
            for j in range(6):
                s += Ai[r, j]
            if not math.isfinite(s):
                ok = False
    return ok


@njit(cache=True)
def law_distances(c, arm_length, bar, x0, t0, step_s, t_knots, x_knots, u_knots, K, limit, d):
    """The swing hand's distance from ``bar`` along the nominal model under a tracking law, into d (n + 1,):
    from x0 at swing time t0, n = len(d) - 1 semi-implicit Euler steps of ``step_s``, each under
    u = clamp(u*_i + K_i (x - x*(t)), +-limit) at t = t0 + k step_s, the knots' law of
    ``control.tvlqr.GainSchedule.torque`` (``law_torque`` of ``control/kernels.py``, appended after this
    text). The hand is the closed-form FK of ``kinematics.hand_position``."""
    x = x0.copy()
    zero = np.zeros(6)
    n = d.shape[0] - 1
    for k in range(n + 1):
        s = x[0] + x[1] + x[2]
        dx = arm_length * math.sin(x[0]) - arm_length * math.sin(s) - bar[0]
        dz = -arm_length * math.cos(x[0]) + arm_length * math.cos(s) - bar[1]
        d[k] = math.sqrt(dx * dx + dz * dz)
        if k == n:
            break
        u0, u1 = law_torque(t0 + k * step_s, x, zero, t_knots, x_knots, u_knots, K, limit)
        a0, a1, a2 = accelerations(c, x[0], x[1], x[2], x[3], x[4], x[5], u0, u1)
        x[3] += step_s * a0
        x[4] += step_s * a1
        x[5] += step_s * a2
        x[0] += step_s * x[3]
        x[1] += step_s * x[4]
        x[2] += step_s * x[5]


@njit(cache=True)
def hold_torque(c, arm_length, singular_ratio, q0, q1, q2):
    """The minimum-norm shoulder torques (tau2, tau3) holding the closed chain at rest in q (both hands
    hold; :func:`brach_drake.traverse.sequencer.hold_torque`, the Drake-plant reference): at rest
    G(q) = B tau + J^T lambda (eq. 1), so tau = B^T n (n^T G) / |B^T n|^2 with n = j x k the free direction
    of the trailing hand's 2x3 Jacobian J = [j; k] (closed form, ``kinematics.hand_jacobian``) and
    G = h(q, 0). (0, 0) where |B^T n|^2 < ``singular_ratio`` |n|^2 (the shoulders cannot move the chain).
    """
    h0, h1, h2 = mass_and_bias(c, q0, q1, q2, 0.0, 0.0, 0.0)[6:]
    s = q0 + q1 + q2
    cs, ss, c1, s1 = math.cos(s), math.sin(s), math.cos(q0), math.sin(q0)
    j0, j1, j2 = arm_length * (c1 - cs), -arm_length * cs, -arm_length * cs  # d hand_x / dq
    k0, k1, k2 = arm_length * (s1 - ss), -arm_length * ss, -arm_length * ss  # d hand_z / dq
    n0, n1, n2 = j1 * k2 - j2 * k1, j2 * k0 - j0 * k2, j0 * k1 - j1 * k0
    bb = n1 * n1 + n2 * n2  # B^T n = (n1, n2)
    if bb < singular_ratio * (n0 * n0 + n1 * n1 + n2 * n2):
        return 0.0, 0.0
    g = n0 * h0 + n1 * h1 + n2 * h2
    return n1 * g / bb, n2 * g / bb
