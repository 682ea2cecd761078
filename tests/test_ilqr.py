"""Tests of the generic iLQR solver (brach_drake/ilqr.py) against independent truths.

* A linear-quadratic problem: one iLQR iteration from zero controls equals the finite-horizon discrete
  Riccati (LQR) solution, written here.
* A torque-limited pendulum swing-up (explicit Euler, analytic Jacobians, written here): monotone cost
  history, limits respected, clamped directions without feedback, the returned x is the rollout of u.
* The box QP against brute-force enumeration of active sets.
* Failure handling (NaN dynamics / derivatives, non-finite initial rollout), input validation, callback
  and logging.
"""

from __future__ import annotations

import itertools
import logging

import numpy as np
import pytest

from brach_drake.ilqr import (
    IlqrOptions,
    IlqrResult,
    IterationInfo,
    QuadraticCost,
    _box_qp,
    _rollout_closed_loop,
    solve_ilqr,
)

# ----------------------------------------------------------------------------------------------------------
# Test problems
# ----------------------------------------------------------------------------------------------------------


class LinearDynamics:
    """x' = A x + B u (time invariant)."""

    def __init__(self, A: np.ndarray, B: np.ndarray):
        self.A, self.B = A, B
        self.n, self.m = B.shape

    def step(self, x, u, i):
        return x @ self.A.T + u @ self.B.T

    def linearize(self, x, u):
        N = x.shape[0]
        return np.repeat(self.A[None], N, axis=0), np.repeat(self.B[None], N, axis=0)


GRAV, LENGTH, MASS, DAMPING = 9.81, 1.0, 1.0, 0.1


class Pendulum:
    """theta'' = (u - b theta' - m g l sin theta) / (m l^2), explicit Euler with step dt."""

    n, m = 2, 1

    def __init__(self, dt: float):
        self.dt = dt

    def step(self, x, u, i):
        th, om = x[:, 0], x[:, 1]
        acc = (u[:, 0] - DAMPING * om - MASS * GRAV * LENGTH * np.sin(th)) / (MASS * LENGTH**2)
        return x + self.dt * np.stack([om, acc], axis=1)

    def linearize(self, x, u):
        N = x.shape[0]
        A = np.zeros((N, 2, 2))
        A[:, 0, 0] = 1.0
        A[:, 0, 1] = self.dt
        A[:, 1, 0] = -self.dt * GRAV / LENGTH * np.cos(x[:, 0])
        A[:, 1, 1] = 1.0 - self.dt * DAMPING / (MASS * LENGTH**2)
        B = np.zeros((N, 2, 1))
        B[:, 1, 0] = self.dt / (MASS * LENGTH**2)
        return A, B


PEND_N = 150
PEND_DT = 3.0 / PEND_N
PEND_COST = QuadraticCost(Q=np.diag([0.0, 0.1]), R=np.array([[0.1]]), Qf=np.diag([100.0, 10.0]),
                          x_goal=np.array([np.pi, 0.0]), running_scale=PEND_DT)


def simulate(dynamics, x0, u):
    """Open-loop rollout, one knot at a time (independent of the solver's batched rollout)."""
    x = [np.asarray(x0, dtype=float)]
    for i, ui in enumerate(u):
        x.append(dynamics.step(x[-1][None], ui[None], i)[0])
    return np.array(x)


def riccati(A, B, Q, R, Qf, N):
    """Finite-horizon discrete LQR for J = x_N^T Qf x_N + sum x^T Q x + u^T R u: u_i = K_i x_i."""
    P = Qf
    gains = []
    for _ in range(N):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A + B @ K)
        P = 0.5 * (P + P.T)
        gains.append(K)
    return np.array(gains[::-1]), P


def random_lq(rng, n, m):
    A = rng.standard_normal((n, n))
    A *= 1.05 / np.max(np.abs(np.linalg.eigvals(A)))  # non-symmetric, mildly unstable
    B = rng.standard_normal((n, m))
    M = rng.standard_normal((n, n))
    Q = 0.1 * M @ M.T
    Rm = rng.standard_normal((m, m))
    R = Rm @ Rm.T + 0.5 * np.eye(m)
    Qf = 10.0 * np.eye(n)
    return A, B, Q, R, Qf


# ----------------------------------------------------------------------------------------------------------
# Linear-quadratic problem: one iteration = Riccati
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("m", [1, 2, 3])
def test_lq_one_iteration_matches_riccati(m):
    rng = np.random.default_rng(10 + m)
    n, N = 4, 40
    A, B, Q, R, Qf = random_lq(rng, n, m)
    dyn = LinearDynamics(A, B)
    cost = QuadraticCost(Q=Q, R=R, Qf=Qf, x_goal=np.zeros(n))
    x0 = rng.standard_normal(n)
    K_lqr, P0 = riccati(A, B, Q, R, Qf, N)
    x_lqr = [x0]
    u_lqr = []
    for i in range(N):
        u_lqr.append(K_lqr[i] @ x_lqr[-1])
        x_lqr.append(A @ x_lqr[-1] + B @ u_lqr[-1])
    u_lqr = np.array(u_lqr)

    info = []
    res = solve_ilqr(dyn, cost, x0, np.zeros((N, m)), IlqrOptions(max_iterations=1, mu_init=0.0),
                     callback=info.append)
    # One iteration reaches the optimum, and the backward pass there sees it: converged in one iteration.
    assert res.iterations == 1 and res.converged and "expected reduction" in res.reason, res.reason
    assert info[0].accepted and info[0].alpha == 1.0
    scale = np.abs(u_lqr).max()
    np.testing.assert_allclose(res.u, u_lqr, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(res.x, np.array(x_lqr), rtol=0, atol=1e-9 * np.abs(x_lqr).max())
    np.testing.assert_allclose(res.K, K_lqr, rtol=0, atol=1e-9 * np.abs(K_lqr).max())
    assert np.abs(res.k).max() < 1e-9 * scale  # at the optimum the next feedforward step is zero
    assert res.cost_history[1] == pytest.approx(x0 @ P0 @ x0, rel=1e-9)
    # The expected reduction of the quadratic model is exact for an LQ problem.
    assert info[0].expected_reduction == pytest.approx(res.cost_history[0] - res.cost_history[1], rel=1e-9)

    # Without an iteration limit it stops there too.
    res2 = solve_ilqr(dyn, cost, x0, np.zeros((N, m)), IlqrOptions(mu_init=0.0))
    assert res2.converged and res2.iterations == 1, res2.reason
    np.testing.assert_allclose(res2.u, u_lqr, rtol=0, atol=1e-9 * scale)


def test_lq_default_regularization_is_close_to_riccati():
    rng = np.random.default_rng(3)
    n, m, N = 4, 2, 30
    A, B, Q, R, Qf = random_lq(rng, n, m)
    x0 = rng.standard_normal(n)
    K_lqr, P0 = riccati(A, B, Q, R, Qf, N)
    res = solve_ilqr(LinearDynamics(A, B), QuadraticCost(Q=Q, R=R, Qf=Qf, x_goal=np.zeros(n)), x0,
                     np.zeros((N, m)))
    assert res.converged
    assert res.cost_history[-1] == pytest.approx(x0 @ P0 @ x0, rel=1e-6)
    np.testing.assert_allclose(res.K, K_lqr, rtol=0, atol=1e-4 * np.abs(K_lqr).max())


def test_quadratic_cost_total_batched_matches_loop():
    rng = np.random.default_rng(4)
    n, m, N = 3, 2, 7
    M = rng.standard_normal((n, n))
    cost = QuadraticCost(Q=M @ M.T, R=np.diag([0.5, 2.0]), Qf=np.eye(n) * 3, x_goal=rng.standard_normal(n),
                         x_ref=rng.standard_normal(n), running_scale=0.1)
    x = rng.standard_normal((2, 5, N + 1, n))
    u = rng.standard_normal((2, 5, N, m))
    J = cost.total(x, u)
    assert J.shape == (2, 5)
    for a, b in itertools.product(range(2), range(5)):
        xs, us = x[a, b], u[a, b]
        ref = (xs[-1] - cost.x_goal) @ cost.Qf @ (xs[-1] - cost.x_goal)
        ref += 0.1 * sum((xs[i] - cost.x_ref) @ cost.Q @ (xs[i] - cost.x_ref) + us[i] @ cost.R @ us[i]
                         for i in range(N))
        assert J[a, b] == pytest.approx(ref, rel=1e-12)
    with pytest.raises(ValueError, match="shape"):
        cost.total(x[..., :-1], u[..., :-1, :1])


# ----------------------------------------------------------------------------------------------------------
# Nonlinear problem: pendulum swing-up
# ----------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pendulum_unlimited() -> IlqrResult:
    return solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                      IlqrOptions(max_iterations=200))


def test_pendulum_cost_history_monotone_and_consistent(pendulum_unlimited):
    res = pendulum_unlimited
    hist = np.array(res.cost_history)
    assert res.converged, res.reason
    assert len(hist) >= 5  # a genuinely iterative problem
    assert np.all(np.diff(hist) <= 0.0)
    assert hist[-1] < 0.05 * hist[0]
    # The swing-up reaches the upright.
    assert abs(res.x[-1, 0] - np.pi) < 0.1
    # Returned arrays are the rollout of u and the last history entry is their cost.
    np.testing.assert_allclose(res.x, simulate(Pendulum(PEND_DT), np.zeros(2), res.u), rtol=0, atol=1e-10)
    assert hist[-1] == pytest.approx(float(PEND_COST.total(res.x, res.u)), rel=1e-12)
    assert res.x.shape == (PEND_N + 1, 2) and res.u.shape == (PEND_N, 1)
    assert res.k.shape == (PEND_N, 1) and res.K.shape == (PEND_N, 1, 2)
    assert not res.x.flags.writeable
    parts = res.time_linearize_s + res.time_backward_s + res.time_forward_s
    assert 0.0 < parts <= res.wall_time_s


def test_pendulum_sequential_line_search_gives_same_result(pendulum_unlimited):
    res = solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                     IlqrOptions(max_iterations=200, batch_line_search=False))
    assert res.iterations == pendulum_unlimited.iterations
    np.testing.assert_allclose(res.u, pendulum_unlimited.u, rtol=0, atol=1e-9)


@pytest.mark.parametrize("u_max", [2.0, 4.0])
def test_pendulum_control_limits(pendulum_unlimited, u_max):
    assert np.abs(pendulum_unlimited.u).max() > u_max  # the limit matters
    res = solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                     IlqrOptions(max_iterations=200, u_min=[-u_max], u_max=[u_max]))
    assert res.converged, res.reason
    assert np.all(np.abs(res.u) <= u_max)
    hist = np.array(res.cost_history)
    assert hist[-1] < 0.5 * hist[0] and np.all(np.diff(hist) <= 0.0)
    np.testing.assert_allclose(res.x, simulate(Pendulum(PEND_DT), np.zeros(2), res.u), rtol=0, atol=1e-10)
    # (k, K) are from the box-QP backward pass at (x, u): where the QP solution u + k lies on a limit the
    # direction is clamped and its feedback row is zero; elsewhere it is free (nonzero feedback).
    u_next = res.u + res.k
    at_limit = np.abs(np.abs(u_next[:, 0]) - u_max) < 1e-12
    assert np.all(np.abs(u_next) <= u_max + 1e-12)
    assert at_limit.any()
    if u_max == 4.0:  # partly saturated (with u_max = 2 the optimum is bang-bang)
        assert not at_limit.all()
    assert np.all(res.K[at_limit] == 0.0)
    assert np.all(np.abs(res.K[~at_limit]).sum(axis=(1, 2)) > 0.0)


@pytest.mark.parametrize("m", [2, 3])
def test_multi_input_limits_and_clamped_rows(m):
    """A coupled multi-input linear system with tight limits: the m = 2 and the generic box-QP paths."""
    rng = np.random.default_rng(7)
    n, N = 4, 60
    A, B, Q, R, Qf = random_lq(rng, n, m)
    cost = QuadraticCost(Q=Q, R=0.01 * R, Qf=100 * Qf, x_goal=np.zeros(n))
    x0 = 3.0 * rng.standard_normal(n)
    free = solve_ilqr(LinearDynamics(A, B), cost, x0, np.zeros((N, m)))
    lim = 0.3 * np.abs(free.u).max(axis=0)
    res = solve_ilqr(LinearDynamics(A, B), cost, x0, np.zeros((N, m)),
                     IlqrOptions(u_min=-lim, u_max=lim, mu_init=0.0))
    assert res.converged, res.reason
    assert np.all(np.abs(res.u) <= lim)
    assert res.cost_history[-1] < res.cost_history[0]
    assert np.all(np.diff(res.cost_history) <= 0.0)
    u_next = res.u + res.k
    assert np.all(np.abs(u_next) <= lim + 1e-12)
    at_limit = np.abs(np.abs(u_next) - lim) < 1e-12  # (N, m)
    assert at_limit.any() and not at_limit.all()
    assert np.all(res.K[at_limit] == 0.0)
    assert np.all(np.abs(res.K[~at_limit]).sum(axis=-1) > 0.0)
    partly = at_limit.any(axis=1) & ~at_limit.all(axis=1)
    assert partly.any()  # knots with clamped and free inputs
    # Independent truth for the gains: with the clamped inputs held fixed, the backward pass is the Riccati
    # recursion using only the free columns of B (mu = 0).
    P = 100 * Qf
    K_ref = np.zeros((N, m, n))
    for i in range(N - 1, -1, -1):
        f = ~at_limit[i]
        Bf = B[:, f]
        Kf = -np.linalg.solve(0.01 * R[np.ix_(f, f)] + Bf.T @ P @ Bf, Bf.T @ P @ A)
        K_ref[i, f] = Kf
        P = Q + A.T @ P @ (A + Bf @ Kf)
        P = 0.5 * (P + P.T)
    np.testing.assert_allclose(res.K, K_ref, rtol=0, atol=1e-8 * np.abs(K_ref).max())


def test_batched_rollout_applies_own_deviation_and_clamps():
    """Every alpha's rollout uses u = clamp(u_nom + alpha k + K (x_alpha - x_nom)) with its own x_alpha."""
    rng = np.random.default_rng(5)
    n, m, N = 3, 2, 25
    A, B, *_ = random_lq(rng, n, m)
    dyn = LinearDynamics(A, B)
    x0 = rng.standard_normal(n)
    u_nom = 0.3 * rng.standard_normal((N, m))
    x_nom = simulate(dyn, x0, u_nom) + 0.1 * rng.standard_normal((N + 1, n))  # not the rollout of u_nom
    x_nom[0] = x0
    k = rng.standard_normal((N, m))
    K = 2.0 * rng.standard_normal((N, m, n))
    alphas = np.array([1.0, 0.5, 0.1])
    lo, hi = np.array([-0.5, -1.0]), np.array([0.4, 1.0])
    xs, us = _rollout_closed_loop(dyn, x0, x_nom, u_nom, k, K, alphas, lo, hi)
    assert xs.shape == (3, N + 1, n) and us.shape == (3, N, m)
    for j, alpha in enumerate(alphas):
        x = x0.copy()
        for i in range(N):
            u = np.clip(u_nom[i] + alpha * k[i] + K[i] @ (x - x_nom[i]), lo, hi)
            np.testing.assert_allclose(us[j, i], u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(xs[j, i], x, rtol=0, atol=1e-12)
            x = A @ x + B @ u
    assert np.any(us == lo) and np.any(us == hi)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_box_qp_matches_active_set_enumeration(m):
    rng = np.random.default_rng(20 + m)
    for _ in range(100):
        M = rng.standard_normal((m, m))
        H = M @ M.T + 0.1 * np.eye(m)
        g = 3.0 * rng.standard_normal(m)
        lower = -rng.uniform(0.0, 1.0, m)
        upper = rng.uniform(0.0, 1.0, m)
        best, best_val = None, np.inf
        for pattern in itertools.product((-1, 0, 1), repeat=m):  # -1 at lower, 1 at upper, 0 free
            x = np.where(np.array(pattern) < 0, lower, upper)
            f = np.array(pattern) == 0
            if f.any():
                x[f] = np.linalg.solve(H[np.ix_(f, f)], -(g[f] + H[np.ix_(f, ~f)] @ x[~f]))
            if np.all(x >= lower - 1e-12) and np.all(x <= upper + 1e-12):
                val = 0.5 * x @ H @ x + g @ x
                if val < best_val:
                    best, best_val = x, val
        start = np.clip(-np.linalg.solve(H, g), lower, upper)
        feasible = rng.uniform(lower, upper)
        solutions = []
        for x_start in (start, feasible):  # the compiled QP works in place: x and the free mask
            x, free = np.array(x_start), np.empty(m, dtype=bool)
            _box_qp(H, g, lower, upper, x, free)
            solutions.append((x, free))
        for x, free in solutions:
            np.testing.assert_allclose(x, best, rtol=0, atol=1e-7)
            grad = g + H @ x
            clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
            np.testing.assert_array_equal(free, ~clamped)
            assert np.all(np.abs(grad[free]) < 1e-7)


# ----------------------------------------------------------------------------------------------------------
# Failures
# ----------------------------------------------------------------------------------------------------------


class NanAfter(Pendulum):
    """A pendulum whose step (or linearize) returns NaN after a number of calls."""

    def __init__(self, dt, step_calls=None, linearize_calls=None):
        super().__init__(dt)
        self.step_calls, self.linearize_calls = step_calls, linearize_calls
        self.n_step = self.n_lin = 0

    def step(self, x, u, i):
        self.n_step += 1
        out = super().step(x, u, i)
        return out * np.nan if self.step_calls is not None and self.n_step > self.step_calls else out

    def linearize(self, x, u):
        self.n_lin += 1
        A, B = super().linearize(x, u)
        if self.linearize_calls is not None and self.n_lin > self.linearize_calls:
            A = A * np.nan
        return A, B


def _check_finite_last_iterate(res: IlqrResult):
    for a in (res.x, res.u, res.k, res.K):
        assert np.all(np.isfinite(a))
    np.testing.assert_allclose(res.x, simulate(Pendulum(PEND_DT), np.zeros(2), res.u), rtol=0, atol=1e-10)
    assert res.cost_history[-1] == pytest.approx(float(PEND_COST.total(res.x, res.u)), rel=1e-12)
    assert all(np.isfinite(res.cost_history))


def test_nan_dynamics_after_some_iterate():
    # Initial rollout (N calls) and the first two line searches (N batched calls each) are clean.
    dyn = NanAfter(PEND_DT, step_calls=3 * PEND_N)
    res = solve_ilqr(dyn, PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)), IlqrOptions(mu_max=1e4))
    assert not res.converged
    assert "non-finite" in res.reason and "mu_max" in res.reason
    assert len(res.cost_history) == 3
    _check_finite_last_iterate(res)


def test_nan_derivatives_after_some_iterate():
    dyn = NanAfter(PEND_DT, linearize_calls=2)
    res = solve_ilqr(dyn, PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)))
    assert not res.converged
    assert "non-finite derivatives" in res.reason
    assert len(res.cost_history) == 3 and res.iterations == 2
    _check_finite_last_iterate(res)


def test_nan_derivatives_at_start():
    res = solve_ilqr(NanAfter(PEND_DT, linearize_calls=0), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)))
    assert not res.converged and "non-finite derivatives" in res.reason and res.iterations == 0
    np.testing.assert_array_equal(res.u, 0.0)


def test_non_finite_initial_rollout_raises():
    with pytest.raises(ValueError, match="initial rollout"):
        solve_ilqr(NanAfter(PEND_DT, step_calls=10), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)))
    with pytest.raises(ValueError, match="initial rollout"):
        solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.full((PEND_N, 1), 1e300))


def test_rejected_steps_raise_mu_until_mu_max():
    """Dynamics whose linearization is wrong (sign flipped B) make every step uphill: mu grows to mu_max."""

    class WrongJacobian(Pendulum):
        def linearize(self, x, u):
            A, B = super().linearize(x, u)
            return A, -B

    info = []
    res = solve_ilqr(WrongJacobian(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                     IlqrOptions(mu_max=1e3), callback=info.append)
    assert not res.converged and "mu_max" in res.reason
    assert len(res.cost_history) == 1
    assert all(not r.accepted and r.alpha == 0.0 for r in info)
    mus = [r.mu for r in info]
    assert all(b > a for a, b in itertools.pairwise(mus))  # increased after every rejection
    np.testing.assert_array_equal(res.u, 0.0)


# ----------------------------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------------------------


def test_invalid_inputs_raise_value_error():
    dyn = Pendulum(PEND_DT)
    u0 = np.zeros((PEND_N, 1))
    x0 = np.zeros(2)
    with pytest.raises(ValueError, match="x0 must have shape"):
        solve_ilqr(dyn, PEND_COST, np.zeros(3), u0)
    with pytest.raises(ValueError, match="u_init must have shape"):
        solve_ilqr(dyn, PEND_COST, x0, np.zeros((PEND_N, 2)))
    with pytest.raises(ValueError, match="u_init must be 2-D"):
        solve_ilqr(dyn, PEND_COST, x0, np.zeros(PEND_N))
    with pytest.raises(ValueError, match="u_init must be finite"):
        solve_ilqr(dyn, PEND_COST, x0, np.full((PEND_N, 1), np.nan))
    with pytest.raises(ValueError, match=r"options.u_min must have shape \(1,\)"):
        solve_ilqr(dyn, PEND_COST, x0, u0, IlqrOptions(u_min=[-1.0, -1.0]))
    cost3 = QuadraticCost(Q=np.eye(3), R=np.eye(1), Qf=np.eye(3), x_goal=np.zeros(3))
    with pytest.raises(ValueError, match="dynamics has n = 2"):
        solve_ilqr(dyn, cost3, x0, u0)
    with pytest.raises(ValueError, match="callable step"):
        solve_ilqr(object(), PEND_COST, x0, u0)

    class BadStep(Pendulum):
        def step(self, x, u, i):
            return super().step(x, u, i)[0]

    with pytest.raises(ValueError, match="dynamics.step must return shape"):
        solve_ilqr(BadStep(PEND_DT), PEND_COST, x0, u0)

    class BadLinearize(Pendulum):
        def linearize(self, x, u):
            A, B = super().linearize(x, u)
            return A[:-1], B

    with pytest.raises(ValueError, match="dynamics.linearize must return"):
        solve_ilqr(BadLinearize(PEND_DT), PEND_COST, x0, u0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"u_min": [1.0], "u_max": [-1.0]}, "u_min must be <= u_max"),
        ({"tolerance": 0.0}, "tolerance must be > 0"),
        ({"tolerance": -1e-3}, "tolerance must be > 0"),
        ({"max_iterations": 0}, "max_iterations must be an integer >= 1"),
        ({"max_iterations": 2.5}, "max_iterations must be an integer >= 1"),
        ({"mu_min": 0.0}, "mu_min must be > 0"),
        ({"mu_max": 1e-9}, "mu_max must be > mu_min"),
        ({"mu_init": -1.0}, "mu_init must be in"),
        ({"mu_delta0": 1.0}, "mu_delta0 must be > 1"),
        ({"line_search_alphas": ()}, "line_search_alphas must be a non-empty"),
        ({"line_search_alphas": (1.0, -0.5)}, "line_search_alphas must be a non-empty"),
        ({"u_min": [np.nan]}, "u_min must not contain NaN"),
        ({"u_max": [[1.0]]}, "u_max must be a 1-D array"),
    ],
)
def test_invalid_options_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        IlqrOptions(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"Q": np.array([[1.0, 0.5], [0.0, 1.0]])}, "Q must be symmetric"),
        ({"Q": -np.eye(2)}, "Q must be positive semidefinite"),
        ({"R": np.zeros((1, 1))}, "R must be positive definite"),
        ({"Qf": np.eye(3)}, r"Qf must be \(2, 2\)"),
        ({"x_goal": np.zeros(3)}, r"x_goal must have shape \(2,\)"),
        ({"x_ref": np.array([0.0, np.inf])}, "x_ref must be finite"),
        ({"running_scale": 0.0}, "running_scale must be finite and > 0"),
        ({"Q": np.ones((2, 3))}, "Q must be square"),
    ],
)
def test_invalid_cost_raises_value_error(kwargs, message):
    base = {"Q": np.eye(2), "R": np.eye(1), "Qf": np.eye(2), "x_goal": np.zeros(2)}
    with pytest.raises(ValueError, match=message):
        QuadraticCost(**{**base, **kwargs})


# ----------------------------------------------------------------------------------------------------------
# Progress reporting
# ----------------------------------------------------------------------------------------------------------


def test_callback_and_logging(caplog):
    records: list[IterationInfo] = []
    with caplog.at_level(logging.INFO, logger="brach_drake.ilqr"):
        res = solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                         IlqrOptions(max_iterations=200), callback=records.append)
    assert len(records) == res.iterations > 3
    assert [r.iteration for r in records] == list(range(1, res.iterations + 1))
    accepted = [r for r in records if r.accepted]
    assert [r.cost for r in accepted] == res.cost_history[1:]
    for r in records:
        assert isinstance(r, IterationInfo)
        assert r.accepted == (r.alpha > 0.0)
        assert r.mu >= 0.0 and r.expected_reduction >= 0.0 and np.isfinite(r.cost)
        assert min(r.time_backward_s, r.time_forward_s, r.time_linearize_s) >= 0.0
        if r.accepted:
            assert r.alpha in IlqrOptions().line_search_alphas
            assert r.actual_reduction > IlqrOptions().line_search_c1 * r.expected_reduction
    walls = [r.wall_time_s for r in records]
    assert walls == sorted(walls) and walls[-1] <= res.wall_time_s
    iteration_logs = [rec for rec in caplog.records if rec.name == "brach_drake.ilqr"
                      and rec.levelno == logging.INFO and rec.getMessage().startswith("iter")]
    assert len(iteration_logs) == res.iterations


def test_callback_can_stop_the_solve():
    res = solve_ilqr(Pendulum(PEND_DT), PEND_COST, np.zeros(2), np.zeros((PEND_N, 1)),
                     callback=lambda info: info.iteration >= 2)
    assert res.iterations == 2 and not res.converged and res.reason == "stopped by callback"
