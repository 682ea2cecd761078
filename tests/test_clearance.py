"""Link-bar collision geometry (brach_drake.hybrid.clearance): the closed-form gaps against a brute-force
distance over points sampled along links derived here, their gradients against central differences, and
which pairs are exempt in the leap's and the continuous plan's phases."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.hybrid.clearance import (
    BASE_ARM,
    BODY,
    SWING_ARM,
    checked_pairs,
    geometry_vector,
    pair_gaps,
    phase_pairs,
    physical_pairs,
)
from brach_drake.params import PAPER_ROBOT
from brach_drake.sdf import ARM_WIDTH_M, BODY_WIDTH_M

GEO = geometry_vector(PAPER_ROBOT)


def _brute_gaps(q, bars):
    """Surface gaps (3 links x bars) from 20001 points along each link: the left arm from the hand along
    phi1 = q1, the body from the shoulder along phi2 = q1 + q2 (length L_b), the right arm from the shoulder
    back along phi3 = q1 + q2 + q3, u(phi) = (sin phi, -cos phi); radii half the SDF's link widths."""
    L, Lb, r_bar = PAPER_ROBOT.arm_length_m, PAPER_ROBOT.body_length_m, PAPER_ROBOT.bar_radius_m
    phi = np.cumsum(q[2:5])
    u = np.array([[np.sin(a), -np.cos(a)] for a in phi])
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    hand = q[:2]
    shoulder = hand + L * u[0]
    links = [hand + s * L * u[0], shoulder + s * Lb * u[1], shoulder - s * L * u[2]]
    radii = [ARM_WIDTH_M / 2, BODY_WIDTH_M / 2, ARM_WIDTH_M / 2]
    return np.array([[np.min(np.hypot(*(pts - b).T)) - r - r_bar for b in bars]
                     for pts, r in zip(links, radii, strict=True)])


def test_gaps_match_a_brute_force_distance_and_their_gradients_central_differences():
    rng = np.random.default_rng(3)
    bars = np.array([[-0.4, 0.0], [0.0, 0.0], [0.35, -0.05], [0.1, -0.35]])
    pairs = checked_pairs(len(bars), [])
    for _ in range(20):
        q = np.r_[rng.normal(scale=0.05, size=2), rng.uniform(-np.pi, np.pi, size=3)]
        gap, grad = pair_gaps(GEO, q, bars, pairs)
        brute = _brute_gaps(q, bars)
        assert np.allclose(gap, brute[pairs[:, 0], pairs[:, 1]], atol=1e-6)
        eps = 1e-7
        for c in range(5):
            d = np.zeros(5)
            d[c] = eps
            fd = (pair_gaps(GEO, q + d, bars, pairs)[0] - pair_gaps(GEO, q - d, bars, pairs)[0]) / (2 * eps)
            assert np.allclose(grad[:, c], fd, atol=1e-6)
    # a bar on a link's centre line: the gap is minus both radii; the comparison can fail
    q = np.zeros(5)  # the left arm hangs from (0, 0) to (0, -L)
    gap, _ = pair_gaps(GEO, q, np.array([[0.0, -0.1]]), np.array([[BASE_ARM, 0]]))
    assert gap[0] == pytest.approx(-ARM_WIDTH_M / 2 - PAPER_ROBOT.bar_radius_m)
    assert not np.allclose(gap, _brute_gaps(q, np.array([[0.05, -0.1]]))[0, 0], atol=1e-3)


def test_swept_gaps_are_the_gap_less_half_a_step_of_the_closest_points_travel():
    """gap - (h/2) |v_c|: against the brute-force gap and the closest point's velocity by differentiating its
    position along the motion (central differences in time, t* held), and the gradient against central
    differences in the whole state."""
    from brach_drake.hybrid.clearance import link_segments, segment_point_distance, swept_gaps

    rng = np.random.default_rng(5)
    bars = np.array([[-0.4, 0.0], [0.3, -0.2]])
    pairs = checked_pairs(len(bars), [])
    xs = np.column_stack([rng.normal(scale=0.05, size=(6, 2)), rng.uniform(-np.pi, np.pi, size=(6, 3)),
                          rng.normal(scale=2.0, size=(6, 5))])
    h = 0.01
    value, grad = swept_gaps(GEO, xs, h, bars, pairs)
    for i, x in enumerate(xs):
        brute = _brute_gaps(x[:5], bars)[pairs[:, 0], pairs[:, 1]]
        for k, (link, bar) in enumerate(pairs):
            seg, _ = link_segments(GEO, x[:5])
            _, t, _ = segment_point_distance(seg[link, 0], seg[link, 1], bars[bar])

            def point(dt, link=link, t=t, x=x):
                s = link_segments(GEO, x[:5] + dt * x[5:])[0][link]
                return s[0] + t * (s[1] - s[0])

            speed = np.linalg.norm((point(1e-6) - point(-1e-6)) / 2e-6)
            assert value[i, k] == pytest.approx(brute[k] - h / 2 * speed, abs=1e-6)
        for c in range(10):
            d = np.zeros(10)
            d[c] = 1e-7
            fd = (swept_gaps(GEO, (x + d)[None], h, bars, pairs)[0][0]
                  - swept_gaps(GEO, (x - d)[None], h, bars, pairs)[0][0]) / 2e-7
            assert np.allclose(grad[i, :, c], fd, atol=1e-5)
    from brach_drake.hybrid.clearance import swept_gap_values

    assert np.array_equal(swept_gap_values(GEO, xs, h, bars, pairs), value)  # the line search's, alone


def test_the_hands_bars_are_exempt_and_the_body_never():
    """A leap from q0 (left hand on bar 1, right hand on bar 0): the swing exempts the left arm on bar 1 and
    the right arm on bar 0; the flight exempts the released left arm on bar 1 and the catching right arm on
    bar 2. A continuous plan's second swing (after the catch at bar 2, labels swapped) exempts its base arm
    on bar 2, its swing arm on bar 1 (just let go) and on bar 3 (to catch)."""
    from brach_drake.hybrid.ricochetal import RicochetalOptions, ricochetal_problem

    leap = ricochetal_problem(PAPER_ROBOT, 0.7, RicochetalOptions(swing_steps=10, flight_steps=5))
    swing, fly = phase_pairs(PAPER_ROBOT, leap.bars, leap.x0, ["release", None], [None, (0.7, 0.0)])
    assert set(swing.exempt) == {(BASE_ARM, 1), (SWING_ARM, 0)}
    assert set(fly.exempt) == {(BASE_ARM, 1), (SWING_ARM, 2)}
    # bar 2, 0.7 m from the held bar 1, is beyond the links' reach while the swing holds bar 1: not checked
    assert {tuple(p) for p in swing.pairs} == {(BASE_ARM, 0), (BODY, 0), (BODY, 1), (SWING_ARM, 1)}
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, size=(2000, 3)):  # any pose about bar 1: bar 2 stays out of reach
        assert _brute_gaps(np.concatenate([leap.bars[1], q]), leap.bars)[:, 2].min() > 0.0
    bars = np.array([[-0.3, 0.0], [0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])
    from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem
    from brach_drake.params import Ladder

    cont = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3, 0.3)), ContinuousOptions(swing_steps=10))
    assert np.allclose(cont.bars, bars)
    first, second = phase_pairs(PAPER_ROBOT, bars, cont.x0, ["catch", None], [(0.3, 0.0), (0.6, 0.0)])
    assert set(first.exempt) == {(BASE_ARM, 1), (SWING_ARM, 0), (SWING_ARM, 2)}
    assert set(second.exempt) == {(BASE_ARM, 2), (SWING_ARM, 1), (SWING_ARM, 3)}
    # in the physical labelling the right hand is the base of the second swing: the arms swap
    phys = {tuple(p) for p in physical_pairs(second.pairs, 1)}
    assert (2, 2) not in phys and (0, 1) not in phys and (0, 3) not in phys and (2, 1) in phys
    with pytest.raises(ValueError, match="catch bar"):
        phase_pairs(PAPER_ROBOT, bars, cont.x0, [None], [(0.45, 0.0)])


OBSTACLE = (0.12, -0.60)
"""A bar on the path of the free swing's hand at its lowest ((0.116, -0.598) m from bar 1, half-way)."""


@pytest.fixture(scope="module")
def obstacle_course():
    """One swing of the ladder (0.3, 0.3) (bar 1 held, bar 0 to bar 2) planned without bar clearance, and the
    same problem with a further bar placed on that plan's path (ladder (0.3, 0.12, 0.18), heights (0, -0.6,
    0.6): the bar to catch is now bar 3)."""
    import dataclasses

    from brach_drake.hybrid.continuous import ContinuousOptions, continuous_problem
    from brach_drake.params import Ladder

    free_problem = continuous_problem(PAPER_ROBOT, Ladder((0.3, 0.3)),
                                      ContinuousOptions(swing_steps=30, bar_clearance_m=None))
    free = free_problem.solve()
    ladder = Ladder((0.3, OBSTACLE[0], 0.3 - OBSTACLE[0]), (0.0, OBSTACLE[1], -OBSTACLE[1]))
    problem = dataclasses.replace(free_problem, bars=ladder.bar_positions - ladder.bar_positions[1])
    return free, problem, ladder


def test_a_plan_through_a_bar_violates_the_clearance_constraint_and_is_refused(obstacle_course):
    """The free plan's swing hand passes through the further bar: between the knots (the dense check) and in
    the planner's swept path inequality at the knots before and after. The planner with that bar never
    returns a plan marked successful that comes closer than the clearance (here, with 60 iterations, it does
    not clear the bar at the hand's fastest point and refuses its result)."""
    from brach_drake.multiphase import MultiPhaseOptions

    free, problem, _ = obstacle_course
    assert free.success and np.isinf(free.min_bar_clearance_m)  # a plan that knows no bars
    assert problem.min_bar_clearance(free.phases) < 0.0  # through the bar
    phase = problem.models()[0]
    g, gx, gu = phase.path_inequality(free.phases[0].x, free.phases[0].u[:-1])
    speed_faces = 8
    assert g.shape[1] == speed_faces + len(problem.phase_bars[0].pairs)
    assert np.max(g[:, speed_faces:]) > problem.bar_clearance_m  # violated at the knots by more than the gap
    fresh = problem.models()[0]  # no cached swept gaps: the values alone, computed without the gradients
    assert np.array_equal(fresh.path_inequality_value(free.phases[0].x, free.phases[0].u[:-1]), g)
    plan = problem.solve(options=MultiPhaseOptions(max_iterations=60))
    assert plan.min_bar_clearance_m == pytest.approx(problem.min_bar_clearance(plan.phases))
    clear = plan.min_bar_clearance_m >= problem.bar_clearance_m - 1e-4
    assert not plan.success or (clear and plan.catch_errors_m[0] < 1e-4)
    assert not clear and not plan.success


def test_a_simulated_contact_fails_the_swing(obstacle_course):
    from brach_drake.hybrid.simulate import simulate_hybrid
    from brach_drake.params import Ladder

    free, _, ladder = obstacle_course
    # the free plan drives the swing hand into the bar: a contact, and the catch counts as failed
    hit = simulate_hybrid(free, ladder, 1, time_step_s=1e-3, hang_s=0.05)
    assert hit.contact is not None and hit.contact.bar == 2 and hit.contact.link == "right_arm"
    assert hit.contact.gap_m <= 0.0 and hit.min_bar_clearance_m <= 0.0
    assert not hit.caught_all and not hit.catches[0].caught
    assert hit.t[-1] == pytest.approx(hit.contact.time_s)  # the run stops at the contact
    # the same plan on the ladder without that bar: no contact, caught
    plain = simulate_hybrid(free, Ladder((0.3, 0.3)), 1, time_step_s=1e-3, hang_s=0.05)
    assert plain.contact is None and plain.caught_all and plain.min_bar_clearance_m > 0.0
