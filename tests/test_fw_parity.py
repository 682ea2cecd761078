"""The firmware's named limits and codes (embedded/firmware/*.h) equal the Python codec's constants."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from brach_drake.control import CascadedPidParams, IolParams
from brach_drake.hardware import protocol as p
from brach_drake.hardware import robot_header
from brach_drake.params import PAPER_ROBOT

FW = Path(__file__).resolve().parents[1] / "embedded" / "firmware"
NUMBER = r"\(?(-?[0-9][0-9.eE+-]*)f?\)?"


def _numeric(text: str) -> dict[str, float]:
    return {k: float(v) for k, v in re.findall(rf"^#define BD_(\w+) {NUMBER}(?:\s|$)", text, re.M)}


def _defines(header: str) -> dict[str, float]:
    """The numeric BD_* defines of a firmware header, and those that name another header's BD_* define
    (``#define BD_TAU_MAX BD_ROBOT_...``, optionally cast to float) with that define's value."""
    every = {}
    for h in sorted(FW.glob("*.h")):
        every.update(_numeric(h.read_text()))
    text = (FW / header).read_text()
    out = _numeric(text)
    for name, ref in re.findall(r"^#define BD_(\w+) \(*(?:\(float\))?BD_(\w+)\)*(?:\s|$)", text, re.M):
        out[name] = every[ref]
    return out


def _enum(header: str, name: str) -> dict[str, int]:
    body = re.search(rf"enum {name} \{{(.*?)\}};", (FW / header).read_text(), re.S).group(1)
    return {k: int(v) for k, v in re.findall(r"BD_\w+?_(\w+) = (\d+)", body)}


# every named limit the MCU checks a command against, with its Python twin
LIMITS = [
    "PROTOCOL_VERSION",
    "MAX_CHUNK_POINTS",
    "TRAJ_MAX_POINTS:MAX_TRAJ_POINTS",
    "POINT_FLOATS",
    "KNOT_FLOATS",
    "MAX_CHUNK_KNOTS",
    "PATCH_FLOATS",
    "MAX_PATCH_POINTS",
    "KNOT_U_MAX_NM",
    "KNOT_K_MAX",
    "MAX_FRAME_DECODED",
    "TRAJ_T_MAX_S",
    "TRAJ_Q_MAX_RAD",
    "TRAJ_V_MAX_RADPS",
    "TRAJ_P_MAX_M",
    "TRAJ_PDOT_MAX_MPS",
    "TRAJ_PDDOT_MAX_MPS2",
    "TRAJ_UFF_MAX_NM",
    "CONFIG_TELEMETRY_PERIOD_MAX_MS",
    "CONFIG_LINK_TIMEOUT_MIN_MS",
    "CONFIG_LINK_TIMEOUT_MAX_MS",
    "HOMING_DURATION_MIN_S",
    "HOMING_DURATION_MAX_S",
    "ALPHA_MAX",
    "CATCH_LEAD_MAX_S",
    "ROBOT_FLOATS",
    "ROBOT_LENGTH_MIN_M",
    "ROBOT_LENGTH_MAX_M",
    "ROBOT_MASS_MIN_KG",
    "ROBOT_MASS_MAX_KG",
    "ROBOT_INERTIA_MIN_KGM2",
    "ROBOT_INERTIA_MAX_KGM2",
    "ROBOT_GRAVITY_MIN_MPS2",
    "ROBOT_GRAVITY_MAX_MPS2",
]


@pytest.mark.parametrize("pair", LIMITS)
def test_named_limit_is_the_same_on_both_sides(pair):
    c_name, _, py_name = pair.partition(":")
    c = _defines("protocol.h")
    assert c_name in c, f"BD_{c_name} is not a plain numeric #define in protocol.h"
    assert c[c_name] == pytest.approx(getattr(p, py_name or c_name), rel=1e-7)


def test_every_protocol_limit_define_has_a_python_twin():
    """A new limit in protocol.h fails here until protocol/limits.py mirrors it (and LIMITS lists it)."""
    listed = {pair.partition(":")[0] for pair in LIMITS}
    skip = {"FW_MAJOR", "FW_MINOR", "POINT_SIZE", "KNOT_SIZE", "PATCH_POINT_SIZE", "MAX_FRAME_ENCODED"}
    skip.add("MAX_PAYLOAD")
    assert set(_defines("protocol.h")) - listed - skip == set()


def test_error_codes_are_the_same_on_both_sides():
    c = _enum("protocol.h", "bd_error")
    assert c == {e.name: int(e) for e in p.ErrorCode}
    assert set(p.ERROR_TEXT) == set(p.ErrorCode) - {p.ErrorCode.OK}


def test_gripper_states_are_the_same_on_both_sides():
    assert _enum("firmware.h", "bd_gripper_state") == {s.name: int(s) for s in p.GripperState}


def test_fault_bits_and_telemetry_flags_are_the_same_on_both_sides():
    text = (FW / "firmware.h").read_text()
    faults = {k: int(v) for k, v in re.findall(r"#define BD_FAULT_(\w+) \(1u << (\d+)\)", text)}
    assert faults == {f.name: int(f) for f in p.Fault}
    flags = {k: int(v, 16) for k, v in re.findall(r"#define BD_TFLAG_(\w+) (0x[0-9A-Fa-f]+)u", text)}
    assert len(flags) == 8 and flags == {f.name: int(f) for f in p.TelemetryFlag}
    header = (FW / "protocol.h").read_text()
    found = re.findall(r"#define BD_TRAJ_FLAG_(\w+) (0x[0-9A-Fa-f]+)u", header)
    traj_flags = {k: int(v, 16) for k, v in found}
    assert traj_flags == {"UFF": p.TRAJ_FLAG_UFF, "TVLQR": p.TRAJ_FLAG_TVLQR, "MPC": p.TRAJ_FLAG_MPC}


def _wire_order_mismatches(model: tuple[float, ...], params) -> list[str]:
    """Where ``model`` (the 7 values HELLO carries) is not the firmware's order: robot_from_wire (firmware.c)
    puts w[i] into a bd_robot_t field, bd_robot_default (control.c) fills that field from a BD_ROBOT_* define
    of robot_params.h, and robot_header names the RobotParams value of each define."""
    wire = re.search(r"static void robot_from_wire\(.*?\{(.*?)\}", (FW / "firmware.c").read_text(), re.S)
    field_of_index = {int(i): name for name, i in re.findall(r"r->(\w+) = w\[(\d)\]", wire.group(1))}
    default = re.search(r"void bd_robot_default\(.*?\{(.*?)\}", (FW / "control.c").read_text(), re.S)
    define_of_field = dict(re.findall(r"r->(\w+) = \(float\)BD_ROBOT_(\w+);", default.group(1)))
    values = robot_header.header_values(params)
    assert sorted(field_of_index) == list(range(p.ROBOT_FLOATS)) == list(range(len(model)))
    out = []
    for i in range(p.ROBOT_FLOATS):
        define = define_of_field[field_of_index[i]]
        if model[i] != float(np.float32(values[define])):
            where = f"w[{i}] -> r->{field_of_index[i]} (BD_ROBOT_{define})"
            out.append(f"{where}: {model[i]} != {values[define]}")
        if not p.ROBOT_FIELD_NAMES[i].upper().startswith(define):
            out.append(f"ROBOT_FIELD_NAMES[{i}] = {p.ROBOT_FIELD_NAMES[i]!r} does not name BD_ROBOT_{define}")
    return out


# a robot whose seven values all differ, so a swap of any two shows
DISTINCT = replace(
    PAPER_ROBOT,
    arm_length_m=0.31,
    body_length_m=0.09,
    arm_mass_kg=0.41,
    body_mass_kg=2.2,
    arm_inertia_inplane_kgm2=0.0021,
    body_inertia_inplane_kgm2=0.018,
)


def test_robot_model_order_is_the_firmware_struct_order():
    """protocol.robot_model(params) sends each RobotParams value where the firmware reads it (HELLO's 7
    values, firmware.c robot_from_wire -> bd_robot_t -> the BD_ROBOT_* define of the same quantity)."""
    assert len(set(p.robot_model(DISTINCT))) == p.ROBOT_FLOATS
    assert _wire_order_mismatches(p.robot_model(DISTINCT), DISTINCT) == []
    assert _wire_order_mismatches(p.robot_model(PAPER_ROBOT), PAPER_ROBOT) == []


def test_the_wire_order_check_can_fail():
    model = list(p.robot_model(DISTINCT))
    model[2], model[3] = model[3], model[2]  # arm and body masses swapped
    assert len(_wire_order_mismatches(tuple(model), DISTINCT)) == 2
    assert _wire_order_mismatches(p.robot_model(PAPER_ROBOT), DISTINCT)


# every #define of controller_defaults.h and its Python twin
def _controller_twins() -> dict[str, float]:
    pid, iol = CascadedPidParams(), IolParams()
    return {
        "CTRL_RATE_HZ": pid.rate_hz,
        "PID_POS_KP": pid.position.kp,
        "PID_POS_KI": pid.position.ki,
        "PID_POS_KD": pid.position.kd,
        "PID_VEL_KP": pid.velocity.kp,
        "PID_VEL_KI": pid.velocity.ki,
        "PID_VEL_KD": pid.velocity.kd,
        "PID_I_MAX": pid.integrator_limit,
        "TAU_MAX": p.TAU_MAX_NM,
        "UFF_ENABLE": float(pid.feedforward),
        "IOL_ALPHA": p.StartSwing().alpha,  # the MCU's boot alpha is the host's default START_SWING alpha
        "IOL_KP": iol.kp,
        "IOL_KD": iol.kd,
        "IOL_SV_RATIO": iol.singular_value_ratio,
    }


def test_every_controller_default_equals_its_python_twin():
    """controller_defaults.h against the library's defaults; a new define fails here until it has a twin."""
    c, py = _defines("controller_defaults.h"), _controller_twins()
    assert set(c) == set(py)
    assert {k: c[k] for k in py} == pytest.approx(py, rel=1e-7)


def test_the_torque_limit_is_the_motors_on_both_sides():
    """BD_TAU_MAX and BD_TRAJ_UFF_MAX_NM reach the generated robot header; its value is the firmware robot's
    motor, as are the host's limits and the Python PID's default clamp."""
    motor = p.FIRMWARE_ROBOT.motor.continuous_torque_nm
    assert p.FIRMWARE_ROBOT is PAPER_ROBOT
    assert _defines("controller_defaults.h")["TAU_MAX"] == motor
    assert _defines("protocol.h")["TRAJ_UFF_MAX_NM"] == motor
    assert p.TAU_MAX_NM == p.TRAJ_UFF_MAX_NM == CascadedPidParams().torque_limit_nm == motor
    for header, name in (("controller_defaults.h", "TAU_MAX"), ("protocol.h", "TRAJ_UFF_MAX_NM")):
        line = re.search(rf"^#define BD_{name} (.*)$", (FW / header).read_text(), re.M).group(1)
        assert "BD_ROBOT_MOTOR_CONTINUOUS_TORQUE_NM" in line, f"BD_{name} restates a number: {line}"


@pytest.mark.parametrize(
    "message, field",
    [
        (p.Config(telemetry_period_ms=p.CONFIG_TELEMETRY_PERIOD_MAX_MS + 1), "telemetry_period_ms"),
        (p.Config(link_timeout_ms=p.CONFIG_LINK_TIMEOUT_MIN_MS - 1), "link_timeout_ms"),
        (p.Config(link_timeout_ms=p.CONFIG_LINK_TIMEOUT_MAX_MS + 1), "link_timeout_ms"),
        (p.MoveToInitial(duration_s=0.099), "duration_s"),
        (p.MoveToInitial(duration_s=10.01), "duration_s"),
        (p.MoveToInitial(duration_s=float("nan")), "duration_s"),
        (p.MoveToInitial(swing_hand=2), "swing_hand"),
        (p.StartSwing(alpha=1.001), "alpha"),
        (p.StartSwing(alpha=-0.001), "alpha"),
        (p.StartSwing(catch_lead_s=0.51), "catch_lead_s"),
        (p.StartSwing(catch_lead_s=float("inf")), "catch_lead_s"),
        (p.Stop(immediate=2), "immediate"),
        (p.Gripper(hand=3), "hand"),
    ],
)
def test_host_refuses_a_command_the_mcu_would_refuse(message, field):
    with pytest.raises(p.CommandError, match=rf"{field} = .* outside the allowed range \[") as e:
        p.check_command(message)
    assert isinstance(e.value, ValueError) and isinstance(e.value, p.ProtocolError)


@pytest.mark.parametrize(
    "message",
    [
        p.Config(0, p.CONFIG_LINK_TIMEOUT_MIN_MS),
        p.Config(p.CONFIG_TELEMETRY_PERIOD_MAX_MS, p.CONFIG_LINK_TIMEOUT_MAX_MS),
        p.MoveToInitial(p.HOMING_DURATION_MIN_S, 0),
        p.MoveToInitial(p.HOMING_DURATION_MAX_S, 1),
        p.StartSwing(p.ALPHA_MAX, p.CATCH_LEAD_MAX_S),
        p.StartSwing(0.0, 0.0),
    ],
)
def test_the_limits_themselves_are_allowed(message):
    assert p.check_command(message) is message


def test_event_codes_are_the_same_on_both_sides():
    text = (FW / "firmware.h").read_text()
    codes = {k: int(v) for k, v in re.findall(r"#define BD_EVT_(\w+) (\d+)", text)}
    assert codes == {e.name: int(e) for e in p.EventCode}
