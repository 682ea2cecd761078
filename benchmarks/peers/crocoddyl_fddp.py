"""Peer 2 (optional): Crocoddyl's FDDP on the same problem, with the swing chain built in Pinocchio by hand.
Crocoddyl steps semi-implicitly (IntegratedActionModelEuler), so the comparison is with our semi-implicit
Euler; :func:`check_crocoddyl` checks its model, rollout and cost against ours."""

from __future__ import annotations

import importlib.metadata

import numpy as np

from brach_drake.params import GRAVITY_MPS2, RobotParams
from brach_drake.planning import EulerSwingDynamics
from brach_drake.symbolic_dynamics import SymbolicSwingDynamics

from .problem import SwingProblem, rollout

CROCODDYL_VERSIONS = {"crocoddyl": "3.2.1", "pin": "4.0.0"}


def crocoddyl_status() -> tuple[bool, str]:
    """(importable, message): Crocoddyl and Pinocchio at the versions of the ``bench`` extra."""
    try:
        import crocoddyl  # noqa: F401
        import pinocchio  # noqa: F401
    except ImportError as exc:
        return False, f"not installed ({exc}); pip install '.[bench]'"
    versions = {name: importlib.metadata.version(name) for name in CROCODDYL_VERSIONS}
    if versions != CROCODDYL_VERSIONS:
        return True, f"versions {versions} differ from the pinned {CROCODDYL_VERSIONS} (checked below)"
    return True, f"crocoddyl {versions['crocoddyl']}, pin {versions['pin']}"


def pinocchio_swing_model(params: RobotParams):
    """The swing chain in Pinocchio, by hand: three revolute joints about -Y (docs/model.md).

    The wrist is named ``root_joint``, so that Crocoddyl's ActuationModelFloatingBase leaves exactly it
    unactuated: tau = [0, u2, u3] = B u (the paper's B). Frames as in brach_drake.sdf: joint 1 at the
    holding hand (world origin), the shoulder L below it at q = 0; inertias from RobotParams (in-plane about
    the two axes normal to the link, axial about it).
    """
    import pinocchio as pin

    model = pin.Model()
    L, Lb = params.arm_length_m, params.body_length_m
    axis = np.array([0.0, -1.0, 0.0])

    def inertia(mass, com_z, inplane, axial):
        return pin.Inertia(mass, np.array([0.0, 0.0, com_z]), np.diag([inplane, inplane, axial]))

    wrist = model.addJoint(0, pin.JointModelRevoluteUnaligned(axis), pin.SE3.Identity(), "root_joint")
    model.appendBodyToJoint(wrist, inertia(params.arm_mass_kg, -L / 2, params.arm_inertia_inplane_kgm2,
                                           params.arm_inertia_axial_kgm2), pin.SE3.Identity())
    left = model.addJoint(wrist, pin.JointModelRevoluteUnaligned(axis),
                          pin.SE3(np.eye(3), np.array([0.0, 0.0, -L])), "shoulder_left")
    model.appendBodyToJoint(left, inertia(params.body_mass_kg, -Lb / 2, params.body_inertia_inplane_kgm2,
                                          params.body_inertia_axial_kgm2), pin.SE3.Identity())
    right = model.addJoint(left, pin.JointModelRevoluteUnaligned(axis), pin.SE3.Identity(), "shoulder_right")
    model.appendBodyToJoint(right, inertia(params.arm_mass_kg, L / 2, params.arm_inertia_inplane_kgm2,
                                           params.arm_inertia_axial_kgm2), pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY_MPS2]), np.zeros(3))
    return model


def crocoddyl_problem(problem: SwingProblem, nthreads: int = 1):
    """ShootingProblem with our cost: Crocoddyl's quadratic costs are (1/2) r^T W r and its running
    costs are multiplied by dt (its terminal model has dt = 0, unscaled), so W = 2 Q, 2 R, 2 Qf."""
    import crocoddyl

    c = problem.cost
    state = crocoddyl.StateMultibody(pinocchio_swing_model(problem.params))
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    nu = actuation.nu

    def weighted(residual, weights):
        return crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(weights), residual)

    running = crocoddyl.CostModelSum(state, nu)
    running.addCost("x", weighted(crocoddyl.ResidualModelState(state, c.x_ref, nu), 2.0 * np.diag(c.Q)), 1.0)
    running.addCost("u", weighted(crocoddyl.ResidualModelControl(state, nu), 2.0 * np.diag(c.R)), 1.0)
    terminal = crocoddyl.CostModelSum(state, nu)
    terminal.addCost("x", weighted(crocoddyl.ResidualModelState(state, c.x_goal, nu), 2.0 * np.diag(c.Qf)),
                     1.0)
    run_model = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, running), problem.dt_s)
    term_model = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, terminal), 0.0)
    shooting = crocoddyl.ShootingProblem(problem.x0, [run_model] * problem.num_steps, term_model)
    shooting.nthreads = nthreads
    return shooting, nu


def check_crocoddyl(problem: SwingProblem, u: np.ndarray, symbolic: SymbolicSwingDynamics) -> dict:
    """Crocoddyl's model against ours: ABA accelerations at random states, its rollout of our u against our
    semi-implicit rollout, its cost against our cost of the same trajectory."""
    import pinocchio as pin

    model = pinocchio_swing_model(problem.params)
    data = model.createData()
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    rng = np.random.default_rng(3)
    acc_err = 0.0
    for _ in range(200):
        q, v, tau = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-6, 6, 3), rng.uniform(-2, 2, 2)
        a = pin.aba(model, data, q, v, B @ tau)
        acc_err = max(acc_err, float(np.abs(a - np.array(symbolic.accelerations(q, v, tau))).max()))
    shooting, nu = crocoddyl_problem(problem)
    if nu != 2:
        return {"ok": False, "reason": f"actuation has nu = {nu}, expected 2"}
    xs = np.array(shooting.rollout(list(u)))
    semi = EulerSwingDynamics(problem.params, problem.dt_s, scheme="semi_implicit")
    x_semi = rollout(semi, problem.x0, u)
    x_explicit = rollout(EulerSwingDynamics(problem.params, problem.dt_s), problem.x0, u)
    cost_croc = float(shooting.calc(list(xs), list(u)))
    cost_ours = float(problem.cost.total(x_semi, u))
    rollout_err = float(np.abs(xs - x_semi).max())
    cost_rel = abs(cost_croc - cost_ours) / abs(cost_ours)
    ok = acc_err < 1e-9 and rollout_err < 1e-9 and cost_rel < 1e-9
    return {"ok": bool(ok), "max_acceleration_error": acc_err,
            "max_rollout_error_vs_semi_implicit": rollout_err,
            "max_rollout_difference_vs_explicit": float(np.abs(xs - x_explicit).max()),
            "cost_crocoddyl": cost_croc, "cost_ours_same_trajectory": cost_ours,
            "cost_relative_error": cost_rel}
