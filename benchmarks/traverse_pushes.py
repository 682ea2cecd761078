"""The traverse campaign (:mod:`brach_drake.campaign.traverse`), its results stream by default
``benchmarks/results/traverse_pushes.jsonl``.

    python benchmarks/traverse_pushes.py [--controllers mpc,pid] [--seeds 0:40] [--swings 5]
        [--workers 1 | --scheduler ADDRESS] [--out benchmarks/results/traverse_pushes.jsonl] ... [--json]

``--help`` lists every flag.
"""

from __future__ import annotations

from pathlib import Path

from brach_drake import cli
from brach_drake.campaign.traverse import main

RESULTS = Path(__file__).parent / "results"

if __name__ == "__main__":
    cli.run(lambda: main(default_out=RESULTS / "traverse_pushes.jsonl"))
