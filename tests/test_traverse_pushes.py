"""Pushes in a traverse: timed from each swing's release, on the swing hand, and they change the outcome."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pydrake.all import DiagramBuilder

from brach_drake.disturbance import Push, SwingPushes
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import TraverseOptions, TraverseSimulator, plan_ladder
from brach_drake.traverse.plant import add_ladder_plant

ONE_SWING = Ladder((0.3, 0.3))


def _swing_pushes():
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, PAPER_ROBOT, ONE_SWING, external_forces=True)
    pushes = ((Push(0.1, 0.05, (3.0, 0.0, 4.0)),), ())
    return lp, SwingPushes(lp.plant, pushes)


@pytest.mark.parametrize(
    "index, t, active",
    [(0, 0.099, False), (0, 0.1, True), (0, 0.149, True), (0, 0.1501, False), (1, 0.12, False),
     (-1, 0.12, False)],
)
def test_pushes_act_in_their_swing_window_on_the_swing_hand(index, t, active):
    lp, system = _swing_pushes()
    forces = system.forces_at(index, t)
    assert len(forces) == int(active)
    if active:
        f = forces[0]
        assert f.body_index == lp.plant.GetBodyByName("arm_right").index()  # the tip: the swing arm
        np.testing.assert_array_equal(f.F_Bq_W.translational(), [3.0, 0.0, 4.0])
        np.testing.assert_allclose(f.p_BoBq_B, [0.0, 0.0, PAPER_ROBOT.arm_length_m])  # the gripper centre


def test_a_push_through_the_ports_reaches_the_plant():
    lp, system = _swing_pushes()
    context = system.CreateDefaultContext()
    system.GetInputPort("swing_clock").FixValue(context, [0.0, 0.12])
    assert len(system.GetOutputPort("spatial_forces").Eval(context)) == 1
    assert lp.external_forces_port is not None


@pytest.fixture(scope="module")
def plans():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(PAPER_ROBOT, ONE_SWING)


def _run(plans, pushes):
    return TraverseSimulator(PAPER_ROBOT, ONE_SWING, plans, TraverseOptions(pushes=pushes)).run()


def test_a_hard_push_makes_the_paper_controller_miss_and_a_light_one_moves_the_catch(plans):
    calm = _run(plans, ())
    light = _run(plans, ((Push(0.15, 0.05, (1.0, 0.0, 1.0)),),))
    hard = _run(plans, ((Push(0.15, 0.1, (-20.0, 0.0, -20.0)),),))
    assert calm.all_caught and light.all_caught and not hard.all_caught
    assert abs(light.swings[0].hand_error_m - calm.swings[0].hand_error_m) > 1e-5


def test_pushes_option_is_validated():
    with pytest.raises(ValueError, match=r"TraverseOptions.pushes\[0\]: 3 is not a Push"):
        TraverseOptions(pushes=((3,),))
    with pytest.raises(ValueError, match="one sequence of Push per swing"):
        TraverseOptions(pushes=5)
