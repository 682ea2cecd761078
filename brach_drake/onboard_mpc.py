"""The onboard MPC (``embedded/firmware/onboard_mpc.{c,h}``): its Python twin and a ctypes handle on the
firmware's own build.

:class:`OnboardMpc` runs the algorithm of ``onboard_mpc.c`` (``bd_mpc_solve``) step for step in float64 with
the library's kernels: the swing model's f, df/dx, df/du from :mod:`brach_drake.symbolic_dynamics` (the
symbolic source the firmware's ``swing_model_gen.c`` is printed from) and the hand's closed-form kinematics
of :mod:`brach_drake.kinematics`. :class:`FirmwareMpc` calls the C solver of ``libbdfw.so``. The two agree to
float32 rounding (``tests/test_onboard_mpc.py``). The design (grid, cost, iLQR with a fixed budget, warm start
from the law in force) is in ``onboard_mpc.h`` and ``docs/hardware.md``.
"""

from __future__ import annotations

import ctypes
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .kinematics import hand_jacobian, hand_position
from .layout import SWING_STATE
from .params import PAPER_ROBOT, RobotParams
from .symbolic_dynamics import compiled_swing_dynamics

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")

__all__ = [
    "MpcParams", "MpcLaw", "OnboardMpc", "FirmwareMpc", "CatchRules", "FirmwareCatch", "header_defaults",
    "grid",
]


@dataclass(frozen=True)
class MpcParams:
    """The solver's constants (``BD_MPC_*`` of ``onboard_mpc.h``; one source: the test parses the header)."""

    dt_s: float = 0.025
    max_steps: int = 32
    min_steps: int = 2
    iterations: int = 2
    short_step: float = 0.25
    q_angle: float = 20.0
    q_rate: float = 0.5
    r: float = 2.0
    w_hand: float = 20000.0
    w_q: float = 1.0
    w_v: float = 2.0
    reg: float = 1e-4
    period_ms: int = 50
    deadline_ms: int = 40
    slice_knots: int = 8
    retry_max_steps: int = 24


@dataclass(frozen=True)
class CatchRules:
    """The firmware's time-adaptive catch and retry (``BD_CATCH_*`` of ``onboard_mpc.h``; the test parses the
    header and compares these with :class:`~brach_drake.control.catch.CatchParams` and
    :class:`~brach_drake.control.mpc.MpcOptions`, the simulated catch's)."""

    horizon_s: float = 0.25
    step_s: float = 0.002
    slice_steps: int = 25
    close_margin: float = 1.5
    max_attempts: int = 3
    retry_from: float = 1.2
    retry_to: float = 2.6
    retry_step_s: float = 0.005
    overdue_s: float = 0.25


def header_defaults(header: Path, prefix: str = "MPC") -> dict[str, float]:
    """The ``#define BD_<prefix>_<NAME> <number>`` lines of ``onboard_mpc.h``, as {name in lower case:
    value}."""
    out = {}
    pattern = rf"^#define BD_{prefix}_([A-Z0-9_]+)\s+([-+0-9.eE]+)f?\b"
    for m in re.finditer(pattern, header.read_text(), re.M):
        out[m.group(1).lower()] = float(m.group(2))
    return out


@dataclass
class MpcLaw:
    """u = u_j + K_j (x_hat - x(t)) on the grid t_j = t0 + j h (``bd_mpc_law_t``)."""

    t0: float
    h: float
    x: np.ndarray  # (n + 1, 6)
    u: np.ndarray  # (n, 2)
    K: np.ndarray  # (n, 2, 6)

    @property
    def n(self) -> int:
        return self.u.shape[0]

    def torque(self, t: float, x_hat, tau_max: float) -> np.ndarray:
        """``bd_mpc_law_torque``: u_j + K_j (x_hat - x(t)), x(t) linear between knots, clamped to +-tau_max;
        past the grid's end the last step's u, K about the final knot."""
        j = min(max(int(math.floor((t - self.t0) / self.h)), 0), self.n - 1)
        a = min(max((t - self.t0) / self.h - j, 0.0), 1.0)
        xb = self.x[j] + a * (self.x[j + 1] - self.x[j])
        return np.clip(self.u[j] + self.K[j] @ (np.asarray(x_hat, float) - xb), -tau_max, tau_max)


def grid(t0: float, T: float, p: MpcParams = MpcParams(), max_steps: int | None = None) -> tuple[int, float]:
    """(n, h) of ``bd_mpc_grid`` (at most ``max_steps``, default ``p.max_steps``, steps): n = 0 if fewer than
    ``min_steps`` steps fit."""
    span = T - t0
    if not span > 0:
        return 0, 0.0
    cap = p.max_steps if max_steps is None else min(max_steps, p.max_steps)
    n = min(math.ceil(span / p.dt_s - 1e-3), cap)
    return (n, span / n) if n >= p.min_steps else (0, 0.0)


class OnboardMpc:
    """The Python twin of ``bd_mpc_solve`` (float64)."""

    def __init__(self, params: RobotParams = PAPER_ROBOT, tau_max_nm: float | None = None,
                 mpc: MpcParams | None = None):
        if not isinstance(params, RobotParams):
            raise ValueError(f"OnboardMpc: params must be RobotParams, got {type(params).__name__}")
        self.params = params
        self.tau_max = float(params.motor.continuous_torque_nm if tau_max_nm is None else tau_max_nm)
        if not (math.isfinite(self.tau_max) and self.tau_max > 0):
            raise ValueError(f"OnboardMpc: tau_max_nm = {tau_max_nm!r} must be finite and > 0 N m")
        self.p = mpc or MpcParams()
        self._dyn = compiled_swing_dynamics(params)
        self.iterations = 0
        self.cost_start = self.cost = math.nan
        self.track = (1.0, 1.0)

    def _step(self, x, u, h):
        f, _, _ = self._dyn.jacobians(x, u)
        xp = np.empty(6)
        xp[_V] = x[_V] + h * f[0, _V]
        xp[_Q] = x[_Q] + h * xp[_V]
        return xp

    def _linearize(self, x, u, h):
        _, fx, fu = self._dyn.jacobians(x, u)
        av, bu = h * fx[0, _V, :], h * fu[0, _V, :]
        A = np.zeros((6, 6))
        A[_V, :] = av
        A[_V, _V] += np.eye(3)
        A[_Q, :] = h * A[_V, :]
        A[_Q, _Q] += np.eye(3)
        B = np.zeros((6, 2))
        B[_V, :] = bu
        B[_Q, :] = h * bu
        return A, B

    def _weights(self):
        """The running cost's diagonal Q: the angle and rate weights, q1's times track_q1, the arms' times
        track_arms (``weight_q``, ``weight_v`` of onboard_mpc.c)."""
        p, (t1, ta) = self.p, self.track
        return np.array([t1 * p.q_angle, ta * p.q_angle, ta * p.q_angle, t1 * p.q_rate, ta * p.q_rate,
                         ta * p.q_rate])

    def _running(self, x, u, xr, ur, h):
        dx, du = x - xr, u - ur
        return h * (self._weights() @ (dx * dx) + self.p.r * du @ du)

    def _terminal(self, x, xr, bar, derivatives=False):
        p = self.p
        e = hand_position(self.params, x[_Q]) - bar
        dq, dv = x[_Q] - xr[_Q], x[_V] - xr[_V]
        c = p.w_hand * e @ e + p.w_q * dq @ dq + p.w_v * dv @ dv
        if not derivatives:
            return c
        J = hand_jacobian(self.params, x[_Q])
        g = np.concatenate([2 * p.w_hand * J.T @ e + 2 * p.w_q * dq, 2 * p.w_v * dv])
        H = np.zeros((6, 6))
        H[_Q, _Q] = 2 * p.w_hand * J.T @ J + 2 * p.w_q * np.eye(3)
        H[_V, _V] = 2 * p.w_v * np.eye(3)
        return c, g, H

    def _rollout(self, x0, n, h, xb, ub, kff, K, alpha, xr, ur, bar):
        x, u = np.zeros((n + 1, 6)), np.zeros((n, 2))
        x[0] = x0
        cost = 0.0
        for j in range(n):
            uj = ub[j] + (alpha * kff[j] if kff is not None else 0.0) + K[j] @ (x[j] - xb[j])
            u[j] = np.clip(uj, -self.tau_max, self.tau_max)
            cost += self._running(x[j], u[j], xr[j], ur[j], h)
            x[j + 1] = self._step(x[j], u[j], h)
        return cost + self._terminal(x[n], xr[n], bar), x, u

    def _backward(self, x, u, n, h, xr, ur, bar):
        p = self.p
        _, Vx, Vxx = self._terminal(x[n], xr[n], bar, derivatives=True)
        kff, K = np.zeros((n, 2)), np.zeros((n, 2, 6))
        Qw = np.diag(self._weights())
        for j in range(n - 1, -1, -1):
            A, B = self._linearize(x[j], u[j], h)
            Qx = 2 * h * Qw @ (x[j] - xr[j]) + A.T @ Vx
            Qu = 2 * h * p.r * (u[j] - ur[j]) + B.T @ Vx
            Qxx = 2 * h * Qw + A.T @ Vxx @ A
            Quu = B.T @ Vxx @ B + (2 * h * p.r + p.reg) * np.eye(2)
            Qux = B.T @ Vxx @ A
            if not (Quu[0, 0] > 0 and np.linalg.det(Quu) > 0):
                raise FloatingPointError("Q_uu not positive definite")
            Qi = np.linalg.inv(Quu)
            kff[j], K[j] = -Qi @ Qu, -Qi @ Qux
            Vx = Qx + K[j].T @ (Quu @ kff[j] + Qu) + Qux.T @ kff[j]
            Vxx = Qxx + K[j].T @ Quu @ K[j] + K[j].T @ Qux + Qux.T @ K[j]
            Vxx = 0.5 * (Vxx + Vxx.T)
        return kff, K

    def solve(self, x0, t0: float, h: float, xr, ur, warm: MpcLaw,
              track: tuple[float, float] = (1.0, 1.0)) -> MpcLaw | None:
        """From x0 at t0 on the grid of ``len(ur)`` steps of ``h``: the plan's reference xr (n + 1, 6), ur
        (n, 2) and the law in force sampled there (``warm``); ``track``: the running cost's (track_q1,
        track_arms), (0, 1) in a retry. Returns the new law, or None if it failed."""
        self.track = (float(track[0]), float(track[1]))
        xr, ur = np.asarray(xr, float), np.asarray(ur, float)
        n = ur.shape[0]
        if not (self.p.min_steps <= n <= self.p.max_steps) or not h > 0:
            return None
        bar = hand_position(self.params, xr[n, _Q])  # the plan ends with the hand on the bar
        try:
            c, x, u = self._rollout(x0, n, h, warm.x, warm.u, None, warm.K, 0.0, xr, ur, bar)
            self.cost_start, self.iterations = c, 0
            if not math.isfinite(c):
                return None
            kff, K = self._backward(x, u, n, h, xr, ur, bar)
            while self.iterations < self.p.iterations:
                accepted = False
                for alpha in (1.0, self.p.short_step):
                    cn, xn, un = self._rollout(x0, n, h, x, u, kff, K, alpha, xr, ur, bar)
                    if cn < c:
                        accepted = True
                        break
                if not accepted:
                    break
                c, x, u = cn, xn, un
                self.iterations += 1
                kff, K = self._backward(x, u, n, h, xr, ur, bar)
        except FloatingPointError:
            return None
        self.cost = c
        if not np.all(np.isfinite(K)):
            return None
        return MpcLaw(t0, h, x, u, K)


# ---------------------------------------------------------------------------------------------- firmware
N = MpcParams().max_steps  # the header's BD_MPC_MAX_STEPS (the test checks the two agree)
_f = ctypes.c_float


class _Law(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("t0", _f), ("h", _f), ("x", _f * (6 * (N + 1))), ("u", _f * (2 * N)),
                ("K", _f * (12 * N))]


class _Robot(ctypes.Structure):
    _fields_ = [(name, _f) for name in ("L", "Lb", "ma", "mb", "Ia", "Ib", "g")]


class _Params(ctypes.Structure):
    _fields_ = [("robot", _Robot), ("tau_max", _f), ("track_q1", _f), ("track_arms", _f)]


class _Work(ctypes.Structure):
    _fields_ = [("xr", _f * (6 * (N + 1))), ("ur", _f * (2 * N)), ("warm", _Law), ("A", _f * (36 * N)),
                ("B", _f * (12 * N)), ("kff", _f * (2 * N)), ("xn", _f * (6 * (N + 1))),
                ("un", _f * (2 * N)), ("sol", _Law), ("bar", _f * 2), ("cost_start", _f), ("cost", _f),
                ("iterations", ctypes.c_int), ("p", _Params), ("stage", ctypes.c_int), ("j", ctypes.c_int),
                ("n", ctypes.c_int), ("h", _f), ("acc", _f), ("alpha", _f), ("Vx", _f * 6), ("Vxx", _f * 36)]


def _set(arr, values) -> None:
    v = np.asarray(values, np.float32).ravel()
    ctypes.memmove(arr, v.ctypes.data, v.nbytes)


class FirmwareMpc:
    """``bd_mpc_solve`` of the firmware's host build (``libbdfw.so``,
    :func:`brach_drake.ekf.firmware_library`) through ctypes, with the interface of
    :meth:`OnboardMpc.solve`."""

    def __init__(self, lib: ctypes.CDLL, params: RobotParams = PAPER_ROBOT, tau_max_nm: float | None = None):
        self.lib = lib
        lib.bd_mpc_solve.restype = ctypes.c_int
        lib.bd_mpc_solve.argtypes = [ctypes.POINTER(_Work), ctypes.POINTER(_Params), ctypes.POINTER(_f), _f,
                                     ctypes.c_int, _f]
        lib.bd_mpc_begin.argtypes = lib.bd_mpc_solve.argtypes
        lib.bd_mpc_run.restype = ctypes.c_int
        lib.bd_mpc_run.argtypes = [ctypes.POINTER(_Work), ctypes.c_int]
        from .hardware.protocol import robot_model  # the HELLO's robot values, in the firmware's order

        tau = params.motor.continuous_torque_nm if tau_max_nm is None else tau_max_nm
        self._p = _Params(_Robot(*robot_model(params)), tau, 1.0, 1.0)
        self.w = _Work()
        self.iterations = 0

    def _load(self, h, xr, ur, warm: MpcLaw) -> int:
        n = len(ur)
        w = self.w
        _set(w.xr, np.vstack([xr, np.zeros((N - n, 6))]))
        _set(w.ur, np.vstack([ur, np.zeros((N - n, 2))]))
        w.warm.n, w.warm.t0, w.warm.h = n, warm.t0, h
        _set(w.warm.x, np.vstack([warm.x, np.zeros((N - n, 6))]))
        _set(w.warm.u, np.vstack([warm.u, np.zeros((N - n, 2))]))
        _set(w.warm.K, np.concatenate([warm.K, np.zeros((N - n, 2, 6))]))
        return n

    def _law(self) -> MpcLaw:
        s, n = self.w.sol, self.w.sol.n
        return MpcLaw(float(s.t0), float(s.h), np.array(s.x[:], float).reshape(N + 1, 6)[: n + 1],
                      np.array(s.u[:], float).reshape(N, 2)[:n], np.array(s.K[:], float).reshape(N, 2, 6)[:n])

    def solve(self, x0, t0: float, h: float, xr, ur, warm: MpcLaw,
              track: tuple[float, float] = (1.0, 1.0)) -> MpcLaw | None:
        self._p.track_q1, self._p.track_arms = track
        n = self._load(h, xr, ur, warm)
        x = (_f * 6)(*np.asarray(x0, np.float32))
        ok = self.lib.bd_mpc_solve(ctypes.byref(self.w), ctypes.byref(self._p), x, t0, n, h)
        self.iterations = int(self.w.iterations)
        return self._law() if ok else None

    def solve_in_slices(self, x0, t0: float, h: float, xr, ur, warm: MpcLaw,
                        knots: int) -> tuple[MpcLaw | None, int]:
        """The same in slices of ``knots`` knot-steps (the background loop's): (law, number of slices)."""
        n = self._load(h, xr, ur, warm)
        x = (_f * 6)(*np.asarray(x0, np.float32))
        self.lib.bd_mpc_begin(ctypes.byref(self.w), ctypes.byref(self._p), x, t0, n, h)
        slices = 1
        while (r := self.lib.bd_mpc_run(ctypes.byref(self.w), knots)) == 0:
            slices += 1
        self.iterations = int(self.w.iterations)
        return (self._law() if r > 0 else None), slices



class _CatchPred(ctypes.Structure):
    _fields_ = [("x", _f * 6), ("t0", _f), ("h", _f), ("bar", _f * 2), ("k", ctypes.c_int),
                ("steps", ctypes.c_int), ("k_from", ctypes.c_int), ("d_prev", _f), ("d_best", _f),
                ("d_left", _f), ("d_right", _f), ("k_best", ctypes.c_int), ("t_near", _f), ("d_near", _f),
                ("interior", ctypes.c_int), ("failed", ctypes.c_int)]


class FirmwareCatch:
    """``bd_catch_predict`` of the firmware's host build through ctypes: the catch's prediction of the swing
    hand's nearest approach to the bar under an onboard law (the firmware's time-adaptive close)."""

    def __init__(self, lib: ctypes.CDLL, params: RobotParams = PAPER_ROBOT, tau_max_nm: float | None = None):
        from .hardware.protocol import robot_model

        self.lib = lib
        lib.bd_catch_predict.restype = None
        lib.bd_catch_predict.argtypes = [ctypes.POINTER(_CatchPred), ctypes.POINTER(_Robot),
                                         ctypes.POINTER(_Law), _f, ctypes.POINTER(_f), ctypes.POINTER(_f), _f,
                                         ctypes.POINTER(_f)]
        self._robot = _Robot(*robot_model(params))
        self.tau_max = params.motor.continuous_torque_nm if tau_max_nm is None else tau_max_nm

    def predict(self, law: MpcLaw | None, bar, x0, t0: float, u_held=(0.0, 0.0)) -> tuple[float, float, bool]:
        """(t_near swing time s, d_near m, interior) from x0 at t0 under ``law`` (None: ``u_held``)."""
        c, lw = _CatchPred(), _Law()
        if law is not None:
            n = law.n
            lw.n, lw.t0, lw.h = n, law.t0, law.h
            _set(lw.x, np.vstack([law.x, np.zeros((N - n, 6))]))
            _set(lw.u, np.vstack([law.u, np.zeros((N - n, 2))]))
            _set(lw.K, np.concatenate([law.K, np.zeros((N - n, 2, 6))]))
        self.lib.bd_catch_predict(ctypes.byref(c), ctypes.byref(self._robot), ctypes.byref(lw), self.tau_max,
                                  (_f * 2)(*bar), (_f * 6)(*np.asarray(x0, np.float32)), t0,
                                  (_f * 2)(*u_held))
        return float(c.t_near), float(c.d_near), bool(c.interior)
