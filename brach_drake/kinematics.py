"""Closed-form planar kinematics, bar geometry (q0, qT) and the map between hand roles.

Conventions (``docs/model.md``): u(phi) = (sin phi, -cos phi) hangs straight down at phi = 0 and turns
towards +x; with the holding bar at the origin,

    shoulder = L u(q1),   body COM = shoulder + (L_b / 2) u(q1 + q2),   hand = shoulder - L u(q1 + q2 + q3).
"""

from __future__ import annotations

import math

import numpy as np

from .layout import SWING_STATE
from .params import RobotParams


def unit(phi):
    """u(phi) = (sin phi, -cos phi): straight down at phi = 0, counter-clockwise positive."""
    return np.array([np.sin(phi), -np.cos(phi)])


def shoulder_position(params: RobotParams, q) -> np.ndarray:
    """World (x, z) of the shoulder axis (m), holding bar at the origin."""
    return params.arm_length_m * unit(q[0])


def hand_position(params: RobotParams, q) -> np.ndarray:
    """World (x, z) of the swing hand's gripper centre (m): the closed-form FK of the paper's chain."""
    return shoulder_position(params, q) - params.arm_length_m * unit(q[0] + q[1] + q[2])


def hand_jacobian(params: RobotParams, q) -> np.ndarray:
    """d hand_position / dq (2 x 3, m/rad), closed form: with u'(phi) = (cos phi, sin phi) and
    s = q1 + q2 + q3, J = L [u'(q1) - u'(s), -u'(s), -u'(s)]."""
    L = params.arm_length_m
    s = q[0] + q[1] + q[2]
    du_s = np.array([np.cos(s), np.sin(s)])
    du_1 = np.array([np.cos(q[0]), np.sin(q[0])])
    return L * np.column_stack([du_1 - du_s, -du_s, -du_s])


def _reach_text(params: RobotParams) -> str:
    lo, hi = params.gripper_width_m, 2.0 * params.arm_length_m
    return f"Reachable distances are {lo:.4g} m (gripper width) <= |P| < {hi:.4g} m (2 x arm length)"


def _check_reach(params: RobotParams, p: np.ndarray, which: str) -> float:
    """Distance |P| to a bar, or ValueError if the bar cannot be held together with the holding bar."""
    dist = float(np.hypot(*p))
    lo, hi = params.gripper_width_m, 2.0 * params.arm_length_m
    if not (np.all(np.isfinite(p)) and lo <= dist < hi):
        raise ValueError(
            f"{which} bar at (x, z) = ({p[0]:.4g}, {p[1]:.4g}) m is {dist:.4g} m from the holding bar: "
            "out of reach. " + _reach_text(params)
        )
    return dist


def swing_configurations(
    params: RobotParams,
    spacing: float,
    height: float = 0.0,
    previous_bar: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(q0, qT) for a swing from the previous bar, over the holding bar (the origin), to the next bar.

    The next bar is ``spacing`` m ahead (+x) and ``height`` m above the holding bar; the previous bar is at
    ``previous_bar`` = (x, z) relative to the holding bar, by default (-spacing, -height) (an evenly spaced
    ladder). Both ends have the offset angle q2 = 0 (paper, Sec. III).

    The paper's q1 = asin(|P| / 2L) + atan(p_z / p_x) is kept; q3 follows from FK of our convention. q3 is
    given on the branch on which the swing arm passes below the body (q3 from 2 theta0 - 2 pi to
    -2 theta_T), not up through the holding bar; the two branches differ by 2 pi.
    """
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(
            f"spacing = {spacing!r}: must be a finite distance > 0 to the next bar (m). "
            + _reach_text(params)
        )
    p_next = np.array([spacing, height], float)
    p_prev = np.array([-spacing, -height] if previous_bar is None else previous_bar, float)
    if p_prev.shape != (2,) or not p_prev[0] < 0:
        raise ValueError(
            f"previous_bar = {previous_bar!r}: must be (x, z) with x < 0 (behind the holding bar)"
        )
    L = params.arm_length_m
    d_next = _check_reach(params, p_next, "next")
    d_prev = _check_reach(params, p_prev, "previous")
    theta_T = math.asin(d_next / (2 * L))
    theta_0 = math.asin(d_prev / (2 * L))
    # Direction of each bar as an angle of u(): p = |p| u(phi_p).
    phi_next = math.atan2(p_next[0], -p_next[1])
    phi_prev = math.atan2(p_prev[0], -p_prev[1])
    # Shoulder below the chord to each bar: rotate from the bar's direction towards straight down.
    q1_T = phi_next - math.pi / 2 + theta_T  # = asin(|P|/2L) + atan(pz/px), the paper's formula
    q1_0 = phi_prev + math.pi / 2 - theta_0
    qT = np.array([q1_T, 0.0, -2.0 * theta_T])
    q0 = np.array([q1_0, 0.0, 2.0 * theta_0 - 2.0 * math.pi])
    return q0, qT


def swap_roles(x: np.ndarray) -> np.ndarray:
    """Map a swing-coordinate state to the one with the hands' roles exchanged (an involution).

    The swing hand becomes the holding hand: q1' = q1 + q2 + q3, q2' = -q3, q3' = -q2, and the same for
    the velocities. Angles are not wrapped; wrap with :func:`wrap_to_branch` where a plan needs a branch.
    """
    x = np.asarray(x, float)
    n = x.shape[-1]
    if n not in (3, 6):
        raise ValueError(f"swap_roles: expected q (3,) or x = [q, v] (6,), got last dimension {n}")
    S = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    if n == 3:
        return x @ S.T
    q, v = SWING_STATE.slice("q"), SWING_STATE.slice("v")
    return np.concatenate([x[..., q] @ S.T, x[..., v] @ S.T], axis=-1)


def wrap_to_branch(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Add multiples of 2 pi to each angle of ``q`` to bring it within pi of ``reference``."""
    q = np.asarray(q, float)
    return q - 2.0 * np.pi * np.round((q - reference) / (2.0 * np.pi))
