"""Trajectories on the wire: tracking points and TVLQR knots, their limits and validation, the TVLQR
schedule's knots, the upload's messages and its CRC."""

from __future__ import annotations

import numpy as np

from ...layout import SWING_INPUT, SWING_STATE, Layout
from .errors import TrajectoryError
from .framing import crc16_ccitt_false
from .limits import (
    KNOT_FLOATS,
    KNOT_K_MAX,
    KNOT_U_MAX_NM,
    MAX_CHUNK_KNOTS,
    MAX_CHUNK_POINTS,
    MAX_TRAJ_POINTS,
    POINT_FLOATS,
    TRAJ_P_MAX_M,
    TRAJ_PDDOT_MAX_MPS2,
    TRAJ_PDOT_MAX_MPS,
    TRAJ_Q_MAX_RAD,
    TRAJ_T_MAX_S,
    TRAJ_UFF_MAX_NM,
    TRAJ_V_MAX_RADPS,
)
from .messages import TrajChunk, TrajKnots


def validate_points(points: np.ndarray) -> np.ndarray:
    """Check an (N, 15) array of trajectory points against the MCU's limits; return it as float32.

    Raises :class:`~.errors.TrajectoryError` saying which point and value is wrong and what is allowed.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != POINT_FLOATS:
        raise TrajectoryError(f"trajectory points must have shape (N, {POINT_FLOATS}), got {pts.shape}")
    n = pts.shape[0]
    if not 2 <= n <= MAX_TRAJ_POINTS:
        raise TrajectoryError(f"trajectory has {n} points; the MCU holds 2..{MAX_TRAJ_POINTS}")
    bad = ~np.isfinite(pts)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TrajectoryError(f"trajectory point {i}: {POINT_FIELD_NAMES[j]} is {pts[i, j]} (must be finite)")
    t = pts[:, 0].astype(np.float32)
    if t[0] != 0.0:
        raise TrajectoryError(f"trajectory must start at t = 0 s, starts at {pts[0, 0]} s")
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0)) + 1
        raise TrajectoryError(
            f"trajectory time must strictly increase: t[{i}] = {t[i]} after t[{i - 1}] = {t[i - 1]}"
        )
    if t[-1] > TRAJ_T_MAX_S:
        raise TrajectoryError(f"trajectory lasts {t[-1]} s, at most {TRAJ_T_MAX_S} s allowed")
    pts32 = pts.astype(np.float32)  # the MCU compares binary32 values with binary32 limits
    for cols, limit, what in _POINT_LIMITS:
        block = np.abs(pts32[:, cols])
        if (block > np.float32(limit)).any():
            i, j = np.argwhere(block > np.float32(limit))[0]
            name = POINT_FIELD_NAMES[cols.start + j]
            raise TrajectoryError(
                f"trajectory point {i}: {name} = {pts[i, cols.start + j]:.6g} outside the allowed "
                f"|{what}| <= {limit}"
            )
    return pts32


POINT_FIELD_NAMES = [
    "t",
    "q1_d",
    "q2_d",
    "q3_d",
    "v1_d",
    "v2_d",
    "v3_d",
    "px_d",
    "pz_d",
    "pdx_d",
    "pdz_d",
    "pddx_d",
    "pddz_d",
    "uff2",
    "uff3",
]
_POINT_LIMITS = [
    (slice(1, 4), TRAJ_Q_MAX_RAD, "q_d"),
    (slice(4, 7), TRAJ_V_MAX_RADPS, "v_d"),
    (slice(7, 9), TRAJ_P_MAX_M, "p_d"),
    (slice(9, 11), TRAJ_PDOT_MAX_MPS, "pdot_d"),
    (slice(11, 13), TRAJ_PDDOT_MAX_MPS2, "pddot_d"),
    (slice(13, 15), TRAJ_UFF_MAX_NM, "u_ff"),
]


KNOT_LAYOUT = Layout(
    "TvlqrKnot",
    t=1,
    x=SWING_STATE.size,
    u=SWING_INPUT.size,
    K=SWING_INPUT.size * SWING_STATE.size,
    groups={"reference": ("x", "u")},
)
"""A TVLQR knot's 21 values: t, x* (the swing state, ``layout.SWING_STATE``), u* (``SWING_INPUT``), K (2 x 6,
row-major); ``reference`` = x*, u* (what a TRAJ_PATCH point replaces)."""

KNOT_FIELD_NAMES = ["t", "q1", "q2", "q3", "v1", "v2", "v3", "u2", "u3"] + [
    f"K{i}{j}" for i in (2, 3) for j in range(6)
]
_KNOT_LIMITS = [
    (slice(1, 4), TRAJ_Q_MAX_RAD, "q*"),
    (slice(4, 7), TRAJ_V_MAX_RADPS, "v*"),
    (slice(7, 9), KNOT_U_MAX_NM, "u*"),
    (slice(9, 21), KNOT_K_MAX, "K"),
]


def validate_knots(knots: np.ndarray) -> np.ndarray:
    """Check an (N, 21) array of TVLQR knots against the MCU's limits; return it as float32, else
    :class:`~.errors.TrajectoryError` naming the knot, the value and what is allowed."""
    k = np.asarray(knots, dtype=float)
    if k.ndim != 2 or k.shape[1] != KNOT_FLOATS:
        raise TrajectoryError(f"TVLQR knots must have shape (N, {KNOT_FLOATS}), got {k.shape}")
    if not 2 <= k.shape[0] <= MAX_TRAJ_POINTS:
        raise TrajectoryError(f"TVLQR trajectory has {k.shape[0]} knots; the MCU holds 2..{MAX_TRAJ_POINTS}")
    bad = ~np.isfinite(k)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TrajectoryError(f"TVLQR knot {i}: {KNOT_FIELD_NAMES[j]} is {k[i, j]} (must be finite)")
    k32 = k.astype(np.float32)
    t = k32[:, 0]
    if t[0] != 0.0 or (np.diff(t) <= 0).any() or t[-1] > TRAJ_T_MAX_S:
        raise TrajectoryError(
            f"TVLQR knot times must start at 0 s, strictly increase (in binary32) and end by {TRAJ_T_MAX_S} s"
        )
    for cols, limit, what in _KNOT_LIMITS:
        block = np.abs(k32[:, cols])
        if (block > np.float32(limit)).any():
            i, j = np.argwhere(block > np.float32(limit))[0]
            raise TrajectoryError(
                f"TVLQR knot {i}: {KNOT_FIELD_NAMES[cols.start + j]} = {k[i, cols.start + j]:.6g} "
                f"outside the allowed |{what}| <= {limit}"
            )
    return k32



def knots_of_schedule(t, x, u, K) -> np.ndarray:
    """(M+1, 21) knots of a TVLQR schedule with knots t (M+1,), x (M+1, 6), u (M, 2), K (M, 2, 6): knot i
    carries u_i, K_i of the interval it starts; the last knot repeats the last interval's (the MCU, like
    :meth:`brach_drake.control.tvlqr.GainSchedule.reference`, uses them at and after the last knot)."""
    t, x, u, K = (np.asarray(a, float) for a in (t, x, u, K))
    M = u.shape[0]
    uu = np.vstack([u, u[-1:]])
    KK = np.concatenate([K, K[-1:]]).reshape(M + 1, 12)
    return np.column_stack([t - t[0], x, uu, KK])  # KNOT_LAYOUT's order


def knot_messages(knots_f32: np.ndarray, chunk_knots: int = MAX_CHUNK_KNOTS) -> list[TrajKnots]:
    """TRAJ_KNOTS messages covering all knots."""
    return [
        TrajKnots(i, tuple(tuple(float(v) for v in k) for k in knots_f32[i : i + chunk_knots]))
        for i in range(0, len(knots_f32), chunk_knots)
    ]


def trajectory_crc(points_f32: np.ndarray) -> int:
    """CRC-16/CCITT-FALSE over all points (or knots) as they travel in TRAJ_CHUNK (TRAJ_KNOTS) messages
    (TRAJ_END carries it)."""
    return crc16_ccitt_false(np.ascontiguousarray(points_f32, dtype="<f4").tobytes())


def chunk_messages(points_f32: np.ndarray, chunk_points: int = MAX_CHUNK_POINTS) -> list[TrajChunk]:
    """TRAJ_CHUNK messages covering all points."""
    out = []
    for i in range(0, len(points_f32), chunk_points):
        block = points_f32[i : i + chunk_points]
        out.append(TrajChunk(i, tuple(tuple(float(x) for x in p) for p in block)))
    return out
