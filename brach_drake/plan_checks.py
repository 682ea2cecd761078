"""A loaded plan checked against physics, not only against its hash: :func:`check_plan_physics`.

A plan file can be well formed, hashed and still make no sense (a hand-edited file with a recomputed hash).
Each check below refuses a plan outside what the robot of the plan (``plan.params``, motors included) can do,
with a ``ValueError`` naming the field, the value and the allowed range. The bounds, and why:

* **Bars.** ``spacing_m`` > 0 and both bars within reach of the holding bar (gripper width <= |P| < 2 L,
  :func:`brach_drake.kinematics.swing_configurations`).
* **Duration.** The swing is half an oscillation of a pendulum whose passive quarter period is T_freefall
  (:func:`brach_drake.model.free_fall_time`); the paper plans T = 2 T_freefall. Allowed: T within
  :data:`DURATION_FACTOR_RANGE` (0.25 .. 4) x 2 T_freefall. A swing four times faster needs about 16 times
  the gravitational angular accelerations (a ~ angle / T^2); one four times slower lasts two whole periods of
  the passive swing. The project's plans use 1 (the rule) to 1.06 (the paper's 0.66 s).
* **Knots.** As many knots as ``options.num_steps``, on the uniform grid t_i = i T / N that the planner's
  Euler steps use, with dt <= T_freefall / :data:`MIN_STEPS_PER_FREE_FALL` (10): the passive swing's phase
  advances at most w dt = pi / 20 per step (w = pi / (2 T_freefall)), and explicit Euler's amplitude growth
  sqrt(1 + (w dt)^2) per step stays below 28 % over a 2 T_freefall swing. (The paper's N = 300 has 150
  steps per T_freefall.)
* **Angles.** |q| <= :data:`MAX_ANGLE_RAD` (3 pi) for every joint: a swing starts within one turn
  (q3 = 2 theta0 - 2 pi > -2 pi) and ends within half a turn; the design study's wildest converged plans wind
  a shoulder to 7.65 rad, half a turn more would be a body spun round.
* **Torques.** A plan with ``options.torque_limit_nm`` is made for the motors: |u| <= the smaller of that
  limit and ``params.motor.continuous_torque_nm``. A plan of the paper's unlimited problem:
  |u| <= :func:`gravity_torque_bound_nm`, the gravity torque of the whole robot held out horizontally at its
  full span (m g (2 L + L_b)); the project's unlimited plans use at most 11 % of it.
* **Velocities, by energy.** The robot starts at rest, so its kinetic energy at any knot is at most the
  largest potential-energy drop of its masses (each from its highest to its lowest point) plus the work the
  plan's own torques do (sum of |u| |v| dt): E. Each link's rotational energy alone is below E, so
  |v1| <= sqrt(2 E / J1) (the holding arm about the bar), |v1 + v2| <= sqrt(2 E / I_body) and
  |v1 + v2 + v3| <= sqrt(2 E / I_arm) (absolute angular rates of the body and the swing arm). The project's
  plans stay below 33 % of these. A plan for the motors also keeps |v2|, |v3| <= the motor's
  ``no_load_speed_rad_s`` (where its torque is zero).
* **Gains.** |K| <= :func:`gain_bound` = the torque bound / :data:`FINEST_STATE_ERROR` (1e-4 rad or rad/s, a
  16-bit encoder's resolution 2 pi / 2^16): an error below what a sensor resolves may not ask for more than
  the whole torque. The project's plans reach about 1400.
* **Start and end.** q0, qT and x[0] = [q0, 0] as :func:`~brach_drake.kinematics.swing_configurations`
  computes them for the plan's own bars (to :data:`CONFIGURATION_TOLERANCE_RAD`); the stored hand path is the
  forward kinematics of the states, and the final hand ends within ``params.capture_radius_m`` of the bar.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .kinematics import hand_position, swing_configurations
from .layout import SWING_INPUT, SWING_STATE
from .params import GRAVITY_MPS2, RobotParams

if TYPE_CHECKING:
    from .planning import SwingPlan

__all__ = [
    "check_plan_physics", "gravity_torque_bound_nm", "torque_bound_nm", "gain_bound", "DURATION_FACTOR_RANGE",
    "MIN_STEPS_PER_FREE_FALL", "MAX_ANGLE_RAD", "FINEST_STATE_ERROR", "CONFIGURATION_TOLERANCE_RAD",
]

DURATION_FACTOR_RANGE = (0.25, 4.0)
"""Allowed swing time T as a multiple of the paper's 2 T_freefall (module docstring)."""

MIN_STEPS_PER_FREE_FALL = 10
"""Euler steps per T_freefall at the least: dt <= T_freefall / 10."""

MAX_ANGLE_RAD = 3.0 * math.pi
"""|q| of every joint at every knot (rad)."""

FINEST_STATE_ERROR = 1e-4
"""The smallest state error (rad, rad/s) a gain may answer with the whole torque bound: 2 pi / 2^16."""

CONFIGURATION_TOLERANCE_RAD = 1e-6
"""q0, qT and x[0] against their closed form, used exactly by the planner (1e-6 rad: a hand moves < 1 um)."""

_HAND_PATH_TOLERANCE_M = 1e-9  # the stored hand path is the planner's FK of x: equal to rounding
_RELATIVE_SLACK = 1e-9  # a clamped torque sits on its limit to rounding


def gravity_torque_bound_nm(params: RobotParams) -> float:
    """m g (2 L + L_b): the whole robot's weight at its full span, the torque bound of an unlimited plan."""
    return params.total_mass_kg * GRAVITY_MPS2 * (2.0 * params.arm_length_m + params.body_length_m)


def torque_bound_nm(params: RobotParams, torque_limit_nm: float | None) -> float:
    """|u| allowed in a plan: min(limit, motor's continuous torque) with a limit, else the gravity bound."""
    if torque_limit_nm is None:
        return gravity_torque_bound_nm(params)
    return min(float(torque_limit_nm), params.motor.continuous_torque_nm)


def gain_bound(params: RobotParams, torque_limit_nm: float | None) -> float:
    """|K| allowed (N m/rad, N m s/rad): the torque bound over :data:`FINEST_STATE_ERROR`."""
    return torque_bound_nm(params, torque_limit_nm) / FINEST_STATE_ERROR


def _energy_bound_j(params: RobotParams, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> float:
    """Largest kinetic energy the plan can have: potential drop of every mass + the torques' work."""
    L, Lb = params.arm_length_m, params.body_length_m
    # highest distance of each centre of mass from the bar: holding arm L/2, body L + Lb/2, swing arm 3L/2
    drop = 2.0 * GRAVITY_MPS2 * (
        params.arm_mass_kg * (0.5 * L) + params.body_mass_kg * (L + 0.5 * Lb) + params.arm_mass_kg * (1.5 * L)
    )
    v_act = np.abs(x[:, SWING_STATE.slice("v_actuated")])
    speed = np.maximum(v_act[:-1], v_act[1:])  # u[i] acts on [t_i, t_i+1)
    work = float(np.sum(np.diff(t)[:, None] * np.abs(u) * speed))
    return drop + work


def _first(bad: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(bad)[0])


def check_plan_physics(plan: SwingPlan, free_fall_time: Callable[..., float]) -> None:
    """Raise ValueError naming the field and the allowed range if ``plan`` is outside its robot's physics.

    ``free_fall_time(params, spacing, height, previous_bar)``: T_freefall (s), e.g. a cached
    :func:`brach_drake.model.free_fall_time`; called once the bars are known to be in reach. The arrays are
    assumed shaped and finite (:func:`brach_drake.plan_io.load_plan` checks that).
    """
    params, opts = plan.params, plan.options
    t, x, u, K = plan.t, plan.x, plan.u, plan.K
    q, v = x[:, SWING_STATE.slice("q")], x[:, SWING_STATE.slice("v")]
    names = SWING_STATE.fields

    # the bars: reachable, with a positive spacing
    try:
        q0, qT = swing_configurations(params, plan.spacing_m, plan.height_m, tuple(plan.previous_bar))
    except ValueError as exc:
        raise ValueError(
            f"spacing_m = {plan.spacing_m!r}, height_m = {plan.height_m!r}, previous_bar = "
            f"{tuple(plan.previous_bar)!r}: {exc}"
        ) from None

    # the duration against the free fall, and against the options
    free_fall_time_s = free_fall_time(
        params, float(plan.spacing_m), float(plan.height_m), tuple(float(c) for c in plan.previous_bar)
    )
    T, T_rule = float(t[-1]), 2.0 * free_fall_time_s
    lo, hi = (f * T_rule for f in DURATION_FACTOR_RANGE)
    if not lo <= T <= hi:
        raise ValueError(
            f"duration t[-1] = {T:.6g} s: allowed {lo:.4g} .. {hi:.4g} s ({DURATION_FACTOR_RANGE[0]:g} .. "
            f"{DURATION_FACTOR_RANGE[1]:g} x 2 T_freefall = {T_rule:.4g} s of this robot and bars)"
        )
    if opts.duration_s is not None and not math.isclose(T, opts.duration_s, rel_tol=1e-9):
        raise ValueError(
            f"duration t[-1] = {T!r} s: allowed only options.duration_s = {opts.duration_s!r} s"
        )

    # the knots against the options, on the planner's uniform grid, fine enough for the swing
    N = u.shape[0]
    if N != opts.num_steps:
        raise ValueError(f"knot count: u has {N} steps; allowed exactly options.num_steps = {opts.num_steps}")
    grid = np.linspace(0.0, T, N + 1)
    off = np.abs(t - grid)
    if off.max() > 1e-9 * T:
        i = int(np.argmax(off))
        raise ValueError(f"t[{i}] = {t[i]!r} s: allowed the uniform grid i T / N = {grid[i]!r} s (to 1e-9 T)")
    dt_max = free_fall_time_s / MIN_STEPS_PER_FREE_FALL
    if T / N > dt_max:
        raise ValueError(
            f"time step T / N = {T / N:.4g} s ({N} steps): allowed <= T_freefall / "
            f"{MIN_STEPS_PER_FREE_FALL} = {dt_max:.4g} s, i.e. num_steps >= {math.ceil(T / dt_max)}"
        )

    # angles
    bad = np.abs(q) > MAX_ANGLE_RAD
    if bad.any():
        i, j = _first(bad)
        raise ValueError(
            f"x[{i}, {names[j]}] = {q[i, j]:.6g} rad: allowed |q| <= {MAX_ANGLE_RAD:.4g} rad (3 pi)"
        )

    # torques
    tau = torque_bound_nm(params, opts.torque_limit_nm)
    why = (
        f"the plan's torque_limit_nm = {opts.torque_limit_nm:g} N m and the motor's continuous torque "
        f"{params.motor.continuous_torque_nm:g} N m" if opts.torque_limit_nm is not None
        else "an unlimited plan: the robot's weight at its full span, m g (2 L + L_b)"
    )
    bad = np.abs(u) > tau * (1.0 + _RELATIVE_SLACK)
    if bad.any():
        i, j = _first(bad)
        raise ValueError(
            f"u[{i}, {SWING_INPUT.fields[j]}] = {u[i, j]:.6g} N m: allowed |u| <= {tau:.4g} N m ({why})"
        )

    # gains
    k_max = gain_bound(params, opts.torque_limit_nm)
    bad = np.abs(K) > k_max
    if bad.any():
        i, r, c = _first(bad)
        raise ValueError(
            f"K[{i}, {SWING_INPUT.fields[r]}, {names[c]}] = {K[i, r, c]:.6g}: allowed |K| <= {k_max:.4g} "
            f"N m/rad or N m s/rad (the torque bound {tau:.4g} N m over an error of {FINEST_STATE_ERROR:g})"
        )

    # velocities: by energy for every link, by the motors' no-load speed for a plan made for the motors
    E = _energy_bound_j(params, t, x, u)
    v1, v2, v3 = (SWING_STATE.read(x, f) for f in ("v1", "v2", "v3"))
    rates = (
        ("v1 (holding arm about the bar)", v1,
         params.arm_inertia_inplane_kgm2 + params.arm_mass_kg * (0.5 * params.arm_length_m) ** 2),
        ("v1 + v2 (body's angular rate)", v1 + v2, params.body_inertia_inplane_kgm2),
        ("v1 + v2 + v3 (swing arm's angular rate)", v1 + v2 + v3, params.arm_inertia_inplane_kgm2),
    )
    for label, rate, inertia in rates:
        w_max = math.sqrt(2.0 * E / inertia)
        i = int(np.argmax(np.abs(rate)))
        if abs(rate[i]) > w_max:
            raise ValueError(
                f"x[{i}]: {label} = {rate[i]:.6g} rad/s: allowed <= {w_max:.4g} rad/s (kinetic energy at "
                f"most {E:.4g} J: potential drop + the plan's torque work, from rest)"
            )
    if opts.torque_limit_nm is not None:
        w_nl = params.motor.no_load_speed_rad_s
        va = x[:, SWING_STATE.slice("v_actuated")]
        bad = np.abs(va) > w_nl
        if bad.any():
            i, j = _first(bad)
            name = names[SWING_STATE.slice("v_actuated").start + j]
            raise ValueError(
                f"x[{i}, {name}] = {va[i, j]:.6g} rad/s: allowed |v| <= {w_nl:.4g} rad/s (the motor's "
                "no-load speed)"
            )

    # start and end configurations of the plan's own bars
    tol = CONFIGURATION_TOLERANCE_RAD
    for label, stored, truth in (("q0", plan.q0, q0), ("qT", plan.qT, qT), ("x[0, q]", q[0], q0)):
        gap = float(np.abs(np.asarray(stored) - truth).max())
        if gap > tol:
            raise ValueError(
                f"{label} = {np.round(stored, 6).tolist()} rad is {gap:.4g} rad from q"
                f"{'T' if label == 'qT' else '0'} = {np.round(truth, 6).tolist()} rad of the plan's bars: "
                f"allowed within {tol:g} rad"
            )
    if np.abs(v[0]).max() > tol:
        raise ValueError(f"x[0, v] = {v[0].tolist()} rad/s: a swing starts at rest, allowed |v| <= {tol:g}")
    fk = hand_position(params, q.T).T
    gap = float(np.abs(plan.hand_path - fk).max())
    if gap > _HAND_PATH_TOLERANCE_M:
        raise ValueError(
            f"hand_path is {gap:.4g} m from the forward kinematics of x: allowed {_HAND_PATH_TOLERANCE_M:g} m"
        )
    bar = np.array([plan.spacing_m, plan.height_m])
    miss = float(np.linalg.norm(fk[-1] - bar))
    if miss > params.capture_radius_m:
        raise ValueError(
            f"final hand at ({fk[-1][0]:.4g}, {fk[-1][1]:.4g}) m is {miss:.4g} m from the bar at "
            f"({bar[0]:.4g}, {bar[1]:.4g}) m: allowed <= capture_radius_m = {params.capture_radius_m:g} m"
        )
