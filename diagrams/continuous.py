"""Continuous brachiation along a ladder:
the command `brach-drake continuous` (brach_drake/commands/continuous.py), run from a checkout with
the same flags (`python diagrams/continuous.py --help`)."""

from brach_drake import cli
from brach_drake.commands.continuous import main

if __name__ == "__main__":
    cli.run(main)
