"""Codec of the host <-> MCU serial protocol (``embedded/PROTOCOL.md`` is the specification).

On the wire every frame is ``COBS(type | seq | payload | crc16_le) 0x00``:

* ``type`` (u8) message type, ``seq`` (u8) sequence number of the sender (wraps at 256);
* payload fields are little-endian, floats are IEEE-754 binary32;
* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over ``type | seq | payload``,
  appended least significant byte first;
* COBS (consistent overhead byte stuffing) removes every 0x00, which then delimits frames.

The module is pure Python (no Drake) so the firmware tests, the SIL bridge and the notebook share it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields
from enum import IntEnum

import numpy as np

from ..params import GRAVITY_MPS2, PAPER_ROBOT, RobotParams

PROTOCOL_VERSION = 4
MAX_FRAME_DECODED = 256
"""Largest decoded frame (type + seq + payload + CRC) either side accepts."""
MAX_FRAME_ENCODED = MAX_FRAME_DECODED + MAX_FRAME_DECODED // 254 + 1
"""Largest COBS-encoded frame, without its 0x00 delimiter."""
MAX_CHUNK_POINTS = 4
MAX_TRAJ_POINTS = 2000
POINT_FLOATS = 15
POINT_SIZE = 4 * POINT_FLOATS
KNOT_FLOATS = 21
"""A TVLQR knot (TRAJ_KNOTS): t, x*[6], u*[2], K[2][6] row-major."""
KNOT_SIZE = 4 * KNOT_FLOATS
MAX_CHUNK_KNOTS = 2
PATCH_FLOATS = 8
"""A TRAJ_PATCH point: x*[6], u*[2] of one knot of the uploaded TVLQR grid (its t and K stay as uploaded)."""
PATCH_POINT_SIZE = 4 * PATCH_FLOATS
MAX_PATCH_POINTS = 7
"""Patch points per TRAJ_PATCH: type + seq + 4 + 7 x 32 + CRC = 232 of the 256 bytes of a frame."""
TRAJ_FLAG_UFF = 0x01
"""TRAJ_BEGIN flags bit 0: add the plan's u_ff (tracking points)."""
TRAJ_FLAG_TVLQR = 0x02
"""TRAJ_BEGIN flags bit 1: the trajectory is TVLQR knots; a swing runs u = u* + K (x_hat - x*)."""
KNOT_U_MAX_NM = 10.0
KNOT_K_MAX = 10000.0

# Limits the MCU enforces on an uploaded trajectory (mirrored in embedded/firmware/protocol.h).
TRAJ_T_MAX_S = 10.0
TRAJ_Q_MAX_RAD = 7.0
TRAJ_V_MAX_RADPS = 30.0
TRAJ_P_MAX_M = 2.0
TRAJ_PDOT_MAX_MPS = 20.0
TRAJ_PDDOT_MAX_MPS2 = 500.0
TRAJ_UFF_MAX_NM = 1.2

# Command limits the MCU enforces (named as BD_* in embedded/firmware/protocol.h; a test compares them).
CONFIG_TELEMETRY_PERIOD_MAX_MS = 1000
"""CONFIG telemetry_period_ms: 0 (off) or 1..this."""
CONFIG_LINK_TIMEOUT_MIN_MS = 50
CONFIG_LINK_TIMEOUT_MAX_MS = 10000
HOMING_DURATION_MIN_S = 0.1
HOMING_DURATION_MAX_S = 10.0
ALPHA_MAX = 1.0
CATCH_LEAD_MAX_S = 0.5

# The robot model that HELLO and TRAJ_BEGIN carry: 7 binary32 values in this order, each within its range.
ROBOT_FLOATS = 7
ROBOT_FIELD_NAMES = (
    "arm_length_m",
    "body_length_m",
    "arm_mass_kg",
    "body_mass_kg",
    "arm_inertia_kgm2",
    "body_inertia_kgm2",
    "gravity_mps2",
)
ROBOT_LENGTH_MIN_M, ROBOT_LENGTH_MAX_M = 0.01, 2.0
ROBOT_MASS_MIN_KG, ROBOT_MASS_MAX_KG = 0.01, 50.0
ROBOT_INERTIA_MIN_KGM2, ROBOT_INERTIA_MAX_KGM2 = 1e-7, 10.0
ROBOT_GRAVITY_MIN_MPS2, ROBOT_GRAVITY_MAX_MPS2 = 9.7, 9.9


def robot_model(params: RobotParams) -> tuple[float, ...]:
    """The 7 values of the MCU's model of ``params`` (L, L_b, m_a, m_b, in-plane I_a, I_b, g), rounded to
    binary32 as they travel, so equal robots give equal tuples on both sides."""
    vals = (
        params.arm_length_m,
        params.body_length_m,
        params.arm_mass_kg,
        params.body_mass_kg,
        params.arm_inertia_inplane_kgm2,
        params.body_inertia_inplane_kgm2,
        GRAVITY_MPS2,
    )
    return tuple(float(np.float32(v)) for v in vals)


PAPER_MODEL = robot_model(PAPER_ROBOT)


class ProtocolError(Exception):
    """Base class of every error the hardware layer raises."""


class FramingError(ProtocolError):
    """A frame that is not valid COBS, is empty, or is longer than the protocol allows."""


class CrcError(ProtocolError):
    """A frame whose CRC-16/CCITT-FALSE does not match its contents (corrupted or truncated)."""


class MessageError(ProtocolError):
    """A frame that passed CRC but is not a valid message (unknown type, wrong payload length)."""


class VersionMismatchError(ProtocolError):
    """The MCU speaks another protocol version."""


class LinkTimeoutError(ProtocolError):
    """No (valid) reply from the MCU within the allowed time."""


class LinkLostError(ProtocolError):
    """The byte stream to the MCU itself failed (a serial port that vanished or reports an I/O error)."""


class McuResetError(ProtocolError):
    """The MCU rebooted: its session, trajectory and mode are gone."""


class TrajectoryError(ProtocolError, ValueError):
    """A trajectory the MCU would refuse (NaN, too many points, values out of range, time not increasing)."""


class CommandError(ProtocolError, ValueError):
    """A command with a value the MCU would refuse (NACK RANGE): says which field and what is allowed."""


class MsgType(IntEnum):
    HELLO = 0x01
    HEARTBEAT = 0x02
    CONFIG = 0x03
    TRAJ_BEGIN = 0x10
    TRAJ_CHUNK = 0x11
    TRAJ_END = 0x12
    TRAJ_KNOTS = 0x13
    TRAJ_PATCH = 0x14
    MOVE_TO_INITIAL = 0x20
    START_SWING = 0x21
    STOP = 0x22
    GRIPPER = 0x23
    CLEAR_FAULT = 0x24
    HELLO_REPLY = 0x81
    ACK = 0x82
    NACK = 0x83
    TELEMETRY = 0x84
    EVENT = 0x85
    BOOT = 0x86


class Mode(IntEnum):
    IDLE = 0
    HOMING = 1
    READY = 2
    SWING = 3
    HOLD = 4
    FAULT = 5


class GripperState(IntEnum):
    OPEN = 0
    CLOSED = 1
    OPENING = 2
    CLOSING = 3


class Hand(IntEnum):
    LEFT = 0
    RIGHT = 1


TFLAG_IOL_FAILED = 0x40
"""Telemetry ``flags`` bit: the IOL term u_task could not be computed at least once this swing."""
TFLAG_TVLQR = 0x80
"""Telemetry ``flags`` bit: the stored trajectory is TVLQR knots."""


class Fault(IntEnum):
    """Bit numbers of the telemetry's ``fault_flags`` (latched until CLEAR_FAULT)."""

    LINK_LOST = 0
    SENSOR = 1
    MOTOR_FEEDBACK = 2
    OVER_TEMP = 3
    STATE_RANGE = 4
    TRACKING = 5
    RESET = 6
    CONTROL_NAN = 7


class ErrorCode(IntEnum):
    OK = 0
    BAD_VERSION = 1
    NO_SESSION = 2
    BAD_LENGTH = 3
    UNKNOWN_TYPE = 4
    SEQUENCE = 5
    BAD_MODE = 6
    RANGE = 7
    NOT_FINITE = 8
    TOO_MANY_POINTS = 9
    CHUNK_ORDER = 10
    INCOMPLETE = 11
    NO_TRAJECTORY = 12
    UNSAFE = 13
    TIME_ORDER = 14
    FAULT_ACTIVE = 15
    TRAJ_CRC = 16
    ROBOT_MISMATCH = 17
    PATCH_PAST = 18


ERROR_TEXT = {
    ErrorCode.BAD_VERSION: "protocol version not supported (detail = the MCU's version)",
    ErrorCode.NO_SESSION: "no session: send HELLO first (the MCU may have been reset)",
    ErrorCode.BAD_LENGTH: "payload length wrong for this message type (detail = expected length)",
    ErrorCode.UNKNOWN_TYPE: "unknown message type",
    ErrorCode.SEQUENCE: "sequence number older than the last accepted one (detail = last accepted seq)",
    ErrorCode.BAD_MODE: "command not allowed in the MCU's current mode (detail = mode)",
    ErrorCode.RANGE: "a value is out of its allowed range (detail = index of the offending field)",
    ErrorCode.NOT_FINITE: "a trajectory value is NaN or infinite (detail = point index)",
    ErrorCode.TOO_MANY_POINTS: f"trajectory length must be 2..{MAX_TRAJ_POINTS} points (detail = maximum)",
    ErrorCode.CHUNK_ORDER: "trajectory chunk out of order (detail = next expected point index)",
    ErrorCode.INCOMPLETE: "trajectory incomplete (detail = points received)",
    ErrorCode.NO_TRAJECTORY: "no valid trajectory uploaded",
    ErrorCode.UNSAFE: "refused: the gripper holds the only bar the robot hangs from (or a swing is running)",
    ErrorCode.TIME_ORDER: "trajectory times must start at 0 and strictly increase (detail = point index)",
    ErrorCode.FAULT_ACTIVE: "fault condition still present (detail = active fault flags)",
    ErrorCode.TRAJ_CRC: "trajectory CRC mismatch (detail = CRC the MCU computed)",
    ErrorCode.ROBOT_MISMATCH: "the trajectory was planned for another robot than the session's (HELLO) robot "
    "(detail = index of the first differing value in ROBOT_FIELD_NAMES)",
    ErrorCode.PATCH_PAST: "TRAJ_PATCH starts at a knot the running swing has passed or is in; nothing was "
    "changed (detail = the first knot still ahead)",
}


class NackError(ProtocolError):
    """The MCU refused a request."""

    def __init__(self, request: MsgType | int, code: int, detail: int, extra: str = ""):
        self.request = request
        self.code = code
        self.detail = detail
        try:
            name = ErrorCode(code).name
            text = ERROR_TEXT.get(ErrorCode(code), "")
        except ValueError:
            name, text = f"code {code}", "unknown error code"
        try:
            req = MsgType(request).name
        except ValueError:
            req = f"type 0x{request:02x}"
        msg = f"MCU refused {req}: {name} ({text}); detail = {detail}"
        super().__init__(msg + (f"; {extra}" if extra else ""))


# ----------------------------------------------------------------------------------------------------------
# CRC and COBS


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE; ``crc16_ccitt_false(b"123456789") == 0x29B1``. Pass ``crc`` to continue."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no trailing delimiter)."""
    out = bytearray([0])
    code_pos, code = 0, 1
    last = len(data) - 1
    for i, b in enumerate(data):
        if b == 0:
            out[code_pos] = code
            code_pos, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF and i != last:
                out[code_pos] = code
                code_pos, code = len(out), 1
                out.append(0)
    out[code_pos] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`FramingError` for invalid input."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError(f"COBS: zero byte at offset {i} inside a frame (0x00 only delimits frames)")
        i += 1
        end = i + code - 1
        if end > n:
            raise FramingError(f"COBS: block at offset {i - 1} claims {code - 1} bytes, only {n - i} remain")
        block = data[i:end]
        if 0 in block:
            raise FramingError("COBS: zero byte inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# ----------------------------------------------------------------------------------------------------------
# Messages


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


class _WithRobot(Message):
    """A message whose last field ``robot`` is the 7-value robot model (:data:`ROBOT_FIELD_NAMES`)."""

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
class Hello(_WithRobot):
    """Opens the session and tells the MCU the robot it runs on (its IOL model; :func:`robot_model`)."""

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
class TrajBegin(_WithRobot):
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
    """bit 0: handshake done, 1: trajectory valid, 2: torque ramp active, 3: motors enabled, 4: u_ff on,
    5: deferred fault pending, 6: the IOL term failed (and was left out) at least once this swing."""
    fault_flags: int = 0
    traj_index: int = 0
    swing_time_s: float = 0.0
    tx_dropped: int = 0
    rx_errors: int = 0
    uart_dropped: int = 0
    """bytes the MCU's UART did not accept (lost on the MCU side)."""

    @property
    def iol_failed(self) -> bool:
        return bool(self.flags & TFLAG_IOL_FAILED)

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


class EventCode(IntEnum):
    HOMING_DONE = 32
    SWING_STARTED = 33
    CATCH_COMMANDED = 34
    SWING_DONE = 35
    STOPPED = 36
    FAULT_CLEARED = 37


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


@dataclass(frozen=True)
class Frame:
    seq: int
    message: Message


def encode_frame(message: Message, seq: int) -> bytes:
    """Bytes on the wire for ``message`` with sequence number ``seq``, 0x00 delimiter included."""
    if not 0 <= seq <= 255:
        raise ValueError(f"sequence number {seq} out of range 0..255")
    body = bytes([int(message.TYPE), seq]) + message.pack_payload()
    body += struct.pack("<H", crc16_ccitt_false(body))
    if len(body) > MAX_FRAME_DECODED:
        raise MessageError(f"frame of {len(body)} bytes exceeds the protocol maximum {MAX_FRAME_DECODED}")
    return cobs_encode(body) + b"\x00"


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame (with or without its trailing 0x00). Raises a :class:`ProtocolError` subclass."""
    if encoded.endswith(b"\x00"):
        encoded = encoded[:-1]
    if not encoded:
        raise FramingError("empty frame")
    if len(encoded) > MAX_FRAME_ENCODED:
        raise FramingError(f"frame of {len(encoded)} encoded bytes exceeds the maximum {MAX_FRAME_ENCODED}")
    body = cobs_decode(encoded)
    if len(body) < 4:
        raise FramingError(
            f"frame of {len(body)} bytes is shorter than type + seq + CRC (4 bytes): truncated"
        )
    if len(body) > MAX_FRAME_DECODED:
        raise FramingError(f"frame of {len(body)} bytes exceeds the protocol maximum {MAX_FRAME_DECODED}")
    (crc,) = struct.unpack("<H", body[-2:])
    calc = crc16_ccitt_false(body[:-2])
    if crc != calc:
        raise CrcError(
            f"CRC mismatch: frame says 0x{crc:04x}, contents give 0x{calc:04x} (corrupted or truncated)"
        )
    cls = MESSAGE_CLASSES.get(body[0])
    if cls is None:
        raise MessageError(f"unknown message type 0x{body[0]:02x}")
    return Frame(body[1], cls.unpack_payload(body[2:-2]))


@dataclass(frozen=True)
class DecoderState:
    """Immutable state of a streaming decoder (so it can live in a Drake context)."""

    buffer: bytes = b""
    overflow: bool = False
    frames: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    message_errors: int = 0


@dataclass
class StreamResult:
    frames: list = field(default_factory=list)
    errors: list = field(default_factory=list)


def feed(state: DecoderState, data: bytes) -> tuple[DecoderState, StreamResult]:
    """Split ``data`` into frames; returns the new state and the decoded frames and errors (never raises).

    Oversized frames are discarded up to the next delimiter; bad frames are counted by kind.
    """
    res = StreamResult()
    buf = bytearray(state.buffer)
    overflow = state.overflow
    counts = {
        "frames": state.frames,
        "crc": state.crc_errors,
        "framing": state.framing_errors,
        "message": state.message_errors,
    }
    start = 0
    while True:
        idx = data.find(b"\x00", start)
        if idx < 0:
            chunk = data[start:]
            if not overflow:
                buf += chunk
                if len(buf) > MAX_FRAME_ENCODED:
                    overflow, buf = True, bytearray()
            break
        chunk = data[start:idx]
        start = idx + 1
        if overflow or len(buf) + len(chunk) > MAX_FRAME_ENCODED:
            counts["framing"] += 1
            res.errors.append(FramingError(f"frame longer than {MAX_FRAME_ENCODED} encoded bytes, discarded"))
        else:
            buf += chunk
            if buf:
                try:
                    res.frames.append(decode_frame(bytes(buf)))
                    counts["frames"] += 1
                except CrcError as e:
                    counts["crc"] += 1
                    res.errors.append(e)
                except FramingError as e:
                    counts["framing"] += 1
                    res.errors.append(e)
                except MessageError as e:
                    counts["message"] += 1
                    res.errors.append(e)
        buf, overflow = bytearray(), False
    new = DecoderState(
        bytes(buf), overflow, counts["frames"], counts["crc"], counts["framing"], counts["message"]
    )
    return new, res


# ----------------------------------------------------------------------------------------------------------
# Trajectories


def validate_points(points: np.ndarray) -> np.ndarray:
    """Check an (N, 15) array of trajectory points against the MCU's limits; return it as float32.

    Raises :class:`TrajectoryError` saying which point and value is wrong and what is allowed.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != POINT_FLOATS:
        raise TrajectoryError(f"trajectory points must have shape (N, {POINT_FLOATS}), got {pts.shape}")
    n = pts.shape[0]
    if not 2 <= n <= MAX_TRAJ_POINTS:
        raise TrajectoryError(f"trajectory has {n} points; the MCU holds 2..{MAX_TRAJ_POINTS}")
    bad = ~np.isfinite(pts)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TrajectoryError(f"trajectory point {i}: {POINT_FIELD_NAMES[j]} is {pts[i, j]} (must be finite)")
    t = pts[:, 0].astype(np.float32)
    if t[0] != 0.0:
        raise TrajectoryError(f"trajectory must start at t = 0 s, starts at {pts[0, 0]} s")
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0)) + 1
        raise TrajectoryError(
            f"trajectory time must strictly increase: t[{i}] = {t[i]} after t[{i - 1}] = {t[i - 1]}"
        )
    if t[-1] > TRAJ_T_MAX_S:
        raise TrajectoryError(f"trajectory lasts {t[-1]} s, at most {TRAJ_T_MAX_S} s allowed")
    pts32 = pts.astype(np.float32)  # the MCU compares binary32 values with binary32 limits
    for cols, limit, what in _POINT_LIMITS:
        block = np.abs(pts32[:, cols])
        if (block > np.float32(limit)).any():
            i, j = np.argwhere(block > np.float32(limit))[0]
            name = POINT_FIELD_NAMES[cols.start + j]
            raise TrajectoryError(
                f"trajectory point {i}: {name} = {pts[i, cols.start + j]:.6g} outside the allowed "
                f"|{what}| <= {limit}"
            )
    return pts32


POINT_FIELD_NAMES = [
    "t",
    "q1_d",
    "q2_d",
    "q3_d",
    "v1_d",
    "v2_d",
    "v3_d",
    "px_d",
    "pz_d",
    "pdx_d",
    "pdz_d",
    "pddx_d",
    "pddz_d",
    "uff2",
    "uff3",
]
_POINT_LIMITS = [
    (slice(1, 4), TRAJ_Q_MAX_RAD, "q_d"),
    (slice(4, 7), TRAJ_V_MAX_RADPS, "v_d"),
    (slice(7, 9), TRAJ_P_MAX_M, "p_d"),
    (slice(9, 11), TRAJ_PDOT_MAX_MPS, "pdot_d"),
    (slice(11, 13), TRAJ_PDDOT_MAX_MPS2, "pddot_d"),
    (slice(13, 15), TRAJ_UFF_MAX_NM, "u_ff"),
]


KNOT_FIELD_NAMES = ["t", "q1", "q2", "q3", "v1", "v2", "v3", "u2", "u3"] + [
    f"K{i}{j}" for i in (2, 3) for j in range(6)
]
_KNOT_LIMITS = [
    (slice(1, 4), TRAJ_Q_MAX_RAD, "q*"),
    (slice(4, 7), TRAJ_V_MAX_RADPS, "v*"),
    (slice(7, 9), KNOT_U_MAX_NM, "u*"),
    (slice(9, 21), KNOT_K_MAX, "K"),
]


def validate_knots(knots: np.ndarray) -> np.ndarray:
    """Check an (N, 21) array of TVLQR knots against the MCU's limits; return it as float32, else
    :class:`TrajectoryError` naming the knot, the value and what is allowed."""
    k = np.asarray(knots, dtype=float)
    if k.ndim != 2 or k.shape[1] != KNOT_FLOATS:
        raise TrajectoryError(f"TVLQR knots must have shape (N, {KNOT_FLOATS}), got {k.shape}")
    if not 2 <= k.shape[0] <= MAX_TRAJ_POINTS:
        raise TrajectoryError(f"TVLQR trajectory has {k.shape[0]} knots; the MCU holds 2..{MAX_TRAJ_POINTS}")
    bad = ~np.isfinite(k)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TrajectoryError(f"TVLQR knot {i}: {KNOT_FIELD_NAMES[j]} is {k[i, j]} (must be finite)")
    k32 = k.astype(np.float32)
    t = k32[:, 0]
    if t[0] != 0.0 or (np.diff(t) <= 0).any() or t[-1] > TRAJ_T_MAX_S:
        raise TrajectoryError(
            f"TVLQR knot times must start at 0 s, strictly increase (in binary32) and end by {TRAJ_T_MAX_S} s"
        )
    for cols, limit, what in _KNOT_LIMITS:
        block = np.abs(k32[:, cols])
        if (block > np.float32(limit)).any():
            i, j = np.argwhere(block > np.float32(limit))[0]
            raise TrajectoryError(
                f"TVLQR knot {i}: {KNOT_FIELD_NAMES[cols.start + j]} = {k[i, cols.start + j]:.6g} "
                f"outside the allowed |{what}| <= {limit}"
            )
    return k32


PATCH_FIELD_NAMES = KNOT_FIELD_NAMES[1:9]


def check_patch(message: TrajPatch, n_knots: int) -> TrajPatch:
    """``message`` if the MCU would accept it on a TVLQR trajectory of ``n_knots`` knots (apart from the knots
    a running swing has passed, which only the MCU knows), else :class:`TrajectoryError` saying what is wrong
    and what is allowed: first_knot < n_knots, stride >= 1, the last patched knot first_knot + (count - 1)
    stride < n_knots, 1..7 points, every value finite, |q*| <= 7 rad, |v*| <= 30 rad/s, |u*| <= 10 N m
    (compared in binary32, as the MCU does)."""
    count = len(message.points)
    if not 0 <= message.first_knot < n_knots:
        raise TrajectoryError(
            f"TRAJ_PATCH: first_knot {message.first_knot} outside the knots 0..{n_knots - 1}"
        )
    if not 1 <= message.stride <= 255:
        raise TrajectoryError(f"TRAJ_PATCH: stride {message.stride} outside 1..255 knots")
    if not 1 <= count <= MAX_PATCH_POINTS:
        raise TrajectoryError(f"TRAJ_PATCH: {count} points, allowed 1..{MAX_PATCH_POINTS}")
    last = message.first_knot + (count - 1) * message.stride
    if last >= n_knots:
        raise TrajectoryError(
            f"TRAJ_PATCH: {count} points {message.stride} knots apart from knot {message.first_knot} "
            f"reach knot {last}, beyond the last knot {n_knots - 1}"
        )
    pts = np.asarray(message.points, dtype=float).reshape(count, PATCH_FLOATS)
    bad = ~np.isfinite(pts)
    if bad.any():
        j, k = np.argwhere(bad)[0]
        raise TrajectoryError(f"TRAJ_PATCH point {j}: {PATCH_FIELD_NAMES[k]} is {pts[j, k]} (must be finite)")
    for cols, limit, what in _KNOT_LIMITS[:3]:
        block = np.abs(pts[:, slice(cols.start - 1, cols.stop - 1)].astype(np.float32))
        if (block > np.float32(limit)).any():
            j, k = np.argwhere(block > np.float32(limit))[0]
            raise TrajectoryError(
                f"TRAJ_PATCH point {j}: {PATCH_FIELD_NAMES[cols.start - 1 + k]} = "
                f"{pts[j, cols.start - 1 + k]:.6g} outside the allowed |{what}| <= {limit}"
            )
    return message


def knots_of_schedule(t, x, u, K) -> np.ndarray:
    """(M+1, 21) knots of a TVLQR schedule with knots t (M+1,), x (M+1, 6), u (M, 2), K (M, 2, 6): knot i
    carries u_i, K_i of the interval it starts; the last knot repeats the last interval's (the MCU, like
    :meth:`brach_drake.control.tvlqr.GainSchedule.reference`, uses them at and after the last knot)."""
    t, x, u, K = (np.asarray(a, float) for a in (t, x, u, K))
    M = u.shape[0]
    uu = np.vstack([u, u[-1:]])
    KK = np.concatenate([K, K[-1:]]).reshape(M + 1, 12)
    return np.column_stack([t - t[0], x, uu, KK])


def knot_messages(knots_f32: np.ndarray, chunk_knots: int = MAX_CHUNK_KNOTS) -> list[TrajKnots]:
    """TRAJ_KNOTS messages covering all knots."""
    return [
        TrajKnots(i, tuple(tuple(float(v) for v in k) for k in knots_f32[i : i + chunk_knots]))
        for i in range(0, len(knots_f32), chunk_knots)
    ]


def trajectory_crc(points_f32: np.ndarray) -> int:
    """CRC-16/CCITT-FALSE over all points (or knots) as they travel in TRAJ_CHUNK (TRAJ_KNOTS) messages
    (TRAJ_END carries it)."""
    return crc16_ccitt_false(np.ascontiguousarray(points_f32, dtype="<f4").tobytes())


def chunk_messages(points_f32: np.ndarray, chunk_points: int = MAX_CHUNK_POINTS) -> list[TrajChunk]:
    """TRAJ_CHUNK messages covering all points."""
    out = []
    for i in range(0, len(points_f32), chunk_points):
        block = points_f32[i : i + chunk_points]
        out.append(TrajChunk(i, tuple(tuple(float(x) for x in p) for p in block)))
    return out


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
    """``message`` if the MCU would accept its values, else :class:`CommandError` naming the field and its
    allowed range (floats compared in binary32, as the MCU does). Other message types pass unchecked."""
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
