"""The rig protocol (framing, authentication, link set-up), the server on a real socket, and the one
real-time smoke test over loopback (the only rig test that depends on the machine keeping 1 kHz).

The session rules, the watchdog and the loop's fault handling are tested in simulated time in
``test_rig_server.py`` and ``test_rig_loop.py``.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swingup.errors import ConfigError, RigLinkError
from swingup.rig import ApparatusModel, LoopOptions, RigServer, parse_address, run_realtime
from swingup.rig import protocol as P

floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
KEY = b"0123456789abcdef0123456789abcdef"

# the layout of docs/protocol.md, written out here independently of the implementation
V2 = struct.Struct("<4sBBHQIIQHH")
V1 = struct.Struct("<4sBBHIIQHH")


# ------------------------------------------------------------------------------------- protocol
@given(
    seq=st.integers(0, 2**32 - 1),
    ack=st.integers(0, 2**32 - 1),
    nonce=st.integers(0, 2**64 - 1),
    x=st.lists(floats, min_size=1, max_size=8),
    u=st.lists(floats, min_size=0, max_size=3),
    status=st.integers(0, 15),
    keyed=st.booleans(),
)
def test_state_round_trip(seq, ack, nonce, x, u, status, keyed):
    key = KEY if keyed else None
    data = P.state(seq, ack, status, x, u, nonce=nonce, time_us=123456789, key=key)
    msg = P.decode(data, key)
    assert (msg.type, msg.seq, msg.ack, msg.time_us, msg.nonce, msg.authenticated) == (P.MsgType.STATE, seq, ack, 123456789, nonce, keyed)
    body = P.decode_message(msg)
    assert isinstance(body, P.StateMsg)
    assert int(body.status) == status
    np.testing.assert_array_equal(body.x, x)
    np.testing.assert_array_equal(body.u_applied, u)


@given(seq=st.integers(0, 2**32 - 1), u=st.lists(floats, min_size=1, max_size=4))
def test_command_and_other_round_trips(seq, u):
    assert np.array_equal(P.decode_message(P.decode(P.command(seq, u))), u)
    assert np.array_equal(P.decode_message(P.decode(P.reset(seq, u))), u)
    assert P.decode_message(P.decode(P.sample(seq))) is None
    assert P.decode_message(P.decode(P.stop(seq, P.StopReason.LINK_LOST))) == P.StopReason.LINK_LOST
    assert P.decode_message(P.decode(P.error(seq, 7, P.ErrorCode.BUSY))) == P.ErrorCode.BUSY
    h = P.decode_message(P.decode(P.hello(seq, 4, 1, 1000)))
    assert h == P.Hello(4, 1, 1000)
    w = P.decode(P.welcome(seq, 9, 4, 1, 50000, nonce=77))
    assert w.ack == 9 and w.nonce == 77 and P.decode_message(w) == P.Hello(4, 1, 50000)


def test_header_layout():
    data = P.sample(5, nonce=0x1122334455667788, time_us=7)
    assert len(data) == 36 + 4 == 40
    assert V2.unpack_from(data) == (b"SWRG", 2, 4, 0, 0x1122334455667788, 5, 0, 7, 0, 0)
    assert struct.unpack_from("<I", data, 36)[0] == zlib.crc32(data[:36])
    signed = P.sample(5, nonce=1, key=KEY)
    assert len(signed) == 40 + 32 and V2.unpack_from(signed)[3] == 1  # flag bit 0: a MAC follows
    import hashlib
    import hmac

    assert signed[40:] == hmac.new(KEY, signed[:40], hashlib.sha256).digest()


def test_the_example_of_the_specification_is_what_is_sent():
    with open(os.path.join(os.path.dirname(__file__), "..", "docs", "protocol.md"), encoding="utf-8") as fh:
        doc = fh.read()
    block = doc.split("SAMPLE with `seq = 5`", 1)[1].split("```", 2)[1]
    assert bytes.fromhex(" ".join(block.split())) == P.sample(5, nonce=0x0123456789ABCDEF, time_us=7)


@settings(max_examples=300)
@given(data=st.binary(max_size=200), keyed=st.booleans())
def test_random_bytes_never_crash_the_decoder(data, keyed):
    try:
        msg = P.decode(data, KEY if keyed else None)
        P.decode_message(msg)
    except P.ProtocolError:
        pass


@settings(max_examples=300)
@given(pos=st.integers(0, 10_000), bit=st.integers(0, 7), x=st.lists(floats, min_size=1, max_size=6), keyed=st.booleans())
def test_any_flipped_bit_is_rejected(pos, bit, x, keyed):
    key = KEY if keyed else None
    data = bytearray(P.state(3, 2, 1, x, [0.5], nonce=9, key=key))
    data[pos % len(data)] ^= 1 << bit
    with pytest.raises(P.ProtocolError):
        P.decode_message(P.decode(bytes(data), key))


@given(x=st.lists(floats, min_size=1, max_size=6), cut=st.integers(0, 200))
def test_truncated_and_extended_datagrams_are_rejected(x, cut):
    data = P.state(3, 2, 1, x, [0.5])
    with pytest.raises(P.ProtocolError):
        P.decode(data[: min(cut, len(data) - 1)])
    with pytest.raises(P.ProtocolError):
        P.decode(data + b"\x00")


def _reframe(mtype: int, payload: bytes, version: int = 2, flags: int = 0) -> bytes:
    head = V2.pack(b"SWRG", version, mtype, flags, 0, 1, 0, 0, len(payload), 0)
    return head + payload + struct.pack("<I", zlib.crc32(head + payload))


def test_valid_checksum_but_bad_content_is_rejected():
    with pytest.raises(P.VersionError, match="version 3"):
        P.decode(_reframe(P.MsgType.SAMPLE, b"", version=3))
    with pytest.raises(P.ProtocolError, match="unknown flags"):
        P.decode(_reframe(P.MsgType.SAMPLE, b"", flags=4))
    with pytest.raises(P.ProtocolError, match="unknown message type"):
        P.decode(_reframe(99, b""))
    with pytest.raises(P.ProtocolError, match="STATE"):  # n, m disagree with the length
        P.decode_message(P.decode(_reframe(P.MsgType.STATE, struct.pack("<HHHH", 1, 4, 2, 0) + b"\0" * 8)))
    with pytest.raises(P.ProtocolError, match="NaN"):
        P.decode_message(P.decode(P.command(1, [float("nan")])))
    with pytest.raises(P.ProtocolError, match="SAMPLE"):
        P.decode_message(P.decode(_reframe(P.MsgType.SAMPLE, b"x")))
    with pytest.raises(P.ProtocolError, match="magic"):
        P.decode(b"XXXX" + P.sample(1)[4:])


def test_authentication_failures_are_told_apart():
    with pytest.raises(P.AuthError, match="no MAC on a keyed link") as exc:
        P.decode(P.hello(4, 4, 1, 1000), KEY)
    assert (exc.value.mtype, exc.value.seq) == (P.MsgType.HELLO, 4)
    with pytest.raises(P.AuthError, match="MAC mismatch"):
        P.decode(P.hello(4, 4, 1, 1000, key=b"another key of 32 bytes........."), KEY)
    with pytest.raises(P.AuthError, match="no key"):
        P.decode(P.hello(4, 4, 1, 1000, key=KEY))
    # a MAC over a frame whose CRC was fixed up after a change does not verify
    data = bytearray(P.command(8, [1.0], nonce=3, key=KEY))
    data[36 + 4 : 36 + 12] = struct.pack("<d", 25.0)
    data[48:52] = struct.pack("<I", zlib.crc32(bytes(data[:48])))
    with pytest.raises(P.AuthError, match="MAC mismatch"):
        P.decode(bytes(data), KEY)


def test_a_version_1_hello_gets_a_version_1_error():
    payload = struct.pack("<HHI", 4, 1, 1000)
    head = V1.pack(b"SWRG", 1, 1, 0, 41, 0, 0, len(payload), 0)
    v1_hello = head + payload + struct.pack("<I", zlib.crc32(head + payload))
    with pytest.raises(P.VersionError, match="version 1, this side speaks 2"):
        P.decode(v1_hello)
    reply = P.version_reply(v1_hello)
    magic, version, mtype, _flags, _seq, ack, _t, plen, _r = V1.unpack_from(reply)
    assert (magic, version, mtype, ack, plen) == (b"SWRG", 1, 8, 41, 4)
    assert struct.unpack_from("<HH", reply, 28) == (1, 0)  # code 1: VERSION
    assert struct.unpack_from("<I", reply, 32)[0] == zlib.crc32(reply[:32])
    assert P.version_reply(v1_hello[:-1] + bytes([v1_hello[-1] ^ 1])) is None  # corrupt: no answer
    assert P.version_reply(P.hello(1, 4, 1, 1000)) is None


def test_parse_address():
    assert parse_address("127.0.0.1:47000") == ("127.0.0.1", 47000)
    assert parse_address(":5") == ("127.0.0.1", 5)
    for bad in ("host:port", "127.0.0.1", "h:-1"):
        with pytest.raises(ConfigError, match="not HOST:PORT"):
            parse_address(bad)
    for bad in ("h:0", "h:70000"):
        with pytest.raises(ConfigError, match="out of range 1..65535"):
            parse_address(bad)


def test_key_file_checks(tmp_path):
    good = tmp_path / "rig.key"
    good.write_text("a" * 64 + "\n")
    good.chmod(0o600)
    assert P.read_key_file(good) == b"a" * 64
    good.chmod(0o644)
    with pytest.raises(ConfigError, match="chmod 600"):
        P.read_key_file(good)
    short = tmp_path / "short.key"
    short.write_text("abc\n")
    short.chmod(0o600)
    with pytest.raises(ConfigError, match="3 bytes, at least 16"):
        P.read_key_file(short)
    with pytest.raises(ConfigError, match="cannot read the key file"):
        P.read_key_file(tmp_path / "missing.key")


def test_a_key_file_that_is_a_link_not_a_file_or_not_ours_is_refused(tmp_path, monkeypatch):
    good = tmp_path / "rig.key"
    good.write_text("a" * 64 + "\n")
    good.chmod(0o600)
    link = tmp_path / "link.key"
    link.symlink_to(good)
    with pytest.raises(ConfigError, match=rf"^the key file {link} is a symbolic link \(to {good}\); give the key file itself$"):
        P.read_key_file(link)
    fifo = tmp_path / "fifo.key"
    os.mkfifo(fifo, 0o600)
    with pytest.raises(ConfigError, match=rf"^the key file {fifo} is not a regular file"):  # and it does not block
        P.read_key_file(fifo)
    with pytest.raises(ConfigError, match=rf"^the key file {tmp_path} is not a regular file"):
        P.read_key_file(tmp_path)
    uid = os.stat(good).st_uid
    monkeypatch.setattr(os, "getuid", lambda: uid + 1)
    with pytest.raises(ConfigError, match=rf"^the key file {good} belongs to another user \(uid {uid}\)"):
        P.read_key_file(good)


# ------------------------------------------------------------------------------------- server on a socket
def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def test_server_rejects_garbage_and_keeps_serving(paper):
    with RigServer(paper.system, apparatus=ApparatusModel.ideal()) as srv:
        srv.start()
        s = _udp()
        for junk in (b"", b"SWRG", b"\xff" * 40, P.sample(1)[:-1], P.sample(1) + b"\0"):
            s.sendto(junk, srv.address)
        s.sendto(P.sample(2), srv.address)  # before HELLO: refused, not served
        msg = P.decode(s.recvfrom(2048)[0])
        assert msg.type == P.MsgType.ERROR and P.decode_message(msg) == P.ErrorCode.NOT_READY
        s.sendto(P.hello(3, 3, 1, 1000), srv.address)  # wrong dimensions
        assert P.decode_message(P.decode(s.recvfrom(2048)[0])) == P.ErrorCode.DIMENSION
        s.sendto(P.hello(4, 4, 1, 1000), srv.address)
        w = P.decode(s.recvfrom(2048)[0])
        assert w.type == P.MsgType.WELCOME and w.ack == 4 and w.nonce != 0
        x0 = np.array([np.pi, 0.0, 0.0, 0.0])
        s.sendto(P.reset(5, x0, nonce=w.nonce), srv.address)
        st0 = P.decode_message(P.decode(s.recvfrom(2048)[0]))
        assert isinstance(st0, P.StateMsg) and st0.status & P.Status.RUNNING
        s.sendto(P.command(6, [1.0, 2.0], nonce=w.nonce), srv.address)  # wrong size: no command
        s.sendto(P.sample(7, nonce=w.nonce), srv.address)
        st1 = P.decode(s.recvfrom(2048)[0])
        assert st1.ack == 7 and st1.nonce == w.nonce
        s.close()
    assert srv.stats.malformed == 5 and srv.stats.rejected_commands == 1


def test_a_rig_beyond_loopback_needs_a_key(paper):
    with pytest.raises(ConfigError, match="without a shared key.*--key-file.*or bind 127.0.0.1"):
        RigServer(paper.system, host="0.0.0.0")
    with RigServer(paper.system, host="0.0.0.0", key=KEY) as srv:
        assert srv.address[0] == "0.0.0.0"
    with pytest.raises(ConfigError, match="out of range 0..65535"):
        RigServer(paper.system, port=70000)
    with pytest.raises(ConfigError, match="cannot resolve the host 'nosuchhost.invalid'"):
        RigServer(paper.system, host="nosuchhost.invalid")


def test_no_rig_is_a_clear_error(paper):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        with pytest.raises(RigLinkError, match="no answer"):
            run_realtime(paper.controller(), ("127.0.0.1", port), t_end=0.1, options=LoopOptions(handshake_timeout=0.05, handshake_retries=2))
    finally:
        s.close()


def test_rig_refuses_an_estimator_it_does_not_serve():
    from swingup.simulation.apparatus import Sensors

    with pytest.raises(ConfigError, match="velocity must be one of exact, backward, filtered, got 'kalman'"):
        ApparatusModel(sensors=Sensors(velocity="kalman"))


def test_plant_integrates_in_time_with_speed_loop_and_encoders(paper):
    from swingup.rig.server import RigPlant

    plant = RigPlant(paper.system, ApparatusModel())
    plant.reset(np.zeros(4), 0.0)
    plant.command(np.array([2.0]))
    for k in range(1, 501):
        y = plant.measure(k * 1e-3)
    # after 0.5 s at 2 m/s^2 through a 10 ms speed loop: vsp = 1, dx lags by ~tau * u
    assert abs(plant.X[-1] - 1.0) < 1e-9
    assert abs(plant.x[3] - (1.0 - 0.02)) < 2e-3
    assert abs(y[2] / 1e-5 - round(y[2] / 1e-5)) < 1e-6  # cart position in whole counts
    assert abs(y[3] - plant.x[3]) < 0.02  # 1 ms backward difference of 10 um counts


# ------------------------------------------------------------------------------------- real time (may skip)
@pytest.mark.slow
def test_realtime_swing_up_over_loopback(paper):
    """The one test in wall-clock time: the rig in its own process (as `swingup rig`), so the two
    loops do not share an interpreter. It skips, saying why, on a machine too busy to keep 1 kHz;
    the same swing-up in simulated time (test_rig_loop.py) never does."""
    code = "import sys; from swingup.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "rig", "--plant", "paper", "--port", "0", "--once", "--duration", "60", "--watchdog", "0.2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("rig listening on "), line
        address = parse_address(line.split()[-1])
        res = run_realtime(
            paper.controller(),
            address,
            t_end=paper.case.t_end,
            states=paper.system.states,
            input_names=paper.system.input_names,
            track=paper.case.track,
            # a shared CI machine may deschedule the loop for tens of ms; the hold bound itself is
            # tested in simulated time, here the real-time path is: let the rig ride through a stall
            options=LoopOptions(hold_limit=150),  # (and the rig's watchdog at 0.2 s, above)
        )
    finally:
        try:
            proc.wait(timeout=5)  # the rig exits after the STOP that ends the run
        except subprocess.TimeoutExpired:
            proc.kill()
        out = proc.stdout.read()
    rig_stats = json.loads(out.strip().splitlines()[-1]) if out.strip() else {"samples": 0, "malformed": 0}
    stats = res.stats()
    if not (res.completed and res.success) and (why := _paced_out(res)):
        # the loop's fault handling is tested in simulated time; here a machine too busy to keep
        # 1 kHz (other processes on both cores) says nothing about the design on the rig
        pytest.skip(f"{why}: {res.stop_reason}")
    assert res.completed, res.stop_reason
    assert res.counters["ticks"] > 1000 and (rig_stats["samples"] == 0 or rig_stats["samples"] >= res.counters["ticks"])
    for key in ("period_us", "jitter_us", "rtt_us", "compute_us", "wake_lateness_us"):
        assert {"p50", "p99", "max"} <= set(stats[key])
    assert np.isfinite(stats["rtt_us"]["p50"]) and stats["rtt_us"]["n"] > 0
    assert res.counters["malformed"] == 0 and rig_stats["malformed"] == 0
    assert res.success, res.summary()["metrics"]
    summary = res.summary()
    assert summary["loop"]["counters"]["ticks"] == res.counters["ticks"]


def _paced_out(res) -> str | None:
    """Why a run says nothing about the design on the rig: this machine could not keep the 1 kHz
    pace (ticks missed or skipped), or ``None``."""
    c = res.counters
    lost = c["overruns"] + c["missed"]
    if lost > 0.02 * max(1, c["ticks"]):
        return f"this machine did not keep 1 kHz ({c['overruns']} overruns, {c['missed']} missed of {c['ticks']} ticks)"
    return None

