"""SwingPlan.load checks a plan against physics, not only against its hash.

Each absurd plan below is written with a recomputed SHA-256, so the file check passes and only the physics
check can refuse it; each refusal must name the field and the allowed range. Real plans (several bars, a
ladder swing, torque-limited, the disturbance robot) load.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from brach_drake import plan_io
from brach_drake.kinematics import hand_position
from brach_drake.layout import SWING_INPUT, SWING_STATE
from brach_drake.params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, PAPER_ROBOT, Ladder
from brach_drake.planning import SwingPlan, plan_swing
from brach_drake.traverse.plans import plan_ladder

N = 60  # knots of the test plans: quick to solve, as in test_plan_files.py
Q1, V1, V2 = (SWING_STATE.index(f) for f in ("q1", "v1", "v2"))
U2 = SWING_INPUT.index("u2")


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, num_steps=N)


@pytest.fixture(scope="module")
def limited_plan():
    return plan_swing(PAPER_ROBOT, 0.4, num_steps=N, torque_limit_nm=PAPER_ROBOT.motor.continuous_torque_nm)


def _forge(plan, tmp_path, arrays=None, meta=None):
    """Save ``plan`` with some arrays and metadata replaced, and the array hash recomputed to match."""
    base = tmp_path / "forged"
    npz, js = plan.save(base)
    with np.load(npz) as data:
        a = {k: np.array(data[k]) for k in data.files}
    a.update(arrays or {})
    np.savez(npz, **a)
    m = json.loads(js.read_text())
    for k, v in (meta or {}).items():
        if isinstance(v, dict):
            m[k].update(v)
        else:
            m[k] = v
    m["arrays_sha256"] = plan_io.arrays_sha256(a)
    js.write_text(json.dumps(m))
    return base


def _refused(base, *fragments):
    with pytest.raises(ValueError, match="SwingPlan.load") as exc:
        SwingPlan.load(base)
    text = str(exc.value)
    assert str(base) in text and "not a physical plan" in text, text
    for f in fragments:
        assert f in text, text
    return text


def test_states_of_1e9_rad_are_refused(plan, tmp_path):
    x = plan.x.copy()
    x[20:, Q1] = 1e9
    _refused(_forge(plan, tmp_path, {"x": x}), "x[20, q1] = 1e+09 rad", "allowed |q| <= 9.425 rad")


def test_torques_of_1e3_nm_are_refused(plan, tmp_path):
    u = plan.u.copy()
    u[10, U2] = 1e3
    _refused(_forge(plan, tmp_path, {"u": u}), "u[10, u2] = 1000 N m", "allowed |u| <= 19.81 N m")


def test_gains_of_1e12_are_refused(plan, tmp_path):
    forged = _forge(plan, tmp_path, {"K": np.full_like(plan.K, 1e12)})
    # m g (2 L + L_b) = 2.879 kg x 9.81 m/s^2 x 0.7014 m = 19.81 N m, over 1e-4 rad
    _refused(forged, "K[0, u2, q1] = 1e+12", "allowed |K| <= 1.981e+05")


@pytest.mark.parametrize("duration_s", [1e-9, 1e6])
def test_a_1ns_and_a_1e6s_swing_are_refused(plan, tmp_path, duration_s):
    t = plan.t * (duration_s / plan.duration_s)
    text = _refused(_forge(plan, tmp_path, {"t": t}), f"duration t[-1] = {duration_s:g} s", "x 2 T_freefall")
    assert "allowed 0.1551 .. 2.481 s" in text  # 2 T_freefall = 0.6203 s for the paper robot at 0.4 m


def test_a_2_knot_plan_is_refused(plan, tmp_path):
    ends = [0, -1]
    arrays = {"t": plan.t[ends], "x": plan.x[ends], "u": plan.u[:1], "K": plan.K[:1],
              "hand_path": plan.hand_path[ends]}
    _refused(_forge(plan, tmp_path, arrays), "knot count: u has 1 steps", f"options.num_steps = {N}")


def test_a_3_knot_plan_that_says_so_is_refused_for_its_step(plan, tmp_path):
    idx = [0, N // 2, N]
    arrays = {"t": plan.t[idx], "x": plan.x[idx], "u": plan.u[idx[:2]], "K": plan.K[idx[:2]],
              "hand_path": plan.hand_path[idx]}
    forged = _forge(plan, tmp_path, arrays, {"options": {"num_steps": 2}})
    _refused(forged, "time step T / N", "num_steps >= 20")


def test_a_negative_spacing_is_refused(plan, tmp_path):
    _refused(_forge(plan, tmp_path, meta={"spacing_m": -0.4}), "spacing_m = -0.4", "Reachable distances are")


def test_a_spacing_out_of_reach_is_refused(plan, tmp_path):
    forged = _forge(plan, tmp_path, meta={"spacing_m": 0.7})
    _refused(forged, "spacing_m = 0.7", "< 0.6196 m (2 x arm length)")


def test_a_start_3_rad_from_q0_is_refused(plan, tmp_path):
    x = plan.x.copy()
    x[0, Q1] += 3.0
    _refused(_forge(plan, tmp_path, {"x": x}), "x[0, q] = ", "is 3 rad from q0", "allowed within 1e-06 rad")


def test_a_plan_for_other_bars_is_refused(plan, tmp_path):
    # the same arrays, said to be for the bar 0.45 m ahead (the previous bar stays 0.4 m behind): qT moves
    _refused(_forge(plan, tmp_path, meta={"spacing_m": 0.45}), "qT = [", "rad from qT", "of the plan's bars")


def test_a_hand_that_ends_off_the_bar_is_refused(plan, tmp_path):
    x, hand = plan.x.copy(), plan.hand_path.copy()
    x[-1, Q1] += 0.2  # the holding arm turned on by 0.2 rad: the hand ends about 6 cm from the bar
    hand[-1] = hand_position(PAPER_ROBOT, x[-1, SWING_STATE.slice("q")])
    forged = _forge(plan, tmp_path, {"x": x, "hand_path": hand})
    _refused(forged, "final hand at", "capture_radius_m = 0.02 m")


def test_a_stored_hand_path_that_is_not_the_kinematics_of_x_is_refused(plan, tmp_path):
    hand = plan.hand_path.copy()
    hand[30] += 0.01
    _refused(_forge(plan, tmp_path, {"hand_path": hand}), "hand_path is 0.01 m from the forward kinematics")


def test_a_rate_beyond_the_energy_bound_is_refused(plan, tmp_path):
    # 200 rad/s of the holding arm: 1/2 J1 v1^2 = 218 J, ten times what gravity and the torques can give
    x = plan.x.copy()
    x[30, V1] = 200.0
    _refused(_forge(plan, tmp_path, {"x": x}), "x[30]: v1 (holding arm about the bar) = 200", "kinetic")


def test_a_plan_for_the_motors_keeps_their_torque_and_speed(limited_plan, tmp_path):
    u = limited_plan.u.copy()
    u[5, U2] = 1.3  # within the gravity bound of an unlimited plan, above the GM6020's 1.2 N m
    _refused(_forge(limited_plan, tmp_path, {"u": u}), "u[5, u2] = 1.3 N m", "allowed |u| <= 1.2 N m",
             "continuous torque 1.2 N m")
    x = limited_plan.x.copy()
    x[30, V2] = 25.0  # within the energy bound (48 rad/s for the body), above the no-load 20.9 rad/s
    _refused(_forge(limited_plan, tmp_path, {"x": x}), "x[30, v2] = 25 rad/s", "allowed |v| <= 20.94 rad/s")


def test_a_duration_other_than_the_options_is_refused(plan, tmp_path):
    _refused(_forge(plan, tmp_path, meta={"options": {"duration_s": 0.7}}), "options.duration_s = 0.7")


def test_real_plans_load(plan, limited_plan, tmp_path):
    ladder = plan_ladder(PAPER_ROBOT, Ladder((0.3, 0.4), (0.0, 0.05)), num_steps=N)[0]  # previous bar, height
    real = [
        plan,
        limited_plan,
        plan_swing(PAPER_ROBOT, 0.3, num_steps=N),
        plan_swing(PAPER_ROBOT, 0.5, num_steps=N, duration_s=0.66),
        ladder,
        plan_swing(DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, num_steps=N),
    ]
    assert ladder.previous_bar == (-0.3, 0.0) and ladder.height_m == 0.05
    for i, p in enumerate(real):
        assert p.reaches_bar, (i, p.final_hand_error_m)
        npz, _ = p.save(tmp_path / f"real{i}")
        loaded = SwingPlan.load(npz, params=p.params)
        np.testing.assert_array_equal(loaded.x, p.x)
