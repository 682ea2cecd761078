"""``python -m brach_drake.commands``: the ``brach-drake`` entry point without its script."""

from . import main

main()
