"""The paper's configuration-space controller u_config: a cascaded (position -> velocity) PID per shoulder.

Paper, Sec. V-A:  u_i,config = PID(PID(q_i^d - q_i, theta_pos) + qdot_i^d - qdot_i, theta_vel),  i = 2, 3.

The law, its defaults and its order of operations are the firmware's (``embedded/firmware/
controller_defaults.h``); per actuated joint, with dt = 1 / rate:

    e_q   = q_d - q
    v_cmd = Kp_pos e_q + Ki_pos I_pos + Kd_pos (v_d - v)
    e_v   = v_cmd + v_d - v
    tau_u = Kp_vel e_v + Ki_vel I_vel + Kd_vel (e_v - e_v_prev) / dt  (+ u_ff) (+ u_add)
    tau   = clamp(tau_u, -tau_max, tau_max)

after which I_pos += e_q dt and I_vel += e_v dt, except (conditional-integration anti-windup) while
|tau_u| > tau_max and the loop's error has the sign of tau_u; then |I| <= I_max. e_v_prev = e_v at the
first sample (no derivative kick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from ..layout import SWING_STATE, Layout
from ..params import GM6020, check_positive, check_real

__all__ = [
    "PID_STATE",
    "check_gain",
    "PidGains",
    "CascadedPidParams",
    "CascadedPid",
    "PidLawState",
    "cascaded_pid_law",
    "law_constants",
    "law_sample",
    "law_sample_ff_kernel",
]

_QA, _VA = SWING_STATE.slice("q_actuated"), SWING_STATE.slice("v_actuated")


def check_gain(owner: str, name: str, value: float) -> None:
    """Raise ValueError unless ``value`` is a finite real number >= 0 (``owner.name`` in the message)."""
    check_real(owner, name, value, 0.0)


@dataclass(frozen=True)
class PidGains:
    """Gains of one PID loop, o = kp e + ki int(e) + kd de/dt.

    Units for the position loop (output: velocity command, rad/s): kp 1/s, ki 1/s^2, kd 1 (acts on
    v_d - v). For the velocity loop (output: torque, N m): kp N m s/rad, ki N m/rad, kd N m s^2/rad.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            check_gain("PidGains", name, getattr(self, name))

    def scaled(self, factor: float) -> PidGains:
        """All three gains times ``factor`` (> 0)."""
        check_positive("PidGains.scaled", "factor", factor)
        return PidGains(self.kp * factor, self.ki * factor, self.kd * factor)


@dataclass(frozen=True)
class CascadedPidParams:
    """Parameters of :class:`CascadedPid`; the defaults equal ``embedded/firmware/controller_defaults.h``.

    Attributes:
        position: outer loop gains (``BD_PID_POS_*``).
        velocity: inner loop gains (``BD_PID_VEL_*``).
        rate_hz: sample rate of the law (``BD_CTRL_RATE_HZ``; the MCU's 1 kHz loop).
        integrator_limit: |I| <= I_max for both loops' integrators (``BD_PID_I_MAX``; rad s and rad).
        torque_limit_nm: |tau| <= tau_max (``BD_TAU_MAX``; default the robot's motor,
            ``params.GM6020.continuous_torque_nm``); None: no limit.
        feedforward: add the plan's u* (input port ``u_feedforward``) before saturation (``BD_UFF_ENABLE``).
        anti_windup: conditional integration while saturated (switch off only to study wind-up).
    """

    position: PidGains = field(default_factory=lambda: PidGains(20.0, 0.0, 0.0))
    velocity: PidGains = field(default_factory=lambda: PidGains(1.0, 0.0, 0.0))
    rate_hz: float = 1000.0
    integrator_limit: float = 1.0
    torque_limit_nm: float | None = GM6020.continuous_torque_nm
    feedforward: bool = False
    anti_windup: bool = True

    def __post_init__(self) -> None:
        for name in ("position", "velocity"):
            if not isinstance(getattr(self, name), PidGains):
                raise ValueError(f"CascadedPidParams.{name} = {getattr(self, name)!r}: must be a PidGains")
        check_positive("CascadedPidParams", "rate_hz", self.rate_hz, "Hz")
        if not (
            isinstance(self.integrator_limit, (int, float))
            and self.integrator_limit >= 0
            and not math.isnan(self.integrator_limit)
        ):
            raise ValueError(
                f"CascadedPidParams.integrator_limit = {self.integrator_limit!r}: "
                "must be >= 0 (inf: no clamp)"
            )
        if self.torque_limit_nm is not None:
            check_positive("CascadedPidParams", "torque_limit_nm", self.torque_limit_nm, "N m, or None")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def tau_max(self) -> float:
        """The saturation bound (inf without a limit)."""
        return math.inf if self.torque_limit_nm is None else float(self.torque_limit_nm)

    def replace(self, **changes) -> CascadedPidParams:
        return replace(self, **changes)

    def scaled_for_inertia(
        self, inertia_ratio: float, torque_ratio: float | None = None
    ) -> CascadedPidParams:
        """Gains for a robot whose joint inertias are ``inertia_ratio`` times larger.

        The outer loop's output is a velocity, so its gains are kept; the inner loop's gains (torque per
        velocity error) scale with the inertia, which keeps both loops' bandwidths. The torque limit
        scales with ``torque_ratio`` (default: the same ratio).
        """
        torque_ratio = inertia_ratio if torque_ratio is None else torque_ratio
        limit = None if self.torque_limit_nm is None else self.torque_limit_nm * torque_ratio
        return replace(self, velocity=self.velocity.scaled(inertia_ratio), torque_limit_nm=limit)


@dataclass
class PidLawState:
    """The law's memory for both joints: integrators, previous velocity error, and whether it has run."""

    i_pos: np.ndarray
    i_vel: np.ndarray
    e_v_prev: np.ndarray
    started: bool = False

    @classmethod
    def zeros(cls) -> PidLawState:
        return cls(np.zeros(2), np.zeros(2), np.zeros(2), False)


PID_STATE = Layout("PidState", i_pos=2, i_vel=2, e_v_prev=2, started=1, torque=2, u_config=2)
"""Layout of :class:`CascadedPid`'s discrete state (per loop: [q2, q3] joints)."""
_I_POS, _I_VEL, _E_V_PREV, _TORQUE, _U_CONFIG = (
    PID_STATE.slice(f) for f in ("i_pos", "i_vel", "e_v_prev", "torque", "u_config")
)
_STARTED = PID_STATE.index("started")
_K_QA, _K_QA_END, _K_VA, _K_VA_END = _QA.start, _QA.stop, _VA.start, _VA.stop  # the actuated rows of x
# the same, as first indices (numba reads them as compile-time constants)
_K_I_POS, _K_I_VEL, _K_E_V_PREV, _K_TORQUE, _K_U_CONFIG = (
    sl.start for sl in (_I_POS, _I_VEL, _E_V_PREV, _TORQUE, _U_CONFIG)
)
_ZERO2 = np.zeros(2)


def cascaded_pid_law(
    params: CascadedPidParams, q_d, v_d, q, v, memory: PidLawState, u_add=None
) -> tuple[np.ndarray, np.ndarray, PidLawState]:
    """One sample of the cascaded PID for the two actuated joints.

    Args:
        q_d, v_d, q, v: desired and measured (q2, q3) and their rates (2-vectors, rad and rad/s).
        memory: the law's state before the sample.
        u_add: torque added before saturation (feedforward u_ff and/or alpha u_task), default 0.

    Returns:
        tuple: ``(tau, u_config, memory')``: the saturated command, the PID's own (unsaturated) torque and
        the updated memory.
    """
    state = np.zeros(PID_STATE.size)
    state[_I_POS], state[_I_VEL], state[_E_V_PREV] = memory.i_pos, memory.i_vel, memory.e_v_prev
    state[_STARTED] = 1.0 if memory.started else 0.0
    out = np.empty(PID_STATE.size)
    _law(params, q_d, v_d, q, v, np.zeros(2) if u_add is None else u_add, state, out)
    new = PidLawState(out[_I_POS].copy(), out[_I_VEL].copy(), out[_E_V_PREV].copy(), True)
    return out[_TORQUE].copy(), out[_U_CONFIG].copy(), new


def _law(params: CascadedPidParams, q_d, v_d, q, v, u_add, state: np.ndarray, out: np.ndarray) -> None:
    """The law on :data:`PID_STATE` vectors: ``state`` before the sample -> ``out`` after it."""
    _pid_kernel(*_constants(params), _f(q_d), _f(v_d), _f(q), _f(v), _f(u_add), state, out)


def _f(a) -> np.ndarray:
    return a if isinstance(a, np.ndarray) and a.dtype == np.float64 else np.asarray(a, float)


def _constants(params: CascadedPidParams) -> tuple:
    """The law's scalar parameters in :func:`_pid_kernel`'s order."""
    g_pos, g_vel = params.position, params.velocity
    return (
        g_pos.kp, g_pos.ki, g_pos.kd, g_vel.kp, g_vel.ki, g_vel.kd, params.period_s, params.tau_max,
        float(params.integrator_limit), params.anti_windup,
    )  # fmt: skip


def law_constants(params: CascadedPidParams) -> tuple:
    """The law's scalar parameters, for :func:`law_sample`."""
    return _constants(params)


def law_sample(constants: tuple, q_d, v_d, x, u_ff, u_add, state: np.ndarray, out: np.ndarray) -> None:
    """One active sample of :class:`CascadedPid` on :data:`PID_STATE` vectors (``state`` before -> ``out``
    after): the law on the actuated joints of the swing state ``x`` (6) with ``u_add`` (2, the feedforward
    plus any added torque, float arrays) added before saturation; ``u_config`` includes ``u_ff`` (None:
    no feedforward). ``constants``: :func:`law_constants`. For systems that run the law inside their own
    update (the traverse's fused core)."""
    _pid_kernel(*constants, q_d, v_d, x[_QA], x[_VA], u_add, state, out)
    if u_ff is not None:
        out[_U_CONFIG] += u_ff


@njit(cache=True)
def law_sample_ff_kernel(kp_p, ki_p, kd_p, kp_v, ki_v, kd_v, dt, tau_max, i_max, anti_windup, q_d, v_d, x,
                         u_ff, state, out):  # fmt: skip
    """:func:`law_sample` compiled, with the feedforward ``u_ff`` as the only added torque (arguments: the
    :func:`law_constants`, then q_d, v_d, x, u_ff, state, out), for compiled callers."""
    _pid_kernel(kp_p, ki_p, kd_p, kp_v, ki_v, kd_v, dt, tau_max, i_max, anti_windup, q_d, v_d,
                x[_K_QA:_K_QA_END], x[_K_VA:_K_VA_END], u_ff, state, out)  # fmt: skip
    for j in range(2):
        out[_K_U_CONFIG + j] += u_ff[j]


@njit(cache=True)
def _pid_kernel(kp_p, ki_p, kd_p, kp_v, ki_v, kd_v, dt, tau_max, i_max, anti_windup, q_d, v_d, q, v, u_add,
                state, out):  # fmt: skip
    # Per joint in scalars: the law of the module docstring, in the firmware's order of operations; the
    # same IEEE operations as a Python loop (no fast-math, no vector reductions). It runs at 1 kHz in every
    # simulation. Layout of state and out: PID_STATE.
    for j in range(2):
        i_pos, i_vel, e_v_prev = state[_K_I_POS + j], state[_K_I_VEL + j], state[_K_E_V_PREV + j]
        e_q = q_d[j] - q[j]
        rate_err = v_d[j] - v[j]
        v_cmd = kp_p * e_q + ki_p * i_pos + kd_p * rate_err
        e_v = v_cmd + rate_err
        if state[_STARTED] == 0.0:
            e_v_prev = e_v  # the first sample: no derivative kick
        u_j = kp_v * e_v + ki_v * i_vel + kd_v * (e_v - e_v_prev) / dt
        tau_u = u_j + u_add[j]
        saturated = abs(tau_u) > tau_max
        hold_pos = anti_windup and saturated and ((e_q > 0 and tau_u > 0) or (e_q < 0 and tau_u < 0))
        hold_vel = anti_windup and saturated and ((e_v > 0 and tau_u > 0) or (e_v < 0 and tau_u < 0))
        out[_K_I_POS + j] = min(max(i_pos if hold_pos else i_pos + e_q * dt, -i_max), i_max)
        out[_K_I_VEL + j] = min(max(i_vel if hold_vel else i_vel + e_v * dt, -i_max), i_max)
        out[_K_E_V_PREV + j] = e_v
        out[_K_TORQUE + j] = min(max(tau_u, -tau_max), tau_max)
        out[_K_U_CONFIG + j] = u_j
    out[_STARTED] = 1.0




class CascadedPid(LeafSystem):
    """Sampled cascaded PID for the shoulders q2, q3 (zero-order hold between samples).

    Input ports:
        ``state`` (6): the plant's x = [q1, q2, q3, v1, v2, v3] (or a sensor model's estimate of it).
        ``q_desired`` (2): desired actuated joint angles [q2_d, q3_d] (rad); only the actuated joints are
            inputs, q1 is not controllable by this loop.
        ``v_desired`` (2): their desired rates (rad/s).
        ``u_feedforward`` (2): the plan's u* (N m); declared only with ``params.feedforward``.
        ``u_add`` (2): torque added before saturation (the tracking controller connects alpha u_task);
            declared only with ``u_add_input``.
        ``active`` (1): declared only with ``gated``; while < 0.5 the law is idle: memory reset (so the
            next active sample is a first sample, with no derivative kick) and zero torque.
    Output ports:
        ``torque`` (2): the saturated command for the shoulder motors (N m), held between samples.
        ``u_config`` (2): the PID's own torque (plus u_ff), before saturation (N m); for plots.

    Discrete state (:data:`PID_STATE`): I_pos (2), I_vel (2), e_v_prev (2), started flag, torque (2),
    u_config (2).
    The first sample is at t = 0.
    """

    def __init__(
        self, params: CascadedPidParams | None = None, u_add_input: bool = False, gated: bool = False
    ):
        super().__init__()
        self.params = params or CascadedPidParams()
        if not isinstance(self.params, CascadedPidParams):
            raise ValueError(f"CascadedPid(params={params!r}): params must be a CascadedPidParams")
        self._state = self.DeclareVectorInputPort("state", 6)
        self._q_d = self.DeclareVectorInputPort("q_desired", 2)
        self._v_d = self.DeclareVectorInputPort("v_desired", 2)
        self._u_ff = self.DeclareVectorInputPort("u_feedforward", 2) if self.params.feedforward else None
        self._u_add = self.DeclareVectorInputPort("u_add", 2) if u_add_input else None
        self._active = self.DeclareVectorInputPort("active", 1) if gated else None
        self._xd = self.DeclareDiscreteState(PID_STATE.size)
        self._constants = _constants(self.params)
        self.DeclarePeriodicDiscreteUpdateEvent(self.params.period_s, 0.0, self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort(
            "torque", BasicVector(2), self._calc_torque, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "u_config", BasicVector(2), self._calc_u_config, prerequisites_of_calc=ticket
        )

    def _update(self, context, discrete_state) -> None:
        if self._active is not None and self._active.Eval(context)[0] < 0.5:
            xd = discrete_state.get_mutable_vector(self._xd)
            if xd.get_value().any():  # idle: memory reset, zero torque (already so while it stays idle)
                xd.SetZero()
            return
        xd = context.get_discrete_state(self._xd).get_value()
        x = self._state.Eval(context)
        if np.shape(x) != (6,):
            raise ValueError(f"CascadedPid: state input has size {np.size(x)}, expected 6")
        u_ff = None if self._u_ff is None else self._u_ff.Eval(context)
        u_add = _ZERO2 if u_ff is None else u_ff
        if self._u_add is not None:
            u_add = self._u_add.Eval(context) if u_ff is None else u_ff + self._u_add.Eval(context)
        out = np.empty(PID_STATE.size)
        q_d, v_d = self._q_d.Eval(context), self._v_d.Eval(context)
        law_sample(self._constants, _f(q_d), _f(v_d), x, u_ff, _f(u_add), xd, out)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(out)

    def _calc_torque(self, context, output) -> None:
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[_TORQUE])

    def _calc_u_config(self, context, output) -> None:
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[_U_CONFIG])

    # -- convenience -----------------------------------------------------------------------------
    def integrators(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(I_pos, I_vel) in ``context`` (this system's context)."""
        xd = context.get_discrete_state(self._xd).get_value()
        return PID_STATE.read(xd, "i_pos").copy(), PID_STATE.read(xd, "i_vel").copy()
