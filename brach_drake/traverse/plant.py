"""The ladder model: the free planar robot and a row of bars welded to the world, in one diagram.

The robot is the SDF of :func:`brach_drake.sdf.robot_sdf`; root joints added in code (:data:`ROOT_JOINTS`: a
prismatic joint along world X, one along world Z, and a revolute joint about world -Y, the axis of every
joint of the robot, see ``docs/model.md``) hold its left gripper centre (frame ``hand_left``). The ladder
plant's positions are therefore ``[x_L, z_L, q1_L, q_shoulder_left, q_shoulder_right]`` (m, m, rad, rad, rad)
with the velocities in the same order (:data:`LADDER_STATE`). With the left hand holding, ``[q1_L, q_sl,
q_sr]`` are the swing coordinates [q1, q2, q3] of :mod:`brach_drake.model`; with the right hand holding they
follow from :func:`brach_drake.kinematics.swap_roles`.

**Holds.** The root hand's hold *locks* the two prismatic root joints (``Joint.Lock``): the gripper centre
stays exactly where it is (on the bar's axis) and the wrist stays free. It is exact at any step: the locked
velocities are removed from the discrete problem. The other hand's (the tip's) hold is a SAP ball
constraint, one per bar, that puts the gripper centre on the bar's axis and leaves the wrist free; it is
linearized once per step, so it dissipates energy in proportion to the step, and it is the way a catch
engages (an inelastic impact solved by SAP). The tip holds only while both hands hold.

**Re-rooting.** So that a single hold is always the exact one, the plant is rooted at the holding hand:
the robot is symmetric, and the plant's "left" arm stands for the physical right arm while the right hand
holds (the *root*, state of :class:`LadderInterface`). :func:`reroot_state` maps a plant state between the
two labellings (an exact involution). Everything outside the plant sees the *physical* ladder state
``ladder_state`` (left-hand-based coordinates above) and commands physical shoulder torques and jaw forces.
Drake makes every constraint active in a new context; the traverse simulator sets holds and root from the
grippers (:mod:`brach_drake.traverse.simulator`, ``docs/ladder.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.all import (
    AbstractValue,
    BasicVector,
    DiagramBuilder,
    DiscreteContactApproximation,
    ExternallyAppliedSpatialForce,
    InputPort,
    LeafSystem,
    MultibodyPlant,
    Parser,
    PrismaticJoint,
    RevoluteJoint,
    RigidTransform,
    SceneGraph,
    SpatialForce,
    SpatialInertia,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ExternallyAppliedSpatialForceMultiplexer

from ..kinematics import hand_position, swap_roles, wrap_to_branch
from ..layout import SWING_STATE, Layout
from ..params import GRAVITY_MPS2, Ladder, RobotParams
from ..sdf import ROBOT_MODEL_NAME, bar_sdf, robot_sdf

HANDS = ("left", "right")
"""Hand indices used throughout: 0 = left, 1 = right."""

LEFT, RIGHT = 0, 1
ROOT_JOINTS = ("root_x", "root_z", "wrist_left")
"""The root's joints (at the left gripper centre of the plant's labelling): world x, world z, wrist q1."""
ROOT_HOLD_TOLERANCE_M = 1e-4
"""A root hold locks the root where it is: it must be this close to the bar's axis (m)."""
NUM_POSITIONS = 5
NUM_STATES = 10
DEFAULT_TIME_STEP_S = 1e-3
"""The ladder plant's default step (s)."""
DEFAULT_BAR_LENGTH_M = 0.4
"""Length of the bars' visual cylinders (m); they have no collision geometry."""

LADDER_STATE = Layout(
    "LadderState",
    hand_left=2,  # world (x, z) of the left gripper centre (m)
    q1_left=1,  # the left wrist angle (rad)
    shoulders=2,  # [left, right] shoulder angles (rad)
    hand_left_velocity=2,  # (m/s)
    v1_left=1,
    shoulder_velocities=2,  # (rad/s)
    groups={"q_swing": ("q1_left", "shoulders"), "v_swing": ("v1_left", "shoulder_velocities")},
)
"""Layout of the (physical) ladder state ``[x_L, z_L, q1_L, q_sl, q_sr, (velocities)]``. Groups ``q_swing``,
``v_swing``: [q1_L, q_sl, q_sr] and their rates, the swing coordinates of the left-holding robot."""
_QS, _VS = LADDER_STATE.slice("q_swing"), LADDER_STATE.slice("v_swing")
_HAND, _HAND_V = LADDER_STATE.slice("hand_left"), LADDER_STATE.slice("hand_left_velocity")
_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")
JAW_FORCES = Layout("JawForces", left=2, right=2)
"""Layout of the jaw forces input: world (x, z) force (N) at each gripper centre."""


@dataclass
class LadderPlant:
    """Handles to the ladder model inside a diagram under construction (or built).

    Attributes:
        plant, scene_graph: the discrete MultibodyPlant (SAP) and its SceneGraph.
        interface: the :class:`LadderInterface` between the plant's labels and the physical robot.
        params, ladder: the robot and the bars.
        bar_positions: (num_bars, 2) world (x, z) of each bar axis (m).
        hold_constraints: hold_constraints[bar] is the ball constraint id putting the plant's tip
            ("right") arm on that bar.
        arm_bodies: the plant's two arm bodies ("left", "right").
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    interface: LadderInterface
    params: RobotParams
    ladder: Ladder
    bar_positions: np.ndarray
    hold_constraints: list
    arm_bodies: tuple
    external_forces_port: InputPort | None = None
    plant_actuation_port: InputPort | None = None

    @property
    def num_bars(self) -> int:
        return len(self.bar_positions)

    @property
    def ladder_state_port(self):
        """The physical ladder state output (:data:`LADDER_STATE`)."""
        return self.interface.GetOutputPort("ladder_state")

    @property
    def torque_port(self):
        """The physical shoulder torques input [left, right] (N m)."""
        return self.interface.GetInputPort("u")

    @property
    def jaw_forces_port(self):
        """The jaw forces input (:data:`JAW_FORCES`)."""
        return self.interface.GetInputPort("jaw_forces")

    def root(self, root_context) -> int:
        """The physical hand at the plant's root (LEFT or RIGHT) in the diagram context ``root_context``."""
        return self.interface.root(self.interface.GetMyContextFromRoot(root_context))

    def ladder_state(self, root_context) -> np.ndarray:
        """The physical ladder state in ``root_context``."""
        return self.ladder_state_port.Eval(self.interface.GetMyContextFromRoot(root_context))

    def set_ladder_state(self, root_context, x_ladder) -> None:
        """Set the plant's state to the physical ladder state ``x_ladder`` (for the current root)."""
        x = np.asarray(x_ladder, float)
        if x.shape != (NUM_STATES,):
            raise ValueError(f"ladder state must have shape ({NUM_STATES},), got {x.shape}")
        pc = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositionsAndVelocities(
            pc, x if self.root(root_context) == LEFT else reroot_state(self.params, x)
        )

    def gap_to_bar(self, root_context, hand: int, bar: int) -> float:
        """Distance (m) of the physical ``hand``'s gripper centre from ``bar``'s axis."""
        p = hand_positions(self.params, self.ladder_state(root_context))[_check_hand(hand)]
        return float(np.hypot(*(p - self.bar_positions[bar])))

    def _root_locked(self, plant_context) -> bool:
        return all(self.plant.GetJointByName(n).is_locked(plant_context) for n in ROOT_JOINTS[:2])

    def holds(self, root_context) -> tuple[int, int] | None:
        """(bar held by the left hand, by the right hand), -1 = none, as applied in the plant's context:
        the root hand holds the bar it is locked at, the tip the bar of its active constraint. None if the
        tip has more than one active constraint (a new context: Drake activates all)."""
        pc = self.plant.GetMyContextFromRoot(root_context)
        tip = [
            b for b, cid in enumerate(self.hold_constraints) if self.plant.GetConstraintActiveStatus(pc, cid)
        ]
        if len(tip) > 1:
            return None
        root_bar = -1
        if self._root_locked(pc):
            root_bar, _ = nearest_bar(self.bar_positions, self.plant.GetPositions(pc)[_HAND])
        pair = (root_bar, tip[0] if tip else -1)
        return pair if self.root(root_context) == LEFT else (pair[1], pair[0])

    def set_holds(self, root_context, holds) -> None:
        """Apply the physical holds ``holds`` = (bar of the left hand, of the right), -1 none: lock the root
        at its bar (it must be there), put the tip's constraint on its bar."""
        root = self.root(root_context)
        root_bar, tip_bar = (int(holds[root]), int(holds[1 - root]))
        pc = self.plant.GetMyMutableContextFromRoot(root_context)
        for bar, cid in enumerate(self.hold_constraints):
            self.plant.SetConstraintActiveStatus(pc, cid, bar == tip_bar)
        if root_bar >= 0:
            p = self.plant.GetPositions(pc)[_HAND]
            gap = float(np.hypot(*(p - self.bar_positions[root_bar])))
            if gap > ROOT_HOLD_TOLERANCE_M:
                raise ValueError(
                    f"the {HANDS[root]} hand is {gap:.3g} m from bar {root_bar}: a root hold must start on "
                    f"the bar's axis (within {ROOT_HOLD_TOLERANCE_M:g} m)"
                )
        for name in ROOT_JOINTS[:2]:
            joint = self.plant.GetJointByName(name)
            if root_bar >= 0 and not joint.is_locked(pc):
                joint.Lock(pc)
            elif root_bar < 0 and joint.is_locked(pc):
                joint.Unlock(pc)

    def set_root(self, root_context, hand: int) -> None:
        """Re-root the plant at the physical ``hand``: relabel its state and holds (nothing moves)."""
        hand = _check_hand(hand)
        if hand == self.root(root_context):
            return
        x, holds = self.ladder_state(root_context).copy(), self.holds(root_context)
        self.interface.set_root(self.interface.GetMyMutableContextFromRoot(root_context), hand)
        self.set_ladder_state(root_context, x)
        if holds is not None:
            self.set_holds(root_context, holds)


class LadderInterface(LeafSystem):
    """The physical robot's view of the ladder plant, which is rooted at the holding hand (module docstring).

    State: the root hand (LEFT or RIGHT; a discrete state with no update, written by the traverse
    simulator through :meth:`LadderPlant.set_root`).
    Inputs: ``plant_state`` (10), ``u`` (2: physical shoulder torques [left, right], N m), ``jaw_forces``
    (4, :data:`JAW_FORCES`). Outputs: ``ladder_state`` (10, :data:`LADDER_STATE`, physical), ``actuation``
    (2: for the plant's actuation input), ``spatial_forces`` (the jaw forces on the plant's arm bodies),
    ``root`` (1: the root hand).

    Input ports:
        ``plant_state``: the ladder plant's state, rooted at the holding hand
        ``u``: physical shoulder torques [left, right] (N m)
        ``jaw_forces``: the grippers' jaw forces (JAW_FORCES)

    Output ports:
        ``ladder_state``: the physical ladder state (LADDER_STATE)
        ``actuation``: for the plant's actuation input
        ``spatial_forces``: the jaw forces on the plant's arm bodies
        ``root``: the root hand (LEFT or RIGHT), its state
    """

    def __init__(self, params: RobotParams, arm_body_indices):
        super().__init__()
        self.params = params
        self._arms = list(arm_body_indices)
        self._root = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("root", self._root)  # a copy, computed in C++
        self._x = self.DeclareVectorInputPort("plant_state", NUM_STATES)
        self._u = self.DeclareVectorInputPort("u", 2)
        self._f = self.DeclareVectorInputPort("jaw_forces", JAW_FORCES.size)
        root = {self.xd_ticket()}
        self.DeclareVectorOutputPort(
            "ladder_state",
            BasicVector(NUM_STATES),
            self._calc_state,
            prerequisites_of_calc=root | {self._x.ticket()},
        )
        self.DeclareVectorOutputPort(
            "actuation", BasicVector(2), self._calc_actuation, prerequisites_of_calc=root | {self._u.ticket()}
        )
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_forces,
            prerequisites_of_calc=root | {self._f.ticket()},
        )

    def root(self, context) -> int:
        return int(context.get_discrete_state(self._root).GetAtIndex(0))

    def set_root(self, context, hand: int) -> None:
        context.get_mutable_discrete_state(self._root).SetAtIndex(0, float(_check_hand(hand)))

    def _calc_state(self, context, output) -> None:
        x = self._x.Eval(context)
        if self.root(context) == LEFT:
            output.SetFromVector(x)
        else:  # reroot_state, into the output's own vector
            reroot_kernel(self.params.arm_length_m, x, output.get_mutable_value())

    def _calc_actuation(self, context, output) -> None:
        output.SetFromVector(plant_actuation(self._u.Eval(context), self.root(context)))

    def _calc_forces(self, context, output) -> None:
        f = self._f.Eval(context)
        if not f.any():
            output.set_value([])
            return
        root = self.root(context)
        forces = []
        for hand, field in enumerate(JAW_FORCES.fields):
            fh = JAW_FORCES.read(f, field)
            if not fh.any():
                continue
            F = ExternallyAppliedSpatialForce()
            F.body_index = self._arms[hand if root == LEFT else 1 - hand]
            F.p_BoBq_B = np.array([0.0, 0.0, self.params.arm_length_m])  # the gripper centre (sdf.py)
            F.F_Bq_W = SpatialForce(np.zeros(3), np.array([fh[0], 0.0, fh[1]]))
            forces.append(F)
        output.set_value(forces)


def plant_actuation(u, root: int) -> np.ndarray:
    """The ladder plant's actuation for the physical shoulder torques ``u`` [left, right] (N m) with the
    plant rooted at ``root``: root RIGHT, the right-holding swing model's [tau2, tau3] = [-u_R, -u_L]."""
    return np.array(u, float) if root == LEFT else np.array([-u[1], -u[0]])


def add_robot_and_bars(
    plant: MultibodyPlant, params: RobotParams, ladder: Ladder, bar_length_m: float = DEFAULT_BAR_LENGTH_M
) -> list:
    """Add the robot, its root joints (at the left hand) and the welded bars to an unfinalized ``plant``.

    The root is world --prismatic X--> slider --prismatic Z--> slider --revolute -Y (the wrist q1)-->
    left gripper centre, with massless sliders, so that a hold at the root locks the two prismatic joints
    and leaves the wrist free. Returns the bar bodies. Used by the ladder plant and the animation.
    """
    parser = Parser(plant)
    (robot,) = parser.AddModelsFromString(robot_sdf(params), "sdf")
    slider_x = plant.AddRigidBody("root_slider_x", robot, SpatialInertia.Zero())
    slider_z = plant.AddRigidBody("root_slider_z", robot, SpatialInertia.Zero())
    plant.AddJoint(
        PrismaticJoint(ROOT_JOINTS[0], plant.world_frame(), slider_x.body_frame(), [1.0, 0.0, 0.0])
    )
    plant.AddJoint(
        PrismaticJoint(ROOT_JOINTS[1], slider_x.body_frame(), slider_z.body_frame(), [0.0, 0.0, 1.0])
    )
    plant.AddJoint(
        RevoluteJoint(
            ROOT_JOINTS[2], slider_z.body_frame(), plant.GetFrameByName("hand_left"), [0.0, -1.0, 0.0]
        )
    )
    parser.SetAutoRenaming(True)
    bar_bodies = []
    for i, (x, z) in enumerate(ladder.bar_positions):
        (bar,) = parser.AddModelsFromString(
            bar_sdf(params.bar_radius_m, bar_length_m, name=f"bar_{i}"), "sdf"
        )
        body = plant.GetBodyByName("bar", bar)
        plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform([x, 0.0, z]))
        bar_bodies.append(body)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -GRAVITY_MPS2])
    return bar_bodies


def add_ladder_plant(
    builder: DiagramBuilder,
    params: RobotParams,
    ladder: Ladder,
    time_step_s: float = DEFAULT_TIME_STEP_S,
    bar_length_m: float = DEFAULT_BAR_LENGTH_M,
    external_forces: bool = False,
    interface_actuates: bool = True,
) -> LadderPlant:
    """Add the free planar robot, the bars, the hold constraints and the :class:`LadderInterface` to
    ``builder``; finalize the plant.

    With ``external_forces``, ``LadderPlant.external_forces_port`` takes a list of further
    ExternallyAppliedSpatialForce (pushes) applied beside the jaw forces; the plant's labels name the
    swing (tip) arm ``arm_right`` whichever physical hand it is.

    With ``interface_actuates`` False the interface's ``actuation`` stays unconnected and the caller drives
    ``LadderPlant.plant_actuation_port`` in the plant's labels (:func:`plant_actuation` of the root), as the
    traverse's fused core does from its state.

    All constraints are active in a new context (Drake's default): set holds with ``LadderPlant.set_holds``
    (the traverse simulator does).
    """
    if not (np.isfinite(time_step_s) and time_step_s > 0):
        raise ValueError(
            f"time_step_s = {time_step_s!r}: the ladder plant is discrete (SAP); need a step > 0 s"
        )
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step_s)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    bar_bodies = add_robot_and_bars(plant, params, ladder, bar_length_m)
    positions = ladder.bar_positions
    arms = tuple(plant.GetBodyByName(f"arm_{side}") for side in HANDS)
    p_hand = np.array([0.0, 0.0, params.arm_length_m])  # gripper centre in the arm frame (sdf.py)
    # the tip's holds; the root's hold locks the root's prismatic joints
    holds = [plant.AddBallConstraint(arms[RIGHT], p_hand, bar, np.zeros(3)) for bar in bar_bodies]
    plant.Finalize()
    _check_ladder_coordinates(plant)
    interface = builder.AddNamedSystem("ladder_interface", LadderInterface(params, [a.index() for a in arms]))
    builder.Connect(plant.get_state_output_port(), interface.GetInputPort("plant_state"))
    actuation = plant.get_actuation_input_port()
    if interface_actuates:
        builder.Connect(interface.GetOutputPort("actuation"), actuation)
        actuation = None
    jaw, applied = interface.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port()
    extra = None
    if external_forces:
        mux = builder.AddNamedSystem("spatial_forces_mux", ExternallyAppliedSpatialForceMultiplexer(2))
        builder.Connect(jaw, mux.get_input_port(0))
        builder.Connect(mux.get_output_port(), applied)
        extra = mux.get_input_port(1)
    else:
        builder.Connect(jaw, applied)
    return LadderPlant(
        plant, scene_graph, interface, params, ladder, positions, holds, arms, extra, actuation
    )


def _check_ladder_coordinates(plant: MultibodyPlant) -> None:
    names = (*ROOT_JOINTS, "shoulder_left", "shoulder_right")
    order = [plant.GetJointByName(n).position_start() for n in names]
    vorder = [plant.GetJointByName(n).velocity_start() for n in names]
    act = plant.MakeActuationMatrix()
    expected_act = np.zeros((5, 2))
    expected_act[3, 0] = expected_act[4, 1] = 1.0
    if order != list(range(5)) or vorder != list(range(5)) or not np.array_equal(act, expected_act):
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
):
    """A diagram of the ladder plant alone: inputs ``u`` (physical shoulder torques) and ``jaw_forces``,
    output ``state`` (the physical ladder state). Returns (diagram, ladder_plant).

    Every hold constraint is active in a new context (Drake's default): set them with
    :meth:`LadderPlant.set_holds`.
    """
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    builder.ExportInput(lp.torque_port, "u")
    builder.ExportInput(lp.jaw_forces_port, "jaw_forces")
    builder.ExportOutput(lp.ladder_state_port, "state")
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


def nearest_bar(bar_positions, p) -> tuple[int, float]:
    """(index, distance in m) of the bar axis nearest the point ``p`` (world x, z)."""
    d = np.hypot(*(np.asarray(bar_positions, float) - np.asarray(p, float)).T)
    i = int(np.argmin(d))
    return i, float(d[i])


def reroot_state(params: RobotParams, x_ladder) -> np.ndarray:
    """The ladder state of the same robot with its arms' labels exchanged (based at the other hand).

    [p_R, S q, v_R, S v] with S = :func:`~brach_drake.kinematics.swap_roles` on [q1_L, q_sl, q_sr] and
    p_R, v_R the right hand's position and velocity (:func:`hand_positions`, :func:`hand_velocities`): an
    exact involution (the robot is symmetric). Compiled (the ladder interface computes it at every step
    while the right hand is the root); the same operations as those functions, bit for bit.
    """
    x = np.asarray(x_ladder, float)
    if x.shape != (NUM_STATES,):
        raise ValueError(f"ladder state must have shape ({NUM_STATES},), got {x.shape}")
    out = np.empty(NUM_STATES)
    reroot_kernel(params.arm_length_m, x, out)
    return out


_K_HAND, _K_Q1, _K_HAND_V, _K_V1 = (LADDER_STATE.slice(f).start for f in ("hand_left", "q1_left",
                                                                          "hand_left_velocity", "v1_left"))


@njit(cache=True)
def reroot_kernel(arm_length, x, out):
    """:func:`reroot_state` of ``x`` into ``out`` (compiled; for compiled callers and the fused core)."""
    # hand_positions / hand_velocities' right hand (kinematics.hand_position, _hand_velocity) and swap_roles,
    # written out in their order of operations
    q0, q1, q2 = x[_K_Q1], x[_K_Q1 + 1], x[_K_Q1 + 2]
    v0, v1, v2 = x[_K_V1], x[_K_V1 + 1], x[_K_V1 + 2]
    s, w = q0 + q1 + q2, v0 + v1 + v2
    out[_K_HAND] = x[_K_HAND] + (arm_length * math.sin(q0) - arm_length * math.sin(s))
    out[_K_HAND + 1] = x[_K_HAND + 1] + (arm_length * -math.cos(q0) - arm_length * -math.cos(s))
    out[_K_HAND_V] = x[_K_HAND_V] + (arm_length * math.cos(q0) * v0 - arm_length * math.cos(s) * w)
    out[_K_HAND_V + 1] = x[_K_HAND_V + 1] + (arm_length * math.sin(q0) * v0 - arm_length * math.sin(s) * w)
    out[_K_Q1], out[_K_Q1 + 1], out[_K_Q1 + 2] = s, -q2, -q1
    out[_K_V1], out[_K_V1 + 1], out[_K_V1 + 2] = w, -v2, -v1


def hand_positions(params: RobotParams, x_ladder) -> np.ndarray:
    """(2, 2) world (x, z) of the left (row 0) and right (row 1) gripper centres from a ladder state."""
    x_ladder = np.asarray(x_ladder, float)
    left = x_ladder[_HAND]
    right = left + hand_position(params, x_ladder[_QS])
    return np.array((left, right))


def hand_velocities(params: RobotParams, x_ladder) -> np.ndarray:
    """(2, 2) world velocities (m/s) of the left and right gripper centres."""
    x_ladder = np.asarray(x_ladder, float)
    left = x_ladder[_HAND_V]
    right = left + _hand_velocity(params, x_ladder[_QS], x_ladder[_VS])
    return np.array((left, right))


def swing_state(x_ladder, holding_hand: int, branch=None) -> np.ndarray:
    """Swing-coordinate state [q1, q2, q3, v1, v2, v3] of the ladder state ``x_ladder`` for ``holding_hand``.

    With ``branch`` (a reference q, e.g. a plan's q0) the angles are wrapped to within pi of it
    (``wrap_to_branch()``). The first part of :func:`ladder_to_swing`, for callers that need no hand
    position (the sequencer, at every sample).
    """
    hand = _check_hand(holding_hand)
    x_ladder = np.asarray(x_ladder, float)
    if x_ladder.shape != (NUM_STATES,):
        raise ValueError(f"ladder state must have shape ({NUM_STATES},), got {x_ladder.shape}")
    x_left = np.concatenate([x_ladder[_QS], x_ladder[_VS]])
    x_sw = x_left if hand == 0 else swap_roles(x_left)
    if branch is not None:
        x_sw[_Q] = wrap_to_branch(x_sw[_Q], np.asarray(branch, float))
    return x_sw


def ladder_to_swing(
    params: RobotParams, x_ladder, holding_hand: int, branch=None
) -> tuple[np.ndarray, np.ndarray]:
    """Swing-coordinate state [q1, q2, q3, v1, v2, v3] for ``holding_hand`` and the holding hand's (x, z).

    The swing coordinates put the holding hand at the origin (its bar, when it holds). With ``branch`` (a
    reference q, e.g. a plan's q0) the angles are wrapped to within pi of it (``wrap_to_branch()``).
    """
    x_sw = swing_state(x_ladder, holding_hand, branch)
    return x_sw, hand_positions(params, x_ladder)[holding_hand]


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
        p_left = p + hand_position(params, x_swing[_Q])
        v_left = _hand_velocity(params, x_swing[_Q], x_swing[_V])
    return LADDER_STATE.zeros(
        hand_left=p_left, q_swing=x_left[_Q], hand_left_velocity=v_left, v_swing=x_left[_V]
    )


def swing_torque_to_actuation(u_swing, holding_hand: int) -> np.ndarray:
    """Shoulder torques [tau_shoulder_left, tau_shoulder_right] (N m) from swing-model torques [tau2, tau3].

    With the left hand holding they are the same. With the right hand holding, q = S q_left (swap_roles), so
    generalized forces map by S^T: [0, tau2, tau3] -> [0, -tau3, -tau2] (the wrist stays passive).
    """
    hand = _check_hand(holding_hand)
    u = np.asarray(u_swing, float)
    return u.copy() if hand == 0 else np.array([-u[1], -u[0]])


__all__ = [
    "HANDS",
    "LEFT",
    "RIGHT",
    "LADDER_STATE",
    "JAW_FORCES",
    "LadderInterface",
    "LadderPlant",
    "add_ladder_plant",
    "add_robot_and_bars",
    "plant_actuation",
    "reroot_state",
    "nearest_bar",
    "ROOT_JOINTS",
    "build_ladder_diagram",
    "hand_positions",
    "hand_velocities",
    "ladder_to_swing",
    "swing_state",
    "swing_to_ladder",
    "swing_torque_to_actuation",
    "NUM_STATES",
    "NUM_POSITIONS",
    "DEFAULT_TIME_STEP_S",
]
