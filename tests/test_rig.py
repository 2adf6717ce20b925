"""The rig protocol, the simulated apparatus over UDP and the real-time loop (loopback)."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swingup.design import design
from swingup.rig import ApparatusModel, FaultPlan, LoopOptions, RigServer, run_realtime
from swingup.rig import protocol as P
from swingup.rig.client import RigLinkError, parse_address

floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


@pytest.fixture(scope="module")
def paper():
    return design("paper")


# ------------------------------------------------------------------------------------- protocol
@given(
    seq=st.integers(0, 2**32 - 1),
    ack=st.integers(0, 2**32 - 1),
    x=st.lists(floats, min_size=1, max_size=8),
    u=st.lists(floats, min_size=0, max_size=3),
    status=st.integers(0, 15),
)
def test_state_round_trip(seq, ack, x, u, status):
    data = P.state(seq, ack, status, x, u, time_us=123456789)
    msg = P.decode(data)
    assert (msg.type, msg.seq, msg.ack, msg.time_us) == (P.MsgType.STATE, seq, ack, 123456789)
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
    assert P.decode_message(P.decode(P.error(seq, 7, P.ErrorCode.DIMENSION))) == P.ErrorCode.DIMENSION
    h = P.decode_message(P.decode(P.hello(seq, 4, 1, 1000)))
    assert h == P.Hello(4, 1, 1000)
    w = P.decode(P.welcome(seq, 9, 4, 1, 50000))
    assert w.ack == 9 and P.decode_message(w) == P.Hello(4, 1, 50000)


def test_header_layout():
    data = P.sample(5, time_us=7)
    assert len(data) == P.HEADER.size + 4 == 32
    assert data[:4] == b"SWRG" and data[4] == P.VERSION and data[5] == P.MsgType.SAMPLE
    assert struct.unpack_from("<I", data, 8)[0] == 5
    assert struct.unpack_from("<I", data, 28)[0] == zlib.crc32(data[:28])


@settings(max_examples=300)
@given(data=st.binary(max_size=200))
def test_random_bytes_never_crash_the_decoder(data):
    try:
        msg = P.decode(data)
        P.decode_message(msg)
    except P.ProtocolError:
        pass


@settings(max_examples=300)
@given(pos=st.integers(0, 10_000), bit=st.integers(0, 7), x=st.lists(floats, min_size=1, max_size=6))
def test_any_flipped_bit_is_rejected(pos, bit, x):
    data = bytearray(P.state(3, 2, 1, x, [0.5]))
    data[pos % len(data)] ^= 1 << bit
    with pytest.raises(P.ProtocolError):
        P.decode_message(P.decode(bytes(data)))


@given(x=st.lists(floats, min_size=1, max_size=6), cut=st.integers(0, 200))
def test_truncated_and_extended_datagrams_are_rejected(x, cut):
    data = P.state(3, 2, 1, x, [0.5])
    with pytest.raises(P.ProtocolError):
        P.decode(data[: min(cut, len(data) - 1)])
    with pytest.raises(P.ProtocolError):
        P.decode(data + b"\x00")


def _reframe(mtype: int, payload: bytes, version: int = P.VERSION) -> bytes:
    head = P.HEADER.pack(P.MAGIC, version, mtype, 0, 1, 0, 0, len(payload), 0)
    return head + payload + struct.pack("<I", zlib.crc32(head + payload))


def test_valid_checksum_but_bad_content_is_rejected():
    with pytest.raises(P.ProtocolError, match="version"):
        P.decode(_reframe(P.MsgType.SAMPLE, b"", version=2))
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


def test_parse_address():
    assert parse_address("127.0.0.1:47000") == ("127.0.0.1", 47000)
    assert parse_address(":5") == ("127.0.0.1", 5)
    with pytest.raises(ValueError):
        parse_address("host:port")


# ------------------------------------------------------------------------------------- server
def _udp(server: RigServer) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def test_server_rejects_garbage_and_keeps_serving(paper):
    with RigServer(paper.system, apparatus=ApparatusModel.ideal()) as srv:
        srv.start()
        s = _udp(srv)
        for junk in (b"", b"SWRG", b"\xff" * 40, P.sample(1)[:-1], P.sample(1) + b"\0"):
            s.sendto(junk, srv.address)
        s.sendto(P.sample(2), srv.address)  # before HELLO: refused, not served
        msg = P.decode(s.recvfrom(2048)[0])
        assert msg.type == P.MsgType.ERROR and P.decode_message(msg) == P.ErrorCode.NOT_READY
        s.sendto(P.hello(3, 3, 1, 1000), srv.address)  # wrong dimensions
        assert P.decode_message(P.decode(s.recvfrom(2048)[0])) == P.ErrorCode.DIMENSION
        s.sendto(P.hello(4, 4, 1, 1000), srv.address)
        w = P.decode(s.recvfrom(2048)[0])
        assert w.type == P.MsgType.WELCOME and w.ack == 4
        x0 = np.array([np.pi, 0.0, 0.0, 0.0])
        s.sendto(P.reset(5, x0), srv.address)
        st0 = P.decode_message(P.decode(s.recvfrom(2048)[0]))
        assert isinstance(st0, P.StateMsg) and st0.status & P.Status.RUNNING
        s.sendto(P.command(6, [1.0, 2.0]), srv.address)  # wrong size: malformed
        s.sendto(P.sample(7), srv.address)
        st1 = P.decode(s.recvfrom(2048)[0])
        assert st1.ack == 7
        s.close()
    assert srv.stats.malformed >= 5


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


# ------------------------------------------------------------------------------------- real time
def test_realtime_swing_up_over_loopback(paper):
    """The rig runs in its own process (as `swingup rig`), so the two loops do not share an interpreter."""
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
            state_names=paper.system.state_names,
            input_names=paper.system.input_names,
            track=paper.case.track,
            # a shared CI machine may deschedule the loop for tens of ms; the hold bound itself is
            # tested below, here the swing-up is: let the rig ride through such a stall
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
        # the loop itself is under test in the fault tests below; here a machine too busy to keep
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


def _paced_out(res, injected: int = 0) -> str | None:
    """Why a run says nothing about the fault handling under test: this machine could not keep the
    1 kHz pace (ticks missed or skipped beyond the faults the test injects), or ``None``."""
    c = res.counters
    lost = c["overruns"] + c["missed"] - injected
    if lost > 0.02 * max(1, c["ticks"]):
        return f"this machine did not keep 1 kHz ({c['overruns']} overruns, {c['missed']} missed of {c['ticks']} ticks)"
    return None


def test_lost_replies_hold_the_command_then_stop_safely(paper):
    faults = FaultPlan(drop_replies=(0.3, 10.0))
    with RigServer(paper.system, apparatus=ApparatusModel(), faults=faults) as srv:
        srv.start()
        res = run_realtime(paper.controller(), srv.address, t_end=1.0, options=LoopOptions(hold_limit=15))
        commands_after_stop = srv.plant.u.copy()
        stopped = not srv.plant.running
    # the safe stop comes once 15 periods (15 ms) have passed without a fresh state, whatever the load
    assert res.stopped_early and "hold limit 15" in res.stop_reason
    assert res.counters["max_hold"] >= 16
    assert res.u[-1, 0] == 0.0 and stopped and res.rig_info["final_status"] & P.Status.STOPPED
    assert commands_after_stop.shape == (1,)
    if srv.stats.dropped < 1 or res.t[-1] < 0.3:  # stopped before the injected outage: the machine's own misses
        pytest.skip(_paced_out(res) or f"stopped before the injected outage at {res.t[-1]:.3f} s")
    last_fresh = int(np.nonzero(res.fresh)[0][-1])
    assert not res.fresh[last_fresh + 1 :].any()
    # while holding, the command sent is the last computed one
    assert np.all(res.u[last_fresh + 1 : -1] == res.u[last_fresh])
    held = res.t[-1] - res.t[last_fresh]
    assert held >= 0.015
    if held > 0.015 + 0.005 and (why := _paced_out(res)):
        pytest.skip(why)  # a stall of the loop itself, not the bound, set the length of the hold
    assert held <= 0.015 + 0.005


def test_short_outage_and_corrupt_packets_are_ridden_through(paper):
    faults = FaultPlan(drop_replies=(0.2, 0.21), corrupt_every=50)
    with RigServer(paper.system, apparatus=ApparatusModel(), faults=faults) as srv:
        srv.start()
        res = run_realtime(paper.controller(), srv.address, t_end=0.5)
    if not res.completed and (why := _paced_out(res, injected=srv.stats.dropped)):
        pytest.skip(why)
    assert res.completed, res.stop_reason
    assert srv.stats.dropped >= 3 and res.counters["missed"] >= srv.stats.dropped
    assert res.counters["malformed"] >= 2 * (res.counters["ticks"] // 50) - 2
    assert not res.fresh.all()


def test_no_rig_is_a_clear_error(paper):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        with pytest.raises(RigLinkError, match="no answer"):
            run_realtime(paper.controller(), ("127.0.0.1", port), t_end=0.1, options=LoopOptions(handshake_timeout=0.05, handshake_retries=2))
    finally:
        s.close()


def test_watchdog_stops_the_drive(paper):
    with RigServer(paper.system, apparatus=ApparatusModel(watchdog=0.02)) as srv:
        srv.start()
        s = _udp(srv)
        s.sendto(P.hello(1, 4, 1, 1000), srv.address)
        s.recvfrom(2048)
        s.sendto(P.reset(2, [np.pi, 0, 0, 0]), srv.address)
        s.recvfrom(2048)
        s.sendto(P.command(3, [5.0]), srv.address)
        import time

        time.sleep(0.1)
        s.sendto(P.sample(4), srv.address)
        st1 = P.decode_message(P.decode(s.recvfrom(2048)[0]))
        s.close()
    assert st1.status & P.Status.WATCHDOG and st1.status & P.Status.STOPPED
    assert srv.stats.watchdog_stops == 1


def test_rig_refuses_an_estimator_it_does_not_serve():
    from swingup.errors import ConfigError
    from swingup.simulation.apparatus import Sensors

    with pytest.raises(ConfigError, match="velocity must be one of exact, backward, filtered, got 'kalman'"):
        ApparatusModel(sensors=Sensors(velocity="kalman"))


def test_a_stalled_controller_counts_the_skipped_periods_toward_the_hold_bound(paper):
    """A controller process that stalls for 30 ms leaves the rig holding its command for 30 periods:
    the loop counts them, and stops safely instead of resuming past the 20 ms bound."""
    import dataclasses
    import time as _time

    from swingup.control import TwoDofController

    class Stalling(TwoDofController):
        def __call__(self, t, x):
            if t > 0.2 and not stalled:
                stalled.append(t)
                _time.sleep(0.03)
            return super().__call__(t, x)

    stalled: list[float] = []
    ctrl = paper.controller()
    slow = Stalling(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl) if f.init})
    with RigServer(paper.system, apparatus=ApparatusModel(watchdog=0.2)) as srv:
        srv.start()
        res = run_realtime(slow, srv.address, t_end=0.6)
    assert res.stopped_early and "hold limit 20" in res.stop_reason, res.stop_reason
    if not stalled:
        pytest.skip(_paced_out(res) or "stopped before the stall")
    assert res.counters["max_hold"] > 20 and res.counters["skipped"] >= 20
    assert res.u[-1, 0] == 0.0 and res.t[-1] < stalled[0] + 0.03 + 0.01
