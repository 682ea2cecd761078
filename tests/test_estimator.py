"""SwingStateEstimator: what the MCU measures -> x_hat, against the plant's true state."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

from brach_drake.control.estimator import ImuEncoderSensors, SensorModel, SwingStateEstimator
from brach_drake.model import add_swing_robot
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)


def _errors(plan, model_params, sensors=None):
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(b, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    src = b.AddSystem(TrajectorySource(plan.u_desired()))
    b.Connect(src.get_output_port(), plant.get_actuation_input_port())
    s = b.AddSystem(ImuEncoderSensors(sensors or SensorModel()))
    e = b.AddSystem(SwingStateEstimator(model_params=model_params))
    b.Connect(src.get_output_port(), e.GetInputPort("u"))
    b.Connect(plant.get_state_output_port(), s.get_input_port())
    b.Connect(s.GetOutputPort("measurements"), e.GetInputPort("measurements"))
    lx = LogVectorOutput(plant.get_state_output_port(), b, 1e-3)
    lh = LogVectorOutput(e.get_output_port(), b, 1e-3)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), plan.x[0])
    sim.AdvanceTo(0.6)
    x, xh = lx.FindLog(ctx).data().T, lh.FindLog(ctx).data().T
    return xh[1:] - x[1:]


def test_estimate_follows_the_true_state_along_a_swing(plan):
    """8192-count encoders, gyro integration, rate filter with the (10 % heavier) model's acceleration."""
    err = _errors(plan, PAPER_ROBOT.replace(arm_mass_kg=1.1 * PAPER_ROBOT.arm_mass_kg))
    rms = np.sqrt((err**2).mean(axis=0))
    assert np.all(np.abs(err[:, :3]) < 1.5e-3)  # angles: half a count plus the gyro integral
    assert np.all(rms[3:] < 0.08)  # rad/s
    # without the model's acceleration the filter lags the swing's accelerations: clearly worse (at the
    # default 30 Hz, 1.9x on v2 and 3.5x on v3)
    rms_kinematic = np.sqrt((_errors(plan, None) ** 2).mean(axis=0))
    assert np.all(rms_kinematic[4:] > 1.5 * rms[4:])


def test_gyro_bias_drifts_q1_by_bias_times_time(plan):
    bias = 0.01
    err = _errors(plan, PAPER_ROBOT, SensorModel(gyro_bias_radps=bias))
    t = 1e-3 * np.arange(1, len(err) + 1)
    assert np.allclose(err[-50:, 0], bias * t[-50:], atol=1.5e-3)


def test_wrong_parameters_fail_clearly():
    with pytest.raises(ValueError, match="velocity_bandwidth_hz"):
        SwingStateEstimator(velocity_bandwidth_hz=200.0)
    with pytest.raises(ValueError, match="rate_hz"):
        SwingStateEstimator(rate_hz=-1.0)
    with pytest.raises(ValueError, match="counts_per_rev"):
        SensorModel(counts_per_rev=0)
    with pytest.raises(ValueError, match="model_params"):
        SwingStateEstimator(model_params="paper")


def test_a_whole_turn_jump_of_an_encoder_angle_is_a_branch_change_not_a_motion():
    """A traverse wraps its swing coordinates to the reference's branch, so an angle can jump by 2 pi between
    samples. The estimate follows the jump (its angle is the new reading) and its rate does not see it: v3
    stays at the true 0.5 rad/s. Without the branch rule the 2 pi step drives the rate observer far off."""
    from pydrake.trajectories import PiecewisePolynomial

    t = np.arange(0.0, 0.3, 1e-3)
    q3 = 0.5 * t + np.where(t >= 0.1, 2 * np.pi, 0.0)
    meas = np.vstack([np.zeros_like(t), q3, np.zeros_like(t), np.zeros_like(t)])  # MEASUREMENTS rows
    b = DiagramBuilder()
    src = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, meas)))
    e = b.AddSystem(SwingStateEstimator())
    b.Connect(src.get_output_port(), e.GetInputPort("measurements"))
    log = LogVectorOutput(e.get_output_port(), b, 1e-3)
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.25)
    data = log.FindLog(sim.get_context())
    ts, xh = data.sample_times(), data.data().T
    settled = ts > 0.08  # the observer starts from rest at t = 0
    np.testing.assert_allclose(xh[settled, 5], 0.5, atol=0.02)
    after = ts >= 0.1 + 1e-9
    np.testing.assert_allclose(xh[after, 2], 0.5 * ts[after] + 2 * np.pi, atol=1e-12)  # the reading itself
