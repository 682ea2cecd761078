"""The generated C swing model (embedded/firmware/swing_model_gen.{h,c}): current with its generator, and
equal to the Python kernels, to Drake's MultibodyPlant and to a closed-form IMU at random states (float32)."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from brach_drake.codegen import default_output_dir, generate_c, imu_jacobian_function
from brach_drake.ekf import firmware_library
from brach_drake.params import DISTURBANCE_ROBOT, GRAVITY_MPS2, PAPER_ROBOT
from brach_drake.symbolic_dynamics import compiled_swing_dynamics


@pytest.fixture(scope="module")
def lib():
    return firmware_library()


def _f(a):
    a = np.asarray(a, np.float32).ravel()
    return (ctypes.c_float * len(a))(*a)


def _out(n):
    return (ctypes.c_float * n)()


def _states(rng, n=40):
    q = rng.uniform(-1.5, 1.5, (n, 3))
    v = rng.uniform(-4.0, 4.0, (n, 3))
    u = rng.uniform(-1.5, 1.5, (n, 2))
    return q, v, u


def test_checked_in_file_is_current():
    header, source = generate_c(PAPER_ROBOT)
    d = default_output_dir()
    assert (d / "swing_model_gen.h").read_text() == header, "run python -m brach_drake.codegen"
    assert (d / "swing_model_gen.c").read_text() == source, "run python -m brach_drake.codegen"
    assert "paper_robot" in source.splitlines()[1]
    # a different robot gives a different file: the check can fail
    assert generate_c(DISTURBANCE_ROBOT)[1] != source


def test_mass_matrix_and_bias_equal_drake(lib, paper_model, rng):
    for q, v in zip(*_states(rng)[:2], strict=True):
        m, h = _out(6), _out(3)
        lib.bd_swing_mass_bias(_f(q), _f(v), m, h)
        M = paper_model.mass_matrix(q)
        h_drake = paper_model.bias(q, v) + paper_model.gravity(q)
        assert np.allclose(np.array(m[:]), M[np.triu_indices(3)], rtol=1e-5, atol=1e-6)
        assert np.allclose(np.array(h[:]), h_drake, rtol=1e-5, atol=1e-5 * np.abs(h_drake).max())


def test_accelerations_and_jacobians_equal_the_python_kernels(lib, rng):
    dyn = compiled_swing_dynamics(PAPER_ROBOT)
    q, v, u = _states(rng)
    x = np.hstack([q, v])
    f_py, fx_py, fu_py = dyn.jacobians(x, u)
    for i in range(len(x)):
        a = _out(3)
        assert lib.bd_swing_accelerations(_f(q[i]), _f(v[i]), _f(u[i]), a) == 1
        assert np.allclose(a[:], f_py[i, 3:], rtol=1e-4, atol=1e-4 * np.abs(f_py[i, 3:]).max())
        f, fx, fu = _out(6), _out(36), _out(12)
        assert lib.bd_swing_jacobians(_f(x[i]), _f(u[i]), f, fx, fu) == 1
        for c, py in ((f, f_py[i]), (fx, fx_py[i].ravel()), (fu, fu_py[i].ravel())):
            c = np.array(c[:])
            assert np.allclose(c, py, rtol=1e-4, atol=2e-4 * np.abs(py).max()), (c, py)


def _imu_closed_form(q, v, vdot):
    """The IMU at the body's midpoint from planar geometry (the SIL bridge's convention): shoulder at
    L (sin q1, -cos q1), IMU half a body length further along (sin beta, -cos beta), beta = q1 + q2."""
    L, lb = PAPER_ROBOT.arm_length_m, 0.5 * PAPER_ROBOT.body_length_m
    beta, wb, ab = q[0] + q[1], v[0] + v[1], vdot[0] + vdot[1]

    def n(t):
        return np.array([np.cos(t), np.sin(t)])

    def tan(t):
        return np.array([-np.sin(t), np.cos(t)])

    acc = L * (n(q[0]) * vdot[0] + tan(q[0]) * v[0] ** 2) + lb * (n(beta) * ab + tan(beta) * wb**2)
    f = acc + np.array([0.0, GRAVITY_MPS2])
    return np.array([wb, f @ n(beta), f @ tan(beta)])


def test_imu_prediction_equals_closed_form_kinematics(lib, rng):
    q, v, _ = _states(rng)
    vdot = rng.uniform(-20.0, 20.0, q.shape)
    py = imu_jacobian_function(PAPER_ROBOT)
    for i in range(len(q)):
        y = _out(3)
        lib.bd_imu_predict(_f(q[i]), _f(v[i]), _f(vdot[i]), y)
        truth = _imu_closed_form(q[i], v[i], vdot[i])
        assert np.allclose(y[:], truth, rtol=1e-5, atol=1e-4)
        y2, H = _out(3), _out(27)
        lib.bd_imu_jacobian(_f(q[i]), _f(v[i]), _f(vdot[i]), y2, H)
        assert np.allclose(y2[:], truth, rtol=1e-5, atol=1e-4)
        # the Jacobian against central differences of the closed form
        z = np.concatenate([q[i], v[i], vdot[i]])
        eps = 1e-6
        fd = np.array([_imu_closed_form(*np.split(z + eps * e, 3))
                       - _imu_closed_form(*np.split(z - eps * e, 3)) for e in np.eye(9)]).T / (2 * eps)
        assert np.allclose(np.array(H[:]).reshape(3, 9), fd, rtol=1e-4, atol=1e-4)
        y_py, H_py = py(q[i], v[i], vdot[i])
        assert np.allclose(y_py, truth, atol=1e-9) and np.allclose(H_py, fd, atol=1e-5)
    # at rest the accelerometer reads g (sin beta, cos beta): the firmware's tilt convention (estimator.h)
    y = _out(3)
    lib.bd_imu_predict(_f([0.3, 0.2, 0.0]), _f(np.zeros(3)), _f(np.zeros(3)), y)
    assert np.allclose(y[:], [0.0, GRAVITY_MPS2 * np.sin(0.5), GRAVITY_MPS2 * np.cos(0.5)], atol=1e-5)


def test_a_singular_mass_matrix_is_reported(lib):
    a = _out(3)
    assert lib.bd_swing_accelerations(_f([np.nan, 0, 0]), _f(np.zeros(3)), _f(np.zeros(2)), a) == 0
    assert np.all(np.isnan(a[:]))
