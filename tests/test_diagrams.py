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
