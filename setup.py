"""The packaged sources: the top-level ``sdf/`` and ``embedded/`` entries that ``brach_drake/resources.py``
lists in PACKAGED_SOURCES. The wheel carries them as ``brach_drake/_sdf`` and ``brach_drake/_embedded``, so an
installed package plans with its models and builds its firmware; the sdist carries them at the top level, as
the checkout does (so a wheel built from the sdist has them too). An editable install reads the checkout's.
Everything else is in pyproject.toml."""

from __future__ import annotations

import runpy
import shutil
from collections.abc import Callable
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

ROOT = Path(__file__).resolve().parent
RESOURCES = runpy.run_path(str(ROOT / "brach_drake" / "resources.py"))  # stdlib only: no package import


def copy_packaged_sources(destination: Callable[[str], Path]) -> None:
    """Copy each packaged source directory's entries into ``destination(name)``, without build outputs."""
    ignore = shutil.ignore_patterns(*RESOURCES["EXCLUDED_NAMES"])
    for name, entries in RESOURCES["PACKAGED_SOURCES"].items():
        dest = destination(name)
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        for entry in entries:
            src = ROOT / name / entry
            if src.is_dir():
                shutil.copytree(src, dest / entry, ignore=ignore)
            elif src.is_file():
                shutil.copyfile(src, dest / entry)
            else:
                raise FileNotFoundError(f"packaged source {src} is missing (brach_drake/resources.py)")


class BuildPyWithSources(build_py):
    """``build_py`` plus the packaged sources as package data (not in an editable build: it uses the
    checkout's)."""

    def run(self) -> None:
        super().run()
        if not self.editable_mode:
            package = Path(self.build_lib) / RESOURCES["PACKAGE"]
            copy_packaged_sources(lambda name: package / RESOURCES["data_package"](name))


class SdistWithSources(sdist):
    """``sdist`` plus the packaged sources at the top level of the release tree."""

    def make_release_tree(self, base_dir: str, files: list[str]) -> None:
        super().make_release_tree(base_dir, files)
        copy_packaged_sources(lambda name: Path(base_dir) / name)


setup(cmdclass={"build_py": BuildPyWithSources, "sdist": SdistWithSources})
