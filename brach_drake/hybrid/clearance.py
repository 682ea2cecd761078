"""Collision geometry of the links and the bars, in closed form in the plane, and which link-bar pairs count.

The robot moves in the X-Z plane and every bar is a cylinder along Y, so each link is a **capsule** in the
plane: a segment with a radius (half its square cross section, :data:`brach_drake.sdf.ARM_WIDTH_M`,
:data:`~brach_drake.sdf.BODY_WIDTH_M`), and each bar a **circle** of ``params.bar_radius_m`` about its axis.
The surface gap of a link and a bar is the point-to-segment distance less both radii,

    gap = |p - c(t*)| - r_link - r_bar,  c(t) = a + t (b - a),  t* = clamp((p - a).(b - a) / |b - a|^2, 0, 1)

(contact: gap <= 0), and its gradient is exact and continuous (d gap / d a = (1 - t*) n, d gap / d b = t* n
with n = (c - p) / |c - p|, the t* term vanishing because n is normal to the segment where t* is inside).
Chosen over Drake's SceneGraph signed-distance queries because the planner needs it at every knot with its
Jacobian inside the compiled AL-iLQR (a query object per evaluation and no derivative through
``ComputeSignedDistancePairwiseClosestPoints`` in double), and because collision geometry in the SAP ladder
plant would add contact forces to every simulation, where only the detection is wanted. The capsule covers
the SDF's box link except at the box's four corners (within (sqrt 2 - 1) w / 2: 6 mm on an arm) and reaches
w / 2 beyond its ends.

Links are numbered in a phase's base-hand labelling (:mod:`.flight`'s coordinates): ``BASE_ARM`` = 0 (from
the base hand to the shoulder), ``BODY`` = 1 (from the shoulder to its lower end, length L_b along phi2) and
``SWING_ARM`` = 2 (from the shoulder to the other hand). A hand touches a bar by design where it holds it,
catches it or lets go of it, so those pairs are *exempt* (:func:`phase_pairs`): per phase, the base arm and
the bar its hand is at when the phase starts (held in a swing, just released in a flight), the swing arm and
the bar its hand starts at (a swing's first phase from q0, or the bar the trailing hand let go of at a catch)
and the swing arm and the bar it catches. Every other link-bar pair is checked: the body against every bar,
each arm against every bar it is not exempt from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..params import RobotParams
from ..sdf import ARM_WIDTH_M, BODY_WIDTH_M

LINKS = ("base_arm", "body", "swing_arm")
BASE_ARM, BODY, SWING_ARM = 0, 1, 2
DEFAULT_BAR_CLEARANCE_M = 0.01
"""The planner's default gap between a link's surface and a bar's surface (m), beyond the bar's radius and
the link's half-width: a margin for tracking errors (the demos' catches are within 3 mm of their plans)."""
_AT_BAR_M = 1e-6
"""A hand whose gripper centre is this close to a bar's axis (m) is at that bar (the plan's start state)."""


def geometry_vector(params: RobotParams) -> np.ndarray:
    """What the kernels take: [L, L_b, r_arm, r_body, r_bar] (m)."""
    return np.array([params.arm_length_m, params.body_length_m, ARM_WIDTH_M / 2, BODY_WIDTH_M / 2,
                     params.bar_radius_m])


@njit(cache=True)
def _segments_into(geo, q, seg, J):
    """The links' endpoints into ``seg`` (3, 2, 2) and their Jacobians into ``J`` (3, 2, 2, 5) (the values
    of :func:`link_segments`, scalars only, no allocation)."""
    L, Lb = geo[0], geo[1]
    p1, p2, p3 = q[2], q[2] + q[3], q[2] + q[3] + q[4]
    s1, c1, s2, c2, s3, c3 = np.sin(p1), np.cos(p1), np.sin(p2), np.cos(p2), np.sin(p3), np.cos(p3)
    hx, hz = q[0], q[1]
    sx, sz = hx + L * s1, hz - L * c1  # shoulder = hand + L u1, u = (sin phi, -cos phi)
    seg[0, 0, 0], seg[0, 0, 1], seg[0, 1, 0], seg[0, 1, 1] = hx, hz, sx, sz
    seg[1, 0, 0], seg[1, 0, 1], seg[1, 1, 0], seg[1, 1, 1] = sx, sz, sx + Lb * s2, sz - Lb * c2
    seg[2, 0, 0], seg[2, 0, 1], seg[2, 1, 0], seg[2, 1, 1] = sx, sz, sx - L * s3, sz + L * c3
    J[:] = 0.0
    for link in range(3):
        for end in range(2):
            J[link, end, 0, 0] = 1.0
            J[link, end, 1, 1] = 1.0
    # d shoulder / d q1 = L d1, d = (cos phi, sin phi); the hand's is zero there
    for link, end in ((0, 1), (1, 0), (1, 1), (2, 0), (2, 1)):
        J[link, end, 0, 2] += L * c1
        J[link, end, 1, 2] += L * s1
    for c in (2, 3):  # the body's end: + L_b d2 along phi2 = q1 + q2
        J[1, 1, 0, c] += Lb * c2
        J[1, 1, 1, c] += Lb * s2
    for c in (2, 3, 4):  # the swing hand: - L d3 along phi3 = q1 + q2 + q3
        J[2, 1, 0, c] -= L * c3
        J[2, 1, 1, c] -= L * s3


@njit(cache=True)
def link_segments(geo, q):
    """Endpoints (3, 2, 2) of the links [base arm, body, swing arm] (each [a, b], world x, z) and their
    Jacobians (3, 2, 2, 5) with respect to q = [x, z, q1, q2, q3]."""
    seg = np.empty((3, 2, 2))
    J = np.empty((3, 2, 2, 5))
    _segments_into(geo, q, seg, J)
    return seg, J


@njit(cache=True)
def segment_point_distance(a, b, p):
    """(distance, t*, unit normal n from p towards the closest point) of the point p to the segment [a, b]."""
    d, t, nx, nz = _segment_point(a[0], a[1], b[0], b[1], p[0], p[1])
    return d, t, np.array([nx, nz])


@njit(cache=True)
def _segment_point(ax, az, bx, bz, px, pz):
    """(distance, t*, n_x, n_z) of :func:`segment_point_distance` in scalars."""
    abx, abz = bx - ax, bz - az
    den = abx * abx + abz * abz
    t = 0.0 if den <= 0.0 else min(max(((px - ax) * abx + (pz - az) * abz) / den, 0.0), 1.0)
    rx, rz = ax + t * abx - px, az + t * abz - pz
    d = np.sqrt(rx * rx + rz * rz)
    if d > 1e-12:
        return d, t, rx / d, rz / d
    return d, t, 0.0, 0.0


@njit(cache=True)
def _pair_gaps_into(geo, seg, J, bars, pairs, gap, grad):
    """:func:`pair_gaps` from the links' segments and Jacobians into ``gap`` (n,) and ``grad`` (n, 5)."""
    for k in range(pairs.shape[0]):
        link, bar = pairs[k, 0], pairs[k, 1]
        d, t, nx, nz = _segment_point(seg[link, 0, 0], seg[link, 0, 1], seg[link, 1, 0], seg[link, 1, 1],
                                      bars[bar, 0], bars[bar, 1])
        gap[k] = d - (geo[3] if link == 1 else geo[2]) - geo[4]
        for c in range(5):
            grad[k, c] = (nx * ((1.0 - t) * J[link, 0, 0, c] + t * J[link, 1, 0, c])
                          + nz * ((1.0 - t) * J[link, 0, 1, c] + t * J[link, 1, 1, c]))


@njit(cache=True)
def pair_gaps(geo, q, bars, pairs):
    """Surface gaps (m, n_pairs) of the link-bar ``pairs`` ((n_pairs, 2) int: link, bar index into ``bars``
    (n_bars, 2)) at q, and d gap / d q (n_pairs, 5)."""
    seg = np.empty((3, 2, 2))
    J = np.empty((3, 2, 2, 5))
    _segments_into(geo, q, seg, J)
    n = pairs.shape[0]
    gap = np.empty(n)
    grad = np.empty((n, 5))
    _pair_gaps_into(geo, seg, J, bars, pairs, gap, grad)
    return gap, grad


@njit(cache=True)
def trajectory_gaps(geo, qs, bars, pairs):
    """:func:`pair_gaps` at every row of ``qs`` (N, >= 5): gaps (N, n_pairs), gradients (N, n_pairs, 5)."""
    N = qs.shape[0]
    n = pairs.shape[0]
    gaps = np.empty((N, n))
    grads = np.empty((N, n, 5))
    seg = np.empty((3, 2, 2))
    J = np.empty((3, 2, 2, 5))
    for i in range(N):
        _segments_into(geo, qs[i], seg, J)
        _pair_gaps_into(geo, seg, J, bars, pairs, gaps[i], grads[i])
    return gaps, grads


@njit(cache=True)
def _endpoint_velocities(J, v, out):
    """The links' endpoint velocities J v into ``out`` (3, 2, 2) (no allocation)."""
    for link in range(3):
        for end in range(2):
            for r in range(2):
                acc = 0.0
                for c in range(5):
                    acc += J[link, end, r, c] * v[c]
                out[link, end, r] = acc


@njit(cache=True)
def _closest_speed(seg, vel, bar, link):
    """(t*, |v_c|) of the point c(t*) of ``link`` closest to ``bar``: v_c = (1 - t*) v_a + t* v_b, from the
    links' segments and endpoint velocities (scalars only)."""
    ax, az = seg[link, 0, 0], seg[link, 0, 1]
    abx, abz = seg[link, 1, 0] - ax, seg[link, 1, 1] - az
    den = abx * abx + abz * abz
    t = 0.0 if den <= 0.0 else min(max(((bar[0] - ax) * abx + (bar[1] - az) * abz) / den, 0.0), 1.0)
    vx = (1.0 - t) * vel[link, 0, 0] + t * vel[link, 1, 0]
    vz = (1.0 - t) * vel[link, 0, 1] + t * vel[link, 1, 1]
    return t, np.sqrt(vx * vx + vz * vz + 1e-12)


@njit(cache=True)
def _swept(geo, xs, step_s, bars, pairs, gradients):
    """:func:`swept_gaps`' values (N, n_pairs) and, if ``gradients``, their gradients (N, n_pairs, 10)
    (else an empty (0, n_pairs, 10))."""
    N = xs.shape[0]
    n = pairs.shape[0]
    out = np.empty((N, n))
    grads = np.zeros((N if gradients else 0, n, 10))
    eps = 1e-6
    half = 0.5 * step_s
    q = np.empty(5)
    seg = np.empty((3, 2, 2))
    J = np.empty((3, 2, 2, 5))
    Jp = np.empty((3, 2, 2, 5))
    vel = np.empty((3, 2, 2))
    g = np.empty(n)
    G = np.empty((n, 5))
    seg_pm = np.empty((2, 5, 3, 2, 2))  # the segments at q + eps e_c (0) and q - eps e_c (1)
    vel_pm = np.empty((2, 5, 3, 2, 2))  # their endpoint velocities J(q +- eps e_c) v
    for i in range(N):
        v = xs[i, 5:10]
        for c in range(5):
            q[c] = xs[i, c]
        _segments_into(geo, q, seg, J)
        _pair_gaps_into(geo, seg, J, bars, pairs, g, G)
        _endpoint_velocities(J, v, vel)
        for c in range(5 if gradients else 0):
            x0 = q[c]
            for side in range(2):
                q[c] = x0 + eps if side == 0 else x0 - eps
                _segments_into(geo, q, seg_pm[side, c], Jp)
                _endpoint_velocities(Jp, v, vel_pm[side, c])
            q[c] = x0
        for k in range(n):
            link, bar = pairs[k, 0], pairs[k, 1]
            t, speed = _closest_speed(seg, vel, bars[bar], link)
            vx = (1.0 - t) * vel[link, 0, 0] + t * vel[link, 1, 0]
            vz = (1.0 - t) * vel[link, 0, 1] + t * vel[link, 1, 1]
            out[i, k] = g[k] - half * speed
            # d |v_c| / d v = (v_c / |v_c|) J_c, J_c = (1 - t*) J_a + t* J_b
            for c in range(5 if gradients else 0):
                jx = (1.0 - t) * J[link, 0, 0, c] + t * J[link, 1, 0, c]
                jz = (1.0 - t) * J[link, 0, 1, c] + t * J[link, 1, 1, c]
                grads[i, k, 5 + c] = -half * (vx * jx + vz * jz) / speed
                _, up = _closest_speed(seg_pm[0, c], vel_pm[0, c], bars[bar], link)
                _, down = _closest_speed(seg_pm[1, c], vel_pm[1, c], bars[bar], link)
                grads[i, k, c] = G[k, c] - half * (up - down) / (2 * eps)
    return out, grads


@njit(cache=True)
def swept_gaps(geo, xs, step_s, bars, pairs):
    """Gaps kept between knots: gap_i - (h / 2) |v_c,i| at every row of ``xs`` (N, 10), with v_c the velocity
    of the link's point closest to the bar and h = ``step_s`` the knot spacing (s), and their gradients
    (N, n_pairs, 10).

    Every instant of a step lies within h / 2 of a knot, and in h / 2 the gap cannot fall by more than the
    closest point travels (to first order in h), so a plan that keeps this value above the clearance at every
    knot keeps the gap above it in between, where the knots alone would let a hand tunnel through a bar
    (a hand at 3 m/s moves 3 cm in a 10 ms step, more than a bar's diameter). The gap's gradient is the
    closed form of :func:`pair_gaps`, the speed term's in the velocities too (v_c = J_c v, t* does not
    depend on v); its configuration part by central differences (relative error ~1e-9). The links'
    segments are computed once per knot and perturbation, shared by every pair, into scratch allocated
    once per call."""
    return _swept(geo, xs, step_s, bars, pairs, True)


@njit(cache=True)
def swept_gap_values(geo, xs, step_s, bars, pairs):
    """The values (N, n_pairs) of :func:`swept_gaps` alone (no gradients: a line search's)."""
    return _swept(geo, xs, step_s, bars, pairs, False)[0]


def checked_pairs(num_bars: int, exempt) -> np.ndarray:
    """Every (link, bar) pair of 3 links and ``num_bars`` bars except those in ``exempt``, as (n, 2) int."""
    skip = {(int(a), int(b)) for a, b in exempt}
    return np.array([(link, bar) for link in range(len(LINKS)) for bar in range(num_bars)
                     if (link, bar) not in skip], dtype=np.int64).reshape(-1, 2)


def _bar_at(bars: np.ndarray, p, tolerance_m: float) -> int | None:
    d = np.hypot(*(bars - np.asarray(p, float)).T)
    i = int(np.argmin(d))
    return i if d[i] <= tolerance_m else None


@dataclass(frozen=True)
class PhaseBars:
    """Which bars a phase's links must clear: ``pairs`` (n, 2) int of (link, bar) in the phase's base-hand
    labelling (module docstring), and the exempt pairs (for the record)."""

    pairs: np.ndarray
    exempt: tuple[tuple[int, int], ...]


def _reach_m(params: RobotParams) -> float:
    """How far from a held bar's axis any point of a link's surface can be (m): the farther of the swing
    hand (2 L) and the body's end (L + L_b), plus the thickest link's half-width."""
    return (max(2 * params.arm_length_m, params.arm_length_m + params.body_length_m)
            + max(ARM_WIDTH_M, BODY_WIDTH_M) / 2)


def start_bars(params: RobotParams, bars, x0) -> tuple[int | None, int | None]:
    """(base, swing): the indices into ``bars`` of the bars the base hand and the swing hand are at in the
    free state ``x0`` (gripper centre within 1 um of the axis), None where a hand is at no bar."""
    from .flight import hand_right, model_vector

    bars = np.asarray(bars, float).reshape(-1, 2)
    x0 = np.asarray(x0, float)
    swing_hand = hand_right(model_vector(params), x0[:5])
    return _bar_at(bars, x0[:2], _AT_BAR_M), _bar_at(bars, swing_hand, _AT_BAR_M)


def phase_pairs(params: RobotParams, bars, x0, events, catch_bars, clearance_m: float = 0.0,
                at_bars: tuple[int | None, int | None, bool] | None = None) -> list[PhaseBars]:
    """The checked link-bar pairs of each phase of a plan (module docstring).

    ``bars`` (n, 2): bar axes in the plan's coordinates; ``x0``: the plan's start state (the free state of
    :mod:`.flight`, base hand = the labelling's left); ``events`` per phase ("release", "catch" or None);
    ``catch_bars`` per phase: the (x, z) the swing hand catches at the phase's end, or None (it must be one of
    ``bars``). In a phase whose base hand holds a bar (every phase but a flight), a bar farther from the held
    one than the links reach (``_reach_m()``) plus its radius and ``clearance_m`` cannot come within the
    clearance, so its pairs are not checked. ``at_bars`` (base, swing, holding): the bars (indices, or None)
    the base hand and the swing hand were last at when the first phase starts and whether the base hand
    still holds its bar, for a plan from mid-phase (a re-plan, the hands away from those bars), instead of
    :func:`start_bars` of ``x0``."""
    bars = np.asarray(bars, float).reshape(-1, 2)
    if at_bars is None:
        base_bar, swing_bar = start_bars(params, bars, x0)
        holding = base_bar is not None  # the base hand holds base_bar (until a release)
    else:
        base_bar, swing_bar, holding = at_bars
        for name, b in (("base", base_bar), ("swing", swing_bar)):
            if b is not None and not (isinstance(b, (int, np.integer)) and 0 <= b < len(bars)):
                raise ValueError(f"at_bars: the {name} bar = {b!r}: must be None or an index "
                                 f"0..{len(bars) - 1}")
        holding = bool(holding) and base_bar is not None
    out = []
    far_m = _reach_m(params) + params.bar_radius_m + float(clearance_m)
    for j, (event, catch) in enumerate(zip(events, catch_bars, strict=True)):
        exempt = []
        if base_bar is not None:
            exempt.append((BASE_ARM, base_bar))
        if swing_bar is not None:
            exempt.append((SWING_ARM, swing_bar))
        catch_bar = None
        if catch is not None:
            catch_bar = _bar_at(bars, catch, _AT_BAR_M)
            if catch_bar is None:
                raise ValueError(f"phase {j}: catch bar {tuple(catch)} is not one of the bars "
                                 f"{bars.tolist()}")
            exempt.append((SWING_ARM, catch_bar))
        pairs = checked_pairs(len(bars), exempt)
        if holding:
            reachable = np.hypot(*(bars - bars[base_bar]).T) <= far_m
            pairs = pairs[reachable[pairs[:, 1]]]
        out.append(PhaseBars(pairs, tuple(exempt)))
        if event == "catch":  # the catching hand becomes the base, the trailing hand lets go of its bar
            base_bar, swing_bar, holding = catch_bar, base_bar, True
        elif event == "release":  # the base hand lets go: its bar stays exempt for the flight
            swing_bar, holding = None, False
    return out


def physical_pairs(pairs: np.ndarray, base_hand: int) -> np.ndarray:
    """``pairs`` of a phase's labelling as links of the physical labelling (link 0 the left arm, 2 the right):
    the arms swap when the base hand is the right (1)."""
    out = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    if base_hand == 1:
        arms = out[:, 0] != BODY
        out[arms, 0] = 2 - out[arms, 0]
    return out


__all__ = [
    "LINKS", "BASE_ARM", "BODY", "SWING_ARM", "DEFAULT_BAR_CLEARANCE_M", "geometry_vector", "link_segments",
    "segment_point_distance", "pair_gaps", "trajectory_gaps", "swept_gaps", "swept_gap_values",
    "checked_pairs", "PhaseBars", "start_bars", "phase_pairs", "physical_pairs",
]
