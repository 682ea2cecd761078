"""TRAJ_PATCH's host-side check: what the MCU would accept as new references of an uploaded TVLQR
trajectory."""

from __future__ import annotations

import numpy as np

from .errors import TrajectoryError
from .limits import MAX_PATCH_POINTS, PATCH_FLOATS
from .messages import TrajPatch
from .trajectory import _KNOT_LIMITS, KNOT_FIELD_NAMES

PATCH_FIELD_NAMES = KNOT_FIELD_NAMES[1:9]


def check_patch(message: TrajPatch, n_knots: int) -> TrajPatch:
    """``message`` if the MCU would accept it on a TVLQR trajectory of ``n_knots`` knots (apart from the knots
    a running swing has passed, which only the MCU knows), else :class:`~.errors.TrajectoryError` saying what
    is wrong and what is allowed: first_knot < n_knots, stride >= 1, the last patched knot
    first_knot + (count - 1) stride < n_knots, 1..7 points, every value finite, |q*| <= 7 rad,
    |v*| <= 30 rad/s, |u*| <= 10 N m (compared in binary32, as the MCU does)."""
    count = len(message.points)
    if not 0 <= message.first_knot < n_knots:
        raise TrajectoryError(
            f"TRAJ_PATCH: first_knot {message.first_knot} outside the knots 0..{n_knots - 1}"
        )
    if not 1 <= message.stride <= 255:
        raise TrajectoryError(f"TRAJ_PATCH: stride {message.stride} outside 1..255 knots")
    if not 1 <= count <= MAX_PATCH_POINTS:
        raise TrajectoryError(f"TRAJ_PATCH: {count} points, allowed 1..{MAX_PATCH_POINTS}")
    last = message.first_knot + (count - 1) * message.stride
    if last >= n_knots:
        raise TrajectoryError(
            f"TRAJ_PATCH: {count} points {message.stride} knots apart from knot {message.first_knot} "
            f"reach knot {last}, beyond the last knot {n_knots - 1}"
        )
    pts = np.asarray(message.points, dtype=float).reshape(count, PATCH_FLOATS)
    bad = ~np.isfinite(pts)
    if bad.any():
        j, k = np.argwhere(bad)[0]
        raise TrajectoryError(f"TRAJ_PATCH point {j}: {PATCH_FIELD_NAMES[k]} is {pts[j, k]} (must be finite)")
    for cols, limit, what in _KNOT_LIMITS[:3]:
        block = np.abs(pts[:, slice(cols.start - 1, cols.stop - 1)].astype(np.float32))
        if (block > np.float32(limit)).any():
            j, k = np.argwhere(block > np.float32(limit))[0]
            raise TrajectoryError(
                f"TRAJ_PATCH point {j}: {PATCH_FIELD_NAMES[cols.start - 1 + k]} = "
                f"{pts[j, cols.start - 1 + k]:.6g} outside the allowed |{what}| <= {limit}"
            )
    return message
