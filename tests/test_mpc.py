"""SwingMpc: reproduces the plan, compute latency takes effect on the stated tick, build-time errors."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from brach_drake.control.mpc import MpcOptions, SwingMpc
from brach_drake.control.reference import SwingClock
from brach_drake.control.robust_swing import RobustSwingOptions, simulate_robust_swing
from brach_drake.control.tvlqr import GainSchedule
from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)


def test_exact_model_no_disturbance_reproduces_the_plan(plan):
    r = simulate_robust_swing(PAPER_ROBOT, plan, (), RobustSwingOptions(controller="mpc", oracle=True))
    assert r.caught_first_attempt and r.attempts == 1
    d = np.linalg.norm(hand_position(PAPER_ROBOT, r.x[:, :3].T).T - plan.target_bar, axis=1)
    assert d.min() < 2e-3 and r.final_distance_m < 2e-3
    assert len(r.solve_times_s) >= 25  # 50 Hz over the 0.62 s swing


def _open_loop_mpc(plan, options, x_hat):
    builder = DiagramBuilder()
    mpc = builder.AddSystem(SwingMpc([plan], None, options))
    clock = builder.AddSystem(SwingClock())
    src = builder.AddSystem(ConstantVectorSource(x_hat))
    builder.Connect(clock.get_output_port(), mpc.GetInputPort("swing_clock"))
    builder.Connect(src.get_output_port(), mpc.GetInputPort("x_hat"))
    diagram = builder.Build()
    return diagram, mpc, Simulator(diagram)


def test_fixed_latency_delays_the_new_plan_by_the_stated_ticks(plan):
    """A re-plan measured at t_k = 0.02 s takes effect at t_k + 5 ms, not before: on the tick before, the
    torque is the previous plan's law; on that tick, the new plan's."""
    x_hat = plan.x[0] + np.array([0.0, 0.05, -0.05, 0.0, 0.0, 0.0])  # off the plan: the re-plans differ
    diagram, mpc, sim = _open_loop_mpc(plan, MpcOptions(latency_s=0.005), x_hat)
    ctx = sim.get_mutable_context()
    mctx = mpc.GetMyContextFromRoot(ctx)
    sim.AdvanceTo(0.0245)  # ticks up to 0.024 done
    mem = mpc.memory(mctx)
    assert mem.effect_times_s == pytest.approx((0.005,))  # the t = 0 re-plan
    assert mem.pending is not None and mem.pending[1] == pytest.approx(0.025)
    before = GainSchedule.of(mem.active)
    assert np.allclose(mpc.GetOutputPort("u").Eval(mctx), before.torque(0.024, x_hat, 1.2))
    sim.AdvanceTo(0.0255)
    mem = mpc.memory(mctx)
    assert mem.effect_times_s == pytest.approx((0.005, 0.025))
    new = mem.active
    assert not np.allclose(new.u[:5], before.u[:5])
    assert np.allclose(mpc.GetOutputPort("u").Eval(mctx), new.torque(0.025, x_hat, 1.2))


def test_measured_latency_is_the_solve_time_in_whole_ticks(plan):
    """With latency_s None a plan takes effect on the first tick at or after its measured solve time; the
    next re-plan starts on the first 50 Hz tick after that (one solve at a time)."""
    diagram, mpc, sim = _open_loop_mpc(plan, MpcOptions(latency_s=None, max_iterations=1), plan.x[0])
    sim.AdvanceTo(0.6)
    mem = mpc.memory(mpc.GetMyContextFromRoot(sim.get_context()))
    n = len(mem.effect_times_s)
    assert n >= 1
    effects = np.array(mem.effect_times_s)
    starts = np.concatenate([[0.0], 0.02 * np.ceil(effects[:-1] / 0.02 - 1e-9)])
    lat = effects - starts
    solve = np.array(mem.solve_times_s[:n])
    assert np.all(lat >= solve - 1e-9) and np.all(lat < solve + 1e-3 + 1e-9)
    assert np.allclose(lat * 1000, np.round(lat * 1000))


def test_wrong_rates_latencies_and_budgets_fail_at_build_time(plan):
    with pytest.raises(ValueError, match="rate_hz"):
        MpcOptions(rate_hz=30.0)  # 1000 / 30 is not a whole number of ticks
    with pytest.raises(ValueError, match="rate_hz"):
        MpcOptions(rate_hz=float("nan"))
    with pytest.raises(ValueError, match="latency_s"):
        MpcOptions(latency_s=0.0015)
    with pytest.raises(ValueError, match="latency_s"):
        MpcOptions(latency_s=-0.01)
    with pytest.raises(ValueError, match="max_iterations"):
        MpcOptions(max_iterations=0)
    with pytest.raises(ValueError, match="torque_limit_nm"):
        MpcOptions(torque_limit_nm=0.0)
    with pytest.raises(ValueError, match=r"prediction_period_s = -0.005: must be a finite number > 0 \(s\)"):
        MpcOptions(prediction_period_s=-0.005)
    with pytest.raises(ValueError, match="prediction_horizon_s = inf"):
        MpcOptions(prediction_horizon_s=float("inf"))
    with pytest.raises(ValueError, match="terminal_cost = 'joint'; allowed paper, hand"):
        MpcOptions(terminal_cost="joint")
    with pytest.raises(ValueError, match="plans"):
        SwingMpc([])
    with pytest.raises(ValueError, match="options"):
        SwingMpc([plan], None, options={"rate_hz": 50})


def test_wiring_factory_connects_the_contract_ports(plan):
    """add_mpc_controller (the wiring registry's factory): x_hat and swing_clock in, u and the predicted
    catch time out; with no swing active the torque is zero."""
    from brach_drake.control.mpc import add_mpc_controller
    from brach_drake.control.wiring import SwingControllerOptions
    from brach_drake.model import SwingModel

    builder = DiagramBuilder()
    clock = builder.AddSystem(SwingClock(start_s=0.01))
    src = builder.AddSystem(ConstantVectorSource(plan.x[0]))
    ctrl = add_mpc_controller(
        builder,
        [plan],
        src.get_output_port(),
        clock.get_output_port(),
        SwingModel(PAPER_ROBOT),
        SwingControllerOptions(),
    )
    builder.ExportOutput(ctrl.u, "u")
    builder.ExportOutput(ctrl.predicted_catch_time_s, "catch")
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.005)
    assert np.allclose(diagram.GetOutputPort("u").Eval(sim.get_context()), 0.0)  # before the swing
    sim.AdvanceTo(0.0125)  # last tick at 0.012 s: swing time 0.002 s, the plan still acts (10 ms latency)
    expected = GainSchedule.of(plan).torque(0.002, plan.x[0], 1.2)
    assert np.allclose(diagram.GetOutputPort("u").Eval(sim.get_context()), expected, atol=1e-9)
    assert diagram.GetOutputPort("catch").Eval(sim.get_context())[0] == pytest.approx(
        plan.duration_s, abs=3e-3
    )
