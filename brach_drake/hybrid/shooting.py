"""Multi-phase shooting: a sequence of swing and flight phases planned as one problem.

Each phase has its own duration (a decision) and shoulder torques that are linear between ``num_knots``
knots spread evenly over the phase (decisions, boxed by the motor limit, so the limit holds at every instant).
A phase is integrated by RK4 on the closed-form model of :mod:`.flight`, either pinned at the base hand (a
swing) or free (a flight). Between phases the state passes through an event:

* ``"release"``: the holding hand lets go; the state is unchanged (the next phase is a flight);
* ``"catch"``: the leading hand closes on its bar, a plastic impact, and the trailing hand lets go at once;
  the state is re-rooted at the catching hand (:func:`.impact.catch_reset`), whose swing follows.

A phase that ends at a bar (``catch_bar``) must bring the leading hand onto the bar's axis (two equality
constraints) no faster than ``max_catch_speed_mps`` (an inequality). The cost is the torque effort
sum_j int |u|^2 dt plus ``catch_speed_weight`` times each squared catch speed. Solved by SLSQP (scipy) with
forward-difference derivatives of the compiled rollouts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from scipy.optimize import minimize

from ..params import RobotParams
from ..traverse.plant import LADDER_STATE
from .flight import hand_right, hand_right_jacobian, model_vector, rk4_step
from .impact import plastic_impact, reroot


@njit(cache=True)
def _interp(knots, tau):
    K = knots.shape[0]
    s = tau * (K - 1)
    j = min(int(s), K - 2)
    f = s - j
    return (1.0 - f) * knots[j] + f * knots[j + 1]


@njit(cache=True)
def rollout(prm, x0, knots, duration, num_steps, pinned):
    """States (N+1, 10) and torques (N+1, 2) of one phase from x0 (RK4, N = ``num_steps``)."""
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
class PhaseSpec:
    """One phase of a hybrid plan.

    Attributes:
        pinned: True for a swing (the base hand holds), False for a flight.
        duration_bounds_s: (lo, hi) of the phase's duration (s), a decision.
        duration_guess_s: initial duration (s).
        num_steps: RK4 steps of the phase.
        num_knots: torque knots (>= 2).
        event: what happens at its end: "release", "catch", or None (the last phase).
        catch_bar: world (x, z) of the bar the leading hand must reach at the end (m), or None.
    """

    pinned: bool
    duration_bounds_s: tuple[float, float]
    duration_guess_s: float
    num_steps: int = 100
    num_knots: int = 8
    event: Literal["release", "catch"] | None = None
    catch_bar: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        lo, hi = self.duration_bounds_s
        if not (0 < lo <= self.duration_guess_s <= hi):
            raise ValueError(
                f"PhaseSpec: need 0 < duration_bounds_s[0] <= duration_guess_s <= duration_bounds_s[1], got "
                f"{self.duration_bounds_s} and {self.duration_guess_s}"
            )
        if self.num_knots < 2 or self.num_steps < 2:
            raise ValueError(
                f"PhaseSpec: num_knots = {self.num_knots} and num_steps = {self.num_steps}: need >= 2"
            )
        if self.event not in ("release", "catch", None):
            raise ValueError(f"PhaseSpec.event = {self.event!r}: allowed 'release', 'catch' or None")


@dataclass(frozen=True)
class PlannedPhase:
    """One phase of a solved plan: times (s, from the plan's start), free states (N+1, 10) in the phase's
    base-hand labelling, torques (N+1, 2) of that labelling, and which physical hand is the base."""

    spec: PhaseSpec
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    base_hand: int


@dataclass(frozen=True)
class HybridPlan:
    """A solved multi-phase plan and its figures of merit.

    Attributes:
        phases: the rolled-out phases at the solution.
        success: SLSQP converged, every catch residual is below 0.1 mm and every catch speed within its bound.
        message, iterations, solve_time_s: the solver's report and wall time (s).
        catch_errors_m, catch_speeds_mps: per catch, the hand's distance from the bar's axis and its speed.
        decisions: the decision vector (torque knots and durations), to warm-start a neighbouring problem.
    """

    params: RobotParams
    phases: list[PlannedPhase]
    success: bool
    message: str
    iterations: int
    solve_time_s: float
    catch_errors_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    catch_speeds_mps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    decisions: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def durations_s(self) -> np.ndarray:
        return np.array([p.t[-1] - p.t[0] for p in self.phases])

    @property
    def max_abs_torque_nm(self) -> float:
        return float(max(np.abs(p.u).max() for p in self.phases))

    @property
    def motor_work_j(self) -> float:
        """int |tau . qdot_shoulders| dt over all phases (J): the motors' absolute mechanical work."""
        total = 0.0
        for p in self.phases:
            power = np.abs(np.sum(p.u * p.x[:, LADDER_STATE.slice("shoulder_velocities")], axis=1))
            total += float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(p.t)))
        return total


@dataclass
class MultiPhaseProblem:
    """Phases from the free state ``x0`` (base hand ``base_hand`` at rest), solved by :meth:`solve`."""

    params: RobotParams
    phases: list[PhaseSpec]
    x0: np.ndarray
    torque_limit_nm: float | None = None  # None: the robot's motor, params.motor.continuous_torque_nm
    max_catch_speed_mps: float = 2.0
    catch_speed_weight: float = 0.1
    base_hand: int = 0

    def __post_init__(self) -> None:
        if self.torque_limit_nm is None:
            self.torque_limit_nm = self.params.motor.continuous_torque_nm
        if not (np.isfinite(self.torque_limit_nm) and self.torque_limit_nm > 0):
            raise ValueError(f"torque_limit_nm = {self.torque_limit_nm!r}: must be > 0 N m")
        if not (np.isfinite(self.max_catch_speed_mps) and self.max_catch_speed_mps > 0):
            raise ValueError(f"max_catch_speed_mps = {self.max_catch_speed_mps!r}: must be > 0 m/s")
        self.x0 = np.asarray(self.x0, float)
        self._prm = model_vector(self.params)
        self._sizes = [2 * p.num_knots + 1 for p in self.phases]
        self._cache: dict = {}

    # -- decision vector ------------------------------------------------------------------------------
    def split(self, z: np.ndarray) -> list[tuple[np.ndarray, float]]:
        out, i = [], 0
        for p, n in zip(self.phases, self._sizes, strict=False):
            out.append((z[i:i + n - 1].reshape(p.num_knots, 2), float(z[i + n - 1])))
            i += n
        return out

    def join(self, knots: list[np.ndarray], durations: list[float]) -> np.ndarray:
        return np.concatenate([np.r_[np.ravel(k), d] for k, d in zip(knots, durations, strict=False)])

    def bounds(self) -> list[tuple[float, float]]:
        b = []
        for p in self.phases:
            b += [(-self.torque_limit_nm, self.torque_limit_nm)] * (2 * p.num_knots) + [p.duration_bounds_s]
        return b

    # -- evaluation -----------------------------------------------------------------------------------
    def simulate(self, z: np.ndarray) -> list[PlannedPhase]:
        """Roll the phases out for decisions ``z``."""
        x, t0, base, out = self.x0.copy(), 0.0, self.base_hand, []
        for spec, (knots, T) in zip(self.phases, self.split(z), strict=False):
            xs, us = rollout(self._prm, x, np.ascontiguousarray(knots), T, spec.num_steps, spec.pinned)
            out.append(PlannedPhase(spec, t0 + np.linspace(0.0, T, spec.num_steps + 1), xs, us, base))
            t0 += T
            x = xs[-1].copy()
            if spec.event == "catch":
                x = reroot(self.params, plastic_impact(self.params, x))
                x[5:7] = 0.0  # the new base holds: exactly at rest (it is to round-off)
                base = 1 - base
        return out

    def _catch_terms(self, phases: list[PlannedPhase]) -> tuple[list, list]:
        errs, speeds = [], []
        for p in phases:
            if p.spec.catch_bar is None:
                continue
            q, v = p.x[-1, :5], p.x[-1, 5:]
            bar = np.asarray(p.spec.catch_bar, float)
            errs.append(hand_right(self._prm, q) - bar)
            speeds.append(float(np.sum((hand_right_jacobian(self._prm, q) @ v) ** 2)))
        return errs, speeds

    def evaluate(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(cost, equality residuals, inequality margins >= 0) at ``z``."""
        key = z.tobytes()
        if key in self._cache:
            return self._cache[key]
        phases = self.simulate(z)
        cost = 0.0
        for p in phases:
            w = np.sum(p.u**2, axis=1)
            cost += float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(p.t)))
        errs, speeds = self._catch_terms(phases)
        cost += self.catch_speed_weight * sum(speeds)
        eq = np.concatenate(errs) if errs else np.zeros(0)
        ineq = self.max_catch_speed_mps**2 - np.array(speeds)
        if len(self._cache) > 4 * (len(z) + 2):
            self._cache.clear()
        self._cache[key] = (cost, eq, ineq)
        return cost, eq, ineq

    def _jacobian(self, z: np.ndarray, which: int, step: float = 1e-6) -> np.ndarray:
        f0 = np.atleast_1d(self.evaluate(z)[which])
        J = np.empty((f0.size, z.size))
        for i in range(z.size):
            zi = z.copy()
            zi[i] += step
            J[:, i] = (np.atleast_1d(self.evaluate(zi)[which]) - f0) / step
        return J

    # -- solve ---------------------------------------------------------------------------------------
    def initial_guess(self, knots: list[np.ndarray] | None = None) -> np.ndarray:
        if knots is None:
            knots = [np.zeros((p.num_knots, 2)) for p in self.phases]
        return self.join(knots, [p.duration_guess_s for p in self.phases])

    def solve(self, z0: np.ndarray | None = None, max_iterations: int = 200, tolerance: float = 1e-9,
              progress=None) -> HybridPlan:
        """SLSQP from ``z0`` (default zero torques, guessed durations). ``progress(iteration, cost)`` is
        called after each iteration."""
        z0 = self.initial_guess() if z0 is None else np.asarray(z0, float)
        lo, hi = np.array(self.bounds()).T
        z0 = np.clip(z0, lo, hi)
        constraints = [
            {"type": "eq", "fun": lambda z: self.evaluate(z)[1], "jac": lambda z: self._jacobian(z, 1)},
            {"type": "ineq", "fun": lambda z: self.evaluate(z)[2], "jac": lambda z: self._jacobian(z, 2)},
        ]
        count = [0]

        def callback(zk):
            count[0] += 1
            if progress is not None:
                progress(count[0], self.evaluate(zk)[0])

        start = time.perf_counter()
        res = minimize(
            lambda z: self.evaluate(z)[0], z0, jac=lambda z: self._jacobian(z, 0)[0], method="SLSQP",
            bounds=list(zip(lo, hi, strict=False)), constraints=constraints, callback=callback,
            options={"maxiter": max_iterations, "ftol": tolerance},
        )
        elapsed = time.perf_counter() - start
        phases = self.simulate(res.x)
        errs, speeds = self._catch_terms(phases)
        errors = np.array([float(np.hypot(*e)) for e in errs])
        ok = bool(res.success) and bool(np.all(errors < 1e-4)) and bool(
            np.all(np.array(speeds) <= self.max_catch_speed_mps**2 + 1e-6)
        )
        return HybridPlan(self.params, phases, ok, str(res.message), int(res.nit), elapsed, errors,
                          np.sqrt(np.array(speeds)), res.x.copy())


__all__ = ["PhaseSpec", "PlannedPhase", "HybridPlan", "MultiPhaseProblem", "rollout"]
