"""Excitation, the physically consistent fit, robot files and logs; a hidden robot recovered in simulation."""

import json
from dataclasses import replace

import numpy as np
import pytest

from brach_drake.commands import identify as identify_script  # diagrams/identify.py runs this command
from brach_drake.identify import IdentificationError, fit, load_robot, save_robot
from brach_drake.identify.estimate import FilterOptions
from brach_drake.identify.excitation import check, design_excitation, response
from brach_drake.identify.hidden import (
    DEFAULT_SPACING_M,
    hidden_robot,
    load_excitation,
    true_base,
)
from brach_drake.identify.regressor import INERTIAL, LINKS, THETA, swing_regressor
from brach_drake.identify.simulate import ACTUATOR_DELAY_S, ExcitationLog
from brach_drake.identify.telemetry import read_session_log, write_session_log
from brach_drake.layout import SWING_STATE
from brach_drake.model import SwingModel
from brach_drake.params import PAPER_ROBOT, MotorParams

CONDITION_BOUND = 15.0  # the stored excitation's column-normalized base regressor (docs/identification.md)
INERTIAL_TOLERANCE = 0.03  # the targets: base inertial parameters within 3 %, friction within 10 %
FRICTION_TOLERANCE = 0.10
CATCH_IMPROVEMENT = 3.0  # the target: hand error at T at least 3x smaller on the identified plan
HOLDING_ARM_TOLERANCE = 0.10  # I_arm_left - L mz_arm_left misses the 3 % target: seed 0 2.4 %, worst 10.7 %
# encoder offsets from a 4 s log: the fit's standard deviations are 0.2-0.4 mrad (q1) and 0.4-0.7 mrad (q2,
# q3); the errors seen over ten hidden robots, 0.4 and 1.5 mrad at most (docs): about 3 standard deviations
WRIST_OFFSET_TOLERANCE_RAD = 1e-3
SHOULDER_OFFSET_TOLERANCE_RAD = 2e-3


@pytest.fixture(scope="module")
def stored():
    exc = load_excitation()
    return exc, response(PAPER_ROBOT, exc)


def test_stored_excitation_meets_the_design_criteria(stored):
    exc, resp = stored
    ch = check(PAPER_ROBOT, resp, DEFAULT_SPACING_M)
    assert ch.condition_number < CONDITION_BOUND
    assert ch.torque_ratio <= 1.0 and ch.speed_ratio <= 1.0
    assert ch.clearance_m >= PAPER_ROBOT.gripper_width_m
    # the response's torques are Drake's inverse dynamics (independent of the regressor), wrist torque zero
    model = SwingModel(PAPER_ROBOT)
    for k in range(0, len(resp.t), 97):
        q, v = resp.x[k, SWING_STATE.slice("q")], resp.x[k, SWING_STATE.slice("v")]
        tau = model.mass_matrix(q) @ resp.vdot[k] + model.bias(q, v) + model.gravity(q)
        assert abs(tau[0]) < 1e-9
        np.testing.assert_allclose(tau[1:], resp.u[k], atol=1e-9)
    # the shoulders start at rest and the series is periodic
    q0, v0, a0 = exc.shoulders([0.0, exc.period_s])
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(a0, 0.0, atol=1e-12)
    np.testing.assert_allclose(q0[0], q0[1], atol=1e-12)


def test_design_reduces_the_criterion_within_the_limits():
    exc, ch = design_excitation(PAPER_ROBOT, DEFAULT_SPACING_M, max_evaluations=25, seed=3)
    start, ch0 = design_excitation(PAPER_ROBOT, DEFAULT_SPACING_M, max_evaluations=1, seed=3)
    assert ch.relative_std <= ch0.relative_std
    assert ch.torque_ratio <= 0.8 and ch.speed_ratio <= 0.5 and ch.clearance_m >= PAPER_ROBOT.gripper_width_m


def _physical(theta: np.ndarray) -> dict:
    out = {}
    for link in LINKS:
        m, mx, mz, inertia = (theta[THETA.index(f"{p}_{link}")] for p in INERTIAL)
        out[link] = (m, inertia - (mx**2 + mz**2) / m if m > 0 else -np.inf)
    return out


def test_the_sdp_keeps_physical_consistency_on_noisy_data(stored):
    _, resp = stored
    rng = np.random.default_rng(5)
    counts = 512  # coarse encoders and torque noise: a poor log
    q = resp.x[:, SWING_STATE.slice("q")]
    q = np.round(q / (2 * np.pi / counts)) * (2 * np.pi / counts)
    u = resp.u + rng.normal(0.0, 0.02, resp.u.shape)
    result = fit(PAPER_ROBOT, resp.t, q, u, max_relative_std=np.inf)  # a poor log on purpose
    for link, (m, inertia_com) in _physical(result.theta).items():
        assert m > 0, link
        assert inertia_com >= -1e-9, link
    assert np.all(result.theta[THETA.slice("viscous")] >= -1e-9)
    assert np.all(result.theta[THETA.slice("coulomb")] >= -1e-9)
    # guard: without the constraints the same data give an unphysical theta (the min-norm least squares)
    from brach_drake.identify.estimate import differentiate
    from brach_drake.model import B_ACTUATION

    _, qk, vk, ak, uk, _ = differentiate(resp.t, q, u, FilterOptions())
    W = swing_regressor(PAPER_ROBOT)(qk, vk, ak).reshape(-1, THETA.size)
    free, *_ = np.linalg.lstsq(W, (uk @ B_ACTUATION.T).reshape(-1), rcond=None)
    assert any(m <= 0 or ic < 0 for m, ic in _physical(free).values())


def test_a_short_or_poorly_excited_log_is_refused(stored):
    _, resp = stored
    q, u = resp.x[:, SWING_STATE.slice("q")], resp.u
    short = resp.t < 1.0
    with pytest.raises(IdentificationError, match=r"the log lasts 0.995 s; need >= 1.6 s"):
        fit(PAPER_ROBOT, resp.t[short], q[short], u[short])
    still = q.copy()
    still[:, SWING_STATE.index("q2")] = still[0, SWING_STATE.index("q2")]  # the left shoulder never moves
    with pytest.raises(IdentificationError, match=r"does not excite .*b_shoulder_left.*fc_shoulder_left"):
        fit(PAPER_ROBOT, resp.t, still, u)
    slow = replace(
        load_excitation(), sine=0.02 * load_excitation().sine, cosine=0.02 * load_excitation().cosine
    )
    r = response(PAPER_ROBOT, slow)
    step = 2 * np.pi / 8192  # the GM6020's encoder
    coarse = np.round(r.x[:, SWING_STATE.slice("q")] / step) * step
    with pytest.raises(IdentificationError, match=r"too poorly excited to identify .*b_shoulder_left \(std "):
        fit(PAPER_ROBOT, r.t, coarse, r.u)


def test_robot_file_round_trip_and_errors(tmp_path):
    robot = PAPER_ROBOT.replace(
        motor=MotorParams(viscous_friction_left_nms=0.03, viscous_friction_right_nms=0.04,
                          torque_scale_right=0.97)
    )
    path = save_robot(tmp_path / "robot.json", robot)
    assert load_robot(path) == robot
    doc = json.loads(path.read_text())
    doc["robot"]["arm_mass_kg"] = -0.1
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(
        ValueError,
        match=r"bad.json: robot: RobotParams.arm_mass_kg = -0.1: must be a finite "
        r"number > 0",
    ):
        load_robot(tmp_path / "bad.json")
    doc["robot"]["arm_mass_kg"] = 0.3
    doc["robot"]["arm_mas_kg"] = 0.3
    (tmp_path / "typo.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"unknown field\(s\) arm_mas_kg; allowed: "):
        load_robot(tmp_path / "typo.json")
    (tmp_path / "text.json").write_text("{")
    with pytest.raises(ValueError, match="text.json: not JSON"):
        load_robot(tmp_path / "text.json")


def test_session_log_round_trip(tmp_path):
    t = np.arange(0, 0.01, 1e-3)
    log = ExcitationLog(t, np.column_stack([np.sin(t), t, -t]), np.column_stack([t, 2 * t]))
    back = read_session_log(write_session_log(tmp_path / "session.jsonl", log))
    np.testing.assert_allclose(back.t, log.t, atol=1e-4)
    np.testing.assert_allclose(back.q, log.q)
    np.testing.assert_allclose(back.u, log.u)
    assert back.gyro is None
    with_gyro = replace(log, gyro=np.cos(t))
    back = read_session_log(write_session_log(tmp_path / "gyro.jsonl", with_gyro))
    np.testing.assert_allclose(back.gyro, with_gyro.gyro)
    # a gyro in some frames only is refused, naming the line
    lines = (tmp_path / "gyro.jsonl").read_text().splitlines()
    entry = json.loads(lines[3])
    del entry["gyro"]
    (tmp_path / "mixed.jsonl").write_text("\n".join([*lines[:3], json.dumps(entry), *lines[4:]]) + "\n")
    with pytest.raises(ValueError, match=r"mixed.jsonl:4: gyro \(rad/s\) must be in every telemetry event"):
        read_session_log(tmp_path / "mixed.jsonl")


def test_the_wrist_rate_from_the_gyro_and_its_bias(stored):
    # a gyro reading the exact body rate d(q1 + q2)/dt plus a constant bias: the bias is recovered to a
    # small fraction and the wrist's rate is the encoders' (both measurements agree), rates from exact angles
    from brach_drake.identify.estimate import differentiate

    _, resp = stored
    q, u = resp.x[:, SWING_STATE.slice("q")], resp.u
    body_rate = resp.x[:, SWING_STATE.index("v1")] + resp.x[:, SWING_STATE.index("v2")]
    bias = 0.0175  # rad/s: the ICM-20602's turn-on tolerance, 1 dps
    _, _, v_enc, a_enc, _, none = differentiate(resp.t, q, u, FilterOptions())
    _, _, v, a, _, b = differentiate(resp.t, q, u, FilterOptions(), body_rate + bias)
    assert none is None
    assert b == pytest.approx(bias, rel=1e-3)
    w = SWING_STATE.index("q1")  # the wrist's column of v and vdot
    np.testing.assert_allclose(v, v_enc, atol=0.05 * np.abs(v_enc[:, w]).max())  # the plan's v1 + v2 vs the
    np.testing.assert_allclose(a, a_enc, atol=0.1 * np.abs(a_enc[:, w]).max())  # derivative of its angles
    # guard: a gyro that reads another body rate changes the wrist's rate (the gyro is used)
    _, _, v_off, _, _, _ = differentiate(resp.t, q, u, FilterOptions(), 1.5 * body_rate + bias)
    assert np.abs(v_off - v_enc)[:, w].max() > 0.2 * np.abs(v_enc[:, w]).max()
    with pytest.raises(IdentificationError, match=r"gyro must be \(N,\)"):
        fit(PAPER_ROBOT, resp.t, q, u, gyro=body_rate[:-1])


def test_a_hidden_robot_is_recovered_in_simulation(tmp_path, capsys):
    # diagrams/identify.py --true-robot FILE: simulate the stored excitation (one 4 s period) and fit
    true_robot = hidden_robot(PAPER_ROBOT, seed=0)
    save_robot(tmp_path / "true.json", true_robot)
    capsys.readouterr()
    identify_script.main(["--true-robot", str(tmp_path / "true.json"), "--cycles", "1", "--write-log",
                          str(tmp_path / "session.jsonl"), "--out", str(tmp_path / "sim.json"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["identified"]["robot"] == load_robot(tmp_path / "sim.json").to_dict()
    assert summary["fit"]["wrist_rate_source"] == "encoder+gyro"  # the simulated log has the body gyro
    fit_summary = summary["fit"]
    assert fit_summary["gyro_bias_radps"] == pytest.approx(fit_summary["gyro_bias_true_radps"], rel=0.02)
    errors = dict(summary["relative_error"])
    holding_arm = errors.pop(next(k for k in errors if k.startswith("I_arm_left")))
    assert holding_arm < HOLDING_ARM_TOLERANCE
    inertial = {k: e for k, e in errors.items() if not k.startswith(("b_", "fc_", "torque_scale"))}
    friction = {k: e for k, e in errors.items() if k.startswith(("b_", "fc_"))}
    assert len(inertial) == 5 and len(friction) == 4
    assert max(inertial.values()) < INERTIAL_TOLERANCE, inertial
    assert max(friction.values()) < FRICTION_TOLERANCE, friction
    assert errors[next(k for k in errors if k.startswith("torque_scale"))] < 0.01
    assert max(summary["absolute_error"].values()) < 1e-3  # first moments across the links (zero in truth)
    # the swing planned on the identified robot, tracked on the true one, ends 3x nearer the bar than the
    # nominal plan does (docs/identification.md: 3.6-7.2x over seeds 0-4, 4 s logs), and is caught
    ident, nominal = summary["catch_identified"], summary["catch_nominal"]
    assert ident["caught"] and ident["hand_error_m"] <= true_robot.capture_radius_m
    assert nominal["hand_error_m"] >= CATCH_IMPROVEMENT * ident["hand_error_m"], (ident, nominal)
    assert summary["improvement"] == pytest.approx(nominal["hand_error_m"] / ident["hand_error_m"])
    # the errors are against the truth, recomputed here from the hidden robot
    truth = true_base(PAPER_ROBOT, true_robot)
    for (name, row), t in zip(summary["parameters"].items(), truth, strict=True):
        assert row["true"] == pytest.approx(t), name
    # the log it wrote, read back through the session file (--log), gives the same robot
    identify_script.main(["--log", str(tmp_path / "session.jsonl"), "--out", str(tmp_path / "robot.json"),
                          "--actuator-delay", str(ACTUATOR_DELAY_S), "--json"])
    assert json.loads(capsys.readouterr().out)["wrist_rate_source"] == "encoder+gyro"
    robot, simulated = load_robot(tmp_path / "robot.json"), load_robot(tmp_path / "sim.json")
    np.testing.assert_allclose(true_base(PAPER_ROBOT, robot), true_base(PAPER_ROBOT, simulated), rtol=2e-3,
                               atol=1e-6)
    # a log without the gyro (a robot that does not log it) keeps the wrist angle's derivative, and says so
    lines = [json.loads(line) for line in (tmp_path / "session.jsonl").read_text().splitlines()]
    for entry in lines:
        entry.pop("gyro", None)
    (tmp_path / "no_gyro.jsonl").write_text("".join(json.dumps(e) + "\n" for e in lines))
    identify_script.main(["--log", str(tmp_path / "no_gyro.jsonl"), "--out", str(tmp_path / "enc.json"),
                          "--actuator-delay", str(ACTUATOR_DELAY_S), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["wrist_rate_source"] == "encoder" and out["gyro_bias_radps"] is None
    assert not np.allclose(true_base(PAPER_ROBOT, load_robot(tmp_path / "enc.json")),
                           true_base(PAPER_ROBOT, robot), rtol=1e-3)


def test_motor_compensation_inverts_the_motors():
    # the compensation's command through the true motors applies the controller's torque (same motor model)
    from brach_drake.identify.catch import MotorCompensation
    from brach_drake.identify.simulate import SwingMotors
    from brach_drake.model import B_ACTUATION

    robot = hidden_robot(PAPER_ROBOT, seed=4)
    period = 1e-3
    comp, motors = MotorCompensation(robot, period), SwingMotors(robot)
    mc = motors.CreateDefaultContext()
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = SWING_STATE.zeros(q=rng.normal(size=3), v=rng.normal(0.0, 3.0, 3))
        u = rng.uniform(-0.5, 0.5, 2)
        u_motor = comp.motor_command(u, x)
        motors.GetInputPort("command").FixValue(mc, u_motor)
        motors.GetInputPort("state").FixValue(mc, x)
        applied = motors.get_output_port().Eval(mc)
        # friction written out here: b v + fc tanh(v / 0.01), shoulder_left on q2, shoulder_right on q3
        v = SWING_STATE.read(x, "v_actuated")
        friction = np.array(robot.motor.viscous_friction_nms) * v + np.array(
            robot.motor.coulomb_friction_nm
        ) * np.tanh(v / 0.01)
        np.testing.assert_allclose(applied, B_ACTUATION @ (np.array(robot.motor.torque_scale) * u_motor
                                                           - friction), atol=1e-12)
        if np.all(np.abs(u_motor) < robot.motor.torque_limit_nm(v) - 1e-9):  # not clipped
            np.testing.assert_allclose(applied, B_ACTUATION @ u, atol=1e-12)
    # guard: the ideal motor's compensation is the identity, and does not invert the hidden robot's motors
    x = SWING_STATE.zeros(v=[0.0, 2.0, -2.0])
    ideal = MotorCompensation(PAPER_ROBOT, period)
    np.testing.assert_allclose(ideal.motor_command([0.3, -0.2], x), [0.3, -0.2])
    motors.GetInputPort("command").FixValue(mc, [0.3, -0.2])
    motors.GetInputPort("state").FixValue(mc, x)
    assert np.abs(motors.get_output_port().Eval(mc)[1:] - [0.3, -0.2]).max() > 0.05


def test_a_catch_bar_out_of_reach_is_refused_before_any_work():
    with pytest.raises(ValueError, match=r"argument --spacing: .* out of reach"):
        identify_script.main(["--seed", "1", "--spacing", "5", "--json"])


def test_encoder_offsets_are_recovered_and_the_fits_targets_still_hold(tmp_path):
    # hidden robot 0 whose encoders read 0.02 rad off on every joint, one 4 s period
    from brach_drake.identify.hidden import compare, identify_hidden
    from brach_drake.identify.offsets import NO_OFFSETS, EncoderOffsets
    from brach_drake.identify.robot_file import load_encoder_offsets

    true_robot = hidden_robot(PAPER_ROBOT, seed=0)
    offsets = EncoderOffsets(0.02, -0.02, 0.02)
    summary, log, result = identify_hidden(
        true_robot, PAPER_ROBOT, replace(load_excitation(), cycles=1), encoder_offsets=offsets
    )
    error = np.abs(result.encoder_offsets.vector - offsets.vector)
    tolerance = np.array([WRIST_OFFSET_TOLERANCE_RAD, *2 * [SHOULDER_OFFSET_TOLERANCE_RAD]])
    assert np.all(error < tolerance), (result.encoder_offsets, result.encoder_offsets_std_rad)
    assert np.all(np.asarray(result.encoder_offsets_std_rad) < tolerance / 2)  # the tolerance is >= 2 std
    assert summary["encoder_offsets"]["true_rad"] == offsets.to_dict()
    errors = dict(summary["relative_error"])
    assert errors.pop(next(k for k in errors if k.startswith("I_arm_left"))) < HOLDING_ARM_TOLERANCE
    inertial = {k: e for k, e in errors.items() if not k.startswith(("b_", "fc_", "torque_scale"))}
    friction = {k: e for k, e in errors.items() if k.startswith(("b_", "fc_"))}
    assert max(inertial.values()) < INERTIAL_TOLERANCE, inertial
    assert max(friction.values()) < FRICTION_TOLERANCE, friction
    assert max(summary["absolute_error"].values()) < 1e-3  # the first moments, back on the links' axes
    # guard: the same log fitted as if the encoders were calibrated misses the targets by far
    blind = fit(PAPER_ROBOT, log.t, log.q, log.u, actuator_delay_s=ACTUATOR_DELAY_S, gyro=log.gyro,
                encoder_offsets=NO_OFFSETS)
    assert blind.encoder_offsets == NO_OFFSETS and blind.encoder_offsets_std_rad is None
    rows = compare(blind, true_base(PAPER_ROBOT, true_robot)).values()
    blind_errors = [row["relative_error"] for row in rows if "relative_error" in row]
    assert max(blind_errors) > 3 * INERTIAL_TOLERANCE
    # the robot file carries them; a file without them reads as zero offsets; bad ones name the field
    path = save_robot(tmp_path / "robot.json", result.robot, result)
    assert load_encoder_offsets(path) == result.encoder_offsets
    assert load_robot(path) == result.robot
    assert load_encoder_offsets(save_robot(tmp_path / "plain.json", PAPER_ROBOT)) == NO_OFFSETS
    doc = json.loads(path.read_text())
    doc["encoder_offsets_rad"]["q2_rad"] = 0.5
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"bad.json: encoder_offsets_rad: EncoderOffsets.q2_rad = 0.5: must "
                                         r"be within \+-0.2 rad"):
        load_encoder_offsets(tmp_path / "bad.json")


def test_encoder_offsets_flag_is_checked_at_the_parse(capsys):
    for argv, message in (
        (["--seed", "0", "--encoder-offsets", "0.3,0,0"], "EncoderOffsets.q1_rad = 0.3: must be within"),
        (["--seed", "0", "--encoder-offsets", "0,0"], "expected three angles Q1,Q2,Q3 in rad"),
        (["--log", __file__, "--out", "x.json", "--encoder-offsets", "0,0,0"], "only with --true-robot or"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            identify_script.main(argv)
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err


def test_the_wrist_simulated_from_the_shoulders_and_the_output_error_refinement():
    # the nominal response (the planner's compiled kernels, RK4, the shoulders exact) is the truth
    from brach_drake.identify.estimate import _holding_arm_index
    from brach_drake.identify.regressor import base_parameters, nominal_theta
    from brach_drake.identify.wrist import (
        refine_holding_arm,
        refine_jointly,
        simulate_wrist,
        wrist_row_coefficients,
    )

    dt = 0.002
    resp = response(PAPER_ROBOT, load_excitation(), dt_s=dt)
    base, Y = base_parameters(PAPER_ROBOT), swing_regressor(PAPER_ROBOT)

    def rows(q, v, a):
        return base.columns(Y(q, v, a))[:, 0, :]

    x = base.of(nominal_theta(PAPER_ROBOT))
    q, v = resp.x[:, SWING_STATE.slice("q")], resp.x[:, SWING_STATE.slice("v")]
    m, alpha, beta, gamma, delta, epsilon = wrist_row_coefficients(rows, x, q, v, resp.vdot)
    # the six-term form is the regressor's wrist row at any other wrist state
    rng = np.random.default_rng(2)
    q1, v1, a1 = rng.uniform(-2, 2, (3, len(q)))
    probe_q, probe_v, probe_a = q.copy(), v.copy(), resp.vdot.copy()
    probe_q[:, 0], probe_v[:, 0], probe_a[:, 0] = q1, v1, a1
    form = m * a1 + alpha * v1 + beta + gamma * np.sin(q1) + delta * np.cos(q1) + epsilon * v1**2
    np.testing.assert_allclose(form, rows(probe_q, probe_v, probe_a) @ x, atol=1e-12)
    # the wrist simulated from the shoulders is the response's wrist
    coefficients = np.array([m, alpha, beta, gamma, delta, epsilon])
    wrist = simulate_wrist(coefficients, dt, q[0, 0], 0.0)
    assert np.abs(wrist - q[:, 0]).max() < 1e-4  # rad; linear coefficients between samples
    # the holding arm's combination 10 % off is recovered from the angles alone
    holding = _holding_arm_index(base)
    start = x.copy()
    start[holding] *= 1.1
    refined = refine_holding_arm(rows, start, holding, resp.t, q)
    assert refined.value == pytest.approx(x[holding], rel=0.01)
    assert refined.initial_residual_rms_rad > 20 * refined.residual_rms_rad  # guard: the start was visible
    # and jointly with the inverse-dynamics rows (the response's own torques; shoulder_right's scale 1)
    from brach_drake.model import B_ACTUATION

    applied = resp.u @ B_ACTUATION.T
    s3 = -applied[:, :, None] * np.array([0, 0, 1.0])[:, None]
    W = np.concatenate([base.columns(Y(q, v, resp.vdot)), s3], axis=2).reshape(-1, base.size + 1)
    b = (applied * np.array([0.0, 1.0, 0.0])).reshape(-1)
    count = 2 * np.pi / 8192 / np.sqrt(12)  # the GM6020's quantization as the angles' noise floor
    x_joint, joint = refine_jointly(rows, W, b, np.append(start, 1.0), holding, resp.t, q,
                                    min_angle_noise_rad=count)
    assert joint.value == x_joint[holding] == pytest.approx(x[holding], rel=0.01)
    np.testing.assert_allclose(x_joint[: base.size], x, atol=1e-3 * np.abs(x).max())


def test_the_wrist_output_error_flag_reaches_the_fit(tmp_path, monkeypatch):
    import brach_drake.commands.identify as command

    seen = {}

    class Reached(Exception):
        pass

    def recording_fit(*args, **kwargs):
        seen.update(kwargs)
        raise Reached

    t = np.arange(0.0, 2.0, 1e-3)
    log = ExcitationLog(t, np.zeros((len(t), 3)), np.zeros((len(t), 2)))
    write_session_log(tmp_path / "session.jsonl", log)
    monkeypatch.setattr(command, "fit", recording_fit)
    for flag, expected in (([], False), (["--wrist-output-error"], True)):
        with pytest.raises(Reached):
            identify_script.main(["--log", str(tmp_path / "session.jsonl"), "--out", str(tmp_path / "r.json"),
                                  *flag])
        assert seen["wrist_output_error"] is expected


def test_a_twelve_second_log_with_the_wrist_output_error_meets_every_target():
    # hidden robot 0, three 4 s periods, the joint fit (fit(..., wrist_output_error=True)): every
    # identifiable inertial combination within 3 %, the holding arm's too, and the friction within 10 %
    # (docs/identification.md: worst 2.3 % over seeds 0-4 and 10000-10004, identified_holding_arm.py)
    from brach_drake.identify.hidden import identify_hidden

    hidden = hidden_robot(PAPER_ROBOT, seed=0)
    summary, _, result = identify_hidden(hidden, PAPER_ROBOT, replace(load_excitation(), cycles=3),
                                         wrist_output_error=True)
    assert result.wrist_refinement is not None
    errors = dict(summary["relative_error"])
    inertial = {k: e for k, e in errors.items() if not k.startswith(("b_", "fc_", "torque_scale"))}
    friction = {k: e for k, e in errors.items() if k.startswith(("b_", "fc_"))}
    assert any(k.startswith("I_arm_left") for k in inertial) and len(friction) == 4
    assert max(inertial.values()) < INERTIAL_TOLERANCE, inertial
    assert max(friction.values()) < FRICTION_TOLERANCE, friction
