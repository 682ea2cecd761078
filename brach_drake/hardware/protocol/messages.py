"""The protocol's messages: one frozen dataclass per message type, with its payload's packing, and the
range check of a command's values (``check_command``)."""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields

import numpy as np

from .codes import Fault, GripperState, Hand, Mode, MsgType, TelemetryFlag
from .errors import CommandError, MessageError, NackError
from .limits import (
    ALPHA_MAX,
    CATCH_LEAD_MAX_S,
    CONFIG_LINK_TIMEOUT_MAX_MS,
    CONFIG_LINK_TIMEOUT_MIN_MS,
    CONFIG_TELEMETRY_PERIOD_MAX_MS,
    HOMING_DURATION_MAX_S,
    HOMING_DURATION_MIN_S,
    KNOT_FLOATS,
    KNOT_SIZE,
    MAX_CHUNK_KNOTS,
    MAX_CHUNK_POINTS,
    MAX_PATCH_POINTS,
    MAX_TRAJ_POINTS,
    PAPER_MODEL,
    PATCH_FLOATS,
    PATCH_POINT_SIZE,
    POINT_SIZE,
    PROTOCOL_VERSION,
    ROBOT_FIELD_NAMES,
    ROBOT_FLOATS,
)


@dataclass(frozen=True)
class Message:
    """Base of every message; subclasses define ``TYPE``, ``FMT`` (struct format of the payload)."""

    TYPE = None  # type: MsgType
    FMT = "<"

    def pack_payload(self) -> bytes:
        return struct.pack(self.FMT, *[getattr(self, f.name) for f in fields(self)])

    @classmethod
    def unpack_payload(cls, payload: bytes):
        size = struct.calcsize(cls.FMT)
        if len(payload) != size:
            raise MessageError(
                f"{cls.TYPE.name}: payload of {len(payload)} bytes, the protocol defines exactly {size}"
            )
        return cls(*struct.unpack(cls.FMT, payload))

    def fields_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class RobotMessage(Message):
    """A message whose last field ``robot`` is the 7-value robot model (``ROBOT_FIELD_NAMES``)."""

    HEAD = "<"

    def __post_init__(self):
        object.__setattr__(self, "robot", tuple(float(x) for x in self.robot))  # lists compare equal too

    def pack_payload(self) -> bytes:
        if len(self.robot) != ROBOT_FLOATS:
            raise MessageError(f"{self.TYPE.name}: robot needs {ROBOT_FLOATS} values {ROBOT_FIELD_NAMES}")
        head = [getattr(self, f.name) for f in fields(self) if f.name != "robot"]
        return struct.pack(self.HEAD, *head) + struct.pack(f"<{ROBOT_FLOATS}f", *self.robot)

    @classmethod
    def unpack_payload(cls, payload: bytes):
        size = struct.calcsize(cls.HEAD) + 4 * ROBOT_FLOATS
        if len(payload) != size:
            raise MessageError(
                f"{cls.TYPE.name}: payload of {len(payload)} bytes, the protocol defines exactly {size}"
            )
        head = struct.unpack_from(cls.HEAD, payload)
        robot = struct.unpack_from(f"<{ROBOT_FLOATS}f", payload, struct.calcsize(cls.HEAD))
        return cls(*head, robot=tuple(robot))

    def fields_dict(self) -> dict:
        d = super().fields_dict()
        d["robot"] = list(self.robot)
        return d


@dataclass(frozen=True)
class Hello(RobotMessage):
    """Opens the session and tells the MCU the robot it runs on (its IOL model,
    :func:`~.limits.robot_model`)."""

    TYPE = MsgType.HELLO
    HEAD = "<BB"
    version: int = PROTOCOL_VERSION
    flags: int = 0
    robot: tuple = PAPER_MODEL


@dataclass(frozen=True)
class Heartbeat(Message):
    TYPE = MsgType.HEARTBEAT
    FMT = "<I"
    host_time_ms: int = 0


@dataclass(frozen=True)
class Config(Message):
    """telemetry_period_ms: 0 (off) or 1..1000; link_timeout_ms: 50..10000."""

    TYPE = MsgType.CONFIG
    FMT = "<HH"
    telemetry_period_ms: int = 10
    link_timeout_ms: int = 500


@dataclass(frozen=True)
class TrajBegin(RobotMessage):
    """flags bit 0: add the plan's feed-forward torque u_ff to the controller output. ``robot``: the model
    the plan was made for; the MCU refuses (ROBOT_MISMATCH) a plan for another robot than the session's."""

    TYPE = MsgType.TRAJ_BEGIN
    HEAD = "<HB"
    n_points: int = 0
    flags: int = 0
    robot: tuple = PAPER_MODEL


@dataclass(frozen=True)
class TrajChunk(Message):
    """``points``: 1..4 tuples of 15 floats, t, q_d[3], v_d[3], p_d[2], pdot_d[2], pddot_d[2], u_ff[2]."""

    TYPE = MsgType.TRAJ_CHUNK
    first_index: int = 0
    points: tuple = ()

    def pack_payload(self) -> bytes:
        if not 1 <= len(self.points) <= MAX_CHUNK_POINTS:
            raise MessageError(f"TRAJ_CHUNK: {len(self.points)} points, allowed 1..{MAX_CHUNK_POINTS}")
        body = b"".join(struct.pack("<15f", *p) for p in self.points)
        return struct.pack("<HB", self.first_index, len(self.points)) + body

    @classmethod
    def unpack_payload(cls, payload: bytes):
        if len(payload) < 3:
            raise MessageError(f"TRAJ_CHUNK: payload of {len(payload)} bytes, need at least 3 + {POINT_SIZE}")
        first, count = struct.unpack_from("<HB", payload)
        if not 1 <= count <= MAX_CHUNK_POINTS or len(payload) != 3 + count * POINT_SIZE:
            raise MessageError(
                f"TRAJ_CHUNK: count {count} with {len(payload)} payload bytes; allowed 1..{MAX_CHUNK_POINTS} "
                f"points of {POINT_SIZE} bytes each"
            )
        pts = tuple(struct.unpack_from("<15f", payload, 3 + i * POINT_SIZE) for i in range(count))
        return cls(first, pts)

    def fields_dict(self) -> dict:
        return {"first_index": self.first_index, "points": [list(p) for p in self.points]}


@dataclass(frozen=True)
class TrajKnots(Message):
    """``knots``: 1..2 tuples of 21 floats, t, x*[6], u*[2], K[2][6] (row-major), of a TVLQR trajectory."""

    TYPE = MsgType.TRAJ_KNOTS
    first_index: int = 0
    knots: tuple = ()

    def pack_payload(self) -> bytes:
        if not 1 <= len(self.knots) <= MAX_CHUNK_KNOTS:
            raise MessageError(f"TRAJ_KNOTS: {len(self.knots)} knots, allowed 1..{MAX_CHUNK_KNOTS}")
        body = b"".join(struct.pack(f"<{KNOT_FLOATS}f", *k) for k in self.knots)
        return struct.pack("<HB", self.first_index, len(self.knots)) + body

    @classmethod
    def unpack_payload(cls, payload: bytes):
        if len(payload) < 3:
            raise MessageError(f"TRAJ_KNOTS: payload of {len(payload)} bytes, need at least 3 + {KNOT_SIZE}")
        first, count = struct.unpack_from("<HB", payload)
        if not 1 <= count <= MAX_CHUNK_KNOTS or len(payload) != 3 + count * KNOT_SIZE:
            raise MessageError(
                f"TRAJ_KNOTS: count {count} with {len(payload)} payload bytes; allowed 1..{MAX_CHUNK_KNOTS} "
                f"knots of {KNOT_SIZE} bytes each"
            )
        fmt = f"<{KNOT_FLOATS}f"
        knots = tuple(struct.unpack_from(fmt, payload, 3 + i * KNOT_SIZE) for i in range(count))
        return cls(first, knots)

    def fields_dict(self) -> dict:
        return {"first_index": self.first_index, "knots": [list(k) for k in self.knots]}


@dataclass(frozen=True)
class TrajPatch(Message):
    """New references for knots of the uploaded TVLQR trajectory (the laptop's MPC): ``points`` (1..7 tuples
    of 8 floats, x*[6], u*[2]) go to knots ``first_knot + j * stride``; the MCU interpolates x*, u* of the
    knots between two patch points linearly in time and keeps every knot's t and K."""

    TYPE = MsgType.TRAJ_PATCH
    first_knot: int = 0
    stride: int = 1
    points: tuple = ()

    def pack_payload(self) -> bytes:
        if not 1 <= len(self.points) <= MAX_PATCH_POINTS:
            raise MessageError(f"TRAJ_PATCH: {len(self.points)} points, allowed 1..{MAX_PATCH_POINTS}")
        body = b"".join(struct.pack(f"<{PATCH_FLOATS}f", *q) for q in self.points)
        return struct.pack("<HBB", self.first_knot, self.stride, len(self.points)) + body

    @classmethod
    def unpack_payload(cls, payload: bytes):
        if len(payload) < 4:
            raise MessageError(
                f"TRAJ_PATCH: payload of {len(payload)} bytes, need at least 4 + {PATCH_POINT_SIZE}"
            )
        first, stride, count = struct.unpack_from("<HBB", payload)
        if not 1 <= count <= MAX_PATCH_POINTS or len(payload) != 4 + count * PATCH_POINT_SIZE:
            raise MessageError(
                f"TRAJ_PATCH: count {count} with {len(payload)} payload bytes; allowed 1..{MAX_PATCH_POINTS} "
                f"points of {PATCH_POINT_SIZE} bytes each"
            )
        fmt = f"<{PATCH_FLOATS}f"
        pts = tuple(struct.unpack_from(fmt, payload, 4 + i * PATCH_POINT_SIZE) for i in range(count))
        return cls(first, stride, pts)

    def fields_dict(self) -> dict:
        pts = [list(q) for q in self.points]
        return {"first_knot": self.first_knot, "stride": self.stride, "points": pts}


@dataclass(frozen=True)
class TrajEnd(Message):
    TYPE = MsgType.TRAJ_END
    FMT = "<HH"
    n_points: int = 0
    crc: int = 0


@dataclass(frozen=True)
class MoveToInitial(Message):
    """Move q2, q3 to the trajectory's first point within duration_s (0.1..10 s); swing_hand is the hand
    that will let go (the other one holds: it must be closed)."""

    TYPE = MsgType.MOVE_TO_INITIAL
    FMT = "<fB"
    duration_s: float = 1.0
    swing_hand: int = Hand.RIGHT


@dataclass(frozen=True)
class StartSwing(Message):
    """Needs mode READY. alpha in [0, 1] weights u_task; the swing hand (set by MOVE_TO_INITIAL) opens at
    once and is commanded closed catch_lead_s (0..0.5 s) before the trajectory's end."""

    TYPE = MsgType.START_SWING
    FMT = "<ff"
    alpha: float = 0.0
    catch_lead_s: float = 0.0


@dataclass(frozen=True)
class Stop(Message):
    """immediate 0: a running swing completes its catch first; 1: ramp the torques to zero now."""

    TYPE = MsgType.STOP
    FMT = "<B"
    immediate: int = 0


@dataclass(frozen=True)
class Gripper(Message):
    TYPE = MsgType.GRIPPER
    FMT = "<BB"
    hand: int = Hand.LEFT
    close: int = 1


@dataclass(frozen=True)
class ClearFault(Message):
    TYPE = MsgType.CLEAR_FAULT
    FMT = "<"


@dataclass(frozen=True)
class HelloReply(Message):
    TYPE = MsgType.HELLO_REPLY
    FMT = "<BBBBHBHI"
    version: int = PROTOCOL_VERSION
    fw_major: int = 0
    fw_minor: int = 0
    reset_cause: int = 0
    max_points: int = MAX_TRAJ_POINTS
    max_chunk_points: int = MAX_CHUNK_POINTS
    control_rate_hz: int = 1000
    uptime_ms: int = 0


@dataclass(frozen=True)
class Ack(Message):
    TYPE = MsgType.ACK
    FMT = "<BB"
    acked_type: int = 0
    acked_seq: int = 0


@dataclass(frozen=True)
class Nack(Message):
    TYPE = MsgType.NACK
    FMT = "<BBBI"
    acked_type: int = 0
    acked_seq: int = 0
    code: int = 0
    detail: int = 0

    def error(self) -> NackError:
        return NackError(self.acked_type, self.code, self.detail)


@dataclass(frozen=True)
class Telemetry(Message):
    TYPE = MsgType.TELEMETRY
    FMT = "<I3f3f2fBBBBHHfHHH"
    time_ms: int = 0
    q1: float = 0.0
    q2: float = 0.0
    q3: float = 0.0
    v1: float = 0.0
    v2: float = 0.0
    v3: float = 0.0
    tau2: float = 0.0
    tau3: float = 0.0
    mode: int = Mode.IDLE
    grippers: int = 0
    """bits 0-1: left GripperState, bits 2-3: right GripperState."""
    holding_hand: int = Hand.LEFT
    flags: int = 0
    """:class:`~.codes.TelemetryFlag` bits: 0 SESSION (handshake done), 1 TRAJ_VALID (trajectory valid),
    2 RAMP (torque ramp active), 3 MOTORS (motors enabled), 4 UFF (u_ff on), 5 FAULT_PENDING (deferred fault
    pending), 6 IOL_FAILED (the IOL term failed, and was left out, at least once this swing), 7 TVLQR (the
    stored trajectory is TVLQR knots)."""
    fault_flags: int = 0
    traj_index: int = 0
    swing_time_s: float = 0.0
    tx_dropped: int = 0
    rx_errors: int = 0
    uart_dropped: int = 0
    """bytes the MCU's UART did not accept (lost on the MCU side)."""

    @property
    def iol_failed(self) -> bool:
        return bool(self.flags & TelemetryFlag.IOL_FAILED)

    @property
    def flag_set(self) -> TelemetryFlag:
        """``flags`` as :class:`~.codes.TelemetryFlag` bits."""
        return TelemetryFlag(self.flags)

    @property
    def q(self) -> np.ndarray:
        return np.array([self.q1, self.q2, self.q3])

    @property
    def v(self) -> np.ndarray:
        return np.array([self.v1, self.v2, self.v3])

    @property
    def tau(self) -> np.ndarray:
        return np.array([self.tau2, self.tau3])

    @property
    def gripper_states(self) -> tuple[GripperState, GripperState]:
        return GripperState(self.grippers & 3), GripperState((self.grippers >> 2) & 3)

    @property
    def faults(self) -> list[Fault]:
        return [f for f in Fault if self.fault_flags & (1 << f)]


@dataclass(frozen=True)
class Event(Message):
    """code: a Fault bit (0..15) when a fault is raised, or an EventCode (>= 32)."""

    TYPE = MsgType.EVENT
    FMT = "<BBHIf"
    code: int = 0
    mode: int = 0
    fault_flags: int = 0
    time_ms: int = 0
    value: float = 0.0


@dataclass(frozen=True)
class Boot(Message):
    TYPE = MsgType.BOOT
    FMT = "<BBI"
    version: int = PROTOCOL_VERSION
    reset_cause: int = 0
    boot_count: int = 0


MESSAGE_CLASSES: dict[int, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        Hello,
        Heartbeat,
        Config,
        TrajBegin,
        TrajChunk,
        TrajKnots,
        TrajPatch,
        TrajEnd,
        MoveToInitial,
        StartSwing,
        Stop,
        Gripper,
        ClearFault,
        HelloReply,
        Ack,
        Nack,
        Telemetry,
        Event,
        Boot,
    )
}



def _f32(x) -> float:
    return float(np.float32(x))


# (message class, field, low, high): the ranges the MCU checks (firmware.c dispatch), with the named limits
_COMMAND_RANGES = (
    ("Config", "telemetry_period_ms", 0, CONFIG_TELEMETRY_PERIOD_MAX_MS),
    ("Config", "link_timeout_ms", CONFIG_LINK_TIMEOUT_MIN_MS, CONFIG_LINK_TIMEOUT_MAX_MS),
    ("MoveToInitial", "duration_s", HOMING_DURATION_MIN_S, HOMING_DURATION_MAX_S),
    ("MoveToInitial", "swing_hand", 0, 1),
    ("StartSwing", "alpha", 0.0, ALPHA_MAX),
    ("StartSwing", "catch_lead_s", 0.0, CATCH_LEAD_MAX_S),
    ("Stop", "immediate", 0, 1),
    ("Gripper", "hand", 0, 1),
    ("Gripper", "close", 0, 1),
)


def check_command(message: Message) -> Message:
    """``message`` if the MCU would accept its values, else :class:`~.errors.CommandError` naming the field
    and its allowed range (floats compared in binary32, as the MCU does). Other message types pass
    unchecked."""
    for cls_name, name, lo, hi in _COMMAND_RANGES:
        if type(message).__name__ != cls_name:
            continue
        value = getattr(message, name)
        if isinstance(lo, float):
            ok = np.isfinite(value) and _f32(lo) <= _f32(value) <= _f32(hi)
        else:
            ok = float(value).is_integer() and lo <= value <= hi
        if not ok:
            raise CommandError(
                f"{message.TYPE.name}: {name} = {value!r} is outside the allowed range [{lo}, {hi}]"
            )
    return message
