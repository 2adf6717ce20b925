"""The rig protocol, version 2: small, versioned, checksummed, optionally authenticated UDP datagrams.

Every datagram is one message: a fixed 36-byte header, a payload of ``payload_len`` bytes, a CRC-32
and, on a keyed link, an HMAC-SHA256 trailer. All integers and floats are little-endian; floats are
IEEE-754 ``float64``.

======  ====  ========  ==================================================================
offset  size  type      field
======  ====  ========  ==================================================================
0       4     bytes     magic ``b"SWRG"``
4       1     uint8     protocol version (:data:`VERSION` = 2)
5       1     uint8     message type (:class:`MsgType`)
6       2     uint16    flags: bit 0 (:data:`FLAG_MAC`) = an HMAC trailer follows the CRC
8       8     uint64    ``nonce``: the session's nonce (0 before the session exists)
16      4     uint32    ``seq``: sender's sequence number, strictly increasing within a session
20      4     uint32    ``ack``: ``seq`` of the message this one answers (0 if none)
24      8     uint64    ``time_us``: sender's monotonic clock in microseconds
32      2     uint16    ``payload_len``
34      2     uint16    reserved, 0
36      n     bytes     payload (layout by type, below)
36+n    4     uint32    CRC-32 (zlib/IEEE 802.3) of bytes ``0 .. 36+n-1``
40+n    32    bytes     with ``FLAG_MAC``: HMAC-SHA256 (shared key) of bytes ``0 .. 40+n-1``
======  ====  ========  ==================================================================

Payloads (``f8`` = float64, ``u2`` = uint16, ``u4`` = uint32):

* ``HELLO`` (controller -> rig): ``u2 n_states, u2 n_inputs, u4 period_us``; on a keyed link
  followed by ``u8 client_nonce, u8 wall_us`` (a fresh random number and the sender's wall clock,
  microseconds since 1970, both covered by the MAC: the rig drops a HELLO it has seen before).
* ``WELCOME`` (rig -> controller, answers HELLO): ``u2 n_states, u2 n_inputs, u4 watchdog_us``; its
  header carries the new session's nonce; on a keyed link followed by ``u8 client_nonce`` (the
  HELLO's, echoed) and ``u8 wall_us`` (the rig's wall clock).
* ``RESET`` (controller -> rig): ``f8[n_states]`` initial state; the rig answers with a STATE.
* ``SAMPLE`` (controller -> rig): empty; the rig answers with a STATE sampled on receipt.
* ``STATE`` (rig -> controller): ``u2 status, u2 n, u2 m, u2 0, f8[n] x, f8[m] u_applied``.
* ``COMMAND`` (controller -> rig): ``u2 m, u2 0, f8[m] u``; no answer.
* ``STOP`` (controller -> rig): ``u2 reason, u2 0``; the rig stops the drive and answers with a STATE.
* ``ERROR`` (rig -> controller): ``u2 code, u2 0``.

A receiver checks, in order: length >= 40 (and at most the largest datagram), magic, version
(:class:`VersionError`), flags, ``payload_len`` matching the datagram length, CRC, the MAC
(:class:`AuthError`: missing, unexpected or wrong), type, then the payload of the type; any failure
raises a :class:`ProtocolError` and the datagram is dropped (counted by the loops, never fatal). The
session rules (nonce, sequence numbers, who may send what) are the server's and the client's; the
full specification is ``docs/protocol.md``.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import ipaddress
import os
import secrets
import socket
import stat
import struct
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AuthError, ConfigError, ProtocolError, VersionError

MAGIC = b"SWRG"
"""First four bytes of every datagram."""

VERSION = 2
"""Protocol version carried in byte 4; a receiver rejects any other."""

HEADER = struct.Struct("<4sBBHQIIQHH")
"""The 36-byte header: magic, version, type, flags, nonce, seq, ack, time_us, payload_len, reserved."""

FLAG_MAC = 1
"""Flag bit: an HMAC-SHA256 trailer of :data:`MAC_SIZE` bytes follows the CRC."""

MAC_SIZE = 32
"""Bytes of the HMAC-SHA256 trailer."""

MIN_KEY_BYTES = 16
"""Shortest shared key accepted (bytes)."""

HELLO_WINDOW = 30.0
"""Seconds a keyed HELLO's wall-clock time may differ from the rig's (the two clocks, e.g. NTP);
the rig remembers the HELLOs it saw for twice as long, so a replayed one is always dropped."""

_MAX_KEY_BYTES = 4096
_CRC = struct.Struct("<I")
MAX_DATAGRAM = 1400
"""Largest datagram either side sends (fits an Ethernet MTU); larger ones are rejected."""

_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF
_V1_HEADER = struct.Struct("<4sBBHIIQHH")  # version 1, only to answer its HELLO with ERROR VERSION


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
    """The rig stopped itself: no valid COMMAND within its watchdog time."""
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
    """The request is of another protocol version (sent in that version's framing, version 1)."""
    DIMENSION = 2
    """HELLO or RESET dimensions differ from the rig's plant."""
    NOT_READY = 3
    """No session with this peer: send HELLO first."""
    BUSY = 4
    """Another controller's session is live; the rig is free again after its STOP or its silence."""
    AUTH = 5
    """The HELLO does not authenticate: the link's keys differ, or only one side has a key."""
    STALE = 6
    """A keyed HELLO without freshness, or whose wall-clock time is more than :data:`HELLO_WINDOW`
    from the rig's: the two machines' clocks differ."""


def error_name(code: int) -> str:
    """The name of an ERROR code (``"BUSY"``), or the number for a code this side does not know."""
    try:
        return ErrorCode(code).name
    except ValueError:
        return str(code)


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
    nonce : int
        The session nonce of the header.
    authenticated : bool
        Whether the datagram carried a MAC that verified with the receiver's key.
    """

    type: MsgType
    seq: int
    ack: int
    time_us: int
    payload: bytes = b""
    nonce: int = 0
    authenticated: bool = False


@dataclass(frozen=True)
class Hello:
    """Payload of HELLO and WELCOME: dimensions and the period (HELLO) or watchdog (WELCOME) in us;
    on a keyed link also the controller's fresh ``client_nonce`` (echoed in WELCOME) and the sender's
    wall clock ``wall_us`` (0 for both on an unkeyed link)."""

    n_states: int
    n_inputs: int
    time_us: int
    client_nonce: int = 0
    wall_us: int = 0

    @property
    def fresh(self) -> bool:
        """Whether it carries the freshness of a keyed link."""
        return self.client_nonce != 0


@dataclass(frozen=True, eq=False)
class StateMsg:
    """Payload of STATE: status bits, measured state and the command the drive applies."""

    status: Status
    x: np.ndarray
    u_applied: np.ndarray = field(default_factory=lambda: np.zeros(0))


# ---------------------------------------------------------------------------------------- framing
def _mac(key: bytes, data: bytes | memoryview) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()


def encode(
    mtype: MsgType | int,
    seq: int,
    payload: bytes = b"",
    *,
    ack: int = 0,
    time_us: int = 0,
    nonce: int = 0,
    key: bytes | None = None,
) -> bytes:
    """Frame a payload: header, payload, CRC-32 and, with ``key``, the HMAC-SHA256 trailer.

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
    nonce : int
        The session nonce (taken modulo 2**64).
    key : bytes, optional
        The shared key of an authenticated link.

    Returns
    -------
    bytes

    Examples
    --------
    >>> len(encode(MsgType.SAMPLE, 1)), len(encode(MsgType.SAMPLE, 1, key=b"k" * 16))
    (40, 72)
    """
    mac_len = MAC_SIZE if key is not None else 0
    if len(payload) > MAX_DATAGRAM - HEADER.size - _CRC.size - mac_len:
        raise ProtocolError(f"payload of {len(payload)} bytes does not fit a datagram of {MAX_DATAGRAM} bytes")
    flags = FLAG_MAC if key is not None else 0
    head = HEADER.pack(MAGIC, VERSION, int(mtype), flags, nonce & _U64, seq & _U32, ack & _U32, time_us & _U64, len(payload), 0)
    body = head + payload
    body += _CRC.pack(zlib.crc32(body) & _U32)
    return body + _mac(key, body) if key is not None else body


def decode(data: bytes, key: bytes | None = None) -> Message:
    """Check and unframe a datagram (and authenticate it when ``key`` is given).

    Parameters
    ----------
    data : bytes
    key : bytes, optional
        The shared key: every datagram must then carry a MAC that verifies with it; without a key,
        a datagram that carries a MAC is refused.

    Raises
    ------
    VersionError
        Another protocol version.
    AuthError
        The MAC is missing, unexpected or wrong.
    ProtocolError
        On any other defect (see the module description); the message says which.
    """
    n = len(data)
    if n < HEADER.size + _CRC.size:
        raise ProtocolError(f"truncated datagram: {n} bytes, at least {HEADER.size + _CRC.size} needed")
    if n > MAX_DATAGRAM:
        raise ProtocolError(f"datagram of {n} bytes exceeds {MAX_DATAGRAM}")
    if data[:4] != MAGIC:
        raise ProtocolError(f"bad magic {bytes(data[:4])!r}")
    if data[4] != VERSION:
        raise VersionError(f"protocol version {data[4]}, this side speaks {VERSION}", data[4])
    _magic, _version, mtype, flags, nonce, seq, ack, time_us, plen, _res = HEADER.unpack_from(data)
    if flags & ~FLAG_MAC:
        raise ProtocolError(f"unknown flags 0x{flags:04x}")
    mac_len = MAC_SIZE if flags & FLAG_MAC else 0
    end = HEADER.size + plen + _CRC.size
    if n != end + mac_len:
        raise ProtocolError(f"payload_len {plen} does not match a datagram of {n} bytes")
    view = memoryview(data)
    (crc,) = _CRC.unpack_from(data, end - _CRC.size)
    if zlib.crc32(view[: end - _CRC.size]) & _U32 != crc:
        raise ProtocolError("checksum mismatch")
    if key is None and mac_len:
        raise AuthError("the datagram carries a MAC but this side has no key", mtype, seq)
    if key is not None:
        if not mac_len:
            raise AuthError("no MAC on a keyed link", mtype, seq)
        if not hmac.compare_digest(_mac(key, view[:end]), bytes(view[end:])):
            raise AuthError("MAC mismatch (a different key?)", mtype, seq)
    try:
        t = MsgType(mtype)
    except ValueError:
        raise ProtocolError(f"unknown message type {mtype}") from None
    return Message(t, seq, ack, time_us, bytes(view[HEADER.size : end - _CRC.size]), nonce, key is not None)


def version_reply(data: bytes) -> bytes | None:
    """For a well-formed version-1 HELLO: the version-1 ``ERROR VERSION`` answering it (what a
    controller of that version understands); ``None`` for anything else."""
    n = len(data)
    if not _V1_HEADER.size + _CRC.size <= n <= MAX_DATAGRAM:
        return None
    magic, version, mtype, _flags, seq, _ack, _t, plen, _res = _V1_HEADER.unpack_from(data)
    if magic != MAGIC or version != 1 or mtype != MsgType.HELLO or n != _V1_HEADER.size + plen + _CRC.size:
        return None
    if zlib.crc32(memoryview(data)[: n - _CRC.size]) & _U32 != _CRC.unpack_from(data, n - _CRC.size)[0]:
        return None
    body = _V1_HEADER.pack(MAGIC, 1, int(MsgType.ERROR), 0, 1, seq, 0, _VEC_HEAD.size, 0) + _VEC_HEAD.pack(int(ErrorCode.VERSION), 0)
    return body + _CRC.pack(zlib.crc32(body) & _U32)


# ---------------------------------------------------------------------------------------- payloads
_HELLO = struct.Struct("<HHI")
_FRESH = struct.Struct("<QQ")  # client_nonce, wall_us: the freshness of a keyed HELLO (and its WELCOME)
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


def wall_us() -> int:
    """This machine's wall clock in microseconds since 1970 (the freshness of a keyed HELLO)."""
    return int(time.time() * 1e6)


def hello(
    seq: int,
    n_states: int,
    n_inputs: int,
    period_us: int,
    *,
    time_us: int = 0,
    key: bytes | None = None,
    client_nonce: int | None = None,
    wall: int | None = None,
) -> bytes:
    """A HELLO datagram (header nonce 0: the session does not exist yet). With ``key`` it carries a
    ``client_nonce`` (default: a fresh random one) and the wall clock ``wall`` (default: now,
    :func:`wall_us`), covered by the MAC."""
    payload = _HELLO.pack(n_states, n_inputs, period_us)
    if key is not None:
        cn = (secrets.randbits(64) or 1) if client_nonce is None else client_nonce
        payload += _FRESH.pack(cn & _U64, (wall_us() if wall is None else wall) & _U64)
    return encode(MsgType.HELLO, seq, payload, time_us=time_us, key=key)


def welcome(
    seq: int,
    ack: int,
    n_states: int,
    n_inputs: int,
    watchdog_us: int,
    *,
    nonce: int,
    time_us: int = 0,
    key: bytes | None = None,
    client_nonce: int = 0,
    wall: int = 0,
) -> bytes:
    """A WELCOME datagram answering the HELLO ``ack``, carrying the session's ``nonce`` (with ``key``:
    the HELLO's ``client_nonce`` echoed and the rig's wall clock ``wall``)."""
    payload = _HELLO.pack(n_states, n_inputs, watchdog_us)
    if key is not None:
        payload += _FRESH.pack(client_nonce & _U64, wall & _U64)
    return encode(MsgType.WELCOME, seq, payload, ack=ack, time_us=time_us, nonce=nonce, key=key)


def reset(seq: int, x0: object, *, nonce: int = 0, time_us: int = 0, key: bytes | None = None) -> bytes:
    """A RESET datagram carrying the initial state."""
    return encode(MsgType.RESET, seq, _f8(x0), time_us=time_us, nonce=nonce, key=key)


def sample(seq: int, *, nonce: int = 0, time_us: int = 0, key: bytes | None = None) -> bytes:
    """A SAMPLE datagram (request for a STATE)."""
    return encode(MsgType.SAMPLE, seq, b"", time_us=time_us, nonce=nonce, key=key)


def state(
    seq: int, ack: int, status: int, x: object, u_applied: object = (), *, nonce: int = 0, time_us: int = 0, key: bytes | None = None
) -> bytes:
    """A STATE datagram answering the request ``ack``."""
    xb, ub = _f8(x), _f8(u_applied)
    head = _STATE_HEAD.pack(int(status), len(xb) // 8, len(ub) // 8, 0)
    return encode(MsgType.STATE, seq, head + xb + ub, ack=ack, time_us=time_us, nonce=nonce, key=key)


def command(seq: int, u: object, *, nonce: int = 0, time_us: int = 0, key: bytes | None = None) -> bytes:
    """A COMMAND datagram with the command vector ``u``."""
    ub = _f8(u)
    return encode(MsgType.COMMAND, seq, _VEC_HEAD.pack(len(ub) // 8, 0) + ub, time_us=time_us, nonce=nonce, key=key)


def stop(seq: int, reason: int = StopReason.FINISHED, *, nonce: int = 0, time_us: int = 0, key: bytes | None = None) -> bytes:
    """A STOP datagram."""
    return encode(MsgType.STOP, seq, _VEC_HEAD.pack(int(reason), 0), time_us=time_us, nonce=nonce, key=key)


def error(seq: int, ack: int, code: int, *, nonce: int = 0, time_us: int = 0, key: bytes | None = None) -> bytes:
    """An ERROR datagram answering ``ack``."""
    return encode(MsgType.ERROR, seq, _VEC_HEAD.pack(int(code), 0), ack=ack, time_us=time_us, nonce=nonce, key=key)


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
        If the payload does not have the layout of its type, or a float is NaN or infinite.
    """
    p = msg.payload
    t = msg.type
    if t in (MsgType.HELLO, MsgType.WELCOME):
        if len(p) == _HELLO.size:
            return Hello(*_HELLO.unpack(p))
        if len(p) == _HELLO.size + _FRESH.size:
            hello_fields = Hello(*_HELLO.unpack_from(p), *_FRESH.unpack_from(p, _HELLO.size))
            if not hello_fields.fresh:
                raise ProtocolError(f"{t.name}: a client_nonce of 0")
            return hello_fields
        raise ProtocolError(f"{t.name}: payload of {len(p)} bytes, {_HELLO.size} or {_HELLO.size + _FRESH.size} expected")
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


# ---------------------------------------------------------------------------------------- link set-up
def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The shared key of an authenticated link: the bytes of ``path`` without surrounding whitespace.

    The file must be a regular file (not a symbolic link, a FIFO or a device) owned by the user
    running the tool, readable by its owner only (mode 0600 or stricter, on POSIX) and hold at least
    :data:`MIN_KEY_BYTES` bytes (e.g. ``python -c "import secrets; print(secrets.token_hex(32))"``,
    64 hex digits).

    Raises
    ------
    ConfigError
        If the file is missing, a link or not a regular file, another user's, open to other users,
        too short or too long.
    """
    p = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        if p.is_symlink():
            raise ConfigError(f"the key file {p} is a symbolic link (to {os.readlink(p)}); give the key file itself")
        fd = os.open(p, flags)
    except OSError as exc:
        raise ConfigError(f"cannot read the key file {p}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"the key file {p} is not a regular file (a FIFO, a device or a folder); give a file holding the key")
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            raise ConfigError(f"the key file {p} belongs to another user (uid {st.st_uid}); use a key file of your own (mode 0600)")
        mode = st.st_mode
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(_MAX_KEY_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read the key file {p}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if os.name == "posix" and mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"the key file {p} is accessible to other users (mode {stat.S_IMODE(mode):04o}); run `chmod 600 {p}`")
    if len(raw) > _MAX_KEY_BYTES:
        raise ConfigError(f"the key file {p} holds more than {_MAX_KEY_BYTES} bytes; a key of 32 random bytes (64 hex digits) is enough")
    key = raw.strip()
    if len(key) < MIN_KEY_BYTES:
        raise ConfigError(
            f"the key in {p} has {len(key)} bytes, at least {MIN_KEY_BYTES} are needed "
            '(e.g. python -c "import secrets; print(secrets.token_hex(32))" > KEYFILE)'
        )
    return key


def check_port(port: int | str, *, allow_any: bool = False, what: str = "port") -> int:
    """``port`` (an int or its decimal text) as an int in 1..65535 (0 too with ``allow_any``: any free
    port), else :class:`ConfigError`."""
    lo = 0 if allow_any else 1
    try:
        p = int(port) if isinstance(port, (int, str)) and not isinstance(port, bool) else None
    except ValueError:
        p = None
    if p is None:
        raise ConfigError(f"{what} {port!r} is not a whole number in {lo}..65535")
    if not lo <= p <= 65535:
        raise ConfigError(f"{what} {p} is out of range {lo}..65535" + (" (0: any free port)" if allow_any else ""))
    return p


def resolve_host(host: str) -> str:
    """The IPv4 address of ``host`` (a name or a dotted quad), else :class:`ConfigError`."""
    try:
        return socket.gethostbyname(host)
    except (OSError, UnicodeError) as exc:
        raise ConfigError(f"cannot resolve the host {host!r}: {getattr(exc, 'strerror', None) or exc}") from None


def is_loopback(address: str) -> bool:
    """Whether the IPv4 ``address`` is a loopback address (127.0.0.0/8): reachable from this machine only."""
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def check_bind_host(host: str, key: bytes | None) -> str:
    """The address a rig may bind for ``host``: a loopback address always, any other only with a
    shared ``key`` (:class:`ConfigError` with the reason otherwise)."""
    ip = resolve_host(host)
    if key is None and not is_loopback(ip):
        raise ConfigError(
            f"refusing to serve the rig on {host or repr(host)} ({ip}) without a shared key: any host that reaches the port "
            "could then drive the cart; give a key file (--key-file, the same on both sides) or bind 127.0.0.1"
        )
    return ip
