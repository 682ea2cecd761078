"""Where the project's non-Python sources are, installed or in a checkout: the SDFormat models (``sdf/``) and
the MCU firmware (``embedded/``).

A checkout (or an editable install) keeps them at the top level, next to the package. A wheel carries them as
package data, ``brach_drake/_sdf`` and ``brach_drake/_embedded`` (``setup.py`` copies :data:`PACKAGED_SOURCES`
into the build tree). :func:`source_dir` finds either, through ``importlib.resources``.

An installed package's directory is not the place for build outputs, so :func:`writable_embedded` mirrors the
installed firmware sources into a user cache directory (:func:`build_root`) where ``make`` can write its
``build/``. This module imports only the standard library: ``setup.py`` reads it by path.
"""

from __future__ import annotations

import filecmp
import importlib.metadata
import importlib.resources
import os
import shutil
from pathlib import Path

PACKAGE = "brach_drake"
PACKAGED_SOURCES: dict[str, tuple[str, ...]] = {
    "sdf": ("bar.sdf", "brachiation_robot.sdf"),
    "embedded": ("Makefile", "PROTOCOL.md", "firmware", "host", "pil", "target", "tests", "test_vectors"),
}
"""The top-level directories the wheel carries, each with the entries (files or whole directories) it takes:
the firmware's sources and tests, never its ``build/``."""
BUILD_DIR_ENV = "BD_BUILD_DIR"
"""Environment variable naming the writable directory an installed package builds its firmware in."""
EXCLUDED_NAMES = ("__pycache__", "build", "*.o", "*.so", "*.elf", "*.gcda", "*.gcno")
"""Never copied into the wheel or the build mirror: build outputs."""


def data_package(name: str) -> str:
    """The package-data directory inside ``brach_drake`` that carries the top-level ``name`` directory."""
    if name not in PACKAGED_SOURCES:
        raise ValueError(f"no packaged source directory {name!r}: one of {', '.join(PACKAGED_SOURCES)}")
    return f"_{name}"


def source_dir(name: str) -> Path:
    """The ``name`` sources (``"sdf"`` or ``"embedded"``): the wheel's package data when installed, else the
    checkout's top-level directory next to the package (a source tree or an editable install)."""
    package = Path(str(importlib.resources.files(PACKAGE)))
    installed = package / data_package(name)
    return installed if installed.is_dir() else package.parent / name


def is_installed(path: Path) -> bool:
    """True when ``path`` is package data of an installed (non-editable) wheel."""
    path = Path(path)
    return path.parent == Path(str(importlib.resources.files(PACKAGE))) and path.name.startswith("_")


def build_root() -> Path:
    """Where an installed package builds its firmware: ``$BD_BUILD_DIR``, else
    ``$XDG_CACHE_HOME/brach_drake/embedded-<version>`` (``~/.cache`` without XDG_CACHE_HOME)."""
    env = os.environ.get(BUILD_DIR_ENV)
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / PACKAGE / f"embedded-{importlib.metadata.version(PACKAGE)}"


def sync_tree(source: Path, dest: Path) -> Path:
    """Make ``dest`` hold exactly ``source``'s files (outside ``dest/build``, which is kept): a file is copied
    only when missing or different, so ``make`` rebuilds exactly what changed. Returns ``dest``."""
    ignore = shutil.ignore_patterns(*EXCLUDED_NAMES)
    dest.mkdir(parents=True, exist_ok=True)
    names = set(os.listdir(source)) - ignore(str(source), os.listdir(source))
    for name in names:
        src, dst = source / name, dest / name
        if src.is_dir():
            if dst.exists() and not dst.is_dir():
                dst.unlink()
            sync_tree(src, dst)
        elif not dst.is_file() or not filecmp.cmp(src, dst, shallow=False):
            if dst.is_dir():
                shutil.rmtree(dst)
            tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)  # a concurrent reader sees the old file or the new, never half of one
    for name in set(os.listdir(dest)) - names:
        if name == "build" or name.startswith("."):
            continue
        stale = dest / name
        shutil.rmtree(stale) if stale.is_dir() else stale.unlink()
    return dest


def writable_embedded() -> Path:
    """The firmware sources in a directory where their build may write: the checkout's ``embedded/``, or for
    an installed package a mirror of its package data in :func:`build_root`."""
    path = source_dir("embedded")
    return sync_tree(path, build_root()) if is_installed(path) else path
