"""The onboard MPC (embedded/firmware/onboard_mpc.c): its defaults, its Python twin against the firmware's
build (float32 tolerance), the sliced solve (the background loop's) against the one-shot solve, and what a
re-plan buys after a push: the predicted hand error at the catch falls well below the uploaded TVLQR's."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from brach_drake import onboard_mpc as om
from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
from brach_drake.ekf import firmware_library
from brach_drake.hardware.bridge import embedded_dir
from brach_drake.kinematics import hand_position
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def lib():
    return firmware_library()


@pytest.fixture(scope="module")
def schedule():
    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    return plan, lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)


def tvlqr_on_grid(s, t0: float, n: int, h: float):
    """The schedule's reference (x*, u*) and its TVLQR law on the grid (the firmware's sampling rule:
    x* linear between knots, u*, K of the knot that starts the interval)."""
    tj = t0 + h * np.arange(n + 1)
    i = np.clip(np.searchsorted(s.t, tj, side="right") - 1, 0, len(s.t) - 2)
    w = np.clip((tj - s.t[i]) / (s.t[i + 1] - s.t[i]), 0.0, 1.0)
    xr = s.x[i] + w[:, None] * (s.x[i + 1] - s.x[i])
    ur, K = s.u[i[:n]], s.K[i[:n]]
    return xr, ur, om.MpcLaw(t0, h, xr, ur, K)


def problem(s, t0: float, dv):
    """A re-plan from the plan's state at t0 with the velocities pushed by dv."""
    n, h = om.grid(t0, float(s.t[-1]))
    xr, ur, warm = tvlqr_on_grid(s, t0, n, h)
    x0 = xr[0].copy()
    x0[3:] += dv
    return x0, h, xr, ur, warm


def test_header_defaults_are_the_twins():
    c = om.header_defaults(embedded_dir() / "firmware" / "onboard_mpc.h")
    py = {f.name: getattr(om.MpcParams(), f.name) for f in fields(om.MpcParams)}
    assert c == pytest.approx(py) and set(c) == set(py)


@pytest.mark.parametrize("t0, dv", [(0.1, (0.4, -0.3, 0.6)), (0.3, (-0.6, 0.2, -0.3)),
                                    (0.45, (0.0, 0.5, 0.0))])
def test_twin_equals_the_firmware(lib, schedule, t0, dv):
    _, s = schedule
    x0, h, xr, ur, warm = problem(s, t0, np.array(dv))
    fw, py = om.FirmwareMpc(lib), om.OnboardMpc()
    a, b = fw.solve(x0, t0, h, xr, ur, warm), py.solve(x0, t0, h, xr, ur, warm)
    assert a is not None and b is not None and fw.iterations == py.iterations >= 1
    print(f"t0 {t0}: n {a.n}, {fw.iterations} iterations, |dx| {np.abs(a.x - b.x).max():.1e} rad, "
          f"|du| {np.abs(a.u - b.u).max():.1e} N m, "
          f"|dK|/|K| {np.abs(a.K - b.K).max() / np.abs(b.K).max():.1e}")
    np.testing.assert_allclose(a.x, b.x, atol=1e-4)
    np.testing.assert_allclose(a.u, b.u, atol=1e-3)
    np.testing.assert_allclose(a.K, b.K, atol=1e-3 * np.abs(b.K).max())
    # the comparison can fail: a twin with another hand weight finds another law
    other = om.OnboardMpc(mpc=om.MpcParams(w_hand=2000.0)).solve(x0, t0, h, xr, ur, warm)
    assert np.abs(other.u - a.u).max() > 1e-2


def test_sliced_solve_equals_the_one_shot_solve(lib, schedule):
    _, s = schedule
    x0, h, xr, ur, warm = problem(s, 0.2, np.array([0.3, 0.3, -0.5]))
    fw = om.FirmwareMpc(lib)
    whole = fw.solve(x0, 0.2, h, xr, ur, warm)
    sliced, slices = fw.solve_in_slices(x0, 0.2, h, xr, ur, warm, om.MpcParams().slice_knots)
    np.testing.assert_array_equal(whole.u, sliced.u)
    np.testing.assert_array_equal(whole.K, sliced.K)
    # ~ (3 + 3 x iterations) passes over the grid, 8 knots per slice: inside the 40 ms deadline
    assert whole.n * 3 / om.MpcParams().slice_knots < slices <= om.MpcParams().deadline_ms, slices


def test_a_replan_brings_the_hand_to_the_bar_after_a_push(schedule):
    plan, s = schedule
    py = om.OnboardMpc()
    t0, dv = 0.2, np.array([-1.2, 0.2, -0.3])  # a push the TVLQR law does not catch
    x0, h, xr, ur, warm = problem(s, t0, dv)
    law = py.solve(x0, t0, h, xr, ur, warm)
    bar = hand_position(PAPER_ROBOT, xr[-1, :3])
    np.testing.assert_allclose(bar, plan.target_bar, atol=1e-3)
    # the same model rolled out under the uploaded TVLQR from the pushed state (the warm start)
    c_tvlqr, x_tvlqr, _ = py._rollout(x0, law.n, h, warm.x, warm.u, None, warm.K, 0.0, xr, ur, bar)
    e_tvlqr = np.linalg.norm(hand_position(PAPER_ROBOT, x_tvlqr[-1, :3]) - bar)
    e_mpc = np.linalg.norm(hand_position(PAPER_ROBOT, law.x[-1, :3]) - bar)
    print(f"predicted hand error at T: TVLQR {1e3 * e_tvlqr:.1f} mm, re-plan {1e3 * e_mpc:.1f} mm")
    assert py.cost < py.cost_start == pytest.approx(c_tvlqr)
    assert e_mpc < PAPER_ROBOT.capture_radius_m < e_tvlqr
    assert np.abs(law.u).max() <= PAPER_ROBOT.motor.continuous_torque_nm + 1e-12


def test_grid_and_bad_input():
    assert om.grid(0.0, 0.62) == (25, pytest.approx(0.62 / 25))
    assert om.grid(0.0, 2.0)[0] == om.MpcParams().max_steps
    assert om.grid(0.6, 0.62) == (0, 0.0)  # fewer than two steps left
    with pytest.raises(ValueError, match="tau_max_nm"):
        om.OnboardMpc(tau_max_nm=-1.0)


def test_catch_rules_are_the_headers_and_the_simulated_catch_s():
    from brach_drake.control.catch import CatchParams
    from brach_drake.control.mpc import MpcOptions

    c = om.header_defaults(embedded_dir() / "firmware" / "onboard_mpc.h", "CATCH")
    py = {f.name: getattr(om.CatchRules(), f.name) for f in fields(om.CatchRules)}
    assert c == pytest.approx(py) and set(c) == set(py)
    rules, sim = om.CatchRules(), CatchParams()
    assert (rules.close_margin, rules.max_attempts) == (sim.close_margin, sim.max_attempts)
    assert rules.horizon_s == MpcOptions().prediction_horizon_s


def test_the_firmware_s_approach_is_the_python_catch_logic_s_and_moves_the_close(lib, schedule):
    """The firmware's prediction of the nearest approach (bd_catch_predict, float32) from x_hat under an
    onboard law against brach_drake.control.catch.predict_approach (float64) on the same law: the same time
    to 0.5 ms and gap to 0.5 mm. The law is re-planned from the plan's state at 0.45 s; at 0.5 s x_hat is
    on the law's path, or off it by -1 / +1 rad/s on v1 (a push after the re-plan): the hand comes early or
    late. The close (one closing time before the approach) is never at T - 100 ms: on the law's path the
    2 ms prediction of the model finds the approach 4 ms before the coarse grid's T, and the pushes move it
    by 2-3 ms either way (at 2.5 m/s of the hand near the bar, 1 ms is 2.5 mm)."""
    from brach_drake.control.catch import CatchParams, predict_approach

    _, s = schedule
    T, tau_max, rules = float(s.t[-1]), PAPER_ROBOT.motor.continuous_torque_nm, om.CatchRules()
    x0, h, xr, ur, warm = problem(s, 0.45, np.zeros(3))
    law = om.OnboardMpc().solve(x0, 0.45, h, xr, ur, warm)
    bar = hand_position(PAPER_ROBOT, xr[-1, :3])
    t = 0.5
    on_path = np.array([np.interp(t, law.t0 + law.h * np.arange(law.n + 1), c) for c in law.x.T])
    approach = {}
    for when, dv1 in (("early", -1.0), ("on the law's path", 0.0), ("late", 1.0)):
        x_hat = on_path.copy()
        x_hat[3] += dv1
        t_fw, d_fw, interior = om.FirmwareCatch(lib).predict(law, bar, x_hat, t)
        tau, d_py, interior_py = predict_approach(
            PAPER_ROBOT, bar, x_hat, lambda k_s, x: law.torque(t + k_s, x, tau_max), rules.horizon_s,
            rules.step_s,
        )
        close_s = t_fw - CatchParams().closing_time_s
        print(f"{when}: approach at {t_fw:.4f} s (Python {t + tau:.4f} s, T {T:.4f} s), gap {1e3 * d_fw:.2f} "
              f"mm (Python {1e3 * d_py:.2f} mm): the close at {close_s:.4f} s, T - 100 ms = {T - 0.1:.4f} s")
        assert interior and interior_py
        assert abs(t_fw - (t + tau)) < 5e-4 and abs(d_fw - d_py) < 5e-4
        assert abs(close_s - (T - 0.1)) > 2e-3
        approach[when] = t_fw
    assert approach["early"] + 1e-3 < approach["on the law's path"] < approach["late"] - 1e-3
