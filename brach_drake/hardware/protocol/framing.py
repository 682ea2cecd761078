"""Bytes <-> frames: CRC-16/CCITT-FALSE, COBS, one frame's encoding and decoding, and the streaming decoder.

On the wire every frame is ``COBS(type | seq | payload | crc16_le) 0x00`` (``embedded/PROTOCOL.md``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from .errors import CrcError, FramingError, MessageError
from .limits import MAX_FRAME_DECODED, MAX_FRAME_ENCODED
from .messages import MESSAGE_CLASSES, Message


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE; ``crc16_ccitt_false(b"123456789") == 0x29B1``. Pass ``crc`` to continue."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no trailing delimiter)."""
    out = bytearray([0])
    code_pos, code = 0, 1
    last = len(data) - 1
    for i, b in enumerate(data):
        if b == 0:
            out[code_pos] = code
            code_pos, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF and i != last:
                out[code_pos] = code
                code_pos, code = len(out), 1
                out.append(0)
    out[code_pos] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`~.errors.FramingError` for invalid input."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError(f"COBS: zero byte at offset {i} inside a frame (0x00 only delimits frames)")
        i += 1
        end = i + code - 1
        if end > n:
            raise FramingError(f"COBS: block at offset {i - 1} claims {code - 1} bytes, only {n - i} remain")
        block = data[i:end]
        if 0 in block:
            raise FramingError("COBS: zero byte inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)



@dataclass(frozen=True)
class Frame:
    seq: int
    message: Message


def encode_frame(message: Message, seq: int) -> bytes:
    """Bytes on the wire for ``message`` with sequence number ``seq``, 0x00 delimiter included."""
    if not 0 <= seq <= 255:
        raise ValueError(f"sequence number {seq} out of range 0..255")
    body = bytes([int(message.TYPE), seq]) + message.pack_payload()
    body += struct.pack("<H", crc16_ccitt_false(body))
    if len(body) > MAX_FRAME_DECODED:
        raise MessageError(f"frame of {len(body)} bytes exceeds the protocol maximum {MAX_FRAME_DECODED}")
    return cobs_encode(body) + b"\x00"


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame (with or without its trailing 0x00).

    Raises a :class:`~.errors.ProtocolError` subclass."""
    if encoded.endswith(b"\x00"):
        encoded = encoded[:-1]
    if not encoded:
        raise FramingError("empty frame")
    if len(encoded) > MAX_FRAME_ENCODED:
        raise FramingError(f"frame of {len(encoded)} encoded bytes exceeds the maximum {MAX_FRAME_ENCODED}")
    body = cobs_decode(encoded)
    if len(body) < 4:
        raise FramingError(
            f"frame of {len(body)} bytes is shorter than type + seq + CRC (4 bytes): truncated"
        )
    if len(body) > MAX_FRAME_DECODED:
        raise FramingError(f"frame of {len(body)} bytes exceeds the protocol maximum {MAX_FRAME_DECODED}")
    (crc,) = struct.unpack("<H", body[-2:])
    calc = crc16_ccitt_false(body[:-2])
    if crc != calc:
        raise CrcError(
            f"CRC mismatch: frame says 0x{crc:04x}, contents give 0x{calc:04x} (corrupted or truncated)"
        )
    cls = MESSAGE_CLASSES.get(body[0])
    if cls is None:
        raise MessageError(f"unknown message type 0x{body[0]:02x}")
    return Frame(body[1], cls.unpack_payload(body[2:-2]))


@dataclass(frozen=True)
class DecoderState:
    """Immutable state of a streaming decoder (so it can live in a Drake context)."""

    buffer: bytes = b""
    overflow: bool = False
    frames: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    message_errors: int = 0


@dataclass
class StreamResult:
    frames: list = field(default_factory=list)
    errors: list = field(default_factory=list)


def feed(state: DecoderState, data: bytes) -> tuple[DecoderState, StreamResult]:
    """Split ``data`` into frames; returns the new state and the decoded frames and errors (never raises).

    Oversized frames are discarded up to the next delimiter; bad frames are counted by kind.
    """
    res = StreamResult()
    buf = bytearray(state.buffer)
    overflow = state.overflow
    counts = {
        "frames": state.frames,
        "crc": state.crc_errors,
        "framing": state.framing_errors,
        "message": state.message_errors,
    }
    start = 0
    while True:
        idx = data.find(b"\x00", start)
        if idx < 0:
            chunk = data[start:]
            if not overflow:
                buf += chunk
                if len(buf) > MAX_FRAME_ENCODED:
                    overflow, buf = True, bytearray()
            break
        chunk = data[start:idx]
        start = idx + 1
        if overflow or len(buf) + len(chunk) > MAX_FRAME_ENCODED:
            counts["framing"] += 1
            res.errors.append(FramingError(f"frame longer than {MAX_FRAME_ENCODED} encoded bytes, discarded"))
        else:
            buf += chunk
            if buf:
                try:
                    res.frames.append(decode_frame(bytes(buf)))
                    counts["frames"] += 1
                except CrcError as e:
                    counts["crc"] += 1
                    res.errors.append(e)
                except FramingError as e:
                    counts["framing"] += 1
                    res.errors.append(e)
                except MessageError as e:
                    counts["message"] += 1
                    res.errors.append(e)
        buf, overflow = bytearray(), False
    new = DecoderState(
        bytes(buf), overflow, counts["frames"], counts["crc"], counts["framing"], counts["message"]
    )
    return new, res
