"""What a HELLO of another length gets from the firmware (embedded/PROTOCOL.md, "Session"): one of another
protocol version gets NACK BAD_VERSION whatever its length; one of this version but of another length gets
NACK BAD_LENGTH with the expected payload length; neither opens a session. Run on the host (SIL) build."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware

REST = np.array([np.pi, np.pi, 0.0, 0.0, 0.0, 0.0, 9.81, 35.0, 35.0])
"""sensor vector of the robot hanging still (as in test_pil.py)"""

HELLO = p.Hello(p.PROTOCOL_VERSION, 0, p.PAPER_MODEL).pack_payload()
"""a well-formed HELLO payload of this protocol version: version, flags, 7 binary32"""

NEXT_VERSION = bytes([p.PROTOCOL_VERSION + 1]) + HELLO[1:]


def _raw_frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    """A correctly framed message with any payload (the codec's encode_frame only writes well-formed ones)."""
    body = bytes([msg_type, seq]) + payload
    body += struct.pack("<H", p.crc16_ccitt_false(body))
    return p.cobs_encode(body) + b"\x00"


def _answers(fw, frame: bytes, ticks: int = 30) -> list:
    got = b""
    fw.link.write(frame)
    for _ in range(ticks):
        fw.step(REST)
        got += fw.link.read_available()
    frames = p.feed(p.DecoderState(), got)[1].frames
    return [f.message for f in frames if isinstance(f.message, p.Nack | p.Ack)]


@pytest.fixture(scope="module")
def fw():
    with SilFirmware() as sil:
        for _ in range(5):
            sil.step(REST)
        sil.link.read_available()  # BOOT
        yield sil


@pytest.mark.parametrize(
    "payload, code, detail",
    [
        (HELLO + b"\x00", p.ErrorCode.BAD_LENGTH, len(HELLO)),  # this version, one byte long
        (HELLO[:10], p.ErrorCode.BAD_LENGTH, len(HELLO)),  # this version, truncated
        (bytes([p.PROTOCOL_VERSION]), p.ErrorCode.BAD_LENGTH, len(HELLO)),  # the version byte alone
        (bytes([1, 0]), p.ErrorCode.BAD_VERSION, p.PROTOCOL_VERSION),  # protocol 1's 2-byte HELLO
        (NEXT_VERSION + b"\x00" * 8, p.ErrorCode.BAD_VERSION, p.PROTOCOL_VERSION),  # a longer, newer HELLO
        (NEXT_VERSION, p.ErrorCode.BAD_VERSION, p.PROTOCOL_VERSION),  # the right length, the next version
        (b"", p.ErrorCode.BAD_VERSION, p.PROTOCOL_VERSION),  # no version byte at all: not this version
    ],
)
def test_a_hello_of_another_length_or_version_is_refused(fw, payload, code, detail):
    answers = _answers(fw, _raw_frame(p.MsgType.HELLO, 7, payload))
    assert answers == [p.Nack(acked_type=p.MsgType.HELLO, acked_seq=7, code=code, detail=detail)], answers
    # and no session was opened: the next command is refused for that
    config = p.encode_frame(p.Config(telemetry_period_ms=0, link_timeout_ms=1000), 8)
    (nack,) = _answers(fw, config)
    assert nack.code == p.ErrorCode.NO_SESSION


def test_the_well_formed_hello_opens_the_session(fw):
    # the guard: the same path with a HELLO of the right length and version is answered, not refused
    fw.link.write(_raw_frame(p.MsgType.HELLO, 9, HELLO))
    got = b""
    for _ in range(30):
        fw.step(REST)
        got += fw.link.read_available()
    msgs = [f.message for f in p.feed(p.DecoderState(), got)[1].frames]
    assert any(isinstance(m, p.HelloReply) for m in msgs) and not any(isinstance(m, p.Nack) for m in msgs)
