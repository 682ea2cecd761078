"""Shrinking-horizon re-planning (brach_drake/replan.py): Bellman's principle on the plan's tail, the shifted
warm start, horizon extension by the catch time, the torque box, warm vs cold, and bad input."""

import numpy as np
import pytest

from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import PAPER_SWING_TIME_S, SwingPlan, plan_swing
from brach_drake.replan import (
    HAND_TERMINAL_WEIGHT,
    JOINT_TERMINAL_FRACTION,
    ReplanResult,
    SwingReplanner,
    hand_terminal_cost,
    warm_start_torques,
)


@pytest.fixture(scope="module")
def plan() -> SwingPlan:
    return plan_swing(PAPER_ROBOT, 0.4, duration_s=PAPER_SWING_TIME_S)


@pytest.fixture(scope="module")
def replanner(plan) -> SwingReplanner:
    return SwingReplanner(plan)


@pytest.mark.parametrize("i0", [0, 120, 250])
def test_tail_of_the_optimal_plan_is_optimal(plan, replanner, i0):
    """Bellman: from the plan's own state at knot i0, warm-started by the plan, the re-plan is the plan's
    tail: the backward pass there predicts no improvement, so it stops after 0 iterations, with the tail's
    cost (terminal + dt * running from i0 on)."""
    res = replanner.replan(plan.x[i0], plan.t[i0], warm=plan)
    assert isinstance(res, ReplanResult)
    M = plan.u.shape[0] - i0
    assert res.t.shape == (M + 1,) and res.x.shape == (M + 1, 6) and res.u.shape == (M, 2)
    assert res.K.shape == (M, 2, 6)
    np.testing.assert_allclose(res.t, plan.t[i0:], rtol=0, atol=1e-12)
    assert res.converged and res.iterations == 0, res.reason
    np.testing.assert_array_equal(res.u, plan.u[i0:])
    np.testing.assert_allclose(res.x, plan.x[i0:], rtol=0, atol=1e-12)
    # The gains are the plan's from knot i0 on (the same backward pass over the tail, up to its mu).
    np.testing.assert_allclose(res.K, plan.K[i0:], rtol=0, atol=1e-4 * np.abs(plan.K).max())
    dt = plan.t[1]
    e = plan.x[-1] - np.r_[plan.qT, 0, 0, 0]
    tail = e @ np.diag([6400.0] * 3 + [1e-5] * 3) @ e + dt * sum(
        0.02 * v @ v + 0.3 * u @ u for v, u in zip(plan.x[i0:-1, 3:], plan.u[i0:], strict=True))
    assert res.cost == pytest.approx(tail, rel=1e-12)
    for a in (res.t, res.x, res.u, res.K):
        assert not a.flags.writeable


def test_start_knot_rounding(replanner, plan):
    dt = plan.t[1]
    assert replanner.knots(0.0) == (0, 300)
    assert replanner.knots(37 * dt) == (37, 300)  # on a knot: that knot
    assert replanner.knots(plan.t[37]) == (37, 300)
    assert replanner.knots(37 * dt * (1 + 1e-13)) == (37, 300)  # rounding noise above the knot
    assert replanner.knots(37.01 * dt) == (38, 300)  # after a knot: the next one
    assert replanner.knots(36.99 * dt) == (37, 300)
    assert replanner.knots(0.1, catch_time_s=plan.duration_s + 10.4 * dt) == (46, 310)  # nearest knot


def test_warm_start_is_shifted_by_absolute_time(plan, replanner):
    dt = plan.t[1]
    t = np.arange(40, 311) * dt  # knots 40 .. 310: 10 beyond the plan's end
    u = warm_start_torques(t, plan)
    np.testing.assert_array_equal(u[:260], plan.u[40:])
    np.testing.assert_array_equal(u[260:], np.repeat(plan.u[-1:], 10, axis=0))  # last torque repeated
    np.testing.assert_array_equal(warm_start_torques(t, None), 0.0)
    # A previous re-plan as the warm start: the next re-plan 5 knots later takes its torques from knot 5 on.
    first = replanner.replan(plan.x[40], plan.t[40], warm=plan)
    t2 = np.arange(45, 301) * dt
    np.testing.assert_array_equal(warm_start_torques(t2, first), first.u[5:])
    # Times between knots take the torque held there; before the warm start's first knot, its first torque.
    np.testing.assert_array_equal(warm_start_torques(np.array([40.5, 41.5]) * dt, plan), plan.u[40:41])
    np.testing.assert_array_equal(warm_start_torques(np.arange(30, 50) * dt, first)[:10],
                                  np.repeat(first.u[:1], 10, axis=0))
    with pytest.raises(ValueError, match="warm must be a ReplanResult, a SwingPlan or None"):
        warm_start_torques(t, plan.u)


def test_later_catch_time_extends_the_horizon(plan):
    dt = plan.t[1]
    replanner = SwingReplanner(plan, max_iterations=50)
    x = plan.x[150].copy()
    x[3:] *= 0.9  # the swing lost 10 % of its speed: it needs longer
    late = plan.duration_s + 20 * dt
    res = replanner.replan(x, plan.t[150], warm=plan, catch_time_s=late)
    assert res.t.shape == (300 - 150 + 20 + 1,)
    assert res.t[0] == pytest.approx(plan.t[150]) and res.t[-1] == pytest.approx(late)
    assert res.converged, res.reason
    np.testing.assert_allclose(res.x[0], x)
    assert np.abs(res.x[-1, :3] - plan.qT).max() < 0.01  # still reaches the bar, 20 knots later
    on_time = replanner.replan(x, plan.t[150], warm=plan)
    assert on_time.t.shape == (151,)


def test_warm_start_converges_in_fewer_iterations_than_cold(plan):
    replanner = SwingReplanner(plan, max_iterations=100)
    x = plan.x[100].copy()
    x[3:] += np.array([0.1, -0.1, 0.1])  # a disturbed swing
    warm = replanner.replan(x, plan.t[100], warm=plan)
    cold = replanner.replan(x, plan.t[100])
    assert warm.converged and cold.converged, (warm.reason, cold.reason)
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-4)  # the same optimum


def test_torque_limit(plan):
    assert np.abs(plan.u).max() > 0.8
    res = SwingReplanner(plan, torque_limit_nm=0.8).replan(plan.x[0], 0.0, warm=plan)
    assert np.abs(res.u).max() <= 0.8
    assert np.isclose(np.abs(res.u).max(), 0.8)  # the limit is active
    free = SwingReplanner(plan, torque_limit_nm=None)
    assert free.torque_limit_nm is None
    limited = plan_swing(PAPER_ROBOT, 0.4, duration_s=PAPER_SWING_TIME_S, num_steps=60, torque_limit_nm=0.9)
    assert SwingReplanner(limited).torque_limit_nm == 0.9  # the plan's option by default


def test_other_nominal_model(plan):
    from dataclasses import replace

    heavier = replace(PAPER_ROBOT, body_mass_kg=PAPER_ROBOT.body_mass_kg * 1.2)
    res = SwingReplanner(plan, heavier, max_iterations=50).replan(plan.x[0], 0.0, warm=plan)
    same = SwingReplanner(plan).replan(plan.x[0], 0.0, warm=plan)
    assert res.converged and np.abs(res.u - same.u).max() > 1e-2  # the model matters


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x_hat": np.zeros(5)}, r"x_hat must be a state .* shape \(6,\)"),
        ({"x_hat": np.zeros((1, 6))}, r"shape \(6,\)"),
        ({"x_hat": "state"}, r"shape \(6,\)"),
        ({"x_hat": np.r_[np.zeros(5), np.nan]}, "x_hat must be finite"),
        ({"t_s": -0.01}, r"t_s must be in \[0, catch_time_s"),
        ({"t_s": 0.66}, r"t_s must be in \[0, catch_time_s"),
        ({"t_s": np.nan}, r"t_s must be in"),
        ({"t_s": 0.3, "catch_time_s": 0.3}, r"t_s must be in \[0, catch_time_s"),
        ({"t_s": 0.3, "catch_time_s": 0.2}, r"t_s must be in \[0, catch_time_s"),
        ({"catch_time_s": np.inf}, "catch_time_s must be finite"),
        ({"t_s": 0.6595}, "no step of dt"),
        ({"warm": "plan"}, "warm must be a ReplanResult"),
    ],
)
def test_bad_input_is_rejected(plan, replanner, kwargs, match):
    args = {"x_hat": plan.x[0], "t_s": 0.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        replanner.replan(**args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_iterations": 0}, "max_iterations must be an integer >= 1"),
        ({"max_iterations": 2.5}, "max_iterations must be an integer >= 1"),
        ({"torque_limit_nm": -1.0}, "torque_limit_nm must be finite and > 0"),
        ({"torque_limit_nm": "max"}, "torque_limit_nm must be"),
        ({"params": "paper"}, "params must be a RobotParams"),
        ({"terminal_cost": "task"}, "terminal_cost must be one of paper, hand"),
    ],
)
def test_bad_construction_is_rejected(plan, kwargs, match):
    with pytest.raises(ValueError, match=match):
        SwingReplanner(plan, **kwargs)
    with pytest.raises(ValueError, match="plan must be a SwingPlan"):
        SwingReplanner(None)


def test_hand_terminal_cost_measures_the_hand_distance(plan):
    """Near q_T the "hand" terminal cost is kappa w_T |p_hand - p_bar|^2 / L^2 + eps w_T |dq|^2 (forward
    kinematics, to second order); turning q2 and q3 against each other (J's null space: the hand stays
    put) costs only the eps part."""
    dt = plan.t[1] - plan.t[0]
    cost = hand_terminal_cost(PAPER_ROBOT, plan, dt)
    w, L = plan.options.terminal_position_weight, PAPER_ROBOT.arm_length_m
    rng = np.random.default_rng(3)
    bar = hand_position(PAPER_ROBOT, plan.qT)
    for dq in [1e-3 * rng.standard_normal(3) for _ in range(5)] + [1e-3 * np.array([0.0, 1.0, -1.0])]:
        dx = np.r_[dq, np.zeros(3)]
        terminal = dx @ cost.Qf @ dx
        dp = hand_position(PAPER_ROBOT, plan.qT + dq) - bar
        expected = w * (HAND_TERMINAL_WEIGHT * dp @ dp / L**2 + JOINT_TERMINAL_FRACTION * dq @ dq)
        assert terminal == pytest.approx(expected, rel=1e-2)
    null = 1e-3 * np.array([0.0, 1.0, -1.0])
    assert np.linalg.norm(hand_position(PAPER_ROBOT, plan.qT + null) - bar) < 1e-12
    np.testing.assert_allclose(cost.Qf[3:, 3:], np.diag([plan.options.terminal_velocity_weight] * 3))


@pytest.mark.parametrize(("i0", "dv3"), [(150, 3.0), (200, -5.0)])
def test_hand_terminal_cost_catches_where_the_papers_misses(plan, i0, dv3):
    """From a pushed state (the swing arm's rate dv3 rad/s off at knot i0) with the 1.2 N m motors, the
    paper's Qf cannot bring all three angles to q_T and gives up hand distance for the body angle: its
    re-plan ends outside the capture radius. The hand cost ends within a tenth of it."""
    x = plan.x[i0] + np.r_[0, 0, 0, 0, 0, dv3]
    bar = hand_position(PAPER_ROBOT, plan.qT)
    gaps = {}
    for name in ("paper", "hand"):
        r = SwingReplanner(plan, max_iterations=50, torque_limit_nm=1.2, terminal_cost=name)
        res = r.replan(x, plan.t[i0], warm=plan)
        gaps[name] = float(np.linalg.norm(hand_position(PAPER_ROBOT, res.x[-1, :3]) - bar))
    radius = PAPER_ROBOT.capture_radius_m
    assert gaps["paper"] > radius and gaps["hand"] < 0.1 * radius, gaps
