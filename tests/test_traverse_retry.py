"""Retries inside the traverse: a pushed swing that misses is tried again with the MPC, the holding hand
never lets go meanwhile, and max_attempts is respected."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from brach_drake.disturbance import Push
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import (
    GripperMode,
    Phase,
    SequencerParams,
    TraverseOptions,
    TraverseSimulator,
    plan_ladder,
)
from brach_drake.traverse.diagram import build_traverse_diagram
from brach_drake.traverse.sequencer import sequencer_state_layout

TWO_SWINGS = Ladder((0.4, 0.4, 0.4))
# A 1 N s sideways push in mid swing 0 (from 0.35 s): the MPC cannot bring the hand back by the first catch
# time, but it can one period later.
MISSING_PUSH = ((Push(0.35, 0.1, (10.0, 0.0, 0.0)),), ())


@pytest.fixture(scope="module")
def plans():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(PAPER_ROBOT, TWO_SWINGS, torque_limit_nm=PAPER_ROBOT.motor.continuous_torque_nm)


def _run(plans, **options):
    return TraverseSimulator(PAPER_ROBOT, TWO_SWINGS, plans, TraverseOptions(**options)).run()


def _check_holding_hand_held_swing_0(result):
    """The left hand holds bar 1 from swing 0's release until swing 1's release, and never opens."""
    s0 = result.swings[0]
    t_end = result.swings[1].t_release_s if len(result.swings) > 1 else result.t[-1]
    during = (result.t >= s0.t_release_s) & (result.t <= t_end)
    modes, bars = result.gripper_modes()[during, 0], result.gripper_field("bar")[during, 0]
    assert during.sum() > 500
    assert np.all(modes == GripperMode.CLOSED) and np.all(bars == 1)


def test_a_swing_that_closes_on_nothing_is_retried_and_the_traverse_goes_on(plans):
    # close_margin so large that no miss is reported early: the gripper closes on nothing (MISSED) first
    r = _run(plans, controller="mpc", pushes=MISSING_PUSH, sequencer=SequencerParams(close_margin=1e3))
    assert r.phase_final == Phase.DONE and r.all_caught and r.max_attempts == 3, r.to_dict()
    s0, s1 = r.swings
    assert (s0.attempts, s0.early_misses, s0.caught_on_attempt) == (2, 0, 2)
    assert (s1.attempts, s1.caught_on_attempt) == (1, 1)
    # the swing hand (right) closed on nothing, reopened, then caught bar 2 about a period later
    right = r.gripper_modes()[:, 1]
    in_swing_0 = (r.t > s0.t_release_s) & (r.t <= s0.t_catch_s)
    missed = np.flatnonzero(in_swing_0 & (right == GripperMode.MISSED))
    assert missed.size and np.any(right[missed[-1] + 1 :][: 50] == GripperMode.OPEN)
    assert s0.t_catch_s - s0.t_release_s > 1.5 * plans[0].duration_s
    assert s0.hand_error_m < PAPER_ROBOT.capture_radius_m
    attempt = sequencer_state_layout(2).read(r.sequencer, "attempt")
    assert set(np.unique(attempt[in_swing_0])) == {1.0, 2.0}  # the controller's attempt signal counted up
    _check_holding_hand_held_swing_0(r)


def test_a_predicted_miss_is_reported_without_closing_and_retried(plans):
    r = _run(plans, controller="mpc", pushes=MISSING_PUSH)
    assert r.phase_final == Phase.DONE and r.all_caught, r.to_dict()
    s0 = r.swings[0]
    assert (s0.attempts, s0.early_misses, s0.caught_on_attempt) == (2, 1, 2)
    right = r.gripper_modes()[:, 1]
    in_swing_0 = (r.t > s0.t_release_s) & (r.t <= s0.t_catch_s)
    assert not np.any(right[in_swing_0] == GripperMode.MISSED)  # never closed on nothing
    # it closed once only, for the catch
    closing = np.flatnonzero(in_swing_0 & (right == GripperMode.CLOSING))
    assert closing.size and np.all(np.diff(closing) == 1)
    _check_holding_hand_held_swing_0(r)


@pytest.mark.parametrize("controller, max_attempts", [("mpc", 1), ("pid", 3)])
def test_without_retries_a_miss_ends_the_traverse(plans, controller, max_attempts):
    """max_attempts=1, or a controller without an attempt input (PID: retries are the MPC's), fails at the
    first miss, as before retries existed; the holding hand keeps holding."""
    sequencer = SequencerParams(max_attempts=max_attempts)
    r = _run(plans, controller=controller, pushes=MISSING_PUSH, sequencer=sequencer)
    assert r.phase_final == Phase.FAILED and r.max_attempts == 1 and len(r.swings) == 1
    (s0,) = r.swings
    assert not s0.caught and s0.attempts == 1 and s0.caught_on_attempt is None
    assert s0.hand_error_m > PAPER_ROBOT.capture_radius_m
    _check_holding_hand_held_swing_0(r)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("max_attempts", 0, r"max_attempts = 0: must be an integer in \[1, 10\]"),
        ("max_attempts", 11, r"max_attempts = 11"),
        ("max_attempts", 2.0, r"max_attempts = 2.0"),
        ("max_attempts", True, r"max_attempts = True"),
        ("close_margin", 0.0, r"close_margin = 0.0: must be a finite number > 0 \(capture radii\)"),
        ("close_margin", math.nan, r"close_margin = nan"),
        ("retry_timeout_s", -1.0, r"retry_timeout_s = -1.0: must be a finite number > 0 \(s\)"),
    ],
)
def test_bad_sequencer_params_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        SequencerParams(**{field: value})


def test_the_controller_uses_its_own_nominal_model(plans):
    heavy = PAPER_ROBOT.replace(body_mass_kg=1.1 * PAPER_ROBOT.body_mass_kg)
    _, parts = build_traverse_diagram(
        PAPER_ROBOT, TWO_SWINGS, plans, TraverseOptions(controller="mpc", controller_params=heavy)
    )
    mpc = parts.controller.systems["mpc"]
    assert all(r.params == heavy for r in mpc.replanners)
    plant = parts.ladder_plant.plant
    body = plant.GetBodyByName("body")
    assert body.default_mass() == pytest.approx(PAPER_ROBOT.body_mass_kg)  # the plant keeps the true robot
    with pytest.raises(ValueError, match="controller_params = 3: must be RobotParams or None"):
        TraverseOptions(controller_params=3)
