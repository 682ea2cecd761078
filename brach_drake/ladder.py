"""The ladder model: the free planar robot and a row of bars welded to the world, in one diagram.

The robot is the SDF of :func:`brach_drake.sdf.robot_sdf`; a :class:`PlanarJoint` added in code lets it move
in the world X-Z plane. The joint's frame F on the world has its z axis along the world -Y (the axis of every
joint of the robot, see ``docs/model.md``), its x axis along world X and so its y axis along world
Z; the frame M on the robot is the left gripper centre (frame ``hand_left``) turned the same way. The planar
coordinates are therefore exactly

    (x, y, theta) = (world x of the left hand, world z of the left hand, q1 of the left arm),

and the ladder plant's positions are ``[x_L, z_L, q1_L, q_shoulder_left, q_shoulder_right]`` (m, m, rad, rad,
rad) with the velocities in the same order. With the left hand holding, ``[q1_L, q_sl, q_sr]`` are the swing
coordinates [q1, q2, q3] of :mod:`brach_drake.model`; with the right hand holding they follow from
:func:`brach_drake.kinematics.swap_roles`.

Holds are SAP ball constraints (a discrete plant): for each hand and each bar one constraint that puts the
gripper centre on the bar's axis and leaves the rotation about the bar (the passive wrist) free. They are all
inactive by default; :mod:`brach_drake.gripper` switches them (see ``docs/ladder.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    DiagramBuilder,
    DiscreteContactApproximation,
    FixedOffsetFrame,
    MultibodyPlant,
    Parser,
    PlanarJoint,
    RigidTransform,
    RollPitchYaw,
    SceneGraph,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

from .kinematics import hand_position, swap_roles, unit, wrap_to_branch
from .params import GRAVITY_MPS2, Ladder, RobotParams
from .sdf import ROBOT_MODEL_NAME, bar_sdf, robot_sdf

HANDS = ("left", "right")
"""Hand indices used throughout: 0 = left, 1 = right."""

NUM_POSITIONS = 5
NUM_STATES = 10
DEFAULT_TIME_STEP_S = 1e-3

# F: z along world -Y, x along world X, y along world Z.
_R_PLANE = RollPitchYaw(np.pi / 2, 0.0, 0.0).ToRotationMatrix()


@dataclass
class LadderPlant:
    """Handles to the ladder model inside a diagram under construction (or built).

    Attributes:
        plant, scene_graph: the discrete MultibodyPlant (SAP) and its SceneGraph.
        params, ladder: the robot and the bars.
        bar_positions: (num_bars, 2) world (x, z) of each bar axis (m).
        hold_constraints: hold_constraints[hand][bar] is the ball constraint id putting that hand on that bar.
        arm_bodies: the two arm bodies (left, right).
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    params: RobotParams
    ladder: Ladder
    bar_positions: np.ndarray
    hold_constraints: list[list]
    arm_bodies: tuple

    @property
    def num_bars(self) -> int:
        return len(self.bar_positions)

    def set_holds(self, plant_context, holds) -> None:
        """Activate exactly the holds ``holds`` = (bar of the left hand, bar of the right hand), -1 = none."""
        for hand, bar_ids in enumerate(self.hold_constraints):
            for bar, cid in enumerate(bar_ids):
                self.plant.SetConstraintActiveStatus(plant_context, cid, bool(int(holds[hand]) == bar))

    def active_holds(self, plant_context) -> tuple[int, int]:
        """(bar held by the left hand, by the right hand) as active in ``plant_context``, -1 = none."""
        out = []
        for bar_ids in self.hold_constraints:
            active = [
                b for b, cid in enumerate(bar_ids) if self.plant.GetConstraintActiveStatus(plant_context, cid)
            ]
            out.append(active[0] if active else -1)
        return out[0], out[1]


def add_ladder_plant(
    builder: DiagramBuilder,
    params: RobotParams,
    ladder: Ladder,
    time_step_s: float = DEFAULT_TIME_STEP_S,
    bar_length_m: float = 0.4,
) -> LadderPlant:
    """Add the free planar robot, the bars and the hold constraints to ``builder``; finalize the plant.

    All constraints are active in a new context (Drake's default): set holds with ``LadderPlant.set_holds``.
    """
    if not (np.isfinite(time_step_s) and time_step_s > 0):
        raise ValueError(
            f"time_step_s = {time_step_s!r}: the ladder plant is discrete (SAP); need a step > 0 s"
        )
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step_s)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    parser = Parser(plant)
    parser.AddModelsFromString(robot_sdf(params), "sdf")
    frame_F = plant.AddFrame(FixedOffsetFrame("ladder_plane", plant.world_frame(), RigidTransform(_R_PLANE)))
    frame_M = plant.AddFrame(
        FixedOffsetFrame("hand_left_plane", plant.GetFrameByName("hand_left"), RigidTransform(_R_PLANE))
    )
    plant.AddJoint(PlanarJoint("ladder_planar", frame_F, frame_M))
    parser.SetAutoRenaming(True)
    bar_bodies = []
    positions = ladder.bar_positions
    for i, (x, z) in enumerate(positions):
        (bar,) = parser.AddModelsFromString(
            bar_sdf(params.bar_radius_m, bar_length_m, name=f"bar_{i}"), "sdf"
        )
        body = plant.GetBodyByName("bar", bar)
        plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform([x, 0.0, z]))
        bar_bodies.append(body)
    arms = tuple(plant.GetBodyByName(f"arm_{side}") for side in HANDS)
    p_hand = np.array([0.0, 0.0, params.arm_length_m])  # gripper centre in the arm frame (sdf.py)
    holds = [[plant.AddBallConstraint(arm, p_hand, bar, np.zeros(3)) for bar in bar_bodies] for arm in arms]
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -GRAVITY_MPS2])
    plant.Finalize()
    _check_ladder_coordinates(plant)
    return LadderPlant(plant, scene_graph, params, ladder, positions, holds, arms)


def _check_ladder_coordinates(plant: MultibodyPlant) -> None:
    j = plant.GetJointByName("ladder_planar")
    order = [j.position_start()] + [
        plant.GetJointByName(n).position_start() for n in ("shoulder_left", "shoulder_right")
    ]
    vorder = [j.velocity_start()] + [
        plant.GetJointByName(n).velocity_start() for n in ("shoulder_left", "shoulder_right")
    ]
    act = plant.MakeActuationMatrix()
    expected_act = np.zeros((5, 2))
    expected_act[3, 0] = expected_act[4, 1] = 1.0
    if order != [0, 3, 4] or vorder != [0, 3, 4] or not np.array_equal(act, expected_act):
        raise RuntimeError(
            f"ladder plant coordinates are not [x, z, q1_L, q_sl, q_sr] (got {order}, {vorder}); "
            "the model changed"
        )
    if plant.num_model_instances() < 2 or not plant.HasModelInstanceNamed(ROBOT_MODEL_NAME):
        raise RuntimeError("ladder plant has no robot model instance")


def build_ladder_diagram(
    params: RobotParams,
    ladder: Ladder,
    time_step_s: float = DEFAULT_TIME_STEP_S,
    meshcat=None,
):
    """A diagram of the ladder plant alone (actuation exported as ``u``, state as ``state``).

    Returns (diagram, ladder_plant). Holds are all inactive in a default context: use
    :meth:`LadderPlant.set_holds` on the plant's context.
    """
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    builder.ExportInput(lp.plant.get_actuation_input_port(), "u")
    builder.ExportOutput(lp.plant.get_state_output_port(), "state")
    if meshcat is not None:
        from pydrake.all import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, lp.scene_graph, meshcat)
    return builder.Build(), lp


# ---------------------------------------------------------------------------------------------------------
# Maps between ladder-plant states and swing coordinates.
# ---------------------------------------------------------------------------------------------------------
def _check_hand(hand: int) -> int:
    if hand not in (0, 1):
        raise ValueError(f"hand = {hand!r}: must be 0 (left) or 1 (right)")
    return hand


def _hand_velocity(params: RobotParams, q, v) -> np.ndarray:
    """d/dt of kinematics.hand_position: J(q) v in closed form (hand = L u(q1) - L u(q1+q2+q3))."""
    L = params.arm_length_m
    du = lambda phi: np.array([np.cos(phi), np.sin(phi)])  # noqa: E731
    s = q[0] + q[1] + q[2]
    return L * du(q[0]) * v[0] - L * du(s) * (v[0] + v[1] + v[2])


def hand_positions(params: RobotParams, x_ladder) -> np.ndarray:
    """(2, 2) world (x, z) of the left (row 0) and right (row 1) gripper centres from a ladder state."""
    x_ladder = np.asarray(x_ladder, float)
    left = x_ladder[:2]
    right = left + hand_position(params, x_ladder[2:5])
    return np.vstack([left, right])


def hand_velocities(params: RobotParams, x_ladder) -> np.ndarray:
    """(2, 2) world velocities (m/s) of the left and right gripper centres."""
    x_ladder = np.asarray(x_ladder, float)
    left = x_ladder[5:7]
    right = left + _hand_velocity(params, x_ladder[2:5], x_ladder[7:10])
    return np.vstack([left, right])


def ladder_to_swing(
    params: RobotParams, x_ladder, holding_hand: int, branch=None
) -> tuple[np.ndarray, np.ndarray]:
    """Swing-coordinate state [q1, q2, q3, v1, v2, v3] for ``holding_hand`` and the holding hand's (x, z).

    The swing coordinates put the holding hand at the origin (its bar, when it holds). With ``branch`` (a
    reference q, e.g. a plan's q0) the angles are wrapped to within pi of it (:func:`wrap_to_branch`).
    """
    hand = _check_hand(holding_hand)
    x_ladder = np.asarray(x_ladder, float)
    if x_ladder.shape != (NUM_STATES,):
        raise ValueError(f"ladder state must have shape ({NUM_STATES},), got {x_ladder.shape}")
    x_left = np.concatenate([x_ladder[2:5], x_ladder[7:10]])
    x_sw = x_left if hand == 0 else swap_roles(x_left)
    if branch is not None:
        x_sw = np.concatenate([wrap_to_branch(x_sw[:3], np.asarray(branch, float)), x_sw[3:]])
    return x_sw, hand_positions(params, x_ladder)[hand]


def swing_to_ladder(params: RobotParams, x_swing, holding_hand: int, holding_point) -> np.ndarray:
    """Ladder state of the robot with swing state ``x_swing`` whose ``holding_hand`` is at ``holding_point``.

    The holding hand's velocity is zero (it holds): the inverse of :func:`ladder_to_swing` up to 2 pi.
    """
    hand = _check_hand(holding_hand)
    x_swing = np.asarray(x_swing, float)
    if x_swing.shape != (6,):
        raise ValueError(f"x_swing must have shape (6,) = [q, v], got {x_swing.shape}")
    p = np.asarray(holding_point, float)
    if hand == 0:
        x_left, p_left, v_left = x_swing, p, np.zeros(2)
    else:
        x_left = swap_roles(x_swing)  # swap_roles is an involution
        # the left hand is the swing hand of the right-holding robot
        p_left = p + hand_position(params, x_swing[:3])
        v_left = _hand_velocity(params, x_swing[:3], x_swing[3:])
    return np.concatenate([p_left, x_left[:3], v_left, x_left[3:]])


def swing_torque_to_actuation(u_swing, holding_hand: int) -> np.ndarray:
    """Shoulder torques [tau_shoulder_left, tau_shoulder_right] (N m) from swing-model torques [tau2, tau3].

    With the left hand holding they are the same. With the right hand holding, q = S q_left (swap_roles), so
    generalized forces map by S^T: [0, tau2, tau3] -> [0, -tau3, -tau2] (the wrist stays passive).
    """
    hand = _check_hand(holding_hand)
    u = np.asarray(u_swing, float)
    return u.copy() if hand == 0 else np.array([-u[1], -u[0]])


def shoulder_from_hands(params: RobotParams, p_hold, p_other) -> np.ndarray:
    """The shoulder (x, z) of a robot holding bars at ``p_hold`` and ``p_other``, below the chord (m)."""
    p_hold, p_other = np.asarray(p_hold, float), np.asarray(p_other, float)
    d = p_other - p_hold
    dist = float(np.hypot(*d))
    L = params.arm_length_m
    if not dist < 2 * L:
        raise ValueError(f"bars {dist:.4g} m apart: out of reach of two arms of {L:.4g} m")
    mid = p_hold + d / 2
    h = np.sqrt(L**2 - (dist / 2) ** 2)
    n = np.array([d[1], -d[0]]) / dist  # chord turned clockwise: points down for a bar ahead
    return mid + h * n


__all__ = [
    "HANDS",
    "LadderPlant",
    "add_ladder_plant",
    "build_ladder_diagram",
    "hand_positions",
    "hand_velocities",
    "ladder_to_swing",
    "swing_to_ladder",
    "swing_torque_to_actuation",
    "shoulder_from_hands",
    "unit",
    "NUM_STATES",
    "NUM_POSITIONS",
    "DEFAULT_TIME_STEP_S",
]
