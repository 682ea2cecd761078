"""The catch as a plastic impact, and the reset map of continuous brachiation (impact, role swap).

At a catch the gripper closes on the bar: the catching hand's velocity drops to zero in an instant. With
impulse Lambda at the hand (and none elsewhere: the trailing hand has let go), momentum balance
M (v+ - v-) = J^T Lambda and J v+ = 0 give

    v+ = v- - M^-1 J^T (J M^-1 J^T)^-1 J v-                                    (plastic impact)

The impulse passes through the bar, so the angular momentum about the bar is conserved; the kinetic energy
lost is 1/2 (J v-)^T (J M^-1 J^T)^-1 (J v-) >= 0 (``docs/ladder.md`` measures the same loss in the ladder
plant). After the catch the robot hangs from the catching hand: :func:`reroot` relabels the state so that
hand is the base (the robot is symmetric), and the last three coordinates are again swing coordinates,
those of :func:`brach_drake.kinematics.swap_roles`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..kinematics import swap_roles
from ..layout import SWING_STATE
from ..params import RobotParams
from .flight import hand_right, hand_right_jacobian, model_vector, terms

SWAP = np.ascontiguousarray(swap_roles(np.eye(3)).T)
"""The role-swap matrix S of :func:`brach_drake.kinematics.swap_roles` (q' = S q), for the kernels."""


@njit(cache=True)
def impact_kernel(prm, x):
    """:func:`plastic_impact` (the left hand free) of the free state x (10), any dtype (float, or complex for
    complex-step derivatives)."""
    q, v = x[:5], x[5:]
    M, _ = terms(prm, q, v)
    J = hand_right_jacobian(prm, q)
    MinvJt = np.linalg.solve(M, np.ascontiguousarray(J.T))
    impulse = np.linalg.solve(J @ MinvJt, J @ v)
    out = x.copy()
    out[5:] = v - MinvJt @ impulse
    return out


@njit(cache=True)
def reroot_kernel(prm, x, S):
    """:func:`reroot` of the free state x (10), any dtype; S = :data:`SWAP`."""
    q, v = x[:5], x[5:]
    J = hand_right_jacobian(prm, q)
    out = np.empty(10, dtype=x.dtype)
    out[:2] = hand_right(prm, q)
    out[5:7] = J @ v
    out[2:5] = S.astype(x.dtype) @ q[2:]
    out[7:] = S.astype(x.dtype) @ v[2:]
    return out


@njit(cache=True)
def catch_kernel(prm, x, S):
    """The catch reset of the free state (10): impact, re-root at the catching hand, its velocity set to
    exactly zero (it is zero to round-off)."""
    out = reroot_kernel(prm, impact_kernel(prm, x), S)
    out[5] = 0.0
    out[6] = 0.0
    return out


@njit(cache=True)
def catch_jacobian(prm, x, S):
    """(catch_kernel(x), its Jacobian (10, 10)) by complex-step differentiation: exact to round-off (no
    difference is taken, so no truncation or cancellation error)."""
    step = 1e-30
    y = catch_kernel(prm, x, S)
    D = np.empty((10, 10))
    xc = x.astype(np.complex128)
    for i in range(10):
        xc[i] += 1j * step
        D[:, i] = catch_kernel(prm, xc, S).imag / step
        xc[i] = x[i]
    return y, D


def plastic_impact(params: RobotParams, x, both_hands: bool = False) -> np.ndarray:
    """Free-robot state (10) just after the right hand catches: its velocity becomes zero.

    ``x`` is the free state [x, z, q1, q2, q3, velocities] just before. With ``both_hands`` the left hand is
    held during the impact as well (it keeps zero velocity); by default it is free (it let go).
    """
    x = np.asarray(x, float)
    if x.shape != (10,):
        raise ValueError(f"plastic_impact: x must be the free state of shape (10,), got {x.shape}")
    prm = model_vector(params)
    if not both_hands:
        return impact_kernel(prm, x)
    q, v = x[:5], x[5:]
    M, _ = terms(prm, q, v)
    J = np.vstack([np.eye(5)[:2], hand_right_jacobian(prm, q)])
    MinvJt = np.linalg.solve(M, J.T)
    impulse = np.linalg.solve(J @ MinvJt, J @ v)
    return np.concatenate([q, v - MinvJt @ impulse])


def impact_energy_loss(params: RobotParams, x) -> float:
    """Kinetic energy (J) lost in :func:`plastic_impact`: 1/2 (J v)^T (J M^-1 J^T)^-1 (J v)."""
    prm = model_vector(params)
    q, v = np.asarray(x, float)[:5], np.asarray(x, float)[5:]
    M, _ = terms(prm, q, v)
    J = hand_right_jacobian(prm, q)
    Jv = J @ v
    return float(0.5 * Jv @ np.linalg.solve(J @ np.linalg.solve(M, J.T), Jv))


def reroot(params: RobotParams, x) -> np.ndarray:
    """The free state of the same robot based at its right hand (arms relabelled): [p_R, S q, v_R, S v].

    An involution; with the right hand at rest the result is a swing state of the right-holding robot.
    """
    x = np.asarray(x, float)
    if x.shape != (10,):
        raise ValueError(f"reroot: x must be the free state of shape (10,), got {x.shape}")
    return reroot_kernel(model_vector(params), x, SWAP)


def catch_reset(params: RobotParams, x_swing, holding_point=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Reset map of continuous brachiation: the swing hand catches, the holding hand lets go at once.

    ``x_swing`` is the swing state [q1, q2, q3, v1, v2, v3] at the catch (holding hand at rest at
    ``holding_point``). Returns (swing state of the new holding hand after the impact, its (x, z)). The new
    state is in swapped roles (:func:`brach_drake.kinematics.swap_roles`); angles are not wrapped.
    """
    xs = np.asarray(x_swing, float)
    if xs.shape != (6,):
        raise ValueError(f"catch_reset: x_swing must have shape (6,), got {xs.shape}")
    p = np.asarray(holding_point, float)
    free = np.concatenate([p, SWING_STATE.read(xs, "q"), np.zeros(2), SWING_STATE.read(xs, "v")])
    after = reroot(params, plastic_impact(params, free))
    return np.concatenate([after[2:5], after[7:10]]), after[:2]


__all__ = ["SWAP", "impact_kernel", "reroot_kernel", "catch_kernel", "catch_jacobian", "plastic_impact",
            "impact_energy_loss", "reroot", "catch_reset"]
