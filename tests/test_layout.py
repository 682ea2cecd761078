"""Named vector layouts: fields, groups and the swing state's layout against the model's convention."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.layout import SWING_INPUT, SWING_STATE, Layout
from brach_drake.params import PAPER_ROBOT


def test_swing_state_fields_and_groups():
    x = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    assert SWING_STATE.size == 6 and SWING_INPUT.size == 2
    assert SWING_STATE.fields == ("q1", "q2", "q3", "v1", "v2", "v3")
    np.testing.assert_array_equal(SWING_STATE.read(x, "q"), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(SWING_STATE.read(x, "v"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(SWING_STATE.read(x, "q_actuated"), [0.2, 0.3])
    np.testing.assert_array_equal(SWING_STATE.read(x, "v_actuated"), [2.0, 3.0])
    assert SWING_STATE.read(x, "q1") == 0.1 and SWING_STATE.view(x).v3 == 3.0
    logs = np.vstack([x, 2 * x])
    np.testing.assert_array_equal(SWING_STATE.read(logs, "v1"), [1.0, 2.0])


def test_groups_must_be_runs_of_fields():
    with pytest.raises(ValueError, match="group 'a'"):
        Layout("L", groups={"a": ("y", "x")}, x=1, y=1)
    with pytest.raises(ValueError, match="name of a field"):
        Layout("L", groups={"x": ("x", "y")}, x=1, y=1)
    with pytest.raises(KeyError, match="no field 'z'"):
        Layout("L", groups={"a": ("x", "z")}, x=1, y=1)


def test_swing_state_matches_the_plant_joints():
    """q1 is the wrist (the holding hand's joint, passive), q2/q3 the shoulders; the inputs act on q2, q3."""
    from brach_drake.model import make_swing_plant

    plant = make_swing_plant(PAPER_ROBOT)
    for field, joint in (("q1", "wrist"), ("q2", "shoulder_left"), ("q3", "shoulder_right")):
        j = plant.GetJointByName(joint)
        assert j.position_start() == SWING_STATE.index(field)
        assert plant.num_positions() + j.velocity_start() == SWING_STATE.index("v" + field[1])
    B = plant.MakeActuationMatrix()  # rows: velocities; columns: actuators
    assert B.shape == (3, SWING_INPUT.size)
    np.testing.assert_array_equal(np.flatnonzero(B.any(axis=1)) + 3,
                                  np.arange(6)[SWING_STATE.slice("v_actuated")])
