"""Robot parameter files: a ``RobotParams`` as JSON, with an identification's estimate when there is one.

Format (version 1)::

    {"format": "brach_drake.robot", "version": 1,
     "robot": {...RobotParams.to_dict()...},
     "encoder_offsets_rad": {"q1_rad": ..., "q2_rad": ..., "q3_rad": ...},  # optional, default 0
     "identification": {                       # optional
         "theta": {"m_arm_left": ..., ...},    # the physically consistent full estimate (THETA)
         "base_parameters": [{"name": ..., "value": ..., "std": ...}, ...],
         "encoder_offsets_std_rad": [...],     # null when the offsets were given, not estimated
         "residual_rms_nm": ..., "rows": ..., "condition_number": ...}}

:func:`load_robot` reads such a file (or a bare ``RobotParams`` dict) into a validated ``RobotParams``, and
:func:`load_encoder_offsets` its encoder offsets (measured = true + offset; zero when absent); every error
names the file, the field, the value and what is allowed.
"""

from __future__ import annotations

import json
import os
from dataclasses import MISSING, fields
from pathlib import Path

from ..params import MotorParams, RobotParams
from .offsets import NO_OFFSETS, EncoderOffsets
from .regressor import THETA

FORMAT = "brach_drake.robot"
VERSION = 1


def robot_document(params: RobotParams, fit=None, encoder_offsets: EncoderOffsets | None = None) -> dict:
    """The file's content for ``params`` (and a :class:`~brach_drake.identify.estimate.FitResult`, if any);
    the encoder offsets are the fit's, else ``encoder_offsets``, else zero."""
    if fit is not None and encoder_offsets is not None and encoder_offsets != fit.encoder_offsets:
        raise ValueError("robot_document: encoder_offsets differ from the fit's; give one of them")
    offsets = fit.encoder_offsets if fit is not None else (encoder_offsets or NO_OFFSETS)
    doc = {"format": FORMAT, "version": VERSION, "robot": params.to_dict(),
           "encoder_offsets_rad": offsets.to_dict()}
    if fit is not None:
        doc["identification"] = {
            "theta": {name: float(x) for name, x in zip(THETA.fields, fit.theta, strict=True)},
            "base_parameters": [
                {"name": n, "value": float(v), "std": float(s)}
                for n, v, s in zip(fit.base_names, fit.base, fit.base_std, strict=True)
            ],
            "encoder_offsets_std_rad": None
            if fit.encoder_offsets_std_rad is None
            else [float(x) for x in fit.encoder_offsets_std_rad],
            "residual_rms_nm": fit.residual_rms_nm,
            "rows": fit.rows,
            "condition_number": fit.condition_number,
        }
    return doc


def save_robot(
    path: str | os.PathLike, params: RobotParams, fit=None, encoder_offsets: EncoderOffsets | None = None
) -> Path:
    """Write ``params`` (and ``fit``, or ``encoder_offsets``) to ``path`` as JSON; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(robot_document(params, fit, encoder_offsets), indent=2) + "\n")
    return path


def _check_keys(where: str, given: dict, cls) -> None:
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(given) - allowed)
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )
    required = sorted(
        f.name
        for f in fields(cls)
        if f.default is MISSING and f.default_factory is MISSING and f.name not in given
    )
    if required:
        raise ValueError(f"{where}: missing field(s) {', '.join(required)}")


def robot_from_dict(data, where: str = "robot") -> RobotParams:
    """A validated ``RobotParams`` from its dict (``RobotParams.to_dict()``); errors name ``where``."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: must be a JSON object of RobotParams fields, got {type(data).__name__}")
    _check_keys(where, data, RobotParams)
    motor = data.get("motor")
    if isinstance(motor, dict):
        _check_keys(f"{where}.motor", motor, MotorParams)
    try:
        return RobotParams(**data)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None


def _read_document(path: Path):
    """The file's JSON: a checked robot document (with "format") or a bare RobotParams dict."""
    try:
        doc = json.loads(path.read_text())
    except OSError as e:
        raise ValueError(f"{path}: cannot read the robot file ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    if isinstance(doc, dict) and "format" in doc:
        if doc["format"] != FORMAT or doc.get("version") != VERSION:
            raise ValueError(
                f"{path}: format {doc.get('format')!r} version {doc.get('version')!r}; this reader "
                f"reads {FORMAT!r} version {VERSION}"
            )
        if "robot" not in doc:
            raise ValueError(f"{path}: no 'robot' entry")
    return doc


def load_robot(path: str | os.PathLike) -> RobotParams:
    """The ``RobotParams`` of a robot file (see the module docstring; a bare RobotParams dict also reads)."""
    path = Path(path)
    doc = _read_document(path)
    if isinstance(doc, dict) and "format" in doc:
        return robot_from_dict(doc["robot"], where=f"{path}: robot")
    return robot_from_dict(doc, where=str(path))


def load_encoder_offsets(path: str | os.PathLike) -> EncoderOffsets:
    """The encoder offsets of a robot file (zero when it has none, as a bare RobotParams dict)."""
    path = Path(path)
    doc = _read_document(path)
    if not (isinstance(doc, dict) and "format" in doc and "encoder_offsets_rad" in doc):
        return NO_OFFSETS
    return EncoderOffsets.from_dict(doc["encoder_offsets_rad"], where=f"{path}: encoder_offsets_rad")
