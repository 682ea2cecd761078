"""Every controller of the registry plugs into the traverse through the one wiring function and catches."""

from __future__ import annotations

import warnings

import pytest

from brach_drake.control.wiring import CONTROLLERS
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import TraverseOptions, TraverseSimulator, plan_ladder

TWO_SWINGS = Ladder((0.3, 0.3, 0.35))  # the second swing holds with the right hand


@pytest.fixture(scope="module")
def plans():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(PAPER_ROBOT, TWO_SWINGS)


@pytest.mark.parametrize("controller", ["tvlqr", "mpc"])
def test_robust_controllers_traverse_two_swings(plans, controller):
    assert controller in CONTROLLERS
    result = TraverseSimulator(PAPER_ROBOT, TWO_SWINGS, plans, TraverseOptions(controller=controller)).run()
    assert len(result.swings) == 2 and result.all_caught, result.to_dict()
    for s in result.swings:  # within the capture radius, and close to the plan's own end
        assert s.hand_error_m < 0.5 * PAPER_ROBOT.capture_radius_m, (controller, s.index, s.hand_error_m)
