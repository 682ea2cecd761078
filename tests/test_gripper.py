"""Gripper-contact logic on the ladder plant: rigid holds, closing time, capture radius, impact energy."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.all import JacobianWrtVariable

from brach_drake.kinematics import swing_configurations
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import (
    GRIPPER,
    GRIPPER_STATE,
    GripperMode,
    GripperParams,
    GripperReading,
    LadderSimulator,
    hand_positions,
    hand_velocities,
    swing_to_ladder,
)
from brach_drake.traverse.gripper import build_ladder_with_grippers

P = PAPER_ROBOT
LADDER = Ladder((0.3, 0.3))
DT = 1e-3


@pytest.fixture(scope="module")
def rig():
    return build_ladder_with_grippers(P, LADDER)


def _start(rig, x_ladder, holds, command=(1.0, 1.0), closing_right_since=None):
    """A LadderSimulator of the rig from the physical state x_ladder with the grippers CLOSED on ``holds``
    (optionally the right one CLOSING since ``closing_right_since``)."""
    diagram, lp, gr = rig
    sim = LadderSimulator(diagram, lp, gr)
    context = sim.context
    diagram.GetInputPort("u").FixValue(context, np.zeros(2))
    diagram.GetInputPort("gripper_command").FixValue(context, np.asarray(command, float))
    gc = gr.GetMyMutableContextFromRoot(context)
    gr.set_initial_holds(gc, holds)
    lp.set_ladder_state(context, x_ladder)
    sim.initialize()
    if closing_right_since is not None:
        xd = gc.get_discrete_state(0).get_value().copy()
        GRIPPER.write(
            xd[GRIPPER_STATE.slice("right")], mode=GripperMode.CLOSING, mode_start_s=closing_right_since
        )
        gc.get_mutable_discrete_state(0).SetFromVector(xd)
    return sim, gc


def _reading(gc, hand):
    return GripperReading.of(gc.get_discrete_state(0).get_value(), hand)


def _energy(lp, context):
    pc = lp.plant.GetMyContextFromRoot(context)  # the plant's energy does not depend on its labels
    return lp.plant.CalcKineticEnergy(pc) + lp.plant.CalcPotentialEnergy(pc)


def test_one_hand_hold_is_rigid(rig):
    """Hanging still from one bar (zero torque, q = 0): drift < 1 mm in 2 s; with an open gripper it falls."""
    _, lp, _ = rig
    x = swing_to_ladder(P, np.zeros(6), 0, lp.bar_positions[1])
    sim, _ = _start(rig, x, (1, -1))
    p0 = hand_positions(P, x)
    gaps = []
    for t in np.arange(0.1, 2.0 + 1e-9, 0.1):
        sim.advance_to(t)
        gaps.append(np.linalg.norm(hand_positions(P, lp.ladder_state(sim.context))[0] - lp.bar_positions[1]))
    p1 = hand_positions(P, lp.ladder_state(sim.context))
    assert max(gaps) < 1e-3
    assert np.abs(p1 - p0).max() < 1e-3
    # the same robot with the gripper open falls: g t^2 / 2 at 0.2 s
    sim, _ = _start(rig, x, (-1, -1), command=(0.0, 0.0))
    sim.advance_to(0.2)
    dz = hand_positions(P, lp.ladder_state(sim.context))[0, 1] - p0[0, 1]
    assert dz == pytest.approx(-0.5 * 9.81 * 0.2**2, rel=0.03)


def test_two_hand_hold_is_rigid(rig):
    """Hanging from bars 0 and 1 with the body straight down (an equilibrium): drift < 1 mm in 2 s."""
    _, lp, _ = rig
    q0, _ = swing_configurations(P, 0.3)
    q = np.array([q0[0], -q0[0], q0[2] + q0[0]])  # q1 + q2 = 0: body vertical; q1 + q2 + q3 unchanged
    x = swing_to_ladder(P, np.r_[q, 0, 0, 0], 0, lp.bar_positions[1])
    assert np.allclose(hand_positions(P, x)[1], lp.bar_positions[0], atol=1e-12)
    sim, _ = _start(rig, x, (1, 0))
    sim.advance_to(2.0)
    x1 = lp.ladder_state(sim.context)
    assert np.abs(hand_positions(P, x1) - hand_positions(P, x)).max() < 1e-3
    shoulder = lambda xs: xs[:2] + P.arm_length_m * np.array([np.sin(xs[2]), -np.cos(xs[2])])  # noqa: E731
    assert np.linalg.norm(shoulder(x1) - shoulder(x)) < 1e-3


def _near_catch_state(lp, offset_m, v_swing):
    """Left hand on bar 1, right hand offset_m from bar 2 along the arm's normal, with swing rates v_swing."""
    _, qT = swing_configurations(P, 0.3)
    xq = np.r_[qT + np.array([0.0, 0.0, offset_m / P.arm_length_m]), v_swing]
    return swing_to_ladder(P, xq, 0, lp.bar_positions[1])


def test_closing_takes_the_servo_time_and_captures(rig):
    """A close command at t = 0 closes at 0.1 s and the hand is then held: here the right hand of the robot
    hanging still from bar 1 (q = 0, both hands together) closes on bar 1 too."""
    _, lp, _ = rig
    x = swing_to_ladder(P, np.zeros(6), 0, lp.bar_positions[1])
    sim, gc = _start(rig, x, (1, -1), command=(1.0, 1.0))
    sim.advance_to(0.0995)
    assert _reading(gc, 1).mode == GripperMode.CLOSING
    assert lp.holds(sim.context) == (1, -1)
    sim.advance_to(0.103)
    r = _reading(gc, 1)
    assert r.mode == GripperMode.CLOSED and r.bar == 1
    assert lp.holds(sim.context) == (1, 1)
    assert abs(r.mode_start_s - 0.1) < 1.5e-3
    sim.advance_to(0.5)
    assert np.abs(hand_positions(P, lp.ladder_state(sim.context)) - lp.bar_positions[1]).max() < 1e-6


def test_miss_outside_capture_radius(rig):
    """25 mm from the bar (capture radius 20 mm): the gripper closes on nothing, no hold engages."""
    _, lp, _ = rig
    x = _near_catch_state(lp, 0.025, np.zeros(3))
    sim, gc = _start(rig, x, (1, -1), closing_right_since=-0.1)
    sim.advance_to(0.1)
    r = _reading(gc, 1)
    assert r.mode == GripperMode.MISSED and r.bar == -1
    assert r.gap_at_close_m == pytest.approx(0.025, abs=1e-3)
    assert lp.holds(sim.context) == (1, -1)


def test_catch_loses_the_plastic_impact_energy(rig):
    """Catching a moving hand on the bar's axis loses exactly the energy of a plastic impact,
    dE = 1/2 (J v)^T (J M^-1 J^T)^-1 (J v) with J the Jacobian of both held hands (closed form)."""
    diagram, lp, _ = rig
    plant = lp.plant
    x = _near_catch_state(lp, 0.0, np.array([1.5, 1.0, -3.0]))
    x[5:7] = 0.0  # the left hand holds
    sim, gc = _start(rig, x, (1, -1), closing_right_since=-0.1)
    pc = plant.GetMyContextFromRoot(sim.context)
    M = plant.CalcMassMatrix(pc)
    J = np.vstack(
        [
            plant.CalcJacobianTranslationalVelocity(
                pc,
                JacobianWrtVariable.kV,
                plant.GetFrameByName(f"hand_{s}"),
                np.zeros(3),
                plant.world_frame(),
                plant.world_frame(),
            )[[0, 2]]
            for s in ("left", "right")
        ]
    )
    Jv = J @ x[5:]
    loss_closed_form = 0.5 * Jv @ np.linalg.solve(J @ np.linalg.solve(M, J.T), Jv)
    assert np.linalg.norm(hand_velocities(P, x)[1]) > 0.3
    E0 = _energy(lp, sim.context)
    sim.advance_to(0.01)
    loss = E0 - _energy(lp, sim.context)
    assert loss_closed_form > 0.1
    # E includes gravity's potential, and no torque acts: all of the change is the impact's
    assert loss == pytest.approx(loss_closed_form, rel=0.02)


@pytest.mark.parametrize("offset_m", [0.006, 0.015])
def test_seating_from_an_offset_creates_no_energy_and_counts_the_jaw_work(offset_m):
    """A hand caught off the axis is drawn onto it by the jaws, then held; the robot's energy after the catch
    does not exceed its energy before, and the jaw work in the gripper's state equals an independent
    integral of the jaw force output times the hand's velocity from Drake's frame kinematics, at a plant
    step (0.25 ms) four times finer than the grippers' period (the force is held between samples)."""
    dt = 2.5e-4
    rig = build_ladder_with_grippers(P, LADDER, time_step_s=dt)
    diagram, lp, gr = rig
    x = _near_catch_state(lp, offset_m, np.array([0.5, 0.3, -0.4]))
    x[5:7] = 0.0
    sim, gc = _start(rig, x, (1, -1), closing_right_since=-0.1)
    E0 = _energy(lp, sim.context)
    hand = lp.plant.GetFrameByName("hand_right")
    work, engaged, steps = 0.0, None, int(round(0.15 / dt))
    for i in range(steps):
        f = gr.GetOutputPort("jaw_forces").Eval(gr.GetMyContextFromRoot(sim.context))[2:]
        sim.advance_to((i + 1) * dt)
        pc = lp.plant.GetMyContextFromRoot(sim.context)
        v = hand.CalcSpatialVelocityInWorld(pc).translational()[[0, 2]]
        work += float(f @ v) * dt  # the plant's step: p(t + dt) = p(t) + dt v(t + dt) to first order
        if engaged is None and lp.holds(sim.context) == (1, 2):
            engaged = sim.time_s
    r = _reading(gc, 1)
    assert r.mode == GripperMode.CLOSED and r.bar == 2
    assert r.gap_at_close_m == pytest.approx(offset_m, abs=5e-4)
    assert _energy(lp, sim.context) <= E0  # net, the catch loses energy
    # the jaws pull the hand in against its motion's damping: some work, measured two ways
    assert abs(r.jaw_work_j) > 1e-4
    assert r.jaw_work_j == pytest.approx(work, rel=0.02, abs=2e-5)
    assert engaged is not None and engaged > 0.002  # seated first, not snapped on at the end of closing
    gap = np.linalg.norm(hand_positions(P, lp.ladder_state(sim.context))[1] - lp.bar_positions[2])
    assert gap < 1e-5


def test_gripper_params_validation():
    with pytest.raises(ValueError, match="closing_time_s"):
        GripperParams(closing_time_s=0.0)
    with pytest.raises(ValueError, match="capture_radius_m"):
        GripperParams(capture_radius_m=-0.01)
    with pytest.raises(ValueError, match="holds"):
        build_ladder_with_grippers(P, LADDER)[2].initial_state((5, -1))
    with pytest.raises(ValueError, match="holds"):
        build_ladder_with_grippers(P, LADDER, initial_holds=(0.5, -1))
