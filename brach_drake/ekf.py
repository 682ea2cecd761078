"""The onboard extended Kalman filter (``embedded/firmware/ekf.{c,h}``): its Python twin and a ctypes handle
on the firmware's own build.

:class:`OnboardEkf` runs the algorithm of ``ekf.c`` step for step in float64 with the library's kernels (the
swing model's f, df/dx from :mod:`brach_drake.symbolic_dynamics`, the IMU's reading and Jacobian from
:mod:`brach_drake.codegen`: the same symbolic source the C file is printed from). :class:`FirmwareEkf` runs
the C filter of ``libbdfw.so`` (``make -C embedded lib``). The two agree to float32 rounding
(``tests/test_ekf.py``). The filter's design is in ``ekf.h`` and ``docs/hardware.md``.
"""

from __future__ import annotations

import ctypes
import math
import re
import subprocess
from dataclasses import astuple, dataclass, fields
from pathlib import Path

import numpy as np

from .codegen import imu_jacobian_function
from .layout import SWING_STATE, Layout
from .params import PAPER_ROBOT, RobotParams
from .symbolic_dynamics import compiled_swing_dynamics

__all__ = ["N_STATE", "N_MEASUREMENT", "EKF_STATE", "EKF_MEASUREMENT", "EkfParams", "OnboardEkf",
           "FirmwareEkf", "firmware_library", "header_defaults"]

EKF_STATE = Layout(
    "EkfState", q1=1, q2=1, q3=1, v1=1, v2=1, v3=1, gyro_bias=1,
    groups={"swing": ("q1", "v3"), "q": ("q1", "q3"), "v": ("v1", "v3"), "q_actuated": ("q2", "q3")},
)
"""The filter's state x = [q1, q2, q3, v1, v2, v3, gyro bias] (``bd_ekf_t.x``): the swing state
(:data:`~brach_drake.layout.SWING_STATE`, group ``swing``) and the gyro's bias (rad/s)."""
EKF_MEASUREMENT = Layout(
    "EkfMeasurement", q2=1, q3=1, gyro=1, f_x=1, f_z=1,
    groups={"encoders": ("q2", "q3"), "imu": ("gyro", "f_z")},
)
"""One tick's z = [q2, q3, gyro, f_x, f_z]: the shoulder encoders (rad), the IMU's rate (rad/s) and specific
force along and across the body (m/s^2)."""
N_STATE, N_MEASUREMENT = EKF_STATE.size, EKF_MEASUREMENT.size

_SW, _Q, _V, _QA = (EKF_STATE.slice(g) for g in ("swing", "q", "v", "q_actuated"))
_Q1, _V1, _BIAS = (EKF_STATE.index(f) for f in ("q1", "v1", "gyro_bias"))
_ENC, _IMU = EKF_MEASUREMENT.slice("encoders"), EKF_MEASUREMENT.slice("imu")  # Himu's rows: the IMU's
_FX, _FZ = EKF_MEASUREMENT.index("f_x"), EKF_MEASUREMENT.index("f_z")
_VS = SWING_STATE.slice("v")  # the velocities in the model's f and df/dx


@dataclass(frozen=True)
class EkfParams:
    """The filter's noise model (``bd_ekf_params_t``; defaults ``BD_EKF_*`` of ``ekf.h``).

    Attributes:
        accel_process_std: intensity of the white acceleration noise on v1, v2, v3 (rad/s^2 per sqrt(Hz)).
        gyro_std: gyro noise per sample (rad/s); accel_std: accelerometer noise and model error (m/s^2).
        encoder_std: encoder angle noise (rad); bias_rw_std: gyro bias random walk (rad/s per sqrt(s)).
        accel_gate: accelerometer innovations beyond this many standard deviations are not used.
        init_q1_std, init_v_std, init_bias_std: the initial standard deviations (rad, rad/s, rad/s).
    """

    accel_process_std: float = 3.0
    gyro_std: float = 0.0016
    accel_std: float = 0.3
    encoder_std: float = 0.0002216
    bias_rw_std: float = 0.0003
    accel_gate: float = 4.0
    init_q1_std: float = 0.03
    init_v_std: float = 0.01
    init_bias_std: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0
            ):
                raise ValueError(f"EkfParams.{f.name} = {value!r}: must be a finite number > 0")


def header_defaults(header: Path) -> dict[str, float]:
    """The ``#define BD_EKF_<NAME> <number>`` defaults of ``ekf.h``, as {name in lower case: value}."""
    out = {}
    for m in re.finditer(r"^#define BD_EKF_([A-Z0-9_]+)\s+([-+0-9.eE]+)f?\b", header.read_text(), re.M):
        if m.group(1) not in ("N", "NZ"):
            out[m.group(1).lower()] = float(m.group(2))
    return out


class OnboardEkf:
    """The Python twin of ``bd_ekf_t`` (float64). ``step(u, z, held)`` as ``bd_ekf_step``."""

    def __init__(self, params: RobotParams = PAPER_ROBOT, ekf: EkfParams | None = None, dt_s: float = 1e-3):
        if not isinstance(params, RobotParams):
            raise ValueError(f"OnboardEkf: params must be RobotParams, got {type(params).__name__}")
        if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and 0 < dt_s <= 0.1):
            raise ValueError(f"OnboardEkf: dt_s = {dt_s!r} must be in (0, 0.1] s")
        self.p = ekf or EkfParams()
        self.dt = float(dt_s)
        self._dyn = compiled_swing_dynamics(params)
        self._imu = imu_jacobian_function(params)
        self.x = np.zeros(N_STATE)
        self.P = np.zeros((N_STATE, N_STATE))
        self.initialised = False
        self.accel_rejected = 0

    def state(self) -> np.ndarray:
        """[q1, q2, q3, v1, v2, v3]."""
        return self.x[_SW].copy()

    def _start(self, z) -> None:
        p = self.p
        self.x = np.zeros(N_STATE)
        self.x[_QA] = z[_ENC]
        self.x[_Q1] = math.atan2(z[_FX], z[_FZ]) - z[_ENC][0]  # at rest f = g (sin beta, cos beta)
        std = [p.init_q1_std, p.encoder_std, p.encoder_std, *[p.init_v_std] * 3, p.init_bias_std]
        self.P = np.diag(np.square(std))
        self.initialised = True

    def _update(self, H, r: float, R: float, gate: float) -> bool:
        PH = self.P @ H
        S = R + H @ PH
        if not S > 0 or (gate > 0 and r * r > gate * gate * S):
            return False
        self.x += PH / S * r
        self.P -= np.outer(PH, PH) / S
        return True

    def step(self, u, z, held: bool = False) -> bool:
        p, dt = self.p, self.dt
        z = np.asarray(z, float)
        ok = np.isfinite(z)
        if not self.initialised:
            if not (ok[_ENC].all() and ok[_FX] and ok[_FZ]):
                return False
            self._start(z)
            return True
        u = np.where(np.isfinite(u), u, 0.0)
        F, Q = np.eye(N_STATE), np.zeros((N_STATE, N_STATE))
        Q[_BIAS, _BIAS] = p.bias_rw_std**2 * dt
        if held:  # q+ = q, v+ = 0
            F[_V, _V] = 0.0
            self.x[_V] = 0.0
        else:
            f, fx, _ = self._dyn.jacobians(self.x[_SW], u)
            F[_SW, _SW] += dt * fx[0]
            self.x[_SW] += dt * f[0]
            qa = p.accel_process_std**2
            for i in range(3):
                qi, vi = _Q1 + i, _V1 + i
                Q[qi, qi] = qa * dt**3 / 3.0
                Q[qi, vi] = Q[vi, qi] = qa * dt**2 / 2.0
                Q[vi, vi] = qa * dt
        self.P = F @ self.P @ F.T + Q

        xp = self.x.copy()
        vdot, dvdot = np.zeros(3), np.zeros((3, 6))
        if not held:
            f, fx, _ = self._dyn.jacobians(xp[_SW], u)
            vdot, dvdot = f[0, _VS], fx[0, _VS, :]
        y, Hm = self._imu(xp[_Q], xp[_V], vdot)  # Hm: d(gyro, f_x, f_z) / d(q, v, vdot)
        Himu = np.zeros((3, N_STATE))
        Himu[:, _SW] = Hm[:, :SWING_STATE.size] + Hm[:, SWING_STATE.size:] @ dvdot
        Himu[0, _BIAS] = 1.0  # the gyro reads v1 + v2 + b_g
        y[0] += xp[_BIAS]

        for j in range(2):
            if ok[_ENC][j]:
                H = np.zeros(N_STATE)
                H[_QA][j] = 1.0
                self._update(H, z[_ENC][j] - self.x[_QA][j], p.encoder_std**2, 0.0)
        self.accel_rejected = 0
        for j in range(3):
            if not ok[_IMU][j]:
                continue
            r = z[_IMU][j] - y[j] - Himu[j] @ (self.x - xp)
            R = p.gyro_std**2 if j == 0 else p.accel_std**2
            if not self._update(Himu[j], r, R, 0.0 if j == 0 else p.accel_gate) and j > 0:
                self.accel_rejected += 1
        big = float(np.finfo(np.float32).max)  # the firmware's floats overflow beyond it
        good = bool(np.all(np.abs(self.x) < big) and np.all(np.abs(np.diag(self.P)) < big))
        if not good:
            self.initialised = False
        return good


# ---------------------------------------------------------------------------------------------- firmware
class _Params(ctypes.Structure):
    _fields_ = [(f.name, ctypes.c_float) for f in fields(EkfParams)]


class _Ekf(ctypes.Structure):
    _fields_ = [
        ("x", ctypes.c_float * N_STATE),
        ("P", ctypes.c_float * (N_STATE * N_STATE)),
        ("dt", ctypes.c_float),
        ("initialised", ctypes.c_int),
        ("accel_rejected", ctypes.c_int),
        ("p", _Params),
    ]


def firmware_library(embedded: Path | None = None) -> ctypes.CDLL:
    """``libbdfw.so``, built with ``make -C embedded lib`` (incremental), with the EKF's and the generated
    model's signatures declared."""
    from .hardware.bridge import embedded_dir  # the firmware sources' one locator

    emb = Path(embedded) if embedded is not None else embedded_dir()
    r = subprocess.run(["make", "-C", str(emb), "--no-print-directory", "lib"], capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"building libbdfw.so failed:\n{r.stdout}\n{r.stderr}")
    so = ctypes.CDLL(str(emb / "build" / "host" / "libbdfw.so"))
    fp = ctypes.POINTER(ctypes.c_float)
    so.bd_ekf_step.restype = ctypes.c_int
    so.bd_ekf_step.argtypes = [ctypes.POINTER(_Ekf), fp, fp, ctypes.c_int]
    so.bd_ekf_init.argtypes = [ctypes.POINTER(_Ekf), ctypes.POINTER(_Params), ctypes.c_float]
    so.bd_ekf_default_params.argtypes = [ctypes.POINTER(_Params)]
    so.bd_swing_mass_bias.argtypes = [fp, fp, fp, fp]
    so.bd_swing_accelerations.argtypes = [fp, fp, fp, fp]
    so.bd_swing_accelerations.restype = ctypes.c_int
    so.bd_swing_jacobians.argtypes = [fp, fp, fp, fp, fp]
    so.bd_swing_jacobians.restype = ctypes.c_int
    so.bd_imu_predict.argtypes = [fp, fp, fp, fp]
    so.bd_imu_jacobian.argtypes = [fp, fp, fp, fp, fp]
    return so


def _f32(a) -> ctypes.Array:
    a = np.asarray(a, np.float32).ravel()
    return (ctypes.c_float * len(a))(*a)


class FirmwareEkf:
    """``bd_ekf_t`` of the firmware's host build through ctypes, with the interface of :class:`OnboardEkf`."""

    def __init__(self, lib: ctypes.CDLL, ekf: EkfParams | None = None, dt_s: float = 1e-3):
        self.lib = lib
        self._e = _Ekf()
        p = _Params(*astuple(ekf or EkfParams()))
        lib.bd_ekf_init(ctypes.byref(self._e), ctypes.byref(p), ctypes.c_float(dt_s))

    @staticmethod
    def default_params(lib: ctypes.CDLL) -> EkfParams:
        """The firmware's ``bd_ekf_default_params`` as EkfParams."""
        p = _Params()
        lib.bd_ekf_default_params(ctypes.byref(p))
        return EkfParams(*(float(getattr(p, f.name)) for f in fields(EkfParams)))

    @property
    def x(self) -> np.ndarray:
        return np.array(self._e.x[:], float)

    @property
    def P(self) -> np.ndarray:
        return np.array(self._e.P[:], float).reshape(N_STATE, N_STATE)

    @property
    def accel_rejected(self) -> int:
        return int(self._e.accel_rejected)

    def state(self) -> np.ndarray:
        return self.x[_SW]

    def step(self, u, z, held: bool = False) -> bool:
        return bool(self.lib.bd_ekf_step(ctypes.byref(self._e), _f32(u), _f32(z), int(bool(held))))
