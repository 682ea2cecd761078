"""A Sphinx extension: the project's docstrings are plain text with Google-style sections; two of their
plain-text habits mean something else to reST and napoleon, so they are translated before napoleon reads
them (nothing else is changed, and no warning is hidden):

- ``|u| <= tau_max``: bars are an absolute value (or a norm), not a reST substitution; they are escaped.
- a constant's, attribute's or property's docstring whose first line reads ``what it is (unit): more`` is
  a sentence, not napoleon's ``type: description``; napoleon would take the words before the colon as a
  type (which nitpicky mode then tries to resolve as classes), so such a docstring is kept as written.
"""

from __future__ import annotations

import re

_BARS = re.compile(r"(?<![\\|`])\|(?=\S)([^|`\n]+?)(?<=\S)\|(?![|_`])")
_TABLE_LINE = re.compile(r"^\s*(\+[-=+]+\+|\|\s.*\s\|)\s*$")  # a grid table's border or row


def escape_bars(line: str) -> str:
    if _TABLE_LINE.match(line):
        return line
    return _BARS.sub(r"\\|\1\\|", line)


_AS_WRITTEN: dict[tuple[str, str], list[str]] = {}


def translate(app, what, name, obj, options, lines) -> None:
    lines[:] = [escape_bars(line) for line in lines]
    first = next((line for line in lines if line.strip()), "")
    if what in ("data", "attribute", "property") and re.search(r"(?<!:):(?!:)", first):
        _AS_WRITTEN[(what, name)] = list(lines)


def keep_as_written(app, what, name, obj, options, lines) -> None:
    written = _AS_WRITTEN.pop((what, name), None)
    if written is not None:
        lines[:] = written


def setup(app):
    app.connect("autodoc-process-docstring", translate, priority=300)  # before napoleon (500)
    app.connect("autodoc-process-docstring", keep_as_written, priority=510)  # after it
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
