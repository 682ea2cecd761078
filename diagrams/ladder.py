"""Brachiation along a ladder: plan each distinct swing, simulate the whole traverse with grippers and roles:
the command `brach-drake ladder` (brach_drake/commands/ladder.py), run from a checkout with
the same flags (`python diagrams/ladder.py --help`)."""

from brach_drake import cli
from brach_drake.commands.ladder import main

if __name__ == "__main__":
    cli.run(main)
