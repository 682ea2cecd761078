"""Bar geometry (q0, qT), the q3 branch, hand forward kinematics and the swap of hand roles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brach_drake.kinematics import (
    hand_jacobian,
    hand_position,
    shoulder_position,
    swap_roles,
    swing_configurations,
    unit,
    wrap_to_branch,
)
from brach_drake.params import DISTURBANCE_ROBOT, PAPER_ROBOT

P = PAPER_ROBOT
L = P.arm_length_m
# Spacings and rises within reach: gripper width <= |P| < 2 L = 0.6196 m.
GRID = [
    (s, h)
    for s in (0.08, 0.15, 0.25, 0.3, 0.4, 0.5, 0.6)
    for h in (-0.15, -0.05, 0.0, 0.05, 0.15)
    if math.hypot(s, h) < 2 * L - 1e-3
]


def test_unit_vector_convention():
    np.testing.assert_allclose(unit(0.0), [0.0, -1.0], atol=1e-15)  # straight down
    np.testing.assert_allclose(unit(np.pi / 2), [1.0, 0.0], atol=1e-15)  # positive turns towards +x (CCW)
    np.testing.assert_allclose(shoulder_position(P, [0.0, 1.0, 2.0]), [0.0, -L], atol=1e-15)
    # Home configuration q = 0: both hands together at the holding bar.
    np.testing.assert_allclose(hand_position(P, np.zeros(3)), [0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize(("spacing", "height"), GRID)
def test_q0_and_qt_put_the_hands_on_their_bars(spacing, height, paper_model):
    q0, qT = swing_configurations(P, spacing, height)
    next_bar, previous_bar = np.array([spacing, height]), np.array([-spacing, -height])
    for fk in (lambda q: hand_position(P, q), paper_model.hand_position):
        np.testing.assert_allclose(fk(qT), next_bar, atol=1e-12)
        np.testing.assert_allclose(fk(q0), previous_bar, atol=1e-12)  # trailing hand on the previous bar
    # Offset angle zero at both ends (paper, Sec. III: the body extends to lower the COM).
    assert q0[1] == 0.0 and qT[1] == 0.0
    # The shoulder hangs below the chord to each bar (the arms form an isosceles triangle under the bar).
    for bar, q in ((next_bar, qT), (previous_bar, q0)):
        shoulder = shoulder_position(P, q)
        cross = bar[0] * shoulder[1] - bar[1] * shoulder[0]  # shoulder right of the bar direction => below
        assert cross * np.sign(bar[0]) < 0.0
        np.testing.assert_allclose(np.linalg.norm(shoulder - bar), L, rtol=1e-12)


def _isosceles_apex(bar: np.ndarray) -> np.ndarray:
    """The shoulder by construction: the apex, below the chord, of the triangle with two sides L over the
    chord from the holding bar (origin) to ``bar``: the chord's midpoint + sqrt(L^2 - |P|^2 / 4) n."""
    d = np.linalg.norm(bar)
    below = np.sign(bar[0]) * np.array([bar[1], -bar[0]]) / d  # the chord's normal on the side away from +z
    return bar / 2 + below * math.sqrt(L**2 - d**2 / 4)


@pytest.mark.parametrize(("spacing", "height"), GRID)
def test_q1_puts_the_shoulder_at_the_isosceles_apex(spacing, height):
    # A construction of the triangle bar - shoulder - bar, not the paper's q1 = asin(|P| / 2L) + atan(pz / px)
    q0, qT = swing_configurations(P, spacing, height)
    np.testing.assert_allclose(shoulder_position(P, qT), _isosceles_apex(np.array([spacing, height])),
                               atol=1e-12)
    np.testing.assert_allclose(shoulder_position(P, q0), _isosceles_apex(np.array([-spacing, -height])),
                               atol=1e-12)


@pytest.mark.parametrize("previous_bar", [(-0.25, 0.1), (-0.3, -0.05), (-0.4, 0.0), (-0.1, 0.3)])
def test_q0_for_an_uneven_previous_bar_puts_the_shoulder_at_its_apex(previous_bar, paper_model):
    q0, _ = swing_configurations(P, 0.3, previous_bar=previous_bar)
    np.testing.assert_allclose(shoulder_position(P, q0), _isosceles_apex(np.array(previous_bar)), atol=1e-12)
    np.testing.assert_allclose(paper_model.hand_position(q0), previous_bar, atol=1e-12)  # Drake's FK
    assert q0[1] == 0.0


def test_uneven_previous_bar(paper_model):
    q0, qT = swing_configurations(P, 0.35, 0.02, previous_bar=(-0.25, 0.1))
    np.testing.assert_allclose(paper_model.hand_position(q0), [-0.25, 0.1], atol=1e-12)
    np.testing.assert_allclose(paper_model.hand_position(qT), [0.35, 0.02], atol=1e-12)
    np.testing.assert_allclose(hand_position(P, q0), [-0.25, 0.1], atol=1e-12)


@pytest.mark.parametrize(("spacing", "height"), GRID)
def test_swing_arm_passes_below_the_body(spacing, height):
    """q3 runs on the branch through -pi (swing arm along the body, below it) and never through 0 or -2 pi
    (swing arm folded onto the holding arm, hand at the holding bar)."""
    q0, qT = swing_configurations(P, spacing, height)
    assert -2 * np.pi < q0[2] < -np.pi < qT[2] < 0.0
    # Along the straight joint-space path, the hand stays away from the holding bar and dips below both
    # bars; the other branch (qT[2] + 2 pi) would sweep the arm up through the holding bar.
    s = np.linspace(0.0, 1.0, 201)
    path = q0 + s[:, None] * (qT - q0)
    hands = np.array([hand_position(P, q) for q in path])
    reach = np.hypot(spacing, height)
    # |hand| = 2 L |sin(q3 / 2)| when q2 = 0: never closer to the holding bar than the bars themselves.
    assert np.linalg.norm(hands, axis=1).min() >= reach - 1e-12
    assert hands[:, 1].min() < min(height, -height) - 0.5 * L
    other = np.array([hand_position(P, q) for q in q0 + s[:, None] * (qT + [0, 0, 2 * np.pi] - q0)])
    assert np.linalg.norm(other, axis=1).min() < 0.5 * reach
    # Where q3 = -pi and q2 = 0 the swing arm points along the body, away from the shoulder.
    q_mid = np.array([0.1, 0.0, -np.pi])
    np.testing.assert_allclose(
        hand_position(P, q_mid) - shoulder_position(P, q_mid), L * unit(0.1), atol=1e-15
    )


@pytest.mark.parametrize(
    ("spacing", "height"),
    [
        (2 * L, 0.0),
        (2 * L + 0.01, 0.0),
        (1.0, 0.0),
        (0.4, 0.5),
        (0.05, 0.0),
        (0.01, 0.02),
        (0.0, 0.0),
        (-0.3, 0.0),
        (math.nan, 0.0),
        (math.inf, 0.0),
        (0.3, math.nan),
    ],
)
def test_bars_out_of_reach_say_the_reachable_range(spacing, height):
    with pytest.raises(ValueError) as err:
        swing_configurations(P, spacing, height)
    msg = str(err.value)
    assert "Reachable distances are 0.06 m (gripper width) <= |P| < 0.6196 m (2 x arm length)" in msg


def test_previous_bar_is_checked_too():
    with pytest.raises(ValueError, match="previous bar .* out of reach. Reachable distances are 0.06 m"):
        swing_configurations(P, 0.3, previous_bar=(-0.7, 0.0))
    with pytest.raises(ValueError, match="x < 0"):
        swing_configurations(P, 0.3, previous_bar=(0.1, 0.0))
    with pytest.raises(ValueError, match="Reachable distances are 0.12 m .* < 2 m"):
        swing_configurations(DISTURBANCE_ROBOT, 2.0)


def test_reach_limits_are_inclusive_below_and_exclusive_above():
    swing_configurations(P, P.gripper_width_m)  # exactly the gripper width is holdable
    swing_configurations(P, 2 * L - 1e-9)
    with pytest.raises(ValueError):
        swing_configurations(P, 2 * L)


def test_swap_roles_is_an_involution(rng):
    x = rng.uniform(-7.0, 7.0, size=(50, 6))
    np.testing.assert_allclose(swap_roles(swap_roles(x)), x, atol=1e-14)
    q = rng.uniform(-7.0, 7.0, size=3)
    np.testing.assert_allclose(swap_roles(swap_roles(q)), q, atol=1e-14)
    # Batch and single states agree.
    np.testing.assert_allclose(swap_roles(x)[7], swap_roles(x[7]))
    with pytest.raises(ValueError, match=r"expected q \(3,\) or x = \[q, v\] \(6,\)"):
        swap_roles(np.zeros(4))


def test_swap_roles_exchanges_the_hands(rng, paper_model):
    for _ in range(20):
        q = rng.uniform(-7.0, 7.0, size=3)
        p_swing = hand_position(P, q)  # old swing hand = new holding bar
        q_new = swap_roles(q)
        # FK after swap: the new swing hand is at the old holding bar (the origin) relative to the new one.
        np.testing.assert_allclose(hand_position(P, q_new), -p_swing, atol=1e-12)
        np.testing.assert_allclose(paper_model.hand_position(q_new), -p_swing, atol=1e-12)
        # The shoulder and the body are the same physical points and directions.
        np.testing.assert_allclose(shoulder_position(P, q_new), shoulder_position(P, q) - p_swing, atol=1e-12)
        assert q_new[0] + q_new[1] == pytest.approx(q[0] + q[1])


def test_swap_roles_maps_velocities(rng, paper_model):
    for _ in range(10):
        q, v = rng.uniform(-7.0, 7.0, size=3), rng.uniform(-3.0, 3.0, size=3)
        x_new = swap_roles(np.r_[q, v])
        # The hands' relative velocity reverses.
        np.testing.assert_allclose(
            paper_model.hand_jacobian(x_new[:3]) @ x_new[3:], -paper_model.hand_jacobian(q) @ v, atol=1e-12
        )
        # If the swing hand is at rest (a catch), it is the same motion: same kinetic energy, and the
        # potential drops by m g z of the new holding bar.
        J = paper_model.hand_jacobian(q)
        v_rest = np.linalg.svd(J)[2][-1] * 2.0  # null space of J: swing hand at rest
        x, x_new = np.r_[q, v_rest], swap_roles(np.r_[q, v_rest])
        z_bar = hand_position(P, q)[1]
        assert paper_model.energy(x_new) == pytest.approx(
            paper_model.energy(x) - P.total_mass_kg * 9.81 * z_bar, abs=1e-10
        )


def test_swap_at_the_catch_gives_the_next_swings_hands():
    # After catching bar 3 at qT, the roles swap; the new holding arm and the new swing hand are those of the
    # next swing's q0 (the body offset q2 may differ: it is free while both hands hold).
    q0, qT = swing_configurations(P, 0.4)
    q_next = swap_roles(qT)
    assert q_next[0] == pytest.approx(q0[0])
    assert wrap_to_branch(q_next[0] + q_next[1] + q_next[2], q0.sum()) == pytest.approx(q0.sum())
    np.testing.assert_allclose(hand_position(P, q_next), [-0.4, 0.0], atol=1e-12)


def test_wrap_to_branch():
    ref = np.array([0.0, 1.0, -4.0])
    q = ref + np.array([2 * np.pi, -4 * np.pi, 0.3 + 2 * np.pi])
    np.testing.assert_allclose(wrap_to_branch(q, ref), ref + [0.0, 0.0, 0.3], atol=1e-12)
    assert np.all(np.abs(wrap_to_branch(q + 3.0, ref) - ref) <= np.pi)


@pytest.mark.parametrize("seed", range(4))
def test_hand_jacobian_is_the_derivative_of_the_hand_position(seed, paper_model):
    """The closed-form J equals central differences of hand_position and Drake's Jacobian (SwingModel)."""
    q = np.random.default_rng(seed).uniform(-3.0, 3.0, 3)
    J = hand_jacobian(P, q)
    h = 1e-6
    fd = np.column_stack(
        [(hand_position(P, q + h * e) - hand_position(P, q - h * e)) / (2 * h) for e in np.eye(3)]
    )
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(J, paper_model.hand_jacobian(q), rtol=0, atol=1e-12)
