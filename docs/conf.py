"""Sphinx configuration of brach-drake's API reference (``make docs``; built with ``-W --keep-going -n``)."""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))  # the checkout's brach_drake before any installed copy
sys.path.insert(0, str(DOCS / "_ext"))

project = "brach-drake"
author = "brach-drake contributors"
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "myst_parser",
    "plaintext",
    "ports",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_ext"]

# docstrings: Google style (napoleon). The port sections of the LeafSystems' docstrings ("Ports:",
# "Input ports:", "Output ports:", one ``name`` (size): meaning entry per port) render like "Args:", and
# the ports extension reads the meanings from them.
napoleon_google_docstring = True
napoleon_numpy_docstring = False
_PORT_SECTIONS = ("Ports", "Input ports", "Output ports", "Input port", "Output port")
napoleon_custom_sections = [(heading, "params_style") for heading in _PORT_SECTIONS]
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "signature"

# nitpicky (-n): every cross-reference must resolve, except to objects of the standard library and the
# third-party libraries, which this offline build has no inventory for (no intersphinx). Only those
# namespaces are exempt; every reference into brach_drake must resolve.
nitpicky = True
_EXTERNAL = [
    # third-party
    "np", "numpy", "pydrake", "matplotlib", "scipy", "numba", "serial", "dask", "distributed",
    # standard library
    "collections", "concurrent", "enum", "os", "pathlib", "typing", "dataclasses", "subprocess",
    "threading", "socket", "io", "argparse", "types", "ctypes", "asyncio", "http", "json",
]
nitpick_ignore_regex = [(r"py:.*", rf"({'|'.join(_EXTERNAL)})\..*")]
# pathlib.Path, unqualified where autodoc cannot evaluate a signature's string annotations (a name imported
# only under TYPE_CHECKING in the same signature, as plan_io's SwingPlan)
nitpick_ignore = [("py:class", "Path")]
# napoleon splits a parametrized annotation of an attribute at its comma (``tuple[float, float]`` gives the
# target ``tuple[float``); the fragments are not names to resolve
nitpick_ignore_regex.append((r"py:class", r"tuple\[.*"))

myst_heading_anchors = 3
html_theme = "alabaster"
html_title = "brach-drake"
