"""The MCU's TVLQR under impulsive pushes, in the loop (:mod:`brach_drake.campaign.hil_pushes`).

    python benchmarks/hil_tvlqr_pushes.py [--seeds 20 | --seeds A:B] [--variants tvlqr,onboard,python]
        [--workers 1 | --scheduler ADDRESS] [--out benchmarks/results/hil_tvlqr_pushes.json] ... [--json]

``--help`` lists every flag.
"""

from __future__ import annotations

from pathlib import Path

from brach_drake import cli
from brach_drake.campaign.hil_pushes import main

RESULTS = Path(__file__).parent / "results"

if __name__ == "__main__":
    cli.run(lambda: main(default_out=RESULTS / "hil_tvlqr_pushes.json"))
