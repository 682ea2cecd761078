"""The API reference (``make docs``): the Sphinx build of docs/ succeeds with no warning, a broken
cross-reference fails it, and each LeafSystem's table of ports is the built system's."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import sphinx  # noqa: F401  (a test dependency: without it this file fails, it does not skip)

from brach_drake.control.reference import SWING_CLOCK

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
SPHINX_FLAGS = ["-b", "html", "-E", "-q", "-W", "--keep-going", "-n"]  # those of the Makefile's `docs`


SWING_CLOCK_PAGE = """
    Clock
    =====

    .. autoclass:: brach_drake.control.reference.SwingClock
"""


def sphinx_build(src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "sphinx", *SPHINX_FLAGS, *extra, str(src), str(out)],
        capture_output=True, text=True, env=env, timeout=300,
    )


def one_page_project(tmp_path: Path, page: str, conf_extra: str = "") -> Path:
    """A project with the reference's own conf.py (extensions, nitpicky settings) and one page; without
    the whole-package check (coverage of every module)."""
    src = tmp_path / "src"
    src.mkdir(parents=True)
    (src / "conf.py").write_text(
        f"__file__ = {str(DOCS / 'conf.py')!r}\n"
        "exec(compile(open(__file__).read(), __file__, 'exec'))\n"
        "ports_check_coverage = False\n" + textwrap.dedent(conf_extra)
    )
    (src / "index.rst").write_text(textwrap.dedent(page))
    return src


def test_the_reference_builds_with_no_warning(tmp_path):
    result = sphinx_build(DOCS, tmp_path / "html", "-w", str(tmp_path / "warnings.txt"))
    warnings = (tmp_path / "warnings.txt").read_text()
    assert result.returncode == 0, warnings + result.stderr
    assert warnings == ""
    page = (tmp_path / "html" / "api" / "control.html").read_text()
    assert "Ports (read from a built instance)" in page
    # the existing notes are in the toctree, not moved
    assert all((tmp_path / "html" / f"{p.stem}.html").is_file() for p in DOCS.glob("*.md"))


def test_a_broken_cross_reference_fails_the_build(tmp_path):
    good = SWING_CLOCK_PAGE + """
    A reference into the library, :class:`brach_drake.control.reference.SwingClock`, and one to a
    third-party class, :class:`numpy.ndarray`, which the offline build exempts.
    """
    src = one_page_project(tmp_path, good)
    ok = sphinx_build(src, tmp_path / "ok")
    assert ok.returncode == 0, ok.stderr
    broken_ref = ":func:`brach_drake.control.reference.no_such_function`"
    src = one_page_project(tmp_path / "broken", good + f"\n{broken_ref}\n")
    broken = sphinx_build(src, tmp_path / "broken_out")
    assert broken.returncode != 0
    assert "reference target not found: brach_drake.control.reference.no_such_function" in broken.stderr


def test_a_leaf_systems_page_lists_its_ports(tmp_path):
    result = sphinx_build(one_page_project(tmp_path, SWING_CLOCK_PAGE), tmp_path / "out")
    assert result.returncode == 0, result.stderr
    html = (tmp_path / "out" / "index.html").read_text()
    table = html[html.index("Ports (read from a built instance)"):]
    row = table[table.index("swing_clock"):table.index("</tr>", table.index("swing_clock"))]
    assert f"<p>{SWING_CLOCK.size}</p>" in row  # the size of the signal's own layout
    assert "output" in table[: table.index("swing_clock")]


@pytest.mark.parametrize(
    "patch, message",
    [
        # the class docstring is the one source of a port's meaning: without its port section, none
        ("from brach_drake.control.reference import SwingClock as C\n"
         "C.__doc__ = C.__doc__.split('Output ports:')[0]\n", "has no stated meaning"),
        ("from brach_drake.control.reference import SwingClock as C\n"
         "C.__doc__ += '\\n    Input ports:\\n        ``no_such_port``: x\\n'\n",
         "name a port 'no_such_port' the system does not have"),
    ],
    ids=["missing-meaning", "stale-meaning"],
)
def test_a_port_without_meaning_or_a_stale_entry_fails_the_build(tmp_path, patch, message):
    result = sphinx_build(one_page_project(tmp_path, SWING_CLOCK_PAGE, patch), tmp_path / "out")
    assert result.returncode != 0
    assert message in result.stderr


def test_plain_text_bars_are_escaped_but_tables_and_literals_are_not():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from plaintext import escape_bars
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    assert escape_bars("|u| <= tau_max") == r"\|u\| <= tau_max"
    assert escape_bars("|v1 + v2| and |q|") == r"\|v1 + v2\| and \|q\|"
    for unchanged in ("``|x|``", "| cell | cell |", "+---+---+", "a | b", "|sub|_"):
        assert escape_bars(unchanged) == unchanged
