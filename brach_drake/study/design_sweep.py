"""The sweep of a study's designs at one scale: :func:`run_sweep`, one :func:`brach_drake.sweep.run_tasks`
task per design.

Any :class:`concurrent.futures.Executor` (default: a local process pool over all cores; a Dask cluster
through ``distributed.Client.get_executor()``), results streamed to a locked JSON-lines file, one flushed line
per finished design; rerunning with the same file resumes and skips the designs already there (damaged lines
are reported and their designs evaluated again).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass

from ..sweep import run_tasks
from .designs import DEFAULT_SPACING_M, Design
from .evaluation import DesignResult, evaluate_design


def _design_task(design: Design, spacing_m: float, height_m: float, options: dict) -> dict:
    return {"design": asdict(design), "spacing_m": float(spacing_m), "height_m": float(height_m),
            "options": options}


def _task_key(task: dict) -> str:
    return json.dumps(task, sort_keys=True)  # = sweep_key of the task's design, bars and options


@dataclass(frozen=True)
class DesignWorker:
    """run_tasks worker: ``evaluate`` one design task, return its record (picklable if ``evaluate`` is)."""

    evaluate: Callable[[Design, float, float, dict], DesignResult] = evaluate_design

    def __call__(self, task: dict) -> dict:
        result = self.evaluate(Design(**task["design"]), task["spacing_m"], task["height_m"], task["options"])
        if not isinstance(result, DesignResult):
            raise TypeError(f"evaluate returned {type(result).__name__}, not a DesignResult")
        return result.to_record()


def run_sweep(
    designs: Sequence[Design],
    spacing_m: float = DEFAULT_SPACING_M,
    height_m: float = 0.0,
    *,
    output: str | os.PathLike | None = None,
    executor: Executor | None = None,
    max_workers: int | None = None,
    evaluate: Callable[[Design, float, float, dict], DesignResult] = evaluate_design,
    plan_options: dict | None = None,
    progress: bool = True,
    fresh: bool = False,
    wait: bool = False,
) -> list[DesignResult]:
    """Evaluate every design (``evaluate(design, spacing_m, height_m, plan_options)``) and return the
    results in the order of ``designs``: :func:`brach_drake.sweep.run_tasks` with one task per design.

    - ``executor``: any concurrent.futures.Executor (not shut down here); None makes a local process pool
      with ``max_workers`` processes (default: all cores; ``max_workers=1`` runs serially in this process).
    - ``output``: JSON-lines file, locked for the run; each result is appended as one flushed line as soon as
      it finishes. Designs whose result is already in the file (same design, bars and options) are not
      evaluated again; a damaged line is reported and its design evaluated again.
    - ``evaluate``: a picklable top-level callable (default: the paper's planner, :func:`~.evaluate_design`);
      an exception it raises is recorded as status "error".
    - ``fresh``, ``wait``: see run_tasks (discard earlier results; wait for another run holding ``output``).
    """
    designs = list(designs)
    if not designs:
        raise ValueError("run_sweep: designs is empty; give at least one Design")
    for d in designs:
        if not isinstance(d, Design):
            raise ValueError(f"run_sweep: {d!r} is not a Design")
    if not (isinstance(spacing_m, (int, float)) and math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"run_sweep: spacing_m = {spacing_m!r}: must be a finite distance > 0 (m)")
    if not (isinstance(height_m, (int, float)) and math.isfinite(height_m)):
        raise ValueError(f"run_sweep: height_m = {height_m!r}: must be a finite number (m)")
    options = dict(plan_options or {})
    json.dumps(options)  # options travel in the results file: they must be JSON values
    tasks = [_design_task(d, spacing_m, height_m, options) for d in designs]
    keys = [_task_key(t) for t in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({d.name for d, k in zip(designs, keys, strict=True) if keys.count(k) > 1})
        raise ValueError(f"run_sweep: duplicate designs {dup}; every design of a sweep must be distinct")
    records = run_tasks(tasks, DesignWorker(evaluate), output, executor=executor, key=_task_key,
                        desc="designs", fresh=fresh, wait=wait, max_workers=max_workers,
                        validate=DesignResult.from_record, progress=progress)
    results = []
    for d, t, record in zip(designs, tasks, records, strict=True):
        if "error" in record:
            results.append(DesignResult(design=d, spacing_m=t["spacing_m"], height_m=t["height_m"],
                                        options=options, status="error", message=record["error"]))
        else:
            results.append(DesignResult.from_record(record))
    return results


__all__ = ["DesignWorker", "run_sweep"]
