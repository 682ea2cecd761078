"""The swing model's dynamics and their exact Jacobians, compiled from Drake's symbolic engine.

The MultibodyPlant is converted to ``symbolic.Expression``; M(q), h(q, v) = C(q, v) + G(q) and their partial
derivatives (dM/dq, dh/dq, dh/dv) are turned into straight-line Python code with common subexpressions
shared. The same code runs on floats (one knot, ``math`` functions: the iLQR forward pass) and on numpy
arrays (all knots at once: the linearization). Nothing is approximated: the derivatives are Drake's
symbolic derivatives of Drake's own dynamics, checked against the AutoDiffXd path in the tests.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pydrake.symbolic as sym

from .model import B_ACTUATION, make_swing_plant
from .params import RobotParams

_UNARY = {
    sym.ExpressionKind.Sin: "sin",
    sym.ExpressionKind.Cos: "cos",
    sym.ExpressionKind.Tan: "tan",
    sym.ExpressionKind.Sqrt: "sqrt",
    sym.ExpressionKind.Exp: "exp",
    sym.ExpressionKind.Log: "log",
    sym.ExpressionKind.Abs: "abs",
    sym.ExpressionKind.Asin: "asin",
    sym.ExpressionKind.Acos: "acos",
    sym.ExpressionKind.Atan: "atan",
}


class _CodeWriter:
    """Emits one assignment per distinct subexpression (common subexpression elimination)."""

    def __init__(self, names: dict[sym.Variable, str]):
        self.names = {v.get_id(): n for v, n in names.items()}
        self.lines: list[str] = []
        self.memo: dict[str, str] = {}  # code of a node (over its children's names) -> its name

    def emit(self, e: sym.Expression) -> str:
        kind = e.get_kind()
        if kind == sym.ExpressionKind.Constant:
            return repr(float(e.Evaluate()))
        if kind == sym.ExpressionKind.Var:
            return self.names[next(iter(e.GetVariables())).get_id()]
        _, args = e.Unapply()
        if kind == sym.ExpressionKind.Add:
            code = " + ".join(self._arg(a) for a in args)
        elif kind == sym.ExpressionKind.Mul:
            code = " * ".join(self._arg(a) for a in args)
        elif kind == sym.ExpressionKind.Div:
            code = f"{self._arg(args[0])} / {self._arg(args[1])}"
        elif kind == sym.ExpressionKind.Pow:
            code = f"{self._arg(args[0])} ** {self._arg(args[1])}"
        elif kind in _UNARY:
            code = f"{_UNARY[kind]}({self._arg(args[0])})"
        else:
            raise NotImplementedError(f"symbolic expression kind {kind} is not supported by the code writer")
        name = self.memo.get(code)
        if name is None:
            name = self.memo[code] = f"t{len(self.lines)}"
            self.lines.append(f"    {name} = {code}")
        return name

    def _arg(self, a) -> str:
        if isinstance(a, (float, int)):
            return repr(float(a))
        if isinstance(a, sym.Variable):
            return self.names[a.get_id()]
        return self.emit(a)


def _compile(name: str, args: list[str], writer: _CodeWriter, outputs: list[str], namespace: dict):
    src = (
        f"def {name}({', '.join(args)}):\n"
        + "\n".join(writer.lines)
        + f"\n    return ({', '.join(outputs)},)\n"
    )
    scope = dict(namespace)
    exec(compile(src, f"<brach_drake.symbolic_dynamics.{name}>", "exec"), scope)  # noqa: S102
    return scope[name], src


_MATH = {n: getattr(math, n) for n in ("sin", "cos", "tan", "sqrt", "exp", "log", "asin", "acos", "atan")}
_MATH["abs"] = abs
_NUMPY = {n: getattr(np, n) for n in ("sin", "cos", "tan", "sqrt", "exp", "log", "abs")}
_NUMPY.update(asin=np.arcsin, acos=np.arccos, atan=np.arctan)
_UPPER = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


class SymbolicSwingDynamics:
    """Continuous swing dynamics f(x, u) and exact Jacobians, compiled once per :class:`RobotParams`."""

    def __init__(self, params: RobotParams):
        plant = make_swing_plant(params).ToSymbolic()
        context = plant.CreateDefaultContext()
        q = sym.MakeVectorVariable(3, "q")
        v = sym.MakeVectorVariable(3, "v")
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        M = plant.CalcMassMatrix(context)
        C, tau_g = plant.CalcBiasTerm(context), plant.CalcGravityGeneralizedForces(context)
        h = [C[i] - tau_g[i] for i in range(3)]  # C + G of eq. (1)
        names = {**{q[i]: f"q{i}" for i in range(3)}, **{v[i]: f"v{i}" for i in range(3)}}
        args = [f"q{i}" for i in range(3)] + [f"v{i}" for i in range(3)]

        w = _CodeWriter(names)
        outs = [w.emit(M[i, j]) for i, j in _UPPER] + [w.emit(h[i]) for i in range(3)]
        self._mh_scalar, _ = _compile("mass_and_bias", args, w, outs, _MATH)

        w = _CodeWriter(names)
        outs = [w.emit(M[i, j]) for i, j in _UPPER] + [w.emit(h[i]) for i in range(3)]
        outs += [w.emit(M[i, j].Differentiate(q[k])) for k in range(3) for i, j in _UPPER]
        outs += [w.emit(h[i].Differentiate(q[k])) for i in range(3) for k in range(3)]
        outs += [w.emit(h[i].Differentiate(v[k])) for i in range(3) for k in range(3)]
        self._derivs_vector, self.source = _compile("derivatives", args, w, outs, _NUMPY)

    def accelerations(self, q, v, u) -> tuple[float, float, float]:
        """qdd = M^-1 (B u - h) for one state, in plain float arithmetic (Cholesky of the 3x3 SPD M)."""
        m00, m01, m02, m11, m12, m22, h0, h1, h2 = self._mh_scalar(*q, *v)
        b0, b1, b2 = -h0, u[0] - h1, u[1] - h2
        l00 = math.sqrt(m00)
        l10 = m01 / l00
        l20 = m02 / l00
        l11 = math.sqrt(m11 - l10 * l10)
        l21 = (m12 - l20 * l10) / l11
        l22 = math.sqrt(m22 - l20 * l20 - l21 * l21)
        y0 = b0 / l00
        y1 = (b1 - l10 * y0) / l11
        y2 = (b2 - l20 * y0 - l21 * y1) / l22
        a2 = y2 / l22
        a1 = (y1 - l21 * a2) / l11
        a0 = (y0 - l10 * a1 - l20 * a2) / l00
        return a0, a1, a2

    def dynamics(self, x, u) -> np.ndarray:
        """xdot = f(x, u) for one state x = [q, v] (6,) and torques u (2,)."""
        return np.array([x[3], x[4], x[5], *self.accelerations(x[:3], x[3:], u)])

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For states x (N, 6) and torques u (N, 2): f (N, 6), df/dx (N, 6, 6), df/du (N, 6, 2).

        With qdd = M^-1 (B u - h): d qdd/dq_k = -M^-1 (dM/dq_k qdd + dh/dq_k), d qdd/dv = -M^-1 dh/dv,
        d qdd/du = M^-1 B.
        """
        x = np.atleast_2d(np.asarray(x, float))
        u = np.atleast_2d(np.asarray(u, float))
        n = x.shape[0]
        vals = self._derivs_vector(*(np.broadcast_to(x[:, i], (n,)) for i in range(6)))
        vals = [np.broadcast_to(np.asarray(a, float), (n,)) for a in vals]
        M = _sym3(vals[0:6], n)
        h = np.stack(vals[6:9], axis=-1)
        dM = np.stack([_sym3(vals[9 + 6 * k : 15 + 6 * k], n) for k in range(3)], axis=1)  # (n, k, 3, 3)
        dh_dq = np.stack(vals[27:36], axis=-1).reshape(n, 3, 3)
        dh_dv = np.stack(vals[36:45], axis=-1).reshape(n, 3, 3)
        Minv = np.linalg.inv(M)
        qdd = np.einsum("nij,nj->ni", Minv, u @ B_ACTUATION.T - h)
        dqdd_dq = -np.einsum("nij,njk->nik", Minv, np.einsum("nkij,nj->nik", dM, qdd) + dh_dq)
        dqdd_dv = -Minv @ dh_dv
        fx = np.zeros((n, 6, 6))
        fx[:, :3, 3:] = np.eye(3)
        fx[:, 3:, :3] = dqdd_dq
        fx[:, 3:, 3:] = dqdd_dv
        fu = np.zeros((n, 6, 2))
        fu[:, 3:, :] = Minv @ B_ACTUATION
        f = np.concatenate([x[:, 3:], qdd], axis=1)
        return f, fx, fu


def _sym3(upper: list[np.ndarray], n: int) -> np.ndarray:
    out = np.empty((n, 3, 3))
    for (i, j), a in zip(_UPPER, upper, strict=True):
        out[:, i, j] = a
        out[:, j, i] = a
    return out


@lru_cache(maxsize=32)
def compiled_swing_dynamics(params: RobotParams) -> SymbolicSwingDynamics:
    """The compiled dynamics of ``params``, built once per design (a pure function of the frozen params)."""
    return SymbolicSwingDynamics(params)
