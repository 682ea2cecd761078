"""Plans on the identified robot, held to the true one: the hand's error at the catch.

A swing planned on a model (the nominal robot, or the identified one) is tracked on the true robot by the
paper's PID + IOL with that same model as the controller's, and the robot's sensing
(``control.chain.MCU_SENSING``: encoder counts, IMU, estimator, 1 ms delay). The true robot's plant has its
motors (:class:`~brach_drake.identify.simulate.SwingMotors`: friction and torque scale). The planner and the
controllers model rigid bodies only; the model's motor terms act through :class:`MotorCompensation`
between the controller and the motors (identity for the ideal motor, the nominal robot's). The measure is
the swing hand's distance from the target bar at T.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ..control.chain import MCU_SENSING, SensingOptions, add_controller_chain
from ..control.pid import CascadedPidParams
from ..control.reference import SwingClock
from ..control.wiring import SwingControllerOptions
from ..kinematics import hand_position
from ..layout import SWING_INPUT, SWING_STATE
from ..model import SwingModel
from ..params import RobotParams, check_positive
from ..planning import SwingPlan, plan_swing
from .hidden import DEFAULT_SPACING_M
from .simulate import add_robot_with_motors, motor_friction_nm

CATCH_CONTROLLER = "pid_iol"
"""The tracker of the comparison: the paper's u_config + u_task (alpha 1)."""


PLAN_DISCRETIZATION = "semi_implicit_euler"
"""The plans' (``PlanOptions.discretization``): its torques drive the continuous robot to within a few mm of
the planned end, below the model's effect that the comparison measures (explicit Euler: 4 mm after
tracking, with the exact model)."""


@dataclass(frozen=True)
class CatchOutcome:
    """One tracked swing on the true robot: the hand's distance from the bar at T (m), and whether that is
    within the true robot's capture radius."""

    hand_error_m: float
    caught: bool

    def to_dict(self) -> dict:
        return {"hand_error_m": self.hand_error_m, "caught": self.caught}


class MotorCompensation(LeafSystem):
    """The inverse of a model's motors: the command that makes them apply the controller's torque,
    u_motor = (u + F(v_hat)) / s (``RobotParams.motor``: friction F, torque scale s), clipped to the motors'
    torque-speed line at v_hat. Reads the estimate only. Sampled every ``period_s`` and held, as in a
    control tick: the held command is one period late (the chain's actuator delay is shortened by it).

    Input ports:
        ``command`` (2): the controller's shoulder torques [u2, u3] (N m; ``SWING_INPUT``).
        ``x_hat`` (6): the estimated swing state [q1, q2, q3, v1, v2, v3] (``SWING_STATE``).

    Output ports:
        ``motor_command`` (2): the torque commanded to the motors (N m), held between samples.
    """

    def __init__(self, model: RobotParams, period_s: float):
        super().__init__()
        check_positive("MotorCompensation", "period_s", period_s, "s")
        self._motor = model.motor
        self._scale = np.asarray(model.motor.torque_scale)
        self._u = self.DeclareVectorInputPort("command", SWING_INPUT.size)
        self._x = self.DeclareVectorInputPort("x_hat", SWING_STATE.size)
        state = self.DeclareDiscreteState(SWING_INPUT.size)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareStateOutputPort("motor_command", state)

    def motor_command(self, u, x_hat) -> np.ndarray:
        """The motors' command for the controller's torque ``u`` (2) at the estimate ``x_hat`` (6)."""
        v = SWING_STATE.read(np.asarray(x_hat, float), "v_actuated")
        command = (np.asarray(u, float) + motor_friction_nm(self._motor, v)) / self._scale
        limit = self._motor.torque_limit_nm(v)
        return np.clip(command, -limit, limit)

    def _update(self, context, discrete_state) -> None:
        discrete_state.set_value(self.motor_command(self._u.Eval(context), self._x.Eval(context)))


def track_on_true_robot(
    true_robot: RobotParams,
    model: RobotParams,
    plan: SwingPlan,
    sensing: SensingOptions = MCU_SENSING,
    accuracy: float = 1e-6,
) -> CatchOutcome:
    """Track ``plan`` with PID + IOL on ``model`` (its motor terms by :class:`MotorCompensation`) on the plant
    of ``true_robot`` with its motors."""
    check_positive("track_on_true_robot", "accuracy", accuracy)
    if sensing.delay_steps < 1:
        raise ValueError(
            f"track_on_true_robot: sensing.actuator_delay_s = {sensing.actuator_delay_s!r}: must be >= one "
            f"sample period ({sensing.period_s} s), which the motor compensation's hold takes"
        )
    builder = DiagramBuilder()
    plant, motors = add_robot_with_motors(builder, true_robot)
    builder.Connect(plant.get_state_output_port(), motors.GetInputPort("state"))
    builder.Connect(motors.get_output_port(), plant.get_applied_generalized_force_input_port())
    compensation = builder.AddNamedSystem("motor_compensation", MotorCompensation(model, sensing.period_s))
    builder.Connect(compensation.get_output_port(), motors.GetInputPort("command"))
    clock = builder.AddNamedSystem("swing_clock", SwingClock())
    limit = model.motor.continuous_torque_nm
    chain = add_controller_chain(  # the controller's torque goes to the compensation
        builder,
        CATCH_CONTROLLER,
        [plan],
        plant.get_state_output_port(),
        compensation.GetInputPort("command"),
        clock.GetOutputPort("swing_clock"),
        SwingModel(model),
        SwingControllerOptions(CascadedPidParams(torque_limit_nm=limit)),
        replace(sensing, actuator_delay_s=sensing.actuator_delay_s - sensing.period_s),
    )
    builder.Connect(chain.x_hat, compensation.GetInputPort("x_hat"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(SWING_INPUT.size))
    plant.SetPositionsAndVelocities(plant_context, plan.x[0])
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    simulator.AdvanceTo(plan.duration_s)
    x = plant.GetPositionsAndVelocities(plant_context)
    hand = hand_position(true_robot, SWING_STATE.read(x, "q"))
    error = float(np.linalg.norm(np.asarray(hand) - np.asarray(plan.target_bar)))
    return CatchOutcome(error, error <= true_robot.capture_radius_m)


def catch_comparison(
    true_robot: RobotParams,
    identified: RobotParams,
    nominal: RobotParams,
    spacing_m: float = DEFAULT_SPACING_M,
    sensing: SensingOptions = MCU_SENSING,
) -> dict:
    """The swing over ``spacing_m`` planned on ``identified`` and on ``nominal`` (each with its own model as
    the controller's), both tracked on ``true_robot``; ``catch_identified``, ``catch_nominal`` and their
    ratio ``improvement`` (nominal's hand error over the identified's)."""
    out = {}
    for key, model in (("catch_identified", identified), ("catch_nominal", nominal)):
        plan = plan_swing(model, spacing_m, torque_limit_nm=model.motor.continuous_torque_nm,
                          discretization=PLAN_DISCRETIZATION)
        out[key] = track_on_true_robot(true_robot, model, plan, sensing).to_dict()
    out["improvement"] = out["catch_nominal"]["hand_error_m"] / max(
        out["catch_identified"]["hand_error_m"], 1e-12
    )
    out["spacing_m"] = float(spacing_m)
    out["controller"] = CATCH_CONTROLLER
    return out


__all__ = ["CATCH_CONTROLLER", "CatchOutcome", "MotorCompensation", "catch_comparison", "track_on_true_robot"]
