"""The robustness campaign's ``mcu`` controller: the host-built firmware (onboard EKF + MPC) in the loop with
the campaign's perturbed plant and push (``brach_drake.campaign.robustness``)."""

import numpy as np

from brach_drake.campaign import robustness
from brach_drake.hardware.in_the_loop import gripper_catch
from brach_drake.kinematics import hand_position
from brach_drake.layout import SWING_STATE
from brach_drake.params import PAPER_ROBOT

SEED = 0
TASK = {"seed": SEED, "spacing_m": 0.4, "delay_s": 1e-3, "force_n": [2.0, 6.0], "push_body": "arm_right"}


def _hand(run, params):
    return hand_position(params, SWING_STATE.read(run["x"], "q").T).T


def test_mcu_catches_a_pushed_mismatched_swing_and_the_plant_gets_both():
    plan = robustness.campaign_plan(TASK["spacing_m"])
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


def test_gripper_catch_judges_the_gap_when_the_closing_ends():
    """On the plan's own swing (the hand reaches the bar at T, 0.8 m away at 0): a close commanded one closing
    time before T catches at the plan's final gap; one commanded earlier closes far from the bar; none, or a
    run that ends before the jaws have closed, is a miss."""
    plan = robustness.campaign_plan(TASK["spacing_m"])
    closing_s = 0.1
    t = np.arange(0.0, plan.duration_s + 0.05, 1e-3)
    x = np.array([np.interp(np.minimum(t, plan.duration_s), plan.t, c) for c in plan.x.T]).T
    final_gap = np.linalg.norm(hand_position(PAPER_ROBOT, plan.x[-1, :3]) - plan.target_bar)

    def judged(t_close):
        grip = (t >= t_close).astype(float) if t_close is not None else np.zeros_like(t)
        return gripper_catch(PAPER_ROBOT, plan.target_bar, {"t": t, "x": x, "gripper_close": grip}, closing_s)

    on_time = judged(plan.duration_s - closing_s)
    assert on_time["caught"] and on_time["final_distance_m"] < 1e-3
    assert abs(on_time["final_distance_m"] - final_gap) < 1e-3
    early = judged(plan.duration_s - 0.3)
    assert not early["caught"] and early["final_distance_m"] > PAPER_ROBOT.capture_radius_m
    never, late = judged(None), judged(plan.duration_s)
    assert not never["caught"] and never["close_command_s"] == -1.0
    assert not late["caught"]  # the run ends 50 ms after the command, before the 100 ms closing does
    assert never["final_distance_m"] == late["final_distance_m"] < 1e-3  # both report the nearest approach


def test_the_firmware_retries_a_missed_catch_and_catches():
    """Seed 50 of the campaign (a 5.9 N push on the hand at 0.34 s of the 0.62 s swing): the first closing
    ends 28 mm from the bar, outside the 20 mm capture radius. The firmware sees it (its estimate puts the
    hand outside the radius when the jaws close), reports CATCH_MISSED, opens the gripper, swings back with
    the arms held, predicts the hand's return to the bar and re-plans to it (RETRY_STARTED, a catch time
    more than one T later), and its second closing has the bar (the plant's true gap within the radius)."""
    from brach_drake.hardware.protocol import EventCode

    task = dict(TASK, seed=50)
    plan = robustness.campaign_plan(task["spacing_m"])
    plant = robustness.perturbed_plant(50, 0.1)
    run, catch = robustness.mcu_swing(task, plant, robustness.swing_pushes(task, plan.duration_s))
    radius, T = PAPER_ROBOT.capture_radius_m, plan.duration_s
    print(f"seed 50: closings at {catch['close_commands_s']} s, true gaps {catch['gaps_m']} m; "
          f"events {run['events']}")
    assert not catch["caught_first_attempt"] and catch["gaps_m"][0] > radius
    missed = [e for e in run["events"] if e[1] == EventCode.CATCH_MISSED]
    retry = [e for e in run["events"] if e[1] == EventCode.RETRY_STARTED]
    assert len(missed) == 1 and len(retry) == 1 and missed[0][0] <= retry[0][0]
    assert retry[0][2] > missed[0][0] + T  # the retry's catch: the hand's return, after the swing back
    assert catch["caught"] and catch["attempts"] == 2 and len(catch["gaps_m"]) == 2
    assert catch["gaps_m"][1] <= radius and catch["close_commands_s"][1] > retry[0][0]
    assert run["mode"] == "HOLD" and run["faults"] == []


def test_the_arm_build_in_qemu_catches_the_campaign_swing_as_the_host_build_does():
    """``--board pil``: the same seed's campaign swing with the ARM build on the emulated Cortex-M4F (float32
    on the FPU) ends where the host build's does, to a fraction of the capture radius."""
    args = robustness.campaign_args(
        ["--controllers", "mcu", "--board", "pil", "--seeds", "2:3", "--workers", "1"]
    )
    (task,) = robustness.campaign_tasks(args)
    assert task["board"] == "pil"
    pil = robustness.run_one(task)
    sil = robustness.run_one({k: v for k, v in task.items() if k != "board"})
    assert pil["caught"] and sil["caught"]
    assert abs(pil["final_distance_m"] - sil["final_distance_m"]) < 0.5e-3
    assert abs(pil["close_command_s"] - sil["close_command_s"]) <= 2e-3  # the same close, to 2 ticks
