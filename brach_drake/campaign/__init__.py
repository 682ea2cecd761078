"""The campaigns: seeded experiments over many swings or traverses, each a resumable, locked sweep
(:mod:`brach_drake.sweep`) on local worker processes or a Dask cluster (``--scheduler ADDRESS``).

* :mod:`.robustness`: one pushed, mismatched swing per (controller, seed) (``brach-drake campaign``,
  ``benchmarks/robustness.py``);
* :mod:`.traverse`: pushed traverses of a ladder (``benchmarks/traverse_pushes.py``);
* :mod:`.hil_pushes`: the MCU's TVLQR under impulsive pushes, in the loop
  (``benchmarks/hil_tvlqr_pushes.py``);
* :mod:`.robots`: the controllers' model and the plant's robot (``--robot FILE``, ``--plant FILE``).

Each campaign's ``main(argv, default_out)`` is its command line; the ``benchmarks/`` scripts call it with
their results folder. The workers (``run_one``) are importable top-level functions, so any worker process
of any machine with this package installed runs them.
"""
