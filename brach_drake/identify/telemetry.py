"""Excitation logs in the session log (``session.jsonl``, :class:`brach_drake.console.logic.SessionLog`).

Each telemetry frame is one line ``{"wall_time": ..., "time_s": t, "event": "telemetry", "q": [q1, q2, q3],
"tau": [u2, u3]}`` (rad; N m, the commanded shoulder torques), and optionally ``"gyro": w`` (rad/s, the body
IMU's rate, d(q1 + q2)/dt as measured; in every frame or in none); other events are ignored.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..console.logic import SessionLog
from ..layout import SWING_INPUT
from .simulate import ExcitationLog

TELEMETRY_EVENT = "telemetry"


def write_session_log(path: str | os.PathLike, log: ExcitationLog) -> Path:
    """Append ``log`` to the session log at ``path`` as telemetry events."""
    session = SessionLog(path)
    try:
        gyro = [None] * len(log.t) if log.gyro is None else log.gyro
        for t, q, u, w in zip(log.t, log.q, log.u, gyro, strict=True):
            extra = {} if w is None else {"gyro": float(w)}
            q_list, u_list = [float(x) for x in q], [float(x) for x in u]
            session.write(TELEMETRY_EVENT, float(t), q=q_list, tau=u_list, **extra)
    finally:
        session.close()
    return Path(path)


def read_session_log(path: str | os.PathLike) -> ExcitationLog:
    """The telemetry frames of a session log; errors name the file and the line."""
    path = Path(path)
    t, q, u, gyro = [], [], [], []
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise ValueError(f"{path}: cannot read the session log ({e.strerror})") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}:{number}: not JSON ({e.msg})") from None
        if entry.get("event") != TELEMETRY_EVENT:
            continue
        qi, ui = entry.get("q"), entry.get("tau")
        if not (
            isinstance(qi, list) and len(qi) == 3 and isinstance(ui, list) and len(ui) == SWING_INPUT.size
        ):
            raise ValueError(
                f"{path}:{number}: a telemetry event needs q (3 angles, rad) and tau "
                f"({SWING_INPUT.size} torques, N m); got q={qi!r}, tau={ui!r}"
            )
        w = entry.get("gyro")
        if t and (w is not None) != bool(gyro):  # every frame or none
            raise ValueError(
                f"{path}:{number}: gyro (rad/s) must be in every telemetry event or in none; "
                f"{'missing here' if w is None else 'here but not in the earlier ones'}"
            )
        if w is not None:
            if isinstance(w, bool) or not isinstance(w, (int, float)):
                raise ValueError(f"{path}:{number}: gyro must be a number (rad/s); got {w!r}")
            gyro.append(float(w))
        t.append(float(entry["time_s"]))
        q.append([float(x) for x in qi])
        u.append([float(x) for x in ui])
    if not t:
        raise ValueError(f'{path}: no telemetry events (event "{TELEMETRY_EVENT}" with q and tau)')
    return ExcitationLog(np.array(t), np.array(q), np.array(u), np.array(gyro) if gyro else None)
