"""The swing model's dynamics and their exact Jacobians, compiled from Drake's symbolic engine.

The MultibodyPlant is converted to ``symbolic.Expression``; M(q), h(q, v) = C(q, v) + G(q) and their partial
derivatives (dM/dq, dh/dq, dh/dv) are turned into straight-line code with common subexpressions shared, and
compiled by numba together with the per-knot kernels of :mod:`brach_drake.swing_kernels` (Euler step,
closed-loop rollout, linearization). Nothing is approximated: the derivatives are Drake's symbolic
derivatives of Drake's own dynamics, checked against the AutoDiffXd path in the tests.

Compilation is cached across processes. The design's numeric constants are not written into the code: they
are the vector ``c`` passed to every kernel, so all designs whose expressions have the same structure (all
generic ones) share one generated module. The module is written once to the cache directory (below) under
the hash of its text; numba caches its machine code next to it (``__pycache__``; if that is not writable,
numba's own fallback or ``NUMBA_CACHE_DIR``). Cache directory: ``$BRACH_DRAKE_CACHE_DIR`` if set, else
``brach_drake/__pycache__/generated`` next to this file if writable, else ``$XDG_CACHE_HOME/brach_drake``
(default ``~/.cache/brach_drake``), else the system temporary directory.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym

from .model import make_swing_plant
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
_UPPER = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
_KERNELS = Path(__file__).with_name("swing_kernels.py")
_ARGS = "c, q0, q1, q2, v0, v1, v2"


class _CodeWriter:
    """Emits one assignment per distinct subexpression (common subexpression elimination).

    Numeric constants other than 0 and +-1 become slots ``c[k]`` of the design's constant vector (one slot
    per distinct value), so that the code depends only on the structure of the expressions."""

    def __init__(self, names: dict[sym.Variable, str], constants: dict[float, int]):
        self.names = {v.get_id(): n for v, n in names.items()}
        self.constants = constants
        self.lines: list[str] = []
        self.memo: dict[str, str] = {}  # code of a node (over its children's names) -> its name

    def constant(self, value: float) -> str:
        if value in (0.0, 1.0, -1.0):
            return repr(float(value))
        slot = self.constants.setdefault(float(value), len(self.constants))
        return f"c[{slot}]"

    def emit(self, e: sym.Expression) -> str:
        kind = e.get_kind()
        if kind == sym.ExpressionKind.Constant:
            return self.constant(float(e.Evaluate()))
        if kind == sym.ExpressionKind.Var:
            return self.names[next(iter(e.GetVariables())).get_id()]
        _, args = e.Unapply()
        if kind == sym.ExpressionKind.Add:  # a constant term (dropped if 0) and the other terms
            terms = [self._arg(a) for a in args if not _is_constant(a, 0.0)]
            code = " + ".join(terms) if terms else "0.0"
        elif kind == sym.ExpressionKind.Mul:  # a constant factor (dropped if 1, a sign if -1) and the others
            sign = "-" if any(_is_constant(a, -1.0) for a in args) else ""
            factors = [self._arg(a) for a in args if not (_is_constant(a, 1.0) or _is_constant(a, -1.0))]
            code = f"{sign}({' * '.join(factors)})" if sign else " * ".join(factors)
        elif kind == sym.ExpressionKind.Div:
            code = f"{self._arg(args[0])} / {self._arg(args[1])}"
        elif kind == sym.ExpressionKind.Pow:
            base = self._arg(args[0])
            exponent = _constant_value(args[1])
            if exponent == 2.0:
                code = f"{base} * {base}"
            elif exponent is not None:
                code = f"{base} ** {exponent!r}"  # the exponent is structure, not a design constant
            else:
                code = f"{base} ** {self._arg(args[1])}"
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
            return self.constant(float(a))
        if isinstance(a, sym.Variable):
            return self.names[a.get_id()]
        return self.emit(a)


def _constant_value(a) -> float | None:
    if isinstance(a, (float, int)):
        return float(a)
    if isinstance(a, sym.Expression) and a.get_kind() == sym.ExpressionKind.Constant:
        return float(a.Evaluate())
    return None


def _is_constant(a, value: float) -> bool:
    return _constant_value(a) == value


def generate_source(params: RobotParams) -> tuple[str, np.ndarray]:
    """(module text, constants c): the generated ``mass_and_bias``/``derivatives`` code of the swing model
    of ``params`` followed by the kernels of ``swing_kernels.py``."""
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
    constants: dict[float, int] = {}

    w = _CodeWriter(names, constants)
    outs = [w.emit(M[i, j]) for i, j in _UPPER] + [w.emit(h[i]) for i in range(3)]
    mass_and_bias = (f"@njit(cache=True)\ndef mass_and_bias({_ARGS}):\n" + "\n".join(w.lines)
                     + f"\n    return ({', '.join(outs)})\n")

    w = _CodeWriter(names, constants)
    outs = [w.emit(M[i, j]) for i, j in _UPPER] + [w.emit(h[i]) for i in range(3)]
    outs += [w.emit(M[i, j].Differentiate(q[k])) for k in range(3) for i, j in _UPPER]
    outs += [w.emit(h[i].Differentiate(q[k])) for i in range(3) for k in range(3)]
    outs += [w.emit(h[i].Differentiate(v[k])) for i in range(3) for k in range(3)]
    derivatives = (f"@njit(cache=True)\ndef derivatives({_ARGS}, d):\n" + "\n".join(w.lines) + "\n"
                   + "\n".join(f"    d[{j}] = {o}" for j, o in enumerate(outs)) + "\n")

    header = ("# Generated by brach_drake.symbolic_dynamics from Drake's symbolic swing model; do not edit.\n"
              "from math import acos, asin, atan, cos, exp, log, sin, sqrt, tan  # noqa: F401\n\n"
              "from numba import njit\n\n\n")
    text = header + mass_and_bias + "\n\n" + derivatives + "\n\n" + _KERNELS.read_text()
    c = np.zeros(max(len(constants), 1))
    for value, slot in constants.items():
        c[slot] = value
    return text, c


def cache_directory() -> Path:
    """Where generated modules are written (see the module docstring); created if missing."""
    env = os.environ.get("BRACH_DRAKE_CACHE_DIR")
    candidates = [Path(env)] if env else []
    candidates += [Path(__file__).parent / "__pycache__" / "generated",
                   Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "brach_drake",
                   Path(tempfile.gettempdir()) / f"brach_drake-{os.getuid() if hasattr(os, 'getuid') else 0}"]
    for path in candidates:
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise RuntimeError(f"no writable cache directory for compiled swing models among {candidates}; "
                       "set BRACH_DRAKE_CACHE_DIR")


def _load_module(text: str):
    """Import the generated module ``text`` (written once under its hash; an existing file is kept so that
    numba's cache, keyed by the file's time stamp, stays valid)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    name = f"brach_drake_swing_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    directory = cache_directory()
    path = directory / f"{name}.py"
    if not path.is_file():
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=name, suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
            try:
                os.link(tmp, path)  # atomic, and never replaces a file another process wrote first
            except FileExistsError:
                pass
        finally:
            Path(tmp).unlink(missing_ok=True)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[name] = module
    return module


class SymbolicSwingDynamics:
    """Continuous swing dynamics f(x, u), exact Jacobians and the compiled Euler kernels of one design.

    ``kernels`` is the compiled module (shared by designs of the same structure; numba compiles, or loads
    from its cache, each kernel at its first call), ``constants`` the design's constant vector c,
    ``build_time_s`` the time to build the symbolic model and import the module.
    """

    def __init__(self, params: RobotParams):
        t0 = time.perf_counter()
        self.source, self.constants = generate_source(params)
        self.kernels = _load_module(self.source)
        self.build_time_s = time.perf_counter() - t0

    def accelerations(self, q, v, u) -> tuple[float, float, float]:
        """qdd = M^-1 (B u - h) for one state (Cholesky of the 3x3 SPD M)."""
        q0, q1, q2 = (float(a) for a in q)
        v0, v1, v2 = (float(a) for a in v)
        return self.kernels.accelerations(self.constants, q0, q1, q2, v0, v1, v2, float(u[0]), float(u[1]))

    def dynamics(self, x, u) -> np.ndarray:
        """xdot = f(x, u) for one state x = [q, v] (6,) and torques u (2,)."""
        return np.array([x[3], x[4], x[5], *self.accelerations(x[:3], x[3:], u)])

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For states x (N, 6) and torques u (N, 2): f (N, 6), df/dx (N, 6, 6), df/du (N, 6, 2).

        With qdd = M^-1 (B u - h): d qdd/dq_k = -M^-1 (dM/dq_k qdd + dh/dq_k), d qdd/dv = -M^-1 dh/dv,
        d qdd/du = M^-1 B.
        """
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        u = np.ascontiguousarray(np.atleast_2d(u), dtype=float)
        n = x.shape[0]
        f, fx, fu = np.empty((n, 6)), np.empty((n, 6, 6)), np.empty((n, 6, 2))
        self.kernels.jacobians(self.constants, x, u, f, fx, fu)
        return f, fx, fu


@lru_cache(maxsize=32)
def compiled_swing_dynamics(params: RobotParams) -> SymbolicSwingDynamics:
    """The compiled dynamics of ``params``, built once per design (a pure function of the frozen params)."""
    return SymbolicSwingDynamics(params)
