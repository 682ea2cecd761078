"""Tracking controller: the cascaded PID's law and anti-windup, the IOL's closed loop yddot = v, the
tracked swing (exact landing, saturation, the paper's disturbance experiment) and build-time checks."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from brach_drake.control import (
    DEFAULT_ALPHA,
    DEFAULT_CONTROLLER,
    CascadedPid,
    CascadedPidParams,
    DisturbanceExperiment,
    IolParams,
    PidGains,
    ReferenceTrajectories,
    SwingClock,
    SwingControllerOptions,
    SwingReference,
    TaskSpaceIol,
    TrackedSwingOptions,
    add_swing_controller,
    damped_inverse,
    iol_law,
    run_disturbance_experiment,
    simulate_tracked_swing,
)
from brach_drake.kinematics import hand_position, swing_configurations
from brach_drake.model import SwingModel, make_swing_plant, simulate_passive_swing
from brach_drake.params import DISTURBANCE_ROBOT, PAPER_ROBOT
from brach_drake.planning import plan_swing

HEADER = "embedded/firmware/controller_defaults.h"


# -- fixtures -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_plan():
    return plan_swing(PAPER_ROBOT, 0.4)


@pytest.fixture(scope="module")
def passive_reference(paper_model):
    """A stand-in reference: 0.3 s of the zero-torque swing from q0 (a trajectory of the exact model)."""
    q0, _ = swing_configurations(PAPER_ROBOT, 0.4)
    swing = simulate_passive_swing(paper_model, q0, 0.3, 5e-3)
    return ReferenceTrajectories.from_states(paper_model, swing.t, swing.x, np.zeros((len(swing.t), 2)))


@pytest.fixture(scope="module")
def disturbance_results():
    return run_disturbance_experiment(DisturbanceExperiment())


# -- firmware defaults ---------------------------------------------------------------------------------
def test_defaults_equal_the_firmware_header(repo_root):
    path = repo_root / HEADER
    assert path.exists(), (
        f"{HEADER} is missing: the PID defaults must be checked against the firmware's header "
        "(BD_CTRL_RATE_HZ, BD_PID_POS_KP/KI/KD, BD_PID_VEL_KP/KI/KD, BD_PID_I_MAX, BD_TAU_MAX, BD_UFF_ENABLE)"
    )
    defines = {
        m[1]: float(m[2].rstrip("fF"))
        for m in re.finditer(
            r"^\s*#define\s+BD_(\w+)\s+([-+0-9.eE]+[fF]?)\s*(?:/\*.*)?$", path.read_text(), re.M
        )
    }
    p, iol = CascadedPidParams(), IolParams()
    expected = {
        "CTRL_RATE_HZ": p.rate_hz,
        "PID_POS_KP": p.position.kp,
        "PID_POS_KI": p.position.ki,
        "PID_POS_KD": p.position.kd,
        "PID_VEL_KP": p.velocity.kp,
        "PID_VEL_KI": p.velocity.ki,
        "PID_VEL_KD": p.velocity.kd,
        "PID_I_MAX": p.integrator_limit,
        "UFF_ENABLE": float(p.feedforward),
        "IOL_KP": iol.kp,
        "IOL_KD": iol.kd,
        # the firmware's default law is u_config alone: the default controller is 'pid' (alpha 0)
        "IOL_ALPHA": 0.0 if DEFAULT_CONTROLLER == "pid" else DEFAULT_ALPHA,
    }
    missing = sorted(set(expected) - set(defines))
    assert not missing, f"{HEADER} lacks #define BD_{missing}"
    for name, value in expected.items():
        assert defines[name] == pytest.approx(value), f"BD_{name} = {defines[name]} but Python has {value}"


# -- cascaded PID ----------------------------------------------------------------------------------------
def test_pid_system_follows_the_closed_form_of_the_discrete_law():
    """The sampled CascadedPid driven by a ramp error, against the closed form of the firmware's discrete
    law (no step-by-step recursion): with e_q,k = a + b k dt and v = v_d = 0,

        v_cmd,k = Kp_p e_q,k + Ki_p dt sum_{j<k} e_q,j,          e_v,k = v_cmd,k,
        u_k = Kp_v e_v,k + Ki_v dt sum_{j<k} e_v,j + Kd_v (e_v,k - e_v,k-1) / dt  (0 at k = 0: no kick),

    where the sums are arithmetic series: sum_{j<k} e_q,j = a k + b dt k (k - 1) / 2, and e_v is quadratic
    in k (sums of k and k^2). The output is held between samples (read mid-period)."""
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    kp_p, ki_p, kp_v, ki_v, kd_v = 20.0, 3.0, 1.5, 2.0, 0.01
    p = CascadedPidParams(PidGains(kp_p, ki_p), PidGains(kp_v, ki_v, kd_v), torque_limit_nm=None)
    dt = p.period_s
    a, b = np.array([0.02, -0.03]), np.array([0.5, 0.2])  # rad, rad/s
    builder = DiagramBuilder()
    pid = builder.AddSystem(CascadedPid(p))
    ramp = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([a, a + b]))
    source = builder.AddSystem(TrajectorySource(ramp))
    builder.Connect(source.get_output_port(), pid.GetInputPort("q_desired"))
    for name, n in (("state", 6), ("v_desired", 2)):
        src = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
        builder.Connect(src.get_output_port(), pid.GetInputPort(name))
    sim = Simulator(builder.Build())
    k = np.arange(25)[:, None]
    sum_k, sum_k2 = k * (k - 1) / 2, (k - 1) * k * (2 * k - 1) / 6  # sum_{j<k} j, sum_{j<k} j^2
    e_q = a + b * dt * k
    e_v = kp_p * e_q + ki_p * dt * (a * k + b * dt * sum_k)
    # sum_{j<k} e_v,j with e_v,j = kp_p (a + b dt j) + ki_p dt (a j + b dt j (j - 1) / 2)
    sum_e_v = kp_p * (a * k + b * dt * sum_k) + ki_p * dt * (a * sum_k + b * dt * (sum_k2 - sum_k) / 2)
    de_v = np.vstack([np.zeros((1, 2)), np.diff(e_v, axis=0)])
    expected = kp_v * e_v + ki_v * dt * sum_e_v + kd_v * de_v / dt
    got = []
    for i in range(len(k)):
        sim.AdvanceTo((i + 0.5) * dt)
        got.append(pid.GetOutputPort("torque").Eval(pid.GetMyContextFromRoot(sim.get_context())).copy())
    np.testing.assert_allclose(np.array(got), expected, rtol=1e-9, atol=1e-12)
    assert np.abs(expected[1:] - expected[:-1]).max() > 1e-3  # the ramp makes every term matter


def _run_pid(params: CascadedPidParams, q_d, duration=0.5):
    builder = DiagramBuilder()
    pid = builder.AddSystem(CascadedPid(params))
    for name, value in (("state", np.zeros(6)), ("q_desired", q_d), ("v_desired", np.zeros(2))):
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(src.get_output_port(), pid.GetInputPort(name))
    log = LogVectorOutput(pid.GetOutputPort("torque"), builder, params.period_s)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration)
    ctx = pid.GetMyContextFromRoot(sim.get_context())
    return pid.integrators(ctx), log.FindLog(sim.get_context()).data().T, pid, sim


def test_pid_anti_windup_holds_integrators_while_saturated():
    # A constant 1 rad error drives 20 N m of demand into a 1.2 N m limit for 0.5 s.
    base = CascadedPidParams(PidGains(20.0, 1.0), PidGains(1.0, 1.0), integrator_limit=100.0)
    (i_pos, i_vel), tau, *_ = _run_pid(base, [1.0, -1.0])
    (w_pos, w_vel), tau_w, *_ = _run_pid(base.replace(anti_windup=False), [1.0, -1.0])
    np.testing.assert_allclose(i_pos, 0.0, atol=1e-12)
    np.testing.assert_allclose(i_vel, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(w_pos), 0.5, rtol=0.01)  # integrates e_q = 1 rad for 0.5 s
    assert np.all(np.abs(w_vel) > 5.0)  # and e_v = 20 rad/s + ...
    assert np.abs(tau).max() <= 1.2 + 1e-12 and np.abs(tau_w).max() <= 1.2 + 1e-12
    # The clamp |I| <= I_max holds without anti-windup too.
    (c_pos, c_vel), *_ = _run_pid(base.replace(anti_windup=False, integrator_limit=0.2), [1.0, -1.0])
    assert np.abs(c_pos).max() == pytest.approx(0.2) and np.abs(c_vel).max() == pytest.approx(0.2)


def test_pid_integrates_when_not_saturated_and_holds_output_between_samples():
    p = CascadedPidParams(PidGains(20.0, 1.0), PidGains(1.0, 0.0), torque_limit_nm=None)
    (i_pos, _), tau, pid, sim = _run_pid(p, [0.01, -0.02], duration=0.1)
    # Samples at t = 0, 1 ms, ..., 99 ms (the one at 100 ms belongs to the next step): 100 increments e dt.
    np.testing.assert_allclose(i_pos, np.array([0.01, -0.02]) * 1e-3 * 100, rtol=1e-9)
    # Zero-order hold: mid-period the output equals the last sample's.
    ctx = sim.get_mutable_context()
    before = pid.GetOutputPort("torque").Eval(pid.GetMyContextFromRoot(ctx)).copy()
    ctx.SetTime(ctx.get_time() + 4e-4)
    np.testing.assert_array_equal(pid.GetOutputPort("torque").Eval(pid.GetMyContextFromRoot(ctx)), before)


@pytest.mark.parametrize(
    "bad",
    [
        dict(position=PidGains(1.0), rate_hz=0.0),
        dict(integrator_limit=-1.0),
        dict(torque_limit_nm=0.0),
        dict(position=1.0),
    ],
)
def test_invalid_pid_params_raise(bad):
    with pytest.raises(ValueError, match="CascadedPidParams"):
        CascadedPidParams(**bad)


@pytest.mark.parametrize("bad", [dict(kp=-1.0), dict(kp=1.0, ki=float("nan")), dict(kp=1.0, kd=True)])
def test_invalid_gains_raise(bad):
    with pytest.raises(ValueError, match="PidGains"):
        PidGains(**bad)


# -- IOL ------------------------------------------------------------------------------------------------
def _fd_hand_acceleration(q, qd, qdd, h=1e-4):
    """J qdd + Jdot qd by a central second difference of the closed-form FK along q + qd s + qdd s^2 / 2."""
    path = [hand_position(PAPER_ROBOT, q + qd * s + 0.5 * qdd * s * s) for s in (-h, 0.0, h)]
    return (path[0] - 2 * path[1] + path[2]) / h**2


def test_iol_linearizes_the_hand_error_dynamics(paper_model, rng):
    """With the exact model, u_task applied to the plant gives yddot = v (the plant's own accelerations,
    the hand's acceleration from closed-form kinematics)."""
    plant = make_swing_plant(PAPER_ROBOT)
    ctx = plant.CreateDefaultContext()
    params = IolParams(kp=(80.0, 120.0), kd=(15.0, 25.0), singular_value_ratio=0.0)
    checked = 0
    for _ in range(20):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 3), rng.uniform(-2, 2, 3)])
        p_d, pdot_d, pddot_d = rng.normal(size=2) * 0.3, rng.normal(size=2), rng.normal(size=2) * 3
        terms = iol_law(paper_model, params, x, p_d, pdot_d, pddot_d)
        s = np.linalg.svd(terms.A, compute_uv=False)
        if s[1] / s[0] < 1e-2:
            continue  # too close to a singular A for a meaningful finite-difference check
        plant.SetPositionsAndVelocities(ctx, x)
        plant.get_actuation_input_port().FixValue(ctx, terms.u_task)
        qdd = plant.get_generalized_acceleration_output_port().Eval(ctx)
        yddot = pddot_d - _fd_hand_acceleration(x[:3], x[3:], qdd)
        # v from the definition, with closed-form kinematics: y = p_d - FK(q), ydot = pdot_d - d/dt FK.
        y = p_d - hand_position(PAPER_ROBOT, x[:3])
        h = 1e-6
        ydot = pdot_d - (
            hand_position(PAPER_ROBOT, x[:3] + h * x[3:]) - hand_position(PAPER_ROBOT, x[:3] - h * x[3:])
        ) / (2 * h)
        v = -np.array([80.0, 120.0]) * y - np.array([15.0, 25.0]) * ydot
        np.testing.assert_allclose(yddot, v, atol=2e-3 * (1 + np.abs(v).max()))
        checked += 1
    assert checked >= 10


def test_iol_closed_loop_follows_the_linear_error_dynamics(paper_model):
    """u_task alone (continuous, exact model) drives the hand to a fixed target from an initial error: y(t)
    is the critically damped solution (y0 (1 + w t) + ydot0 t) e^{-w t} of yddot = -w^2 y - 2 w ydot.

    (Only the output is linearized: the zero dynamics, the body spinning between the arms, are unstable
    under u_task alone, so the window ends at 0.12 s, before they reach a singular configuration.)"""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.trajectories import PiecewisePolynomial

    from brach_drake.model import add_swing_robot

    w = 20.0
    q_target = np.array([-0.4, 0.1, -4.0])
    p_target = hand_position(PAPER_ROBOT, q_target)

    def hold(value):
        return PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([value, value]))

    ref = ReferenceTrajectories(
        hold(q_target),
        hold(np.zeros(3)),
        hold(np.zeros(2)),
        hold(p_target),
        hold(np.zeros(2)),
        hold(np.zeros(2)),
        p_target,
    )
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    src = builder.AddSystem(SwingReference(ref))
    builder.Connect(builder.AddSystem(SwingClock()).get_output_port(), src.GetInputPort("swing_clock"))
    iol = builder.AddSystem(TaskSpaceIol(paper_model, IolParams(w * w, 2 * w, singular_value_ratio=0.0)))
    builder.Connect(plant.get_state_output_port(), iol.GetInputPort("state"))
    for name in ("p_desired", "pdot_desired", "pddot_desired"):
        builder.Connect(src.GetOutputPort(name), iol.GetInputPort(name))
    builder.Connect(iol.GetOutputPort("u_task"), plant.get_actuation_input_port())
    log = LogVectorOutput(iol.GetOutputPort("hand_error"), builder, 0.01)
    sim = Simulator(builder.Build())
    x0 = np.concatenate([q_target + [0.05, 0.0, 0.0], [0.0, 0.3, -0.3]])
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), x0)
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    sim.AdvanceTo(0.12)
    data = log.FindLog(sim.get_context())
    t, y = data.sample_times(), data.data().T
    y0 = p_target - hand_position(PAPER_ROBOT, x0[:3])
    ydot0 = -paper_model.hand_jacobian(x0[:3]) @ x0[3:]
    expected = np.outer((1 + w * t) * np.exp(-w * t), y0) + np.outer(t * np.exp(-w * t), ydot0)
    assert np.linalg.norm(y0) > 0.02 and np.linalg.norm(y[-1]) < 0.4 * np.linalg.norm(y0)
    np.testing.assert_allclose(y, expected, atol=1e-6)


def test_damped_inverse_is_exact_when_well_conditioned_and_bounded_near_singular():
    A = np.array([[2.0, 0.5], [0.3, 1.0]])
    inv, lam = damped_inverse(A, 0.1)
    assert lam == 0.0
    np.testing.assert_allclose(inv @ A, np.eye(2), atol=1e-12)
    S = np.array([[1.0, 2.0], [0.5, 1.0 + 1e-6]])  # nearly singular
    inv, lam = damped_inverse(S, 0.1)
    smax = np.linalg.svd(S, compute_uv=False)[0]
    assert lam > 0 and np.linalg.norm(inv, 2) <= 1.0 / (0.1 * smax) + 1e-9
    with pytest.raises(ValueError, match="singular_value_ratio"):
        IolParams(singular_value_ratio=1.5)
    with pytest.raises(ValueError, match="kp"):
        IolParams(kp=0.0)


# -- reference -----------------------------------------------------------------------------------------
def test_reference_matches_plan_and_clamps(paper_plan, paper_model):
    ref = ReferenceTrajectories.from_plan(paper_plan)
    for i in (0, 77, 150, 300):
        r = ref.at(paper_plan.t[i])
        np.testing.assert_allclose(r["q"], paper_plan.x[i, :3], atol=1e-12)
        np.testing.assert_allclose(r["p"], hand_position(PAPER_ROBOT, paper_plan.x[i, :3]), atol=1e-9)
    T = ref.duration_s
    after = ref.at(T + 0.3)
    np.testing.assert_allclose(after["q"], paper_plan.x[-1, :3])
    np.testing.assert_allclose(after["p"], ref.at(T)["p"])
    assert not after["v"].any() and not after["pdot"].any() and not after["pddot"].any()


# -- tracked swings --------------------------------------------------------------------------------------
def test_tracked_swing_lands_on_the_bar(paper_plan):
    """No disturbance: the paper's robot under u_config + u_task ends within 1 cm of the next bar."""
    r = simulate_tracked_swing(
        PAPER_ROBOT, paper_plan, TrackedSwingOptions("pid_iol", SwingControllerOptions(alpha=1.0))
    )
    assert r.t[-1] == pytest.approx(paper_plan.duration_s, abs=1e-9)
    assert r.final_bar_distance_m < 0.01
    assert np.abs(r.u).max() <= CascadedPidParams().torque_limit_nm + 1e-12
    # Along the plan the IOL term reproduces the plan's feedforward (both invert the same model).
    mid = (r.t > 0.05) & (r.t < 0.2)
    u_ff = np.array([paper_plan.u_desired().value(t).ravel() for t in r.t[mid]])
    np.testing.assert_allclose(r.u_task[mid], u_ff, atol=0.06)


def test_disturbance_experiment_u_task_reduces_the_error(disturbance_results):
    cfg, task = disturbance_results["config_only"], disturbance_results["config_plus_task"]
    limit = disturbance_results["experiment"].pid_params.torque_limit_nm
    assert disturbance_results["plan"].duration_s == pytest.approx(1.195, abs=0.01)
    # The push displaces the hand by many centimetres in both runs.
    assert cfg.max_error_m > 0.1 and task.max_error_m > 0.05
    assert task.max_error_m < 0.9 * cfg.max_error_m
    assert task.final_error_m <= 0.01
    assert task.final_error_m < 0.5 * cfg.final_error_m
    for r in (cfg, task):
        assert np.abs(r.u).max() <= limit + 1e-12
    # Without the push the same controller lands on the plan.
    exp = disturbance_results["experiment"]
    clean = simulate_tracked_swing(
        DISTURBANCE_ROBOT,
        disturbance_results["plan"],
        TrackedSwingOptions("pid_iol", SwingControllerOptions(exp.pid_params, exp.iol_params, alpha=1.0)),
    )
    assert clean.max_error_m < 0.02


# -- build-time checks ---------------------------------------------------------------------------------
def _builder_with_plant():
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    from brach_drake.model import add_swing_robot

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    return builder, plant


def test_misconnected_or_invalid_controller_raises_at_build_time(paper_model, passive_reference):
    builder, plant = _builder_with_plant()
    state = plant.get_state_output_port()
    clock = builder.AddSystem(SwingClock()).get_output_port()
    ref = passive_reference

    def add(name="pid", x_hat=state, swing_clock=clock, model=paper_model, options=None):
        return add_swing_controller(builder, name, [ref], x_hat, swing_clock, model, options)

    with pytest.raises(ValueError, match="size 3"):
        add(x_hat=builder.AddSystem(ConstantVectorSource(np.zeros(3))).get_output_port())
    with pytest.raises(ValueError, match="swing_clock must be a pydrake OutputPort"):
        add(swing_clock=plant.get_actuation_input_port())
    with pytest.raises(ValueError, match="swing_clock.*size 6"):
        add(swing_clock=state)
    with pytest.raises(ValueError, match="alpha"):
        SwingControllerOptions(alpha=-0.5)
    # an alpha is the weight of u_task: only 'pid_iol' takes one, the others refuse it by name
    for name in ("pid", "tvlqr", "mpc"):
        with pytest.raises(ValueError, match=f"alpha = 0.5 is the weight of u_task.*controller '{name}'"):
            add(name=name, options=SwingControllerOptions(alpha=0.5))
        with pytest.raises(ValueError, match=f"controller '{name}' does not use it"):
            TrackedSwingOptions(name, SwingControllerOptions(alpha=0.5))
    with pytest.raises(ValueError, match="controller_model"):
        add(model=PAPER_ROBOT)
    with pytest.raises(ValueError, match="options"):
        add(options=CascadedPidParams())
    with pytest.raises(ValueError, match="SwingControllerOptions.pid"):
        SwingControllerOptions(pid=PidGains(1.0))
    other, other_plant = _builder_with_plant()
    with pytest.raises(ValueError, match="not in this builder"):
        add(x_hat=other_plant.get_state_output_port())
    with pytest.raises(ValueError, match=r"unknown controller 'lqr'; choose one of pid, pid_iol, tvlqr, mpc"):
        add(name="lqr")
    with pytest.raises(ValueError, match="SwingPlan or ReferenceTrajectories"):
        add_swing_controller(builder, "pid", [object()], state, clock, paper_model)
    # a valid call adds the reference, the PID (and the IOL for pid_iol) and exposes u
    ctrl = add(name="pid_iol")
    assert ctrl.u.size() == 2 and set(ctrl.systems) == {"reference", "pid", "iol", "alpha"}


def test_controller_model_mismatch_is_used(passive_reference):
    """The IOL uses its own model: a 20 % heavier controller model commands different torques."""
    x = passive_reference.x0
    r = passive_reference.at(0.1)
    a = iol_law(SwingModel(PAPER_ROBOT), IolParams(), x, r["p"], r["pdot"], r["pddot"]).u_task
    heavy = PAPER_ROBOT.replace(body_mass_kg=PAPER_ROBOT.body_mass_kg * 1.2)
    b = iol_law(SwingModel(heavy), IolParams(), x, r["p"], r["pdot"], r["pddot"]).u_task
    assert np.linalg.norm(a - b) > 1e-3
