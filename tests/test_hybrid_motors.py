"""The simulated shoulder motors of the hybrid simulation (brach_drake.hybrid.motors): the GM6020's
torque-speed line binds at speed, checked against the datasheet line written here (1.2 N m at rest, zero at
200 rpm)."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.hybrid.motors import ShoulderMotors
from brach_drake.params import PAPER_ROBOT
from brach_drake.traverse.plant import LADDER_STATE


def _applied(motors, command, rates):
    context = motors.CreateDefaultContext()
    motors.GetInputPort("command").FixValue(context, np.asarray(command, float))
    motors.GetInputPort("ladder_state").FixValue(context, LADDER_STATE.zeros(shoulder_velocities=rates))
    return motors.GetOutputPort("torque").Eval(context)


def test_the_speed_limit_binds_in_the_simulated_motor():
    no_load = 200.0 * 2 * np.pi / 60  # rad/s
    motors = ShoulderMotors(PAPER_ROBOT)
    # at rest the full 1.2 N m; at 10 rad/s and -15 rad/s the line's 1.2 (1 - |w| / w0), either sign
    assert _applied(motors, [1.5, -1.5], [0.0, 0.0]) == pytest.approx([1.2, -1.2])
    expected = [1.2 * (1 - 10 / no_load), -1.2 * (1 - 15 / no_load)]
    assert _applied(motors, [1.2, -1.2], [10.0, -15.0]) == pytest.approx(expected, rel=1e-12)
    assert expected[0] < 0.63  # it binds: about half the rated torque at 10 rad/s
    # within the line the command passes unchanged; beyond the no-load speed nothing is left
    assert _applied(motors, [0.3, -0.2], [10.0, 10.0]) == pytest.approx([0.3, -0.2])
    assert _applied(motors, [1.0, 1.0], [25.0, -30.0]) == pytest.approx([0.0, 0.0])
    # the ideal motor (speed_limit False) keeps the continuous torque at any speed
    ideal = ShoulderMotors(PAPER_ROBOT, speed_limit=False)
    assert _applied(ideal, [1.5, -1.0], [25.0, 10.0]) == pytest.approx([1.2, -1.0])
