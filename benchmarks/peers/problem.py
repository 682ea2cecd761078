"""The benchmark's problem: the paper's swing problem (eq. 2-4) built as ``plan_swing`` builds it, with what
every peer needs (our solver on it, an open-loop rollout, fresh designs for cold timings, a power-law fit)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from brach_drake.ilqr import IlqrOptions, IlqrResult, QuadraticCost, solve_ilqr
from brach_drake.kinematics import swing_configurations
from brach_drake.layout import SWING_STATE
from brach_drake.model import free_fall_time
from brach_drake.params import PAPER_ROBOT, RobotParams
from brach_drake.planning import PlanOptions, swing_cost

SPACING_M = 0.4
"""The bars of the benchmark's swing: 0.4 m apart at equal height (the paper robot's reported swing)."""


@dataclass(frozen=True, eq=False)
class SwingProblem:
    """One instance of the paper's swing problem (eq. 2-4) with everything a solver needs."""

    name: str
    params: RobotParams
    spacing_m: float
    duration_s: float
    num_steps: int
    x0: np.ndarray
    x_goal: np.ndarray
    cost: QuadraticCost
    ilqr_options: IlqrOptions

    @property
    def dt_s(self) -> float:
        return self.duration_s / self.num_steps


def paper_problem(duration_s: float | None, num_steps: int = 300, params: RobotParams = PAPER_ROBOT,
                  spacing_m: float = SPACING_M, name: str = "") -> SwingProblem:
    """The problem ``plan_swing(params, spacing_m, duration_s=duration_s, num_steps=num_steps)`` solves.

    ``duration_s=None`` is the paper's T = 2 T_freefall.
    """
    opts = PlanOptions(duration_s=duration_s, num_steps=num_steps)
    q0, qT = swing_configurations(params, spacing_m)
    T = opts.duration_s if opts.duration_s is not None else 2.0 * free_fall_time(
        params, spacing_m, 0.0, (-spacing_m, 0.0))
    dt = T / num_steps
    cost = swing_cost(params, dt, SWING_STATE.zeros(q=qT), opts)
    ilqr_options = IlqrOptions(max_iterations=opts.max_iterations, tolerance=opts.tolerance,
                               batch_line_search=False)
    return SwingProblem(name=name or (f"T={T:.3f}s" if duration_s is None else f"T={duration_s:g}s"),
                        params=params, spacing_m=spacing_m, duration_s=float(T), num_steps=int(num_steps),
                        x0=SWING_STATE.zeros(q=q0), x_goal=cost.x_goal, cost=cost,
                        ilqr_options=ilqr_options)


def rollout(dynamics, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x (N+1, n) of the open-loop controls u (N, m) from x0."""
    x = np.empty((u.shape[0] + 1, x0.size))
    x[0] = x0
    for i in range(u.shape[0]):
        x[i + 1] = dynamics.step(x[i:i + 1], u[i:i + 1], i)[0]
    return x


def fit_exponent(n: list[float], t: list[float]) -> float:
    """p of the least-squares fit t = c n^p (in log-log)."""
    p, _ = np.polyfit(np.log(np.asarray(n, float)), np.log(np.asarray(t, float)), 1)
    return float(p)


def solve_ours(problem: SwingProblem, dynamics) -> IlqrResult:
    N = problem.num_steps
    return solve_ilqr(dynamics, problem.cost, problem.x0, np.zeros((N, 2)), problem.ilqr_options)


def new_design(k: int) -> RobotParams:
    """PAPER_ROBOT with the body mass changed by k parts per billion (k >= 1): a design of its own.

    ``plan_swing`` caches the compiled dynamics and T_freefall per (frozen, hashed by value) ``RobotParams``;
    a design not planned before misses both caches, which is the cost of a first call. The problem is the
    paper's to about k 1e-9.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1 (k = 0 is PAPER_ROBOT itself), got {k}")
    return replace(PAPER_ROBOT, body_mass_kg=PAPER_ROBOT.body_mass_kg * (1.0 + 1e-9 * k))
