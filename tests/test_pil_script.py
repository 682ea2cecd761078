"""diagrams/pil.py without QEMU or the ARM toolchain: one line naming the tool and its install target, exit 2,
before any work (no traceback), like every other script's user error."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _fake_tools(directory: Path, *names: str) -> str:
    """A PATH of one directory holding stand-ins for ``names`` (only looked up, never run)."""
    directory.mkdir()
    for name in names:
        exe = directory / name
        exe.write_text("#!/bin/sh\nexit 1\n")
        exe.chmod(0o755)
    return str(directory)


@pytest.mark.parametrize(
    "present, missing, target",
    [
        (("arm-none-eabi-gcc",), "qemu-system-arm", "qemu"),
        (("qemu-system-arm",), "arm-none-eabi-gcc", "toolchain"),
    ],
)
def test_pil_script_without_a_tool_exits_2_with_one_line(tmp_path, present, missing, target):
    path = _fake_tools(tmp_path / "bin", *present)
    r = subprocess.run(
        [sys.executable, str(ROOT / "diagrams" / "pil.py"), "--json"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
        env={**os.environ, "PATH": path, "MPLBACKEND": "Agg"},
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert lines == [f"pil.py: error: {missing} is not on PATH: `make -C embedded {target}` installs it "
                     "(root or sudo)"], r.stderr
    assert r.stdout == ""  # nothing planned, nothing run
