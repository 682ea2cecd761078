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
from brach_drake.hybrid.phases import RobotPhase, hand_velocity
from brach_drake.multiphase import MultiPhaseOptions, solve_multiphase
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.symbolic_dynamics import compiled_free_dynamics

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


def _phase(params, pinned, num_steps=1):
    return RobotPhase(model_vector(params), pinned, num_steps, 1e3, (1e-3, 1e3),
                      dynamics=compiled_free_dynamics(params))


def _complex_step_rk4(prm, x, u, h, pinned):
    """d x+/dx, d x+/du, d x+/dh of the closed-form model's RK4 step (:func:`.flight.rk4_step`) by complex
    step: a second method, exact to round-off, on an independent model (the closed-form Lagrangian)."""
    e = 1e-30
    xc, uc = x.astype(complex), u.astype(complex)
    A = np.array([rk4_step(prm, xc + 1j * e * d, uc, uc, h + 0j, pinned).imag / e for d in np.eye(10)]).T
    B = np.array([rk4_step(prm, xc, uc + 1j * e * d, uc + 1j * e * d, h + 0j, pinned).imag / e
                  for d in np.eye(2)]).T
    Fh = rk4_step(prm, xc, uc, uc, h + 1j * e, pinned).imag / e
    return A, B, Fh


def test_generated_free_robot_kernels_are_the_closed_form_model():
    """The planner's compiled step and its exact Jacobians, generated from Drake's symbolic free robot,
    against the closed-form Lagrangian of :mod:`brach_drake.hybrid.flight`: the step to round-off, the
    Jacobians against the closed form's complex-step derivatives (to 1e-10), pinned and free, along a
    rollout; and the comparison can fail: the kernels of a robot with a 10 % heavier body differ."""
    rng = np.random.default_rng(7)
    N, h = 12, 0.01
    heavier = PAPER_ROBOT.replace(body_mass_kg=1.1 * PAPER_ROBOT.body_mass_kg)
    for pinned in (True, False):
        phase = _phase(PAPER_ROBOT, pinned, N)
        x0 = _arriving(rng)
        if pinned:
            x0[5:7] = 0.0
        us = rng.normal(scale=0.5, size=(N, 2))
        zero = np.zeros((N, 2))
        xs, us_out, ok = phase.rollout(x0, h, np.zeros((N + 1, 10)), us, zero, np.zeros((N, 2, 10)), zero, h)
        assert ok
        np.testing.assert_array_equal(us_out, us)
        ref = [x0]
        for i in range(N):
            ref.append(rk4_step(PRM, ref[-1], us[i], us[i], h, pinned))
        np.testing.assert_allclose(xs, np.array(ref), rtol=1e-12, atol=1e-12)
        A, B, Fh = phase.linearize(xs, us, h)
        for i in range(0, N, 5):
            Ac, Bc, Fc = _complex_step_rk4(PRM, xs[i], us[i], h, pinned)
            np.testing.assert_allclose(A[i], Ac, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(B[i], Bc, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(Fh[i], Fc, rtol=1e-10, atol=1e-12)
        A2, B2, _ = _phase(heavier, pinned, N).linearize(xs, us, h)
        assert np.abs(A2 - A).max() > 1e-5 and np.abs(B2 - B).max() > 1e-5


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
        A, B, Fh = _phase(PAPER_ROBOT, pinned).linearize(x[None], u[None], h)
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


def test_sequential_guess_starts_the_continuous_problem_on_every_bar():
    """The warm start of the continuous problem (its swings planned one by one): rolled out open loop
    through the catches' resets, every swing's hand ends on its bar (to 0.1 mm) within the catch-speed bound,
    and the whole problem solved from it converges no costlier than from zero torques (to 1 %)."""
    from brach_drake.hybrid.continuous import sequential_guess

    problem = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3, 0.3)), ContinuousOptions(swing_steps=30))
    options = MultiPhaseOptions(tolerance=1e-3)
    z0 = sequential_guess(problem, options)
    x = problem.x0
    for model, (u, T) in zip(problem.models(), problem.split(z0), strict=True):
        h, N = T / model.num_steps, model.num_steps
        zero = np.zeros((N, 2))
        xs, _, ok = model.rollout(x, h, np.zeros((N + 1, 10)), u, zero, np.zeros((N, 2, 10)), zero, h)
        assert ok
        terms = model.terminal(xs[-1])
        assert np.linalg.norm(terms.equality) < 1e-4
        assert terms.inequality[0] <= 1e-6
        if model.event == "catch":
            x = model.reset_state(xs[-1])
    warm = problem.solve(z0, options)
    cold = problem.solve(None, options)
    assert warm.success and cold.success
    cost = problem.cost(warm.phases, warm.catch_speeds_mps, problem.catch_speed_weight)
    assert cost <= 1.01 * problem.cost(cold.phases, cold.catch_speeds_mps, problem.catch_speed_weight)
    assert warm.iterations < cold.iterations  # 6 against 18


def test_demo_ladder_plan_converges_under_the_speed_line_and_the_bar_clearance():
    """The demo ladder's 4 swings with both constraints on (the defaults): the solve converges (with the
    constraints in the single swings of the warm start too it stalled after 208 iterations, ``success``
    False), every catch within 0.1 mm, every knot on or under the torque-speed line, every link at least the
    clearance from every bar it must clear."""
    from brach_drake.hybrid.continuous import plan_continuous

    options = ContinuousOptions()
    plan = plan_continuous(PAPER_ROBOT, Ladder((0.3, 0.3, 0.4, 0.35, 0.3)), options)
    assert plan.success, plan.message
    assert plan.iterations < 100
    assert np.all(plan.catch_errors_m < 1e-4)
    assert plan.min_bar_clearance_m >= options.bar_clearance_m
    for p in plan.phases:
        w = p.x[:-1, 8:10]  # shoulder rates of the free state (flight.py's layout)
        assert np.all(np.abs(p.u[:-1]) <= PAPER_ROBOT.motor.torque_limit_nm(w) + 1e-5)
