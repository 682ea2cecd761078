"""Continuous brachiation: three swings planned as one problem through the impact reset maps, caught in
the Drake ladder plant without stopping."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem, plan_continuous
from brach_drake.hybrid.simulate import simulate_hybrid
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse.plant import hand_positions

REPO = Path(__file__).resolve().parent.parent
LADDER = Ladder((0.3, 0.3, 0.3, 0.3))  # five bars, three swings
FAST = ContinuousOptions(swing_steps=50)
STEP_S = 1e-3


@pytest.fixture(scope="module")
def run():
    plan = plan_continuous(PAPER_ROBOT, LADDER, FAST)
    return plan, simulate_hybrid(plan, LADDER, 1, time_step_s=STEP_S, hang_s=0.1)


def test_plan_reaches_every_bar_and_alternates_hands(run):
    plan, _ = run
    assert len(plan.phases) == 3
    assert np.all(plan.catch_errors_m < 1e-4)
    assert np.all(plan.catch_speeds_mps <= FAST.max_catch_speed_mps + 1e-6)
    assert [p.base_hand for p in plan.phases] == [0, 1, 0]
    lo, hi = FAST.swing_time_bounds_s
    assert np.all((plan.durations_s >= lo) & (plan.durations_s <= hi))
    # each swing after the first starts moving: the momentum is carried over, not stopped
    for p in plan.phases[1:]:
        assert np.abs(p.x[0, 7:]).max() > 0.5


def test_three_swings_caught_in_the_ladder_plant_without_stopping(run):
    plan, sim = run
    assert [c.caught for c in sim.catches] == [True, True, True]
    assert [c.bar for c in sim.catches] == [2, 3, 4]
    assert [c.hand for c in sim.catches] == [1, 0, 1]
    for c in sim.catches:
        assert c.gap_m <= PAPER_ROBOT.capture_radius_m
    # between the first release and the last catch the robot never comes to rest
    moving = sim.t < sim.catches[-1].time_s
    speed = np.abs(sim.x[moving, 7:10]).max(axis=1)
    assert speed[sim.t[moving] > 0.05].min() > 0.1
    # the trailing hand lets go at the catch: 0.1 s later it has left its bar
    for c in sim.catches[:-1]:
        i = np.searchsorted(sim.t, c.time_s + 0.1)
        trailing = hand_positions(PAPER_ROBOT, sim.x[i])[1 - c.hand]
        assert np.hypot(*(trailing - LADDER.bar_positions[c.bar - 1])) > PAPER_ROBOT.capture_radius_m


def test_bad_ladders_are_rejected():
    with pytest.raises(ValueError, match="reach"):
        continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.7, 0.3)), FAST)
    with pytest.raises(ValueError, match="at least 3 bars"):
        continuous_problem(PAPER_ROBOT, Ladder((0.3,)), FAST)
    with pytest.raises(ValueError, match=r"solver_tolerance = 0.0: must be in \(0, 1\)"):
        ContinuousOptions(solver_tolerance=0.0)


@pytest.mark.parametrize("args, flag", [(["--spacings", "0.3,0.7"], "--spacings"),
                                        (["--time-step", "0"], "--time-step"),
                                        (["--max-iterations", "0"], "--max-iterations")])
def test_script_rejects_bad_flags(capsys, args, flag):
    from brach_drake.scripts import continuous_args  # the command line of diagrams/continuous.py

    with pytest.raises(SystemExit) as exit_info:
        continuous_args(args)
    assert exit_info.value.code == 2
    assert f"argument {flag}" in capsys.readouterr().err


def test_gripper_schedule_swaps_the_hands_at_each_catch(run):
    from brach_drake.hybrid.simulate import GripperSchedule

    plan, _ = run
    t_catch = np.cumsum(plan.durations_s)
    schedule = GripperSchedule(plan, closing_time_s=0.1)
    np.testing.assert_array_equal(schedule.command(0.0), [1, 0])
    np.testing.assert_array_equal(schedule.command(t_catch[0] - 0.05), [1, 1])  # right closing
    np.testing.assert_array_equal(schedule.command(t_catch[0] + 1e-3), [0, 1])  # left let go
    np.testing.assert_array_equal(schedule.command(t_catch[1] + 1e-3), [1, 0])
    np.testing.assert_array_equal(schedule.command(t_catch[2] + 1.0), [1, 1])  # both hold at the end
