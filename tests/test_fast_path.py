"""The simulator's fast path equals its reference: the compiled law rollout of the catch prediction
(:func:`~brach_drake.control.catch.law_approach`) against :func:`~brach_drake.control.catch.predict_approach`
stepping the Python law (:meth:`~brach_drake.control.tvlqr.GainSchedule.torque`)."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.control.catch import law_approach, predict_approach
from brach_drake.control.tvlqr import GainSchedule
from brach_drake.disturbance import perturbed_robot
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def schedule():
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    return plan, GainSchedule.of(plan)


def _reference(params, bar, schedule, x_hat, t_s, limit_nm, horizon_s):
    tau, d, _ = predict_approach(
        params, bar, x_hat, lambda tau, x: schedule.torque(t_s + tau, x, limit_nm), horizon_s, step_s=2e-3
    )
    return t_s + tau, d


@pytest.mark.parametrize("limit_nm", [1.2, 0.2])  # 0.2 N m: the law saturates
def test_compiled_law_approach_equals_the_python_law(schedule, rng, limit_nm):
    plan, sched = schedule
    params = perturbed_robot(PAPER_ROBOT, 3, 0.1)  # a controller model other than the plan's
    T = plan.duration_s
    for t_s in (0.3 * T, T - 0.1, T - 0.01, T + 0.05):  # mid-swing, near the end, past the last knot
        x_hat = sched.reference(t_s)[0] + rng.normal(0.0, [0.02] * 3 + [0.2] * 3)
        got = law_approach(params, plan.target_bar, sched, x_hat, t_s, limit_nm, (t_s, 0.0), 0.25)
        want = _reference(params, plan.target_bar, sched, x_hat, t_s, limit_nm, 0.25)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_the_comparison_can_fail(schedule, rng):
    """A different law (another torque limit) moves the predicted approach: the comparison above sees it."""
    plan, sched = schedule
    t_s = plan.duration_s - 0.1
    x_hat = sched.reference(t_s)[0] + rng.normal(0.0, [0.02] * 3 + [0.2] * 3)
    got = law_approach(PAPER_ROBOT, plan.target_bar, sched, x_hat, t_s, 1.2, (t_s, 0.0), 0.25)
    other = _reference(PAPER_ROBOT, plan.target_bar, sched, x_hat, t_s, 0.6, 0.25)
    assert np.max(np.abs(np.subtract(got, other))) > 1e-6


def test_far_approach_reports_the_plan(schedule):
    plan, sched = schedule
    planned = (plan.duration_s, 0.001)
    assert law_approach(PAPER_ROBOT, plan.target_bar, sched, plan.x[0], 0.0, 1.2, planned, 0.25) == planned
