"""The command-line checks every script in ``diagrams/`` and ``benchmarks/`` shares: flag validators, errors.

Flags are checked by argparse ``type=`` callables, so a bad value ends in argparse's own
``error: argument --flag: ...`` (exit 2) that names the flag and the allowed range, before any work starts.
:func:`run` turns a library ``ValueError`` raised later (a bar out of reach, a plan for another robot) into
the same kind of message, never a traceback::

    ap.add_argument("--duration", type=cli.real(0.05, 10.0), help="swing time T [s]")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out"))
    ...
    if __name__ == "__main__":
        cli.run(main)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from .params import in_interval, interval

__all__ = ["real", "integer", "real_list", "out_dir", "out_file", "existing_file", "run", "EXIT_USAGE"]

EXIT_USAGE = 2  # argparse's exit code for a user error
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention


def _check_range(x: float, lo, hi, lo_open: bool, hi_open: bool, kind: str) -> None:
    if not in_interval(x, lo, hi, lo_open, hi_open):
        raise argparse.ArgumentTypeError(
            f"{x:g} is out of range: must be a finite {kind} in {interval(lo, hi, lo_open, hi_open)}"
        )


def real(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """``type=`` for a finite float in [lo, hi] (open ends with ``lo_open``/``hi_open``); nan and inf fail."""

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(
                f"{text!r} is not finite: must be a finite number in {interval(lo, hi, lo_open, hi_open)}"
            )
        _check_range(x, lo, hi, lo_open, hi_open, "number")
        return x

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """``type=`` for an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            x = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        _check_range(x, lo, hi, False, False, "integer")
        return x

    parse.__name__ = "integer"
    return parse


def real_list(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], tuple[float, ...]]:
    """``type=`` for a comma-separated, non-empty list of finite floats, each in the range."""
    return _list_of(real(lo, hi, lo_open=lo_open, hi_open=hi_open), "numbers, e.g. 0.3,0.4")


def integer_list(lo: int | None = None, hi: int | None = None) -> Callable[[str], tuple[int, ...]]:
    """``type=`` for a comma-separated, non-empty list of integers, each in [lo, hi]."""
    return _list_of(integer(lo, hi), "integers, e.g. 1,3")


def _list_of(one: Callable[[str], object], what: str) -> Callable[[str], tuple]:
    def parse(text: str) -> tuple:
        items = [s.strip() for s in text.split(",")]
        if not items or any(not s for s in items):
            raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated {what}")
        values = []
        for s in items:
            try:
                values.append(one(s))
            except argparse.ArgumentTypeError as err:
                raise argparse.ArgumentTypeError(f"item {s!r}: {err}") from None
        return tuple(values)

    parse.__name__ = "list"
    return parse


def seed_range(text: str) -> range:
    """``type=`` for a seed range ``A:B`` (integers, 0 <= A < B): the seeds A .. B - 1."""
    try:
        a, b = (int(v, 10) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected A:B with integers 0 <= A < B") from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"{text!r}: expected A:B with integers 0 <= A < B")
    return range(a, b)


seed_range.__name__ = "seed range"


def names(allowed: Sequence[str]) -> Callable[[str], tuple[str, ...]]:
    """``type=`` for a comma-separated list of distinct names, each one of ``allowed``."""
    allowed = tuple(allowed)

    def parse(text: str) -> tuple[str, ...]:
        items = tuple(n.strip() for n in text.split(",") if n.strip())
        bad = [n for n in items if n not in allowed]
        if not items or bad or len(set(items)) != len(items):
            raise argparse.ArgumentTypeError(
                f"{text!r}: need distinct names from {', '.join(allowed)}"
                + (f" (unknown: {', '.join(bad)})" if bad else "")
            )
        return items

    parse.__name__ = "names"
    return parse


def out_dir(text: str) -> Path:
    """``type=`` for an output directory: it may not exist yet, but it must not be a file, and the nearest
    existing ancestor must be a writable directory (checked now, before any work)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is an existing file, not a directory")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: {parent} is a file, so the directory cannot be created")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {parent} is not writable")
    return path


def out_file(text: str) -> Path:
    """``type=`` for an output file: not a directory, and its directory exists or can be created."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, expected a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text!r} is not writable")
    out_dir(str(path.parent))
    return path


def existing_file(text: str) -> Path:
    """``type=`` for an input file that must exist."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} does not exist or is not a file")
    return path


def run(main: Callable[[], object], prog: str | None = None) -> None:
    """Run a script's ``main()`` and exit with its code: an int is the exit code, anything else (a summary
    dict, None) exits 0. A ``ValueError`` from the library is a user error: ``prog: error: ...`` on stderr,
    exit 2. Ctrl-C exits 130 with one line, no traceback."""
    prog = prog or Path(sys.argv[0]).name
    try:
        code = main()
    except ValueError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        sys.exit(EXIT_USAGE)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(code if isinstance(code, int) and not isinstance(code, bool) else 0)
