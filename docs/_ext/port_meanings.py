"""One-line meanings of the LeafSystems' ports, keyed by class and port name.

A stop-gap: each entry belongs in its class's docstring, in a port section (``Ports:``, ``Input ports:``,
``Output ports:``; one entry ``name`` (size): meaning per port, as ``CascadedPid`` has), which
:mod:`ports` reads first; move them there and delete them here (the build warns while both say it).
The sizes are not written here: the reference reads them from the built systems. The wording is taken
from the classes' docstrings.
"""

from __future__ import annotations

MEANINGS: dict[str, dict[str, str]] = {
    "brach_drake.control.catch.CatchTimer": {
        "x_hat": "the state estimate [q1, q2, q3, v1, v2, v3]",
        "u": "the shoulder torque being applied (N m)",
        "predicted_catch_time_s": "optional: the controller's predicted swing time of the nearest approach "
        "(s); unconnected: the timer predicts with the held torque",
        "predicted_catch_gap_m": "optional: the controller's predicted distance there (m)",
        "gripper": "the swing gripper's GripperMode",
        "close_command": "the swing gripper's command: 1 close, 0 open",
        "hold_command": "the holding gripper's command: 1 closed",
        "attempt": "the current catch attempt, from 1",
        "phase": "the catch logic's CatchPhase",
        "catch_log": "[last close time, its predicted nearest-approach time, predicted distance, misses so "
        "far, time the first attempt was reported missed without closing]; s, -1 if none",
    },
    "brach_drake.control.catch.SwingGripper": {
        "state": "the plant's true x",
        "close_command": "1 close, 0 open",
        "gripper": "the swing gripper's GripperMode",
        "gap": "distance of the gripper centre from the bar axis when closing ended (m); -1 before",
    },
    "brach_drake.control.estimator.ImuEncoderSensors": {
        "state": "the plant's true x",
        "measurements": "MEASUREMENTS: q2, q3 in whole encoder counts, d(q1 + q2)/dt + bias + noise (rad/s), "
        "beta + tilt error (rad)",
    },
    "brach_drake.control.estimator.SwingStateEstimator": {
        "measurements": "MEASUREMENTS: the encoders' q2, q3, the IMU's body rate (rad/s) and tilt at rest "
        "(rad)",
        "role": "optional: a traverse's holding hand; a change restarts the estimate (new swing coordinates)",
        "u": "optional: the torque command being applied, for the model's acceleration feedforward (N m)",
        "x_hat": "the estimate [q1, q2, q3, v1, v2, v3] at the current sample; zero before the first",
    },
    "brach_drake.control.iol.TaskSpaceIol": {
        "state": "the swing state x",
        "p_desired": "the swing hand's desired world (x, z) position (m)",
        "pdot_desired": "its desired velocity (m/s)",
        "pddot_desired": "its desired acceleration (m/s^2)",
        "u_task": "the task-space torque u_task (N m)",
        "hand_error": "y = p_d - FK(q) (m)",
    },
    "brach_drake.control.mpc.SwingMpc": {
        "x_hat": "the state estimate",
        "swing_clock": "[swing_index, time since that swing started (s)]; index -1: no swing, zero torque",
        "attempt": "optional: the catch logic's attempt number (unconnected: 1); an increase starts a retry",
        "u": "the saturated shoulder torques (N m), held between ticks",
        "predicted_catch_time_s": "swing time of the hand's nearest approach to the bar (s)",
        "predicted_catch_gap_m": "the distance there (m)",
    },
    "brach_drake.control.reference.SwingClock": {
        "swing_clock": "[0, t - start_s] from start_s on, [-1, 0] before (no swing active)",
    },
    "brach_drake.control.reference.SwingReference": {
        "swing_clock": "[swing_index, time since that swing started (s)]; index -1: no swing active",
        "q_desired": "the active plan's q2, q3 (rad)",
        "v_desired": "their rates (rad/s)",
        "x_desired": "the plan's whole state [q, v]",
        "u_desired": "the plan's u* (N m)",
        "p_desired": "the swing hand's desired (x, z) (m)",
        "pdot_desired": "its desired velocity (m/s)",
        "pddot_desired": "its desired acceleration (m/s^2)",
        "active": "1 while a swing is active, else 0",
    },
    "brach_drake.control.tvlqr.TvlqrTracker": {
        "x_hat": "the state estimate [q1 q2 q3 v1 v2 v3]",
        "swing_clock": "[swing_index, time since that swing started (s)]; index -1: no swing, zero torque",
        "u": "the saturated shoulder torques (N m), held between samples",
        "predicted_catch_time_s": "swing time of the hand's nearest approach to the bar under this law (s)",
        "predicted_catch_gap_m": "the distance there (m)",
    },
    "brach_drake.disturbance.SpatialForceDisturbance": {
        "spatial_forces": "the ExternallyAppliedSpatialForce of the pushes active at t",
    },
    "brach_drake.disturbance.SwingPushes": {
        "swing_clock": "[swing index, time since its release (s)]; index -1 outside swings",
        "spatial_forces": "the pushes of the running swing active at that swing time",
    },
    "brach_drake.disturbance.EncoderQuantizer": {
        "state": "a state [q, v]",
        "state_measured": "the same with the chosen angles rounded to whole encoder counts",
    },
    "brach_drake.disturbance.SensorNoise": {
        "in": "the vector to disturb",
        "out": "it plus zero-mean Gaussian noise, redrawn every period_s",
    },
    "brach_drake.hardware.bridge.FirmwareBridge": {
        "motor_enable": "1 while the firmware enables the motors",
    },
    "brach_drake.hardware.interface.HardwareInterface": {
        "command": "optional: a CommandQueue, the tuple of requests so far; each is sent once, in order",
        "state": "latest telemetry [q1, q2, q3, v1, v2, v3] (zeros before the first telemetry)",
        "torque": "latest applied shoulder torques [tau2, tau3] (N m)",
        "mode": "the MCU's Mode, -1 before telemetry",
        "gripper_states": "left, right GripperState",
        "telemetry": "the latest Telemetry or None",
        "status": "the whole HwState (link statistics, results of requests, events)",
    },
    "brach_drake.hardware.twin.FirmwareEstimateTwin": {
        "state": "the plant's x",
        "u": "the shoulder torques the MCU applied at this tick (N m): the EKF's prediction input",
        "x_hat": "the MCU's estimate at this tick (direct feedthrough)",
    },
    "brach_drake.hybrid.simulate.HybridTracker": {
        "ladder_state": "the physical ladder state",
        "u": "physical shoulder torques [left, right] (N m), held between samples",
    },
    "brach_drake.hybrid.closed_loop.HybridMpc": {
        "ladder_state": "the measured physical ladder state (shoulders in whole encoder counts)",
        "gripper_state": "both grippers' states (GRIPPER_STATE): the catch is switched on their report",
        "u": "physical shoulder torques [left, right] (N m), held between samples",
        "command": "left, right gripper commands: 1 close, 0 open",
    },
    "brach_drake.hybrid.simulate.GripperSchedule": {
        "command": "left, right gripper commands: 1 close, 0 open",
    },
    "brach_drake.traverse.diagram.SwingTorqueMap": {
        "u_swing": "the swing controller's [tau2, tau3] (N m)",
        "u_hold": "the hold controller's [tau2, tau3] (N m)",
        "swing_active": "> 0.5 selects u_swing",
        "holding_hand": "the holding hand (LEFT or RIGHT)",
        "u": "left, right shoulder torques (N m)",
    },
    "brach_drake.traverse.plant.LadderInterface": {
        "plant_state": "the ladder plant's state, rooted at the holding hand",
        "u": "physical shoulder torques [left, right] (N m)",
        "jaw_forces": "the grippers' jaw forces (JAW_FORCES)",
        "ladder_state": "the physical ladder state (LADDER_STATE)",
        "actuation": "for the plant's actuation input",
        "spatial_forces": "the jaw forces on the plant's arm bodies",
    },
    "brach_drake.traverse.sequencer.Sequencer": {
        "ladder_state": "the physical ladder state",
        "gripper_state": "the grippers' state (GRIPPER_STATE)",
        "predicted_catch_time_s": "s after the release: the swing controller's, or NaN for the plan's T",
        "predicted_catch_gap_m": "optional: the controller's predicted distance of the nearest approach "
        "(m); unconnected or NaN: no early miss report",
        "swing_state": "the state estimate x_hat in swing coordinates, wrapped to the reference's branch",
        "swing_clock": "[swing index, time since its release (s)]; index -1 outside swings",
        "swing_active": "1 from the swing controller's first sample after the release to the catch",
        "hold_active": "1 - swing_active, for the hold controller's active input",
        "q_desired": "the hold controller's reference angles (rad)",
        "v_desired": "its reference rates (rad/s)",
        "u_feedforward": "its feedforward torque (N m)",
        "holding_hand": "the holding hand (LEFT or RIGHT)",
        "gripper_command": "left, right gripper commands",
        "attempt": "the current swing's catch attempt, from 1",
        "signals": "all of these at once (split by add_signal_demultiplexer)",
        "sequencer_state": "the discrete state (state_layout), for logs",
    },
}
