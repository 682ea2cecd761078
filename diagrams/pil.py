"""Processor in the loop: one swing with the firmware cross-compiled for a Cortex-M4F and run by QEMU:
the command `brach-drake pil` (brach_drake/commands/pil.py), run from a checkout with
the same flags (`python diagrams/pil.py --help`)."""

from brach_drake import cli
from brach_drake.commands.pil import main

if __name__ == "__main__":
    cli.run(main)
