"""Ricochetal brachiation: a leap beyond 2 L planned as one two-phase problem and caught in the Drake
ladder plant; the simulated flight is a real flight (COM on the parabola, no hold engaged)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brach_drake.hybrid import flight
from brach_drake.hybrid.ricochetal import RicochetalOptions, plan_ricochetal
from brach_drake.hybrid.simulate import simulate_hybrid
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, Ladder
from brach_drake.traverse.plant import hand_positions

REPO = Path(__file__).resolve().parent.parent
SPACING_M = 0.68  # beyond the arms' reach 2 L = 0.6196 m
# the torque box alone, in the planner and the simulated motors, from zero torques and one forward swing:
# under the GM6020's torque-speed line (on by default) the leaps plan from the pumping guess, over longer
# swings (tests/test_ricochetal_pumping.py)
FAST = RicochetalOptions(swing_steps=60, flight_steps=20, speed_limit=False, first_guess="zero",
                         swing_time_bounds_s=(0.2, 1.2))


@pytest.fixture(scope="module")
def leap():
    plan = plan_ricochetal(PAPER_ROBOT, SPACING_M, FAST)
    ladder = Ladder((FAST.previous_spacing_m, SPACING_M))
    return plan, ladder, simulate_hybrid(plan, ladder, 1, time_step_s=1e-3, hang_s=0.2,
                                         motor_speed_limit=False)


def test_plan_reaches_the_far_bar_within_the_motor_limit(leap):
    plan, _, _ = leap
    assert SPACING_M > 2 * PAPER_ROBOT.arm_length_m
    assert plan.catch_errors_m[0] < 1e-4
    assert plan.catch_speeds_mps[0] <= FAST.max_catch_speed_mps + 1e-6
    assert plan.max_abs_torque_nm <= PAPER_ROBOT.motor.continuous_torque_nm + 1e-12  # the default limit
    release, fly = plan.durations_s
    assert FAST.swing_time_bounds_s[0] <= release <= FAST.swing_time_bounds_s[1]
    assert fly >= FAST.flight_time_bounds_s[0]
    # the plan's flight conserves the angular momentum about the COM (RK4 of the free robot, 20 steps)
    H = [flight.angular_momentum(PAPER_ROBOT, x) for x in plan.phases[1].x]
    assert np.ptp(H) <= 1e-4 * np.abs(H).max()


def test_leap_is_caught_in_the_ladder_plant(leap):
    plan, ladder, sim = leap
    (catch,) = sim.catches
    assert catch.caught and catch.bar == 2 and catch.hand == 1
    assert catch.gap_m <= PAPER_ROBOT.capture_radius_m
    # after the catch the robot hangs from the far bar: the hand stays on its axis
    final = hand_positions(PAPER_ROBOT, sim.x[-1])[1]
    assert np.hypot(*(final - ladder.bar_positions[2])) < 1e-3
    assert sim.max_abs_torque_nm <= PAPER_ROBOT.motor.continuous_torque_nm + 1e-12


def test_simulated_flight_is_ballistic(leap):
    """Between release and catch no hand holds: Drake's plant moves the COM on g t^2 / 2 (to the discrete
    step's accuracy) and the released hand leaves its bar."""
    plan, ladder, sim = leap
    t_release, t_catch = plan.durations_s[0], plan.durations_s.sum()
    inside = (sim.t > t_release + 2e-3) & (sim.t < t_catch - 2e-3)
    t, x = sim.t[inside], sim.x[inside]
    com = np.array([flight.center_of_mass(PAPER_ROBOT, xi[:5]) for xi in x])
    # fit a parabola with the known curvature: the residual is discretization only
    A = np.column_stack([np.ones_like(t), t])
    for axis, accel in ((0, 0.0), (1, -GRAVITY_MPS2)):
        y = com[:, axis] - 0.5 * accel * t**2
        residual = y - A @ np.linalg.lstsq(A, y, rcond=None)[0]
        assert np.abs(residual).max() < 2e-4
    left = np.array([hand_positions(PAPER_ROBOT, xi)[0] for xi in x])
    assert np.hypot(*(left[len(left) // 2] - ladder.bar_positions[1])) > 2 * PAPER_ROBOT.capture_radius_m
    H = np.array([flight.angular_momentum(PAPER_ROBOT, xi) for xi in x])
    assert np.ptp(H) < 0.02 * np.abs(H).max()  # discrete SAP plant at 1 ms: conserved to ~1 %


@pytest.mark.parametrize("flag, value", [("--spacing", "-1"), ("--torque-limit", "nan"),
                                         ("--previous-spacing", "0.7")])
def test_script_rejects_bad_flags(capsys, flag, value):
    from brach_drake.scripts import ricochetal_args  # the command line of diagrams/ricochetal.py

    argv = ["--spacing", "0.7"] + ([flag, value] if flag != "--spacing" else [flag, value])
    with pytest.raises(SystemExit) as exit_info:
        ricochetal_args(argv)
    assert exit_info.value.code == 2
    assert f"argument {flag}" in capsys.readouterr().err


def test_gripper_schedule_opens_at_release_and_closes_before_the_catch(leap):
    from brach_drake.hybrid.simulate import GripperSchedule

    plan, _, _ = leap
    release, catch = plan.durations_s[0], plan.durations_s.sum()
    schedule = GripperSchedule(plan, closing_time_s=0.1)
    np.testing.assert_array_equal(schedule.command(0.0), [1, 0])
    np.testing.assert_array_equal(schedule.command(release - 1e-3), [1, 0])
    np.testing.assert_array_equal(schedule.command(release + 1e-3), [0, 0])
    np.testing.assert_array_equal(schedule.command(catch - 0.1 + 1e-3), [0, 1])
    np.testing.assert_array_equal(schedule.command(catch + 5.0), [0, 1])


def test_default_torque_limit_is_the_robots_motor():
    """Without a limit the problem's torque box and the tracker's clip are the robot's continuous torque: a
    robot with a weaker motor gets the weaker box; an explicit limit wins."""
    from brach_drake.hybrid.ricochetal import ricochetal_problem
    from brach_drake.hybrid.simulate import TrackingGains
    from brach_drake.params import MotorParams

    weak = PAPER_ROBOT.replace(motor=MotorParams(continuous_torque_nm=0.7, stall_torque_nm=0.9))
    for phase in ricochetal_problem(weak, 0.7, FAST).models():
        np.testing.assert_array_equal([phase.input_lower, phase.input_upper], [[-0.7, -0.7], [0.7, 0.7]])
    explicit = ricochetal_problem(weak, 0.7, RicochetalOptions(torque_limit_nm=0.5)).models()[0]
    assert explicit.input_upper.tolist() == [0.5, 0.5]
    assert TrackingGains().torque_limit_nm is None
    with pytest.raises(ValueError, match="torque_limit_nm"):
        TrackingGains(torque_limit_nm=-1.0)
