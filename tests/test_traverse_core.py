"""The traverse's fused 1 kHz core (traverse/core.py) against the reference composition of systems, sample for
sample, and its compiled parts against their references: the plans' samples against Drake's value(), the
hold torque against the Drake plant's, the re-rooting against the hand kinematics."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from brach_drake.control.chain import MCU_SENSING
from brach_drake.kinematics import swap_roles
from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.symbolic_dynamics import compiled_swing_dynamics
from brach_drake.traverse import (
    RIGHT,
    GripperParams,
    Phase,
    TraverseOptions,
    TraverseSimulator,
    hand_positions,
    hand_velocities,
    plan_ladder,
    reroot_state,
)
from brach_drake.traverse.core import TraverseCore
from brach_drake.traverse.plant import LADDER_STATE
from brach_drake.traverse.sequencer import (
    _SINGULAR_RATIO,
    SequencerParams,
    hold_torque,
    plan_sample,
    plan_table,
)

P = PAPER_ROBOT
TWO_SWINGS = Ladder((0.3, 0.3, 0.35))  # the second swing holds with the right hand (re-rooted plant)


@pytest.fixture(scope="module")
def plans():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(P, TWO_SWINGS)


def test_fused_core_equals_the_reference_systems_sample_for_sample(plans):
    """Two swings (the second held by the right hand) on the fused path and on the reference composition
    (Sequencer, Grippers, SwingReference, two CascadedPid, SwingTorqueMap: fused=False): the same ladder
    states, torques, gripper and sequencer states at every 1 ms sample, to the last bit, and the same PID
    states at the end."""
    runs = {}
    for fused in (True, False):
        sim = TraverseSimulator(P, TWO_SWINGS, plans, TraverseOptions(fused=fused))
        assert (sim.parts.core is not None) == fused
        sim.advance_to(3.2)  # both catches (about 1.35 s and 2.8 s), the second swing's prepare
        runs[fused] = sim
    a, b = (runs[f].result() for f in (True, False))
    assert a.phase_final == b.phase_final == Phase.DONE and a.all_caught
    assert [s.hand_error_m for s in a.swings] == [s.hand_error_m for s in b.swings]
    assert a.hold_switches == b.hold_switches and len(a.hold_switches) == 4
    for name in ("t", "x", "u", "gripper", "sequencer"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    fused, ref = runs[True], runs[False]
    core_pid = fused.parts.core.GetOutputPort("pid_state").Eval(
        fused.parts.core.GetMyContextFromRoot(fused.context)
    )
    ref_pid = [
        ref.diagram.GetSubsystemByName(name).GetMyContextFromRoot(ref.context).get_discrete_state(0).get_value()
        for name in ("swing_cascaded_pid", "hold_pid")
    ]
    np.testing.assert_array_equal(core_pid, np.concatenate(ref_pid))


def test_plan_samples_are_drakes_values(plans):
    """The compiled sampling of the plans' table equals PiecewisePolynomial.value bit for bit, at every 1 ms
    sample, at the breaks and outside the plan (clamped)."""
    seq_refs = TraverseSimulator(P, TWO_SWINGS, plans, TraverseOptions()).parts.core.sequence.refs
    table = plan_table(seq_refs)
    out = np.empty(3)
    for k, ref in enumerate(seq_refs):
        breaks = np.array(ref.q.get_segment_times())
        times = np.concatenate([np.arange(-0.01, ref.duration_s + 0.01, 1e-3), breaks, breaks[1:-1] - 1e-12])
        for t in times:
            for name, row, rows in (("q", 0, 3), ("v", 3, 3), ("u", 6, 2)):
                plan_sample(table.breaks, table.coefficients, table.pieces, k, float(t), row, rows, out)
                np.testing.assert_array_equal(out[:rows], getattr(ref, name).value(t).ravel(), err_msg=name)


def test_compiled_hold_torque_equals_the_drake_plants():
    """swing_kernels.hold_torque (the symbolic model's G, the closed-form J) equals hold_torque on the Drake
    plant to 1e-12 relative."""
    model, dyn = SwingModel(P), compiled_swing_dynamics(P)
    rng = np.random.default_rng(23)
    for q in rng.uniform(-np.pi, np.pi, (50, 3)):
        ref = hold_torque(model, q)
        got = dyn.kernels.hold_torque(dyn.constants, P.arm_length_m, _SINGULAR_RATIO, *q)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))


def test_reroot_state_is_the_right_hand_and_the_role_swap_exactly():
    """The compiled re-rooting: the right hand's position and velocity as hand_positions and hand_velocities
    compute them, and the angles and rates of swap_roles, bit for bit."""
    rng = np.random.default_rng(5)
    for x in rng.normal(size=(200, 10)):
        y = reroot_state(P, x)
        np.testing.assert_array_equal(LADDER_STATE.read(y, "hand_left"), hand_positions(P, x)[RIGHT])
        v_hand = LADDER_STATE.read(y, "hand_left_velocity")
        np.testing.assert_array_equal(v_hand, hand_velocities(P, x)[RIGHT])
        q, v = LADDER_STATE.slice("q_swing"), LADDER_STATE.slice("v_swing")
        np.testing.assert_array_equal(np.concatenate([y[q], y[v]]), swap_roles(np.concatenate([x[q], x[v]])))
    with pytest.raises(ValueError, match="shape"):
        reroot_state(P, np.zeros(6))


@pytest.mark.parametrize(
    "changes, fused",
    [
        ({}, True),
        (dict(fused=False), False),
        (dict(controller="tvlqr"), False),
        (dict(sensing=MCU_SENSING), False),
        (dict(zero_torque=True), False),
        (dict(gripper=GripperParams(period_s=2e-3)), False),
        (dict(time_step_s=2.5e-4), False),  # the plant steps between samples: the torque map's time counts
        (dict(log_period_s=5e-4), False),
    ],
)
def test_the_fused_path_runs_where_it_applies(changes, fused):
    assert TraverseOptions(**changes).runs_fused == fused


def test_core_refuses_periods_that_differ(plans):
    sim = TraverseSimulator(P, TWO_SWINGS, plans, TraverseOptions())
    opts = TraverseOptions()
    with pytest.raises(ValueError, match=r"gripper_params.period_s = 0.002 s: must equal the sequencer's"):
        TraverseCore(
            P, TWO_SWINGS, plans, SequencerParams(max_attempts=1), GripperParams(period_s=2e-3), (1, 0),
            opts.controller_options.pid, opts.hold_pid,
        )  # fmt: skip
    assert sim.parts.core.period_s == 1e-3
