"""``HardwareInterface``: the robot's MCU as a Drake system, so a diagram treats the hardware like a plant.

At a fixed rate (a periodic unrestricted update) the system reads what the MCU sent, decodes telemetry,
replies and events, advances the request it is working on (handshake, chunked trajectory upload with
acknowledgement and retry, single commands), starts the next request from its ``command`` input and sends
heartbeats. Everything it remembers lives in the context's abstract state (:class:`HwState`); the link
object is the only thing held outside it.

Input port:
    ``command`` (abstract, optional): a :class:`CommandQueue`, the tuple of requests so far; each request
        is sent once, in order (a request with a serial not above the last one is ignored).
Output ports:
    ``state`` (6): latest telemetry [q1, q2, q3, v1, v2, v3] (zeros before the first telemetry).
    ``torque`` (2): latest applied shoulder torques [tau2, tau3] (N m).
    ``mode`` (1): the MCU's mode (:class:`~brach_drake.hardware.protocol.Mode`), -1 before telemetry.
    ``gripper_states`` (2): left, right :class:`~brach_drake.hardware.protocol.GripperState`.
    ``telemetry`` (abstract): the latest :class:`~brach_drake.hardware.protocol.Telemetry` or None.
    ``status`` (abstract): the whole :class:`HwState` (link statistics, results of requests, events).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from ..layout import SWING_INPUT, SWING_STATE
from . import protocol as p

DEFAULT_PERIOD_S = 0.005
DEFAULT_HEARTBEAT_S = 0.1
DEFAULT_REPLY_TIMEOUT_S = 0.2
DEFAULT_ATTEMPTS = 5


# ---------------------------------------------------------------------------------------------- requests
@dataclass(frozen=True)
class Connect:
    """HELLO handshake (then CONFIG if given). ``robot``: the robot model the MCU is to use
    (``protocol.robot_model()``), the paper's robot by default."""

    version: int = p.PROTOCOL_VERSION
    config: p.Config | None = None
    robot: tuple = p.PAPER_MODEL


@dataclass(frozen=True)
class Upload:
    """Upload (N, 15) float32 trajectory points (validated by ``protocol.validate_points()``), or with
    ``flags`` bit ``protocol.TRAJ_FLAG_TVLQR`` (N, 21) TVLQR knots (``protocol.validate_knots()``),
    planned for ``robot`` (``protocol.robot_model()``); the MCU refuses a plan for another robot than the
    session's."""

    points: np.ndarray
    flags: int = 0
    robot: tuple = p.PAPER_MODEL

    def __post_init__(self):
        check = p.validate_knots if self.tvlqr else p.validate_points
        object.__setattr__(self, "points", check(self.points))
        self.points.setflags(write=False)

    @property
    def tvlqr(self) -> bool:
        return bool(self.flags & p.TRAJ_FLAG_TVLQR)

    @property
    def chunk_size(self) -> int:
        return p.MAX_CHUNK_KNOTS if self.tvlqr else p.MAX_CHUNK_POINTS


@dataclass(frozen=True)
class Send:
    """One host message that the MCU acknowledges (CONFIG, MOVE_TO_INITIAL, START_SWING, STOP, GRIPPER...)."""

    message: p.Message


@dataclass(frozen=True)
class CommandQueue:
    """All requests so far as (serial, request) pairs with increasing serials."""

    items: tuple = ()

    def append(self, request) -> tuple[CommandQueue, int]:
        serial = self.items[-1][0] + 1 if self.items else 1
        return CommandQueue(self.items + ((serial, request),)), serial


@dataclass(frozen=True)
class Result:
    serial: int
    ok: bool
    error: str = ""
    """'' or the name of the protocol exception class (NackError, LinkTimeoutError, ...)."""
    message: str = ""
    time_s: float = 0.0


@dataclass(frozen=True)
class Pending:
    """The request being worked on: its serial, which step, and the frame awaiting a reply."""

    serial: int
    step: int
    frame: bytes
    seq: int
    msg_type: int
    sent_s: float
    attempts: int


@dataclass(frozen=True)
class HwState:
    """Everything the interface knows (the context's abstract state)."""

    decoder: p.DecoderState = field(default_factory=p.DecoderState)
    tx_seq: int = 0
    session: bool = False
    telemetry: p.Telemetry | None = None
    telemetry_batch: tuple = ()
    batch_id: int = 0
    telemetry_frames: int = 0
    events: tuple = ()
    results: tuple = ()
    last_serial: int = 0
    pending: Pending | None = None
    last_heartbeat_s: float = -1e9
    last_mcu_seq: int | None = None
    seq_gaps: int = 0
    retries: int = 0
    nacks: int = 0
    mcu_resets: int = 0
    mcu_tx_dropped: int = 0
    mcu_rx_errors: int = 0
    mcu_uart_dropped: int = 0
    """bytes the MCU's UART driver did not accept (telemetry ``uart_dropped``)"""
    hello: p.HelloReply | None = None

    @property
    def crc_errors(self) -> int:
        return self.decoder.crc_errors

    @property
    def frames_dropped(self) -> int:
        """MCU frames lost on the link (sequence gaps) plus telemetry the MCU could not send."""
        return self.seq_gaps + self.mcu_tx_dropped

    def result(self, serial: int) -> Result | None:
        for r in reversed(self.results):
            if r.serial == serial:
                return r
        return None


_KEEP = 64


class HardwareInterface(LeafSystem):
    """See the module docstring. ``link`` needs ``write(bytes)`` and ``read_available() -> bytes``.

    Input ports:
        ``command``: optional: a CommandQueue, the tuple of requests so far; each is sent once, in order

    Output ports:
        ``state``: latest telemetry [q1, q2, q3, v1, v2, v3] (zeros before the first telemetry)
        ``torque``: latest applied shoulder torques [tau2, tau3] (N m)
        ``mode``: the MCU's Mode, -1 before telemetry
        ``gripper_states``: left, right GripperState
        ``telemetry``: the latest Telemetry or None
        ``status``: the whole HwState (link statistics, results of requests, events)
    """

    def __init__(
        self,
        link,
        period_s: float = DEFAULT_PERIOD_S,
        heartbeat_period_s: float = DEFAULT_HEARTBEAT_S,
        reply_timeout_s: float = DEFAULT_REPLY_TIMEOUT_S,
        attempts: int = DEFAULT_ATTEMPTS,
    ):
        super().__init__()
        if not (period_s > 0 and heartbeat_period_s > 0 and reply_timeout_s > 0 and attempts >= 1):
            raise ValueError(
                "HardwareInterface: period_s, heartbeat_period_s, reply_timeout_s must be > 0 "
                f"and attempts >= 1 (got {period_s}, {heartbeat_period_s}, {reply_timeout_s}, "
                f"{attempts})"
            )
        self.link = link
        self.period_s = period_s
        self.heartbeat_period_s = heartbeat_period_s
        self.reply_timeout_s = reply_timeout_s
        self.attempts = attempts
        self._command = self.DeclareAbstractInputPort("command", AbstractValue.Make(CommandQueue()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(HwState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort("state", BasicVector(SWING_STATE.size), self._calc_state, ticket)
        self.DeclareVectorOutputPort("torque", BasicVector(SWING_INPUT.size), self._calc_torque, ticket)
        self.DeclareVectorOutputPort("mode", BasicVector(1), self._calc_mode, ticket)
        self.DeclareVectorOutputPort("gripper_states", BasicVector(2), self._calc_grippers, ticket)
        self.DeclareAbstractOutputPort(
            "telemetry", lambda: AbstractValue.Make(None), self._calc_telemetry, ticket
        )
        self.DeclareAbstractOutputPort(
            "status", lambda: AbstractValue.Make(HwState()), self._calc_status, ticket
        )

    # -- outputs ---------------------------------------------------------------------------------
    def hw_state(self, context) -> HwState:
        return context.get_abstract_state(self._state_index).get_value()

    def _calc_state(self, context, out):
        t = self.hw_state(context).telemetry
        out.SetFromVector(SWING_STATE.zeros() if t is None else SWING_STATE.zeros(q=t.q, v=t.v))

    def _calc_torque(self, context, out):
        t = self.hw_state(context).telemetry
        out.SetFromVector(np.zeros(2) if t is None else t.tau)

    def _calc_mode(self, context, out):
        t = self.hw_state(context).telemetry
        out.SetFromVector([-1.0 if t is None else float(t.mode)])

    def _calc_grippers(self, context, out):
        t = self.hw_state(context).telemetry
        out.SetFromVector(np.zeros(2) if t is None else np.array([float(s) for s in t.gripper_states]))

    def _calc_telemetry(self, context, out):
        out.set_value(self.hw_state(context).telemetry)

    def _calc_status(self, context, out):
        out.set_value(self.hw_state(context))

    # -- the periodic update ---------------------------------------------------------------------
    def _update(self, context, state):
        now = context.get_time()
        s = self.hw_state(context)
        queue = self._command.Eval(context) if self._command.HasValue(context) else CommandQueue()
        s = self._receive(s, now, queue)
        s = self._advance(s, now, queue)
        if s.session and s.pending is None and now - s.last_heartbeat_s >= self.heartbeat_period_s - 1e-9:
            s, _ = self._send(s, p.Heartbeat(int(now * 1000) & 0xFFFFFFFF))
            s = replace(s, last_heartbeat_s=now)
        state.get_mutable_abstract_state(self._state_index).set_value(s)

    def _send(self, s: HwState, msg: p.Message) -> tuple[HwState, bytes]:
        seq = (s.tx_seq + 1) & 0xFF
        frame = p.encode_frame(msg, seq)
        self.link.write(frame)
        return replace(s, tx_seq=seq), frame

    def _finish(self, s: HwState, now: float, ok: bool, error: str = "", message: str = "") -> HwState:
        r = Result(s.pending.serial, ok, error, message, now)
        return replace(s, pending=None, results=(s.results + (r,))[-_KEEP:])

    def _receive(self, s: HwState, now: float, queue: CommandQueue) -> HwState:
        decoder, res = p.feed(s.decoder, self.link.read_available())
        s = replace(s, decoder=decoder)
        batch, events = [], list(s.events)
        for frame in res.frames:
            msg = frame.message
            if s.last_mcu_seq is not None and frame.seq != s.last_mcu_seq:
                gap = (frame.seq - s.last_mcu_seq - 1) % 256
                if gap < 128:  # a larger "gap" is a resent frame, not a loss
                    s = replace(s, seq_gaps=s.seq_gaps + gap)
            s = replace(s, last_mcu_seq=frame.seq)
            if isinstance(msg, p.Telemetry):
                prev = s.telemetry
                if prev is not None and msg.time_ms + 5 < prev.time_ms:  # MCU clock went back: it rebooted
                    s = self._mcu_reset(
                        s, now, f"telemetry time went back from {prev.time_ms} ms to {msg.time_ms} ms"
                    )
                batch.append(msg)
                s = replace(
                    s,
                    telemetry=msg,
                    mcu_tx_dropped=msg.tx_dropped,
                    mcu_rx_errors=msg.rx_errors,
                    mcu_uart_dropped=msg.uart_dropped,
                    telemetry_frames=s.telemetry_frames + 1,
                )
            elif isinstance(msg, p.Event):
                events.append((now, msg))
            elif isinstance(msg, p.Boot):
                if s.session or s.telemetry is not None:
                    s = self._mcu_reset(s, now, f"BOOT received (reset cause {msg.reset_cause})")
            elif isinstance(msg, (p.Ack, p.Nack, p.HelloReply)):
                s = self._on_reply(s, now, msg, queue)
        if batch:
            s = replace(s, telemetry_batch=tuple(batch), batch_id=s.batch_id + 1)
        return replace(s, events=tuple(events[-_KEEP:]))

    def _mcu_reset(self, s: HwState, now: float, why: str) -> HwState:
        s = replace(s, session=False, mcu_resets=s.mcu_resets + 1, last_mcu_seq=None)
        if s.pending is not None:
            s = self._finish(
                s,
                now,
                False,
                "McuResetError",
                f"the MCU was reset ({why}): its session and trajectory are gone; connect and upload again",
            )
        return s

    def _on_reply(self, s: HwState, now: float, msg, queue: CommandQueue) -> HwState:
        pend = s.pending
        if pend is None:
            return s
        if isinstance(msg, p.HelloReply):
            if pend.msg_type != p.MsgType.HELLO:
                return s
            if msg.version != p.PROTOCOL_VERSION:
                return self._finish(
                    s,
                    now,
                    False,
                    "VersionMismatchError",
                    f"MCU speaks protocol {msg.version}, host {p.PROTOCOL_VERSION}",
                )
            s = replace(s, session=True, hello=msg)
            return self._next_step(s, now, queue)
        if msg.acked_seq != pend.seq or msg.acked_type != pend.msg_type:
            return s  # a late reply to an earlier attempt or request
        if isinstance(msg, p.Nack):
            s = replace(s, nacks=s.nacks + 1)
            req = self._request(queue, pend.serial)
            if (
                msg.code == p.ErrorCode.CHUNK_ORDER
                and pend.msg_type in (p.MsgType.TRAJ_CHUNK, p.MsgType.TRAJ_KNOTS)
                and isinstance(req, Upload)
            ):
                # resume where the MCU says (step 1 + chunk index)
                return self._start_step(
                    replace(s, pending=replace(pend, step=1 + msg.detail // req.chunk_size)), now, queue
                )
            if msg.code == p.ErrorCode.BAD_VERSION:
                return self._finish(
                    s,
                    now,
                    False,
                    "VersionMismatchError",
                    f"MCU refused protocol version: it speaks version {msg.detail}, "
                    f"host sent {self._request(queue, pend.serial).version}",
                )
            if msg.code == p.ErrorCode.NO_SESSION:
                s = replace(s, session=False)
            robot_value = msg.code == p.ErrorCode.ROBOT_MISMATCH or (
                msg.code == p.ErrorCode.RANGE and pend.msg_type == p.MsgType.HELLO
            )
            extra = (
                f"robot value {p.ROBOT_FIELD_NAMES[msg.detail]}"
                if robot_value and msg.detail < p.ROBOT_FLOATS
                else ""
            )
            return self._finish(
                s, now, False, "NackError", str(p.NackError(msg.acked_type, msg.code, msg.detail, extra))
            )
        return self._next_step(s, now, queue)

    @staticmethod
    def _request(queue: CommandQueue, serial: int):
        for sn, req in queue.items:
            if sn == serial:
                return req
        return None

    def _steps(self, req) -> list:
        """The messages of a request, in order."""
        if isinstance(req, Connect):
            return [p.Hello(req.version, 0, req.robot)] + ([req.config] if req.config is not None else [])
        if isinstance(req, Upload):
            pts = req.points
            chunks = p.knot_messages(pts) if req.tvlqr else p.chunk_messages(pts)
            return (
                [p.TrajBegin(len(pts), req.flags, req.robot)]
                + chunks
                + [p.TrajEnd(len(pts), p.trajectory_crc(pts))]
            )
        if isinstance(req, Send):
            return [req.message]
        raise TypeError(f"unknown request {req!r}: use Connect, Upload or Send")

    def _start_step(self, s: HwState, now: float, queue: CommandQueue) -> HwState:
        pend = s.pending
        req = self._request(queue, pend.serial)
        if req is None:
            return self._finish(s, now, False, "ProtocolError", "request vanished from the command input")
        steps = self._steps(req)
        if pend.step >= len(steps):
            return self._finish(s, now, True)
        msg = steps[pend.step]
        s, frame = self._send(s, msg)
        return replace(
            s,
            pending=replace(pend, frame=frame, seq=s.tx_seq, msg_type=int(msg.TYPE), sent_s=now, attempts=1),
        )

    def _next_step(self, s: HwState, now: float, queue: CommandQueue) -> HwState:
        return self._start_step(replace(s, pending=replace(s.pending, step=s.pending.step + 1)), now, queue)

    def _advance(self, s: HwState, now: float, queue: CommandQueue) -> HwState:
        pend = s.pending
        if pend is not None and now - pend.sent_s >= self.reply_timeout_s - 1e-9:
            if pend.attempts >= self.attempts:
                return self._finish(
                    s,
                    now,
                    False,
                    "LinkTimeoutError",
                    f"no reply to {p.MsgType(pend.msg_type).name} (seq {pend.seq}) after "
                    f"{pend.attempts} attempts of {self.reply_timeout_s} s",
                )
            self.link.write(pend.frame)  # the same seq: the MCU answers a retry without acting twice
            s = replace(
                s, pending=replace(pend, sent_s=now, attempts=pend.attempts + 1), retries=s.retries + 1
            )
        if s.pending is None:
            for serial, req in queue.items:
                if serial > s.last_serial:
                    s = replace(s, last_serial=serial, pending=Pending(serial, 0, b"", 0, 0, now, 0))
                    if not s.session and not isinstance(req, Connect):
                        return self._finish(
                            s, now, False, "NackError", "no session with the MCU: connect (HELLO) first"
                        )
                    return self._start_step(s, now, queue)
        return s
