"""Hybrid plans simulated in the Drake ladder plant with the traverse's grippers: the holding hand's gripper
opens for a flight, the catching hand's gripper closes (0.1 s) to finish at the planned catch, and the
trailing hand's gripper opens at the catch.

The plan's torques drive the robot with feedback around the plan (:class:`HybridTracker`, a sampled
controller at 1 kHz), each phase in its base hand's labelling. The gripper commands are a function of time
(:class:`GripperSchedule`); the traverse's :class:`~brach_drake.traverse.gripper.Grippers` decide catches
(within the capture radius at the end of closing), seat the hand with the jaws and engage the plant's hold,
and :class:`~brach_drake.traverse.simulator.LadderSimulator` applies the holds (and re-roots the plant)
between ``AdvanceTo`` calls. A catch engages the hold constraint on a moving hand: the plastic impact,
solved by SAP.

The motors (:class:`.motors.ShoulderMotors`) apply the tracker's command within the torque-speed line of
``params.motor``. Every logged sample (1 ms) checks the links against the bars in closed form
(:mod:`.clearance`: every link-bar pair except a hand at the bar it holds, catches or lets go of); a contact
(surface gap <= 0) ends the run and fails the phase's catch (not caught): a real robot would strike the bar.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.all import DiagramBuilder, LeafSystem

from ..kinematics import wrap_to_branch
from ..params import Ladder, RobotParams
from ..traverse.animation import add_traverse_visualizer
from ..traverse.gripper import GripperMode, GripperParams, GripperReading, Grippers
from ..traverse.plant import (
    LADDER_STATE,
    LEFT,
    add_ladder_plant,
    hand_velocities,
    nearest_bar,
    reroot_state,
    swing_state,
    swing_to_ladder,
    swing_torque_to_actuation,
)
from ..traverse.simulator import LadderSimulator
from .clearance import geometry_vector, pair_gaps, phase_pairs, physical_pairs
from .lqr import PINNED, tvlqr_gains
from .motors import ShoulderMotors
from .shooting import HybridPlan, PlannedPhase

_SHOULDERS = LADDER_STATE.slice("shoulders")
_SHOULDER_RATES = LADDER_STATE.slice("shoulder_velocities")

_DT_LOG_S = 1e-3


@dataclass(frozen=True)
class TrackingGains:
    """Shoulder PD gains around the plan (per shoulder): kp (N m/rad), kd (N m s/rad); torque limit (N m),
    None (default) for the plan's robot's motor (``params.motor.continuous_torque_nm``)."""

    kp_nm_per_rad: float = 20.0
    kd_nms_per_rad: float = 0.5
    torque_limit_nm: float | None = None

    def __post_init__(self) -> None:
        for name in ("kp_nm_per_rad", "kd_nms_per_rad"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"TrackingGains.{name} = {getattr(self, name)!r}: must be finite and >= 0")
        if self.torque_limit_nm is not None and not (np.isfinite(self.torque_limit_nm)
                                                     and self.torque_limit_nm > 0):
            raise ValueError(f"TrackingGains.torque_limit_nm = {self.torque_limit_nm!r}: must be > 0 N m, "
                             "or None")


def plan_reference(plan: HybridPlan, t: float, j: int | None = None):
    """(phase index, reference free state, feedforward torque) of ``plan`` at time t (clamped to the end);
    ``j``: in that phase (clamped to its span), instead of the phase the time falls in."""
    phases = plan.phases
    if j is None:
        j = next((i for i, p in enumerate(phases) if t < p.t[-1]), len(phases) - 1)
    p = phases[j]
    tc = min(max(t, p.t[0]), p.t[-1])
    x = np.array([np.interp(tc, p.t, p.x[:, i]) for i in range(10)])
    u = np.array([np.interp(tc, p.t, p.u[:, i]) for i in range(2)]) if t <= p.t[-1] else np.zeros(2)
    return j, x, u


def phase_coordinates(params: RobotParams, x_ladder, base_hand: int, origin, x_ref) -> np.ndarray:
    """The physical ladder state as a plan's free state: labelled from ``base_hand``, relative to the plan's
    ``origin`` (world x, z), its angles on the branch of ``x_ref``."""
    x = np.array(x_ladder, float) if base_hand == LEFT else reroot_state(params, x_ladder)
    x[:2] -= np.asarray(origin, float)
    x[2:5] = wrap_to_branch(x[2:5], x_ref[2:5])
    return x


def phase_torque(phase: PlannedPhase, t: float, x, x_ref, u_ff, K=None, gains: TrackingGains | None = None):
    """The torque (phase labelling, not clamped) in ``phase`` at time t for its free state x, around the
    reference (x_ref, u_ff): the TVLQR law u* - K_i (x - x*) with the phase's gains ``K`` (N, 2, n), else
    the shoulder PD of ``gains``."""
    if K is not None:
        i = int(np.clip((t - phase.t[0]) / (phase.t[-1] - phase.t[0]) * len(K), 0, len(K) - 1))
        dims = PINNED if phase.spec.pinned else slice(None)
        return u_ff - K[i] @ (x - x_ref)[dims]
    g = gains or TrackingGains()
    e = x_ref - x
    return u_ff + g.kp_nm_per_rad * e[_SHOULDERS] + g.kd_nms_per_rad * e[_SHOULDER_RATES]


class HybridTracker(LeafSystem):
    """The plan's torques with feedback, in the current phase's base-hand labelling, limited to the motor
    torque (zero after the plan ends); sampled every ``period_s``. With ``lqr_gains``
    (:func:`.lqr.tvlqr_gains`) the feedback is the time-varying LQR u = u* - K (x - x*); without, a
    shoulder PD loop u = u* + kp (q* - q) + kd (v* - v).
    ``origin``: the world (x, z) of the plan's origin (its first holding bar).

    Input ``ladder_state`` (10, physical); output ``u`` (2, physical shoulder torques [left, right], N m).
    The output is the discrete state (held between samples).

    Input ports:
        ``ladder_state``: the physical ladder state

    Output ports:
        ``u``: physical shoulder torques [left, right] (N m), held between samples
    """

    def __init__(self, plan: HybridPlan, gains: TrackingGains, lqr_gains=None, origin=(0.0, 0.0),
                 period_s: float = 1e-3):
        super().__init__()
        self._plan, self._gains, self._K = plan, gains, lqr_gains
        self._torque_limit_nm = (plan.params.motor.continuous_torque_nm if gains.torque_limit_nm is None
                                 else gains.torque_limit_nm)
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
        j, x_ref, u_ff = plan_reference(self._plan, t)
        phase = self._plan.phases[j]
        base = phase.base_hand
        x = phase_coordinates(self._plan.params, x_ladder, base, self._origin, x_ref)
        K = None if self._K is None else self._K[j]
        u = np.clip(phase_torque(phase, t, x, x_ref, u_ff, K, self._gains), -self._torque_limit_nm,
                    self._torque_limit_nm)
        return swing_torque_to_actuation(u, base)

    def _update(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector().SetFromVector(
            self.torque(context.get_time(), self._x.Eval(context))
        )


class GripperSchedule(LeafSystem):
    """The gripper commands of a plan, a function of time: output ``command`` (2: left, right; 1 close,
    0 open). The base hand holds through its phase and opens at a release or at the catch that ends it
    (except the last, after which both hands hold); a catching hand starts closing ``closing_time_s``
    before its catch.

    Output ports:
        ``command``: left, right gripper commands: 1 close, 0 open
    """

    def __init__(self, plan: HybridPlan, closing_time_s: float):
        super().__init__()
        intervals: list[list[tuple[float, float]]] = [[], []]
        start: list[float | None] = [None, None]
        start[plan.phases[0].base_hand] = 0.0
        for j, phase in enumerate(plan.phases):
            t_end, base = float(phase.t[-1]), phase.base_hand
            last = j == len(plan.phases) - 1
            if phase.spec.catch_bar is not None:
                start[1 - base] = t_end - closing_time_s
            if phase.spec.event in ("release", "catch") and start[base] is not None:
                intervals[base].append((start[base], t_end))
                start[base] = None
            if last:
                for h in (0, 1):
                    if start[h] is not None:
                        intervals[h].append((start[h], np.inf))
        self.intervals = intervals
        self.DeclareVectorOutputPort("command", 2, self._calc)

    def command(self, t: float) -> np.ndarray:
        return np.array([float(any(a - 1e-9 <= t < b for a, b in iv)) for iv in self.intervals])

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.command(context.get_time()))


@dataclass(frozen=True)
class CatchRecord:
    """One catch in simulation: the hand (0 left, 1 right), the target bar, the planned catch time (s), the
    gripper centre's gap to the bar's axis (m) and its speed (m/s) at the end of closing, the gripper's mode
    afterwards and whether it caught the target bar."""

    hand: int
    bar: int
    time_s: float
    gap_m: float
    speed_mps: float
    mode: GripperMode
    caught: bool


@dataclass(frozen=True)
class BarContact:
    """A link touching a bar it must clear: the time (s), the physical link ("left_arm", "body",
    "right_arm"), the bar's index and the surface gap (m, <= 0: the depth of penetration)."""

    time_s: float
    link: str
    bar: int
    gap_m: float


PHYSICAL_LINKS = ("left_arm", "body", "right_arm")


@dataclass(frozen=True)
class HybridSimResult:
    """A simulated hybrid plan: times (s), physical ladder states (N, 10), applied torques (N, 2), the
    catches, the first link-bar contact (None if none) and the smallest surface gap of a link and a bar it
    must clear over the run (m)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    catches: list[CatchRecord]
    ladder: Ladder
    contact: BarContact | None = None
    min_bar_clearance_m: float = np.inf

    @property
    def caught_all(self) -> bool:
        return bool(self.catches) and all(c.caught for c in self.catches) and self.contact is None

    @property
    def max_abs_torque_nm(self) -> float:
        return float(np.abs(self.u).max())

    def motor_work_j(self, until_s: float | None = None) -> float:
        """int |tau . qdot| over both shoulders (J), up to ``until_s`` (default: all)."""
        n = len(self.t) if until_s is None else int(np.searchsorted(self.t, until_s, side="right"))
        power = np.abs(np.sum(self.u[:n] * self.x[:n, _SHOULDER_RATES], axis=1))
        return float(np.sum(power[:-1] * np.diff(self.t[:n])))


def build_hybrid_diagram(params: RobotParams, ladder: Ladder, plan: HybridPlan, gains: TrackingGains,
                         time_step_s: float, start_bar: int, lqr_gains=None, gripper_params=None,
                         meshcat=None, motor_speed_limit: bool = True):
    """The ladder plant with the grippers, driven by a :class:`HybridTracker` through the
    :class:`.motors.ShoulderMotors` and a :class:`GripperSchedule` (drawn in ``meshcat`` if given). Returns
    (diagram, ladder_plant, grippers, tracker, motors)."""
    gripper_params = gripper_params or GripperParams()
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, time_step_s)
    initial = [-1, -1]
    initial[plan.phases[0].base_hand] = start_bar
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, gripper_params, tuple(initial)))
    origin = ladder.bar_positions[start_bar]
    tracker = builder.AddNamedSystem("hybrid_tracker", HybridTracker(plan, gains, lqr_gains, origin))
    schedule = builder.AddNamedSystem("gripper_schedule",
                                      GripperSchedule(plan, gripper_params.closing_time_s))
    motors = builder.AddNamedSystem("shoulder_motors", ShoulderMotors(params, motor_speed_limit))
    builder.Connect(lp.ladder_state_port, tracker.GetInputPort("ladder_state"))
    builder.Connect(tracker.GetOutputPort("u"), motors.GetInputPort("command"))
    builder.Connect(lp.ladder_state_port, motors.GetInputPort("ladder_state"))
    builder.Connect(motors.GetOutputPort("torque"), lp.torque_port)
    builder.Connect(lp.ladder_state_port, grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), lp.jaw_forces_port)
    builder.Connect(schedule.GetOutputPort("command"), grippers.GetInputPort("command"))
    if meshcat is not None:
        add_traverse_visualizer(builder, lp, meshcat)
    return builder.Build(), lp, grippers, tracker, motors


def simulate_hybrid(
    plan: HybridPlan,
    ladder: Ladder,
    start_bar: int,
    gains: TrackingGains | None = None,
    time_step_s: float = 2.5e-4,
    hang_s: float = 0.3,
    feedback: str = "tvlqr",
    gripper_params: GripperParams | None = None,
    meshcat=None,
    motor_speed_limit: bool = True,
) -> HybridSimResult:
    """Simulate ``plan`` on ``ladder``, its holding bar (the plan's origin) being bar ``start_bar``.

    The robot starts at rest in the plan's first state, its base hand (the left) holding ``start_bar``.
    The run ends ``hang_s`` after the plan (or after the first miss: the robot may then fall, as reported).
    ``feedback``: "tvlqr" (:func:`.lqr.tvlqr_gains` through every event) or "pd" (shoulders only).
    With ``meshcat`` the run is recorded there as an animation (``meshcat.StaticHtml()`` saves it).
    ``motor_speed_limit`` False: motors without the torque-speed line (the continuous torque alone).
    """
    if not (np.isfinite(time_step_s) and time_step_s > 0):
        raise ValueError(f"time_step_s = {time_step_s!r}: the plant step must be > 0 s")
    if feedback not in ("tvlqr", "pd"):
        raise ValueError(f"feedback = {feedback!r}: allowed 'tvlqr' or 'pd'")
    if plan.phases[0].base_hand != LEFT:
        raise ValueError("simulate_hybrid: the plan must start with the left hand holding")
    params = plan.params
    gains = gains or TrackingGains()
    lqr_gains = tvlqr_gains(plan) if feedback == "tvlqr" else None
    diagram, lp, grippers, tracker, motors = build_hybrid_diagram(
        params, ladder, plan, gains, time_step_s, start_bar, lqr_gains, gripper_params, meshcat,
        motor_speed_limit,
    )
    sim = LadderSimulator(diagram, lp, grippers)
    context = sim.context
    origin = ladder.bar_positions[start_bar]
    x0 = plan.phases[0].x[0]
    lp.set_ladder_state(context, swing_to_ladder(params, swing_state(x0, LEFT), LEFT, x0[:2] + origin))
    if meshcat is not None:
        meshcat.StartRecording()
    sim.initialize()
    motors_context = motors.GetMyContextFromRoot(context)
    grippers_context = grippers.GetMyContextFromRoot(context)
    log_t, log_x, log_u = [], [], []
    geo, bars = geometry_vector(params), lp.bar_positions
    pairs = [physical_pairs(pb.pairs, phase.base_hand) for pb, phase in zip(
        phase_pairs(params, bars - origin, x0, [p.spec.event for p in plan.phases],
                    [p.spec.catch_bar for p in plan.phases]), plan.phases, strict=True)]
    clearance = {"min": np.inf, "contact": None}

    def log(j: int) -> bool:
        """Log a sample and check phase j's link-bar pairs; False at a contact."""
        x = lp.ladder_state(context).copy()
        log_t.append(context.get_time())
        log_x.append(x)
        log_u.append(motors.GetOutputPort("torque").Eval(motors_context).copy())
        if not len(pairs[j]):
            return True
        gaps, _ = pair_gaps(geo, x[:5], bars, pairs[j])
        k = int(np.argmin(gaps))
        clearance["min"] = min(clearance["min"], float(gaps[k]))
        if gaps[k] <= 0.0 and clearance["contact"] is None:
            link, bar = pairs[j][k]
            clearance["contact"] = BarContact(context.get_time(), PHYSICAL_LINKS[link], int(bar),
                                              float(gaps[k]))
        return clearance["contact"] is None

    def advance(t_end: float, j: int) -> bool:
        while context.get_time() < t_end - 1e-12:
            sim.advance_to(min(context.get_time() + _DT_LOG_S, t_end))
            if not log(j):
                return False
        return True

    log(0)
    catches: list[CatchRecord] = []
    clear = True
    for j, phase in enumerate(plan.phases):
        spec = phase.spec
        if spec.catch_bar is None:
            clear = advance(phase.t[-1], j)
            if clear:
                continue
            # a contact before the flight's catch fails that catch
            catching = next((p for p in plan.phases[j:] if p.spec.catch_bar is not None), None)
            if catching is not None:
                hand = 1 - catching.base_hand
                bar, _ = nearest_bar(lp.bar_positions, np.asarray(catching.spec.catch_bar) + origin)
                g = GripperReading.of(grippers.GetOutputPort("gripper_state").Eval(grippers_context), hand)
                speed = float(np.linalg.norm(hand_velocities(params, log_x[-1])[hand]))
                gap = lp.gap_to_bar(context, hand, bar)
                catches.append(CatchRecord(hand, bar, float(catching.t[-1]), gap, speed, g.mode, False))
            break
        hand = 1 - phase.base_hand
        bar, _ = nearest_bar(lp.bar_positions, np.asarray(spec.catch_bar) + origin)
        # the gripper finishes closing at its first sample at or after the catch
        clear = advance(phase.t[-1] + 2 * _DT_LOG_S, j)
        g = GripperReading.of(grippers.GetOutputPort("gripper_state").Eval(grippers_context), hand)
        caught = clear and g.mode in (GripperMode.SEATING, GripperMode.CLOSED) and g.bar == bar
        catches.append(CatchRecord(hand, bar, float(phase.t[-1]), float(g.gap_at_close_m),
                                   float(g.speed_at_close_mps), g.mode, bool(caught)))
        if not caught:
            break
    if clear:
        advance(context.get_time() + hang_s, len(plan.phases) - 1)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return HybridSimResult(np.array(log_t), np.array(log_x), np.array(log_u), catches, ladder,
                           clearance["contact"], clearance["min"])


__all__ = ["TrackingGains", "plan_reference", "phase_coordinates", "phase_torque", "HybridTracker",
           "GripperSchedule", "CatchRecord", "BarContact", "HybridSimResult", "PHYSICAL_LINKS",
           "build_hybrid_diagram", "simulate_hybrid"]
