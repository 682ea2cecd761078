"""The swing model: the robot as a three-link manipulator pinned at the holding bar (paper, Sec. III).

The holding hand's gripper centre is joined to the bar (the world origin) by a passive revolute joint q1
(the wrist); the shoulders q2, q3 are actuated, so B = [[0, 0], [1, 0], [0, 1]]. The plant is a continuous
MultibodyPlant parsed from the generated SDF, in double and AutoDiffXd. Equation (1) of the paper,

    M(q) qdd + C(q, qd) + G(q) = B u,

maps to Drake as M = CalcMassMatrix, C = CalcBiasTerm (Coriolis, centrifugal; no gravity) and
G = -CalcGravityGeneralizedForces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    AutoDiffXd,
    DiagramBuilder,
    InitializeAutoDiff,
    JacobianWrtVariable,
    MultibodyPlant,
    Parser,
    RevoluteJoint,
    Simulator,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

from .layout import SWING_STATE
from .params import GRAVITY_MPS2, RobotParams
from .sdf import bar_sdf, robot_sdf

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")

B_ACTUATION = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
"""The paper's B: torques act on the shoulders q2, q3; the wrist q1 is passive."""


def add_swing_robot(plant: MultibodyPlant, params: RobotParams, with_bar: bool = False) -> None:
    """Parse the robot into ``plant`` and pin its left gripper centre to the world origin by the wrist q1.

    With ``with_bar`` a bar model (visual only) is welded at the origin too.
    """
    parser = Parser(plant)
    parser.AddModelsFromString(robot_sdf(params), "sdf")
    plant.AddJoint(
        RevoluteJoint("wrist", plant.world_frame(), plant.GetFrameByName("hand_left"), [0.0, -1.0, 0.0])
    )
    if with_bar:
        parser.SetAutoRenaming(True)
        (bar,) = parser.AddModelsFromString(bar_sdf(params.bar_radius_m), "sdf")
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bar", bar))
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -GRAVITY_MPS2])


def make_swing_plant(params: RobotParams) -> MultibodyPlant:
    """A finalized continuous-time swing-model plant (no SceneGraph) with q = [q1, q2, q3]."""
    plant = MultibodyPlant(time_step=0.0)
    add_swing_robot(plant, params)
    plant.Finalize()
    check_swing_coordinates(plant)
    return plant


def check_swing_coordinates(plant: MultibodyPlant) -> None:
    order = [plant.GetJointByName(n).position_start() for n in ("wrist", "shoulder_left", "shoulder_right")]
    if order != [0, 1, 2] or not np.array_equal(plant.MakeActuationMatrix(), B_ACTUATION):
        raise RuntimeError(f"swing plant coordinates are not [q1, q2, q3] (got {order}); the model changed")


@dataclass(frozen=True)
class SwingModel:
    """M, C, G, hand kinematics and dynamics of the swing model of ``params``.

    Every method accepts float arrays, or AutoDiffXd (dtype=object) arrays for derivatives.
    States are x = [q1, q2, q3, v1, v2, v3] (rad, rad/s); controls u = [tau2, tau3] (N m).
    """

    params: RobotParams

    def __post_init__(self) -> None:
        plant = make_swing_plant(self.params)
        plant_ad = plant.ToAutoDiffXd()
        object.__setattr__(self, "plant", plant)
        object.__setattr__(self, "plant_ad", plant_ad)
        object.__setattr__(self, "_contexts", {float: plant.CreateDefaultContext(),
                                               AutoDiffXd: plant_ad.CreateDefaultContext()})

    # -- plumbing -------------------------------------------------------------------------------
    def _set(self, q, v=None):
        q = np.asarray(q)
        if q.shape != (3,):
            raise ValueError(f"q must have shape (3,) = [q1, q2, q3], got {q.shape}")
        is_ad = q.dtype == object or (v is not None and np.asarray(v).dtype == object)
        plant = self.plant_ad if is_ad else self.plant
        context = self._contexts[AutoDiffXd if is_ad else float]
        if is_ad:
            q = _as_autodiff(q)
        plant.SetPositions(context, q)
        if v is not None:
            v = np.asarray(v)
            if v.shape != (3,):
                raise ValueError(f"v must have shape (3,), got {v.shape}")
            plant.SetVelocities(context, _as_autodiff(v) if is_ad else v)
        else:
            plant.SetVelocities(context, _as_autodiff(np.zeros(3)) if is_ad else np.zeros(3))
        return plant, context

    def _hand_frame(self, plant):
        return plant.GetFrameByName("hand_right")

    # -- equation (1) terms ---------------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), 3x3 (kg m^2)."""
        plant, context = self._set(q)
        return plant.CalcMassMatrix(context)

    def bias(self, q, v) -> np.ndarray:
        """C(q, v) of equation (1): Coriolis and centrifugal generalized forces, without gravity (N m)."""
        plant, context = self._set(q, v)
        return plant.CalcBiasTerm(context)

    def gravity(self, q) -> np.ndarray:
        """G(q) on the left of equation (1) (N m): minus Drake's gravity generalized forces."""
        plant, context = self._set(q)
        return -plant.CalcGravityGeneralizedForces(context)

    # -- hand kinematics ------------------------------------------------------------------------
    def hand_position(self, q) -> np.ndarray:
        """World (x, z) of the swing hand's gripper centre (m); the holding bar is the origin."""
        plant, context = self._set(q)
        p = plant.CalcPointsPositions(context, self._hand_frame(plant), np.zeros(3), plant.world_frame())
        return p[[0, 2], 0]

    def hand_jacobian(self, q) -> np.ndarray:
        """J = d FK / d q, 2x3: the swing hand's (x, z) velocity per joint rate."""
        plant, context = self._set(q)
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, self._hand_frame(plant), np.zeros(3),
            plant.world_frame(), plant.world_frame(),
        )
        return J[[0, 2], :]

    def hand_jacobian_dot_times_v(self, q, v) -> np.ndarray:
        """Jdot(q, v) v, the 2-vector of the hand's bias acceleration (m/s^2)."""
        plant, context = self._set(q, v)
        a = plant.CalcBiasTranslationalAcceleration(
            context, JacobianWrtVariable.kV, self._hand_frame(plant), np.zeros(3),
            plant.world_frame(), plant.world_frame(),
        )
        return a[[0, 2], 0]

    # -- dynamics ------------------------------------------------------------------------------
    def accelerations(self, q, v, u) -> np.ndarray:
        """qdd = M^-1 (B u - C - G) (rad/s^2)."""
        plant, context = self._set(q, v)
        M = plant.CalcMassMatrix(context)
        rhs = B_ACTUATION @ np.asarray(u) - plant.CalcBiasTerm(context) + plant.CalcGravityGeneralizedForces(
            context
        )
        if M.dtype == object:
            return _solve_autodiff(M, rhs)
        return np.linalg.solve(M, rhs)

    def dynamics(self, x, u) -> np.ndarray:
        """xdot = f(x, u) = [v; M^-1 (B u - C - G)] for x = [q; v]."""
        x = np.asarray(x)
        u = np.asarray(u)
        if x.shape != (6,) or u.shape != (2,):
            raise ValueError(
                f"dynamics: x must have shape (6,) and u shape (2,), got {x.shape} and {u.shape}"
            )
        q, v = x[_Q], x[_V]
        return np.concatenate([v, self.accelerations(q, v, u)])

    def dynamics_jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(df/dx 6x6, df/du 6x2) at (x, u), exact, from Drake's AutoDiffXd."""
        xu = InitializeAutoDiff(np.concatenate([np.asarray(x, float), np.asarray(u, float)])).ravel()
        f = self.dynamics(xu[:6], xu[6:])
        D = np.vstack([fi.derivatives() if fi.derivatives().size else np.zeros(8) for fi in f])
        return D[:, :6], D[:, 6:]

    def energy(self, x) -> float:
        """Kinetic plus potential energy (J), potential zero at the holding bar's height."""
        plant, context = self._set(np.asarray(x)[_Q], np.asarray(x)[_V])
        return plant.CalcKineticEnergy(context) + plant.CalcPotentialEnergy(context)


def _as_autodiff(a: np.ndarray) -> np.ndarray:
    if a.dtype == object:
        return a
    return np.array([AutoDiffXd(float(ai)) for ai in a], dtype=object)


def _solve_autodiff(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve M x = b for a small AutoDiffXd system by Gaussian elimination (M is SPD: no pivoting)."""
    n = M.shape[0]
    A = M.copy()
    y = b.copy()
    for k in range(n):
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            A[i, k:] = A[i, k:] - f * A[k, k:]
            y[i] = y[i] - f * y[k]
    out = np.empty(n, dtype=object)
    for i in reversed(range(n)):
        acc = y[i]
        for j in range(i + 1, n):
            acc = acc - A[i, j] * out[j]
        out[i] = acc / A[i, i]
    return out


def build_swing_diagram(params: RobotParams, meshcat=None):
    """A diagram of the swing model with a SceneGraph (and a Meshcat visualizer if ``meshcat`` is given).

    Returns (diagram, plant, scene_graph). The plant's actuation input is exported as ``u`` (N m).
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_swing_robot(plant, params, with_bar=True)
    plant.Finalize()
    check_swing_coordinates(plant)
    builder.ExportInput(plant.get_actuation_input_port(), "u")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    if meshcat is not None:
        from pydrake.all import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    return builder.Build(), plant, scene_graph


@dataclass(frozen=True)
class PassiveSwing:
    """Result of a zero-torque swing: times (s), states (N, 6) and the swing hand's path (N, 2)."""

    t: np.ndarray
    x: np.ndarray
    hand: np.ndarray


def simulate_passive_swing(model: SwingModel, q0, duration_s: float, dt_s: float = 1e-3) -> PassiveSwing:
    """Integrate the zero-torque swing from rest at ``q0`` with Drake's error-controlled integrator."""
    if not (duration_s > 0 and dt_s > 0):
        raise ValueError(f"duration_s = {duration_s}, dt_s = {dt_s}: both must be > 0")
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(context, np.zeros(2))
    plant.SetPositions(context, np.asarray(q0, float))
    simulator = Simulator(plant, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    ts = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    xs = np.empty((len(ts), 6))
    for i, t in enumerate(ts):
        simulator.AdvanceTo(t)
        xs[i] = plant.GetPositionsAndVelocities(context)
    hand = np.array([model.hand_position(x[_Q]) for x in xs])
    return PassiveSwing(ts, xs, hand)


__all__ = [
    "B_ACTUATION", "SwingModel", "PassiveSwing", "add_swing_robot", "build_swing_diagram",
    "check_swing_coordinates",
    "free_fall_time", "make_swing_plant", "simulate_passive_swing",
]


def free_fall_time(
    params: RobotParams,
    spacing: float,
    height: float = 0.0,
    previous_bar: tuple[float, float] | None = None,
    model: SwingModel | None = None,
) -> float:
    """T_freefall: time (s) for the swing hand, released at rest from q0 with zero torque, to reach its
    lowest point (the first minimum of its height). The paper plans each swing over T = 2 T_freefall.
    """
    from .kinematics import swing_configurations

    model = model or SwingModel(params)
    q0, _ = swing_configurations(params, spacing, height, previous_bar)
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(context, np.zeros(2))
    plant.SetPositions(context, q0)
    simulator = Simulator(plant, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    dt = 1e-3
    # Generous: two small-swing periods of an arm.
    t_max = 4.0 * np.pi * np.sqrt(2.0 * params.arm_length_m / GRAVITY_MPS2)
    zdot_prev, t = 0.0, 0.0
    while t < t_max:
        t += dt
        simulator.AdvanceTo(t)
        x = plant.GetPositionsAndVelocities(context)
        zdot = (model.hand_jacobian(x[_Q]) @ x[_V])[1]
        if zdot_prev < 0.0 <= zdot:
            # Linear interpolation of the zero crossing of the hand's vertical velocity.
            return float(t - dt + dt * (-zdot_prev) / (zdot - zdot_prev))
        zdot_prev = zdot
    raise RuntimeError(f"the passive swing from q0 = {q0} never reached a lowest point in {t_max:.2f} s")
