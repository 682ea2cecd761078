"""The passive swing, with an animation:
the command `brach-drake free-swing` (brach_drake/commands/free_swing.py), run from a checkout with
the same flags (`python diagrams/free_swing.py --help`)."""

from brach_drake import cli
from brach_drake.commands.free_swing import main

if __name__ == "__main__":
    cli.run(main)
