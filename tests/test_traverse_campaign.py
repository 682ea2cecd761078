"""benchmarks/traverse_pushes.py: its summary counts and its flag checks (the campaign is a benchmark)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "traverse_pushes.py"


def _campaign():
    spec = importlib.util.spec_from_file_location("traverse_pushes_campaign", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _swing(index, caught, attempts, early=0):
    return {"index": index, "caught": caught, "attempts": attempts, "early_misses": early,
            "hand_error_m": 0.003 if caught else 0.2, "push_n": 4.0, "push_start_s": 0.1}


def test_summary_counts_traverses_swings_and_attempts():
    records = [
        {"controller": "mpc", "seed": 0, "completed": True, "wall_time_s": 5.0, "sim_time_s": 7.0,
         "swings": [_swing(0, True, 1), _swing(1, True, 2, 1), _swing(2, True, 3, 2)]},
        {"controller": "mpc", "seed": 1, "completed": False, "wall_time_s": 3.0, "sim_time_s": 4.0,
         "swings": [_swing(0, True, 1), _swing(1, False, 3, 1)]},
        {"controller": "pid", "seed": 0, "key": "k", "error": "boom"},
    ]
    s = _campaign().summarize(records, ("mpc", "pid"))
    mpc = s["controllers"]["mpc"]
    assert "pid" not in s["controllers"] and s["worker_errors"] == 1
    assert mpc["num_traverses"] == 2 and mpc["completed_rate"] == 0.5
    assert (mpc["num_swings_begun"], mpc["swings_caught_first_attempt"], mpc["swings_caught_with_retries"],
            mpc["swings_missed"]) == (5, 2, 2, 1)
    assert mpc["caught_on_attempt"] == {"1": 2, "2": 1, "3": 1}
    assert mpc["early_miss_reports"] == 4
    assert [(f["seed"], f["swing"]) for f in mpc["failures"]] == [(1, 1)]
    assert mpc["wall_per_sim_s"] == pytest.approx(8.0 / 11.0)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seeds", "5:2"], "argument --seeds"),
        (["--controllers", "mpc,nope"], "unknown: nope"),
        (["--force", "6", "2"], "argument --force: LO = 6.0 must be <= HI = 2.0"),
        (["--swings", "0"], "argument --swings"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(tmp_path, args, message):
    r = subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--out", str(tmp_path / "r.jsonl")],
        capture_output=True, text=True, timeout=300, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "r.jsonl").exists()
