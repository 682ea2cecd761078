"""The swing model's identification regressor: tau_full = Y(q, v, vdot) theta (paper, eq. 1, plus friction).

Equation (1) of the paper with the motors' friction and torque scale is

    M(q) vdot + C(q, v) + G(q) + F(v) = B diag(s) u,

and its left side is linear in ``theta`` (layout :data:`THETA`): per link (arm_left, body, arm_right) the
mass ``m``, the first moments ``mx = m c_x``, ``mz = m c_z`` and the in-plane rotational inertia ``I``
(about the swing axis y, at the link frame's origin, the shoulder axis: ``docs/model.md``), all in the link's
own frame; then the viscous and Coulomb friction of the two shoulder motors,
F = [0, b2 v2 + f2 tanh(v2 / v_s), b3 v3 + f3 tanh(v3 / v_s)].

Y is generated from the same symbolic source as the planner's kernels (:mod:`brach_drake.symbolic_dynamics`):
Drake's MultibodyPlant of :func:`brach_drake.model.make_swing_plant`, converted to ``symbolic.Expression``,
with each body's spatial inertia replaced by symbols; ``CalcInverseDynamics`` is differentiated with respect
to them (the result is checked to be free of them: the dynamics are linear in theta) and printed as numpy
code, vectorized over samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pydrake.symbolic as sym
from pydrake.multibody.tree import BodyIndex, MultibodyForces_, SpatialInertia_, UnitInertia_

from ..layout import SWING_STATE, Layout
from ..model import make_swing_plant
from ..params import RobotParams

LINKS = ("arm_left", "body", "arm_right")
"""The swing model's links, wrist outwards: the holding arm (q1, the wrist), the body (q2), the swing arm
(q3)."""

INERTIAL = ("m", "mx", "mz", "I")
"""Per link: mass (kg), first moments m c_x, m c_z (kg m), in-plane inertia about the frame origin
(kg m^2)."""

MOTORS = ("shoulder_left", "shoulder_right")
"""The two motors, on q2 and q3 (``SWING_INPUT`` u2, u3)."""

THETA = Layout(
    "Theta",
    **{f"{p}_{link}": 1 for link in LINKS for p in INERTIAL},
    **{f"b_{m}": 1 for m in MOTORS},
    **{f"fc_{m}": 1 for m in MOTORS},
    groups={
        "inertial": (f"m_{LINKS[0]}", f"I_{LINKS[-1]}"),
        "viscous": (f"b_{MOTORS[0]}", f"b_{MOTORS[-1]}"),
        "coulomb": (f"fc_{MOTORS[0]}", f"fc_{MOTORS[-1]}"),
    },
)
"""The regressor's parameters theta: 4 inertial parameters per link (:data:`INERTIAL`), then the viscous
friction b (N m s/rad) and Coulomb friction fc (N m) per motor."""

COULOMB_SMOOTHING_RAD_S = 0.01
"""v_s of the Coulomb friction tanh(v / v_s): the one source for the simulated motor and the regressor."""

_ACTUATED = (SWING_STATE.index("q2"), SWING_STATE.index("q3"))  # rows / velocity columns of the motors


def link_theta(mass_kg: float, com_z_m: float, inertia_com_kgm2: float) -> np.ndarray:
    """[m, mx, mz, I] of a link whose COM sits on its axis at z = ``com_z_m`` of its frame, with in-plane
    inertia ``inertia_com_kgm2`` about the COM (parallel axes: I = I_c + m c_z^2)."""
    return np.array([mass_kg, 0.0, mass_kg * com_z_m, inertia_com_kgm2 + mass_kg * com_z_m**2])


def nominal_theta(params: RobotParams) -> np.ndarray:
    """theta of ``params`` (COMs at the link midpoints, as the SDF places them; friction from its motors)."""
    L, Lb = params.arm_length_m, params.body_length_m
    arm = link_theta(params.arm_mass_kg, L / 2.0, params.arm_inertia_inplane_kgm2)
    body = link_theta(params.body_mass_kg, -Lb / 2.0, params.body_inertia_inplane_kgm2)
    motor = params.motor
    return np.concatenate([arm, body, arm, motor.viscous_friction_nms, motor.coulomb_friction_nm])


def _numpy_code(e) -> str:
    """numpy text of a Drake Expression (the kinds the swing model produces)."""
    if isinstance(e, (int, float)):
        return repr(float(e))
    kind = e.get_kind()
    if kind == sym.ExpressionKind.Constant:
        return repr(float(e.Evaluate()))
    if kind == sym.ExpressionKind.Var:
        return next(iter(e.GetVariables())).get_name()
    _, args = e.Unapply()
    parts = [_numpy_code(a) for a in args]
    if kind == sym.ExpressionKind.Add:
        return "(" + " + ".join(parts) + ")"
    if kind == sym.ExpressionKind.Mul:
        return "(" + " * ".join(parts) + ")"
    if kind == sym.ExpressionKind.Div:
        return f"({parts[0]} / {parts[1]})"
    if kind == sym.ExpressionKind.Pow:
        return f"({parts[0]} ** {parts[1]})"
    names = {sym.ExpressionKind.Sin: "sin", sym.ExpressionKind.Cos: "cos"}
    if kind in names:
        return f"np.{names[kind]}({parts[0]})"
    raise NotImplementedError(f"symbolic expression kind {kind} is not supported by the regressor's printer")


def _inertial_source(params: RobotParams) -> str:
    """Text of ``_Y(q0, q1, q2, v0, v1, v2, a0, a1, a2, out)`` filling out[:, i, j] = d tau_i / d theta_j for
    the inertial parameters, from Drake's symbolic inverse dynamics."""
    plant = make_swing_plant(params).ToSymbolic()
    context = plant.CreateDefaultContext()
    q = [sym.Variable(f"q{i}") for i in range(3)]
    v = [sym.Variable(f"v{i}") for i in range(3)]
    a = [sym.Variable(f"a{i}") for i in range(3)]
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    theta = []
    for link in LINKS:
        m, mx, mz, inertia = (sym.Variable(f"{p}_{link}") for p in INERTIAL)
        theta += [m, mx, mz, inertia]
        m_inv = sym.pow(m, -1)  # Drake's product factory cancels m * m^-1: the result is linear in theta
        unit = UnitInertia_[sym.Expression](inertia * m_inv, inertia * m_inv, inertia * m_inv, 0.0, 0.0, 0.0)
        body = plant.GetBodyByName(link)
        body.SetSpatialInertiaInBodyFrame(
            context,
            SpatialInertia_[sym.Expression](m, np.array([mx * m_inv, 0.0 * m, mz * m_inv]), unit, True),
        )
    bodies = {plant.get_body(BodyIndex(i)).name() for i in range(1, plant.num_bodies())}
    if bodies != set(LINKS):
        raise RuntimeError(f"the swing plant's bodies are {sorted(bodies)}, not {list(LINKS)}: model changed")
    forces = MultibodyForces_[sym.Expression](plant)
    plant.CalcForceElementsContribution(context, forces)  # gravity
    tau = plant.CalcInverseDynamics(context, np.array([sym.Expression(x) for x in a]), forces)
    lines = ["def _Y(q0, q1, q2, v0, v1, v2, a0, a1, a2, out):"]
    for i in range(3):
        expanded = tau[i].Expand()
        for j, th in enumerate(theta):
            d = expanded.Differentiate(th).Expand()
            if any(d.GetVariables().include(t) for t in theta):
                raise RuntimeError(f"the swing model's tau[{i}] is not linear in {th.get_name()}")
            if d.get_kind() == sym.ExpressionKind.Constant and float(d.Evaluate()) == 0.0:
                continue
            lines.append(f"    out[:, {i}, {j}] = {_numpy_code(d)}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True, eq=False)
class Regressor:
    """Y(q, v, vdot) of one robot's geometry (only the arm length enters Y; the masses are theta)."""

    params: RobotParams

    def __post_init__(self) -> None:
        namespace: dict = {"np": np}
        exec(compile(_inertial_source(self.params), "<brach_drake.identify.regressor>", "exec"), namespace)  # noqa: S102
        object.__setattr__(self, "_inertial", namespace["_Y"])

    def __call__(self, q, v, vdot) -> np.ndarray:
        """Y (N, 3, THETA.size) for samples q, v, vdot (N, 3) (or one sample (3,): then (3, THETA.size))."""
        q, v, vdot = (np.asarray(x, float) for x in (q, v, vdot))
        single = q.ndim == 1
        q, v, vdot = (np.atleast_2d(x) for x in (q, v, vdot))
        if not (q.shape == v.shape == vdot.shape and q.shape[1] == 3):
            raise ValueError(
                f"regressor: q, v, vdot must be (N, 3) alike, got {q.shape}, {v.shape}, {vdot.shape}"
            )
        n = q.shape[0]
        Y = np.zeros((n, 3, THETA.size))
        self._inertial(*q.T, *v.T, *vdot.T, Y)
        for row, name in zip(_ACTUATED, MOTORS, strict=True):
            Y[:, row, THETA.index(f"b_{name}")] = v[:, row]
            Y[:, row, THETA.index(f"fc_{name}")] = np.tanh(v[:, row] / COULOMB_SMOOTHING_RAD_S)
        return Y[0] if single else Y


@lru_cache(maxsize=8)
def swing_regressor(params: RobotParams) -> Regressor:
    """The regressor of ``params``'s geometry, built once per design."""
    return Regressor(params)


@dataclass(frozen=True, eq=False)
class BaseParameters:
    """The identifiable combinations of theta (Gautier's numerical method).

    The columns of a regressor stacked over random states are split by a rank-revealing (column-pivoted) QR
    into ``independent`` ones and ``dependent`` ones, Y_dep = Y_ind ``beta``; then Y theta = Y_ind theta_base
    with theta_base = theta_ind + beta theta_dep. ``names`` spell each combination out.
    """

    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    beta: np.ndarray  # (len(independent), len(dependent))
    names: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.independent)

    @property
    def projection(self) -> np.ndarray:
        """K (size, THETA.size) with theta_base = K theta."""
        K = np.zeros((self.size, THETA.size))
        K[np.arange(self.size), list(self.independent)] = 1.0
        K[:, list(self.dependent)] += self.beta
        return K

    def of(self, theta: np.ndarray) -> np.ndarray:
        """theta_base of a full theta."""
        return self.projection @ np.asarray(theta, float)

    def columns(self, Y: np.ndarray) -> np.ndarray:
        """The base regressor Y_ind (..., size) of a full regressor Y (..., THETA.size)."""
        return Y[..., list(self.independent)]


def base_parameters(
    params: RobotParams, samples: int = 400, seed: int = 0, rtol: float = 1e-9
) -> BaseParameters:
    """The base parameters of the swing model of ``params``'s geometry (random states from ``seed``)."""
    from scipy.linalg import qr

    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (samples, 3))
    v, vdot = rng.uniform(-3.0, 3.0, (2, samples, 3))
    Y = swing_regressor(params)(q, v, vdot).reshape(-1, THETA.size)
    scale = np.linalg.norm(Y, axis=0)
    scale[scale == 0.0] = 1.0
    _, R, perm = qr(Y / scale, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > rtol * diag[0]))
    ind, dep = np.sort(perm[:rank]), np.sort(perm[rank:])
    beta, *_ = np.linalg.lstsq(Y[:, ind], Y[:, dep], rcond=None)
    beta[np.abs(beta) < 1e-12] = 0.0
    if not np.allclose(Y[:, ind] @ beta, Y[:, dep], atol=1e-9 * np.abs(Y).max()):
        raise RuntimeError("base_parameters: the dependent columns are not combinations of the independent")
    names = []
    for r, j in enumerate(ind):
        terms = [THETA.fields[j]] + [
            f"{beta[r, c]:+.6g} {THETA.fields[d]}" for c, d in enumerate(dep) if beta[r, c] != 0.0
        ]
        names.append(" ".join(terms))
    return BaseParameters(tuple(int(i) for i in ind), tuple(int(d) for d in dep), beta, tuple(names))
