"""Software in the loop: the host-built MCU firmware as its own process, in lockstep with a Drake plant.

:class:`SilFirmware` starts ``embedded/build/host/brach_fw_sil`` with two pipes (sensor packets in,
actuator packets out, one of each per 1 ms tick) and a pseudo-terminal as its UART; the host side of the
pty is a :class:`~brach_drake.hardware.link.SerialLink` opened with pyserial, for a
:class:`~brach_drake.hardware.interface.HardwareInterface`. The firmware releases UART bytes at 115200
baud of simulated time (11.52 bytes per tick), so telemetry rates are those of the real link.

:class:`FirmwareBridge` is the LeafSystem between the plant and the firmware: every 1 ms (a periodic
discrete update) it turns the plant's state into the sensor packet the firmware's HAL expects (shoulder
encoder angles and rates, IMU gyro and accelerometer), exchanges one tick with the process, and outputs
the joint torques and gripper commands it got back. Packet layouts: ``embedded/PROTOCOL.md``.
"""

from __future__ import annotations

import fcntl
import functools
import os
import select
import struct
import subprocess
import time
import tty
from pathlib import Path

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..imu import ImuModel
from ..layout import SWING_STATE, Layout
from ..params import GRAVITY_MPS2, PAPER_ROBOT, RobotParams
from .interface import DEFAULT_PERIOD_S, HardwareInterface
from .link import SerialLink
from .protocol import Hand, LinkTimeoutError

EMBEDDED_DIR_ENV = "BD_EMBEDDED_DIR"
"""Environment variable naming the firmware's ``embedded/`` directory (default: the source checkout's)."""
SENSOR_MAGIC, ACT_MAGIC = 0x4E534442, 0x43414442
SENSOR_FMT, ACT_FMT = "<4I9fI", "<3I2f4B"
TICK_S = 1e-3
DEFAULT_STEP_TIMEOUT_S = 5.0
"""Longest wall-clock wait for the firmware's answer to one tick (it normally takes microseconds)."""
STATUS_IMU_FAIL, STATUS_MOTOR_TIMEOUT_L, STATUS_MOTOR_TIMEOUT_R, STATUS_OVERTEMP = 1, 2, 4, 8
GYRO_FULL_SCALE_RADPS = 2000.0 * np.pi / 180.0
"""The MPU6500's gyro range as the firmware sets it (+-2000 deg/s); the simulated IMU saturates there."""
ACCEL_FULL_SCALE_MPS2 = 8.0 * GRAVITY_MPS2
"""The MPU6500's accelerometer range as configured (+-8 g)."""
DEFAULT_IMU = ImuModel()
"""The bridges' IMU unless told otherwise: the ICM-20602 model of :mod:`brach_drake.imu`, seed 0."""
IMU_HORIZON_S = 600.0
"""How far the bridge's table of IMU errors reaches (s of simulated time from t = 0)."""
SIL_SENSORS = Layout("SilSensors", motor_angle=2, motor_speed=2, gyro=1, f_x=1, f_z=1, motor_temp=2)
"""One tick's sensor readings, the SIL sensor packet's floats in order (``embedded/PROTOCOL.md``): shoulder
motor angles and speeds [left, right] (rad, rad/s), the IMU's body rate (rad/s) and specific force along and
across the body (m/s^2), motor temperatures [left, right] (C)."""
_BRIDGE_STATE = Layout(
    "FirmwareBridgeState", torque=2, gripper_close=2, motor_enable=1, v_imu=2, v_imu_valid=1
)


def embedded_dir() -> Path:
    """The firmware sources (``embedded/``), in a directory their build may write to: ``$BD_EMBEDDED_DIR``,
    else an installed wheel's copy mirrored into a user cache directory
    (:func:`brach_drake.resources.writable_embedded`: ``$BD_BUILD_DIR`` or
    ``$XDG_CACHE_HOME/brach_drake/embedded-<version>``), else the checkout's ``embedded/`` next to the package
    (source tree or editable install). Raises FileNotFoundError saying how to point at them."""
    from .. import resources  # the package's one locator of its non-Python sources

    env = os.environ.get(EMBEDDED_DIR_ENV)
    path = Path(env) if env else resources.source_dir("embedded")
    if not (path / "Makefile").is_file() or not (path / "firmware").is_dir():
        source = f"${EMBEDDED_DIR_ENV} = {env!r}" if env else "the package's data or the source checkout"
        raise FileNotFoundError(
            f"no firmware sources at {path} ({source}): set {EMBEDDED_DIR_ENV} to the embedded/ directory "
            "of a brach-drake source checkout"
        )
    return path if env else resources.writable_embedded()


def build_sil_firmware(asan: bool = False) -> Path:
    """``make -C embedded sil`` (incremental); returns the executable. Concurrent callers (parallel test
    workers) take turns on a lock file, so none runs a binary that another is still writing."""
    emb = embedded_dir()
    target = "sil-asan" if asan else "sil"
    (emb / "build").mkdir(exist_ok=True)
    with open(emb / "build" / ".sil-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        r = subprocess.run(
            ["make", "-C", str(emb), "--no-print-directory", target],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if r.returncode != 0:
        raise RuntimeError(f"building the SIL firmware failed:\n{r.stdout}\n{r.stderr}")
    return emb / "build" / "host" / ("brach_fw_sil_asan" if asan else "brach_fw_sil")


class LockstepFirmware:
    """What the plant side needs of a firmware run in lockstep (SIL process or PIL emulator): one sensor
    packet out and one actuator packet back per 1 ms tick, and the host link (``link``).

    Subclasses set ``link``, ``_act_size`` and implement ``_exchange()`` and ``close()``."""

    link: SerialLink
    tick: int = 0
    _reset_next: bool = False
    _act_size: int = struct.calcsize(ACT_FMT)

    def reset_mcu(self) -> None:
        """Simulate an MCU reset at the next tick (RAM state, session and trajectory lost)."""
        self._reset_next = True

    def step(self, sensors: np.ndarray, status: int = 0) -> tuple[np.ndarray, np.ndarray, bool]:
        """One 1 ms tick. ``sensors``: :data:`SIL_SENSORS` (phi_L, phi_R, phidot_L, phidot_R, gyro, f_x, f_z,
        temp_L, temp_R).

        Returns (motor torques [left, right] N m, gripper_close [left, right], motors enabled).
        """
        flags = 1 if self._reset_next else 0
        self._reset_next = False
        pkt = struct.pack(
            SENSOR_FMT,
            SENSOR_MAGIC,
            self.tick & 0xFFFFFFFF,
            flags,
            self.link.tx_total & 0xFFFFFFFF,
            *[float(s) for s in sensors],
            int(status),
        )
        data = self._exchange(pkt)
        head = data[: struct.calcsize(ACT_FMT)]
        magic, tick, uart_total, tl, tr, gl, gr, enable, _ = struct.unpack(ACT_FMT, head)
        if magic != ACT_MAGIC or tick != self.tick & 0xFFFFFFFF:
            raise LinkTimeoutError(
                f"{self._name()} out of step: magic 0x{magic:08x}, tick {tick} != {self.tick}"
            )
        self._on_actuators(data)
        self.link.expect_rx_total(uart_total)
        self.tick += 1
        return np.array([tl, tr]), np.array([gl, gr], float), bool(enable)

    def _exchange(self, sensor_packet: bytes) -> bytes:
        """Send one sensor packet, return the tick's actuator packet (``_act_size`` bytes)."""
        raise NotImplementedError

    def _on_actuators(self, packet: bytes) -> None:
        """Hook for the extra fields of a longer actuator packet (PIL measurements)."""

    def _name(self) -> str:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SilFirmware(LockstepFirmware):
    """The firmware process, its lockstep pipes and its pty. Use as a context manager or call ``close()``.

    Args:
        executable: the SIL binary (default: build ``embedded/build/host/brach_fw_sil`` if needed; the
            environment variable BD_SIL_FIRMWARE overrides it, e.g. with the ASan build).
        baudrate: simulated UART rate.
        step_timeout_s: longest wall-clock wait for the firmware's answer to one tick; a firmware that
            does not answer in time is killed and ``step()`` raises LinkTimeoutError.
    """

    def __init__(
        self,
        executable: str | os.PathLike | None = None,
        baudrate: int = 115200,
        step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S,
    ):
        if not step_timeout_s > 0:
            raise ValueError(f"SilFirmware(step_timeout_s={step_timeout_s!r}): must be > 0 s")
        exe = executable or os.environ.get("BD_SIL_FIRMWARE") or build_sil_firmware()
        self.executable = str(exe)
        self.step_timeout_s = float(step_timeout_s)
        self.baudrate = baudrate
        master, slave = os.openpty()
        tty.setraw(slave)
        self.pty_name = os.ttyname(slave)
        fw_sensor_r, self._sensor_w = os.pipe()
        self._act_r, fw_act_w = os.pipe()
        self.process = subprocess.Popen(
            [
                str(exe),
                "--sensor-fd",
                str(fw_sensor_r),
                "--actuator-fd",
                str(fw_act_w),
                "--uart-fd",
                str(master),
                "--baud",
                str(baudrate),
            ],
            pass_fds=(fw_sensor_r, fw_act_w, master),
            stdin=subprocess.DEVNULL,
        )
        for fd in (fw_sensor_r, fw_act_w, master):
            os.close(fd)
        self.link = SerialLink(self.pty_name, baudrate)
        os.close(slave)
        self.tick = 0
        self._reset_next = False

    def _exchange(self, sensor_packet: bytes) -> bytes:
        try:
            os.write(self._sensor_w, sensor_packet)
            return self._read_actuators()
        except BrokenPipeError as e:
            raise LinkTimeoutError(f"{self._name()} exited (code {self.process.poll()})") from e

    def _name(self) -> str:
        return f"the SIL firmware {self.executable} (pid {self.process.pid})"

    def _read_actuators(self) -> bytes:
        """The actuator packet of this tick, waiting at most ``step_timeout_s`` (wall clock) in all."""
        data = b""
        poller = select.poll()
        poller.register(self._act_r, select.POLLIN)
        deadline = time.monotonic() + self.step_timeout_s
        while len(data) < self._act_size:
            left = deadline - time.monotonic()
            if left <= 0 or not poller.poll(max(1, int(left * 1000))):
                if self.process.poll() is None:
                    self.process.kill()  # a firmware that does not return from its tick is of no further use
                    self.process.wait()
                raise LinkTimeoutError(
                    f"{self._name()} did not answer tick {self.tick} within {self.step_timeout_s} s "
                    "(it hangs inside its 1 ms step); it was stopped"
                )
            chunk = os.read(self._act_r, self._act_size - len(data))
            if not chunk:
                raise LinkTimeoutError(f"{self._name()} exited (code {self.process.poll()})")
            data += chunk
        return data

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                os.write(
                    self._sensor_w, struct.pack(SENSOR_FMT, SENSOR_MAGIC, self.tick, 2, 0, *[0.0] * 9, 0)
                )
            except OSError:
                pass
            try:
                self.process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for fd in (self._sensor_w, self._act_r):
            try:
                os.close(fd)
            except OSError:
                pass
        self.link.close()


def _u(phi):
    return np.array([np.sin(phi), -np.cos(phi)])


def _n(phi):
    return np.array([np.cos(phi), np.sin(phi)])


class FirmwareBridge(LeafSystem):
    """The plant <-> firmware bridge, in lockstep at 1 kHz.

    Input ports:
        ``state`` (6): the swing plant's x = [q1, q2, q3, v1, v2, v3] (holding hand ``holding_hand``).
        ``sensor_status`` (1, optional): HAL status bits to inject (1 IMU fail, 2/4 left/right motor
            feedback timeout, 8 over-temperature); 0 when unconnected.
    Output ports:
        ``torque`` (2): [tau2, tau3] joint torques (N m) the firmware commands, zero with motors disabled.
        ``gripper_close`` (2): left, right (1 closed, 0 open).
        ``motor_enable`` (1).

    Sensors: shoulder angles phi_h = pi - q2, phi_s = q3 + pi and their rates (estimator.h); the IMU at
    the body's midpoint measures the body rate v1 + v2 and the specific force, its acceleration taken
    as the change of the IMU point's velocity over the last tick; ``imu`` (default :data:`DEFAULT_IMU`, the
    ICM-20602's noise, turn-on bias and bias walk, seeded; None: ideal) adds its errors, the error of tick k
    at t = k ms, then quantizes; both saturate at full scale as the real sensor does.

    Discrete state (8): torque (2), grippers (2), enable, IMU point velocity (2), its valid flag.

    Output ports:
        ``motor_enable``: 1 while the firmware enables the motors
    """

    def __init__(
        self,
        sil: LockstepFirmware,
        params: RobotParams = PAPER_ROBOT,
        holding_hand: int = Hand.LEFT,
        motor_temp_c: float = 35.0,
        imu: ImuModel | None = DEFAULT_IMU,
    ):
        super().__init__()
        self.sil = sil
        self.params = params
        self.h = int(holding_hand)
        self.temp = motor_temp_c
        self.imu = imu
        self._imu_errors = imu_error_table(imu)
        self._x = self.DeclareVectorInputPort("state", SWING_STATE.size)
        self._status = self.DeclareVectorInputPort("sensor_status", 1)
        self._xd = self.DeclareDiscreteState(_BRIDGE_STATE.zeros(gripper_close=1.0))
        self.DeclarePeriodicDiscreteUpdateEvent(TICK_S, 0.0, self._update)
        ticket = {self.xd_ticket()}
        for name in ("torque", "gripper_close", "motor_enable"):
            s = _BRIDGE_STATE.slice(name)
            self.DeclareVectorOutputPort(
                name, BasicVector(s.stop - s.start), lambda c, o, s=s: o.SetFromVector(self._d(c)[s]), ticket
            )

    def _d(self, context):
        return context.get_discrete_state(self._xd).get_value()

    def sensors(self, x, v_imu_prev, valid, tick: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(sensor vector for SilFirmware.step, IMU point velocity) at state ``x`` and 1 ms tick ``tick``."""
        s = SWING_STATE.view(x)
        q1, q2, q3, v1, v2, v3 = s.q1, s.q2, s.q3, s.v1, s.v2, s.v3
        L, Lb = self.params.arm_length_m, self.params.body_length_m
        phi, phid = np.zeros(2), np.zeros(2)
        phi[self.h], phi[1 - self.h] = np.pi - q2, q3 + np.pi
        phid[self.h], phid[1 - self.h] = -v2, v3
        beta, wb = q1 + q2, v1 + v2
        v_imu = L * _n(q1) * v1 + 0.5 * Lb * _n(beta) * wb
        a = (v_imu - v_imu_prev) / TICK_S if valid else np.zeros(2)
        f = a + np.array([0.0, GRAVITY_MPS2])
        e_x, e_z = np.array([np.cos(beta), np.sin(beta)]), np.array([-np.sin(beta), np.cos(beta)])
        force = np.array([f @ e_x, f @ e_z])
        if self.imu is not None:
            eg, ef = self._imu_errors
            if not 0 <= tick < eg.size:
                raise ValueError(f"FirmwareBridge: tick {tick} is beyond the IMU error table's "
                                 f"{IMU_HORIZON_S} s (IMU_HORIZON_S)")
            wb, force = self.imu.quantized(wb + eg[tick], force + ef[tick])
        fx, fz = np.clip(force, -ACCEL_FULL_SCALE_MPS2, ACCEL_FULL_SCALE_MPS2)
        gyro = float(np.clip(wb, -GYRO_FULL_SCALE_RADPS, GYRO_FULL_SCALE_RADPS))
        readings = SIL_SENSORS.zeros(
            motor_angle=phi, motor_speed=phid, gyro=gyro, f_x=fx, f_z=fz, motor_temp=self.temp
        )
        return readings, v_imu

    def _update(self, context, discrete_state):
        x = self._x.Eval(context)
        d = self._d(context)
        status = int(self._status.Eval(context)[0]) if self._status.HasValue(context) else 0
        B = _BRIDGE_STATE
        tick = int(round(context.get_time() / TICK_S))
        sensors, v_imu = self.sensors(x, B.read(d, "v_imu"), B.read(d, "v_imu_valid") > 0.5, tick)
        motor_tau, grip, enable = self.sil.step(sensors, status)
        tau = np.array([-motor_tau[self.h], motor_tau[1 - self.h]]) if enable else np.zeros(2)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(
            B.zeros(torque=tau, gripper_close=grip, motor_enable=float(enable), v_imu=v_imu, v_imu_valid=1.0)
        )


@functools.lru_cache(maxsize=4)
def imu_error_table(imu: ImuModel | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The errors (gyro (n,), specific force (n, 2)) of ``imu`` at the 1 ms ticks of :data:`IMU_HORIZON_S`
    (read-only; computed once per model)."""
    if imu is None:
        return None
    if imu.rate_hz != 1.0 / TICK_S:
        raise ValueError(f"FirmwareBridge: imu.rate_hz = {imu.rate_hz!r}: must be the firmware's 1000 Hz")
    eg, ef = imu.errors(int(round(IMU_HORIZON_S / TICK_S)))
    eg.flags.writeable = ef.flags.writeable = False
    return eg, ef


def add_firmware_in_the_loop(
    builder,
    state_port,
    actuation_port,
    sil: LockstepFirmware,
    params: RobotParams = PAPER_ROBOT,
    holding_hand: int = Hand.LEFT,
    interface_period_s: float | None = None,
):
    """Wire a :class:`FirmwareBridge` between a swing plant's ``state_port`` (6) and ``actuation_port`` (2)
    inside ``builder``, and a :class:`~brach_drake.hardware.interface.HardwareInterface` on the firmware's
    pty. Returns (bridge, hardware_interface); the interface's ``command`` input is left for a session."""
    bridge = builder.AddSystem(FirmwareBridge(sil, params, holding_hand))
    hw = builder.AddSystem(HardwareInterface(sil.link, interface_period_s or DEFAULT_PERIOD_S))
    builder.Connect(state_port, bridge.GetInputPort("state"))
    builder.Connect(bridge.GetOutputPort("torque"), actuation_port)
    return bridge, hw
