"""One swing of the swing-model plant under any controller, with the MCU's state estimate, a time-adaptive
catch and retries (:mod:`brach_drake.control.catch`).

    plant --state--> [controller chain: sensors -> estimator -x_hat-> controller -u-> delay] --> plant
                                          \\--x_hat, u--> CatchTimer <--gripper-- SwingGripper

The chain is :func:`brach_drake.control.chain.add_controller_chain`. :func:`simulate_robust_swing` builds
the diagram (``_build``), runs it until the catch logic is done (``_run``) and reads the outcome from the
logs (``_outcome``).

Controllers by name (``SWING_CONTROLLERS``): ``pid`` (the paper's u_config), ``pid_iol`` (u_config +
u_task), ``tvlqr`` (``TvlqrTracker``), ``mpc`` (``SwingMpc``). ``oracle=True`` gives the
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
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from ..disturbance import Push, SpatialForceDisturbance
from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..model import SwingModel, add_swing_robot, check_swing_coordinates
from ..params import RobotParams, check_positive
from ..planning import SwingPlan
from .catch import CatchParams, CatchPhase, CatchTimer, SwingGripper
from .chain import MCU_SENSING, TRUE_STATE, ControllerChain, SensingOptions, add_controller_chain
from .reference import SwingClock
from .tvlqr import plan_approach
from .wiring import CONTROLLERS, RETRYING_CONTROLLERS, SwingControllerOptions, check_alpha

__all__ = ["SWING_CONTROLLERS", "RobustSwingOptions", "SwingOutcome", "simulate_robust_swing"]

SWING_CONTROLLERS = CONTROLLERS


@dataclass(frozen=True)
class RobustSwingOptions:
    """Everything of one swing but the plant, the plan and the pushes.

    Attributes:
        controller: one of SWING_CONTROLLERS.
        controller_options: the controllers' parameters (the PID, ``alpha`` of ``pid_iol``, TVLQR's gains,
            the MPC's options; ``controller_options.pid.tau_max``, by default the robot's motor, saturates
            every controller).
        controller_params: the controller's nominal model (default the plan's robot).
        sensing: sensors, estimator and actuator delay (default the MCU's,
            :data:`~brach_drake.control.chain.MCU_SENSING`).
        oracle: the controller and the catch logic get the plant's true model and true state, without
            actuator delay or compute latency (``sensing`` is then ignored).
        catch: CatchParams; max_duration_s: the simulation stops at the latest here (s); log_period_s: the
            logs' sampling (s).
    """

    controller: str = "mpc"
    controller_options: SwingControllerOptions = field(default_factory=SwingControllerOptions)
    controller_params: RobotParams | None = None
    sensing: SensingOptions = MCU_SENSING
    oracle: bool = False
    catch: CatchParams = field(default_factory=CatchParams)
    max_duration_s: float = 4.0
    log_period_s: float = 1e-3

    def __post_init__(self) -> None:
        owner = "RobustSwingOptions"
        if self.controller not in SWING_CONTROLLERS:
            raise ValueError(
                f"{owner}: controller = {self.controller!r}; allowed {', '.join(SWING_CONTROLLERS)}"
            )
        if not isinstance(self.controller_options, SwingControllerOptions):
            raise ValueError(
                f"{owner}.controller_options = {self.controller_options!r}: must be a SwingControllerOptions"
            )
        check_alpha(self.controller, self.controller_options.alpha, owner)
        if not isinstance(self.sensing, SensingOptions):
            raise ValueError(f"{owner}.sensing = {self.sensing!r}: must be a SensingOptions")
        if not isinstance(self.catch, CatchParams):
            raise ValueError(f"{owner}.catch = {self.catch!r}: must be a CatchParams")
        check_positive(owner, "max_duration_s", self.max_duration_s, "s")
        check_positive(owner, "log_period_s", self.log_period_s, "s")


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
            took effect.
        t, x, x_hat, u: logs (x the true state, x_hat the controller's estimate); wall_time_s.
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


@dataclass(frozen=True)
class _RobustSwingParts:
    """The robust swing's diagram and what the run and the outcome read from it."""

    diagram: Diagram
    plant: MultibodyPlant
    chain: ControllerChain
    timer: CatchTimer
    catch: CatchParams
    logs: dict[str, VectorLogSink]


def _build(plant_params: RobotParams, plan: SwingPlan, pushes, o: RobustSwingOptions) -> _RobustSwingParts:
    """Plant, pushes, the controller chain and the catch logic (module docstring)."""
    nominal = plant_params if o.oracle else (o.controller_params or plan.params)
    sensing = TRUE_STATE if o.oracle else o.sensing
    options = o.controller_options
    if o.oracle:
        options = replace(options, mpc=replace(options.mpc, latency_s=0.0))
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_swing_robot(plant, plant_params)
    plant.Finalize()
    check_swing_coordinates(plant)
    if pushes:
        dist = builder.AddNamedSystem("disturbance", SpatialForceDisturbance(plant, pushes, switched=True))
        builder.Connect(dist.get_output_port(), plant.get_applied_spatial_force_input_port())
    clock = builder.AddNamedSystem("swing_clock", SwingClock())
    chain = add_controller_chain(
        builder,
        o.controller,
        [plan],
        plant.get_state_output_port(),
        plant.get_actuation_input_port(),
        clock.get_output_port(),
        SwingModel(nominal),
        options,
        sensing,
    )
    ctrl = chain.controller
    catch = o.catch if o.controller in RETRYING_CONTROLLERS else replace(o.catch, max_attempts=1)
    timer = builder.AddNamedSystem(
        "catch_timer", CatchTimer(nominal, plan.target_bar, plan.duration_s, catch)
    )
    gripper = builder.AddNamedSystem(
        "swing_gripper", SwingGripper(plant_params, plan.target_bar, catch.closing_time_s)
    )
    builder.Connect(chain.x_hat, timer.GetInputPort("x_hat"))
    builder.Connect(ctrl.u, timer.GetInputPort("u"))
    builder.Connect(gripper.GetOutputPort("gripper"), timer.GetInputPort("gripper"))
    builder.Connect(plant.get_state_output_port(), gripper.GetInputPort("state"))
    builder.Connect(timer.GetOutputPort("close_command"), gripper.GetInputPort("close_command"))
    if ctrl.predicted_catch_time_s is not None:  # TVLQR and MPC predict their own approach
        builder.Connect(ctrl.predicted_catch_time_s, timer.GetInputPort("predicted_catch_time_s"))
    else:  # the PIDs arrive when their plan does: its nearest approach
        arrival = builder.AddNamedSystem("plan_arrival", ConstantVectorSource([plan_approach(plan)[0]]))
        builder.Connect(arrival.get_output_port(), timer.GetInputPort("predicted_catch_time_s"))
    if ctrl.predicted_catch_gap_m is not None:
        builder.Connect(ctrl.predicted_catch_gap_m, timer.GetInputPort("predicted_catch_gap_m"))
    if ctrl.attempt is not None:
        builder.Connect(timer.GetOutputPort("attempt"), ctrl.attempt)
    ports = {
        "x": plant.get_state_output_port(),
        "u": ctrl.u,
        "hold": timer.GetOutputPort("hold_command"),
        "gripper": gripper.GetOutputPort("gripper"),
        "gap": gripper.GetOutputPort("gap"),
        "x_hat": chain.x_hat,
    }
    logs = {name: LogVectorOutput(port, builder, o.log_period_s) for name, port in ports.items()}
    return _RobustSwingParts(builder.Build(), plant, chain, timer, catch, logs)


def _run(parts: _RobustSwingParts, x0: np.ndarray, max_duration_s: float) -> tuple[Simulator, float]:
    """Simulate from ``x0`` until the catch logic reports CAUGHT or FAILED, or ``max_duration_s``; returns
    the simulator and the wall time (s)."""
    simulator = Simulator(parts.diagram)
    context = simulator.get_mutable_context()
    parts.plant.SetPositionsAndVelocities(parts.plant.GetMyMutableContextFromRoot(context), x0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-6)
    timer = parts.timer
    timer_context = timer.GetMyContextFromRoot(context)  # the simulator keeps this context throughout
    over = (float(CatchPhase.CAUGHT), float(CatchPhase.FAILED))

    def monitor(root):
        if timer.phase(timer_context) in over:
            return EventStatus.ReachedTermination(timer, "swing over")
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    start = time.perf_counter()
    simulator.AdvanceTo(max_duration_s)
    return simulator, time.perf_counter() - start


def _outcome(
    parts: _RobustSwingParts, context, plant_params: RobotParams, plan: SwingPlan, wall_s: float
) -> SwingOutcome:
    """The swing's outcome from the logs and the catch timer's final state."""
    catch = parts.catch
    logs = {name: log.FindLog(context) for name, log in parts.logs.items()}
    t = logs["x"].sample_times()
    x, u, hold, grip, gap, xh = (logs[k].data().T for k in ("x", "u", "hold", "gripper", "gap", "x_hat"))
    timer_context = parts.timer.GetMyContextFromRoot(context)
    phase = CatchPhase(int(parts.timer.GetOutputPort("phase").Eval(timer_context)[0]))
    attempt = int(parts.timer.GetOutputPort("attempt").Eval(timer_context)[0])
    log = parts.timer.GetOutputPort("catch_log").Eval(timer_context)
    # Closings: the times the gripper left CLOSING; their gaps.
    ends = np.flatnonzero((grip[1:, 0] >= 2) & (grip[:-1, 0] == 1)) + 1
    gaps = tuple(float(gap[i, 0]) for i in ends)
    closes = tuple(float(t[i]) - catch.closing_time_s - 1e-3 for i in ends)
    caught = phase == CatchPhase.CAUGHT
    dist = np.linalg.norm(hand_position(plant_params, SWING_STATE.read(x, "q").T).T - plan.target_bar, axis=1)
    misses = int(log[3])
    early_miss = float(log[4])
    if early_miss >= 0:  # the first attempt was reported missed before closing: its true nearest approach
        final = float(dist[t <= early_miss + catch.closing_time_s].min())
    elif gaps:
        final = gaps[0]
    else:  # never closed (ran out of time)
        final = float(dist.min())
    solve, effect = ((), ())
    mpc = parts.chain.controller.systems.get("mpc")
    if mpc is not None:
        mem = mpc.memory(mpc.GetMyContextFromRoot(context))
        solve, effect = mem.solve_times_s, mem.effect_times_s
    return SwingOutcome(
        caught=caught,
        caught_first_attempt=caught and misses == 0,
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
        wall_time_s=wall_s,
    )


def simulate_robust_swing(
    plant_params: RobotParams,
    plan: SwingPlan,
    pushes: tuple[Push, ...] = (),
    options: RobustSwingOptions | None = None,
) -> SwingOutcome:
    """Simulate one swing from the plan's initial state until caught, failed or ``max_duration_s``."""
    o = options or RobustSwingOptions()
    if not isinstance(o, RobustSwingOptions):
        raise ValueError(f"simulate_robust_swing: options must be RobustSwingOptions, got {type(o).__name__}")
    if not isinstance(plant_params, RobotParams) or not isinstance(plan, SwingPlan):
        raise ValueError("simulate_robust_swing: need plant_params RobotParams and plan SwingPlan")
    parts = _build(plant_params, plan, pushes, o)
    simulator, wall = _run(parts, plan.x[0], o.max_duration_s)
    return _outcome(parts, simulator.get_context(), plant_params, plan, wall)
