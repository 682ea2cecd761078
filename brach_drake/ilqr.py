"""A generic iterative LQR (iLQR) solver for discrete dynamics and a quadratic cost.

It knows a :class:`DiscreteDynamics` (batched ``step`` and all-knot ``linearize``, and optionally a compiled
``closed_loop_rollout``) and a :class:`QuadraticCost`, not robots. The per-knot passes that do not call the
dynamics (the Riccati backward pass with the box QP, the cost) are compiled with numba (``cache=True``:
compiled once per machine, loaded by later processes); the solver loop is Python.

The update is the plain iLQR of Li & Todorov (2004), as described in the paper (Sec. IV-B):
``u_{j+1} = u_j + alpha k_j + K_j (x_{j+1} - x_j)``, plus the safeguards that make iLQR dependable:

* W. Li, E. Todorov, "Iterative linear quadratic regulator design for nonlinear biological movement
  systems", ICINCO 2004.
* Y. Tassa, T. Erez, E. Todorov, "Synthesis and stabilization of complex behaviors through online
  trajectory optimization", IROS 2012 (regularization, value update, line search).
* Y. Tassa, N. Mansard, E. Todorov, "Control-limited differential dynamic programming", ICRA 2014
  (box-constrained backward pass).

Rules, in short:

* Regularization (Tassa 2012, Sec. II-F): the value Hessian is regularized, ``Quu~ = luu + B^T (Vxx' +
  mu I) B`` and ``Qux~ = B^T (Vxx' + mu I) A``; the gains use ``Quu~, Qux~``, the value update uses the
  unregularized ``Quu, Qux``. Schedule with ``delta0`` (default 2): on a non-PD ``Quu~`` (the backward
  pass is repeated) or a rejected line search, ``delta = max(delta0, delta * delta0)``,
  ``mu = max(mu_min, mu * delta)``; on an accepted step ``delta = min(1 / delta0, delta / delta0)``,
  ``mu = mu * delta`` if that is ``>= mu_min`` else 0. ``mu > mu_max`` ends the solve (not converged).
* Line search: all candidate step sizes ``alpha`` are rolled out at once (one batched rollout; optionally
  one at a time; one at a time through ``closed_loop_rollout`` when the dynamics has it). Expected change
  ``dV(alpha) = alpha dV1 + alpha^2 dV2`` with ``dV1 = sum k^T Qu`` and ``dV2 = sum k^T Quu k / 2``; the
  largest ``alpha`` with a finite rollout and
  ``(J - J_alpha) / (-dV(alpha)) > c1`` (``c1 = 1e-4``) is accepted. If the expected reduction is not
  positive, ``sign(J - J_alpha)`` replaces the ratio. Each rollout clamps its controls to the box after
  applying ``alpha k + K (x_alpha - x_nominal)``.
* Convergence (the paper's rule): after an accepted step, ``|J_old - J_new| / max(|J_old|, tiny) <
  tolerance``. Also converged: no step is accepted and the full-step expected reduction ``-dV(1)`` is
  below ``tolerance * max(|J|, tiny)`` (a stationary point; the paper's rule would see no change), and:
  the backward pass at a new iterate (mu not raised in it, no rejection since the last accepted step)
  predicts a full-step reduction ``-dV(1) < tolerance * max(|J|, tiny)`` (no further step could pass the
  paper's rule by more; an LQ problem then converges in one iteration, an optimal start in zero).
  Otherwise the solve ends at ``max_iterations`` (not converged).
* Control limits (Tassa 2014): per knot, ``min_du Qu^T du + du^T Quu~ du / 2`` s.t. ``u_min <= u + du <=
  u_max`` is solved by a small projected-Newton QP (warm-started from the clamped unconstrained step);
  the rows of ``K`` of the directions clamped at its solution are zero, the free rows are
  ``-Quu~_ff^{-1} Qux~_f``.

Non-finite values never leave the solver: rejected rollouts are discarded, non-finite derivatives end the
solve, and the returned ``x, u`` are always the last finite accepted iterate. The returned ``k, K`` are
from a backward pass at the returned ``x, u`` (one extra linearization and backward pass after the last
accepted step), except when the solve ends because that was impossible (non-finite derivatives,
``mu > mu_max``): then they are from the last successful backward pass.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numba import njit

logger = logging.getLogger("brach_drake.ilqr")

_TINY = np.finfo(float).tiny


# ----------------------------------------------------------------------------------------------------------
# Validation helpers
# ----------------------------------------------------------------------------------------------------------


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _float_array(name: str, value, shape: tuple[int, ...] | None = None,
                 ndim: int | None = None) -> np.ndarray:
    """A finite float copy of ``value``; ValueError naming ``name`` if the shape or values are wrong."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric array, got {type(value).__name__}: {exc}") from exc
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return a


def _symmetric_matrix(name: str, value, size: int | None, definite: bool) -> np.ndarray:
    a = _float_array(name, value, ndim=2)
    if a.shape[0] != a.shape[1] or (size is not None and a.shape[0] != size):
        want = f"({size}, {size})" if size is not None else "square"
        raise ValueError(f"{name} must be {want}, got shape {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{name} must not be empty")
    scale = max(1.0, float(np.abs(a).max()))
    if np.abs(a - a.T).max() > 1e-10 * scale:
        raise ValueError(f"{name} must be symmetric (max |{name} - {name}^T| = {np.abs(a - a.T).max():.3g})")
    a = 0.5 * (a + a.T)
    eig_min = float(np.linalg.eigvalsh(a).min())
    if definite and eig_min <= 0.0:
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {eig_min:.3g})")
    if not definite and eig_min < -1e-10 * scale:
        raise ValueError(f"{name} must be positive semidefinite (smallest eigenvalue {eig_min:.3g})")
    return a


# ----------------------------------------------------------------------------------------------------------
# Public types
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class QuadraticCost:
    """Quadratic tracking cost (``scale`` = ``running_scale``)::

        J = (x_N - x_goal)^T Qf (x_N - x_goal)
            + scale * sum_{i=0}^{N-1} [(x_i - x_ref)^T Q (x_i - x_ref) + u_i^T R u_i]

    No factor 1/2 anywhere. Inputs are validated (shapes, symmetry, Q, Qf PSD, R PD, finite) and stored as
    read-only float copies; ``x_ref`` defaults to zeros; ``running_scale`` (e.g. dt) must be > 0.
    """

    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray
    x_goal: np.ndarray
    x_ref: np.ndarray | None = None
    running_scale: float = 1.0

    def __post_init__(self) -> None:
        Q = _symmetric_matrix("Q", self.Q, None, definite=False)
        n = Q.shape[0]
        R = _symmetric_matrix("R", self.R, None, definite=True)
        Qf = _symmetric_matrix("Qf", self.Qf, n, definite=False)
        x_goal = _float_array("x_goal", self.x_goal, shape=(n,))
        x_ref = np.zeros(n) if self.x_ref is None else _float_array("x_ref", self.x_ref, shape=(n,))
        try:
            scale = float(self.running_scale)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"running_scale must be a positive float, got {self.running_scale!r}") from exc
        if not (np.isfinite(scale) and scale > 0.0):
            raise ValueError(f"running_scale must be finite and > 0, got {scale}")
        for name, value in (("Q", Q), ("R", R), ("Qf", Qf), ("x_goal", x_goal), ("x_ref", x_ref)):
            object.__setattr__(self, name, _readonly(value))
        object.__setattr__(self, "running_scale", scale)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.Q.shape[0]

    @property
    def m(self) -> int:
        """Control dimension."""
        return self.R.shape[0]

    def total(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Cost of ``x (..., N+1, n)``, ``u (..., N, m)`` -> ``(...)``, batched over the leading axes."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.ndim < 2 or x.shape[-1] != self.n:
            raise ValueError(f"x must have shape (..., N+1, {self.n}), got {x.shape}")
        if u.ndim < 2 or u.shape[-1] != self.m or u.shape[-2] != x.shape[-2] - 1:
            raise ValueError(f"u must have shape (..., N, {self.m}) with N = {x.shape[-2] - 1}, "
                             f"got {u.shape}")
        ex = x[..., :-1, :] - self.x_ref
        running = np.sum((ex @ self.Q) * ex, axis=(-2, -1)) + np.sum((u @ self.R) * u, axis=(-2, -1))
        eN = x[..., -1, :] - self.x_goal
        return np.asarray(np.sum((eN @ self.Qf) * eN, axis=-1) + self.running_scale * running)


@runtime_checkable
class DiscreteDynamics(Protocol):
    """x_{i+1} = step(x_i, u_i, i). ``step`` must not modify its inputs.

    Optional: ``closed_loop_rollout(x0, x_nom, u_nom, k, K, alpha, u_min, u_max) -> (x (N+1, n), u (N, m),
    finite)``, the line search's rollout u_i = clamp(u_nom_i + alpha k_i + K_i (x_i - x_nom_i)) in compiled
    code (``u_min``/``u_max`` None without a box; ``finite`` False as soon as a state is not finite). The
    solver uses it instead of its own rollout through ``step`` when the dynamics has it.
    """

    n: int
    m: int

    def step(self, x: np.ndarray, u: np.ndarray, i: int) -> np.ndarray:
        """Batched: x (B, n), u (B, m) -> (B, n); knot index i for time-varying systems."""
        ...

    def linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All knots: x (N, n), u (N, m) -> A (N, n, n) = d step/dx, B (N, n, m) = d step/du."""
        ...


def _default_alphas() -> tuple[float, ...]:
    return tuple(float(a) for a in 10.0 ** np.linspace(0, -3, 11))


@dataclass(frozen=True, eq=False)
class IlqrOptions:
    """Solver options (validated on construction; ValueError says what is wrong and what is allowed).

    ``u_min``/``u_max`` are (m,) box limits (entries may be -inf/+inf) or None. ``mu_*`` and
    ``mu_delta0`` set the regularization schedule, ``line_search_alphas`` the candidate step sizes (tried
    largest first), ``line_search_c1`` the acceptance threshold of the actual/expected reduction ratio.
    ``batch_line_search=False`` rolls out one alpha at a time (backtracking) instead of all at once, for
    dynamics whose batched step is not cheaper than B single steps.
    """

    max_iterations: int = 100
    tolerance: float = 1e-4
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    mu_init: float = 1e-6
    mu_min: float = 1e-8
    mu_max: float = 1e10
    mu_delta0: float = 2.0
    line_search_alphas: tuple[float, ...] = _default_alphas()
    line_search_c1: float = 1e-4
    batch_line_search: bool = True

    def __post_init__(self) -> None:
        mi = self.max_iterations
        if isinstance(mi, bool) or not isinstance(mi, (int, np.integer)) or mi < 1:
            raise ValueError(f"max_iterations must be an integer >= 1, got {mi!r}")
        object.__setattr__(self, "max_iterations", int(mi))
        for name in ("tolerance", "mu_init", "mu_min", "mu_max", "mu_delta0", "line_search_c1"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name} must be a float, got {value!r}") from exc
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, value)
        if self.tolerance <= 0.0:
            raise ValueError(f"tolerance must be > 0 (relative change of J), got {self.tolerance}")
        if self.mu_min <= 0.0:
            raise ValueError(f"mu_min must be > 0, got {self.mu_min}")
        if self.mu_max <= self.mu_min:
            raise ValueError(f"mu_max must be > mu_min = {self.mu_min}, got {self.mu_max}")
        if not 0.0 <= self.mu_init <= self.mu_max:
            raise ValueError(f"mu_init must be in [0, mu_max = {self.mu_max}], got {self.mu_init}")
        if self.mu_delta0 <= 1.0:
            raise ValueError(f"mu_delta0 must be > 1, got {self.mu_delta0}")
        if not 0.0 <= self.line_search_c1 < 1.0:
            raise ValueError(f"line_search_c1 must be in [0, 1), got {self.line_search_c1}")
        alphas = np.array(self.line_search_alphas, dtype=float).ravel()
        if alphas.size == 0 or not np.all(np.isfinite(alphas)) or np.any(alphas <= 0.0):
            raise ValueError(f"line_search_alphas must be a non-empty sequence of finite values > 0, "
                             f"got {alphas}")
        object.__setattr__(self, "line_search_alphas", tuple(float(a) for a in np.unique(alphas)[::-1]))
        limits = {}
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if value is None:
                limits[name] = None
                continue
            a = np.array(value, dtype=float)
            if a.ndim != 1 or a.size == 0:
                raise ValueError(f"{name} must be a 1-D array of shape (m,) or None, got shape {a.shape}")
            if np.any(np.isnan(a)):
                raise ValueError(f"{name} must not contain NaN (use -inf/+inf for an unbounded input)")
            limits[name] = a
            object.__setattr__(self, name, _readonly(a))
        lo, hi = limits["u_min"], limits["u_max"]
        if lo is not None and hi is not None:
            if lo.shape != hi.shape:
                raise ValueError(f"u_min and u_max must have the same shape, got {lo.shape} and {hi.shape}")
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                raise ValueError(f"u_min must be <= u_max elementwise; violated at indices {bad.tolist()} "
                                 f"(u_min={lo[bad].tolist()}, u_max={hi[bad].tolist()})")
        if lo is not None and np.any(lo == np.inf):
            raise ValueError("u_min must not be +inf")
        if hi is not None and np.any(hi == -np.inf):
            raise ValueError("u_max must not be -inf")


@dataclass(frozen=True)
class IterationInfo:
    """Progress record of one iteration (one backward pass and one line search).

    ``cost`` is the cost after the iteration (unchanged if the step was rejected), ``alpha`` the accepted
    step size (0.0 if rejected), ``mu`` the regularization used by this iteration's backward pass,
    ``expected_reduction`` = -dV(alpha) (for alpha = 1 if rejected), ``actual_reduction`` = J_old - J_new
    (0.0 if rejected), ``wall_time_s`` the time since the solve started; ``time_*_s`` this iteration's
    split (the linearization is the one its backward pass used, 0 if the trajectory had not changed).
    """

    iteration: int
    cost: float
    alpha: float
    mu: float
    expected_reduction: float
    actual_reduction: float
    accepted: bool
    wall_time_s: float
    time_linearize_s: float
    time_backward_s: float
    time_forward_s: float


@dataclass(frozen=True, eq=False)
class IlqrResult:
    """Result of :func:`solve_ilqr`. Arrays are read-only.

    x (N+1, n), u (N, m): the last accepted (finite) iterate. k (N, m), K (N, m, n): feedforward and
    feedback gains of a backward pass at (x, u) (see the module docstring for the exceptions).
    cost_history: cost of each accepted iterate, starting with the initial rollout's. iterations: number
    of iterations (backward pass + line search), accepted or not. Timing: total wall time and its split
    (time_forward_s includes the initial rollout and every line search).
    """

    x: np.ndarray
    u: np.ndarray
    k: np.ndarray
    K: np.ndarray
    cost_history: list[float]
    iterations: int
    converged: bool
    reason: str
    wall_time_s: float
    time_linearize_s: float
    time_backward_s: float
    time_forward_s: float


# ----------------------------------------------------------------------------------------------------------
# Numerical kernels (numba, compiled once and cached next to this file: see docs/benchmarks.md)
# ----------------------------------------------------------------------------------------------------------


@njit(cache=True)
def _cholesky(H: np.ndarray, idx: np.ndarray, nf: int, L: np.ndarray) -> bool:
    """Cholesky factor of H restricted to the rows/columns idx[:nf] into L[:nf, :nf]; False if that block
    is not positive definite."""
    for a in range(nf):
        for b in range(a + 1):
            s = H[idx[a], idx[b]]
            for t in range(b):
                s -= L[a, t] * L[b, t]
            if a == b:
                if not s > 0.0:
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    return True


@njit(cache=True)
def _cho_solve(L: np.ndarray, nf: int, y: np.ndarray) -> None:
    """y[:nf] <- (L L^T)^-1 y[:nf], in place."""
    for a in range(nf):
        s = y[a]
        for t in range(a):
            s -= L[a, t] * y[t]
        y[a] = s / L[a, a]
    for a in range(nf - 1, -1, -1):
        s = y[a]
        for t in range(a + 1, nf):
            s -= L[t, a] * y[t]
        y[a] = s / L[a, a]


@njit(cache=True)
def _clamped(x: float, grad: float, lower: float, upper: float) -> bool:
    return (x <= lower and grad > 0.0) or (x >= upper and grad < 0.0)


@njit(cache=True)
def _qp_gradient_value(H: np.ndarray, g: np.ndarray, x: np.ndarray, grad: np.ndarray) -> float:
    """grad <- H x + g; returns 0.5 x^T H x + g^T x (= x . (grad + g) / 2)."""
    m = g.size
    for a in range(m):
        s = g[a]
        for b in range(m):
            s += H[a, b] * x[b]
        grad[a] = s
    value = 0.0
    for a in range(m):
        value += x[a] * 0.5 * (grad[a] + g[a])
    return value


@njit(cache=True)
def _box_qp(H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray,
            free: np.ndarray, max_iterations: int = 50) -> None:
    """Projected Newton for min 0.5 x^T H x + g^T x s.t. lower <= x <= upper (Tassa 2014, Alg. 1).

    H must be positive definite and ``x`` feasible; x is overwritten with the solution and ``free`` (bool)
    with the mask of the free dimensions there (clamped = at a bound with the gradient pointing out)."""
    m = g.size
    L = np.empty((m, m))
    idx = np.empty(m, dtype=np.int64)
    grad = np.empty(m)
    search = np.empty(m)
    xc = np.empty(m)
    gc = np.empty(m)
    y = np.empty(m)
    value = _qp_gradient_value(H, g, x, grad)
    for _ in range(max_iterations):
        nf = 0
        for a in range(m):
            if not _clamped(x[a], grad[a], lower[a], upper[a]):
                idx[nf] = a
                nf += 1
        if nf == 0:
            break
        _cholesky(H, idx, nf, L)  # H is positive definite
        for a in range(nf):
            y[a] = grad[idx[a]]
        _cho_solve(L, nf, y)
        search[:] = 0.0
        for a in range(nf):
            search[idx[a]] = -y[a]  # Newton step on the free dims, clamped dims fixed
        sdotg = 0.0
        for a in range(m):
            sdotg += search[a] * grad[a]
        if sdotg > -1e-13 * abs(value):  # the Newton step is ~zero: optimal
            break
        step = 1.0
        while True:  # Armijo backtracking along the projected arc
            for a in range(m):
                xc[a] = min(max(x[a] + step * search[a], lower[a]), upper[a])
            vc = _qp_gradient_value(H, g, xc, gc)
            if vc - value <= 0.1 * step * sdotg:
                break
            step *= 0.6
            if step < 1e-20:
                xc[:] = x
                gc[:] = grad
                vc = value
                break
        improvement = value - vc
        x[:] = xc
        grad[:] = gc
        value = vc
        if improvement <= 1e-14 * abs(value):
            break
    for a in range(m):
        free[a] = not _clamped(x[a], grad[a], lower[a], upper[a])


class _RiccatiCost(NamedTuple):
    """The cost's terms the backward pass reads, fixed for a solve: Q2 = 2 scale Q, R2 = 2 scale R, Qf2 = 2 Qf
    (the Hessians), the references, and the control box [lo, hi] (``box`` False: no box; lo, hi unused).

    A NamedTuple rather than a dataclass: the compiled kernels take it as one typed argument."""

    Q2: np.ndarray
    R2: np.ndarray
    Qf2: np.ndarray
    x_ref: np.ndarray
    x_goal: np.ndarray
    box: bool
    lo: np.ndarray
    hi: np.ndarray


def _riccati_cost(cost: QuadraticCost, lo: np.ndarray | None, hi: np.ndarray | None) -> _RiccatiCost:
    s2 = 2.0 * cost.running_scale
    box = lo is not None
    m = cost.m
    return _RiccatiCost(Q2=s2 * np.array(cost.Q), R2=s2 * np.array(cost.R), Qf2=2.0 * np.array(cost.Qf),
                        x_ref=np.array(cost.x_ref), x_goal=np.array(cost.x_goal), box=box,
                        lo=lo if box else np.zeros(m), hi=hi if box else np.zeros(m))


@njit(cache=True)
def _terminal_value(xN, x_goal, Qf2, ex, Vx, Vxx) -> None:
    """The value at the last knot: Vx = Qf2 (x_N - x_goal), Vxx = Qf2."""
    n = xN.size
    for a in range(n):
        ex[a] = xN[a] - x_goal[a]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += Qf2[a, b] * ex[b]
            Vxx[a, b] = Qf2[a, b]
        Vx[a] = s


@njit(cache=True)
def _box_gains(Hr, Gr, Qu, dlo, dhi, kk, Ki, L, y, fidx, free) -> None:
    """Tassa 2014, at a knot whose unconstrained step kk leaves the box [dlo, dhi] = [lo - u_i, hi - u_i]:
    kk <- the box QP's step; the rows of Ki of the directions clamped there zero, the free rows
    -Quu~_ff^-1 Qux~_f (Hr = Quu~, Gr = Qux~). L, y, fidx, free are scratch."""
    m, n = Ki.shape
    for a in range(m):
        kk[a] = min(max(kk[a], dlo[a]), dhi[a])
    _box_qp(Hr, Qu, dlo, dhi, kk, free)
    nf = 0
    for a in range(m):
        if free[a]:
            fidx[nf] = a
            nf += 1
    for a in range(m):
        for b in range(n):
            Ki[a, b] = 0.0  # rows of the clamped directions are zero
    if nf > 0:  # free rows: -Quu~_ff^-1 Qux~_f
        _cholesky(Hr, fidx, nf, L)
        for b in range(n):
            for a in range(nf):
                y[a] = Gr[fidx[a], b]
            _cho_solve(L, nf, y)
            for a in range(nf):
                Ki[fidx[a], b] = -y[a]


@njit(cache=True)
def _pass_finite(dV1, dV2, Vx, Vxx, k, K) -> bool:
    """The expected change, the value at the first knot and every gain are finite."""
    n = Vx.size
    N, m = k.shape
    s = dV1 + dV2
    for a in range(n):
        s += Vx[a]
        for b in range(n):
            s += Vxx[a, b]
    if not math.isfinite(s):
        return False
    for i in range(N):
        for a in range(m):
            s = k[i, a]
            for b in range(n):
                s += K[i, a, b]
            if not math.isfinite(s):
                return False
    return True


@njit(cache=True)
def _backward_pass(A, B, x, u, mu, c, k, K):
    """Regularized (Tassa 2012, Sec. II-F), box-constrained (Tassa 2014) Riccati backward pass.

    A (N, n, n), B (N, n, m): the dynamics' Jacobians at x (N+1, n), u (N, m); ``c`` the cost's terms and
    the box (:class:`_RiccatiCost`). Fills k (N, m), K (N, m, n). Returns (status, dV1, dV2): status 0 ok,
    1 Quu~ not positive definite at some knot, 2 not finite.

    One tight loop over the knots with its one-knot scratch allocated once per pass: split into compiled
    helpers called at every knot it ran 15-25 % slower (each call counts references of every array argument;
    an allocation-free workspace passed in was slower too). Only the rare clamped knots call a helper.
    """
    N, n, m = B.shape
    Q2, R2, x_ref, box, lo, hi = c.Q2, c.R2, c.x_ref, c.box, c.lo, c.hi
    Vx = np.empty(n)
    Vxx = np.empty((n, n))
    VA = np.empty((n, n))
    VB = np.empty((n, m))
    Qx = np.empty(n)
    Qu = np.empty(m)
    Qxx = np.empty((n, n))
    Quu = np.empty((m, m))
    Qux = np.empty((m, n))
    Hr = np.empty((m, m))  # Quu~
    Gr = np.empty((m, n))  # Qux~
    L = np.empty((m, m))
    idx = np.arange(m)
    fidx = np.empty(m, dtype=np.int64)
    free = np.empty(m, dtype=np.bool_)
    y = np.empty(m)
    kk = np.empty(m)
    dlo = np.empty(m)
    dhi = np.empty(m)
    ex = np.empty(n)
    KtQuu = np.empty((n, m))
    _terminal_value(x[N], c.x_goal, c.Qf2, ex, Vx, Vxx)
    dV1 = 0.0
    dV2 = 0.0
    for i in range(N - 1, -1, -1):
        Ai = A[i]
        Bi = B[i]
        for a in range(n):
            ex[a] = x[i, a] - x_ref[a]
        for a in range(n):
            for b in range(n):
                s = 0.0
                for t in range(n):
                    s += Vxx[a, t] * Ai[t, b]
                VA[a, b] = s
            for b in range(m):
                s = 0.0
                for t in range(n):
                    s += Vxx[a, t] * Bi[t, b]
                VB[a, b] = s
        for a in range(n):  # Qx = lx + A^T Vx, Qxx = lxx + A^T Vxx A (symmetric: upper triangle, mirrored)
            s = 0.0
            for t in range(n):
                s += Q2[a, t] * ex[t] + Ai[t, a] * Vx[t]
            Qx[a] = s
            for b in range(a, n):
                s = Q2[a, b]
                for t in range(n):
                    s += Ai[t, a] * VA[t, b]
                Qxx[a, b] = s
                Qxx[b, a] = s
        for a in range(m):  # Qu = lu + B^T Vx, Quu = luu + B^T Vxx B, Qux = B^T Vxx A, and the mu-regularized
            s = 0.0
            for t in range(m):
                s += R2[a, t] * u[i, t]
            for t in range(n):
                s += Bi[t, a] * Vx[t]
            Qu[a] = s
            for b in range(m):
                s = R2[a, b]
                r = 0.0
                for t in range(n):
                    s += Bi[t, a] * VB[t, b]
                    r += Bi[t, a] * Bi[t, b]
                Quu[a, b] = s
                Hr[a, b] = s + mu * r
            for b in range(n):
                s = 0.0
                r = 0.0
                for t in range(n):
                    s += Bi[t, a] * VA[t, b]
                    r += Bi[t, a] * Ai[t, b]
                Qux[a, b] = s
                Gr[a, b] = s + mu * r
        for a in range(m):  # symmetric by construction up to rounding: use the mean
            for b in range(a):
                h = 0.5 * (Hr[a, b] + Hr[b, a])
                Hr[a, b] = h
                Hr[b, a] = h
        if not _cholesky(Hr, idx, m, L):
            return 1, 0.0, 0.0
        for a in range(m):
            y[a] = Qu[a]
        _cho_solve(L, m, y)
        for a in range(m):
            kk[a] = -y[a]
        Ki = K[i]
        for b in range(n):
            for a in range(m):
                y[a] = Gr[a, b]
            _cho_solve(L, m, y)
            for a in range(m):
                Ki[a, b] = -y[a]
        if box:
            outside = False
            for a in range(m):
                dlo[a] = lo[a] - u[i, a]
                dhi[a] = hi[a] - u[i, a]
                if kk[a] < dlo[a] or kk[a] > dhi[a]:
                    outside = True
            if outside:
                _box_gains(Hr, Gr, Qu, dlo, dhi, kk, Ki, L, y, fidx, free)
        for a in range(m):
            k[i, a] = kk[a]
        # Expected change (unregularized Quu): dV1 = sum k^T Qu, dV2 = sum k^T Quu k / 2.
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += Quu[a, b] * kk[b]
            dV1 += kk[a] * Qu[a]
            dV2 += 0.5 * kk[a] * s
        # Value update with the unregularized Q (Tassa 2012, eq. 11):
        # Vx = Qx + K^T Quu k + K^T Qu + Qux^T k, Vxx = Qxx + K^T Quu K + K^T Qux + Qux^T K.
        for a in range(n):
            for b in range(m):
                s = 0.0
                for t in range(m):
                    s += Ki[t, a] * Quu[t, b]
                KtQuu[a, b] = s
        for a in range(n):
            s = Qx[a]
            for t in range(m):
                s += KtQuu[a, t] * kk[t] + Ki[t, a] * Qu[t] + Qux[t, a] * kk[t]
            Vx[a] = s
            for b in range(a, n):  # symmetric: the upper triangle, mirrored
                s = Qxx[a, b]
                for t in range(m):
                    s += KtQuu[a, t] * Ki[t, b] + Ki[t, a] * Qux[t, b] + Qux[t, a] * Ki[t, b]
                Vxx[a, b] = s
                Vxx[b, a] = s
    if not _pass_finite(dV1, dV2, Vx, Vxx, k, K):
        return 2, dV1, dV2
    return 0, dV1, dV2


@njit(cache=True)
def _cost(x, u, Q, R, Qf, x_ref, x_goal, scale):
    """J of one trajectory x (N+1, n), u (N, m) (the formula of :class:`QuadraticCost`)."""
    N, m = u.shape
    n = x.shape[1]
    e = np.empty(n)
    running = 0.0
    for i in range(N):
        for a in range(n):
            e[a] = x[i, a] - x_ref[a]
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += Q[a, b] * e[b]
            running += e[a] * s
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += R[a, b] * u[i, b]
            running += u[i, a] * s
    for a in range(n):
        e[a] = x[N, a] - x_goal[a]
    terminal = 0.0
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += Qf[a, b] * e[b]
        terminal += e[a] * s
    return terminal + scale * running


# ----------------------------------------------------------------------------------------------------------
# Rollouts and line search
# ----------------------------------------------------------------------------------------------------------


def _rollout_open_loop(dynamics, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x (N+1, n) of u (N, m) from x0, with B = 1 steps; checks the shape ``step`` returns."""
    N = u.shape[0]
    n = x0.size
    x = np.empty((N + 1, n))
    x[0] = x0
    for i in range(N):
        xn = np.asarray(dynamics.step(x[i:i + 1], u[i:i + 1], i), dtype=float)
        if i == 0 and xn.shape != (1, n):
            raise ValueError(f"dynamics.step must return shape (B, n) = (1, {n}) for x (1, {n}) and "
                             f"u (1, {u.shape[1]}), got {xn.shape}")
        x[i + 1] = xn[0]
    return x


def _rollout_closed_loop(dynamics, x0, x_nom, u_nom, k, K, alphas, lo, hi):
    """Roll out u = clamp(u_nom + alpha k + K (x - x_nom)) for all alphas at once with ``dynamics.step``
    (the path of dynamics without a compiled ``closed_loop_rollout``).

    Returns x (L, N+1, n), u (L, N, m) (views of (N+1, L, n) buffers)."""
    N, m = u_nom.shape
    n = x0.size
    L = alphas.size
    xs = np.empty((N + 1, L, n))
    us = np.empty((N, L, m))
    xs[0] = x0
    KT = np.ascontiguousarray(K.transpose(0, 2, 1))
    ak = alphas[None, :, None] * k[:, None, :]  # (N, L, m)
    ak += u_nom[:, None, :]
    box = lo is not None
    for i in range(N):
        ui = us[i]
        (xs[i] - x_nom[i]).dot(KT[i], out=ui)
        ui += ak[i]
        if box:
            np.maximum(ui, lo, out=ui)
            np.minimum(ui, hi, out=ui)
        xs[i + 1] = dynamics.step(xs[i], ui, i)
    return xs.transpose(1, 0, 2), us.transpose(1, 0, 2)


def _rollouts(dynamics, x0, x, u, k, K, alphas, batch, lo, hi):
    """Yields (alpha, x_alpha or None if not finite, u_alpha), largest alpha first: one compiled rollout at a
    time if the dynamics has ``closed_loop_rollout``, else ``dynamics.step`` batched over all alphas (or one
    alpha at a time without ``batch``)."""
    compiled = getattr(dynamics, "closed_loop_rollout", None)
    if compiled is not None:
        for a in alphas.tolist():
            xa, ua, finite = compiled(x0, x, u, k, K, a, lo, hi)
            yield a, (xa if finite else None), ua
        return
    for group in ([alphas] if batch else [alphas[j:j + 1] for j in range(alphas.size)]):
        with np.errstate(all="ignore"):
            xs, us = _rollout_closed_loop(dynamics, x0, x, u, k, K, group, lo, hi)
        for j, a in enumerate(group.tolist()):
            finite = bool(np.isfinite(xs[j]).all() and np.isfinite(us[j]).all())
            yield a, (np.array(xs[j]) if finite else None), np.array(us[j])


def _line_search(dynamics, cost_terms, x0, x, u, J, k, K, dV1, dV2, alphas, c1, batch, lo, hi):
    """Returns (index of the accepted alpha or -1, x_new, u_new, J_new, number of finite rollouts, number of
    rollouts). Accepted: the largest alpha with a finite rollout and actual / expected reduction > c1."""
    n_finite = 0
    n_tried = 0
    for a, xa, ua in _rollouts(dynamics, x0, x, u, k, K, alphas, batch, lo, hi):
        n_tried += 1
        if xa is None:
            continue
        Ja = _cost(xa, ua, *cost_terms)
        if not math.isfinite(Ja):
            continue
        n_finite += 1
        expected = -(a * dV1 + a * a * dV2)
        actual = J - Ja
        ratio = actual / expected if expected > 0.0 else float(np.sign(actual))
        if ratio > c1:
            return n_tried - 1, xa, ua, Ja, n_finite, n_tried
    return -1, None, None, None, n_finite, n_tried


# ----------------------------------------------------------------------------------------------------------
# Solver
# ----------------------------------------------------------------------------------------------------------


def _check_dimension(dynamics, name: str) -> int:
    value = getattr(dynamics, name, None)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"dynamics.{name} must be a positive integer, got {value!r}")
    return int(value)


def _checked_inputs(dynamics, cost, x0, u_init, options, callback):
    """(x0, u, lo, hi): validated copies, u clamped to the box; lo = hi = None without a finite box."""
    for method in ("step", "linearize"):
        if not callable(getattr(dynamics, method, None)):
            raise ValueError(f"dynamics must have a callable {method}() (see DiscreteDynamics)")
    n = _check_dimension(dynamics, "n")
    m = _check_dimension(dynamics, "m")
    if not isinstance(cost, QuadraticCost):
        raise ValueError(f"cost must be a QuadraticCost, got {type(cost).__name__}")
    if cost.n != n or cost.m != m:
        raise ValueError(f"cost is for n = {cost.n}, m = {cost.m} (Q, R shapes) but dynamics has "
                         f"n = {n}, m = {m}")
    if not isinstance(options, IlqrOptions):
        raise ValueError(f"options must be an IlqrOptions, got {type(options).__name__}")
    if callback is not None and not callable(callback):
        raise ValueError("callback must be callable or None")
    x0 = _float_array("x0", x0, shape=(n,))
    u = _float_array("u_init", u_init, ndim=2)
    if u.shape[0] < 1 or u.shape[1] != m:
        raise ValueError(f"u_init must have shape (N, {m}) with N >= 1, got {u.shape}")
    if options.u_min is None and options.u_max is None:
        return x0, u, None, None
    for name in ("u_min", "u_max"):
        value = getattr(options, name)
        if value is not None and value.shape != (m,):
            raise ValueError(f"options.{name} must have shape ({m},) (dynamics.m), got {value.shape}")
    lo = np.full(m, -np.inf) if options.u_min is None else np.array(options.u_min)
    hi = np.full(m, np.inf) if options.u_max is None else np.array(options.u_max)
    if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        return x0, u, None, None
    return x0, np.minimum(np.maximum(u, lo), hi), lo, hi


def _initial_rollout(dynamics, x0, u, lo, hi, cost_terms) -> tuple[np.ndarray, float]:
    """(x, J) of u from x0; ValueError if the rollout is not finite."""
    N, m = u.shape
    n = x0.size
    compiled = getattr(dynamics, "closed_loop_rollout", None)
    if compiled is not None:
        x, _, finite = compiled(x0, np.zeros((N + 1, n)), u, np.zeros((N, m)), np.zeros((N, m, n)), 0.0,
                                lo, hi)
        if x.shape != (N + 1, n):
            raise ValueError(f"dynamics.closed_loop_rollout must return x of shape ({N + 1}, {n}), "
                             f"got {x.shape}")
    else:
        with np.errstate(all="ignore"):
            x = _rollout_open_loop(dynamics, x0, u)
        finite = bool(np.isfinite(x).all())
    J = _cost(x, u, *cost_terms) if finite else math.inf
    if not (finite and math.isfinite(J)):
        bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
        where = f"first non-finite state at knot {int(bad[0])}" if bad.size else f"cost = {J}"
        raise ValueError(f"the initial rollout of u_init from x0 is not finite ({where}); "
                         "give an initial guess whose rollout stays finite")
    return x, J


class _Regularization:
    """The schedule of mu (Tassa 2012, Sec. II-F; the module docstring): :meth:`increase` on a non-PD Quu~ or
    a rejected line search, :meth:`decrease` on an accepted step; :attr:`exceeded` once mu > mu_max."""

    def __init__(self, options: IlqrOptions):
        self.mu, self.delta = options.mu_init, 1.0
        self._delta0, self._mu_min, self.mu_max = options.mu_delta0, options.mu_min, options.mu_max

    def increase(self) -> None:
        self.delta = max(self._delta0, self.delta * self._delta0)
        self.mu = max(self._mu_min, self.mu * self.delta)

    def decrease(self) -> None:
        self.delta = min(1.0 / self._delta0, self.delta / self._delta0)
        self.mu = self.mu * self.delta if self.mu * self.delta >= self._mu_min else 0.0

    @property
    def exceeded(self) -> bool:
        return self.mu > self.mu_max


class _Linearizer:
    """dynamics.linearize at a trajectory, checked, with its time (total and since the last :meth:`lap`)."""

    def __init__(self, dynamics, N: int, n: int, m: int):
        self._dynamics, self._shape = dynamics, (N, n, m)
        self.total_s = self._since_lap_s = 0.0

    def __call__(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(A, B) at (x, u), C-contiguous, or None if not finite."""
        N, n, m = self._shape
        t0 = time.perf_counter()
        A, B = self._dynamics.linearize(x[:-1], u)
        A = np.ascontiguousarray(A, dtype=float)
        B = np.ascontiguousarray(B, dtype=float)
        if A.shape != (N, n, n) or B.shape != (N, n, m):
            raise ValueError(f"dynamics.linearize must return A ({N}, {n}, {n}) and B ({N}, {n}, {m}), "
                             f"got {A.shape} and {B.shape}")
        # One sum is the fast test; only a finite overflow of the sum needs the elementwise one.
        finite = bool(np.isfinite(A.sum() + B.sum())) or bool(np.isfinite(A).all() and np.isfinite(B).all())
        dt = time.perf_counter() - t0
        self.total_s += dt
        self._since_lap_s += dt
        return (A, B) if finite else None

    def lap(self) -> float:
        """The linearization time since the last lap."""
        t, self._since_lap_s = self._since_lap_s, 0.0
        return t


def _regularized_backward_pass(lin, x, u, reg: _Regularization, c: _RiccatiCost):
    """The backward pass, raising mu until Quu~ is positive definite or mu > mu_max.

    Returns (status, dV1, dV2, mu_raised, k, K): status of :func:`_backward_pass`, gains valid if 0."""
    (N, m), n = u.shape, x.shape[1]
    k, K = np.empty((N, m)), np.empty((N, m, n))
    mu_raised = False
    while True:
        status, dV1, dV2 = _backward_pass(lin[0], lin[1], x, u, reg.mu, c, k, K)
        if status == 0:
            return status, dV1, dV2, mu_raised, k, K
        mu_raised = True
        reg.increase()
        if reg.exceeded:
            return status, dV1, dV2, mu_raised, k, K


def _rejected(reg: _Regularization, rejections: int, n_finite: int, n_tried: int, expected: float, J: float,
              tol: float) -> tuple[bool, str]:
    """After the rejected line search number ``rejections`` in a row: mu raised, and (converged, reason), the
    reason empty if the solve goes on."""
    reg.increase()
    # Stationary: right after an accepted step (mu not yet inflated by rejections) the model predicts less
    # than the tolerance and no finite rollout improves.
    if rejections == 1 and n_finite == n_tried and expected <= tol * max(abs(J), _TINY):
        return True, (f"converged: no line-search step lowered the cost and the expected reduction "
                      f"{expected:.3g} is below tolerance * |J|")
    if reg.exceeded:
        cause = ("every line-search rollout was non-finite" if n_finite == 0
                 else "no line-search step decreased the cost enough")
        return False, f"regularization mu exceeded mu_max ({reg.mu_max:g}): {cause}"
    return False, ""


def solve_ilqr(dynamics: DiscreteDynamics, cost: QuadraticCost, x0: np.ndarray, u_init: np.ndarray,
               options: IlqrOptions = IlqrOptions(),  # noqa: B008  (frozen, immutable)
               callback: Callable[[IterationInfo], bool | None] | None = None) -> IlqrResult:
    """Minimize ``cost`` over u (N, m) for x_{i+1} = dynamics.step(x_i, u_i, i) from ``x0``, starting at
    ``u_init`` (clamped to the control box if there is one).

    ``callback(IterationInfo)`` is called after every iteration; returning a true value stops the solve
    (reason "stopped by callback"). Each iteration is also logged at INFO on ``brach_drake.ilqr``.
    Raises ValueError for invalid inputs and for a non-finite initial rollout; any later failure ends
    with ``converged=False`` and a reason.
    """
    t_start = time.perf_counter()
    x0, u, lo, hi = _checked_inputs(dynamics, cost, x0, u_init, options, callback)
    (N, m), n = u.shape, x0.size
    cost_terms = (np.array(cost.Q), np.array(cost.R), np.array(cost.Qf), np.array(cost.x_ref),
                  np.array(cost.x_goal), cost.running_scale)
    x, J = _initial_rollout(dynamics, x0, u, lo, hi, cost_terms)
    t_fwd = time.perf_counter() - t_start  # the initial rollout counts as forward time
    riccati = _riccati_cost(cost, lo, hi)
    linearize = _Linearizer(dynamics, N, n, m)
    reg = _Regularization(options)
    alphas, tol = np.array(options.line_search_alphas), options.tolerance
    t_bwd = 0.0
    history = [J]
    k, K = np.zeros((N, m)), np.zeros((N, m, n))
    iteration = rejections = 0  # rejections: consecutive rejected line searches
    converged, reason = False, ""
    pending: tuple[bool, str] | None = None  # decided outcome, waiting for the gains at the final iterate

    lin = linearize(x, u)
    if lin is None:
        reason = "non-finite derivatives (A or B) from dynamics.linearize at the initial trajectory"
    while lin is not None:
        t0 = time.perf_counter()
        status, dV1, dV2, mu_raised, k_pass, K_pass = _regularized_backward_pass(lin, x, u, reg, riccati)
        dt_bwd = time.perf_counter() - t0
        t_bwd += dt_bwd
        if status != 0:
            converged, reason = pending if pending is not None else (
                False, f"regularization mu exceeded mu_max ({options.mu_max:g}): Quu~ not positive definite "
                       "(or the backward pass not finite)")
            break
        k, K = k_pass, K_pass
        if pending is not None:
            converged, reason = pending
            break
        # Stationary: at a new iterate (mu not inflated) the full step is predicted to lower J by less than
        # the tolerance, so no further iteration could pass the paper's rule by more.
        if rejections == 0 and not mu_raised and -(dV1 + dV2) < tol * max(abs(J), _TINY):
            converged = True
            reason = (f"converged: expected reduction {-(dV1 + dV2):.3g} of the next step is below "
                      f"tolerance * |J| = {tol * abs(J):.3g}")
            break
        if iteration >= options.max_iterations:
            reason = f"max_iterations ({options.max_iterations}) reached"
            break

        iteration += 1
        mu_used = reg.mu
        t0 = time.perf_counter()
        j, x_new, u_new, J_new, n_finite, n_tried = _line_search(
            dynamics, cost_terms, x0, x, u, J, k, K, dV1, dV2, alphas, options.line_search_c1,
            options.batch_line_search, lo, hi)
        dt_fwd = time.perf_counter() - t0
        t_fwd += dt_fwd
        t_lin_used = linearize.lap()
        if j >= 0:
            alpha = float(alphas[j])
            expected = -(alpha * dV1 + alpha * alpha * dV2)
            actual = J - J_new
            rel = abs(actual) / max(abs(J), _TINY)
            x, u, J = x_new, u_new, J_new
            history.append(J)
            rejections = 0
            reg.decrease()
            if rel < tol:
                pending = (True, f"converged: relative cost change {rel:.3g} < tolerance {tol:g}")
            lin = linearize(x, u)
            if lin is None:
                reason = (f"non-finite derivatives (A or B) from dynamics.linearize at the iterate "
                          f"accepted in iteration {iteration}")
        else:
            alpha, actual, expected = 0.0, 0.0, -(dV1 + dV2)
            rejections += 1
            converged, reason = _rejected(reg, rejections, n_finite, n_tried, expected, J, tol)

        info = IterationInfo(iteration=iteration, cost=J, alpha=alpha, mu=mu_used,
                             expected_reduction=expected, actual_reduction=actual, accepted=j >= 0,
                             wall_time_s=time.perf_counter() - t_start, time_linearize_s=t_lin_used,
                             time_backward_s=dt_bwd, time_forward_s=dt_fwd)
        if logger.isEnabledFor(logging.INFO):
            logger.info("iter %3d  cost %.6e  alpha %.3g  mu %.2e  expected %.3e  actual %.3e  %s  %.4f s",
                        iteration, J, alpha, mu_used, expected, actual, "accepted" if j >= 0 else "rejected",
                        info.wall_time_s)
        if callback is not None and callback(info) and not reason and pending is None:
            pending = (False, "stopped by callback")
        if reason:
            break

    wall = time.perf_counter() - t_start
    logger.info("iLQR finished after %d iterations: %s (cost %.6e, %.3f s)", iteration, reason, J, wall)
    return IlqrResult(x=_readonly(x), u=_readonly(u), k=_readonly(k), K=_readonly(K), cost_history=history,
                      iterations=iteration, converged=converged, reason=reason, wall_time_s=wall,
                      time_linearize_s=linearize.total_s, time_backward_s=t_bwd, time_forward_s=t_fwd)
