"""The protocol's version, sizes and the limits the MCU enforces (mirrored in
``embedded/firmware/protocol.h``; ``tests/test_fw_parity.py`` compares them), and the robot model that HELLO
and TRAJ_BEGIN carry."""

from __future__ import annotations

import numpy as np

from ...params import GRAVITY_MPS2, PAPER_ROBOT, RobotParams

FIRMWARE_ROBOT = PAPER_ROBOT
"""The robot the firmware is built for: ``embedded/firmware/robot_params.h`` is generated from it
(:mod:`brach_drake.hardware.robot_header`), with its motors' torque limit."""

PROTOCOL_VERSION = 5
MAX_FRAME_DECODED = 256
"""Largest decoded frame (type + seq + payload + CRC) either side accepts."""
MAX_FRAME_ENCODED = MAX_FRAME_DECODED + MAX_FRAME_DECODED // 254 + 1
"""Largest COBS-encoded frame, without its 0x00 delimiter."""
MAX_CHUNK_POINTS = 4
MAX_TRAJ_POINTS = 1500
"""Trajectory points (or TVLQR knots) the MCU holds (protocol 5; 2000 before the onboard MPC's buffers)."""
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
TRAJ_FLAG_MPC = 0x04
"""TRAJ_BEGIN flags bit 2 (protocol 5; with bit 1 only): the swing re-plans on the MCU (the onboard MPC) along
the uploaded knots and runs the newest re-plan's law, the uploaded TVLQR when a re-plan is late or fails."""
KNOT_U_MAX_NM = 10.0
KNOT_K_MAX = 10000.0

# Limits the MCU enforces on an uploaded trajectory (mirrored in embedded/firmware/protocol.h).
TRAJ_T_MAX_S = 10.0
TRAJ_Q_MAX_RAD = 7.0
TRAJ_V_MAX_RADPS = 30.0
TRAJ_P_MAX_M = 2.0
TRAJ_PDOT_MAX_MPS = 20.0
TRAJ_PDDOT_MAX_MPS2 = 500.0
TRAJ_UFF_MAX_NM = FIRMWARE_ROBOT.motor.continuous_torque_nm
"""|u_ff| of a tracking point: the shoulder motors' continuous torque (``BD_TRAJ_UFF_MAX_NM``)."""
TAU_MAX_NM = FIRMWARE_ROBOT.motor.continuous_torque_nm
"""The MCU's torque clamp |tau| <= this (``BD_TAU_MAX``; ``robot_params.h`` is generated from the same
motor)."""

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
