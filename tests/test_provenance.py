"""Results carry where they came from: package, commit, Drake and numpy versions."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pydrake
import pytest

from brach_drake.provenance import provenance, with_provenance

ROOT = Path(__file__).resolve().parents[1]


def test_provenance_names_this_checkout_and_the_libraries():
    p = provenance()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert p["git_commit"] == head
    assert isinstance(p["git_dirty"], bool)
    assert p["numpy"] == np.__version__
    # the wheel's metadata directory beside the pydrake that is imported, read without importlib.metadata
    site = Path(pydrake.__file__).resolve().parents[1]
    infos = [d.name for d in site.glob("drake-*.dist-info")]
    assert infos == [f"drake-{p['drake']}.dist-info"]
    assert p["package"] == "brach_drake" and p["version"]


def test_with_provenance_keeps_the_result():
    r = {"success_rate": 0.97}
    out = with_provenance(r)
    assert out["success_rate"] == 0.97 and "provenance" in out and "provenance" not in r
    with pytest.raises(TypeError, match="dict of results"):
        with_provenance([1, 2])
