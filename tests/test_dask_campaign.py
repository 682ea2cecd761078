"""Campaigns on Dask (``--scheduler ADDRESS``): the robustness campaign on a ``distributed.LocalCluster``, and
on a real ``dask scheduler`` with two ``dask worker`` processes over TCP on localhost, one of them killed
mid-campaign. Each gives the records of a local serial run on the same seeds; a killed worker loses no
finished record, and the rerun computes exactly the tasks that were not finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import dask
import distributed
import pytest

from brach_drake import sweep
from brach_drake.campaign import robustness
from brach_drake.commands import main as brach_drake
from brach_drake.sweep import DaskProfilerWarning, SerialExecutor, run_tasks, task_key

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--controllers", "pid", "--seeds", "0:4"]
"""The campaign the tests run: four pushed, mismatched swings of the cascaded PID (the cheapest one)."""
VARYING = ("wall_time_s",)
"""Record fields that depend on the machine, not on the swing."""
START_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 600.0
PROFILER = "distributed.worker.profile.enabled"


def _swing(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in VARYING}


def _by_key(path: Path) -> dict[str, dict]:
    """The last record of each key in a results stream (a rerun appends)."""
    records = [json.loads(line) for line in path.read_text().splitlines()]
    return {r["key"]: r for r in records}


@pytest.fixture(scope="module")
def local_records() -> dict[str, dict]:
    """The campaign's records computed serially in this process: the reference."""
    tasks = robustness.campaign_tasks(robustness.campaign_args(FLAGS))
    records = run_tasks(tasks, robustness.run_one, None, executor=SerialExecutor(), key=task_key,
                        progress=False)
    assert len(records) == 4 and not any("error" in r for r in records)
    return {r["key"]: _swing(r) for r in records}


def test_campaign_command_on_a_local_cluster_equals_the_local_run(tmp_path, local_records, capsys):
    """``brach-drake campaign --scheduler``: workers are threads of this process, reached over TCP."""
    out = tmp_path / "r.jsonl"
    with dask.config.set({PROFILER: False}), warnings.catch_warnings():
        warnings.simplefilter("error", DaskProfilerWarning)
        with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                      dashboard_address=None) as cluster, pytest.raises(SystemExit) as e:
            brach_drake(["campaign", *FLAGS, "--scheduler", cluster.scheduler_address, "--out", str(out),
                         "--json"])
    assert e.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["executor"] == cluster.scheduler_address and summary["worker_errors"] == 0
    assert {k: _swing(r) for k, r in _by_key(out).items()} == local_records
    assert summary["controllers"]["pid"]["num_swings"] == 4


def test_workers_that_run_the_profiler_are_warned_of():
    """Dask's default worker samples its threads every 10 ms; a campaign's swings ran up to 2x slower."""
    with dask.config.set({PROFILER: True}), distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with pytest.warns(DaskProfilerWarning, match=f"1 Dask worker.*{sweep.PROFILER_OFF}"), \
                sweep.dask_executor(cluster.scheduler_address) as executor:
            assert executor.submit(dict, a=1).result() == {"a": 1}


def test_an_unreachable_scheduler_is_a_usage_error_naming_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "r.jsonl"
    with pytest.raises(SystemExit) as e:
        brach_drake(["campaign", *FLAGS, "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--scheduler tcp://127.0.0.1:9: cannot connect" in err, err


@contextmanager
def _processes(tmp_path: Path, env: dict):
    """Start processes (Popen) by the test; on exit SIGKILL every one still running, by its own pid."""
    started: list[subprocess.Popen] = []

    def start(*args: str, name: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - the process owns it
        p = subprocess.Popen(args, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in started:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def _dask(command: str) -> str:
    """The ``dask`` console script of this interpreter's environment (dask[distributed] is a dependency)."""
    path = Path(sys.executable).parent / "dask"
    assert path.is_file(), f"{path}: dask[distributed] is a dependency of the package"
    return str(path)


def test_a_killed_worker_loses_no_finished_record_and_the_rerun_completes_the_rest(tmp_path, local_records):
    """A real scheduler and two worker processes (one thread each, no nanny) over TCP. When the first record
    is on disk, one worker is SIGKILLed while it computes. The scheduler allows no retry here
    (``allowed-failures`` 0; Dask's default gives a dead worker's tasks to another worker up to 3 times), so
    its tasks in flight end as error records. The rerun computes exactly those, on the surviving worker, and
    appends them: the file's earlier lines are untouched, and the records equal the local run's."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "MPLBACKEND": "Agg", "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
           **dict([sweep.PROFILER_OFF.split("=")])}
    scheduler_file = tmp_path / "scheduler.json"
    out = tmp_path / "r.jsonl"
    with _processes(tmp_path, env) as start:
        start(_dask("scheduler"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(scheduler_file), name="scheduler")
        workers = [
            start(_dask("worker"), "worker", "--scheduler-file", str(scheduler_file), "--nthreads", "1",
                  "--no-nanny", "--no-dashboard", "--memory-limit", "0", "--name", name,
                  "--local-directory", str(tmp_path / name), name=name)
            for name in ("worker-a", "worker-b")
        ]
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.exists():
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)

        argv = [*FLAGS, "--scheduler", address, "--out", str(out)]
        first: dict = {}
        run = threading.Thread(target=lambda: first.update(robustness.main(argv)), daemon=True)
        run.start()
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while not (out.exists() and out.read_bytes().count(b"\n") >= 1):
            assert run.is_alive() and time.monotonic() < deadline, "no record before the kill"
            time.sleep(0.05)
        os.kill(workers[0].pid, signal.SIGKILL)
        workers[0].wait(timeout=30)
        run.join(RUN_TIMEOUT_S)
        assert not run.is_alive() and first, "the first run did not end"

        after_first = out.read_bytes()
        records = _by_key(out)
        finished = {k for k, r in records.items() if "error" not in r}
        failed = {k for k, r in records.items() if "error" in r}
        assert len(records) == 4 and finished and failed
        assert all("KilledWorker" in records[k]["error"] for k in failed), records
        assert first["worker_errors"] == len(failed)

        second = robustness.main(argv)
        assert second["worker_errors"] == 0 and second["controllers"]["pid"]["num_swings"] == 4

    final = out.read_bytes()
    assert final.startswith(after_first)  # nothing written before is rewritten or lost
    appended = [json.loads(line) for line in final[len(after_first):].splitlines()]
    assert {r["key"] for r in appended} == failed  # the rerun computed exactly the unfinished tasks
    assert {k: _swing(r) for k, r in _by_key(out).items()} == local_records


def test_an_executor_and_a_scheduler_together_are_refused(tmp_path):
    with pytest.raises(ValueError, match="an executor or a scheduler address, not both"):
        run_tasks([{"i": 0}], dict, tmp_path / "r.jsonl", executor=SerialExecutor(), scheduler="tcp://x:1",
                  key=task_key)
    assert not (tmp_path / "r.jsonl").exists()
