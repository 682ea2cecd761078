"""The traverse's 1 kHz path in one system: sequencing, grippers, the swing and hold PIDs and the torque map.

:class:`TraverseCore` is the traverse diagram's default path (controller ``pid``, the true state, no
delay, the plant stepping once per sample: ``TraverseOptions.runs_fused``;
:func:`~brach_drake.traverse.diagram.build_traverse_diagram`). What the reference composition of
systems (:class:`~.sequencer.Sequencer`, :class:`~.gripper.Grippers`, the chain's
:class:`~brach_drake.control.reference.SwingReference` and :class:`~brach_drake.control.pid.CascadedPid`,
the hold :class:`~brach_drake.control.pid.CascadedPid`, :class:`~.diagram.SwingTorqueMap`) computes in
about ten Python calls per sample, it computes in one periodic update with the same logic and the same
compiled kernels: the sequencer's references (``sequencer.reference_kernel``) and its check for a
decision (``sequencer.decision_due``), the PID law (``control.pid``'s kernel), the grippers' idle
check (``gripper.busy_hands``), and, only when one is due, the sequencer's decision and the
grippers' step in Python (:class:`~.sequencer.SequenceLogic`, :class:`~.gripper.GripperLogic`). Its
outputs are state output ports (copied in C++):

* at the sample t_k every part reads what the reference composition's simultaneous discrete updates read:
  the state of each part before the sample, and the ladder state (the plant's step is an unrestricted
  update, which Drake runs before the discrete ones: that is the state after its step at t_k);
* the torque map is direct feedthrough in the reference composition: the plant's step at t_(k+1) applies
  the torque of the PIDs' state after t_k, selected by the sequencer's state after t_k at t_(k+1). So the
  update at t_k stores that torque as the state ``u`` (physical, for the logs) and ``actuation`` (the
  plant's labels of the root; the simulator relabels it when it re-roots the plant,
  :meth:`TraverseCore.relabel`).

``tests/test_traverse_core.py`` checks the two paths sample for sample, to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.all import BasicVector, EventStatus, LeafSystem

from ..control.pid import PID_STATE, CascadedPidParams, law_constants, law_sample_ff_kernel
from ..control.reference import SWING_CLOCK
from ..layout import SWING_STATE
from ..params import Ladder, RobotParams
from .gripper import HOLDS_CHANGED, GripperLogic, GripperParams, busy_hands
from .plant import (
    JAW_FORCES,
    LADDER_STATE,
    LEFT,
    NUM_STATES,
    RIGHT,
    plant_actuation,
    reroot_kernel,
    reroot_state,
)
from .sequencer import (
    _EPS_S,
    _K_CMD,
    _R_CLOCK_INDEX,
    _R_CLOCK_TIME,
    _R_CMD,
    _R_HOLD,
    _R_HOLD_ACTIVE,
    _R_U,
    _R_V,
    _REF_Q,
    _S_HOLD,
    _S_PHASE,
    _S_RELEASE,
    _T_U,
    _T_V,
    REFERENCE_SIZE,
    Phase,
    SequenceLogic,
    SequencerParams,
    SwingRecord,
    compiled_entry,
    decision_due,
    plan_sample,
    reference_kernel,
)

__all__ = ["TraverseCore"]

_PID = PID_STATE.size
_ACTUATED = SWING_STATE.slice("q_actuated")  # q2, q3: the same rows of q as of x


class _Inputs:
    """The sequencer's inputs in the core: the ladder state and the grippers' state before the sample, no
    controller prediction (``pid`` closes at the plan's T)."""

    __slots__ = ("_x", "_g")

    def __init__(self, x, g):
        self._x, self._g = x, g

    def ladder_state(self) -> np.ndarray:
        return self._x

    def gripper_state(self) -> np.ndarray:
        return self._g

    def catch_time_s(self) -> float:
        return math.nan

    def catch_gap_m(self) -> float:
        return math.nan


class TraverseCore(LeafSystem):
    """Sequencer, grippers, swing and hold cascaded PIDs and torque map of a traverse in one system (module
    docstring).

    Input ports:
        ``plant_state``: the ladder plant's state (rooted at ``root``)
        ``root``: the hand the plant is rooted at (the ladder interface's ``root``)

    Output ports:
        ``ladder_state``: the physical ladder state this system's last update saw (LADDER_STATE; the
            plant's state since, up to the update: the logs' ``ladder_state``)
        ``u``: the physical shoulder torques [left, right] (N m) the plant applies
        ``actuation``: the same in the plant's labels (``plant.plant_actuation`` of the root), for its
            actuation input
        ``jaw_forces``: the grippers' jaw forces (JAW_FORCES)
        ``holds``: the bar each hand holds (CLOSED), -1 for none (the simulator applies them)
        ``gripper_state``: the grippers' state (GRIPPER_STATE)
        ``sequencer_state``: the sequencer's state (``state_layout``)
        ``pid_state``: the swing PID's then the hold PID's state (PID_STATE each)
        ``swing_clock``: [swing index, time since its release (s)]; index -1 outside swings
    """

    def __init__(
        self,
        params: RobotParams,
        ladder: Ladder,
        plans,
        sequencer_params: SequencerParams,
        gripper_params: GripperParams,
        initial_holds,
        swing_pid: CascadedPidParams,
        hold_pid: CascadedPidParams,
        model_params: RobotParams | None = None,
    ):
        """``params``: the plant's robot; ``model_params``: the controllers' nominal model (default
        ``params``); ``initial_holds``: the bars held at the start (left, right; -1 none)."""
        super().__init__()
        self.sequence = SequenceLogic(params, ladder, plans, sequencer_params, model_params)
        self.grippers = GripperLogic(params, ladder.bar_positions, gripper_params)
        period = self.sequence.sp.period_s
        for name, value in (
            ("gripper_params.period_s", self.grippers.gripper_params.period_s),
            ("swing_pid.period_s", swing_pid.period_s),
            ("hold_pid.period_s", hold_pid.period_s),
        ):
            if value != period:
                raise ValueError(
                    f"TraverseCore: {name} = {value!r} s: must equal the sequencer's period_s = {period!r} s "
                    "(one update runs them all)"
                )
        if not (swing_pid.feedforward and hold_pid.feedforward):
            raise ValueError(
                "TraverseCore: swing_pid and hold_pid must feed the torque forward (feedforward=True)"
            )
        self.period_s = period
        self._params, self._arm_length_m = params, params.arm_length_m
        self._initial_holds = self.grippers.check_holds(initial_holds)
        # _laws_kernel's arguments before (x, ref, pid0, pid, g0, s0, t, u); the kernels are bound at the
        # first sample
        table = self.sequence.table
        self._arguments = (
            table.breaks, table.coefficients, table.pieces, law_constants(swing_pid), law_constants(hold_pid),
            *self.sequence.decision_arguments,
        )
        self._reference = self._laws = None
        self._ref = np.empty(REFERENCE_SIZE)
        self._plant_state = self.DeclareVectorInputPort("plant_state", NUM_STATES)
        # the physical ladder state of the plant's state (LadderInterface's ``ladder_state``, computed here
        # so that no Python output runs per sample): what this update saw, for the logs
        self._ladder = self.DeclareDiscreteState(NUM_STATES)
        self._seq = self.DeclareDiscreteState(self.sequence.default_state())
        self._grip = self.DeclareDiscreteState(self.grippers.initial_state(self._initial_holds))
        self._forces = self.DeclareDiscreteState(JAW_FORCES.size)
        self._pid = self.DeclareDiscreteState(2 * _PID)
        self._u = self.DeclareDiscreteState(2)
        self._root = self.DeclareVectorInputPort("root", 1)
        # the plant's actuation (its labels) of u and the root: kept so by the update and by relabel()
        self._actuation = self.DeclareDiscreteState(2)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("ladder_state", self._ladder)
        self.DeclareStateOutputPort("actuation", self._actuation)
        self.DeclareStateOutputPort("jaw_forces", self._forces)
        self.DeclareVectorOutputPort(
            "holds", BasicVector(2), self._calc_holds, prerequisites_of_calc={self.xd_ticket()}
        )
        self.DeclareStateOutputPort("gripper_state", self._grip)
        self.DeclareStateOutputPort("sequencer_state", self._seq)
        self.DeclareStateOutputPort("pid_state", self._pid)
        self.DeclareVectorOutputPort(
            "swing_clock",
            BasicVector(SWING_CLOCK.size),
            self._calc_swing_clock,
            prerequisites_of_calc={self.xd_ticket(), self.time_ticket()},
        )

    # -- the sequencer's facts, for the simulator and the results ----------------------------------
    @property
    def sp(self) -> SequencerParams:
        return self.sequence.sp

    @property
    def plans(self) -> list:
        return self.sequence.plans

    def state(self, context) -> np.ndarray:
        """The sequencer's discrete state in ``context`` (this system's)."""
        return context.get_discrete_state(self._seq).get_value().copy()

    def records(self, xd) -> list[SwingRecord]:
        return self.sequence.records(xd)

    def phase_of(self, xd) -> Phase:
        return self.sequence.phase_of(xd)

    def _ladder_state(self, context) -> np.ndarray:
        root = LEFT if self._root.Eval(context)[0] < 0.5 else RIGHT
        x = self._plant_state.Eval(context)
        return np.array(x, float) if root == LEFT else reroot_state(self._params, x)

    def relabel(self, root_context, root: int) -> None:
        """After the plant was re-rooted at ``root`` (between updates, by the simulator): the actuation in the
        new labels (a system cannot see another's state change outside an update)."""
        context = self.GetMyMutableContextFromRoot(root_context)
        u = context.get_discrete_state(self._u).get_value()
        context.get_mutable_discrete_state(self._actuation).SetFromVector(plant_actuation(u, root))

    # -- outputs -----------------------------------------------------------------------------------
    def _calc_holds(self, context, output) -> None:
        output.SetFromVector(self.grippers.holds(context.get_discrete_state(self._grip).get_value()))

    def _calc_swing_clock(self, context, output) -> None:
        ref = self.sequence.reference(context.get_discrete_state(self._seq).get_value(), context.get_time())
        output.SetFromVector(ref[[_R_CLOCK_INDEX, _R_CLOCK_TIME]])

    # -- events ------------------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        seq = self.sequence.initialized(
            context.get_discrete_state(self._seq).get_value(), context.get_time(), self._ladder_state(context)
        )
        discrete_state.get_mutable_vector(self._ladder).SetFromVector(self._ladder_state(context))
        discrete_state.get_mutable_vector(self._seq).SetFromVector(seq)
        discrete_state.get_mutable_vector(self._grip).SetFromVector(
            self.grippers.initial_state(self._initial_holds)
        )
        discrete_state.get_mutable_vector(self._forces).SetZero()
        # a new plant context has every hold constraint active: the initial holds must be applied
        return EventStatus.ReachedTermination(self, HOLDS_CHANGED)

    def _update(self, context, discrete_state):
        t = context.get_time()
        x = discrete_state.get_mutable_vector(self._ladder).get_mutable_value()
        plant_x = self._plant_state.Eval(context)
        if self._root.Eval(context)[0] < 0.5:  # LadderInterface's ladder_state (reroot_state for RIGHT)
            x[:] = plant_x
        else:
            reroot_kernel(self._arm_length_m, plant_x, x)
        s0 = context.get_discrete_state(self._seq).get_value()
        g0 = context.get_discrete_state(self._grip).get_value()
        pid0 = context.get_discrete_state(self._pid).get_value()
        pid = discrete_state.get_mutable_vector(self._pid).get_mutable_value()
        u = discrete_state.get_mutable_vector(self._u).get_mutable_value()
        ref = self._ref  # scratch: the sequencer's references of this sample
        if self._reference is None:  # bound at the first sample, to the types of Drake's vectors
            self._reference = compiled_entry(reference_kernel, *self.sequence.reference_arguments, s0, t, ref)
            self._laws = compiled_entry(_laws_kernel, *self._arguments, x, ref, pid0, pid, g0, s0, t, u)
        if self._reference(*self.sequence.reference_arguments, s0, t, ref):
            self.sequence.write_hold_torque(ref)
        flags = self._laws(*self._arguments, x, ref, pid0, pid, g0, s0, t, u)
        s1 = self.sequence.update(s0, t, _Inputs(x, g0)) if flags & _DECISION_DUE else None
        if s1 is not None:  # a decision: the torque map follows the new state
            discrete_state.get_mutable_vector(self._seq).SetFromVector(s1)
            _torque_next(pid, s1[_S_PHASE], s1[_S_HOLD], s1[_S_RELEASE], t, self.period_s, u)
        xa = discrete_state.get_mutable_vector(self._actuation).get_mutable_value()
        if self._root.Eval(context)[0] < 0.5:  # plant.plant_actuation
            xa[0], xa[1] = u[0], u[1]
        else:
            xa[0], xa[1] = -u[1], -u[0]
        if not flags & _GRIPPERS_BUSY:
            return None  # the grippers: nothing moves (the common case)
        g1 = self.grippers.step(g0, ref[_R_CMD], t, lambda: x)
        if g1 is None:
            return None
        discrete_state.get_mutable_vector(self._grip).SetFromVector(g1)
        discrete_state.get_mutable_vector(self._forces).SetFromVector(self.grippers.jaw_forces(g1))
        if self.grippers.holds(g1) != self.grippers.holds(g0):
            return EventStatus.ReachedTermination(self, HOLDS_CHANGED)
        return EventStatus.Succeeded()


# indices the kernel reads (numba takes module-level ints as constants)
_K_QS, _K_VS = LADDER_STATE.slice("q_swing").start, LADDER_STATE.slice("v_swing").start
_K_REF_Q, _K_REF_V, _K_REF_U, _K_REF_U_END = _REF_Q.start, _R_V.start, _R_U.start, _R_U.stop
_K_QA, _K_QA_END = _ACTUATED.start, _ACTUATED.stop
_K_TORQUE = PID_STATE.slice("torque").start
_K_CMD_END = _R_CMD.stop
_GRIPPERS_BUSY, _DECISION_DUE = 1, 2  # the laws kernel's flags
_PHASE_SWING, _HAND_RIGHT = int(Phase.SWING), RIGHT
_TWO_PI = 2.0 * np.pi


@njit(cache=True)
def _torque_next(pid, phase, hold, t_release, t, period, u):
    """SwingTorqueMap at the next sample ``t + period`` of the sequencer's state (``phase``, ``hold``,
    ``t_release``) after this one, into ``u``: the swing law from its first sample after the release, else
    the hold law (``pid``: both laws' states), mapped to the physical shoulders
    (``plant.swing_torque_to_actuation``)."""
    active = phase == _PHASE_SWING and t + period - t_release >= period - _EPS_S
    k = _K_TORQUE if active else pid.size // 2 + _K_TORQUE
    if hold < 0.5:
        u[0], u[1] = pid[k], pid[k + 1]
    else:
        u[0], u[1] = -pid[k + 1], -pid[k]


@njit(cache=True)
def _laws_kernel(breaks, coefficients, pieces, swing_law, hold_law, durations, reposition_s, hold_s,
                 close_lead_s, catch_timeout_s, period, retry_timeout_s, x, ref, pid0, pid, g0, s0, t,
                 u):  # fmt: skip
    """The sample's laws (module docstring) on the sequencer's references ``ref``: the swing state
    (``plant.swing_state``: the holding hand's coordinates of the ladder state ``x``, swap_roles for the
    right hand, wrapped to the reference's q), the swing and hold laws (idle: zero) on their states ``pid0``
    into ``pid``, and the torque from the next sample on into ``u`` (:func:`_torque_next`, for the
    sequencer's state ``s0``: the caller redoes it if the sequencer decides). Returns whether the grippers'
    state ``g0`` may change in this sample (``gripper.busy_hands`` under the references' command)."""
    xs = np.empty(6)
    q0, q1, q2 = x[_K_QS], x[_K_QS + 1], x[_K_QS + 2]
    v0, v1, v2 = x[_K_VS], x[_K_VS + 1], x[_K_VS + 2]
    if ref[_R_HOLD] == _HAND_RIGHT:  # swap_roles, in its order of operations
        q0, q1, q2, v0, v1, v2 = q0 + q1 + q2, -q2, -q1, v0 + v1 + v2, -v2, -v1
    xs[0], xs[1], xs[2], xs[3], xs[4], xs[5] = q0, q1, q2, v0, v1, v2
    for i in range(3):  # kinematics.wrap_to_branch
        xs[i] = xs[i] - _TWO_PI * np.rint((xs[i] - ref[_K_REF_Q + i]) / _TWO_PI)
    n = pid.size // 2
    if ref[_R_CLOCK_INDEX] >= 0:  # the swing law on the active swing's references (ReferenceTrajectories.at)
        k = int(round(ref[_R_CLOCK_INDEX]))
        tau = ref[_R_CLOCK_TIME]
        tc = min(max(tau, 0.0), durations[k])
        rate = 1.0 if 0.0 <= tau <= durations[k] else 0.0  # a clamped reference is at rest
        v_d, u_d = np.empty(3), np.empty(2)
        plan_sample(breaks, coefficients, pieces, k, tc, _T_V, 3, v_d)
        plan_sample(breaks, coefficients, pieces, k, tc, _T_U, 2, u_d)
        for i in range(3):
            v_d[i] = rate * v_d[i]
        law_sample_ff_kernel(*swing_law, ref[_K_REF_Q + _K_QA:_K_REF_Q + _K_QA_END], v_d[_K_QA:_K_QA_END],
                             xs, u_d, pid0[:n], pid[:n])  # fmt: skip
    else:
        pid[:n] = 0.0
    if ref[_R_HOLD_ACTIVE] >= 0.5:
        law_sample_ff_kernel(*hold_law, ref[_K_REF_Q + _K_QA:_K_REF_Q + _K_QA_END],
                             ref[_K_REF_V + _K_QA:_K_REF_V + _K_QA_END], xs, ref[_K_REF_U:_K_REF_U_END],
                             pid0[n:], pid[n:])  # fmt: skip
    else:
        pid[n:] = 0.0
    _torque_next(pid, s0[_S_PHASE], s0[_S_HOLD], s0[_S_RELEASE], t, period, u)
    left, right = busy_hands(g0, ref[_K_CMD:_K_CMD_END])
    due = decision_due(s0, t, g0, math.nan, durations, reposition_s, hold_s, close_lead_s, catch_timeout_s,
                       period, retry_timeout_s)  # fmt: skip
    return (_GRIPPERS_BUSY if left or right else 0) | (_DECISION_DUE if due else 0)
