"""The simulator's fast path equals its reference: the compiled law rollout of the catch prediction
(:func:`~brach_drake.control.catch.law_approach`) against :func:`~brach_drake.control.catch.predict_approach`
stepping the Python law (:meth:`~brach_drake.control.tvlqr.GainSchedule.torque`); the MPC's compiled
prediction and warm start (:func:`~brach_drake.control.mpc.law_rollout`) against the same law stepped in
Python; the pushes switched by events against a force computed from the time at every integrator stage."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ExternallyAppliedSpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from brach_drake.control.catch import law_approach, predict_approach
from brach_drake.control.mpc import closed_loop_warm_start, law_rollout, law_rollout_reference
from brach_drake.control.tvlqr import GainSchedule
from brach_drake.disturbance import Push, SpatialForceDisturbance, perturbed_robot
from brach_drake.layout import SWING_STATE
from brach_drake.model import add_swing_robot
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import EulerSwingDynamics, plan_swing
from brach_drake.symbolic_dynamics import compiled_swing_dynamics


@pytest.fixture(scope="module")
def schedule():
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    return plan, GainSchedule.of(plan)


def _reference(params, bar, schedule, x_hat, t_s, limit_nm, horizon_s):
    tau, d, _ = predict_approach(
        params, bar, x_hat, lambda tau, x: schedule.torque(t_s + tau, x, limit_nm), horizon_s, step_s=2e-3
    )
    return t_s + tau, d


@pytest.mark.parametrize("limit_nm", [1.2, 0.2])  # 0.2 N m: the law saturates
def test_compiled_law_approach_equals_the_python_law(schedule, rng, limit_nm):
    plan, sched = schedule
    params = perturbed_robot(PAPER_ROBOT, 3, 0.1)  # a controller model other than the plan's
    T = plan.duration_s
    for t_s in (0.3 * T, T - 0.1, T - 0.01, T + 0.05):  # mid-swing, near the end, past the last knot
        x_hat = sched.reference(t_s)[0] + rng.normal(0.0, [0.02] * 3 + [0.2] * 3)
        got = law_approach(params, plan.target_bar, sched, x_hat, t_s, limit_nm, (t_s, 0.0), 0.25)
        want = _reference(params, plan.target_bar, sched, x_hat, t_s, limit_nm, 0.25)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_the_comparison_can_fail(schedule, rng):
    """A different law (another torque limit) moves the predicted approach: the comparison above sees it."""
    plan, sched = schedule
    t_s = plan.duration_s - 0.1
    x_hat = sched.reference(t_s)[0] + rng.normal(0.0, [0.02] * 3 + [0.2] * 3)
    got = law_approach(PAPER_ROBOT, plan.target_bar, sched, x_hat, t_s, 1.2, (t_s, 0.0), 0.25)
    other = _reference(PAPER_ROBOT, plan.target_bar, sched, x_hat, t_s, 0.6, 0.25)
    assert np.max(np.abs(np.subtract(got, other))) > 1e-6


def test_far_approach_reports_the_plan(schedule):
    plan, sched = schedule
    planned = (plan.duration_s, 0.001)
    assert law_approach(PAPER_ROBOT, plan.target_bar, sched, plan.x[0], 0.0, 1.2, planned, 0.25) == planned


@pytest.mark.parametrize("scheme", ["semi_implicit", "explicit"])
@pytest.mark.parametrize("limit_nm", [1.2, 0.2])
def test_compiled_law_rollout_equals_the_python_law(schedule, rng, scheme, limit_nm):
    """The MPC's rollout kernel against GainSchedule.torque and EulerSwingDynamics.step, one step at a time,
    from before the first knot to past the last, with and without a bias on the state the law sees."""
    plan, sched = schedule
    params = perturbed_robot(PAPER_ROBOT, 5, 0.1)
    dt = 0.005
    python = EulerSwingDynamics(params, dt, derivatives="autodiff", scheme=scheme)
    compiled = EulerSwingDynamics(params, dt, scheme=scheme)
    times = np.sort(rng.uniform(-0.05, plan.duration_s + 0.1, 60))
    for bias in (0.0, SWING_STATE.zeros(q1=0.01)):
        x0 = plan.x[0] + rng.normal(0.0, [0.02] * 3 + [0.2] * 3)
        u, x = law_rollout(compiled_swing_dynamics(params), dt, scheme == "semi_implicit", sched, x0, times,
                           limit_nm, bias)
        # the same law and steps in Python, with the compiled step (bit for bit the kernel's Euler step)
        u_py, x_py = law_rollout_reference(compiled.step, sched, x0, times, limit_nm, bias)
        np.testing.assert_allclose(u, u_py, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x, x_py, rtol=0, atol=1e-12)
        # and with Drake's MultibodyPlant for the accelerations (an independent model evaluation)
        u_ad, x_ad = law_rollout_reference(python.step, sched, x0, times, limit_nm, bias)
        np.testing.assert_allclose(x, x_ad, rtol=0, atol=1e-9)
        if limit_nm < 1.0:
            assert np.abs(u).max() == pytest.approx(limit_nm)  # the law saturated


def test_warm_start_of_a_diverging_rollout_is_none(schedule):
    plan, sched = schedule
    t = plan.t[: len(plan.t) // 2]
    wild = plan.x[0] + SWING_STATE.zeros(v1=1e200)
    for derivatives in ("symbolic", "autodiff"):
        dyn = EulerSwingDynamics(PAPER_ROBOT, float(plan.t[1] - plan.t[0]), derivatives=derivatives)
        assert closed_loop_warm_start(dyn, sched, wild, t, 1.2) is None
        assert closed_loop_warm_start(dyn, sched, plan.x[0], t, 1.2) is not None


class _TimedPushes(LeafSystem):
    """The reference: the pushes active at the context's time, computed at every evaluation."""

    def __init__(self, pushes, forces):
        super().__init__()
        def calc(context, output):
            t = context.get_time()
            output.set_value([f for p, f in zip(pushes, forces, strict=True) if p.active(t)])

        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: Value[list[ExternallyAppliedSpatialForce]](), calc,
            prerequisites_of_calc={self.time_ticket()},
        )


def _pushed_swing(pushes, reference: bool) -> np.ndarray:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_swing_robot(plant, PAPER_ROBOT)
    plant.Finalize()
    if reference:  # each push at the swing hand's gripper centre, built here
        forces = []
        for p in pushes:
            f = ExternallyAppliedSpatialForce()
            f.body_index = plant.GetBodyByName("arm_right").index()
            f.p_BoBq_B = plant.GetFrameByName("hand_right").GetFixedPoseInBodyFrame().translation()
            f.F_Bq_W = SpatialForce(np.zeros(3), np.array(p.force_n))
            forces.append(f)
        dist = builder.AddSystem(_TimedPushes(pushes, forces))
    else:
        dist = builder.AddSystem(SpatialForceDisturbance(plant, pushes, switched=True))
    builder.Connect(dist.get_output_port(), plant.get_applied_spatial_force_input_port())
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(2)))
    builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), [0.3, 0.0, -np.pi + 0.3])
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(0.3)
    return plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(ctx))


def test_pushes_switched_by_events_equal_pushes_computed_from_the_time():
    """The passive swing under two overlapping pushes: the event-switched force (state) against the force
    from the time at every stage (the old law), both integrated to 1e-10; and a push 1 ms later moves the
    state by far more than their difference."""
    pushes = [Push(0.0531, 0.08, (4.0, 0.0, 1.0)), Push(0.1, 0.05, (0.0, 0.0, -3.0))]
    x_events = _pushed_swing(pushes, reference=False)
    x_time = _pushed_swing(pushes, reference=True)
    np.testing.assert_allclose(x_events, x_time, rtol=0, atol=1e-7)
    later = [Push(0.0541, 0.08, (4.0, 0.0, 1.0)), pushes[1]]
    assert np.abs(_pushed_swing(later, reference=False) - x_time).max() > 1e-4
