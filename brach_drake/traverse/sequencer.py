"""Sequencing of the swings along a ladder: the :class:`Sequencer` system and the static hold torque.

Swing k goes from bar k (trailing hand) over bar k + 1 (holding hand) to bar k + 2; the robot starts
hanging from bars 0 and 1 in swing 0's initial configuration q0, the left hand holding bar 1. Each swing:

1. PREPARE (both hands hold). The body is moved with the shoulders to the swing's q0 along a quintic joint
   trajectory (``reposition_s``), then held (``hold_s``). After a catch the robot is at [-theta, 2 theta, 0]
   in the new role while the plan starts at q0 = [-theta, 0, 2 theta - 2 pi]: the same hand positions (the
   closed chain leaves only the body angle free), so the target keeps q2 + q3 (and q1) and sets q2 = q0[1].
   The static torque that holds the closed chain still against gravity (:func:`hold_torque`) is fed
   forward along the move, so the P-only position loop has no steady error and the robot is released at
   q0 (without it the body sags by ~10 mrad). The *hold controller* (a cascaded PID) tracks this move.
2. SWING. The trailing hand releases; the swing clock runs ([k, time since the release]) and the *swing
   controller* (:func:`~brach_drake.control.wiring.add_swing_controller`, chosen by name) drives the
   shoulders from its first sample after the release (``swing_active``). The swing hand's gripper starts
   closing ``close_lead_s`` (the servo's 0.1 s) before the plan's end T, or before the controller's
   ``predicted_catch_time_s`` (its predicted nearest approach) if that is finite, so that it finishes
   closing as the hand arrives (paper Sec. VI-C). The close command is latched for the attempt once issued.
   With the controller's ``predicted_catch_gap_m`` connected, an approach predicted farther than
   ``close_margin`` capture radii from the bar is reported missed at once and the gripper stays open.
3. When the swing hand's gripper is CLOSED on bar k + 2 the roles swap (``kinematics.swap_roles()``) and
   the next swing's PREPARE begins. A miss (closed on nothing, MISSED; reported early; or no close in time)
   starts the next **attempt** of the same swing, as a gibbon swings back and tries again, up to
   ``max_attempts`` in all: the holding hand keeps holding, the swing gripper reopens, the swing clock runs
   on, the ``attempt`` output counts up (the MPC re-plans to a catch about one period later on its
   ``attempt`` input) and the close is timed again from the controller's prediction. After the last
   attempt, or a close on another bar, the traverse FAILS: the holding hand keeps holding and the shoulders
   hold still. The holding hand's gripper is commanded closed throughout a swing and its retries.

The sequence starts in an initialization event (PREPARE of swing 0 from the state then).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np
from numba import njit, typeof
from numba.core.typing.typeof import Purpose
from pydrake.all import (
    BasicVector,
    Demultiplexer,
    DiagramBuilder,
    LeafSystem,
    OutputPort,
)

from ..control.reference import NO_SWING, SWING_CLOCK, as_references
from ..layout import SWING_STATE, Layout
from ..model import B_ACTUATION, SwingModel
from ..params import Ladder, RobotParams, check_positive
from ..symbolic_dynamics import compiled_swing_dynamics
from .gripper import GRIPPER, GRIPPER_STATE, GripperMode, GripperReading
from .plant import NUM_STATES, hand_positions, swing_state

__all__ = [
    "Phase",
    "SwingStatus",
    "SequencerParams",
    "Sequencer",
    "SequenceLogic",
    "SequencerInputs",
    "SwingRecord",
    "sequencer_state_layout",
    "SWING_RECORD",
    "hold_torque",
    "SIGNAL_PORTS",
    "add_signal_demultiplexer",
]

_Q = SWING_STATE.slice("q")
_OPEN_MODE, _CLOSING_MODE = int(GripperMode.OPEN), int(GripperMode.CLOSING)  # plain numbers per sample

_EPS_S = 1e-9  # tolerance of time comparisons (s)


class Phase(IntEnum):
    PREPARE = 0
    SWING = 1
    DONE = 2
    FAILED = 3


class SwingStatus(IntEnum):
    PENDING = 0
    CAUGHT = 1
    MISSED = 2


MAX_ATTEMPTS_LIMIT = 10
"""The largest ``SequencerParams.max_attempts`` accepted."""


@dataclass(frozen=True)
class SequencerParams:
    """Timing of the sequence (s).

    Attributes:
        reposition_s: duration of the quintic joint move to the next swing's q0 (both hands holding).
        hold_s: time held at q0 before releasing the trailing hand.
        close_lead_s: the swing hand's gripper starts closing this long before the plan's end T.
        catch_timeout_s: a first attempt that has not closed by max(T, predicted approach) + this, or a
            close command (any attempt) with no result from the gripper ``close_lead_s`` + this after it,
            counts as missed.
        period_s: sample period of the sequencing logic.
        hold_gravity_compensation: feed forward :func:`hold_torque` while both hands hold (PREPARE, DONE).
        max_attempts: catch attempts per swing in all (1 + retries; issue 10's at most 2 further attempts:
            3). Only a swing controller with an ``attempt`` input retries; the traverse diagram uses 1 for
            the others.
        close_margin: with the controller's ``predicted_catch_gap_m``, close only if the predicted nearest
            approach is within this many capture radii of the bar; otherwise report the miss at once.
        retry_timeout_s: an attempt after a miss that has not closed this long after it began counts as
            missed.
    """

    reposition_s: float = 0.5
    hold_s: float = 0.2
    close_lead_s: float = 0.1
    catch_timeout_s: float = 0.15
    period_s: float = 1e-3
    hold_gravity_compensation: bool = True
    max_attempts: int = 3
    close_margin: float = 1.5
    retry_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        m = self.max_attempts
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 1 <= m <= MAX_ATTEMPTS_LIMIT:
            raise ValueError(
                f"SequencerParams.max_attempts = {m!r}: must be an integer in [1, {MAX_ATTEMPTS_LIMIT}] "
                "(catch attempts per swing in all; 1: no retry)"
            )
        check_positive("SequencerParams", "close_margin", self.close_margin, "capture radii")
        if not isinstance(self.hold_gravity_compensation, bool):
            raise ValueError(
                f"SequencerParams.hold_gravity_compensation = {self.hold_gravity_compensation!r}: "
                "must be True or False"
            )
        times = ("reposition_s", "hold_s", "close_lead_s", "catch_timeout_s", "period_s", "retry_timeout_s")
        for name in times:
            check_positive("SequencerParams", name, getattr(self, name), "s")


def hold_torque(model: SwingModel, q) -> np.ndarray:
    """The minimum-norm shoulder torques [tau2, tau3] (N m) holding the closed chain at rest in ``q``.

    Both hands hold: the trailing hand (the swing model's swing hand) is pinned to its bar, so at rest
    G(q) = B tau + J^T lambda (eq. 1 with the trailing hand's constraint force lambda, J its 2x3 Jacobian).
    Only the free direction n of the chain (J n = 0, the body angle) needs torque: n^T G = n^T B tau, and
    the minimum-norm solution is tau = B^T n (n^T G) / |B^T n|^2.
    """
    q = np.asarray(q, float)
    J = model.hand_jacobian(q)
    j, k = J
    # j x k spans the null space of the 2x3 J (rank 2 away from singular poses); written out: np.cross is
    # slow for one pair of 3-vectors
    n = np.array([j[1] * k[2] - j[2] * k[1], j[2] * k[0] - j[0] * k[2], j[0] * k[1] - j[1] * k[0]])
    b = B_ACTUATION.T @ n
    bb = float(b @ b)
    if bb < _SINGULAR_RATIO * float(n @ n):
        return np.zeros(2)  # the shoulders cannot move the chain's free direction (singular pose)
    return b * float(n @ model.gravity(q)) / bb


_SINGULAR_RATIO = 1e-12  # |B^T n|^2 / |n|^2 below this: the shoulders cannot move the chain

SWING_RECORD = Layout(
    "SwingRecord",
    status=1,  # SwingStatus
    t_release_s=1,
    t_catch_s=1,  # end of the last closing (s), 0 while pending
    hand_error_m=1,  # swing hand to target bar at the end of the last closing (m)
    hand_speed_mps=1,  # at the end of the last closing (m/s)
    jaw_work_j=1,  # the swing hand's jaw work at the catch (J)
    attempts=1,  # attempts begun (1 from the release)
    early_misses=1,  # attempts reported missed before closing (predicted gap too large)
)
"""Layout of one swing's record in the sequencer's state."""


def sequencer_state_layout(num_swings: int) -> Layout:
    """The sequencer's discrete state: the sequence's head, then one :data:`SWING_RECORD` per swing."""
    records = {f"swing_{k}": SWING_RECORD.size for k in range(num_swings)}
    return Layout(
        "SequencerState",
        phase=1,  # Phase
        swing=1,  # index k of the current (or next) swing
        holding_hand=1,  # 0 left, 1 right
        t_phase_s=1,  # time the phase began (s)
        q_start=3,  # the hold move's start (swing coordinates of the holding hand)
        q_target=3,  # and its end
        t_release_s=1,  # time of the current swing's release
        attempt=1,  # the current swing's catch attempt (1 first)
        t_attempt_s=1,  # time the current attempt began (the release, or the last miss)
        t_close_s=1,  # time the current attempt's close command was issued, -1 not yet
        **records,
    )


_REFERENCE = Layout(
    "SequencerReference", q=3, v=3, u=2, clock=2, active=1, hold_active=1, hold=1, cmd=2, attempt=1
)
REFERENCE_SIZE = _REFERENCE.size
"""Size of the sequencer's references (its ``signals`` port)."""
_REF_SLICES = {f: _REFERENCE.slice(f) for f in _REFERENCE.fields}
_NO_GRIPPERS = np.zeros(GRIPPER_STATE.size)  # decision_due reads the grippers only in a swing
_REF_VECTORS = ("q", "v", "u", "clock", "cmd")  # the fields reference_at returns as arrays
_REF_Q, _R_V, _R_U, _R_CMD = (_REF_SLICES[f] for f in ("q", "v", "u", "cmd"))
_R_CLOCK_INDEX = _REF_SLICES["clock"].start + SWING_CLOCK.index("swing_index")
_R_CLOCK_TIME = _REF_SLICES["clock"].start + SWING_CLOCK.index("time_s")
_R_ACTIVE, _R_HOLD_ACTIVE, _R_HOLD, _R_ATTEMPT = (
    _REFERENCE.index(f) for f in ("active", "hold_active", "hold", "attempt")
)

SIGNAL_PORTS = {
    "q_desired": ("q", slice(1, 3)),
    "v_desired": ("v", slice(1, 3)),
    "u_feedforward": ("u", slice(0, 2)),
    "swing_clock": ("clock", slice(0, SWING_CLOCK.size)),
    "swing_active": ("active", slice(0, 1)),
    "hold_active": ("hold_active", slice(0, 1)),
    "holding_hand": ("hold", slice(0, 1)),
    "gripper_command": ("cmd", slice(0, 2)),
    "attempt": ("attempt", slice(0, 1)),
}
"""The sequencer's signal ports: name -> (field of its ``signals`` vector, rows of that field)."""
_SIGNAL_SLICES = {
    name: slice(_REFERENCE.slice(key).start + rows.start, _REFERENCE.slice(key).start + rows.stop)
    for name, (key, rows) in SIGNAL_PORTS.items()
}


# -- the references, compiled ------------------------------------------------------------------------------
# The plans' q_d, v_d (cubic Hermite) and u* (zero-order hold) are Drake PiecewisePolynomials; their
# pieces' coefficients are copied into one table and evaluated the way Drake's value() does (the piece of
# t, then sum_j c_j (t - t_piece)^j with pow): Drake's samples to the last bit (tests/test_traverse_core.py).
_PLAN_ROWS = (("q", 3), ("v", 3), ("u", 2))  # the table's rows: q (3), v (3), u (2)
_T_Q, _T_V, _T_U = (int(sum(n for _, n in _PLAN_ROWS[:i])) for i in range(3))  # their first rows
_HEAD = sequencer_state_layout(1)  # the state's head (its indices do not depend on the number of swings)
_S_PHASE, _S_SWING, _S_HOLD, _S_T_PHASE, _S_RELEASE, _S_ATTEMPT, _S_CLOSE = (
    _HEAD.index(f)
    for f in ("phase", "swing", "holding_hand", "t_phase_s", "t_release_s", "attempt", "t_close_s")
)
_S_Q_START, _S_Q_TARGET = _HEAD.slice("q_start").start, _HEAD.slice("q_target").start
_K_Q, _K_V, _K_U, _K_CMD = _REF_Q.start, _R_V.start, _R_U.start, _R_CMD.start
_PREPARE, _SWING, _DONE, _FAILED = (int(p) for p in (Phase.PREPARE, Phase.SWING, Phase.DONE, Phase.FAILED))


@dataclass(frozen=True)
class PlanTable:
    """The swings' reference pieces for the compiled sampling (:func:`plan_table`).

    Attributes:
        breaks: (swings, pieces + 1) the pieces' start times and the end (s), padded with the end.
        coefficients: (swings, pieces, 8, degree + 1) per piece the rows q (3), v (3), u (2), ascending
            powers of the time since the piece's start (zero padded).
        pieces: (swings,) the number of pieces of each swing.
        durations_s: (swings,) each plan's T.
    """

    breaks: np.ndarray
    coefficients: np.ndarray
    pieces: np.ndarray
    durations_s: np.ndarray


def plan_table(refs) -> PlanTable:
    """The :class:`PlanTable` of ReferenceTrajectories ``refs`` (their q, v and u must share the breaks)."""
    breaks = [np.array(r.q.get_segment_times()) for r in refs]
    for k, r in enumerate(refs):
        for name, _ in _PLAN_ROWS:
            if not np.array_equal(np.array(getattr(r, name).get_segment_times()), breaks[k]):
                raise ValueError(f"Sequencer: plan {k}'s {name} has other breaks than its q")
    pieces = np.array([len(b) - 1 for b in breaks], np.int64)
    n = int(pieces.max())
    degree = max(
        getattr(r, name).getPolynomial(i, row, 0).GetDegree()
        for r in refs for name, rows in _PLAN_ROWS for row in range(rows)
        for i in range(getattr(r, name).get_number_of_segments())
    )  # fmt: skip
    table = np.zeros((len(refs), n + 1))
    coefficients = np.zeros((len(refs), n, sum(rows for _, rows in _PLAN_ROWS), degree + 1))
    for k, r in enumerate(refs):
        table[k, : len(breaks[k])] = breaks[k]
        table[k, len(breaks[k]) :] = breaks[k][-1]
        row0 = 0
        for name, rows in _PLAN_ROWS:
            traj = getattr(r, name)
            for i in range(pieces[k]):
                for row in range(rows):
                    c = traj.getPolynomial(i, row, 0).GetCoefficients()
                    coefficients[k, i, row0 + row, : len(c)] = c
            row0 += rows
    return PlanTable(table, coefficients, pieces, np.array([r.duration_s for r in refs]))


@njit(cache=True)
def plan_sample(breaks, coefficients, pieces, k, t, row, rows, out):
    """Rows ``row`` to ``row + rows`` of swing ``k``'s table at time ``t`` into ``out`` (as Drake's
    ``PiecewisePolynomial.value``: t clamped to the plan, its piece found by the same bisection)."""
    b = breaks[k]
    n = pieces[k]
    tc = min(max(t, b[0]), b[n])
    start, end = 0, n
    while end - start > 1:  # PiecewiseTrajectory::get_segment_index
        mid = (start + end) // 2
        if tc < b[mid]:
            end = mid
        elif tc > b[mid]:
            start = mid
        else:
            start = end = mid
    dt = tc - b[start]
    for r in range(rows):
        value = 0.0
        for j in range(coefficients.shape[3]):
            value += coefficients[k, start, row + r, j] * math.pow(dt, float(j))
        out[r] = value


def compiled_entry(dispatcher, *args):
    """The compiled specialization of the numba ``dispatcher`` for the types of ``args`` (compiled or loaded
    from the cache by a first call with them), as a plain callable that skips the dispatcher's argument
    typing (about 20 us per call with a compiled function among the arguments). Call it only with arguments
    of exactly those types (arrays of the same dtype, dimension, layout and writability)."""
    dispatcher(*args)
    return dispatcher.overloads[tuple(typeof(a, Purpose.argument) for a in args)].entry_point


@njit(cache=True)
def reference_kernel(breaks, coefficients, pieces, durations, period, reposition, xd, t, out):
    """:meth:`SequenceLogic.reference` of the state ``xd`` at ``t`` into ``out`` (layout ``_REFERENCE``),
    except the hold torque: returns True if it is due (both hands hold), then the caller writes it."""
    out[:] = 0.0  # v, u zero unless set below
    phase, hold = int(xd[_S_PHASE]), int(xd[_S_HOLD])
    k = min(int(xd[_S_SWING]), durations.size - 1)
    swing_hand = 1 - hold
    out[_K_CMD], out[_K_CMD + 1] = 1.0, 1.0
    out[_R_CLOCK_INDEX] = NO_SWING
    active = 0.0
    if phase == _SWING:
        tau = t - xd[_S_RELEASE]
        out[_R_CLOCK_INDEX], out[_R_CLOCK_TIME] = float(k), tau
        # the swing controller's first sample after the release is one period later (it reads the swing
        # clock before this system's update); until then the hold controller's torque applies
        active = 1.0 if tau >= period - _EPS_S else 0.0
        # the swing hand closes once its close command is latched for this attempt (SequenceLogic.update)
        out[_K_CMD + swing_hand] = 1.0 if xd[_S_CLOSE] >= 0.0 else 0.0
        # the plan's q (the branch x_hat is wrapped to); the hold controller idles, so no v, u
        plan_sample(breaks, coefficients, pieces, k, min(max(tau, 0.0), durations[k]), _T_Q, 3,
                    out[_K_Q:_K_Q + 3])  # fmt: skip
    else:
        if phase == _PREPARE or phase == _DONE:
            x = min(max((t - xd[_S_T_PHASE]) / reposition, 0.0), 1.0)
            # quintic, rest to rest (pow: Python's x**n)
            blend = 10.0 * math.pow(x, 3.0) - 15.0 * math.pow(x, 4.0) + 6.0 * math.pow(x, 5.0)
            rate = (30.0 * math.pow(x, 2.0) - 60.0 * math.pow(x, 3.0) + 30.0 * math.pow(x, 4.0)) / reposition
        else:  # FAILED: hold the shoulders where they were
            blend, rate = 1.0, 0.0
            out[_K_CMD + swing_hand] = 0.0
        for r in range(3):
            qs, qt = xd[_S_Q_START + r], xd[_S_Q_TARGET + r]
            out[_K_Q + r] = qs + (qt - qs) * blend
            out[_K_V + r] = (qt - qs) * rate
    out[_R_ACTIVE], out[_R_HOLD_ACTIVE] = active, 1.0 - active
    out[_R_HOLD] = float(hold)
    out[_R_ATTEMPT] = xd[_S_ATTEMPT]
    return phase != _SWING and phase != _FAILED  # both hands hold: the hold torque


@njit(cache=True)
def catch_time_s(predicted_s, duration_s):
    """When the swing hand should arrive (s after the release): the controller's prediction, or the plan's T
    (NaN: no prediction)."""
    return predicted_s if math.isfinite(predicted_s) else duration_s


@njit(cache=True)
def close_due(tau_attempt, tau, t_catch, close_lead_s, period_s):
    """The close command is due at swing time ``tau`` for an approach at ``t_catch`` in the attempt begun at
    ``tau_attempt`` (:meth:`SequenceLogic._close_due`)."""
    return (
        t_catch >= tau_attempt + close_lead_s - _EPS_S
        and tau >= 0.5 * (tau_attempt + t_catch) - _EPS_S
        and tau + period_s >= t_catch - close_lead_s - _EPS_S
    )


@njit(cache=True)
def attempt_timed_out(attempt, tau, t_catch, duration_s, catch_timeout_s, t_release_s, t_attempt_s,
                      retry_timeout_s):  # fmt: skip
    """No close command in time (:meth:`SequenceLogic._attempt_timed_out`)."""
    if attempt <= 1:
        return tau > max(t_catch, duration_s) + catch_timeout_s
    return t_release_s + tau - t_attempt_s > retry_timeout_s


_G_MODE, _G_MODE_START = (
    tuple(GRIPPER_STATE.slice(h).start + GRIPPER.index(f) for h in GRIPPER_STATE.fields)
    for f in ("mode", "mode_start_s")
)
_S_ATTEMPT_START = _HEAD.index("t_attempt_s")


@njit(cache=True)
def decision_due(xd, t, g, predicted_catch_s, durations, reposition_s, hold_s, close_lead_s, catch_timeout_s,
                 period_s, retry_timeout_s):  # fmt: skip
    """False only if :meth:`SequenceLogic.update` at ``t`` would leave the state ``xd`` as it is: done or
    failed, preparing before the release, or in a swing with no closing of the swing hand's gripper ended in
    this attempt (``g``: the grippers' state) and no close command or timeout due."""
    phase = int(xd[_S_PHASE])
    if phase == _DONE or phase == _FAILED:
        return False
    if phase == _PREPARE:
        return t - xd[_S_T_PHASE] >= reposition_s + hold_s - _EPS_S
    k = int(xd[_S_SWING])
    swing_hand = 1 - int(xd[_S_HOLD])
    mode = g[_G_MODE[swing_hand]]
    if mode != _OPEN_MODE and mode != _CLOSING_MODE:
        if g[_G_MODE_START[swing_hand]] > xd[_S_ATTEMPT_START] + _EPS_S:
            return True
    tau = t - xd[_S_RELEASE]
    if xd[_S_CLOSE] >= 0.0:
        return t - xd[_S_CLOSE] > close_lead_s + catch_timeout_s
    t_catch = catch_time_s(predicted_catch_s, durations[k])
    tau_attempt = xd[_S_ATTEMPT_START] - xd[_S_RELEASE]
    return close_due(tau_attempt, tau, t_catch, close_lead_s, period_s) or attempt_timed_out(
        xd[_S_ATTEMPT], tau, t_catch, durations[k], catch_timeout_s, xd[_S_RELEASE], xd[_S_ATTEMPT_START],
        retry_timeout_s,
    )


@dataclass(frozen=True)
class SwingRecord:
    """What happened in one swing (times in s from the start of the traverse)."""

    index: int
    status: SwingStatus
    t_release_s: float
    t_catch_s: float
    hand_error_m: float
    hand_speed_mps: float
    jaw_work_j: float
    attempts: int = 1
    early_misses: int = 0

    @property
    def caught(self) -> bool:
        return self.status == SwingStatus.CAUGHT


class SequencerInputs(Protocol):
    """What the sequencing logic reads at a sample (evaluated only when it needs it)."""

    def ladder_state(self) -> np.ndarray: ...  # the physical ladder state (10)

    def gripper_state(self) -> np.ndarray: ...  # GRIPPER_STATE

    def catch_time_s(self) -> float: ...  # the controller's predicted approach (s after the release), NaN: T

    def catch_gap_m(self) -> float: ...  # its predicted nearest distance (m), NaN: none


class SequenceLogic:
    """The sequencer's logic on plain values (module docstring): the references of a discrete state at a
    time, and the discrete update. :class:`Sequencer` is it as a Drake system; the traverse's fused 1 kHz
    core (:class:`~brach_drake.traverse.core.TraverseCore`) runs the same logic inside its one update.
    """

    def __init__(
        self,
        params: RobotParams,
        ladder: Ladder,
        plans,
        sequencer_params: SequencerParams | None = None,
        model_params: RobotParams | None = None,
    ):
        """``params``: the robot (geometry, capture radius); ``model_params``: the controller's nominal model
        for the hold torque (default ``params``)."""
        self.robot, self.ladder = params, ladder
        self.sp = sequencer_params or SequencerParams()
        if not isinstance(self.sp, SequencerParams):
            raise ValueError(f"Sequencer: sequencer_params = {self.sp!r}: must be a SequencerParams")
        if model_params is not None and not isinstance(model_params, RobotParams):
            raise ValueError(f"Sequencer: model_params = {model_params!r}: must be RobotParams or None")
        model = model_params or params
        # the hold torque of the controller's model, compiled (:func:`hold_torque` is its Drake reference)
        self._hold = None
        if self.sp.hold_gravity_compensation:
            self._hold = compiled_swing_dynamics(model)
            self._hold_arguments = (self._hold.constants, float(model.arm_length_m), _SINGULAR_RATIO)
        n = ladder.num_bars - 2
        if n < 1:
            raise ValueError(f"Sequencer: a traverse needs at least 3 bars; the ladder has {ladder.num_bars}")
        plans = list(plans)
        if len(plans) != n:
            raise ValueError(
                f"Sequencer: {len(plans)} plans for {n} swings; need one per swing (plan_ladder)"
            )
        self.plans = plans
        self.refs = as_references(plans)
        self._durations = [r.duration_s for r in self.refs]
        self.table = plan_table(self.refs)
        t = self.table
        # decision_due's arguments after (xd, t, g, predicted catch time)
        sp = self.sp
        self.decision_arguments = (
            t.durations_s, sp.reposition_s, sp.hold_s, sp.close_lead_s, sp.catch_timeout_s, sp.period_s,
            sp.retry_timeout_s,
        )
        # reference_kernel's arguments before (xd, t, out)
        self.reference_arguments = (
            t.breaks, t.coefficients, t.pieces, t.durations_s, self.sp.period_s, self.sp.reposition_s
        )
        self.num_swings = n
        self.bars = ladder.bar_positions
        self.state_layout = sequencer_state_layout(n)
        # where the fields read at every sample are (index of a scalar, slice of a vector)
        self._i = {
            f: self.state_layout.index(f) if f not in ("q_start", "q_target") else self.state_layout.slice(f)
            for f in (
                "phase", "swing", "holding_hand", "t_phase_s", "q_start", "q_target", "t_release_s",
                "attempt", "t_attempt_s", "t_close_s",
            )
        }
        self._i_hold = self._i["holding_hand"]
        self._capture_radius_m = params.capture_radius_m
        out = np.empty(_REFERENCE.size)
        self._reference_kernel = compiled_entry(reference_kernel, *self.reference_arguments,
                                                self.default_state(), 0.0, out)  # fmt: skip
        if self._hold is not None:
            q0, q1, q2 = (float(a) for a in out[_REF_Q])
            kernel = self._hold.kernels.hold_torque
            self._hold_kernel = compiled_entry(kernel, *self._hold_arguments, q0, q1, q2)

    def default_state(self) -> np.ndarray:
        """The discrete state before the initialization (PREPARE of swing 0 at its q0)."""
        q0 = self.refs[0].x0[_Q]
        return self.state_layout.zeros(phase=Phase.PREPARE, q_start=q0, q_target=q0, attempt=1, t_close_s=-1)

    # -- reference ---------------------------------------------------------------------------------
    def _catch_time(self, inputs: SequencerInputs, k: int) -> float:
        """When the swing hand should arrive (s after the release): the controller's prediction or T."""
        return catch_time_s(inputs.catch_time_s(), self._durations[k])

    def _close_due(self, xd, tau: float, t_catch: float) -> bool:
        """The current attempt's close command is due at swing time ``tau`` for an approach at ``t_catch``:
        closing (``close_lead_s``, starting on the gripper's next sample) then ends at the approach. Only an
        approach of this attempt counts (at least ``close_lead_s`` after its start: right after a miss the
        controller's new plan may not be in effect yet), and only in the attempt's second half (the early,
        far-off turns of a pushed swing are no approaches)."""
        i = self._i
        tau_attempt = xd[i["t_attempt_s"]] - xd[i["t_release_s"]]
        return close_due(tau_attempt, tau, t_catch, self.sp.close_lead_s, self.sp.period_s)

    def reference_at(self, xd, t: float) -> dict[str, np.ndarray]:
        """All desired signals at time ``t`` for discrete state ``xd`` (swing coordinates of the role)."""
        ref = self.reference(xd, t)
        return {
            f: ref[sl] if f in _REF_VECTORS else float(ref[sl.start]) for f, sl in _REF_SLICES.items()
        }

    def reference(self, xd, t: float) -> np.ndarray:
        """:meth:`reference_at` as one vector of layout ``_REFERENCE`` (what the ports read, every sample;
        compiled: ``reference_kernel``)."""
        out = np.empty(_REFERENCE.size)
        if self._reference_kernel(*self.reference_arguments, np.array(xd, float), float(t), out):
            self.write_hold_torque(out)
        return out

    def write_hold_torque(self, ref) -> None:
        """Write the hold torque of the references ``ref``'s q into its u (``reference_kernel`` says when
        it is due; zero without ``hold_gravity_compensation``)."""
        if self._hold is not None:
            ref[_R_U] = self._hold_kernel(*self._hold_arguments, ref[_K_Q], ref[_K_Q + 1], ref[_K_Q + 2])

    def swing_state(self, xd, x_ladder, q_ref) -> np.ndarray:
        """The swing state of ``x_ladder`` in the holding hand's coordinates of ``xd``, wrapped to the
        reference angles ``q_ref`` (what the controllers read)."""
        return swing_state(x_ladder, int(xd[self._i_hold]), branch=q_ref)

    # -- sequencing --------------------------------------------------------------------------------
    def _begin_prepare(self, xd, t: float, x_ladder, k: int, hold: int) -> None:
        q0 = self.refs[k].x0[_Q]
        qs = swing_state(x_ladder, hold, branch=q0)[_Q]
        # Both hands hold: q1 and q1 + q2 + q3 are fixed by the bars; only the body angle moves.
        qt = np.array([qs[0], q0[1], qs[1] + qs[2] - q0[1]])
        self.state_layout.write(
            xd, phase=Phase.PREPARE, swing=k, holding_hand=hold, t_phase_s=t, q_start=qs, q_target=qt,
            attempt=1, t_close_s=-1.0,
        )

    def _hold_still(self, xd, t: float, x_ladder, phase: Phase, hold: int, branch=None) -> None:
        q = swing_state(x_ladder, hold, branch=branch)[_Q]
        self.state_layout.write(xd, phase=phase, t_phase_s=t, holding_hand=hold, q_start=q, q_target=q)

    def initialized(self, xd0, t: float, x_ladder) -> np.ndarray:
        """The state after the initialization event: PREPARE of swing 0 from ``x_ladder``."""
        xd = np.array(xd0, float)
        hold = int(self.state_layout.read(xd, "holding_hand"))
        self._begin_prepare(xd, t, x_ladder, 0, hold)
        return xd

    def update(self, xd0, t: float, inputs: SequencerInputs) -> np.ndarray | None:
        """The periodic update at ``t`` from the state ``xd0``: the new state, or None if it keeps its value
        (the common case)."""
        L = self.state_layout
        phase = int(xd0[self._i["phase"]])
        if phase == Phase.SWING:  # the controller's prediction only where it counts (no close yet)
            predicted = inputs.catch_time_s() if xd0[self._i["t_close_s"]] < 0.0 else math.nan
            g = inputs.gripper_state()
        else:
            predicted, g = math.nan, _NO_GRIPPERS
        if not decision_due(np.asarray(xd0, float), float(t), g, predicted, *self.decision_arguments):
            return None  # nothing to decide (the common case)
        xd = np.array(xd0, float)
        s = L.view(xd.copy())
        x = inputs.ladder_state()
        phase, k, hold = int(s.phase), int(s.swing), int(s.holding_hand)
        sp = self.sp
        if phase == Phase.PREPARE:
            if t - s.t_phase_s >= sp.reposition_s + sp.hold_s - _EPS_S:
                L.write(xd, phase=Phase.SWING, t_release_s=t, attempt=1, t_attempt_s=t, t_close_s=-1.0)
                self._write_record(xd, k, t_release_s=t, attempts=1)
        elif phase == Phase.SWING:
            swing_hand = 1 - hold
            reading = GripperReading.of(inputs.gripper_state(), swing_hand)
            target = k + 2
            rec = SWING_RECORD.view(L.read(xd, f"swing_{k}"))
            tau = t - s.t_release_s
            # Only what the gripper did in this attempt counts (it still holds bar k at the release, and
            # reports the last attempt's MISSED until it reopens).
            result = reading.mode in (GripperMode.SEATING, GripperMode.CLOSED, GripperMode.MISSED) and (
                reading.mode_start_s > s.t_attempt_s + _EPS_S
            )
            if result and rec.t_catch_s < s.t_attempt_s:  # this attempt's closing has just ended
                error = (
                    reading.gap_at_close_m if reading.bar == target else self._distance(x, swing_hand, target)
                )
                self._write_record(
                    xd,
                    k,
                    t_catch_s=reading.mode_start_s,
                    hand_error_m=error,
                    hand_speed_mps=reading.speed_at_close_mps,
                )
            if result and reading.mode == GripperMode.CLOSED and reading.bar == target:
                self._write_record(xd, k, status=SwingStatus.CAUGHT, jaw_work_j=reading.jaw_work_j)
                if k + 1 < self.num_swings:
                    self._begin_prepare(xd, t, x, k + 1, swing_hand)
                else:
                    L.write(xd, swing=k + 1)
                    self._hold_still(xd, t, x, Phase.DONE, swing_hand)
            elif result and reading.mode == GripperMode.CLOSED:  # on another bar: stop there
                self._fail(xd0, xd, k, t, x, hold)
            elif result and reading.mode == GripperMode.MISSED:
                self._miss(xd0, xd, k, t, x, hold)
            elif s.t_close_s < 0.0:  # no close command yet in this attempt
                t_catch = self._catch_time(inputs, k)
                if self._close_due(xd, tau, t_catch):
                    gap = inputs.catch_gap_m()
                    if math.isfinite(gap) and gap > sp.close_margin * self._capture_radius_m:
                        self._write_record(xd, k, early_misses=rec.early_misses + 1)
                        self._miss(xd0, xd, k, t, x, hold)
                    else:
                        L.write(xd, t_close_s=t)
                elif self._attempt_timed_out(xd, tau, t_catch, k):
                    self._miss(xd0, xd, k, t, x, hold)
            elif t - s.t_close_s > sp.close_lead_s + sp.catch_timeout_s:  # closed, but no result in time
                self._miss(xd0, xd, k, t, x, hold)
        return xd

    def _attempt_timed_out(self, xd, tau: float, t_catch: float, k: int) -> bool:
        """No close command in time: the first attempt by max(approach, T) + ``catch_timeout_s``, a retry
        ``retry_timeout_s`` after it began."""
        i, sp = self._i, self.sp
        return attempt_timed_out(
            xd[i["attempt"]], tau, t_catch, self._durations[k], sp.catch_timeout_s, xd[i["t_release_s"]],
            xd[i["t_attempt_s"]], sp.retry_timeout_s,
        )

    def _miss(self, xd0, xd, k: int, t: float, x, hold: int) -> None:
        """The current attempt missed: begin the next one (holding hand closed, swing gripper reopened), or
        after the last, fail (``xd0``: the state before this update)."""
        L = self.state_layout
        attempt = int(L.read(xd, "attempt"))
        if attempt < self.sp.max_attempts:
            L.write(xd, attempt=attempt + 1, t_attempt_s=t, t_close_s=-1.0)
            self._write_record(xd, k, attempts=attempt + 1)
        else:
            self._fail(xd0, xd, k, t, x, hold)

    def _fail(self, xd0, xd, k: int, t: float, x, hold: int) -> None:
        """The swing is missed for good: FAILED, the holding hand holds and the shoulders hold still."""
        self._write_record(xd, k, status=SwingStatus.MISSED)
        if SWING_RECORD.read(self.state_layout.read(xd, f"swing_{k}"), "t_catch_s") == 0.0:
            self._write_record(xd, k, t_catch_s=t, hand_error_m=self._distance(x, 1 - hold, k + 2))
        branch = self.reference_at(xd0, t)["q"]
        self._hold_still(xd, t, x, Phase.FAILED, hold, branch)

    def _distance(self, x_ladder, hand: int, bar: int) -> float:
        return float(np.hypot(*(hand_positions(self.robot, x_ladder)[hand] - self.bars[bar])))

    def _write_record(self, xd, k: int, **fields) -> None:
        SWING_RECORD.write(xd[self.state_layout.slice(f"swing_{k}")], **fields)

    # -- decoding ----------------------------------------------------------------------------------
    def records(self, xd) -> list[SwingRecord]:
        """The swings' records from a sequencer state."""
        out = []
        for k in range(self.num_swings):
            r = SWING_RECORD.view(self.state_layout.read(xd, f"swing_{k}"))
            out.append(
                SwingRecord(
                    k,
                    SwingStatus(int(r.status)),
                    r.t_release_s,
                    r.t_catch_s,
                    r.hand_error_m,
                    r.hand_speed_mps,
                    r.jaw_work_j,
                    int(r.attempts),
                    int(r.early_misses),
                )
            )
        return out

    def phase_of(self, xd) -> Phase:
        return Phase(int(self.state_layout.read(xd, "phase")))


class _PortInputs:
    """:class:`SequencerInputs` from a :class:`Sequencer`'s input ports in a context."""

    __slots__ = ("_system", "_context")

    def __init__(self, system: Sequencer, context):
        self._system, self._context = system, context

    def ladder_state(self) -> np.ndarray:
        return self._system._x.Eval(self._context)

    def gripper_state(self) -> np.ndarray:
        return self._system._g.Eval(self._context)

    def catch_time_s(self) -> float:
        return float(self._system._t_catch.Eval(self._context)[0])

    def catch_gap_m(self) -> float:
        gap = self._system._gap
        return float(gap.Eval(self._context)[0]) if gap.HasValue(self._context) else math.nan


class Sequencer(LeafSystem):
    """Sequencing of the swings along a ladder (see the module docstring).

    Input ports: ``ladder_state`` (10, physical), ``gripper_state`` (:data:`~.gripper.GRIPPER_STATE`),
    ``predicted_catch_time_s`` (1, s after the release: the swing controller's, or NaN for the plan's T),
    ``predicted_catch_gap_m`` (1, optional: the controller's predicted distance of the nearest approach,
    m; unconnected or NaN: no early miss report).

    Output ports (swing coordinates of the current role):
        ``swing_state`` (6): the state estimate x_hat, wrapped to the reference's branch;
        ``swing_clock`` (2): [swing index, time since its release (s)], index -1 outside swings;
        ``swing_active`` (1): 1 from the swing controller's first sample after the release to the catch;
        ``hold_active`` (1): 1 - swing_active, for the hold controller's ``active`` input (idle during a
        swing; at the catch its first sample is one period later, so the shoulders get no torque for one
        period, the hand already held);
        ``q_desired``, ``v_desired``, ``u_feedforward`` (2 each): the hold controller's references (the
        reposition move and hold torque while both hands hold; during a swing, when the hold controller
        idles, the plan's q with zero rate and torque);
        ``holding_hand`` (1); ``gripper_command`` (2: left, right); ``attempt`` (1: the current swing's
        catch attempt, from 1; for the swing controller's ``attempt`` input);
        ``signals``: all of these at once (layout ``_REFERENCE``; :func:`add_signal_demultiplexer` splits it
        into the ports above with a C++ Demultiplexer, which is what the traverse diagram uses);
        ``sequencer_state`` (the discrete state, ``state_layout``, for logs).

    Input ports:
        ``ladder_state``: the physical ladder state
        ``gripper_state``: the grippers' state (GRIPPER_STATE)
        ``predicted_catch_time_s``: s after the release: the swing controller's, or NaN for the plan's T
        ``predicted_catch_gap_m``: optional: the controller's predicted distance of the nearest approach (m);
            unconnected or NaN: no early miss report

    Output ports:
        ``signals``: all of these at once (split by add_signal_demultiplexer)
        ``q_desired``: the hold controller's reference angles (rad)
        ``v_desired``: its reference rates (rad/s)
        ``u_feedforward``: its feedforward torque (N m)
        ``swing_clock``: [swing index, time since its release (s)]; index -1 outside swings
        ``swing_active``: 1 from the swing controller's first sample after the release to the catch
        ``hold_active``: 1 - swing_active, for the hold controller's active input
        ``holding_hand``: the holding hand (LEFT or RIGHT)
        ``gripper_command``: left, right gripper commands
        ``attempt``: the current swing's catch attempt, from 1
        ``swing_state``: the state estimate x_hat in swing coordinates, wrapped to the reference's branch
        ``sequencer_state``: the discrete state (state_layout), for logs
    """

    def __init__(
        self,
        params: RobotParams,
        ladder: Ladder,
        plans,
        sequencer_params: SequencerParams | None = None,
        model_params: RobotParams | None = None,
    ):
        """``params``: the robot (geometry, capture radius); ``model_params``: the controller's nominal model
        for the hold torque (default ``params``)."""
        super().__init__()
        self.logic = SequenceLogic(params, ladder, plans, sequencer_params, model_params)
        self._i_hold = self.logic.state_layout.index("holding_hand")
        self._x = self.DeclareVectorInputPort("ladder_state", NUM_STATES)
        self._g = self.DeclareVectorInputPort("gripper_state", GRIPPER_STATE.size)
        self._t_catch = self.DeclareVectorInputPort("predicted_catch_time_s", 1)
        self._gap = self.DeclareVectorInputPort("predicted_catch_gap_m", 1)
        self._xd = self.DeclareDiscreteState(self.logic.default_state())
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.sp.period_s, 0.0, self._update)
        # The references are computed once per context change, as the ``signals`` port (Drake caches an output
        # port's value), which the other ports read.
        self._signals = self.DeclareVectorOutputPort(
            "signals",
            BasicVector(_REFERENCE.size),
            self._calc_signals,
            prerequisites_of_calc={self.xd_ticket(), self.time_ticket()},
        )
        deps = {self._signals.cache_entry().ticket()}
        for name, sl in _SIGNAL_SLICES.items():
            self.DeclareVectorOutputPort(
                name, BasicVector(sl.stop - sl.start), self._make_calc(sl), prerequisites_of_calc=deps
            )
        self.DeclareVectorOutputPort(
            "swing_state",
            BasicVector(6),
            self._calc_swing_state,
            prerequisites_of_calc={self.xd_ticket(), self._signals.cache_entry().ticket(), self._x.ticket()},
        )
        self.DeclareStateOutputPort("sequencer_state", self._xd)  # a copy of the state, computed in C++

    # -- the logic's facts, for the simulator and the results --------------------------------------
    @property
    def sp(self) -> SequencerParams:
        return self.logic.sp

    @property
    def plans(self) -> list:
        return self.logic.plans

    @property
    def state_layout(self) -> Layout:
        return self.logic.state_layout

    @property
    def num_swings(self) -> int:
        return self.logic.num_swings

    def reference_at(self, xd, t: float) -> dict[str, np.ndarray]:
        return self.logic.reference_at(xd, t)

    def records(self, xd) -> list[SwingRecord]:
        return self.logic.records(xd)

    def phase_of(self, xd) -> Phase:
        return self.logic.phase_of(xd)

    def state(self, context) -> np.ndarray:
        """The discrete state in ``context`` (this system's)."""
        return context.get_discrete_state(self._xd).get_value().copy()

    # -- ports and events --------------------------------------------------------------------------
    def _calc_signals(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        output.SetFromVector(self.logic.reference(xd, context.get_time()))

    def _make_calc(self, sl: slice):
        def calc(context, output):
            output.SetFromVector(self._signals.Eval(context)[sl])

        return calc

    def _calc_swing_state(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        q_ref = self._signals.Eval(context)[_REF_Q]
        output.SetFromVector(self.logic.swing_state(xd, self._x.Eval(context), q_ref))

    def _initialize(self, context, discrete_state) -> None:
        xd = self.logic.initialized(
            context.get_discrete_state(self._xd).get_value(), context.get_time(), self._x.Eval(context)
        )
        discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)

    def _update(self, context, discrete_state) -> None:
        xd = self.logic.update(
            context.get_discrete_state(self._xd).get_value(), context.get_time(), _PortInputs(self, context)
        )
        if xd is not None:
            discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)


def add_signal_demultiplexer(builder: DiagramBuilder, sequencer: Sequencer) -> dict[str, OutputPort]:
    """The sequencer's signal ports (:data:`SIGNAL_PORTS`) as outputs of one Drake ``Demultiplexer`` of its
    ``signals`` port: the same values, with one Python output computed per sample instead of eight.

    Returns name -> output port (each equal to ``sequencer.GetOutputPort(name)``).
    """
    cuts = sorted({0, _REFERENCE.size} | {b for sl in _SIGNAL_SLICES.values() for b in (sl.start, sl.stop)})
    demux = builder.AddNamedSystem(
        f"{sequencer.get_name()}_signals", Demultiplexer([int(n) for n in np.diff(cuts)])
    )
    builder.Connect(sequencer.GetOutputPort("signals"), demux.get_input_port())
    return {name: demux.get_output_port(cuts.index(sl.start)) for name, sl in _SIGNAL_SLICES.items()}
