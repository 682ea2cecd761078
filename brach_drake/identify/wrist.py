"""Output-error refinement of the holding arm's combination: the passive wrist simulated from the measured
shoulders and compared with the measured wrist angle.

The wrist carries no torque, so its row of eq. (1) is an ordinary differential equation for q1 driven by the
shoulders' motion: with the shoulders' angles, rates and accelerations taken from the log, the row is

    m(t) a1 + alpha(t) v1 + beta(t) + gamma(t) sin q1 + delta(t) cos q1 + epsilon(t) v1^2 = 0

with coefficients linear in the base parameters (:func:`wrist_row_coefficients`, read off the regressor).
Integrating it (RK4 on the log's grid, :func:`simulate_wrist`) from an initial wrist angle and rate gives the
wrist's angle that those parameters predict; the holding arm's combination (and the initial state) that
bring it nearest to the measured angle, all else held at the inverse-dynamics estimate, is the refinement
(:func:`refine_holding_arm`). It needs only the angles, not the wrist's acceleration, and a frequency error
accumulates in the simulated angle over every swing of the log (``docs/identification.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import least_squares
from scipy.signal import butter, filtfilt

from ..layout import SWING_STATE

WRIST_INPUT_CUTOFF_HZ = 25.0
"""Zero-phase low-pass of the shoulders' angles before differentiation, for the simulation's inputs: wide,
because their accelerations act through the wrist's double integration (which smooths their noise) and a
narrow filter distorts them (4 Hz: the refinement's residual with exact angles 4x larger)."""

_Q1 = SWING_STATE.index("q1")
_PROBES = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (np.pi / 2, 0.0, 0.0), (np.pi, 0.0, 0.0),
           (0.0, -1.0, 0.0))  # (q1, v1, a1) at which the row is read to separate its six terms


def wrist_row_coefficients(base_rows, x_base: np.ndarray, q, v, vdot) -> np.ndarray:
    """(6, N): m, alpha, beta, gamma, delta, epsilon of the wrist's row (module docstring) per sample, for
    base parameters ``x_base``; ``base_rows(q, v, vdot)`` gives the wrist's base regressor rows (N, B)."""
    f = []
    for q1, v1, a1 in _PROBES:
        qq, vv, aa = (np.array(x, float) for x in (q, v, vdot))
        qq[:, _Q1], vv[:, _Q1], aa[:, _Q1] = q1, v1, a1
        f.append(base_rows(qq, vv, aa) @ x_base)
    f0, fa, fv, fs, fpi, fvm = f
    beta, delta = 0.5 * (f0 + fpi), 0.5 * (f0 - fpi)
    return np.array([fa - f0, 0.5 * (fv - fvm), beta, fs - beta, delta, 0.5 * (fv + fvm) - f0])


@njit(cache=True)
def _acceleration(c: np.ndarray, x: float, w: float) -> float:  # pragma: no cover (compiled)
    return -(c[1] * w + c[2] + c[3] * np.sin(x) + c[4] * np.cos(x) + c[5] * w * w) / c[0]


@njit(cache=True)
def _rk4(c: np.ndarray, dt: float, q1_0: float, v1_0: float) -> np.ndarray:  # pragma: no cover (compiled)
    n = c.shape[1]
    out = np.empty(n)
    x, w = q1_0, v1_0
    out[0] = x
    mid = np.empty(6)
    for k in range(n - 1):
        for i in range(6):
            mid[i] = 0.5 * (c[i, k] + c[i, k + 1])
        k1x, k1w = w, _acceleration(c[:, k], x, w)
        k2x = w + 0.5 * dt * k1w
        k2w = _acceleration(mid, x + 0.5 * dt * k1x, k2x)
        k3x = w + 0.5 * dt * k2w
        k3w = _acceleration(mid, x + 0.5 * dt * k2x, k3x)
        k4x = w + dt * k3w
        k4w = _acceleration(c[:, k + 1], x + dt * k3x, k4x)
        x += dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        w += dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
        out[k + 1] = x
    return out


def simulate_wrist(coefficients: np.ndarray, dt_s: float, q1_0: float, v1_0: float) -> np.ndarray:
    """The wrist's angle (N,) on a uniform grid of step ``dt_s`` from (q1_0, v1_0), by RK4 of the row with
    ``coefficients`` (6, N) (:func:`wrist_row_coefficients`), linear between samples."""
    return _rk4(np.ascontiguousarray(coefficients, dtype=np.float64), float(dt_s), float(q1_0), float(v1_0))


@dataclass(frozen=True)
class WristRefinement:
    """The refined holding arm's combination ``value`` and its standard deviation (linearized, from the
    residual), the fitted initial wrist angle and rate, and the residual's RMS before and after (rad)."""

    value: float
    std: float
    q1_0_rad: float
    v1_0_radps: float
    residual_rms_rad: float
    initial_residual_rms_rad: float


def refine_holding_arm(
    base_rows, x_base: np.ndarray, index: int, t: np.ndarray, q: np.ndarray,
    cutoff_hz: float = WRIST_INPUT_CUTOFF_HZ,
) -> WristRefinement:
    """The base parameter ``index`` of ``x_base`` (the holding arm's combination) by output error on the
    wrist's angle: ``q`` (N, 3) the measured angles (less their offsets) on the uniform grid ``t``; the
    shoulders' inputs filtered at ``cutoff_hz`` (zero phase) and differentiated."""
    dt = float(np.median(np.diff(t)))
    if not np.allclose(np.diff(t), dt, rtol=1e-3, atol=1e-9):
        raise ValueError("refine_holding_arm: the log's samples must be evenly spaced")
    nyquist = 0.5 / dt
    b, a = butter(4, min(cutoff_hz, 0.8 * nyquist) / nyquist)
    qf = filtfilt(b, a, q, axis=0)
    vf = np.gradient(qf, dt, axis=0)
    af = np.gradient(vf, dt, axis=0)
    measured = q[:, _Q1]
    # the coefficients are linear in x_base: those of the combination alone, and of the rest
    unit = np.zeros_like(x_base)
    unit[index] = 1.0
    rest = x_base.copy()
    rest[index] = 0.0
    c_unit = wrist_row_coefficients(base_rows, unit, qf, vf, af)
    c_rest = wrist_row_coefficients(base_rows, rest, qf, vf, af)
    scale = max(abs(float(x_base[index])), 1e-9)

    def residual(p: np.ndarray) -> np.ndarray:
        return simulate_wrist(c_rest + p[0] * scale * c_unit, dt, p[1], p[2]) - measured

    p0 = np.array([x_base[index] / scale, measured[0], 0.0])
    initial = residual(p0)
    sol = least_squares(residual, p0, x_scale=np.array([0.1, 1e-3, 1e-2]), diff_step=1e-4)
    r = sol.fun
    sigma2 = float(r @ r) / max(len(r) - len(p0), 1)
    covariance = sigma2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    return WristRefinement(
        float(sol.x[0] * scale),
        float(np.sqrt(covariance[0, 0]) * scale),
        float(sol.x[1]),
        float(sol.x[2]),
        float(np.sqrt(np.mean(r**2))),
        float(np.sqrt(np.mean(initial**2))),
    )


def refine_jointly(
    base_rows, W: np.ndarray, b: np.ndarray, x0: np.ndarray, index: int, t: np.ndarray, q: np.ndarray,
    cutoff_hz: float = WRIST_INPUT_CUTOFF_HZ, min_angle_noise_rad: float = 0.0,
) -> tuple[np.ndarray, WristRefinement]:
    """All base parameters (and whatever else ``x0`` holds after them, the torque scale) by least squares on
    the weighted inverse-dynamics rows ``W x = b`` and the output error on the wrist's angle together; the
    holding arm's combination is ``x0[index]``, the wrist's rows ``base_rows`` act on ``x0[:B]`` (B their
    columns). First the combination alone (:func:`refine_holding_arm`), whose residual's RMS (at least
    ``min_angle_noise_rad``: exact angles leave almost none) scales the output error; the two parts then
    weigh equally in total (each row of ``W`` has unit variance by its weights, the output error's samples
    are scaled to the same count). Returns (x, the refinement of the
    combination: its value in x, its linearized standard deviation, the initial state, the output error's
    RMS after and at ``x0``)."""
    alone = refine_holding_arm(base_rows, x0[: _size(base_rows, q)], index, t, q, cutoff_hz)
    dt = float(np.median(np.diff(t)))
    nyquist = 0.5 / dt
    bf, af_ = butter(4, min(cutoff_hz, 0.8 * nyquist) / nyquist)
    qf = filtfilt(bf, af_, q, axis=0)
    vf = np.gradient(qf, dt, axis=0)
    af = np.gradient(vf, dt, axis=0)
    size = _size(base_rows, q)
    units = np.array([wrist_row_coefficients(base_rows, np.eye(size)[i], qf, vf, af) for i in range(size)])
    measured = q[:, _Q1]
    scale = np.where(np.abs(x0) > 1e-6, np.abs(x0), 1e-3)
    balance = np.sqrt(len(b) / len(measured)) / max(alone.residual_rms_rad, min_angle_noise_rad, 1e-12)

    def output_error(x: np.ndarray, q1_0: float, v1_0: float) -> np.ndarray:
        return simulate_wrist(np.tensordot(x[:size], units, axes=1), dt, q1_0, v1_0) - measured

    def residual(p: np.ndarray) -> np.ndarray:
        x = p[:-2] * scale
        return np.concatenate([W @ x - b, balance * output_error(x, p[-2], p[-1])])

    p0 = np.concatenate([x0 / scale, [alone.q1_0_rad, alone.v1_0_radps]])
    sol = least_squares(residual, p0, diff_step=1e-5,
                        x_scale=np.concatenate([np.full(len(x0), 0.01), [1e-3, 1e-2]]))
    x = sol.x[:-2] * scale
    r = sol.fun
    sigma2 = float(r @ r) / max(len(r) - len(p0), 1)
    covariance = sigma2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    oe = output_error(x, sol.x[-2], sol.x[-1])
    return x, WristRefinement(
        float(x[index]),
        float(np.sqrt(covariance[index, index]) * scale[index]),
        float(sol.x[-2]),
        float(sol.x[-1]),
        float(np.sqrt(np.mean(oe**2))),
        alone.initial_residual_rms_rad,
    )


def _size(base_rows, q: np.ndarray) -> int:
    """The number of base parameters the wrist's rows act on."""
    return base_rows(q[:2], np.zeros((2, 3)), np.zeros((2, 3))).shape[1]


__all__ = ["WRIST_INPUT_CUTOFF_HZ", "WristRefinement", "refine_holding_arm", "refine_jointly",
           "simulate_wrist", "wrist_row_coefficients"]
