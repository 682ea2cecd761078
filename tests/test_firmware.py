"""The MCU firmware (embedded/): C unit tests and fuzzer under ASan/UBSan, the STM32F427 build and its size,
and the firmware's control law and dynamics compared with the Python library (through ctypes)."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from brach_drake.control.pid import CascadedPidParams, PidGains, PidLawState, cascaded_pid_law
from brach_drake.hardware import robot_header
from brach_drake.model import SwingModel
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, MotorParams

ROOT = Path(__file__).resolve().parents[1]
EMB = ROOT / "embedded"


def _make(*targets: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "-C", str(EMB), "--no-print-directory", *targets],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=600,
    )


@pytest.fixture(scope="module")
def lib():
    r = _make("lib")
    assert r.returncode == 0, r.stdout + r.stderr
    so = ctypes.CDLL(str(EMB / "build" / "host" / "libbdfw.so"))
    f = ctypes.c_float
    so.bd_pid_step.restype = f
    so.bd_pid_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, f, f, f, f, f, ctypes.c_void_p]
    so.bd_iol_task.restype = ctypes.c_int
    return so


class PidParams(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_float)
        for n in ("kp_pos", "ki_pos", "kd_pos", "kp_vel", "ki_vel", "kd_vel", "i_max", "tau_max", "dt")
    ]


class PidState(ctypes.Structure):
    _fields_ = [
        ("i_pos", ctypes.c_float),
        ("i_vel", ctypes.c_float),
        ("ev_prev", ctypes.c_float),
        ("started", ctypes.c_int),
    ]


class Robot(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("L", "Lb", "ma", "mb", "Ia", "Ib", "g")]


class IolParams(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("kp", "kd", "sv_ratio")]


def _f(a) -> ctypes.Array:
    a = np.ascontiguousarray(a, dtype=np.float32)
    return (ctypes.c_float * a.size)(*a.ravel())


def _np(buf, shape) -> np.ndarray:
    return np.array(buf[:], dtype=float).reshape(shape)


def test_host_unit_tests_and_fuzzer_under_sanitizers():
    r = _make("test-host", env={"FUZZ_SECONDS": "0.5"})
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    assert re.search(r"\d+ checks, 0 failures", out), out[-2000:]
    assert out.count("fuzz: seed") == 3 and "runtime error" not in out and "AddressSanitizer" not in out
    # the stateful fuzzer went through every mode, completed swings, and met its invariants every tick
    runs = re.findall(
        r"fuzz_session: seed \d+, \d+ ticks: IDLE (\d+) HOMING (\d+) READY (\d+) SWING (\d+) HOLD (\d+) "
        r"FAULT (\d+); (\d+) swings completed.*: ok",
        out,
    )
    assert len(runs) == 2, out[-2000:]
    for run in runs:
        visits = list(map(int, run))
        assert min(visits[:6]) > 1000 and visits[6] >= 10, run


def test_target_build_links_and_fits_the_stm32f427():
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (make -C embedded toolchain installs it as root)")
    r = _make("target", "size-check")
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    m = re.search(r"flash (\d+) / (\d+) bytes .* RAM (\d+) / (\d+) bytes", r.stdout)
    assert m, r.stdout
    flash, flash_max, ram, ram_max = map(int, m.groups())
    assert flash_max == 2048 * 1024 and ram_max == 192 * 1024
    assert 0 < flash < flash_max and 0 < ram < ram_max
    assert (EMB / "build" / "target" / "brach_fw.bin").stat().st_size > 1000
    # the README quotes the measured figure (within 2 %: small firmware changes need not touch it)
    readme = (ROOT / "README.md").read_text()
    quoted = re.search(r"([0-9.]+) KiB flash \(([0-9 ]+) bytes\)", readme)
    assert quoted, "README: firmware row must give 'N KiB flash (M bytes)'"
    kib, nbytes = float(quoted.group(1)), int(quoted.group(2).replace(" ", ""))
    assert abs(nbytes - flash) <= 0.02 * flash and abs(kib * 1024 - nbytes) < 52, (quoted.group(0), flash)


def test_robot_header_is_the_papers_robot():
    """The generated header against RobotParams' fields, named here (not through the generator's mapping)."""
    d = robot_header.parse((EMB / robot_header.HEADER_PATH).read_text())
    P = PAPER_ROBOT
    assert d == pytest.approx(
        {
            "ARM_LENGTH": P.arm_length_m,
            "ARM_MASS": P.arm_mass_kg,
            "ARM_INERTIA": P.arm_inertia_inplane_kgm2,
            "BODY_LENGTH": P.body_length_m,
            "BODY_MASS": P.body_mass_kg,
            "BODY_INERTIA": P.body_inertia_inplane_kgm2,
            "GRAVITY": GRAVITY_MPS2,
            "MOTOR_CONTINUOUS_TORQUE_NM": P.motor.continuous_torque_nm,
            "CAPTURE_RADIUS_M": P.capture_radius_m,
        },
        rel=0,
        abs=0,
    )


def test_robot_header_is_what_its_generator_writes():
    text = (EMB / robot_header.HEADER_PATH).read_text()
    assert text == robot_header.render(), (
        "robot_params.h is stale: run `python -m brach_drake.hardware.robot_header`"
    )
    assert robot_header.mismatches(text) == []


def test_the_header_check_can_fail():
    """Another motor, or an edited header, is caught and named."""
    text = (EMB / robot_header.HEADER_PATH).read_text()
    faster = replace(PAPER_ROBOT, motor=MotorParams(continuous_torque_nm=1.5, stall_torque_nm=1.5))
    assert robot_header.render(faster) != text
    assert robot_header.mismatches(text, faster) == [
        "BD_ROBOT_MOTOR_CONTINUOUS_TORQUE_NM = 1.2, the robot's is 1.5"
    ]
    edited = text.replace("#define BD_ROBOT_ARM_MASS 0.384", "#define BD_ROBOT_ARM_MASS 0.385")
    assert robot_header.mismatches(edited) == ["BD_ROBOT_ARM_MASS = 0.385, the robot's is 0.384"]
    gone = text.replace("#define BD_ROBOT_GRAVITY", "#define BD_ROBOT_GRAVITY_X")
    assert len(robot_header.mismatches(gone)) == 2


def test_the_firmware_clamps_at_the_motors_continuous_torque(lib):
    """The compiled law saturates at RobotParams.motor.continuous_torque_nm (through BD_TAU_MAX)."""
    params = PidParams()
    lib.bd_pid_default_params(ctypes.byref(params))
    assert params.tau_max == pytest.approx(np.float32(PAPER_ROBOT.motor.continuous_torque_nm), rel=0, abs=0)
    state = PidState()
    lib.bd_pid_reset(ctypes.byref(state))
    tau = lib.bd_pid_step(ctypes.byref(params), ctypes.byref(state), 1.0, 0.0, 0.0, 0.0, 0.0, None)
    assert tau == pytest.approx(np.float32(PAPER_ROBOT.motor.continuous_torque_nm), rel=0, abs=0)


def test_firmware_pid_equals_the_python_law_sample_by_sample(lib):
    """Same law, same order of operations, including saturation, anti-windup and the derivative term."""
    gains = dict(kp_pos=20.0, ki_pos=3.0, kd_pos=0.5, kp_vel=1.0, ki_vel=8.0, kd_vel=0.002)
    cp = PidParams(**gains, i_max=0.05, tau_max=1.2, dt=1e-3)
    py = CascadedPidParams(
        position=PidGains(gains["kp_pos"], gains["ki_pos"], gains["kd_pos"]),
        velocity=PidGains(gains["kp_vel"], gains["ki_vel"], gains["kd_vel"]),
        integrator_limit=0.05,
        torque_limit_nm=1.2,
    )
    states = [PidState(), PidState()]
    memory = PidLawState.zeros()
    rng = np.random.default_rng(7)
    saturated = 0
    for k in range(400):
        q_d, q = rng.normal(0, 0.05, 2) + 0.02 * np.sin(k / 30), rng.normal(0, 0.05, 2)
        v_d, v = rng.normal(0, 0.3, 2), rng.normal(0, 0.3, 2)
        u_add = rng.normal(0, 0.5, 2) if k % 3 == 0 else np.zeros(2)
        q_d, q, v_d, v, u_add = (np.float32(a).astype(float) for a in (q_d, q, v_d, v, u_add))
        tau_py, _, memory = cascaded_pid_law(py, q_d, v_d, q, v, memory, u_add)
        tau_c = [
            lib.bd_pid_step(
                ctypes.byref(cp), ctypes.byref(states[j]), q_d[j], q[j], v_d[j], v[j], u_add[j], None
            )
            for j in range(2)
        ]
        saturated += int(np.any(np.abs(tau_py) >= 1.2 - 1e-9))
        np.testing.assert_allclose(tau_c, tau_py, rtol=2e-4, atol=2e-5, err_msg=f"sample {k}")
        np.testing.assert_allclose([s.i_vel for s in states], memory.i_vel, atol=2e-6)
        np.testing.assert_allclose([s.i_pos for s in states], memory.i_pos, atol=2e-6)
    assert saturated > 20  # the comparison covered saturated samples


def test_firmware_dynamics_equal_drake(lib):
    """The closed-form M, C, G, FK, J and Jdot v of control.c against the Drake swing model."""
    model = SwingModel(PAPER_ROBOT)
    robot = Robot()
    lib.bd_robot_default(ctypes.byref(robot))
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3) + np.array([0, 0, -np.pi])
        v = rng.normal(0, 3, 3)
        q32, v32 = np.float32(q).astype(float), np.float32(v).astype(float)
        M, C, G = (ctypes.c_float * 9)(), (ctypes.c_float * 3)(), (ctypes.c_float * 3)()
        lib.bd_dynamics(ctypes.byref(robot), _f(q32), _f(v32), M, C, G)
        np.testing.assert_allclose(_np(M, (3, 3)), model.mass_matrix(q32), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(_np(C, 3), model.bias(q32, v32), rtol=1e-4, atol=2e-6)
        np.testing.assert_allclose(_np(G, 3), model.gravity(q32), rtol=1e-5, atol=2e-6)
        p, J, jd = (ctypes.c_float * 2)(), (ctypes.c_float * 6)(), (ctypes.c_float * 2)()
        lib.bd_fk(ctypes.byref(robot), _f(q32), p)
        lib.bd_jacobian(ctypes.byref(robot), _f(q32), J)
        lib.bd_jdot_qdot(ctypes.byref(robot), _f(q32), _f(v32), jd)
        np.testing.assert_allclose(_np(p, 2), model.hand_position(q32), atol=2e-6)
        np.testing.assert_allclose(_np(J, (2, 3)), model.hand_jacobian(q32), atol=2e-6)
        np.testing.assert_allclose(
            _np(jd, 2), model.hand_jacobian_dot_times_v(q32, v32), rtol=1e-4, atol=2e-5
        )


def test_firmware_iol_term_linearises_the_hand_error(lib):
    """u_task of the MCU makes yddot = nu on the Drake model (away from singular A: no damping)."""
    model = SwingModel(PAPER_ROBOT)
    robot, iol = Robot(), IolParams()
    lib.bd_robot_default(ctypes.byref(robot))
    lib.bd_iol_default_params(ctypes.byref(iol))
    from brach_drake.control.iol import IolParams as PyIolParams

    py = PyIolParams()  # the MCU's defaults are the library's
    assert (iol.kp, iol.kd, iol.sv_ratio) == pytest.approx((py.kp, py.kd, py.singular_value_ratio))
    q = np.float32([-0.5, 0.2, -4.4]).astype(float)
    v = np.float32([1.5, -0.5, 2.0]).astype(float)
    p_d, pdot_d, pddot_d = np.array([0.1, -0.3]), np.array([0.4, 0.2]), np.array([1.0, -2.0])
    u = (ctypes.c_float * 2)()
    assert (
        lib.bd_iol_task(
            ctypes.byref(robot), ctypes.byref(iol), _f(q), _f(v), _f(p_d), _f(pdot_d), _f(pddot_d), u
        )
        == 0
    )
    u = _np(u, 2)
    qdd = model.accelerations(q, v, u)
    J = model.hand_jacobian(q)
    y = p_d - model.hand_position(q)
    ydot = pdot_d - J @ v
    yddot = pddot_d - J @ qdd - model.hand_jacobian_dot_times_v(q, v)
    np.testing.assert_allclose(yddot, -100.0 * y - 20.0 * ydot, rtol=1e-3, atol=1e-3)


def test_firmware_iol_term_equals_the_python_law_near_singular_configurations(lib):
    """The MCU's u_task equals brach_drake.control.iol.iol_law, also where the damping rule is active."""
    from brach_drake.control.iol import IolParams as PyIolParams
    from brach_drake.control.iol import iol_law
    from brach_drake.planning import plan_swing

    model = SwingModel(PAPER_ROBOT)
    robot, iol = Robot(), IolParams()
    lib.bd_robot_default(ctypes.byref(robot))
    lib.bd_iol_default_params(ctypes.byref(iol))
    params = PyIolParams(kp=iol.kp, kd=iol.kd, singular_value_ratio=iol.sv_ratio)
    plan = plan_swing(PAPER_ROBOT, 0.4)
    rng = np.random.default_rng(5)
    damped = 0
    for k in range(0, len(plan.t), 15):
        x = plan.x[k].astype(np.float32).astype(float)
        p_d, pdot_d, pddot_d = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2), rng.normal(0, 2.0, 2)
        ref = iol_law(model, params, x, p_d, pdot_d, pddot_d)
        damped += ref.damping > 0
        u = (ctypes.c_float * 2)()
        status = lib.bd_iol_task(
            ctypes.byref(robot), ctypes.byref(iol), _f(x[:3]), _f(x[3:]), _f(p_d), _f(pdot_d), _f(pddot_d), u
        )
        assert status == 0
        scale = max(1.0, np.abs(ref.u_task).max())
        np.testing.assert_allclose(_np(u, 2), ref.u_task, atol=2e-3 * scale, err_msg=f"knot {k}")
    assert damped >= 2  # the swing passes configurations where the damping rule is engaged
