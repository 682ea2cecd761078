"""The robustness campaign's ``mcu`` controller: the host-built firmware (onboard EKF + MPC) in the loop with
the campaign's perturbed plant and push (``benchmarks/robustness.py``)."""

import numpy as np

from benchmarks import robustness
from brach_drake.kinematics import hand_position
from brach_drake.layout import SWING_STATE
from brach_drake.params import PAPER_ROBOT

SEED = 0
TASK = {"seed": SEED, "spacing_m": 0.4, "delay_s": 1e-3, "force_n": [2.0, 6.0], "push_body": "arm_right"}


def _hand(run, params):
    return hand_position(params, SWING_STATE.read(run["x"], "q").T).T


def test_mcu_catches_a_pushed_mismatched_swing_and_the_plant_gets_both():
    plan = robustness._plan(TASK["spacing_m"])
    pushes = robustness.swing_pushes(TASK, plan.duration_s)
    plant = robustness.perturbed_plant(SEED, 0.1)
    assert plant != PAPER_ROBOT
    pushed, catch = robustness.mcu_swing(TASK, plant, pushes)
    nominal, nominal_catch = robustness.mcu_swing(TASK, PAPER_ROBOT, ())
    assert catch["caught"] and nominal_catch["caught"]
    assert catch["final_distance_m"] <= PAPER_ROBOT.capture_radius_m
    # The firmware closed the gripper by itself, in the swing's second half.
    assert 0.5 * plan.duration_s <= catch["close_command_s"] <= plan.duration_s
    np.testing.assert_allclose(pushed["t"], nominal["t"])
    diff = np.linalg.norm(_hand(pushed, plant) - _hand(nominal, PAPER_ROBOT), axis=1)
    t, push = pushed["t"], pushes[0]
    before = diff[t < push.start_s].max()
    during = diff[(t >= push.start_s) & (t < push.end_s)].max()
    # Before the push only the mass/inertia error separates the runs (the lockstep runs of one plant are
    # identical): it shows, but stays under 1 mm; the push (2-6 N for 50-100 ms on the hand) moves the hand
    # by more than 5 mm within its window, so it reached the plant at its start time counted from the release.
    assert 1e-4 < before < 1e-3
    assert during > 5e-3
