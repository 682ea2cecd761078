"""The identification model: the regressor against Drake's MultibodyPlant, the base parameters, the motor
terms of RobotParams."""

import numpy as np
import pytest

from brach_drake.identify.regressor import (
    COULOMB_SMOOTHING_RAD_S,
    THETA,
    base_parameters,
    nominal_theta,
    swing_regressor,
)
from brach_drake.layout import SWING_STATE
from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT, MotorParams

# A robot unlike the paper's (heavier body, lighter arms), so that the check is not tuned to one design.
OTHER = PAPER_ROBOT.replace(arm_mass_kg=0.5, arm_inertia_inplane_kgm2=0.003, body_mass_kg=1.6,
                            body_length_m=0.12, body_inertia_inplane_kgm2=0.009,
                            body_inertia_axial_kgm2=0.006)


def _random_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 3)), rng.uniform(-4, 4, (n, 3)), rng.uniform(-20, 20, (n, 3))


def _plant_inverse_dynamics(model: SwingModel, q, v, vdot) -> np.ndarray:
    return np.array([model.mass_matrix(q[k]) @ vdot[k] + model.bias(q[k], v[k]) + model.gravity(q[k])
                     for k in range(len(q))])


@pytest.mark.parametrize("params", [PAPER_ROBOT, OTHER], ids=["paper", "other"])
def test_regressor_times_theta_is_the_plants_inverse_dynamics(params):
    q, v, vdot = _random_states(40, seed=1)
    Y = swing_regressor(params)(q, v, vdot)
    tau = _plant_inverse_dynamics(SwingModel(params), q, v, vdot)
    # all three rows, the passive wrist's included (zero torque on the robot, yet the row constrains theta)
    np.testing.assert_allclose(Y @ nominal_theta(params), tau, atol=1e-10 * np.abs(tau).max())
    assert np.abs(tau[:, SWING_STATE.index("q1")]).max() > 0.1  # the wrist row is not trivially zero


def test_the_regressor_check_can_fail():
    # theta of another robot (same geometry, other masses) does not reproduce the paper robot's plant
    q, v, vdot = _random_states(10, seed=2)
    Y = swing_regressor(PAPER_ROBOT)(q, v, vdot)
    tau = _plant_inverse_dynamics(SwingModel(PAPER_ROBOT), q, v, vdot)
    wrong = nominal_theta(PAPER_ROBOT.replace(body_mass_kg=PAPER_ROBOT.body_mass_kg * 1.01))
    assert np.abs(Y @ wrong - tau).max() > 1e-3


def test_friction_columns_are_the_motor_model():
    motor = MotorParams(viscous_friction_left_nms=0.03, viscous_friction_right_nms=0.04,
                        coulomb_friction_left_nm=0.01, coulomb_friction_right_nm=0.02)
    params = PAPER_ROBOT.replace(motor=motor)
    q, v, vdot = _random_states(20, seed=3)
    Y = swing_regressor(params)(q, v, vdot)
    rigid = _plant_inverse_dynamics(SwingModel(params), q, v, vdot)
    friction = np.zeros_like(v)
    for row, i in ((SWING_STATE.index("q2"), 0), (SWING_STATE.index("q3"), 1)):
        friction[:, row] = (motor.viscous_friction_nms[i] * v[:, row]
                            + motor.coulomb_friction_nm[i] * np.tanh(v[:, row] / COULOMB_SMOOTHING_RAD_S))
    np.testing.assert_allclose(Y @ nominal_theta(params), rigid + friction, atol=1e-10)


def test_base_parameters_reproduce_the_regressor_and_count():
    base = base_parameters(PAPER_ROBOT)
    # 12 inertial parameters of a pinned chain lose 3 (the wrist-side link's mass, one per distal link's mass
    # merged into its parent: see docs/identification.md); the 4 friction parameters all stay
    assert base.size == THETA.size - 3
    q, v, vdot = _random_states(30, seed=4)  # other states than those that found the base
    Y = swing_regressor(PAPER_ROBOT)(q, v, vdot)
    theta = nominal_theta(OTHER.replace(arm_length_m=PAPER_ROBOT.arm_length_m))
    np.testing.assert_allclose(base.columns(Y) @ base.of(theta), Y @ theta, atol=1e-10)
    # and the dropped directions are truly invisible: a step along one changes no torque
    null = np.zeros(THETA.size)
    null[list(base.dependent)] = 1.0
    null[list(base.independent)] = -base.beta.sum(axis=1)
    np.testing.assert_allclose(Y @ null, 0.0, atol=1e-10)
    assert np.abs(Y[..., list(base.dependent)]).max() > 0.1  # the dependent columns are not zero columns


def test_motor_terms_default_to_the_ideal_motor_and_validate():
    m = MotorParams()
    assert m.viscous_friction_nms == (0.0, 0.0) and m.coulomb_friction_nm == (0.0, 0.0)
    assert m.torque_scale == (1.0, 1.0)
    m = MotorParams(viscous_friction_left_nms=0.02, viscous_friction_right_nms=0.03, torque_scale_right=0.9)
    assert m.viscous_friction_nms == (0.02, 0.03) and m.torque_scale == (1.0, 0.9)
    hash(PAPER_ROBOT.replace(motor=m))  # still a cache key
    with pytest.raises(ValueError, match=r"viscous_friction_right_nms = -0.01: must be a finite number >= 0"):
        MotorParams(viscous_friction_right_nms=-0.01)
    with pytest.raises(ValueError, match=r"coulomb_friction_left_nm = nan: must be a finite number >= 0"):
        MotorParams(coulomb_friction_left_nm=float("nan"))
    with pytest.raises(ValueError, match=r"torque_scale_left = 0.0: must be a finite number > 0"):
        MotorParams(torque_scale_left=0.0)


def test_shoulder_encoder_offsets_are_turns_of_the_first_moments_and_the_wrists_is_not():
    # measured = true + offset. The plant's torques at the true angles (Drake, independent of the regressor)
    # are the regressor at the measured angles with the first moments turned by the offset: q3's turns the
    # swing arm's, q2's the body's and the swing arm's; nothing absorbs q1's (docs/identification.md)
    from brach_drake.identify.offsets import offset_from_first_moment, rotate_first_moment

    q, v, vdot = _random_states(40, seed=7)
    truth = _plant_inverse_dynamics(SwingModel(OTHER), q, v, vdot)
    Y = swing_regressor(OTHER)
    theta = nominal_theta(OTHER)
    offset = 0.03
    q3 = rotate_first_moment(theta, "arm_right", offset)
    np.testing.assert_allclose(Y(q + [0.0, 0.0, offset], v, vdot) @ q3, truth, atol=1e-9)
    q2 = rotate_first_moment(rotate_first_moment(theta, "body", offset), "arm_right", offset)
    np.testing.assert_allclose(Y(q + [0.0, offset, 0.0], v, vdot) @ q2, truth, atol=1e-9)
    # the convention that names them: the turn of a first moment from its link's axis
    assert offset_from_first_moment(q3[THETA.index("mx_arm_right")], q3[THETA.index("mz_arm_right")]) \
        == pytest.approx(offset)
    assert offset_from_first_moment(q2[THETA.index("mx_body")], q2[THETA.index("mz_body")]) \
        == pytest.approx(offset)
    # guard: the turn is needed (the unturned theta misses), and q1's offset leaves a residual that no base
    # parameters remove (it is identifiable), while q2's and q3's leave none
    assert np.abs(Y(q + [0.0, 0.0, offset], v, vdot) @ theta - truth).max() > 1e-3
    base = base_parameters(OTHER)

    def best_residual(offsets):
        W = base.columns(Y(q + np.asarray(offsets), v, vdot)).reshape(-1, base.size)
        x, *_ = np.linalg.lstsq(W, truth.reshape(-1), rcond=None)
        return np.linalg.norm(W @ x - truth.reshape(-1)) / np.linalg.norm(truth)

    assert best_residual([0.0, offset, 0.0]) < 1e-12 and best_residual([0.0, 0.0, offset]) < 1e-12
    assert best_residual([offset, 0.0, 0.0]) > 1e-4
