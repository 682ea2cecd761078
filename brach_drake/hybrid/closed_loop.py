"""The hybrid plans in closed loop: MPC through the phases, the time-adaptive catch, the stop-and-go fallback.

:class:`HybridMpc` (the robot's logic; it sees the measured ladder state and its grippers' modes) runs a
1 kHz law and, every ``1 / rate_hz``, re-plans the remaining phases:

* **Law** (1 kHz): the time-varying LQR about the latest plan (:func:`.lqr.tvlqr_gains`,
  :func:`.simulate.phase_torque`) in the current phase, limited to the motor torque. It never waits for a
  solve: a re-plan from the state at t drives from t + ``latency_s`` (the solve's time budget; the solve
  times are recorded to check it).
* **Re-plan** (``rate_hz``, default 20 Hz): the multi-phase AL-iLQR (:mod:`brach_drake.multiphase`) of the
  rest of the current phase (its remaining duration a decision, within what is left of its bounds) and the
  phases after it, from the measured state, warm-started from the latest plan with few iterations
  (``max_iterations``). A re-plan whose first catch misses the bar by more than ``accept_catch_error_m``
  or comes faster than the latest plan's by more than ``max_catch_speed_increase_mps`` is discarded (the
  law keeps the previous plan).
* **Catch** (the time-adaptive close of :mod:`brach_drake.control.catch`): near the catch the hand's path is
  predicted ``catch.prediction_horizon_s`` ahead from the measured state under the law (the controller's
  nominal model, RK4, through a planned release); the gripper is commanded closed when the predicted nearest
  approach is ``catch.closing_time_s`` away, so closing ends there, not at the planned time. A predicted
  approach farther than ``catch.close_margin`` capture radii is a miss at once (the gripper stays open).
  The phase switches on the gripper's report (SEATING or CLOSED on the bar), not on the clock: then the
  trailing hand lets go and the rest of the plan is shifted to start now.
* **Release** (a leap, ``adaptive_release``): within ``release_window_s`` of the latest plan's release the
  flight is predicted from the measured state for a release now and for later ones (every
  ``release_search_step_s``); the base hand lets go when no later release is predicted to pass nearer the
  target bar (the catch's approach rule applied to the release), at the window's end at the latest.
* **Fallback** (continuous traverses): after a missed catch the robot still hangs from its base bar. It
  re-plans one swing to the missed bar from the moving state (``fallback_swing_bounds_s``), catches it with
  both hands holding (stop), holds that pose for ``settle_s`` (shoulder PD), lets the trailing hand go and
  plans the rest of the traverse from rest (go), warm-started from the original plan. A miss in a flight
  (a leap) fails.

:func:`simulate_closed_loop` runs it in the Drake ladder plant with the grippers, a plant robot of its own
(model error), pushes (:class:`~brach_drake.disturbance.SpatialForceDisturbance`), the shoulder encoders in
whole counts, the actuator delay of a :class:`~brach_drake.control.chain.SensingOptions` and the motors'
torque-speed line (:class:`.motors.ShoulderMotors`), and checks every sample for link-bar contact
(:class:`ContactMonitor`: a contact ends the run and fails it). (The swing
estimator of :mod:`brach_drake.control.chain` estimates the pinned swing's six states only; the flight's
base position and rates are read from the plant here.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ..control.catch import CatchParams
from ..control.chain import SensingOptions
from ..disturbance import EncoderQuantizer, SpatialForceDisturbance, add_actuator_delay
from ..gripper_mode import GripperMode
from ..kinematics import wrap_to_branch
from ..multiphase import MultiPhaseOptions
from ..params import Ladder, RobotParams, check_positive, check_real
from ..traverse.gripper import GRIPPER_STATE, GripperParams, GripperReading, Grippers
from ..traverse.plant import (
    LADDER_STATE,
    LEFT,
    add_ladder_plant,
    nearest_bar,
    swing_state,
    swing_to_ladder,
    swing_torque_to_actuation,
)
from ..traverse.simulator import LadderSimulator
from .clearance import geometry_vector, link_segments, pair_gaps, start_bars
from .flight import hand_right, model_vector, rk4_step
from .lqr import PINNED, LqrWeights, tvlqr_gains
from .motors import ShoulderMotors
from .shooting import HybridPlan, MultiPhaseProblem, PhaseSpec, PlannedPhase
from .simulate import (
    PHYSICAL_LINKS,
    BarContact,
    CatchRecord,
    TrackingGains,
    phase_coordinates,
    phase_torque,
    plan_reference,
)

__all__ = ["HybridMpcOptions", "HybridMpcMode", "HybridMpc", "ClosedLoopResult", "predict_catch_approach",
           "replan_remaining", "ContactMonitor", "simulate_closed_loop"]

_SHOULDERS = LADDER_STATE.slice("shoulders")
_MIN_STEPS = 8
"""Fewest RK4 steps of a re-planned (truncated) phase."""
_CAUGHT = (GripperMode.SEATING, GripperMode.CLOSED)


@dataclass(frozen=True)
class HybridMpcOptions:
    """Options of :class:`HybridMpc` (SI units; the module docstring).

    Attributes:
        rate_hz: re-plan rate; latency_s: a re-plan drives from its state's time plus this (< 1 / rate_hz).
        max_iterations: iLQR iterations per re-plan (warm-started).
        horizon_catches: a re-plan's phases reach this many catches ahead (None: all remaining phases);
            the phases beyond follow the latest plan.
        min_horizon_s: no re-plan of a phase with less than this left.
        accept_catch_error_m, max_catch_speed_increase_mps: a re-plan whose first catch misses the bar's
            axis by more, or is faster by more than the latest plan's (a fast catch is fragile: at 2 m/s a
            1 ms timing error is 2 mm), is discarded.
        accept_bar_clearance_m: a re-plan whose links pass closer than this (surface gap, m) to a bar they
            must clear (:mod:`.clearance`, between the knots too) is discarded; 0: only one through a bar.
        replan, adaptive_catch, fallback: switch the three parts on (off: the plan's TVLQR, the planned
            close time, a miss ends the run).
        adaptive_release: release (a leap) when the flight predicted from the measured state passes
            nearest the target bar (:func:`predict_catch_approach` with ``release_s``), within
            ``release_window_s`` of the latest plan's release time, later releases predicted every
            ``release_search_step_s``; off: at the planned time.
        catch: the close timing (:class:`~brach_drake.control.catch.CatchParams`: closing time, margin,
            prediction horizon).
        fallback_swing_bounds_s, fallback_swing_steps, fallback_iterations: the stop-and-go swing after a
            miss (its duration range, RK4 steps, iterations; also those of the plan of the rest).
        settle_s: how long the robot hangs on both bars after a stop-and-go catch.
        max_fallbacks: stop-and-go swings in one run.
        law_rate_hz: the law's (and the catch logic's) rate.
        lqr: the TVLQR's weights.
    """

    rate_hz: float = 20.0
    latency_s: float = 0.02
    max_iterations: int = 5
    horizon_catches: int | None = 1
    min_horizon_s: float = 0.06
    accept_catch_error_m: float = 0.005
    max_catch_speed_increase_mps: float = 0.25
    accept_bar_clearance_m: float = 0.0
    replan: bool = True
    adaptive_catch: bool = True
    fallback: bool = True
    adaptive_release: bool = True
    release_window_s: float = 0.05
    release_search_step_s: float = 0.005
    catch: CatchParams = field(default_factory=CatchParams)
    fallback_swing_bounds_s: tuple[float, float] = (0.4, 2.0)
    fallback_swing_steps: int = 100
    fallback_iterations: int = 150
    settle_s: float = 0.4
    max_fallbacks: int = 2
    law_rate_hz: float = 1000.0
    lqr: LqrWeights = field(default_factory=LqrWeights)

    def __post_init__(self) -> None:
        owner = "HybridMpcOptions"
        check_real(owner, "rate_hz", self.rate_hz, 0.0, self.law_rate_hz, lo_open=True, unit="Hz")
        check_real(owner, "latency_s", self.latency_s, 0.0, 1.0 / self.rate_hz, hi_open=True, unit="s")
        for name in ("min_horizon_s", "accept_catch_error_m", "max_catch_speed_increase_mps", "settle_s",
                     "law_rate_hz", "release_window_s", "release_search_step_s"):
            check_positive(owner, name, getattr(self, name))
        check_real(owner, "accept_bar_clearance_m", self.accept_bar_clearance_m, 0.0, unit="m")
        for name, lo in (("max_iterations", 1), ("fallback_swing_steps", 2), ("fallback_iterations", 1),
                         ("max_fallbacks", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{owner}.{name} = {v!r}: must be an integer >= {lo}")
        h = self.horizon_catches
        if h is not None and (isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1):
            raise ValueError(f"{owner}.horizon_catches = {h!r}: must be None or an integer >= 1")
        lo, hi = self.fallback_swing_bounds_s
        if not 0 < lo < hi:
            raise ValueError(f"{owner}.fallback_swing_bounds_s = {self.fallback_swing_bounds_s!r}: need "
                             "0 < lo < hi (s)")
        if not isinstance(self.catch, CatchParams):
            raise ValueError(f"{owner}.catch = {self.catch!r}: must be a CatchParams")

    @property
    def period_s(self) -> float:
        return 1.0 / self.law_rate_hz


def _shifted(phases, dt: float) -> list[PlannedPhase]:
    return [replace(p, t=p.t + dt) for p in phases]


def _plan_with(plan: HybridPlan, phases) -> HybridPlan:
    return replace(plan, phases=list(phases))


def replan_remaining(problem: MultiPhaseProblem, plan: HybridPlan, t: float, x, elapsed_s: float,
                     max_iterations: int, min_horizon_s: float = 0.06,
                     horizon_catches: int | None = None,
                     at_bars: tuple[int | None, int | None] | None = None) -> tuple[HybridPlan, int] | None:
    """The remaining phases of ``plan`` re-planned from the free state ``x`` (the current phase's
    labelling) at time t, ``elapsed_s`` into its current phase ``plan.phases[0]``: that phase's rest (its
    duration a decision within what is left of its bounds, about as many steps as left) and the phases
    after it up to the ``horizon_catches``-th catch (None: all), warm-started from ``plan``
    (``max_iterations`` iLQR iterations); the phases beyond the horizon follow unchanged (shifted in time).
    ``at_bars`` (base, swing): the indices into ``problem.bars`` of the bars the hands were last at (the
    held or just released one, the one the swing hand let go of), exempt from the bar clearance as in the
    plan (:func:`.clearance.phase_pairs`); None: found from ``x``.
    Returns (the plan, its times from t, and how many of its phases were re-planned; its first phase's spec
    keeps the phase's bounds from the phase's start); None when less than ``min_horizon_s`` is left, or the
    solve fails."""
    p0 = plan.phases[0]
    spec0 = p0.spec
    lo, hi = spec0.duration_bounds_s
    left = float(p0.t[-1] - t)
    bounds = (max(lo - elapsed_s, 0.5 * min_horizon_s), hi - elapsed_s)
    if left < min_horizon_s or bounds[1] <= bounds[0]:
        return None
    guess = float(np.clip(left, *bounds))
    h = float(p0.t[1] - p0.t[0])
    n0 = max(_MIN_STEPS, int(round(guess / h)))
    grid = t + np.linspace(0.0, guess, n0 + 1)[:-1]
    u0 = np.column_stack([np.interp(grid, p0.t, p0.u[:, a]) for a in range(2)])
    specs = [replace(spec0, duration_bounds_s=bounds, duration_guess_s=guess, num_steps=n0)]
    torques, durations = [u0], [guess]
    head, catches = 1, int(spec0.catch_bar is not None)
    while head < len(plan.phases) and (horizon_catches is None or catches < horizon_catches):
        catches += int(plan.phases[head].spec.catch_bar is not None)
        head += 1
    for p in plan.phases[1:head]:
        specs.append(p.spec)
        torques.append(p.u[:-1])
        durations.append(float(np.clip(p.t[-1] - p.t[0], *p.spec.duration_bounds_s)))
    x0 = np.array(x, float)
    if spec0.pinned:  # the base hand is on its bar, at rest
        x0[:2], x0[5:7] = p0.x[0, :2], 0.0
    sub = replace(problem, phases=specs, x0=x0, base_hand=p0.base_hand,
                  at_bars=None if at_bars is None else (*at_bars, spec0.pinned))
    try:
        new = sub.solve(sub.join(torques, durations), MultiPhaseOptions(max_iterations=max_iterations))
    except ValueError:  # the warm start's rollout diverged
        return None
    if not all(np.all(np.isfinite(p.x)) for p in new.phases):
        return None
    phases = _shifted(new.phases, t)
    # the current phase keeps its bounds from its start (the next re-plan subtracts its whole elapsed time)
    whole = float(np.clip(elapsed_s + phases[0].t[-1] - t, lo, hi))
    phases[0] = replace(phases[0], spec=replace(phases[0].spec, duration_bounds_s=(lo, hi),
                                                duration_guess_s=whole))
    tail = plan.phases[head:]
    if tail:
        tail = _shifted(tail, phases[-1].t[-1] - tail[0].t[0])
    return _plan_with(new, phases + list(tail)), head


def _law(plan: HybridPlan, j: int, K, t: float, x, limit_nm: float) -> np.ndarray:
    """The TVLQR law's torque (clamped to the limit) in ``plan``'s phase j (its labelling)."""
    _, x_ref, u_ff = plan_reference(plan, t, j)
    x = np.array(x, float)
    x[2:5] = wrap_to_branch(x[2:5], x_ref[2:5])
    return np.clip(phase_torque(plan.phases[j], t, x, x_ref, u_ff, K), -limit_nm, limit_nm)


def _catch_index(plan: HybridPlan) -> int | None:
    return next((j for j, p in enumerate(plan.phases) if p.spec.catch_bar is not None), None)


@njit(cache=True)
def _law_rollout_nearest(prm, t, x, tt, xx, uu, KK, offsets, k_offsets, pinned, ends, shifts, c, bar,
                         limit_nm, step_s, num_steps, search_from):
    """The nearest approach (time, distance) of the right hand to ``bar`` from (t, x) under the TVLQR law of
    phases 0..c (:func:`_packed`), RK4 with the law's torque held over each step; a phase switches at its
    ``ends`` entry (the step shortened to reach it), its law evaluated at the time less its ``shifts``
    entry. The approach is sought from phase ``search_from`` on."""
    x = x.copy()
    best_t, best_d = t, np.inf
    if search_from == 0:
        h0 = hand_right(prm, x[:5])
        best_d = np.hypot(h0[0] - bar[0], h0[1] - bar[1])
    j, tau = 0, t
    dx = np.empty(10)
    for _ in range(num_steps):
        while j < c and tau >= ends[j] - 1e-12:
            j += 1
        a, b = offsets[j], offsets[j + 1]  # the phase's knots tt[a:b]
        tl = tau - shifts[j]
        tc = min(max(tl, tt[a]), tt[b - 1])
        i = min(max(np.searchsorted(tt[a:b], tc, side="right") - 1, 0), b - a - 2)
        f = (tc - tt[a + i]) / (tt[a + i + 1] - tt[a + i])
        nk = k_offsets[j + 1] - k_offsets[j]
        ik = int(min(max((tl - tt[a]) / (tt[b - 1] - tt[a]) * nk, 0.0), nk - 1.0))
        K = KK[k_offsets[j] + ik]
        for r in range(10):
            ref = xx[a + i, r] + f * (xx[a + i + 1, r] - xx[a + i, r])
            d = x[r] - ref
            if 2 <= r <= 4:
                d -= 2.0 * np.pi * np.round(d / (2.0 * np.pi))
            dx[r] = d
        u = np.empty(2)
        for r in range(2):
            ff = uu[a + i, r] + f * (uu[a + i + 1, r] - uu[a + i, r]) if tl <= tt[b - 1] else 0.0
            acc = ff
            for cc in range(10):
                acc -= K[r, cc] * dx[cc]
            u[r] = min(max(acc, -limit_nm), limit_nm)
        h = step_s
        if j < c and tau + step_s > ends[j]:
            h = max(ends[j] - tau, 1e-9)  # to the switch exactly
        x = rk4_step(prm, x, u, u, h, pinned[j])
        tau += h
        if j < search_from:
            continue
        hp = hand_right(prm, x[:5])
        d = np.hypot(hp[0] - bar[0], hp[1] - bar[1])
        if d < best_d:
            best_t, best_d = tau, d
        elif d > best_d + 0.02:  # well past the nearest approach
            break
    return best_t, best_d


_PACKED: list = [None, None, None]
"""The latest (plan, gains, packed arrays) of :func:`_packed` (a re-plan replaces both)."""


def _packed(plan: HybridPlan, gains, c: int):
    """Phases 0..c of ``plan`` and their gains as flat arrays for ``_law_rollout_nearest``: knot times,
    states, torques, gains padded to the 10 free coordinates (a pinned phase's six of
    :data:`.lqr.PINNED`), and the offsets of each phase."""
    if _PACKED[0] is plan and _PACKED[1] is gains and _PACKED[2][0] == c:
        return _PACKED[2][1]
    phases = plan.phases[:c + 1]
    Ks = []
    for p, K in zip(phases, gains, strict=False):
        full = np.zeros((len(K), 2, 10))
        full[:, :, PINNED if p.spec.pinned else slice(None)] = K
        Ks.append(full)
    out = (np.concatenate([p.t for p in phases]), np.ascontiguousarray(np.vstack([p.x for p in phases])),
           np.ascontiguousarray(np.vstack([p.u for p in phases])), np.ascontiguousarray(np.vstack(Ks)),
           np.cumsum([0] + [len(p.t) for p in phases]), np.cumsum([0] + [len(K) for K in Ks]),
           np.array([p.spec.pinned for p in phases]))
    _PACKED[:] = [plan, gains, (c, out)]
    return out


def predict_catch_approach(prm: np.ndarray, plan: HybridPlan, gains, t: float, x, limit_nm: float,
                           horizon_s: float, step_s: float = 2e-3,
                           release_s: float | None = None) -> tuple[float, float]:
    """(time s, distance m) of the catching hand's nearest approach to its bar (the first catch of
    ``plan``) over ``horizon_s`` from the free state x at t (phase 0's labelling), predicted under the
    TVLQR law of ``plan`` with the model ``prm`` (:func:`.flight.model_vector`), pinned or free as the plan's
    phase at each time (through a planned release); compiled (``_law_rollout_nearest``).

    ``release_s``: the release (phase 0, a release phase) at this time instead of the planned one, the
    phases after it shifted in time with it (their law from the release on); the approach is then sought
    in the flight only (``horizon_s`` counted from the release)."""
    c = _catch_index(plan)
    bar = np.asarray(plan.phases[c].spec.catch_bar, float)
    ends = np.array([float(p.t[-1]) for p in plan.phases[:c + 1]])
    shifts = np.zeros(c + 1)
    search_from = 0
    if release_s is not None:
        if plan.phases[0].spec.event != "release" or c == 0:
            raise ValueError("predict_catch_approach: release_s needs a plan whose phase 0 is a release")
        shifts[1:] = float(release_s) - ends[0]
        ends[1:] += shifts[1:]
        ends[0] = float(release_s)
        horizon_s += max(float(release_s) - t, 0.0)
        search_from = 1
    tt, xx, uu, KK, offsets, k_offsets, pinned = _packed(plan, gains, c)
    best_t, best_d = _law_rollout_nearest(prm, float(t), np.asarray(x, float), tt, xx, uu, KK, offsets,
                                          k_offsets, pinned, ends, shifts, c, bar, float(limit_nm),
                                          float(step_s), int(round(horizon_s / step_s)), search_from)
    return float(best_t), float(best_d)


@dataclass(frozen=True)
class HybridMpcMode:
    """:class:`HybridMpc`'s abstract state (replaced, never mutated): the latest plan (its first phase the
    current one) and TVLQR gains, the physical holding hand, the stage ("run", "fallback", "settle", "done",
    "failed"), the gripper commands, the bars the hands were last at (the re-plans' clearance exemptions),
    the release time and the records (catches, solve times, re-plan and fallback counts)."""

    plan: HybridPlan | None  # phases[0] is the current phase
    gains: tuple
    base: int  # the physical holding hand of the current phase
    stage: str  # "run" | "fallback" | "settle" | "done" | "failed"
    phase_start_s: float
    segment_start_s: float
    command: tuple[float, float]
    closing: bool = False  # the catching hand has been commanded closed
    pending: tuple | None = None  # (install time, plan, gains)
    last_replan_s: float = -np.inf
    settle_until_s: float = 0.0
    hold: np.ndarray | None = None  # the free state held on two bars while settling (base labelling)
    rest: tuple = ()  # the original plan's phases after a missed catch (the stop-and-go's go)
    catches: tuple = ()
    solve_times_s: tuple = ()
    replans: int = 0
    rejected: int = 0
    fallbacks: int = 0
    # (base, swing): the problem's bars the base hand holds (or let go of) and the swing hand let go of
    at_bars: tuple = (None, None)
    released_s: float | None = None  # when the base hand let go (a leap), None before

    def __deepcopy__(self, memo) -> HybridMpcMode:
        # immutable (its plans' arrays are never written): Drake's copies of the state may share it
        return self


class HybridMpc(LeafSystem):
    """MPC through the phases of ``plan`` with the adaptive catch and the fallback (module docstring).

    ``problem``: the :class:`~.shooting.MultiPhaseProblem` that made ``plan`` (its limits, weights and
    catch bound are the re-plans'); ``ladder`` and ``origin`` (world x, z of the plan's origin bar): where
    the bars are. Input ``ladder_state`` (10, measured, physical), ``gripper_state``
    (:data:`~brach_drake.traverse.gripper.GRIPPER_STATE`); outputs ``u`` (2, physical shoulder torques) and
    ``command`` (2, gripper close commands), held between samples.

    Input ports:
        ``ladder_state``: the measured physical ladder state (shoulders in whole encoder counts)
        ``gripper_state``: both grippers' states (GRIPPER_STATE): the catch is switched on their report

    Output ports:
        ``u``: physical shoulder torques [left, right] (N m), held between samples
        ``command``: left, right gripper commands: 1 close, 0 open
    """

    def __init__(self, problem: MultiPhaseProblem, plan: HybridPlan, ladder: Ladder, origin,
                 options: HybridMpcOptions | None = None, gripper_params: GripperParams | None = None):
        super().__init__()
        self.options = options or HybridMpcOptions()
        if plan.phases[0].base_hand != problem.base_hand:
            raise ValueError("HybridMpc: the plan's first base hand differs from the problem's")
        self.problem, self.params = problem, problem.params
        self._prm = model_vector(self.params)
        self._limit = float(problem.torque_limit_nm)
        self._origin = np.asarray(origin, float)
        self._bars = np.asarray(ladder.bar_positions, float)
        self._radius = (gripper_params or GripperParams()).radius(self.params)
        o = self.options
        gains = tuple(tvlqr_gains(plan, o.lqr))
        command = [0.0, 0.0]
        command[plan.phases[0].base_hand] = 1.0
        at = (None, None) if problem.bars is None else start_bars(self.params, problem.bars, problem.x0)
        self.initial_mode = HybridMpcMode(plan, gains, plan.phases[0].base_hand, "run", 0.0, 0.0,
                                          tuple(command), at_bars=at)
        self._x = self.DeclareVectorInputPort("ladder_state", LADDER_STATE.size)
        self._g = self.DeclareVectorInputPort("gripper_state", GRIPPER_STATE.size)
        self._mode = self.DeclareAbstractState(AbstractValue.Make(self.initial_mode))
        self._u = self.DeclareDiscreteState(2)
        self._cmd = self.DeclareDiscreteState(np.array(command))
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("command", self._cmd)
        self.DeclarePeriodicUnrestrictedUpdateEvent(o.period_s, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)

    # -- helpers ---------------------------------------------------------------------------------
    def mode(self, context) -> HybridMpcMode:
        return context.get_abstract_state(self._mode).get_value()

    def _bar_index(self, catch_bar) -> int:
        return nearest_bar(self._bars, np.asarray(catch_bar) + self._origin)[0]

    def _problem_bar(self, catch_bar) -> int | None:
        """The index into ``problem.bars`` of a catch bar (plan coordinates); None without bars."""
        if self.problem.bars is None:
            return None
        return nearest_bar(self.problem.bars, np.asarray(catch_bar, float))[0]

    def _sub_problem(self, m: HybridMpcMode, specs, x0, base: int, holding: bool) -> MultiPhaseProblem:
        """The problem of ``specs`` from the free state x0 (base hand ``base``), its clearance exemptions
        from the bars the hands were last at (``m.at_bars``)."""
        at = None if self.problem.bars is None else (*m.at_bars, holding)
        return replace(self.problem, phases=list(specs), x0=x0, base_hand=base, at_bars=at)

    def _free_state(self, m: HybridMpcMode, x_ladder, phase: PlannedPhase) -> np.ndarray:
        return phase_coordinates(self.params, x_ladder, m.base, self._origin, phase.x[0])

    def _timed(self, m: HybridMpcMode, solve, old_gains=()):
        """Run ``solve`` (-> None, or (plan, head): its first ``head`` phases new, the rest those of
        ``old_gains``'s plan) and the TVLQR of the new phases, timed together."""
        start = time.perf_counter()
        out = solve()
        plan = gains = None
        if out is not None:
            plan, head = out
            new = tuple(tvlqr_gains(_plan_with(plan, plan.phases[:head]), self.options.lqr))
            gains = new + tuple(old_gains[len(old_gains) - (len(plan.phases) - head):]) if head < len(
                plan.phases) else new
        return plan, gains, replace(m, solve_times_s=m.solve_times_s + (time.perf_counter() - start,))

    def _acceptable(self, plan: HybridPlan, latest: HybridPlan | None = None) -> bool:
        """A (re-)plan is used if it reaches its first bar within ``accept_catch_error_m``, keeps
        ``accept_bar_clearance_m`` from the bars it must clear and (a re-plan) is no more than
        ``max_catch_speed_increase_mps`` faster than the ``latest`` plan."""
        o = self.options
        if not (plan.catch_errors_m.size and plan.catch_errors_m[0] <= o.accept_catch_error_m):
            return False
        if plan.min_bar_clearance_m < o.accept_bar_clearance_m:  # the contact check of every plan
            return False
        if latest is None:
            return True
        speeds = [self.problem.catch_terms(p.phases)[1] for p in (plan, latest)]
        return bool(speeds[0][0] <= speeds[1][0] + o.max_catch_speed_increase_mps)

    def _record(self, m: HybridMpcMode, hand: int, bar: int, t: float, g: GripperReading,
                caught: bool) -> HybridMpcMode:
        rec = CatchRecord(hand, bar, t, float(g.gap_at_close_m), float(g.speed_at_close_mps), g.mode, caught)
        return replace(m, catches=m.catches + (rec,))

    # -- the sample ------------------------------------------------------------------------------
    def _update(self, context, state) -> None:
        t = context.get_time()
        m = self.step(self.mode(context), t, self._x.Eval(context), self._g.Eval(context))
        u = self.torque(m, t, self._x.Eval(context))
        state.get_mutable_abstract_state(self._mode).set_value(m)
        state.get_mutable_discrete_state(self._u).SetFromVector(u)
        state.get_mutable_discrete_state(self._cmd).SetFromVector(m.command)

    def torque(self, m: HybridMpcMode, t: float, x_ladder) -> np.ndarray:
        """The physical shoulder torques of mode ``m`` at t: the TVLQR law in the current phase; while
        settling on two bars the shoulder PD of :class:`~.simulate.TrackingGains` holding the pose of the
        catch at rest; zero after the end or a failure."""
        if m.stage == "settle":
            x = phase_coordinates(self.params, x_ladder, m.base, self._origin, m.hold)
            u = phase_torque(m.plan.phases[0], t, x, m.hold, np.zeros(2), None, TrackingGains())
            return swing_torque_to_actuation(np.clip(u, -self._limit, self._limit), m.base)
        if m.stage not in ("run", "fallback") or m.plan is None:
            return np.zeros(2)
        x = self._free_state(m, x_ladder, m.plan.phases[0])
        return swing_torque_to_actuation(_law(m.plan, 0, m.gains[0], t, x, self._limit), m.base)

    def step(self, m: HybridMpcMode, t: float, x_ladder, gripper_state) -> HybridMpcMode:
        """The logic of one sample (module docstring): install, catch/miss, release, re-plan, close."""
        o = self.options
        if m.pending is not None and t >= m.pending[0] - 1e-9:
            m = replace(m, plan=m.pending[1], gains=m.pending[2], pending=None)
        if m.stage == "settle":
            return self._after_settle(m, t, x_ladder) if t >= m.settle_until_s - 1e-9 else m
        if m.stage not in ("run", "fallback"):
            return m
        phase = m.plan.phases[0]
        hand = 1 - m.base
        # the catch: on the gripper's report
        if m.closing and phase.spec.catch_bar is not None:
            g = GripperReading.of(gripper_state, hand)
            bar = self._bar_index(phase.spec.catch_bar)
            if g.mode in _CAUGHT:
                return self._caught(self._record(m, hand, bar, t, g, g.bar == bar), t, x_ladder, g.bar == bar)
            if g.mode == GripperMode.MISSED:
                return self._missed(self._record(m, hand, bar, t, g, False), t, x_ladder)
        # a release: adaptive, or at the latest plan's time
        if phase.spec.event == "release" and self._release_due(m, t, x_ladder):
            command = list(m.command)
            command[m.base] = 0.0
            rest = _shifted(m.plan.phases[1:], t - float(phase.t[-1]))  # the flight starts now
            m = replace(m, plan=_plan_with(m.plan, rest), gains=m.gains[1:], phase_start_s=t,
                        command=tuple(command), last_replan_s=-np.inf, pending=None, released_s=t)
            phase = m.plan.phases[0]
        x = self._free_state(m, x_ladder, phase)
        # the re-plan (its result drives from t + latency)
        if o.replan and t - m.last_replan_s >= 1.0 / o.rate_hz - 1e-9 and not m.closing:
            at = None if self.problem.bars is None else m.at_bars
            plan, gains, m = self._timed(m, lambda: replan_remaining(
                self.problem, m.plan, t, x, t - m.phase_start_s, o.max_iterations, o.min_horizon_s,
                o.horizon_catches, at), m.gains)
            m = replace(m, last_replan_s=t)
            if plan is not None and self._acceptable(plan, m.plan):
                m = replace(m, pending=(t + o.latency_s, plan, gains), replans=m.replans + 1)
            elif plan is not None:
                m = replace(m, rejected=m.rejected + 1)
        # the close
        c = _catch_index(m.plan)
        if c is not None and not m.closing:
            m = self._maybe_close(m, t, x, x_ladder, c)
        return m

    def _release_due(self, m: HybridMpcMode, t: float, x_ladder) -> bool:
        """Whether the base hand lets go now (phase 0 a release). Adaptive (``adaptive_release``): within
        ``release_window_s`` of the latest plan's release, the flight is predicted from the measured state
        (:func:`predict_catch_approach`) for a release now, one law period later and every
        ``release_search_step_s`` after that to the window's end; the hand lets go when no later release is
        predicted to pass nearer the bar (the predicted approach cannot be improved by waiting), and at the
        window's end at the latest. Otherwise at the planned time."""
        o = self.options
        t_plan = float(m.plan.phases[0].t[-1])
        if not o.adaptive_release:
            return t >= t_plan - 1e-9
        if t < t_plan - o.release_window_s - 1e-9:
            return False
        if t >= t_plan + o.release_window_s - 1e-9:
            return True
        x = self._free_state(m, x_ladder, m.plan.phases[0])
        horizon = float(m.plan.phases[_catch_index(m.plan)].t[-1] - t_plan) + o.catch.prediction_horizon_s

        def nearest(release_s: float) -> float:
            return predict_catch_approach(self._prm, m.plan, m.gains, t, x, self._limit, horizon,
                                          release_s=release_s)[1]

        now = nearest(t)
        later = np.r_[t + o.period_s, np.arange(t + o.release_search_step_s, t_plan + o.release_window_s,
                                                o.release_search_step_s)]
        return all(nearest(float(r)) >= now for r in later)

    def _maybe_close(self, m: HybridMpcMode, t: float, x, x_ladder, c: int) -> HybridMpcMode:
        o, cp = self.options, self.options.catch
        hand = 1 - m.base
        t_planned = float(m.plan.phases[c].t[-1])
        if not o.adaptive_catch:
            due, miss = t >= t_planned - cp.closing_time_s - 1e-9, False
        else:
            if t < 0.5 * (m.segment_start_s + t_planned) or t_planned - t > cp.prediction_horizon_s:
                return m
            if o.adaptive_release and m.plan.phases[0].spec.event == "release":
                return m  # closes in the flight, after the release has set it
            t_star, d_star = predict_catch_approach(self._prm, m.plan, m.gains, t, x, self._limit,
                                                    cp.prediction_horizon_s)
            due = t_star - t <= cp.closing_time_s + 0.5 * o.period_s
            miss = due and d_star > cp.close_margin * self._radius
        if not due:
            return m
        if miss:
            bar = self._bar_index(m.plan.phases[c].spec.catch_bar)
            rec = CatchRecord(hand, bar, t, float("nan"), float("nan"), GripperMode.OPEN, False)
            return self._missed(replace(m, catches=m.catches + (rec,)), t, x_ladder)
        command = list(m.command)
        command[hand] = 1.0
        return replace(m, command=tuple(command), closing=True)

    def _caught(self, m: HybridMpcMode, t: float, x_ladder, on_target: bool) -> HybridMpcMode:
        hand = 1 - m.base
        if not on_target:
            return replace(m, stage="failed")
        phase = m.plan.phases[0]
        command = [1.0, 1.0]
        at = (self._problem_bar(phase.spec.catch_bar), m.at_bars[0])  # the caught bar, the one let go of
        if m.stage == "fallback":  # stop: hold the pose on both bars, then go
            hold = phase_coordinates(self.params, x_ladder, hand, self._origin, np.zeros(10))
            hold[5:] = 0.0
            return replace(m, stage="settle", settle_until_s=t + self.options.settle_s, command=(1.0, 1.0),
                           closing=False, base=hand, hold=hold, at_bars=at)
        if phase.spec.event != "catch" or len(m.plan.phases) == 1:
            return replace(m, stage="done", command=(1.0, 1.0), closing=False)
        command[m.base] = 0.0  # the trailing hand lets go at the catch
        rest = m.plan.phases[1:]
        rest = _shifted(rest, t - rest[0].t[0])
        return replace(m, plan=_plan_with(m.plan, rest), gains=m.gains[1:], base=hand, phase_start_s=t,
                       segment_start_s=t, command=tuple(command), closing=False, last_replan_s=-np.inf,
                       pending=None, at_bars=at)

    def _missed(self, m: HybridMpcMode, t: float, x_ladder) -> HybridMpcMode:
        o = self.options
        command = list(m.command)
        command[1 - m.base] = 0.0
        m = replace(m, command=tuple(command), closing=False, pending=None)
        phase = m.plan.phases[0]
        if not (o.fallback and phase.spec.pinned and m.fallbacks < o.max_fallbacks):
            return replace(m, stage="failed")
        lo, hi = o.fallback_swing_bounds_s
        spec = PhaseSpec(True, (lo, hi), float(np.clip(1.0, lo, hi)), o.fallback_swing_steps, None,
                         phase.spec.catch_bar)
        x = self._free_state(m, x_ladder, phase)
        x[:2], x[5:7] = phase.x[0, :2], 0.0
        sub = self._sub_problem(m, [spec], x, m.base, True)

        def solve():
            try:
                new = sub.solve(None, MultiPhaseOptions(max_iterations=o.fallback_iterations))
            except ValueError:
                return None
            return _plan_with(new, _shifted(new.phases, t)), 1

        plan, gains, m = self._timed(m, solve)
        if plan is None or not self._acceptable(plan):
            return replace(m, stage="failed")
        rest = m.rest if m.stage == "fallback" else tuple(m.plan.phases[1:])
        return replace(m, stage="fallback", rest=rest, fallbacks=m.fallbacks + 1, segment_start_s=t,
                       phase_start_s=t, plan=plan, gains=gains, last_replan_s=t)

    def _after_settle(self, m: HybridMpcMode, t: float, x_ladder) -> HybridMpcMode:
        """The go after a stop: the rest of the traverse from rest, or done."""
        if not m.rest:
            return replace(m, stage="done")
        command = [1.0, 1.0]
        command[1 - m.base] = 0.0  # the trailing hand lets go
        first = m.rest[0]
        x = phase_coordinates(self.params, x_ladder, m.base, self._origin, first.x[0])
        x[:2], x[5:7] = first.x[0, :2], 0.0
        specs = [p.spec for p in m.rest]
        sub = self._sub_problem(m, specs, x, m.base, True)
        z0 = sub.join([p.u[:-1] for p in m.rest], [float(p.t[-1] - p.t[0]) for p in m.rest])

        def solve():
            try:
                new = sub.solve(z0, MultiPhaseOptions(max_iterations=self.options.fallback_iterations))
            except ValueError:
                return None
            return _plan_with(new, _shifted(new.phases, t)), len(new.phases)

        plan, gains, m = self._timed(m, solve)
        if plan is None or not self._acceptable(plan):
            return replace(m, stage="failed")
        return replace(m, stage="run", plan=plan, gains=gains, rest=(), phase_start_s=t, segment_start_s=t,
                       command=tuple(command), last_replan_s=t)


class ContactMonitor:
    """The run's link-bar contact check (the simulation's, not the controller's): every sample, the surface
    gap (:func:`.clearance.pair_gaps`, physical labelling: the left arm, the body, the right arm) of every
    link and bar except a hand's arm and the bar it holds or last held, and the catching hand's arm and the
    next target bar (the plan's exemptions, :func:`.clearance.phase_pairs`, read from the grippers instead
    of the plan, so a fallback or a shifted release is covered too). The first gap <= 0 is the contact.

    ``bars`` (n, 2): the world bar axes; ``targets``: the bars to catch, in order; ``holds``: the bar each
    hand holds at the start (-1 none). A hand that holds no bar at the start last held the bar its gripper
    centre is at (within ``capture_radius_m``), if any."""

    def __init__(self, params: RobotParams, bars, targets, holds, x_ladder, capture_radius_m: float):
        self._geo = geometry_vector(params)
        self._bars = np.ascontiguousarray(bars, dtype=float)
        self._targets = list(targets)
        self._next = 0
        self._last = list(holds)
        self._base = next(h for h in (0, 1) if holds[h] >= 0)
        seg, _ = link_segments(self._geo, np.asarray(x_ladder, float)[:5])
        for h, hand in enumerate((seg[0, 0], seg[2, 1])):  # the left hand, the right hand
            if self._last[h] < 0:
                b, d = nearest_bar(self._bars, hand)
                self._last[h] = b if d <= capture_radius_m else -1
        self._pairs: dict[tuple, np.ndarray] = {}
        self.min_gap_m = np.inf
        self.contact: BarContact | None = None

    def _checked(self, key: tuple) -> np.ndarray:
        """The checked (link, bar) pairs for (last bar left, last bar right, target, catching hand)."""
        if key not in self._pairs:
            exempt = {(0 if h == LEFT else 2, b) for h, b in enumerate(key[:2]) if b >= 0}
            if key[2] >= 0:
                exempt.add((0 if key[3] == LEFT else 2, key[2]))
            self._pairs[key] = np.array([(k, b) for k in range(3) for b in range(len(self._bars))
                                         if (k, b) not in exempt], dtype=np.int64).reshape(-1, 2)
        return self._pairs[key]

    def update(self, t: float, x_ladder, gripper_state) -> BarContact | None:
        """Check one sample; returns the first contact so far (None: none)."""
        holds = []
        for h in (0, 1):
            g = GripperReading.of(gripper_state, h)
            holds.append(g.bar if g.mode in _CAUGHT and g.bar >= 0 else -1)
            if holds[h] >= 0:
                self._last[h] = holds[h]
                if self._next < len(self._targets) and holds[h] == self._targets[self._next]:
                    self._next += 1
        if sum(b >= 0 for b in holds) == 1:
            self._base = 0 if holds[0] >= 0 else 1
        catching = -1 if all(b >= 0 for b in holds) else 1 - self._base
        target = self._targets[self._next] if catching >= 0 and self._next < len(self._targets) else -1
        pairs = self._checked((self._last[0], self._last[1], target, catching))
        gaps, _ = pair_gaps(self._geo, np.asarray(x_ladder, float)[:5], self._bars, pairs)
        k = int(np.argmin(gaps))
        self.min_gap_m = min(self.min_gap_m, float(gaps[k]))
        if gaps[k] <= 0.0 and self.contact is None:
            self.contact = BarContact(t, PHYSICAL_LINKS[pairs[k, 0]], int(pairs[k, 1]), float(gaps[k]))
        return self.contact


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop run: times (s), physical ladder states (N, 10), torques applied by the motors (N, 2),
    the catch attempts (in order), the bars the traverse had to reach, the controller's final stage, its
    solve times (s), counts of accepted and discarded re-plans and of stop-and-go fallbacks, the first
    link-bar contact (:class:`ContactMonitor`; None: none; a contact ends the run and fails it) and the
    smallest surface gap of a link and a bar it must clear (m), and the release time (s, a leap's)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    catches: list[CatchRecord]
    target_bars: list[int]
    stage: str
    solve_times_s: list[float]
    replans: int
    rejected: int
    fallbacks: int
    contact: BarContact | None = None
    min_bar_clearance_m: float = np.inf
    release_s: float | None = None  # when the base hand let go (a leap); None: no release

    @property
    def completed(self) -> bool:
        """Every bar of the traverse (or the leap's) caught, in order (after fallbacks, if any), and no link
        touched a bar."""
        return (self.stage == "done" and self.contact is None
                and [c.bar for c in self.catches if c.caught] == self.target_bars)

    @property
    def completed_without_fallback(self) -> bool:
        return self.completed and self.fallbacks == 0


def simulate_closed_loop(
    problem: MultiPhaseProblem,
    plan: HybridPlan,
    ladder: Ladder,
    start_bar: int,
    options: HybridMpcOptions | None = None,
    plant_params: RobotParams | None = None,
    pushes=(),
    sensing: SensingOptions | None = None,
    time_step_s: float = 1e-3,
    hang_s: float = 0.2,
    extra_time_s: float = 3.0,
    motor_speed_limit: bool = True,
) -> ClosedLoopResult:
    """Run :class:`HybridMpc` on ``plan`` (made by ``problem``) in the ladder plant of ``plant_params``
    (default the plan's robot) under ``pushes`` (world-timed :class:`~brach_drake.disturbance.Push`), the
    robot starting at rest in the plan's first state with its base hand on ``start_bar`` (the plan's
    origin). ``sensing``: its encoder counts on the shoulders and its actuator delay (default
    :class:`~brach_drake.control.chain.SensingOptions`; ``true_state``: no quantization). The commanded
    torques reach the plant through :class:`.motors.ShoulderMotors` (the plant robot's torque-speed line;
    ``motor_speed_limit`` False: its continuous torque alone). Runs until the controller is done or failed
    (then ``hang_s`` more), at most ``extra_time_s`` past the plan's end, or until a link touches a bar
    (:class:`ContactMonitor`: the run fails)."""
    options = options or HybridMpcOptions()
    sensing = SensingOptions() if sensing is None else sensing
    check_positive("simulate_closed_loop", "time_step_s", time_step_s, "s")
    if plan.phases[0].base_hand != LEFT:
        raise ValueError("simulate_closed_loop: the plan must start with the left hand holding")
    plant_params = plant_params or plan.params
    gripper_params = GripperParams()
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, plant_params, ladder, time_step_s, external_forces=True)
    initial = [-1, -1]
    initial[LEFT] = start_bar
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, gripper_params, tuple(initial)))
    origin = ladder.bar_positions[start_bar]
    mpc = builder.AddNamedSystem("hybrid_mpc",
                                 HybridMpc(problem, plan, ladder, origin, options, gripper_params))
    push = builder.AddNamedSystem("pushes", SpatialForceDisturbance(lp.plant, pushes))
    builder.Connect(push.get_output_port(), lp.external_forces_port)
    measured = lp.ladder_state_port
    if not sensing.true_state:
        enc = builder.AddNamedSystem("shoulder_encoders", EncoderQuantizer(
            sensing.sensors.counts_per_rev, 5, tuple(range(10)[_SHOULDERS])))
        builder.Connect(measured, enc.get_input_port())
        measured = enc.get_output_port()
    builder.Connect(measured, mpc.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("gripper_state"), mpc.GetInputPort("gripper_state"))
    motors = builder.AddNamedSystem("shoulder_motors", ShoulderMotors(plant_params, motor_speed_limit))
    builder.Connect(lp.ladder_state_port, motors.GetInputPort("ladder_state"))
    builder.Connect(motors.GetOutputPort("torque"), lp.torque_port)
    drive = add_actuator_delay(builder, motors.GetInputPort("command"), sensing.actuator_delay_s,
                               period_s=sensing.period_s)
    builder.Connect(mpc.GetOutputPort("u"), drive)
    builder.Connect(lp.ladder_state_port, grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), lp.jaw_forces_port)
    builder.Connect(mpc.GetOutputPort("command"), grippers.GetInputPort("command"))
    diagram = builder.Build()
    sim = LadderSimulator(diagram, lp, grippers)
    context = sim.context
    x0 = plan.phases[0].x[0]
    lp.set_ladder_state(context, swing_to_ladder(plant_params, swing_state(x0, LEFT), LEFT, x0[:2] + origin))
    sim.initialize()
    mpc_context = mpc.GetMyContextFromRoot(context)
    motors_context = motors.GetMyContextFromRoot(context)
    grippers_context = grippers.GetMyContextFromRoot(context)
    targets = [nearest_bar(lp.bar_positions, np.asarray(p.spec.catch_bar) + origin)[0]
               for p in plan.phases if p.spec.catch_bar is not None]
    monitor = ContactMonitor(plant_params, lp.bar_positions, targets, initial, lp.ladder_state(context),
                             gripper_params.radius(plant_params))
    log_t, log_x, log_u = [], [], []
    t_end = float(plan.phases[-1].t[-1]) + extra_time_s
    end_at = None
    while context.get_time() < t_end - 1e-12:
        sim.advance_to(min(context.get_time() + options.period_s, t_end))
        x = lp.ladder_state(context).copy()
        log_t.append(context.get_time())
        log_x.append(x)
        log_u.append(motors.GetOutputPort("torque").Eval(motors_context).copy())
        gripper_state = grippers.GetOutputPort("gripper_state").Eval(grippers_context)
        if monitor.update(context.get_time(), x, gripper_state) is not None:
            break  # a link struck a bar: the run fails
        stage = mpc.mode(mpc_context).stage
        if stage in ("done", "failed") and end_at is None:
            end_at = context.get_time() + hang_s
            t_end = min(t_end, end_at)
    m = mpc.mode(mpc_context)
    return ClosedLoopResult(np.array(log_t), np.array(log_x), np.array(log_u), list(m.catches), targets,
                            m.stage, list(m.solve_times_s), m.replans, m.rejected, m.fallbacks,
                            monitor.contact, monitor.min_gap_m, m.released_s)

