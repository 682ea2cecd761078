"""The excitation through the host-built firmware, like any swing; the fit reads that session's log."""

from dataclasses import replace

import numpy as np
import pytest

from brach_drake.commands import identify as identify_script  # diagrams/identify.py runs this command
from brach_drake.identify import IdentificationError, fit
from brach_drake.identify.estimate import FilterOptions
from brach_drake.identify.firmware import excitation_plan, excite_through_firmware
from brach_drake.identify.hidden import compare, hidden_robot, load_excitation, true_base
from brach_drake.identify.simulate import ACTUATOR_DELAY_S
from brach_drake.identify.telemetry import read_session_log
from brach_drake.layout import SWING_STATE
from brach_drake.params import PAPER_ROBOT

RUN_S = 2.0  # the excitation's first 2 s (the fit needs >= 1.6 s)
ENCODER_STEP_RAD = 2 * np.pi / 8192  # the GM6020's 13-bit encoder


def test_the_excitation_runs_through_the_firmware_and_the_fit_reads_its_log(tmp_path):
    pytest.importorskip("serial")
    true_robot = hidden_robot(PAPER_ROBOT, seed=0)
    path, run = excite_through_firmware(
        true_robot, PAPER_ROBOT, replace(load_excitation(), cycles=1), tmp_path / "session.jsonl",
        duration_s=RUN_S,
    )
    assert run["faults"] == [] and run["frames_dropped"] == 0
    log = read_session_log(path)
    # 100 Hz telemetry over the run; the shoulder angles are the plant's, to the encoder's resolution and
    # the frames' 1 ms time stamps (two ticks of the fastest shoulder)
    assert len(log.t) >= 0.9 * RUN_S / 0.01 and np.all(np.diff(log.t) > 0)
    plant_q = np.column_stack([np.interp(log.t, run["t"], q) for q in SWING_STATE.read(run["x"], "q").T])
    shoulders = SWING_STATE.slice("q_actuated")
    speed = np.abs(SWING_STATE.read(run["x"], "v_actuated")).max()
    assert np.abs(log.q[:, shoulders] - plant_q[:, shoulders]).max() < 2 * ENCODER_STEP_RAD + 2e-3 * speed
    # the commanded torques are the MCU's (clamped to the motors' continuous torque) and they moved it
    assert np.abs(log.u).max() <= PAPER_ROBOT.motor.continuous_torque_nm + 1e-6
    plan = excitation_plan(PAPER_ROBOT, load_excitation())
    planned = np.column_stack([np.interp(log.t, plan.t, q) for q in SWING_STATE.read(plan.x, "q_actuated").T])
    assert np.abs(log.q[:, shoulders] - planned).max() < 0.1  # the PID tracked the excitation
    # the fit reads the session's log: 2 s is too poorly excited, and the refusal names the parameters
    with pytest.raises(IdentificationError, match=r"too poorly excited to identify .*\(std "):
        identify_script.main(["--log", str(path), "--out", str(tmp_path / "robot.json"), "--decimate", "1",
                              "--actuator-delay", str(ACTUATOR_DELAY_S)])
    # forced through, the best-seen combination (the whole robot's first moment) and the relative torque
    # scale still come out near the truth (independent: the hidden robot's own parameters)
    result = fit(PAPER_ROBOT, log.t, log.q, log.u, FilterOptions(decimate=1),
                 actuator_delay_s=ACTUATOR_DELAY_S, max_relative_std=np.inf)
    rows = compare(result, true_base(PAPER_ROBOT, true_robot))
    first_moment = next(k for k in rows if k.startswith("m_body"))
    scale = next(k for k in rows if k.startswith("torque_scale"))
    assert rows[first_moment]["relative_error"] < 0.05
    assert rows[scale]["relative_error"] < 0.05
