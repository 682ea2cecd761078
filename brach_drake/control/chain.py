"""The one controller chain between a plant and its actuation: sensors, estimator, controller, delay::

    true swing state --> ImuEncoderSensors --> SwingStateEstimator --x_hat--> swing controller --u--+
                                                     ^ u (the command being applied) --------------+
                                                                                                    v
                                                       actuation <-- actuator delay (ZOH + delay) <-+

:func:`add_controller_chain` adds it to a builder for any controller of
:data:`~brach_drake.control.wiring.CONTROLLERS` (wired by
:func:`~brach_drake.control.wiring.add_swing_controller`) and returns the named parts
(:class:`ControllerChain`). One sensor model: the MCU's
(:class:`~brach_drake.control.estimator.SensorModel`: shoulder encoders in whole counts, the body gyro with
noise and bias, the accelerometer's tilt at rest). :class:`SensingOptions` chooses it, the estimator's
bandwidth and the actuator delay; :data:`TRUE_STATE` lets the controller read the true state with no delay
(the oracle, and the plain tracking experiments).

The single swing (:mod:`~brach_drake.control.tracking`), the robust swing
(:mod:`~brach_drake.control.robust_swing`) and the traverse (:mod:`brach_drake.traverse.diagram`) build
their chain here. The firmware in the loop (:mod:`brach_drake.hardware.in_the_loop`) has its chain on the MCU.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, System

from ..disturbance import add_actuator_delay
from ..model import SwingModel
from ..params import check_real
from .estimator import ImuEncoderSensors, SensorModel, SwingStateEstimator
from .wiring import SwingController, SwingControllerOptions, add_swing_controller, check_port

__all__ = ["SensingOptions", "MCU_SENSING", "TRUE_STATE", "ControllerChain", "add_controller_chain"]


@dataclass(frozen=True)
class SensingOptions:
    """What stands between the plant and the controller.

    Attributes:
        sensors: the MCU's sensors (:class:`~brach_drake.control.estimator.SensorModel`; its ``period_s`` is
            the chain's sample period).
        estimator_bandwidth_hz: the rate observer's bandwidth
            (:class:`~brach_drake.control.estimator.SwingStateEstimator`).
        actuator_delay_s: transport delay of the torque (s; a whole number of sample periods, >= 0).
        true_state: the controller reads the plant's true state (no sensors, no estimator); the delay still
            applies.
    """

    sensors: SensorModel = field(default_factory=SensorModel)
    estimator_bandwidth_hz: float = 30.0
    actuator_delay_s: float = 1e-3
    true_state: bool = False

    def __post_init__(self) -> None:
        owner = "SensingOptions"
        if not isinstance(self.sensors, SensorModel):
            raise ValueError(f"{owner}.sensors = {self.sensors!r}: must be a SensorModel")
        if not isinstance(self.true_state, bool):
            raise ValueError(f"{owner}.true_state = {self.true_state!r}: must be True or False")
        check_real(owner, "estimator_bandwidth_hz", self.estimator_bandwidth_hz, 0.0, lo_open=True, unit="Hz")
        check_real(owner, "actuator_delay_s", self.actuator_delay_s, 0.0, unit="s")
        steps = self.actuator_delay_s / self.period_s
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"{owner}.actuator_delay_s = {self.actuator_delay_s!r}: must be a whole number of sample "
                f"periods of {self.period_s} s"
            )

    @property
    def period_s(self) -> float:
        return self.sensors.period_s

    @property
    def delay_steps(self) -> int:
        return int(round(self.actuator_delay_s / self.period_s))


MCU_SENSING = SensingOptions()
"""The robot's: encoders in whole counts of the GM6020, the IMU, the 30 Hz observer, 1 ms of delay."""

TRUE_STATE = SensingOptions(true_state=True, actuator_delay_s=0.0)
"""The controller reads the plant's true state, with no delay."""


@dataclass(frozen=True)
class ControllerChain:
    """The chain's parts inside the caller's builder.

    Attributes:
        controller: the :class:`~brach_drake.control.controller.SwingController` (its ``u``, predictions
            and ``attempt``).
        x_hat: the output port the controller reads (the estimate, or the true state).
        sensors, estimator: the sensor and estimator systems (None with ``true_state``).
        delay: the actuator delay's system (None without delay).
    """

    controller: SwingController
    x_hat: OutputPort
    sensors: System | None
    estimator: System | None
    delay: System | None

    @property
    def u(self) -> OutputPort:
        return self.controller.u


def add_controller_chain(
    builder: DiagramBuilder,
    name: str,
    plans,
    state: OutputPort,
    actuation: InputPort,
    swing_clock: OutputPort,
    controller_model: SwingModel,
    options: SwingControllerOptions | None = None,
    sensing: SensingOptions | None = None,
    role: OutputPort | None = None,
    name_prefix: str = "",
) -> ControllerChain:
    """Add sensors, estimator, the controller ``name`` and the actuator delay between ``state`` and
    ``actuation`` (module docstring).

    Args:
        builder: the diagram under construction.
        name, plans, swing_clock, controller_model, options: as for
            :func:`~brach_drake.control.wiring.add_swing_controller`.
        state: output port (6) of the true swing state [q1, q2, q3, v1, v2, v3].
        actuation: the unconnected input port (2) the delayed torque drives.
        sensing: sensors, estimator and delay (default :data:`MCU_SENSING`).
        role: optional output port (1) whose change means new swing coordinates (a traverse's holding
            hand): the estimator starts afresh there.
        name_prefix: prefix of the added systems' names.
    """
    owner = "add_controller_chain"
    sensing = MCU_SENSING if sensing is None else sensing
    if not isinstance(sensing, SensingOptions):
        raise ValueError(f"{owner}: sensing must be a SensingOptions, got {sensing!r}")
    check_port(builder, state, OutputPort, 6, "state", owner)
    check_port(builder, actuation, InputPort, 2, "actuation", owner)
    if role is not None:
        check_port(builder, role, OutputPort, 1, "role", owner)
    sensors = estimator = None
    if sensing.true_state:
        x_hat = state
    else:
        sensors = builder.AddNamedSystem(f"{name_prefix}sensors", ImuEncoderSensors(sensing.sensors))
        estimator = builder.AddNamedSystem(
            f"{name_prefix}estimator",
            SwingStateEstimator(
                rate_hz=1.0 / sensing.period_s,
                velocity_bandwidth_hz=sensing.estimator_bandwidth_hz,
                model_params=controller_model.params,
            ),
        )
        builder.Connect(state, sensors.get_input_port())
        builder.Connect(sensors.GetOutputPort("measurements"), estimator.GetInputPort("measurements"))
        if role is not None:
            builder.Connect(role, estimator.GetInputPort("role"))
        x_hat = estimator.GetOutputPort("x_hat")
    controller = add_swing_controller(
        builder, name, plans, x_hat, swing_clock, controller_model, options, name_prefix
    )
    if estimator is not None:
        builder.Connect(controller.u, estimator.GetInputPort("u"))
    drive = add_actuator_delay(
        builder,
        actuation,
        sensing.actuator_delay_s,
        period_s=sensing.period_s,
        name=f"{name_prefix}actuator_delay",
    )
    builder.Connect(controller.u, drive)
    delay = None if drive is actuation else drive.get_system()
    return ControllerChain(controller, x_hat, sensors, estimator, delay)
