"""Results carry where they came from: package, commit, Drake and numpy versions."""

from __future__ import annotations

import re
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


# files that are not results: an excitation design read back as an input
_NOT_RESULTS = {"brach_drake/commands/identify.py"}
_WRITE = re.compile(r"(?:write_text\(json\.dumps|write_json_atomic)\((?P<args>[^\n]*)")


def _unstamped_writes(text: str) -> list[str]:
    """The results writes of a script's source whose object is not wrapped in ``with_provenance``."""
    out = []
    for m in _WRITE.finditer(text):
        args = m.group("args")
        if "write_json_atomic" in m.group(0):  # write_json_atomic(path, obj, ...)
            args = args.split(",", 1)[1] if "," in args else args
        if "with_provenance(" not in args:
            out.append(m.group(0).strip())
    return out


def test_every_results_file_records_its_provenance():
    scripts = [*ROOT.glob("benchmarks/*.py"), *ROOT.glob("diagrams/*.py"),
               *ROOT.glob("brach_drake/commands/*.py"), *ROOT.glob("brach_drake/campaign/*.py")]
    missing = {}
    for path in scripts:
        rel = path.relative_to(ROOT).as_posix()
        if rel in _NOT_RESULTS:
            continue
        bad = _unstamped_writes(path.read_text())
        if bad:
            missing[rel] = bad
    assert not missing, f"results written without provenance: {missing}"


def test_the_scan_can_fail():
    assert _unstamped_writes('out.write_text(json.dumps(summary, indent=2))') == [
        "write_text(json.dumps(summary, indent=2))"]
    assert _unstamped_writes("write_json_atomic(path, result, indent=2)") == [
        "write_json_atomic(path, result, indent=2)"]
    assert _unstamped_writes("write_json_atomic(path, with_provenance(result), indent=2)") == []
