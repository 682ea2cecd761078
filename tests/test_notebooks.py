"""Every notebook runs headless from a clean kernel; the free-swing diagram script gives sane output."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from brach_drake.params import PAPER_ROBOT

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert any(p.name == "01_model.ipynb" for p in NOTEBOOKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: clear the outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path):
    nb = nbformat.read(path, as_version=4)
    # The kernel spec "python3" launches `python -m ipykernel_launcher`; jupyter_client substitutes
    # sys.executable for "python", so the kernel is this interpreter (the venv's).
    client = NotebookClient(
        nb,
        kernel_name="python3",
        timeout=300,
        resources={"metadata": {"path": str(path.parent)}},
        extra_arguments=[],
        allow_errors=False,
    )
    client.execute()  # raises CellExecutionError, naming the cell, at the first cell that fails


def _data_url_payloads(html: str) -> list[bytes]:
    """The Meshcat commands a static page replays: base64 msgpack blobs fetched from data URLs."""
    pattern = r'fetch\("data:application/octet-binary;base64,([^"]+)"\)'
    return [base64.b64decode(m) for m in re.findall(pattern, html)]


def test_free_swing_script(tmp_path):
    out = tmp_path / "fs"
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "diagrams" / "free_swing.py"),
            "--json",
            "--out",
            str(out),
            "--spacing",
            "0.4",
        ],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # exactly one JSON object on stdout
    L = PAPER_ROBOT.arm_length_m

    # Outputs exist and are what they claim to be.
    png = Path(summary["plot"]).read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 20_000
    html = Path(summary["html"]).read_text()
    assert Path(summary["html"]).parent == out and len(html) > 200_000
    # Self-contained: no external scripts, styles or fetches; the scene and the animation are embedded.
    assert not re.search(r"<script[^>]+src=", html)
    assert not re.search(r"<link[^>]+href=\"https?:", html)
    assert not re.search(r"fetch\(\"https?:", html)
    payloads = _data_url_payloads(html)
    assert payloads
    blob = b"".join(payloads)
    assert b"set_animation" in blob and b"brachiation_robot" in blob and b"arm_right" in blob

    # The numbers make physical sense.
    assert summary["t_freefall_s"] == pytest.approx(0.3101, abs=2e-4)  # docs/model.md
    assert summary["duration_s"] == pytest.approx(2 * summary["t_freefall_s"])  # default: one swing time T
    assert summary["energy_drift_j"] < 1e-6 * abs(summary["energy_initial_j"])
    # The hand cannot fall below 2 L (both arms straight down) and does get close to it for 0.4 m bars.
    assert -2 * L - 1e-9 <= summary["min_hand_height_m"] < -1.9 * L
    # ... and it is lowest at T_freefall (the script samples every 2 ms).
    assert summary["t_min_hand_height_s"] == pytest.approx(summary["t_freefall_s"], abs=3e-3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--spacing", "0.7"], "Reachable distances are 0.06 m (gripper width) <= |P| < 0.6196 m"),
        (["--spacing", "nan"], "argument --spacing: 'nan' is not finite"),
        (["--robot", "disturbance", "--spacing", "2.5"], "< 2 m (2 x arm length)"),
        (["--duration", "0"], "argument --duration: 0 is out of range"),
        (["--duration", "1e12"], "argument --duration: 1e+12 is out of range"),
        (["--duration", "inf"], "argument --duration: 'inf' is not finite"),
    ],
)
def test_free_swing_script_rejects_bad_arguments(argv, message, capsys, tmp_path):
    from brach_drake.scripts import free_swing_args  # the script's command line (diagrams/free_swing.py)

    with pytest.raises(SystemExit) as err:
        free_swing_args([*argv, "--out", str(tmp_path / "never")])
    assert err.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
