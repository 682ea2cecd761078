"""The Python codec of the host <-> MCU protocol: golden vectors, framing, errors, fuzzing."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from brach_drake.gripper_mode import GripperMode
from brach_drake.hardware import protocol as p
from brach_drake.hardware.protocol import golden as golden_vectors

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "embedded" / "test_vectors" / "golden.json"


@pytest.fixture(scope="module")
def golden():
    return json.loads(GOLDEN.read_text())


def test_golden_file_is_what_the_generator_writes():
    stale = "golden.json is stale: run embedded/test_vectors/make_golden.py on purpose"
    assert golden_vectors.render() == GOLDEN.read_text(), stale


def test_crc_check_value(golden):
    assert p.crc16_ccitt_false(bytes.fromhex(golden["crc"]["input_hex"])) == golden["crc"]["value"] == 0x29B1


def test_cobs_vectors(golden):
    for case in golden["cobs"]:
        dec, enc = bytes.fromhex(case["decoded"]), bytes.fromhex(case["encoded"])
        assert p.cobs_encode(dec) == enc
        assert p.cobs_decode(enc) == dec
        assert 0 not in enc


def test_every_message_type_has_a_golden_vector(golden):
    types = {m["type"] for m in golden["messages"]}
    assert types == {int(t) for t in p.MsgType}


def test_golden_messages_encode_and_decode(golden):
    for entry in golden["messages"]:
        cls = p.MESSAGE_CLASSES[entry["type"]]
        fields = dict(entry["fields"])
        if cls is p.TrajChunk:
            msg = p.TrajChunk(fields["first_index"], tuple(tuple(pt) for pt in fields["points"]))
        elif cls is p.TrajKnots:
            msg = p.TrajKnots(fields["first_index"], tuple(tuple(k) for k in fields["knots"]))
        elif cls is p.TrajPatch:
            pts = tuple(tuple(q) for q in fields["points"])
            msg = p.TrajPatch(fields["first_knot"], fields["stride"], pts)
        else:
            msg = cls(**fields)
        frame = bytes.fromhex(entry["frame"])
        assert p.encode_frame(msg, entry["seq"]) == frame, entry["name"]
        decoded = p.decode_frame(frame)
        assert decoded.seq == entry["seq"] and decoded.message == msg, entry["name"]


def test_golden_bad_frames(golden):
    kinds = {
        "crc": p.CrcError,
        "framing": p.FramingError,
        "unknown_type": p.MessageError,
        "bad_length": p.MessageError,
    }
    for entry in golden["bad_frames"]:
        with pytest.raises(kinds[entry["error"]]):
            p.decode_frame(bytes.fromhex(entry["frame"]))


def test_error_messages_say_what_is_wrong_and_what_is_allowed():
    with pytest.raises(p.MessageError, match="exactly 4"):
        p.Heartbeat.unpack_payload(b"\x01\x02")
    with pytest.raises(p.FramingError, match="exceeds the maximum"):
        p.decode_frame(b"\x01" * 300)
    with pytest.raises(p.MessageError, match="allowed 1..4"):
        p.encode_frame(p.TrajChunk(0, ()), 0)
    err = p.Nack(p.MsgType.TRAJ_CHUNK, 3, p.ErrorCode.CHUNK_ORDER, 8).error()
    assert "TRAJ_CHUNK" in str(err) and "CHUNK_ORDER" in str(err) and "8" in str(err)
    with pytest.raises(ValueError, match="0..255"):
        p.encode_frame(p.Heartbeat(), 256)


def test_stream_decoder_resynchronises_after_garbage():
    frames = [p.encode_frame(p.Heartbeat(i), i) for i in range(5)]
    corrupted = bytearray(frames[2])
    corrupted[4] ^= 0xFF
    stream = (
        b"\x13\x37"
        + frames[0]
        + frames[1]
        + bytes(corrupted)
        + b"\x01" * 400
        + b"\x00"
        + frames[3]
        + frames[4]
    )
    state, out = p.DecoderState(), []
    for i in range(0, len(stream), 7):  # arbitrary split points
        state, res = p.feed(state, stream[i : i + 7])
        out += res.frames
    assert [f.seq for f in out] == [1, 3, 4]  # frame 0 is glued to the leading garbage
    assert state.crc_errors + state.framing_errors == 3
    assert state.framing_errors >= 1  # the 400-byte run is oversized


def _points(n=5):
    t = np.linspace(0.0, 0.5, n)
    pts = np.zeros((n, p.POINT_FLOATS))
    pts[:, 0] = t
    pts[:, 1:4] = [-0.7, 0.0, -4.9]
    return pts


def test_trajectory_validation_messages():
    ok = p.validate_points(_points())
    assert ok.dtype == np.float32
    bad = _points()
    bad[2, 5] = math.nan
    with pytest.raises(p.TrajectoryError, match="point 2: v2_d is nan"):
        p.validate_points(bad)
    with pytest.raises(p.TrajectoryError, match="2..1500"):  # protocol 5: room for the onboard MPC
        p.validate_points(_points(1501))
    bad = _points()
    bad[3, 3] = 9.0
    with pytest.raises(p.TrajectoryError, match=r"point 3: q3_d = 9 outside the allowed \|q_d\| <= 7"):
        p.validate_points(bad)
    bad = _points()
    bad[2, 0] = bad[1, 0]
    with pytest.raises(p.TrajectoryError, match="strictly increase"):
        p.validate_points(bad)
    bad = _points()
    bad[:, 0] += 0.1
    with pytest.raises(p.TrajectoryError, match="start at t = 0"):
        p.validate_points(bad)


def test_chunks_cover_the_trajectory_and_crc_matches_chunk_bytes():
    pts = p.validate_points(_points(10))
    chunks = p.chunk_messages(pts)
    assert [c.first_index for c in chunks] == [0, 4, 8] and len(chunks[-1].points) == 2
    body = b"".join(c.pack_payload()[3:] for c in chunks)
    assert p.crc16_ccitt_false(body) == p.trajectory_crc(pts)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=600))
def test_fuzz_decoder_never_raises_unexpectedly(data):
    try:
        p.decode_frame(data)
    except p.ProtocolError:
        pass
    state, res = p.feed(p.DecoderState(), data)
    assert len(state.buffer) <= p.MAX_FRAME_ENCODED
    for f in res.frames:
        assert isinstance(f.message, p.Message)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 255), st.integers(0, 2**32 - 1), st.binary(max_size=300), st.integers(0, 40))
def test_fuzz_roundtrip_and_mutations(seq, value, junk, flip):
    frame = p.encode_frame(p.Heartbeat(value), seq)
    assert p.decode_frame(frame) == p.Frame(seq, p.Heartbeat(value))
    mutated = bytearray(frame)
    mutated[flip % (len(frame) - 1)] ^= 1 << (flip % 8)
    state, res = p.feed(p.DecoderState(), junk + b"\x00" + bytes(mutated) + frame)
    assert res.frames[-1] == p.Frame(seq, p.Heartbeat(value))  # the good frame always survives
    for f in res.frames[:-1]:
        assert isinstance(f.message, p.Message)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_cobs_roundtrip(data):
    enc = p.cobs_encode(data)
    assert 0 not in enc and p.cobs_decode(enc) == data


def test_traj_patch_frame_fits_seven_points_and_not_eight():
    pt = (0.5,) * p.PATCH_FLOATS
    frame = p.encode_frame(p.TrajPatch(3, 5, (pt,) * p.MAX_PATCH_POINTS), 1)
    assert len(p.cobs_decode(frame[:-1])) == 2 + 4 + 7 * p.PATCH_POINT_SIZE + 2 <= p.MAX_FRAME_DECODED
    assert 2 + 4 + 8 * p.PATCH_POINT_SIZE + 2 > p.MAX_FRAME_DECODED
    with pytest.raises(p.MessageError, match="allowed 1..7"):
        p.encode_frame(p.TrajPatch(3, 5, (pt,) * 8), 1)


@pytest.mark.parametrize(
    "first, stride, count, value, match",
    [
        (10, 1, 1, 0.0, r"first_knot 10 outside the knots 0..9"),
        (0, 0, 2, 0.0, r"stride 0 outside 1..255"),
        (2, 3, 3, 0.0, r"reach knot 8"),  # fits: 2, 5, 8
        (2, 4, 3, 0.0, r"reach knot 10, beyond the last knot 9"),
        (0, 1, 2, float("nan"), r"point 1: q2 is nan \(must be finite\)"),
        (0, 1, 2, 7.5, r"point 1: q2 = 7.5 outside the allowed \|q\*\| <= 7"),
    ],
)
def test_check_patch_names_what_the_mcu_would_refuse(first, stride, count, value, match):
    pts = [[0.0] * p.PATCH_FLOATS for _ in range(count)]
    pts[-1][1] = value
    msg = p.TrajPatch(first, stride, tuple(tuple(q) for q in pts))
    if match == r"reach knot 8":
        assert p.check_patch(msg, 10) is msg
        return
    with pytest.raises(p.TrajectoryError, match=match):
        p.check_patch(msg, 10)
    u = [[0.0] * p.PATCH_FLOATS]
    u[0][7] = -10.5
    with pytest.raises(p.TrajectoryError, match=r"u3 = -10.5 outside the allowed \|u\*\| <= 10"):
        p.check_patch(p.TrajPatch(0, 1, (tuple(u[0]),)), 10)


def test_knot_layout_reads_back_a_schedules_knots():
    """knots_of_schedule writes the wire order (PROTOCOL.md: t, x*[6], u*[2], K[2][6] row-major); the named
    layout reads each part back, and a TRAJ_PATCH point is exactly a knot's reference (x*, u*)."""
    rng = np.random.default_rng(3)
    M = 4
    t = np.linspace(0.5, 0.9, M + 1)
    x, u, K = rng.normal(size=(M + 1, 6)), rng.normal(size=(M, 2)), rng.normal(size=(M, 2, 6))
    knots = p.knots_of_schedule(t, x, u, K)
    L = p.KNOT_LAYOUT
    assert L.size == p.KNOT_FLOATS == knots.shape[1]
    np.testing.assert_array_equal(L.read(knots, "t"), t - t[0])
    np.testing.assert_array_equal(L.read(knots, "x"), x)
    np.testing.assert_array_equal(L.read(knots, "u")[:M], u)
    np.testing.assert_array_equal(L.read(knots, "K")[:M].reshape(M, 2, 6), K)
    np.testing.assert_array_equal(L.read(knots, "u")[M], u[-1])
    ref = L.slice("reference")
    assert ref.stop - ref.start == p.PATCH_FLOATS
    assert p.PATCH_FIELD_NAMES == p.KNOT_FIELD_NAMES[ref]


def test_telemetry_flags_by_name(golden):
    """The golden telemetry's flags 0x4B (PROTOCOL.md: bits 0, 1, 3, 6) read as named bits."""
    entry = next(m for m in golden["messages"] if m["name"] == "telemetry")
    tel = p.decode_frame(bytes.fromhex(entry["frame"])).message
    F = p.TelemetryFlag
    assert tel.flags == 0x4B and tel.flag_set == F.SESSION | F.TRAJ_VALID | F.MOTORS | F.IOL_FAILED
    assert tel.iol_failed and not tel.flags & F.TVLQR and not tel.flags & F.RAMP
    assert [int(f) for f in F] == [1 << b for b in range(8)]


def test_gripper_states_map_both_ways():
    """The wire's servo states (PROTOCOL.md: 0 open, 1 closed, 2 opening, 3 closing) and the simulator's
    GripperMode: every value maps; the round trips keep each state both sides share, and lose only what one
    side cannot tell (the MCU: a bar in the jaws or none, seating; the simulator: opening)."""
    W, M = p.GripperState, GripperMode
    assert [(s.name, int(s)) for s in W] == [("OPEN", 0), ("CLOSED", 1), ("OPENING", 2), ("CLOSING", 3)]
    for s in W:  # wire -> simulator -> wire
        assert p.wire_gripper_state(p.gripper_mode_of_wire(s)) == (W.OPEN if s == W.OPENING else s)
    for m in M:  # simulator -> wire -> simulator
        expect = M.CLOSED if m in (M.SEATING, M.MISSED) else m
        assert p.gripper_mode_of_wire(p.wire_gripper_state(m)) == expect
    assert {p.wire_gripper_state(m) for m in M} == {W.OPEN, W.CLOSING, W.CLOSED}
    assert p.gripper_mode_of_wire(int(W.CLOSING)) == M.CLOSING and p.wire_gripper_state(3) == W.CLOSED
    with pytest.raises(ValueError):
        p.gripper_mode_of_wire(4)


def test_the_catch_and_the_traverse_share_one_gripper_mode():
    from brach_drake.control import catch
    from brach_drake.traverse import gripper

    assert catch.GripperMode is gripper.GripperMode is GripperMode
    assert not hasattr(catch, "GripperState")
