"""The phases of the robot's hybrid plans as :class:`brach_drake.multiphase.Phase` models.

A phase is the free robot, pinned at the base hand (a swing) or free (a flight), integrated by RK4 with the
torque held over each step (zero-order hold, the way a sampled controller applies it). Its step and the step's
exact Jacobians df/dx, df/du, df/dh are the compiled kernels generated from Drake's symbolic free robot
(:func:`brach_drake.symbolic_dynamics.compiled_free_dynamics`, ``free_kernels.py``); the tests check them
against the closed-form model of :mod:`.flight` (complex step and finite differences). Its terminal terms, if
it ends at a bar: the catching (right) hand on the bar's axis (two equalities), its squared speed |J v|^2 in
the cost and bounded (an inequality). Its reset: ``"catch"``, the plastic impact and the role swap
(:func:`.impact.catch_kernel`, Jacobian :func:`.impact.catch_jacobian`); ``"release"``, the identity (the
holding hand lets go, the state is unchanged); None for the last phase. Its path inequalities at every knot:
the motor's torque-speed line (``speed_line``) and the clearance from every bar its links must clear
(``bar_clearance``, :mod:`.clearance`, with a margin for the motion between knots).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..multiphase import TerminalTerms
from ..symbolic_dynamics import FreeRobotDynamics
from ..traverse.plant import LADDER_STATE
from .clearance import swept_gap_values, swept_gaps
from .flight import hand_right, hand_right_jacobian
from .impact import SWAP, catch_jacobian, catch_kernel

_SHOULDER_RATES = LADDER_STATE.slice("shoulder_velocities")


@njit(cache=True)
def hand_velocity(prm, x):
    """The catching (right) hand's velocity J(q) v (2) and its Jacobian d(J v)/dx (2, 10) in closed form:
    J v = (vx + L (cos phi1 w1 - cos phi3 w3), vz + L (sin phi1 w1 - sin phi3 w3)) with phi1 = q1,
    phi3 = q1 + q2 + q3 and their rates w1, w3; d(J v)/dv = J."""
    L = prm[0]
    J = hand_right_jacobian(prm, x[:5])
    vel = J @ x[5:]
    p1, p3 = x[2], x[2] + x[3] + x[4]
    w1, w3 = x[7], x[7] + x[8] + x[9]
    D = np.zeros((2, 10))
    D[:, 5:] = J
    D[0, 2] = -L * np.sin(p1) * w1 + L * np.sin(p3) * w3
    D[1, 2] = L * np.cos(p1) * w1 - L * np.cos(p3) * w3
    D[0, 3] = D[0, 4] = L * np.sin(p3) * w3
    D[1, 3] = D[1, 4] = -L * np.cos(p3) * w3
    return vel, D


@dataclass(eq=False)
class RobotPhase:
    """A swing (``pinned``) or a flight of the robot (module docstring); ``prm`` is
    :func:`.flight.model_vector`, ``dynamics`` the same design's compiled kernels
    (:func:`brach_drake.symbolic_dynamics.compiled_free_dynamics`, required). ``catch_bar`` (x, z) adds the
    catch terms; ``event`` is the reset."""

    prm: np.ndarray
    pinned: bool
    num_steps: int
    torque_limit_nm: float
    duration_bounds_s: tuple[float, float]
    event: str | None = None
    catch_bar: tuple[float, float] | None = None
    catch_speed_weight: float = 0.1
    max_catch_speed_mps: float = 2.0
    effort_weight: float = 1.0
    speed_line: tuple[float, float] | None = None
    bar_clearance: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None
    state_size: int = 10
    input_size: int = 2
    dynamics: FreeRobotDynamics | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.dynamics, FreeRobotDynamics):
            raise ValueError(f"RobotPhase.dynamics = {self.dynamics!r}: need the design's compiled kernels, "
                             "brach_drake.symbolic_dynamics.compiled_free_dynamics(params)")
        self._kernels, self._c = self.dynamics.kernels, self.dynamics.constants
        self._swept = None  # the last swept-gap evaluation (a cache of the solver's repeated calls)
        self.input_upper = np.full(2, float(self.torque_limit_nm))
        self.input_lower = -self.input_upper
        # the torque-speed line |u_a| <= stall (1 - |w_a| / w0) (MotorParams) as its four faces per shoulder
        faces = [(su, sw) for su in (1.0, -1.0) for sw in (1.0, -1.0)]
        self._gu = np.zeros((8, 2))
        self._gx = np.zeros((8, 10))
        if self.speed_line is not None:
            stall, w0 = self.speed_line
            for a, iv in enumerate(np.arange(10)[_SHOULDER_RATES]):
                for f, (su, sw) in enumerate(faces):
                    self._gu[4 * a + f, a] = su
                    self._gx[4 * a + f, iv] = sw * stall / w0
            self._stall = stall

    def path_inequality(self, xs, us):
        """The torque-speed line's faces (``speed_line``) and the bar clearance (``bar_clearance`` = (geometry
        vector, bars (n, 2), checked pairs (m, 2), clearance in m): clearance - swept gap <= 0 per pair,
        :func:`.clearance.swept_gaps` with the phase's largest step) at every knot i < N."""
        N = us.shape[0]
        g, gx, gu = [np.zeros((N, 0))], [np.zeros((N, 0, 10))], [np.zeros((N, 0, 2))]
        if self.speed_line is not None:
            g.append(us @ self._gu.T + xs[:-1] @ self._gx.T - self._stall)
            gx.append(np.broadcast_to(self._gx, (N, 8, 10)))
            gu.append(np.broadcast_to(self._gu, (N, 8, 2)))
        if self.bar_clearance is not None and len(self.bar_clearance[2]):
            geo, bars, pairs, clearance = self.bar_clearance
            knots = np.ascontiguousarray(xs[:-1])
            key = hash(knots.tobytes())  # the solver asks again at the same states (line search, then pass)
            if self._swept is None or self._swept[0] != key:
                self._swept = (key, *swept_gaps(geo, knots, self._swept_step_s, bars, pairs))
            _, gaps, grads = self._swept
            g.append(clearance - gaps)
            gx.append(-grads)
            gu.append(np.zeros((N, len(pairs), 2)))
        if len(g) == 2:
            return g[1], gx[1], gu[1]
        return np.concatenate(g, axis=1), np.concatenate(gx, axis=1), np.concatenate(gu, axis=1)

    @property
    def _swept_step_s(self) -> float:
        """The swept margin's step (s): the largest the phase's duration bounds allow (the margin holds for
        any shorter one)."""
        return self.duration_bounds_s[1] / self.num_steps

    def path_inequality_value(self, xs, us):
        """g of :meth:`path_inequality` alone (N, ng): the swept gaps without their gradients, or the cached
        ones at the same knots."""
        N = us.shape[0]
        g = [np.zeros((N, 0))]
        if self.speed_line is not None:
            g.append(us @ self._gu.T + xs[:-1] @ self._gx.T - self._stall)
        if self.bar_clearance is not None and len(self.bar_clearance[2]):
            geo, bars, pairs, clearance = self.bar_clearance
            knots = np.ascontiguousarray(xs[:-1])
            if self._swept is not None and self._swept[0] == hash(knots.tobytes()):
                gaps = self._swept[1]
            else:
                gaps = swept_gap_values(geo, knots, self._swept_step_s, bars, pairs)
            g.append(clearance - gaps)
        return g[1] if len(g) == 2 else np.concatenate(g, axis=1)

    def rollout(self, x0, h, x_nom, u_nom, k, K, Kh, h_nom):
        N = self.num_steps
        xs, us = np.empty((N + 1, 10)), np.empty((N, 2))
        ok = self._kernels.rollout(self._c, self.pinned, np.asarray(x0, float), float(h), x_nom, u_nom, k, K,
                                   Kh, float(h_nom), self.input_lower, self.input_upper, xs, us)
        return xs, us, ok

    def linearize(self, xs, us, h):
        N = us.shape[0]
        A, B, Fh = np.empty((N, 10, 10)), np.empty((N, 10, 2)), np.empty((N, 10))
        if not self._kernels.linearize(self._c, self.pinned, xs, us, float(h), A, B, Fh):
            A[:] = np.nan  # a knot's M is not positive definite: the backward pass rejects the step
        return A, B, Fh

    def terminal(self, x) -> TerminalTerms:
        if self.catch_bar is None:
            z1, z2 = np.zeros(0), np.zeros((0, 10))
            return TerminalTerms(0.0, np.zeros(10), np.zeros((10, 10)), z1, z2, z1, z2)
        pos = hand_right(self.prm, x[:5]) - np.asarray(self.catch_bar)
        Jp = np.zeros((2, 10))
        Jp[:, :5] = hand_right_jacobian(self.prm, x[:5])
        vel, Jv = hand_velocity(self.prm, x)
        w = self.catch_speed_weight
        speed2 = float(vel @ vel)
        return TerminalTerms(w * speed2, 2 * w * Jv.T @ vel, 2 * w * Jv.T @ Jv, pos, Jp,
                             np.array([speed2 - self.max_catch_speed_mps**2]), (2 * Jv.T @ vel)[None, :])

    def reset(self, x):
        if self.event == "catch":
            return catch_jacobian(self.prm, np.ascontiguousarray(x), SWAP)
        return np.array(x, float), np.eye(10)

    def reset_state(self, x):
        if self.event == "catch":
            return catch_kernel(self.prm, np.ascontiguousarray(x), SWAP)
        return np.array(x, float)


__all__ = ["RobotPhase", "hand_velocity"]
