"""A multi-phase augmented-Lagrangian iLQR (in the style of ALTRO and of Crocoddyl's action + impulse models).

The solver knows a list of :class:`Phase` objects, not robots. A phase is a model: its discrete dynamics
x_{i+1} = f(x_i, u_i, h) over ``num_steps`` steps of length h (a compiled closed-loop ``rollout`` and an
all-knot ``linearize``), its running cost ``effort_weight * h * |u|^2``, a box on u, its duration bounds,
its terminal terms (a cost, equality and inequality constraints at its last knot) and its ``reset`` into the
next phase (x+ = Delta(x-), with the Jacobian). Phase p's step h_p is a decision: the state is augmented
with h (constant along a phase, h_{i+1} = h_i), and the first knot of each phase has one more control
delta that sets it (h_eff = h_in + delta), so the duration N_p h_p is optimized with the torques in one
Riccati sweep (time scaling per phase). The reset carries h into the next phase, whose own delta re-sets it.

The torque box is kept at every knot as in control-limited DDP (Tassa et al. 2014): the rollout clamps u to
the box and the backward pass solves the box QP where the step leaves it
(``ilqr._box_gains``).
(As augmented-Lagrangian terms, the many active box constraints of a leap's bang-bang swing stalled the
solve a few cm short of the bar.) The other constraints (equalities c = 0 at the phases' ends, inequalities
g <= 0: the terminal inequalities, the duration bounds, a phase's ``path_inequality`` at every knot) enter by
the augmented Lagrangian (ALTRO, Jackson, Howell et al. 2019): per constraint a multiplier lambda and one
penalty rho, the inner problem is

    J_A = J + sum_eq (lambda c + rho/2 c^2) + sum_in (max(0, lambda + rho g)^2 - lambda^2) / (2 rho),

solved by iLQR (Gauss-Newton terms rho grad c grad c^T); then lambda <- lambda + rho c (equalities),
lambda <- max(0, lambda + rho g) (inequalities), rho <- rho * ``penalty_scale``, until every violation is
below ``constraint_tolerance``. The backward pass is compiled (numba), the regularization schedule is
:mod:`brach_drake.ilqr`'s.

* B. E. Jackson, T. A. Howell, Z. Manchester, "ALTRO: a fast solver for constrained trajectory
  optimization", IROS 2019.
* C. Mastalli et al., "Crocoddyl: an efficient and versatile framework for multi-contact optimal
  control", ICRA 2020 (action and impulse models).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from .ilqr import IlqrOptions, _box_gains, _cho_solve, _cholesky, _Regularization

_DELTA_REGULARIZATION = 1e-9
"""Cost weight on the step-setting control delta (s^-2 in cost units): keeps Quu positive definite at knots
where delta has no effect (every knot but a phase's first)."""


@dataclass(frozen=True)
class TerminalTerms:
    """A phase's terms at its last knot x_N: cost and its gradient / Gauss-Newton Hessian, equalities c(x) = 0
    and inequalities g(x) <= 0 with their Jacobians."""

    cost: float
    cost_gradient: np.ndarray
    cost_hessian: np.ndarray
    equality: np.ndarray
    equality_jacobian: np.ndarray
    inequality: np.ndarray
    inequality_jacobian: np.ndarray


@runtime_checkable
class Phase(Protocol):
    """One phase of a multi-phase problem (the module docstring)."""

    num_steps: int
    state_size: int
    input_size: int
    effort_weight: float
    input_lower: np.ndarray
    input_upper: np.ndarray
    duration_bounds_s: tuple[float, float]

    def rollout(self, x0, h, x_nom, u_nom, k, K, Kh, h_nom) -> tuple[np.ndarray, np.ndarray, bool]:
        """States (N+1, nx) and inputs (N, nx) under u_i = u_nom_i + k_i + K_i (x_i - x_nom_i) + Kh_i (h -
        h_nom), clamped to the box; False if a state is not finite."""

    def linearize(self, xs, us, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """df/dx (N, nx, nx), df/du (N, nx, nu), df/dh (N, nx) at every knot."""

    def terminal(self, x) -> TerminalTerms:
        """The terms at the phase's last state."""

    def reset(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(x+, dx+/dx-) into the next phase (the last phase's is never called)."""

    def reset_state(self, x) -> np.ndarray:
        """x+ of :meth:`reset` alone (the forward passes need no Jacobian)."""

    def path_inequality(self, xs, us) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inequalities g(x_i, u_i) <= 0 at every knot i < N: g (N, ng), dg/dx (N, ng, nx), dg/du (N, ng, nu)
        (ng = 0 for none)."""

    def path_inequality_value(self, xs, us) -> np.ndarray:
        """g of :meth:`path_inequality` alone (N, ng): what the line search and the multiplier updates
        need, cheaper where the Jacobians are costly."""


@dataclass(frozen=True)
class MultiPhaseOptions:
    """Options of :func:`solve_multiphase`.

    Attributes:
        max_iterations: iLQR iterations in all (over every outer update).
        max_inner_iterations: iLQR iterations between two multiplier updates.
        max_outer_iterations: augmented-Lagrangian updates.
        tolerance: inner convergence, relative change of J_A.
        constraint_tolerance: largest allowed violation (in each constraint's unit).
        penalty_initial, penalty_scale, penalty_max: rho's start, growth per outer update, cap.
        line_search_steps: step sizes 1, 1/2, ... tried.
    """

    max_iterations: int = 400
    max_inner_iterations: int = 40
    max_outer_iterations: int = 20
    tolerance: float = 1e-5
    constraint_tolerance: float = 1e-6
    penalty_initial: float = 1e3
    penalty_scale: float = 10.0
    penalty_max: float = 1e10
    line_search_steps: int = 12

    def __post_init__(self) -> None:
        for name in ("max_iterations", "max_inner_iterations", "max_outer_iterations", "line_search_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"MultiPhaseOptions.{name} = {getattr(self, name)!r}: must be >= 1")
        for name in ("tolerance", "constraint_tolerance", "penalty_initial", "penalty_max"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"MultiPhaseOptions.{name} = {getattr(self, name)!r}: must be > 0")
        if not self.penalty_scale > 1:
            raise ValueError(f"MultiPhaseOptions.penalty_scale = {self.penalty_scale!r}: must be > 1")


@dataclass(frozen=True)
class Multipliers:
    """The augmented Lagrangian's state at a solution, to warm-start a neighbouring problem with the same
    phases (primal and dual): per phase the multipliers of its terminal equalities and inequalities, its
    duration bounds and its path inequalities (N, ng), and the penalty rho."""

    equality: list[np.ndarray]
    inequality: list[np.ndarray]
    duration: list[np.ndarray]
    path: list[np.ndarray]
    penalty: float


@dataclass(frozen=True)
class MultiPhaseResult:
    """The solution: per phase states (N+1, nx), inputs (N, nu) and step h (s); the cost J (without the
    augmented-Lagrangian terms), the largest violations, the counts and the wall time (s)."""

    xs: list[np.ndarray]
    us: list[np.ndarray]
    steps_s: np.ndarray
    cost: float
    max_equality_violation: float
    max_inequality_violation: float
    iterations: int
    outer_iterations: int
    converged: bool
    message: str
    solve_time_s: float
    history: list[float] = field(default_factory=list)
    multipliers: Multipliers | None = None

    @property
    def durations_s(self) -> np.ndarray:
        return np.array([h * u.shape[0] for h, u in zip(self.steps_s, self.us, strict=True)])


@njit(cache=True)
def _phase_backward(A, B, lx, lu, lxx, luu, lux, Vx, Vxx, mu, dlo, dhi, k, K):
    """Riccati sweep of one phase from the value (Vx, Vxx) at its end; Tassa's regularization
    Quu~ = luu + B^T (Vxx + mu I) B and, where the step leaves the box [dlo, dhi] (N, m), Tassa's box QP
    (``ilqr._box_gains``). Returns (ok, Vx_0, Vxx_0, dV1, dV2); k, K are written in place. Loops over the
    small matrices into preallocated scratch (no allocation per knot)."""
    N, n, m = B.shape
    dV1 = 0.0
    dV2 = 0.0
    L = np.zeros((m, m))
    idx = np.arange(m)
    y = np.empty(m)
    fidx = np.empty(m, dtype=np.int64)
    free = np.empty(m, dtype=np.bool_)
    vx, vxx = Vx.copy(), Vxx.copy()
    Qx, Qu = np.empty(n), np.empty(m)
    VA, VB = np.empty((n, n)), np.empty((n, m))
    Qxx, Quu, Qux = np.empty((n, n)), np.empty((m, m)), np.empty((m, n))
    Quu_r, Qux_r = np.empty((m, m)), np.empty((m, n))
    KQ = np.empty((m, n))  # Quu K + Qux
    for i in range(N - 1, -1, -1):
        Ai, Bi = A[i], B[i]
        for r in range(n):
            for c in range(n):
                acc = 0.0
                for t in range(n):
                    acc += vxx[r, t] * Ai[t, c]
                VA[r, c] = acc
            for c in range(m):
                acc = 0.0
                for t in range(n):
                    acc += vxx[r, t] * Bi[t, c]
                VB[r, c] = acc
        for r in range(n):
            acc = lx[i, r]
            for t in range(n):
                acc += Ai[t, r] * vx[t]
            Qx[r] = acc
            for c in range(r, n):
                acc = lxx[i, r, c]
                for t in range(n):
                    acc += Ai[t, r] * VA[t, c]
                Qxx[r, c] = acc
        for r in range(n):
            for c in range(r):
                Qxx[r, c] = Qxx[c, r]
        for a in range(m):
            acc = lu[i, a]
            for t in range(n):
                acc += Bi[t, a] * vx[t]
            Qu[a] = acc
            for b in range(m):
                acc = luu[i, a, b]
                reg = 0.0
                for t in range(n):
                    acc += Bi[t, a] * VB[t, b]
                    reg += Bi[t, a] * Bi[t, b]
                Quu[a, b] = acc
                Quu_r[a, b] = acc + mu * reg
            for c in range(n):
                acc = lux[i, a, c]
                reg = 0.0
                for t in range(n):
                    acc += Bi[t, a] * VA[t, c]
                    reg += Bi[t, a] * Ai[t, c]
                Qux[a, c] = acc
                Qux_r[a, c] = acc + mu * reg
        if not _cholesky(Quu_r, idx, m, L):
            return False, vx, vxx, 0.0, 0.0
        for a in range(m):
            y[a] = -Qu[a]
        _cho_solve(L, m, y)
        for a in range(m):
            k[i, a] = y[a]
        for c in range(n):
            for a in range(m):
                y[a] = -Qux_r[a, c]
            _cho_solve(L, m, y)
            for a in range(m):
                K[i, a, c] = y[a]
        outside = False
        for a in range(m):
            if k[i, a] < dlo[i, a] or k[i, a] > dhi[i, a]:
                outside = True
        if outside:
            _box_gains(Quu_r, Qux_r, Qu, dlo[i], dhi[i], k[i], K[i], L, y, fidx, free)
        ki, Ki = k[i], K[i]
        # V_x = Q_x + K^T (Quu k + Qu) + Qux^T k;  V_xx = Q_xx + K^T Quu K + K^T Qux + Qux^T K
        for a in range(m):
            acc = 0.0
            for b in range(m):
                acc += Quu[a, b] * ki[b]
            dV1 += ki[a] * Qu[a]
            dV2 += 0.5 * ki[a] * acc
            y[a] = acc + Qu[a]
            for c in range(n):
                acc = Qux[a, c]
                for b in range(m):
                    acc += Quu[a, b] * Ki[b, c]
                KQ[a, c] = acc
        for r in range(n):
            acc = Qx[r]
            for a in range(m):
                acc += Ki[a, r] * y[a] + Qux[a, r] * ki[a]
            vx[r] = acc
            for c in range(r, n):
                acc = Qxx[r, c]
                for a in range(m):
                    acc += Ki[a, r] * KQ[a, c] + Qux[a, r] * Ki[a, c]
                vxx[r, c] = acc
        for r in range(n):
            for c in range(r):
                vxx[r, c] = vxx[c, r]
    return True, vx, vxx, dV1, dV2


def _al_inequality(g, lam, rho):
    """The augmented-Lagrangian value and multiplier estimate max(0, lambda + rho g) of inequalities."""
    mu = np.maximum(0.0, lam + rho * g)
    return float(np.sum(mu**2 - lam**2) / (2.0 * rho)), mu


class _Problem:
    """The nominal trajectory, the multipliers and the passes (one solve)."""

    def __init__(self, phases: list[Phase], x0: np.ndarray, h0: float):
        self.phases, self.x0, self.h0 = phases, x0, h0
        self.nx, self.nu = phases[0].state_size, phases[0].input_size
        self.lam_eq: list[np.ndarray | None] = [None] * len(phases)
        self.lam_in: list[np.ndarray | None] = [None] * len(phases)
        self.lam_dur = [np.zeros(2) for _ in phases]
        self.lam_path = []
        for p in phases:
            g = p.path_inequality_value(np.zeros((p.num_steps + 1, p.state_size)),
                                        np.zeros((p.num_steps, p.input_size)))
            self.lam_path.append(np.zeros(g.shape))
        self.rho = 1.0

    # -- evaluation -------------------------------------------------------------------------------
    def _box(self, p: Phase, u: np.ndarray) -> np.ndarray:
        return np.hstack([u - p.input_upper, p.input_lower - u])

    def _duration(self, p: Phase, h: float) -> np.ndarray:
        lo, hi = p.duration_bounds_s
        return np.array([p.num_steps * h - hi, lo - p.num_steps * h])

    def evaluate(self, xs, us, hs):
        """(J_A, J, terminal terms per phase)."""
        J, JA, terms = 0.0, 0.0, []
        for j, p in enumerate(self.phases):
            effort = p.effort_weight * hs[j] * float(np.sum(us[j] ** 2))
            t = p.terminal(xs[j][-1])
            terms.append(t)
            J += effort + t.cost
            JA += effort + t.cost
            JA += _al_inequality(self._duration(p, hs[j]), self.lam_dur[j], self.rho)[0]
            JA += _al_inequality(p.path_inequality_value(xs[j], us[j]), self.lam_path[j], self.rho)[0]
            if self.lam_eq[j] is None:
                self.lam_eq[j] = np.zeros(t.equality.size)
                self.lam_in[j] = np.zeros(t.inequality.size)
            c = t.equality
            JA += float(self.lam_eq[j] @ c + 0.5 * self.rho * c @ c)
            JA += _al_inequality(t.inequality, self.lam_in[j], self.rho)[0]
        return JA, J, terms

    def rollout(self, nominal, gains, alpha):
        """Closed-loop rollout around ``nominal`` (xs, us, hs) with ``gains`` (k, K per phase) and step
        ``alpha``; None if not finite."""
        xs_n, us_n, hs_n = nominal
        nx, nu = self.nx, self.nu
        x, h_in, h_in_nom = self.x0, self.h0, self.h0
        xs, us, hs = [], [], []
        for j, p in enumerate(self.phases):
            k, K = gains[j]
            dx0 = np.r_[x - xs_n[j][0], h_in - h_in_nom]
            ddelta = alpha * k[0, nu] + K[0, nu] @ dx0
            h = hs_n[j] + (h_in - h_in_nom) + ddelta
            Kh = np.ascontiguousarray(K[:, :nu, nx])
            ka = alpha * k[:, :nu]
            ka[0] += Kh[0] * ((h_in - h_in_nom) - (h - hs_n[j]))
            xj, uj, ok = p.rollout(x, h, xs_n[j], us_n[j], ka, np.ascontiguousarray(K[:, :nu, :nx]), Kh,
                                   hs_n[j])
            if not ok or not np.isfinite(h) or h <= 0:
                return None
            xs.append(xj)
            us.append(uj)
            hs.append(h)
            if j < len(self.phases) - 1:
                x = p.reset_state(xj[-1])
                h_in, h_in_nom = h, hs_n[j]
        return xs, us, np.array(hs)

    # -- backward pass -----------------------------------------------------------------------------
    def backward(self, xs, us, hs, terms, mu, gains):
        nx, nu = self.nx, self.nu
        n, m = nx + 1, nu + 1
        Vx, Vxx = np.zeros(n), np.zeros((n, n))
        dV1 = dV2 = 0.0
        for j in range(len(self.phases) - 1, -1, -1):
            p, h, u, t = self.phases[j], hs[j], us[j], terms[j]
            N, w, rho = p.num_steps, p.effort_weight, self.rho
            if j < len(self.phases) - 1:  # through the reset into phase j + 1 (h carried over)
                R = np.eye(n)
                R[:nx, :nx] = self.phases[j].reset(xs[j][-1])[1]
                Vx, Vxx = R.T @ Vx, R.T @ Vxx @ R
            # terminal terms at x_N (Gauss-Newton)
            Vx = Vx.copy()
            Vxx = Vxx.copy()
            Vx[:nx] += t.cost_gradient
            Vxx[:nx, :nx] += t.cost_hessian
            if t.equality.size:
                Ce = t.equality_jacobian
                Vx[:nx] += Ce.T @ (self.lam_eq[j] + rho * t.equality)
                Vxx[:nx, :nx] += rho * Ce.T @ Ce
            if t.inequality.size:
                mu_in = np.maximum(0.0, self.lam_in[j] + rho * t.inequality)
                Ci = t.inequality_jacobian
                Vx[:nx] += Ci.T @ mu_in
                active = mu_in > 0
                Vxx[:nx, :nx] += rho * Ci[active].T @ Ci[active]
            mu_d = np.maximum(0.0, self.lam_dur[j] + rho * self._duration(p, h))
            Vx[nx] += N * (mu_d[0] - mu_d[1])
            Vxx[nx, nx] += rho * N**2 * float(np.sum(mu_d > 0))
            # running terms
            A, B, Fh = p.linearize(xs[j], u, h)
            At = np.zeros((N, n, n))
            At[:, :nx, :nx] = A
            At[:, :nx, nx] = Fh
            At[:, nx, nx] = 1.0
            Bt = np.zeros((N, n, m))
            Bt[:, :nx, :nu] = B
            Bt[0, :nx, nu] = Fh[0]
            Bt[0, nx, nu] = 1.0
            usq = np.sum(u**2, axis=1)
            lx = np.zeros((N, n))
            lx[:, nx] = w * usq
            lu = np.zeros((N, m))
            lu[:, :nu] = 2 * w * h * u
            lu[0, nu] = w * usq[0]
            luu = np.zeros((N, m, m))
            luu[:, np.arange(nu), np.arange(nu)] = 2 * w * h
            luu[:, nu, nu] = _DELTA_REGULARIZATION
            luu[0, :nu, nu] = luu[0, nu, :nu] = 2 * w * u[0]
            lux = np.zeros((N, m, n))
            lux[:, :nu, nx] = 2 * w * u
            lxx = np.zeros((N, n, n))
            g, gx, gu = p.path_inequality(xs[j], u)
            if g.shape[1]:
                mu_p = np.maximum(0.0, self.lam_path[j] + rho * g)
                lx[:, :nx] += np.einsum("ig,igx->ix", mu_p, gx)
                lu[:, :nu] += np.einsum("ig,igu->iu", mu_p, gu)
                act = (mu_p > 0)[:, :, None]
                gxa, gua = gx * act, gu * act
                lxx[:, :nx, :nx] += rho * np.einsum("igx,igy->ixy", gxa, gxa)
                luu[:, :nu, :nu] += rho * np.einsum("igu,igv->iuv", gua, gua)
                lux[:, :nu, :nx] += rho * np.einsum("igu,igx->iux", gua, gxa)
            dlo = np.full((N, m), -np.inf)
            dhi = np.full((N, m), np.inf)
            dlo[:, :nu] = p.input_lower - u
            dhi[:, :nu] = p.input_upper - u
            k, K = np.zeros((N, m)), np.zeros((N, m, n))
            ok, Vx, Vxx, d1, d2 = _phase_backward(At, Bt, lx, lu, lxx, luu, lux, Vx, Vxx, mu, dlo, dhi, k, K)
            if not ok:
                return False, 0.0, 0.0
            gains[j] = (k, K)
            dV1 += d1
            dV2 += d2
        return True, dV1, dV2

    # -- multipliers -------------------------------------------------------------------------------
    def violations(self, xs, us, hs, terms) -> tuple[float, float]:
        eq = max((float(np.max(np.abs(t.equality))) for t in terms if t.equality.size), default=0.0)
        ineq = 0.0
        for j, p in enumerate(self.phases):
            ineq = max(ineq, float(np.max(self._box(p, us[j]))), float(np.max(self._duration(p, hs[j]))))
            g = p.path_inequality_value(xs[j], us[j])
            if g.size:
                ineq = max(ineq, float(np.max(g)))
            if terms[j].inequality.size:
                ineq = max(ineq, float(np.max(terms[j].inequality)))
        return eq, max(ineq, 0.0)

    def update_multipliers(self, xs, us, hs, terms) -> None:
        rho = self.rho
        for j, p in enumerate(self.phases):
            self.lam_path[j] = np.maximum(0.0, self.lam_path[j] + rho * p.path_inequality_value(xs[j], us[j]))
            self.lam_dur[j] = np.maximum(0.0, self.lam_dur[j] + rho * self._duration(p, hs[j]))
            self.lam_eq[j] = self.lam_eq[j] + rho * terms[j].equality
            self.lam_in[j] = np.maximum(0.0, self.lam_in[j] + rho * terms[j].inequality)


def solve_multiphase(phases: list[Phase], x0, u_init: list[np.ndarray], durations_s,
                     options: MultiPhaseOptions | None = None,
                     multipliers: Multipliers | None = None) -> MultiPhaseResult:
    """Solve the multi-phase problem from ``x0`` with initial inputs ``u_init`` (per phase (N, nu)) and
    durations (s, per phase); see the module docstring. ``multipliers`` (a neighbouring solution's
    ``result.multipliers``) start the augmented Lagrangian from its multipliers and penalty instead of zero
    and ``penalty_initial``."""
    options = options or MultiPhaseOptions()
    if not phases:
        raise ValueError("solve_multiphase: phases is empty; need at least one phase")
    durations_s = np.asarray(durations_s, float)
    if durations_s.shape != (len(phases),) or not np.all(durations_s > 0):
        raise ValueError(f"solve_multiphase: durations_s = {durations_s!r}: need one duration > 0 per phase")
    for j, (p, u) in enumerate(zip(phases, u_init, strict=True)):
        if np.shape(u) != (p.num_steps, p.input_size):
            raise ValueError(f"solve_multiphase: u_init[{j}] has shape {np.shape(u)}, expected "
                             f"({p.num_steps}, {p.input_size})")
    start = time.perf_counter()
    hs = durations_s / np.array([p.num_steps for p in phases])
    prob = _Problem(phases, np.asarray(x0, float), float(hs[0]))
    prob.rho = options.penalty_initial
    if multipliers is not None:
        shapes = [m.shape for m in multipliers.path]
        if len(multipliers.path) != len(phases) or shapes != [m.shape for m in prob.lam_path]:
            raise ValueError(f"solve_multiphase: multipliers.path shapes {shapes} do not fit the phases "
                             f"{[m.shape for m in prob.lam_path]}")
        prob.lam_eq = [np.array(m, float) for m in multipliers.equality]
        prob.lam_in = [np.array(m, float) for m in multipliers.inequality]
        prob.lam_dur = [np.array(m, float) for m in multipliers.duration]
        prob.lam_path = [np.array(m, float) for m in multipliers.path]
        prob.rho = float(multipliers.penalty)
    zero = [(np.zeros((p.num_steps, prob.nu + 1)), np.zeros((p.num_steps, prob.nu + 1, prob.nx + 1)))
            for p in phases]
    # open-loop initial rollout: the nominal is the initial guess itself
    xs_g = [np.zeros((p.num_steps + 1, prob.nx)) for p in phases]
    nominal = (xs_g, [np.array(u, float) for u in u_init], hs)
    first = prob.rollout(nominal, zero, 0.0)
    if first is None:
        raise ValueError("solve_multiphase: the initial guess's rollout is not finite")
    x, u, hs = first
    JA, J, terms = prob.evaluate(x, u, hs)
    reg = _Regularization(IlqrOptions())
    gains = list(zero)
    alphas = 0.5 ** np.arange(options.line_search_steps)
    iterations, outer, history = 0, 0, [J]
    message = "max_iterations"
    converged = False
    while iterations < options.max_iterations:
        inner_done, inner = False, 0
        while iterations < options.max_iterations and inner < options.max_inner_iterations and not inner_done:
            iterations += 1
            inner += 1
            ok, dV1, dV2 = prob.backward(x, u, hs, terms, reg.mu, gains)
            if not ok:
                reg.increase()
                if reg.exceeded:
                    break
                continue
            if -dV1 < options.tolerance * max(abs(JA), 1e-12):
                inner_done = True
                break
            accepted = False
            for a in alphas:
                cand = prob.rollout((x, u, hs), gains, a)
                if cand is None:
                    continue
                JA_c, J_c, terms_c = prob.evaluate(*cand)
                expected = -(a * dV1 + a * a * dV2)
                if JA - JA_c > 1e-4 * expected or (expected <= 0 and JA_c < JA):
                    accepted = True
                    break
            if not accepted:
                reg.increase()
                if reg.exceeded:
                    break
                continue
            reg.decrease()
            change = abs(JA - JA_c) / max(abs(JA), 1e-12)
            (x, u, hs), JA, J, terms = cand, JA_c, J_c, terms_c
            history.append(J)
            if change < options.tolerance:
                inner_done = True
        if reg.exceeded:
            message = "regularization exceeded mu_max"
            break
        outer += 1
        eq, ineq = prob.violations(x, u, hs, terms)
        if eq < options.constraint_tolerance and ineq < options.constraint_tolerance and inner_done:
            converged, message = True, "converged"
            break
        if outer >= options.max_outer_iterations:
            message = "max_outer_iterations"
            break
        prob.update_multipliers(x, u, hs, terms)
        prob.rho = min(prob.rho * options.penalty_scale, options.penalty_max)
        reg = _Regularization(IlqrOptions())
        JA, J, terms = prob.evaluate(x, u, hs)
    eq, ineq = prob.violations(x, u, hs, terms)
    duals = Multipliers([m.copy() for m in prob.lam_eq], [m.copy() for m in prob.lam_in],
                        [m.copy() for m in prob.lam_dur], [m.copy() for m in prob.lam_path], prob.rho)
    return MultiPhaseResult(x, u, np.asarray(hs), J, eq, ineq, iterations, outer, converged, message,
                            time.perf_counter() - start, history, duals)


__all__ = ["Phase", "TerminalTerms", "MultiPhaseOptions", "Multipliers", "MultiPhaseResult",
           "solve_multiphase"]
