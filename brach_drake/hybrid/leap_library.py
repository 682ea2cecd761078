"""A small library of solved leaps, stored as package data: primal-dual warm starts of the leap's planner.

A leap's AL-iLQR from the pumping guess (:mod:`.pumping`) takes 200 - 2000 iterations (seconds to a minute),
and converges only from some guesses. Re-solved from a stored solution of the same problem, its decisions and
its multipliers and penalty (:class:`brach_drake.multiphase.Multipliers`), it converges in a few iterations:
the solver checks and polishes the stored plan on the problem as it is now, so a changed robot or option is
not served a stale plan. An entry is used only for the very problem it solved: the same robot, the same
problem-defining options (:func:`problem_key`) and the same spacing. ``benchmarks/ricochetal_reach.py
--library`` writes the file from the leaps its sweep caught in the ladder plant.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..multiphase import Multipliers
from ..params import RobotParams

LIBRARY_PATH = Path(__file__).resolve().parent / "leaps.npz"
"""The package's library of leaps (written by ``benchmarks/ricochetal_reach.py --library``)."""
_PROBLEM_FIELDS = ("previous_spacing_m", "torque_limit_nm", "max_catch_speed_mps", "catch_speed_weight",
                   "swing_time_bounds_s", "flight_time_bounds_s", "swing_steps", "flight_steps",
                   "speed_limit", "bar_clearance_m")
_SPACING_MATCH_M = 1e-9


def problem_key(params: RobotParams, options) -> str:
    """SHA-256 of the robot and the options that define a leap's problem (not those of its first guess)."""
    torque = options.torque_limit_nm
    torque = params.motor.continuous_torque_nm if torque is None else torque
    fields = [(f, torque if f == "torque_limit_nm" else getattr(options, f)) for f in _PROBLEM_FIELDS]
    return hashlib.sha256(repr((params, fields)).encode()).hexdigest()


@dataclass(frozen=True)
class LibraryLeap:
    """One stored leap: its spacing (m), the planner's decisions and its multipliers at the solution."""

    spacing_m: float
    decisions: np.ndarray
    multipliers: Multipliers


def save_library(path: Path, key: str, leaps: list[LibraryLeap]) -> None:
    """Write ``leaps`` of the problem ``key`` (:func:`problem_key`) to ``path`` (.npz)."""
    arrays = {"key": np.array(key), "spacings_m": np.array([leap.spacing_m for leap in leaps], float)}
    for i, leap in enumerate(leaps):
        m = leap.multipliers
        arrays[f"{i}/decisions"] = np.asarray(leap.decisions, float)
        arrays[f"{i}/penalty"] = np.array(m.penalty)
        for name in ("equality", "inequality", "duration", "path"):
            for j, a in enumerate(getattr(m, name)):
                arrays[f"{i}/{name}/{j}"] = np.asarray(a, float)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def load_library(path: Path, key: str) -> list[LibraryLeap]:
    """The leaps stored at ``path`` for the problem ``key``; none if the file is absent or for another
    problem."""
    if not Path(path).is_file():
        return []
    with np.load(path) as data:
        if str(data["key"]) != key:
            return []
        out = []
        for i, spacing in enumerate(data["spacings_m"]):
            parts = {name: [] for name in ("equality", "inequality", "duration", "path")}
            for name, lst in parts.items():
                j = 0
                while f"{i}/{name}/{j}" in data:
                    lst.append(data[f"{i}/{name}/{j}"])
                    j += 1
            out.append(LibraryLeap(float(spacing), data[f"{i}/decisions"],
                                   Multipliers(**parts, penalty=float(data[f"{i}/penalty"]))))
    return out


def stored_leap(params: RobotParams, spacing_m: float, options, path: Path = LIBRARY_PATH
                ) -> LibraryLeap | None:
    """The library's leap of this very problem (robot, options, spacing), or None."""
    for leap in load_library(path, problem_key(params, options)):
        if abs(leap.spacing_m - spacing_m) <= _SPACING_MATCH_M:
            return leap
    return None


__all__ = ["LIBRARY_PATH", "LibraryLeap", "problem_key", "save_library", "load_library", "stored_leap"]
