"""The excitation through the firmware, like any swing: uploaded as tracking points, run by the host-built
MCU firmware in the loop with the true robot (:func:`brach_drake.hardware.in_the_loop.run_swing_in_the_loop`),
its telemetry written to the session log that the fit then reads.

The MCU runs the nominal robot (HELLO) and tracks the shoulders by its PID (u_config, no feed-forward); the
plant is the true robot with its motors (:func:`add_true_motors`: friction and torque scale), encoder counts
and the actuator delay. The wrist angle in the telemetry is the MCU's estimate (IMU and encoders), not a
measurement: that is what a real robot's log holds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource

from ..disturbance import GM6020_COUNTS_PER_REV
from ..hardware.protocol import MAX_TRAJ_POINTS, TRAJ_T_MAX_S, Mode
from ..layout import SWING_INPUT
from ..params import RobotParams, check_real
from .excitation import FourierExcitation, response
from .simulate import ACTUATOR_DELAY_S, ExcitationLog, SwingMotors
from .telemetry import write_session_log


@dataclass(frozen=True, eq=False)
class ExcitationPlan:
    """The excitation as a plan the session uploads (``HardwareSession.upload``): the nominal response's
    states ``x`` (N, 6) and torques ``u`` (N, 2) at times ``t`` (N,), made for ``params``."""

    params: RobotParams
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


def excitation_plan(nominal: RobotParams, excitation: FourierExcitation) -> ExcitationPlan:
    """The excitation's nominal response as tracking points within the MCU's limits (at most
    ``MAX_TRAJ_POINTS`` points, ``TRAJ_T_MAX_S`` s); raises ValueError naming the limit."""
    if excitation.duration_s > TRAJ_T_MAX_S:
        raise ValueError(
            f"excitation_plan: the excitation lasts {excitation.duration_s:g} s ({excitation.cycles} periods "
            f"of {excitation.period_s:g} s); the MCU holds at most {TRAJ_T_MAX_S:g} s: run fewer cycles"
        )
    dt = excitation.duration_s / (MAX_TRAJ_POINTS - 1)
    r = response(nominal, excitation, dt_s=max(dt, 0.005))
    return ExcitationPlan(nominal, r.t, r.x, r.u)


def add_true_motors(true_robot: RobotParams):
    """The ``plant_motors`` factory of ``run_swing_in_the_loop``: the true robot's motors
    (:class:`~brach_drake.identify.simulate.SwingMotors`) on the plant's applied generalized force, the
    plant's own actuation held at zero; returns the motors' ``command`` port."""

    def add(builder, plant):
        motors = builder.AddNamedSystem("true_motors", SwingMotors(true_robot))
        zero = builder.AddNamedSystem("no_actuation", ConstantVectorSource(np.zeros(SWING_INPUT.size)))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
        builder.Connect(plant.get_state_output_port(), motors.GetInputPort("state"))
        builder.Connect(motors.get_output_port(), plant.get_applied_generalized_force_input_port())
        return motors.GetInputPort("command")

    return add


def excite_through_firmware(
    true_robot: RobotParams,
    nominal: RobotParams,
    excitation: FourierExcitation,
    session_log: str | os.PathLike,
    firmware=None,
    duration_s: float | None = None,
    counts_per_rev: int | None = GM6020_COUNTS_PER_REV,
    actuator_delay_s: float = ACTUATOR_DELAY_S,
) -> tuple[Path, dict]:
    """Run ``excitation`` through the firmware (``firmware``: a running
    :class:`~brach_drake.hardware.bridge.LockstepFirmware`; None starts the host build) on ``true_robot``;
    the swing's telemetry (t, q, tau) is appended to ``session_log``. ``duration_s``: run only the
    excitation's first seconds (None: all of it). Returns the log's path and the run
    (``run_swing_in_the_loop``'s dict)."""
    from ..hardware.bridge import SilFirmware
    from ..hardware.in_the_loop import run_swing_in_the_loop

    plan = excitation_plan(nominal, excitation)
    if duration_s is not None:
        check_real("excite_through_firmware", "duration_s", duration_s, 0.0, plan.duration_s, lo_open=True,
                   unit="s")
        head = plan.t <= duration_s + 1e-9
        plan = ExcitationPlan(plan.params, plan.t[head], plan.x[head], plan.u[head])
    own = firmware is None
    firmware = SilFirmware() if own else firmware
    try:
        run = run_swing_in_the_loop(
            plan,
            firmware,
            params=nominal,
            plant_params=true_robot,
            counts_per_rev=counts_per_rev,
            actuator_delay_s=actuator_delay_s,
            plant_motors=add_true_motors(true_robot),
        )
    finally:
        if own:
            firmware.close()
    tel = run["telemetry"]
    swing = tel["mode"] == Mode.SWING  # after T the swing time stops (HOLD)
    if not np.any(swing):
        raise ValueError(f"excite_through_firmware: no swing telemetry (the MCU's mode: {run['mode']})")
    log = ExcitationLog(tel["t"][swing], tel["q"][swing], tel["tau"][swing])
    return write_session_log(session_log, log), run


__all__ = ["ExcitationPlan", "add_true_motors", "excitation_plan", "excite_through_firmware"]
