"""The diagram scripts' command-line contract: each runs headless and prints one JSON object."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> dict:
    r = subprocess.run(
        [sys.executable, str(ROOT / "diagrams" / script), *args, "--json"],
        capture_output=True, text=True, timeout=600, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def test_plan_swing_script(tmp_path):
    out = _run("plan_swing.py", "--spacing", "0.4", "--duration", "0.66", "--out", str(tmp_path))
    for key in ("initial_cost", "final_cost", "iterations", "converged", "solve_time_s", "final_hand_error_m",
                "final_speed", "max_abs_torque_nm", "T_s", "N"):
        assert key in out
    assert out["converged"] and out["N"] == 300 and out["T_s"] == pytest.approx(0.66)
    assert out["final_hand_error_m"] < 0.01 and out["final_cost"] < 0.01 * out["initial_cost"]
    assert Path(out["plot"]).stat().st_size > 10_000 and Path(out["plan"]).is_file()


def test_swing_script_tracks_to_the_bar():
    out = _run("swing.py", "--spacing", "0.3")
    assert out["final_hand_error_m"] < 0.01
    assert 0 < out["peak_torque_nm"] <= 1.2 + 1e-9


def test_disturbance_rejection_script(tmp_path):
    out = _run("disturbance_rejection.py", "--out", str(tmp_path))
    for case in ("config_only", "config_plus_task"):
        assert {"max_error_m", "final_error_m", "final_error_x_m", "final_error_z_m"} <= set(out[case])
    assert out["config_plus_task"]["final_error_m"] <= 0.01
    assert out["config_plus_task"]["final_error_m"] < 0.5 * out["config_only"]["final_error_m"]
    assert (tmp_path / "hand_error.png").is_file() and (tmp_path / "joints.png").is_file()


def _run_raw(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "diagrams" / script), *args],
        capture_output=True, text=True, timeout=600, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"},
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--torque-limit", "nan"], "argument --torque-limit: 'nan' is not finite"),
        (["--torque-limit", "-1"], "argument --torque-limit: -1 is out of range"),
        (["--duration", "inf"], "argument --duration: 'inf' is not finite"),
        (["--duration", "1e12"], "argument --duration: 1e+12 is out of range"),
        (["--spacing", "0.9"], "argument --spacing/--height: next bar at (x, z) = (0.9, 0) m"),
    ],
)
def test_plan_swing_script_rejects_bad_values_before_any_work(tmp_path, args, message):
    r = _run_raw("plan_swing.py", *args, "--out", str(tmp_path / "never"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "never").exists()


def test_plan_swing_script_refuses_an_out_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("keep")
    r = _run_raw("plan_swing.py", "--out", str(f))
    assert r.returncode == 2 and "argument --out" in r.stderr and f.read_text() == "keep"


def test_plan_swing_script_reports_a_plan_that_misses_the_bar(tmp_path):
    r = _run_raw("plan_swing.py", "--duration", "1e-3", "--out", str(tmp_path), "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 1 and out["converged"] is False
    assert out["final_hand_error_m"] > 0.5 and "beyond the capture radius" in out["reason"]


@pytest.mark.parametrize(
    "script, args, message",
    [
        ("swing.py", ["--spacing", "0.3", "--torque-limit", "nan"], "--torque-limit: 'nan' is not finite"),
        ("swing.py", ["--spacing", "0.3", "--torque-limit", "-1"], "--torque-limit: -1 is out of range"),
        ("swing.py", ["--spacing", "5"], "argument --spacing/--height: next bar at"),
        ("swing.py", ["--spacing", "0.3", "--alpha", "inf"], "argument --alpha: 'inf' is not finite"),
        ("disturbance_rejection.py", ["--torque-limit", "nan"], "--torque-limit: 'nan' is not finite"),
        ("disturbance_rejection.py", ["--iol-kp", "-5"], "argument --iol-kp: -5 is out of range"),
    ],
)
def test_tracking_scripts_reject_bad_values(script, args, message):
    r = _run_raw(script, *args)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_swing_script_help_is_whole():
    r = _run_raw("swing.py", "--help")
    assert r.returncode == 0 and "same torque limit the controller then tracks with" in r.stdout
