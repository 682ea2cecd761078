"""The multi-phase AL-iLQR (brach_drake.multiphase) and the robot's phases (brach_drake.hybrid.phases):
its reset map against an independent momentum computation, its derivatives against finite differences, and
its optimum against the former SLSQP planner's on a small problem."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem
from brach_drake.hybrid.flight import hand_right, model_vector, rk4_step
from brach_drake.hybrid.impact import SWAP, catch_jacobian, catch_kernel, impact_kernel
from brach_drake.hybrid.phases import hand_velocity, phase_linearize
from brach_drake.multiphase import MultiPhaseOptions, solve_multiphase
from brach_drake.params import PAPER_ROBOT, Ladder

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from multiphase_slsqp import KnotShooting  # noqa: E402

PRM = model_vector(PAPER_ROBOT)


def _links(x):
    """Link COM positions (3, 2), velocities (3, 2), masses, in-plane inertias and absolute angular rates of
    the free state x = [x, z, q1, q2, q3, velocities], derived here from the robot's geometry: the wrist
    (left arm) from the left hand along phi1 = q1, the body from the shoulder along phi2 = q1 + q2, the right
    arm from the shoulder back along phi3 = q1 + q2 + q3 (a unit vector u(phi) = (sin phi, -cos phi))."""
    P = PAPER_ROBOT
    L, Lb = P.arm_length_m, P.body_length_m

    def positions(x):
        p = x[:2]
        phi = np.cumsum(x[2:5])
        u = np.array([[np.sin(a), -np.cos(a)] for a in phi])
        shoulder = p + L * u[0]
        return np.array([p + 0.5 * L * u[0], shoulder + 0.5 * Lb * u[1], shoulder - 0.5 * L * u[2]])

    eps = 1e-7
    vel = np.zeros((3, 2))
    for i in range(5):  # d r / dt = sum_i d r / d q_i  v_i, by central differences
        d = np.zeros(10)
        d[i] = eps
        vel += (positions(x + d) - positions(x - d)) / (2 * eps) * x[5 + i]
    m = np.array([P.arm_mass_kg, P.body_mass_kg, P.arm_mass_kg])
    inertia = np.array([P.arm_inertia_inplane_kgm2, P.body_inertia_inplane_kgm2, P.arm_inertia_inplane_kgm2])
    return positions(x), vel, m, inertia, np.cumsum(x[7:10])


def _momentum_about(x, point):
    r, v, m, inertia, w = _links(x)
    d = r - point
    return float(np.sum(m * (d[:, 0] * v[:, 1] - d[:, 1] * v[:, 0])) + inertia @ w)


def _arriving(rng):
    return np.r_[rng.normal(scale=0.2, size=2), 0.3, 2.4, -0.3, rng.normal(size=5)]


def test_catch_conserves_angular_momentum_about_the_new_pivot():
    """Through the plastic impact the impulse acts at the catching hand only: the angular momentum about
    that hand (computed here from the links' motion) is conserved, the hand stops, and the re-rooted state
    (the same bodies, relabelled) has the same momentum about its base, at rest there."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = _arriving(rng)
        hand = hand_right(PRM, x[:5])
        before = _momentum_about(x, hand)
        after_impact = impact_kernel(PRM, x)
        assert _momentum_about(after_impact, hand) == pytest.approx(before, rel=1e-6, abs=1e-9)
        r, v, *_ = _links(after_impact)
        y = catch_kernel(PRM, x, SWAP)
        np.testing.assert_allclose(y[:2], hand, atol=1e-14)
        np.testing.assert_array_equal(y[5:7], 0.0)
        assert _momentum_about(y, y[:2]) == pytest.approx(before, rel=1e-6, abs=1e-9)
        r2, v2, *_ = _links(y)  # the same three bodies, in the swapped order
        np.testing.assert_allclose(r2[::-1], r, atol=1e-12)
        np.testing.assert_allclose(v2[::-1], v, atol=1e-6)


def test_reset_and_step_jacobians_match_finite_differences():
    rng = np.random.default_rng(4)
    x = _arriving(rng)
    y, D = catch_jacobian(PRM, x, SWAP)
    eps = 1e-6
    Df = np.array([(catch_kernel(PRM, x + d, SWAP) - catch_kernel(PRM, x - d, SWAP)) / (2 * eps)
                   for d in np.eye(10) * eps]).T
    np.testing.assert_allclose(D, Df, atol=1e-7)
    np.testing.assert_array_equal(y, catch_kernel(PRM, x, SWAP))
    for pinned in (True, False):
        u, h = np.array([0.3, -0.2]), 0.01
        A, B, Fh = phase_linearize(PRM, pinned, x[None], u[None], h)
        Af = np.array([(rk4_step(PRM, x + d, u, u, h, pinned) - rk4_step(PRM, x - d, u, u, h, pinned))
                       / (2 * eps) for d in np.eye(10) * eps]).T
        Bf = np.array([(rk4_step(PRM, x, u + d, u + d, h, pinned) - rk4_step(PRM, x, u - d, u - d, h, pinned))
                       / (2 * eps) for d in np.eye(2) * eps]).T
        Ff = (rk4_step(PRM, x, u, u, h + eps, pinned) - rk4_step(PRM, x, u, u, h - eps, pinned)) / (2 * eps)
        np.testing.assert_allclose(A[0], Af, atol=1e-7)
        np.testing.assert_allclose(B[0], Bf, atol=1e-7)
        np.testing.assert_allclose(Fh[0], Ff, atol=1e-7)
    vel, Jv = hand_velocity(PRM, x)
    Jf = np.array([(hand_velocity(PRM, x + d)[0] - hand_velocity(PRM, x - d)[0]) / (2 * eps)
                   for d in np.eye(10) * eps]).T
    np.testing.assert_allclose(Jv, Jf, atol=1e-7)


def test_al_ilqr_reaches_the_slsqp_optimum_of_a_small_problem():
    """One swing to the next bar but one (a catch): the AL-iLQR (a torque per RK4 step) and SLSQP on six
    torque knots per phase minimise the same cost on the same phases. The iLQR's control space contains
    piecewise-constant approximations of the knots' lines, so its optimum is at most the SLSQP's (to 1 %),
    and it is not far below (5 %: the small problem's optimum is smooth). Both put the hand on the bar."""
    problem = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3)), ContinuousOptions(swing_steps=30))
    plan = problem.solve()
    ref = KnotShooting(problem, num_knots=4).solve()
    assert plan.success and ref.success
    cost = problem.cost(plan.phases, plan.catch_speeds_mps, problem.catch_speed_weight)
    assert cost <= ref.cost * 1.01
    assert cost >= ref.cost * 0.95
    assert plan.catch_errors_m[0] < 1e-6
    np.testing.assert_allclose(plan.durations_s, ref.durations_s, rtol=0.05)


def test_solver_rejects_bad_input():
    problem = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3)), ContinuousOptions(swing_steps=30))
    models = problem.models()
    with pytest.raises(ValueError, match="u_init"):
        solve_multiphase(models, problem.x0, [np.zeros((5, 2))], [0.6])
    with pytest.raises(ValueError, match="durations_s"):
        solve_multiphase(models, problem.x0, [np.zeros((30, 2))], [-0.6])
    with pytest.raises(ValueError, match="penalty_scale"):
        MultiPhaseOptions(penalty_scale=1.0)


def test_the_motors_torque_speed_line_binds_in_the_plan():
    """A slow motor (no-load speed 10 rad/s, stall torque 1.2 N m): without the line the plan's shoulders pass
    10 rad/s (11.9) and its torque exceeds what the motor gives at the plan's speed; with ``speed_limit``
    |u| <= tau_max(w) holds at every knot (to the constraint tolerance), so |w| <= 10 rad/s, and the hand
    still reaches the bar."""
    from brach_drake.params import MotorParams

    slow = PAPER_ROBOT.replace(motor=MotorParams(no_load_speed_rad_s=10.0))
    free = continuous_problem(slow, Ladder((0.3, 0.3)), ContinuousOptions(swing_steps=30, speed_limit=False))

    def excess(plan):
        out = 0.0
        for p in plan.phases:
            w = p.x[:-1, 8:10]  # shoulder rates of the free state (flight.py's layout)
            out = max(out, float(np.max(np.abs(p.u[:-1]) - slow.motor.torque_limit_nm(w))))
        return out

    plan_free = free.solve()
    def top_speed(plan):
        return max(float(np.abs(p.x[:, 8:10]).max()) for p in plan.phases)

    assert excess(plan_free) > 0.005  # 0.0105 N m over the line
    assert top_speed(plan_free) > 11.0
    limited = ContinuousOptions(swing_steps=30)  # the line is on by default
    plan = continuous_problem(slow, Ladder((0.3, 0.3)), limited).solve()
    assert plan.success
    assert excess(plan) <= 1e-5
    assert top_speed(plan) <= 10.0 + 1e-4
    assert plan.catch_errors_m[0] < 1e-5
