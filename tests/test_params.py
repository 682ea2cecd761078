"""RobotParams: the paper's table, validation of every field, and the rigid-body inertia rule (vs Drake)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.multibody.tree import RotationalInertia

from brach_drake.params import (
    DISTURBANCE_ROBOT,
    DISTURBANCE_SPACING_M,
    GRAVITY_MPS2,
    PAPER_ROBOT,
    Ladder,
    RobotParams,
    cuboid_link_inertia,
)

POSITIVE_FIELDS = [
    "arm_length_m",
    "arm_mass_kg",
    "arm_inertia_inplane_kgm2",
    "arm_inertia_axial_kgm2",
    "body_length_m",
    "body_mass_kg",
    "body_inertia_inplane_kgm2",
    "body_inertia_axial_kgm2",
    "bar_radius_m",
    "capture_radius_m",
    "gripper_width_m",
]


def test_paper_robot_equals_the_papers_table():
    # Paper, Sec. V table: 309.8 mm, 0.384 kg, 0.001694 / 0.0002355 kg m^2, 81.82 mm, 2.111 kg,
    # 0.01712 / 0.01230 kg m^2.
    p = PAPER_ROBOT
    assert p.arm_length_m == 0.3098
    assert p.arm_mass_kg == 0.384
    assert p.arm_inertia_inplane_kgm2 == 0.001694
    assert p.arm_inertia_axial_kgm2 == 0.0002355
    assert p.body_length_m == 0.08182
    assert p.body_mass_kg == 2.111
    assert p.body_inertia_inplane_kgm2 == 0.01712
    assert p.body_inertia_axial_kgm2 == 0.01230
    # "The proportion of the arm to the total mass is 13.3 %".
    assert round(100 * p.arm_mass_fraction, 1) == 13.3
    assert p.total_mass_kg == pytest.approx(2 * 0.384 + 2.111)


def test_params_are_frozen_and_replace_validates():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER_ROBOT.arm_length_m = 1.0  # type: ignore[misc]
    longer = PAPER_ROBOT.replace(arm_length_m=0.35)
    assert longer.arm_length_m == 0.35 and PAPER_ROBOT.arm_length_m == 0.3098
    assert longer != PAPER_ROBOT
    # The name is a label, not part of the design.
    assert PAPER_ROBOT.replace(name="other") == PAPER_ROBOT
    with pytest.raises(ValueError, match="arm_mass_kg"):
        PAPER_ROBOT.replace(arm_mass_kg=-1.0)
    assert RobotParams(**PAPER_ROBOT.to_dict()) == PAPER_ROBOT


@pytest.mark.parametrize("field", POSITIVE_FIELDS)
@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf, -math.inf, "0.3", None, True])
def test_each_field_rejects_non_positive_or_non_finite_values(field, value):
    with pytest.raises(ValueError) as err:
        PAPER_ROBOT.replace(**{field: value})
    msg = str(err.value)
    assert f"RobotParams.{field}" in msg  # names the field
    assert "> 0" in msg and "finite" in msg  # and the allowed range


@pytest.mark.parametrize("field", POSITIVE_FIELDS)
def test_numpy_scalars_are_accepted(field):
    value = getattr(PAPER_ROBOT, field)
    assert getattr(PAPER_ROBOT.replace(**{field: np.float64(value)}), field) == value


@pytest.mark.parametrize("link", ["arm", "body"])
@pytest.mark.parametrize("ratio", [0.01, 0.5, 1.0, 1.5, 1.99, 2.0, 2.01, 2.5, 10.0])
def test_inertia_rule_is_drakes_physical_validity(link, ratio):
    """Accepted iff Drake says a rigid body can have principal moments (in-plane, in-plane, axial)."""
    inplane = getattr(PAPER_ROBOT, f"{link}_inertia_inplane_kgm2")
    axial = ratio * inplane
    drake_valid = RotationalInertia(inplane, inplane, axial).CouldBePhysicallyValid()
    assert drake_valid == (ratio <= 2.0)  # the oracle itself: triangle inequality I_a + I_b >= I_c
    if drake_valid:
        p = PAPER_ROBOT.replace(**{f"{link}_inertia_axial_kgm2": axial})
        assert getattr(p, f"{link}_inertia_axial_kgm2") == axial
    else:
        with pytest.raises(ValueError) as err:
            PAPER_ROBOT.replace(**{f"{link}_inertia_axial_kgm2": axial})
        msg = str(err.value)
        assert f"{link}_inertia_axial_kgm2" in msg and "no rigid body" in msg
        assert "allowed range: 0 < axial <= 2 * in-plane" in msg


def test_capture_radius_must_be_smaller_than_the_arm():
    with pytest.raises(ValueError, match=r"capture_radius_m = 0\.4 must be smaller than the arm length"):
        PAPER_ROBOT.replace(capture_radius_m=0.4)


def test_paper_robot_inertias_are_physical():
    for link in ("arm", "body"):
        inplane = getattr(PAPER_ROBOT, f"{link}_inertia_inplane_kgm2")
        axial = getattr(PAPER_ROBOT, f"{link}_inertia_axial_kgm2")
        assert RotationalInertia(inplane, inplane, axial).CouldBePhysicallyValid()


def test_cuboid_link_inertia_closed_form():
    # A uniform 2 x 1 x 1 cuboid of 12 kg: about the long axis m (1 + 1)/12 = 2, across m (4 + 1)/12 = 5.
    inplane, axial = cuboid_link_inertia(12.0, 2.0, 1.0)
    assert inplane == pytest.approx(5.0) and axial == pytest.approx(2.0)
    # A cube: all moments equal m w^2 / 6.
    inplane, axial = cuboid_link_inertia(6.0, 1.0, 1.0)
    assert inplane == pytest.approx(1.0) and axial == pytest.approx(1.0)
    for bad in [(0.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, 0.0)]:
        with pytest.raises(ValueError, match="need mass > 0, length >= 0, width > 0"):
            cuboid_link_inertia(*bad)


def test_disturbance_robot_matches_the_papers_experiment():
    # Paper, Sec. VI: a 9 kg robot whose arms weigh 2 kg each.
    d = DISTURBANCE_ROBOT
    assert d.total_mass_kg == pytest.approx(9.0)
    assert d.arm_mass_kg == 2.0
    assert (d.arm_length_m, d.body_length_m) == (1.0, 0.25)
    assert DISTURBANCE_SPACING_M / d.arm_length_m == pytest.approx(0.4 / PAPER_ROBOT.arm_length_m, rel=0.01)
    assert (d.arm_inertia_inplane_kgm2, d.arm_inertia_axial_kgm2) == pytest.approx(
        cuboid_link_inertia(2.0, 1.0, 0.06)
    )
    assert GRAVITY_MPS2 == 9.81


def test_ladder_bar_positions_and_validation():
    ladder = Ladder((0.3, 0.4), (0.0, 0.05))
    np.testing.assert_allclose(ladder.bar_positions, [[0.0, 0.0], [0.3, 0.0], [0.7, 0.05]])
    assert ladder.num_bars == 3
    assert Ladder((0.3,)).heights_m == (0.0,)
    with pytest.raises(ValueError, match="at least one gap"):
        Ladder(())
    with pytest.raises(ValueError, match="one height per gap"):
        Ladder((0.3, 0.3), (0.0,))
    for bad in (0.0, -0.3, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"spacings_m\[1\].*finite number > 0"):
            Ladder((0.3, bad))
    with pytest.raises(ValueError, match=r"heights_m\[0\].*finite"):
        Ladder((0.3,), (math.nan,))


def test_motor_torque_speed_line_closed_form():
    """The GM6020's line: 1.2 N m up to the knee, zero at 200 rpm, linear between (DC motor model)."""
    from brach_drake.params import GM6020, MotorParams

    w0 = 200.0 * 2.0 * np.pi / 60.0
    assert PAPER_ROBOT.motor == GM6020
    assert GM6020.no_load_speed_rad_s == pytest.approx(w0)
    steep = MotorParams(continuous_torque_nm=1.0, stall_torque_nm=2.0, no_load_speed_rad_s=10.0)
    w = np.array([-12.0, -5.0, 0.0, 2.0, 5.0, 7.5, 10.0])
    expected = np.minimum(1.0, np.maximum(0.0, 2.0 * (1.0 - np.abs(w) / 10.0)))
    np.testing.assert_allclose(steep.torque_limit_nm(w), expected)
    assert steep.torque_limit_nm(5.0) == pytest.approx(1.0)  # the knee: the line meets the continuous torque
    assert steep.torque_limit_nm(7.5) == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [
    {"continuous_torque_nm": -1.0}, {"no_load_speed_rad_s": 0.0}, {"stall_torque_nm": float("nan")},
    {"continuous_torque_nm": 2.0, "stall_torque_nm": 1.0},
])
def test_motor_rejects_unphysical(bad):
    from brach_drake.params import MotorParams

    with pytest.raises(ValueError, match="MotorParams"):
        MotorParams(**bad)


def test_robot_motor_round_trips_and_is_validated():
    d = PAPER_ROBOT.to_dict()
    assert isinstance(d["motor"], dict)
    assert RobotParams(**d).motor == PAPER_ROBOT.motor
    with pytest.raises(ValueError, match="RobotParams.motor"):
        PAPER_ROBOT.replace(motor=1.2)
