"""``brach-drake <command>``: the project's experiments as commands of the installed package.

Each command is a module of this package with ``main(argv)``: its flags are those of the ``diagrams/`` script
of the same job, a thin wrapper around it (``python diagrams/plan_swing.py`` is ``brach-drake plan``).
A command's module is imported only when it runs, so ``brach-drake --help`` starts at once.

    brach-drake --help
    brach-drake plan --spacing 0.4 --json
    brach-drake hil --help
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from .. import cli


@dataclass(frozen=True)
class Command:
    """One ``brach-drake`` command: its module in this package (None: not yet movable out of a checkout's
    script), the checkout's script that runs the same job, and a one-line summary."""

    module: str | None
    script: str
    summary: str


COMMANDS: dict[str, Command] = {
    "plan": Command("plan", "diagrams/plan_swing.py", "plan one swing with iLQR, save and plot it"),
    "swing": Command("swing", "diagrams/swing.py", "simulate one tracked swing"),
    "ladder": Command("ladder", "diagrams/ladder.py", "traverse a ladder of bars"),
    "study": Command("study", "diagrams/design_study.py", "the design study (paper Sec. VI-B), --scale"),
    "campaign": Command("campaign", "benchmarks/robustness.py", "the robustness campaign over seeds"),
    "hil": Command("hil", "diagrams/hil.py", "one swing with the host-built firmware in the loop"),
    "pil": Command("pil", "diagrams/pil.py", "one swing with the firmware on an emulated Cortex-M4F"),
    "console": Command("console", "diagrams/console.py", "the operator console in the browser"),
    "identify": Command("identify", "diagrams/identify.py", "identify the swing model from a log"),
    "free-swing": Command("free_swing", "diagrams/free_swing.py", "the passive swing, with an animation"),
    "continuous": Command("continuous", "diagrams/continuous.py", "continuous brachiation along a ladder"),
    "ricochetal": Command("ricochetal", "diagrams/ricochetal.py", "a ricochetal swing with flight"),
}
"""Every command, in the order ``--help`` lists them."""

PROG = "brach-drake"


def _parser() -> argparse.ArgumentParser:
    width = max(map(len, COMMANDS))
    listing = "\n".join(f"  {name:<{width}}  {c.summary}" for name, c in COMMANDS.items())
    ap = argparse.ArgumentParser(
        prog=PROG,
        description="The project's experiments as commands of the installed package.",
        epilog=f"commands:\n{listing}\n\n`{PROG} <command> --help` shows a command's flags.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("command", choices=COMMANDS, metavar="command", help="one of the commands below")
    return ap


def run_command(name: str, argv: Sequence[str]) -> object:
    """Run command ``name`` with its flags ``argv``; returns what its ``main`` returns (an exit code or its
    summary). A command that is not yet in the package is a usage error (exit 2) naming its script."""
    command = COMMANDS[name]
    prog = f"{PROG} {name}"
    if command.module is None:
        print(f"{prog}: error: not yet available from an installed package: run {command.script} from a "
              "checkout", file=sys.stderr)
        return cli.EXIT_USAGE
    module = importlib.import_module(f"{__name__}.{command.module}")
    script_name, sys.argv[0] = sys.argv[0], prog  # argparse's default prog: usage and errors name the command
    try:
        return module.main(list(argv))
    finally:
        sys.argv[0] = script_name


def main(argv: Sequence[str] | None = None) -> None:
    """The ``brach-drake`` entry point: the first argument picks the command, the rest are its flags; exits
    with the command's status (2 on a bad command or flag, naming it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = _parser()
    if not argv or argv[0] in ("-h", "--help"):
        ap.print_help(sys.stdout if argv else sys.stderr)
        sys.exit(0 if argv else cli.EXIT_USAGE)
    name = ap.parse_args(argv[:1]).command
    cli.run(lambda: run_command(name, argv[1:]), prog=f"{PROG} {name}")
