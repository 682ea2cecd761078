"""The robustness campaign (:mod:`brach_drake.campaign.robustness`): ``brach-drake campaign``, its results
stream by default ``benchmarks/results/robustness.jsonl`` when run as this script.

    python benchmarks/robustness.py [--controllers pid,pid_iol,tvlqr,mpc,oracle,mcu] [--seeds 0:200]
        [--workers 2 | --scheduler ADDRESS] [--out benchmarks/results/robustness.jsonl] ... [--json]

``--help`` lists every flag.
"""

from __future__ import annotations

from pathlib import Path

from brach_drake import cli
from brach_drake.commands.campaign import main

RESULTS = Path(__file__).parent / "results"

if __name__ == "__main__":
    cli.run(lambda: main(default_out=RESULTS / "robustness.jsonl"))
