"""Plan one swing with iLQR, save and plot it:
the command `brach-drake plan` (brach_drake/commands/plan.py), run from a checkout with
the same flags (`python diagrams/plan_swing.py --help`)."""

from brach_drake import cli
from brach_drake.commands.plan import main

if __name__ == "__main__":
    cli.run(main)
