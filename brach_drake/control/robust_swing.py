"""One swing of the swing-model plant under any controller, with the MCU's state estimate, a time-adaptive
catch and retries (:mod:`brach_drake.control.catch`).

    plant --state--> ImuEncoderSensors --> SwingStateEstimator --x_hat--> controller --u--> delay --> plant
                                                            \\--> CatchTimer <--gripper-- SwingGripper

Controllers by name (:data:`SWING_CONTROLLERS`): ``pid`` (the paper's u_config), ``pid_iol`` (u_config +
u_task), ``tvlqr`` (:class:`TvlqrTracker`), ``mpc`` (:class:`SwingMpc`). ``oracle=True`` gives the
controller and the catch logic the plant's true model and true state, without actuator delay or compute
latency (the campaign's oracle). Only the MPC re-plans after a miss; with the other controllers a miss
ends the swing. The catch timer takes the approach (time and distance) from the MPC's latest plan or from
the TVLQR's prediction under its own law; for the PIDs the time from their plan and the distance from a
held-torque prediction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from ..disturbance import Push, SensorOptions, SpatialForceDisturbance, add_actuator_delay
from ..kinematics import hand_position
from ..model import SwingModel, add_swing_robot, check_swing_coordinates
from ..params import GM6020, RobotParams
from ..planning import SwingPlan
from .catch import CatchParams, CatchPhase, CatchTimer, SwingGripper
from .estimator import ImuEncoderSensors, SensorModel, SwingStateEstimator
from .iol import IolParams
from .mpc import MpcOptions, SwingMpc
from .pid import CascadedPidParams
from .reference import SwingClock
from .tvlqr import DEFAULT_TRACKING_WEIGHTS, TrackingWeights, TvlqrTracker, plan_approach
from .wiring import CONTROLLERS, SwingControllerOptions, add_swing_controller

__all__ = ["SWING_CONTROLLERS", "RobustSwingOptions", "SwingOutcome", "simulate_robust_swing"]

SWING_CONTROLLERS = CONTROLLERS


@dataclass(frozen=True)
class RobustSwingOptions:
    """Everything of one swing but the plant, the plan and the pushes.

    Attributes:
        controller: one of SWING_CONTROLLERS.
        controller_params: the controller's nominal model (default the plan's robot).
        sensors: the MCU's sensors (SensorModel); estimator_bandwidth_hz: the rate filter's bandwidth;
            actuator_delay_s: transport delay of the torque (s).
        oracle: true model and state, no delay or latency (see the module docstring).
        true_state: the controller and catch logic see the plant's true state (no estimator) only.
        pid, iol, alpha: the paper's controller (alpha only for pid_iol).
        tvlqr_gains, tvlqr_weights: TvlqrTracker's gain source and weights.
        mpc: MpcOptions; catch: CatchParams; torque_limit_nm: the motors' limit of TVLQR and MPC (replaces
            ``mpc.torque_limit_nm``; the PIDs use ``pid.torque_limit_nm``).
        max_duration_s: the simulation stops at the latest here (s).
    """

    controller: str = "mpc"
    controller_params: RobotParams | None = None
    sensors: SensorModel = field(default_factory=SensorModel)
    estimator_bandwidth_hz: float = 30.0
    actuator_delay_s: float = 1e-3
    oracle: bool = False
    true_state: bool = False
    pid: CascadedPidParams = field(default_factory=CascadedPidParams)
    iol: IolParams = field(default_factory=IolParams)
    alpha: float = 1.0
    tvlqr_gains: str = "lqr"
    tvlqr_weights: TrackingWeights = DEFAULT_TRACKING_WEIGHTS
    mpc: MpcOptions = field(default_factory=MpcOptions)
    torque_limit_nm: float = GM6020.continuous_torque_nm
    catch: CatchParams = field(default_factory=CatchParams)
    max_duration_s: float = 4.0

    def __post_init__(self) -> None:
        if self.controller not in SWING_CONTROLLERS:
            raise ValueError(
                f"RobustSwingOptions: controller = {self.controller!r}; "
                f"allowed {', '.join(SWING_CONTROLLERS)}"
            )
        SensorOptions(actuator_delay_s=self.actuator_delay_s)  # validates: whole 1 ms periods, >= 0
        if not self.max_duration_s > 0:
            raise ValueError(f"RobustSwingOptions: max_duration_s = {self.max_duration_s!r} must be > 0 (s)")


@dataclass(frozen=True)
class SwingOutcome:
    """One swing (SI units).

    Attributes:
        caught: the bar was caught (on some attempt); caught_first_attempt; attempts: attempts used.
        final_distance_m: the gripper centre's true distance from the bar axis when the first attempt's
            closing ended (or, if that attempt was reported missed without closing, its true nearest
            approach).
        close_times_s, gaps_m: per closing, the command time and the true gap when closing ended.
        predicted_approach_s: the nearest-approach time predicted at the first close command (-1 if none).
        misses: misses reported; solve_times_s: the MPC's solve time per re-plan; effect_times_s: when each
        took effect; t, x (true), x_hat (the controller's), u: logs; wall_time_s.
    """

    caught: bool
    caught_first_attempt: bool
    attempts: int
    final_distance_m: float
    close_times_s: tuple[float, ...]
    gaps_m: tuple[float, ...]
    predicted_approach_s: float
    misses: int
    solve_times_s: tuple[float, ...]
    effect_times_s: tuple[float, ...]
    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    hold: np.ndarray
    wall_time_s: float

    def summary(self) -> dict:
        return {
            "caught": self.caught,
            "caught_first_attempt": self.caught_first_attempt,
            "attempts": self.attempts,
            "final_distance_m": self.final_distance_m,
            "misses": self.misses,
        }


def simulate_robust_swing(
    plant_params: RobotParams,
    plan: SwingPlan,
    pushes: tuple[Push, ...] = (),
    options: RobustSwingOptions | None = None,
    log_period_s: float = 1e-3,
) -> SwingOutcome:
    """Simulate one swing from the plan's initial state until caught, failed or ``max_duration_s``."""
    o = options or RobustSwingOptions()
    if not isinstance(o, RobustSwingOptions):
        raise ValueError(f"simulate_robust_swing: options must be RobustSwingOptions, got {type(o).__name__}")
    if not isinstance(plant_params, RobotParams) or not isinstance(plan, SwingPlan):
        raise ValueError("simulate_robust_swing: need plant_params RobotParams and plan SwingPlan")
    nominal = plant_params if o.oracle else (o.controller_params or plan.params)
    delay = 0.0 if o.oracle else o.actuator_delay_s
    mpc_options = replace(o.mpc, torque_limit_nm=o.torque_limit_nm)
    if o.oracle:
        mpc_options = replace(mpc_options, latency_s=0.0)

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_swing_robot(plant, plant_params)
    plant.Finalize()
    check_swing_coordinates(plant)
    if pushes:
        dist = builder.AddNamedSystem("disturbance", SpatialForceDisturbance(plant, pushes))
        builder.Connect(dist.get_output_port(), plant.get_applied_spatial_force_input_port())
    if o.oracle or o.true_state:
        x_hat = plant.get_state_output_port()
    else:
        sensors = builder.AddNamedSystem("sensors", ImuEncoderSensors(o.sensors))
        estimator = builder.AddNamedSystem(
            "estimator",
            SwingStateEstimator(velocity_bandwidth_hz=o.estimator_bandwidth_hz, model_params=nominal),
        )
        builder.Connect(plant.get_state_output_port(), sensors.get_input_port())
        for name in ("encoder_angles", "gyro", "tilt_at_rest"):
            builder.Connect(sensors.GetOutputPort(name), estimator.GetInputPort(name))
        x_hat = estimator.GetOutputPort("x_hat")
    actuation = add_actuator_delay(
        builder, plant.get_actuation_input_port(), SensorOptions(actuator_delay_s=delay)
    )

    mpc = None
    clock = builder.AddNamedSystem("swing_clock", SwingClock())
    if o.controller in ("pid", "pid_iol"):
        ctrl = add_swing_controller(
            builder,
            o.controller,
            [plan],
            x_hat,
            clock.get_output_port(),
            SwingModel(nominal),
            SwingControllerOptions(o.pid, o.iol, o.alpha),
        )
        u_port = ctrl.u
        builder.Connect(u_port, actuation)
    else:
        if o.controller == "tvlqr":
            system = TvlqrTracker(
                [plan],
                gains=o.tvlqr_gains,
                weights=o.tvlqr_weights,
                params=nominal,
                torque_limit_nm=o.torque_limit_nm,
            )
        else:
            system = mpc = SwingMpc([plan], nominal, mpc_options)
        builder.AddNamedSystem(o.controller, system)
        builder.Connect(x_hat, system.GetInputPort("x_hat"))
        builder.Connect(clock.get_output_port(), system.GetInputPort("swing_clock"))
        u_port = system.GetOutputPort("u")
        builder.Connect(u_port, actuation)
    if not (o.oracle or o.true_state):
        builder.Connect(u_port, estimator.GetInputPort("u"))

    catch_params = o.catch if o.controller == "mpc" else replace(o.catch, max_attempts=1)
    timer = builder.AddNamedSystem(
        "catch_timer", CatchTimer(nominal, plan.target_bar, plan.duration_s, catch_params)
    )
    gripper = builder.AddNamedSystem(
        "swing_gripper", SwingGripper(plant_params, plan.target_bar, catch_params.closing_time_s)
    )
    builder.Connect(x_hat, timer.GetInputPort("x_hat"))
    builder.Connect(u_port, timer.GetInputPort("u"))
    builder.Connect(gripper.GetOutputPort("gripper"), timer.GetInputPort("gripper"))
    builder.Connect(plant.get_state_output_port(), gripper.GetInputPort("state"))
    builder.Connect(timer.GetOutputPort("close_command"), gripper.GetInputPort("close_command"))
    if o.controller in ("tvlqr", "mpc"):  # they predict their own approach
        for name in ("predicted_catch_time_s", "predicted_catch_gap_m"):
            builder.Connect(system.GetOutputPort(name), timer.GetInputPort(name))
        if mpc is not None:
            builder.Connect(timer.GetOutputPort("attempt"), mpc.GetInputPort("attempt"))
    else:  # the PIDs arrive when their plan does: its nearest approach
        arrival = builder.AddNamedSystem("plan_arrival", ConstantVectorSource([plan_approach(plan)[0]]))
        builder.Connect(arrival.get_output_port(), timer.GetInputPort("predicted_catch_time_s"))
    logs = [
        LogVectorOutput(port, builder, log_period_s)
        for port in (
            plant.get_state_output_port(),
            u_port,
            timer.GetOutputPort("hold_command"),
            gripper.GetOutputPort("gripper"),
            gripper.GetOutputPort("gap"),
            x_hat,
        )
    ]
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), plan.x[0])
    simulator.get_mutable_integrator().set_target_accuracy(1e-6)
    timer_context = timer.GetMyContextFromRoot(context)

    def monitor(root):
        phase = timer.GetOutputPort("phase").Eval(timer.GetMyContextFromRoot(root))[0]
        if phase in (CatchPhase.CAUGHT, CatchPhase.FAILED):
            return EventStatus.ReachedTermination(timer, "swing over")
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    start = time.perf_counter()
    simulator.AdvanceTo(o.max_duration_s)
    wall = time.perf_counter() - start

    data = [log.FindLog(context) for log in logs]
    t = data[0].sample_times()
    x, u, hold, grip, gap, xh = (d.data().T for d in data)
    phase = CatchPhase(int(timer.GetOutputPort("phase").Eval(timer_context)[0]))
    attempt = int(timer.GetOutputPort("attempt").Eval(timer_context)[0])
    log = timer.GetOutputPort("catch_log").Eval(timer_context)
    # Closings: the times the gripper left CLOSING; their gaps.
    ends = np.flatnonzero((grip[1:, 0] >= 2) & (grip[:-1, 0] == 1)) + 1
    gaps = tuple(float(gap[i, 0]) for i in ends)
    closes = tuple(float(t[i]) - catch_params.closing_time_s - 1e-3 for i in ends)
    caught = phase == CatchPhase.CAUGHT
    dist = np.linalg.norm(hand_position(plant_params, x[:, :3].T).T - plan.target_bar, axis=1)
    misses = int(log[3])
    first_caught = caught and misses == 0
    early_miss = float(log[4])
    if early_miss >= 0:  # the first attempt was reported missed before closing: its true nearest approach
        final = float(dist[t <= early_miss + catch_params.closing_time_s].min())
    elif gaps:
        final = gaps[0]
    else:  # never closed (ran out of time)
        final = float(dist.min())
    solve, effect = ((), ())
    if mpc is not None:
        mem = mpc.memory(mpc.GetMyContextFromRoot(context))
        solve, effect = mem.solve_times_s, mem.effect_times_s
    return SwingOutcome(
        caught=caught,
        caught_first_attempt=first_caught,
        attempts=attempt,
        final_distance_m=final,
        close_times_s=closes,
        gaps_m=gaps,
        predicted_approach_s=float(log[1]),
        misses=misses,
        solve_times_s=solve,
        effect_times_s=effect,
        t=t,
        x=x,
        x_hat=xh,
        u=u,
        hold=hold[:, 0],
        wall_time_s=wall,
    )
