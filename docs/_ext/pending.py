"""A Sphinx extension: the warnings of the modules whose docstrings do not build clean yet, counted.

Every module of brach_drake is in the reference, but in the modules listed in :data:`PENDING_MODULES` the
docstrings still make Sphinx warn (a broken cross-reference, reST that docutils or napoleon cannot parse).
Those files are other work's, so their fixes come with it. Until then a warning located in such a module's
docstrings (or in the signature of one of its objects) does not fail the build: it is counted instead,
and each of these is a warning (so a failure of the ``-W`` build):

- a listed module has more warnings than listed (a new one);
- a listed module has none (it builds clean now: delete it here).

Fewer warnings than listed is reported (lower the number). The API reference's index shows the list.
Every other warning (the pages, the clean modules, the ports tables, any module not listed) fails the
build as usual.
"""

from __future__ import annotations

import collections
import logging as pylogging
import os
import re

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx import addnodes
from sphinx.util import logging

logger = logging.getLogger(__name__)

_DOCSTRING_OF = re.compile(r"docstring of ([A-Za-z_][\w.]*)")


def pending_module(name: str | None) -> str | None:
    """The listed module that owns a module or object name (the longest listed prefix), or None."""
    best = None
    for module in PENDING_MODULES:
        if name and (name == module or name.startswith(module + ".")):
            best = module if best is None or len(module) > len(best) else best
    return best


def _owner(record) -> str | None:
    """The object or module a warning record is located in, if the location names one."""
    location = getattr(record, "location", None)
    if isinstance(location, nodes.Node):
        node = location
        while node is not None:  # inside an object's description: its signature names its module
            signatures = [node] if isinstance(node, addnodes.desc_signature) else (
                [c for c in node.children if isinstance(c, addnodes.desc_signature)]
                if isinstance(node, addnodes.desc) else []
            )
            for signature in signatures:
                if signature.get("module"):
                    return f"{signature['module']}.{signature.get('fullname', '')}"
            node = node.parent
        location = logging.get_node_location(location) or ""
    if isinstance(location, str):
        m = _DOCSTRING_OF.search(location)
        if m:
            return m[1]
    m = _DOCSTRING_OF.search(record.getMessage())
    return m[1] if m else None


class _CountPending:
    """A logging filter, first on Sphinx's warning handler: counts and drops the listed modules' warnings."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()

    def filter(self, record) -> bool:
        if record.levelno < 30 or getattr(record, "type", None) == "pending":
            return True
        module = pending_module(_owner(record))
        if module is None:
            return True
        self.counts[module] += 1
        return False


_counter = _CountPending()


def install_filter(app) -> None:
    for handler in pylogging.getLogger(logging.NAMESPACE).handlers:
        if isinstance(handler, logging.WarningStreamHandler) and _counter not in handler.filters:
            handler.filters.insert(0, _counter)


def check_counts(app, exception) -> None:
    if exception is not None:
        return
    for module, listed in sorted(PENDING_MODULES.items()):
        seen = _counter.counts[module]
        if seen == 0:
            logger.warning("%s builds clean now: delete it from docs/_ext/pending.py", module,
                           type="pending", subtype="clean")
        elif seen > listed:
            logger.warning("%s has %d docstring warnings, more than the %d listed in docs/_ext/pending.py: "
                           "fix the new ones (build with PENDING_DOCS=show to see them)",
                           module, seen, listed, type="pending", subtype="new")
        elif seen < listed:
            logger.info("%s: %d docstring warnings, fewer than the %d listed: lower the number in "
                        "docs/_ext/pending.py", module, seen, listed)
    total = sum(_counter.counts.values())
    logger.info("pending: %d docstring warnings in %d listed modules did not fail the build "
                "(docs/_ext/pending.py)", total, len(PENDING_MODULES))


class PendingModules(Directive):
    """The list of :data:`PENDING_MODULES`, for the reference's index."""

    def run(self):
        items = nodes.bullet_list()
        for module, count in sorted(PENDING_MODULES.items()):
            text = f"{module}: {count} warning{'s' if count != 1 else ''}"
            items += nodes.list_item("", nodes.paragraph(text=text))
        return [items]


def setup(app):
    app.add_directive("pending-modules", PendingModules)
    if os.environ.get("PENDING_DOCS") != "show":
        app.connect("builder-inited", install_filter)
        app.connect("build-finished", check_counts)
    return {"version": "1", "parallel_read_safe": False, "parallel_write_safe": True}


# The modules whose docstrings still warn, each with its number of warnings (Sphinx 9.0, docutils 0.22).
PENDING_MODULES: dict[str, int] = {
    "brach_drake.control.controller": 1,
    "brach_drake.control.pid": 3,
    "brach_drake.control.reference": 4,
    "brach_drake.control.robust_swing": 5,
    "brach_drake.control.tvlqr": 1,
    "brach_drake.hardware.bridge": 5,
    "brach_drake.hardware.interface": 5,
    "brach_drake.hardware.link": 4,
    "brach_drake.hardware.link_mpc": 1,
    "brach_drake.hardware.pil": 1,
    "brach_drake.hardware.session": 4,
    "brach_drake.traverse": 2,
    "brach_drake.traverse.animation": 1,
    "brach_drake.traverse.gripper": 3,
    "brach_drake.traverse.plant": 2,
    "brach_drake.traverse.results": 1,
    "brach_drake.traverse.sequencer": 3,
    "brach_drake.traverse.simulator": 4,
}
