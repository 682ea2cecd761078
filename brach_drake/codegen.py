"""float32 C of the swing model for the MCU, printed from the same symbolic source as the planner's kernels.

:mod:`brach_drake.symbolic_dynamics` converts the MultibodyPlant to ``symbolic.Expression`` and its code
writer turns M(q), h(q, v) = C + G (eq. 1) and their derivatives into straight-line code for numba. This
module runs that same writer on the same expressions and prints the lines as C (float32: ``sinf``,
``1.0f``), with the design's constants as a ``static const float`` table, and adds the expressions the
onboard estimator needs: the body IMU's reading (gyro and the accelerometer's specific force in the IMU
frame) as a function of q, v and vdot, and its derivatives.

The C file ``embedded/firmware/swing_model_gen.{h,c}`` provides

* ``bd_swing_mass_bias``: M (upper triangle 00, 01, 02, 11, 12, 22) and h = C + G;
* ``bd_swing_accelerations``: vdot = M^-1 (B u - h) (Cholesky, as ``swing_kernels.accelerations``);
* ``bd_swing_jacobians``: f = [v, vdot], df/dx (6x6) and df/du (6x2), row-major (as
  ``swing_kernels.jacobians``);
* ``bd_imu_predict`` / ``bd_imu_jacobian``: y = [gyro, f_x, f_z] at (q, v, vdot) and dy/d(q, v, vdot)
  (3x9, row-major).

The IMU sits at the body's midpoint (the firmware's convention, ``estimator.h``): gyro = the body's angular
rate about -Y (= v1 + v2), f = R_WB^T (a_P - g_W), of which the body frame's x and z components
(at rest f = g (sin beta, cos beta), beta = q1 + q2).

Regenerate the checked-in file with ``python -m brach_drake.codegen`` (the paper's robot);
``tests/test_codegen.py`` fails when it is stale.
"""

from __future__ import annotations

import argparse
import math
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
from pydrake.multibody.tree import JacobianWrtVariable

from .params import GRAVITY_MPS2, PAPER_ROBOT, RobotParams
from .symbolic_dynamics import _UPPER, _CodeWriter, symbolic_swing_model

__all__ = ["IMU_BODY", "imu_point_in_body_m", "generate_c", "write_c", "default_output_dir",
           "imu_jacobian_function"]

IMU_BODY = "body"
"""The link that carries the IMU."""

_UNARY_C = {"sin": "sinf", "cos": "cosf", "sqrt": "sqrtf", "exp": "expf", "log": "logf"}


def imu_point_in_body_m(params: RobotParams) -> np.ndarray:
    """The IMU's position in the body frame (m): the body's midpoint, half a body length from the shoulder
    along the body's -z axis (the body frame's origin is the shoulder)."""
    return np.array([0.0, 0.0, -0.5 * params.body_length_m])


def _symbolic_terms(params: RobotParams):
    """(q, v, a variables, [M upper..., h...], [gyro, f_x, f_z]) of the swing model of ``params``."""
    plant, context, q, v, M, h = symbolic_swing_model(params)
    a = sym.MakeVectorVariable(3, "a")
    dynamics = [M[i, j] for i, j in _UPPER] + h  # M, C + G of eq. (1)

    world, body = plant.world_frame(), plant.GetFrameByName(IMU_BODY)
    p_BP = imu_point_in_body_m(params).reshape(3, 1)
    J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, body, p_BP, world, world)
    Jdot_v = plant.CalcBiasTranslationalAcceleration(
        context, JacobianWrtVariable.kV, body, p_BP, world, world)
    Jw = plant.CalcJacobianAngularVelocity(context, JacobianWrtVariable.kV, body, world, world)
    R_WB = plant.CalcRelativeTransform(context, world, body).rotation().matrix()
    a_W = [sum(J[i, k] * a[k] for k in range(3)) + Jdot_v[i, 0] for i in range(3)]
    f_W = [a_W[0], a_W[1], a_W[2] + GRAVITY_MPS2]  # specific force: a - g, g = (0, 0, -g)
    f_B = [sum(R_WB[k, i] * f_W[k] for k in range(3)) for i in range(3)]
    gyro = -sum(Jw[1, k] * v[k] for k in range(3))  # the joint axes are -Y
    return q, v, a, dynamics, [gyro, f_B[0], f_B[2]]


def _to_c(line: str) -> str:
    """One line ``    tN = expr`` (or ``    d[j] = expr``) of the code writer as float32 C."""
    name, expr = (s.strip() for s in line.split("=", 1))
    if "**" in expr:
        raise NotImplementedError(f"a power other than a square in the generated code: {line!r}")
    expr = re.sub(r"\b(sin|cos|sqrt|exp|log)\(", lambda m: _UNARY_C[m.group(1)] + "(", expr)
    expr = re.sub(r"(?<![\w.\]])(\d+\.\d*(?:e[+-]?\d+)?)", r"\1f", expr)
    expr = re.sub(r"\bc\[", "BD_C[", expr)
    return f"    const float {name} = {expr};" if name.startswith("t") else f"    {name} = {expr};"


def _hoist_trig(lines: list[str]) -> list[str]:
    """Each sinf/cosf of an input evaluated once, at the top of the function (the writer's value and
    derivative lines call it separately, and C compilers keep both calls: they may set errno)."""
    calls = sorted(set(re.findall(r"\b(?:sinf|cosf)\([qva]\d\)", "\n".join(lines))))
    name = {c: c.replace("f(", "_").rstrip(")") for c in calls}  # sinf(q0) -> sin_q0
    pattern = re.compile("|".join(re.escape(c) for c in calls)) if calls else None
    body = [pattern.sub(lambda m: name[m.group(0)], ln) for ln in lines] if pattern else lines
    return [f"    const float {name[c]} = {c};" for c in calls] + body


def _float(x: float) -> str:
    """The float32 nearest x as a C literal (shortest round-trip digits)."""
    s = str(np.float32(x))
    return f"{s}f" if ("." in s or "e" in s) else f"{s}.0f"


def generate_c(params: RobotParams = PAPER_ROBOT) -> tuple[str, str]:
    """(header text, source text) of the float32 C swing model of ``params``."""
    q, v, a, dynamics, imu = _symbolic_terms(params)
    inputs = [f"q{i}" for i in range(3)] + [f"v{i}" for i in range(3)] + [f"a{i}" for i in range(3)]
    names = {**{q[i].get_name(): f"q{i}" for i in range(3)}, **{v[i].get_name(): f"v{i}" for i in range(3)},
             **{a[i].get_name(): f"a{i}" for i in range(3)}}
    slots: dict = {}
    constants: list[float] = []

    w = _CodeWriter(names, inputs, slots, constants)
    outs = [w.emit(e, j) for j, e in enumerate(dynamics)]
    mass_bias = [_to_c(s) for s in w.lines]
    mass_bias += [_to_c(f"    m[{j}] = {o}") for j, o in enumerate(outs[:6])]
    mass_bias = _hoist_trig(mass_bias + [_to_c(f"    h[{j}] = {o}") for j, o in enumerate(outs[6:])])

    w = _CodeWriter(names, inputs, slots, constants)
    values, grads = zip(*(w.emit_with_derivatives(e, j) for j, e in enumerate(dynamics)), strict=True)
    outs = list(values)
    outs += [grads[u].get(k, "0.0") for k in range(3) for u in range(6)]  # dM_ij/dq_k, (i, j) upper
    outs += [grads[6 + i].get(k, "0.0") for i in range(3) for k in range(3)]  # dh_i/dq_k
    outs += [grads[6 + i].get(3 + k, "0.0") for i in range(3) for k in range(3)]  # dh_i/dv_k
    derivs = [_to_c(s) for s in w.lines] + [_to_c(f"    d[{j}] = {o}") for j, o in enumerate(outs)]
    derivs = _hoist_trig(derivs)

    w = _CodeWriter(names, inputs, slots, constants)
    outs = [w.emit(e, 100 + j) for j, e in enumerate(imu)]
    imu_predict = [_to_c(s) for s in w.lines] + [_to_c(f"    y[{j}] = {o}") for j, o in enumerate(outs)]
    imu_predict = _hoist_trig(imu_predict)

    w = _CodeWriter(names, inputs, slots, constants)
    values, grads = zip(*(w.emit_with_derivatives(e, 100 + j) for j, e in enumerate(imu)), strict=True)
    imu_jac = [_to_c(s) for s in w.lines]
    imu_jac += [_to_c(f"    y[{j}] = {o}") for j, o in enumerate(values)]
    imu_jac += [_to_c(f"    H[{9 * j + k}] = {grads[j].get(k, '0.0')}") for j in range(3) for k in range(9)]
    imu_jac = _hoist_trig(imu_jac)

    table = ",\n".join("    " + ", ".join(_float(c) for c in constants[i:i + 6])
                       for i in range(0, len(constants), 6))
    banner = ("/* Generated by brach_drake.codegen (python -m brach_drake.codegen) from Drake's symbolic\n"
              f" * swing model of RobotParams '{params.name}' (the code writer of\n"
              " * brach_drake.symbolic_dynamics); do not edit. float32; no allocation. */\n")
    header = banner + _HEADER
    args3 = "const float q[3], const float v[3]"
    unpack = ("    const float q0 = q[0], q1 = q[1], q2 = q[2], v0 = v[0], v1 = v[1], v2 = v[2];\n"
              "    (void)q0; (void)q1; (void)q2; (void)v0; (void)v1; (void)v2;\n")
    unpack_a = ("    const float a0 = vdot[0], a1 = vdot[1], a2 = vdot[2];\n"
                "    (void)a0; (void)a1; (void)a2;\n")
    source = (
        banner + '#include "swing_model_gen.h"\n\n#include <math.h>\n\n'
        f"/* the design's constants (slots c[k] of the generated code) */\n"
        f"static const float BD_C[{max(len(constants), 1)}] = {{\n{table}\n}};\n\n"
        f"void bd_swing_mass_bias({args3}, float m[6], float h[3])\n{{\n{unpack}"
        + "\n".join(mass_bias) + "\n}\n\n"
        f"static void swing_derivatives({args3}, float d[45])\n{{\n{unpack}"
        + "\n".join(derivs) + "\n}\n\n"
        f"void bd_imu_predict({args3}, const float vdot[3], float y[3])\n{{\n{unpack}{unpack_a}"
        + "\n".join(imu_predict) + "\n}\n\n"
        f"void bd_imu_jacobian({args3}, const float vdot[3], float y[3], float H[27])\n{{\n{unpack}{unpack_a}"
        + "\n".join(imu_jac) + "\n}\n"
        + _SOURCE_TAIL
    )
    return header, source


_HEADER = """#ifndef BD_SWING_MODEL_GEN_H
#define BD_SWING_MODEL_GEN_H

/* Swing model x = [q1, q2, q3, v1, v2, v3], u = [tau2, tau3] (eq. 1: M(q) vdot + C(q, v) + G(q) = B u,
 * B = [[0, 0], [1, 0], [0, 1]]). Arrays are indexed from 0: q[0] = q1. */

/* M (upper triangle: 00, 01, 02, 11, 12, 22) and h = C + G */
void bd_swing_mass_bias(const float q[3], const float v[3], float m[6], float h[3]);
/* vdot = M^-1 (B u - h); returns 0 (vdot NaN) if M is not positive definite, else 1 */
int bd_swing_accelerations(const float q[3], const float v[3], const float u[2], float vdot[3]);
/* f = [v, vdot], df/dx (6x6), df/du (6x2), row-major; returns 0 if M is not positive definite */
int bd_swing_jacobians(const float x[6], const float u[2], float f[6], float fx[36], float fu[12]);
/* the body IMU (at the body's midpoint): y = [gyro (rad/s), f_x, f_z (m/s^2, specific force in the IMU
 * frame)] at (q, v, vdot); the Jacobian H = dy/d(q, v, vdot), 3x9 row-major */
void bd_imu_predict(const float q[3], const float v[3], const float vdot[3], float y[3]);
void bd_imu_jacobian(const float q[3], const float v[3], const float vdot[3], float y[3], float H[27]);

#endif
"""

_SOURCE_TAIL = """
/* Cholesky factor of the 3x3 SPD M (upper-triangle entries m); returns 0 if M is not positive definite */
static int chol3(const float m[6], float l[6])
{
    if (!(m[0] > 0.0f)) return 0;
    l[0] = sqrtf(m[0]);
    l[1] = m[1] / l[0];
    l[2] = m[2] / l[0];
    const float s11 = m[3] - l[1] * l[1];
    if (!(s11 > 0.0f)) return 0;
    l[3] = sqrtf(s11);
    l[4] = (m[4] - l[2] * l[1]) / l[3];
    const float s22 = m[5] - l[2] * l[2] - l[4] * l[4];
    if (!(s22 > 0.0f)) return 0;
    l[5] = sqrtf(s22);
    return 1;
}

/* x = M^-1 b for M = L L^T (l: l00, l10, l20, l11, l21, l22) */
static void chol3_solve(const float l[6], float b0, float b1, float b2, float x[3])
{
    const float y0 = b0 / l[0];
    const float y1 = (b1 - l[1] * y0) / l[3];
    const float y2 = (b2 - l[2] * y0 - l[4] * y1) / l[5];
    x[2] = y2 / l[5];
    x[1] = (y1 - l[4] * x[2]) / l[3];
    x[0] = (y0 - l[1] * x[1] - l[2] * x[2]) / l[0];
}

int bd_swing_accelerations(const float q[3], const float v[3], const float u[2], float vdot[3])
{
    float m[6], h[3], l[6];
    bd_swing_mass_bias(q, v, m, h);
    if (!chol3(m, l)) {
        vdot[0] = vdot[1] = vdot[2] = NAN;
        return 0;
    }
    chol3_solve(l, -h[0], u[0] - h[1], u[1] - h[2], vdot);
    return 1;
}

/* d vdot/dq_k = -M^-1 (dM/dq_k vdot + dh/dq_k), d vdot/dv = -M^-1 dh/dv, d vdot/du = M^-1 B */
int bd_swing_jacobians(const float x[6], const float u[2], float f[6], float fx[36], float fu[12])
{
    float d[45], l[6], a[3], s[3];
    swing_derivatives(x, x + 3, d);
    for (int i = 0; i < 36; i++) fx[i] = 0.0f;
    for (int i = 0; i < 12; i++) fu[i] = 0.0f;
    if (!chol3(d, l)) {
        for (int i = 0; i < 6; i++) f[i] = NAN;
        return 0;
    }
    chol3_solve(l, -d[6], u[0] - d[7], u[1] - d[8], a);
    for (int r = 0; r < 3; r++) {
        f[r] = x[3 + r];
        f[3 + r] = a[r];
        fx[6 * r + 3 + r] = 1.0f;
    }
    for (int k = 0; k < 3; k++) {
        const float *dm = d + 9 + 6 * k; /* dM/dq_k, upper triangle */
        chol3_solve(l, dm[0] * a[0] + dm[1] * a[1] + dm[2] * a[2] + d[27 + k],
                    dm[1] * a[0] + dm[3] * a[1] + dm[4] * a[2] + d[30 + k],
                    dm[2] * a[0] + dm[4] * a[1] + dm[5] * a[2] + d[33 + k], s);
        for (int r = 0; r < 3; r++) fx[6 * (3 + r) + k] = -s[r];
        chol3_solve(l, d[36 + k], d[39 + k], d[42 + k], s); /* dh_i/dv_k at 36 + 3 i + k */
        for (int r = 0; r < 3; r++) fx[6 * (3 + r) + 3 + k] = -s[r];
    }
    for (int ku = 0; ku < 2; ku++) {
        chol3_solve(l, 0.0f, ku == 0 ? 1.0f : 0.0f, ku == 1 ? 1.0f : 0.0f, s);
        for (int r = 0; r < 3; r++) fu[2 * (3 + r) + ku] = s[r];
    }
    return 1;
}
"""


@lru_cache(maxsize=8)
def imu_jacobian_function(params: RobotParams = PAPER_ROBOT):
    """The IMU's reading and its Jacobian in Python, from the same writer and expressions as
    ``bd_imu_jacobian``: a function (q, v, vdot) -> (y (3,) = [gyro, f_x, f_z],
    H (3, 9) = dy/d(q, v, vdot))."""
    q, v, a, _, imu = _symbolic_terms(params)
    inputs = [f"q{i}" for i in range(3)] + [f"v{i}" for i in range(3)] + [f"a{i}" for i in range(3)]
    names = {**{q[i].get_name(): f"q{i}" for i in range(3)}, **{v[i].get_name(): f"v{i}" for i in range(3)},
             **{a[i].get_name(): f"a{i}" for i in range(3)}}
    constants: list[float] = []
    w = _CodeWriter(names, inputs, {}, constants)
    values, grads = zip(*(w.emit_with_derivatives(e, 100 + j) for j, e in enumerate(imu)), strict=True)
    body = "\n".join(w.lines)
    outs = [f"    y[{j}] = {o}" for j, o in enumerate(values)]
    outs += [f"    H[{j}, {k}] = {grads[j].get(k, '0.0')}" for j in range(3) for k in range(9)]
    text = ("def imu_jacobian(c, q0, q1, q2, v0, v1, v2, a0, a1, a2, y, H):\n" + body + "\n"
            + "\n".join(outs) + "\n")
    scope = {"sin": math.sin, "cos": math.cos, "sqrt": math.sqrt, "exp": math.exp, "log": math.log}
    exec(compile(text, "<brach_drake.codegen imu_jacobian>", "exec"), scope)  # generated straight-line code
    kernel, c = scope["imu_jacobian"], np.array(constants if constants else [0.0])

    def imu_jacobian(q, vel, vdot) -> tuple[np.ndarray, np.ndarray]:
        y, H = np.zeros(3), np.zeros((3, 9))
        kernel(c, *(float(t) for t in q), *(float(t) for t in vel), *(float(t) for t in vdot), y, H)
        return y, H

    return imu_jacobian


def default_output_dir() -> Path:
    """``embedded/firmware`` of the source checkout."""
    return Path(__file__).resolve().parent.parent / "embedded" / "firmware"


def write_c(params: RobotParams = PAPER_ROBOT, directory: Path | None = None) -> tuple[Path, Path]:
    """Write ``swing_model_gen.h`` and ``.c`` into ``directory`` (default :func:`default_output_dir`)."""
    directory = Path(directory) if directory is not None else default_output_dir()
    header, source = generate_c(params)
    h, c = directory / "swing_model_gen.h", directory / "swing_model_gen.c"
    h.write_text(header)
    c.write_text(source)
    return h, c


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="output directory (default embedded/firmware)")
    args = ap.parse_args(argv)
    for path in write_c(PAPER_ROBOT, args.out):
        print(path)


if __name__ == "__main__":
    main()
