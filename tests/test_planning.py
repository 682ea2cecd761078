"""The paper's swing problem: derivatives, the optimal plan, references, persistence and bad input."""

import numpy as np
import pytest

from brach_drake.kinematics import hand_position
from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import PAPER_SWING_TIME_S, EulerSwingDynamics, SwingPlan, plan_swing


@pytest.fixture(scope="module")
def paper_plan() -> SwingPlan:
    return plan_swing(PAPER_ROBOT, 0.4, duration_s=PAPER_SWING_TIME_S)


def _random_states(n, seed=3):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, (n, 3)), rng.normal(0, 3, (n, 3))])
    return x, rng.normal(0, 1, (n, 2))


@pytest.mark.parametrize(
    "derivatives, scheme",
    [("autodiff", "explicit"), ("autodiff", "semi_implicit"), ("symbolic", "semi_implicit")],
)
def test_jacobians_of_discrete_dynamics_match_central_differences(derivatives, scheme):
    dyn = EulerSwingDynamics(PAPER_ROBOT, 0.0022, derivatives=derivatives, scheme=scheme)
    x, u = _random_states(4)
    A, B = dyn.linearize(x, u)
    h = 1e-6
    for i in range(len(x)):
        for j in range(8):
            e = np.zeros(8)
            e[j] = h
            xu_plus, xu_minus = np.r_[x[i], u[i]] + e, np.r_[x[i], u[i]] - e
            fd = (
                dyn.step(xu_plus[None, :6], xu_plus[None, 6:])[0]
                - dyn.step(xu_minus[None, :6], xu_minus[None, 6:])[0]
            ) / (2 * h)
            np.testing.assert_allclose(A[i, :, j] if j < 6 else B[i, :, j - 6], fd, atol=1e-7)


def test_compiled_symbolic_path_equals_autodiff_path():
    x, u = _random_states(20, seed=11)
    A_ad, B_ad = EulerSwingDynamics(PAPER_ROBOT, 0.002, derivatives="autodiff").linearize(x, u)
    dyn = EulerSwingDynamics(PAPER_ROBOT, 0.002, derivatives="symbolic")
    A_s, B_s = dyn.linearize(x, u)
    np.testing.assert_allclose(A_s, A_ad, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(B_s, B_ad, rtol=1e-10, atol=1e-10)
    model = SwingModel(PAPER_ROBOT)
    stepped = dyn.step(x, u)
    for i in range(len(x)):
        np.testing.assert_allclose(
            stepped[i], x[i] + 0.002 * model.dynamics(x[i], u[i]), rtol=1e-12, atol=1e-12
        )


def test_paper_problem_reaches_the_next_bar(paper_plan):
    p = paper_plan
    assert p.converged, p.reason
    assert p.iterations <= 30  # the paper: most problems within 30 iterations
    assert p.final_hand_error_m < 0.01
    np.testing.assert_allclose(p.hand_path[-1], [0.4, 0.0], atol=0.01)
    # Same order as the paper's costs (2640 -> 1.14); the model differences are discussed in docs/planning.md.
    assert 1000 < p.initial_cost < 4000
    assert p.final_cost < 1.14
    # The swing arm passes below the body: q3 runs continuously from 2 theta - 2 pi to -2 theta.
    assert p.x[0, 2] < -np.pi and abs(p.x[-1, 2] - p.qT[2]) < 0.05
    arm = p.x[:, 0] + p.x[:, 1] + p.x[:, 2] + np.pi  # swing arm's absolute angle, 0 = pointing down
    assert arm.min() < 0 < arm.max()


def test_cost_never_increases_and_iterations_improve(paper_plan):
    hist = paper_plan.cost_history
    assert np.all(np.diff(hist) <= 1e-12 * hist[:-1])
    assert hist[-1] < 1e-3 * hist[0]


def test_torque_limit_is_respected_and_bar_still_reached():
    limit = 0.8
    p = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=limit)
    free = plan_swing(PAPER_ROBOT, 0.4)
    assert np.abs(free.u).max() > limit  # the limit is active
    assert np.abs(p.u).max() <= limit + 1e-12
    assert p.final_hand_error_m < 0.01
    assert p.final_cost >= free.final_cost - 1e-9


def test_terminal_velocity_weight_slows_the_catch():
    model = SwingModel(PAPER_ROBOT)
    fast = plan_swing(PAPER_ROBOT, 0.3)
    slow = plan_swing(PAPER_ROBOT, 0.3, terminal_velocity_weight=1.0)

    def hand_speed(p):
        return np.linalg.norm(model.hand_jacobian(p.x[-1, :3]) @ p.x[-1, 3:])

    assert slow.final_hand_error_m < 0.01
    assert hand_speed(slow) < 0.5 * hand_speed(fast)


def test_references_follow_the_plan(paper_plan):
    p = paper_plan
    q_d, v_d = p.q_desired(), p.v_desired()
    p_d, pdot_d, pddot_d = p.hand_references()
    for i in (0, 37, 150, 299, 300):
        t = p.t[i]
        np.testing.assert_allclose(q_d.value(t).ravel(), p.x[i, :3], atol=1e-12)
        np.testing.assert_allclose(v_d.value(t).ravel(), p.x[i, 3:], atol=1e-12)
        np.testing.assert_allclose(p_d.value(t).ravel(), hand_position(PAPER_ROBOT, p.x[i, :3]), atol=1e-12)
    # pdot_d, pddot_d are the time derivatives of p_d along the plan (central differences of p_d), up to
    # the explicit-Euler plan's own inconsistency of order dt * |acceleration| between knots.
    dt = p.t[1] - p.t[0]
    acc = max(np.abs(pddot_d.value(t)).max() for t in p.t)
    for t in (0.1, 0.33, 0.5):
        h = 1e-5
        fd = (p_d.value(t + h) - p_d.value(t - h)).ravel() / (2 * h)
        np.testing.assert_allclose(pdot_d.value(t).ravel(), fd, atol=dt * acc)
        fd2 = (pdot_d.value(t + h) - pdot_d.value(t - h)).ravel() / (2 * h)
        np.testing.assert_allclose(pddot_d.value(t).ravel(), fd2, atol=0.05 * acc)


def test_save_load_round_trip(paper_plan, tmp_path):
    npz, js = paper_plan.save(tmp_path / "plans" / "swing_0.4")
    assert npz.name == "swing_0.4.npz" and js.name == "swing_0.4.json"
    assert npz.is_file() and js.is_file()
    loaded = SwingPlan.load(tmp_path / "plans" / "swing_0.4")
    for name in SwingPlan._ARRAYS:
        np.testing.assert_array_equal(getattr(loaded, name), getattr(paper_plan, name))
    assert loaded.params == paper_plan.params and loaded.options == paper_plan.options
    assert (loaded.spacing_m, loaded.converged, loaded.iterations) == (0.4, True, paper_plan.iterations)
    np.testing.assert_array_equal(loaded.q_desired().value(0.2), paper_plan.q_desired().value(0.2))
    # A second save replaces the files whole; a damaged file gives a clear error.
    js.write_text("{ not json")
    with pytest.raises(ValueError, match="not a valid saved plan"):
        SwingPlan.load(js)
    with pytest.raises(ValueError, match="does not exist"):
        SwingPlan.load(tmp_path / "nothing")


@pytest.mark.parametrize(
    "spacing, height, match",
    [
        (0.62, 0.0, "Reachable distances"),
        (0.7, 0.0, "Reachable distances"),
        (0.03, 0.0, "Reachable distances"),
        (float("nan"), 0.0, "spacing"),
        (-0.3, 0.0, "spacing"),
        (0.4, 0.5, "Reachable distances"),
    ],
)
def test_unreachable_bars_are_rejected(spacing, height, match):
    with pytest.raises(ValueError, match=match):
        plan_swing(PAPER_ROBOT, spacing, height)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"duration_s": -1.0}, "duration_s"),
        ({"num_steps": 1}, "num_steps"),
        ({"torque_weight": 0.0}, "torque_weight"),
        ({"torque_limit_nm": -1.2}, "torque_limit_nm"),
        ({"derivatives": "finite_differences"}, "derivatives"),
        ({"horizon": 3}, "unknown plan option"),
    ],
)
def test_invalid_options_are_rejected(options, match):
    with pytest.raises(ValueError, match=match):
        plan_swing(PAPER_ROBOT, 0.4, **options)


def _continuous_end(plan: SwingPlan) -> np.ndarray:
    """Hand position at T when the plan's torques (zero-order hold) drive the continuous model (RK45)."""
    from scipy.integrate import solve_ivp

    model = SwingModel(PAPER_ROBOT)
    dt = plan.t[1]
    sol = solve_ivp(
        lambda t, x: model.dynamics(x, plan.u[min(int(t / dt), len(plan.u) - 1)]),
        (0.0, plan.duration_s),
        plan.x[0],
        rtol=1e-9,
        atol=1e-9,
        max_step=dt,
    )
    return hand_position(PAPER_ROBOT, sol.y[:3, -1])


def test_semi_implicit_plans_follow_the_continuous_dynamics_more_closely():
    bars = dict(spacing=0.4, previous_bar=(-0.3, 0.0))
    explicit = plan_swing(PAPER_ROBOT, **bars)
    semi = plan_swing(PAPER_ROBOT, **bars, discretization="semi_implicit_euler")
    assert semi.converged and semi.final_hand_error_m < 0.01
    # Semi-implicit Euler's step differs from explicit Euler's in q (q + dt v_next).
    np.testing.assert_allclose(semi.x[1, :3], semi.x[0, :3] + semi.t[1] * semi.x[1, 3:], atol=1e-14)
    miss_explicit = np.linalg.norm(_continuous_end(explicit) - [0.4, 0.0])
    miss_semi = np.linalg.norm(_continuous_end(semi) - [0.4, 0.0])
    assert miss_semi < 0.005 < miss_explicit
    assert abs(semi.final_cost - explicit.final_cost) < 0.5 * explicit.final_cost


def test_compiled_and_reference_paths_give_the_same_iterates():
    """The whole solve on the paper's problem: compiled step, rollout and linearization (symbolic) against the
    reference path (Drake's MultibodyPlant in double for every step, AutoDiffXd Jacobians, the solver's
    generic rollout): the same iterates, gains and costs to 1e-9."""
    from brach_drake.ilqr import IlqrOptions, solve_ilqr
    from brach_drake.kinematics import swing_configurations
    from brach_drake.planning import PlanOptions, swing_cost

    N, T = 300, PAPER_SWING_TIME_S
    q0, qT = swing_configurations(PAPER_ROBOT, 0.4)
    cost = swing_cost(PAPER_ROBOT, T / N, np.r_[qT, np.zeros(3)], PlanOptions())
    x0 = np.r_[q0, np.zeros(3)]
    runs = {}
    for derivatives in ("symbolic", "autodiff"):
        dyn = EulerSwingDynamics(PAPER_ROBOT, T / N, derivatives=derivatives)
        assert hasattr(dyn, "closed_loop_rollout") == (derivatives == "symbolic")
        info = []
        options = IlqrOptions(tolerance=1e-6, batch_line_search=False)
        res = solve_ilqr(dyn, cost, x0, np.zeros((N, 2)), options, callback=info.append)
        runs[derivatives] = (res, info)
    (fast, fast_info), (ref, ref_info) = runs["symbolic"], runs["autodiff"]
    assert fast.converged and fast.iterations >= 5, fast.reason
    assert fast.iterations == ref.iterations
    assert [i.alpha for i in fast_info] == [i.alpha for i in ref_info]
    np.testing.assert_allclose(fast.cost_history, ref.cost_history, rtol=1e-9, atol=0)
    np.testing.assert_allclose([i.expected_reduction for i in fast_info],
                               [i.expected_reduction for i in ref_info], rtol=1e-9, atol=1e-12)
    for name in ("x", "u", "k", "K"):
        a, b = getattr(fast, name), getattr(ref, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(b).max()), err_msg=name)


def test_designs_share_compiled_code_with_their_own_constants():
    """The generated code holds no design numbers: a heavier, longer design runs the same compiled module
    with its own constant vector, and its accelerations and Jacobians are its own (Drake's double and
    AutoDiffXd)."""
    from dataclasses import replace

    from brach_drake.symbolic_dynamics import compiled_swing_dynamics

    other = replace(PAPER_ROBOT, body_mass_kg=1.2 * PAPER_ROBOT.body_mass_kg, arm_length_m=0.37)
    paper, mine = compiled_swing_dynamics(PAPER_ROBOT), compiled_swing_dynamics(other)
    assert mine.kernels is paper.kernels
    assert not np.array_equal(mine.constants, paper.constants)
    model = SwingModel(other)
    x, u = _random_states(5, seed=4)
    for xi, ui in zip(x, u, strict=True):
        np.testing.assert_allclose(mine.accelerations(xi[:3], xi[3:], ui),
                                   model.accelerations(xi[:3], xi[3:], ui), rtol=1e-11, atol=1e-11)
        _, fx, fu = mine.jacobians(xi[None], ui[None])
        A, B = model.dynamics_jacobians(xi, ui)
        np.testing.assert_allclose(fx[0], A, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(fu[0], B, rtol=1e-10, atol=1e-10)


def test_symbolic_model_is_remembered_on_disk(tmp_path, monkeypatch):
    """A later process skips Drake's symbolic conversion: the design's code and constants are read back from
    the cache directory (BRACH_DRAKE_CACHE_DIR); a damaged entry is regenerated."""
    from brach_drake import symbolic_dynamics as sd

    loaded = sd.compiled_swing_dynamics(PAPER_ROBOT)  # the compiled module, already imported
    monkeypatch.setenv("BRACH_DRAKE_CACHE_DIR", str(tmp_path))
    assert sd.cache_directory() == tmp_path
    first = sd.SymbolicSwingDynamics(PAPER_ROBOT)
    (entry,) = tmp_path.glob("design_*.json")
    assert len(list(tmp_path.glob("brach_drake_swing_*.py"))) == 1
    assert first.kernels is loaded.kernels
    generate = sd.generate_source
    with monkeypatch.context() as m:
        m.setattr(sd, "generate_source", lambda params: pytest.fail("a cached design was regenerated"))
        second = sd.SymbolicSwingDynamics(PAPER_ROBOT)
    np.testing.assert_array_equal(second.constants, first.constants)
    assert second.source == first.source
    entry.write_text("{ damaged")
    calls = []
    monkeypatch.setattr(sd, "generate_source", lambda params: calls.append(params) or generate(params))
    third = sd.SymbolicSwingDynamics(PAPER_ROBOT)
    assert calls == [PAPER_ROBOT]
    np.testing.assert_array_equal(third.constants, first.constants)
