"""requirements.lock pins every dependency of pyproject.toml, inside its range, with hashes."""

from __future__ import annotations

import re
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _pins(text: str) -> dict[str, tuple[str, int]]:
    """name -> (version, number of hashes) of a pip-compile lock file."""
    pins: dict[str, tuple[str, int]] = {}
    for block in re.split(r"\n(?=[A-Za-z0-9])", text):
        m = re.match(r"([A-Za-z0-9_.\-]+)==([^\s\\]+)", block)
        if m:
            pins[canonicalize_name(m.group(1))] = (m.group(2), block.count("--hash=sha256:"))
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    reqs += [Requirement(r) for r in project["optional-dependencies"]["test"]]
    return reqs


def test_every_dependency_is_pinned_in_range_with_hashes():
    pins = _pins((ROOT / "requirements.lock").read_text())
    problems = []
    for req in _requirements():
        name = canonicalize_name(req.name)
        if name not in pins:
            problems.append(f"{req.name}: not in requirements.lock")
            continue
        version, hashes = pins[name]
        if not req.specifier.contains(version, prereleases=True):
            problems.append(f"{req.name}=={version} is outside {req.specifier}")
        if hashes == 0:
            problems.append(f"{req.name}: no hash")
    assert not problems, "requirements.lock is stale (run make lock): " + "; ".join(problems)
    assert all(h > 0 for _, h in pins.values())


def test_the_check_can_fail():
    pins = _pins("drake==1.40.0 \\\n    --hash=sha256:00\nnumpy==2.0.0\n")
    assert pins == {"drake": ("1.40.0", 1), "numpy": ("2.0.0", 0)}
    req = Requirement("drake>=1.51")
    assert not req.specifier.contains(pins["drake"][0])
