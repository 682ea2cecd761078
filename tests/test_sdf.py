"""The SDF files: checked-in copies equal the generator; Drake parses variants with the intended mass data."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.all import (
    AddMultibodyPlantSceneGraph,
    Cylinder,
    DiagramBuilder,
    MultibodyPlant,
    Parser,
    RevoluteJoint,
)

from brach_drake.params import DISTURBANCE_ROBOT, PAPER_ROBOT, RobotParams
from brach_drake.sdf import ROBOT_MODEL_NAME, SDF_DIR, bar_sdf, robot_sdf, write_checked_in_models

VARIANTS = [
    PAPER_ROBOT,
    DISTURBANCE_ROBOT,
    PAPER_ROBOT.replace(arm_length_m=0.45, body_length_m=0.3, body_mass_kg=3.0, name="long_body"),
    PAPER_ROBOT.replace(arm_inertia_axial_kgm2=2 * PAPER_ROBOT.arm_inertia_inplane_kgm2, name="thin_limit"),
]


def test_checked_in_robot_is_the_paper_robot(tmp_path):
    """The file on disk, parsed by Drake, has the paper's parameter table; and it is not stale."""
    plant = MultibodyPlant(time_step=0.0)
    (instance,) = Parser(plant).AddModels(str(SDF_DIR / "brachiation_robot.sdf"))
    assert plant.GetModelInstanceName(instance) == ROBOT_MODEL_NAME
    plant.Finalize()
    _check_mass_properties(plant, PAPER_ROBOT)
    written = {p.name: p.read_text() for p in write_checked_in_models(tmp_path)}  # python -m brach_drake.sdf
    assert (SDF_DIR / "brachiation_robot.sdf").read_text() == written["brachiation_robot.sdf"]


def test_checked_in_bar_is_a_bar_of_the_papers_radius(tmp_path):
    """The file on disk, parsed by Drake with a SceneGraph: a cylinder of the paper's bar radius along the
    world y axis; and it is not stale."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    Parser(plant).AddModels(str(SDF_DIR / "bar.sdf"))
    plant.Finalize()
    (geometry,) = plant.GetVisualGeometriesForBody(plant.GetBodyByName("bar"))
    inspector = scene_graph.model_inspector()
    shape = inspector.GetShape(geometry)
    assert isinstance(shape, Cylinder) and shape.radius() == PAPER_ROBOT.bar_radius_m
    axis = inspector.GetPoseInFrame(geometry).rotation().matrix() @ [0.0, 0.0, 1.0]  # the cylinder's own z
    np.testing.assert_allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-12)
    written = {p.name: p.read_text() for p in write_checked_in_models(tmp_path)}
    assert (SDF_DIR / "bar.sdf").read_text() == written["bar.sdf"]


def _parse(params: RobotParams) -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.0)
    (instance,) = Parser(plant).AddModelsFromString(robot_sdf(params), "sdf")
    assert plant.GetModelInstanceName(instance) == ROBOT_MODEL_NAME
    plant.Finalize()
    return plant


@pytest.mark.parametrize("params", VARIANTS, ids=lambda p: p.name)
def test_drake_parses_variants_with_the_intended_mass_properties(params):
    _check_mass_properties(_parse(params), params)


def _check_mass_properties(plant: MultibodyPlant, params: RobotParams) -> None:
    """Joints, masses, centres of mass, inertias and hand frames of a parsed robot against ``params``."""
    L, Lb = params.arm_length_m, params.body_length_m
    # Free base: the robot floats, with two revolute shoulders about -Y and both actuated.
    assert plant.num_velocities() == 6 + 2 and plant.num_actuators() == 2
    for name in ("shoulder_left", "shoulder_right"):
        joint = plant.GetJointByName(name)
        assert isinstance(joint, RevoluteJoint)
        np.testing.assert_allclose(joint.revolute_axis(), [0.0, -1.0, 0.0])
    expected = {
        "arm_left": (
            params.arm_mass_kg,
            L / 2,
            params.arm_inertia_inplane_kgm2,
            params.arm_inertia_axial_kgm2,
        ),
        "arm_right": (
            params.arm_mass_kg,
            L / 2,
            params.arm_inertia_inplane_kgm2,
            params.arm_inertia_axial_kgm2,
        ),
        "body": (
            params.body_mass_kg,
            -Lb / 2,
            params.body_inertia_inplane_kgm2,
            params.body_inertia_axial_kgm2,
        ),
    }
    for body_name, (mass, com_z, inplane, axial) in expected.items():
        body = plant.GetBodyByName(body_name)
        assert body.default_mass() == pytest.approx(mass, rel=1e-15)  # no rounding in the SDF text
        np.testing.assert_allclose(body.default_com(), [0.0, 0.0, com_z], rtol=1e-5, atol=1e-12)  # midpoint
        # Drake stores the inertia about the body origin (the shoulder); shift back to the COM.
        I_origin = body.default_rotational_inertia().CopyToFullMatrix3()
        I_com = I_origin - mass * (com_z**2 * np.diag([1.0, 1.0, 0.0]))
        # In-plane moment (swing about Y) = table X value; long axis z = table Z value (docs/model.md).
        np.testing.assert_allclose(np.diag(I_com), [inplane, inplane, axial], rtol=1e-12)
    # The hands sit at the arm's far end, on its long axis.
    for side in ("left", "right"):
        frame = plant.GetFrameByName(f"hand_{side}")
        assert frame.body().name() == f"arm_{side}"
        np.testing.assert_allclose(frame.GetFixedPoseInBodyFrame().translation(), [0.0, 0.0, L], rtol=1e-5)


def test_home_configuration_has_both_hands_together_and_the_body_below():
    plant = _parse(PAPER_ROBOT)
    context = plant.CreateDefaultContext()
    world = plant.world_frame()
    hands = [
        plant.CalcPointsPositions(context, plant.GetFrameByName(f"hand_{s}"), np.zeros(3), world)[:, 0]
        for s in ("left", "right")
    ]
    np.testing.assert_allclose(hands[0], hands[1], atol=1e-12)
    shoulder = plant.GetBodyByName("arm_left").EvalPoseInWorld(context).translation()
    body = plant.GetBodyByName("body")
    body_com = body.EvalPoseInWorld(context).multiply(body.default_com())
    np.testing.assert_allclose(hands[0] - shoulder, [0.0, 0.0, PAPER_ROBOT.arm_length_m], atol=1e-12)
    np.testing.assert_allclose(body_com - shoulder, [0.0, 0.0, -PAPER_ROBOT.body_length_m / 2], atol=1e-12)


def test_bar_sdf_is_a_cylinder_along_y_and_rejects_bad_sizes():
    plant = MultibodyPlant(time_step=0.0)
    (bar,) = Parser(plant).AddModelsFromString(bar_sdf(0.02, 0.5, "bar_a"), "sdf")
    assert plant.GetModelInstanceName(bar) == "bar_a"
    text = bar_sdf(0.02, 0.5)
    assert "<radius>0.02</radius>" in text and "<length>0.5</length>" in text
    assert "1.5707963267948966 0 0" in text  # cylinder z rotated onto the world y axis
    for radius, length in [(0.0, 0.4), (0.01, -1.0)]:
        with pytest.raises(ValueError, match="both must be > 0"):
            bar_sdf(radius, length)
