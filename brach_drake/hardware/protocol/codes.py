"""The protocol's enumerations: message types, MCU modes, gripper states, hands, telemetry flags, fault bits
and event codes (``embedded/PROTOCOL.md``)."""

from __future__ import annotations

from enum import IntEnum, IntFlag

from ...gripper_mode import GripperMode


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
    """A gripper servo's state as the MCU reports it (telemetry ``grippers``, ``bd_gripper_state``); the
    simulator's :class:`~brach_drake.gripper_mode.GripperMode` maps to it and back (below)."""

    OPEN = 0
    CLOSED = 1
    OPENING = 2
    CLOSING = 3


_WIRE_OF_MODE = {
    GripperMode.OPEN: GripperState.OPEN,
    GripperMode.CLOSING: GripperState.CLOSING,
    GripperMode.SEATING: GripperState.CLOSED,  # the servo has closed; the jaws' last travel is the bar's
    GripperMode.CLOSED: GripperState.CLOSED,
    GripperMode.MISSED: GripperState.CLOSED,  # closed on nothing: the servo cannot tell
}
_MODE_OF_WIRE = {
    GripperState.OPEN: GripperMode.OPEN,
    GripperState.OPENING: GripperMode.OPEN,  # the simulator opens at once
    GripperState.CLOSING: GripperMode.CLOSING,
    GripperState.CLOSED: GripperMode.CLOSED,  # the MCU takes a closed gripper as holding its bar
}


def wire_gripper_state(mode: GripperMode | int) -> GripperState:
    """The state the MCU would report for a simulated gripper in ``mode``: SEATING and MISSED read CLOSED."""
    return _WIRE_OF_MODE[GripperMode(mode)]


def gripper_mode_of_wire(state: GripperState | int) -> GripperMode:
    """The simulator's mode for a reported servo ``state``: OPENING reads OPEN, CLOSED reads CLOSED
    (holding)."""
    return _MODE_OF_WIRE[GripperState(state)]


class Hand(IntEnum):
    LEFT = 0
    RIGHT = 1


class TelemetryFlag(IntFlag):
    """Bits of the telemetry's ``flags`` (``BD_TFLAG_*`` in ``embedded/firmware/firmware.h``)."""

    SESSION = 0x01
    """a session is open (HELLO accepted)"""
    TRAJ_VALID = 0x02
    """a complete trajectory is stored"""
    RAMP = 0x04
    """the torques are ramping to zero (STOP or a fault)"""
    MOTORS = 0x08
    """the motors are enabled"""
    UFF = 0x10
    """the plan's feed-forward u_ff is added"""
    FAULT_PENDING = 0x20
    """a fault raised during the swing is deferred until its catch"""
    IOL_FAILED = 0x40
    """the IOL term u_task could not be computed (and was left out) at least once since START_SWING"""
    TVLQR = 0x80
    """the stored trajectory is TVLQR knots: a swing runs u = u* + K (x_hat - x*)"""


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


class EventCode(IntEnum):
    HOMING_DONE = 32
    SWING_STARTED = 33
    CATCH_COMMANDED = 34
    SWING_DONE = 35
    STOPPED = 36
    FAULT_CLEARED = 37
    MPC_LATE = 38
    MPC_FAILED = 39
    CATCH_MISSED = 40
    RETRY_STARTED = 41
