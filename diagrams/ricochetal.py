"""A ricochetal swing with flight:
the command `brach-drake ricochetal` (brach_drake/commands/ricochetal.py), run from a checkout with
the same flags (`python diagrams/ricochetal.py --help`)."""

from brach_drake import cli
from brach_drake.commands.ricochetal import main

if __name__ == "__main__":
    cli.run(main)
