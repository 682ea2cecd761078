"""The iLQR benchmark's peer models against ours (``benchmarks/peers``, run by benchmarks/bench_ilqr.py).

Drake's DirectTranscription (fixed time step, continuous plant) must impose exactly our explicit Euler step
(eq. 3) and have exactly our cost (eq. 2, running cost times dt); the library's semi-implicit Euler, on
which our iLQR solves Crocoddyl's problem, must step as Crocoddyl's IntegratedActionModelEuler does,
v+ = v + dt a, q+ = q + dt v+, with Drake's accelerations (its Jacobians are tested in test_planning.py);
both schemes must turn a diverging row into NaN, not an error. (Crocoddyl itself is optional; the benchmark
script checks it against these.)
"""

import numpy as np
import pytest

from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import EulerSwingDynamics, plan_swing
from brach_drake.symbolic_dynamics import compiled_swing_dynamics


@pytest.fixture(scope="module")
def bench():
    import benchmarks.peers

    return benchmarks.peers


@pytest.fixture(scope="module")
def small_problem(bench):
    return bench.paper_problem(0.66, num_steps=12, name="small")


def _random_trajectory(n_steps, seed):
    rng = np.random.default_rng(seed)
    n = n_steps + 1
    x = np.column_stack([rng.uniform(-np.pi, np.pi, (n, 3)), rng.normal(0.0, 3.0, (n, 3))])
    return x, rng.normal(0.0, 1.0, (n_steps, 2))


def test_transcription_constraint_is_our_explicit_euler_step(bench, small_problem):
    p = small_problem
    tr = bench.build_transcription(p)
    x, u = _random_trajectory(p.num_steps, seed=5)
    defects = tr.defects(tr.guess(x, u))
    ours = x[1:] - EulerSwingDynamics(PAPER_ROBOT, p.dt_s).step(x[:-1], u)
    assert np.abs(ours).max() > 0.1  # a random trajectory is far from feasible: the check can fail
    np.testing.assert_allclose(defects, ours, rtol=1e-9, atol=1e-10)
    # Feasible: the rollout of u by our step satisfies every constraint.
    x_feasible = bench.rollout(EulerSwingDynamics(PAPER_ROBOT, p.dt_s), p.x0, u)
    assert np.abs(tr.defects(tr.guess(x_feasible, u))).max() < 1e-12


def test_transcription_cost_and_initial_state_are_ours(bench, small_problem):
    p = small_problem
    tr = bench.build_transcription(p)
    x, u = _random_trajectory(p.num_steps, seed=6)
    np.testing.assert_allclose(tr.total_cost(tr.guess(x, u)), p.cost.total(x, u), rtol=1e-12)
    pinned = {}
    for binding in tr.prog.bounding_box_constraints():
        lo, hi = binding.evaluator().lower_bound(), binding.evaluator().upper_bound()
        for var, a, b in zip(binding.variables(), lo, hi, strict=True):
            pinned[tr.prog.FindDecisionVariableIndex(var)] = (a, b)
    for j, value in zip(tr.x_index[0], p.x0, strict=True):
        assert pinned[j] == (value, value)
    assert not any(j in pinned for j in tr.x_index[1:].ravel())  # only x0 is fixed


def test_semi_implicit_step_uses_the_updated_velocity():
    dt = 0.0022
    dyn = EulerSwingDynamics(PAPER_ROBOT, dt, scheme="semi_implicit")
    model = SwingModel(PAPER_ROBOT)
    x, u = _random_trajectory(5, seed=7)
    stepped = dyn.step(x[:-1], u)
    for i in range(5):
        v_next = x[i, 3:] + dt * model.accelerations(x[i, :3], x[i, 3:], u[i])  # Drake's plant, in double
        np.testing.assert_allclose(stepped[i, 3:], v_next, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(stepped[i, :3], x[i, :3] + dt * v_next, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("scheme", ["explicit", "semi_implicit"])
def test_steps_give_nan_rows_not_errors_on_a_diverging_state(scheme):
    """A diverging line-search trial: the step's float arithmetic raises OverflowError (x ** 2.0) or
    ValueError (math.sin(inf)); the row must come back NaN, for the solver to reject, and the other rows
    unchanged."""
    x, u = _random_trajectory(30, seed=9)
    x = x[:-1]
    dyn = EulerSwingDynamics(PAPER_ROBOT, 0.0022, scheme=scheme)
    clean = dyn.step(x, u)
    x[3, 3:] = 1e200  # overflows in the compiled M, h code
    x[5, 0] = np.inf  # math.sin(inf)
    out = dyn.step(x, u)
    assert np.isnan(out[3, 3:]).all() and np.isnan(out[5, 3:]).all()  # the velocities: NaN
    rest = np.delete(np.arange(30), [3, 5])
    np.testing.assert_array_equal(out[rest], clean[rest])


def test_cold_plan_swing_designs_miss_the_caches(bench):
    """The cold plan_swing timing needs a design the lru caches have not seen, that is still the paper's."""
    warm = compiled_swing_dynamics(PAPER_ROBOT)
    assert compiled_swing_dynamics(PAPER_ROBOT) is warm  # the warm path: cached
    design = bench.new_design(7)
    assert design != PAPER_ROBOT and design != bench.new_design(8)
    assert compiled_swing_dynamics(design) is not warm  # a cache miss: compiled anew
    assert design.body_mass_kg == pytest.approx(PAPER_ROBOT.body_mass_kg, rel=1e-8)
    with pytest.raises(ValueError, match="k must be >= 1"):
        bench.new_design(0)


def test_benchmark_problem_is_plan_swings_problem(bench):
    problem = bench.paper_problem(0.66, num_steps=40)
    result = bench.solve_ours(problem, EulerSwingDynamics(PAPER_ROBOT, problem.dt_s))
    plan = plan_swing(PAPER_ROBOT, 0.4, duration_s=0.66, num_steps=40)
    assert result.iterations == plan.iterations
    np.testing.assert_array_equal(result.cost_history, plan.cost_history)
    np.testing.assert_array_equal(result.u, plan.u)


def test_fit_exponent_recovers_a_power_law(bench):
    n = [150, 300, 600, 1200]
    assert bench.fit_exponent(n, [2e-4 * k ** 1.3 for k in n]) == pytest.approx(1.3, abs=1e-12)
