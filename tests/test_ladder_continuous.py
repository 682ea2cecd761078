"""`diagrams/ladder.py --continuous` and `--pushes`: the traverse without stops, and under pushes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _ladder(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "diagrams" / "ladder.py"), *args],
        capture_output=True, text=True, timeout=900, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"},
    )


def test_continuous_ladder_catches_every_bar_without_stopping(tmp_path):
    r = _ladder("--continuous", "--spacings", "0.3,0.3,0.4", "--no-html", "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["mode"] == "continuous" and out["all_caught"] and len(out["swings"]) == 2
    assert [s["bar"] for s in out["swings"]] == [2, 3]
    for s in out["swings"]:
        assert s["caught"] and s["hand_error_m"] < 0.02  # the capture radius
    # no stop at the bars: the second swing follows the first catch at once (the traverse needs a
    # repositioning move and a hold of about a second in between)
    assert out["sim_time_s"] < sum(s["duration_s"] for s in out["swings"]) + 0.5
    assert json.loads((tmp_path / "ladder.json").read_text())["swings"] == out["swings"]


def test_continuous_refuses_the_traverse_controller_flags(tmp_path):
    r = _ladder("--continuous", "--controller", "mpc", "--out", str(tmp_path))
    assert r.returncode == 2 and "argument --continuous" in r.stderr and "Traceback" not in r.stderr


def test_ladder_pushes_are_reported_per_swing_and_reproducible(tmp_path):
    args = ("--spacings", "0.3,0.3", "--pushes", "2", "--seed", "5", "--no-html", "--json")
    runs = [_ladder(*args, "--out", str(tmp_path / str(k))) for k in range(2)]
    outs = [json.loads(r.stdout) for r in runs]
    assert [r.returncode for r in runs] == [0 if o["all_caught"] else 1 for o in outs]
    assert outs[0]["pushes"] == outs[1]["pushes"] and outs[0]["swings"] == outs[1]["swings"]
    (pushes,) = outs[0]["pushes"]
    assert len(pushes) == 2 and outs[0]["seed"] == 5
    for p in pushes:
        assert 2.0 <= np.hypot(*p["force_n"]) <= 6.0
        assert 0.0 <= p["start_s"] <= outs[0]["swings"][0]["duration_s"]
    assert outs[0]["max_attempts"] == 1  # the paper's PID does not retry
    for s in outs[0]["swings"]:
        assert s["attempts"] == 1 and s["caught_on_attempt"] == (1 if s["caught"] else None)


def test_ladder_with_the_mpc_says_which_swings_were_caught_on_which_attempt(tmp_path):
    r = _ladder("--spacings", "0.4,0.4", "--controller", "mpc", "--pushes", "1", "--seed", "3", "--no-html",
                "--out", str(tmp_path))
    out = json.loads((tmp_path / "ladder.json").read_text())
    assert r.returncode == (0 if out["all_caught"] else 1), r.stderr[-2000:]
    assert out["max_attempts"] == 3
    (s,) = out["swings"]
    assert f"swing 0: {'caught' if s['caught'] else 'MISSED'} bar 2 " in r.stdout
    if s["caught"]:
        assert f"on attempt {s['attempts']}" in r.stdout
        assert f"caught swings: 0 (attempt {s['attempts']}) of 1" in r.stdout
    else:
        assert "caught swings: none of 1" in r.stdout


def test_ladder_push_flags_are_checked(tmp_path):
    r = _ladder("--pushes", "1", "--push-force", "6", "2", "--out", str(tmp_path))
    assert r.returncode == 2 and "argument --push-force: LO 6 > HI 2" in r.stderr
    r = _ladder("--pushes", "-1", "--out", str(tmp_path))
    assert r.returncode == 2 and "argument --pushes" in r.stderr
