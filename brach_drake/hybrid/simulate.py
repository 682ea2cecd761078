"""Hybrid plans simulated in the Drake ladder plant: holds released for a flight, catches engaged as the
plant's hold constraint (a plastic impact solved by SAP), the holding hand re-rooted after a catch.

The plan's torques drive the robot with a shoulder PD loop around the plan (:class:`HybridTracker`, a
sampled controller at 1 kHz), each phase in its base hand's labelling. Holds change between ``AdvanceTo``
calls, as in :mod:`brach_drake.traverse.simulator` (a system may not write the plant's context):

* at a ``"release"`` event both hands let go (the root's lock is removed);
* at the end of a phase with a catch bar, the leading hand's gripper finishes closing: it catches if its
  centre is within the capture radius of the bar's axis (the traverse's gripper rule), the hold constraint
  engages and the trailing hand lets go in the same instant; as soon as the constraint has drawn the hand
  onto the axis (< 0.1 mm) the plant is re-rooted there, so the new hold is the exact root lock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.all import DiagramBuilder, LeafSystem, Simulator

from ..kinematics import wrap_to_branch
from ..params import Ladder, RobotParams
from ..traverse.animation import add_traverse_visualizer
from ..traverse.plant import (
    LEFT,
    ROOT_HOLD_TOLERANCE_M,
    add_ladder_plant,
    hand_velocities,
    nearest_bar,
    reroot_state,
    swing_to_ladder,
    swing_torque_to_actuation,
)
from .lqr import PINNED, tvlqr_gains
from .shooting import HybridPlan

_DT_LOG_S = 1e-3


@dataclass(frozen=True)
class TrackingGains:
    """Shoulder PD gains around the plan (per shoulder): kp (N m/rad), kd (N m s/rad); torque limit (N m)."""

    kp_nm_per_rad: float = 20.0
    kd_nms_per_rad: float = 0.5
    torque_limit_nm: float = 1.2

    def __post_init__(self) -> None:
        for name in ("kp_nm_per_rad", "kd_nms_per_rad"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"TrackingGains.{name} = {getattr(self, name)!r}: must be finite and >= 0")
        if not (np.isfinite(self.torque_limit_nm) and self.torque_limit_nm > 0):
            raise ValueError(f"TrackingGains.torque_limit_nm = {self.torque_limit_nm!r}: must be > 0 N m")


def _reference(plan: HybridPlan, t: float):
    """(phase index, reference free state, feedforward torque) of ``plan`` at time t (clamped to the end)."""
    phases = plan.phases
    j = next((i for i, p in enumerate(phases) if t < p.t[-1]), len(phases) - 1)
    p = phases[j]
    tc = min(max(t, p.t[0]), p.t[-1])
    x = np.array([np.interp(tc, p.t, p.x[:, i]) for i in range(10)])
    u = np.array([np.interp(tc, p.t, p.u[:, i]) for i in range(2)]) if t <= p.t[-1] else np.zeros(2)
    return j, x, u


class HybridTracker(LeafSystem):
    """The plan's torques with feedback, in the current phase's base-hand labelling, limited to the motor
    torque (zero after the plan ends); sampled every ``period_s``. With ``lqr_gains``
    (:func:`.lqr.tvlqr_gains`) the feedback is the time-varying LQR u = u* - K (x - x*); without, a
    shoulder PD loop u = u* + kp (q* - q) + kd (v* - v).
    ``origin``: the world (x, z) of the plan's origin (its first holding bar).

    Input ``ladder_state`` (10, physical); output ``u`` (2, physical shoulder torques [left, right], N m).
    The output is the discrete state (held between samples).
    """

    def __init__(self, plan: HybridPlan, gains: TrackingGains, lqr_gains=None, origin=(0.0, 0.0),
                 period_s: float = 1e-3):
        super().__init__()
        self._plan, self._gains, self._K = plan, gains, lqr_gains
        self._origin = np.asarray(origin, float)
        self._x = self.DeclareVectorInputPort("ladder_state", 10)
        state = self.DeclareDiscreteState(2)
        self.DeclareStateOutputPort("u", state)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

    def torque(self, t: float, x_ladder: np.ndarray) -> np.ndarray:
        """The physical shoulder torques (N m) for the physical ladder state at time t; zero after the
        plan's end (the robot hangs passively from the last bar)."""
        if t > self._plan.phases[-1].t[-1]:
            return np.zeros(2)
        j, x_ref, u_ff = _reference(self._plan, t)
        phase = self._plan.phases[j]
        base = phase.base_hand
        x = np.array(x_ladder, float) if base == LEFT else reroot_state(self._plan.params, x_ladder)
        x[:2] -= self._origin
        x[2:5] = wrap_to_branch(x[2:5], x_ref[2:5])
        g = self._gains
        if self._K is not None:
            K = self._K[j]
            i = int(np.clip((t - phase.t[0]) / (phase.t[-1] - phase.t[0]) * len(K), 0, len(K) - 1))
            dims = PINNED if phase.spec.pinned else slice(None)
            u = u_ff - K[i] @ (x - x_ref)[dims]
        else:
            u = u_ff + g.kp_nm_per_rad * (x_ref[3:5] - x[3:5]) + g.kd_nms_per_rad * (x_ref[8:10] - x[8:10])
        u = np.clip(u, -g.torque_limit_nm, g.torque_limit_nm)
        return swing_torque_to_actuation(u, base)

    def _update(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector().SetFromVector(
            self.torque(context.get_time(), self._x.Eval(context))
        )


@dataclass(frozen=True)
class CatchRecord:
    """One catch in simulation: the hand (0 left, 1 right), the bar, the time (s), its gap to the bar's
    axis (m) and speed (m/s) at the end of closing, and whether the gripper caught."""

    hand: int
    bar: int
    time_s: float
    gap_m: float
    speed_mps: float
    caught: bool


@dataclass(frozen=True)
class HybridSimResult:
    """A simulated hybrid plan: times (s), physical ladder states (N, 10), torques (N, 2), the catches."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    catches: list[CatchRecord]
    ladder: Ladder

    @property
    def caught_all(self) -> bool:
        return bool(self.catches) and all(c.caught for c in self.catches)

    @property
    def max_abs_torque_nm(self) -> float:
        return float(np.abs(self.u).max())

    def motor_work_j(self, until_s: float | None = None) -> float:
        """int |tau . qdot| over both shoulders (J), up to ``until_s`` (default: all)."""
        n = len(self.t) if until_s is None else int(np.searchsorted(self.t, until_s, side="right"))
        power = np.abs(np.sum(self.u[:n] * self.x[:n, 8:10], axis=1))
        return float(np.sum(power[:-1] * np.diff(self.t[:n])))


def build_hybrid_diagram(params: RobotParams, ladder: Ladder, plan: HybridPlan, gains: TrackingGains,
                         time_step_s: float, lqr_gains=None, origin=(0.0, 0.0), meshcat=None):
    """The ladder plant driven by a :class:`HybridTracker` (drawn in ``meshcat`` if given).
    Returns (diagram, ladder_plant, tracker)."""
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    tracker = builder.AddNamedSystem("hybrid_tracker", HybridTracker(plan, gains, lqr_gains, origin))
    builder.Connect(lp.ladder_state_port, tracker.GetInputPort("ladder_state"))
    builder.Connect(tracker.GetOutputPort("u"), lp.torque_port)
    if meshcat is not None:
        add_traverse_visualizer(builder, lp, meshcat)
    return builder.Build(), lp, tracker


def simulate_hybrid(
    plan: HybridPlan,
    ladder: Ladder,
    start_bar: int,
    gains: TrackingGains | None = None,
    time_step_s: float = 2.5e-4,
    hang_s: float = 0.3,
    feedback: str = "tvlqr",
    meshcat=None,
) -> HybridSimResult:
    """Simulate ``plan`` on ``ladder``, its holding bar (the plan's origin) being bar ``start_bar``.

    The robot starts at rest in the plan's first state, its base hand locked on ``start_bar``. The run
    ends ``hang_s`` after the last catch (or at the first miss: the robot then falls, which is reported).
    ``feedback``: "tvlqr" (:func:`.lqr.tvlqr_gains` through every event) or "pd" (shoulders only).
    With ``meshcat`` the run is recorded there as an animation (``meshcat.StaticHtml()`` saves it).
    """
    if not (np.isfinite(time_step_s) and time_step_s > 0):
        raise ValueError(f"time_step_s = {time_step_s!r}: the plant step must be > 0 s")
    params = plan.params
    gains = gains or TrackingGains()
    if feedback not in ("tvlqr", "pd"):
        raise ValueError(f"feedback = {feedback!r}: allowed 'tvlqr' or 'pd'")
    lqr_gains = tvlqr_gains(plan) if feedback == "tvlqr" else None
    origin = ladder.bar_positions[start_bar]
    diagram, lp, tracker = build_hybrid_diagram(params, ladder, plan, gains, time_step_s, lqr_gains, origin,
                                                meshcat)
    context = diagram.CreateDefaultContext()
    lp.jaw_forces_port.FixValue(lp.interface.GetMyMutableContextFromRoot(context), np.zeros(4))
    first = plan.phases[0]
    if first.base_hand != LEFT:
        raise ValueError("simulate_hybrid: the plan must start with the left hand holding")
    x0 = first.x[0].copy()
    x0[:2] += origin
    lp.set_ladder_state(context, swing_to_ladder(params, np.r_[x0[2:5], x0[7:10]], LEFT, x0[:2]))
    lp.set_holds(context, (start_bar, -1))
    simulator = Simulator(diagram, context)
    if meshcat is not None:
        meshcat.StartRecording()
    simulator.Initialize()
    tracker_context = tracker.GetMyContextFromRoot(context)
    log_t, log_x, log_u = [], [], []

    def advance(t_end: float) -> None:
        t = context.get_time()
        while t < t_end - 1e-12:
            t = min(t + _DT_LOG_S, t_end)
            simulator.AdvanceTo(t)
            log_t.append(t)
            log_x.append(lp.ladder_state(context).copy())
            log_u.append(tracker.GetOutputPort("u").Eval(tracker_context).copy())

    log_t.append(0.0)
    log_x.append(lp.ladder_state(context).copy())
    log_u.append(tracker.GetOutputPort("u").Eval(tracker_context).copy())
    catches: list[CatchRecord] = []
    for spec_phase in plan.phases:
        spec = spec_phase.spec
        advance(spec_phase.t[-1])
        if spec.event == "release":
            lp.set_holds(context, (-1, -1))
        if spec.catch_bar is None:
            continue
        hand = 1 - spec_phase.base_hand
        bar, _ = nearest_bar(lp.bar_positions, np.asarray(spec.catch_bar) + origin)
        gap = lp.gap_to_bar(context, hand, bar)
        speed = float(np.hypot(*hand_velocities(params, lp.ladder_state(context))[hand]))
        caught = gap <= params.capture_radius_m
        catches.append(CatchRecord(hand, bar, float(context.get_time()), gap, speed, caught))
        if not caught:
            lp.set_holds(context, (-1, -1))
            advance(context.get_time() + hang_s)
            break
        holds = [-1, -1]
        holds[hand] = bar
        lp.set_holds(context, tuple(holds))
        t_seat = context.get_time() + 0.1
        while lp.gap_to_bar(context, hand, bar) > ROOT_HOLD_TOLERANCE_M and context.get_time() < t_seat:
            advance(context.get_time() + _DT_LOG_S)
        if lp.gap_to_bar(context, hand, bar) <= ROOT_HOLD_TOLERANCE_M:
            lp.set_root(context, hand)
    else:
        advance(context.get_time() + hang_s)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return HybridSimResult(np.array(log_t), np.array(log_x), np.array(log_u), catches, ladder)


__all__ = ["TrackingGains", "HybridTracker", "CatchRecord", "HybridSimResult", "build_hybrid_diagram",
           "simulate_hybrid"]
