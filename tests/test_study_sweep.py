"""The sweep machinery (brach_drake.sweep) under faults: two runs on one file, a killed parent, damaged
resumed lines, worker exceptions, atomic summaries and the design-study script's path checks."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from brach_drake.sweep import (
    DamagedRecordWarning,
    SerialExecutor,
    SweepLockedError,
    lock_path,
    read_results,
    run_tasks,
    write_json_atomic,
)

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


# --- workers (top-level: pool workers unpickle them by name) ----------------------------------------------


def square(task: dict) -> dict:
    """A robot-agnostic worker; leaves a marker per call in task["calls"] (if given)."""
    if task.get("calls"):
        (Path(task["calls"]) / f"{task['i']}@{time.monotonic_ns()}@{os.getpid()}").touch()
    time.sleep(task.get("sleep_s", 0.0))
    if task["i"] == task.get("fail_at"):
        raise RuntimeError(f"task {task['i']} fails on purpose")
    return {"i": task["i"], "square": task["i"] ** 2, "pid": os.getpid()}


def task_key(task: dict) -> str:
    return f"i={task['i']}"


def calls(count_dir: Path) -> list[int]:
    return sorted(int(p.name.split("@")[0]) for p in count_dir.iterdir())


def tasks_for(n: int, count_dir: Path | None = None, **extra) -> list[dict]:
    return [{"i": i, "calls": str(count_dir) if count_dir else "", **extra} for i in range(n)]


def _sweep_in_subprocess(out: Path, count_dir: Path, n: int, sleep_s: float, max_workers: int = 1,
                         **popen) -> subprocess.Popen:
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(TESTS)!r})
        from test_study_sweep import square, task_key, tasks_for
        from brach_drake.sweep import run_tasks
        from pathlib import Path
        run_tasks(tasks_for({n}, Path({str(count_dir)!r}), sleep_s={sleep_s}), square, {str(out)!r},
                  key=task_key, max_workers={max_workers}, progress=False)
    """)
    return subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, **popen)


def _wait_for(condition, timeout_s: float = 60.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


# --- the generic machinery ----------------------------------------------------------------------------------


def test_run_tasks_streams_resumes_and_records_worker_errors(tmp_path):
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    out = tmp_path / "r.jsonl"
    tasks = tasks_for(5, count_dir, fail_at=3)
    records = run_tasks(tasks, square, out, key=task_key, executor=SerialExecutor(), progress=False)
    assert [r["key"] for r in records] == [f"i={i}" for i in range(5)]
    assert [r.get("square") for r in records] == [0, 1, 4, None, 16]
    assert "RuntimeError: task 3 fails on purpose" in records[3]["error"]
    assert calls(count_dir) == [0, 1, 2, 3, 4] and _lines(out) == 5
    # Resume: the four good ones are done; the error is retried (and now succeeds).
    for p in count_dir.iterdir():
        p.unlink()
    fixed = [dict(t, fail_at=None) for t in tasks]
    again = run_tasks(fixed, square, out, key=task_key, executor=ThreadPoolExecutor(2), progress=False)
    assert calls(count_dir) == [3] and [r["square"] for r in again] == [0, 1, 4, 9, 16]
    # Fresh: everything again.
    for p in count_dir.iterdir():
        p.unlink()
    run_tasks(fixed, square, out, key=task_key, executor=SerialExecutor(), progress=False, fresh=True)
    assert calls(count_dir) == [0, 1, 2, 3, 4] and _lines(out) == 5


def test_run_tasks_bad_input(tmp_path):
    records = run_tasks(tasks_for(3), square, None, key=task_key, max_workers=1, progress=False)
    assert [r["square"] for r in records] == [0, 1, 4] and all(r["pid"] == os.getpid() for r in records)
    with pytest.raises(ValueError, match="duplicate"):
        run_tasks(tasks_for(2) * 2, square, None, key=task_key)
    with pytest.raises(ValueError, match="strings"):
        run_tasks(tasks_for(2), square, None, key=lambda t: t["i"])
    (tmp_path / "d").mkdir()
    with pytest.raises(ValueError, match="not a regular file"):
        run_tasks(tasks_for(2), square, tmp_path / "d", key=task_key)


# --- issue 13: two runs on one file ------------------------------------------------------------------------


def test_second_run_refuses_and_the_first_loses_nothing(tmp_path):
    """The race of issue 13: a second run (plain or --fresh) on a file in use refuses, naming the holder's
    pid; it neither computes nor truncates anything, and the first run's records are all there."""
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    out = tmp_path / "r.jsonl"
    first = _sweep_in_subprocess(out, count_dir, n=8, sleep_s=0.3)
    try:
        _wait_for(lambda: _lines(out) >= 2, what="the first run's records")
        before = out.read_bytes()
        for fresh in (False, True):
            with pytest.raises(SweepLockedError, match=rf"in use by another sweep \(pid {first.pid}\)"):
                run_tasks(tasks_for(8, count_dir), square, out, key=task_key, executor=SerialExecutor(),
                          progress=False, fresh=fresh)
        assert out.read_bytes().startswith(before)
        assert first.wait(60) == 0
    finally:
        first.kill()
    assert len(calls(count_dir)) == 8  # only the first run computed
    assert sorted(r["i"] for r in read_results(out)) == list(range(8))


def test_wait_queues_behind_the_first_run(tmp_path, capfd):
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    out = tmp_path / "r.jsonl"
    first = _sweep_in_subprocess(out, count_dir, n=5, sleep_s=0.2)
    try:
        _wait_for(lambda: _lines(out) >= 1, what="the first run's records")
        records = run_tasks(tasks_for(5, count_dir), square, out, key=task_key, executor=SerialExecutor(),
                            progress=False, wait=True)
        assert first.wait(60) == 0
    finally:
        first.kill()
    assert f"waiting for the sweep (pid {first.pid})" in capfd.readouterr().err
    assert calls(count_dir) == [0, 1, 2, 3, 4]  # each once: the waiting run found all of them done
    assert [r["square"] for r in records] == [0, 1, 4, 9, 16]


def test_design_study_script_fresh_refuses_while_a_sweep_runs(tmp_path):
    """The issue's data loss: `design_study.py --fresh` on a directory in use by another run."""
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    stream = tmp_path / "design_study.jsonl"
    first = _sweep_in_subprocess(stream, count_dir, n=400, sleep_s=0.25)
    try:
        _wait_for(lambda: _lines(stream) >= 1, what="the first run's records")
        before = stream.read_bytes()
        proc = subprocess.run([sys.executable, str(ROOT / "diagrams" / "design_study.py"), "--quick",
                               "--fresh", "--no-progress", "--out", str(tmp_path)],
                              capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert f"pid {first.pid}" in proc.stderr and "--wait" in proc.stderr
        assert "Traceback" not in proc.stderr
        first.kill()
        first.wait()
    finally:
        first.kill()
    after = stream.read_bytes()
    assert after.startswith(before) and after.count(b"\n") > before.count(b"\n")  # kept, and went on
    assert not (tmp_path / "design_study.json").exists()


# --- issue 13: a killed parent takes its workers along ------------------------------------------------------


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state not in ("Z", "X")  # a zombie has exited (it waits for init to reap it)


def test_sigkill_of_the_main_process_leaves_no_workers(tmp_path):
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    proc = _sweep_in_subprocess(tmp_path / "r.jsonl", count_dir, n=4, sleep_s=120.0, max_workers=2,
                                stdout=subprocess.PIPE)
    workers: set[int] = set()
    try:
        _wait_for(lambda: len({p.name.split("@")[2] for p in count_dir.iterdir()}) == 2, 90, "two workers")
        workers = {int(p.name.split("@")[2]) for p in count_dir.iterdir()}
        assert os.getpid() not in workers and proc.pid not in workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)], "workers outlived their killed parent"
        # No process holds the caller's pipe any more: it reaches EOF.
        ready, _, _ = select.select([proc.stdout], [], [], 5.0)
        assert ready and os.read(proc.stdout.fileno(), 1024) == b""
    finally:
        proc.kill()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        proc.stdout.close()


# --- issue 13: damaged resumed lines --------------------------------------------------------------------


def test_damaged_design_records_are_reported_and_recomputed(tmp_path, monkeypatch):
    """Edited lines of the wrong type, with missing keys, NaN where not allowed or a key that does not match
    their content: each is warned about with its line number and its design evaluated again."""
    from test_study import COUNT_ENV, evaluations, fake_evaluate

    from brach_drake.study import PAPER_MASS_CASES, body_length_designs, run_sweep, study_summary

    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    monkeypatch.setenv(COUNT_ENV, str(count_dir))
    designs = body_length_designs([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6], PAPER_MASS_CASES[:1])
    out = tmp_path / "s.jsonl"
    first = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=SerialExecutor(), progress=False)
    records = [json.loads(line) for line in out.read_text().splitlines()]
    edits = {
        1: lambda r: r.update(final_cost="abc"),
        2: lambda r: r.update(final_cost=math.nan),
        3: lambda r: r.pop("status"),
        4: lambda r: r["design"].update(body_mass_kg="heavy"),
        5: lambda r: r.update(iterations=2.5),
        6: lambda r: r.update(spacing_m=0.55),  # the key no longer matches
    }
    for i, edit in edits.items():
        edit(records[i])
    out.write_text("".join(json.dumps(r) + "\n" for r in records))
    for p in count_dir.iterdir():
        p.unlink()

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=SerialExecutor(),
                          progress=False)
    damaged = [str(w.message) for w in caught if issubclass(w.category, DamagedRecordWarning)]
    assert [int(m.split("line ")[1].split(":")[0]) for m in damaged] == [i + 1 for i in edits]
    assert sorted(evaluations(count_dir)) == sorted(designs[i].name for i in edits)
    assert [r.final_cost for r in again] == [r.final_cost for r in first]
    assert study_summary(again, [])["body_length"]["case1"]["optimum_m"] == 0.2
    assert len(read_results(out)) == 7 and (tmp_path / "s.jsonl.rejected").read_text().count("\n") == 6


# --- issue 13: the summary and the script's paths --------------------------------------------------------


def test_summary_written_atomically_with_mode_0644(tmp_path):
    path = tmp_path / "summary.json"
    old_umask = os.umask(0o077)
    try:
        write_json_atomic(path, {"a": 1})
    finally:
        os.umask(old_umask)
    assert json.loads(path.read_text()) == {"a": 1}
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": 2, "b": object()})  # fails mid-way through the dump
    assert json.loads(path.read_text()) == {"a": 1} and os.listdir(tmp_path) == ["summary.json"]


def test_design_study_script_results_dir_fails_before_the_sweep(tmp_path):
    """`--results DIR` used to fail only after the whole sweep; now: exit 2 at once, nothing planned."""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "diagrams" / "design_study.py"), "--quick",
                           "--no-progress", "--out", str(out), "--results", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "argument --results" in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "design_study.jsonl").exists()  # nothing was planned


@pytest.mark.parametrize("case", ["results_under_a_file", "out_is_file", "default_results_is_dir"])
def test_design_study_script_checks_paths_before_any_work(tmp_path, case, capsys):
    out = tmp_path / "out"
    args = ["--out", str(out)]
    if case == "results_under_a_file":
        (tmp_path / "f").write_text("x")
        args += ["--results", str(tmp_path / "f" / "s.json")]
    elif case == "out_is_file":
        out.write_text("keep me")
    else:
        (out / "design_study.json").mkdir(parents=True)
    from brach_drake.scripts import design_study_args  # the script's first step (diagrams/design_study.py)

    with pytest.raises(SystemExit) as stop:
        design_study_args(args)
    flag = "--results" if case == "results_under_a_file" else "--out"
    assert stop.value.code == 2 and f"argument {flag}" in capsys.readouterr().err
    assert not (out / "design_study.jsonl").exists()
    if case == "out_is_file":
        assert out.read_text() == "keep me"


def test_lock_file_names_the_holder(tmp_path):
    out = tmp_path / "r.jsonl"
    done = threading.Event()
    seen = {}

    def worker_that_peeks(task: dict) -> dict:
        seen["lock"] = lock_path(out).read_text().strip()
        done.set()
        return {"ok": True}

    run_tasks([{"i": 0}], worker_that_peeks, out, key=task_key, executor=SerialExecutor(), progress=False)
    assert done.is_set() and seen["lock"] == str(os.getpid())
