"""Pushes, random push schedules, the sensors' quantization and noise, and the actuator delay."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Sine

from brach_drake.control.chain import SensingOptions
from brach_drake.control.estimator import MEASUREMENTS, ImuEncoderSensors, SensorModel
from brach_drake.disturbance import (
    GM6020_COUNTS_PER_REV,
    EncoderQuantizer,
    Push,
    SensorNoise,
    SensorOptions,
    SpatialForceDisturbance,
    add_actuator_delay,
    random_pushes,
)
from brach_drake.kinematics import hand_position
from brach_drake.layout import SWING_STATE
from brach_drake.model import add_swing_robot
from brach_drake.params import PAPER_ROBOT


def _plant_with_push(pushes, switched: bool = False):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    dist = builder.AddSystem(SpatialForceDisturbance(plant, pushes, switched))
    builder.Connect(dist.get_output_port(), plant.get_applied_spatial_force_input_port())
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(2)))
    builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    return builder.Build(), plant, dist


def test_push_on_the_hand_acts_through_the_hand_jacobian(rng):
    """qdd(push) - qdd(no push) = M^-1 J^T F, with J from finite differences of the closed-form FK."""
    force = np.array([3.0, 0.0, -7.0])
    diagram, plant, dist = _plant_with_push([Push(0.1, 0.2, tuple(force))])
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    for _ in range(3):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 3), rng.uniform(-1, 1, 3)])
        plant.SetPositionsAndVelocities(pctx, x)
        acc = {}
        for t in (0.05, 0.15, 0.35):  # before, during, after the window
            ctx.SetTime(t)
            dist.set_active(dist.GetMyMutableContextFromRoot(ctx))
            acc[t] = plant.get_generalized_acceleration_output_port().Eval(pctx).copy()
        h = 1e-6
        J = np.column_stack(
            [
                (hand_position(PAPER_ROBOT, x[:3] + h * e) - hand_position(PAPER_ROBOT, x[:3] - h * e))
                / (2 * h)
                for e in np.eye(3)
            ]
        )
        M = plant.CalcMassMatrix(pctx)
        np.testing.assert_allclose(
            acc[0.15] - acc[0.05], np.linalg.solve(M, J.T @ force[[0, 2]]), rtol=1e-6, atol=1e-8
        )
        np.testing.assert_array_equal(acc[0.35], acc[0.05])
    ctx.SetTime(0.15)
    dist.set_active(dist.GetMyMutableContextFromRoot(ctx))
    (f,) = dist.get_output_port().Eval(dist.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(f.p_BoBq_B, [0.0, 0.0, PAPER_ROBOT.arm_length_m])  # the gripper centre
    assert plant.get_body(f.body_index).name() == "arm_right"


def test_push_changes_the_swing_by_the_impulse():
    """A short push on the passive robot from rest: the change of generalized momentum is J^T F dt."""
    force, dt = np.array([0.0, 0.0, 5.0]), 0.01
    diagram, plant, _ = _plant_with_push([Push(0.0, dt, tuple(force))])
    sim = Simulator(diagram)
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    q = np.array([0.0, 0.0, -np.pi + 0.3])
    plant.SetPositions(pctx, q)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    M = plant.CalcMassMatrix(pctx)
    J = plant.CalcJacobianTranslationalVelocity(
        pctx,
        __import__("pydrake.multibody.tree", fromlist=["JacobianWrtVariable"]).JacobianWrtVariable.kV,
        plant.GetFrameByName("hand_right"),
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    g = plant.CalcGravityGeneralizedForces(pctx)
    sim.AdvanceTo(dt)
    v = plant.GetVelocities(pctx)
    expected = np.linalg.solve(M, (J.T @ force + g) * dt)
    np.testing.assert_allclose(v, expected, rtol=0.02, atol=1e-4)


def test_pushes_act_exactly_within_their_windows_during_a_simulation():
    """The flags are discrete state switched by events: sampled by a simulation at the end of every step,
    the output is the pushes that acted over that step (start < t <= end: an edge's event is handled at
    the start of the next step), and the integrator stops at each edge."""
    pushes = [Push(0.0123, 0.05, (1.0, 0.0, 0.0)), Push(0.04, 0.0301, (0.0, 0.0, 2.0)),
              Push(-0.01, 0.02, (0.0, 0.0, -1.0))]
    diagram, plant, dist = _plant_with_push(pushes, switched=True)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), [0.0, 0.0, -np.pi + 0.3])
    dctx = dist.GetMyContextFromRoot(ctx)
    seen, times = [], []

    def monitor(root):
        t = root.get_time()
        times.append(t)
        got = [f.F_Bq_W.translational().tolist() for f in dist.get_output_port().Eval(dctx)]
        seen.append(got == [list(p.force_n) for p in pushes if p.start_s < t <= p.end_s])
        return EventStatus.DidNothing()

    sim.set_monitor(monitor)
    sim.Initialize()
    sim.AdvanceTo(0.12)
    assert all(seen) and len(seen) > 10
    for edge in (p.start_s for p in pushes[:2]):
        assert edge in times  # the integrator stepped to the window's start
    assert pushes[2].end_s in times and pushes[1].end_s in times


def test_random_pushes_are_seeded_and_in_range():
    a = random_pushes(3, 1.0, count=5, force_range_n=(2.0, 4.0))
    assert a == random_pushes(3, 1.0, count=5, force_range_n=(2.0, 4.0))
    assert a != random_pushes(4, 1.0, count=5, force_range_n=(2.0, 4.0))
    for p in a:
        assert 0 <= p.start_s and p.end_s <= 1.0
        assert 2.0 <= np.hypot(p.force_n[0], p.force_n[2]) <= 4.0 and p.force_n[1] == 0.0
    with pytest.raises(ValueError, match="duration_range_s"):
        random_pushes(0, 0.05, count=1)


def test_bad_pushes_raise():
    with pytest.raises(ValueError, match="duration"):
        Push(0.0, 0.0, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="force_n"):
        Push(0.0, 0.1, (1.0, 0.0))
    diagram_builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(diagram_builder, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    with pytest.raises(ValueError, match="no such body"):
        SpatialForceDisturbance(plant, [Push(0.0, 0.1, (1, 0, 0), body="tail")])
    with pytest.raises(ValueError, match="not on Push.body"):
        SpatialForceDisturbance(plant, [Push(0.0, 0.1, (1, 0, 0), body="body")])


def test_encoder_quantization_rounds_to_counts():
    """The one sensor model: the shoulder encoders read q2, q3 in whole counts of the GM6020."""
    sensors = ImuEncoderSensors(SensorModel(GM6020_COUNTS_PER_REV))
    ctx = sensors.CreateDefaultContext()
    x = np.array([0.1234567, -2.5, 4.0001, 1.0, -2.0, 3.0])
    sensors.get_input_port().FixValue(ctx, x)
    y = MEASUREMENTS.read(sensors.GetOutputPort("measurements").Eval(ctx), "encoder_angles")
    res = 2 * np.pi / 8192
    counts = y / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(np.abs(y - SWING_STATE.read(x, "q_actuated")) <= res / 2 + 1e-15)
    with pytest.raises(ValueError, match="counts_per_rev"):
        SensorModel(counts_per_rev=0)


def test_gyro_noise_is_reproducible_and_has_its_std():
    """The gyro reads d(q1 + q2)/dt plus white noise of its std, a pure function of (seed, sample)."""

    def gyro(seed: int, t: float) -> float:
        sensors = ImuEncoderSensors(SensorModel(gyro_noise_std_radps=0.5, seed=seed))
        ctx = sensors.CreateDefaultContext()
        ctx.SetTime(t)
        sensors.get_input_port().FixValue(ctx, SWING_STATE.zeros(v1=0.25, v2=0.5))
        return MEASUREMENTS.read(sensors.GetOutputPort("measurements").Eval(ctx), "gyro") - 0.75

    samples = np.array([gyro(7, k * 1e-3) for k in range(2000)])
    assert abs(samples.std() - 0.5) < 0.05 * 0.5 and abs(samples.mean()) < 0.05
    assert gyro(7, 0.0123) == gyro(7, 0.0127)  # held within a period
    assert gyro(7, 0.0123) != gyro(8, 0.0123)


def test_state_encoder_quantizer_rounds_to_counts():
    qz = EncoderQuantizer(GM6020_COUNTS_PER_REV)
    ctx = qz.CreateDefaultContext()
    x = np.array([0.1234567, -2.5, 4.0001, 1.0, -2.0, 3.0])
    qz.get_input_port().FixValue(ctx, x)
    y = qz.get_output_port().Eval(ctx)
    res = 2 * np.pi / 8192
    counts = y[:3] / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(np.abs(y[:3] - x[:3]) <= res / 2 + 1e-15)
    np.testing.assert_array_equal(y[3:], x[3:])
    with pytest.raises(ValueError, match="counts_per_rev"):
        EncoderQuantizer(0)


def test_sensor_noise_is_reproducible_and_has_its_std():
    n = SensorNoise([0.01, 0.5], seed=7, period_s=1e-3)
    samples = np.array([n.noise(k * 1e-3) for k in range(4000)])
    np.testing.assert_allclose(samples.std(axis=0), [0.01, 0.5], rtol=0.05)
    assert abs(samples.mean(axis=0)[1]) < 0.05
    np.testing.assert_array_equal(n.noise(0.0123), SensorNoise([0.01, 0.5], seed=7).noise(0.0123))
    np.testing.assert_array_equal(n.noise(0.0123), n.noise(0.0127))  # held within a period
    assert not np.array_equal(n.noise(0.0123), SensorNoise([0.01, 0.5], seed=8).noise(0.0123))


@pytest.mark.parametrize("steps", [1, 3])
def test_actuator_delay_shifts_a_sampled_command_by_whole_samples(steps):
    """Behind a 1 kHz sampled source (as the PID), the delayed command is the source's, ``steps`` ms late."""
    from pydrake.systems.primitives import PassThrough, ZeroOrderHold

    builder = DiagramBuilder()
    src = builder.AddSystem(Sine(np.ones(2), 2 * np.pi * np.ones(2), np.zeros(2)))
    zoh = builder.AddSystem(ZeroOrderHold(1e-3, 2))
    builder.Connect(src.get_output_port(0), zoh.get_input_port())
    out = builder.AddSystem(PassThrough(2))
    port = add_actuator_delay(builder, out.get_input_port(), steps * 1e-3)
    builder.Connect(zoh.get_output_port(), port)
    direct = LogVectorOutput(zoh.get_output_port(), builder, 1e-3)
    delayed = LogVectorOutput(out.get_output_port(), builder, 1e-3)
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.05)
    a = direct.FindLog(sim.get_context()).data().T
    b = delayed.FindLog(sim.get_context()).data().T
    np.testing.assert_allclose(b[steps:], a[:-steps], atol=1e-12)
    assert np.abs(a[5:]).max() > 0.1


def test_delay_options():
    builder = DiagramBuilder()
    from pydrake.systems.primitives import PassThrough

    out = builder.AddSystem(PassThrough(2))
    assert add_actuator_delay(builder, out.get_input_port(), 0.0) is out.get_input_port()
    assert add_actuator_delay(builder, out.get_input_port(), SensorOptions()) is out.get_input_port()
    with pytest.raises(ValueError, match="whole number"):
        add_actuator_delay(builder, out.get_input_port(), 1.5e-3)
    with pytest.raises(ValueError, match=r"delay_s = -0.001: must be a finite number >= 0 \(s\)"):
        add_actuator_delay(builder, out.get_input_port(), -1e-3)
    with pytest.raises(ValueError, match="whole number of sample periods"):
        SensingOptions(actuator_delay_s=1.5e-3)
