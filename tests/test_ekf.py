"""The onboard EKF (embedded/firmware/ekf.c): its Python twin, its defaults, its ARM build, and the estimator
bound on swings simulated with Drake (undisturbed, pushed, with model error), with the ICM-20602 model and
8192-count encoders.

Target (issue 20): q1 error <= 5 mrad RMS and <= 15 mrad max over the swing. The firmware's complementary
filter (the firmware's estimator before the EKF, written out in this file) on the same data must miss it (the
test can fail)."""

from __future__ import annotations

import math
import shutil
import subprocess
import time
from dataclasses import dataclass, fields

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, ZeroOrderHold

from brach_drake.codegen import IMU_BODY, imu_point_in_body_m
from brach_drake.disturbance import (
    GM6020_COUNTS_PER_REV,
    EncoderQuantizer,
    Push,
    SpatialForceDisturbance,
    perturbed_robot,
)
from brach_drake.ekf import EkfParams, FirmwareEkf, OnboardEkf, firmware_library, header_defaults
from brach_drake.hardware.bridge import embedded_dir
from brach_drake.hardware.pil import CALIB_INSTRUCTIONS, DEFAULT_CPI, ICOUNT_SHIFT, QEMU, QEMU_MACHINE
from brach_drake.imu import ImuModel
from brach_drake.layout import SWING_STATE
from brach_drake.model import add_swing_robot, make_swing_plant
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, RobotParams
from brach_drake.planning import plan_swing

DT = 1e-3
HELD_S = 0.5  # hanging from both bars before the release
RMS_BOUND_RAD, MAX_BOUND_RAD = 5e-3, 15e-3
Q1, Q2, Q3 = (SWING_STATE.index(n) for n in ("q1", "q2", "q3"))


@dataclass(frozen=True)
class SwingData:
    """True states (N, 6), held flags (N,), torques applied since the previous sample (N, 2) and the
    measurements z = [q2, q3, gyro, f_x, f_z] (N, 5) at 1 kHz."""

    x: np.ndarray
    held: np.ndarray
    u_prev: np.ndarray
    z: np.ndarray


@pytest.fixture(scope="module")
def lib():
    return firmware_library()


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4)


def _imu_truth(plant, context, x, vdot, robot: RobotParams) -> np.ndarray:
    """[gyro, f_x, f_z] of the body IMU from Drake's kinematics (numeric) at one state and acceleration."""
    plant.SetPositionsAndVelocities(context, x)
    body, world = plant.GetFrameByName(IMU_BODY), plant.world_frame()
    p = imu_point_in_body_m(robot)
    J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, body, p, world, world)
    a = J @ vdot + plant.CalcBiasTranslationalAcceleration(
        context, JacobianWrtVariable.kV, body, p, world, world)[:, 0]
    R = plant.CalcRelativeTransform(context, world, body).rotation().matrix()
    f = R.T @ (a + np.array([0.0, 0.0, GRAVITY_MPS2]))
    w = plant.CalcJacobianAngularVelocity(context, JacobianWrtVariable.kV, body, world, world) @ x[3:]
    return np.array([-w[1], f[0], f[2]])


def simulate(plan, pushes=(), imu_seed: int = 0, imu: ImuModel | None = None,
             robot: RobotParams = PAPER_ROBOT) -> SwingData:
    """The plan's torques replayed open loop (held at 1 kHz) on the Drake swing plant of ``robot`` with
    ``pushes``, after HELD_S s at rest on both bars; measurements from the IMU model and the encoder
    quantizer."""
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(b, 0.0)
    add_swing_robot(plant, robot)
    plant.Finalize()
    src = b.AddSystem(TrajectorySource(plan.u_desired()))
    zoh = b.AddSystem(ZeroOrderHold(DT, 2))
    b.Connect(src.get_output_port(), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), plant.get_actuation_input_port())
    push = b.AddSystem(SpatialForceDisturbance(plant, pushes))
    b.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    enc = b.AddSystem(EncoderQuantizer(joints=(Q2, Q3)))
    b.Connect(plant.get_state_output_port(), enc.get_input_port())
    logs = [LogVectorOutput(port, b, DT) for port in (
        plant.get_state_output_port(), plant.get_generalized_acceleration_output_port(),
        zoh.get_output_port(), enc.get_output_port())]
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), plan.x[0])
    sim.AdvanceTo(float(plan.t[-1]))
    x, vdot, u, xq = (log.FindLog(ctx).data().T for log in logs)
    n_held = int(round(HELD_S / DT))
    rest = np.concatenate([plan.x[0][:3], np.zeros(3)])
    x = np.vstack([np.tile(rest, (n_held, 1)), x])
    vdot = np.vstack([np.zeros((n_held, 3)), vdot])
    xq = np.vstack([np.tile(xq[0], (n_held, 1)), xq])
    # u[k] is the ZOH output logged at t_k: the torque applied over [t_k - dt, t_k)
    u = np.vstack([np.zeros((n_held, 2)), u])
    held = np.arange(len(x)) < n_held
    truth_plant = make_swing_plant(robot)
    tc = truth_plant.CreateDefaultContext()
    y = np.array([_imu_truth(truth_plant, tc, xi, ai, robot) for xi, ai in zip(x, vdot, strict=True)])
    s = (imu or ImuModel(seed=imu_seed)).sample(y[:, 0], y[:, 1:])
    z = np.column_stack([xq[:, Q2], xq[:, Q3], s.gyro_radps, s.force_mps2])
    return SwingData(x, held, u, z)


def run(estimator, data: SwingData) -> np.ndarray:
    """The estimates x_hat (N, 6) of ``estimator`` (OnboardEkf or FirmwareEkf) over ``data``."""
    out = np.zeros((len(data.x), 6))
    for k in range(len(data.x)):
        estimator.step(data.u_prev[k], data.z[k], bool(data.held[k]))
        out[k] = estimator.state()
    return out


COMPLEMENTARY_TAU_S = 2.0  # the time constant of the complementary filter the firmware ran before the EKF


def run_complementary(data: SwingData) -> np.ndarray:
    """q1 of a complementary filter over ``data`` (the firmware's estimator before the EKF, written out here
    as the comparison): beta += gyro dt, beta += (dt / tau) wrap(atan2(f_x, f_z) - beta); q1 = beta - q2."""
    beta, out = None, np.zeros(len(data.z))
    for k, z in enumerate(data.z):
        tilt = math.atan2(z[3], z[4])
        if beta is None:
            beta = tilt
        else:
            beta += z[2] * DT
            beta += DT / COMPLEMENTARY_TAU_S * math.remainder(tilt - beta, 2.0 * math.pi)
        out[k] = beta - z[0]
    return out


def q1_errors(data: SwingData, q1_hat: np.ndarray) -> tuple[float, float]:
    """(RMS, max) of the q1 error over the swing (after the release)."""
    e = (q1_hat - data.x[:, Q1])[~data.held]
    return float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))


CASES = {  # name: (pushes, the plant's robot; the filter's model is always PAPER_ROBOT)
    "undisturbed": ((), PAPER_ROBOT),
    "pushed 6 N backward": ((Push(0.15, 0.08, (-6.0, 0.0, 0.0)),), PAPER_ROBOT),
    "pushed 5 N down": ((Push(0.3, 0.1, (0.0, 0.0, -5.0)),), PAPER_ROBOT),
    "pushed 4 N up, masses and inertias +-10 %": (
        (Push(0.2, 0.1, (0.0, 0.0, 4.0)),), perturbed_robot(PAPER_ROBOT, seed=3, spread=0.1)),
}


@pytest.fixture(scope="module")
def swings(plan):
    return {name: simulate(plan, pushes, imu_seed=k, robot=robot)
            for k, (name, (pushes, robot)) in enumerate(CASES.items())}


def test_defaults_are_the_firmware_header(lib):
    header = header_defaults(embedded_dir() / "firmware" / "ekf.h")
    python = {f.name: getattr(EkfParams(), f.name) for f in fields(EkfParams)}
    assert header == python
    fw = FirmwareEkf.default_params(lib)
    assert np.allclose([getattr(fw, n) for n in python], list(python.values()), rtol=1e-6)


def test_python_twin_equals_the_firmware(lib, swings):
    """Both get the same float32 readings. Float32 tolerance: the angles to a few ulp (2.4e-7 rad at 2 rad);
    the rates to the angles' ulp times the encoder-to-rate gain P_vq / P_qq (~2000 /s for v3), the bias to
    1e-6 rad/s; P to 1e-3 of its largest entry."""
    data = swings["pushed 6 N backward"]
    c, py = FirmwareEkf(lib), OnboardEkf(PAPER_ROBOT)
    tol = np.array([5e-6] * 3 + [2e-3] * 3 + [1e-6])
    worst = np.zeros(7)
    for k in range(len(data.x)):
        u, z = np.float32(data.u_prev[k]).astype(float), np.float32(data.z[k]).astype(float)
        assert c.step(u, z, bool(data.held[k])) and py.step(u, z, bool(data.held[k]))
        worst = np.maximum(worst, np.abs(c.x - py.x))
        assert np.all(np.abs(c.x - py.x) <= tol), (k, c.x - py.x)
        assert np.allclose(c.P, py.P, rtol=0.0, atol=1e-3 * np.abs(py.P).max()), k
    print(f"twin vs firmware, largest difference: angles {worst[:3].max():.1e} rad, "
          f"rates {worst[3:6].max():.1e} rad/s, bias {worst[6]:.1e} rad/s")
    # the check can fail: a twin with another gyro noise differs by far more
    other = OnboardEkf(PAPER_ROBOT, EkfParams(gyro_std=0.01))
    for k in range(len(data.x)):
        other.step(data.u_prev[k], data.z[k], bool(data.held[k]))
    assert np.any(np.abs(other.x - c.x) > tol)


@pytest.mark.parametrize("name", list(CASES))
def test_q1_estimate_meets_the_bound_and_the_complementary_filter_does_not(lib, swings, name):
    data = swings[name]
    rms, worst = q1_errors(data, run(FirmwareEkf(lib), data)[:, Q1])
    print(f"{name}: EKF q1 error RMS {1e3 * rms:.2f} mrad, max {1e3 * worst:.2f} mrad")
    assert rms <= RMS_BOUND_RAD and worst <= MAX_BOUND_RAD, (rms, worst)
    cf_rms, cf_worst = q1_errors(data, run_complementary(data))
    print(f"{name}: complementary q1 error RMS {1e3 * cf_rms:.2f} mrad, max {1e3 * cf_worst:.2f} mrad")
    assert cf_rms > RMS_BOUND_RAD or cf_worst > MAX_BOUND_RAD


def test_bad_readings_are_skipped_and_a_damaged_state_restarts(lib, swings):
    data = swings["undisturbed"]
    for est in (FirmwareEkf(lib), OnboardEkf(PAPER_ROBOT)):
        assert not est.step([0.0, 0.0], [np.nan] * 5)  # nothing to start from
        for k in range(600):
            z = data.z[k].copy()
            if k % 7 == 0:
                z[2 + k % 3] = np.nan  # a lost gyro or accelerometer sample
            assert est.step(data.u_prev[k], z, bool(data.held[k]))
        assert np.all(np.isfinite(est.x)) and abs(est.x[Q1] - data.x[599, Q1]) < MAX_BOUND_RAD
        # an infinite torque command is read as zero; a state driven non-finite restarts at the next step
        assert est.step([np.inf, 0.0], data.z[600], False)
        assert not est.step([1e30, 1e30], data.z[601], False)
        assert est.step([0.0, 0.0], data.z[0], True)  # restarted (here at rest) from the accelerometer's tilt
        assert abs(est.x[Q1] - data.x[0, Q1]) < 0.01 and np.all(est.x[3:] == 0.0)


def test_wrong_parameters_fail_clearly():
    with pytest.raises(ValueError, match="gyro_std"):
        EkfParams(gyro_std=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        OnboardEkf(PAPER_ROBOT, dt_s=-1.0)
    with pytest.raises(ValueError, match="params"):
        OnboardEkf("paper")


def test_noise_defaults_are_those_of_the_sensor_models():
    """The filter's measurement noise is the sensors': the encoders' quantization (GM6020, 8192 counts) and
    the ICM-20602's gyro noise at 1 kHz with its LSB (to 10 %)."""
    p = EkfParams()
    quantization = 2.0 * np.pi / GM6020_COUNTS_PER_REV / np.sqrt(12.0)
    assert p.encoder_std == pytest.approx(quantization, rel=1e-3)
    imu = ImuModel(rate_hz=1.0 / DT)
    lsb = np.pi / 180.0 / imu.spec.gyro_lsb_per_dps
    assert p.gyro_std == pytest.approx(np.hypot(imu.gyro_noise_std_radps, lsb / np.sqrt(12.0)), rel=0.1)
    assert p.accel_std > 10 * imu.accel_noise_std_mps2  # dominated by the model's error (docs/hardware.md)


def _make_variable(name: str) -> str:
    """A variable of embedded/Makefile (e.g. the firmware's ARM_CFLAGS), as make expands it."""
    command = ["make", "-s", "-C", str(embedded_dir()), "-f", "Makefile", "-f", "-", f"print-{name}"]
    r = subprocess.run(command, input="print-%:\n\t@echo $($*)\n", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_the_arm_build_equals_the_host_build_and_fits_the_tick(lib, swings, tmp_path):
    """The filter cross-compiled with the firmware's flags, run bare metal by QEMU (-icount: instruction
    counts) over the pushed swing: its q1 equals the host build's, and a step fits 15 % of the 1 ms tick at
    180 MHz (CPI 1.5, as the PIL budget)."""
    data = swings["pushed 6 N backward"]
    q1_host = run(FirmwareEkf(lib), data)[:, Q1]
    n = len(data.x)

    def rows(a):
        return ",\n".join("{" + ", ".join(f"{v:.9e}f" for v in r) + "}" for r in np.atleast_2d(a))

    (tmp_path / "pil_ekf_data.h").write_text(
        f"#define PIL_EKF_STEPS {n}\n"
        f"static const float PIL_EKF_Z[{n}][5] = {{\n{rows(data.z)}}};\n"
        f"static const float PIL_EKF_U[{n}][2] = {{\n{rows(data.u_prev)}}};\n"
        f"static const int PIL_EKF_HELD[{n}] = {{{', '.join(str(int(h)) for h in data.held)}}};\n"
        f"static const float PIL_EKF_Q1_HOST[{n}] = {rows(q1_host)};\n"
    )
    emb, elf = embedded_dir(), tmp_path / "pil_ekf.elf"
    sources = ["tests/pil_ekf.c", "firmware/ekf.c", "firmware/swing_model_gen.c", "pil/startup.c"]
    r = subprocess.run(
        ["arm-none-eabi-gcc", *_make_variable("ARM_CFLAGS").split(), "-Ipil", f"-I{tmp_path}", *sources,
         "-Tpil/mps2_an386.ld", "-nostartfiles", "--specs=nano.specs", "--specs=nosys.specs",
         "-Wl,--gc-sections", "-lm", "-o", str(elf)],
        cwd=emb, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    if shutil.which(QEMU) is None:
        pytest.fail(f"{QEMU} is missing: make -C embedded qemu installs it")
    with subprocess.Popen(
        [QEMU, "-machine", QEMU_MACHINE, "-cpu", "cortex-m4", "-display", "none", "-monitor", "none",
         "-serial", "stdio", "-icount", f"shift={ICOUNT_SHIFT}", "-kernel", str(elf)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    ) as qemu:
        try:
            line = ""
            deadline = time.monotonic() + 120.0
            while "dq1_max_nrad" not in line and time.monotonic() < deadline and qemu.poll() is None:
                line = qemu.stdout.readline()
        finally:
            qemu.kill()
    words = line.split()
    assert words and words[0] == "calib", f"no answer from the emulated board: {line!r}"
    out = {k: int(v) for k, v in zip(words[::2], words[1::2], strict=True)}
    per_instruction = out["calib"] / CALIB_INSTRUCTIONS
    swing_max = out["swing_max"] / per_instruction
    swing_mean = out["swing_sum"] / per_instruction / np.count_nonzero(~data.held)
    load = 100.0 * swing_max * DEFAULT_CPI / 180e6 / 1e-3
    print(f"EKF on the Cortex-M4F: {swing_mean:.0f} instructions per swing step (max {swing_max:.0f}), "
          f"{out['held_max'] / per_instruction:.0f} while held; {load:.1f} % of the tick at 180 MHz; "
          f"|q1 ARM - q1 host| <= {out['dq1_max_nrad'] * 1e-9:.1e} rad")
    assert out["steps"] == n and out["dq1_max_nrad"] <= 10_000  # 1e-5 rad
    assert load <= 15.0
