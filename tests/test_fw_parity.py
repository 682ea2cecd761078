"""The firmware's named limits and codes (embedded/firmware/*.h) equal the Python codec's constants."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from brach_drake.hardware import protocol as p

FW = Path(__file__).resolve().parents[1] / "embedded" / "firmware"
NUMBER = r"\(?(-?[0-9][0-9.eE+-]*)f?\)?"


def _defines(header: str) -> dict[str, float]:
    text = (FW / header).read_text()
    return {k: float(v) for k, v in re.findall(rf"^#define BD_(\w+) {NUMBER}(?:\s|$)", text, re.M)}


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


def test_fault_bits_and_telemetry_flags_are_the_same_on_both_sides():
    text = (FW / "firmware.h").read_text()
    faults = {k: int(v) for k, v in re.findall(r"#define BD_FAULT_(\w+) \(1u << (\d+)\)", text)}
    assert faults == {f.name: int(f) for f in p.Fault}
    flags = dict(re.findall(r"#define BD_TFLAG_(\w+) (0x[0-9A-Fa-f]+)u", text))
    assert int(flags["IOL_FAILED"], 16) == p.TFLAG_IOL_FAILED
    assert int(flags["TVLQR"], 16) == p.TFLAG_TVLQR
    header = (FW / "protocol.h").read_text()
    found = re.findall(r"#define BD_TRAJ_FLAG_(\w+) (0x[0-9A-Fa-f]+)u", header)
    traj_flags = {k: int(v, 16) for k, v in found}
    assert traj_flags == {"UFF": p.TRAJ_FLAG_UFF, "TVLQR": p.TRAJ_FLAG_TVLQR}


def test_robot_model_order_is_the_firmware_struct_order():
    """HELLO's 7 values are bd_robot_t's fields, in order (firmware.c robot_from_wire)."""
    text = (FW / "firmware.c").read_text()
    body = re.search(r"static void robot_from_wire\(.*?\{(.*?)\}", text, re.S).group(1)
    order = [name for name, _ in sorted(re.findall(r"r->(\w+) = w\[(\d)\]", body), key=lambda x: int(x[1]))]
    assert order == ["L", "Lb", "ma", "mb", "Ia", "Ib", "g"]
    assert p.ROBOT_FIELD_NAMES == (
        "arm_length_m",
        "body_length_m",
        "arm_mass_kg",
        "body_mass_kg",
        "arm_inertia_kgm2",
        "body_inertia_kgm2",
        "gravity_mps2",
    )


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
