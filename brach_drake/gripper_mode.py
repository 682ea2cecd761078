"""The modes of a simulated gripper: one vocabulary for the single swing's catch
(:mod:`brach_drake.control.catch`) and the traverse (:mod:`brach_drake.traverse.gripper`).

The MCU reports another, coarser state on the wire (:class:`brach_drake.hardware.protocol.GripperState`: its
servo's open, closed, opening, closing; values fixed by the protocol): it cannot tell a bar in the jaws from
none. :func:`brach_drake.hardware.protocol.wire_gripper_state` and
:func:`~brach_drake.hardware.protocol.gripper_mode_of_wire` map between the two.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["GripperMode"]


class GripperMode(IntEnum):
    """A gripper's mode (the simulator's; opening is taken as instantaneous)."""

    OPEN = 0
    CLOSING = 1
    """close commanded; the servo's closing time has not yet elapsed"""
    SEATING = 2
    """the jaws have a bar and draw the hand onto its axis (the traverse's jaw model only)"""
    CLOSED = 3
    """holding a bar"""
    MISSED = 4
    """the jaws closed on nothing; the hand is free"""
