"""The hardware layer's exceptions, the MCU's NACK codes and their text."""

from __future__ import annotations

from enum import IntEnum

from .codes import MsgType
from .limits import MAX_TRAJ_POINTS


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
