"""The free robot's closed-form model against Drake; flight invariants in a Drake simulation; the plastic
impact's invariants (momentum about the catch point, energy, hand at rest) against Drake's momentum."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.all import MultibodyPlant, Simulator

from brach_drake.hybrid import flight
from brach_drake.hybrid.impact import catch_reset, impact_energy_loss, plastic_impact, reroot
from brach_drake.hybrid.phases import RobotPhase
from brach_drake.kinematics import hand_position, swing_configurations
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, Ladder
from brach_drake.sdf import ROBOT_MODEL_NAME
from brach_drake.symbolic_dynamics import compiled_free_dynamics
from brach_drake.traverse.plant import add_robot_and_bars, reroot_state

P = PAPER_ROBOT
PRM = flight.model_vector(P)


@pytest.fixture(scope="module")
def free_plant():
    """A continuous Drake plant of the free robot, coordinates [x, z, q1, q2, q3] (the ladder plant's)."""
    plant = MultibodyPlant(time_step=0.0)
    add_robot_and_bars(plant, P, Ladder((0.3,)))
    plant.Finalize()
    return plant, plant.GetModelInstanceByName(ROBOT_MODEL_NAME)


def _drake_com_and_momentum(plant, robot, context, point=None):
    com = plant.CalcCenterOfMassPositionInWorld(context, [robot])
    about = com if point is None else np.array([point[0], 0.0, point[1]])
    h = plant.CalcSpatialMomentumInWorldAboutPoint(context, [robot], about).rotational()
    return com[[0, 2]], -h[1]  # our angles are counter-clockwise about -Y


def test_closed_form_free_dynamics_match_drake(free_plant):
    plant, robot = free_plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.normal(size=5), 2.0 * rng.normal(size=5)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        M, h = flight.terms(PRM, q, v)
        np.testing.assert_allclose(M, plant.CalcMassMatrix(context), atol=1e-12)
        np.testing.assert_allclose(
            h, plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context), atol=1e-11
        )
        hand = plant.CalcPointsPositions(context, plant.GetFrameByName("hand_right"), np.zeros(3),
                                         plant.world_frame())[[0, 2], 0]
        np.testing.assert_allclose(flight.hand_right(PRM, q), hand, atol=1e-14)
        com, H = _drake_com_and_momentum(plant, robot, context)
        np.testing.assert_allclose(flight.center_of_mass(P, q), com, atol=1e-14)
        assert flight.angular_momentum(P, np.r_[q, v]) == pytest.approx(H, rel=1e-12, abs=1e-14)
        # the pinned swing is the wrist-and-shoulders block: the swing model's closed form hand
        np.testing.assert_allclose(flight.hand_right(PRM, np.r_[0, 0, q[2:]]), hand_position(P, q[2:]),
                                   atol=1e-14)


@pytest.mark.parametrize("torque", ["zero", "shoulders"])
def test_simulated_flight_keeps_com_parabola_and_momentum_about_com(free_plant, torque):
    """Drake's error-controlled simulation of the free robot: the COM follows g t^2 / 2 and the angular
    momentum about it is constant, also while the shoulders push (internal torques)."""
    plant, robot = free_plant
    context = plant.CreateDefaultContext()
    q0, _ = swing_configurations(P, 0.4)
    x0 = np.r_[0.0, 0.0, q0, 0.8, 1.5, 2.0, -1.0, 3.0]
    plant.SetPositionsAndVelocities(context, x0)
    u = np.array([0.4, -0.3]) if torque == "shoulders" else np.zeros(2)
    plant.get_actuation_input_port().FixValue(context, u)
    com0, H0 = _drake_com_and_momentum(plant, robot, context)
    vcom0 = plant.CalcCenterOfMassTranslationalVelocityInWorld(context, [robot])[[0, 2]]
    sim = Simulator(plant, context)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    shape_moved = 0.0
    for t in np.linspace(0.05, 0.4, 8):
        sim.AdvanceTo(t)
        com, H = _drake_com_and_momentum(plant, robot, context)
        np.testing.assert_allclose(com, com0 + vcom0 * t + np.array([0.0, -0.5 * GRAVITY_MPS2 * t**2]),
                                   atol=1e-8)
        assert abs(H - H0) <= 1e-6 * abs(H0)
        shape_moved = max(shape_moved, abs(plant.GetPositions(context)[4] - q0[2]))
    assert shape_moved > 0.2  # the shape really changed: the test is not of a rigid body
    # the planner's RK4 rollout is a second method: it ends where Drake does
    N = 200
    phase = RobotPhase(PRM, False, N, np.inf, (0.1, 1.0), dynamics=compiled_free_dynamics(P))
    xs, _, ok = phase.rollout(x0, 0.4 / N, np.zeros((N + 1, 10)), np.tile(u, (N, 1)), np.zeros((N, 2)),
                              np.zeros((N, 2, 10)), np.zeros((N, 2)), 0.4 / N)
    assert ok
    np.testing.assert_allclose(xs[-1], plant.GetPositionsAndVelocities(context), rtol=1e-6, atol=1e-6)
    assert flight.angular_momentum(P, xs[-1]) == pytest.approx(H0, rel=1e-8)


def _arriving_state(rng):
    q0, qT = swing_configurations(P, 0.4)
    q = np.r_[rng.normal(scale=0.3, size=2), qT + rng.normal(scale=0.05, size=3)]
    return np.r_[q, rng.normal(size=5)]


def test_plastic_impact_conserves_momentum_about_the_catch_point_and_loses_energy(free_plant):
    plant, robot = free_plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = _arriving_state(rng)
        after = plastic_impact(P, x)
        catch_point = flight.hand_right(PRM, x[:5])
        np.testing.assert_allclose(after[:5], x[:5])  # an impact moves nothing
        np.testing.assert_allclose(flight.hand_right_jacobian(PRM, x[:5]) @ after[5:], 0.0, atol=1e-12)
        plant.SetPositionsAndVelocities(context, x)
        _, H_before = _drake_com_and_momentum(plant, robot, context, catch_point)
        plant.SetPositionsAndVelocities(context, after)
        _, H_after = _drake_com_and_momentum(plant, robot, context, catch_point)
        assert H_after == pytest.approx(H_before, rel=1e-10, abs=1e-12)
        loss = flight.energy(P, x) - flight.energy(P, after)
        assert loss >= 0.0 and loss == pytest.approx(impact_energy_loss(P, x), rel=1e-9)
        # with the other hand held as well, the bar behind pushes too: momentum about the catch point changes
        both = plastic_impact(P, x, both_hands=True)
        np.testing.assert_allclose(both[5:7], 0.0, atol=1e-12)
        plant.SetPositionsAndVelocities(context, both)
        assert abs(_drake_com_and_momentum(plant, robot, context, catch_point)[1] - H_before) > 1e-3


def test_catch_reset_conserves_momentum_about_the_new_bar():
    """Continuous brachiation's reset (impact, trailing hand lets go, roles swap) against the closed form:
    H about the new bar before = H after, the new holding hand at rest on the bar, energy not increased."""
    q0, qT = swing_configurations(P, 0.35)
    x_sw = np.r_[qT, 1.5, -2.0, 3.0]
    x_free = np.r_[0.0, 0.0, x_sw[:3], 0.0, 0.0, x_sw[3:]]
    bar = hand_position(P, qT)
    new_sw, new_bar = catch_reset(P, x_sw)
    np.testing.assert_allclose(new_bar, bar, atol=1e-14)
    new_free = np.r_[new_bar, new_sw[:3], 0.0, 0.0, new_sw[3:]]  # the new holding hand at rest
    # the new holding hand's free state is the rerooted impact: its base velocity is zero
    np.testing.assert_allclose(reroot(P, plastic_impact(P, x_free))[5:7], 0.0, atol=1e-12)
    assert flight.angular_momentum(P, new_free, bar) == pytest.approx(
        flight.angular_momentum(P, x_free, bar), rel=1e-12)
    assert flight.energy(P, new_free) <= flight.energy(P, x_free)
    # the old holding hand is the new swing hand, at the old bar
    np.testing.assert_allclose(flight.hand_right(PRM, new_free[:5]), [0.0, 0.0], atol=1e-14)


def test_reroot_is_the_ladder_plants_relabelling_and_an_involution():
    rng = np.random.default_rng(11)
    x = rng.normal(size=10)
    np.testing.assert_allclose(reroot(P, x), reroot_state(P, x), atol=1e-14)
    np.testing.assert_allclose(reroot(P, reroot(P, x)), x, atol=1e-12)


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="shape"):
        plastic_impact(P, np.zeros(6))
    with pytest.raises(ValueError, match="shape"):
        catch_reset(P, np.zeros(10))


def test_drakes_catch_in_the_ladder_plant_is_the_closed_form_impact():
    """Second method: the ladder plant's hold constraint engaged on a flying hand exactly on the bar's axis
    (SAP, one 0.1 ms step, no torque) leaves the velocities of :func:`plastic_impact` (plus gravity's dt)."""
    from brach_drake.traverse.plant import build_ladder_diagram

    ladder = Ladder((0.4, 0.7))
    dt = 1e-4
    diagram, lp = build_ladder_diagram(P, ladder, time_step_s=dt)
    rng = np.random.default_rng(5)
    for _ in range(3):
        x = _arriving_state(rng)
        x[:2] += ladder.bar_positions[2] - flight.hand_right(PRM, x[:5])  # the right hand on bar 2's axis
        context = diagram.CreateDefaultContext()
        diagram.GetInputPort("u").FixValue(context, np.zeros(2))
        diagram.GetInputPort("jaw_forces").FixValue(context, np.zeros(4))
        lp.set_ladder_state(context, x)
        lp.set_holds(context, (-1, 2))
        sim = Simulator(diagram, context)
        sim.AdvanceTo(dt)
        v_drake = lp.ladder_state(context)[5:]
        v_free = plastic_impact(P, x)[5:]
        v_both = plastic_impact(P, x, both_hands=True)[5:]
        scale = np.abs(x[5:]).max()
        assert np.abs(v_drake - v_free).max() < 0.02 * scale
        assert np.abs(v_drake - v_both).max() > 0.1 * scale  # the test tells the two maps apart
