"""The design study (paper Sec. VI-B), --scale:
the command `brach-drake study` (brach_drake/commands/study.py), run from a checkout with
the same flags (`python diagrams/design_study.py --help`)."""

from brach_drake import cli
from brach_drake.commands.study import main

if __name__ == "__main__":
    cli.run(main)
