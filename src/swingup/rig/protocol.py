"""The rig protocol: small, versioned, checksummed binary datagrams over UDP.

Every datagram is one message: a fixed 28-byte header, a payload of ``payload_len`` bytes and a
CRC-32 trailer. All integers and floats are little-endian; floats are IEEE-754 ``float64``.

======  ====  ========  ==================================================================
offset  size  type      field
======  ====  ========  ==================================================================
0       4     bytes     magic ``b"SWRG"``
4       1     uint8     protocol version (:data:`VERSION`)
5       1     uint8     message type (:class:`MsgType`)
6       2     uint16    flags (reserved, 0)
8       4     uint32    ``seq``: sender's sequence number, +1 per message sent (wraps)
12      4     uint32    ``ack``: ``seq`` of the message this one answers (0 if none)
16      8     uint64    ``time_us``: sender's monotonic clock in microseconds
24      2     uint16    ``payload_len``
26      2     uint16    reserved, 0
28      n     bytes     payload (layout by type, below)
28+n    4     uint32    CRC-32 (zlib/IEEE 802.3) of bytes ``0 .. 28+n-1``
======  ====  ========  ==================================================================

Payloads (``f8`` = float64, ``u2`` = uint16, ``u4`` = uint32):

* ``HELLO`` (controller -> rig): ``u2 n_states, u2 n_inputs, u4 period_us``.
* ``WELCOME`` (rig -> controller, answers HELLO): ``u2 n_states, u2 n_inputs, u4 watchdog_us``.
* ``RESET`` (controller -> rig): ``f8[n_states]`` initial state; the rig answers with a STATE.
* ``SAMPLE`` (controller -> rig): empty; the rig answers with a STATE sampled on receipt.
* ``STATE`` (rig -> controller): ``u2 status, u2 n, u2 m, u2 0, f8[n] x, f8[m] u_applied``.
* ``COMMAND`` (controller -> rig): ``u2 m, u2 0, f8[m] u``; no answer.
* ``STOP`` (controller -> rig): ``u2 reason, u2 0``; the rig stops the drive and answers with a STATE.
* ``ERROR`` (rig -> controller): ``u2 code, u2 0``.

A receiver checks, in order: length >= 32 (and at most the largest datagram), magic, version,
``payload_len`` matching the datagram length, CRC, type, then the payload size of the type; any failure raises :class:`ProtocolError`
and the datagram is dropped (counted by the loops, never fatal). The full specification, with the
timing rules a driver must follow, is ``docs/protocol.md``.
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SwingupError

__all__ = [
    "MAGIC",
    "VERSION",
    "HEADER",
    "MAX_DATAGRAM",
    "MsgType",
    "Status",
    "StopReason",
    "ErrorCode",
    "ProtocolError",
    "Message",
    "Hello",
    "StateMsg",
    "encode",
    "decode",
    "decode_message",
    "hello",
    "welcome",
    "reset",
    "sample",
    "state",
    "command",
    "stop",
    "error",
]

MAGIC = b"SWRG"
"""First four bytes of every datagram."""

VERSION = 1
"""Protocol version carried in byte 4; a receiver rejects any other."""

HEADER = struct.Struct("<4sBBHIIQHH")
"""The 28-byte header: magic, version, type, flags, seq, ack, time_us, payload_len, reserved."""

_CRC = struct.Struct("<I")
MAX_DATAGRAM = 1400
"""Largest datagram either side sends (fits an Ethernet MTU); larger ones are rejected."""

_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF


class ProtocolError(SwingupError, ValueError):
    """A datagram is malformed: truncated, wrong magic or version, bad checksum or payload."""


class MsgType(enum.IntEnum):
    """Message types (byte 5 of the header)."""

    HELLO = 1
    WELCOME = 2
    RESET = 3
    SAMPLE = 4
    STATE = 5
    COMMAND = 6
    STOP = 7
    ERROR = 8


class Status(enum.IntFlag):
    """Bits of the ``status`` field of a STATE message."""

    RUNNING = 1
    """The drive follows COMMAND messages."""
    STOPPED = 2
    """The drive is stopping or stopped (after STOP or the watchdog); COMMANDs are ignored until RESET."""
    WATCHDOG = 4
    """The rig stopped itself: no COMMAND within its watchdog time."""
    TRACK_LIMIT = 8
    """The cart reached an end stop of the track."""


class StopReason(enum.IntEnum):
    """Why the controller sent STOP."""

    FINISHED = 0
    LINK_LOST = 1
    USER = 2
    FAULT = 3


class ErrorCode(enum.IntEnum):
    """Codes of ERROR messages."""

    VERSION = 1
    DIMENSION = 2
    NOT_READY = 3


@dataclass(frozen=True)
class Message:
    """A decoded datagram.

    Attributes
    ----------
    type : MsgType
    seq, ack : int
    time_us : int
        Sender's monotonic clock (microseconds).
    payload : bytes
    """

    type: MsgType
    seq: int
    ack: int
    time_us: int
    payload: bytes = b""


@dataclass(frozen=True)
class Hello:
    """Payload of HELLO and WELCOME: dimensions and the period (HELLO) or watchdog (WELCOME) in us."""

    n_states: int
    n_inputs: int
    time_us: int


@dataclass(frozen=True, eq=False)
class StateMsg:
    """Payload of STATE: status bits, measured state and the command the drive applies."""

    status: Status
    x: np.ndarray
    u_applied: np.ndarray = field(default_factory=lambda: np.zeros(0))


# ---------------------------------------------------------------------------------------- framing
def encode(mtype: MsgType | int, seq: int, payload: bytes = b"", *, ack: int = 0, time_us: int = 0) -> bytes:
    """Frame a payload: header, payload, CRC-32.

    Parameters
    ----------
    mtype : MsgType
    seq : int
        Sequence number (taken modulo 2**32).
    payload : bytes
    ack : int
        Sequence number of the message answered.
    time_us : int
        Sender's clock in microseconds (taken modulo 2**64).

    Returns
    -------
    bytes
    """
    if len(payload) > MAX_DATAGRAM - HEADER.size - _CRC.size:
        raise ProtocolError(f"payload of {len(payload)} bytes does not fit a datagram of {MAX_DATAGRAM} bytes")
    head = HEADER.pack(MAGIC, VERSION, int(mtype), 0, seq & _U32, ack & _U32, time_us & _U64, len(payload), 0)
    body = head + payload
    return body + _CRC.pack(zlib.crc32(body) & _U32)


def decode(data: bytes) -> Message:
    """Check and unframe a datagram.

    Raises
    ------
    ProtocolError
        On any defect (see the module description); the message says which.
    """
    n = len(data)
    if n < HEADER.size + _CRC.size:
        raise ProtocolError(f"truncated datagram: {n} bytes, at least {HEADER.size + _CRC.size} needed")
    if n > MAX_DATAGRAM:
        raise ProtocolError(f"datagram of {n} bytes exceeds {MAX_DATAGRAM}")
    magic, version, mtype, _flags, seq, ack, time_us, plen, _res = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"bad magic {magic!r}")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, this side speaks {VERSION}")
    if n != HEADER.size + plen + _CRC.size:
        raise ProtocolError(f"payload_len {plen} does not match a datagram of {n} bytes")
    (crc,) = _CRC.unpack_from(data, n - _CRC.size)
    if zlib.crc32(memoryview(data)[: n - _CRC.size]) & _U32 != crc:
        raise ProtocolError("checksum mismatch")
    try:
        t = MsgType(mtype)
    except ValueError:
        raise ProtocolError(f"unknown message type {mtype}") from None
    return Message(t, seq, ack, time_us, bytes(data[HEADER.size : n - _CRC.size]))


# ---------------------------------------------------------------------------------------- payloads
_HELLO = struct.Struct("<HHI")
_STATE_HEAD = struct.Struct("<HHHH")
_VEC_HEAD = struct.Struct("<HH")


def _f8(values: object) -> bytes:
    a = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    return a.tobytes()


def _vector(buf: bytes, count: int, what: str) -> np.ndarray:
    if len(buf) != 8 * count:
        raise ProtocolError(f"{what}: {len(buf)} bytes for {count} float64 values")
    v = np.frombuffer(buf, dtype="<f8").astype(float)
    if not np.all(np.isfinite(v)):
        raise ProtocolError(f"{what}: NaN or Inf")
    return v


def hello(seq: int, n_states: int, n_inputs: int, period_us: int, *, time_us: int = 0) -> bytes:
    """A HELLO datagram."""
    return encode(MsgType.HELLO, seq, _HELLO.pack(n_states, n_inputs, period_us), time_us=time_us)


def welcome(seq: int, ack: int, n_states: int, n_inputs: int, watchdog_us: int, *, time_us: int = 0) -> bytes:
    """A WELCOME datagram answering the HELLO ``ack``."""
    return encode(MsgType.WELCOME, seq, _HELLO.pack(n_states, n_inputs, watchdog_us), ack=ack, time_us=time_us)


def reset(seq: int, x0: object, *, time_us: int = 0) -> bytes:
    """A RESET datagram carrying the initial state."""
    return encode(MsgType.RESET, seq, _f8(x0), time_us=time_us)


def sample(seq: int, *, time_us: int = 0) -> bytes:
    """A SAMPLE datagram (request for a STATE)."""
    return encode(MsgType.SAMPLE, seq, b"", time_us=time_us)


def state(seq: int, ack: int, status: int, x: object, u_applied: object = (), *, time_us: int = 0) -> bytes:
    """A STATE datagram answering the request ``ack``."""
    xb, ub = _f8(x), _f8(u_applied)
    head = _STATE_HEAD.pack(int(status), len(xb) // 8, len(ub) // 8, 0)
    return encode(MsgType.STATE, seq, head + xb + ub, ack=ack, time_us=time_us)


def command(seq: int, u: object, *, time_us: int = 0) -> bytes:
    """A COMMAND datagram with the command vector ``u``."""
    ub = _f8(u)
    return encode(MsgType.COMMAND, seq, _VEC_HEAD.pack(len(ub) // 8, 0) + ub, time_us=time_us)


def stop(seq: int, reason: int = StopReason.FINISHED, *, time_us: int = 0) -> bytes:
    """A STOP datagram."""
    return encode(MsgType.STOP, seq, _VEC_HEAD.pack(int(reason), 0), time_us=time_us)


def error(seq: int, ack: int, code: int, *, time_us: int = 0) -> bytes:
    """An ERROR datagram answering ``ack``."""
    return encode(MsgType.ERROR, seq, _VEC_HEAD.pack(int(code), 0), ack=ack, time_us=time_us)


def expect(body: object, kind: type) -> Any:
    """``body`` if it is a ``kind``, else :class:`ProtocolError` (a datagram of the right type whose
    payload decodes to something else)."""
    if not isinstance(body, kind):
        raise ProtocolError(f"expected a {kind.__name__} payload, got {type(body).__name__}")
    return body


def decode_message(msg: Message) -> Hello | StateMsg | np.ndarray | int | None:
    """The payload of a decoded message as Python values.

    Returns
    -------
    Hello
        For HELLO and WELCOME.
    StateMsg
        For STATE.
    ndarray
        For RESET (the initial state) and COMMAND (the command).
    int
        For STOP (the reason) and ERROR (the code).
    None
        For SAMPLE.

    Raises
    ------
    ProtocolError
        If the payload does not have the layout of its type.
    """
    p = msg.payload
    t = msg.type
    if t in (MsgType.HELLO, MsgType.WELCOME):
        if len(p) != _HELLO.size:
            raise ProtocolError(f"{t.name}: payload of {len(p)} bytes, {_HELLO.size} expected")
        return Hello(*_HELLO.unpack(p))
    if t == MsgType.SAMPLE:
        if p:
            raise ProtocolError(f"SAMPLE: payload of {len(p)} bytes, 0 expected")
        return None
    if t == MsgType.RESET:
        if len(p) % 8 or not p:
            raise ProtocolError(f"RESET: payload of {len(p)} bytes is not a float64 vector")
        return _vector(p, len(p) // 8, "RESET")
    if t == MsgType.STATE:
        if len(p) < _STATE_HEAD.size:
            raise ProtocolError(f"STATE: payload of {len(p)} bytes, at least {_STATE_HEAD.size} expected")
        status, n, m, _ = _STATE_HEAD.unpack_from(p)
        body = p[_STATE_HEAD.size :]
        if len(body) != 8 * (n + m):
            raise ProtocolError(f"STATE: {len(body)} bytes for n = {n}, m = {m}")
        v = _vector(body, n + m, "STATE")
        return StateMsg(Status(status & 0xF), v[:n], v[n:])
    if t == MsgType.COMMAND:
        if len(p) < _VEC_HEAD.size:
            raise ProtocolError(f"COMMAND: payload of {len(p)} bytes, at least {_VEC_HEAD.size} expected")
        m, _ = _VEC_HEAD.unpack_from(p)
        return _vector(p[_VEC_HEAD.size :], m, "COMMAND")
    # STOP, ERROR
    if len(p) != _VEC_HEAD.size:
        raise ProtocolError(f"{t.name}: payload of {len(p)} bytes, {_VEC_HEAD.size} expected")
    return int(_VEC_HEAD.unpack(p)[0])
