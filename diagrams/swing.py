"""Plan and track one swing; print the hand's final error and peak torque:
the command `brach-drake swing` (brach_drake/commands/swing.py), run from a checkout with
the same flags (`python diagrams/swing.py --help`)."""

from brach_drake import cli
from brach_drake.commands.swing import main

if __name__ == "__main__":
    cli.run(main)
