"""`diagrams/ladder.py --continuous`: the ladder crossed without stopping, in the ladder plant."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
