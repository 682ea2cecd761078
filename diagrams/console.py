"""The operator console in the browser:
the command `brach-drake console` (brach_drake/commands/console.py), run from a checkout with
the same flags (`python diagrams/console.py --help`)."""

from brach_drake import cli
from brach_drake.commands.console import main

if __name__ == "__main__":
    cli.run(main)
