"""Laptop-side MPC over the 115200-baud link: re-plans during the MCU's TVLQR swing, sent as TRAJ_PATCH.

The MCU runs the uploaded TVLQR law u = u* + K (x_hat - x*) at 1 kHz (``embedded/PROTOCOL.md``). During its
swing :class:`LinkMpc`, driven by the operator session, re-plans at ``rate_hz`` (<= 20 Hz): from the latest
telemetry state (the MCU's own estimate x_hat, at swing time t_m), it predicts the state at the first knot
at/after t_m + ``latency_s`` on its nominal model under the law the MCU holds, re-solves the swing from there
(:class:`~brach_drake.replan.SwingReplanner`, the paper's running cost, eq. 2-4, to the catch at T, with the
swing hand's distance from the bar as the terminal cost by default, like the simulated MPC), and sends
(x*, u*) of the re-plan every ``stride`` knots, stride = round(grid_s / knot dt) (10 ms by default), over the
next 1/f + latency. The MCU interpolates the knots in between and keeps the uploaded gains K.

State: the telemetry's q2, q3, v2, v3 (encoders) are the MCU's sensors' values and q1, v1 its EKF's
(protocol 5; before it, a complementary filter whose q1 bent under the swing's own accelerations by up to
0.06 rad). The host takes q1 as the MCU's q1 at the swing's first telemetry (the robot at rest) plus the
trapezoidal integral of the telemetry's v1 since, and re-plans from that (with the EKF the two agree to a
few mrad; the integral is kept as the estimate that needs no model). The MCU's law acts on its own
estimate, u = u* + K (x_hat - x*): the patch's q1* is sent shifted by the latest difference
delta = q1_hat - q1, so the MCU's feedback sees the error to the re-plan and not its estimate's bias; the
prediction and the warm start run the MCU's law on x + delta e_1 likewise.

Timing (all in the session's time, so a run in the loop is reproducible): the solve runs when the telemetry
arrives; its patch is handed to the link ``compute_delay_s`` later (a modelled solve time; the measured
wall times are logged, ``LinkMpc.log``); the frames go stop and wait, each after the previous one's ACK.
A re-plan is due every 1/f of swing time; it is solved while the previous re-plan's frames are on the link
(their frames queue behind those), but waits while a solve is pending or two re-plans are on the link. The
MCU refuses a patch that starts at a knot it has passed (NACK PATCH_PAST): it is counted, nothing changes on
the MCU.

The budget is checked at construction (:func:`~brach_drake.hardware.patch.link_budget`): the patches'
bytes per second must fit ``max_link_fraction`` of the link's capacity (baud / 10 bytes per second), their
stop-and-wait time one re-plan period, and ``latency_s`` the time from a telemetry sample to the first
frame's arrival. A configuration that does not fit is refused with the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..control.mpc import closed_loop_warm_start
from ..control.tvlqr import GainSchedule
from ..layout import SWING_INPUT, SWING_STATE
from ..params import RobotParams
from ..planning import EulerSwingDynamics, SwingPlan
from ..replan import TERMINAL_COSTS, ReplanResult, SwingReplanner
from . import patch as pt
from . import protocol as p
from .interface import Send

MAX_RATE_HZ = 20.0
TELEMETRY_FRAME_BYTES = pt.TELEMETRY_FRAME_BYTES
TICK_S = pt.TICK_S


@dataclass(frozen=True)
class LinkMpcOptions:
    """Rates, grid, latency and link of :class:`LinkMpc` (SI units).

    Attributes:
        rate_hz: re-plans per second of swing time (0 < rate_hz <= 20).
        grid_s: spacing of the patch points (s); the stride is the nearest whole number of knots (>= 1).
        latency_s: from a telemetry sample to the first knot a re-plan may change (s): it covers the
            telemetry frame, ``compute_delay_s`` and the first patch frame on the wire.
        compute_delay_s: the solve's time as modelled in the loop (s, whole 1 ms ticks).
        max_iterations: iLQR budget per re-plan (warm-started).
        terminal_cost: the re-plans' terminal cost, ``"hand"`` (the hand's distance from the bar,
            :func:`brach_drake.replan.hand_terminal_cost`) or ``"paper"`` (the plan's Qf, eq. 2).
        torque_limit_nm: the re-plan's torque box (N m); default the MCU's clamp, its motors' continuous
            torque (``TAU_MAX_NM``, from ``RobotParams.motor``).
        baudrate: the link's rate (bits per second, 8N1).
        max_link_fraction: share of the host -> MCU capacity the patches may use (0 < f <= 1).
    """

    rate_hz: float = MAX_RATE_HZ
    grid_s: float = 0.01
    latency_s: float = 0.05
    compute_delay_s: float = 0.02
    max_iterations: int = 10
    terminal_cost: str = "hand"
    torque_limit_nm: float = p.TAU_MAX_NM
    baudrate: int = 115200
    max_link_fraction: float = 0.9

    def __post_init__(self) -> None:
        def real(name, lo, hi, lo_open=True):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
            if not ok:
                bound = "(" if lo_open else "["
                raise ValueError(f"LinkMpcOptions: {name} = {v!r} must be in {bound}{lo}, {hi}]")

        real("rate_hz", 0.0, MAX_RATE_HZ)
        real("grid_s", 0.0, 1.0)
        real("latency_s", 0.0, 1.0, lo_open=False)
        real("compute_delay_s", 0.0, 1.0, lo_open=False)
        real("torque_limit_nm", 0.0, 10.0)
        real("max_link_fraction", 0.0, 1.0)
        ticks = self.compute_delay_s / TICK_S
        if abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(
                f"LinkMpcOptions: compute_delay_s = {self.compute_delay_s!r} must be whole ticks of "
                f"{TICK_S} s"
            )
        if self.terminal_cost not in TERMINAL_COSTS:
            raise ValueError(
                f"LinkMpcOptions: terminal_cost = {self.terminal_cost!r}; allowed "
                f"{', '.join(TERMINAL_COSTS)}"
            )
        for name in ("max_iterations", "baudrate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"LinkMpcOptions: {name} = {v!r} must be an integer >= 1")

    @property
    def window_s(self) -> float:
        """Swing time each re-plan's patch covers: 1/f + latency."""
        return 1.0 / self.rate_hz + self.latency_s


@dataclass(frozen=True)
class ReplanRecord:
    """One re-plan: measured at swing time ``t_meas_s`` (telemetry), starting at knot ``first_knot`` (swing
    time ``t_start_s``), solved in ``solve_time_s`` (wall) with ``iterations``; its frames and bytes, the
    session times of submission and of the first frame's ACK, and the texts of any NACKs."""

    t_meas_s: float
    first_knot: int
    t_start_s: float
    solve_time_s: float
    iterations: int
    frames: int
    bytes: int
    submitted_s: float
    first_ack_s: float | None = None
    nacks: tuple = ()


@dataclass
class _Pending:
    record: ReplanRecord
    messages: list
    send_at_s: float
    serials: list = field(default_factory=list)
    acked: int = 0


class LinkMpc:
    """The laptop's re-planner of one MCU TVLQR swing (see the module docstring).

    Args:
        plan: the swing plan (grid, cost, goal of the re-plans).
        schedule: the TVLQR schedule uploaded to the MCU (on ``plan``'s knots): its binary32 knots are the
            MCU's, kept here as patched (the law the prediction runs).
        params: the controller's nominal model (default ``plan.params``).
        options: :class:`LinkMpcOptions`.
        replanner: the re-planner (default a :class:`~brach_drake.replan.SwingReplanner` of ``plan`` on
            ``params`` with the options' iterations, terminal cost and torque box); anything with its
            ``dt_s``, ``knots`` and ``replan``.

    Call :meth:`on_tick` after every 1 ms step of the session during the swing.
    """

    def __init__(
        self,
        plan: SwingPlan,
        schedule,
        params: RobotParams | None = None,
        options: LinkMpcOptions | None = None,
        replanner=None,
    ):
        if not isinstance(plan, SwingPlan):
            raise ValueError(f"LinkMpc: plan must be a SwingPlan, got {type(plan).__name__}")
        self.options = options or LinkMpcOptions()
        if not isinstance(self.options, LinkMpcOptions):
            raise ValueError(f"LinkMpc: options must be LinkMpcOptions, got {type(options).__name__}")
        o = self.options
        self.plan = plan
        self.params = params or plan.params
        self.replanner = replanner or SwingReplanner(
            plan,
            self.params,
            max_iterations=o.max_iterations,
            torque_limit_nm=o.torque_limit_nm,
            terminal_cost=o.terminal_cost,
        )
        self.dt_s = float(self.replanner.dt_s)
        knots = p.validate_knots(p.knots_of_schedule(schedule.t, schedule.x, schedule.u, schedule.K))
        if len(knots) != len(plan.t) or not np.allclose(knots[:, 0], plan.t - plan.t[0], atol=1e-6):
            raise ValueError(
                f"LinkMpc: the schedule's {len(knots)} knots must be the plan's {len(plan.t)} knots (same "
                "times): patches address the uploaded grid"
            )
        self.knots = knots
        """The MCU's knots (binary32) with every acknowledged patch applied."""
        self.stride = max(1, round(o.grid_s / self.dt_s))
        self.budget = pt.link_budget(o.rate_hz, o.window_s, self.dt_s, self.stride, o.baudrate)
        self._check_budget()
        scheme = "semi_implicit" if plan.options.discretization == "semi_implicit_euler" else "explicit"
        self._grid_dynamics = EulerSwingDynamics(self.params, self.dt_s, scheme=scheme)
        self._tick_dynamics = EulerSwingDynamics(self.params, TICK_S, scheme="semi_implicit")
        self.log: list[ReplanRecord] = []
        self._pending: list[_Pending] = []
        self._next_due_s = 0.0
        self._batch_seen = -1
        self._warm: ReplanResult | SwingPlan = plan
        self._q1 = None  # (swing time s, integrated q1, v1) at the latest swing telemetry

    # -- the budget ------------------------------------------------------------------------------
    def _check_budget(self) -> None:
        o, b = self.options, self.budget
        cap = o.max_link_fraction * b.capacity_bytes_per_s
        window = f"{b.points} points ({b.frames} frames, {b.bytes_per_replan} bytes) per re-plan"
        if b.bytes_per_s > cap:
            fit = cap / b.bytes_per_replan
            raise ValueError(
                f"LinkMpc: {o.rate_hz:g} Hz x {window} = {b.bytes_per_s:.0f} bytes/s exceeds "
                f"{o.max_link_fraction:g} of the {b.capacity_bytes_per_s:.0f} bytes/s of {o.baudrate} baud; "
                f"at most {fit:.1f} Hz for this window, or a coarser grid_s, a shorter latency_s or a faster "
                "link"
            )
        if b.link_time_per_replan_s > 1.0 / o.rate_hz + 1e-9:
            raise ValueError(
                f"LinkMpc: {window} take {b.link_time_per_replan_s * 1e3:.1f} ms on the link (stop and "
                f"wait), longer than the re-plan period {1e3 / o.rate_hz:.1f} ms at {o.baudrate} baud"
            )
        tel = TELEMETRY_FRAME_BYTES / b.capacity_bytes_per_s
        need = tel + TICK_S + o.compute_delay_s + b.first_frame_s + TICK_S
        if o.latency_s + 1e-9 < need:
            raise ValueError(
                f"LinkMpc: latency_s = {o.latency_s:g} s is shorter than a telemetry frame "
                f"({tel * 1e3:.1f} ms) + the compute delay ({o.compute_delay_s * 1e3:.0f} ms) + the first "
                f"patch frame ({b.first_frame_s * 1e3:.1f} ms) + 2 ticks = {need * 1e3:.1f} ms at "
                f"{o.baudrate} baud: its patches would arrive after their first knot"
            )

    # -- the loop --------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """A re-plan's patch waits for its compute delay, or two re-plans' patches are on the link."""
        return any(not pend.serials for pend in self._pending) or len(self._pending) >= 2

    def schedule(self) -> GainSchedule:
        """The law the MCU will hold as far as the host knows: the acknowledged patches and those still on the
        link applied (a refused one is corrected when its NACK comes)."""
        k = self.knots
        for pend in self._pending:
            for m in pend.messages[pend.acked :]:
                k = pt.apply_patch(k, m)
        k = k.astype(float)
        M = len(k) - 1
        K = p.KNOT_LAYOUT
        gains = K.read(k, "K")[:M].reshape(M, SWING_INPUT.size, SWING_STATE.size)
        return GainSchedule(K.read(k, "t"), K.read(k, "x"), K.read(k, "u")[:M], gains)

    def on_tick(self, session) -> None:
        """Advance: collect the link's answers, hand due patches to it, re-plan when one is due."""
        now = session.time
        self._collect(session)
        for pend in self._pending:
            if not pend.serials and now >= pend.send_at_s - 1e-9:
                pend.serials = [session.submit(Send(m)) for m in pend.messages]
        status = session.status
        if status.batch_id == self._batch_seen:
            return
        self._batch_seen = status.batch_id
        swing = [t for t in status.telemetry_batch if t.mode == p.Mode.SWING]
        for tel in swing:
            self._integrate_q1(tel)
        if not swing or self.busy:
            return  # the previous re-plan is still being solved, or two are on the link already
        tel = swing[-1]
        t_meas = tel.swing_time_s - TICK_S  # telemetry reports the next tick's time with this tick's state
        if t_meas + 1e-9 < self._next_due_s:
            return
        while self._next_due_s <= t_meas + 1e-9:
            self._next_due_s += 1.0 / self.options.rate_hz
        x = SWING_STATE.zeros(q=tel.q, v=tel.v)
        SWING_STATE.write(x, q1=self._q1[1])
        self._replan(x, float(tel.q1 - self._q1[1]), t_meas, now)

    def _integrate_q1(self, tel: p.Telemetry) -> None:
        """q1 = the MCU's q1 at the swing's first telemetry + the trapezoidal integral of telemetry v1."""
        t = tel.swing_time_s - TICK_S
        if self._q1 is None:
            self._q1 = (t, float(tel.q1), float(tel.v1))
            return
        t0, q1, v1 = self._q1
        if t > t0:
            self._q1 = (t, q1 + 0.5 * (v1 + float(tel.v1)) * (t - t0), float(tel.v1))

    def _collect(self, session) -> None:
        status = session.status
        for pend in list(self._pending):
            if not pend.serials:
                continue
            rec = pend.record
            while pend.acked < len(pend.serials):
                r = status.result(pend.serials[pend.acked])
                if r is None:
                    break
                if r.ok:
                    self.knots = pt.apply_patch(self.knots, pend.messages[pend.acked])
                    if pend.acked == 0:
                        rec = replace(rec, first_ack_s=r.time_s)
                else:
                    rec = replace(rec, nacks=rec.nacks + (r.message,))
                pend.acked += 1
            pend.record = rec
            if pend.acked == len(pend.serials):
                self.log.append(rec)
                self._pending.remove(pend)

    def _predict(self, x: np.ndarray, bias: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The nominal model under the MCU's law (acting on x + ``bias``, the MCU's estimate) from (t0, x) to
        t1, 1 ms semi-implicit Euler steps."""
        sched = self.schedule()
        x = np.array(x, float)[None, :]
        steps = max(0, round((t1 - t0) / TICK_S))
        h = (t1 - t0) / steps if steps else 0.0
        dyn = self._tick_dynamics if abs(h - TICK_S) < 1e-12 else EulerSwingDynamics(
            self.params, h, scheme="semi_implicit"
        )
        for s in range(steps):
            u = sched.torque(t0 + s * h, x[0] + bias, self.options.torque_limit_nm)
            x = dyn.step(x, u[None, :])
        return x[0]

    def _replan(self, x_meas: np.ndarray, delta_q1: float, t_meas: float, now: float) -> None:
        o = self.options
        bias = SWING_STATE.zeros(q1=delta_q1)
        n = len(self.knots)
        try:
            i0, i_end = self.replanner.knots(t_meas + o.latency_s)
        except ValueError:
            return  # the catch is too close for another re-plan
        t_start = i0 * self.dt_s
        x_start = self._predict(x_meas, bias, t_meas, t_start)
        if not np.all(np.isfinite(x_start)):
            return
        t_knots = np.arange(i0, i_end + 1) * self.dt_s
        warm = closed_loop_warm_start(
            self._grid_dynamics, self.schedule(), x_start, t_knots, o.torque_limit_nm, bias
        )
        result = self.replanner.replan(x_start, t_start, warm=warm if warm is not None else self._warm)
        self._warm = result
        u = np.vstack([result.u, result.u[-1:]])
        values = np.column_stack([result.x + bias, u])  # knots i0 .. i_end, x* in the MCU's estimate
        window_knots = math.ceil(o.window_s / self.dt_s - 1e-9)
        idx = pt.patch_knots(i0, min(n, i0 + len(values)), self.stride, window_knots)
        messages = pt.patch_messages(values, i0, idx)
        try:
            for m in messages:
                p.check_patch(m, n)
        except p.TrajectoryError:
            return  # a re-plan the MCU would refuse (a diverged solve): the MCU keeps its law
        nbytes = sum(len(p.encode_frame(m, 0)) for m in messages)
        rec = ReplanRecord(
            t_meas_s=t_meas,
            first_knot=i0,
            t_start_s=t_start,
            solve_time_s=result.solve_time_s,
            iterations=result.iterations,
            frames=len(messages),
            bytes=nbytes,
            submitted_s=now + o.compute_delay_s,
        )
        self._pending.append(_Pending(rec, messages, now + o.compute_delay_s))

    # -- results ---------------------------------------------------------------------------------
    def summary(self, swing_start_s: float, swing_s: float) -> dict:
        """Re-plans, NACKs, patch bytes and bytes per second over ``swing_s`` seconds, solve times (wall) and
        the patch latency: from the telemetry sample to the first frame's ACK at the host (``swing_start_s``:
        the session time of swing time 0)."""
        log = self.log
        solve = np.array([r.solve_time_s for r in log]) if log else np.zeros(0)
        acked = [r for r in log if r.first_ack_s is not None]
        lat = np.array([r.first_ack_s - swing_start_s - r.t_meas_s for r in acked])
        nbytes = int(sum(r.bytes for r in log))
        return {
            "replans": len(log),
            "frames": int(sum(r.frames for r in log)),
            "nacks": [n for r in log for n in r.nacks],
            "patch_bytes": nbytes,
            "patch_bytes_per_s": nbytes / swing_s if swing_s > 0 else 0.0,
            "budget_bytes_per_s": self.budget.bytes_per_s,
            "capacity_bytes_per_s": self.budget.capacity_bytes_per_s,
            "stride": self.stride,
            "solve_time_s": {
                "median": float(np.median(solve)) if solve.size else 0.0,
                "max": float(solve.max()) if solve.size else 0.0,
                "over_compute_delay": int((solve > self.options.compute_delay_s).sum()),
            },
            "patch_latency_s": {
                "median": float(np.median(lat)) if lat.size else 0.0,
                "max": float(lat.max()) if lat.size else 0.0,
            },
        }
