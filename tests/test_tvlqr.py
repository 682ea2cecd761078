"""TvlqrTracker: the tracking law, both gain sources, and build-time errors."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from brach_drake.control import tvlqr
from brach_drake.control.robust_swing import RobustSwingOptions, simulate_robust_swing
from brach_drake.control.tvlqr import (
    DEFAULT_TRACKING_WEIGHTS,
    GainSchedule,
    TrackingWeights,
    TvlqrTracker,
    lqr_gain_schedule,
)
from brach_drake.control.wiring import SwingControllerOptions
from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import EulerSwingDynamics, plan_swing


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)


def test_law_is_the_plan_on_the_plan_and_linear_off_it(plan, rng):
    s = GainSchedule.of(plan)
    for i in (0, 57, 299):
        assert np.allclose(s.torque(plan.t[i], plan.x[i], 10.0), plan.u[i])
        dx = 1e-3 * rng.standard_normal(6)
        assert np.allclose(s.torque(plan.t[i], plan.x[i] + dx, 10.0), plan.u[i] + plan.K[i] @ dx)
    # between knots the reference state is the linear interpolation, the torque the knot's (held)
    tm = 0.5 * (plan.t[10] + plan.t[11])
    x_mid = 0.5 * (plan.x[10] + plan.x[11])
    assert np.allclose(s.torque(tm, x_mid, 10.0), plan.u[10])
    # saturation
    assert np.all(np.abs(s.torque(plan.t[5], plan.x[5] + 10.0, 1.2)) <= 1.2)


def test_lqr_gains_match_a_discrete_riccati_recursion(plan):
    """Second method: the backward Riccati recursion of the linearization along the plan (held per knot
    interval, 10 Euler substeps per interval, running weights times the substep) converges to the
    gains of Drake's continuous FHLQR."""
    s = lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS, PAPER_ROBOT)  # the memo the tracker below reuses
    w = DEFAULT_TRACKING_WEIGHTS
    m = 10
    h = (plan.t[1] - plan.t[0]) / m
    A, B = EulerSwingDynamics(PAPER_ROBOT, h).linearize(plan.x[:-1], plan.u)
    S = w.Qf
    K = np.empty_like(s.K)
    for i in reversed(range(len(plan.u))):
        for j in range(m):
            Ki = -np.linalg.solve(w.R * h + B[i].T @ S @ B[i], B[i].T @ S @ A[i])
            S = w.Q * h + A[i].T @ S @ (A[i] + B[i] @ Ki)
            if j == m // 2 - 1:  # the interval's midpoint, where the tracker samples Drake's K(t)
                K[i] = Ki
    for i in (0, 150, 280):
        assert np.abs(s.K[i] - K[i]).max() < 0.05 * np.abs(K[i]).max()


def test_lqr_gains_on_disk_are_the_solved_ones_to_the_bit(plan, tmp_path, monkeypatch):
    """The disk layer of lqr_gain_schedule: a solve is written once and read back bit for bit; other weights
    are another entry; a damaged entry is solved again."""
    solved = lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS, PAPER_ROBOT)
    monkeypatch.setenv("BRACH_DRAKE_CACHE_DIR", str(tmp_path))
    calls = []
    monkeypatch.setattr(tvlqr, "solve_lqr_gain_schedule", lambda *args: calls.append(args) or solved)
    uncached = tvlqr.lqr_gain_schedule.__wrapped__  # below the in-process memo
    first = uncached(plan, DEFAULT_TRACKING_WEIGHTS, PAPER_ROBOT)
    second = uncached(plan, DEFAULT_TRACKING_WEIGHTS, None)  # None: the plan's robot, the same entry
    (entry,) = tmp_path.glob("lqr_gains_*.npz")
    assert len(calls) == 1
    for got in (first, second):
        assert np.array_equal(got.K, solved.K) and np.array_equal(got.u, solved.u)
        assert np.array_equal(got.t, plan.t) and np.array_equal(got.x, plan.x)
    uncached(plan, TrackingWeights(Q=2.0 * DEFAULT_TRACKING_WEIGHTS.Q), PAPER_ROBOT)
    assert len(calls) == 2 and len(list(tmp_path.glob("lqr_gains_*.npz"))) == 2
    entry.write_bytes(b"not an npz")
    assert np.array_equal(uncached(plan, DEFAULT_TRACKING_WEIGHTS, PAPER_ROBOT).K, solved.K)
    assert len(calls) == 3


@pytest.mark.parametrize("gains", ["lqr", "ilqr"])
def test_exact_model_no_disturbance_reproduces_the_plan(plan, gains):
    """True state and model, no push: the hand passes within 2 mm of the bar (as the plan's does) and the
    gripper, closing at 1 kHz ticks while the hand moves at ~1.5 m/s, ends within 2.5 mm of it."""
    r = simulate_robust_swing(
        PAPER_ROBOT, plan, (), RobustSwingOptions(
            controller="tvlqr", controller_options=SwingControllerOptions(tvlqr_gains=gains), oracle=True
        )
    )
    assert r.caught_first_attempt
    d = np.linalg.norm(hand_position(PAPER_ROBOT, r.x[:, :3].T).T - plan.target_bar, axis=1)
    assert d.min() < 2e-3
    assert r.final_distance_m < 2.5e-3


def test_wrong_arguments_fail_at_build_time(plan):
    with pytest.raises(ValueError, match="gains"):
        TvlqrTracker([plan], gains="paper")
    with pytest.raises(ValueError, match="rate_hz"):
        TvlqrTracker([plan], gains="ilqr", rate_hz=0.0)
    with pytest.raises(ValueError, match="torque_limit_nm"):
        TvlqrTracker([plan], gains="ilqr", torque_limit_nm=-1.0)
    with pytest.raises(ValueError, match="plans"):
        TvlqrTracker([])
    with pytest.raises(ValueError, match=r"prediction_period_s = 0.0: must be a finite number > 0 \(s\)"):
        TvlqrTracker([plan], gains="ilqr", prediction_period_s=0.0)
    with pytest.raises(ValueError, match="prediction_horizon_s = nan"):
        TvlqrTracker([plan], gains="ilqr", prediction_horizon_s=float("nan"))
    with pytest.raises(ValueError, match="positive definite"):
        TrackingWeights(R=[1.0, 0.0])
    with pytest.raises(ValueError, match="6x6"):
        TrackingWeights(Q=np.eye(5))
    with pytest.raises(ValueError, match="controller"):
        RobustSwingOptions(controller="lqg")


def test_ports_and_zero_torque_without_a_swing(plan):
    for index, expected in ((-1.0, np.zeros(2)), (0.0, np.clip(plan.u[0], -1.2, 1.2))):
        tracker = TvlqrTracker([plan], gains="ilqr")
        sim = Simulator(tracker)
        ctx = sim.get_mutable_context()
        tracker.GetInputPort("x_hat").FixValue(ctx, plan.x[0])
        tracker.GetInputPort("swing_clock").FixValue(ctx, [index, 0.0])
        sim.AdvanceTo(1e-4)  # the sample at t = 0
        assert np.allclose(tracker.GetOutputPort("u").Eval(ctx), expected)


def test_predicted_approach_on_the_plan_is_the_plans(plan):
    """From the plan's own state near the bar, the law's predicted approach is the plan's: time within 2 ms,
    distance within 2 mm (the prediction's 2 ms Euler steps against the plan's grid: 1.0 ms and 1.1 mm
    measured); while the plan's approach is more than the prediction horizon ahead, the output is the
    plan's approach itself."""
    from brach_drake.control.tvlqr import plan_approach

    t_plan, d_plan = plan_approach(plan)
    for t, expect_plan in ((0.1, True), (0.4, False)):
        tracker = TvlqrTracker([plan], gains="ilqr")
        sim = Simulator(tracker)
        ctx = sim.get_mutable_context()
        x = plan.x[int(np.argmin(np.abs(plan.t - t)))]
        tracker.GetInputPort("x_hat").FixValue(ctx, x)
        tracker.GetInputPort("swing_clock").FixValue(ctx, [0.0, t])
        sim.AdvanceTo(1e-4)
        t_pred = tracker.GetOutputPort("predicted_catch_time_s").Eval(ctx)[0]
        d_pred = tracker.GetOutputPort("predicted_catch_gap_m").Eval(ctx)[0]
        if expect_plan:
            assert (t_pred, d_pred) == (t_plan, d_plan)
        else:
            assert abs(t_pred - t_plan) < 2e-3 and abs(d_pred - d_plan) < 2e-3
