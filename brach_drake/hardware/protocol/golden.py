"""The golden test vectors of the protocol (``embedded/test_vectors/golden.json``): CRC and COBS cases, one
encoded frame per message type and malformed frames, all made by this codec.

The C tests (``embedded/tests/test_main.c``) and the Python tests (``tests/test_protocol.py``) both check
their codec against the one file; ``tests/test_protocol.py`` also checks that the file is what ``render()``
writes. Regenerate it (only when the protocol changes on purpose) with
``python embedded/test_vectors/make_golden.py``. All float values are exactly representable in binary32 so
both sides agree to the bit.
"""

from __future__ import annotations

import json

from . import (
    MAX_TRAJ_POINTS,
    PATCH_FLOATS,
    PROTOCOL_VERSION,
    TRAJ_FLAG_MPC,
    TRAJ_FLAG_TVLQR,
    Ack,
    Boot,
    ClearFault,
    Config,
    ErrorCode,
    Event,
    EventCode,
    Fault,
    Gripper,
    Heartbeat,
    Hello,
    HelloReply,
    Message,
    Mode,
    MoveToInitial,
    Nack,
    StartSwing,
    Stop,
    Telemetry,
    TelemetryFlag,
    TrajBegin,
    TrajChunk,
    TrajEnd,
    TrajKnots,
    TrajPatch,
    cobs_encode,
    crc16_ccitt_false,
    encode_frame,
)


def _point(k: int) -> list[float]:
    return [0.25 * k, -0.5, 0.125, -4.75, 1.5, -2.0, 0.75, 0.375, -0.25, 1.0, -1.0, 3.5, -6.25, 0.5, -0.5]


def _knot(k: int) -> list[float]:
    head = [0.125 * k, 0.5, -0.25, 1.75, -3.0, 2.5, -0.125, 0.625, -1.5]
    return head + [0.0625 * (j - 5) for j in range(12)]


def _patch_point(k: int) -> list[float]:
    return [0.5 - 0.25 * k, -0.25, 1.75 + 0.125 * k, -3.0, 2.5 * k, -0.125, 0.625, -1.5 + 0.5 * k]


# a robot model of binary32-exact values (L, L_b, m_a, m_b, I_a, I_b, g)
ROBOT = (0.3125, 0.078125, 0.375, 2.125, 0.001953125, 0.015625, 9.8125)


def messages() -> list[tuple[str, int, Message]]:
    return [
        ("hello", 0, Hello(version=PROTOCOL_VERSION, flags=0, robot=ROBOT)),
        ("hello_wrong_version", 1, Hello(version=7, flags=0, robot=ROBOT)),
        ("heartbeat", 2, Heartbeat(host_time_ms=123456)),
        ("config", 3, Config(telemetry_period_ms=10, link_timeout_ms=500)),
        ("traj_begin", 4, TrajBegin(n_points=301, flags=1, robot=ROBOT)),
        ("traj_chunk_1", 5, TrajChunk(0, (tuple(_point(0)),))),
        ("traj_chunk_4", 6, TrajChunk(4, tuple(tuple(_point(k)) for k in range(4, 8)))),
        ("traj_begin_tvlqr", 4, TrajBegin(n_points=301, flags=TRAJ_FLAG_TVLQR, robot=ROBOT)),
        ("traj_begin_mpc", 4, TrajBegin(n_points=301, flags=TRAJ_FLAG_TVLQR | TRAJ_FLAG_MPC, robot=ROBOT)),
        ("traj_knots_1", 5, TrajKnots(0, (tuple(_knot(0)),))),
        ("traj_knots_2", 6, TrajKnots(2, (tuple(_knot(2)), tuple(_knot(3))))),
        ("traj_patch_1", 7, TrajPatch(0, 1, (tuple(_patch_point(0)),))),
        ("traj_patch_7", 8, TrajPatch(290, 5, tuple(tuple(_patch_point(k)) for k in range(7)))),
        ("traj_end", 7, TrajEnd(n_points=301, crc=0xBEEF)),
        ("move_to_initial", 8, MoveToInitial(duration_s=1.5, swing_hand=1)),
        ("start_swing", 9, StartSwing(alpha=0.5, catch_lead_s=0.0625)),
        ("stop", 10, Stop(immediate=1)),
        ("gripper", 11, Gripper(hand=0, close=1)),
        ("clear_fault", 12, ClearFault()),
        (
            "hello_reply",
            0,
            HelloReply(
                version=PROTOCOL_VERSION,
                fw_major=0,
                fw_minor=3,
                reset_cause=3,
                max_points=MAX_TRAJ_POINTS,
                max_chunk_points=4,
                control_rate_hz=1000,
                uptime_ms=98765,
            ),
        ),
        ("ack", 1, Ack(acked_type=0x11, acked_seq=5)),
        ("nack", 2, Nack(acked_type=0x11, acked_seq=5, code=ErrorCode.CHUNK_ORDER, detail=8)),
        (
            "telemetry",
            255,
            Telemetry(
                time_ms=4242,
                q1=-0.5,
                q2=0.125,
                q3=-5.25,
                v1=1.5,
                v2=-0.75,
                v3=2.25,
                tau2=0.375,
                tau3=-1.125,
                mode=Mode.SWING,
                grippers=0b0100 | 1,
                holding_hand=0,
                flags=TelemetryFlag.SESSION | TelemetryFlag.TRAJ_VALID | TelemetryFlag.MOTORS
                | TelemetryFlag.IOL_FAILED,
                fault_flags=0x0001,
                traj_index=17,
                swing_time_s=0.25,
                tx_dropped=3,
                rx_errors=2,
                uart_dropped=5,
            ),
        ),
        (
            "event",
            3,
            Event(code=Fault.LINK_LOST, mode=Mode.SWING, fault_flags=1, time_ms=5000, value=512.0),
        ),
        ("event_mpc_late", 4, Event(code=EventCode.MPC_LATE, mode=Mode.SWING, fault_flags=0, time_ms=5100,
                                    value=0.25)),
        ("boot", 0, Boot(version=PROTOCOL_VERSION, reset_cause=4, boot_count=2)),
    ]


COBS_CASES = [
    b"",
    b"\x00",
    b"\x00\x00",
    b"\x11\x22\x00\x33",
    b"\x11\x22\x33\x44",
    b"\x11\x00\x00\x00",
    bytes(range(1, 255)),
    bytes(range(0, 255)),
    bytes(range(1, 256)),
    bytes(range(2, 256)) + b"\x00",
    bytes(range(3, 256)) + b"\x00\x01",
]


def golden() -> dict:
    return {
        "description": "Golden test vectors of the brach-drake serial protocol (embedded/PROTOCOL.md). "
        "Generated by make_golden.py; used by embedded/tests/test_main.c and tests/test_protocol.py.",
        "protocol_version": PROTOCOL_VERSION,
        "crc": {"name": "CRC-16/CCITT-FALSE", "input_hex": b"123456789".hex(), "value": 0x29B1},
        "cobs": [{"decoded": d.hex(), "encoded": cobs_encode(d).hex()} for d in COBS_CASES],
        "messages": [
            {
                "name": name,
                "type": int(m.TYPE),
                "type_name": m.TYPE.name,
                "seq": seq,
                "fields": {k: (int(v) if isinstance(v, int) else v) for k, v in m.fields_dict().items()},
                "frame": encode_frame(m, seq).hex(),
            }
            for name, seq, m in messages()
        ],
        "bad_frames": [
            {"name": "crc_flipped", "frame": _flip(encode_frame(Heartbeat(7), 1)), "error": "crc"},
            {
                "name": "truncated",
                "frame": encode_frame(Heartbeat(7), 1)[:-4].hex() + "00",
                "error": "crc",
            },
            {"name": "too_short", "frame": "02010200", "error": "framing"},
            {"name": "bad_cobs", "frame": "0511223300", "error": "framing"},
            {"name": "unknown_type", "frame": _raw(bytes([0x55, 1, 9])), "error": "unknown_type"},
            {"name": "bad_length", "frame": _raw(bytes([0x02, 1, 1, 2])), "error": "bad_length"},
            {
                "name": "patch_count_mismatch",
                "frame": _raw(bytes([0x14, 1, 0, 0, 1, 2]) + bytes(4 * PATCH_FLOATS)),
                "error": "bad_length",
            },
            {
                "name": "patch_no_points",
                "frame": _raw(bytes([0x14, 1, 0, 0, 1, 0])),
                "error": "bad_length",
            },
        ],
    }


def _flip(frame: bytes) -> str:
    b = bytearray(frame)
    b[3] ^= 0x01
    return bytes(b).hex()


def _raw(body: bytes) -> str:
    body += crc16_ccitt_false(body).to_bytes(2, "little")
    return (cobs_encode(body) + b"\x00").hex()


def render() -> str:
    return json.dumps(golden(), indent=1) + "\n"
