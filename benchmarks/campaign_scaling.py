"""Campaign scaling (not a test): seeds per second of the robustness campaign with 1, 2 and 4 local workers,
as a process pool (``--workers``) and as a Dask LocalCluster of worker processes (``--scheduler``), and the
executors' overhead per task.

    python benchmarks/campaign_scaling.py [--controller pid] [--seeds 8] [--workers 1,2,4] [--tasks 200]
        [--out benchmarks/results/campaign_scaling.json]

Throughput is measured warm: each executor first runs one swing per worker (importing Drake and planning
the swing, once per worker process), then the timed ``--seeds`` swings; the cold start is reported apart.
The overhead is the wall time per task of ``--tasks`` tasks that do nothing (the worker is ``dict``), through
:func:`brach_drake.sweep.run_tasks` with the results file written, serially, on a process pool and on Dask.
``--dask-profiler on`` keeps the Dask workers' statistical profiler (Dask's default). The machine's load
average is recorded around every measurement: on shared cores the numbers say what the executors cost, not
what the campaign would reach on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.campaign import robustness
from brach_drake.provenance import with_provenance
from brach_drake.sweep import SerialExecutor, process_pool, run_tasks, task_key, write_json_atomic

RESULTS = Path(__file__).parent / "results"


def _timed(tasks, worker, executor, out) -> tuple[float, list[dict]]:
    start = time.perf_counter()
    records = run_tasks(tasks, worker, out, executor=executor, key=task_key, progress=False, fresh=True)
    wall = time.perf_counter() - start
    errors = [r["error"] for r in records if "error" in r]
    if errors:
        raise RuntimeError(f"{len(errors)} tasks failed: {errors[0]}")
    return wall, records


def _campaign(executor, workers: int, tasks: list[dict], warm: list[dict], folder: Path) -> dict:
    load = os.getloadavg()[0]
    cold, _ = _timed(warm[:workers], robustness.run_one, executor, folder / "warm.jsonl")
    wall, records = _timed(tasks, robustness.run_one, executor, folder / "timed.jsonl")
    swing = [r["wall_time_s"] for r in records]  # timed inside the worker: the simulation alone
    return {"workers": workers, "cold_start_s": cold, "wall_s": wall, "seeds_per_s": len(tasks) / wall,
            "median_swing_s": float(np.median(swing)), "load_average_1min": [load, os.getloadavg()[0]]}


def _overhead(executor, n: int, folder: Path) -> dict:
    tasks = [{"i": i} for i in range(n)]
    _timed(tasks[:4], dict, executor, folder / "noop_warm.jsonl")  # workers up
    load = os.getloadavg()[0]
    wall, _ = _timed(tasks, dict, executor, folder / "noop.jsonl")
    return {"tasks": n, "wall_s": wall, "per_task_ms": 1000 * wall / n,
            "load_average_1min": [load, os.getloadavg()[0]]}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    simulated = tuple(c for c in robustness.CAMPAIGN_CONTROLLERS if c != "mcu")
    ap.add_argument("--controller", choices=simulated, default="pid",
                    help="the campaign's controller (default pid, the cheapest)")
    ap.add_argument("--seeds", type=cli.integer(1, 1000), default=8, help="timed swings per executor")
    ap.add_argument("--workers", type=cli.names(("1", "2", "4", "8")), default=("1", "2", "4"),
                    help="worker counts (default 1,2,4)")
    ap.add_argument("--tasks", type=cli.integer(10, 100_000), default=200, help="no-op tasks (overhead)")
    ap.add_argument("--dask-profiler", choices=("off", "on"), default="off",
                    help="the Dask workers' statistical profiler (default off, as docs/benchmarks.md says)")
    ap.add_argument("--out", type=cli.out_file, default=RESULTS / "campaign_scaling.json")
    args = ap.parse_args(argv)

    import dask
    import distributed

    flags = ["--controllers", args.controller, "--seeds", f"0:{args.seeds}"]
    tasks = robustness.campaign_tasks(robustness.campaign_args(flags))
    warm = robustness.campaign_tasks(robustness.campaign_args(["--controllers", args.controller,
                                                               "--seeds", "1000:1008"]))
    counts = [int(w) for w in args.workers]
    result: dict = {"controller": args.controller, "seeds": args.seeds, "cpu_count": os.cpu_count(),
                    "dask_worker_profiler": args.dask_profiler, "process_pool": [], "dask_local_cluster": []}
    profiler = {"distributed.worker.profile.enabled": args.dask_profiler == "on"}  # the nanny passes it on
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for k in counts:
            with process_pool(k) as pool:
                result["process_pool"].append(_campaign(pool, k, tasks, warm, folder))
                if k == counts[0]:
                    result["overhead_process_pool"] = _overhead(pool, args.tasks, folder)
            with dask.config.set(profiler), distributed.LocalCluster(
                    n_workers=k, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                    distributed.Client(cluster) as client:
                executor = client.get_executor()
                result["dask_local_cluster"].append(_campaign(executor, k, tasks, warm, folder))
                if k == counts[0]:
                    result["overhead_dask"] = _overhead(executor, args.tasks, folder)
            print(json.dumps({"workers": k, "pool": result["process_pool"][-1],
                              "dask": result["dask_local_cluster"][-1]}), flush=True)
        result["overhead_serial"] = _overhead(SerialExecutor(), args.tasks, folder)
    write_json_atomic(args.out, with_provenance(result), indent=2)
    print(json.dumps({k: v for k, v in result.items() if k.startswith("overhead")}))
    return result


if __name__ == "__main__":
    cli.run(main)
