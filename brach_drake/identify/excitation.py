"""Excitation while the robot hangs from one bar: periodic Fourier trajectories of the shoulders.

The shoulders follow finite Fourier series (Swevers et al.'s form),

    q_j(t) = q_j0 + sum_k a_jk / (w k) sin(w k t) - b_jk / (w k) cos(w k t),   j in (q2, q3), w = 2 pi / T,

with the coefficients constrained so that the motion starts from rest (q_j(0) = q_j0, v_j(0) = 0,
vdot_j(0) = 0). The wrist q1 is passive: its motion is the swing model's response (eq. 1, row of q1:
M_11 vdot_1 = -M_1j vdot_j - h_1), integrated by RK4 from the hanging equilibrium. The design minimizes the
largest relative standard deviation of a base parameter (:class:`ExcitationCheck`) subject to the motors'
torque-speed limit and speed limit (``RobotParams.motor``) and a clearance of the swing hand from every bar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize

from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..model import B_ACTUATION
from ..params import RobotParams
from ..symbolic_dynamics import compiled_swing_dynamics
from .regressor import LINKS, THETA, BaseParameters, base_parameters, nominal_theta, swing_regressor


@dataclass(frozen=True, eq=False)
class FourierExcitation:
    """Shoulder trajectories q2(t), q3(t) (rad) of period ``period_s``.

    Attributes:
        period_s: T (s); the trajectory repeats ``cycles`` times.
        offsets_rad: (q2_0, q3_0), the configuration at rest at t = 0.
        sine, cosine: (2, H) coefficients a_jk, b_jk (rad/s) of the velocity series.
        cycles: periods run.
    """

    period_s: float
    offsets_rad: tuple[float, float]
    sine: np.ndarray
    cosine: np.ndarray
    cycles: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"FourierExcitation.period_s = {self.period_s!r}: must be > 0 (s)")
        if not (isinstance(self.cycles, int) and self.cycles >= 1):
            raise ValueError(f"FourierExcitation.cycles = {self.cycles!r}: must be an int >= 1")
        a, b = np.asarray(self.sine, float), np.asarray(self.cosine, float)
        if a.ndim != 2 or a.shape[0] != 2 or a.shape != b.shape:
            raise ValueError(
                f"FourierExcitation: sine and cosine must be (2, H) alike, got {a.shape}, {b.shape}"
            )
        object.__setattr__(self, "sine", a)
        object.__setattr__(self, "cosine", b)

    @property
    def duration_s(self) -> float:
        return self.period_s * self.cycles

    def shoulders(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, vdot) of the shoulders, each (N, 2), at times t (N,)."""
        t = np.atleast_1d(np.asarray(t, float))
        w = 2.0 * math.pi / self.period_s
        k = np.arange(1, self.sine.shape[1] + 1)
        wk = w * k
        s, c = np.sin(np.outer(t, wk)), np.cos(np.outer(t, wk))  # (N, H)
        q = (
            np.asarray(self.offsets_rad)
            + (s @ (self.sine / wk).T)
            - (c @ (self.cosine / wk).T)
            + (self.cosine / wk).sum(axis=1)
        )
        v = c @ self.sine.T + s @ self.cosine.T
        vdot = -s @ (self.sine * wk).T + c @ (self.cosine * wk).T
        return q, v, vdot

    def to_dict(self) -> dict:
        return {
            "period_s": self.period_s,
            "offsets_rad": list(self.offsets_rad),
            "sine": self.sine.tolist(),
            "cosine": self.cosine.tolist(),
            "cycles": self.cycles,
        }


def _from_free(free: np.ndarray, harmonics: int, period_s: float, cycles: int) -> FourierExcitation:
    """An excitation from its free coefficients: per joint the offset and a_k, b_k for k >= 2; a_1 and b_1
    are then set so that v(0) = sum a_k = 0 and vdot(0) = w sum k b_k = 0 (start at rest)."""
    free = np.asarray(free, float).reshape(2, 1 + 2 * (harmonics - 1))
    offsets = free[:, 0]
    a = np.zeros((2, harmonics))
    b = np.zeros((2, harmonics))
    a[:, 1:], b[:, 1:] = free[:, 1:harmonics], free[:, harmonics:]
    k = np.arange(1, harmonics + 1)
    a[:, 0] = -a[:, 1:].sum(axis=1)
    b[:, 0] = -(k[1:] * b[:, 1:]).sum(axis=1)
    return FourierExcitation(period_s, (float(offsets[0]), float(offsets[1])), a, b, cycles)


@dataclass(frozen=True, eq=False)
class ExcitationResponse:
    """The swing model's motion and torques along an excitation (nominal robot).

    Attributes:
        t: (N,) s; x: (N, 6) states (``SWING_STATE``); vdot: (N, 3); u: (N, 2) shoulder torques (N m).
    """

    t: np.ndarray
    x: np.ndarray
    vdot: np.ndarray
    u: np.ndarray


def hanging_wrist_angle(params: RobotParams, q2: float, q3: float) -> float:
    """q1 at which the robot hangs at rest with shoulders (q2, q3): the wrist's gravity torque vanishes."""
    kernels = compiled_swing_dynamics(params)
    zero = np.zeros(3)

    def h1(q1: float) -> float:
        return kernels.kernels.mass_and_bias(kernels.constants, q1, q2, q3, *zero)[6]

    grid = np.linspace(-math.pi, math.pi, 73)
    values = [h1(x) for x in grid]
    for lo, hi, f_lo, f_hi in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        # the stable equilibrium: the gravity torque G = h(q, 0) rises through zero (restoring)
        if f_lo < 0.0 <= f_hi:
            return float(brentq(h1, lo, hi, xtol=1e-12))
    raise RuntimeError(f"no hanging equilibrium of the wrist found for q2 = {q2}, q3 = {q3}")


def response(params: RobotParams, excitation: FourierExcitation, dt_s: float = 0.005) -> ExcitationResponse:
    """The nominal swing model's motion under ``excitation`` (wrist passive) and the torques it takes
    (inverse dynamics with the motors' friction)."""
    kernels = compiled_swing_dynamics(params)
    c, mass_and_bias = kernels.constants, kernels.kernels.mass_and_bias
    t = np.arange(0.0, excitation.duration_s + 0.5 * dt_s, dt_s)
    qs, vs, vdots = excitation.shoulders(t)
    half_q, half_v, half_a = excitation.shoulders(t[:-1] + 0.5 * dt_s)

    def wrist_acceleration(q1, v1, qj, vj, aj):
        m = mass_and_bias(c, q1, qj[0], qj[1], v1, vj[0], vj[1])
        return -(m[1] * aj[0] + m[2] * aj[1] + m[6]) / m[0]

    n = len(t)
    q1, v1, a1 = np.empty(n), np.empty(n), np.empty(n)
    q1[0], v1[0] = hanging_wrist_angle(params, *qs[0]), 0.0
    for i in range(n - 1):  # RK4 on (q1, v1), the shoulders prescribed
        y, w = q1[i], v1[i]
        k1 = (w, wrist_acceleration(y, w, qs[i], vs[i], vdots[i]))
        k2 = (
            w + 0.5 * dt_s * k1[1],
            wrist_acceleration(
                y + 0.5 * dt_s * k1[0], w + 0.5 * dt_s * k1[1], half_q[i], half_v[i], half_a[i]
            ),
        )
        k3 = (
            w + 0.5 * dt_s * k2[1],
            wrist_acceleration(
                y + 0.5 * dt_s * k2[0], w + 0.5 * dt_s * k2[1], half_q[i], half_v[i], half_a[i]
            ),
        )
        k4 = (
            w + dt_s * k3[1],
            wrist_acceleration(y + dt_s * k3[0], w + dt_s * k3[1], qs[i + 1], vs[i + 1], vdots[i + 1]),
        )
        q1[i + 1] = y + dt_s / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v1[i + 1] = w + dt_s / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        a1[i] = k1[1]
    a1[-1] = wrist_acceleration(q1[-1], v1[-1], qs[-1], vs[-1], vdots[-1])
    x = np.zeros((n, SWING_STATE.size))
    x[:, SWING_STATE.index("q1")], x[:, SWING_STATE.index("v1")] = q1, v1
    x[:, SWING_STATE.slice("q_actuated")] = qs
    x[:, SWING_STATE.slice("v_actuated")] = vs
    vdot = np.column_stack([a1, vdots])
    tau = swing_regressor(params)(
        x[:, SWING_STATE.slice("q")], x[:, SWING_STATE.slice("v")], vdot
    ) @ nominal_theta(params)
    u = tau @ B_ACTUATION / np.asarray(params.motor.torque_scale)  # B^T tau: the shoulders' rows
    return ExcitationResponse(t, x, vdot, u)


@dataclass(frozen=True)
class ExcitationCheck:
    """How an excitation's response meets the design's criteria.

    Attributes:
        condition_number: of the stacked base regressor with unit-norm columns.
        relative_std: the largest standard deviation of a base parameter per unit torque noise (N m),
            relative to the parameter's typical magnitude (:func:`typical_base`): sqrt((W^T W)^-1_jj) / |b_j|.
        torque_ratio: max |u| / torque_limit_nm(v) (<= 1 within the motors' torque-speed line).
        speed_ratio: max |v_shoulder| / no_load_speed_rad_s.
        clearance_m: smallest distance of the swing hand from any bar (the holding bar and its neighbours).
    """

    condition_number: float
    relative_std: float
    torque_ratio: float
    speed_ratio: float
    clearance_m: float


TYPICAL_FRICTION = (0.03, 0.01)
"""Typical viscous (N m s/rad) and Coulomb (N m) friction of a shoulder: the scale the design resolves."""


def typical_base(params: RobotParams, base: BaseParameters) -> np.ndarray:
    """Typical magnitudes of the base parameters: those of ``params`` with each link's first moment across its
    axis set to a tenth of the one along it (zero in the nominal) and friction :data:`TYPICAL_FRICTION`."""
    theta = nominal_theta(params)
    for link in LINKS:
        theta[THETA.index(f"mx_{link}")] = 0.1 * abs(theta[THETA.index(f"mz_{link}")])
    theta[THETA.slice("viscous")] = TYPICAL_FRICTION[0]
    theta[THETA.slice("coulomb")] = TYPICAL_FRICTION[1]
    return np.abs(base.projection) @ np.abs(theta)


def check(
    params: RobotParams, resp: ExcitationResponse, spacing_m: float, base: BaseParameters | None = None
) -> ExcitationCheck:
    """The criteria of :func:`design_excitation` for a response."""
    base = base if base is not None else base_parameters(params)
    q, v = resp.x[:, SWING_STATE.slice("q")], resp.x[:, SWING_STATE.slice("v")]
    W = base.columns(swing_regressor(params)(q, v, resp.vdot)).reshape(-1, base.size)
    norms = np.linalg.norm(W, axis=0)
    sv = np.linalg.svd(W / np.where(norms > 0, norms, 1.0), compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    try:
        std = np.sqrt(np.diag(np.linalg.inv(W.T @ W)))
        relative_std = float(np.max(std / typical_base(params, base)))
    except np.linalg.LinAlgError:
        relative_std = math.inf
    vj = resp.x[:, SWING_STATE.slice("v_actuated")]
    limit = params.motor.torque_limit_nm(vj)
    torque_ratio = float(np.max(np.abs(resp.u) / np.maximum(limit, 1e-12)))
    speed_ratio = float(np.max(np.abs(vj)) / params.motor.no_load_speed_rad_s)
    hand = hand_position(params, q.T).T  # (N, 2)
    bars = np.array([[-spacing_m, 0.0], [0.0, 0.0], [spacing_m, 0.0]])
    clearance = float(np.min(np.linalg.norm(hand[:, None, :] - bars[None], axis=2)))
    return ExcitationCheck(cond, relative_std, torque_ratio, speed_ratio, clearance)


def design_excitation(
    params: RobotParams,
    spacing_m: float,
    period_s: float = 4.0,
    harmonics: int = 3,
    cycles: int = 1,
    torque_margin: float = 0.8,
    speed_margin: float = 0.5,
    seed: int = 0,
    max_evaluations: int = 200,
    dt_s: float = 0.01,
) -> tuple[FourierExcitation, ExcitationCheck]:
    """The excitation of least ``relative_std`` (see :class:`ExcitationCheck`) within ``torque_margin`` of the
    motors' torque-speed limit, ``speed_margin`` of their no-load speed and a swing-hand clearance of
    ``params.gripper_width_m`` from every bar (random start from ``seed``; Nelder-Mead on the penalized
    criterion)."""
    if harmonics < 2:
        raise ValueError(
            f"design_excitation(harmonics={harmonics!r}): need >= 2 (two are fixed by the start)"
        )
    base = base_parameters(params)
    clearance_needed = params.gripper_width_m
    rng = np.random.default_rng(seed)

    def penalized(free):
        exc = _from_free(free, harmonics, period_s, cycles)
        ch = check(params, response(params, exc, dt_s), spacing_m, base)
        over = (
            max(0.0, ch.torque_ratio - torque_margin)
            + max(0.0, ch.speed_ratio - speed_margin)
            + max(0.0, clearance_needed - ch.clearance_m) / clearance_needed
        )
        return math.log(min(ch.relative_std, 1e12)) + 10.0 * over + 10.0 * (over > 0)

    # start: the swing arm raised forward (q3 = 2 rad clears the bars), small random motions
    start = np.zeros((2, 1 + 2 * (harmonics - 1)))
    start[:, 0] = (0.0, 2.0)
    start[:, 1:] = rng.normal(0.0, 0.2, (2, 2 * (harmonics - 1)))
    best = minimize(
        penalized,
        start.ravel(),
        method="Nelder-Mead",
        options={"maxfev": max_evaluations, "xatol": 1e-4, "fatol": 1e-6},
    )
    exc = _from_free(best.x, harmonics, period_s, cycles)
    return exc, check(params, response(params, exc, dt_s), spacing_m, base)
