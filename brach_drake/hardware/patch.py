"""TRAJ_PATCH geometry and cost: which knots a re-plan's patch covers, its messages, what the MCU makes of
them, and what they cost on the serial link (``embedded/PROTOCOL.md``, TRAJ_PATCH).

A patch sends (x*, u*) of a re-plan at every ``stride``-th knot of the uploaded TVLQR grid; the MCU sets those
knots and interpolates the knots in between linearly in time, keeping every knot's t and K. One frame holds
at most ``MAX_PATCH_POINTS`` points; a longer run of points is split into
frames that share their boundary point, so every knot between two points is interpolated by one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import protocol as p

BITS_PER_BYTE = 10
"""8N1 framing: a start bit, 8 data bits, a stop bit per byte on the UART."""
ACK_FRAME_BYTES = 8
TELEMETRY_FRAME_BYTES = 60
TICK_S = 1e-3


def reply_turnaround_s(baudrate: int) -> float:
    """Expected time from a request frame's last byte to its ACK at the host: the ACK behind half a telemetry
    frame in the MCU's transmit queue, plus a 1 ms tick on each side (4.6 ms measured per TRAJ_KNOTS frame
    of an upload at 115200 baud; this gives 5.3 ms)."""
    return (TELEMETRY_FRAME_BYTES / 2 + ACK_FRAME_BYTES) * BITS_PER_BYTE / baudrate + 2 * TICK_S


def patch_knots(first: int, n_knots: int, stride: int, window_knots: int) -> list[int]:
    """Knot indices a patch from knot ``first`` sets: every ``stride``-th knot until ``window_knots`` knots
    after ``first`` are covered (the last point at or beyond that), cut at the last knot ``n_knots - 1``,
    which is then added so the window still ends on a patch point."""
    if not (0 <= first < n_knots and stride >= 1 and window_knots >= 0):
        raise ValueError(
            f"patch_knots: need 0 <= first ({first}) < n_knots ({n_knots}), stride ({stride}) >= 1 and "
            f"window_knots ({window_knots}) >= 0"
        )
    n_points = 1 + math.ceil(window_knots / stride)
    idx = [first + j * stride for j in range(n_points) if first + j * stride < n_knots]
    if idx[-1] < min(first + window_knots, n_knots - 1):
        idx.append(n_knots - 1)
    return idx


def split_into_frames(idx: list[int]) -> list[tuple[int, int, int]]:
    """(first_knot, stride, count) of the TRAJ_PATCH frames that set knots ``idx`` (increasing): runs of equal
    spacing of at most MAX_PATCH_POINTS points, consecutive frames sharing their boundary point."""
    if len(idx) == 1:
        return [(idx[0], 1, 1)]
    frames, start = [], 0
    while start < len(idx) - 1:
        stride = idx[start + 1] - idx[start]
        end = start + 1
        while (
            end + 1 < len(idx) and idx[end + 1] - idx[end] == stride and end - start + 1 < p.MAX_PATCH_POINTS
        ):
            end += 1
        frames.append((idx[start], stride, end - start + 1))
        start = end
    return frames


def patch_messages(knot_values: np.ndarray, first: int, idx: list[int]) -> list[p.TrajPatch]:
    """TRAJ_PATCH messages setting knots ``idx`` to ``knot_values`` ((len, 8): x*[6], u*[2] of knots
    ``first, first + 1, ...``; knot k's row is ``k - first``)."""
    vals = np.asarray(knot_values, float)
    out = []
    for k0, stride, count in split_into_frames(idx):
        rows = [k0 - first + j * stride for j in range(count)]
        out.append(p.TrajPatch(k0, stride, tuple(tuple(float(v) for v in vals[r]) for r in rows)))
    return out


def apply_patch(knots: np.ndarray, message: p.TrajPatch) -> np.ndarray:
    """A copy of ``knots`` ((N, 21) TVLQR knots as the MCU holds them) with ``message`` applied as the MCU
    does: the points on their knots, the knots in between linear in time (binary32, the MCU's order of
    operations); t and K untouched. Raises TrajectoryError for a patch the MCU would refuse (apart from
    passed knots)."""
    p.check_patch(message, len(knots))
    out = np.array(knots, dtype=np.float32)
    f32 = np.float32
    pts = np.asarray(message.points, dtype=np.float32)
    ref, t = p.KNOT_LAYOUT.slice("reference"), p.KNOT_LAYOUT.index("t")
    for j, row in enumerate(pts):
        a = message.first_knot + j * message.stride
        out[a, ref] = row
        if j == 0:
            continue
        prev = a - message.stride
        t0, t1 = out[prev, t], out[a, t]
        for i in range(prev + 1, a):
            w = f32((out[i, t] - t0) / (t1 - t0))
            out[i, ref] = pts[j - 1] + w * (row - pts[j - 1])
    return out


def frame_wire_bytes(count: int) -> int:
    """Bytes on the wire of one TRAJ_PATCH frame of ``count`` points (COBS and delimiter included; the
    largest encoding, all payload bytes non-zero)."""
    return len(p.encode_frame(p.TrajPatch(1, 1, ((1.5,) * p.PATCH_FLOATS,) * count), 1))


@dataclass(frozen=True)
class LinkBudget:
    """What one re-plan's patch costs on the host -> MCU link, and what the link carries.

    ``points``: patch points per re-plan, ``frames``: their TRAJ_PATCH frames, ``bytes_per_replan``,
    ``bytes_per_s`` (at ``rate_hz``), ``capacity_bytes_per_s`` (baud / 10), ``link_time_per_replan_s``: the
    frames one after the other, each waiting for its ACK (stop and wait), ``first_frame_s``: the first
    frame's time on the wire."""

    rate_hz: float
    baudrate: int
    stride: int
    points: int
    frames: int
    bytes_per_replan: int
    bytes_per_s: float
    capacity_bytes_per_s: float
    link_time_per_replan_s: float
    first_frame_s: float

    @property
    def fraction(self) -> float:
        """Share of the host -> MCU capacity the patches use."""
        return self.bytes_per_s / self.capacity_bytes_per_s


def link_budget(rate_hz: float, window_s: float, knot_dt_s: float, stride: int, baudrate: int) -> LinkBudget:
    """The cost of re-plans at ``rate_hz`` whose patches cover ``window_s`` of the knot grid (knots
    ``knot_dt_s`` apart, every ``stride``-th one sent) at ``baudrate`` (see :class:`LinkBudget`)."""
    window_knots = math.ceil(window_s / knot_dt_s - 1e-9)
    idx = patch_knots(0, window_knots + stride + 1, stride, window_knots)  # a window inside the swing
    frames = split_into_frames(idx)
    sizes = [frame_wire_bytes(count) for _, _, count in frames]
    capacity = baudrate / BITS_PER_BYTE
    return LinkBudget(
        rate_hz=rate_hz,
        baudrate=baudrate,
        stride=stride,
        points=len(idx),
        frames=len(frames),
        bytes_per_replan=sum(sizes),
        bytes_per_s=rate_hz * sum(sizes),
        capacity_bytes_per_s=capacity,
        link_time_per_replan_s=sum(b / capacity + reply_turnaround_s(baudrate) for b in sizes),
        first_frame_s=sizes[0] / capacity,
    )
