"""One swing with the host-built firmware in the loop:
the command `brach-drake hil` (brach_drake/commands/hil.py), run from a checkout with
the same flags (`python diagrams/hil.py --help`)."""

from brach_drake import cli
from brach_drake.commands.hil import main

if __name__ == "__main__":
    cli.run(main)
