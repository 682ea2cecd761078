"""Identify the swing model from an excitation log, or hold identification to a hidden robot in simulation:
the command `brach-drake identify` (brach_drake/commands/identify.py), run from a checkout with
the same flags (`python diagrams/identify.py --help`)."""

from brach_drake import cli
from brach_drake.commands.identify import main

if __name__ == "__main__":
    cli.run(main)
