"""The physically consistent fit of theta from a log: zero-phase filtering, least squares as a small SDP.

Velocities and accelerations come from the logged angles by a zero-phase Butterworth low-pass
(``scipy.signal.filtfilt``, 4th order, ``cutoff_hz``) followed by central differences
(``numpy.gradient``), twice; the commanded torques pass through the same filter, so that both sides of
eq. (1) see the same (phase-free) attenuation. Edges are trimmed (filter transients).

With a gyro in the log (the body IMU's rate, d(q1 + q2)/dt plus noise and bias), the wrist's rate is the
mean of two measurements of it (``FitResult.wrist_rate_source`` "encoder+gyro"; without a gyro, "encoder":
the wrist angle's derivative alone): the wrist angle's derivative as above, and the gyro through the same
zero-phase filter, less its constant bias, less the shoulder's v2 (the filtered encoder's central
difference). vdot1 is one central difference of that v1. (The gyro's estimate alone, v1 = gyro - v2, moves
the error of the holding arm's combination from the wrist angle's quantization to the shoulder angle's and
does not reduce it; the mean does: docs/identification.md.) The bias is estimated from the log itself as a
constant: the mean, over the trimmed window, of the filtered gyro less the encoders' body rate
d(q1 + q2)/dt (the encoders have no bias; the mean of their rate is their net angle over the window's
length, so the estimate's error is about a count over the log's length). This needs the logged q1 to be a
measurement independent of the gyro (an encoder); a q1 integrated from the same gyro carries its bias.

The logged angles' encoder offsets (measured = true + offset, ``identify.offsets``) are estimated unless
given: q1's by variable projection (the base least squares inside, a bounded Brent search on the offset
outside), q2's and q3's, which the dynamics cannot tell from turns of the body's and the swing arm's first
moments, by the convention that the links' centres of mass are on their axes; the rest of the fit runs on
the angles less them.

Each joint's rows are weighted by the inverse standard deviation of its residual in a first, unweighted
least-squares fit (two-step weighted least squares). The estimate minimizes

    ||W [theta; s3] - b||^2 + ``prior_weight`` ||b||^2 ||N (theta - theta_prior)||^2 / max|theta_prior|^2,

N spanning the non-base directions (the prior fixes only what the data cannot see), subject to, per link,
m >= ``min_mass_kg`` and the planar pseudo-inertia condition [[I, mx, mz], [mx, m, 0], [mz, 0, m]] >= 0
(PSD; by the Schur complement, the inertia about the centre of mass I - (mx^2 + mz^2) / m >= 0),
friction >= 0 and s3 > 0;
an SDP in Drake's ``MathematicalProgram``, solved by Clarabel. With ``wrist_output_error`` the holding arm's
combination comes from the inverse-dynamics rows and the output error on the wrist's angle fitted together
(:func:`~brach_drake.identify.wrist.refine_jointly`; for logs of three periods or more) and the SDP is
constrained to it. The torque scale of shoulder_left is held at
the prior's (it sets the unit of every other parameter: eq. (1) is homogeneous in (theta, s)); that of
shoulder_right is fitted relative to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from scipy.signal import butter, filtfilt

from ..layout import SWING_INPUT, SWING_STATE
from ..model import B_ACTUATION
from ..params import MotorParams, RobotParams
from .excitation import typical_base
from .offsets import MAX_ENCODER_OFFSET_RAD, NO_OFFSETS, EncoderOffsets, offset_from_first_moment
from .regressor import (
    INERTIAL,
    LINKS,
    MOTORS,
    THETA,
    base_parameters,
    link_theta,
    nominal_theta,
    swing_regressor,
)
from .wrist import WristRefinement, refine_jointly

_Q1, _Q2 = SWING_STATE.index("q1"), SWING_STATE.index("q2")  # columns of the logged q (and of v, vdot)
WRIST_RATE_SOURCES = ("encoder", "encoder+gyro")
"""Where the fit's wrist rate v1 comes from: the wrist angle's derivative, or its mean with the body gyro
less v2."""


class IdentificationError(ValueError):
    """The log cannot identify the parameters (too short, too poorly excited, or bad data)."""


@dataclass(frozen=True)
class FilterOptions:
    """Zero-phase Butterworth low-pass of order ``order`` at ``cutoff_hz``; every ``decimate``-th sample kept
    after trimming ``trim_s`` at both ends."""

    cutoff_hz: float = 4.0
    order: int = 4
    decimate: int = 5
    trim_s: float = 0.3


DEFAULT_FILTER = FilterOptions()


@dataclass(frozen=True)
class FitResult:
    """The fit's estimate.

    Attributes:
        theta: full parameters (``THETA``), physically consistent.
        torque_scale: (shoulder_left held, shoulder_right fitted).
        base: the base parameters of theta; base_std: their standard deviations (unconstrained LS:
            sigma^2 (W_b^T W_b)^-1 with sigma^2 = ||r||^2 / (rows - columns)).
        base_names: the combinations (``BaseParameters.names``).
        residual_rms_nm: RMS of the SDP estimate's residual over all rows.
        rows: rows used; condition_number: of the column-normalized base regressor.
        robot: ``RobotParams`` nearest to theta (see :func:`robot_from_theta`).
        wrist_rate_source: ``WRIST_RATE_SOURCES``: "encoder+gyro" when the log had a gyro, else "encoder".
        gyro_bias_radps: the gyro's estimated constant bias (rad/s); None without a gyro.
        encoder_offsets: the logged angles' offsets (measured = true + offset; ``identify.offsets``): q1's
            by variable projection, q2's and q3's by the centre-of-mass-on-the-axis convention; zero when
            not estimated. The other fields are at the angles corrected by them.
        encoder_offsets_std_rad: their standard deviations (linearized); None when not estimated.
        wrist_refinement: with ``fit(..., wrist_output_error=True)``, the holding arm's combination from
            the inverse-dynamics rows and the output error on the wrist's angle fitted together
            (:func:`~brach_drake.identify.wrist.refine_jointly`), to which theta is constrained;
            ``base_std`` keeps the least squares' standard deviation for it (the refinement's own, from its
            residual, is far smaller than its error: docs/identification.md). None otherwise.
    """

    theta: np.ndarray
    torque_scale: tuple[float, float]
    base: np.ndarray
    base_std: np.ndarray
    base_names: tuple[str, ...]
    residual_rms_nm: float
    rows: int
    condition_number: float
    robot: RobotParams
    wrist_rate_source: str = WRIST_RATE_SOURCES[0]
    gyro_bias_radps: float | None = None
    encoder_offsets: EncoderOffsets = NO_OFFSETS
    encoder_offsets_std_rad: tuple[float, float, float] | None = None
    wrist_refinement: WristRefinement | None = None


def differentiate(
    t: np.ndarray, q: np.ndarray, u: np.ndarray, options: FilterOptions, gyro: np.ndarray | None = None
):
    """(t, q, v, vdot, u, gyro bias) filtered without phase lag and trimmed (see the module docstring); the
    bias is None without ``gyro``."""
    dt = float(np.median(np.diff(t)))
    nyquist = 0.5 / dt
    if not 0.0 < options.cutoff_hz < nyquist:
        raise IdentificationError(
            f"FilterOptions.cutoff_hz = {options.cutoff_hz}: must be in (0, {nyquist:g}) Hz for the log's "
            f"{dt * 1e3:g} ms sample period"
        )
    b, a = butter(options.order, options.cutoff_hz / nyquist)
    qf, uf = filtfilt(b, a, q, axis=0), filtfilt(b, a, u, axis=0)
    v = np.gradient(qf, dt, axis=0)
    inner = (t >= t[0] + options.trim_s) & (t <= t[-1] - options.trim_s)
    bias = None
    if gyro is not None:
        body_rate = filtfilt(b, a, gyro)
        bias = float(np.mean((body_rate - v[:, _Q1] - v[:, _Q2])[inner]))
        v[:, _Q1] = 0.5 * (v[:, _Q1] + body_rate - bias - v[:, _Q2])
    vdot = np.gradient(v, dt, axis=0)
    keep = np.flatnonzero(inner)[:: options.decimate]
    return t[keep], qf[keep], v[keep], vdot[keep], uf[keep], bias


def _schur_block(theta_vars, link: str) -> np.ndarray:
    m, mx, mz, inertia = (theta_vars[THETA.index(f"{p}_{link}")] for p in INERTIAL)
    return np.array([[inertia, mx, mz], [mx, m, 0.0 * m], [mz, 0.0 * m, m]])


def _unit(index: int, value: float) -> np.ndarray:
    e = np.zeros(3)
    e[index] = value
    return e


def _joint_weights(Wb: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Per row, the inverse standard deviation of its joint's residual in an unweighted least squares."""
    xb, *_ = np.linalg.lstsq(Wb, rhs, rcond=None)
    joint_std = np.sqrt(np.mean((Wb @ xb - rhs).reshape(-1, 3) ** 2, axis=0))
    return np.tile(1.0 / np.maximum(joint_std, 1e-9 * max(joint_std.max(), 1e-300)), len(rhs) // 3)


def _pure_base(base, field: str) -> int:
    """The index in the base parameters of ``field``, which must be a base parameter on its own."""
    r = base.independent.index(THETA.index(field))
    if np.any(base.beta[r] != 0.0):
        raise RuntimeError(f"{field} is not a base parameter on its own ({base.names[r]}): model changed")
    return r


def _moment_angles(base, x: np.ndarray) -> tuple[float, float]:
    """The turns of the body's and the swing arm's first moments from their axes in base estimate ``x``."""
    body, arm = (
        offset_from_first_moment(x[_pure_base(base, f"mx_{link}")], x[_pure_base(base, f"mz_{link}")])
        for link in LINKS[1:]
    )
    return body, arm


def _holding_arm_index(base) -> int:
    """The index of the holding arm's combination I_arm_left - L mz_arm_left in the base parameters."""
    r = base.independent.index(THETA.index("I_arm_left"))
    if set(np.flatnonzero(base.beta[r])) != {base.dependent.index(THETA.index("mz_arm_left"))}:
        raise RuntimeError(f"the holding arm's combination is {base.names[r]}: model changed")
    return r


def _estimate_offsets(base_rows, base, weight: np.ndarray, rhs: np.ndarray) -> EncoderOffsets:
    """q1's offset by variable projection: the weighted least squares of the base parameters inside, a
    bounded Brent (golden-section) search on the offset outside; then q2's and q3's from the turns of the
    body's and the swing arm's first moments (``identify.offsets``)."""
    from scipy.optimize import minimize_scalar

    target = rhs * weight

    def projected(offsets_rad: np.ndarray) -> tuple[float, np.ndarray]:
        W = base_rows(offsets_rad)[1] * weight[:, None]
        x, *_ = np.linalg.lstsq(W, target, rcond=None)
        r = W @ x - target
        return float(r @ r), x

    bound = MAX_ENCODER_OFFSET_RAD
    search = minimize_scalar(
        lambda d: projected(_unit(_Q1, d))[0], bounds=(-bound, bound), method="bounded",
        options={"xatol": 1e-6},
    )
    q1 = float(search.x)
    if abs(q1) > 0.99 * bound:
        raise IdentificationError(
            f"fit: the wrist's (q1) encoder offset comes out at {q1:+.3g} rad, at the search's bound "
            f"+-{bound} rad: re-home the encoders (or give them: fit(..., encoder_offsets=...))"
        )
    body, arm = _moment_angles(base, projected(_unit(_Q1, q1))[1])
    return EncoderOffsets(q1, body, arm - body)


def _offset_std(base, xb: np.ndarray, covariance: np.ndarray) -> tuple[float, float, float]:
    """Standard deviations of (q1, q2, q3) offsets: q1's from the augmented covariance's last entry, q2's
    and q3's by the first-order (delta) method through the first moments' angles."""
    size = covariance.shape[0]
    gradients = []
    for link in LINKS[1:]:
        i, j = _pure_base(base, f"mx_{link}"), _pure_base(base, f"mz_{link}")
        g = np.zeros(size)
        norm2 = xb[i] ** 2 + xb[j] ** 2
        g[i], g[j] = xb[j] / norm2, -xb[i] / norm2  # d atan(mx / mz)
        gradients.append(g)
    q2, q3 = gradients[0], gradients[1] - gradients[0]
    return (
        float(np.sqrt(covariance[-1, -1])),
        float(np.sqrt(q2 @ covariance @ q2)),
        float(np.sqrt(q3 @ covariance @ q3)),
    )


def fit(
    params: RobotParams,
    t: np.ndarray,
    q: np.ndarray,
    u: np.ndarray,
    filter_options: FilterOptions = DEFAULT_FILTER,
    prior_weight: float = 1e-7,
    min_mass_kg: float = 1e-3,
    max_condition_number: float = 1e3,
    max_relative_std: float = 0.1,
    actuator_delay_s: float = 0.0,
    gyro: np.ndarray | None = None,
    encoder_offsets: EncoderOffsets | None = None,
    wrist_output_error: bool = False,
) -> FitResult:
    """theta of the robot that logged (t, q, u) and, if logged, the body gyro (N,) rad/s, with ``params``
    (geometry: arm length; prior: the rest).

    Raises :class:`IdentificationError` for a log too short or too poorly excited (a column-normalized
    condition number above ``max_condition_number``, or a base parameter's standard deviation above
    ``max_relative_std`` of its typical size, :func:`~brach_drake.identify.excitation.typical_base`), naming
    the parameters.
    """
    t, q, u = (np.asarray(a, float) for a in (t, q, u))
    if t.ndim != 1 or q.shape != (len(t), 3) or u.shape != (len(t), SWING_INPUT.size):
        raise IdentificationError(
            f"fit: need t (N,), q (N, 3), u (N, 2); got {t.shape}, {q.shape}, {u.shape}"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(u)) and np.all(np.diff(t) > 0)):
        raise IdentificationError("fit: the log has non-finite values or times that do not increase")
    if gyro is not None:
        gyro = np.asarray(gyro, float)
        if gyro.shape != t.shape or not np.all(np.isfinite(gyro)):
            raise IdentificationError(
                f"fit: gyro must be (N,) = {t.shape} finite rates (rad/s), one per sample; got shape "
                f"{gyro.shape}" + ("" if gyro.shape != t.shape else " with non-finite values")
            )
    base = base_parameters(params)
    needed_s = 2.0 * filter_options.trim_s + 1.0
    if len(t) < 2 or t[-1] - t[0] < needed_s:
        raise IdentificationError(
            f"fit: the log lasts {t[-1] - t[0] if len(t) > 1 else 0.0:.3g} s; need >= {needed_s:g} s "
            f"(1 s after trimming {filter_options.trim_s} s of filter transient at each end)"
        )
    if not (math.isfinite(actuator_delay_s) and actuator_delay_s >= 0.0):
        raise IdentificationError(f"fit: actuator_delay_s = {actuator_delay_s!r}: must be >= 0 (s)")
    if actuator_delay_s > 0.0:  # the torque acting at t was commanded at t - delay
        u = np.column_stack([np.interp(t - actuator_delay_s, t, u[:, j]) for j in range(u.shape[1])])
    tk, qk, vk, ak, uk, gyro_bias = differentiate(t, q, u, filter_options, gyro)
    regressor = swing_regressor(params)
    s_left = params.motor.torque_scale[0]
    applied = uk @ B_ACTUATION.T  # (N, 3): B u
    # unknowns [theta; s3]: Y theta - B_3 u3 s3 = B_2 u2 s2
    col_s3 = -applied * np.array([0.0, 0.0, 1.0])
    rhs = (applied * np.array([0.0, 1.0, 0.0]) * s_left).reshape(-1)
    rows = len(tk) * 3

    def base_rows(offsets_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Y (N, 3, P), the base rows [Y_base, s3's column] (rows, base.size + 1)) at the angles less
        ``offsets_rad`` (measured = true + offset)."""
        Y = regressor(qk - offsets_rad, vk, ak)
        return Y, np.concatenate([base.columns(Y), col_s3[..., None]], axis=2).reshape(rows, -1)

    Y, Wb = base_rows(np.zeros(3))
    names = [*base.names, f"torque_scale_{MOTORS[1]} (relative to {MOTORS[0]})"]
    if rows < 10 * Wb.shape[1]:
        raise IdentificationError(f"fit: {rows} rows for {Wb.shape[1]} unknowns; need >= {10 * Wb.shape[1]}")
    norms = np.linalg.norm(Wb, axis=0)
    unexcited = norms <= 1e-9 * norms.max()
    if np.any(unexcited):
        unseen = [names[i] for i in np.flatnonzero(unexcited)]
        raise IdentificationError(f"fit: the log does not excite {', '.join(unseen)} (zero columns)")
    _, sv, Vt = np.linalg.svd(Wb / norms, full_matrices=False)
    cond = float(sv[0] / sv[-1])
    if cond > max_condition_number:
        weak = Vt[sv < sv[0] / max_condition_number]
        worst = np.argsort(-np.abs(weak).max(axis=0))[: max(1, len(weak))]
        raise IdentificationError(
            f"fit: the log is too poorly excited (condition number {cond:.3g} > {max_condition_number:g}); "
            f"not identifiable: {', '.join(names[i] for i in worst)}"
        )
    # the unconstrained estimate of the base parameters; then each joint's rows weighted by the inverse of
    # its residual's standard deviation (two-step weighted least squares) and the covariance
    weight = _joint_weights(Wb, rhs)
    xb, *_ = np.linalg.lstsq(Wb * weight[:, None], rhs * weight, rcond=None)
    r = (Wb @ xb - rhs) * weight
    sigma2 = float(r @ r) / (rows - Wb.shape[1])
    std = np.sqrt(np.diag(sigma2 * np.linalg.inv((Wb * weight[:, None]).T @ (Wb * weight[:, None]))))
    relative = std / np.concatenate([typical_base(params, base), [1.0]])
    if np.any(relative > max_relative_std):
        weak = np.flatnonzero(relative > max_relative_std)
        raise IdentificationError(
            "fit: the log is too poorly excited to identify "
            + ", ".join(f"{names[i]} (std {100 * relative[i]:.3g} % of its typical size)" for i in weak)
            + f"; allowed: {100 * max_relative_std:g} %. Excite longer or harder (docs/identification.md)"
        )
    estimate_offsets = encoder_offsets is None
    offsets, offsets_std = encoder_offsets, None
    if estimate_offsets:
        offsets = _estimate_offsets(base_rows, base, weight, rhs)
    if offsets != NO_OFFSETS:
        Y, Wb = base_rows(offsets.vector)
        weight = _joint_weights(Wb, rhs)  # re-weighted at the corrected angles
    Wb, rhs = Wb * weight[:, None], rhs * weight
    xb, *_ = np.linalg.lstsq(Wb, rhs, rcond=None)
    if estimate_offsets:  # the offset's column beside the base rows (Gauss-Newton at the optimum)
        step = 1e-4
        plus, minus = (base_rows(offsets.vector + _unit(_Q1, h))[1] for h in (step, -step))
        jacobian = (plus - minus) @ xb * weight / (2.0 * step)
        augmented = np.column_stack([Wb, jacobian])
    else:
        augmented = Wb
    r = Wb @ xb - rhs
    sigma2 = float(r @ r) / (rows - augmented.shape[1])
    covariance = sigma2 * np.linalg.inv(augmented.T @ augmented)
    std = np.sqrt(np.diag(covariance))[: Wb.shape[1]]
    if estimate_offsets:
        offsets_std = _offset_std(base, xb, covariance)

    refinement = None
    if wrist_output_error:  # the holding arm's combination by output error on the wrist's angle
        holding_arm = _holding_arm_index(base)
        _, refinement = refine_jointly(
            lambda qs, vs, accs: base.columns(regressor(qs, vs, accs))[:, 0, :],
            Wb, rhs, xb, holding_arm, t, q - offsets.vector,
        )

    # the physically consistent estimate: the SDP
    prior = nominal_theta(params)
    W = np.concatenate([Y, col_s3[..., None]], axis=2).reshape(rows, -1) * weight[:, None]
    scale = np.linalg.norm(W, axis=0)
    scale[scale == 0.0] = 1.0
    prog = MathematicalProgram()
    z = prog.NewContinuousVariables(W.shape[1], "z")  # theta and s3, scaled: x = z / scale
    x = np.array([zi * (1.0 / si) for zi, si in zip(z, scale, strict=True)], dtype=object)
    prog.Add2NormSquaredCost(W / scale, rhs, z)
    # the prior acts only on what the data cannot see: the null space of the base-parameter map
    _, _, Vk = np.linalg.svd(base.projection)
    null = Vk[base.size :]  # (THETA.size - base.size, THETA.size), orthonormal rows
    prior_scale = np.abs(prior).max()
    reg = prior_weight * float(rhs @ rhs)
    prog.Add2NormSquaredCost(
        np.sqrt(reg) * (null / prior_scale) / scale[: len(prior)],
        np.sqrt(reg) * null @ prior / prior_scale,
        z[: len(prior)],
    )
    for link in LINKS:
        prog.AddPositiveSemidefiniteConstraint(_schur_block(x, link))
        prog.AddLinearConstraint(x[THETA.index(f"m_{link}")] >= min_mass_kg)
    for i in range(THETA.slice("viscous").start, THETA.slice("coulomb").stop):
        prog.AddLinearConstraint(x[i] >= 0.0)
    prog.AddLinearConstraint(x[-1] >= 1e-3)
    if refinement is not None:
        prog.AddLinearEqualityConstraint(base.projection[holding_arm] @ x[: THETA.size] == refinement.value)
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        raise IdentificationError(f"fit: the SDP failed ({result.get_solution_result()})")
    est = result.GetSolution(z) / scale
    theta, s_right = est[:-1], float(est[-1])
    residual = (W @ est - rhs) / weight
    base_values = np.concatenate([base.of(theta), [s_right]])
    robot = robot_from_theta(params, theta, (s_left, s_right), std[: base.size])
    return FitResult(
        theta,
        (s_left, s_right),
        base_values,
        std,
        tuple(names),
        float(np.sqrt(np.mean(residual**2))),
        rows,
        cond,
        robot,
        WRIST_RATE_SOURCES[gyro is not None],
        gyro_bias,
        offsets,
        offsets_std,
        refinement,
    )


def with_motor_terms(motor: MotorParams, viscous_nms, coulomb_nm, torque_scale) -> MotorParams:
    """``motor`` with the (shoulder_left, shoulder_right) pairs of friction and torque scale set."""
    (bl, br), (cl, cr), (sl, sr) = ((float(a), float(b)) for a, b in (viscous_nms, coulomb_nm, torque_scale))
    return replace(
        motor,
        viscous_friction_left_nms=bl,
        viscous_friction_right_nms=br,
        coulomb_friction_left_nm=cl,
        coulomb_friction_right_nm=cr,
        torque_scale_left=sl,
        torque_scale_right=sr,
    )


def robot_from_theta(
    params: RobotParams,
    theta: np.ndarray,
    torque_scale: tuple[float, float],
    base_std: np.ndarray | None = None,
) -> RobotParams:
    """The ``RobotParams`` (COMs at the link midpoints, identical arms) whose base parameters are nearest to
    theta's: the arm and body masses and in-plane inertias by non-negative least squares on the base
    parameters (with ``params``' geometry), each weighted by the inverse of its standard deviation
    ``base_std`` (the fit's; None: of 1 % of its size, relative errors), so that the arm's shared inertia
    follows the swing arm's well-seen combination more than the holding arm's; the motors' friction and
    torque scale from theta. Axial inertias keep their ratio to the in-plane ones (the planar swing never
    sees them)."""
    from scipy.optimize import nnls

    base = base_parameters(params)
    L, Lb = params.arm_length_m, params.body_length_m
    zero, friction = np.zeros(len(INERTIAL)), np.zeros(THETA.size - THETA.slice("inertial").stop)
    arm_m, arm_i = link_theta(1.0, L / 2.0, 0.0), link_theta(0.0, L / 2.0, 1.0)
    body_m, body_i = link_theta(1.0, -Lb / 2.0, 0.0), link_theta(0.0, -Lb / 2.0, 1.0)
    columns = np.column_stack(
        [
            np.concatenate([arm_m, zero, arm_m, friction]),  # nominal_theta is linear in
            np.concatenate([arm_i, zero, arm_i, friction]),  # these four fields
            np.concatenate([zero, body_m, zero, friction]),
            np.concatenate([zero, body_i, zero, friction]),
        ]
    )
    inertial_only = theta.copy()
    inertial_only[THETA.slice("inertial").stop :] = 0.0
    target = base.of(inertial_only)
    A = base.projection @ columns
    size = np.maximum(np.abs(target), np.abs(target).max() * 1e-2)
    std = 1e-2 * size if base_std is None else np.maximum(np.asarray(base_std, float), 1e-6 * size)
    weights = 1.0 / std
    values, _ = nnls(A * weights[:, None], target * weights)
    arm_mass, arm_inplane, body_mass, body_inplane = (float(max(v, 1e-9)) for v in values)
    motor = with_motor_terms(
        params.motor, theta[THETA.slice("viscous")], theta[THETA.slice("coulomb")], torque_scale
    )
    return params.replace(
        arm_mass_kg=arm_mass,
        arm_inertia_inplane_kgm2=arm_inplane,
        body_mass_kg=body_mass,
        body_inertia_inplane_kgm2=body_inplane,
        arm_inertia_axial_kgm2=params.arm_inertia_axial_kgm2 * arm_inplane / params.arm_inertia_inplane_kgm2,
        body_inertia_axial_kgm2=params.body_inertia_axial_kgm2
        * body_inplane
        / params.body_inertia_inplane_kgm2,
        motor=motor,
        name=f"{params.name}_identified",
    )
