"""Multi-phase plans: a sequence of swing and flight phases planned as one problem.

Each phase has its own duration (a decision) and shoulder torques held over each of its ``num_steps`` RK4
steps (decisions, boxed by the motor limit). A phase is the closed-form model of :mod:`.flight`, either
pinned at the base hand (a swing) or free (a flight) (:class:`.phases.RobotPhase`). Between phases the state
passes through an event:

* ``"release"``: the holding hand lets go; the state is unchanged (the next phase is a flight);
* ``"catch"``: the leading hand closes on its bar, a plastic impact, and the trailing hand lets go at once;
  the state is re-rooted at the catching hand (:func:`.impact.catch_kernel`), whose swing follows.

A phase that ends at a bar (``catch_bar``) must bring the leading hand onto the bar's axis (two equality
constraints) no faster than ``max_catch_speed_mps`` (an inequality). The cost is the torque effort sum_j int
|u|^2 dt plus ``catch_speed_weight`` times each squared catch speed. Solved by the multi-phase
augmented-Lagrangian iLQR of :mod:`brach_drake.multiphase` (exact derivatives: the step's compiled from
Drake's symbolic free robot, the reset map's by complex step; durations by time scaling);
``benchmarks/multiphase_slsqp.py`` keeps the former SLSQP single-shooting planner as a cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..multiphase import MultiPhaseOptions, Multipliers, solve_multiphase
from ..params import RobotParams
from ..symbolic_dynamics import compiled_free_dynamics
from ..traverse.plant import LADDER_STATE
from . import clearance as _clearance
from .flight import hand_right, hand_right_jacobian, model_vector, rk4_step
from .phases import RobotPhase

_CATCH_TOLERANCE_M = 1e-4
"""A plan succeeds with every catch residual below this and every bar clearance no more than this below its
bound (m)."""


@dataclass(frozen=True)
class PhaseSpec:
    """One phase of a hybrid plan.

    Attributes:
        pinned: True for a swing (the base hand holds), False for a flight.
        duration_bounds_s: (lo, hi) of the phase's duration (s), a decision.
        duration_guess_s: initial duration (s).
        num_steps: RK4 steps of the phase (the torque is held over each).
        event: what happens at its end: "release", "catch", or None (the last phase).
        catch_bar: world (x, z) of the bar the leading hand must reach at the end (m), or None.
    """

    pinned: bool
    duration_bounds_s: tuple[float, float]
    duration_guess_s: float
    num_steps: int = 100
    event: Literal["release", "catch"] | None = None
    catch_bar: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        lo, hi = self.duration_bounds_s
        if not (0 < lo <= self.duration_guess_s <= hi):
            raise ValueError(
                f"PhaseSpec: need 0 < duration_bounds_s[0] <= duration_guess_s <= duration_bounds_s[1], got "
                f"{self.duration_bounds_s} and {self.duration_guess_s}"
            )
        if self.num_steps < 2:
            raise ValueError(f"PhaseSpec: num_steps = {self.num_steps}: need >= 2")
        if self.event not in ("release", "catch", None):
            raise ValueError(f"PhaseSpec.event = {self.event!r}: allowed 'release', 'catch' or None")


@dataclass(frozen=True)
class PlannedPhase:
    """One phase of a solved plan: times (s, from the plan's start), free states (N+1, 10) in the phase's
    base-hand labelling, torques (N+1, 2) of that labelling (u[i] held over step i; the last row repeats
    the last step's), and which physical hand is the base."""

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
        success: the solver converged, every catch residual is below 0.1 mm, every catch speed within its
            bound and every link at least the bar clearance (less 0.1 mm) from every bar it must clear: a plan
            through a bar is refused.
        message, iterations, solve_time_s: the solver's report (iterations: iLQR iterations) and wall time
            (s).
        catch_errors_m, catch_speeds_mps: per catch, the hand's distance from the bar's axis and its speed.
        decisions: the decision vector (per phase its torques, then its duration), to warm-start a
            neighbouring problem with the same phases.
        min_bar_clearance_m: the smallest surface gap (m) of a link and a bar it must clear
            (:mod:`.clearance`) along the plan, between its knots too
            (:meth:`MultiPhaseProblem.min_bar_clearance`); inf without bars. Negative: through a bar.
        multipliers: the solver's multipliers and penalty at the end (with ``decisions``, a primal-dual warm
            start of a neighbouring problem, :meth:`MultiPhaseProblem.solve`).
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
    min_bar_clearance_m: float = np.inf
    multipliers: Multipliers | None = None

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
    speed_limit: bool = True  # the motor's torque-speed line (params.motor) at every knot; False: box only
    bars: np.ndarray | None = None  # (n, 2) bar axes in the plan's coordinates, to be cleared; None: no bars
    bar_clearance_m: float = _clearance.DEFAULT_BAR_CLEARANCE_M  # gap kept from every bar not held (m)
    # (base, swing, holding) bars the hands were last at when phase 0 starts (a re-plan from mid-phase);
    # None: found from x0 (:func:`.clearance.phase_pairs`)
    at_bars: tuple | None = None

    def __post_init__(self) -> None:
        if self.torque_limit_nm is None:
            self.torque_limit_nm = self.params.motor.continuous_torque_nm
        if not (np.isfinite(self.torque_limit_nm) and self.torque_limit_nm > 0):
            raise ValueError(f"torque_limit_nm = {self.torque_limit_nm!r}: must be > 0 N m")
        if not (np.isfinite(self.max_catch_speed_mps) and self.max_catch_speed_mps > 0):
            raise ValueError(f"max_catch_speed_mps = {self.max_catch_speed_mps!r}: must be > 0 m/s")
        self.x0 = np.asarray(self.x0, float)
        self._prm = model_vector(self.params)
        self._dynamics = compiled_free_dynamics(self.params)
        m = self.params.motor
        self._speed_line = (m.stall_torque_nm, m.no_load_speed_rad_s) if self.speed_limit else None
        if not (np.isfinite(self.bar_clearance_m) and self.bar_clearance_m >= 0):
            raise ValueError(f"bar_clearance_m = {self.bar_clearance_m!r}: must be a finite gap >= 0 m")
        self._pairs = None
        if self.bars is not None:
            self.bars = np.asarray(self.bars, float).reshape(-1, 2)
            self._geo = _clearance.geometry_vector(self.params)
            self._pairs = _clearance.phase_pairs(self.params, self.bars, self.x0,
                                                 [p.event for p in self.phases],
                                                 [p.catch_bar for p in self.phases],
                                                 clearance_m=self.bar_clearance_m, at_bars=self.at_bars)

    def models(self) -> list[RobotPhase]:
        """The phases as :class:`.phases.RobotPhase` models of the solver."""
        return [RobotPhase(self._prm, p.pinned, p.num_steps, float(self.torque_limit_nm), p.duration_bounds_s,
                           p.event, p.catch_bar, self.catch_speed_weight, self.max_catch_speed_mps,
                           speed_line=self._speed_line, bar_clearance=self._bar_clearance(j),
                           dynamics=self._dynamics)
                for j, p in enumerate(self.phases)]

    @property
    def phase_bars(self) -> list[_clearance.PhaseBars] | None:
        """Per phase, the link-bar pairs its links must clear (:func:`.clearance.phase_pairs`); None
        without bars."""
        return self._pairs

    def _bar_clearance(self, j: int):
        if self._pairs is None:
            return None
        return self._geo, self.bars, self._pairs[j].pairs, float(self.bar_clearance_m)

    def min_bar_clearance(self, phases: list[PlannedPhase], substeps: int = 8) -> float:
        """The smallest surface gap (m) of a checked link-bar pair along ``phases``, between the knots too:
        each step re-integrated from its knot in ``substeps`` RK4 steps under its held torque; inf without
        bars."""
        if self._pairs is None:
            return np.inf
        out = np.inf
        for j, p in enumerate(phases):
            pairs = self._pairs[j].pairs
            if not len(pairs):
                continue
            dense = [p.x[-1]]
            for i in range(len(p.t) - 1):
                x, h = p.x[i], (p.t[i + 1] - p.t[i]) / substeps
                for _ in range(substeps):
                    dense.append(x)
                    x = rk4_step(self._prm, x, p.u[i], p.u[i], h, p.spec.pinned)
            gaps = _clearance.trajectory_gaps(self._geo, np.ascontiguousarray(dense), self.bars, pairs)[0]
            out = min(out, float(gaps.min()))
        return out

    def split(self, z: np.ndarray) -> list[tuple[np.ndarray, float]]:
        """Per phase (torques (N, 2), duration) of a decision vector."""
        out, i = [], 0
        for p in self.phases:
            n = 2 * p.num_steps
            out.append((np.asarray(z[i:i + n], float).reshape(p.num_steps, 2), float(z[i + n])))
            i += n + 1
        if i != len(z):
            raise ValueError(f"decisions: {len(z)} values, expected {i} (per phase 2 N torques, a duration)")
        return out

    def join(self, torques: list[np.ndarray], durations: list[float]) -> np.ndarray:
        return np.concatenate([np.r_[np.ravel(u), d] for u, d in zip(torques, durations, strict=True)])

    def initial_guess(self) -> np.ndarray:
        """Zero torques and the guessed durations."""
        return self.join([np.zeros((p.num_steps, 2)) for p in self.phases],
                         [p.duration_guess_s for p in self.phases])

    def plan_from(self, xs: list[np.ndarray], us: list[np.ndarray], durations) -> list[PlannedPhase]:
        """The planned phases of per-phase states (N+1, 10), torques (N, 2) and durations (s)."""
        t0, base, out = 0.0, self.base_hand, []
        for spec, x, u, T in zip(self.phases, xs, us, durations, strict=True):
            out.append(PlannedPhase(spec, t0 + np.linspace(0.0, T, spec.num_steps + 1), x,
                                    np.vstack([u, u[-1:]]), base))
            t0 += T
            if spec.event == "catch":
                base = 1 - base
        return out

    def catch_terms(self, phases: list[PlannedPhase]) -> tuple[np.ndarray, np.ndarray]:
        """Per catch, the hand's distance from the bar's axis (m) and its speed (m/s)."""
        errs, speeds = [], []
        for p in phases:
            if p.spec.catch_bar is None:
                continue
            q, v = p.x[-1, :5], p.x[-1, 5:]
            errs.append(float(np.hypot(*(hand_right(self._prm, q) - np.asarray(p.spec.catch_bar, float)))))
            speeds.append(float(np.linalg.norm(hand_right_jacobian(self._prm, q) @ v)))
        return np.array(errs), np.array(speeds)

    @staticmethod
    def cost(phases: list[PlannedPhase], catch_speeds_mps: np.ndarray, catch_speed_weight: float) -> float:
        """The planner's cost: sum_j int |u|^2 dt (torque held over each step) + w * sum of squared catch
        speeds."""
        effort = sum(float(np.sum(p.u[:-1] ** 2 * np.diff(p.t)[:, None])) for p in phases)
        return effort + catch_speed_weight * float(np.sum(catch_speeds_mps**2))

    def solve(self, z0: np.ndarray | None = None, options: MultiPhaseOptions | None = None,
              multipliers: Multipliers | None = None) -> HybridPlan:
        """The multi-phase AL-iLQR from ``z0`` (default :meth:`initial_guess`) and, to warm-start from a
        neighbouring plan's solution, its ``plan.multipliers``."""
        z0 = self.initial_guess() if z0 is None else np.asarray(z0, float)
        parts = self.split(z0)
        result = solve_multiphase(self.models(), self.x0, [u for u, _ in parts], [T for _, T in parts],
                                  options, multipliers)
        phases = self.plan_from(result.xs, result.us, result.durations_s)
        errors, speeds = self.catch_terms(phases)
        gap = self.min_bar_clearance(phases)
        ok = result.converged and bool(np.all(errors < _CATCH_TOLERANCE_M)) and bool(
            np.all(speeds <= self.max_catch_speed_mps + 1e-6)) and (
            gap >= self.bar_clearance_m - _CATCH_TOLERANCE_M)
        return HybridPlan(self.params, phases, ok, result.message, result.iterations, result.solve_time_s,
                          errors, speeds, self.join(result.us, list(result.durations_s)), gap,
                          result.multipliers)


__all__ = ["PhaseSpec", "PlannedPhase", "HybridPlan", "MultiPhaseProblem"]
