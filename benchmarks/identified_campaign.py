"""The robustness campaign with the identified robot as the controllers' model, against the nominal model.

A hidden robot (``identify.hidden.hidden_robot``: masses and inertias +-20 %, friction) is identified in
simulation (``identify.hidden.identify_hidden``); then the campaign's per-seed swing
(:func:`brach_drake.campaign.robustness.run_one`) runs on the same seeds twice with the hidden robot as the
plant: once with the paper's robot as the controllers' model (the plan, the gains, the MPC's model), once
with the identified robot (the task's ``robot`` field, as ``--robot FILE`` sets it). ``--mismatch`` is the
campaign's per-seed spread on top of the hidden robot (default 0: the plant is the hidden robot).

    python benchmarks/identified_campaign.py [--hidden-seed 0] [--cycles 3] [--seeds 0:20]
        [--controllers mpc] [--mismatch 0] [--out benchmarks/results/identified_campaign.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from brach_drake import cli
from brach_drake.identify.hidden import hidden_robot, identify_hidden, load_excitation
from brach_drake.params import PAPER_ROBOT
from brach_drake.provenance import with_provenance

RESULTS = Path(__file__).parent / "results"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hidden-seed", type=cli.integer(0), default=0, help="hidden robot's seed (default 0)")
    ap.add_argument("--cycles", type=cli.integer(1, 100), default=3,
                    help="excitation periods of the identification run (default 3)")
    ap.add_argument("--seeds", default="0:20", help="the campaign's seed range A:B (default 0:20)")
    ap.add_argument("--controllers", default="mpc",
                    help="comma-separated, as the campaign's --controllers (default mpc)")
    ap.add_argument("--mismatch", default="0", help="the campaign's per-seed spread on the plant (default 0)")
    ap.add_argument("--out", type=cli.out_file, default=RESULTS / "identified_campaign.json",
                    help="results file (JSON)")
    return ap.parse_args(argv)


def _rates(records: list[dict], controllers) -> dict:
    out = {}
    for c in controllers:
        rows = [r for r in records if r["controller"] == c]
        out[c] = {
            "runs": len(rows),
            "first_attempt": sum(bool(r["caught_first_attempt"]) for r in rows) / len(rows),
            "caught": sum(bool(r["caught"]) for r in rows) / len(rows),
            "mean_final_distance_m": sum(r["final_distance_m"] for r in rows) / len(rows),
        }
    return out


def main(argv=None) -> dict:
    # the campaign (brach_drake.campaign, --robot FILE) checks its flags
    from brach_drake.campaign.robustness import campaign_args, campaign_tasks, run_one

    args = parse_args(argv)
    campaign = campaign_args(
        ["--controllers", args.controllers, "--seeds", args.seeds, "--mismatch", args.mismatch]
    )
    hidden = hidden_robot(PAPER_ROBOT, args.hidden_seed)
    start = time.perf_counter()
    summary, _, fit = identify_hidden(hidden, PAPER_ROBOT, replace(load_excitation(), cycles=args.cycles))
    identified = fit.robot
    tasks = campaign_tasks(campaign)  # the paper's robot as the model: no "robot" field
    records = {}
    for key, model in (("nominal", None), ("identified", identified)):
        extra = {"plant": hidden.to_dict()} | ({} if model is None else {"robot": model.to_dict()})
        records[key] = [run_one(dict(task, **extra)) for task in tasks]
        print(key, json.dumps(_rates(records[key], campaign.controllers)), flush=True)
    result = {
        "hidden_seed": args.hidden_seed,
        "hidden_robot": hidden.to_dict(),
        "identified_robot": identified.to_dict(),
        "identification_relative_error": summary["relative_error"],
        "cycles": args.cycles,
        "seeds": [campaign.seeds.start, campaign.seeds.stop],
        "mismatch": campaign.mismatch,
        "controllers": list(campaign.controllers),
        "nominal": _rates(records["nominal"], campaign.controllers),
        "identified": _rates(records["identified"], campaign.controllers),
        "records": records,
        "wall_time_s": time.perf_counter() - start,
    }
    args.out.write_text(json.dumps(with_provenance(result), indent=2) + "\n")
    return result


if __name__ == "__main__":
    cli.run(main)
