"""Regenerate golden.json from the Python codec: python embedded/test_vectors/make_golden.py

The vectors are made by :mod:`brach_drake.hardware.protocol.golden` (the C tests, embedded/tests/test_main.c,
and the Python tests, tests/test_protocol.py, both check their codec against this one file).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from brach_drake.hardware.protocol.golden import render  # noqa: E402

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    (HERE / "golden.json").write_text(render())
    print(f"wrote {HERE / 'golden.json'}")
