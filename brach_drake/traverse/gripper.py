"""Gripper-contact logic: each hand's gripper is open, closing, seating, closed on a bar, or has missed.

Modes of one gripper (:class:`GripperMode`) and their transitions, evaluated at every sample (``period_s``):

* OPEN --close command--> CLOSING. The servo takes ``closing_time_s`` (the paper's 0.1 s) to close.
* CLOSING --closing done--> if the gripper centre is within ``capture_radius_m`` of a bar's axis, the jaws
  have the bar: SEATING (or CLOSED directly if it is already seated); otherwise MISSED (the jaws closed on
  nothing; the hand stays free).
* SEATING: the jaws draw the hand's centre onto the bar axis with a force-limited spring-damper (their last
  bit of travel), until the gap is below ``seat_tolerance_m`` (or ``max_seating_time_s`` passed): CLOSED.
* CLOSED: the hold is a SAP ball constraint of the plant (:mod:`brach_drake.traverse.plant`): the centre stays
  on the bar's axis, rotation about the bar (the passive wrist q1) is free. Engaging it is an inelastic impact
  solved by the plant's contact solver: the hand's velocity relative to the bar is removed by the
  constraint impulse, and the energy lost is that of a plastic impact (tested against the closed form).
* any mode --open command--> OPEN (release; opening is taken as instantaneous).

Why the seating stage: the plant's near-rigid constraint removes any position error within about one time
step, so switching it on with the hand 2 cm from the bar would fling the robot (a transient of joules of
kinetic energy, measured) instead of drawing it in. The jaws' force is bounded (``jaw_force_limit_n``); it is
computed at each sample and held until the next (zero-order hold), so its work over a sample is exactly
F . (p(t + period) - p(t)) at any plant step, and the accumulated ``jaw_work`` (a field of the state,
:data:`GRIPPER_STATE`) closes the energy audit of a catch.

Switching the plant's constraints: the grippers' ``holds`` output says which bar each hand must hold. A
system cannot write another system's context (Drake issue 20571), so the update that changes ``holds``
(and the initialization event, which sets the initial holds) returns ``ReachedTermination``; the
traverse simulator (:mod:`brach_drake.traverse.simulator`) applies the new holds to the plant's context
and resumes; the plant's next step uses the new holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.all import BasicVector, DiagramBuilder, EventStatus, LeafSystem

from ..gripper_mode import GripperMode
from ..layout import Layout
from ..params import RobotParams, check_positive
from .plant import (
    DEFAULT_TIME_STEP_S,
    JAW_FORCES,
    NUM_STATES,
    LadderPlant,
    add_ladder_plant,
    hand_positions,
    hand_velocities,
)


@dataclass(frozen=True)
class GripperParams:
    """Timing, capture geometry and jaw model of the two (identical) grippers.

    Attributes:
        closing_time_s: servo closing time (paper: 0.1 s).
        capture_radius_m: largest gripper-centre-to-bar-axis distance at the end of closing that still
            catches; None: the robot's ``capture_radius_m``.
        seat_tolerance_m: gap below which a seating hand is taken as on the axis and the hold engages.
        max_seating_time_s: the hold engages at the latest this long after closing finished.
        jaw_stiffness_npm, jaw_damping_nspm, jaw_force_limit_n: the jaws' spring-damper while seating.
        period_s: sample period of the logic (s).
    """

    closing_time_s: float = 0.1
    capture_radius_m: float | None = None
    seat_tolerance_m: float = 2e-3
    max_seating_time_s: float = 0.1
    jaw_stiffness_npm: float = 5e4
    jaw_damping_nspm: float = 60.0
    jaw_force_limit_n: float = 80.0
    period_s: float = 1e-3

    def __post_init__(self) -> None:
        for name in (
            "closing_time_s",
            "seat_tolerance_m",
            "max_seating_time_s",
            "jaw_stiffness_npm",
            "jaw_damping_nspm",
            "jaw_force_limit_n",
            "period_s",
        ):
            check_positive("GripperParams", name, getattr(self, name))
        r = self.capture_radius_m
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(
                f"GripperParams.capture_radius_m = {r!r}: must be > 0 m, or None for the robot's"
            )

    def radius(self, params: RobotParams) -> float:
        return params.capture_radius_m if self.capture_radius_m is None else float(self.capture_radius_m)


GRIPPER = Layout(
    "Gripper",
    mode=1,  # GripperMode
    mode_start_s=1,  # time the mode began (s)
    bar=1,  # bar index, -1 none
    gap_at_close_m=1,  # gripper-centre-to-bar distance at the end of closing (m)
    speed_at_close_mps=1,  # hand speed at the end of closing (m/s)
    jaw_work_j=1,  # work of the jaws on the robot in the current grasp, from its close command (J)
    jaw_force=2,  # world (x, z) jaw force held until the next sample (N)
    hand_at_sample=2,  # the hand's position at the last sample (m), for the work
)
"""Layout of one gripper's state."""
GRIPPER_STATE = Layout("GripperState", left=GRIPPER.size, right=GRIPPER.size)
"""Layout of the grippers' discrete state and ``gripper_state`` output: [left gripper, right gripper]."""
_HANDS = GRIPPER_STATE.fields
# absolute indices into GRIPPER_STATE, per hand, for the checks made at every sample
_MODE = [GRIPPER_STATE.slice(hand).start + GRIPPER.index("mode") for hand in _HANDS]
# the modes as plain numbers for the per-sample check (an enum's attribute lookup costs more than the check)
_OPEN_MODE = int(GripperMode.OPEN)
_HELD_MODES = (int(GripperMode.CLOSED), int(GripperMode.MISSED))
_BAR = [GRIPPER_STATE.slice(hand).start + GRIPPER.index("bar") for hand in _HANDS]
_JAW_FORCE = [
    slice(i, i + 2) for i in (GRIPPER_STATE.slice(h).start + GRIPPER.slice("jaw_force").start for h in _HANDS)
]
_EPS_S = 1e-9  # tolerance of time comparisons (s)


@dataclass(frozen=True)
class GripperReading:
    """One gripper's state, decoded."""

    mode: GripperMode
    mode_start_s: float
    bar: int
    gap_at_close_m: float
    speed_at_close_mps: float
    jaw_work_j: float

    @classmethod
    def of(cls, gripper_state, hand: int) -> GripperReading:
        g = GRIPPER.view(GRIPPER_STATE.read(gripper_state, _HANDS[hand]))
        return cls(
            GripperMode(int(round(g.mode))),
            g.mode_start_s,
            int(round(g.bar)),
            g.gap_at_close_m,
            g.speed_at_close_mps,
            g.jaw_work_j,
        )


_K_MODE = tuple(_MODE)  # as constants for the compiled check
_K_JAW_FORCE = tuple(sl.start for sl in _JAW_FORCE)


@njit(cache=True)
def busy_hands(xd, cmd):
    """Per hand (left, right), whether the grippers' state ``xd`` (:data:`GRIPPER_STATE`) can change in a
    sample under the commands ``cmd`` (> 0.5 close): a jaw force acts, or a transition is possible (open
    and commanded closed, or closing, seating, or held and commanded open). Not busy: nothing to do."""
    busy = [False, False]
    for h in range(2):
        mode, f = xd[_K_MODE[h]], _K_JAW_FORCE[h]
        close = cmd[h] > 0.5
        held = mode == _HELD_MODES[0] or mode == _HELD_MODES[1]
        steady = (not close and mode == _OPEN_MODE) or (close and held)
        busy[h] = xd[f] != 0.0 or xd[f + 1] != 0.0 or not steady
    return busy[0], busy[1]


class GripperLogic:
    """The two grippers' logic on plain values (module docstring): :class:`Grippers` is it as a Drake
    system; the traverse's fused 1 kHz core (:class:`~brach_drake.traverse.core.TraverseCore`) runs it in
    its one update."""

    def __init__(self, params: RobotParams, bar_positions, gripper_params: GripperParams | None = None):
        self.gripper_params = gripper_params or GripperParams()
        if not isinstance(self.gripper_params, GripperParams):
            raise ValueError(f"Grippers(params={gripper_params!r}): params must be a GripperParams")
        self.robot = params
        self.bars = np.array(bar_positions, float)
        self._radius = self.gripper_params.radius(self.robot)

    def check_holds(self, holds) -> np.ndarray:
        holds = np.asarray(holds, float)
        if holds.shape != (2,):
            raise ValueError(f"holds = {holds!r}: need (bar of the left hand, bar of the right hand)")
        for h, bar in enumerate(holds):
            if not (bar == int(bar) and -1 <= bar < len(self.bars)):
                raise ValueError(
                    f"holds[{h}] = {bar:g}: must be -1 (none) or a bar index 0..{len(self.bars) - 1}"
                )
        return holds

    def initial_state(self, holds) -> np.ndarray:
        """The state with each hand CLOSED on ``holds[h]`` (bar index) or OPEN (-1)."""
        holds = self.check_holds(holds)
        return np.concatenate(
            [
                GRIPPER.zeros(mode=GripperMode.CLOSED if bar >= 0 else GripperMode.OPEN, bar=bar)
                for bar in holds
            ]
        )

    def nearest_bar(self, p) -> tuple[int, float]:
        d = np.hypot(*(self.bars - np.asarray(p, float)).T)
        i = int(np.argmin(d))
        return i, float(d[i])

    def _jaw_force(self, mode: int, bar: int, p, v) -> np.ndarray:
        if mode != GripperMode.SEATING or bar < 0:
            return np.zeros(2)
        g = self.gripper_params
        f = -g.jaw_stiffness_npm * (p - self.bars[bar]) - g.jaw_damping_nspm * v
        n = float(np.hypot(*f))
        return f if n <= g.jaw_force_limit_n else f * (g.jaw_force_limit_n / n)

    def step(self, xd0, cmd, t: float, ladder_state) -> np.ndarray | None:
        """One sample at ``t`` from the state ``xd0`` under the commands ``cmd`` (2): the new state, or None
        if nothing moves (no jaw force, no transition; the common case). ``ladder_state()`` returns the
        physical ladder state (called only if needed)."""
        busy = busy_hands(np.asarray(xd0, float), np.asarray(cmd, float))
        if not any(busy):
            return None
        g = self.gripper_params
        xd = np.array(xd0, float)
        x = ladder_state()
        P, V = hand_positions(self.robot, x), hand_velocities(self.robot, x)
        for h, hand in enumerate(_HANDS):
            if not busy[h]:
                continue
            gh = xd[GRIPPER_STATE.slice(hand)]  # a view: writes go to xd
            mode, bar = int(round(GRIPPER.read(gh, "mode"))), int(round(GRIPPER.read(gh, "bar")))
            # the jaw force held over the last sample did work F . (p_now - p_then), exactly
            work = float(GRIPPER.read(gh, "jaw_force") @ (P[h] - GRIPPER.read(gh, "hand_at_sample")))
            GRIPPER.write(gh, jaw_work_j=GRIPPER.read(gh, "jaw_work_j") + work, hand_at_sample=P[h])
            if cmd[h] <= 0.5:
                if mode != GripperMode.OPEN:
                    GRIPPER.write(gh, mode=GripperMode.OPEN, mode_start_s=t, bar=-1)
            elif mode == GripperMode.OPEN:  # a new grasp: its jaw work starts from zero
                GRIPPER.write(gh, mode=GripperMode.CLOSING, mode_start_s=t, jaw_work_j=0.0)
            elif (
                mode == GripperMode.CLOSING
                and t - GRIPPER.read(gh, "mode_start_s") >= g.closing_time_s - _EPS_S
            ):
                nearest, gap = self.nearest_bar(P[h])
                GRIPPER.write(
                    gh, gap_at_close_m=gap, speed_at_close_mps=float(np.hypot(*V[h])), mode_start_s=t
                )
                if gap <= self._radius:
                    seated = gap <= g.seat_tolerance_m
                    GRIPPER.write(gh, bar=nearest, mode=GripperMode.CLOSED if seated else GripperMode.SEATING)
                else:
                    GRIPPER.write(gh, mode=GripperMode.MISSED, bar=-1)
            elif mode == GripperMode.SEATING:
                gap = float(np.hypot(*(P[h] - self.bars[bar])))
                timeout = t - GRIPPER.read(gh, "mode_start_s") >= g.max_seating_time_s - _EPS_S
                if gap <= g.seat_tolerance_m or timeout:
                    GRIPPER.write(gh, mode=GripperMode.CLOSED)
            mode, bar = int(round(GRIPPER.read(gh, "mode"))), int(round(GRIPPER.read(gh, "bar")))
            # the force held over the coming sample, from the state now
            GRIPPER.write(gh, jaw_force=self._jaw_force(mode, bar, P[h], V[h]))
        return xd

    @staticmethod
    def holds(xd) -> tuple[int, int]:
        """The bar each hand holds (CLOSED), -1 for none."""
        out = [int(round(xd[_BAR[h]])) if round(xd[_MODE[h]]) == GripperMode.CLOSED else -1 for h in (0, 1)]
        return out[0], out[1]

    @staticmethod
    def modes(xd) -> np.ndarray:
        return xd[_MODE]

    @staticmethod
    def jaw_forces(xd) -> np.ndarray:
        """The ``jaw_forces`` vector (:data:`~brach_drake.traverse.plant.JAW_FORCES`) of a gripper state."""
        return np.concatenate([xd[_JAW_FORCE[0]], xd[_JAW_FORCE[1]]])


class Grippers(LeafSystem):
    """The two grippers' logic and jaw forces (see the module docstring).

    Parameter: the initial holds (bar per hand, -1 none), set into the state by an initialization event.

    Input ports:
        ``ladder_state`` (10): the physical ladder state (:data:`~brach_drake.traverse.plant.LADDER_STATE`).
        ``command`` (2): per hand (left, right), > 0.5 to close, otherwise open.
    Output ports:
        ``holds`` (2): the bar each hand holds (CLOSED), -1 for none: the plant's hold constraints follow it.
        ``modes`` (2): the :class:`GripperMode` of each hand.
        ``jaw_forces`` (4, :data:`~brach_drake.traverse.plant.JAW_FORCES`): non-zero only while SEATING.
        ``gripper_state`` (:data:`GRIPPER_STATE`): the whole state, for logs (``GripperReading.of()``).
    """

    def __init__(
        self, ladder_plant: LadderPlant, params: GripperParams | None = None, initial_holds=(-1, -1)
    ):
        super().__init__()
        self.logic = GripperLogic(ladder_plant.params, ladder_plant.bar_positions, params)
        logic = self.logic
        self.gripper_params, self.robot, self.bars = logic.gripper_params, logic.robot, logic.bars
        self._x = self.DeclareVectorInputPort("ladder_state", NUM_STATES)
        self._cmd = self.DeclareVectorInputPort("command", 2)
        self._initial = self.DeclareNumericParameter(BasicVector(self._check_holds(initial_holds)))
        self._xd = self.DeclareDiscreteState(self.initial_state(initial_holds))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.gripper_params.period_s, 0.0, self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort("holds", BasicVector(2), self._calc_holds, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("modes", BasicVector(2), self._calc_modes, prerequisites_of_calc=ticket)
        # the jaw forces again, as a state of their own so that the port is a copy computed in C++ (the plant
        # reads it at every step); _update keeps it equal to the gripper states' jaw_force fields
        self._forces = self.DeclareDiscreteState(JAW_FORCES.size)
        self.DeclareStateOutputPort("jaw_forces", self._forces)
        self.DeclareStateOutputPort("gripper_state", self._xd)  # a copy of the state, computed in C++

    # -- helpers ---------------------------------------------------------------------------------
    def _check_holds(self, holds) -> np.ndarray:
        return self.logic.check_holds(holds)

    def initial_state(self, holds) -> np.ndarray:
        """The state with each hand CLOSED on ``holds[h]`` (bar index) or OPEN (-1)."""
        return self.logic.initial_state(holds)

    def set_initial_holds(self, context, holds) -> None:
        """Set the initial holds (parameter) in ``context`` (this system's) and the state to match."""
        context.get_mutable_numeric_parameter(self._initial).SetFromVector(self._check_holds(holds))
        context.get_mutable_discrete_state(self._xd).SetFromVector(self.initial_state(holds))
        context.get_mutable_discrete_state(self._forces).SetZero()

    def nearest_bar(self, p) -> tuple[int, float]:
        return self.logic.nearest_bar(p)

    # -- events ----------------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        holds = context.get_numeric_parameter(self._initial).get_value()
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self.initial_state(holds))
        discrete_state.get_mutable_vector(self._forces).SetZero()  # the initial state's jaw forces
        # a new plant context has every hold constraint active: the initial holds must be applied
        return EventStatus.ReachedTermination(self, HOLDS_CHANGED)

    def _update(self, context, discrete_state):
        xd = self.logic.step(
            context.get_discrete_state(self._xd).get_value(),
            self._cmd.Eval(context),
            context.get_time(),
            lambda: self._x.Eval(context),
        )
        if xd is None:
            return EventStatus.Succeeded()  # nothing moves: no jaw force, no transition (the common case)
        holds_before = self.logic.holds(context.get_discrete_state(self._xd).get_value())
        discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)
        discrete_state.get_mutable_vector(self._forces).SetFromVector(self.logic.jaw_forces(xd))
        if self.logic.holds(xd) != holds_before:
            # the plant's constraints must follow: the traverse simulator applies them and resumes
            return EventStatus.ReachedTermination(self, HOLDS_CHANGED)
        return EventStatus.Succeeded()

    # -- outputs ---------------------------------------------------------------------------------
    def _calc_holds(self, context, output) -> None:
        output.SetFromVector(self.logic.holds(context.get_discrete_state(self._xd).get_value()))

    def _calc_modes(self, context, output) -> None:
        output.SetFromVector(self.logic.modes(context.get_discrete_state(self._xd).get_value()))


HOLDS_CHANGED = (
    "gripper holds changed: the plant's hold constraints must follow (TraverseSimulator.advance_to)"
)
"""The termination message of a gripper update that changed the holds."""


def build_ladder_with_grippers(
    params: RobotParams,
    ladder,
    gripper_params: GripperParams | None = None,
    time_step_s: float = DEFAULT_TIME_STEP_S,
    initial_holds=(-1, -1),
):
    """Ladder plant and grippers wired together (jaw forces into the plant, its state into the grippers).

    Exported ports: inputs ``u`` (physical shoulder torques, N m) and ``gripper_command`` (2); outputs
    ``state`` (10, physical) and ``holds`` (2). Returns (diagram, ladder_plant, grippers); simulate it with
    :class:`~brach_drake.traverse.simulator.LadderSimulator`, which keeps the plant's holds in step.
    """
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, gripper_params, initial_holds))
    builder.Connect(lp.ladder_state_port, grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), lp.jaw_forces_port)
    builder.ExportInput(lp.torque_port, "u")
    builder.ExportInput(grippers.GetInputPort("command"), "gripper_command")
    builder.ExportOutput(lp.ladder_state_port, "state")
    builder.ExportOutput(grippers.GetOutputPort("holds"), "holds")
    return builder.Build(), lp, grippers


__all__ = [
    "GripperMode",
    "GripperParams",
    "GRIPPER",
    "GRIPPER_STATE",
    "HOLDS_CHANGED",
    "GripperReading",
    "Grippers",
    "GripperLogic",
    "build_ladder_with_grippers",
]
