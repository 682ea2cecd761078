"""The swing model against an independent closed-form Lagrangian derivation of the planar three-link chain.

Reference derivation (docs/model.md conventions, written here without the plant):

* u(phi) = (sin phi, -cos phi), u'(phi) = (cos phi, sin phi), u'' = -u. Absolute link angles
  phi = A q with A = [[1, 0, 0], [1, 1, 0], [1, 1, 1]] (holding arm, body, swing arm).
* Link COMs (midpoints), holding bar at the origin: r_i = sum_k c_ik u(phi_k) with
  c = [[L/2, 0, 0], [L, Lb/2, 0], [L, 0, -L/2]].
* T = 1/2 sum_i (m_i |r_i'|^2 + I_i w_i^2), I_i the in-plane moment about the COM, w = phi'.
  |r_i'|^2 = sum_kl c_ik c_il cos(phi_k - phi_l) w_k w_l, so T = 1/2 w^T H w with
  H_kl = D_kl cos(phi_k - phi_l) + delta_kl I_k and D = c^T diag(m) c.
* Lagrange in phi: H w' + h = Q_phi with h_k = sum_l D_kl sin(phi_k - phi_l) w_l^2.
* V = -g sum_i m_i sum_k c_ik cos(phi_k), so dV/dphi_k = g sin(phi_k) sum_i m_i c_ik.
* Back to q (phi'' = A q'', Q_q = A^T Q_phi): M = A^T H A, C = A^T h(phi, A q'), G = A^T dV/dphi.
* Swing hand p = L u(phi_1) - L u(phi_3); J = [L u'(phi_1), 0, -L u'(phi_3)] A;
  Jdot v = -L u(phi_1) w_1^2 + L u(phi_3) w_3^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from brach_drake.kinematics import swing_configurations
from brach_drake.model import (
    B_ACTUATION,
    SwingModel,
    build_swing_diagram,
    free_fall_time,
    simulate_passive_swing,
)
from brach_drake.params import DISTURBANCE_ROBOT, GRAVITY_MPS2, PAPER_ROBOT, RobotParams

A = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
TOL = 1e-9


def _u(phi):
    return np.array([np.sin(phi), -np.cos(phi)])


def _du(phi):
    return np.array([np.cos(phi), np.sin(phi)])


@dataclass(frozen=True)
class ClosedFormChain:
    """The planar three-link swing model from its Lagrangian (see the module docstring)."""

    params: RobotParams

    @property
    def _m(self):
        p = self.params
        return np.array([p.arm_mass_kg, p.body_mass_kg, p.arm_mass_kg])

    @property
    def _c(self):
        L, Lb = self.params.arm_length_m, self.params.body_length_m
        return np.array([[L / 2, 0.0, 0.0], [L, Lb / 2, 0.0], [L, 0.0, -L / 2]])

    @property
    def _inertia(self):
        p = self.params
        return np.array([p.arm_inertia_inplane_kgm2, p.body_inertia_inplane_kgm2, p.arm_inertia_inplane_kgm2])

    @property
    def _D(self):
        return self._c.T @ np.diag(self._m) @ self._c

    def mass_matrix(self, q):
        phi = A @ q
        H = self._D * np.cos(phi[:, None] - phi[None, :]) + np.diag(self._inertia)
        return A.T @ H @ A

    def bias(self, q, v):
        phi, w = A @ q, A @ v
        h = (self._D * np.sin(phi[:, None] - phi[None, :])) @ (w**2)
        return A.T @ h

    def gravity(self, q):
        phi = A @ q
        return A.T @ (GRAVITY_MPS2 * np.sin(phi) * (self._m @ self._c))

    def potential(self, q):
        return -GRAVITY_MPS2 * self._m @ (self._c @ np.cos(A @ q))

    def energy(self, x):
        q, v = x[:3], x[3:]
        return 0.5 * v @ self.mass_matrix(q) @ v + self.potential(q)

    def hand_position(self, q):
        phi, L = A @ q, self.params.arm_length_m
        return L * _u(phi[0]) - L * _u(phi[2])

    def hand_jacobian(self, q):
        phi, L = A @ q, self.params.arm_length_m
        return np.column_stack([L * _du(phi[0]), np.zeros(2), -L * _du(phi[2])]) @ A

    def hand_jacobian_dot_times_v(self, q, v):
        phi, w, L = A @ q, A @ v, self.params.arm_length_m
        return -L * _u(phi[0]) * w[0] ** 2 + L * _u(phi[2]) * w[2] ** 2

    def xdot(self, x, u=None):
        q, v = x[:3], x[3:]
        u = np.zeros(2) if u is None else u
        qdd = np.linalg.solve(self.mass_matrix(q), B_ACTUATION @ u - self.bias(q, v) - self.gravity(q))
        return np.concatenate([v, qdd])


def _christoffel_bias(ref: ClosedFormChain, q, v, h=1e-6):
    """C(q, v) = sum_jk Gamma_ijk v_j v_k from (numerically differentiated) closed-form M: a check of the
    reference's own C, with dM/dq by central differences."""
    dM = np.stack([(ref.mass_matrix(q + h * e) - ref.mass_matrix(q - h * e)) / (2 * h) for e in np.eye(3)])
    # dM[k, i, j] = dM_ij / dq_k
    gamma = 0.5 * (np.einsum("kij->ijk", dM) + np.einsum("jik->ijk", dM) - np.einsum("ijk->ijk", dM))
    return np.einsum("ijk,j,k->i", gamma, v, v)


def _random_states(rng, n):
    q = rng.uniform(-np.pi, np.pi, size=(n, 3)) * 2.0  # beyond one turn too
    v = rng.uniform(-4.0, 4.0, size=(n, 3))
    return q, v


PARAMS = [
    PAPER_ROBOT,
    DISTURBANCE_ROBOT,
    # Unequal, non-cuboid numbers so that no coincidence can hide a swapped term.
    PAPER_ROBOT.replace(
        arm_length_m=0.41,
        body_length_m=0.23,
        arm_mass_kg=0.7,
        body_mass_kg=1.3,
        arm_inertia_inplane_kgm2=0.011,
        body_inertia_inplane_kgm2=0.004,
        body_inertia_axial_kgm2=0.002,
        name="odd",
    ),
]


@pytest.fixture(scope="module", params=PARAMS, ids=lambda p: p.name)
def model_and_reference(request):
    return SwingModel(request.param), ClosedFormChain(request.param)


def test_reference_bias_matches_its_christoffel_symbols(rng):
    ref = ClosedFormChain(PAPER_ROBOT)
    for q, v in zip(*_random_states(rng, 5), strict=True):
        np.testing.assert_allclose(ref.bias(q, v), _christoffel_bias(ref, q, v), atol=1e-7)


def test_mass_matrix_matches_closed_form_and_is_spd(model_and_reference, rng):
    model, ref = model_and_reference
    for q, _ in zip(*_random_states(rng, 20), strict=True):
        M = model.mass_matrix(q)
        np.testing.assert_allclose(M, ref.mass_matrix(q), rtol=TOL, atol=TOL)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0


def test_bias_and_gravity_match_closed_form(model_and_reference, rng):
    model, ref = model_and_reference
    for q, v in zip(*_random_states(rng, 20), strict=True):
        np.testing.assert_allclose(model.bias(q, v), ref.bias(q, v), rtol=TOL, atol=TOL)
        np.testing.assert_allclose(model.gravity(q), ref.gravity(q), rtol=TOL, atol=TOL)
        np.testing.assert_allclose(model.energy(np.r_[q, v]), ref.energy(np.r_[q, v]), rtol=TOL, atol=TOL)


def test_hand_kinematics_match_closed_form(model_and_reference, rng):
    model, ref = model_and_reference
    for q, v in zip(*_random_states(rng, 20), strict=True):
        np.testing.assert_allclose(model.hand_position(q), ref.hand_position(q), rtol=TOL, atol=TOL)
        np.testing.assert_allclose(model.hand_jacobian(q), ref.hand_jacobian(q), rtol=TOL, atol=TOL)
        np.testing.assert_allclose(
            model.hand_jacobian_dot_times_v(q, v), ref.hand_jacobian_dot_times_v(q, v), rtol=TOL, atol=TOL
        )


def test_accelerations_match_closed_form(model_and_reference, rng):
    model, ref = model_and_reference
    for q, v in zip(*_random_states(rng, 10), strict=True):
        u = rng.uniform(-3.0, 3.0, size=2)
        np.testing.assert_allclose(
            model.dynamics(np.r_[q, v], u), ref.xdot(np.r_[q, v], u), rtol=1e-8, atol=1e-8
        )


def test_the_comparison_can_fail(rng):
    """The tolerance is far below the effect of each convention the reference encodes."""
    model = SwingModel(PAPER_ROBOT)
    q, v = _random_states(rng, 1)
    q, v = q[0], v[0]
    p = PAPER_ROBOT
    # The table's Z value taken as the in-plane moment (the other reading of the paper's table).
    wrong_axis = ClosedFormChain(p.replace(arm_inertia_inplane_kgm2=p.arm_inertia_axial_kgm2))
    assert np.abs(model.mass_matrix(q) - wrong_axis.mass_matrix(q)).max() > 1e3 * TOL
    wrong_body = ClosedFormChain(p.replace(body_length_m=1.01 * p.body_length_m))
    assert np.abs(model.gravity(q) - wrong_body.gravity(q)).max() > 1e3 * TOL
    assert np.abs(model.bias(q, v) - wrong_body.bias(q, v)).max() > 1e3 * TOL
    # A sign flip of the swing arm's rotation (joint about +Y instead of -Y) moves the hand.
    q_flipped = q * np.array([1.0, 1.0, -1.0])
    assert np.abs(model.hand_position(q) - ClosedFormChain(p).hand_position(q_flipped)).max() > 1e-3


def test_holding_hand_is_pinned_at_the_bar(paper_model, rng):
    plant = paper_model.plant
    context = plant.CreateDefaultContext()
    for q, _ in zip(*_random_states(rng, 5), strict=True):
        plant.SetPositions(context, q)
        p = plant.CalcPointsPositions(
            context, plant.GetFrameByName("hand_left"), np.zeros(3), plant.world_frame()
        )
        np.testing.assert_allclose(p[:, 0], 0.0, atol=1e-14)


def test_dynamics_jacobians_match_central_differences(paper_model, rng):
    for _ in range(4):
        x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3.0, 3.0, 3)]
        u = rng.uniform(-2.0, 2.0, 2)
        fx, fu = paper_model.dynamics_jacobians(x, u)
        assert fx.shape == (6, 6) and fu.shape == (6, 2)
        h = 1e-6
        fx_fd = np.column_stack(
            [
                (paper_model.dynamics(x + h * e, u) - paper_model.dynamics(x - h * e, u)) / (2 * h)
                for e in np.eye(6)
            ]
        )
        fu_fd = np.column_stack(
            [
                (paper_model.dynamics(x, u + h * e) - paper_model.dynamics(x, u - h * e)) / (2 * h)
                for e in np.eye(2)
            ]
        )
        np.testing.assert_allclose(fx, fx_fd, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(fu, fu_fd, rtol=1e-6, atol=1e-6)
        # The kinematic rows are exact: d qdot / d v = I, d qdot / d (q, u) = 0.
        np.testing.assert_array_equal(fx[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))
        np.testing.assert_array_equal(fu[:3], 0.0)


def test_autodiff_values_equal_double_values(paper_model, rng):
    from pydrake.all import InitializeAutoDiff

    x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3.0, 3.0, 3)]
    u = rng.uniform(-2.0, 2.0, 2)
    x_ad = InitializeAutoDiff(x).ravel()
    f_ad = paper_model.dynamics(x_ad, u)
    np.testing.assert_allclose(
        [fi.value() for fi in f_ad], paper_model.dynamics(x, u), rtol=1e-12, atol=1e-12
    )
    M_ad = paper_model.mass_matrix(x_ad[:3])
    np.testing.assert_allclose(
        np.vectorize(lambda a: a.value())(M_ad), paper_model.mass_matrix(x[:3]), atol=1e-14
    )


def test_passive_swing_conserves_energy_and_keeps_m_spd(paper_model):
    q0, _ = swing_configurations(PAPER_ROBOT, 0.4)
    swing = simulate_passive_swing(paper_model, q0, duration_s=1.5, dt_s=5e-3)
    energy = np.array([paper_model.energy(x) for x in swing.x])
    scale = PAPER_ROBOT.total_mass_kg * GRAVITY_MPS2 * PAPER_ROBOT.arm_length_m  # ~8.7 J
    assert np.abs(energy - energy[0]).max() < 1e-8 * scale  # measured: 8e-11 J
    # The swing is far from trivial: the energy moves between potential and kinetic.
    kinetic = np.array([0.5 * x[3:] @ paper_model.mass_matrix(x[:3]) @ x[3:] for x in swing.x])
    assert kinetic.max() > 0.1 * scale
    for x in swing.x[::10]:
        assert np.linalg.eigvalsh(paper_model.mass_matrix(x[:3])).min() > 0.0
    np.testing.assert_allclose(swing.x[0], np.r_[q0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(swing.hand[0], [-0.4, 0.0], atol=1e-12)


def test_passive_swing_matches_independent_integration(paper_model):
    """Drake's passive swing against scipy integrating the closed-form equations of motion."""
    q0, _ = swing_configurations(PAPER_ROBOT, 0.3)
    swing = simulate_passive_swing(paper_model, q0, duration_s=0.6, dt_s=0.01)
    ref = ClosedFormChain(PAPER_ROBOT)
    sol = solve_ivp(
        lambda t, x: ref.xdot(x),
        (0.0, 0.6),
        np.r_[q0, np.zeros(3)],
        method="DOP853",
        t_eval=swing.t,
        rtol=1e-11,
        atol=1e-12,
    )
    np.testing.assert_allclose(swing.x, sol.y.T, atol=1e-6)


def _reference_free_fall_time(params: RobotParams, spacing: float) -> float:
    """First instant after release at which the hand's vertical velocity turns from down to up (scipy event
    on the closed-form model)."""
    ref = ClosedFormChain(params)
    q0, _ = swing_configurations(params, spacing)

    def hand_zdot(t, x):
        return (ref.hand_jacobian(x[:3]) @ x[3:])[1]

    hand_zdot.terminal, hand_zdot.direction = True, 1.0
    sol = solve_ivp(
        lambda t, x: ref.xdot(x),
        (0.0, 5.0),
        np.r_[q0, np.zeros(3)],
        method="DOP853",
        events=hand_zdot,
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    (t_event,) = sol.t_events[0]
    # The event is a minimum of hand height: lower than just before and just after.
    z = [ref.hand_position(sol.sol(t)[:3])[1] for t in (t_event - 0.01, t_event, t_event + 0.01)]
    assert z[1] < z[0] and z[1] < z[2]
    return float(t_event)


@pytest.mark.parametrize(
    ("params", "spacing", "expected_s"),
    [
        (PAPER_ROBOT, 0.3, 0.3249),  # docs/model.md
        (PAPER_ROBOT, 0.4, 0.3101),
        (DISTURBANCE_ROBOT, 1.3, 0.5973),
    ],
    ids=["paper-0.3", "paper-0.4", "disturbance-1.3"],
)
def test_free_fall_time_matches_independent_event(
    params, spacing, expected_s, paper_model, disturbance_model
):
    model = paper_model if params is PAPER_ROBOT else disturbance_model
    t_ff = free_fall_time(params, spacing, model=model)
    assert t_ff == pytest.approx(_reference_free_fall_time(params, spacing), abs=2e-6)
    assert t_ff == pytest.approx(expected_s, abs=1e-4)


def test_free_fall_time_is_near_the_papers_swing_time():
    # Paper, Sec. V: "the swing time is chosen to be T = 0.66 s" for 0.4 m; T = 2 T_freefall (Sec. VI).
    T = 2.0 * free_fall_time(PAPER_ROBOT, 0.4)
    assert abs(T - 0.66) / 0.66 < 0.07


def test_input_validation(paper_model):
    with pytest.raises(ValueError, match=r"q must have shape \(3,\)"):
        paper_model.mass_matrix(np.zeros(2))
    with pytest.raises(ValueError, match=r"v must have shape \(3,\)"):
        paper_model.bias(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match=r"x must have shape \(6,\) and u shape \(2,\)"):
        paper_model.dynamics(np.zeros(6), np.zeros(3))
    with pytest.raises(ValueError, match="both must be > 0"):
        simulate_passive_swing(paper_model, np.zeros(3), duration_s=-1.0)
    with pytest.raises(ValueError, match="Reachable distances"):
        free_fall_time(PAPER_ROBOT, 0.7, model=paper_model)


def test_swing_diagram_ports_and_passive_motion():
    from pydrake.all import Simulator

    diagram, plant, scene_graph = build_swing_diagram(PAPER_ROBOT)
    assert diagram.GetInputPort("u").size() == 2
    assert diagram.GetOutputPort("state").size() == 6
    assert scene_graph.model_inspector().num_frames() > 1 and plant.num_positions() == 3
    context = diagram.CreateDefaultContext()
    q0, _ = swing_configurations(PAPER_ROBOT, 0.4)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    diagram.GetInputPort("u").FixValue(context, np.zeros(2))
    simulator = Simulator(diagram, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.AdvanceTo(0.2)
    x_diagram = diagram.GetOutputPort("state").Eval(context)
    swing = simulate_passive_swing(SwingModel(PAPER_ROBOT), q0, duration_s=0.2, dt_s=0.2)
    np.testing.assert_allclose(x_diagram, swing.x[-1], atol=1e-7)
