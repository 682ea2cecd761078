"""Ricochetal brachiation: swing, let go, fly, catch a bar beyond the arms' reach (> 2 L).

The robot hangs at rest by its left hand from the holding bar (the origin) in the paper's q0 of a bar
``previous_spacing_m`` behind (its right hand has just let go there). It swings (phase 1, pinned), releases
the holding bar at the release time, flies with both shoulders still driven (phase 2, free: the centre of
mass on a parabola, the angular momentum about it constant) and catches the bar ``spacing_m`` ahead with the
right hand at the end of the flight. Release time and flight time are decisions of one two-phase problem
(:mod:`.shooting`); the catch condition is the hand on the bar's axis with a bounded speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics import swing_configurations
from ..multiphase import MultiPhaseOptions
from ..params import RobotParams
from .clearance import DEFAULT_BAR_CLEARANCE_M
from .shooting import HybridPlan, MultiPhaseProblem, PhaseSpec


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
        max_iterations: iLQR iterations of the multi-phase AL-iLQR (over all its multiplier updates).
        speed_limit: keep the motor's torque-speed line (``params.motor``) at every knot (default); False:
            the torque box alone.
        bar_clearance_m: gap (m) every link keeps from every bar it does not hold, catch or let go of
            (:mod:`.clearance`, beyond the bar's radius and the link's half-width); None: no bar clearance.
    """

    previous_spacing_m: float = 0.4
    torque_limit_nm: float | None = None
    max_catch_speed_mps: float = 2.0
    catch_speed_weight: float = 0.1
    swing_time_bounds_s: tuple[float, float] = (0.2, 1.2)
    flight_time_bounds_s: tuple[float, float] = (0.03, 0.5)
    swing_time_guess_s: float = 0.45
    flight_time_guess_s: float = 0.15
    swing_steps: int = 120
    flight_steps: int = 40
    max_iterations: int = 400
    speed_limit: bool = True
    bar_clearance_m: float | None = DEFAULT_BAR_CLEARANCE_M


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


def plan_ricochetal(params: RobotParams, spacing_m: float, options: RicochetalOptions | None = None,
                    z0: np.ndarray | None = None, bars=None) -> HybridPlan:
    """Plan a leap to the bar ``spacing_m`` ahead; ``z0`` warm-starts (e.g. a neighbouring spacing's
    ``plan.decisions``); ``bars`` as in :func:`ricochetal_problem`."""
    options = options or RicochetalOptions()
    problem = ricochetal_problem(params, spacing_m, options, bars)
    return problem.solve(z0, MultiPhaseOptions(max_iterations=options.max_iterations))


__all__ = ["RicochetalOptions", "ricochetal_problem", "plan_ricochetal"]
