"""The wheel's package data: the top-level ``sdf/`` and ``embedded/`` sources (the entries
``brach_drake/resources.py`` lists in PACKAGED_SOURCES) copied into the build tree as ``brach_drake/_sdf`` and
``brach_drake/_embedded``, so an installed package plans with its models and builds its firmware. The checkout
keeps them at the top level; an editable install reads them there. Everything else is in pyproject.toml."""

from __future__ import annotations

import runpy
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
RESOURCES = runpy.run_path(str(ROOT / "brach_drake" / "resources.py"))  # stdlib only: no package import


class BuildPyWithSources(build_py):
    """``build_py`` plus the packaged sources (not in an editable build, which uses the checkout's)."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return
        ignore = shutil.ignore_patterns(*RESOURCES["EXCLUDED_NAMES"])
        for name, entries in RESOURCES["PACKAGED_SOURCES"].items():
            dest = Path(self.build_lib) / RESOURCES["PACKAGE"] / RESOURCES["data_package"](name)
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


setup(cmdclass={"build_py": BuildPyWithSources})
