"""Continuous brachiation: consecutive swings planned as one problem, without stopping at the bars.

Swing k holds bar k + 1 and carries the swing hand from bar k to bar k + 2. At the catch the plastic-impact
reset map applies (:func:`.impact.catch_reset`: the catching hand stops, the trailing hand lets go at once,
the roles swap) and the next swing starts with the momentum the robot has. The robot starts at rest in swing
0's q0 with its left hand on bar 1 (the paper's start). All swings' torques and durations are decisions of
one multi-phase problem (:mod:`.shooting`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..kinematics import swing_configurations
from ..multiphase import MultiPhaseOptions
from ..params import Ladder, RobotParams
from .clearance import DEFAULT_BAR_CLEARANCE_M
from .shooting import HybridPlan, MultiPhaseProblem, PhaseSpec


@dataclass(frozen=True)
class ContinuousOptions:
    """Options of the continuous problem (SI units).

    Attributes:
        torque_limit_nm: shoulder motor limit |u| (N m); None (default): the robot's motor,
            ``params.motor.continuous_torque_nm``.
        max_catch_speed_mps: bound on each catching hand's speed.
        catch_speed_weight: cost weight on each squared catch speed (cost units per (m/s)^2; the effort
            term is int |u|^2 dt in N^2 m^2 s).
        swing_time_bounds_s, swing_time_guess_s: range and first guess of each swing's duration.
        swing_steps: RK4 steps per swing (the torque is held over each).
        max_iterations: iLQR iterations of the multi-phase AL-iLQR (over all its multiplier updates).
        solver_tolerance: the AL-iLQR's inner tolerance (relative change of the augmented cost between
            multiplier updates; ``MultiPhaseOptions.tolerance``): 1e-3 gives the plan's cost to 0.2 % of the
            1e-5 solve's in half the iterations.
        speed_limit: keep the motor's torque-speed line (``params.motor``) at every knot (default); False:
            the torque box alone.
        bar_clearance_m: gap (m) every link keeps from every bar it does not hold, catch or let go of
            (:mod:`.clearance`, beyond the bar's radius and the link's half-width); None: no bar clearance.
    """

    torque_limit_nm: float | None = None
    max_catch_speed_mps: float = 2.0
    catch_speed_weight: float = 0.1
    swing_time_bounds_s: tuple[float, float] = (0.3, 1.0)
    swing_time_guess_s: float = 0.6
    swing_steps: int = 80
    max_iterations: int = 400
    solver_tolerance: float = 1e-3
    speed_limit: bool = True
    bar_clearance_m: float | None = DEFAULT_BAR_CLEARANCE_M

    def __post_init__(self) -> None:
        if not (np.isfinite(self.solver_tolerance) and 0 < self.solver_tolerance < 1):
            raise ValueError(f"ContinuousOptions.solver_tolerance = {self.solver_tolerance!r}: must be in "
                             "(0, 1) (a relative change of the augmented cost)")


def continuous_problem(params: RobotParams, ladder: Ladder, options: ContinuousOptions) -> MultiPhaseProblem:
    """The problem of all ``ladder.num_bars - 2`` swings; coordinates relative to bar 1 (the origin)."""
    if ladder.num_bars < 3:
        raise ValueError(f"continuous brachiation needs at least 3 bars (one swing); got {ladder.num_bars}")
    bars = ladder.bar_positions - ladder.bar_positions[1]
    q0, _ = swing_configurations(params, ladder.spacings_m[1], ladder.heights_m[1],
                                 (-ladder.spacings_m[0], -ladder.heights_m[0]))
    for k in range(ladder.num_bars - 2):  # every bar must be within reach of the one before
        swing_configurations(params, ladder.spacings_m[k + 1], ladder.heights_m[k + 1],
                             (-ladder.spacings_m[k], -ladder.heights_m[k]))
    n = ladder.num_bars - 2
    phases = [
        PhaseSpec(True, options.swing_time_bounds_s, options.swing_time_guess_s, options.swing_steps,
                  event="catch" if k < n - 1 else None,
                  catch_bar=tuple(float(c) for c in bars[k + 2]))
        for k in range(n)
    ]
    x0 = np.concatenate([[0.0, 0.0], q0, np.zeros(5)])
    clear = options.bar_clearance_m is not None
    return MultiPhaseProblem(params, phases, x0, options.torque_limit_nm, options.max_catch_speed_mps,
                             options.catch_speed_weight, speed_limit=options.speed_limit,
                             bars=bars if clear else None,
                             bar_clearance_m=options.bar_clearance_m if clear else DEFAULT_BAR_CLEARANCE_M)


def sequential_guess(problem: MultiPhaseProblem, options: MultiPhaseOptions) -> np.ndarray:
    """A warm start of the continuous problem: each swing planned alone, in order, from the state the catch
    before left (its torques and duration decisions, the catch's plastic impact between them), under the
    torque box alone. Every catch of the guess is on its bar, so the whole problem starts with its catches
    met and its solve trades the swings' costs against each other (the greedy guess ignores the swings to
    come) and brings in the torque-speed line and the bar clearance. Those two are left out of the single
    swings because a greedy swing under them may have no solution: on the demo ladder (0.3, 0.3, 0.4, 0.35,
    0.3 m) swing 1 alone, from the state swing 0's catch leaves, ends 74 mm from its bar after 400
    iterations, still violating its inequalities, and the swings after it start that far off their bar (the
    4-swing solve from that guess took 208 iterations and stalled; from this one, 32 and converged). A swing
    whose own solve does not converge contributes its last iterate."""
    x, torques, durations = problem.x0, [], []
    for spec in problem.phases:
        single = MultiPhaseProblem(problem.params, [replace(spec, event=None)], x, problem.torque_limit_nm,
                                   problem.max_catch_speed_mps, problem.catch_speed_weight,
                                   speed_limit=False, bars=None)
        plan = single.solve(options=options)
        (u, T), = single.split(plan.decisions)
        torques.append(u)
        durations.append(T)
        x = problem.models()[0].reset_state(plan.phases[0].x[-1]) if spec.event == "catch" else x
    return problem.join(torques, durations)


def plan_continuous(params: RobotParams, ladder: Ladder, options: ContinuousOptions | None = None,
                    z0: np.ndarray | None = None) -> HybridPlan:
    """Plan every swing of ``ladder`` as one continuous motion (module docstring), from ``z0`` or else from
    :func:`sequential_guess`; ``solve_time_s`` covers both."""
    options = options or ContinuousOptions()
    problem = continuous_problem(params, ladder, options)
    solver = MultiPhaseOptions(max_iterations=options.max_iterations, tolerance=options.solver_tolerance)
    start = time.perf_counter()
    z0 = sequential_guess(problem, solver) if z0 is None else z0
    plan = problem.solve(z0, solver)
    return replace(plan, solve_time_s=time.perf_counter() - start)


__all__ = ["ContinuousOptions", "continuous_problem", "sequential_guess", "plan_continuous"]
