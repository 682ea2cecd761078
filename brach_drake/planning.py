"""The paper's swing problem (Sec. IV) and the plan it yields.

    min_u  J = (x_N - x*_T)^T Qf (x_N - x*_T) + dt * sum_{i=0}^{N-1} (x_i^T Q x_i + u_i^T R u_i)   (eq. 2)
    s.t.   x_{i+1} = x_i + f(x_i, u_i) dt,  x_0 = [q0, 0]                                           (eq. 3-4)

with N = 300, dt = T / N, T = 2 T_freefall, Q = diag(0, 0, 0, .02, .02, .02), R = diag(.3, .3),
Qf = diag(6400, 6400, 6400, 1e-5, 1e-5, 1e-5), solved by iLQR from zero controls.

Cost convention: the running cost is scaled by dt (a Riemann sum of the integral). Unscaled, the
velocity term alone of any swing that reaches the bar is of order 100, so the paper's final cost of 1.14
would be impossible; scaled, the paper's 2640 (zero control) and 1.14 (optimum) are both reachable. See
``docs/planning.md``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from . import plan_io
from .ilqr import IlqrOptions, IlqrResult, QuadraticCost, solve_ilqr
from .kinematics import hand_position, swing_configurations
from .layout import SWING_STATE
from .model import SwingModel, free_fall_time
from .params import RobotParams
from .plan_checks import check_plan_physics
from .symbolic_dynamics import compiled_swing_dynamics

logger = logging.getLogger(__name__)

PAPER_SWING_TIME_S = 0.66
"""The swing time the paper reports for its robot (Sec. VI-B)."""

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")  # the angles and rates of the swing state x


@dataclass(frozen=True)
class PlanOptions:
    """Options of the swing problem; the defaults are the paper's.

    Attributes:
        duration_s: swing time T; None for the paper's rule T = 2 T_freefall of the model.
        num_steps: N, the number of Euler steps (dt = T / N).
        velocity_weight: the diagonal of Q on the joint rates (Q is zero on the angles).
        torque_weight: the diagonal of R.
        terminal_position_weight: Qf on the angles.
        terminal_velocity_weight: Qf on the rates (the paper's 1e-5; raise it for gentler catches).
        torque_limit_nm: box limit |u| <= limit in the plan, or None for unlimited (the paper's problem).
            Plans for the hardware use ``params.motor.continuous_torque_nm``: the MCU refuses feedforward
            above it.
        max_iterations, tolerance: iLQR stopping rules (relative change of J below ``tolerance``).
        derivatives: "symbolic" (Drake's symbolic derivatives compiled to code, all knots at once) or
            "autodiff" (Drake AutoDiffXd through the plant, knot by knot). Both exact; tested equal.
        discretization: "explicit_euler" (the paper's eq. 3) or "semi_implicit_euler" (same cost, and its
            torques drive the continuous robot to within a few mm of the planned end instead of 1 - 4 cm).
    """

    duration_s: float | None = None
    num_steps: int = 300
    velocity_weight: float = 0.02
    torque_weight: float = 0.3
    terminal_position_weight: float = 6400.0
    terminal_velocity_weight: float = 1e-5
    torque_limit_nm: float | None = None
    max_iterations: int = 100
    tolerance: float = 1e-6
    derivatives: Literal["symbolic", "autodiff"] = "symbolic"
    discretization: Literal["explicit_euler", "semi_implicit_euler"] = "explicit_euler"

    def __post_init__(self) -> None:
        if self.duration_s is not None and not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(
                f"PlanOptions.duration_s = {self.duration_s!r}: must be > 0 s, or None for 2 T_freefall"
            )
        if not isinstance(self.num_steps, (int, np.integer)) or self.num_steps < 2:
            raise ValueError(f"PlanOptions.num_steps = {self.num_steps!r}: must be an integer >= 2")
        for name in ("velocity_weight", "terminal_position_weight", "terminal_velocity_weight"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"PlanOptions.{name} = {getattr(self, name)!r}: must be finite and >= 0")
        if not (np.isfinite(self.torque_weight) and self.torque_weight > 0):
            raise ValueError(
                f"PlanOptions.torque_weight = {self.torque_weight!r}: must be > 0 (R positive definite)"
            )
        if self.torque_limit_nm is not None and not (self.torque_limit_nm > 0):
            raise ValueError(
                f"PlanOptions.torque_limit_nm = {self.torque_limit_nm!r}: must be > 0 N m, or None"
            )
        if self.discretization not in ("explicit_euler", "semi_implicit_euler"):
            raise ValueError(
                f"PlanOptions.discretization = {self.discretization!r}: allowed 'explicit_euler' "
                "(the paper's) or 'semi_implicit_euler'"
            )
        if self.derivatives not in ("symbolic", "autodiff"):
            raise ValueError(
                f"PlanOptions.derivatives = {self.derivatives!r}: allowed 'symbolic' or 'autodiff'"
            )

    @staticmethod
    def from_kwargs(**options) -> PlanOptions:
        known = {f.name for f in fields(PlanOptions)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown plan option(s) {unknown}; allowed: {sorted(known)}")
        return PlanOptions(**options)


class EulerSwingDynamics:
    """The swing model stepped by Euler's method: ``brach_drake.ilqr.DiscreteDynamics``.

    ``scheme="explicit"`` is the paper's x_{i+1} = x_i + f(x_i, u_i) dt (eq. 3); ``scheme="semi_implicit"``
    is the symplectic v_{i+1} = v_i + qdd(x_i, u_i) dt, q_{i+1} = q_i + v_{i+1} dt, which costs the same and
    follows the continuous dynamics an order of magnitude more closely (``docs/planning.md``).

    ``derivatives="symbolic"`` (default): step, linearization and the solver's closed-loop rollout
    (``closed_loop_rollout``) run as compiled code generated from Drake's symbolic model
    (:mod:`brach_drake.symbolic_dynamics`). ``derivatives="autodiff"`` is the reference path: each step
    runs Drake's MultibodyPlant in double and the Jacobians come from AutoDiffXd, knot by knot, with no
    compiled code (the solver then uses its generic rollout through ``step``).
    """

    n = 6
    m = 2

    def __init__(
        self,
        params: RobotParams,
        dt_s: float,
        derivatives: str = "symbolic",
        model: SwingModel | None = None,
        scheme: str = "explicit",
    ):
        if scheme not in ("explicit", "semi_implicit"):
            raise ValueError(
                f"EulerSwingDynamics: scheme = {scheme!r}; allowed 'explicit' or 'semi_implicit'"
            )
        if derivatives not in ("symbolic", "autodiff"):
            raise ValueError(
                f"EulerSwingDynamics: derivatives = {derivatives!r}; allowed 'symbolic' or 'autodiff'"
            )
        self.dt = float(dt_s)
        self.derivatives = derivatives
        self.semi_implicit = scheme == "semi_implicit"
        if derivatives == "symbolic":
            self.symbolic = compiled_swing_dynamics(params)
            self._kernels = self.symbolic.kernels
            self._c = self.symbolic.constants
            self.closed_loop_rollout = self._closed_loop_rollout  # the solver's compiled line search
            self.model = None
        else:
            self.symbolic = None
            self.model = model or SwingModel(params)

    def step(self, x: np.ndarray, u: np.ndarray, i: int = 0) -> np.ndarray:
        """One step for each row of x (B, 6), u (B, 2). A diverging trial row becomes inf/NaN (no error,
        no warning): the solver rejects non-finite rollouts."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        out = np.empty_like(x)
        if self.symbolic is not None:
            self._kernels.step_batch(self._c, self.dt, self.semi_implicit, x, u, out)
            return out
        dt = self.dt
        with np.errstate(all="ignore"):
            for b in range(x.shape[0]):
                try:
                    a = self.model.accelerations(x[b, _Q], x[b, _V], u[b])
                except (RuntimeError, ValueError, np.linalg.LinAlgError):  # a diverged trial state
                    a = np.full(3, np.nan)
                w = x[b, _V] + dt * a
                out[b, _Q] = x[b, _Q] + dt * (w if self.semi_implicit else x[b, _V])
                out[b, _V] = w
        return out

    def linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (N, 6, 6) = d step/dx, B (N, 6, 2) = d step/du at x (N, 6), u (N, 2)."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        N = x.shape[0]
        if self.symbolic is not None:
            A, B = np.empty((N, 6, 6)), np.empty((N, 6, 2))
            self._kernels.linearize(self._c, self.dt, self.semi_implicit, x, u, A, B)
            return A, B
        pairs = [self.model.dynamics_jacobians(xi, ui) for xi, ui in zip(x, u, strict=True)]
        fx = np.array([p[0] for p in pairs]).reshape(N, 6, 6)
        fu = np.array([p[1] for p in pairs]).reshape(N, 6, 2)
        dt = self.dt
        A, B = np.eye(6) + dt * fx, dt * fu
        if self.semi_implicit:  # q+ = q + dt v+: its rows are [I, dt I] + dt (rows of v+)
            A[:, _Q, :] = dt * A[:, _V, :]
            A[:, _Q, _Q] += np.eye(3)
            B[:, _Q, :] = dt * B[:, _V, :]
        return A, B

    def _closed_loop_rollout(self, x0, x_nom, u_nom, k, K, alpha, u_min, u_max):
        """The solver's rollout u_i = clamp(u_nom_i + alpha k_i + K_i (x_i - x_nom_i)), compiled:
        (x (N+1, 6), u (N, 2), finite). ``u_min``/``u_max`` (2,) or None (no box)."""
        N = u_nom.shape[0]
        xs, us = np.empty((N + 1, 6)), np.empty((N, 2))
        box = u_min is not None
        lo = np.ascontiguousarray(u_min, dtype=float) if box else _NO_BOX
        hi = np.ascontiguousarray(u_max, dtype=float) if box else _NO_BOX
        finite = self._kernels.rollout(
            self._c, self.dt, self.semi_implicit, np.ascontiguousarray(x0, dtype=float),
            np.ascontiguousarray(x_nom, dtype=float), np.ascontiguousarray(u_nom, dtype=float),
            np.ascontiguousarray(k, dtype=float), np.ascontiguousarray(K, dtype=float), float(alpha), box,
            lo, hi, xs, us)
        return xs, us, bool(finite)


_NO_BOX = np.zeros(2)


@dataclass(frozen=True, eq=False)
class SwingPlan:
    """An optimal swing: the planned states and torques, gains, and the references the controllers track.

    Times in s, angles in rad, torques in N m, hand positions in m (holding bar at the origin).
    ``u[i]`` is held on [t[i], t[i+1]).
    """

    params: RobotParams
    spacing_m: float
    height_m: float
    previous_bar: tuple[float, float]
    q0: np.ndarray
    qT: np.ndarray
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    K: np.ndarray
    cost_history: np.ndarray
    iterations: int
    converged: bool
    reason: str
    solve_time_s: float
    hand_path: np.ndarray
    options: PlanOptions = field(default_factory=PlanOptions)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def initial_cost(self) -> float:
        """J of the zero-control rollout (the paper's 2640 for its problem)."""
        return float(self.cost_history[0])

    @property
    def final_cost(self) -> float:
        return float(self.cost_history[-1])

    @property
    def target_bar(self) -> np.ndarray:
        return np.array([self.spacing_m, self.height_m])

    @property
    def final_hand_error_m(self) -> float:
        """Distance of the planned swing hand from the target bar at T."""
        return float(np.linalg.norm(self.hand_path[-1] - self.target_bar))

    def accelerations(self) -> np.ndarray:
        """qdd at every knot (N+1, 3) along the plan (the last knot repeats the last torque)."""
        dyn = compiled_swing_dynamics(self.params)
        u_ext = np.vstack([self.u, self.u[-1:]])
        return np.array([dyn.accelerations(x[_Q], x[_V], u) for x, u in zip(self.x, u_ext, strict=True)])

    # -- references for the controllers (the forward pass of u* through the model) -------------
    def q_desired(self) -> PiecewisePolynomial:
        """q_d(t), 3 rows, cubic Hermite through the planned angles with the planned rates as slopes."""
        return PiecewisePolynomial.CubicHermite(self.t, self.x[:, _Q].T, self.x[:, _V].T)

    def v_desired(self) -> PiecewisePolynomial:
        """v_d(t), 3 rows, cubic Hermite through the planned rates with the model's accelerations."""
        return PiecewisePolynomial.CubicHermite(self.t, self.x[:, _V].T, self.accelerations().T)

    def u_desired(self) -> PiecewisePolynomial:
        """u*(t), 2 rows, zero-order hold (the plan's feedforward torque)."""
        return PiecewisePolynomial.ZeroOrderHold(self.t, np.vstack([self.u, self.u[-1:]]).T)

    def hand_references(self) -> tuple[PiecewisePolynomial, PiecewisePolynomial, PiecewisePolynomial]:
        """(p_d, pdot_d, pddot_d) of the swing hand, 2 rows each (world x, z).

        p_d = FK(q_d), pdot_d = J v_d, pddot_d = J qdd_d + Jdot v_d along the plan.
        """
        model = SwingModel(self.params)
        qdd = self.accelerations()
        p = np.array([model.hand_position(x[_Q]) for x in self.x])
        J = np.array([model.hand_jacobian(x[_Q]) for x in self.x])
        pdot = np.einsum("nij,nj->ni", J, self.x[:, _V])
        pddot = np.einsum("nij,nj->ni", J, qdd) + np.array(
            [model.hand_jacobian_dot_times_v(x[_Q], x[_V]) for x in self.x]
        )
        return (
            PiecewisePolynomial.CubicHermite(self.t, p.T, pdot.T),
            PiecewisePolynomial.CubicHermite(self.t, pdot.T, pddot.T),
            PiecewisePolynomial.FirstOrderHold(self.t, pddot.T),
        )

    # -- persistence (brach_drake.plan_io) --------------------------------------------------------
    _ARRAYS = plan_io.ARRAYS

    @property
    def reaches_bar(self) -> bool:
        """Whether the planned swing hand ends within the robot's capture radius of the target bar."""
        return self.final_hand_error_m <= self.params.capture_radius_m

    def save(self, path: str | os.PathLike) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (metadata); each file is replaced atomically."""
        return plan_io.save_plan(self, path)

    @classmethod
    def load(
        cls, path: str | os.PathLike, params: RobotParams | None = None, allow_robot_mismatch: bool = False
    ) -> SwingPlan:
        """Read a plan written by :meth:`save`, checked whole (ValueError naming the file and the problem).

        With ``params``, a plan made for another robot is refused unless ``allow_robot_mismatch``. The plan
        is then checked against the physics of its own robot and bars (:mod:`brach_drake.plan_checks`:
        duration, knots, states, torques, gains, start and end); outside them, a ValueError names the field
        and the allowed range.
        """
        plan = plan_io.load_plan(cls, PlanOptions, path, params, allow_robot_mismatch)
        try:
            check_plan_physics(plan, _free_fall_time)
        except ValueError as exc:
            raise ValueError(
                f"SwingPlan.load: {plan_io.plan_files(path)[0].with_suffix('')} is not a physical plan: {exc}"
            ) from None
        return plan


@lru_cache(maxsize=64)
def _free_fall_time(
    params: RobotParams, spacing: float, height: float, previous_bar: tuple[float, float]
) -> float:
    """T_freefall, simulated once per (design, bars): a pure function of its frozen arguments."""
    return free_fall_time(params, spacing, height, previous_bar)


def swing_cost(params: RobotParams, dt_s: float, x_goal: np.ndarray, options: PlanOptions) -> QuadraticCost:
    """The paper's cost (eq. 2) with the running cost scaled by dt."""
    o = options
    return QuadraticCost(
        Q=np.diag(SWING_STATE.zeros(v=o.velocity_weight)),
        R=np.diag([o.torque_weight] * 2),
        Qf=np.diag(SWING_STATE.zeros(q=o.terminal_position_weight, v=o.terminal_velocity_weight)),
        x_goal=x_goal,
        running_scale=dt_s,
    )


def plan_swing(
    params: RobotParams,
    spacing: float,
    height: float = 0.0,
    previous_bar: tuple[float, float] | None = None,
    callback=None,
    u_init: np.ndarray | None = None,
    **options,
) -> SwingPlan:
    """Solve the paper's swing problem for a swing to the bar ``spacing`` m ahead and ``height`` m up.

    ``options`` are :class:`PlanOptions` fields (e.g. ``duration_s=0.66``,
    ``torque_limit_nm=params.motor.continuous_torque_nm``).
    ``callback`` receives each iteration's :class:`brach_drake.ilqr.IterationInfo`. Raises ValueError for
    a bar out of reach or an invalid option. ``u_init`` (num_steps, 2), N m: the initial torque guess
    (warm start); None starts from zero torque, as the paper does.
    """
    opts = PlanOptions.from_kwargs(**options)
    q0, qT = swing_configurations(params, spacing, height, previous_bar)
    prev = tuple(float(c) for c in (previous_bar if previous_bar is not None else (-spacing, -height)))
    T = (
        opts.duration_s
        if opts.duration_s is not None
        else 2.0 * _free_fall_time(params, float(spacing), float(height), prev)
    )
    N = int(opts.num_steps)
    dt = T / N
    scheme = "semi_implicit" if opts.discretization == "semi_implicit_euler" else "explicit"
    dynamics = EulerSwingDynamics(params, dt, opts.derivatives, scheme=scheme)
    cost = swing_cost(params, dt, SWING_STATE.zeros(q=qT), opts)
    limit = opts.torque_limit_nm
    ilqr_options = IlqrOptions(
        max_iterations=opts.max_iterations,
        tolerance=opts.tolerance,
        u_min=None if limit is None else -np.full(2, limit),
        u_max=None if limit is None else np.full(2, limit),
        batch_line_search=False,
    )
    x0 = SWING_STATE.zeros(q=q0)
    if u_init is not None and np.shape(u_init) != (N, 2):
        raise ValueError(
            f"plan_swing: u_init has shape {np.shape(u_init)}; must be (num_steps, 2) = ({N}, 2)"
        )
    result: IlqrResult = solve_ilqr(
        dynamics, cost, x0, np.zeros((N, 2)) if u_init is None else u_init, ilqr_options, callback
    )
    logger.info(
        "plan_swing: spacing %.3f m, height %.3f m, T %.3f s: J %.4g -> %.4g in %d iterations (%s), %.2f s",
        spacing,
        height,
        T,
        result.cost_history[0],
        result.cost_history[-1],
        result.iterations,
        result.reason,
        result.wall_time_s,
    )
    hand = hand_position(params, result.x[:, _Q].T).T
    return SwingPlan(
        params=params,
        spacing_m=float(spacing),
        height_m=float(height),
        previous_bar=prev,
        q0=q0,
        qT=qT,
        t=np.linspace(0.0, T, N + 1),
        x=np.array(result.x),
        u=np.array(result.u),
        K=np.array(result.K),
        cost_history=np.array(result.cost_history),
        iterations=result.iterations,
        converged=result.converged,
        reason=result.reason,
        solve_time_s=result.wall_time_s,
        hand_path=hand,
        options=opts,
    )
