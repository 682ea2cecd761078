"""Time-adaptive catch and retry of one swing (single-swing model).

:class:`CatchTimer` (the robot's logic; sees only x_hat and its own commands) predicts the swing hand's path
a short way ahead, from x_hat with the nominal model under the torque being applied, and finds the time
tau* and distance d* of its nearest approach to the bar. When tau* - t reaches the gripper's closing time
(0.1 s), the close command is issued, so that closing ends at the nearest approach; if d* already exceeds
``close_margin`` capture radii the swing is reported **missed** at once and the gripper stays open.
Decisions are taken only in the second half of an attempt (t past the midpoint between the attempt's start
and the controller's predicted catch time), so the early, far-off turns of a pushed swing are not
mistaken for approaches.

:class:`SwingGripper` is the physical gripper (it sees the plant's true state): closing takes
``closing_time_s``; when it ends, the jaws have the bar if the gripper centre is within the capture radius
of the bar's axis (CLOSED), otherwise they closed on nothing (MISSED) and reopen when the command drops.

After a miss (predicted, or reported by the gripper) the timer starts the next attempt, at most
``max_attempts`` in all, by raising its ``attempt`` output; the MPC re-plans from the moving state to a new
catch time (:class:`~brach_drake.control.mpc.SwingMpc`). Throughout, ``hold_command`` keeps the holding
gripper closed: the holding hand is released only after a catch (by the traverse's sequencer), never
during a swing or a retry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..gripper_mode import GripperMode
from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..params import RobotParams, check_positive
from ..symbolic_dynamics import compiled_swing_dynamics

__all__ = [
    "CatchParams",
    "CatchPhase",
    "GripperMode",
    "CatchTimer",
    "SwingGripper",
    "declare_approach_ports",
    "set_approach",
    "law_approach",
    "predict_approach",
]

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")


class CatchPhase(IntEnum):
    WAITING = 0  # gripper open, approach not yet due
    CLOSING = 1  # close command issued
    CAUGHT = 2
    FAILED = 3  # last attempt missed


@dataclass(frozen=True)
class CatchParams:
    """Timing of the catch.

    Attributes:
        closing_time_s: the gripper servo's closing time (paper: 0.1 s).
        max_attempts: attempts in all (1 + retries; the issue's at most 2 further attempts: 3).
        close_margin: close only if the predicted nearest approach is within this many capture radii.
        prediction_horizon_s: how far ahead the path is predicted (>= closing_time_s).
        rate_hz: the logic's sample rate.
    """

    closing_time_s: float = 0.1
    max_attempts: int = 3
    close_margin: float = 1.5
    prediction_horizon_s: float = 0.16
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("closing_time_s", "close_margin", "prediction_horizon_s", "rate_hz"):
            check_positive("CatchParams", name, getattr(self, name))
        if self.prediction_horizon_s < self.closing_time_s:
            raise ValueError(
                f"CatchParams: prediction_horizon_s = {self.prediction_horizon_s!r} must be >= "
                f"closing_time_s = {self.closing_time_s!r}"
            )
        m = self.max_attempts
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 1 <= m <= 10:
            raise ValueError(f"CatchParams: max_attempts = {m!r} must be an integer in [1, 10]")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def predict_approach(
    params: RobotParams, bar, x, u, horizon_s: float, step_s: float = 1e-3
) -> tuple[float, float, bool]:
    """(tau, d, interior): time after now (s) and distance (m) of the swing hand's nearest approach to
    ``bar`` over ``horizon_s``, predicted with the model of ``params`` from ``x`` (semi-implicit Euler of
    ``step_s``) under the torque ``u``: a held torque (2,), or a law ``u(tau, x) -> (2,)`` of the time
    after now and the predicted state (a tracker's feedback); ``interior`` is False when the distance
    still falls at the horizon."""
    acc = compiled_swing_dynamics(params).accelerations
    bar = np.asarray(bar, float)
    x = np.array(x, float)
    law = u if callable(u) else (lambda _tau, _x, held=[float(c) for c in u]: held)
    d = [float(np.linalg.norm(hand_position(params, x[_Q]) - bar))]
    steps = int(round(horizon_s / step_s))
    for k in range(steps):
        torque = [float(c) for c in law(k * step_s, x)]
        a = acc(x[_Q].tolist(), x[_V].tolist(), torque)
        x[_V] += step_s * np.asarray(a)
        x[_Q] += step_s * x[_V]
        d.append(float(np.linalg.norm(hand_position(params, x[_Q]) - bar)))
    return _nearest(np.asarray(d), steps, step_s)


def _nearest(d: np.ndarray, steps: int, step_s: float) -> tuple[float, float, bool]:
    """(tau, d, interior) of the smallest of the distances ``d`` (steps + 1, ``step_s`` apart)."""
    k = int(np.argmin(d))
    if 0 < k < steps:  # refine the minimum by a parabola through three samples
        den = d[k - 1] - 2 * d[k] + d[k + 1]
        shift = 0.5 * (d[k - 1] - d[k + 1]) / den if den > 0 else 0.0
        return (k + shift) * step_s, float(d[k] - 0.25 * (d[k - 1] - d[k + 1]) * shift), True
    return k * step_s, float(d[k]), k < steps


def law_approach(
    params: RobotParams,
    bar,
    schedule,
    x_hat,
    t_s: float,
    limit_nm: float,
    planned: tuple[float, float],
    horizon_s: float,
) -> tuple[float, float]:
    """(swing time s, distance m) of the approach a tracking controller reports to the catch logic.

    ``planned`` (the nearest approach along the controller's plan) while it lies more than ``horizon_s``
    ahead of ``t_s``; from then on the nearest approach predicted under the controller's own law
    u = ``schedule.torque(t, x, limit_nm)`` (a :class:`~brach_drake.control.tvlqr.GainSchedule`) from
    ``x_hat`` over ``horizon_s`` (2 ms steps, the model of ``params``; compiled, ``swing_kernels.
    law_distances``). Near the bar the plan is stale: a pushed hand arrives early or late, and the law's
    prediction from the latest estimate says when.
    """
    if planned[0] - t_s > horizon_s:
        return planned
    step_s = _LAW_STEP_S
    steps = int(round(horizon_s / step_s))
    dynamics = compiled_swing_dynamics(params)
    d = np.empty(steps + 1)
    # predict_approach under the law u(tau, x) = schedule.torque(t_s + tau, x, limit_nm), compiled (it runs
    # every few ms of every swing; tests/test_robust_catch.py compares it with predict_approach)
    dynamics.kernels.law_distances(
        dynamics.constants,
        params.arm_length_m,
        np.asarray(bar, float),
        np.array(x_hat, float),
        float(t_s),
        step_s,
        schedule.t,
        schedule.x,
        schedule.u,
        schedule.K,
        float(limit_nm),
        d,
    )
    tau, dist, _ = _nearest(d, steps, step_s)
    return t_s + tau, dist


_LAW_STEP_S = 2e-3
"""The step of :func:`law_approach`'s prediction (s)."""


def declare_approach_ports(system: LeafSystem, initial: tuple[float, float]) -> tuple[int, int]:
    """Declare on ``system`` the discrete state of the approach it reports to the catch logic, [swing time s]
    and [distance m] (two groups, starting at ``initial``), and the output ports ``predicted_catch_time_s``
    and ``predicted_catch_gap_m``, each a state output port (a copy of its group, made in C++: the catch
    logic reads them every tick); return the two groups' indices (for :func:`set_approach`)."""
    indices = tuple(system.DeclareDiscreteState(np.array([v], float)) for v in initial)
    for index, name in zip(indices, ("predicted_catch_time_s", "predicted_catch_gap_m"), strict=True):
        system.DeclareStateOutputPort(name, index)
    return indices


def set_approach(discrete_state, indices: tuple[int, int], approach) -> None:
    """Write ``approach`` (swing time s, distance m) into the groups of :func:`declare_approach_ports`."""
    for index, value in zip(indices, approach, strict=True):
        discrete_state.get_mutable_vector(index).SetAtIndex(0, float(value))


# The phases and gripper modes as plain ints, for the 1 kHz updates (an IntEnum's member look-up and
# construction cost more than the rest of the comparison).
_WAITING, _CLOSING, _CAUGHT, _FAILED = (int(p) for p in (CatchPhase.WAITING, CatchPhase.CLOSING,
                                                        CatchPhase.CAUGHT, CatchPhase.FAILED))
_G_OPEN, _G_CLOSING, _G_CLOSED, _G_MISSED = (int(m) for m in (GripperMode.OPEN, GripperMode.CLOSING,
                                                            GripperMode.CLOSED, GripperMode.MISSED))

# Discrete state of CatchTimer.
_PHASE, _ATTEMPT, _T_ATTEMPT, _T_CLOSE, _TAU, _D, _MISSES, _T_EARLY_MISS = range(8)
_NTIMER = 8
_COMMANDS = ("close_command", "hold_command", "attempt")
"""CatchTimer's outputs that are discrete state groups of their own (state output ports)."""


class CatchTimer(LeafSystem):
    """The catch logic (see the module docstring) at ``params.rate_hz``.

    Inputs: ``x_hat`` (6), ``u`` (2: the torque being applied), ``predicted_catch_time_s`` and
    ``predicted_catch_gap_m`` (1 each, optional: the controller's predicted nearest approach, swing time s
    and distance m; without them the timer predicts with the held torque), ``gripper`` (1: the swing
    gripper's GripperMode).
    Outputs: ``close_command`` (1: 1 close, 0 open), ``hold_command`` (1: the holding gripper, 1 closed),
    ``attempt`` (1: current attempt, from 1), ``phase`` (1: CatchPhase), ``catch_log`` (5: [last close time,
    its predicted nearest-approach time, predicted distance, misses so far, time the first attempt was
    reported missed without closing]; times in s, -1 if none).

    Input ports:
        ``x_hat``: the state estimate [q1, q2, q3, v1, v2, v3]
        ``u``: the shoulder torque being applied (N m)
        ``predicted_catch_time_s``: optional: the controller's predicted swing time of the nearest approach
            (s); unconnected: the timer predicts with the held torque
        ``predicted_catch_gap_m``: optional: the controller's predicted distance there (m)
        ``gripper``: the swing gripper's GripperMode

    Output ports:
        ``close_command``: the swing gripper's command: 1 close, 0 open
        ``hold_command``: the holding gripper's command: 1 closed
        ``attempt``: the current catch attempt, from 1
        ``phase``: the catch logic's CatchPhase
        ``catch_log``: [last close time, its predicted nearest-approach time, predicted distance, misses so
            far, time the first attempt was reported missed without closing]; s, -1 if none
    """

    def __init__(
        self, model_params: RobotParams, target_bar, duration_s: float, params: CatchParams | None = None
    ):
        super().__init__()
        if not isinstance(model_params, RobotParams):
            raise ValueError(
                f"CatchTimer: model_params must be RobotParams, got {type(model_params).__name__}"
            )
        self.model_params = model_params
        self.params = params or CatchParams()
        if not isinstance(self.params, CatchParams):
            raise ValueError(f"CatchTimer: params must be a CatchParams, got {type(params).__name__}")
        self.target_bar = np.asarray(target_bar, float).reshape(2)
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"CatchTimer: duration_s = {duration_s!r} must be > 0 (s)")
        self.duration_s = float(duration_s)
        self._x_hat = self.DeclareVectorInputPort("x_hat", 6)
        self._u = self.DeclareVectorInputPort("u", 2)
        self._catch_time = self.DeclareVectorInputPort("predicted_catch_time_s", 1)
        self._catch_gap = self.DeclareVectorInputPort("predicted_catch_gap_m", 1)
        self._gripper = self.DeclareVectorInputPort("gripper", 1)
        init = np.zeros(_NTIMER)
        init[_ATTEMPT] = 1.0
        init[[_T_CLOSE, _TAU, _D, _T_EARLY_MISS]] = -1.0
        self._s = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(self.params.period_s, 0.0, self._update)
        # The outputs read every tick (by the gripper, the controller, the logs) are discrete state groups
        # of their own, written by the update, so that their ports are copies made in C++.
        self._commands = tuple(self.DeclareDiscreteState(np.array([v])) for v in self._command_values(init))
        for name, index in zip(_COMMANDS, self._commands, strict=True):
            self.DeclareStateOutputPort(name, index)
        ticket = {self.xd_ticket()}
        for name, size, calc in (
            ("phase", 1, lambda s: [s[_PHASE]]),
            ("catch_log", 5, lambda s: [s[_T_CLOSE], s[_TAU], s[_D], s[_MISSES], s[_T_EARLY_MISS]]),
        ):
            self.DeclareVectorOutputPort(
                name, BasicVector(size), self._make_calc(calc), prerequisites_of_calc=ticket
            )

    @staticmethod
    def _command_values(s) -> tuple[float, float, float]:
        """The state-port outputs (:data:`_COMMANDS`) of the timer's state ``s``."""
        phase = s[_PHASE]
        return (1.0 if phase == _CLOSING or phase == _CAUGHT else 0.0), 1.0, float(s[_ATTEMPT])

    def phase(self, context) -> float:
        """The :class:`CatchPhase` (as a float) in this system's ``context`` (what ``phase`` outputs)."""
        return float(context.get_discrete_state(self._s).GetAtIndex(_PHASE))

    def _make_calc(self, f):
        def calc(context, output):
            output.SetFromVector(f(context.get_discrete_state(self._s).get_value()))

        return calc

    def _update(self, context, discrete_state) -> None:
        p = self.params
        s = np.array(context.get_discrete_state(self._s).get_value())
        t = context.get_time()
        phase = int(s[_PHASE])
        gripper = int(round(float(self._gripper.Eval(context)[0])))
        if phase == _CLOSING:
            if gripper == _G_CLOSED:
                s[_PHASE] = _CAUGHT
            elif gripper == _G_MISSED:
                self._miss(s, t)
        elif phase == _WAITING:
            approach = self._approach(context, t)
            if approach is not None:
                tau, d = approach
                if d <= p.close_margin * self.model_params.capture_radius_m:
                    s[_PHASE], s[_T_CLOSE], s[_TAU], s[_D] = _CLOSING, t, t + tau, d
                else:
                    s[_TAU], s[_D] = t + tau, d
                    if s[_ATTEMPT] == 1:
                        s[_T_EARLY_MISS] = t
                    self._miss(s, t)
        discrete_state.get_mutable_vector(self._s).SetFromVector(s)
        for index, value in zip(self._commands, self._command_values(s), strict=True):
            discrete_state.get_mutable_vector(index).SetAtIndex(0, value)

    def _approach(self, context, t: float) -> tuple[float, float] | None:
        """(tau, d) of the nearest approach if the close command is due now (else None).

        With the controller's ``predicted_catch_time_s`` (and ``predicted_catch_gap_m``) connected, the
        approach is the controller's plan's; otherwise (or for the distance) the held-torque prediction.
        The gripper starts closing one tick after the command, so the command is due one tick early.
        """
        p = self.params
        due = p.closing_time_s + 1.5 * p.period_s
        s = context.get_discrete_state(self._s).get_value()
        if self._catch_time.HasValue(context):
            t_pred = float(self._catch_time.Eval(context)[0])
            # An approach of this attempt (after its start by at least the closing time: right after a miss
            # the controller's new plan may not be in effect yet), in its second half, and due now.
            if not (
                t_pred >= s[_T_ATTEMPT] + p.closing_time_s
                and t >= 0.5 * (s[_T_ATTEMPT] + t_pred)
                and t - 0.5 * p.period_s <= t_pred <= t + due
            ):
                return None
            tau = max(t_pred - t, 0.0)
            if self._catch_gap.HasValue(context):
                return tau, float(self._catch_gap.Eval(context)[0])
            x = self._x_hat.Eval(context)
            _, d, _ = predict_approach(
                self.model_params, self.target_bar, x, self._u.Eval(context), tau, p.period_s
            )
            return tau, d
        if t < 0.5 * (s[_T_ATTEMPT] + self.duration_s):
            return None
        tau, d, interior = predict_approach(
            self.model_params,
            self.target_bar,
            self._x_hat.Eval(context),
            self._u.Eval(context),
            p.prediction_horizon_s,
            p.period_s,
        )
        return (tau, d) if interior and tau <= due else None

    def _miss(self, s: np.ndarray, t: float) -> None:
        s[_MISSES] += 1
        if s[_ATTEMPT] >= self.params.max_attempts:
            s[_PHASE] = _FAILED
        else:
            s[_ATTEMPT] += 1
            s[_PHASE], s[_T_ATTEMPT] = _WAITING, t


class SwingGripper(LeafSystem):
    """The swing hand's gripper on the true plant (see the module docstring).

    Inputs: ``state`` (6: the plant's true x), ``close_command`` (1). Outputs: ``gripper`` (1:
    GripperMode), ``gap`` (1: distance of the gripper centre from the bar axis when closing ended, m;
    -1 before). Discrete state: mode, time of the last change, gap (three groups of one).

    Input ports:
        ``state``: the plant's true x
        ``close_command``: 1 close, 0 open

    Output ports:
        ``gripper``: the swing gripper's GripperMode
        ``gap``: distance of the gripper centre from the bar axis when closing ended (m); -1 before
    """

    def __init__(
        self, plant_params: RobotParams, target_bar, closing_time_s: float = 0.1, rate_hz: float = 1000.0
    ):
        super().__init__()
        if not isinstance(plant_params, RobotParams):
            raise ValueError(
                f"SwingGripper: plant_params must be RobotParams, got {type(plant_params).__name__}"
            )
        self.plant_params = plant_params
        self.target_bar = np.asarray(target_bar, float).reshape(2)
        self.closing_time_s = float(closing_time_s)
        self.period_s = 1.0 / rate_hz
        self._x = self.DeclareVectorInputPort("state", 6)
        self._cmd = self.DeclareVectorInputPort("close_command", 1)
        # Discrete state: the mode, the time of its last change, the gap; the mode and the gap are state
        # output ports (read every tick by the catch timer and the logs; copied in C++).
        self._mode = self.DeclareDiscreteState(np.array([float(GripperMode.OPEN)]))
        self._t_change = self.DeclareDiscreteState(np.array([0.0]))
        self._gap = self.DeclareDiscreteState(np.array([-1.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period_s, 0.0, self._update)
        self.DeclareStateOutputPort("gripper", self._mode)
        self.DeclareStateOutputPort("gap", self._gap)

    def gap_now(self, x) -> float:
        return float(np.linalg.norm(hand_position(self.plant_params, np.asarray(x)[_Q]) - self.target_bar))

    def _update(self, context, discrete_state) -> None:
        t = context.get_time()
        close = float(self._cmd.Eval(context)[0]) > 0.5
        mode = int(context.get_discrete_state(self._mode).GetAtIndex(0))
        t_change = context.get_discrete_state(self._t_change).GetAtIndex(0)
        if mode == _G_OPEN and close:
            mode, t_change = _G_CLOSING, t
        elif mode == _G_CLOSING and t - t_change >= self.closing_time_s - 0.5 * self.period_s:
            gap = self.gap_now(self._x.Eval(context))
            caught = gap <= self.plant_params.capture_radius_m
            mode, t_change = (_G_CLOSED if caught else _G_MISSED), t
            discrete_state.get_mutable_vector(self._gap).SetAtIndex(0, gap)
        elif mode == _G_MISSED and not close:
            mode, t_change = _G_OPEN, t
        discrete_state.get_mutable_vector(self._mode).SetAtIndex(0, float(mode))
        discrete_state.get_mutable_vector(self._t_change).SetAtIndex(0, t_change)
