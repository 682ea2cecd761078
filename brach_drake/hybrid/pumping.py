"""A physically built first guess of a leap: pump energy into the swing within the motors' torque-speed line.

The GM6020's line ``|u| <= tau_s (1 - |w| / w0)`` (``RobotParams.motor``) caps each shoulder's power at
u w <= tau_s w0 / 4 (6.3 W at w = w0 / 2), so a leap that needs more energy than two motors give over one
forward swing must pump it in over several half-periods before the release, as an acrobot's swing-up does.

The law (:class:`PumpingLaw`), a PD on the shoulders towards targets that move with the swing:

* the body (shoulder q2) is kicked in phase with the holding arm's rate: q2* = A tanh(v1 / s), so the
  shoulder's torque turns with the swing and does positive work on it (rotational pumping, like a gymnast's
  kip); the holding arm q1 is passive;
* the swing arm (shoulder q3) is folded along the body, q3* = the fold angle (q3 = -pi puts the swing hand
  beside the body's end), away from the bars;
* each torque is clipped to the motor's torque-speed line at the joint's present speed (the planner's
  path inequality, so the guess never crosses it), and a shoulder faster than ``brake_fraction`` w0 is
  braked (the line leaves no torque at w0, where the planner's line would have no feasible torque at all).

:func:`pumped_swing` rolls the law out on the pinned swing (RK4, torque held over each step, the planner's
discretization), :func:`release_miss` flies each candidate release state with the shoulders held stiff and
measures how far the target bar stays from the circle the swing hand can reach around the shoulder
(``| |bar - shoulder| - L |``), and :func:`pumping_guess` picks the first release time whose flight passes
within ``miss_tolerance_m`` (else the nearest), re-rolls the swing on the problem's knots for that duration
and returns the decisions of :class:`.shooting.MultiPhaseProblem` (swing torques and duration, flight
torques and duration) as the AL-iLQR's warm start. :func:`energy_audit` is the independent check of any
plan: the motors' work int u . w dt against the change of the mechanical energy (:func:`.flight.energy`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..params import RobotParams
from ..traverse.plant import LADDER_STATE
from . import clearance as _clearance
from .flight import energy, model_vector, rk4_step

_SHOULDER_RATES = LADDER_STATE.slice("shoulder_velocities")
# the layout's indices as integers, constants of the compiled kernels below
_Q_SHOULDER = LADDER_STATE.slice("shoulders").start  # [q_sl, q_sr] at _Q_SHOULDER, _Q_SHOULDER + 1
_W_SHOULDER = _SHOULDER_RATES.start
_HAND_X, _HAND_Z = LADDER_STATE.slice("hand_left").start, LADDER_STATE.slice("hand_left").start + 1
_Q1 = LADDER_STATE.index("q1_left")
_V1 = LADDER_STATE.index("v1_left")
_FINE_STEP_S = 2e-3
"""Step (s) of the search rollouts (the chosen swing is then re-rolled on the problem's own knots)."""


@dataclass(frozen=True)
class PumpingLaw:
    """The pumping feedback law (module docstring), SI units.

    Attributes:
        body_amplitude_rad: A, the body's kick q2* = A tanh(v1 / s) (rad); its sign sets the pumping sense.
        swing_amplitude_rad: B, the swing arm's kick about its fold, q3* = fold + B tanh(v1 / s) (rad).
        rate_scale_rad_s: s, the holding arm's rate at which the kick saturates (rad/s).
        fold_angle_rad: q3*, the swing arm's angle to the body while pumping (rad).
        stiffness_nm_per_rad, damping_nms: the shoulders' PD gains.
        brake_fraction: a shoulder faster than this fraction of the no-load speed is braked (0-1).
    """

    body_amplitude_rad: float = 1.0
    swing_amplitude_rad: float = 0.0
    rate_scale_rad_s: float = 0.5
    fold_angle_rad: float = -np.pi
    stiffness_nm_per_rad: float = 6.0
    damping_nms: float = 0.3
    brake_fraction: float = 0.8

    def __post_init__(self) -> None:
        for name, lo, hi in (("body_amplitude_rad", -np.pi, np.pi), ("swing_amplitude_rad", -np.pi, np.pi),
                             ("rate_scale_rad_s", 1e-3, 100.0),
                             ("fold_angle_rad", -3 * np.pi, 3 * np.pi), ("stiffness_nm_per_rad", 0.0, 1e3),
                             ("damping_nms", 0.0, 1e2), ("brake_fraction", 0.05, 1.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"PumpingLaw.{name} = {value!r}: must be in [{lo:g}, {hi:g}]")

    def vector(self) -> np.ndarray:
        return np.array([self.body_amplitude_rad, self.rate_scale_rad_s, self.fold_angle_rad,
                         self.stiffness_nm_per_rad, self.damping_nms, self.brake_fraction,
                         self.swing_amplitude_rad])


@njit(cache=True)
def _line_limit(w, line):
    """The torque-speed line's |u| bound at speed w: min(continuous, stall (1 - |w| / w0)), >= 0; ``line`` =
    (stall, w0, continuous) (``MotorParams``)."""
    return max(0.0, min(line[2], line[0] * (1.0 - abs(w) / line[1])))


@njit(cache=True)
def _law_torque(x, law, line, targets, u):
    """The law's torques at x into u (2): PD to ``targets`` (2), clipped to the line, braking above
    ``law[5]`` w0."""
    for a in range(2):
        w = x[_W_SHOULDER + a]
        lim = _line_limit(w, line)
        ua = law[3] * (targets[a] - x[_Q_SHOULDER + a]) - law[4] * w
        if abs(w) > law[5] * line[1]:
            ua = -lim if w > 0 else lim
        u[a] = min(max(ua, -lim), lim)


@njit(cache=True)
def _pump(prm, x0, law, line, h, N, xs, us):
    """The pinned swing under the pumping law (states (N+1, 10), torques (N, 2), in place)."""
    xs[0] = x0
    targets = np.empty(2)
    u = np.empty(2)
    for i in range(N):
        x = xs[i]
        kick = np.tanh(x[_V1] / law[1])
        targets[0] = law[0] * kick
        targets[1] = law[2] + law[6] * kick
        _law_torque(x, law, line, targets, u)
        us[i] = u
        xs[i + 1] = rk4_step(prm, x, u, u, h, True)


@njit(cache=True)
def _fly_held(prm, x0, law, line, h, N, xs, us):
    """The flight from x0 with the shoulders held at their release angles (the same PD and line)."""
    xs[0] = x0
    targets = x0[_Q_SHOULDER:_Q_SHOULDER + 2].copy()
    u = np.empty(2)
    for i in range(N):
        _law_torque(xs[i], law, line, targets, u)
        us[i] = u
        xs[i + 1] = rk4_step(prm, xs[i], u, u, h, False)


@njit(cache=True)
def _reach_miss(prm, xs, bar):
    """Per state, | |bar - shoulder| - L |: how far the bar is from the circle the swing hand reaches."""
    L = prm[0]
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        sx = xs[i, _HAND_X] + L * np.sin(xs[i, _Q1])
        sz = xs[i, _HAND_Z] - L * np.cos(xs[i, _Q1])
        out[i] = abs(np.hypot(bar[0] - sx, bar[1] - sz) - L)
    return out


@njit(cache=True)
def _search_releases(prm, releases, bar, law, line, lo, hi, N):
    """:func:`release_miss` of every release state (rows of ``releases``): misses (m) and flight times (s)."""
    h = hi / N
    xs, us = np.empty((N + 1, 10)), np.empty((N, 2))
    misses, flights = np.full(releases.shape[0], np.inf), np.zeros(releases.shape[0])
    for r in range(releases.shape[0]):
        _fly_held(prm, releases[r], law, line, h, N, xs, us)
        miss = _reach_miss(prm, xs, bar)
        for i in range(N + 1):
            if h * i >= lo and miss[i] < misses[r]:
                misses[r], flights[r] = miss[i], h * i
    return misses, flights


def _line(params: RobotParams) -> np.ndarray:
    m = params.motor
    return np.array([m.stall_torque_nm, m.no_load_speed_rad_s, m.continuous_torque_nm])


def pumped_swing(params: RobotParams, x0, law: PumpingLaw, duration_s: float, num_steps: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The pinned swing from ``x0`` (free state, :mod:`.flight`) under ``law`` for ``duration_s`` in
    ``num_steps`` RK4 steps: states (N+1, 10) and the torques held over each step (N, 2)."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s = {duration_s!r}: must be a finite time > 0 (s)")
    if num_steps < 1:
        raise ValueError(f"num_steps = {num_steps!r}: must be >= 1")
    xs, us = np.empty((num_steps + 1, 10)), np.empty((num_steps, 2))
    _pump(model_vector(params), np.asarray(x0, float), law.vector(), _line(params), duration_s / num_steps,
          int(num_steps), xs, us)
    return xs, us


def release_miss(params: RobotParams, x_release, bar, law: PumpingLaw, flight_time_bounds_s, num_steps: int
                 ) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The flight from ``x_release`` with the shoulders held stiff (``law``'s PD, the line) over the longest
    flight time, sampled in ``num_steps`` steps: (smallest | |bar - shoulder| - L | (m) within
    ``flight_time_bounds_s``, the flight time at it (s), the flight's states, its torques)."""
    prm, x_release = model_vector(params), np.asarray(x_release, float)
    lo, hi = flight_time_bounds_s
    misses, flights = _search_releases(prm, x_release[None, :], np.asarray(bar, float), law.vector(),
                                       _line(params), float(lo), float(hi), int(num_steps))
    xs, us = np.empty((num_steps + 1, 10)), np.empty((num_steps, 2))
    _fly_held(prm, x_release, law.vector(), _line(params), hi / num_steps, int(num_steps), xs, us)
    return float(misses[0]), float(flights[0]), xs, us


@dataclass(frozen=True)
class PumpingGuess:
    """A leap's first guess: the swing's duration (s), the flight's (s), the proxy miss at the release
    (m, :func:`release_miss`), the mechanical energy pumped in by the release (J), and ``decisions`` (the
    :class:`.shooting.MultiPhaseProblem` decision vector: swing torques, swing duration, flight torques,
    flight duration)."""

    swing_time_s: float
    flight_time_s: float
    miss_m: float
    pumped_energy_j: float
    decisions: np.ndarray


def pumping_guess(problem, law: PumpingLaw | None = None, miss_tolerance_m: float = 0.01,
                  earliest_release_s: float | None = None) -> PumpingGuess:
    """The warm start of a two-phase leap ``problem`` (:class:`.shooting.MultiPhaseProblem`: a pinned swing
    ending in a release, then a flight to its ``catch_bar``) from the pumping ``law`` (module docstring).
    Release times are searched from ``earliest_release_s`` (default the swing's lower duration bound) to its
    upper bound, while the pumped swing keeps every checked link at least the problem's bar clearance from
    every bar; the first whose held flight passes within ``miss_tolerance_m`` is taken, else the nearest."""
    law = law or PumpingLaw()
    swing, fly = problem.phases
    if not (swing.pinned and swing.event == "release" and not fly.pinned and fly.catch_bar is not None):
        raise ValueError("pumping_guess: need a leap's phases (a pinned swing ending in a release, then a "
                         "flight to a catch bar)")
    params = problem.params
    lo, hi = swing.duration_bounds_s
    start = lo if earliest_release_s is None else float(np.clip(earliest_release_s, lo, hi))
    n_fine = int(np.ceil(hi / _FINE_STEP_S))
    xs, _ = pumped_swing(params, problem.x0, law, n_fine * _FINE_STEP_S, n_fine)
    t = _FINE_STEP_S * np.arange(n_fine + 1)
    usable = np.all(np.isfinite(xs), axis=1)
    if problem.bars is not None and len(problem.phase_bars[0].pairs):
        gaps = _clearance.trajectory_gaps(_clearance.geometry_vector(params), np.ascontiguousarray(xs),
                                          problem.bars, problem.phase_bars[0].pairs)[0].min(axis=1)
        usable &= gaps >= problem.bar_clearance_m
    usable = np.cumprod(usable).astype(bool)  # a swing is usable up to its first violation
    candidates = np.flatnonzero(usable & (t >= start) & (t <= hi))
    if not len(candidates):
        raise ValueError(f"pumping_guess: the pumped swing leaves no release time in [{start:g}, {hi:g}] s "
                         f"that keeps the bar clearance; try another PumpingLaw")
    candidates = candidates[::5]  # every 10 ms
    misses, flights = _search_releases(model_vector(params), xs[candidates], np.asarray(fly.catch_bar, float),
                                       law.vector(), _line(params), *fly.duration_bounds_s, 100)
    within = np.flatnonzero(misses <= miss_tolerance_m)
    k = int(within[0]) if len(within) else int(np.argmin(misses))
    miss, t_swing, t_fly = misses[k], t[candidates[k]], flights[k]
    swing_x, swing_u = pumped_swing(params, problem.x0, law, t_swing, swing.num_steps)
    _, _, fly_x, fly_u = release_miss(params, swing_x[-1], fly.catch_bar, law, (t_fly, t_fly), fly.num_steps)
    z = problem.join([swing_u, fly_u], [t_swing, t_fly])
    return PumpingGuess(float(t_swing), float(t_fly), float(miss),
                        energy(params, swing_x[-1]) - energy(params, problem.x0), z)


def energy_audit(params: RobotParams, phases) -> tuple[float, float]:
    """(the motors' work int u . w dt (J, signed; trapezoid in w over each step, the torque held), the change
    of mechanical energy (J) from the first state to the last) over planned ``phases`` (each with ``t``,
    ``x``, ``u``, :class:`.shooting.PlannedPhase`). Equal to the integration error when the plan's
    dynamics are the robot's and its resets lose no energy (a release)."""
    work = 0.0
    for p in phases:
        w = p.x[:, _SHOULDER_RATES]
        power_ends = np.sum(p.u[:-1] * (w[:-1] + w[1:]) / 2, axis=1)
        work += float(np.sum(power_ends * np.diff(p.t)))
    return work, energy(params, phases[-1].x[-1]) - energy(params, phases[0].x[0])


__all__ = ["PumpingLaw", "PumpingGuess", "pumped_swing", "release_miss", "pumping_guess", "energy_audit"]
