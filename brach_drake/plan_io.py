"""Saving and loading a :class:`~brach_drake.planning.SwingPlan`: ``<name>.npz`` (arrays) + ``<name>.json``.

The contract of :func:`load_plan`: a plan comes back whole and checked, or a ``ValueError`` names the file
and the problem. Checked are the format, the metadata's types, every array's shape and finiteness, the time
grid, and that the two files belong together (the JSON holds a SHA-256 of the arrays). With ``params``, a
plan made for another robot is refused unless ``allow_robot_mismatch``. Whether the plan makes physical sense
is :mod:`brach_drake.plan_checks`' job, which :meth:`~brach_drake.planning.SwingPlan.load` runs next.

Each file is replaced atomically (temporary file + ``os.replace``) with the mode a plain ``open`` would give
(0666 less the umask), so a crash mid-save leaves the previous plan intact.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .params import RobotParams

if TYPE_CHECKING:
    from .planning import SwingPlan

logger = logging.getLogger(__name__)

FORMAT = "brach_drake.SwingPlan/2"
LEGACY_FORMAT = "brach_drake.SwingPlan/1"  # no array hash: loads, with a warning that the pair is unchecked
ARRAYS = ("q0", "qT", "t", "x", "u", "K", "cost_history", "hand_path")
_NX, _NU, _NQ = 6, 2, 3


def plan_files(path: str | os.PathLike) -> tuple[Path, Path]:
    """``<path>.npz`` and ``<path>.json`` (a given .npz/.json suffix is dropped; other dots are kept)."""
    base = Path(path)
    if base.suffix in (".npz", ".json"):
        base = base.with_suffix("")
    return base.parent / f"{base.name}.npz", base.parent / f"{base.name}.json"


def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the plan's arrays (name, shape and float64 little-endian bytes, in ``ARRAYS`` order)."""
    h = hashlib.sha256()
    for name in ARRAYS:
        a = np.ascontiguousarray(arrays[name], dtype="<f8")
        h.update(f"{name}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: Path, write: Callable, binary: bool) -> None:
    """Write ``path`` through ``write(file)`` into a temporary file beside it, then rename it into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_plan(plan: SwingPlan, path: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``<path>.npz`` and ``<path>.json``; returns both paths."""
    npz, js = plan_files(path)
    npz.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(getattr(plan, k), dtype=float) for k in ARRAYS}
    meta = {
        "format": FORMAT,
        "params": plan.params.to_dict(),
        "spacing_m": plan.spacing_m,
        "height_m": plan.height_m,
        "previous_bar": list(plan.previous_bar),
        "iterations": plan.iterations,
        "converged": plan.converged,
        "reason": plan.reason,
        "solve_time_s": plan.solve_time_s,
        "options": asdict(plan.options),
        "arrays_sha256": arrays_sha256(arrays),
    }
    atomic_write(npz, lambda f: np.savez(f, **arrays), binary=True)
    atomic_write(js, lambda f: f.write(json.dumps(meta, indent=2)), binary=False)
    return npz, js


class _Bad(Exception):
    """A problem found while checking a plan (turned into ValueError with the file name)."""


def _number(meta: dict, key: str, kind=float) -> float:
    v = meta.get(key)
    if kind is int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise _Bad(f"'{key}' must be an integer, got {v!r}")
        return v
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise _Bad(f"'{key}' must be a finite number, got {v!r}")
    return float(v)


def _dataclass_from(cls, value, what: str):
    if not isinstance(value, dict):
        raise _Bad(f"'{what}' must be an object, got {type(value).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(value) - names)
    missing = sorted(f.name for f in fields(cls) if f.name not in value)
    if unknown or missing:
        raise _Bad(f"'{what}' has unknown keys {unknown} / misses keys {missing}")
    try:
        return cls(**value)
    except (TypeError, ValueError) as exc:
        raise _Bad(f"'{what}' is invalid: {exc}") from None


def _check_arrays(a: dict[str, np.ndarray]) -> None:
    N = a["u"].shape[0] if a["u"].ndim == 2 else -1
    expected = {
        "q0": (_NQ,), "qT": (_NQ,), "t": (N + 1,), "x": (N + 1, _NX), "u": (N, _NU), "K": (N, _NU, _NX),
        "hand_path": (N + 1, 2),
    }
    if N < 1:
        raise _Bad(f"array 'u' must have shape (N, {_NU}) with N >= 1, got {a['u'].shape}")
    for name, shape in expected.items():
        if a[name].shape != shape:
            raise _Bad(f"array '{name}' has shape {a[name].shape}, expected {shape} for N = {N} knots")
    if a["cost_history"].ndim != 1 or a["cost_history"].size < 1:
        raise _Bad(f"array 'cost_history' must be a non-empty vector, got shape {a['cost_history'].shape}")
    for name in ARRAYS:
        bad = ~np.isfinite(a[name])
        if bad.any():
            raise _Bad(f"array '{name}' has {int(bad.sum())} non-finite value(s)")
    t = a["t"]
    if t[0] != 0.0 or not np.all(np.diff(t) > 0):
        raise _Bad("array 't' must start at 0 s and increase strictly")


def _read(npz: Path, js: Path) -> tuple[dict, dict[str, np.ndarray]]:
    try:
        meta = json.loads(js.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _Bad(f"{js.name} is not readable JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise _Bad(f"{js.name} holds a {type(meta).__name__}, not a plan's metadata object")
    if meta.get("format") not in (FORMAT, LEGACY_FORMAT):
        raise _Bad(f"format {meta.get('format')!r}; expected {FORMAT!r}")
    try:
        with np.load(npz, allow_pickle=False) as data:
            missing = [k for k in ARRAYS if k not in data.files]
            if missing:
                raise _Bad(f"{npz.name} misses the array(s) {missing}")
            arrays = {k: np.array(data[k]) for k in ARRAYS}
    except _Bad:
        raise
    except Exception as exc:  # np.load raises BadZipFile, EOFError, OSError, ValueError, ... on damage
        raise _Bad(f"{npz.name} is not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    for k, v in arrays.items():
        if v.dtype.kind not in "fiu":
            raise _Bad(f"array '{k}' has dtype {v.dtype}, expected floating point")
        arrays[k] = v.astype(float)
    return meta, arrays


def robot_mismatch(a: RobotParams, b: RobotParams) -> list[str]:
    """The physical fields in which two robots differ, as ``name: a vs b`` strings (empty if all agree to a
    relative 1e-12; the ``name`` label is not physics and is not compared)."""
    return _field_mismatch(a, b, "")


def _field_mismatch(a, b, prefix: str) -> list[str]:
    out = []
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, str):
            continue
        if is_dataclass(x):  # RobotParams.motor
            out += _field_mismatch(x, y, f"{prefix}{f.name}.")
        elif not math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-15):
            out.append(f"{prefix}{f.name}: {x!r} vs {y!r}")
    return out


def load_plan(
    cls: type[SwingPlan],
    options_type: type,
    path: str | os.PathLike,
    params: RobotParams | None = None,
    allow_robot_mismatch: bool = False,
) -> SwingPlan:
    """Read and check a plan written by :func:`save_plan`; ValueError naming the file and the problem.

    ``cls`` and ``options_type`` are ``SwingPlan`` and ``PlanOptions`` (passed in: planning imports this
    module)."""
    npz, js = plan_files(path)
    base = npz.with_suffix("")
    for p in (npz, js):
        if not p.is_file():
            raise ValueError(
                f"SwingPlan.load: {p} does not exist (a plan is saved as <name>.npz + <name>.json)"
            )
    try:
        meta, arrays = _read(npz, js)
        _check_arrays(arrays)
        if meta["format"] == FORMAT:
            if meta.get("arrays_sha256") != arrays_sha256(arrays):
                raise _Bad(f"{npz.name} and {js.name} do not belong together (array hash differs)")
        else:
            logger.warning("%s: legacy plan format without an array hash; the pair is not checked", base)
        plan_params = _dataclass_from(RobotParams, meta.get("params"), "params")
        options = _dataclass_from(options_type, meta.get("options"), "options")
        prev = meta.get("previous_bar")
        if not (isinstance(prev, list) and len(prev) == 2):
            raise _Bad(f"'previous_bar' must be a list of 2 numbers, got {prev!r}")
        prev = tuple(_number({"previous_bar": v}, "previous_bar") for v in prev)
        for key in ("converged",):
            if not isinstance(meta.get(key), bool):
                raise _Bad(f"'{key}' must be true or false, got {meta.get(key)!r}")
        if not isinstance(meta.get("reason"), str):
            raise _Bad(f"'reason' must be a string, got {meta.get('reason')!r}")
        plan = cls(
            params=plan_params,
            spacing_m=_number(meta, "spacing_m"),
            height_m=_number(meta, "height_m"),
            previous_bar=prev,
            iterations=_number(meta, "iterations", int),
            converged=meta["converged"],
            reason=meta["reason"],
            solve_time_s=_number(meta, "solve_time_s"),
            options=options,
            **arrays,
        )
    except _Bad as exc:
        raise ValueError(f"SwingPlan.load: {base} is not a valid saved plan: {exc}") from None
    if params is not None and not allow_robot_mismatch:
        diff = robot_mismatch(plan.params, params)
        if diff:
            raise ValueError(
                f"SwingPlan.load: {base} was planned for another robot ({'; '.join(diff)}); plan for this "
                "robot, or allow the mismatch explicitly"
            )
    return plan
