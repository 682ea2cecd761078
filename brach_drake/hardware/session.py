"""Operator session: the paper's GUI buttons (upload the swing, move to the initial configuration, start the
swing) on top of a :class:`~brach_drake.hardware.interface.HardwareInterface` in a running Drake simulator,
and a live matplotlib plot of desired against actual joints.

With real hardware the simulator runs at real time (``simulator.set_target_realtime_rate(1.0)``); in the
loop with the host-built firmware it runs as fast as the lockstep allows. The session only ever advances
the simulator: every wait is in the context's time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..params import PAPER_ROBOT, RobotParams
from . import protocol as p
from .interface import CommandQueue, Connect, HardwareInterface, Send, Upload

_ERRORS = {
    c.__name__: c
    for c in (
        p.NackError,
        p.LinkTimeoutError,
        p.McuResetError,
        p.VersionMismatchError,
        p.ProtocolError,
        p.TrajectoryError,
    )
}


def _error(name: str, message: str) -> p.ProtocolError:
    cls = _ERRORS.get(name, p.ProtocolError)
    if cls is p.NackError:  # already formatted by the interface
        e = p.ProtocolError.__new__(p.NackError)
        p.ProtocolError.__init__(e, message)
        return e
    return cls(message)


def _get(plan, name):
    if isinstance(plan, dict):
        return plan.get(name)
    return getattr(plan, name, None)


def plan_to_points(plan, params: RobotParams = PAPER_ROBOT, use_uff: bool = True) -> np.ndarray:
    """(N, 15) trajectory points ``t, q_d[3], v_d[3], p_d[2], pdot_d[2], pddot_d[2], u_ff[2]`` from a plan.

    ``plan`` is a mapping or an object with arrays ``t`` (N,), ``q_d`` (N, 3), ``v_d`` (N, 3) and optionally
    ``p_d``, ``pdot_d``, ``pddot_d`` (N, 2) and ``u_ff`` (N or N-1, 2); or a
    :class:`~brach_drake.planning.SwingPlan`-like object with ``t``, ``x`` (N, 6), ``u`` (N-1, 2) and
    ``hand_references()``. Missing hand references come from the closed-form kinematics of ``params``
    (p_d = FK(q_d), pdot_d = J v_d, pddot_d by differentiating pdot_d); a missing u_ff is zero.
    """
    t = np.asarray(_get(plan, "t"), float) if _get(plan, "t") is not None else None
    if t is None or t.ndim != 1:
        raise p.TrajectoryError("plan needs a 1-D time array 't'")
    q_d, v_d = _get(plan, "q_d"), _get(plan, "v_d")
    x = _get(plan, "x")
    if q_d is None and x is not None:
        x = np.asarray(x, float)
        q_d, v_d = SWING_STATE.read(x, "q"), SWING_STATE.read(x, "v")
    if q_d is None or v_d is None:
        raise p.TrajectoryError("plan needs q_d and v_d (N, 3) arrays, or a state array x (N, 6)")
    q_d, v_d = np.asarray(q_d, float), np.asarray(v_d, float)
    n = len(t)
    if q_d.shape != (n, 3) or v_d.shape != (n, 3):
        raise p.TrajectoryError(f"q_d and v_d must have shape ({n}, 3), got {q_d.shape} and {v_d.shape}")
    p_d, pdot_d, pddot_d = (_get(plan, k) for k in ("p_d", "pdot_d", "pddot_d"))
    refs = _get(plan, "hand_references")
    if p_d is None and callable(refs):
        trajs = refs()
        p_d, pdot_d, pddot_d = (np.array([tr.value(ti).ravel() for ti in t]) for tr in trajs)
    if p_d is None:
        p_d = np.array([hand_position(params, q) for q in q_d])
    if pdot_d is None:
        L = params.arm_length_m
        x_d = np.column_stack([q_d, v_d])
        phi1, phi3 = SWING_STATE.read(x_d, "q1"), q_d.sum(axis=1)
        w1, w3 = SWING_STATE.read(x_d, "v1"), v_d.sum(axis=1)
        pdot_d = np.column_stack(
            [L * (np.cos(phi1) * w1 - np.cos(phi3) * w3), L * (np.sin(phi1) * w1 - np.sin(phi3) * w3)]
        )
    if pddot_d is None:
        pddot_d = np.gradient(np.asarray(pdot_d, float), t, axis=0)
    u_ff = _get(plan, "u_ff")
    if u_ff is None:
        u_ff = _get(plan, "u")
    u_ff = np.zeros((n, 2)) if u_ff is None or not use_uff else np.asarray(u_ff, float)
    if u_ff.shape == (n - 1, 2):
        u_ff = np.vstack([u_ff, u_ff[-1:]])
    pts = np.column_stack(
        [
            t - t[0],
            q_d,
            v_d,
            np.asarray(p_d, float),
            np.asarray(pdot_d, float),
            np.asarray(pddot_d, float),
            u_ff,
        ]
    )
    return p.validate_points(pts)



@dataclass(frozen=True)
class OnboardMpc:
    """A TVLQR schedule the MCU re-plans along by itself: :meth:`HardwareSession.upload_tvlqr` (and so
    :func:`~brach_drake.hardware.in_the_loop.run_swing_in_the_loop`'s ``tvlqr_schedule``) uploads it with the
    onboard MPC on. ``t``, ``x``, ``u``, ``K`` are the schedule's."""

    schedule: object
    onboard_mpc: bool = True

    @property
    def t(self):
        return self.schedule.t

    @property
    def x(self):
        return self.schedule.x

    @property
    def u(self):
        return self.schedule.u

    @property
    def K(self):
        return self.schedule.K

class HardwareSession:
    """Drive a ``HardwareInterface`` whose ``command`` input is not connected in the diagram.

    The button methods check their values against the MCU's limits first (``protocol.check_command()``:
    a :class:`~brach_drake.hardware.protocol.CommandError`, a ValueError, before anything is sent).

    Args:
        simulator: the Drake Simulator of the diagram that contains ``hw``.
        hw: the HardwareInterface.
        max_wait_s: default time limit of a blocking call (simulated/context time).
        on_step: optional ``callable(session)`` run after every advance of the simulator (a live plot, or
            a test rig that holds the plant while the robot hangs from two bars).
    """

    def __init__(self, simulator, hw: HardwareInterface, max_wait_s: float = 10.0, on_step=None):
        self.simulator = simulator
        self.hw = hw
        self.max_wait_s = max_wait_s
        self._root = simulator.get_mutable_context()
        self._ctx = hw.GetMyMutableContextFromRoot(self._root)
        self._queue = CommandQueue()
        self.points: np.ndarray | None = None
        self.log: list[p.Telemetry] = []
        self.arrivals: list[float] = []
        """context time at which each logged telemetry frame was read"""
        self._batch_seen = 0
        self.on_step = on_step
        hw.GetInputPort("command").FixValue(self._ctx, self._queue)

    # -- plumbing --------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._root.get_time()

    @property
    def status(self):
        return self.hw.hw_state(self._ctx)

    def step(self, dt: float | None = None) -> None:
        """Advance the simulator by ``dt`` (default one interface period), collecting telemetry."""
        dt = self.hw.period_s if dt is None else dt
        end = self.time + dt
        while self.time < end - 1e-12:
            self.simulator.AdvanceTo(min(end, self.time + self.hw.period_s))
            s = self.status
            if s.batch_id != self._batch_seen:
                self._batch_seen = s.batch_id
                self.log.extend(s.telemetry_batch)
                self.arrivals.extend([self.time] * len(s.telemetry_batch))
            if self.on_step is not None:
                self.on_step(self)

    def run_for(self, seconds: float) -> None:
        self.step(seconds)

    def submit(self, request) -> int:
        self._queue, serial = self._queue.append(request)
        self.hw.GetInputPort("command").FixValue(self._ctx, self._queue)
        return serial

    def wait(self, serial: int, timeout_s: float | None = None):
        limit = self.time + (self.max_wait_s if timeout_s is None else timeout_s)
        while self.time < limit:
            self.step()
            r = self.status.result(serial)
            if r is not None:
                if not r.ok:
                    raise _error(r.error, r.message)
                return r
        raise p.LinkTimeoutError(f"request {serial} not finished within {timeout_s or self.max_wait_s} s")

    def request(self, request, timeout_s: float | None = None):
        return self.wait(self.submit(request), timeout_s)

    # -- the GUI's buttons -------------------------------------------------------------------------
    def connect(
        self, telemetry_period_ms: int = 10, link_timeout_ms: int = 500, params: RobotParams = PAPER_ROBOT
    ) -> p.HelloReply:
        """Handshake (protocol version, the robot ``params`` the MCU runs on) and link configuration."""
        config = p.check_command(p.Config(telemetry_period_ms, link_timeout_ms))
        self.request(Connect(config=config, robot=p.robot_model(params)))
        return self.status.hello

    def upload(self, plan, params: RobotParams | None = None, use_uff: bool = False):
        """Send a swing plan (see :func:`plan_to_points`); ``use_uff`` adds the plan's torques on the MCU.

        ``params``: the robot the plan was made for (default: the plan's own ``params`` if it has them, else
        the paper's robot). The MCU refuses the plan (NackError ROBOT_MISMATCH) if that is not the robot of
        the session (:meth:`connect`)."""
        if params is None:
            params = _get(plan, "params") if isinstance(_get(plan, "params"), RobotParams) else PAPER_ROBOT
        pts = plan if isinstance(plan, np.ndarray) else plan_to_points(plan, params, use_uff=use_uff)
        self.points = p.validate_points(pts)
        n_chunks = -(-len(self.points) // p.MAX_CHUNK_POINTS)
        timeout = max(self.max_wait_s, 0.05 * n_chunks + 2.0)
        upload = Upload(self.points, flags=1 if use_uff else 0, robot=p.robot_model(params))
        return self.request(upload, timeout)

    def upload_tvlqr(self, schedule, params: RobotParams = PAPER_ROBOT, onboard_mpc: bool | None = None):
        """Send a TVLQR schedule (any object with ``t`` (M+1,), ``x`` (M+1, 6), ``u`` (M, 2), ``K`` (M, 2, 6),
        e.g. a :class:`~brach_drake.control.tvlqr.GainSchedule`) as knots: the MCU's swing then runs
        u = u* + K (x_hat - x*). ``params``: the robot the schedule was made for (else ROBOT_MISMATCH).
        ``onboard_mpc`` (default: the schedule's own ``onboard_mpc`` attribute, see :class:`OnboardMpc`): the
        MCU re-plans the swing itself (TRAJ_BEGIN flag ``TRAJ_FLAG_MPC``, ``embedded/PROTOCOL.md``)."""
        if onboard_mpc is None:
            onboard_mpc = bool(getattr(schedule, "onboard_mpc", False))
        knots = p.knots_of_schedule(schedule.t, schedule.x, schedule.u, schedule.K)
        self.points = p.validate_knots(knots)
        n_chunks = -(-len(self.points) // p.MAX_CHUNK_KNOTS)
        timeout = max(self.max_wait_s, 0.05 * n_chunks + 2.0)
        flags = p.TRAJ_FLAG_TVLQR | (p.TRAJ_FLAG_MPC if onboard_mpc else 0)
        upload = Upload(self.points, flags=flags, robot=p.robot_model(params))
        return self.request(upload, timeout)

    def move_to_initial(self, duration_s: float = 1.0, swing_hand: int = p.Hand.RIGHT, wait: bool = True):
        self.request(Send(p.check_command(p.MoveToInitial(duration_s, int(swing_hand)))))
        if wait:
            self.wait_for_mode(p.Mode.READY, duration_s + 2.0)

    def start_swing(self, alpha: float = 0.0, catch_lead_s: float = 0.0, wait: bool = False):
        self.request(Send(p.check_command(p.StartSwing(alpha, catch_lead_s))))
        if wait:
            duration = float(self.points[-1, 0]) if self.points is not None else 5.0
            self.wait_for_mode((p.Mode.HOLD, p.Mode.FAULT, p.Mode.IDLE), duration + 2.0)

    def stop(self, immediate: bool = False):
        return self.request(Send(p.check_command(p.Stop(int(immediate)))))

    def gripper(self, hand: int, close: bool):
        return self.request(Send(p.check_command(p.Gripper(int(hand), int(close)))))

    def clear_fault(self):
        return self.request(Send(p.ClearFault()))

    def wait_for_mode(self, modes, timeout_s: float):
        modes = {int(m) for m in (modes if isinstance(modes, (tuple, list, set)) else (modes,))}
        limit = self.time + timeout_s
        while self.time < limit:
            self.step()
            t = self.status.telemetry
            if t is not None and t.mode in modes:
                return t
        t = self.status.telemetry
        raise p.LinkTimeoutError(
            f"MCU not in mode {sorted(p.Mode(m).name for m in modes)} within {timeout_s} s "
            f"(mode {None if t is None else p.Mode(t.mode).name}, "
            f"faults {[] if t is None else [f.name for f in t.faults]})"
        )

    # -- results -------------------------------------------------------------------------------------
    def swing_log(self) -> dict[str, np.ndarray]:
        """Telemetry of the swing (modes SWING and after) as arrays: t (swing time), q, v, tau, mode."""
        rows = [
            t for t in self.log if t.mode == p.Mode.SWING or (t.swing_time_s > 0 and t.mode == p.Mode.HOLD)
        ]
        if not rows:
            return {k: np.zeros((0,)) for k in ("t", "q", "v", "tau", "mode")}
        return {
            "t": np.array([r.swing_time_s for r in rows]),
            "q": np.array([r.q for r in rows]),
            "v": np.array([r.v for r in rows]),
            "tau": np.array([r.tau for r in rows]),
            "mode": np.array([r.mode for r in rows]),
        }

    def clear_log(self) -> None:
        self.log.clear()
        self.arrivals.clear()

    def telemetry_rate_hz(self, since_s: float = -math.inf) -> float:
        """Telemetry frames received per second of context time (frames read after ``since_s``)."""
        times = [a for a in self.arrivals if a > since_s]
        if len(times) < 2 or times[-1] <= times[0]:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])


class LivePlot:
    """Desired (the uploaded points) against actual (telemetry) joint angles and rates, redrawn on
    ``update()`` (the paper's GUI plot). Works with any matplotlib backend."""

    def __init__(self, points: np.ndarray, ax=None):
        import matplotlib.pyplot as plt

        self.points = np.asarray(points)
        if ax is None:
            self.fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
        else:
            self.fig = ax[0].figure
        self.ax = ax
        t = self.points[:, 0]
        self.actual = []
        for row, (off, unit) in enumerate(((1, "rad"), (4, "rad/s"))):
            for j in range(3):
                (line,) = ax[row].plot(t, self.points[:, off + j], "--", lw=1, color=f"C{j}")
                (act,) = ax[row].plot([], [], "-", lw=1.5, color=f"C{j}", label=f"{'qv'[row]}{j + 1}")
                self.actual.append(act)
            ax[row].set_ylabel(unit)
            ax[row].legend(loc="upper right", fontsize=7, ncol=3)
        ax[0].set_title("desired (dashed) and actual (solid) joints")
        ax[1].set_xlabel("swing time (s)")

    def update(self, session_or_log) -> None:
        log = session_or_log.swing_log() if hasattr(session_or_log, "swing_log") else session_or_log
        for j in range(3):
            self.actual[j].set_data(log["t"], log["q"][:, j] if len(log["t"]) else [])
            self.actual[3 + j].set_data(log["t"], log["v"][:, j] if len(log["t"]) else [])
        for a in self.ax:
            a.relim()
            a.autoscale_view()
        self.fig.canvas.draw_idle()
