"""The ladder plant, the role maps and whole traverses (plans, grippers, supervisor, tracking controller)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from brach_drake.kinematics import swap_roles, swing_configurations
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.planning import plan_swing
from brach_drake.traverse import (
    LADDER_STATE,
    Phase,
    SequencerParams,
    TraverseOptions,
    build_ladder_diagram,
    hand_positions,
    hand_velocities,
    hold_torque,
    ladder_to_swing,
    plan_ladder,
    simulate_traverse,
    swing_geometry,
    swing_to_ladder,
    swing_torque_to_actuation,
)

P = PAPER_ROBOT
rng = np.random.default_rng(5)


@pytest.fixture(scope="module")
def ladder_plant():
    return build_ladder_diagram(P, Ladder((0.3, 0.3)))


def test_hand_kinematics_match_the_plant(ladder_plant):
    """Closed-form hand positions/velocities of a ladder state equal the plant's frames (either role)."""
    diagram, lp = ladder_plant
    context = lp.plant.CreateDefaultContext()  # the plant's own context: left-rooted labels
    for hand in (0, 1):
        for _ in range(5):
            x_sw = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)]
            x = swing_to_ladder(P, x_sw, hand, [0.3, 0.1])
            lp.plant.SetPositionsAndVelocities(context, x)
            for h, side in enumerate(("left", "right")):
                frame = lp.plant.GetFrameByName(f"hand_{side}")
                p = frame.CalcPoseInWorld(context).translation()
                v = frame.CalcSpatialVelocityInWorld(context).translational()
                assert np.allclose(hand_positions(P, x)[h], p[[0, 2]], atol=1e-12)
                assert np.allclose(hand_velocities(P, x)[h], v[[0, 2]], atol=1e-12)
                assert abs(p[1]) < 1e-12 and abs(v[1]) < 1e-12
            assert np.allclose(hand_positions(P, x)[hand], [0.3, 0.1], atol=1e-12)
            assert np.allclose(hand_velocities(P, x)[hand], 0.0, atol=1e-12)


def test_role_swap_maps_to_the_mirrored_state_and_back():
    """Reading the same ladder state with the other hand holding is swap_roles, exactly; twice is identity."""
    for _ in range(10):
        x_sw = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)]
        x = swing_to_ladder(P, x_sw, 0, [0.0, 0.0])
        right, p_right = ladder_to_swing(P, x, 1)
        assert np.array_equal(right, swap_roles(x_sw))
        assert np.allclose(swap_roles(swap_roles(x_sw)), x_sw, rtol=0, atol=1e-14)  # to rounding
        back = swing_to_ladder(P, right, 1, p_right)
        # positions and joint rates come back; the map takes the holding hand at rest (here it is not)
        assert np.allclose(back[:5], x[:5], atol=1e-12) and np.allclose(back[7:], x[7:], atol=1e-12)
    # after a catch at even spacing: [-theta, 2 theta, 0] in the new role, the same hands as the plan's q0
    q0, qT = swing_configurations(P, 0.3)
    caught = swap_roles(qT)
    theta = np.arcsin(0.3 / (2 * P.arm_length_m))
    assert np.allclose(caught, [-theta, 2 * theta, 0.0])
    x_caught = swing_to_ladder(P, np.r_[caught, 0, 0, 0], 1, [0.3, 0.0])
    x_plan = swing_to_ladder(P, np.r_[q0, 0, 0, 0], 1, [0.3, 0.0])
    assert np.allclose(hand_positions(P, x_caught), hand_positions(P, x_plan), atol=1e-12)


def test_torque_map_preserves_power():
    """The shoulder torques of either role do the same work as the swing model's [tau2, tau3]."""
    for hand in (0, 1):
        x_sw = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)]
        x = swing_to_ladder(P, x_sw, hand, [0.0, 0.0])
        u = rng.uniform(-1, 1, 2)
        shoulder_rates = LADDER_STATE.read(x, "shoulder_velocities")
        assert swing_torque_to_actuation(u, hand) @ shoulder_rates == pytest.approx(u @ x_sw[4:6], abs=1e-12)
    with pytest.raises(ValueError, match="hand"):
        swing_torque_to_actuation(np.zeros(2), 2)


def test_swing_geometry_and_plan_reuse():
    ladder = Ladder((0.3, 0.3, 0.3, 0.4))
    assert swing_geometry(ladder, 2) == (0.4, 0.0, (-0.3, -0.0))
    calls = []

    def fake(params, spacing, height, prev, **kw):
        calls.append((spacing, height, prev))
        return object()

    plans = plan_ladder(P, ladder, planner=fake)
    assert len(plans) == 3 and plans[0] is plans[1] and plans[2] is not plans[1]
    assert len(calls) == 2
    with pytest.raises(ValueError, match="3 bars"):
        plan_ladder(P, Ladder((0.3,)), planner=fake)


def _plans(ladder, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(P, ladder, **options)


def _assert_no_energy_created(result):
    """At each catch: E(after) - E(before) <= the work of the motors and of the jaws over the window (J).

    The motors' work is sum u_k . (q_{k+1} - q_k): exact for the discrete plant (torque held over a step).
    """
    dq = np.diff(LADDER_STATE.read(result.x, "shoulders"), axis=0)
    work_steps = np.einsum("ij,ij->i", result.u[:-1], dq)
    jaw = result.gripper_field("jaw_work_j").sum(axis=1)
    for s in result.swings:
        if not s.caught:
            continue
        i0 = int(np.searchsorted(result.t, s.t_catch_s - 0.002))
        i1 = int(np.searchsorted(result.t, s.t_catch_s + 0.06))
        work = float(work_steps[i0:i1].sum()) + float(jaw[i1] - jaw[i0])
        assert result.energy[i1] - result.energy[i0] <= work + 1e-3, f"swing {s.index}"


def test_equal_spacing_traverse_catches_every_bar():
    """Five bars 0.3 m apart (the paper's hardware test): three swings, one plan reused, all caught."""
    ladder = Ladder((0.3,) * 4)
    plans = _plans(ladder)
    assert plans[0] is plans[1] is plans[2]
    r = simulate_traverse(P, ladder, plans)
    assert r.all_caught and r.phase_final == Phase.DONE and len(r.swings) == 3
    for s in r.swings:
        assert s.hand_error_m < P.capture_radius_m
        assert 0.5 < s.duration_s < 0.8 and s.energy_j > 0
    # the robot ends hanging from bars 3 and 4
    held = hand_positions(P, r.x[-1])
    assert np.allclose(sorted(held[:, 0]), ladder.bar_positions[3:, 0], atol=1e-3)
    _assert_no_energy_created(r)
    print(f"equal ladder: {r.sim_time_s:.2f} s simulated, {r.wall_per_sim_s:.2f} s wall per simulated s")


def test_mixed_spacing_traverse_catches_every_bar():
    """Bars 0.3, 0.4 and 0.35 m apart: the plans differ per (spacing, previous bar); all caught."""
    ladder = Ladder((0.3, 0.4, 0.35))
    r = simulate_traverse(P, ladder, _plans(ladder))
    assert r.all_caught and [s.spacing_m for s in r.swings] == [0.4, 0.35]
    _assert_no_energy_created(r)


def test_traverse_with_height_changes():
    """Bars 5 cm up then 5 cm down: swing_configurations handles height and the previous bar."""
    ladder = Ladder((0.3, 0.3, 0.3), (0.0, 0.05, -0.05))
    r = simulate_traverse(P, ladder, _plans(ladder))
    assert r.all_caught and [s.height_m for s in r.swings] == [0.05, -0.05]


def test_zero_torque_misses_and_reports():
    """With no torque the swing hand cannot reach the next bar: a reported miss, the robot hangs on."""
    ladder = Ladder((0.3, 0.3))
    r = simulate_traverse(P, ladder, _plans(ladder), TraverseOptions(zero_torque=True))
    assert not r.all_caught and r.phase_final == Phase.FAILED
    assert r.swings[0].hand_error_m > P.capture_radius_m
    # still hanging by the holding hand (left, on bar 1)
    assert np.allclose(hand_positions(P, r.x[-1])[0], ladder.bar_positions[1], atol=1e-4)


def test_plan_for_the_wrong_spacing_misses():
    """A plan for a bar 0.4 m ahead on a ladder whose bar is 0.3 m ahead: the hand closes 10 cm off."""
    ladder = Ladder((0.3, 0.3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        wrong = plan_swing(P, 0.4, 0.0, (-0.3, 0.0))
    r = simulate_traverse(P, ladder, [wrong])
    assert not r.all_caught and r.phase_final == Phase.FAILED
    assert r.swings[0].hand_error_m == pytest.approx(0.1, abs=0.02)


def _held_chain(holds, x0, time_step_s: float = 1e-3, ladder=None):
    """A ladder plant with the physical ``holds`` applied (rooted at the first holding hand), state x0."""
    from pydrake.all import Simulator

    diagram, lp = build_ladder_diagram(P, ladder or Ladder((0.3, 0.3)), time_step_s)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("jaw_forces").FixValue(context, np.zeros(4))
    lp.set_root(context, 0 if holds[0] >= 0 else 1)
    lp.set_ladder_state(context, x0)
    lp.set_holds(context, holds)
    return diagram, lp, simulator, context


def test_hold_torque_keeps_the_closed_chain_still():
    """hold_torque (from G and the trailing hand's J) is a static balance of the ladder plant, either role."""
    from brach_drake.model import SwingModel

    model = SwingModel(P)
    q0, _ = swing_configurations(P, 0.3)
    tau = hold_torque(model, q0)
    # independent check: all (tau, lambda) with [B J^T] [tau; lambda] = G are a line (SVD); its shortest tau
    J = model.hand_jacobian(q0)
    A = np.hstack([np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), J.T])
    G = model.gravity(q0)
    particular = np.linalg.lstsq(A, G, rcond=None)[0]
    z = np.linalg.svd(A)[2][-1]  # A z = 0
    s_best = -(particular[:2] @ z[:2]) / (z[:2] @ z[:2])
    assert np.allclose(tau, particular[:2] + s_best * z[:2], atol=1e-9)
    assert np.linalg.norm(tau) > 0.1  # the body's weight needs torque at this pose
    for hand in (0, 1):
        drift = {}
        for label, u in (("balanced", swing_torque_to_actuation(tau, hand)), ("zero", np.zeros(2))):
            ladder = Ladder((0.3, 0.3))
            x0 = swing_to_ladder(P, np.r_[q0, 0, 0, 0], hand, ladder.bar_positions[1])
            diagram, lp, simulator, context = _held_chain((1, 0) if hand == 0 else (0, 1), x0)
            diagram.GetInputPort("u").FixValue(context, u)
            simulator.AdvanceTo(0.3)
            x_sw, _ = ladder_to_swing(P, lp.ladder_state(context), hand, branch=q0)
            drift[label] = float(np.abs(x_sw[:3] - q0).max())
        assert drift["balanced"] < 1e-5 and drift["zero"] > 0.1, (hand, drift)


def test_traverse_releases_at_the_plans_q0():
    """The hold phase feeds hold_torque forward: at release the robot is at rest in the plan's q0 (< 1 mrad).

    Without it the P-only position loop leaves the body ~10 mrad off (its spring balances gravity).
    """
    ladder = Ladder((0.3, 0.3))
    plans = _plans(ladder)
    offsets = {}
    for comp in (True, False):
        opts = TraverseOptions(sequencer=SequencerParams(hold_gravity_compensation=comp))
        r = simulate_traverse(P, ladder, plans, opts)
        assert r.all_caught
        i = int(np.searchsorted(r.t, r.swings[0].t_release_s - 1e-9))
        x_sw, _ = ladder_to_swing(P, r.x[i], 0, branch=plans[0].q0)
        offsets[comp] = float(np.abs(x_sw[:3] - plans[0].q0).max())
        assert np.abs(x_sw[3:]).max() < 1e-3
    assert offsets[True] < 1e-3 and offsets[False] > 5e-3, offsets


