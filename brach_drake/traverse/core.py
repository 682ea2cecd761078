"""The traverse's 1 kHz path in one system: sequencing, grippers, the swing and hold PIDs and the torque map.

:class:`TraverseCore` is the traverse diagram's default path (controller ``pid``, the true state, no
delay; :func:`~brach_drake.traverse.diagram.build_traverse_diagram`): what the reference composition of
systems (:class:`~.sequencer.Sequencer`, :class:`~.gripper.Grippers`, the chain's
:class:`~brach_drake.control.reference.SwingReference` and :class:`~brach_drake.control.pid.CascadedPid`,
the hold :class:`~brach_drake.control.pid.CascadedPid`, :class:`~.diagram.SwingTorqueMap`) computes in
about a dozen Python calls per sample, it computes in one periodic update with the same logic
(:class:`~.sequencer.SequenceLogic`, :class:`~.gripper.GripperLogic`, :func:`~brach_drake.control.pid.
law_sample`, ``ReferenceTrajectories.at``), and its outputs are state output ports (copied in C++):

* at the sample t_k every part reads the state before the sample, as the reference composition's
  simultaneous discrete updates do: the sequencer's references of (state, t_k), the swing state of the
  ladder state re-rooted at the holding hand and wrapped to the reference, both PIDs, the grippers'
  step under the sequencer's commands, the sequencer's decision;
* the torque map is direct feedthrough in the reference composition: the plant's step at t_(k+1) applies
  the torque of the PIDs' state after t_k, selected by the sequencer's state after t_k at t_(k+1). So the
  update at t_k stores that physical torque as the state ``u``, what the plant reads until t_(k+1)'s step.

``tests/test_traverse_core.py`` checks the two paths sample for sample.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.all import BasicVector, EventStatus, LeafSystem

from ..control.pid import PID_STATE, CascadedPidParams, law_constants, law_sample
from ..control.reference import SWING_CLOCK
from ..layout import SWING_STATE
from ..params import Ladder, RobotParams
from .gripper import HOLDS_CHANGED, GripperLogic, GripperParams
from .plant import JAW_FORCES, LEFT, NUM_STATES, RIGHT, swing_torque_to_actuation
from .sequencer import (
    _EPS_S,
    _R_CLOCK_INDEX,
    _R_CLOCK_TIME,
    _R_CMD,
    _R_HOLD_ACTIVE,
    _R_U,
    _R_V,
    _REF_Q,
    Phase,
    SequenceLogic,
    SequencerParams,
    SwingRecord,
)

__all__ = ["TraverseCore"]

_PID = PID_STATE.size
_SWING_PID, _HOLD_PID = slice(0, _PID), slice(_PID, 2 * _PID)  # the two laws' states in one vector
_ACTUATED = SWING_STATE.slice("q_actuated")  # q2, q3: the same rows of q as of x
_SWING_SIGNALS = ("q", "v", "u")  # the swing references the PID reads (ReferenceTrajectories.at)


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
        ``ladder_state``: the physical ladder state (LADDER_STATE)

    Output ports:
        ``u``: the physical shoulder torques [left, right] (N m) the plant applies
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
        self._initial_holds = self.grippers.check_holds(initial_holds)
        self._swing_law, self._hold_law = law_constants(swing_pid), law_constants(hold_pid)
        layout = self.sequence.state_layout
        self._i_phase, self._i_hold, self._i_release = (
            layout.index(f) for f in ("phase", "holding_hand", "t_release_s")
        )
        self._x = self.DeclareVectorInputPort("ladder_state", NUM_STATES)
        self._seq = self.DeclareDiscreteState(self.sequence.default_state())
        self._grip = self.DeclareDiscreteState(self.grippers.initial_state(self._initial_holds))
        self._forces = self.DeclareDiscreteState(JAW_FORCES.size)
        self._pid = self.DeclareDiscreteState(2 * _PID)
        self._u = self.DeclareDiscreteState(2)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._u)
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

    # -- outputs -----------------------------------------------------------------------------------
    def _calc_holds(self, context, output) -> None:
        output.SetFromVector(self.grippers.holds(context.get_discrete_state(self._grip).get_value()))

    def _calc_swing_clock(self, context, output) -> None:
        ref = self.sequence.reference(context.get_discrete_state(self._seq).get_value(), context.get_time())
        output.SetFromVector(ref[[_R_CLOCK_INDEX, _R_CLOCK_TIME]])

    # -- events ------------------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        seq = self.sequence.initialized(
            context.get_discrete_state(self._seq).get_value(), context.get_time(), self._x.Eval(context)
        )
        discrete_state.get_mutable_vector(self._seq).SetFromVector(seq)
        discrete_state.get_mutable_vector(self._grip).SetFromVector(
            self.grippers.initial_state(self._initial_holds)
        )
        discrete_state.get_mutable_vector(self._forces).SetZero()
        # a new plant context has every hold constraint active: the initial holds must be applied
        return EventStatus.ReachedTermination(self, HOLDS_CHANGED)

    def _update(self, context, discrete_state):
        t = context.get_time()
        x = self._x.Eval(context)
        s0 = context.get_discrete_state(self._seq).get_value()
        g0 = context.get_discrete_state(self._grip).get_value()
        p0 = context.get_discrete_state(self._pid).get_value()
        ref = self.sequence.reference(s0, t)
        x_sw = self.sequence.swing_state(s0, x, ref[_REF_Q])
        pid = np.zeros(2 * _PID)  # an idle law: memory reset, zero torque
        k = ref[_R_CLOCK_INDEX]
        if k >= 0:  # the swing controller: the active swing's references (control.reference)
            r = self.sequence.refs[int(round(k))].at(ref[_R_CLOCK_TIME], _SWING_SIGNALS)
            law_sample(
                self._swing_law, r["q"][_ACTUATED], r["v"][_ACTUATED], x_sw, r["u"], r["u"], p0[_SWING_PID],
                pid[_SWING_PID],
            )
        if ref[_R_HOLD_ACTIVE] >= 0.5:
            u_ff = ref[_R_U]
            law_sample(
                self._hold_law, ref[_REF_Q][_ACTUATED], ref[_R_V][_ACTUATED], x_sw, u_ff, u_ff, p0[_HOLD_PID],
                pid[_HOLD_PID],
            )
        discrete_state.get_mutable_vector(self._pid).SetFromVector(pid)
        s1 = self.sequence.update(s0, t, _Inputs(x, g0))
        if s1 is not None:
            discrete_state.get_mutable_vector(self._seq).SetFromVector(s1)
        else:
            s1 = s0
        # the torque the plant applies from the next sample on (SwingTorqueMap of the state after this one)
        tau = t + self.period_s - s1[self._i_release]
        active = s1[self._i_phase] == Phase.SWING and tau >= self.period_s - _EPS_S
        law = pid[_SWING_PID] if active else pid[_HOLD_PID]
        hand = LEFT if s1[self._i_hold] < 0.5 else RIGHT
        discrete_state.get_mutable_vector(self._u).SetFromVector(
            swing_torque_to_actuation(PID_STATE.read(law, "torque"), hand)
        )
        g1 = self.grippers.step(g0, ref[_R_CMD], t, lambda: x)
        if g1 is None:
            return EventStatus.Succeeded()
        discrete_state.get_mutable_vector(self._grip).SetFromVector(g1)
        discrete_state.get_mutable_vector(self._forces).SetFromVector(self.grippers.jaw_forces(g1))
        if self.grippers.holds(g1) != self.grippers.holds(g0):
            return EventStatus.ReachedTermination(self, HOLDS_CHANGED)
        return EventStatus.Succeeded()

