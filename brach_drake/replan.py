"""Shrinking-horizon re-planning of a swing from a new state estimate (the MPC's solver).

A :class:`SwingReplanner` holds a :class:`~brach_drake.planning.SwingPlan` and re-solves the paper's swing
problem (eq. 2-4, the plan's cost weights, goal q_T and Euler scheme) over the knots that remain, from the
state estimate ``x_hat`` at time ``t_s``, with a fixed iteration budget:

* **Knot grid.** The plan's grid, t_i = i dt with dt = T / N. The re-plan starts at knot
  ``i0 = ceil(t_s / dt - 1e-9)``, the first knot at or after ``t_s`` (the 1e-9 of a step absorbs rounding,
  so ``t_s = plan.t[i]`` starts at knot i), and ``x_hat`` is taken as the state at ``t[i0]``: a caller whose
  estimate is older than the next knot predicts it there first. It ends at the knot nearest to
  ``catch_time_s`` (default T); a later catch time adds knots of the same dt (a late catch or a retry).
* **Cost.** The plan's running cost times dt on every knot but the last. At the last knot, the terminal
  cost ``terminal_cost``: ``"paper"``, the plan's Qf on x - [q_T, 0] (eq. 2); or ``"hand"`` (the MPC's
  default), the catch's own measure: Qf's angle block replaced by

      Qf_q = w_T (eps I + kappa J^T J / L^2),   J = d p_hand / dq at q_T   (kinematics.hand_jacobian)

  so (q - q_T)^T Qf_q (q - q_T) ~ kappa w_T |p_hand - p_bar|^2 / L^2 + eps w_T |q - q_T|^2. The catch
  succeeds when the *hand* is within the capture radius; the paper's equal weights on q1, q2, q3 also ask
  the body angle (J's null space: q2 and q3 turned against each other) to reach its planned value, and
  after a push the motors (``params.motor.continuous_torque_nm``) cannot do both, so the re-plan trades
  hand error for body angle. With kappa = 4, eps = 1e-3 (``HAND_TERMINAL_WEIGHT``,
  ``JOINT_TERMINAL_FRACTION``) the oracle MPC of the robustness campaign catches 99 of 100 swings on the
  first attempt against 82 with the paper's Qf (``docs/control.md``). Undisturbed, both ends are the plan's:
  q_T puts the hand on the bar.
* **Warm start.** ``warm``'s torques (a previous :class:`ReplanResult` or the plan itself) re-sampled by
  absolute time: knot t_j takes the torque ``warm.u`` holds at t_j (zero-order hold), the first one before
  ``warm.t[0]`` and the last one after its end (so an extended horizon repeats the last torque). Without
  ``warm`` the solve starts from zero torque.
* **Torque limit.** The box |u| <= ``torque_limit_nm`` (default the plan's option; None = unlimited).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .ilqr import IlqrOptions, QuadraticCost, solve_ilqr
from .kinematics import hand_jacobian
from .layout import SWING_STATE
from .params import RobotParams
from .planning import EulerSwingDynamics, SwingPlan, swing_cost

TERMINAL_COSTS = ("paper", "hand")
"""The re-plan's terminal costs (see the module docstring)."""

HAND_TERMINAL_WEIGHT = 4.0
"""kappa: the hand term of the ``"hand"`` terminal cost, in units of the plan's terminal angle weight per
arm length squared."""

JOINT_TERMINAL_FRACTION = 1e-3
"""eps: what remains of the plan's terminal angle weight in the ``"hand"`` cost (keeps Qf positive
definite, so the body angle, free for the catch, stays near its planned value)."""

DEFAULT_MAX_ITERATIONS = 5
"""The re-plan's default iteration budget: a warm-started re-plan usually converges in 0 - 2 iterations;
after a push the budget bounds the update time (the next update continues from where this one stopped)."""

_Q = SWING_STATE.slice("q")

_KNOT_ROUNDING = 1e-9  # fraction of a step: a time this close before a knot counts as that knot


@dataclass(frozen=True, eq=False)
class ReplanResult:
    """One re-plan over knots i0 .. i0 + M of the plan's grid. Arrays are read-only.

    t (M+1,): absolute swing times of the knots in s, t[0] = the start of this re-plan; x (M+1, 6): planned
    states [q1 q2 q3 v1 v2 v3]; u (M, 2): shoulder torques in N m, u[i] held on [t[i], t[i+1]); K (M, 2, 6):
    feedback gains, u = u[i] + K[i] (x_hat - x[i]). ``cost`` is the final J, ``solve_time_s`` the wall time
    of the whole call.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    K: np.ndarray
    iterations: int
    converged: bool
    reason: str
    cost: float
    solve_time_s: float


def hand_terminal_cost(params: RobotParams, plan: SwingPlan, dt_s: float) -> QuadraticCost:
    """The plan's cost (eq. 2) with the ``"hand"`` terminal angle block w_T (eps I + kappa J^T J / L^2)."""
    cost = swing_cost(params, dt_s, SWING_STATE.zeros(q=plan.qT), plan.options)
    J = hand_jacobian(params, plan.qT)
    w = plan.options.terminal_position_weight
    Qf = np.array(cost.Qf, dtype=float)
    Qf[_Q, _Q] = w * (JOINT_TERMINAL_FRACTION * np.eye(3)
                      + HAND_TERMINAL_WEIGHT * (J.T @ J) / params.arm_length_m**2)
    return QuadraticCost(Q=cost.Q, R=cost.R, Qf=Qf, x_goal=cost.x_goal, running_scale=cost.running_scale)


def warm_start_torques(t_knots: np.ndarray, warm: ReplanResult | SwingPlan | None) -> np.ndarray:
    """Torques (M, 2) for the M intervals starting at the absolute times ``t_knots[:M]`` of ``t_knots``
    (M + 1 knots): ``warm``'s zero-order-hold torque at each time, clamped to its first/last interval; zeros
    without ``warm``."""
    M = t_knots.size - 1
    if warm is None:
        return np.zeros((M, 2))
    if not isinstance(warm, (ReplanResult, SwingPlan)):
        raise ValueError(f"warm must be a ReplanResult, a SwingPlan or None, got {type(warm).__name__}")
    wt = np.asarray(warm.t, dtype=float)
    wu = np.asarray(warm.u, dtype=float)
    tol = _KNOT_ROUNDING * float(wt[1] - wt[0])  # knots are uniform (a plan's or a re-plan's grid)
    idx = np.searchsorted(wt, t_knots[:M] + tol, side="right") - 1
    np.minimum(idx, wu.shape[0] - 1, out=idx)
    np.maximum(idx, 0, out=idx)
    return wu[idx]


class SwingReplanner:
    """Re-solves ``plan``'s swing from new state estimates over the remaining (or extended) knots.

    ``params`` is the controller's nominal model (default ``plan.params``); ``max_iterations`` the fixed
    iLQR budget of each re-plan; ``torque_limit_nm`` the box on both torques (default the plan's
    ``torque_limit_nm``; None = unlimited); ``terminal_cost`` one of :data:`TERMINAL_COSTS`.
    """

    def __init__(self, plan: SwingPlan, params: RobotParams | None = None, *,
                 max_iterations: int = DEFAULT_MAX_ITERATIONS,
                 torque_limit_nm: float | None | str = "plan",
                 terminal_cost: str = "paper"):
        if not isinstance(plan, SwingPlan):
            raise ValueError(f"plan must be a SwingPlan, got {type(plan).__name__}")
        if params is None:
            params = plan.params
        if not isinstance(params, RobotParams):
            raise ValueError(f"params must be a RobotParams or None, got {type(params).__name__}")
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) \
                or max_iterations < 1:
            raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
        if isinstance(torque_limit_nm, str):
            if torque_limit_nm != "plan":
                raise ValueError(f"torque_limit_nm must be a float > 0 N m, None (unlimited) or 'plan', "
                                 f"got {torque_limit_nm!r}")
            torque_limit_nm = plan.options.torque_limit_nm
        if torque_limit_nm is not None:
            try:
                torque_limit_nm = float(torque_limit_nm)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"torque_limit_nm must be a float > 0 N m or None, "
                                 f"got {torque_limit_nm!r}") from exc
            if not (math.isfinite(torque_limit_nm) and torque_limit_nm > 0.0):
                raise ValueError(f"torque_limit_nm must be finite and > 0 N m, or None; "
                                 f"got {torque_limit_nm}")
        if terminal_cost not in TERMINAL_COSTS:
            raise ValueError(f"terminal_cost must be one of {', '.join(TERMINAL_COSTS)}, "
                             f"got {terminal_cost!r}")
        self.plan = plan
        self.params = params
        self.terminal_cost = terminal_cost
        self.max_iterations = int(max_iterations)
        self.torque_limit_nm = torque_limit_nm
        self.num_steps = plan.u.shape[0]
        self.dt_s = plan.duration_s / self.num_steps
        scheme = "semi_implicit" if plan.options.discretization == "semi_implicit_euler" else "explicit"
        self._dynamics = EulerSwingDynamics(params, self.dt_s, scheme=scheme)
        if terminal_cost == "hand":
            self._cost = hand_terminal_cost(params, plan, self.dt_s)
        else:
            self._cost = swing_cost(params, self.dt_s, SWING_STATE.zeros(q=plan.qT), plan.options)
        limit = None if torque_limit_nm is None else np.full(2, torque_limit_nm)
        self._options = IlqrOptions(max_iterations=self.max_iterations, tolerance=plan.options.tolerance,
                                    u_min=None if limit is None else -limit, u_max=limit,
                                    batch_line_search=False)

    def knots(self, t_s: float, catch_time_s: float | None = None) -> tuple[int, int]:
        """(i0, i_end): the first knot at or after ``t_s`` and the knot nearest ``catch_time_s``.

        ValueError unless 0 <= t_s < catch_time_s and at least one step of dt lies between them."""
        T = self.plan.duration_s
        if catch_time_s is None:
            catch_time_s = T
        try:
            t_s, catch = float(t_s), float(catch_time_s)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"t_s and catch_time_s must be floats (s), "
                             f"got {t_s!r}, {catch_time_s!r}") from exc
        if not math.isfinite(catch) or catch <= 0.0:
            raise ValueError(f"catch_time_s must be finite and > 0 s, got {catch}")
        if not (math.isfinite(t_s) and 0.0 <= t_s < catch):
            raise ValueError(f"t_s must be in [0, catch_time_s = {catch:.6g}) s, got {t_s}")
        i0 = math.ceil(t_s / self.dt_s - _KNOT_ROUNDING)
        i_end = round(catch / self.dt_s)
        if i_end <= i0:
            raise ValueError(f"no step of dt = {self.dt_s:.6g} s is left between t_s = {t_s:.6g} s "
                             f"(knot {i0}) and catch_time_s = {catch:.6g} s (knot {i_end}); the catch time "
                             f"must be at least one step after the next knot")
        return i0, i_end

    def replan(self, x_hat: np.ndarray, t_s: float, warm: ReplanResult | SwingPlan | None = None,
               catch_time_s: float | None = None) -> ReplanResult:
        """Re-solve from state ``x_hat`` (6,) at time ``t_s`` (s) to the catch at ``catch_time_s`` (s,
        default the plan's T), warm-started from ``warm`` (see the module docstring)."""
        t_start = time.perf_counter()
        x_hat = np.array(x_hat, dtype=float) if not isinstance(x_hat, str) else None
        if x_hat is None or x_hat.shape != (6,):
            raise ValueError(f"x_hat must be a state [q1 q2 q3 v1 v2 v3] of shape (6,), got "
                             f"{getattr(x_hat, 'shape', x_hat)!r}")
        if not np.all(np.isfinite(x_hat)):
            raise ValueError(f"x_hat must be finite, got {x_hat.tolist()}")
        i0, i_end = self.knots(t_s, catch_time_s)
        t = np.arange(i0, i_end + 1) * self.dt_s
        u_init = warm_start_torques(t, warm)
        result = solve_ilqr(self._dynamics, self._cost, x_hat, u_init, self._options)
        t.flags.writeable = False
        return ReplanResult(t=t, x=result.x, u=result.u, K=result.K,  # the solver's, already read-only
                            iterations=result.iterations, converged=result.converged,
                            reason=result.reason, cost=float(result.cost_history[-1]),
                            solve_time_s=time.perf_counter() - t_start)
