"""The leap's pumping guess and the longest leap under the GM6020's torque-speed line: the guess never crosses
the line, the energy it pumps is within the motors' power bound and equals their work, and the 0.8 m leap
from the 0.4 m start plans from it (the line binding, the bars cleared) and is caught in the ladder plant."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.hybrid import flight
from brach_drake.hybrid.pumping import PumpingLaw, energy_audit, pumped_swing, pumping_guess
from brach_drake.hybrid.ricochetal import (
    DEFAULT_PUMPING_LAWS,
    RicochetalOptions,
    plan_ricochetal,
    ricochetal_problem,
)
from brach_drake.hybrid.shooting import PlannedPhase
from brach_drake.hybrid.simulate import simulate_hybrid
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse.plant import LADDER_STATE

RATES = LADDER_STATE.slice("shoulder_velocities")
LEAP_M = 0.8  # the target, beyond the 0.725 m the planner reached without the line
COARSE = RicochetalOptions(swing_steps=100, flight_steps=20)  # the demo's 200 / 40 steps, halved for speed
MOTOR = PAPER_ROBOT.motor
PEAK_POWER_W = MOTOR.stall_torque_nm * MOTOR.no_load_speed_rad_s / 4  # max of u w on the line (6.3 W)


def _x0() -> np.ndarray:
    return ricochetal_problem(PAPER_ROBOT, LEAP_M, COARSE).x0


@pytest.fixture(scope="module")
def pumped():
    law = DEFAULT_PUMPING_LAWS[1]
    xs, us = pumped_swing(PAPER_ROBOT, _x0(), law, 1.8, 900)
    return np.linspace(0.0, 1.8, 901), xs, us


def test_pumped_swing_never_crosses_the_torque_speed_line(pumped):
    _, xs, us = pumped
    w = xs[:-1, RATES]
    assert np.all(np.abs(us) <= MOTOR.torque_limit_nm(w) + 1e-12)  # MotorParams' own line
    assert np.abs(xs[:, RATES]).max() < MOTOR.no_load_speed_rad_s  # the line keeps a feasible torque
    # the line, not the box, binds: somewhere the torque sits on the line well below the continuous torque
    on_line = np.isclose(np.abs(us), MOTOR.torque_limit_nm(w), atol=1e-9) & (np.abs(w) > 5.0)
    assert on_line.any()


def test_pumped_energy_is_the_motors_work_within_their_power_bound(pumped):
    t, xs, us = pumped
    E = np.array([flight.energy(PAPER_ROBOT, x) for x in xs]) - flight.energy(PAPER_ROBOT, xs[0])
    assert np.all(E <= 2 * PEAK_POWER_W * t + 1e-9)  # two motors, each u w <= tau_s w0 / 4
    assert E[-1] > 0.2 * 2 * PEAK_POWER_W * t[-1]  # and it does pump: > 5 J by 1.8 s
    phase = PlannedPhase(None, t, xs, np.vstack([us, us[-1:]]), 0)
    work, change = energy_audit(PAPER_ROBOT, [phase])
    assert change == pytest.approx(E[-1])
    assert work == pytest.approx(change, rel=1e-4)  # W = dE (the pin and gravity do no other work)
    # the audit can fail: a torque 10 % off its recorded value breaks the balance
    wrong = PlannedPhase(None, t, xs, 1.1 * phase.u, 0)
    assert abs(energy_audit(PAPER_ROBOT, [wrong])[0] - change) > 0.05 * change


def test_guess_is_a_feasible_warm_start_of_the_leap():
    problem = ricochetal_problem(PAPER_ROBOT, LEAP_M, COARSE)
    guess = pumping_guess(problem, DEFAULT_PUMPING_LAWS[1], earliest_release_s=COARSE.earliest_release_s)
    (u_swing, T_swing), (u_fly, T_fly) = problem.split(guess.decisions)
    assert T_swing == guess.swing_time_s and T_fly == guess.flight_time_s
    assert COARSE.swing_time_bounds_s[0] <= T_swing <= COARSE.swing_time_bounds_s[1]
    assert T_swing > 1.2  # pumped over several half-periods, not one forward swing (~0.45 s)
    assert guess.miss_m < 0.01
    assert 0 < guess.pumped_energy_j <= 2 * PEAK_POWER_W * T_swing
    # replayed by the planner's own phases, every knot keeps the planner's torque-speed line
    x = problem.x0
    for model, u, T in zip(problem.models(), (u_swing, u_fly), (T_swing, T_fly), strict=True):
        N = model.num_steps
        zeros = np.zeros((N, 2))
        xs, us, ok = model.rollout(x, T / N, np.zeros((N + 1, 10)), u, zeros, np.zeros((N, 2, 10)), zeros,
                                   T / N)
        assert ok
        assert model.path_inequality_value(xs, us)[:, :8].max() <= 1e-12  # the line's 8 faces
        x = model.reset_state(xs[-1])


@pytest.fixture(scope="module")
def leap():
    plan = plan_ricochetal(PAPER_ROBOT, LEAP_M, COARSE)
    ladder = Ladder((COARSE.previous_spacing_m, LEAP_M))
    return plan, simulate_hybrid(plan, ladder, 1, time_step_s=1e-3, hang_s=0.2)


def test_08_m_leap_plans_under_the_speed_line_and_clears_the_bars(leap):
    plan, _ = leap
    assert plan.success
    assert plan.catch_errors_m[0] < 1e-4
    assert plan.min_bar_clearance_m >= COARSE.bar_clearance_m - 1e-4
    w = np.concatenate([p.x[:-1, RATES] for p in plan.phases])
    u = np.concatenate([p.u[:-1] for p in plan.phases])
    slack = MOTOR.torque_limit_nm(w) - np.abs(u)
    assert slack.min() >= -1e-5  # the line at every knot
    binding = (slack < 1e-4) & (np.abs(w) > 5.0)  # ... and it binds where the box would allow more
    assert binding.any()
    assert np.all(MOTOR.torque_limit_nm(w[binding]) < MOTOR.continuous_torque_nm - 0.1)
    release, _ = plan.durations_s
    assert release > 1.2  # the energy is pumped in over several half-periods


def test_08_m_leap_energy_audit(leap):
    """The plan's motor work equals the change of its mechanical energy, which the power bound caps."""
    plan, _ = leap
    work, change = energy_audit(PAPER_ROBOT, plan.phases)
    assert change > 3.0
    assert work == pytest.approx(change, rel=0.01)  # to the RK4 steps' accuracy (100 / 20 steps)
    assert change <= 2 * PEAK_POWER_W * plan.durations_s.sum()


def test_08_m_leap_is_caught_without_touching_a_bar(leap):
    _, sim = leap
    (catch,) = sim.catches
    assert sim.caught_all and catch.bar == 2 and catch.hand == 1
    assert catch.gap_m <= PAPER_ROBOT.capture_radius_m
    assert sim.contact is None and sim.min_bar_clearance_m > 0.0  # the simulation's 1 ms check


@pytest.mark.parametrize("field, value", [("body_amplitude_rad", np.nan), ("rate_scale_rad_s", 0.0),
                                          ("brake_fraction", 1.5), ("stiffness_nm_per_rad", -1.0)])
def test_pumping_law_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=f"PumpingLaw.{field} = "):
        PumpingLaw(**{field: value})


def test_ricochetal_options_reject_an_unknown_first_guess():
    with pytest.raises(ValueError, match="first_guess = 'random': allowed 'pumping' or 'zero'"):
        RicochetalOptions(first_guess="random")
    with pytest.raises(ValueError, match="pumping_laws is empty"):
        RicochetalOptions(pumping_laws=())


def test_pumped_swing_rejects_bad_durations():
    law = PumpingLaw()
    with pytest.raises(ValueError, match="duration_s = -1"):
        pumped_swing(PAPER_ROBOT, _x0(), law, -1.0, 10)
    with pytest.raises(ValueError, match="num_steps = 0"):
        pumped_swing(PAPER_ROBOT, _x0(), law, 1.0, 0)


def test_leap_library_serves_only_its_own_problem_and_is_resolved_in_a_few_iterations(leap, tmp_path):
    from brach_drake.hybrid.leap_library import LibraryLeap, problem_key, save_library, stored_leap
    from brach_drake.hybrid.ricochetal import solver_options

    plan, _ = leap
    path = tmp_path / "leaps.npz"
    entry = LibraryLeap(LEAP_M, plan.decisions, plan.multipliers)
    save_library(path, problem_key(PAPER_ROBOT, COARSE), [entry])
    stored = stored_leap(PAPER_ROBOT, LEAP_M, COARSE, path)
    np.testing.assert_array_equal(stored.decisions, plan.decisions)
    assert stored.multipliers.penalty == plan.multipliers.penalty
    for a, b in zip(stored.multipliers.path, plan.multipliers.path, strict=True):
        np.testing.assert_array_equal(a, b)
    # another spacing, robot or problem option is not served
    assert stored_leap(PAPER_ROBOT, LEAP_M + 0.05, COARSE, path) is None
    heavier = PAPER_ROBOT.replace(body_mass_kg=1.1 * PAPER_ROBOT.body_mass_kg)
    assert stored_leap(heavier, LEAP_M, COARSE, path) is None
    assert stored_leap(PAPER_ROBOT, LEAP_M, RicochetalOptions(swing_steps=100, flight_steps=20,
                                                              bar_clearance_m=0.02), path) is None
    # the first-guess options do not define the problem: the same leap is served
    assert stored_leap(PAPER_ROBOT, LEAP_M, RicochetalOptions(swing_steps=100, flight_steps=20,
                                                              max_iterations=50), path) is not None
    # re-solved from its decisions and multipliers, the solver confirms the plan in a few iterations
    problem = ricochetal_problem(PAPER_ROBOT, LEAP_M, COARSE)
    again = problem.solve(stored.decisions, solver_options(COARSE), stored.multipliers)
    assert again.success and again.iterations <= 10
    assert np.abs(again.decisions - plan.decisions).max() < 1e-3


def test_package_library_serves_the_demo_leap_and_the_solver_rechecks_it():
    """The 0.7 m demo leap (default options) is in the package's library: planned in a few iterations, and
    the plan is the solver's (its line and catch checked here again), not the stored decisions."""
    from brach_drake.hybrid.leap_library import stored_leap

    options = RicochetalOptions()
    assert stored_leap(PAPER_ROBOT, 0.7, options) is not None
    plan = plan_ricochetal(PAPER_ROBOT, 0.7, options)
    assert plan.success and plan.iterations <= 20
    assert plan.catch_errors_m[0] < 1e-4
    w = np.concatenate([p.x[:-1, RATES] for p in plan.phases])
    u = np.concatenate([p.u[:-1] for p in plan.phases])
    assert np.all(np.abs(u) <= MOTOR.torque_limit_nm(w) + 1e-5)
    assert plan.min_bar_clearance_m >= options.bar_clearance_m - 1e-4
