"""The excitation run on a (true, hidden) robot in a Drake simulation, logged like the robot's telemetry.

The diagram: the swing-model plant of the true robot (continuous), its motors (:class:`SwingMotors`: torque
scale and friction, the identification's model), encoder quantization (``brach_drake.disturbance``), and a
1 kHz tracker of the excitation's shoulder trajectory (PD plus the nominal model's feed-forward, clipped to
the motors' torque-speed line). The log holds what the robot reports: time, measured angles, commanded
torques, and the body IMU's gyro: the body's rate v1 + v2 with the IMU model's noise, turn-on bias, bias
random walk and ADC quantization (:class:`brach_drake.imu.ImuModel`, the ICM-20602, as in
``hardware.bridge``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput

from ..control.chain import MCU_SENSING
from ..disturbance import GM6020_COUNTS_PER_REV, SensorOptions, add_actuator_delay, add_sensor_chain
from ..imu import ImuModel
from ..layout import SWING_INPUT, SWING_STATE
from ..model import B_ACTUATION, add_swing_robot
from ..params import MotorParams, RobotParams
from .excitation import ExcitationResponse, hanging_wrist_angle
from .offsets import NO_OFFSETS, EncoderOffsets
from .regressor import COULOMB_SMOOTHING_RAD_S

ACTUATOR_DELAY_S = MCU_SENSING.actuator_delay_s
"""The torque command's transport delay, the campaigns' (``control.chain.MCU_SENSING``)."""

TELEMETRY_PERIOD_S = 1e-3
"""The controller's and the telemetry's period (the firmware's 1 kHz law)."""

BODY_IMU = ImuModel()
"""The body's IMU in the excitation's simulation: the ICM-20602 at 1 kHz, its datasheet's (uncalibrated)
turn-on gyro bias, seed 0."""


def motor_friction_nm(motor: MotorParams, v_actuated) -> np.ndarray:
    """The shoulders' friction torques b v + f_c tanh(v / v_s) (N m) at rates ``v_actuated`` = (v2, v3)."""
    v = np.asarray(v_actuated, float)
    b, fc = np.asarray(motor.viscous_friction_nms), np.asarray(motor.coulomb_friction_nm)
    return b * v + fc * np.tanh(v / COULOMB_SMOOTHING_RAD_S)


class SwingMotors(LeafSystem):
    """The shoulder motors of a robot: generalized force B (s * u) - F(v) from the command u (N m).

    F = [0, b v + f_c tanh(v / v_s)] per shoulder, s the torque scale (``RobotParams.motor``).

    Input ports:
        ``command`` (2): the shoulder torques u = [u2, u3] commanded (N m; ``SWING_INPUT``).
        ``state`` (6): the plant's x = [q1, q2, q3, v1, v2, v3] (``SWING_STATE``).

    Output ports:
        ``generalized_force`` (3): the motors' torque less their friction, on [q1, q2, q3] (N m).
    """

    def __init__(self, params: RobotParams):
        super().__init__()
        self._motor = params.motor
        self._scale = np.asarray(params.motor.torque_scale)
        self._u = self.DeclareVectorInputPort("command", SWING_INPUT.size)
        self._x = self.DeclareVectorInputPort("state", SWING_STATE.size)
        self.DeclareVectorOutputPort("generalized_force", BasicVector(3), self._calc)

    def _calc(self, context, output) -> None:
        u = np.asarray(self._u.Eval(context))
        v = SWING_STATE.read(np.asarray(self._x.Eval(context)), "v_actuated")
        friction = motor_friction_nm(self._motor, v)
        output.SetFromVector(B_ACTUATION @ (self._scale * u - friction))


class ExcitationTracker(LeafSystem):
    """PD tracking of the excitation's shoulder angles with the nominal feed-forward, sampled at 1 kHz and
    clipped to ``params.motor``'s torque-speed line.

    Input ports:
        ``state`` (6): the measured x = [q1, q2, q3, v1, v2, v3].

    Output ports:
        ``command`` (2): the shoulder torques [u2, u3] (N m), held between 1 kHz samples.
    """

    def __init__(self, params: RobotParams, plan: ExcitationResponse, kp: float = 30.0, kd: float = 1.0):
        super().__init__()
        self._params, self._plan, self._kp, self._kd = params, plan, kp, kd
        self._x = self.DeclareVectorInputPort("state", SWING_STATE.size)
        self._s = self.DeclareDiscreteState(SWING_INPUT.size)
        self.DeclarePeriodicDiscreteUpdateEvent(TELEMETRY_PERIOD_S, 0.0, self._update)
        self.DeclareStateOutputPort("command", self._s)

    def _update(self, context, discrete_state) -> None:
        t = context.get_time()
        x = np.asarray(self._x.Eval(context))
        plan = self._plan
        qd = [np.interp(t, plan.t, plan.x[:, SWING_STATE.index(f)]) for f in ("q2", "q3")]
        vd = [np.interp(t, plan.t, plan.x[:, SWING_STATE.index(f)]) for f in ("v2", "v3")]
        uff = [np.interp(t, plan.t, plan.u[:, j]) for j in range(SWING_INPUT.size)]
        v = SWING_STATE.read(x, "v_actuated")
        u = (
            np.asarray(uff)
            + self._kp * (np.asarray(qd) - SWING_STATE.read(x, "q_actuated"))
            + self._kd * (np.asarray(vd) - v)
        )
        limit = self._params.motor.torque_limit_nm(v)
        discrete_state.set_value(np.clip(u, -limit, limit))


@dataclass(frozen=True, eq=False)
class ExcitationLog:
    """What the robot logs during an excitation: t (N,) s, q (N, 3) measured rad, u (N, 2) commanded N m;
    gyro (N,) rad/s the body IMU's rate reading (d(q1 + q2)/dt plus its errors), None if not logged."""

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    gyro: np.ndarray | None = None


def add_robot_with_motors(builder: DiagramBuilder, robot: RobotParams):
    """The continuous swing plant of ``robot`` and its :class:`SwingMotors` (state in, not yet connected to
    the plant's force input): (plant, motors)."""
    from pydrake.multibody.plant import MultibodyPlant

    plant = builder.AddNamedSystem("plant", MultibodyPlant(time_step=0.0))
    add_swing_robot(plant, robot)
    plant.Finalize()
    return plant, builder.AddNamedSystem("motors", SwingMotors(robot))


def simulate_excitation(
    true_robot: RobotParams,
    nominal: RobotParams,
    plan: ExcitationResponse,
    counts_per_rev: int | None = GM6020_COUNTS_PER_REV,
    actuator_delay_s: float = ACTUATOR_DELAY_S,
    imu: ImuModel | None = BODY_IMU,
    encoder_offsets: EncoderOffsets = NO_OFFSETS,
) -> ExcitationLog:
    """Run ``plan`` (designed on ``nominal``) on ``true_robot``; the log the robot would write. The motors
    apply the command ``actuator_delay_s`` late (whole 1 ms periods). ``imu`` reads the body's true rate at
    each telemetry sample (None: no gyro in the log). The encoders read the true angles plus
    ``encoder_offsets`` before their quantization (the tracker and the log see the offset angles)."""
    if imu is not None and abs(imu.rate_hz * TELEMETRY_PERIOD_S - 1.0) > 1e-9:
        raise ValueError(
            f"simulate_excitation: imu.rate_hz = {imu.rate_hz!r}: must be the telemetry's "
            f"{1.0 / TELEMETRY_PERIOD_S:g} Hz"
        )
    builder = DiagramBuilder()
    plant, motors = add_robot_with_motors(builder, true_robot)
    tracker = builder.AddNamedSystem("tracker", ExcitationTracker(nominal, plan))
    read = plant.get_state_output_port()
    if encoder_offsets != NO_OFFSETS:  # measured = true + offset, on the angles only
        offset = builder.AddNamedSystem(
            "encoder_offsets",
            ConstantVectorSource(SWING_STATE.zeros(q=encoder_offsets.vector)),
        )
        adder = builder.AddNamedSystem("encoder_offset_adder", Adder(2, SWING_STATE.size))
        builder.Connect(read, adder.get_input_port(0))
        builder.Connect(offset.get_output_port(), adder.get_input_port(1))
        read = adder.get_output_port()
    measured = add_sensor_chain(builder, read, SensorOptions(counts_per_rev=counts_per_rev))
    builder.Connect(measured, tracker.get_input_port())
    command_port = add_actuator_delay(
        builder, motors.get_input_port(0), SensorOptions(actuator_delay_s=actuator_delay_s), SWING_INPUT.size
    )
    builder.Connect(tracker.get_output_port(), command_port)
    builder.Connect(plant.get_state_output_port(), motors.get_input_port(1))
    builder.Connect(motors.get_output_port(), plant.get_applied_generalized_force_input_port())
    state_log = LogVectorOutput(measured, builder, TELEMETRY_PERIOD_S)
    command_log = LogVectorOutput(tracker.get_output_port(), builder, TELEMETRY_PERIOD_S)
    true_log = LogVectorOutput(plant.get_state_output_port(), builder, TELEMETRY_PERIOD_S)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(SWING_INPUT.size))
    # the robot starts at rest where its encoders read the plan's start (no step for the tracker)
    q2, q3 = SWING_STATE.read(plan.x[0], "q_actuated") - encoder_offsets.vector[1:]
    x0 = SWING_STATE.zeros(q1=hanging_wrist_angle(true_robot, q2, q3), q2=q2, q3=q3)
    plant.SetPositionsAndVelocities(plant_context, x0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-6)
    simulator.AdvanceTo(float(plan.t[-1]))
    xs, us, xt = state_log.FindLog(context), command_log.FindLog(context), true_log.FindLog(context)
    n = min(xs.num_samples(), us.num_samples(), xt.num_samples())
    gyro = None
    if imu is not None:
        x_true = xt.data().T[:n]
        body_rate = SWING_STATE.read(x_true, "v1") + SWING_STATE.read(x_true, "v2")
        gyro = imu.sample(body_rate, np.zeros((n, 2))).gyro_radps  # the accelerometer is not used
    return ExcitationLog(
        xs.sample_times()[:n], xs.data().T[:n, SWING_STATE.slice("q")], us.data().T[:n], gyro
    )
