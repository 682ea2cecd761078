"""Ricochetal brachiation: swing, let go, fly, catch a bar beyond the arms' reach (> 2 L).

The robot hangs at rest by its left hand from the holding bar (the origin) in the paper's q0 of a bar
``previous_spacing_m`` behind (its right hand has just let go there). It swings (phase 1, pinned), releases
the holding bar at the release time, flies with both shoulders still driven (phase 2, free: the centre of
mass on a parabola, the angular momentum about it constant) and catches the bar ``spacing_m`` ahead with the
right hand at the end of the flight. Release time and flight time are decisions of one two-phase problem
(:mod:`.shooting`); the catch condition is the hand on the bar's axis with a bounded speed.

Under the motors' torque-speed line a long leap needs more energy than one forward swing lets the motors put
in (each <= tau_s w0 / 4 = 6.3 W), so the planner starts by default from the pumping guess of
:mod:`.pumping` (the swing pumped over several half-periods, released where its flight passes nearest the
bar; the swing may last up to 3 s); ``first_guess="zero"`` starts from zero torques and the guessed
durations instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..kinematics import swing_configurations
from ..multiphase import MultiPhaseOptions
from ..params import RobotParams
from .clearance import DEFAULT_BAR_CLEARANCE_M
from .leap_library import stored_leap
from .pumping import PumpingGuess, PumpingLaw, pumping_guess
from .shooting import HybridPlan, MultiPhaseProblem, PhaseSpec

DEFAULT_PUMPING_LAWS = tuple(
    PumpingLaw(body_amplitude_rad=a, swing_amplitude_rad=b, rate_scale_rad_s=0.3, fold_angle_rad=-np.pi,
               stiffness_nm_per_rad=k)
    for a, b, k in ((2.0, -1.5, 20.0), (1.0, 1.5, 20.0), (2.0, 0.0, 8.0), (1.5, 0.75, 20.0),
                    (2.0, -0.75, 8.0), (1.5, 0.75, 8.0), (2.0, 0.75, 8.0), (2.0, 0.0, 20.0), (2.0, -1.5, 8.0),
                    (2.0, 0.75, 20.0), (1.0, 1.5, 8.0))
)
"""The pumping laws of the leap's first guesses (:mod:`.pumping`), tried in this order: from a grid over the
law's gains (body and swing-arm kicks 0.5 - 2 rad, stiffness 8 - 20 N m/rad), the laws whose held flights
passed within 5 mm of a bar 0.6 - 0.8 m ahead from the 0.4 m start, pumping 4.2 - 6.6 J by 1.8 s. Several,
because the AL-iLQR converges from some guesses and not from others (docs/beyond.md)."""


_LIBRARY_LINE_SEARCH_STEPS = 2
"""Step sizes (1, 1/2) of the re-solve from a stored leap: from a solution the steps are tiny, and a longer
line search only spends rollouts on rejected steps (the six stored leaps re-solve in 10 - 15 iterations and
0.14 - 0.3 s wall in a warm process at load 15, against 8 - 168 iterations and 0.27 - 7 s with 12 steps)."""
_GUESS_MISS_M = 0.01
"""A pumping guess whose held flight passes within this of the bar (m) is tried before the others."""


@dataclass(frozen=True)
class RicochetalOptions:
    """Options of the ricochetal problem (SI units).

    Attributes:
        previous_spacing_m: distance behind the holding bar of the bar the robot starts from (its q0).
        torque_limit_nm: shoulder motor limit |u| (N m); None (default): the robot's motor,
            ``params.motor.continuous_torque_nm``.
        max_catch_speed_mps: bound on the catching hand's speed relative to the bar.
        catch_speed_weight: cost weight on the squared catch speed (the effort is int |u|^2 dt, N^2 m^2 s).
        swing_time_bounds_s, flight_time_bounds_s: ranges of the two phase durations (decisions).
        swing_time_guess_s, flight_time_guess_s: their first guesses (clipped to the ranges).
        swing_steps, flight_steps: RK4 steps per phase (the torque is held over each).
        max_iterations: iLQR iterations of the multi-phase AL-iLQR (over all its multiplier updates), per
            first guess.
        constraint_tolerance, inner_tolerance: the AL-iLQR's largest allowed violation (m, N m, m^2/s^2;
            1e-5: a tenth of the plan's 0.1 mm catch criterion) and its inner convergence (relative change
            of J_A); ``brach_drake.multiphase.MultiPhaseOptions``.
        speed_limit: keep the motor's torque-speed line (``params.motor``) at every knot (default); False:
            the torque box alone.
        bar_clearance_m: gap (m) every link keeps from every bar it does not hold, catch or let go of
            (:mod:`.clearance`, beyond the bar's radius and the link's half-width); None: no bar clearance.
        first_guess: "pumping" (default): warm starts from :func:`.pumping.pumping_guess` (their durations
            replace the guesses above), one per law of ``pumping_laws``, those whose flight passes within
            1 cm of the bar first, each solved until one plan succeeds; "zero": zero torques and the
            guessed durations.
        pumping_laws: the pumping laws of the "pumping" guesses, in the order they are tried.
        earliest_release_s: the pumping guess releases no earlier than this (s).
        library: with the "pumping" guess, start from the library's stored solution of this very problem
            if it has one (:mod:`.leap_library`; a primal-dual warm start that the solver re-checks).
    """

    previous_spacing_m: float = 0.4
    torque_limit_nm: float | None = None
    max_catch_speed_mps: float = 2.0
    catch_speed_weight: float = 0.1
    swing_time_bounds_s: tuple[float, float] = (0.2, 3.0)
    flight_time_bounds_s: tuple[float, float] = (0.03, 0.5)
    swing_time_guess_s: float = 0.45
    flight_time_guess_s: float = 0.15
    swing_steps: int = 200
    flight_steps: int = 40
    max_iterations: int = 400
    constraint_tolerance: float = 1e-5
    inner_tolerance: float = 1e-4
    speed_limit: bool = True
    bar_clearance_m: float | None = DEFAULT_BAR_CLEARANCE_M
    first_guess: str = "pumping"
    pumping_laws: tuple[PumpingLaw, ...] = field(default_factory=lambda: DEFAULT_PUMPING_LAWS)
    earliest_release_s: float = 0.3
    library: bool = True

    def __post_init__(self) -> None:
        if self.first_guess not in ("pumping", "zero"):
            raise ValueError(f"RicochetalOptions.first_guess = {self.first_guess!r}: allowed 'pumping' or "
                             "'zero'")
        if self.first_guess == "pumping" and not self.pumping_laws:
            raise ValueError("RicochetalOptions.pumping_laws is empty: the 'pumping' guess needs at least "
                             "one law")


def ricochetal_problem(
    params: RobotParams, spacing_m: float, options: RicochetalOptions, bars=None
) -> MultiPhaseProblem:
    """The two-phase problem of a leap to the bar ``spacing_m`` ahead of the holding bar. ``bars`` (n, 2):
    the bar axes relative to the holding bar that the links must clear (default the leap's ladder: the bar
    behind, the holding bar, the bar ahead)."""
    if not (np.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing = {spacing_m!r}: must be a finite distance > 0 (m)")
    q0, _ = swing_configurations(params, options.previous_spacing_m)
    x0 = np.concatenate([[0.0, 0.0], q0, np.zeros(5)])
    swing_guess = float(np.clip(options.swing_time_guess_s, *options.swing_time_bounds_s))
    flight_guess = float(np.clip(options.flight_time_guess_s, *options.flight_time_bounds_s))
    swing = PhaseSpec(True, options.swing_time_bounds_s, swing_guess, options.swing_steps,
                      event="release")
    flight = PhaseSpec(False, options.flight_time_bounds_s, flight_guess, options.flight_steps,
                       catch_bar=(float(spacing_m), 0.0))
    if bars is None:
        bars = [(-options.previous_spacing_m, 0.0), (0.0, 0.0), (float(spacing_m), 0.0)]
    clear = options.bar_clearance_m is not None
    return MultiPhaseProblem(params, [swing, flight], x0, options.torque_limit_nm,
                             options.max_catch_speed_mps, options.catch_speed_weight,
                             speed_limit=options.speed_limit, bars=np.asarray(bars, float) if clear else None,
                             bar_clearance_m=options.bar_clearance_m if clear else DEFAULT_BAR_CLEARANCE_M)


def solver_options(options: RicochetalOptions) -> MultiPhaseOptions:
    """The AL-iLQR's options of a leap (``max_iterations`` per first guess, the tolerances)."""
    return MultiPhaseOptions(max_iterations=options.max_iterations,
                             constraint_tolerance=options.constraint_tolerance,
                             tolerance=options.inner_tolerance)


def plan_ricochetal(params: RobotParams, spacing_m: float, options: RicochetalOptions | None = None,
                    z0: np.ndarray | None = None, bars=None) -> HybridPlan:
    """Plan a leap to the bar ``spacing_m`` ahead; ``z0`` warm-starts (e.g. a neighbouring spacing's
    ``plan.decisions``), else ``options.first_guess``: with "pumping", first the library's solution of this
    very problem if it has one (:mod:`.leap_library`, ``options.library``), then the pumping guesses until a
    plan succeeds; ``bars`` as in :func:`ricochetal_problem` (no library with them). The plan's
    ``solve_time_s`` is the planner's wall time, every guess and solve included; ``iterations``, all of
    their iterations."""
    options = options or RicochetalOptions()
    problem = ricochetal_problem(params, spacing_m, options, bars)
    solve = solver_options(options)
    if z0 is not None or options.first_guess == "zero":
        return problem.solve(z0, solve)
    start = time.perf_counter()
    plans = []
    stored = stored_leap(params, spacing_m, options) if options.library and bars is None else None
    if stored is not None:  # the library's solution of this very problem, re-solved (checked) first
        polish = replace(solve, line_search_steps=_LIBRARY_LINE_SEARCH_STEPS)
        plans.append(problem.solve(stored.decisions, polish, stored.multipliers))
        if plans[-1].success:
            return replace(plans[-1], solve_time_s=time.perf_counter() - start)
    for guess in first_guesses(problem, options):
        plans.append(problem.solve(guess.decisions, solve))
        if plans[-1].success:
            break
    best = plans[-1] if plans[-1].success else min(plans, key=lambda p: float(p.catch_errors_m[0]))
    # the planner's time: every first guess and every solve
    return replace(best, solve_time_s=time.perf_counter() - start,
                   iterations=sum(p.iterations for p in plans))


def first_guesses(problem: MultiPhaseProblem, options: RicochetalOptions) -> list[PumpingGuess]:
    """The pumping guesses (:func:`.pumping.pumping_guess`) of ``options.pumping_laws`` in the order they are
    tried: those whose held flight passes within 1 cm of the bar, in the laws' order, then the others by
    their miss. A law whose pumped swing comes within the bar clearance of a bar before the earliest
    release gives none."""
    guesses = []
    for law in options.pumping_laws:
        try:
            guesses.append(pumping_guess(problem, law, earliest_release_s=options.earliest_release_s))
        except ValueError:
            continue
    if not guesses:
        raise ValueError("RicochetalOptions.pumping_laws: every law's pumped swing comes within the bar "
                         "clearance of a bar before the earliest release; use first_guess='zero'")
    near = [g for g in guesses if g.miss_m <= _GUESS_MISS_M]
    return near + sorted((g for g in guesses if g.miss_m > _GUESS_MISS_M), key=lambda g: g.miss_m)


__all__ = ["DEFAULT_PUMPING_LAWS", "RicochetalOptions", "ricochetal_problem", "solver_options",
           "plan_ricochetal", "first_guesses"]
