"""Time-adaptive catch and retry: the close command lands at the predicted nearest approach, a missed swing
is retried on the holding hand, the MPC catches a swing the PID misses."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.campaign import robustness
from brach_drake.control.catch import CatchParams, predict_approach
from brach_drake.control.chain import TRUE_STATE
from brach_drake.control.robust_swing import RobustSwingOptions, simulate_robust_swing
from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)


def test_closing_ends_at_the_predicted_and_the_true_nearest_approach(plan):
    r = simulate_robust_swing(
        PAPER_ROBOT, plan, (), RobustSwingOptions(controller="pid", oracle=True, max_duration_s=1.0)
    )
    assert r.caught_first_attempt and len(r.close_times_s) == 1
    closing_end = r.close_times_s[0] + 0.1 + 1e-3  # the gripper starts one tick after the command
    assert abs(closing_end - r.predicted_approach_s) <= 1e-3
    # the true hand path (logged until the catch) is nearest the bar within 1.5 ms of the closing's end
    d = np.linalg.norm(hand_position(PAPER_ROBOT, r.x[:, :3].T).T - plan.target_bar, axis=1)
    assert abs(r.t[int(np.argmin(d))] - closing_end) <= 1.5e-3
    assert np.all(r.hold == 1.0)  # the holding gripper stays closed throughout


def test_tvlqr_closes_at_its_own_predicted_approach_not_the_plans(plan):
    """A sideways push delays the TVLQR's arrival by ~28 ms. The tracker predicts the approach under its own
    law, so closing ends there (within 1.5 ms of the true path's minimum, a parabola through its last
    samples); at the plan's arrival time the hand was still ~30 mm off: closing then would have missed."""
    from brach_drake.control.tvlqr import plan_approach
    from brach_drake.disturbance import Push

    push = (Push(0.3, 0.08, (-3.0, 0.0, 0.0), "arm_right", "hand_right"),)
    options = RobustSwingOptions(controller="tvlqr", sensing=TRUE_STATE, max_duration_s=1.0)
    r = simulate_robust_swing(PAPER_ROBOT, plan, push, options)
    assert r.caught_first_attempt and len(r.close_times_s) == 1
    closing_end = r.close_times_s[0] + 0.1 + 1e-3
    assert abs(closing_end - r.predicted_approach_s) <= 1e-3
    d = np.linalg.norm(hand_position(PAPER_ROBOT, r.x[:, :3].T).T - plan.target_bar, axis=1)
    c = np.polyfit(r.t[-10:], d[-10:], 2)  # the log ends at the catch
    assert c[0] > 0 and abs(-c[1] / (2 * c[0]) - closing_end) <= 1.5e-3
    t_plan = plan_approach(plan)[0]
    assert closing_end - t_plan > 0.02
    assert d[int(np.argmin(np.abs(r.t - t_plan)))] > PAPER_ROBOT.capture_radius_m


def test_held_torque_prediction_finds_the_passive_swing_minimum():
    """Independent check of predict_approach: zero torque from rest at q0 of a 0.4 m swing; the hand's
    nearest approach to its own lowest point is at T_freefall (where it passes through it)."""
    from brach_drake.kinematics import swing_configurations
    from brach_drake.model import free_fall_time

    q0, _ = swing_configurations(PAPER_ROBOT, 0.4)
    T_ff = free_fall_time(PAPER_ROBOT, 0.4)
    from brach_drake.model import SwingModel, simulate_passive_swing

    swing = simulate_passive_swing(SwingModel(PAPER_ROBOT), q0, T_ff, 1e-3)
    low = swing.hand[-1]
    tau, d, interior = predict_approach(
        PAPER_ROBOT, low, np.concatenate([q0, np.zeros(3)]), [0.0, 0.0], T_ff + 0.05, 1e-4
    )
    assert interior and abs(tau - T_ff) < 2e-3 and d < 2e-3


def test_wrong_catch_parameters_fail_at_build_time():
    with pytest.raises(ValueError, match="max_attempts"):
        CatchParams(max_attempts=0)
    with pytest.raises(ValueError, match="prediction_horizon_s"):
        CatchParams(prediction_horizon_s=0.05)
    with pytest.raises(ValueError, match="closing_time_s"):
        CatchParams(closing_time_s=float("inf"))


def _seeded_swing(seed: int, controller: str, plan):
    """The robustness campaign's seeded plant and push (brach_drake.campaign.robustness)."""
    task = {"seed": seed, "force_n": [2.0, 6.0], "push_body": "arm_right"}
    plant = robustness.perturbed_plant(seed, 0.1)
    r = simulate_robust_swing(
        plant, plan, robustness.swing_pushes(task, plan.duration_s), RobustSwingOptions(controller=controller)
    )
    return r


def test_a_seed_the_pid_misses_the_mpc_catches_with_a_margin(plan):
    """Campaign seed 29 (3.1 N push, +-10 % mass/inertia, 8192-count encoders, 1 ms delay, MCU estimate)."""
    pid = _seeded_swing(29, "pid", plan)
    mpc = _seeded_swing(29, "mpc", plan)
    assert not pid.caught and pid.final_distance_m > PAPER_ROBOT.capture_radius_m
    assert mpc.caught_first_attempt and mpc.final_distance_m < 0.25 * PAPER_ROBOT.capture_radius_m


def test_a_missed_swing_is_retried_and_caught_on_the_holding_hand(plan):
    """Campaign seed 49 (4.5 N): the MPC's first approach is reported missed; it swings back and catches the
    bar on a later attempt, and the holding gripper's command never drops meanwhile."""
    r = _seeded_swing(49, "mpc", plan)
    assert r.misses >= 1 and not r.caught_first_attempt
    assert r.caught and 2 <= r.attempts <= 3
    assert r.gaps_m[-1] <= PAPER_ROBOT.capture_radius_m
    assert np.all(r.hold == 1.0)
    assert r.t[-1] > plan.duration_s + 0.3  # the retry took (most of) another swing


def test_the_robot_file_is_the_controllers_model(plan, tmp_path):
    """``--robot FILE``: a file holding the paper's robot gives the default campaign's record; a heavier
    robot's file is what the swing is planned on (the controllers' model) and, without ``--plant``, the
    plant's nominal robot."""
    from brach_drake.campaign.robots import controller_robot, plant_robot
    from brach_drake.identify import save_robot

    flags = ["--controllers", "pid", "--seeds", "29:30"]
    (default,) = robustness.campaign_tasks(robustness.campaign_args(flags))
    paper = save_robot(tmp_path / "paper.json", PAPER_ROBOT)
    (from_file,) = robustness.campaign_tasks(robustness.campaign_args([*flags, "--robot", str(paper)]))
    assert "robot" not in default and from_file["robot"] == PAPER_ROBOT.to_dict()
    a, b = ({k: v for k, v in robustness.run_one(t).items() if k != "wall_time_s"}
            for t in (default, from_file))
    assert a == b
    assert not a["caught"]  # seed 29: the PID's miss (test_a_seed_the_pid_misses_...)

    heavy = PAPER_ROBOT.replace(body_mass_kg=1.2 * PAPER_ROBOT.body_mass_kg)
    path = save_robot(tmp_path / "heavy.json", heavy)
    (task,) = robustness.campaign_tasks(robustness.campaign_args([*flags, "--robot", str(path)]))
    assert controller_robot(task) == heavy == plant_robot(task)
    heavy_plan = robustness.campaign_plan(task["spacing_m"], controller_robot(task))
    assert heavy_plan.params == heavy and not np.allclose(heavy_plan.u, plan.u)
