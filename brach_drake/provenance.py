"""Where a result came from: the package version, the git commit and the versions of Drake and numpy.

Every results file written by ``benchmarks/`` and ``diagrams/`` carries :func:`provenance` under the key
``"provenance"`` (:func:`with_provenance`), so a number quoted in ``docs/`` can be traced to the code and the
libraries that produced it.
"""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
from pathlib import Path

__all__ = ["provenance", "with_provenance"]

_PACKAGE = "brach_drake"


def _version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def _git_commit(directory: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout holding ``directory``; (None, None) outside a checkout (a wheel)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=directory, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=directory,
                                capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit or None, bool(status.strip())


def provenance() -> dict:
    """The package version, git commit (and whether the work tree had changes), Python, Drake and numpy."""
    commit, dirty = _git_commit(Path(__file__).resolve().parent)
    return {
        "package": _PACKAGE,
        "version": _version(_PACKAGE),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "drake": _version("drake"),
        "numpy": _version("numpy"),
    }


def with_provenance(result: dict) -> dict:
    """``result`` with a ``"provenance"`` entry (:func:`provenance`); the input is not modified."""
    if not isinstance(result, dict):
        raise TypeError(f"with_provenance expects a dict of results, got {type(result).__name__}")
    return {**result, "provenance": provenance()}
