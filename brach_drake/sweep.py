"""Resumable sweeps: independent tasks on any Executor, one JSON line per finished task, under a lock.

:func:`run_tasks` is robot-agnostic: a task is a dict, a worker turns it into a record (a dict), and
``key(task)`` names it in the results file. The file is JSON lines, one flushed and fsynced line per
finished task, so a killed run loses at most the tasks in flight and a rerun resumes: a task whose key has a
valid record in the file is not computed again.

Safety of the results file (``<out>``):

* **One writer.** Every run takes an advisory lock (``fcntl.flock``) on ``<out>.lock`` for its whole
  length, including any repair or ``fresh`` restart. A second run on the same file refuses
  (:class:`SweepLockedError`, naming the holder's pid) or, with ``wait=True``, waits for it. The lock file is
  never deleted (deleting it would let two runs lock two different files).
* **Damaged lines** (cut off by a kill, not JSON, not an object with a string ``key``, or rejected by the
  caller's ``validate``) are reported as a :class:`DamagedRecordWarning` with their line number, moved to
  ``<out>.rejected`` (nothing saved is thrown away) and their tasks computed again.
* **Worker failures** become records with an ``error`` field (the exception and where it was raised); they
  do not end the sweep, and they are retried by the next run.
* **On a cluster.** ``scheduler=ADDRESS`` (``--scheduler`` of every campaign, :func:`add_sweep_arguments`)
  runs the tasks on a Dask distributed cluster (:func:`dask_executor`); the records are still written here,
  by this process, one line per finished task: a worker that dies loses only its tasks in flight (Dask
  gives them to another worker, or they become error records that the next run computes again).
* **Workers die with their parent.** :func:`process_pool` workers get ``PR_SET_PDEATHSIG = SIGKILL`` on
  Linux and a parent-pid watchdog everywhere, so a SIGKILLed sweep leaves no orphans holding memory or the
  caller's pipes.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import json
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from pathlib import Path

from . import cli

PR_SET_PDEATHSIG = 1
"""prctl option (linux/prctl.h): the signal a process receives when its parent thread exits."""

WATCHDOG_PERIOD_S = 0.5
"""How often a pool worker checks that its parent is still alive (the fallback to PR_SET_PDEATHSIG)."""


class SweepLockedError(ValueError):
    """Another run holds the results file's lock. A ValueError, so scripts report it as a user error."""


class DamagedRecordWarning(UserWarning):
    """A line of a results file was unusable: it is set aside and its task computed again."""


class SerialExecutor(Executor):
    """An Executor that runs each task at submit time, in this process (for debugging and comparisons)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        """Call ``fn(*args, **kwargs)`` now; a Future holding its result or its exception."""
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future, as other executors do
            future.set_exception(exc)
        return future


# ----------------------------------------------------------------------------------------------------------
# The lock
# ----------------------------------------------------------------------------------------------------------


def lock_path(out: str | os.PathLike) -> Path:
    """The lock file of results file ``out``: ``<out>.lock``."""
    out = Path(out)
    return out.with_name(out.name + ".lock")


class ResultsLock:
    """Exclusive advisory lock on ``<out>.lock`` (``fcntl.flock``), holding this process's pid.

    ``wait=False``: raise :class:`SweepLockedError` naming the holder's pid if another run holds it;
    ``wait=True``: say so on stderr and block until it is released. Not re-entrant: one lock per run.
    """

    def __init__(self, out: str | os.PathLike, wait: bool = False):
        self.out = Path(out)
        self.path = lock_path(out)
        self.wait = bool(wait)
        self._fd: int | None = None

    def __enter__(self) -> ResultsLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _lock_holder(fd)
                if not self.wait:
                    raise SweepLockedError(
                        f"{self.out} is in use by another sweep ({holder}); let it finish, or rerun with "
                        f"--wait (wait=True) to queue behind it"
                    ) from None
                print(f"waiting for the sweep ({holder}) that holds {self.out} ...", file=sys.stderr,
                      flush=True)
                fcntl.flock(fd, fcntl.LOCK_EX)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _lock_holder(fd: int) -> str:
    text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    return f"pid {text}" if text.isdigit() else "pid unknown"


# ----------------------------------------------------------------------------------------------------------
# Workers that die with their parent
# ----------------------------------------------------------------------------------------------------------


def die_with_parent(parent_pid: int) -> None:
    """Pool-worker initializer: be SIGKILLed when the parent dies (Linux ``prctl``), with a watchdog
    thread that exits when the parent pid changes (every platform; covers a parent that died first)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watchdog").start()


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(WATCHDOG_PERIOD_S)
        if os.getppid() != parent_pid:
            os._exit(1)


def process_pool(max_workers: int | None = None) -> ProcessPoolExecutor:
    """A ProcessPoolExecutor of spawned workers (default: all cores) that die with this process.

    PR_SET_PDEATHSIG fires when the thread that started a worker exits; workers are started by the
    thread that submits, so submit from a thread that outlives the pool (as :func:`run_tasks` does).
    """
    return ProcessPoolExecutor(max_workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=die_with_parent, initargs=(os.getpid(),))


# ----------------------------------------------------------------------------------------------------------
# The results file
# ----------------------------------------------------------------------------------------------------------


def write_json_atomic(path: str | os.PathLike, obj, *, indent: int | None = 1, mode: int = 0o644) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (a temporary file in the same directory, fsynced, then
    ``os.replace``) with permissions ``mode``: readers see the old file or the new one, never a part.
    A failure (e.g. a value JSON cannot hold) leaves the old file as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=indent)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _scan(path: Path, wanted: set[str] | None, validate: Callable[[dict], object] | None
          ) -> tuple[list[dict], list[bytes], list[tuple[int, bytes, str]]]:
    """(records, good lines, rejected (line number, line, problem)) of a results file."""
    if not path.exists():
        return [], [], []
    if not path.is_file():
        raise ValueError(f"results file {path} is not a regular file")
    lines = path.read_bytes().split(b"\n")
    complete, tail = lines[:-1], lines[-1]  # after the last newline: a cut-off line, or b""
    records, good, rejected = [], [], []
    for number, line in enumerate(complete, start=1):
        if not line.strip():
            continue
        record, problem = _parse(line, wanted, validate)
        if problem:
            rejected.append((number, line, problem))
        else:
            records.append(record)
            good.append(line)
    if tail.strip():
        rejected.append((len(complete) + 1, tail, "cut off (an interrupted write)"))
    return records, good, rejected


def _parse(line: bytes, wanted, validate) -> tuple[dict | None, str]:
    try:
        record = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return None, f"not JSON ({exc})"
    if not isinstance(record, dict):
        return None, f"a JSON {type(record).__name__}, not an object"
    if not isinstance(record.get("key"), str):
        return None, "no string 'key'"
    if validate is not None and "error" not in record and (wanted is None or record["key"] in wanted):
        try:
            validate(record)
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            return None, f"invalid record ({type(exc).__name__}: {exc})"
    return record, ""


def _report_and_repair(path: Path, good: list[bytes], rejected: list[tuple[int, bytes, str]], repair: bool
                       ) -> None:
    for number, _, problem in rejected:
        what = "set aside in " + path.name + ".rejected" if repair else "skipped"
        warnings.warn(f"{path}, line {number}: {problem}; the line is {what} and its task computed again",
                      DamagedRecordWarning, stacklevel=3)
    if not (rejected and repair):
        return
    with open(path.with_name(path.name + ".rejected"), "ab") as f:
        f.write(b"".join(line + b"\n" for _, line, _ in rejected))
    tmp = path.with_name(path.name + ".repair")
    tmp.write_bytes(b"".join(line + b"\n" for line in good))
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def read_results(
    path: str | os.PathLike,
    repair: bool = True,
    *,
    validate: Callable[[dict], object] | None = None,
    wanted: set[str] | None = None,
) -> list[dict]:
    """Records of a JSON-lines results file (a missing file has none).

    Unusable lines (see the module docstring; ``validate(record)`` raising TypeError, ValueError or KeyError
    for a record whose key is in ``wanted``, or any record if ``wanted`` is None) are reported as a
    :class:`DamagedRecordWarning` with their line number and skipped. With ``repair`` they are moved to
    ``<path>.rejected``, but only if no sweep holds the file (never under a running sweep's feet).
    """
    path = Path(path)
    if not path.exists():
        return []
    if not repair:
        records, _, rejected = _scan(path, wanted, validate)
        _report_and_repair(path, [], rejected, False)
        return records
    try:
        with ResultsLock(path):
            records, good, rejected = _scan(path, wanted, validate)
            _report_and_repair(path, good, rejected, True)
    except SweepLockedError:
        return read_results(path, repair=False, validate=validate, wanted=wanted)
    return records


# ----------------------------------------------------------------------------------------------------------
# Running tasks
# ----------------------------------------------------------------------------------------------------------


def describe_exception(exc: BaseException) -> str:
    """``Type: message (at file:line)`` of the innermost frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


def call_worker(worker: Callable[[dict], dict], task: dict) -> dict:
    """``worker(task)``, or ``{"error": ...}`` if it raised or returned something other than a dict."""
    try:
        record = worker(task)
    except Exception as exc:  # noqa: BLE001 - recorded, so that one bad task does not end the sweep
        return {"error": describe_exception(exc)}
    if not isinstance(record, dict):
        return {"error": f"worker returned {type(record).__name__}, not a dict"}
    return record


def _completed(executor: Executor, worker, todo: list[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
    """(key, record) as the tasks finish. A SerialExecutor gets one task at a time, so that each record is
    written before the next task starts. Failures of the executor itself become error records."""
    if isinstance(executor, SerialExecutor):
        for k, task in todo:
            yield k, call_worker(worker, task)
        return
    futures = {executor.submit(call_worker, worker, task): k for k, task in todo}
    try:
        for future in as_completed(futures):
            try:
                record = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. a worker process that died, an unpicklable task
                record = {"error": describe_exception(exc)}
            yield futures[future], record
    finally:
        for future in futures:
            future.cancel()  # no-op for finished ones; leaves a shared executor free of our leftovers


def _line(record: dict, k: str, task: dict) -> str:
    try:
        return json.dumps({**record, "key": k}, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as exc:
        return json.dumps({"key": k, "task": repr(task), "error": f"record is not JSON: {exc}"},
                          sort_keys=True)


def task_key(task: dict) -> str:
    """A task's key for :func:`run_tasks`: all its fields as sorted JSON, so a resumed run reuses only the
    records of exactly the same settings."""
    return json.dumps(task, sort_keys=True)


def run_tasks(
    tasks: Sequence[dict],
    worker: Callable[[dict], dict],
    out: str | os.PathLike | None,
    *,
    executor: Executor | None = None,
    scheduler: str | None = None,
    key: Callable[[dict], str],
    desc: str = "",
    fresh: bool = False,
    wait: bool = False,
    max_workers: int | None = None,
    validate: Callable[[dict], object] | None = None,
    progress: bool = True,
) -> list[dict]:
    """Run ``worker(task)`` for every task not already done in ``out``; return the records in task order.

    - ``tasks``: dicts, each named by ``key(task)`` (a string, unique in the sweep); the record written is
      ``worker(task)`` plus ``"key"``. A worker that raises gives ``{"key", "error"}`` (retried next run).
    - ``worker``: a picklable top-level callable for process pools and clusters.
    - ``out``: JSON-lines results file, locked for the whole run (see the module docstring), or None for no
      file.
    - ``executor``: any concurrent.futures.Executor (not shut down here), e.g. a Dask
      ``Client.get_executor()``; None makes a :func:`process_pool` of ``max_workers`` (default: all cores; 1:
      serially, in-process).
    - ``scheduler``: a Dask scheduler's address (e.g. ``tcp://10.0.0.5:8786``): run on that cluster
      (:func:`dask_executor`) instead; not with ``executor``.
    - ``fresh``: discard the earlier results in ``out`` (under the lock) instead of resuming.
    - ``wait``: if another run holds ``out``, wait for it instead of raising :class:`SweepLockedError`.
    - ``validate``: called on each resumed record of a wanted key; raising TypeError/ValueError/KeyError
      marks the line damaged (warned with its line number, set aside, computed again).
    - ``progress``: a tqdm bar (labelled ``desc``) counting tasks, the finished ones included.
    """
    tasks = list(tasks)
    keys = [key(t) for t in tasks]
    for t, k in zip(tasks, keys, strict=True):
        if not isinstance(k, str):
            raise ValueError(f"run_tasks: key({t!r}) = {k!r}: keys must be strings")
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})[:3]
        raise ValueError(f"run_tasks: duplicate task keys {dup}; every task of a sweep must be distinct")
    if max_workers is not None and (isinstance(max_workers, bool) or not isinstance(max_workers, int)
                                    or max_workers < 1):
        raise ValueError(f"run_tasks: max_workers = {max_workers!r}: must be an integer >= 1 or None")
    if scheduler is not None and executor is not None:
        raise ValueError("run_tasks: give an executor or a scheduler address, not both")
    out = None if out is None else Path(out)
    if out is not None and out.exists() and not out.is_file():
        raise ValueError(f"run_tasks: results file {out} exists and is not a regular file")

    with contextlib.ExitStack() as stack:
        if out is not None:
            stack.enter_context(ResultsLock(out, wait))  # before connecting: a locked file needs no cluster
        done: dict[str, dict] = {}
        if out is not None:
            if fresh and out.exists():
                out.unlink()
            records, good, rejected = _scan(out, set(keys), validate)
            _report_and_repair(out, good, rejected, True)
            wanted = set(keys)
            for record in records:
                if record["key"] in wanted and "error" not in record:
                    done[record["key"]] = record
        todo = [(k, t) for k, t in zip(keys, tasks, strict=True) if k not in done]
        if scheduler is not None and todo:
            executor = stack.enter_context(dask_executor(scheduler))
        _run(todo, worker, out, executor, max_workers, done, desc, progress, len(tasks))
    return [done[k] for k in keys]


def _run(todo, worker, out, executor, max_workers, done, desc, progress, total) -> None:
    from tqdm import tqdm

    bar = tqdm(total=total, initial=total - len(todo), desc=desc or None, unit="task", disable=not progress)
    own_executor = None
    if executor is None and todo:
        workers = min(max_workers or os.cpu_count() or 1, len(todo))
        own_executor = executor = SerialExecutor() if workers == 1 else process_pool(workers)
    sink = None
    tasks = dict(todo)
    try:
        if out is not None:
            sink = open(out, "a", encoding="utf-8")  # noqa: SIM115 - closed in finally
        for k, record in _completed(executor, worker, todo) if todo else ():
            line = _line(record, k, tasks[k])
            record = json.loads(line)
            done[k] = record
            if sink is not None:
                sink.write(line + "\n")
                sink.flush()
                os.fsync(sink.fileno())
            bar.update(1)
    finally:
        bar.close()
        if sink is not None:
            sink.close()
        if own_executor is not None:
            own_executor.shutdown(wait=True, cancel_futures=True)


# ----------------------------------------------------------------------------------------------------------
# Dask, and the campaigns' command line
# ----------------------------------------------------------------------------------------------------------

CONNECT_TIMEOUT_S = 10.0
"""How long :func:`dask_executor` tries to reach a scheduler before it gives up."""

PROFILER_OFF = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False"
"""The environment that starts a Dask worker without its statistical profiler (see :func:`dask_executor`)."""


class DaskProfilerWarning(UserWarning):
    """A Dask worker samples its threads' stacks every 10 ms under the GIL: a campaign's swings there ran
    up to twice as long on a loaded machine (``docs/benchmarks.md``)."""


def _profiler_enabled() -> bool:
    import dask

    return bool(dask.config.get("distributed.worker.profile.enabled"))


@contextlib.contextmanager
def dask_executor(address: str) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor on the Dask cluster whose scheduler is at ``address``
    (``tcp://host:port``); the connection closes on exit. The workers must import this package (install it
    on every machine, the same version). Errors are ValueErrors naming the address. Workers that run
    Dask's statistical profiler (its default) are named in a :class:`DaskProfilerWarning`: it slowed the
    campaigns' swings (Python systems called at 1 kHz, each needing the GIL) up to twice."""
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs Dask distributed: pip install 'brach-drake[dask]'") from None
    try:
        client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ValueError(f"--scheduler {address}: cannot connect ({type(exc).__name__}: {exc})") from None
    with client:
        profiling = sorted(w for w, on in client.run(_profiler_enabled).items() if on)
        if profiling:
            warnings.warn(
                f"--scheduler {address}: {len(profiling)} Dask worker(s) run the statistical profiler (e.g. "
                f"{profiling[0]}), which samples every 10 ms under the GIL: swings there ran up to twice as "
                f"long. Start the workers with {PROFILER_OFF} dask worker ...",
                DaskProfilerWarning, stacklevel=3)
        yield client.get_executor()


def add_sweep_arguments(ap: argparse.ArgumentParser, *, workers: int | None = None) -> None:
    """The flags of a resumable sweep: ``--workers N`` (local processes, default ``workers``; None: all
    cores) or ``--scheduler ADDRESS`` (a Dask cluster), ``--fresh`` and ``--wait``. Pass the parsed
    namespace to :func:`sweep_options`."""
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--workers", type=cli.integer(1, 1024), default=workers,
                       help=f"local worker processes (default {workers or 'all cores'})")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="Dask scheduler address (e.g. tcp://10.0.0.5:8786): run on that cluster")
    ap.add_argument("--fresh", action="store_true", help="discard earlier results instead of resuming")
    ap.add_argument("--wait", action="store_true",
                    help="if another run is using the results file, wait for it instead of refusing")


def sweep_options(args: argparse.Namespace, out: str | os.PathLike | None = None) -> dict:
    """:func:`run_tasks`' keywords from the flags of :func:`add_sweep_arguments` (the results file ``out``,
    default ``args.out``)."""
    return {"out": args.out if out is None else out, "max_workers": args.workers,
            "scheduler": args.scheduler, "fresh": args.fresh, "wait": args.wait}


__all__ = [
    "CONNECT_TIMEOUT_S", "PROFILER_OFF", "DamagedRecordWarning", "DaskProfilerWarning", "ResultsLock",
    "SerialExecutor", "SweepLockedError",
    "add_sweep_arguments", "call_worker", "dask_executor", "describe_exception", "die_with_parent",
    "lock_path", "process_pool", "read_results", "run_tasks", "sweep_options", "task_key",
    "write_json_atomic",
]
