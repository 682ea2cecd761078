"""Model-predictive swing control: re-plan with the iLQR from the latest estimate, track between re-plans.

:class:`SwingMpc` re-solves the paper's swing problem (eq. 2-4: the plan's running cost, goal and knot grid)
at ``rate_hz`` (default 50 Hz) with :class:`brach_drake.replan.SwingReplanner`, on the controller's own
nominal model. Its terminal cost is by default the catch's own measure, the swing hand's distance from the
bar (``MpcOptions.terminal_cost = "hand"``; the plan's joint-angle Qf with ``"paper"``). Between re-plans
it applies its latest plan with that plan's iLQR gains at 1 kHz, u = u*(t) + K(t) (x_hat - x*(t))
(:class:`~brach_drake.control.tvlqr.GainSchedule`).

Horizon: **shrinking**, to a catch time fixed per attempt. The swing problem's cost is defined at the
catch (Qf on the goal), so a receding horizon of fixed length would end off the bar; making the catch time
a decision variable would multiply the solves per re-plan by the number of candidate times, while the
hand's arrival time is set mostly by the pendulum dynamics the 1.2 N m motors can only nudge. The catch
*instant* is instead adapted by the catch logic (:mod:`brach_drake.control.catch`): the gripper closes at
the predicted nearest approach. Only a retry chooses a new catch time: from a few candidates after the
miss, the earliest whose plan ends within a quarter of the capture radius (else the best one).

Latency: a re-plan started at tick t_k from x_hat(t_k) starts at the first knot at/after t_k + L, from the
state predicted there (the nominal model under the current plan's law), and takes effect only at t_k + L:
``latency_s`` fixed (reproducible), or None for the measured wall time of the solve rounded up to whole
1 kHz ticks. Until then the previous plan keeps acting.

Catch prediction: near the bar the active plan is up to a re-plan period plus the latency old; the approach
reported to the catch logic is then predicted every 5 ms under the active plan's law from the latest
estimate (:func:`~brach_drake.control.catch.law_approach`). In the campaign this alone raised the first-
attempt catches from 91 to 97 of 100 (``docs/control.md``).

State in the context: the held torque and the reported approach (discrete) and an abstract
:class:`MpcMemory` (active and pending plans, attempt, catch time, solve-time log).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..params import GM6020, RobotParams, check_positive
from ..planning import EulerSwingDynamics
from ..replan import TERMINAL_COSTS, ReplanResult, SwingReplanner
from ..symbolic_dynamics import SymbolicSwingDynamics, compiled_swing_dynamics
from .catch import declare_approach_ports, law_approach, set_approach
from .controller import SwingController
from .tvlqr import (
    GainSchedule,
    check_limit,
    check_plans,
    check_rate,
    plan_approach,
    swing_clock,
)

__all__ = [
    "MpcOptions", "MpcMemory", "SwingMpc", "closed_loop_warm_start", "law_rollout", "law_rollout_reference"
]

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")


def closed_loop_warm_start(
    dynamics: EulerSwingDynamics,
    schedule: GainSchedule,
    x_start,
    t_knots: np.ndarray,
    limit_nm: float,
    bias=0.0,
) -> ReplanResult | None:
    """The re-plan's warm start: ``schedule``'s law (torques and gains, acting on the state + ``bias``) rolled
    out on the nominal Euler model from ``x_start`` over the knots ``t_knots`` (a shifted open-loop torque
    would let an unstable swing drift off in the solver's first rollout); None if the rollout diverges.

    With compiled dynamics the rollout is one kernel (``control/kernels.py``: ``law_rollout``); otherwise,
    and as its reference (``tests/test_fast_path.py``), :func:`law_rollout_reference`."""
    times = np.asarray(t_knots[:-1], float)
    if dynamics.symbolic is None:
        rolled = law_rollout_reference(dynamics.step, schedule, x_start, times, limit_nm, bias)
    else:
        rolled = law_rollout(dynamics.symbolic, dynamics.dt, dynamics.semi_implicit, schedule, x_start,
                             times, limit_nm, bias)
    if rolled is None:
        return None
    u = rolled[0]
    n = len(t_knots)
    return ReplanResult(t_knots, np.zeros((n, 6)), u, np.zeros((n - 1, 2, 6)), 0, False, "warm", 0.0, 0.0)


def law_rollout(
    dynamics: SymbolicSwingDynamics,
    dt_s: float,
    semi_implicit: bool,
    schedule: GainSchedule,
    x_start,
    times,
    limit_nm: float,
    bias=0.0,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(torques (n, 2), final state) of n = len(times) Euler steps of ``dt_s`` of the compiled nominal model
    from ``x_start``, step k under ``schedule``'s law at ``times[k]`` acting on the state + ``bias``; None
    if a state is not finite (the kernel ``law_rollout``)."""
    times = np.ascontiguousarray(times, dtype=float)
    us, x = np.empty((len(times), 2)), np.empty(6)
    bias = np.broadcast_to(np.asarray(bias, float), (6,)).copy()
    ok = dynamics.kernels.law_rollout(
        dynamics.constants, float(dt_s), bool(semi_implicit), np.asarray(x_start, float), bias, times,
        schedule.t, schedule.x, schedule.u, schedule.K, float(limit_nm), us, x,
    )
    return (us, x) if ok else None


def law_rollout_reference(step, schedule: GainSchedule, x_start, times, limit_nm: float, bias=0.0):
    """:func:`law_rollout` in Python, one step at a time with ``step(x (1, 6), u (1, 2))`` (an
    ``EulerSwingDynamics.step``) and ``schedule.torque``."""
    x = np.array(x_start, float)[None, :]
    u = np.empty((len(times), 2))
    for j, t in enumerate(times):
        u[j] = schedule.torque(t, x[0] + bias, limit_nm)
        x = step(x, u[j : j + 1])
        if not np.all(np.isfinite(x)):
            return None
    return u, x[0]


@dataclass(frozen=True)
class MpcOptions:
    """Rates, latency and solver budget of :class:`SwingMpc`.

    Attributes:
        rate_hz: re-plans per second (>= 1; default 50).
        tracking_rate_hz: rate of the tracking law between re-plans (default 1 kHz); rate_hz must divide it.
        latency_s: fixed delay (s, >= 0, whole tracking ticks) from a re-plan's measurement to its effect,
            or None: the measured solve time, rounded up to whole ticks.
        max_iterations: iLQR budget per re-plan (warm-started; default 10, see ``docs/control.md``).
        retry_iterations: iLQR budget of each candidate solve of a retry (cold-started).
        retry_catch_delays: candidate catch times of a retry, after the miss, in units of the plan's T
            (a missed hand returns to the bar about one pendulum period, ~2 T, later).
        torque_limit_nm: the motors' box limit (N m).
        prediction_period_s, prediction_horizon_s: once the active plan's approach is less than the horizon
            ahead, every period the approach reported to the catch logic is predicted under the active
            plan's law from the latest x_hat (:func:`~brach_drake.control.catch.law_approach`; s).
        terminal_cost: the re-plans' terminal cost, ``"hand"`` (default: the swing hand's distance from
            the bar, :func:`brach_drake.replan.hand_terminal_cost`) or ``"paper"`` (the plan's Qf, eq. 2).
    """

    rate_hz: float = 50.0
    tracking_rate_hz: float = 1000.0
    latency_s: float | None = 0.01
    max_iterations: int = 10
    retry_iterations: int = 30
    retry_catch_delays: tuple[float, ...] = (1.6, 1.8, 2.0, 2.2)
    torque_limit_nm: float = GM6020.continuous_torque_nm
    prediction_period_s: float = 0.005
    prediction_horizon_s: float = 0.25
    terminal_cost: str = "hand"

    def __post_init__(self) -> None:
        for name in ("prediction_period_s", "prediction_horizon_s"):
            check_positive("MpcOptions", name, getattr(self, name), "s")
        if self.terminal_cost not in TERMINAL_COSTS:
            raise ValueError(
                f"MpcOptions: terminal_cost = {self.terminal_cost!r}; allowed {', '.join(TERMINAL_COSTS)}"
            )
        check_rate("MpcOptions", "rate_hz", self.rate_hz)
        check_rate("MpcOptions", "tracking_rate_hz", self.tracking_rate_hz)
        ratio = self.tracking_rate_hz / self.rate_hz
        if self.rate_hz < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"MpcOptions: rate_hz = {self.rate_hz!r} must be >= 1 Hz and divide tracking_rate_hz = "
                f"{self.tracking_rate_hz!r} (whole tracking ticks per re-plan)"
            )
        if self.latency_s is not None:
            lat = self.latency_s
            ticks = lat * self.tracking_rate_hz if isinstance(lat, (int, float)) else math.nan
            if (
                isinstance(lat, bool)
                or not math.isfinite(ticks)
                or lat < 0
                or abs(ticks - round(ticks)) > 1e-6
            ):
                raise ValueError(
                    f"MpcOptions: latency_s = {lat!r} must be None (measured) or a whole number of "
                    f"tracking ticks of {1.0 / self.tracking_rate_hz:g} s, >= 0"
                )
        for name in ("max_iterations", "retry_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"MpcOptions: {name} = {v!r} must be an integer >= 1")
        d = tuple(self.retry_catch_delays)
        if not d or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in d):
            raise ValueError(
                f"MpcOptions: retry_catch_delays = {d!r} must be a non-empty tuple of numbers > 0"
            )
        check_limit("MpcOptions", self.torque_limit_nm)

    @property
    def ticks_per_replan(self) -> int:
        return int(round(self.tracking_rate_hz / self.rate_hz))

    @property
    def tick_s(self) -> float:
        return 1.0 / self.tracking_rate_hz


@dataclass(frozen=True, eq=False)
class MpcMemory:
    """The MPC's state (immutable; each update makes a new one).

    ``active``: the schedule applied now (the plan itself until the first re-plan lands); ``warm``: the
    latest solve (warm start of the next); ``pending``: (result, effect time s) of a solve not yet in
    effect; ``attempt``: the catch attempt being planned (1 first); ``catch_time_s``; ``swing_index``;
    ``solve_times_s``, ``effect_times_s``: per re-plan, its solve time and the time it took effect.
    """

    active: GainSchedule
    warm: object
    pending: tuple[ReplanResult, float] | None
    attempt: int
    catch_time_s: float
    swing_index: int
    solve_times_s: tuple[float, ...] = ()
    effect_times_s: tuple[float, ...] = ()

    def __deepcopy__(self, memo) -> MpcMemory:
        # Immutable (every update makes a new one): Drake copies the abstract state at every unrestricted
        # update (1 kHz); sharing the object instead of deep-copying its schedules is exact and cheap.
        return self


class SwingMpc(LeafSystem):
    """Shrinking-horizon iLQR MPC of the active swing (see the module docstring).

    Input ports: ``x_hat`` (6), ``swing_clock`` (2: [swing_index, time since that swing started, s];
    index -1: no swing active, zero torque), ``attempt`` (1, optional: the catch logic's attempt number;
    unconnected means 1; an increase starts a retry).
    Output ports: ``u`` (2, N m, saturated, held between ticks), ``predicted_catch_time_s`` (1: swing time
    of the hand's nearest approach to the bar: along the active plan, or, once that is less than
    ``prediction_horizon_s`` ahead, under the active plan's law from the latest x_hat),
    ``predicted_catch_gap_m`` (1: the distance there, m).

    Args:
        plans: one SwingPlan per swing index (grid, cost and goal of its re-plans).
        params: the controller's nominal model (default each plan's own).
        options: :class:`MpcOptions`.

    Input ports:
        ``x_hat``: the state estimate
        ``swing_clock``: [swing_index, time since that swing started (s)]; index -1: no swing, zero torque
        ``attempt``: optional: the catch logic's attempt number (unconnected: 1); an increase starts a retry

    Output ports:
        ``u``: the saturated shoulder torques (N m), held between ticks
        ``predicted_catch_time_s``: swing time of the hand's nearest approach to the bar (s)
        ``predicted_catch_gap_m``: the distance there (m)
    """

    def __init__(self, plans: Sequence, params: RobotParams | None = None, options: MpcOptions | None = None):
        super().__init__()
        self.plans = check_plans("SwingMpc", plans)
        if params is not None and not isinstance(params, RobotParams):
            raise ValueError(f"SwingMpc: params must be RobotParams or None, got {type(params).__name__}")
        self.options = options or MpcOptions()
        if not isinstance(self.options, MpcOptions):
            raise ValueError(f"SwingMpc: options must be an MpcOptions, got {type(options).__name__}")
        o = self.options
        self.replanners, self.retry_replanners = (
            tuple(
                SwingReplanner(
                    p,
                    params,
                    max_iterations=n,
                    torque_limit_nm=o.torque_limit_nm,
                    terminal_cost=o.terminal_cost,
                )
                for p in self.plans
            )
            for n in (o.max_iterations, o.retry_iterations)
        )
        self._dynamics = compiled_swing_dynamics(params or self.plans[0].params)
        self._euler = tuple(
            EulerSwingDynamics(
                params or p.params,
                r.dt_s,
                scheme="semi_implicit" if p.options.discretization == "semi_implicit_euler" else "explicit",
            )
            for p, r in zip(self.plans, self.replanners, strict=True)
        )
        self._params = tuple(params or p.params for p in self.plans)
        self._x_hat = self.DeclareVectorInputPort("x_hat", 6)
        self._clock = self.DeclareVectorInputPort("swing_clock", 2)
        self._attempt = self.DeclareVectorInputPort("attempt", 1)
        self._u = self.DeclareDiscreteState(2)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(self._initial_memory(0)))
        # Drake handles a tick's unrestricted updates before its discrete ones: the plan memory is updated
        # first, then the torque from the updated memory, as a discrete update, so that other discrete
        # systems sampling ``u`` on the same tick (an actuator delay's hold) see the previous tick's torque,
        # as they do for the other controllers.
        self.DeclarePeriodicUnrestrictedUpdateEvent(o.tick_s, 0.0, self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(o.tick_s, 0.0, self._update_u)
        self.DeclareStateOutputPort("u", self._u)  # the held torque, copied in C++
        # The approach reported to the catch logic: [swing time s, distance m] (see law_approach).
        self._approach = declare_approach_ports(self, plan_approach(self.plans[0]))
        self.DeclarePeriodicDiscreteUpdateEvent(o.prediction_period_s, 0.0, self._update_approach)

    # -- memory ----------------------------------------------------------------------------------
    def _initial_memory(self, index: int) -> MpcMemory:
        plan = self.plans[index]
        return MpcMemory(GainSchedule.of(plan), plan, None, 1, plan.duration_s, index)

    def memory(self, context) -> MpcMemory:
        """The MpcMemory in this system's ``context``."""
        return context.get_abstract_state(self._memory).get_value()

    # -- the update ------------------------------------------------------------------------------
    def _update(self, context, state) -> None:
        o = self.options
        mem: MpcMemory = self.memory(context)
        index, t = swing_clock(self._clock.Eval(context), len(self.plans), "SwingMpc")
        if index < 0:
            return
        if index != mem.swing_index:
            mem = self._initial_memory(index)
        x_hat = np.asarray(self._x_hat.Eval(context), float)
        attempt = int(round(float(self._attempt.Eval(context)[0]))) if self._attempt.HasValue(context) else 1
        eps = 0.5 * o.tick_s
        if mem.pending is not None and t >= mem.pending[1] - eps:
            result, t_eff = mem.pending
            mem = replace(
                mem,
                active=GainSchedule.of(result),
                pending=None,
                effect_times_s=mem.effect_times_s + (t_eff,),
            )
        tick = int(math.floor(t / o.tick_s + 0.5))
        if attempt > mem.attempt:
            mem = self._retry(mem, index, x_hat, t, attempt)
        elif tick % o.ticks_per_replan == 0 and mem.pending is None:
            mem = self._replan(mem, index, x_hat, t)
        state.get_mutable_abstract_state(0).set_value(mem)

    def _update_u(self, context, discrete_state) -> None:
        index, t = swing_clock(self._clock.Eval(context), len(self.plans), "SwingMpc")
        u = np.zeros(2)
        if index >= 0:
            x_hat = np.asarray(self._x_hat.Eval(context), float)
            u = self.memory(context).active.torque(t, x_hat, self.options.torque_limit_nm)
        discrete_state.get_mutable_vector(self._u).SetFromVector(u)

    def _latency(self, solve_time_s: float) -> float:
        o = self.options
        if o.latency_s is not None:
            return float(o.latency_s)
        return math.ceil(solve_time_s / o.tick_s - 1e-9) * o.tick_s

    def _predict(self, schedule: GainSchedule, x: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The nominal model under ``schedule``'s law from (t0, x) to t1 (semi-implicit Euler, 1 tick; the
        compiled :func:`law_rollout`; a diverged prediction is not finite)."""
        o = self.options
        steps = max(0, int(round((t1 - t0) / o.tick_s)))
        if steps == 0:
            return np.array(x, float)
        h = (t1 - t0) / steps
        times, t = [], t0
        for _ in range(steps):  # t0 + h + h ...: the times of the steps, summed as the clock runs
            times.append(t)
            t += h
        rolled = law_rollout(self._dynamics, h, True, schedule, x, times, o.torque_limit_nm)
        return np.full(6, np.nan) if rolled is None else rolled[1]

    def _start(self, replanner: SwingReplanner, t_eff: float, catch: float) -> float | None:
        """The first knot at/after ``t_eff``, or None if no step is left before ``catch``."""
        try:
            i0, _ = replanner.knots(t_eff, catch)
        except ValueError:
            return None
        return i0 * replanner.dt_s

    def _replan(self, mem: MpcMemory, index: int, x_hat: np.ndarray, t: float) -> MpcMemory:
        replanner = self.replanners[index]
        expected = self._latency(mem.solve_times_s[-1] if mem.solve_times_s else 0.0)
        t_start = self._start(replanner, t + expected, mem.catch_time_s)
        if t_start is None:  # the catch is too close for another re-plan: keep the last plan
            return mem
        x_start = self._predict(mem.active, x_hat, t, t_start)
        if not np.all(np.isfinite(x_start)):
            return mem
        warm = self._closed_loop_warm(index, mem.active, x_start, t_start, mem.catch_time_s)
        result = replanner.replan(x_start, t_start, warm=warm, catch_time_s=mem.catch_time_s)
        t_eff = t + self._latency(result.solve_time_s)
        return replace(
            mem,
            warm=result,
            pending=(result, t_eff),
            solve_times_s=mem.solve_times_s + (result.solve_time_s,),
        )

    def _closed_loop_warm(self, index: int, schedule: GainSchedule, x_start, t_start: float, catch: float):
        """The warm start over the re-plan's knots: :func:`closed_loop_warm_start` on the nominal Euler model.
        Shifting the open-loop torques alone would let an unstable swing drift off in the solver's first
        rollout (costs 100x the optimum, measured)."""
        replanner = self.replanners[index]
        i0, i_end = replanner.knots(t_start, catch)
        t = np.arange(i0, i_end + 1) * replanner.dt_s
        return closed_loop_warm_start(self._euler[index], schedule, x_start, t, self.options.torque_limit_nm)

    def _retry(self, mem: MpcMemory, index: int, x_hat: np.ndarray, t: float, attempt: int) -> MpcMemory:
        """A new catch time after a miss: the earliest candidate whose plan ends within a quarter of the
        capture radius of the bar, else the one ending nearest to it."""
        o = self.options
        plan = self.plans[index]
        replanner = self.retry_replanners[index]
        params = self._params[index]
        T = plan.duration_s
        t_start = self._start(replanner, t + (o.latency_s or 0.0), t + T * max(o.retry_catch_delays))
        x_start = self._predict(mem.active, x_hat, t, t_start)
        best, best_gap, total = None, math.inf, 0.0
        for delay in o.retry_catch_delays:
            result = replanner.replan(x_start, t_start, warm=None, catch_time_s=t + T * delay)
            total += result.solve_time_s
            gap = float(np.linalg.norm(hand_position(params, result.x[-1, _Q]) - plan.target_bar))
            if gap < best_gap:
                best, best_gap = result, gap
            if gap <= 0.25 * params.capture_radius_m:
                break
        t_eff = t + self._latency(total)
        return replace(
            mem,
            warm=best,
            pending=(best, t_eff),
            attempt=attempt,
            catch_time_s=float(best.t[-1]),
            solve_times_s=mem.solve_times_s + (total,),
        )

    def nearest_approach(self, mem: MpcMemory) -> tuple[float, float]:
        """(time s, distance m) of the active plan's nearest approach of the swing hand to the bar."""
        plan = self.plans[mem.swing_index]
        sched = mem.active
        d = np.linalg.norm(
            hand_position(self._params[mem.swing_index], sched.x[:, _Q].T).T - plan.target_bar, axis=1
        )
        k = int(np.argmin(d))
        return float(sched.t[k]), float(d[k])

    def _update_approach(self, context, discrete_state) -> None:
        index, t = swing_clock(self._clock.Eval(context), len(self.plans), "SwingMpc")
        if index < 0:
            return
        mem = self.memory(context)
        approach = self.nearest_approach(mem)
        if index == mem.swing_index:  # (a new swing's memory is made by the same tick's plan update)
            approach = law_approach(
                self._params[index],
                self.plans[index].target_bar,
                mem.active,
                self._x_hat.Eval(context),
                t,
                self.options.torque_limit_nm,
                approach,
                self.options.prediction_horizon_s,
            )
        set_approach(discrete_state, self._approach, approach)


def add_mpc_controller(builder, plans, x_hat, swing_clock, model, options, name_prefix: str = ""):
    """Factory of ``brach_drake.control.wiring`` for ``mpc``: a SwingMpc (the options' MpcOptions with
    their motor limit) on ``model``'s robot; returns the wiring's SwingController with its predicted approach
    (time and distance) and its ``attempt`` input."""
    limit = options.torque_limit_nm
    mpc_options = replace(options.mpc, torque_limit_nm=limit if math.isfinite(limit) else 1e3)
    mpc = builder.AddNamedSystem(f"{name_prefix}mpc", SwingMpc(plans, model.params, mpc_options))
    builder.Connect(x_hat, mpc.GetInputPort("x_hat"))
    builder.Connect(swing_clock, mpc.GetInputPort("swing_clock"))
    return SwingController(
        "mpc",
        {"mpc": mpc},
        mpc.GetOutputPort("u"),
        mpc_options.torque_limit_nm,
        mpc.GetOutputPort("predicted_catch_time_s"),
        mpc.GetOutputPort("predicted_catch_gap_m"),
        mpc.GetInputPort("attempt"),  # left unconnected: the caller's catch logic drives it
    )
