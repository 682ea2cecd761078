"""The swing model's and the free robot's dynamics and their exact Jacobians, compiled from Drake's symbolic
engine.

The MultibodyPlant is converted to ``symbolic.Expression``; M(q), h(q, v) = C(q, v) + G(q) and their partial
derivatives (dM/dq, dh/dq, dh/dv) are turned into straight-line code with common subexpressions shared, and
compiled by numba together with the per-knot kernels of :mod:`brach_drake.swing_kernels` (Euler step,
closed-loop rollout, linearization). Nothing is approximated: the derivatives are Drake's symbolic
derivatives of Drake's own dynamics, checked against the AutoDiffXd path in the tests. The free robot
(:func:`symbolic_free_model`, the ladder plant's coordinates [x, z, q1, q2, q3]) is generated the same way,
followed by the kernels of :mod:`brach_drake.free_kernels` (the multi-phase planner's RK4 step pinned or in
flight, its rollout and its exact Jacobians), checked against the closed-form Lagrangian of
:mod:`brach_drake.hybrid.flight` in the tests.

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
import importlib.metadata
import importlib.util
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
from pydrake.multibody.plant import MultibodyPlant

from .layout import SWING_STATE
from .model import make_swing_plant
from .params import Ladder, RobotParams

_UNARY = {
    sym.ExpressionKind.Sin: "sin",
    sym.ExpressionKind.Cos: "cos",
    sym.ExpressionKind.Sqrt: "sqrt",
    sym.ExpressionKind.Exp: "exp",
    sym.ExpressionKind.Log: "log",
}
_UPPER = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
_KERNELS = Path(__file__).with_name("swing_kernels.py")
_CONTROL_KERNELS = Path(__file__).parent / "control" / "kernels.py"
_FREE_KERNELS = Path(__file__).with_name("free_kernels.py")
_GENERATOR_INPUTS = {
    "swing": ("symbolic_dynamics.py", "swing_kernels.py", "control/kernels.py", "model.py", "sdf.py",
              "params.py"),
    "free": ("symbolic_dynamics.py", "free_kernels.py", "traverse/plant.py", "sdf.py", "params.py"),
}


_STRUCTURAL = (0.0, 1.0, -1.0)  # constants written as literals (they are structure, not design numbers)


@dataclass(frozen=True, eq=False)
class _Node:
    """A node of a Drake expression in canonical form: ``shape`` identifies its structure with the design's
    constants left out, and the arguments of + and * are sorted by it, so that designs whose expressions
    differ only in their constants give the same code."""

    kind: str  # "const", "var", "add", "mul", "div", "pow" or a function name
    value: float | str | None
    args: tuple[_Node, ...]
    shape: str
    values: tuple[float, ...]  # the design's constants in the subtree, in canonical order


def _node(e) -> _Node:
    """The canonical tree of ``e`` (an Expression, a Variable or a float)."""
    if isinstance(e, (float, int)):
        return _constant_node(float(e))
    if isinstance(e, sym.Variable):
        return _Node("var", e.get_name(), (), f"v:{e.get_name()}", ())
    kind = e.get_kind()
    if kind == sym.ExpressionKind.Constant:
        return _constant_node(float(e.Evaluate()))
    if kind == sym.ExpressionKind.Var:
        return _node(next(iter(e.GetVariables())))
    _, args = e.Unapply()
    nodes = [_node(a) for a in args]
    if kind == sym.ExpressionKind.Add:
        name = "add"
    elif kind == sym.ExpressionKind.Mul:
        name = "mul"
    elif kind == sym.ExpressionKind.Div:
        name = "div"
    elif kind == sym.ExpressionKind.Pow:
        name = "pow"
        if nodes[1].kind == "const":  # the exponent is structure: a literal
            value = nodes[1].value
            nodes[1] = _Node("const", value, (), f"k:{value!r}", ())
    elif kind in _UNARY:
        name = _UNARY[kind]
    else:
        raise NotImplementedError(f"symbolic expression kind {kind} is not supported by the code writer")
    if name in ("add", "mul"):
        nodes.sort(key=lambda n: n.shape)  # stable: ties keep Drake's order
    shape = hashlib.sha1(f"{name}({','.join(n.shape for n in nodes)})".encode()).hexdigest()[:16]
    return _Node(name, None, tuple(nodes), shape, tuple(v for n in nodes for v in n.values))


def _constant_node(value: float) -> _Node:
    if value in _STRUCTURAL:
        return _Node("const", value, (), f"k:{value!r}", ())
    return _Node("const", value, (), "c", (value,))


class _CodeWriter:
    """Straight-line code for expressions and their derivatives, one assignment per distinct subexpression
    (common subexpressions: equal shape and equal constants).

    Numeric constants other than 0 and +-1 become slots ``c[k]`` of the design's constant vector, one per
    position in a distinct subexpression (never merged by value: two constants that happen to be equal in one
    design are not in another), so that the code depends only on the structure of the expressions.
    Derivatives are forward mode over the canonical tree (product, quotient and chain rules), not Drake's
    ``Differentiate``, whose output structure depends on the design's numbers."""

    def __init__(self, names: dict[str, str], inputs: list[str], slots: dict, constants: list[float]):
        self.names = names  # Drake variable name -> code name
        self.index = {name: k for k, name in enumerate(inputs)}  # code name -> input index
        self.slots = slots  # (key of a node, argument position) -> constant slot name (shared by writers)
        self.constants = constants
        self.lines: list[str] = []
        self.memo: dict = {}  # key of a node -> its name
        self.dmemo: dict = {}  # key of a node -> {input index: name of the derivative}
        self.aux: dict[str, str] = {}  # code of a derivative line -> its name

    def emit(self, e, position: int) -> str:
        """The name (or literal) of the value of output ``position``, the Expression ``e``, emitting the lines
        it needs."""
        return self._output(_node(e), position)

    def emit_with_derivatives(self, e, position: int) -> tuple[str, dict[int, str]]:
        """(name of e, {input index: name of d e / d input}); inputs without an entry have derivative 0."""
        n = _node(e)
        return self._output(n, position), self._derivatives(n)

    def _output(self, n: _Node, position: int) -> str:
        if n.kind == "const" and n.value not in _STRUCTURAL:  # a constant output (e.g. an inertia)
            return self._arg(_Node("output", None, (n,), f"output{position}", n.values), 0)
        return self._emit(n)

    def _line(self, code: str, memo: dict) -> str:
        name = memo.get(code)
        if name is None:
            name = memo[code] = f"t{len(self.lines)}"
            self.lines.append(f"    {name} = {code}")
        return name

    def _arg(self, n: _Node, i: int) -> str:
        """The name of argument i of node n (a constant's slot is fixed by the node and the position)."""
        a = n.args[i]
        if a.kind != "const":
            return self._emit(a)
        if a.value in _STRUCTURAL:
            return repr(float(a.value))
        where = ((n.shape, n.values), i)
        slot = self.slots.get(where)
        if slot is None:
            self.constants.append(float(a.value))
            slot = self.slots[where] = f"c[{len(self.constants) - 1}]"
        return slot

    def _emit(self, n: _Node) -> str:
        if n.kind == "const":  # structural (design constants are arguments: see _arg)
            return repr(float(n.value))
        if n.kind == "var":
            return self.names[n.value]
        key = (n.shape, n.values)
        name = self.memo.get(key)
        if name is not None:
            return name
        idx = range(len(n.args))
        if n.kind == "add":  # drop a zero constant term
            terms = [self._arg(n, i) for i in idx if not _is_constant(n.args[i], 0.0)]
            code = " + ".join(terms) if terms else "0.0"
        elif n.kind == "mul":  # drop a factor 1, a factor -1 is a sign
            sign = "-" if any(_is_constant(a, -1.0) for a in n.args) else ""
            factors = [self._arg(n, i) for i in idx if not _is_unit(n.args[i])]
            code = f"{sign}({' * '.join(factors)})" if sign else " * ".join(factors)
        elif n.kind == "div":
            code = f"{self._arg(n, 0)} / {self._arg(n, 1)}"
        elif n.kind == "pow":
            base, exponent = self._arg(n, 0), n.args[1]
            if exponent.kind != "const":
                raise NotImplementedError("powers with a non-constant exponent are not supported")
            code = f"{base} * {base}" if exponent.value == 2.0 else f"{base} ** {exponent.value!r}"
        else:
            code = f"{n.kind}({self._arg(n, 0)})"
        name = self.memo[key] = f"t{len(self.lines)}"
        self.lines.append(f"    {name} = {code}")
        return name

    def _derivatives(self, n: _Node) -> dict[int, str]:
        """Forward-mode derivatives of node n with respect to the inputs (sparse)."""
        if n.kind == "const":
            return {}
        if n.kind == "var":
            return {self.index[self.names[n.value]]: "1.0"}
        key = (n.shape, n.values)
        if key in self.dmemo:
            return self.dmemo[key]
        t = self._emit(n)
        line = self._aux_line
        out: dict[int, str] = {}
        if n.kind == "add":
            parts: dict[int, list[str]] = {}
            for a in n.args:
                for k, d in self._derivatives(a).items():
                    parts.setdefault(k, []).append(d)
            out = {k: ds[0] if len(ds) == 1 else line(" + ".join(ds)) for k, ds in parts.items()}
        elif n.kind == "mul":
            sign = "-" if any(_is_constant(a, -1.0) for a in n.args) else ""
            factors = [i for i in range(len(n.args)) if not _is_unit(n.args[i])]
            parts = {}
            for i in factors:
                di = self._derivatives(n.args[i])
                if not di:
                    continue
                others = [self._arg(n, j) for j in factors if j != i]
                rest = line(" * ".join(others)) if len(others) > 1 else (others[0] if others else "")
                for k, d in di.items():
                    parts.setdefault(k, []).append(_times(d, rest))
            out = {k: line(f"{sign}({' + '.join(ds)})" if sign else " + ".join(ds))
                   for k, ds in parts.items()}
        elif n.kind == "div":  # (a / b)' = (a' - t b') / b
            b = self._arg(n, 1)
            da, db = self._derivatives(n.args[0]), self._derivatives(n.args[1])
            for k in sorted(set(da) | set(db)):
                num = da.get(k, "0.0") if k not in db else f"{da.get(k, '0.0')} - {_times(db[k], t)}"
                out[k] = line(f"({num}) / {b}")
        elif n.kind == "pow":  # (a^e)' = e a^(e-1) a'
            base, e = self._arg(n, 0), n.args[1].value
            scale = line(f"2.0 * {base}") if e == 2.0 else line(f"{e!r} * {base} ** {e - 1.0!r}")
            out = {k: line(_times(d, scale)) for k, d in self._derivatives(n.args[0]).items()}
        else:
            a = self._arg(n, 0)
            inner = {"sin": f"cos({a})", "cos": f"-(sin({a}))", "exp": t, "sqrt": f"0.5 / {t}",
                     "log": f"1.0 / {a}"}.get(n.kind)
            if inner is None:
                raise NotImplementedError(f"the derivative of {n.kind} is not supported by the code writer")
            outer = line(inner) if inner != t else t
            out = {k: line(_times(d, outer)) for k, d in self._derivatives(n.args[0]).items()}
        self.dmemo[key] = out
        return out

    def _aux_line(self, code: str) -> str:
        return self._line(code, self.aux)


def _is_constant(n: _Node, value: float) -> bool:
    return n.kind == "const" and n.value == value


def _is_unit(n: _Node) -> bool:
    return _is_constant(n, 1.0) or _is_constant(n, -1.0)


def _times(d: str, factor: str) -> str:
    """``d * factor`` without a factor 1 (d is a name or the literal 1.0)."""
    if not factor:
        return d
    return factor if d == "1.0" else f"{d} * {factor}"


def symbolic_swing_model(params: RobotParams):
    """(plant, context, q, v, M, h) of the swing model of ``params`` in Drake's symbolic scalar: the one
    source of the planner's kernels and of the firmware's generated C (``brach_drake.codegen``). ``q``, ``v``
    are the variables set in ``context``; M the mass matrix, h = C + G of eq. (1)."""
    plant = make_swing_plant(params).ToSymbolic()
    context = plant.CreateDefaultContext()
    q = sym.MakeVectorVariable(3, "q")
    v = sym.MakeVectorVariable(3, "v")
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    M = plant.CalcMassMatrix(context)
    C, tau_g = plant.CalcBiasTerm(context), plant.CalcGravityGeneralizedForces(context)
    return plant, context, q, v, M, [C[i] - tau_g[i] for i in range(3)]


def symbolic_free_model(params: RobotParams):
    """(plant, context, q, v, M, h) of the free robot of ``params`` in Drake's symbolic scalar, coordinates
    [x, z, q1, q2, q3] of the ladder plant (``brach_drake.traverse.plant.add_robot_and_bars``): the source of
    the multi-phase planner's flight and pinned-swing kernels (``free_kernels.py``)."""
    from .traverse.plant import add_robot_and_bars  # the ladder plant's robot and root joints

    plant = MultibodyPlant(time_step=0.0)
    add_robot_and_bars(plant, params, Ladder((params.arm_length_m,)))  # welded bars add no coordinates
    plant.Finalize()
    plant = plant.ToSymbolic()
    context = plant.CreateDefaultContext()
    q = sym.MakeVectorVariable(5, "q")
    v = sym.MakeVectorVariable(5, "v")
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    M = plant.CalcMassMatrix(context)
    C, tau_g = plant.CalcBiasTerm(context), plant.CalcGravityGeneralizedForces(context)
    return plant, context, q, v, M, [C[i] - tau_g[i] for i in range(5)]


def _model_code(q, v, M, h) -> tuple[str, np.ndarray]:
    """(text of ``mass_and_bias`` and ``derivatives``, constants c) of a model with n = len(q) coordinates:
    ``mass_and_bias(c, q0.., v0..)`` returns M's upper triangle row by row, then h; ``derivatives(c, q0..,
    v0.., d)`` writes those, dM_upper/dq_k for each k, dh_i/dq_k (row-major), dh_i/dv_k (row-major)."""
    n = len(q)
    upper = [(i, j) for i in range(n) for j in range(i, n)]
    inputs = [f"q{i}" for i in range(n)] + [f"v{i}" for i in range(n)]
    args = "c, " + ", ".join(inputs)
    names = {**{q[i].get_name(): f"q{i}" for i in range(n)}, **{v[i].get_name(): f"v{i}" for i in range(n)}}
    slots: dict = {}
    constants: list[float] = []
    exprs = [M[i, j] for i, j in upper] + list(h)
    nm = len(upper)

    w = _CodeWriter(names, inputs, slots, constants)
    outs = [w.emit(e, j) for j, e in enumerate(exprs)]
    mass_and_bias = (f"@njit(cache=True)\ndef mass_and_bias({args}):\n" + "\n".join(w.lines)
                     + f"\n    return ({', '.join(outs)})\n")

    w = _CodeWriter(names, inputs, slots, constants)
    values, grads = zip(*(w.emit_with_derivatives(e, j) for j, e in enumerate(exprs)), strict=True)
    outs = list(values)
    outs += [grads[u].get(k, "0.0") for k in range(n) for u in range(nm)]  # dM_ij/dq_k, (i, j) upper
    outs += [grads[nm + i].get(k, "0.0") for i in range(n) for k in range(n)]  # dh_i/dq_k
    outs += [grads[nm + i].get(n + k, "0.0") for i in range(n) for k in range(n)]  # dh_i/dv_k
    derivatives = (f"@njit(cache=True)\ndef derivatives({args}, d):\n" + "\n".join(w.lines) + "\n"
                   + "\n".join(f"    d[{j}] = {o}" for j, o in enumerate(outs)) + "\n")
    return mass_and_bias + "\n\n" + derivatives, np.array(constants if constants else [0.0])


_HEADER = ("# Generated by brach_drake.symbolic_dynamics from Drake's symbolic {model}; do not edit.\n"
           "from math import cos, exp, log, sin, sqrt  # noqa: F401\n\n"
           "from numba import njit\n\n\n")


def generate_source(params: RobotParams) -> tuple[str, np.ndarray]:
    """(module text, constants c): the generated ``mass_and_bias``/``derivatives`` code of the swing model
    of ``params`` followed by the kernels of ``swing_kernels.py`` and of the controllers' laws
    (``control/kernels.py``)."""
    _, _, q, v, M, h = symbolic_swing_model(params)
    code, constants = _model_code(q, v, M, h)
    kernels = _KERNELS.read_text() + "\n\n" + _CONTROL_KERNELS.read_text()
    return _HEADER.format(model="swing model") + code + "\n\n" + kernels, constants


def generate_free_source(params: RobotParams) -> tuple[str, np.ndarray]:
    """(module text, constants c): the generated code of the free robot of ``params``
    (:func:`symbolic_free_model`) followed by the kernels of ``free_kernels.py``."""
    _, _, q, v, M, h = symbolic_free_model(params)
    code, constants = _model_code(q, v, M, h)
    return _HEADER.format(model="free robot") + code + "\n\n" + _FREE_KERNELS.read_text(), constants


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


def _cached_source(params: RobotParams, model: str = "swing") -> tuple[str, np.ndarray]:
    """:func:`generate_source` (``model`` "swing") or :func:`generate_free_source` ("free") of ``params``,
    remembered on disk: keyed by the design and by everything the generated code depends on (Drake's version
    and this package's model, SDF, generator and kernel sources), so a later process skips Drake's symbolic
    conversion."""
    inputs = [model, json.dumps(params.to_dict(), sort_keys=True), importlib.metadata.version("drake")]
    inputs += [(Path(__file__).parent / f).read_text() for f in _GENERATOR_INPUTS[model]]
    key = hashlib.sha256("\0".join(inputs).encode()).hexdigest()[:24]
    directory = cache_directory()
    entry = directory / f"design_{key}.json"
    try:
        meta = json.loads(entry.read_text())
        text = (directory / meta["module"]).read_text()
        if hashlib.sha256(text.encode()).hexdigest()[:20] == meta["digest"]:
            return text, np.array(meta["constants"], dtype=float)
    except (OSError, ValueError, KeyError, TypeError):
        pass  # not cached (or damaged): generate
    text, constants = (generate_source if model == "swing" else generate_free_source)(params)
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    meta = {"module": f"brach_drake_{model}_{digest}.py", "digest": digest, "constants": constants.tolist()}
    _write_once(directory / meta["module"], text)
    tmp = entry.with_suffix(f".{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(meta))
        os.replace(tmp, entry)
    except OSError:
        tmp.unlink(missing_ok=True)
    return text, constants


def _write_once(path: Path, text: str) -> None:
    """Write ``path`` atomically unless it exists (an existing file is kept so that numba's cache, keyed by
    the file's time stamp, stays valid)."""
    if path.is_file():
        return
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        try:
            os.link(tmp, path)  # atomic, and never replaces a file another process wrote first
        except FileExistsError:
            pass
    finally:
        Path(tmp).unlink(missing_ok=True)


def _load_module(text: str, model: str = "swing"):
    """Import the generated module ``text`` (written once, under the hash of its text)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    name = f"brach_drake_{model}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    path = cache_directory() / f"{name}.py"
    _write_once(path, text)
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
        self.source, self.constants = _cached_source(params)
        self.kernels = _load_module(self.source)
        self.build_time_s = time.perf_counter() - t0

    def accelerations(self, q, v, u) -> tuple[float, float, float]:
        """qdd = M^-1 (B u - h) for one state (Cholesky of the 3x3 SPD M)."""
        q0, q1, q2 = (float(a) for a in q)
        v0, v1, v2 = (float(a) for a in v)
        return self.kernels.accelerations(self.constants, q0, q1, q2, v0, v1, v2, float(u[0]), float(u[1]))

    def dynamics(self, x, u) -> np.ndarray:
        """xdot = f(x, u) for one state x = [q, v] (6,) and torques u (2,)."""
        q, v = SWING_STATE.read(x, "q"), SWING_STATE.read(x, "v")
        return np.concatenate([v, self.accelerations(q, v, u)])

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


class FreeRobotDynamics:
    """The compiled kernels of the free robot of one design (``free_kernels.py`` after the code generated from
    :func:`symbolic_free_model`): ``kernels`` the module (shared by designs of the same structure),
    ``constants`` the design's constant vector c, ``build_time_s`` the time to build and import it."""

    def __init__(self, params: RobotParams):
        t0 = time.perf_counter()
        self.source, self.constants = _cached_source(params, "free")
        self.kernels = _load_module(self.source, "free")
        self.build_time_s = time.perf_counter() - t0


@lru_cache(maxsize=32)
def compiled_free_dynamics(params: RobotParams) -> FreeRobotDynamics:
    """The compiled free-robot kernels of ``params``, built once per design."""
    return FreeRobotDynamics(params)
