"""The paper's tracking controller u = u_config + alpha u_task, and one tracked swing of a swing-model plant.

:func:`add_tracking_controller` wires a :class:`SwingReference`, a :class:`CascadedPid` and (for alpha != 0)
a :class:`TaskSpaceIol` into a builder between any state output (the plant's, or a sensor model's) and any
actuation input (the plant's, or a delay's). alpha u_task enters the PID's ``u_add`` port, so the sum is
saturated once and the PID's anti-windup sees the saturation of the total torque, exactly like the
firmware's law (``embedded/firmware/controller_defaults.h``).

:func:`simulate_tracked_swing` builds a continuous (or discrete) swing-model MultibodyPlant of the *plant's*
parameters, a controller with its own model (model mismatch), optional pushes and sensor imperfections, and
returns a :class:`TrackingResult`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, OutputPort, PortDataType
from pydrake.systems.primitives import Gain, LogVectorOutput, VectorLogSink

from ..disturbance import Push, SensorOptions, SpatialForceDisturbance, add_actuator_delay, add_sensor_chain
from ..kinematics import hand_position
from ..model import SwingModel, _check_coordinates, add_swing_robot
from ..params import RobotParams
from .iol import IolParams, TaskSpaceIol
from .pid import CascadedPid, CascadedPidParams, _check_gain
from .reference import ReferenceTrajectories, SwingReference

__all__ = [
    "TrackingSubsystems",
    "add_tracking_controller",
    "TrackedSwingParts",
    "build_tracked_swing_diagram",
    "TrackingResult",
    "simulate_tracked_swing",
    "scaled_pid_params",
    "DisturbanceExperiment",
    "run_disturbance_experiment",
]


@dataclass(frozen=True)
class TrackingSubsystems:
    """The tracking controller's systems inside the caller's builder (``iol``/``alpha_gain`` None if
    alpha = 0)."""

    reference: SwingReference
    pid: CascadedPid
    iol: TaskSpaceIol | None
    alpha_gain: Gain | None
    alpha: float

    @property
    def torque_output_port(self) -> OutputPort:
        return self.pid.GetOutputPort("torque")


_LAYOUT = {6: "x = [q1, q2, q3, v1, v2, v3]", 2: "u = [tau2, tau3]"}


def _describe(port) -> str:
    return f"'{port.get_system().get_name()}.{port.get_name()}'"


def _check_port(port, kind, size: int, what: str) -> None:
    if not isinstance(port, kind):
        raise ValueError(
            f"add_tracking_controller: {what} must be a pydrake {kind.__name__}, got {type(port).__name__}"
        )
    if port.get_data_type() != PortDataType.kVectorValued or port.size() != size:
        raise ValueError(
            f"add_tracking_controller: {what} {_describe(port)} has size {port.size()}; expected a "
            f"vector port of size {size} ({_LAYOUT[size]})"
        )


def _in_builder(builder: DiagramBuilder, port) -> bool:
    system = port.get_system()
    return any(s is system for s in builder.GetSystems())


def add_tracking_controller(
    builder: DiagramBuilder,
    plant_state_port: OutputPort,
    actuation_port: InputPort,
    controller_model: SwingModel,
    plan,
    alpha: float = 0.0,
    pid_params: CascadedPidParams | None = None,
    iol_params: IolParams | None = None,
    name_prefix: str = "",
) -> TrackingSubsystems:
    """Add u = u_config + alpha u_task (paper, Sec. V-A) tracking ``plan`` and connect it.

    Args:
        plant_state_port: output port of size 6 with x = [q, v] in swing coordinates.
        actuation_port: an unconnected input port of size 2 for [tau2, tau3] (N m).
        controller_model: the controller's own SwingModel (may differ from the simulated plant).
        plan: a SwingPlan, or ReferenceTrajectories.
        alpha: weight of the task-space term (>= 0; 0 leaves u_config alone, as the paper's baseline).
    Raises ValueError at build time for wrong port types/sizes, a port already driven, foreign ports,
    a wrong model type, or invalid gains or alpha.
    """
    if not isinstance(builder, DiagramBuilder):
        raise ValueError(
            f"add_tracking_controller: builder must be a DiagramBuilder, got {type(builder).__name__}"
        )
    _check_port(plant_state_port, OutputPort, 6, "plant_state_port")
    _check_port(actuation_port, InputPort, 2, "actuation_port")
    for port, what in ((plant_state_port, "plant_state_port"), (actuation_port, "actuation_port")):
        if not _in_builder(builder, port):
            raise ValueError(
                f"add_tracking_controller: {what} {_describe(port)} belongs to a system "
                "that is not in this builder"
            )
    if builder.IsConnectedOrExported(actuation_port):
        raise ValueError(
            f"add_tracking_controller: actuation_port {_describe(actuation_port)} is "
            "already connected or exported; the controller must be its only driver"
        )
    if not isinstance(controller_model, SwingModel):
        raise ValueError(
            f"add_tracking_controller: controller_model must be a SwingModel, got "
            f"{type(controller_model).__name__}"
        )
    _check_gain("add_tracking_controller", "alpha", alpha)
    pid_params = pid_params or CascadedPidParams()
    if not isinstance(pid_params, CascadedPidParams):
        raise ValueError(
            f"add_tracking_controller: pid_params must be a CascadedPidParams, got {pid_params!r}"
        )
    reference = plan if isinstance(plan, ReferenceTrajectories) else ReferenceTrajectories.from_plan(plan)

    ref = builder.AddNamedSystem(f"{name_prefix}reference", SwingReference(reference))
    pid = builder.AddNamedSystem(f"{name_prefix}cascaded_pid", CascadedPid(pid_params))
    builder.Connect(plant_state_port, pid.GetInputPort("state"))
    builder.Connect(ref.GetOutputPort("q_desired"), pid.GetInputPort("q_desired"))
    builder.Connect(ref.GetOutputPort("v_desired"), pid.GetInputPort("v_desired"))
    if pid_params.feedforward:
        builder.Connect(ref.GetOutputPort("u_desired"), pid.GetInputPort("u_feedforward"))
    iol = gain = None
    if alpha != 0.0:
        iol = builder.AddNamedSystem(
            f"{name_prefix}task_space_iol", TaskSpaceIol(controller_model, iol_params)
        )
        builder.Connect(plant_state_port, iol.GetInputPort("state"))
        for name in ("p_desired", "pdot_desired", "pddot_desired"):
            builder.Connect(ref.GetOutputPort(name), iol.GetInputPort(name))
        gain = builder.AddNamedSystem(f"{name_prefix}alpha", Gain(float(alpha), 2))
        builder.Connect(iol.GetOutputPort("u_task"), gain.get_input_port())
        builder.Connect(gain.get_output_port(), pid.GetInputPort("u_add"))
    builder.Connect(pid.GetOutputPort("torque"), actuation_port)
    return TrackingSubsystems(ref, pid, iol, gain, float(alpha))


def scaled_pid_params(
    robot: RobotParams, base: CascadedPidParams | None = None, base_robot: RobotParams | None = None
) -> CascadedPidParams:
    """``base`` (default: the firmware's defaults, tuned for the paper's robot) rescaled to ``robot``.

    The inner loop's gains scale with the shoulders' inertia, the ratio of trace(M[1:, 1:]) at q = 0
    (the actuated block of the mass matrix); the torque limit with the gravity torque scale, the ratio of
    total mass x arm length. The outer loop (a velocity command) is kept. For the 9 kg disturbance robot:
    x34.5 gains, 12.1 N m (a GM6020 scaled x10.1).
    """
    from ..params import PAPER_ROBOT

    base = base or CascadedPidParams()
    base_robot = base_robot or PAPER_ROBOT

    def shoulder_inertia(p: RobotParams) -> float:
        return float(np.trace(SwingModel(p).mass_matrix(np.zeros(3))[1:, 1:]))

    inertia_ratio = shoulder_inertia(robot) / shoulder_inertia(base_robot)
    torque_ratio = (robot.total_mass_kg * robot.arm_length_m) / (
        base_robot.total_mass_kg * base_robot.arm_length_m
    )
    return base.scaled_for_inertia(inertia_ratio, torque_ratio)


@dataclass(frozen=True)
class TrackedSwingParts:
    """Named subsystems of :func:`build_tracked_swing_diagram`."""

    plant: MultibodyPlant
    controller: TrackingSubsystems
    disturbance: SpatialForceDisturbance | None
    state_log: VectorLogSink
    torque_log: VectorLogSink
    u_config_log: VectorLogSink
    u_task_log: VectorLogSink | None


def build_tracked_swing_diagram(
    plant_params: RobotParams,
    plan,
    controller_model: SwingModel | RobotParams | None = None,
    alpha: float = 0.0,
    pid_params: CascadedPidParams | None = None,
    iol_params: IolParams | None = None,
    pushes: tuple[Push, ...] = (),
    sensors: SensorOptions | None = None,
    time_step_s: float = 0.0,
    log_period_s: float = 1e-3,
) -> tuple[Diagram, TrackedSwingParts]:
    """A swing-model plant of ``plant_params`` (holding hand pinned at the origin) under the tracking
    controller, with pushes on the plant and sensor/actuator imperfections between plant and controller.

    ``controller_model`` defaults to the exact model ``SwingModel(plant_params)``.
    """
    if not isinstance(plant_params, RobotParams):
        raise ValueError(
            f"build_tracked_swing_diagram: plant_params must be RobotParams, got {plant_params!r}"
        )
    if not (time_step_s == 0.0 or time_step_s > 0):
        raise ValueError(f"build_tracked_swing_diagram: time_step_s = {time_step_s!r}: 0 (continuous) or > 0")
    if controller_model is None:
        controller_model = SwingModel(plant_params)
    elif isinstance(controller_model, RobotParams):
        controller_model = SwingModel(controller_model)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=time_step_s)
    add_swing_robot(plant, plant_params)
    plant.Finalize()
    _check_coordinates(plant)
    disturbance = None
    if pushes:
        disturbance = builder.AddNamedSystem("disturbance", SpatialForceDisturbance(plant, pushes))
        builder.Connect(disturbance.get_output_port(), plant.get_applied_spatial_force_input_port())
    sensors = sensors or SensorOptions()
    state_port = add_sensor_chain(builder, plant.get_state_output_port(), sensors)
    actuation = add_actuator_delay(builder, plant.get_actuation_input_port(), sensors)
    ctrl = add_tracking_controller(
        builder, state_port, actuation, controller_model, plan, alpha, pid_params, iol_params
    )
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, log_period_s)
    torque_log = LogVectorOutput(ctrl.pid.GetOutputPort("torque"), builder, log_period_s)
    u_config_log = LogVectorOutput(ctrl.pid.GetOutputPort("u_config"), builder, log_period_s)
    u_task_log = (
        None if ctrl.iol is None else LogVectorOutput(ctrl.iol.GetOutputPort("u_task"), builder, log_period_s)
    )
    diagram = builder.Build()
    return diagram, TrackedSwingParts(
        plant, ctrl, disturbance, state_log, torque_log, u_config_log, u_task_log
    )


@dataclass(frozen=True)
class TrackingResult:
    """One tracked swing, sampled every log period (SI units).

    Attributes:
        t (n,), x (n, 6): plant states; u (n, 2): the commanded (saturated) torque; u_config, u_task (n, 2):
        the two terms (u_task zero when alpha = 0); x_desired (n, 6); hand, hand_desired (n, 2): the swing
        hand's world (x, z); hand_error (n, 2) = hand_desired - hand (the paper's y); target_bar (2,);
        torque_limit_nm (inf without limit); wall_time_s.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_config: np.ndarray
    u_task: np.ndarray
    x_desired: np.ndarray
    hand: np.ndarray
    hand_desired: np.ndarray
    hand_error: np.ndarray
    target_bar: np.ndarray
    alpha: float
    torque_limit_nm: float
    wall_time_s: float

    @property
    def error_norm_m(self) -> np.ndarray:
        return np.linalg.norm(self.hand_error, axis=1)

    @property
    def max_error_m(self) -> float:
        return float(self.error_norm_m.max())

    @property
    def final_error_m(self) -> float:
        """|p_d(T) - p(T)| at the last sample."""
        return float(self.error_norm_m[-1])

    @property
    def final_error_x_m(self) -> float:
        return float(self.hand_error[-1, 0])

    @property
    def final_error_z_m(self) -> float:
        return float(self.hand_error[-1, 1])

    @property
    def final_bar_distance_m(self) -> float:
        """Distance of the swing hand from the target bar's axis at the last sample."""
        return float(np.linalg.norm(self.hand[-1] - self.target_bar))

    @property
    def peak_torque_nm(self) -> float:
        return float(np.abs(self.u).max())

    def summary(self) -> dict:
        return {
            "max_error_m": self.max_error_m,
            "final_error_m": self.final_error_m,
            "final_error_x_m": self.final_error_x_m,
            "final_error_z_m": self.final_error_z_m,
            "final_bar_distance_m": self.final_bar_distance_m,
            "peak_torque_nm": self.peak_torque_nm,
            "alpha": self.alpha,
        }


def simulate_tracked_swing(
    plant_params: RobotParams,
    plan,
    controller_model: SwingModel | RobotParams | None = None,
    alpha: float = 0.0,
    pid_params: CascadedPidParams | None = None,
    iol_params: IolParams | None = None,
    pushes: tuple[Push, ...] = (),
    sensors: SensorOptions | None = None,
    time_step_s: float = 0.0,
    duration_s: float | None = None,
    x0=None,
    log_period_s: float = 1e-3,
    accuracy: float = 1e-6,
) -> TrackingResult:
    """Build (see :func:`build_tracked_swing_diagram`) and simulate one swing from ``x0`` (default: the
    plan's initial state, at rest on the previous bar) for ``duration_s`` (default the plan's T)."""
    diagram, parts = build_tracked_swing_diagram(
        plant_params,
        plan,
        controller_model,
        alpha,
        pid_params,
        iol_params,
        pushes,
        sensors,
        time_step_s,
        log_period_s,
    )
    ctrl = parts.controller
    reference = ctrl.reference.reference
    T = reference.duration_s if duration_s is None else float(duration_s)
    if not T > 0:
        raise ValueError(f"simulate_tracked_swing: duration_s = {duration_s!r} must be > 0")
    x0 = reference.x0 if x0 is None else np.asarray(x0, float)
    if x0.shape != (6,):
        raise ValueError(f"simulate_tracked_swing: x0 must have shape (6,), got {x0.shape}")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    parts.plant.SetPositionsAndVelocities(parts.plant.GetMyMutableContextFromRoot(context), x0)
    if time_step_s == 0.0:
        simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(T)
    wall = time.perf_counter() - start

    def data(log):
        return log.FindLog(context).data().T

    logs = [parts.state_log, parts.torque_log, parts.u_config_log] + (
        [] if parts.u_task_log is None else [parts.u_task_log]
    )
    t = parts.state_log.FindLog(context).sample_times()
    series = [data(log) for log in logs]
    if t[-1] < T - 1e-9:  # the log period does not divide T: add the state at T
        t = np.append(t, T)
        sources = [
            parts.plant.get_state_output_port(),
            ctrl.pid.GetOutputPort("torque"),
            ctrl.pid.GetOutputPort("u_config"),
        ] + ([] if ctrl.iol is None else [ctrl.iol.GetOutputPort("u_task")])
        series = [
            np.vstack([s, port.Eval(port.get_system().GetMyContextFromRoot(context))])
            for s, port in zip(series, sources, strict=True)
        ]
    x, u, u_config = series[:3]
    u_task = np.zeros_like(u) if ctrl.iol is None else series[3]
    ref = reference.sample(t)
    hand = hand_position(plant_params, x[:, :3].T).T
    hand_d = ref["p"]
    pid_params = parts.controller.pid.params
    return TrackingResult(
        t=t,
        x=x,
        u=u,
        u_config=u_config,
        u_task=u_task,
        x_desired=np.hstack([ref["q"], ref["v"]]),
        hand=hand,
        hand_desired=hand_d,
        hand_error=hand_d - hand,
        target_bar=reference.target_bar,
        alpha=parts.controller.alpha,
        torque_limit_nm=pid_params.tau_max,
        wall_time_s=wall,
    )


@dataclass(frozen=True)
class DisturbanceExperiment:
    """The paper's disturbance experiment (Sec. V-B): a 20 N push along +z on the swing hand from 0.078 s
    to 0.178 s of the 9 kg robot's swing, tracked by u_config alone and by u_config + alpha u_task.

    ``pid_params`` None: :func:`scaled_pid_params` of ``robot`` (x34.5 inner-loop gains, 12.1 N m limit).
    The IOL gains are stiffer than the firmware's defaults (Kp 400 1/s^2, Kd 40 1/s: critically damped at
    20 rad/s), so that u_task dominates the PID's pull back to the joint references at the end.
    """

    robot: RobotParams | None = None
    spacing_m: float | None = None
    force_n: tuple[float, float, float] = (0.0, 0.0, 20.0)
    start_s: float = 0.078
    end_s: float = 0.178
    alpha: float = 1.0
    pid_params: CascadedPidParams | None = None
    iol_params: IolParams = IolParams(kp=400.0, kd=40.0)
    time_step_s: float = 0.0

    def resolved(self) -> DisturbanceExperiment:
        from ..params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M

        robot = self.robot or DISTURBANCE_ROBOT
        return DisturbanceExperiment(
            robot,
            DISTURBANCE_SPACING_M if self.spacing_m is None else self.spacing_m,
            self.force_n,
            self.start_s,
            self.end_s,
            self.alpha,
            self.pid_params or scaled_pid_params(robot),
            self.iol_params,
            self.time_step_s,
        )

    @property
    def pushes(self) -> tuple[Push, ...]:
        return (Push(self.start_s, self.end_s - self.start_s, self.force_n),)


def run_disturbance_experiment(experiment: DisturbanceExperiment | None = None, plan=None) -> dict:
    """Plan the swing (unless ``plan`` is given) and run both controllers on it.

    Returns {"config_only": TrackingResult, "config_plus_task": TrackingResult, "plan": plan,
    "experiment": the resolved DisturbanceExperiment}.
    """
    exp = (experiment or DisturbanceExperiment()).resolved()
    if plan is None:
        from ..planning import plan_swing

        plan = plan_swing(exp.robot, exp.spacing_m)
    common = dict(
        pid_params=exp.pid_params, iol_params=exp.iol_params, pushes=exp.pushes, time_step_s=exp.time_step_s
    )
    return {
        "config_only": simulate_tracked_swing(exp.robot, plan, alpha=0.0, **common),
        "config_plus_task": simulate_tracked_swing(exp.robot, plan, alpha=exp.alpha, **common),
        "plan": plan,
        "experiment": exp,
    }
