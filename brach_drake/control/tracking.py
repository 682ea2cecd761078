"""One tracked swing of a swing-model plant, and the paper's disturbance experiment.

:func:`build_tracked_swing_diagram` builds a continuous (or discrete) swing-model MultibodyPlant of the
*plant's* parameters, optional pushes and sensor imperfections, and a swing controller chosen by name
(:func:`brach_drake.control.wiring.add_swing_controller`: the paper's u_config, u_config + alpha u_task, ...)
with its own model (model mismatch), driven by a :class:`~brach_drake.control.reference.SwingClock`.
:func:`simulate_tracked_swing` runs it and returns a :class:`TrackingResult`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from ..disturbance import Push, SensorOptions, SpatialForceDisturbance, add_actuator_delay, add_sensor_chain
from ..kinematics import hand_position
from ..model import SwingModel, add_swing_robot, check_swing_coordinates
from ..params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, PAPER_ROBOT, RobotParams
from ..planning import plan_swing
from .iol import IolParams
from .pid import CascadedPidParams, check_gain
from .reference import SwingClock, as_references
from .wiring import SwingController, SwingControllerOptions, add_swing_controller

__all__ = [
    "TrackedSwingParts",
    "build_tracked_swing_diagram",
    "TrackingResult",
    "simulate_tracked_swing",
    "scaled_pid_params",
    "DisturbanceExperiment",
    "run_disturbance_experiment",
]


def _controller_choice(controller, alpha, pid_params, iol_params) -> tuple[str, SwingControllerOptions]:
    """The controller's name and options: ``controller`` None picks 'pid_iol' for alpha > 0, else 'pid'."""
    check_gain("build_tracked_swing_diagram", "alpha", alpha)
    pid_params = pid_params or CascadedPidParams()
    if not isinstance(pid_params, CascadedPidParams):
        raise ValueError(
            f"build_tracked_swing_diagram: pid_params must be a CascadedPidParams, got {pid_params!r}"
        )
    name = controller or ("pid_iol" if alpha > 0 else "pid")
    if name == "pid_iol" and alpha == 0:
        raise ValueError(
            "build_tracked_swing_diagram: controller 'pid_iol' needs alpha > 0 (the weight of u_task)"
        )
    options = SwingControllerOptions(pid_params, iol_params or IolParams(), alpha if alpha > 0 else 1.0)
    return name, options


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
class TrackedSwingParts:
    """Named subsystems of :func:`build_tracked_swing_diagram` (``u_config_log`` None for a controller
    without a PID, ``u_task_log`` None without the task-space term)."""

    plant: MultibodyPlant
    clock: SwingClock
    controller: SwingController
    plans: list
    alpha: float
    disturbance: SpatialForceDisturbance | None
    state_log: VectorLogSink
    torque_log: VectorLogSink
    u_config_log: VectorLogSink | None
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
    controller: str | None = None,
) -> tuple[Diagram, TrackedSwingParts]:
    """A swing-model plant of ``plant_params`` (holding hand pinned at the origin) under a swing controller,
    with pushes on the plant and sensor/actuator imperfections between plant and controller.

    ``controller`` is a name in :data:`~brach_drake.control.wiring.CONTROLLERS`; None: 'pid_iol' for
    ``alpha`` > 0, else 'pid' (the paper's u_config alone). ``controller_model`` defaults to the exact
    model ``SwingModel(plant_params)``.
    """
    if not isinstance(plant_params, RobotParams):
        raise ValueError(
            f"build_tracked_swing_diagram: plant_params must be RobotParams, got {plant_params!r}"
        )
    if not (time_step_s == 0.0 or time_step_s > 0):
        raise ValueError(f"build_tracked_swing_diagram: time_step_s = {time_step_s!r}: 0 (continuous) or > 0")
    name, options = _controller_choice(controller, alpha, pid_params, iol_params)
    if controller_model is None:
        controller_model = SwingModel(plant_params)
    elif isinstance(controller_model, RobotParams):
        controller_model = SwingModel(controller_model)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=time_step_s)
    add_swing_robot(plant, plant_params)
    plant.Finalize()
    check_swing_coordinates(plant)
    disturbance = None
    if pushes:
        disturbance = builder.AddNamedSystem("disturbance", SpatialForceDisturbance(plant, pushes))
        builder.Connect(disturbance.get_output_port(), plant.get_applied_spatial_force_input_port())
    sensors = sensors or SensorOptions()
    state_port = add_sensor_chain(builder, plant.get_state_output_port(), sensors)
    actuation = add_actuator_delay(builder, plant.get_actuation_input_port(), sensors)
    clock = builder.AddNamedSystem("swing_clock", SwingClock())
    ctrl = add_swing_controller(
        builder, name, [plan], state_port, clock.GetOutputPort("swing_clock"), controller_model, options
    )
    builder.Connect(ctrl.u, actuation)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, log_period_s)
    torque_log = LogVectorOutput(ctrl.u, builder, log_period_s)
    pid, iol = ctrl.systems.get("pid"), ctrl.systems.get("iol")
    u_config_log = (
        None if pid is None else LogVectorOutput(pid.GetOutputPort("u_config"), builder, log_period_s)
    )
    u_task_log = None if iol is None else LogVectorOutput(iol.GetOutputPort("u_task"), builder, log_period_s)
    diagram = builder.Build()
    return diagram, TrackedSwingParts(
        plant,
        clock,
        ctrl,
        [plan],
        options.alpha if name == "pid_iol" else 0.0,
        disturbance,
        state_log,
        torque_log,
        u_config_log,
        u_task_log,
    )


@dataclass(frozen=True)
class TrackingResult:
    """One tracked swing, sampled every log period (SI units).

    Attributes:
        t (n,), x (n, 6): plant states; u (n, 2): the commanded (saturated) torque; u_config, u_task (n, 2):
        the two terms (u_task zero when alpha = 0; u_config None for a controller without a PID);
        controller: the controller's name; x_desired (n, 6); hand, hand_desired (n, 2): the swing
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
    controller: str | None = None,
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
        controller,
    )
    ctrl = parts.controller
    (reference,) = as_references(parts.plans)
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
    hand = hand_position(plant_params, x[:, :3].T).T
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
        alpha=parts.alpha,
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
    common = dict(
        pid_params=exp.pid_params, iol_params=exp.iol_params, pushes=exp.pushes, time_step_s=exp.time_step_s
    )
    return {
        "config_only": simulate_tracked_swing(exp.robot, plan, alpha=0.0, **common),
        "config_plus_task": simulate_tracked_swing(exp.robot, plan, alpha=exp.alpha, **common),
        "plan": plan,
        "experiment": exp,
    }
