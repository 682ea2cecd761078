"""What every swing controller hands back to the wiring (:mod:`brach_drake.control.wiring`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pydrake.systems.framework import InputPort, OutputPort, System


@dataclass(frozen=True)
class SwingController:
    """A swing controller inside the caller's builder.

    Attributes:
        name: its name in ``CONTROLLERS``.
        systems: its subsystems by role (``reference``, ``pid``, ``iol``, ``alpha`` for the PID family).
        u: the output port of the saturated swing torques [tau2, tau3] (N m).
        torque_limit_nm: |u| <= this (inf: no limit).
        predicted_catch_time_s: output port of the predicted catch time, or None.
        predicted_catch_gap_m: output port of the predicted distance of the hand from the bar there (m), or
            None.
        attempt: input port of the catch attempt (1 first; an increase starts a retry re-plan), or None for
            a controller that does not retry.
    """

    name: str
    systems: Mapping[str, System]
    u: OutputPort
    torque_limit_nm: float
    predicted_catch_time_s: OutputPort | None = None
    predicted_catch_gap_m: OutputPort | None = None
    attempt: InputPort | None = None
