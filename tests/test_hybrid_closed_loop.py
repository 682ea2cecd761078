"""The hybrid plans in closed loop: the adaptive close follows the hand's actual approach, the adaptive
release moves with the swing, a pushed continuous traverse that the plan's open-loop schedule misses is
completed, a missed catch falls back to a stop-and-go swing, a link through a bar fails the run, and
re-plans keep the phase's bounds and the plan's clearance exemptions."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.disturbance import Push
from brach_drake.hybrid.closed_loop import HybridMpc, HybridMpcOptions, replan_remaining, simulate_closed_loop
from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem
from brach_drake.hybrid.flight import hand_right, model_vector, rk4_step
from brach_drake.hybrid.ricochetal import RicochetalOptions, ricochetal_problem
from brach_drake.multiphase import MultiPhaseOptions
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse.gripper import GRIPPER_STATE

LADDER = Ladder((0.3, 0.3, 0.3))  # four bars, two continuous swings from bar 1
OPEN_LOOP = HybridMpcOptions(replan=False, adaptive_catch=False, fallback=False)
PUSH = (Push(0.3, 0.1, (-8.0, 0.0, 0.0)),)  # on the swing hand, mid-way through the first swing, backwards


@pytest.fixture(scope="module")
def planned():
    problem = continuous_problem(PAPER_ROBOT, LADDER, ContinuousOptions(swing_steps=40))
    plan = problem.solve()
    assert plan.success
    return problem, plan


@pytest.fixture(scope="module")
def leap():
    """The 0.5 m leap from the 0.4 m start under the speed line and the bar clearance (the campaign's)."""
    options = RicochetalOptions(swing_steps=60, flight_steps=20)
    problem = ricochetal_problem(PAPER_ROBOT, 0.5, options)
    plan = problem.solve(None, MultiPhaseOptions(max_iterations=options.max_iterations))
    assert plan.success
    return problem, plan, Ladder((options.previous_spacing_m, 0.5))


@pytest.fixture(scope="module")
def pushed(planned):
    problem, plan = planned
    return (simulate_closed_loop(problem, plan, LADDER, 1, OPEN_LOOP, pushes=PUSH),
            simulate_closed_loop(problem, plan, LADDER, 1, pushes=PUSH))


def _run_to_catch(mpc: HybridMpc, plan, t0: float, velocity_scale: float):
    """Tick the controller's logic at 1 kHz along the robot's path (the nominal model under the controller's
    own torques, RK4 at 1 ms with the torque held) from the plan's state at t0 with its velocities scaled:
    (the close command's time or None, the times and the hand's distances to the bar)."""
    prm = model_vector(PAPER_ROBOT)
    p0 = plan.phases[0]
    bar = np.asarray(p0.spec.catch_bar)
    x = np.array([np.interp(t0, p0.t, p0.x[:, i]) for i in range(10)])
    x[5:] *= velocity_scale
    origin = LADDER.bar_positions[1]
    m, t, t_close = mpc.initial_mode, t0, None
    ts, ds = [], []
    gripper = np.zeros(GRIPPER_STATE.size)  # both grippers OPEN: no catch is reported
    while t < p0.t[-1] + 0.15:
        x_ladder = x.copy()
        x_ladder[:2] += origin
        m = mpc.step(m, t, x_ladder, gripper)
        assert m.stage == "run"
        if m.closing and t_close is None:
            t_close = t
        u = mpc.torque(m, t, x_ladder)  # the left hand holds: physical torques are the swing's
        ts.append(t)
        ds.append(float(np.hypot(*(hand_right(prm, x[:5]) - bar))))
        x = rk4_step(prm, x, u, u, 1e-3, True)
        t = round(t + 1e-3, 9)
    return t_close, np.array(ts), np.array(ds)


def test_adaptive_close_moves_with_the_approach(planned):
    problem, plan = planned
    closing = HybridMpcOptions().catch.closing_time_s
    t_catch = float(plan.phases[0].t[-1])
    t0 = round(t_catch - 0.2, 3)
    closes = {}
    for scale in (1.0, 1.1):  # as planned, and 10 % faster 0.2 s before the catch
        mpc = HybridMpc(problem, plan, LADDER, LADDER.bar_positions[1],
                        HybridMpcOptions(replan=False, fallback=False))
        t_close, ts, ds = _run_to_catch(mpc, plan, t0, scale)
        k = int(np.argmin(ds))
        assert 0 < k < len(ts) - 1 and ds[k] < PAPER_ROBOT.capture_radius_m
        # the jaws finish closing at the path's nearest approach (to the 1 ms sample and the 2 ms prediction)
        assert t_close is not None and abs(t_close + closing - ts[k]) <= 2e-3
        closes[scale] = t_close
    # the faster hand arrives earlier and the close comes earlier with it
    assert closes[1.0] - closes[1.1] > 0.01
    # the open-loop schedule closes at the planned time, whatever the approach
    mpc = HybridMpc(problem, plan, LADDER, LADDER.bar_positions[1], OPEN_LOOP)
    t_close, _, _ = _run_to_catch(mpc, plan, t0, 1.1)
    assert t_close == pytest.approx(t_catch - closing, abs=1e-3)


def test_pushed_traverse_missed_in_open_loop_is_completed_in_closed_loop(pushed):
    open_loop, closed = pushed
    assert [c.bar for c in open_loop.catches] == [2] and not open_loop.catches[0].caught
    assert open_loop.stage == "failed" and not open_loop.completed
    assert closed.completed and closed.stage == "done"
    assert [c.bar for c in closed.catches if c.caught] == [2, 3]
    for c in closed.catches:
        if c.caught:
            assert c.gap_m <= PAPER_ROBOT.capture_radius_m
    assert closed.replans > 0 and closed.solve_times_s


def test_missed_catch_falls_back_to_stop_and_go_and_completes(pushed):
    _, closed = pushed
    first = closed.catches[0]
    assert first.bar == 2 and not first.caught
    assert closed.fallbacks == 1 and not closed.completed_without_fallback
    # the stop-and-go catch of bar 2, then the go: the next swing starts only after the stop on two bars
    assert [(c.bar, c.caught) for c in closed.catches] == [(2, False), (2, True), (3, True)]
    t_stop, t_next = closed.catches[1].time_s, closed.catches[2].time_s
    assert t_next > t_stop + HybridMpcOptions().settle_s
    assert closed.stage == "done" and closed.completed


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="rate_hz"):
        HybridMpcOptions(rate_hz=0.0)
    with pytest.raises(ValueError, match="latency_s"):
        HybridMpcOptions(rate_hz=20.0, latency_s=0.05)
    with pytest.raises(ValueError, match="max_iterations"):
        HybridMpcOptions(max_iterations=0)
    with pytest.raises(ValueError, match="horizon_catches"):
        HybridMpcOptions(horizon_catches=0)
    with pytest.raises(ValueError, match="fallback_swing_bounds_s"):
        HybridMpcOptions(fallback_swing_bounds_s=(1.0, 0.5))


def _arm_gap(params, x_ladder, bar) -> float:
    """Surface gap (m) of the right arm and a bar, by sampling the arm's axis (an independent check of the
    closed-form capsule distance): the shoulder at the left hand + L (sin q1, -cos q1), the right hand back
    up the arm along phi3 = q1 + q2 + q3."""
    from brach_drake.sdf import ARM_WIDTH_M

    x, z, q1, q2, q3 = x_ladder[:5]
    L = params.arm_length_m
    shoulder = np.array([x + L * np.sin(q1), z - L * np.cos(q1)])
    p3 = q1 + q2 + q3
    hand = shoulder + L * np.array([-np.sin(p3), np.cos(p3)])
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    d = np.min(np.hypot(*(shoulder + s * (hand - shoulder) - bar).T))
    return float(d - ARM_WIDTH_M / 2 - params.bar_radius_m)


def test_a_link_through_a_bar_fails_the_run(planned):
    """A bar put where the planned swing arm passes mid-way through the first swing: the run stops at the
    first sample the arm touches it, reported as a contact and failed, before the catch."""
    problem, plan = planned
    p0 = plan.phases[0]
    x_mid = p0.x[len(p0.t) // 2]
    origin = LADDER.bar_positions[1]
    p3 = x_mid[2] + x_mid[3] + x_mid[4]
    L = PAPER_ROBOT.arm_length_m
    shoulder = x_mid[:2] + origin + L * np.array([np.sin(x_mid[2]), -np.cos(x_mid[2])])
    obstacle = shoulder + 0.5 * L * np.array([-np.sin(p3), np.cos(p3)])  # the arm's middle
    bars = np.vstack([LADDER.bar_positions, obstacle])
    bars = bars[np.argsort(bars[:, 0])]
    k = int(np.flatnonzero(np.all(bars == obstacle, axis=1))[0])
    assert k not in (0, len(bars) - 1)  # between the bars, so the ladder can hold it
    blocked = Ladder(tuple(np.diff(bars[:, 0])), tuple(np.diff(bars[:, 1])))
    start = int(np.flatnonzero(np.all(np.isclose(bars, origin), axis=1))[0])
    r = simulate_closed_loop(problem, plan, blocked, start, OPEN_LOOP)
    assert r.contact is not None and r.contact.bar == k and r.contact.link == "right_arm"
    assert not r.completed and r.t[-1] == pytest.approx(r.contact.time_s)
    assert r.contact.time_s < p0.t[-1] and not any(c.caught for c in r.catches)
    # the gap by the sampled arm: touching at the contact, clear a sample before
    assert r.contact.gap_m <= 0
    assert _arm_gap(PAPER_ROBOT, r.x[-1], obstacle) == pytest.approx(r.contact.gap_m, abs=1e-5)
    assert _arm_gap(PAPER_ROBOT, r.x[-2], obstacle) > 0
    assert r.min_bar_clearance_m == pytest.approx(r.contact.gap_m)
    # the guard: the same plan on the ladder without it is caught with every link clear of every bar
    clean = simulate_closed_loop(problem, plan, LADDER, 1, OPEN_LOOP)
    assert clean.completed and clean.contact is None and clean.min_bar_clearance_m > 0.1


def _leap_from(leap, adaptive: bool, velocity_scale: float, lead_s: float = 0.06):
    """Tick the controller's logic at 1 kHz along the robot's path (the nominal model under the controller's
    torques, RK4 at 1 ms, pinned until it lets go) from the plan's state ``lead_s`` before the planned
    release with its velocities scaled: (the release time, the hand's nearest approach to the bar in the
    flight (m))."""
    problem, plan, ladder = leap
    prm = model_vector(PAPER_ROBOT)
    options = HybridMpcOptions(replan=False, fallback=False, adaptive_catch=False, adaptive_release=adaptive)
    mpc = HybridMpc(problem, plan, ladder, ladder.bar_positions[1], options)
    p0, bar = plan.phases[0], np.asarray(plan.phases[1].spec.catch_bar)
    t = round(float(p0.t[-1]) - lead_s, 3)
    x = np.array([np.interp(t, p0.t, p0.x[:, i]) for i in range(10)])
    x[5:] *= velocity_scale
    m, gripper, nearest = mpc.initial_mode, np.zeros(GRIPPER_STATE.size), np.inf
    while t < plan.phases[1].t[-1] + 0.1:
        x_ladder = x.copy()
        x_ladder[:2] += ladder.bar_positions[1]
        m = mpc.step(m, t, x_ladder, gripper)
        u = mpc.torque(m, t, x_ladder)  # the left hand holds or let go: physical torques are the plan's
        x = rk4_step(prm, x, u, u, 1e-3, m.released_s is None)
        t = round(t + 1e-3, 9)
        if m.released_s is not None:
            nearest = min(nearest, float(np.hypot(*(hand_right(prm, x[:5]) - bar))))
    return m.released_s, nearest


def test_adaptive_release_moves_with_the_swing(leap):
    _, plan, _ = leap
    t_release = float(plan.phases[0].t[-1])
    # on the plan, it lets go at the planned time (to the 1 ms tick and the 2 ms prediction)
    released, _ = _leap_from(leap, True, 1.0)
    assert released == pytest.approx(t_release, abs=3e-3)
    for scale, sign in ((0.97, 1.0), (1.03, -1.0)):  # 3 % slower, 3 % faster 0.06 s before the release
        adaptive, near = _leap_from(leap, True, scale)
        planned, near_planned = _leap_from(leap, False, scale)
        assert planned == pytest.approx(t_release, abs=1e-3)
        # a slower swing lets go later, a faster one earlier, and its flight passes nearer the bar
        assert sign * (adaptive - t_release) > 0.01
        assert near < near_planned


def test_replans_keep_the_phase_bounds_from_its_start(planned):
    """Re-plans in a row: each bounds the rest of the phase by its bounds from the phase's start less the
    whole elapsed time (a re-plan's phase keeps the phase's own bounds, so the next one does not subtract
    the elapsed time twice and squeeze the phase short)."""
    problem, plan = planned
    p0 = plan.phases[0]
    bounds = p0.spec.duration_bounds_s
    latest = plan
    for t in (0.1, 0.2, 0.3):
        x = np.array([np.interp(t, p0.t, p0.x[:, i]) for i in range(10)])
        latest, _ = replan_remaining(problem, latest, t, x, t, 5, at_bars=(1, 0))
        assert latest.phases[0].spec.duration_bounds_s == bounds
        # on the plan's own path, the re-planned catch stays at the planned time
        assert latest.phases[0].t[-1] == pytest.approx(p0.t[-1], abs=0.01)
        assert latest.catch_errors_m[0] < 1e-3


def test_replan_exemptions_follow_the_bars_the_hands_left(planned):
    """Mid-swing the hands are off their bars: found from the state alone, the swing arm would have to clear
    the bar it just let go of (and the re-plan start inside the clearance); with ``at_bars`` the re-plan keeps
    the plan's exemptions, and a wrong index is refused by name."""
    from brach_drake.hybrid.clearance import BASE_ARM, SWING_ARM, phase_pairs

    problem, plan = planned
    p0 = plan.phases[0]
    x = p0.x[len(p0.t) // 8]  # early in the first swing: the swing hand near bar 0
    events, catches = [p.spec.event for p in plan.phases], [p.spec.catch_bar for p in plan.phases]
    planned_pairs = problem.phase_bars[0].exempt
    assert (BASE_ARM, 1) in planned_pairs and (SWING_ARM, 0) in planned_pairs
    found = phase_pairs(PAPER_ROBOT, problem.bars, x, events, catches)[0]
    assert (SWING_ARM, 0) not in found.exempt
    kept = phase_pairs(PAPER_ROBOT, problem.bars, x, events, catches, at_bars=(1, 0, True))[0]
    assert set(kept.exempt) == set(planned_pairs)
    assert np.array_equal(kept.pairs, problem.phase_bars[0].pairs)
    with pytest.raises(ValueError, match="swing bar = 7"):
        phase_pairs(PAPER_ROBOT, problem.bars, x, events, catches, at_bars=(1, 7, True))
