"""The former hybrid planner, kept as a cross-check of :mod:`brach_drake.multiphase`: single shooting with
SLSQP (scipy) on forward-difference derivatives of the compiled rollouts.

Each phase's shoulder torques are linear between ``num_knots`` knots spread evenly over the phase (the
decisions, with the phase durations); the same phases, resets, constraints and cost as
:class:`brach_drake.hybrid.shooting.MultiPhaseProblem` (the effort integral by the trapezoid rule on the
interpolated torques). ``python benchmarks/multiphase_slsqp.py`` solves the small continuous problem of
``tests/test_multiphase.py`` both ways and prints the two costs and wall times.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import minimize

from brach_drake.hybrid.flight import hand_right, hand_right_jacobian, rk4_step
from brach_drake.hybrid.impact import SWAP, catch_kernel
from brach_drake.hybrid.shooting import MultiPhaseProblem


@njit(cache=True)
def _interp(knots, tau):
    K = knots.shape[0]
    s = tau * (K - 1)
    j = min(int(s), K - 2)
    f = s - j
    return (1.0 - f) * knots[j] + f * knots[j + 1]


@njit(cache=True)
def knot_rollout(prm, x0, knots, duration, num_steps, pinned):
    """States (N+1, 10) and torques (N+1, 2) of one phase from x0 (RK4, torques linear between knots)."""
    xs = np.empty((num_steps + 1, 10))
    us = np.empty((num_steps + 1, 2))
    xs[0] = x0
    for i in range(num_steps + 1):
        us[i] = _interp(knots, i / num_steps)
    h = duration / num_steps
    for i in range(num_steps):
        xs[i + 1] = rk4_step(prm, xs[i], us[i], us[i + 1], h, pinned)
    return xs, us


@dataclass(frozen=True)
class SlsqpResult:
    cost: float
    catch_errors_m: np.ndarray
    catch_speeds_mps: np.ndarray
    durations_s: np.ndarray
    success: bool
    message: str
    iterations: int
    solve_time_s: float


class KnotShooting:
    """``problem``'s phases with ``num_knots`` torque knots each, solved by SLSQP."""

    def __init__(self, problem: MultiPhaseProblem, num_knots: int = 6):
        if num_knots < 2:
            raise ValueError(f"num_knots = {num_knots}: need >= 2")
        self.problem, self.num_knots = problem, num_knots
        self._prm = problem._prm
        self._cache: dict = {}

    def split(self, z):
        n, out = 2 * self.num_knots + 1, []
        for j in range(len(self.problem.phases)):
            zj = z[j * n:(j + 1) * n]
            out.append((np.ascontiguousarray(zj[:-1].reshape(self.num_knots, 2)), float(zj[-1])))
        return out

    def bounds(self):
        tau = float(self.problem.torque_limit_nm)
        b = []
        for p in self.problem.phases:
            b += [(-tau, tau)] * (2 * self.num_knots) + [p.duration_bounds_s]
        return b

    def evaluate(self, z):
        key = z.tobytes()
        if key in self._cache:
            return self._cache[key]
        x, cost, errs, speeds = self.problem.x0.copy(), 0.0, [], []
        for spec, (knots, T) in zip(self.problem.phases, self.split(z), strict=True):
            xs, us = knot_rollout(self._prm, x, knots, T, spec.num_steps, spec.pinned)
            w = np.sum(us**2, axis=1)
            cost += float(np.sum(0.5 * (w[1:] + w[:-1])) * T / spec.num_steps)
            if spec.catch_bar is not None:
                q, v = xs[-1, :5], xs[-1, 5:]
                errs.append(hand_right(self._prm, q) - np.asarray(spec.catch_bar, float))
                speeds.append(float(np.sum((hand_right_jacobian(self._prm, q) @ v) ** 2)))
            x = catch_kernel(self._prm, xs[-1].copy(), SWAP) if spec.event == "catch" else xs[-1].copy()
        cost += self.problem.catch_speed_weight * sum(speeds)
        out = (cost, np.concatenate(errs) if errs else np.zeros(0),
               self.problem.max_catch_speed_mps**2 - np.array(speeds), np.array(speeds))
        if len(self._cache) > 4 * (len(z) + 2):
            self._cache.clear()
        self._cache[key] = out
        return out

    def _jacobian(self, z, which, step=1e-6):
        f0 = np.atleast_1d(self.evaluate(z)[which])
        J = np.empty((f0.size, z.size))
        for i in range(z.size):
            zi = z.copy()
            zi[i] += step
            J[:, i] = (np.atleast_1d(self.evaluate(zi)[which]) - f0) / step
        return J

    def initial_guess(self) -> np.ndarray:
        """Zero torques and the guessed durations."""
        return np.concatenate([np.r_[np.zeros(2 * self.num_knots), p.duration_guess_s]
                               for p in self.problem.phases])

    def solve(self, max_iterations: int = 200, tolerance: float = 1e-9) -> SlsqpResult:
        z0 = self.initial_guess()
        lo, hi = np.array(self.bounds()).T
        start = time.perf_counter()
        res = minimize(
            lambda z: self.evaluate(z)[0], z0, jac=lambda z: self._jacobian(z, 0)[0], method="SLSQP",
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[{"type": "eq", "fun": lambda z: self.evaluate(z)[1],
                          "jac": lambda z: self._jacobian(z, 1)},
                         {"type": "ineq", "fun": lambda z: self.evaluate(z)[2],
                          "jac": lambda z: self._jacobian(z, 2)}],
            options={"maxiter": max_iterations, "ftol": tolerance},
        )
        elapsed = time.perf_counter() - start
        cost, eq, _, speeds = self.evaluate(res.x)
        errors = np.hypot(eq[0::2], eq[1::2])
        durations = np.array([T for _, T in self.split(res.x)])
        return SlsqpResult(cost, errors, np.sqrt(speeds), durations, bool(res.success), str(res.message),
                           int(res.nit), elapsed)


def main() -> None:
    from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem
    from brach_drake.params import PAPER_ROBOT, Ladder

    problem = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3)), ContinuousOptions(swing_steps=50))
    plan = problem.solve()
    ref = KnotShooting(problem).solve()
    cost = problem.cost(plan.phases, plan.catch_speeds_mps, problem.catch_speed_weight)
    print(f"AL-iLQR: cost {cost:.6f}, "
          f"{plan.solve_time_s:.2f} s; SLSQP: cost {ref.cost:.6f}, {ref.solve_time_s:.2f} s ({ref.message})")


if __name__ == "__main__":
    main()
