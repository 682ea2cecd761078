"""One tracked swing of a swing-model plant, and the paper's disturbance experiment.

:func:`build_tracked_swing_diagram` builds a continuous (or discrete) swing-model MultibodyPlant of the
*plant's* parameters, optional pushes, and the controller chain
(:func:`brach_drake.control.chain.add_controller_chain`: sensors, estimator, a swing controller chosen by
name, the actuator delay) with its own model (model mismatch), driven by a
:class:`~brach_drake.control.reference.SwingClock`. :func:`simulate_tracked_swing` runs it with
:class:`TrackedSwingOptions` and returns a :class:`TrackingResult`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from ..disturbance import Push, SpatialForceDisturbance
from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..model import SwingModel, add_swing_robot, check_swing_coordinates
from ..params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, PAPER_ROBOT, RobotParams, check_positive
from ..planning import plan_swing
from .chain import TRUE_STATE, ControllerChain, SensingOptions, add_controller_chain
from .iol import IolParams
from .pid import CascadedPidParams
from .reference import SwingClock, as_references
from .wiring import (
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    SwingController,
    SwingControllerOptions,
    check_alpha,
)

__all__ = [
    "TrackedSwingOptions",
    "TrackedSwingParts",
    "build_tracked_swing_diagram",
    "TrackingResult",
    "simulate_tracked_swing",
    "scaled_pid_params",
    "DisturbanceExperiment",
    "run_disturbance_experiment",
]


def scaled_pid_params(
    robot: RobotParams, base: CascadedPidParams | None = None, base_robot: RobotParams | None = None
) -> CascadedPidParams:
    """``base`` (default: the firmware's defaults, tuned for the paper's robot) rescaled to ``robot``.

    The inner loop's gains scale with the shoulders' inertia, the ratio of trace(M[1:, 1:]) at q = 0
    (the actuated block of the mass matrix); the torque limit with the gravity torque scale, the ratio of
    total mass x arm length. The outer loop (a velocity command) is kept. For the 9 kg disturbance robot:
    x34.5 gains, 12.1 N m (a GM6020 scaled x10.1).
    """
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
class TrackedSwingOptions:
    """Everything of one tracked swing but the plant's robot and the plan.

    Attributes:
        controller: the controller's name (:data:`~brach_drake.control.wiring.CONTROLLERS`).
        controller_options: its parameters (the PID, the IOL gains and ``alpha`` of ``pid_iol``, ...).
        controller_model: the controller's own model (SwingModel or RobotParams; None: the plant's, exact).
        pushes: pushes on the plant (:class:`~brach_drake.disturbance.Push`).
        sensing: what stands between plant and controller (default
            :data:`~brach_drake.control.chain.TRUE_STATE`: the true state, no
            delay; :data:`~brach_drake.control.chain.MCU_SENSING` for the robot's sensors and estimator).
        time_step_s: the plant's step (0: continuous); accuracy: the integrator's (continuous plant).
        duration_s: how long to simulate (None: the plan's T); x0: the initial state (None: the plan's).
        log_period_s: sampling of the logs (s).
    """

    controller: str = DEFAULT_CONTROLLER
    controller_options: SwingControllerOptions = field(default_factory=SwingControllerOptions)
    controller_model: SwingModel | RobotParams | None = None
    pushes: tuple[Push, ...] = ()
    sensing: SensingOptions = TRUE_STATE
    time_step_s: float = 0.0
    duration_s: float | None = None
    x0: tuple[float, ...] | None = None
    log_period_s: float = 1e-3
    accuracy: float = 1e-6

    def __post_init__(self) -> None:
        owner = "TrackedSwingOptions"
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"{owner}.controller = {self.controller!r}: unknown; choose one of {', '.join(CONTROLLERS)}"
            )
        if not isinstance(self.controller_options, SwingControllerOptions):
            raise ValueError(f"{owner}.controller_options = {self.controller_options!r}: must be a "
                             "SwingControllerOptions")
        check_alpha(self.controller, self.controller_options.alpha, owner)
        model = self.controller_model
        if model is not None and not isinstance(model, (SwingModel, RobotParams)):
            raise ValueError(f"{owner}.controller_model = {self.controller_model!r}: must be a SwingModel, "
                             "RobotParams or None")
        if not isinstance(self.sensing, SensingOptions):
            raise ValueError(f"{owner}.sensing = {self.sensing!r}: must be a SensingOptions")
        object.__setattr__(self, "pushes", tuple(self.pushes))
        if self.time_step_s != 0.0:
            check_positive(owner, "time_step_s", self.time_step_s, "s; 0: continuous")
        if self.duration_s is not None:
            check_positive(owner, "duration_s", self.duration_s, "s")
        if self.x0 is not None:
            x0 = np.asarray(self.x0, float)
            if x0.shape != (SWING_STATE.size,) or not np.all(np.isfinite(x0)):
                raise ValueError(f"{owner}.x0 = {self.x0!r}: must be a finite swing state of size "
                                 f"{SWING_STATE.size} (q1, q2, q3, v1, v2, v3)")
            object.__setattr__(self, "x0", tuple(float(v) for v in x0))
        check_positive(owner, "log_period_s", self.log_period_s, "s")
        check_positive(owner, "accuracy", self.accuracy)

    @property
    def alpha(self) -> float:
        """The weight of u_task (0 for a controller without it)."""
        return self.controller_options.iol_alpha if self.controller == "pid_iol" else 0.0


@dataclass(frozen=True)
class TrackedSwingParts:
    """Named subsystems of :func:`build_tracked_swing_diagram` (``u_config_log`` None for a controller
    without a PID, ``u_task_log`` None without the task-space term)."""

    plant: MultibodyPlant
    clock: SwingClock
    chain: ControllerChain
    plans: list
    disturbance: SpatialForceDisturbance | None
    state_log: VectorLogSink
    torque_log: VectorLogSink
    u_config_log: VectorLogSink | None
    u_task_log: VectorLogSink | None

    @property
    def controller(self) -> SwingController:
        return self.chain.controller


def build_tracked_swing_diagram(
    plant_params: RobotParams, plan, options: TrackedSwingOptions | None = None
) -> tuple[Diagram, TrackedSwingParts]:
    """A swing-model plant of ``plant_params`` (holding hand pinned at the origin) under the controller
    chain of ``options`` (:func:`~brach_drake.control.chain.add_controller_chain`), with pushes on the
    plant."""
    if not isinstance(plant_params, RobotParams):
        raise ValueError(
            f"build_tracked_swing_diagram: plant_params must be RobotParams, got {plant_params!r}"
        )
    o = TrackedSwingOptions() if options is None else options
    if not isinstance(o, TrackedSwingOptions):
        raise ValueError(f"build_tracked_swing_diagram: options must be a TrackedSwingOptions, got {o!r}")
    model = o.controller_model if o.controller_model is not None else plant_params
    model = model if isinstance(model, SwingModel) else SwingModel(model)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=o.time_step_s)
    add_swing_robot(plant, plant_params)
    plant.Finalize()
    check_swing_coordinates(plant)
    disturbance = None
    if o.pushes:
        disturbance = builder.AddNamedSystem("disturbance", SpatialForceDisturbance(plant, o.pushes))
        builder.Connect(disturbance.get_output_port(), plant.get_applied_spatial_force_input_port())
    clock = builder.AddNamedSystem("swing_clock", SwingClock())
    chain = add_controller_chain(
        builder,
        o.controller,
        [plan],
        plant.get_state_output_port(),
        plant.get_actuation_input_port(),
        clock.GetOutputPort("swing_clock"),
        model,
        o.controller_options,
        o.sensing,
    )
    ctrl = chain.controller
    dt = o.log_period_s
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, dt)
    torque_log = LogVectorOutput(ctrl.u, builder, dt)
    pid, iol = ctrl.systems.get("pid"), ctrl.systems.get("iol")
    u_config_log = None if pid is None else LogVectorOutput(pid.GetOutputPort("u_config"), builder, dt)
    u_task_log = None if iol is None else LogVectorOutput(iol.GetOutputPort("u_task"), builder, dt)
    diagram = builder.Build()
    return diagram, TrackedSwingParts(
        plant, clock, chain, [plan], disturbance, state_log, torque_log, u_config_log, u_task_log
    )


@dataclass(frozen=True)
class TrackingResult:
    """One tracked swing, sampled every log period (SI units).

    Attributes:
        t: sample times, shape (n,) (s).
        x: plant states [q1, q2, q3, v1, v2, v3], shape (n, 6).
        u: the commanded (saturated) torque, shape (n, 2) (N m).
        u_config: the PID's term, shape (n, 2) (N m); None for a controller without a PID.
        u_task: the task-space term, shape (n, 2) (N m); zero when alpha = 0.
        x_desired: the plan's states, shape (n, 6).
        hand: the swing hand's world position (x, z), shape (n, 2) (m).
        hand_desired: the plan's hand position, shape (n, 2) (m).
        hand_error: hand_desired - hand, the paper's y, shape (n, 2) (m).
        target_bar: the bar's position (x, z), shape (2,) (m).
        alpha: the weight of u_task.
        torque_limit_nm: the torque limit (inf without a limit).
        wall_time_s: the simulation's wall time (s).
        controller: the controller's name.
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
    controller: str = "pid"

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
    plant_params: RobotParams, plan, options: TrackedSwingOptions | None = None
) -> TrackingResult:
    """Build (see :func:`build_tracked_swing_diagram`) and simulate one swing from ``options.x0`` (default:
    the plan's initial state, at rest on the previous bar) for ``options.duration_s`` (default the plan's
    T)."""
    o = TrackedSwingOptions() if options is None else options
    diagram, parts = build_tracked_swing_diagram(plant_params, plan, o)
    ctrl = parts.controller
    (reference,) = as_references(parts.plans)
    T = reference.duration_s if o.duration_s is None else o.duration_s
    x0 = reference.x0 if o.x0 is None else np.asarray(o.x0, float)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    parts.plant.SetPositionsAndVelocities(parts.plant.GetMyMutableContextFromRoot(context), x0)
    if o.time_step_s == 0.0:
        simulator.get_mutable_integrator().set_target_accuracy(o.accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(T)
    wall = time.perf_counter() - start

    pid, iol = ctrl.systems.get("pid"), ctrl.systems.get("iol")
    # (log, the port it logs), the optional ones only when present
    logged = [(parts.state_log, parts.plant.get_state_output_port()), (parts.torque_log, ctrl.u)]
    if pid is not None:
        logged.append((parts.u_config_log, pid.GetOutputPort("u_config")))
    if iol is not None:
        logged.append((parts.u_task_log, iol.GetOutputPort("u_task")))
    t = parts.state_log.FindLog(context).sample_times()
    series = [log.FindLog(context).data().T for log, _ in logged]
    if t[-1] < T - 1e-9:  # the log period does not divide T: add the values at T
        t = np.append(t, T)
        series = [
            np.vstack([s, port.Eval(port.get_system().GetMyContextFromRoot(context))])
            for s, (_, port) in zip(series, logged, strict=True)
        ]
    x, u = series[:2]
    u_config = series[2] if pid is not None else None
    u_task = series[-1] if iol is not None else np.zeros_like(u)
    ref = reference.sample(t)
    hand = hand_position(plant_params, SWING_STATE.read(x, "q").T).T
    hand_d = ref["p"]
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
        alpha=o.alpha,
        torque_limit_nm=ctrl.torque_limit_nm,
        wall_time_s=wall,
        controller=ctrl.name,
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
        plan = plan_swing(exp.robot, exp.spacing_m)
    def run(controller: str, alpha: float | None) -> TrackingResult:
        options = SwingControllerOptions(pid=exp.pid_params, iol=exp.iol_params, alpha=alpha)
        return simulate_tracked_swing(
            exp.robot,
            plan,
            TrackedSwingOptions(controller, options, pushes=exp.pushes, time_step_s=exp.time_step_s),
        )

    return {
        "config_only": run("pid", None),
        "config_plus_task": run("pid_iol", exp.alpha),
        "plan": plan,
        "experiment": exp,
    }
