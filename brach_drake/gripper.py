"""Gripper-contact logic: each hand's gripper is open, closing, seating, closed on a bar, or has missed.

Modes of one gripper (:class:`GripperMode`) and their transitions, evaluated at every sample (``period_s``):

* OPEN --close command--> CLOSING. The servo takes ``closing_time_s`` (the paper's 0.1 s) to close.
* CLOSING --closing done--> if the gripper centre is within ``capture_radius_m`` of a bar's axis, the jaws
  have the bar: SEATING (or CLOSED directly if it is already seated); otherwise MISSED (the jaws closed on
  nothing; the hand stays free).
* SEATING: the jaws draw the hand's centre onto the bar axis with a force-limited spring-damper (their last
  bit of travel), until the gap is below ``seat_tolerance_m`` (or ``max_seating_time_s`` passed): CLOSED.
* CLOSED: the hold is a SAP ball constraint of the plant (:mod:`brach_drake.ladder`): the centre stays on
  the bar's axis, rotation about the bar (the passive wrist q1) is free. Engaging it is an inelastic impact
  solved by the plant's contact solver: the hand's velocity relative to the bar is removed by the
  constraint impulse, and the energy lost is that of a plastic impact (tested against the closed form).
* any mode --open command--> OPEN (release; opening is taken as instantaneous).

Why the seating stage: the plant's near-rigid constraint removes any position error within about one time
step, so switching it on with the hand 2 cm from the bar would fling the robot (a transient of joules of
kinetic energy, measured) instead of drawing it in. The jaws' force is bounded (``jaw_force_limit_n``) and
its work on the robot is accounted for (output ``jaw_work``), so the energy audit of a catch is closed.

Switching the plant's constraints: the grippers' ``holds`` output says which bar each hand must hold. A
system cannot write another system's context, so :class:`HoldSwitcher` keeps the plant's constraint status
(a parameter of the plant context) equal to it: a simulator monitor stops ``AdvanceTo`` at the end of the
step in which the two differ, the switcher sets the status with ``SetConstraintActiveStatus`` between the
two ``AdvanceTo`` calls (the simulator supports changing a context between calls), and the simulation
resumes; the plant's next step uses the new constraint set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from pydrake.all import (
    AbstractValue,
    BasicVector,
    EventStatus,
    ExternallyAppliedSpatialForce,
    LeafSystem,
    SpatialForce,
)

from .ladder import LadderPlant, hand_positions, hand_velocities
from .params import RobotParams


class GripperMode(IntEnum):
    OPEN = 0
    CLOSING = 1
    SEATING = 2
    CLOSED = 3
    MISSED = 4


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
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GripperParams.{name} = {v!r}: must be a finite number > 0")
        r = self.capture_radius_m
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(
                f"GripperParams.capture_radius_m = {r!r}: must be > 0 m, or None for the robot's"
            )

    def radius(self, params: RobotParams) -> float:
        return params.capture_radius_m if self.capture_radius_m is None else float(self.capture_radius_m)


# Discrete state layout, per hand h (offset 6 h): mode, time the mode began, bar (-1 none), gap at the end
# of closing (m), hand speed at the end of closing (m/s), jaw work (J); then per hand (offset 12 + 4 h) the
# jaw force applied over the current step and the hand position at its start (for the work, exactly as the
# discrete plant integrates it: W += F_k . (p_{k+1} - p_k)).
_MODE, _T, _BAR, _GAP, _SPEED, _WORK = range(6)
_PER_HAND = 6
_NX_PUBLIC = 2 * _PER_HAND
_NX = _NX_PUBLIC + 8


@dataclass(frozen=True)
class GripperReading:
    """One gripper's discrete state, decoded."""

    mode: GripperMode
    mode_start_s: float
    bar: int
    gap_at_close_m: float
    speed_at_close_mps: float
    jaw_work_j: float


class Grippers(LeafSystem):
    """The two grippers' logic and jaw forces (see the module docstring).

    Input ports:
        ``ladder_state`` (10): the ladder plant's state.
        ``command`` (2): per hand (left, right), > 0.5 to close, otherwise open.
    Output ports:
        ``holds`` (2): the bar each hand holds (CLOSED), -1 for none: the plant's hold constraints follow it.
        ``modes`` (2): the :class:`GripperMode` of each hand.
        ``jaw_forces``: list of ExternallyAppliedSpatialForce for the plant (non-zero only while SEATING).
        ``gripper_state`` (12): the whole discrete state (for logging; layout in :meth:`reading`).
    """

    def __init__(self, ladder_plant: LadderPlant, params: GripperParams | None = None):
        super().__init__()
        self.gripper_params = params or GripperParams()
        if not isinstance(self.gripper_params, GripperParams):
            raise ValueError(f"Grippers(params={params!r}): params must be a GripperParams")
        self.robot = ladder_plant.params
        self.bars = np.array(ladder_plant.bar_positions, float)
        self._arm_indices = [b.index() for b in ladder_plant.arm_bodies]
        self._radius = self.gripper_params.radius(self.robot)
        self._x = self.DeclareVectorInputPort("ladder_state", 10)
        self._cmd = self.DeclareVectorInputPort("command", 2)
        init = np.zeros(_NX)
        for h in range(2):
            init[_PER_HAND * h + _BAR] = -1.0
        self._xd = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(self.gripper_params.period_s, 0.0, self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort("holds", BasicVector(2), self._calc_holds, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("modes", BasicVector(2), self._calc_modes, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            "gripper_state", BasicVector(_NX_PUBLIC), self._calc_state, prerequisites_of_calc=ticket
        )
        self.DeclareAbstractOutputPort(
            "jaw_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_forces,
            prerequisites_of_calc={self.xd_ticket(), self._x.ticket()},
        )

    # -- helpers ---------------------------------------------------------------------------------
    def initial_state(self, holds) -> np.ndarray:
        """Discrete state with each hand CLOSED on ``holds[h]`` (bar index) or OPEN (-1)."""
        xd = np.zeros(_NX)
        for h, bar in enumerate(holds):
            bar = int(bar)
            if not -1 <= bar < len(self.bars):
                raise ValueError(
                    f"holds[{h}] = {bar}: must be -1 (none) or a bar index 0..{len(self.bars) - 1}"
                )
            o = _PER_HAND * h
            xd[o + _MODE] = GripperMode.CLOSED if bar >= 0 else GripperMode.OPEN
            xd[o + _BAR] = bar
        return xd

    def set_holds(self, context, holds) -> None:
        """Put the grippers in ``context`` (this system's) CLOSED on ``holds`` (bar per hand, -1 = open)."""
        context.get_mutable_discrete_state(self._xd).SetFromVector(self.initial_state(holds))

    @staticmethod
    def reading(xd, hand: int) -> GripperReading:
        o = _PER_HAND * hand
        return GripperReading(
            GripperMode(int(round(xd[o + _MODE]))),
            float(xd[o + _T]),
            int(round(xd[o + _BAR])),
            float(xd[o + _GAP]),
            float(xd[o + _SPEED]),
            float(xd[o + _WORK]),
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

    # -- events ----------------------------------------------------------------------------------
    def _update(self, context, discrete_state) -> None:
        g = self.gripper_params
        t = context.get_time()
        xd = context.get_discrete_state(self._xd).get_value().copy()
        x = self._x.Eval(context)
        cmd = self._cmd.Eval(context) if self._cmd.HasValue(context) else np.zeros(2)
        P, V = hand_positions(self.robot, x), hand_velocities(self.robot, x)
        eps = 1e-9
        for h in range(2):
            o = _PER_HAND * h
            mode, bar = int(round(xd[o + _MODE])), int(round(xd[o + _BAR]))
            w = _NX_PUBLIC + 4 * h
            # jaw work over the last step: the force the plant was given then, times the hand's displacement
            xd[o + _WORK] += float(xd[w : w + 2] @ (P[h] - xd[w + 2 : w + 4]))
            # the force the plant gets over the coming step (computed, like the output, from the state now)
            xd[w : w + 2], xd[w + 2 : w + 4] = self._jaw_force(mode, bar, P[h], V[h]), P[h]
            close = cmd[h] > 0.5
            if not close:
                if mode != GripperMode.OPEN:
                    xd[o + _MODE], xd[o + _T], xd[o + _BAR] = GripperMode.OPEN, t, -1
                continue
            if mode == GripperMode.OPEN:
                xd[o + _MODE], xd[o + _T] = GripperMode.CLOSING, t
            elif mode == GripperMode.CLOSING and t - xd[o + _T] >= g.closing_time_s - eps:
                nearest, gap = self.nearest_bar(P[h])
                xd[o + _GAP], xd[o + _SPEED], xd[o + _T] = gap, float(np.hypot(*V[h])), t
                if gap <= self._radius:
                    xd[o + _BAR] = nearest
                    xd[o + _MODE] = GripperMode.CLOSED if gap <= g.seat_tolerance_m else GripperMode.SEATING
                else:
                    xd[o + _MODE], xd[o + _BAR] = GripperMode.MISSED, -1
            elif mode == GripperMode.SEATING:
                gap = float(np.hypot(*(P[h] - self.bars[bar])))
                if gap <= g.seat_tolerance_m or t - xd[o + _T] >= g.max_seating_time_s - eps:
                    xd[o + _MODE] = GripperMode.CLOSED
        discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)

    # -- outputs ---------------------------------------------------------------------------------
    def _calc_holds(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        out = [
            xd[_PER_HAND * h + _BAR] if round(xd[_PER_HAND * h + _MODE]) == GripperMode.CLOSED else -1.0
            for h in range(2)
        ]
        output.SetFromVector(out)

    def _calc_modes(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        output.SetFromVector([xd[_MODE], xd[_PER_HAND + _MODE]])

    def _calc_state(self, context, output) -> None:
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[:_NX_PUBLIC])

    def _calc_forces(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        if all(round(xd[_PER_HAND * h + _MODE]) != GripperMode.SEATING for h in range(2)):
            output.set_value([])
            return
        x = self._x.Eval(context)
        P, V = hand_positions(self.robot, x), hand_velocities(self.robot, x)
        forces = []
        L = self.robot.arm_length_m
        for h in range(2):
            o = _PER_HAND * h
            if round(xd[o + _MODE]) != GripperMode.SEATING:
                continue
            f = self._jaw_force(int(round(xd[o + _MODE])), int(round(xd[o + _BAR])), P[h], V[h])
            F = ExternallyAppliedSpatialForce()
            F.body_index = self._arm_indices[h]
            F.p_BoBq_B = np.array([0.0, 0.0, L])
            F.F_Bq_W = SpatialForce(np.zeros(3), np.array([f[0], 0.0, f[1]]))
            forces.append(F)
        output.set_value(forces)


class HoldSwitcher:
    """Keeps the plant's hold constraints equal to the grippers' ``holds`` output during a simulation.

    Usage: ``switcher = HoldSwitcher(diagram, ladder_plant, grippers)``; ``switcher.install(simulator)``;
    then ``switcher.advance_to(simulator, t)`` in place of ``simulator.AdvanceTo(t)``.
    """

    def __init__(self, diagram, ladder_plant: LadderPlant, grippers: Grippers):
        self.diagram, self.lp, self.grippers = diagram, ladder_plant, grippers
        self._holds_port = grippers.GetOutputPort("holds")
        self.switch_times: list[tuple[float, tuple[int, int]]] = []
        self._applied: tuple[int, int] | None = None

    def wanted(self, root_context) -> tuple[int, int]:
        h = self._holds_port.Eval(self.grippers.GetMyContextFromRoot(root_context))
        return int(round(h[0])), int(round(h[1]))

    def sync(self, root_context) -> bool:
        """Set the plant's constraint status to the grippers' holds; True if anything changed."""
        plant_context = self.lp.plant.GetMyMutableContextFromRoot(root_context)
        want = self.wanted(root_context)
        self._applied = self.lp.active_holds(plant_context)
        if self._applied == want and self._all_consistent(plant_context, want):
            return False
        self.lp.set_holds(plant_context, want)
        self._applied = want
        self.switch_times.append((root_context.get_time(), want))
        return True

    def _all_consistent(self, plant_context, want) -> bool:
        for hand, ids in enumerate(self.lp.hold_constraints):
            n_active = sum(self.lp.plant.GetConstraintActiveStatus(plant_context, cid) for cid in ids)
            if n_active != (1 if want[hand] >= 0 else 0):
                return False
        return True

    def _monitor(self, root_context):
        # _applied mirrors the plant context's constraint status: only sync() changes either.
        if self._applied != self.wanted(root_context):
            return EventStatus.ReachedTermination(self.grippers, "gripper holds changed")
        return EventStatus.Succeeded()

    def install(self, simulator) -> None:
        """Sync the holds with the grippers' state in the simulator's context now and install the monitor."""
        self.sync(simulator.get_mutable_context())
        simulator.set_monitor(self._monitor)

    def advance_to(self, simulator, t_final: float) -> None:
        """AdvanceTo(t_final), switching constraints whenever the grippers' holds change."""
        while True:
            status = simulator.AdvanceTo(t_final)
            if status.reason() == status.ReturnReason.kReachedBoundaryTime:
                return
            if not self.sync(simulator.get_mutable_context()):
                raise RuntimeError(
                    f"simulation stopped at t = {status.return_time():.4f} s: {status.FormatMessage()}"
                )


def build_ladder_with_grippers(
    params: RobotParams,
    ladder,
    gripper_params: GripperParams | None = None,
    time_step_s: float = 1e-3,
    meshcat=None,
):
    """Ladder plant and grippers wired together (jaw forces into the plant, plant state into the grippers).

    Exported ports: inputs ``u`` (shoulder torques, N m) and ``gripper_command`` (2); outputs ``state`` (10)
    and ``holds`` (2). Returns (diagram, ladder_plant, grippers).
    """
    from pydrake.all import DiagramBuilder

    from .ladder import add_ladder_plant

    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, gripper_params))
    builder.Connect(lp.plant.get_state_output_port(), grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), lp.plant.get_applied_spatial_force_input_port())
    builder.ExportInput(lp.plant.get_actuation_input_port(), "u")
    builder.ExportInput(grippers.GetInputPort("command"), "gripper_command")
    builder.ExportOutput(lp.plant.get_state_output_port(), "state")
    builder.ExportOutput(grippers.GetOutputPort("holds"), "holds")
    if meshcat is not None:
        from pydrake.all import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, lp.scene_graph, meshcat)
    return builder.Build(), lp, grippers


__all__ = [
    "GripperMode",
    "GripperParams",
    "GripperReading",
    "Grippers",
    "HoldSwitcher",
    "build_ladder_with_grippers",
]
