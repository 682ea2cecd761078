"""Time-varying LQR tracking of a planned swing: u = u*(t) + K(t) (x_hat - x*(t)), saturated.

The tracking law lives in :class:`GainSchedule` (knots t (M+1,), states x (M+1, 6), torques u (M, 2) held on
[t_i, t_i+1), gains K (M, 2, 6)); the same law runs the MPC's latest re-plan between re-plans.
Between knots x*(t) is interpolated linearly (exact for the explicit Euler plan's angles); before the
first knot the first interval's law is used, after the last knot the last torque and gains act on the
error to the final state.

Two sources of K:

* ``"ilqr"``: the plan's own iLQR gains (the backward pass of the paper's cost, eq. 2, at the optimum).
* ``"lqr"``: Drake's ``FiniteHorizonLinearQuadraticRegulator`` on the continuous swing model linearized
  along the plan, with tracking weights Q, R, Qf (:class:`TrackingWeights`):
  u = u0(t) - K(t) (x - x0(t)) - k0(t).

The paper's weights are a poor tracking cost: Q is zero on the angles and 0.02 on the rates, R = 0.3,
so the iLQR gains are close to zero for most of the swing and grow only near the end, where
Qf = 6400 acts (see ``docs/control.md`` for the measured comparison).

For the time-adaptive catch the tracker also predicts where its own law takes the hand: once the plan's
approach is less than ``prediction_horizon_s`` ahead, every ``prediction_period_s`` it rolls the law out on
its nominal model from x_hat and outputs the nearest approach to the bar (time and distance;
:func:`~brach_drake.control.catch.law_approach`). A pushed swing arrives early or late: closing at the
plan's arrival time would close on the wrong instant.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import os
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.controllers import (
    FiniteHorizonLinearQuadraticRegulator,
    FiniteHorizonLinearQuadraticRegulatorOptions,
)
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from ..layout import SWING_STATE
from ..model import SwingModel
from ..params import GM6020, RobotParams, check_positive
from ..planning import SwingPlan
from ..symbolic_dynamics import cache_directory
from .catch import declare_approach_ports, law_approach, set_approach
from .controller import SwingController

__all__ = [
    "GainSchedule",
    "TrackingWeights",
    "DEFAULT_TRACKING_WEIGHTS",
    "lqr_gain_schedule",
    "solve_lqr_gain_schedule",
    "TvlqrTracker",
    "GAIN_SOURCES",
    "check_rate",
    "check_limit",
]

GAIN_SOURCES = ("ilqr", "lqr")


def check_rate(owner: str, name: str, value) -> float:
    """A finite rate > 0 (Hz), else ValueError naming ``owner.name``."""
    return check_positive(owner, name, value, "Hz")


def check_limit(owner: str, value) -> float:
    """A finite torque limit > 0 (N m), else ValueError."""
    return check_positive(owner, "torque_limit_nm", value, "N m")


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """A trajectory with its feedback gains on a knot grid (SI units; see the module docstring).

    Any object with ``t, x, u, K`` of these shapes (a SwingPlan, a replan.ReplanResult) converts with
    ``GainSchedule.of()``.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    K: np.ndarray

    def __post_init__(self) -> None:
        t, x, u, K = (np.asarray(a, float) for a in (self.t, self.x, self.u, self.K))
        M = u.shape[0] if u.ndim == 2 else -1
        if not (
            M >= 1
            and t.shape == (M + 1,)
            and x.shape == (M + 1, 6)
            and u.shape == (M, 2)
            and K.shape == (M, 2, 6)
        ):
            raise ValueError(
                f"GainSchedule: need t (M+1,), x (M+1, 6), u (M, 2), K (M, 2, 6) with M >= 1; got "
                f"{t.shape}, {x.shape}, {u.shape}, {K.shape}"
            )
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
            raise ValueError("GainSchedule: x, u and K must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("GainSchedule: knot times t must increase")
        for name, a in (("t", t), ("x", x), ("u", u), ("K", K)):
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_t_list", t.tolist())

    @classmethod
    def of(cls, trajectory) -> GainSchedule:
        if isinstance(trajectory, GainSchedule):
            return trajectory
        return cls(trajectory.t, trajectory.x, trajectory.u, trajectory.K)

    @property
    def end_time_s(self) -> float:
        return float(self.t[-1])

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x*(t), u*(t), K(t)) by the rules of the module docstring."""
        M = self.u.shape[0]
        i = bisect_right(self._t_list, t) - 1  # np.searchsorted(self.t, t, "right") - 1, without its dispatch
        if i >= M:
            return self.x[-1], self.u[-1], self.K[-1]
        i = max(i, 0)
        s = min(max((t - self.t[i]) / (self.t[i + 1] - self.t[i]), 0.0), 1.0)
        return (1.0 - s) * self.x[i] + s * self.x[i + 1], self.u[i], self.K[i]

    def torque(self, t: float, x_hat, limit_nm: float) -> np.ndarray:
        """u = u*(t) + K(t) (x_hat - x*(t)), clipped to +-limit_nm."""
        x_ref, u_ref, K = self.reference(t)
        # min(max(.)) is np.clip's arithmetic without its dispatch overhead (this runs at 1 kHz)
        return np.minimum(np.maximum(u_ref + K @ (np.asarray(x_hat, float) - x_ref), -limit_nm), limit_nm)

    def hand_distance_at_end(self, model: SwingModel, bar) -> float:
        """Distance (m) of the planned swing hand from ``bar`` at the last knot."""
        q_end = SWING_STATE.read(self.x[-1], "q")
        return float(np.linalg.norm(model.hand_position(q_end) - np.asarray(bar, float)))


def _psd(name: str, value, size: int, definite: bool) -> np.ndarray:
    a = np.asarray(value, float)
    if a.ndim == 1 and a.shape == (size,):
        a = np.diag(a)
    if (
        a.shape != (size, size)
        or not np.all(np.isfinite(a))
        or np.abs(a - a.T).max() > 1e-9 * max(1.0, np.abs(a).max())
    ):
        raise ValueError(
            f"TrackingWeights.{name}: must be a finite symmetric {size}x{size} matrix or a {size}-vector "
            f"diagonal, got shape {a.shape}"
        )
    eig = float(np.linalg.eigvalsh(a).min())
    if (definite and eig <= 0) or eig < 0:
        raise ValueError(
            f"TrackingWeights.{name}: must be positive {'definite' if definite else 'semidefinite'} "
            f"(smallest eigenvalue {eig:.3g})"
        )
    return a


@dataclass(frozen=True, eq=False)
class TrackingWeights:
    """Tracking weights of the LQR gain source: diagonals (or full matrices) of Q (6), R (2), Qf (6).

    Defaults (chosen on the robustness campaign's pushes, ``docs/control.md``): 1 mm / 1 mrad-scale
    stiffness on the angles, moderate on the rates, torque cost so that a 0.1 rad error asks ~1 N m.
    """

    Q: np.ndarray = field(default_factory=lambda: np.array([400.0, 400.0, 400.0, 4.0, 4.0, 4.0]))
    R: np.ndarray = field(default_factory=lambda: np.array([1.0, 1.0]))
    Qf: np.ndarray = field(default_factory=lambda: np.array([4000.0, 4000.0, 4000.0, 40.0, 40.0, 40.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _psd("Q", self.Q, 6, False))
        object.__setattr__(self, "R", _psd("R", self.R, 2, True))
        object.__setattr__(self, "Qf", _psd("Qf", self.Qf, 6, False))


DEFAULT_TRACKING_WEIGHTS = TrackingWeights()


_LQR_CACHE_SOURCES = ("control/tvlqr.py", "model.py", "sdf.py", "params.py")
"""The package's sources a cached LQR gain schedule depends on (with Drake's version): part of its key."""


def _lqr_cache_key(plan: SwingPlan, weights: TrackingWeights, params: RobotParams) -> str:
    """The hash of everything :func:`solve_lqr_gain_schedule` reads: the plan's knots, the weights, the
    robot, Drake's version and the sources that build the plant (:data:`_LQR_CACHE_SOURCES`)."""
    h = hashlib.sha256()
    for a in (plan.t, plan.x, plan.u, weights.Q, weights.R, weights.Qf):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(json.dumps(params.to_dict(), sort_keys=True).encode())
    h.update(importlib.metadata.version("drake").encode())
    root = Path(__file__).resolve().parent.parent
    for name in _LQR_CACHE_SOURCES:
        h.update((root / name).read_bytes())
    return h.hexdigest()[:24]


@lru_cache(maxsize=16)
def lqr_gain_schedule(
    plan: SwingPlan, weights: TrackingWeights, params: RobotParams | None = None
) -> GainSchedule:
    """:func:`solve_lqr_gain_schedule`, remembered: in the process per (plan, weights, params) object, and
    on disk (in :func:`~brach_drake.symbolic_dynamics.cache_directory`, as the compiled models are) under
    the hash of everything the solve reads (``_lqr_cache_key``), so that each campaign worker does not
    repeat the seconds of Riccati solve. The arrays are stored exactly: a cached schedule equals a solved
    one to the bit."""
    params = params or plan.params
    path = cache_directory() / f"lqr_gains_{_lqr_cache_key(plan, weights, params)}.npz"
    try:
        with np.load(path) as stored:
            return GainSchedule(plan.t, plan.x, stored["u"], stored["K"])
    except (OSError, ValueError, KeyError):
        pass  # not cached (or damaged): solve
    schedule = solve_lqr_gain_schedule(plan, weights, params)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    try:
        np.savez(tmp, u=schedule.u, K=schedule.K)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
    return schedule


def solve_lqr_gain_schedule(
    plan: SwingPlan, weights: TrackingWeights, params: RobotParams | None = None
) -> GainSchedule:
    """Gains of Drake's FiniteHorizonLinearQuadraticRegulator along ``plan`` on the continuous swing model of
    ``params`` (default the plan's), sampled at the plan's knots (seconds of AutoDiff linearizations of the
    plant: use :func:`lqr_gain_schedule`, which remembers them)."""
    model = SwingModel(params or plan.params)
    plant = model.plant
    context = plant.CreateDefaultContext()
    options = FiniteHorizonLinearQuadraticRegulatorOptions()
    options.Qf = weights.Qf
    # The plan's knots: linear states (as the tracking law interpolates them), held torques.
    options.x0 = PiecewisePolynomial.FirstOrderHold(plan.t, plan.x.T)
    options.u0 = PiecewisePolynomial.ZeroOrderHold(plan.t, np.vstack([plan.u, plan.u[-1:]]).T)
    options.input_port_index = plant.get_actuation_input_port().get_index()
    # Error-controlled RK3 at 1e-3 (Drake's default 1e-4 is ~3x slower; the gains differ by < 1e-4 relative).
    options.simulator_config = SimulatorConfig(
        integration_scheme="runge_kutta3", max_step_size=0.01, accuracy=1e-3, use_error_control=True
    )
    result = FiniteHorizonLinearQuadraticRegulator(
        plant, context, float(plan.t[0]), float(plan.t[-1]), weights.Q, weights.R, options
    )
    tm = 0.5 * (plan.t[:-1] + plan.t[1:])  # mid-interval samples of the Riccati solution
    K = np.array([-np.asarray(result.K.value(ti)) for ti in tm])
    k0 = np.array([np.asarray(result.k0.value(ti)).ravel() for ti in tm])
    return GainSchedule(plan.t, plan.x, plan.u - k0, K)


class TvlqrTracker(LeafSystem):
    """Tracks the plan of the active swing with time-varying gains at ``rate_hz`` (default 1 kHz).

    Input ports: ``x_hat`` (6): the state estimate [q1 q2 q3 v1 v2 v3]; ``swing_clock`` (2): [swing_index,
    time since that swing started (s)], swing_index -1: no swing active (zero torque).
    Output ports: ``u`` (2): the saturated shoulder torques (N m), held between samples;
    ``predicted_catch_time_s``, ``predicted_catch_gap_m`` (1 each): the swing time (s) and distance (m) of
    the hand's nearest approach to the bar under this law (the plan's own until it is near).
    Discrete state: the held torque (2; the ``u`` port is a copy of it, made in C++); the predicted approach
    (time, distance: one group each, the same for their ports). The first sample is at t = 0.

    Args:
        plans: one SwingPlan per swing index.
        gains: ``"ilqr"`` (the plans' own K) or ``"lqr"`` (Drake's finite-horizon LQR with ``weights``).
        weights: TrackingWeights of the LQR source (ignored for ``"ilqr"``).
        params: the controller's nominal model for the LQR's linearization and the prediction (default
            each plan's).
        torque_limit_nm, rate_hz: saturation and sample rate.
        prediction_period_s, prediction_horizon_s: how often and how far ahead the approach is predicted
            (s; semi-implicit Euler steps of 2 ms).

    Input ports:
        ``x_hat``: the state estimate [q1 q2 q3 v1 v2 v3]
        ``swing_clock``: [swing_index, time since that swing started (s)]; index -1: no swing, zero torque

    Output ports:
        ``u``: the saturated shoulder torques (N m), held between samples
        ``predicted_catch_time_s``: swing time of the hand's nearest approach to the bar under this law (s)
        ``predicted_catch_gap_m``: the distance there (m)
    """

    def __init__(
        self,
        plans: Sequence[SwingPlan],
        *,
        gains: str = "lqr",
        weights: TrackingWeights | None = None,
        params: RobotParams | None = None,
        torque_limit_nm: float = GM6020.continuous_torque_nm,
        rate_hz: float = 1000.0,
        prediction_period_s: float = 0.005,
        prediction_horizon_s: float = 0.25,
    ):
        super().__init__()
        plans = check_plans("TvlqrTracker", plans)
        check_positive("TvlqrTracker", "prediction_period_s", prediction_period_s, "s")
        check_positive("TvlqrTracker", "prediction_horizon_s", prediction_horizon_s, "s")
        if gains not in GAIN_SOURCES:
            raise ValueError(f"TvlqrTracker: gains = {gains!r}; allowed {GAIN_SOURCES}")
        if weights is not None and not isinstance(weights, TrackingWeights):
            raise ValueError(f"TvlqrTracker: weights must be a TrackingWeights, got {type(weights).__name__}")
        if params is not None and not isinstance(params, RobotParams):
            raise ValueError(f"TvlqrTracker: params must be RobotParams or None, got {type(params).__name__}")
        self.rate_hz = check_rate("TvlqrTracker", "rate_hz", rate_hz)
        self.torque_limit_nm = check_limit("TvlqrTracker", torque_limit_nm)
        self.gains = gains
        weights = weights or DEFAULT_TRACKING_WEIGHTS
        self.schedules = tuple(
            GainSchedule.of(p) if gains == "ilqr" else lqr_gain_schedule(p, weights, params) for p in plans
        )
        self.plans = plans
        self.prediction_horizon_s = float(prediction_horizon_s)
        self._params = tuple(params or p.params for p in plans)
        self._plan_approach = tuple(plan_approach(p) for p in plans)
        self._x_hat = self.DeclareVectorInputPort("x_hat", 6)
        self._clock = self.DeclareVectorInputPort("swing_clock", 2)
        self._u = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / self.rate_hz, 0.0, self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(prediction_period_s, 0.0, self._update_approach)
        self.DeclareStateOutputPort("u", self._u)  # the held torque, copied in C++
        self._approach = declare_approach_ports(self, self._plan_approach[0])

    def _update(self, context, discrete_state) -> None:
        index, t = swing_clock(self._clock.Eval(context), len(self.schedules), "TvlqrTracker")
        u = (
            np.zeros(2)
            if index < 0
            else self.schedules[index].torque(t, self._x_hat.Eval(context), self.torque_limit_nm)
        )
        discrete_state.get_mutable_vector(self._u).SetFromVector(u)

    def _update_approach(self, context, discrete_state) -> None:
        index, t = swing_clock(self._clock.Eval(context), len(self.schedules), "TvlqrTracker")
        if index < 0:
            return
        plan = self.plans[index]
        approach = law_approach(
            self._params[index],
            plan.target_bar,
            self.schedules[index],
            self._x_hat.Eval(context),
            t,
            self.torque_limit_nm,
            self._plan_approach[index],
            self.prediction_horizon_s,
        )
        set_approach(discrete_state, self._approach, approach)


def plan_approach(plan: SwingPlan) -> tuple[float, float]:
    """(time s, distance m) of the planned swing hand's nearest approach to the bar (on the knots)."""
    d = np.linalg.norm(plan.hand_path - plan.target_bar, axis=1)
    k = int(np.argmin(d))
    return float(plan.t[k]), float(d[k])


def check_plans(owner: str, plans) -> tuple[SwingPlan, ...]:
    """The plans as a non-empty tuple of SwingPlan, else ValueError."""
    if isinstance(plans, SwingPlan):
        plans = (plans,)
    plans = tuple(plans) if isinstance(plans, Sequence) else None
    if not plans or not all(isinstance(p, SwingPlan) for p in plans):
        raise ValueError(f"{owner}: plans must be a non-empty sequence of SwingPlan (one per swing index)")
    return plans


def swing_clock(clock, num_swings: int, owner: str) -> tuple[int, float]:
    """(swing_index, t_s) from a ``swing_clock`` input; index -1 means no swing is active."""
    index = int(round(float(clock[0])))
    if not -1 <= index < num_swings:
        raise RuntimeError(
            f"{owner}: swing_clock index {clock[0]!r} is outside [-1, {num_swings}) (plans for "
            f"{num_swings} swing(s))"
        )
    return index, float(clock[1])


def add_tvlqr_controller(builder, plans, x_hat, swing_clock, model, options, name_prefix: str = ""):
    """Factory of ``brach_drake.control.wiring`` for ``tvlqr``: a TvlqrTracker (the options' gain source and
    weights) on ``model``'s robot, saturated at the options' motor limit; returns the wiring's
    SwingController."""
    limit = options.torque_limit_nm
    tracker = builder.AddNamedSystem(
        f"{name_prefix}tvlqr",
        TvlqrTracker(
            plans,
            gains=options.tvlqr_gains,
            weights=options.tvlqr_weights,
            params=model.params,
            torque_limit_nm=limit if math.isfinite(limit) else 1e3,
        ),
    )
    builder.Connect(x_hat, tracker.GetInputPort("x_hat"))
    builder.Connect(swing_clock, tracker.GetInputPort("swing_clock"))
    return SwingController(
        "tvlqr",
        {"tvlqr": tracker},
        tracker.GetOutputPort("u"),
        tracker.torque_limit_nm,
        tracker.GetOutputPort("predicted_catch_time_s"),
        tracker.GetOutputPort("predicted_catch_gap_m"),
    )
