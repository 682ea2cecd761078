"""The traverse as one simulator object: advance_to anywhere in one call, reset, step-independent holds,
energy of passive hangs, the re-rooting map and named layouts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pydrake.all import MultibodyPlant, Simulator

from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import (
    HOLDS_CHANGED,
    LADDER_STATE,
    LadderSimulator,
    Phase,
    TraverseOptions,
    TraverseSimulator,
    hand_positions,
    hand_velocities,
    plan_ladder,
    reroot_state,
    swing_to_ladder,
)
from brach_drake.traverse.gripper import build_ladder_with_grippers
from brach_drake.traverse.plant import ROOT_JOINTS, add_robot_and_bars

P = PAPER_ROBOT
ONE_SWING = Ladder((0.3, 0.3))
TWO_SWINGS = Ladder((0.3, 0.3, 0.35))  # the second swing holds with the right hand


def _plans(ladder):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return plan_ladder(P, ladder)


@pytest.fixture(scope="module")
def one_swing_plans():
    return _plans(ONE_SWING)


@pytest.fixture(scope="module")
def two_swing_plans():
    return _plans(TWO_SWINGS)


def test_one_advance_to_equals_50_ms_chunks(one_swing_plans):
    """advance_to(T) in one call reaches T through the hold switches and gives the same traverse, sample
    for sample, as advance_to in 50 ms chunks."""
    one = TraverseSimulator(P, ONE_SWING, one_swing_plans)
    T = 1.6  # past the release (0.70 s) and the catch (1.35 s)
    one.advance_to(T)
    assert one.time_s == pytest.approx(T) and one.phase == Phase.DONE
    chunks = TraverseSimulator(P, ONE_SWING, one_swing_plans)
    for t in np.arange(0.05, T + 1e-9, 0.05):
        chunks.advance_to(t)
    a, b = one.result(), chunks.result()
    assert len(a.hold_switches) == 2  # release, catch
    assert a.hold_switches == b.hold_switches
    assert a.all_caught and b.all_caught
    assert a.swings[0].hand_error_m == b.swings[0].hand_error_m
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_sequencer_signals_reach_their_consumers_unchanged(one_swing_plans):
    """The diagram feeds the sequencer's signals through a C++ Demultiplexer of its ``signals`` port; each
    consumer's input equals the sequencer's own named port, while holding and during the swing."""
    # the reference composition of systems (the default path runs them fused: tests/test_traverse_core.py)
    traverse = TraverseSimulator(P, ONE_SWING, one_swing_plans, TraverseOptions(fused=False))
    d, seq = traverse.diagram, traverse.parts.sequencer
    consumers = {
        "q_desired": ("hold_pid", "q_desired"),
        "v_desired": ("hold_pid", "v_desired"),
        "u_feedforward": ("hold_pid", "u_feedforward"),
        "hold_active": ("hold_pid", "active"),
        "swing_active": ("torque_map", "swing_active"),
        "holding_hand": ("torque_map", "holding_hand"),
        "gripper_command": ("grippers", "command"),
        "swing_clock": ("swing_reference", "swing_clock"),
    }
    phases = set()
    for t in (0.3, 1.0, 1.3):  # reposition (hold torque fed forward), swing, swing with the gripper closing
        traverse.advance_to(t)
        phases.add(traverse.phase)
        seq_ctx = seq.GetMyContextFromRoot(traverse.context)
        for name, (system, port) in consumers.items():
            sub = d.GetSubsystemByName(system)
            got = sub.GetInputPort(port).Eval(sub.GetMyContextFromRoot(traverse.context))
            np.testing.assert_array_equal(
                got, seq.GetOutputPort(name).Eval(seq_ctx), err_msg=f"{name} at {t}"
            )
    assert phases == {Phase.PREPARE, Phase.SWING}


def test_plain_simulator_stops_at_a_hold_change_with_the_reason(one_swing_plans):
    """The diagram alone under a plain Simulator stops at the first switch and says why (never silently
    goes on with stale holds)."""
    traverse = TraverseSimulator(P, ONE_SWING, one_swing_plans)
    simulator = Simulator(traverse.diagram)
    status = simulator.AdvanceTo(3.0)
    assert status.reason() == status.ReturnReason.kReachedTerminationCondition
    assert HOLDS_CHANGED in status.FormatMessage()
    assert status.return_time() == 0.0  # the initial holds (1, 0) must be applied first


def test_reset_and_rerun_gives_the_same_result(one_swing_plans):
    traverse = TraverseSimulator(P, ONE_SWING, one_swing_plans)
    first = traverse.run()
    assert first.all_caught
    traverse.reset()
    assert traverse.time_s == 0.0 and traverse.result().t.size == 0
    lp = traverse.parts.ladder_plant
    assert lp.root(traverse.context) == 0  # the default root, before the initial holds are applied
    second = traverse.run()
    assert second.hold_switches == first.hold_switches
    np.testing.assert_array_equal(second.x, first.x)
    assert second.swings[0].hand_error_m == first.swings[0].hand_error_m


@pytest.mark.parametrize("hand", [0, 1])
def test_passive_hang_keeps_its_energy_with_either_hand(hand):
    """Hanging at rest from one bar with zero torque (either hand): the energy drifts < 1e-6 J in 2 s.
    (A hold at the tip of the chain, the old realization of a right-hand hold, sags by 1.6e-6 J here.)"""
    diagram, lp, gr = build_ladder_with_grippers(P, ONE_SWING)
    sim = LadderSimulator(diagram, lp, gr)
    ctx = sim.context
    diagram.GetInputPort("u").FixValue(ctx, np.zeros(2))
    diagram.GetInputPort("gripper_command").FixValue(ctx, np.eye(2)[hand])
    holds = (1, -1) if hand == 0 else (-1, 1)
    gr.set_initial_holds(gr.GetMyMutableContextFromRoot(ctx), holds)
    lp.set_ladder_state(ctx, swing_to_ladder(P, np.zeros(6), hand, ONE_SWING.bar_positions[1]))
    sim.initialize()
    assert lp.root(ctx) == hand and lp.holds(ctx) == holds
    pc = lp.plant.GetMyContextFromRoot(ctx)

    def energy():
        return lp.plant.CalcKineticEnergy(pc) + lp.plant.CalcPotentialEnergy(pc)

    e0, drift = energy(), 0.0
    for t in np.arange(0.1, 2.0 + 1e-9, 0.1):
        sim.advance_to(t)
        drift = max(drift, abs(energy() - e0))
    assert drift < 1e-6


def test_passive_swing_is_the_same_with_either_hand():
    """A passive swing from a displaced pose, held by the left and then by the right hand: the robot is
    symmetric and the holding hand is the plant's root either way, so the energy histories agree."""
    q = np.array([0.5, -0.8, 0.6])
    energies = []
    for hand in (0, 1):
        diagram, lp, gr = build_ladder_with_grippers(P, ONE_SWING)
        sim = LadderSimulator(diagram, lp, gr)
        ctx = sim.context
        diagram.GetInputPort("u").FixValue(ctx, np.zeros(2))
        diagram.GetInputPort("gripper_command").FixValue(ctx, np.eye(2)[hand])
        gr.set_initial_holds(gr.GetMyMutableContextFromRoot(ctx), (1, -1) if hand == 0 else (-1, 1))
        lp.set_ladder_state(ctx, swing_to_ladder(P, np.r_[q, 0, 0, 0], hand, ONE_SWING.bar_positions[1]))
        pc = lp.plant.GetMyContextFromRoot(ctx)
        e = []
        for t in np.arange(0.05, 1.0 + 1e-9, 0.05):
            sim.advance_to(t)
            e.append(lp.plant.CalcKineticEnergy(pc) + lp.plant.CalcPotentialEnergy(pc))
        energies.append(np.array(e))
    assert np.ptp(energies[0]) > 1e-4  # it swings
    np.testing.assert_allclose(energies[1], energies[0], rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def catches_by_step(two_swing_plans):
    out = {}
    for dt in (1e-3, 2.5e-4):
        r = TraverseSimulator(P, TWO_SWINGS, two_swing_plans, TraverseOptions(time_step_s=dt)).run(0.05)
        assert r.all_caught, dt
        out[dt] = r
    return out


def test_catches_do_not_depend_on_the_plant_step(catches_by_step):
    """The same ladder at 1 ms and 0.25 ms: every catch (the second one on a right-hand hold) within
    0.5 mm; before re-rooting the right-hand swing differed by ~6 mm (docs/ladder.md)."""
    coarse, fine = catches_by_step[1e-3], catches_by_step[2.5e-4]
    holding = [s.index % 2 for s in coarse.swings]
    assert holding == [0, 1]  # swing 1 is held by the right hand
    for a, b in zip(coarse.swings, fine.swings, strict=True):
        assert abs(a.hand_error_m - b.hand_error_m) < 5e-4, (a.index, a.hand_error_m, b.hand_error_m)
        assert a.hand_error_m < P.capture_radius_m


def test_reroot_state_is_an_exact_involution():
    """Relabelling the arms maps the left hand to the right hand and back; twice is the identity."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 5)]
        y = reroot_state(P, x)
        np.testing.assert_allclose(hand_positions(P, y), hand_positions(P, x)[::-1], atol=1e-12)
        np.testing.assert_allclose(hand_velocities(P, y), hand_velocities(P, x)[::-1], atol=1e-12)
        np.testing.assert_allclose(reroot_state(P, y), x, atol=1e-12)


def test_ladder_state_layout_is_the_plants_state_order():
    """LADDER_STATE names the plant's own state [q, v]: each field is where Drake puts that joint."""
    plant = MultibodyPlant(time_step=0.0)
    add_robot_and_bars(plant, P, ONE_SWING)
    plant.Finalize()
    nq = plant.num_positions()
    assert plant.num_multibody_states() == LADDER_STATE.size

    def indices(field: str) -> list[int]:
        return list(range(LADDER_STATE.size)[LADDER_STATE.slice(field)])

    def joints(*names: str, velocity: bool) -> list[int]:
        j = [plant.GetJointByName(n) for n in names]
        return [nq + x.velocity_start() if velocity else x.position_start() for x in j]

    x_joint, z_joint, wrist = ROOT_JOINTS
    for velocity, (hand, q1, shoulders) in (
        (False, ("hand_left", "q1_left", "shoulders")),
        (True, ("hand_left_velocity", "v1_left", "shoulder_velocities")),
    ):
        assert indices(hand) == joints(x_joint, z_joint, velocity=velocity)
        assert indices(q1) == joints(wrist, velocity=velocity)
        assert indices(shoulders) == joints("shoulder_left", "shoulder_right", velocity=velocity)


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(controller="lqr"), "controller = 'lqr'.*pid, pid_iol, tvlqr, mpc"),
        (dict(controller_options=1.0), "controller_options"),
        (dict(hold_pid=None), "hold_pid"),
        (dict(zero_torque=1), "zero_torque"),
        (dict(fused="yes"), "fused"),
        (dict(time_step_s=0.0), "time_step_s"),
        (dict(time_step_s=float("nan")), "time_step_s"),
        (dict(log_period_s=-1e-3), "log_period_s"),
        (dict(sequencer=None), "sequencer"),
        (dict(gripper={}), "gripper"),
    ],
)
def test_traverse_options_are_validated(bad, match):
    with pytest.raises(ValueError, match=match):
        TraverseOptions(**bad)


def test_ladder_script_keeps_its_json_keys(tmp_path):
    """diagrams/ladder.py --json keeps all_caught, swings (caught, hand_error_m), wall_per_sim_s; a bad flag
    exits 2 naming it."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "diagrams" / "ladder.py"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    args = [
        sys.executable,
        str(script),
        "--spacings",
        "0.3,0.3",
        "--no-html",
        "--out",
        str(tmp_path),
        "--json",
    ]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["all_caught"] is True and out["wall_per_sim_s"] > 0 and out["time_step_s"] == 1e-3
    assert [set(s) >= {"caught", "hand_error_m"} for s in out["swings"]] == [True]
    bad = subprocess.run(
        [*args[:2], "--time-step", "0"], capture_output=True, text=True, timeout=120, env=env
    )
    assert bad.returncode == 2 and "argument --time-step" in bad.stderr and "Traceback" not in bad.stderr
