"""Reference signals of one swing for the tracking controller, from a planning.SwingPlan.

The references are the plan's forward pass through the model (paper, Sec. V-A): q_d, v_d (cubic Hermite),
the plan's u* (zero-order hold) and the swing hand's p_d = FK(q_d), pdot_d, pddot_d. Before t = 0 and after
the plan's end T they are clamped: positions (q_d, p_d) hold their end values and all rates and
accelerations are zero (a held reference is at rest, so the PID's position and velocity loops agree); u*
holds its last value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer
from pydrake.trajectories import PiecewisePolynomial

from ..layout import SWING_STATE, Layout
from ..model import SwingModel
from ..params import check_real
from ..planning import SwingPlan

__all__ = [
    "NO_SWING",
    "SWING_CLOCK",
    "SIGNALS",
    "ReferenceTrajectories",
    "as_references",
    "SwingClock",
    "SwingReference",
]

_Q, _V = SWING_STATE.slice("q"), SWING_STATE.slice("v")


SIGNALS = ("q", "v", "u", "p", "pdot", "pddot")
"""The signals of :meth:`ReferenceTrajectories.at`."""
_RATES = {"v", "pdot", "pddot"}  # zero outside [0, T]
_JOINT_SIGNALS, _HAND_SIGNALS = ("q", "v", "u"), ("p", "pdot", "pddot")


def _rows(name: str, traj: PiecewisePolynomial, rows: int) -> PiecewisePolynomial:
    if not isinstance(traj, PiecewisePolynomial) or traj.rows() != rows or traj.cols() != 1:
        shape = (traj.rows(), traj.cols()) if isinstance(traj, PiecewisePolynomial) else type(traj).__name__
        raise ValueError(
            f"ReferenceTrajectories.{name}: expected a PiecewisePolynomial with {rows} rows "
            f"and 1 column, got {shape}"
        )
    return traj


@dataclass(frozen=True)
class ReferenceTrajectories:
    """The desired signals of one swing (SI units; hand coordinates world (x, z), holding bar at origin).

    Attributes:
        q: desired joint angles (3 rows); v: their rates (3 rows); u: the plan's u* (2 rows).
        p: the swing hand's desired position (2 rows); pdot, pddot: its velocity and acceleration.
        target_bar: (2,) the bar the swing hand should catch at the end.
    """

    q: PiecewisePolynomial
    v: PiecewisePolynomial
    u: PiecewisePolynomial
    p: PiecewisePolynomial
    pdot: PiecewisePolynomial
    pddot: PiecewisePolynomial
    target_bar: np.ndarray

    def __post_init__(self) -> None:
        for name, rows in (("q", 3), ("v", 3), ("u", 2), ("p", 2), ("pdot", 2), ("pddot", 2)):
            _rows(name, getattr(self, name), rows)
        t0, t1 = self.q.start_time(), self.q.end_time()
        if not (abs(t0) < 1e-12 and t1 > 0):
            raise ValueError(
                f"ReferenceTrajectories: q must start at t = 0 and end at T > 0, got [{t0}, {t1}]"
            )
        object.__setattr__(self, "target_bar", np.asarray(self.target_bar, float).reshape(2))

    @property
    def duration_s(self) -> float:
        return float(self.q.end_time())

    @property
    def x0(self) -> np.ndarray:
        """The reference's initial state [q_d(0), v_d(0)]."""
        return np.concatenate([self.q.value(0.0).ravel(), self.v.value(0.0).ravel()])

    @classmethod
    def from_plan(cls, plan) -> ReferenceTrajectories:
        """From a :class:`~brach_drake.planning.SwingPlan`: q_desired, v_desired, u_desired, hand refs."""
        p, pdot, pddot = plan.hand_references()
        return cls(
            plan.q_desired(),
            plan.v_desired(),
            plan.u_desired(),
            p,
            pdot,
            pddot,
            np.array([plan.spacing_m, plan.height_m]),
        )

    @classmethod
    def from_states(cls, model: SwingModel, t, x, u, target_bar=None) -> ReferenceTrajectories:
        """From sampled states x (N+1, 6) and torques u (N or N+1, 2) of a trajectory of ``model``.

        Joint accelerations come from the model's dynamics; the hand references from its kinematics.
        ``target_bar`` defaults to the final hand position.
        """
        t, x, u = np.asarray(t, float), np.asarray(x, float), np.asarray(u, float)
        if x.ndim != 2 or x.shape[1] != 6 or t.shape != (x.shape[0],):
            raise ValueError(f"from_states: need t (N+1,) and x (N+1, 6), got {t.shape} and {x.shape}")
        if u.shape == (x.shape[0] - 1, 2):
            u = np.vstack([u, u[-1:]])
        if u.shape != (x.shape[0], 2):
            raise ValueError(f"from_states: u must be (N, 2) or (N+1, 2), got {u.shape}")
        qdd = np.array([model.accelerations(xi[_Q], xi[_V], ui) for xi, ui in zip(x, u, strict=True)])
        p = np.array([model.hand_position(xi[_Q]) for xi in x])
        J = np.array([model.hand_jacobian(xi[_Q]) for xi in x])
        pdot = np.einsum("nij,nj->ni", J, x[:, _V])
        pddot = np.einsum("nij,nj->ni", J, qdd) + np.array(
            [model.hand_jacobian_dot_times_v(xi[_Q], xi[_V]) for xi in x]
        )
        bar = p[-1] if target_bar is None else target_bar
        return cls(
            PiecewisePolynomial.CubicHermite(t, x[:, _Q].T, x[:, _V].T),
            PiecewisePolynomial.CubicHermite(t, x[:, _V].T, qdd.T),
            PiecewisePolynomial.ZeroOrderHold(t, u.T),
            PiecewisePolynomial.CubicHermite(t, p.T, pdot.T),
            PiecewisePolynomial.CubicHermite(t, pdot.T, pddot.T),
            PiecewisePolynomial.FirstOrderHold(t, pddot.T),
            bar,
        )

    def at(self, t: float, signals=SIGNALS) -> dict[str, np.ndarray]:
        """The ``signals`` (default all, :data:`SIGNALS`) at time ``t``, clamped (module docstring)."""
        T = self.duration_s
        tc = min(max(float(t), 0.0), T)
        rate = 1.0 if 0.0 <= t <= T else 0.0  # a clamped reference is at rest
        return {
            name: (rate * traj.value(tc).ravel() if is_rate else traj.value(tc).ravel())
            for name, traj, is_rate in ((n, getattr(self, n), n in _RATES) for n in signals)
        }

    def sample(self, t) -> dict[str, np.ndarray]:
        """:meth:`at` for an array of times: each entry (len(t), n)."""
        rows = [self.at(ti) for ti in np.asarray(t, float)]
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}


NO_SWING = -1.0
"""``swing_clock[0]`` while no swing is active."""
SWING_CLOCK = Layout("SwingClock", swing_index=1, time_s=1)
"""Layout of a ``swing_clock`` signal: [swing index (NO_SWING outside swings), time since it started (s)]."""
_CLOCK_INDEX, _CLOCK_TIME = SWING_CLOCK.index("swing_index"), SWING_CLOCK.index("time_s")


def as_references(plans) -> list[ReferenceTrajectories]:
    """A list of ReferenceTrajectories from one SwingPlan / ReferenceTrajectories or a sequence of them."""
    if isinstance(plans, (ReferenceTrajectories, SwingPlan)):
        plans = [plans]
    refs = []
    for i, p in enumerate(plans):
        if isinstance(p, ReferenceTrajectories):
            refs.append(p)
        elif isinstance(p, SwingPlan):
            refs.append(ReferenceTrajectories.from_plan(p))
        else:
            raise ValueError(f"plans[{i}] is a {type(p).__name__}: need a SwingPlan or ReferenceTrajectories")
    if not refs:
        raise ValueError("need at least one SwingPlan or ReferenceTrajectories")
    return refs


class SwingClock(LeafSystem):
    """The swing clock of a single swing: output ``swing_clock`` (2) = [0, t - start_s] from ``start_s`` on,
    [-1, 0] before (no swing active). The traverse's sequencer outputs the same signal for its swings.

    Output ports:
        ``swing_clock``: [0, t - start_s] from start_s on, [-1, 0] before (no swing active)
    """

    def __init__(self, start_s: float = 0.0):
        super().__init__()
        self.start_s = check_real("SwingClock", "start_s", start_s, 0.0, unit="s")
        self.DeclareVectorOutputPort(
            "swing_clock",
            BasicVector(SWING_CLOCK.size),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output) -> None:
        tau = context.get_time() - self.start_s
        output.SetFromVector(
            SWING_CLOCK.zeros(swing_index=0.0, time_s=tau)
            if tau >= 0
            else SWING_CLOCK.zeros(swing_index=NO_SWING)
        )


# Output ports of SwingReference: name -> (key of ReferenceTrajectories.at, rows taken).
_OUTPUTS = {
    "q_desired": ("q", slice(1, 3)),
    "v_desired": ("v", slice(1, 3)),
    "x_desired": ("x", slice(0, 6)),
    "u_desired": ("u", slice(0, 2)),
    "p_desired": ("p", slice(0, 2)),
    "pdot_desired": ("pdot", slice(0, 2)),
    "pddot_desired": ("pddot", slice(0, 2)),
}


class SwingReference(LeafSystem):
    """The references of the active swing of a sequence (clamped outside [0, T]; see the module docstring).

    Input port: ``swing_clock`` (2) = [swing_index, time since that swing started (s)], swing_index -1
    when no swing is active (:class:`SwingClock` for a single swing, the traverse's sequencer for a ladder).
    Output ports: ``q_desired`` (2: q2, q3), ``v_desired`` (2), ``x_desired`` (6: all of [q, v]),
    ``u_desired`` (2: u*), ``p_desired``, ``pdot_desired``, ``pddot_desired`` (2 each: hand x, z), and
    ``active`` (1: 1 while a swing is active, else 0). While no swing is active the references are those
    of swing 0 at its start, at rest (a consumer gated by ``active`` does not use them).

    Input ports:
        ``swing_clock``: [swing_index, time since that swing started (s)]; index -1: no swing active

    Output ports:
        ``q_desired``: the active plan's q2, q3 (rad)
        ``v_desired``: their rates (rad/s)
        ``x_desired``: the plan's whole state [q, v]
        ``u_desired``: the plan's u* (N m)
        ``p_desired``: the swing hand's desired (x, z) (m)
        ``pdot_desired``: its desired velocity (m/s)
        ``pddot_desired``: its desired acceleration (m/s^2)
        ``active``: 1 while a swing is active, else 0
    """

    def __init__(self, references):
        super().__init__()
        self.references = as_references(references)
        self._clock = self.DeclareVectorInputPort("swing_clock", SWING_CLOCK.size)
        # the joint signals and the hand signals (read only by a task-space term), each computed once per
        # swing-clock value and shared by their ports
        self._signals = {
            group: self.DeclareCacheEntry(
                f"{group}_signals",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(dict()),
                    calc=lambda context, value, names=names: value.set_value(self._at(context, names)),
                ),
                {self._clock.ticket()},
            )
            for group, names in (("joint", _JOINT_SIGNALS), ("hand", _HAND_SIGNALS))
        }
        for name, (key, rows) in _OUTPUTS.items():
            n = rows.stop - rows.start
            entry = self._signals["hand" if key in _HAND_SIGNALS else "joint"]
            calc = self._make_calc(entry, key, rows)
            self.DeclareVectorOutputPort(name, BasicVector(n), calc, prerequisites_of_calc={entry.ticket()})
        self.DeclareVectorOutputPort(
            "active", BasicVector(1), self._calc_active, prerequisites_of_calc={self._clock.ticket()}
        )

    @property
    def reference(self) -> ReferenceTrajectories:
        """The first swing's references (the only ones of a single swing)."""
        return self.references[0]

    def _at(self, context, signals) -> dict[str, np.ndarray]:
        clock = self._clock.Eval(context)
        k, tau = int(round(clock[_CLOCK_INDEX])), float(clock[_CLOCK_TIME])
        if k < 0:
            r = self.references[0].at(-1.0, signals)
        elif k < len(self.references):
            r = self.references[k].at(tau, signals)
        else:
            raise ValueError(
                f"SwingReference: swing_clock index {k} but only {len(self.references)} swings are planned"
            )
        if "q" in r:
            r["x"] = np.concatenate([r["q"], r["v"]])
        return r

    @staticmethod
    def _make_calc(entry, key, rows):
        def calc(context, output):
            output.SetFromVector(entry.Eval(context)[key][rows])

        return calc

    def _calc_active(self, context, output) -> None:
        output.SetAtIndex(0, 1.0 if self._clock.Eval(context)[_CLOCK_INDEX] >= 0 else 0.0)
