"""The robustness campaign with the identified robot as the controllers' model, against the nominal model.

A hidden robot (``identify.hidden.hidden_robot``: masses and inertias +-20 %, friction) is identified in
simulation (``identify.hidden.identify_hidden``); then the campaign's per-seed swing
(:func:`brach_drake.campaign.robustness.run_one`) runs on the same seeds twice with the hidden robot as the
plant: once with the paper's robot as the controllers' model (the plan, the gains, the MPC's model), once
with the identified robot (the task's ``robot`` field, as ``--robot FILE`` sets it). ``--mismatch`` is the
campaign's per-seed spread on top of the hidden robot (default 0: the plant is the hidden robot). The swings
run as a resumable sweep (``brach_drake.sweep.run_tasks``: ``--workers N`` local processes, records streamed
to the results file's ``.jsonl`` beside it).

    python benchmarks/identified_campaign.py [--hidden-seed 0] [--cycles 3] [--seeds 0:20]
        [--controllers mpc] [--mismatch 0] [--workers 1] [--out benchmarks/results/identified_campaign.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.identify.hidden import hidden_robot, identify_hidden, load_excitation
from brach_drake.params import PAPER_ROBOT
from brach_drake.provenance import with_provenance
from brach_drake.sweep import add_sweep_arguments, run_tasks, sweep_options, task_key

RESULTS = Path(__file__).parent / "results"
MODELS = ("nominal", "identified")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hidden-seed", type=cli.integer(0), default=0, help="hidden robot's seed (default 0)")
    ap.add_argument("--cycles", type=cli.integer(1, 100), default=3,
                    help="excitation periods of the identification run (default 3)")
    ap.add_argument("--seeds", default="0:20", help="the campaign's seed range A:B (default 0:20)")
    ap.add_argument("--controllers", default="mpc",
                    help="comma-separated, as the campaign's --controllers (default mpc)")
    ap.add_argument("--mismatch", default="0", help="the campaign's per-seed spread on the plant (default 0)")
    add_sweep_arguments(ap, workers=1)
    ap.add_argument("--out", type=cli.out_file, default=RESULTS / "identified_campaign.json",
                    help="results file (JSON; the swings stream to the same name with .jsonl)")
    return ap.parse_args(argv)


def _rates(records: list[dict], controllers) -> dict:
    out = {}
    for c in controllers:
        rows = [r for r in records if r["controller"] == c]
        distances = np.array([r["final_distance_m"] for r in rows])
        out[c] = {
            "runs": len(rows),
            "first_attempt": sum(bool(r["caught_first_attempt"]) for r in rows) / len(rows),
            "caught": sum(bool(r["caught"]) for r in rows) / len(rows),
            "mean_final_distance_m": float(np.mean(distances)),
            "p90_final_distance_m": float(np.percentile(distances, 90)),
            "max_final_distance_m": float(np.max(distances)),
            "missed_first_attempt_seeds": [r["seed"] for r in rows if not r["caught_first_attempt"]],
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
    base_tasks = campaign_tasks(campaign)  # the paper's robot as the model: no "robot" field
    tasks = []
    for key, model in zip(MODELS, (None, identified), strict=True):
        extra = {"plant": hidden.to_dict()} | ({} if model is None else {"robot": model.to_dict()})
        tasks += [dict(task, **extra, model=key) for task in base_tasks]
    done = run_tasks(tasks, run_one, key=task_key, desc="swings",
                     **sweep_options(args, args.out.with_suffix(".jsonl")))
    failed = [r for r in done if "error" in r]
    if failed:
        raise RuntimeError(f"{len(failed)} swings failed, e.g. {failed[0]['error']}")
    records = {key: [r for r, t in zip(done, tasks, strict=True) if t["model"] == key] for key in MODELS}
    result = {
        "hidden_seed": args.hidden_seed,
        "hidden_robot": hidden.to_dict(),
        "identified_robot": identified.to_dict(),
        "identification_relative_error": summary["relative_error"],
        "wrist_rate_source": fit.wrist_rate_source,
        "cycles": args.cycles,
        "seeds": [campaign.seeds.start, campaign.seeds.stop],
        "mismatch": campaign.mismatch,
        "controllers": list(campaign.controllers),
        **{key: _rates(records[key], campaign.controllers) for key in MODELS},
        "records": records,
        "workers": args.workers,
        "wall_time_s": time.perf_counter() - start,
    }
    for key in MODELS:
        print(key, json.dumps(result[key]), flush=True)
    args.out.write_text(json.dumps(with_provenance(result), indent=2) + "\n")
    return result


if __name__ == "__main__":
    cli.run(main)
