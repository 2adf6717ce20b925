"""The rig server without sockets and without wall time: its handle() and tick() driven by the test.

The session rules (one peer, its nonce, increasing sequence numbers, STOP always from the peer),
authentication, the watchdog (on the clock alone, whatever the traffic), rejected commands, and a
fuzz of the datagram handling.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swingup.errors import ConfigError
from swingup.rig import ApparatusModel, FaultPlan, RigServer
from swingup.rig import protocol as P
from swingup.rig.server import SERVICE_WINDOW, RigStats

PEER = ("127.0.0.1", 40001)
OTHER = ("127.0.0.1", 40002)
KEY = b"0123456789abcdef0123456789abcdef"
X0 = [np.pi, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def system(paper_design):
    return paper_design.system


class Capture:
    """The server's transport: keeps what it sends."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple[str, int]]] = []

    def sendto(self, data: bytes, addr) -> int:
        self.sent.append((bytes(data), tuple(addr)))
        return len(data)

    def last(self, key: bytes | None = None, to=PEER) -> P.Message:
        data = [d for d, a in self.sent if a == to][-1]
        return P.decode(data, key)


def server(system, key=None, **kw):
    cap = Capture()
    return RigServer(system, transport=cap, clock=lambda: 0.0, key=key, **kw), cap


def session(srv, cap, t=0.0, key=None, seq=1):
    """HELLO and RESET from PEER at time t; the session's nonce."""
    srv.handle(P.hello(seq, 4, 1, 1000, key=key), PEER, t)
    w = cap.last(key)
    assert w.type == P.MsgType.WELCOME
    srv.handle(P.reset(seq + 1, X0, nonce=w.nonce, key=key), PEER, t)
    assert cap.last(key).type == P.MsgType.STATE
    return w.nonce


def state_of(cap, key=None, to=PEER) -> P.StateMsg:
    return P.expect(P.decode_message(cap.last(key, to)), P.StateMsg)


# ------------------------------------------------------------------------------------- watchdog
def test_a_garbage_stream_does_not_starve_the_watchdog(system):
    """1.4 kHz of garbage from another process and NaN commands from the peer: the cart still stops
    50 ms after the last valid COMMAND (it travelled 2.45 m in 1 s when the watchdog was skipped)."""
    srv, cap = server(system, apparatus=ApparatusModel())
    nonce = session(srv, cap)
    srv.handle(P.command(3, [5.0], nonce=nonce), PEER, 0.0)
    rng = np.random.default_rng(1)
    running_at = []
    seq = 4
    for i in range(1, 1430):
        t = i * 0.7e-3
        srv.handle(rng.bytes(int(rng.integers(0, 120))), OTHER, t)
        if i % 2 == 0:
            srv.handle(P.command(seq, [float("nan")], nonce=nonce), PEER, t)
            seq += 1
        running_at.append((t, srv.plant.running))
    assert all(running == (t < 0.05) for t, running in running_at)
    assert srv.plant.status & P.Status.WATCHDOG and srv.stats.watchdog_stops == 1
    srv.plant.advance(1.0)
    travel = abs(srv.plant.x[2])
    assert 0.002 < travel < 0.02, travel  # 50 ms at 5 m/s^2 through the speed loop, then braking
    assert srv.stats.rejected_commands == 714 and srv.stats.commands == 1
    assert srv.stats.malformed + srv.stats.foreign + srv.stats.version_mismatch == 1429


def test_the_watchdog_stops_the_drive_at_its_deadline_in_plant_time(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal(watchdog=0.05))
    nonce = session(srv, cap)
    srv.handle(P.command(3, [2.0], nonce=nonce), PEER, 0.0)
    srv.tick(0.0499)
    assert srv.plant.running
    srv.tick(0.3)  # a late wake-up: the stop is still applied at 0.05 s
    assert not srv.plant.running and srv.stats.watchdog_stops == 1
    # ideal drive, u = 2 for 50 ms: dx = 0.1 m/s at the stop, then at most 10 m/s^2 of braking
    srv.plant.advance(0.3)
    assert srv.plant.x[3] == pytest.approx(0.0, abs=1e-9)
    assert srv.plant.x[2] == pytest.approx(0.5 * 2.0 * 0.05**2 + 0.1**2 / (2 * 10.0), rel=0.05)


class CountingLoop:
    """Wraps a plant's compiled loop: counts the steps integrated and the rows recorded."""

    def __init__(self, loop) -> None:
        self.loop, self.steps, self.recorded = loop, 0, 0

    def __call__(self, state, inputs, n_steps, *, record=True):
        self.steps += n_steps
        self.recorded += n_steps if record else 0
        return self.loop(state, inputs, n_steps, record=record)


def test_a_sample_after_a_day_idle_integrates_a_bounded_gap(system):
    """After a stop the rig integrated the whole idle gap one step at a time in Python (a day: 3.5e8
    steps, minutes, and a row of memory per step): now the braking and the free swing run for
    settle_time (10 s) in one compiled call, then the plant is held at rest."""
    import tracemalloc

    srv, cap = server(system, apparatus=ApparatusModel())
    nonce = session(srv, cap)
    srv.handle(P.command(3, [8.0], nonce=nonce), PEER, 0.0)
    srv.handle(P.stop(4, nonce=nonce), PEER, 0.1)  # the cart moving at about 0.8 m/s
    counting = CountingLoop(srv.plant._loop)
    srv.plant._loop = counting
    tracemalloc.start()
    srv.handle(P.stop(5, nonce=nonce), PEER, 86400.0)  # the peer repeats its STOP a day later
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    st = state_of(cap)
    assert st.status & P.Status.STOPPED and np.all(np.isfinite(st.x))
    settle = srv.apparatus.settle_time / srv.apparatus.max_step
    assert counting.steps <= settle + 1 and counting.recorded <= 20 and peak < 2 * 1024**2, (counting.steps, counting.recorded, peak)
    plant = srv.plant
    assert plant.held and plant.t == 86400.0 and plant.x[3] == 0.0 and plant.x[1] == 0.0  # at rest where it is
    assert st.x[1] == 0.0 and st.x[3] == 0.0  # the encoders' rates: nothing moves
    x_held = plant.x
    srv.handle(P.hello(6, 4, 1, 1000), PEER, 2 * 86400.0)  # a new session, a SAMPLE before RESET
    w = cap.last()
    before = counting.steps
    srv.handle(P.sample(7, nonce=w.nonce), PEER, 2 * 86400.0 + 1e-3)
    assert counting.steps == before and np.array_equal(plant.x, x_held)  # held: no integration at all
    srv.handle(P.reset(8, X0, nonce=w.nonce), PEER, 2 * 86400.0 + 2e-3)
    assert not plant.held and plant.running and np.array_equal(plant.x, X0)


def test_the_braking_and_the_swing_run_on_for_the_settle_time(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal(settle_time=2.0))
    nonce = session(srv, cap)
    srv.handle(P.command(3, [2.0], nonce=nonce), PEER, 0.0)
    srv.handle(P.stop(4, nonce=nonce), PEER, 0.05)
    srv.plant.advance(1.0)
    assert not srv.plant.held and srv.plant.x[3] == pytest.approx(0.0, abs=1e-9)  # braked to rest
    assert abs(srv.plant.x[1]) > 1e-3  # the pendulum still swings
    x_settle = (srv.plant.advance(2.05), srv.plant.x)[1]
    srv.plant.advance(500.0)
    assert srv.plant.held and np.array_equal(srv.plant.x[[0, 2]], x_settle[[0, 2]]) and srv.plant.x[1] == 0.0
    # the same braking as step by step: 0.5 a t^2 at u = 2 for 50 ms, then v^2 / (2 * 10 m/s^2)
    assert srv.plant.x[2] == pytest.approx(0.5 * 2.0 * 0.05**2 + 0.1**2 / (2 * 10.0), rel=0.05)


def test_nan_inf_out_of_range_and_misshapen_commands_count_as_no_command(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal(u_limit=30.0))
    nonce = session(srv, cap)
    srv.handle(P.command(3, [1.0], nonce=nonce), PEER, 0.01)
    for i, u in enumerate(([float("nan")], [float("inf")], [-31.0], [1e300], [1.0, 2.0])):
        srv.handle(P.command(4 + i, u, nonce=nonce), PEER, 0.02 + 0.005 * i)
        assert srv.plant.u.tolist() == [1.0]
        if i == 3:
            assert srv.stats.last_error == "COMMAND [1e+300] beyond the drive's limit |u| <= 30"
    assert srv.stats.rejected_commands == 5 and srv.stats.commands == 1
    assert srv.stats.last_error == "COMMAND with 2 inputs, the plant has 1"
    srv.tick(0.0599)
    assert srv.plant.running  # the last valid COMMAND at 0.01 s feeds the watchdog, nothing after it
    srv.tick(0.0601)
    assert not srv.plant.running and srv.plant.status & P.Status.WATCHDOG
    srv.handle(P.command(10, [30.0], nonce=nonce), PEER, 0.07)  # at the limit: accepted, but stopped
    assert srv.stats.commands == 2 and srv.plant.u.tolist() == [0.0]


def test_u_applied_is_zero_after_a_stop(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal())
    nonce = session(srv, cap)
    srv.handle(P.command(3, [3.0], nonce=nonce), PEER, 0.001)
    srv.handle(P.sample(4, nonce=nonce), PEER, 0.002)
    assert state_of(cap).u_applied.tolist() == [3.0]
    srv.handle(P.sample(5, nonce=nonce), PEER, 0.2)  # after the watchdog
    st = state_of(cap)
    assert st.status & P.Status.WATCHDOG and st.u_applied.tolist() == [0.0]
    nonce = session(srv, cap, t=0.3, seq=6)
    srv.handle(P.command(8, [3.0], nonce=nonce), PEER, 0.301)
    srv.handle(P.stop(9, nonce=nonce), PEER, 0.302)
    st = state_of(cap)
    assert st.status & P.Status.STOPPED and st.u_applied.tolist() == [0.0]


def test_serve_runs_the_watchdog_and_its_duration_on_the_clock_whatever_arrives(system):
    """serve() on a socket that never times out (garbage every 0.7 ms): the watchdog still fires at
    50 ms and serve returns at its duration, both measured on the clock it was given."""
    now = [0.0]

    class Flood(Capture):
        def __init__(self) -> None:
            super().__init__()
            self.script = [lambda: P.hello(1, 4, 1, 1000), lambda: P.reset(2, X0, nonce=self.nonce), lambda: P.command(3, [5.0], nonce=self.nonce)]

        @property
        def nonce(self) -> int:
            return P.decode([d for d, _ in self.sent][0]).nonce

        def recvfrom_into(self, buf):
            now[0] += 0.7e-3
            if self.script:
                data, addr = self.script.pop(0)(), PEER
            else:
                data, addr = b"\xff" * 48, OTHER
            buf[: len(data)] = data
            return len(data), addr

    cap = Flood()
    srv = RigServer(system, transport=cap, clock=lambda: now[0], apparatus=ApparatusModel())
    stopped_at = []
    orig = srv.plant.stop

    def stop(watchdog=False):
        stopped_at.append((now[0], watchdog))
        orig(watchdog)

    srv.plant.stop = stop
    stats = srv.serve(duration=0.5)
    assert 0.5 <= now[0] < 0.502
    assert stats.watchdog_stops == 1 and [w for _, w in stopped_at if w] == [True]
    assert [t for t, w in stopped_at if w][0] == pytest.approx(0.05 + 3 * 0.7e-3, abs=0.75e-3)
    assert stats.malformed > 700


@pytest.mark.parametrize("duration", [float("nan"), float("inf"), 0.0, -1.0])
def test_serve_refuses_a_duration_that_never_ends(system, duration):
    srv, _ = server(system)
    with pytest.raises(ConfigError, match="duration must be a finite number > 0"):
        srv.serve(duration=duration)


@pytest.mark.parametrize("name", ["watchdog", "max_step", "stop_deceleration", "derivative_window", "u_limit", "track"])
@pytest.mark.parametrize("value", [float("inf"), float("nan"), 0.0, -1.0])
def test_apparatus_limits_must_be_finite_and_positive(name, value):
    with pytest.raises(ConfigError, match=f"{name} must be a finite number > 0"):
        ApparatusModel(**{name: value})


def test_fault_plan_checks_and_corrupt_every_zero_means_never(system):
    with pytest.raises(ConfigError, match="corrupt_every must be a whole number >= 0"):
        FaultPlan(corrupt_every=-1)
    with pytest.raises(ConfigError, match="drop_replies"):
        FaultPlan(drop_replies=(float("nan"), 1.0))
    with pytest.raises(ConfigError, match="drop_replies"):
        FaultPlan(drop_replies=(0.5, 0.2))
    for k, expected in ((0, 0), (3, 2 * 4)):  # replies: the RESET's STATE and 12 SAMPLEs
        srv, cap = server(system, faults=FaultPlan(corrupt_every=k))
        nonce = session(srv, cap)
        for i in range(12):
            srv.handle(P.sample(3 + i, nonce=nonce), PEER, 0.001 * (i + 1))
        assert srv.stats.corrupted_sent == expected
        bad = 0
        for data, _ in cap.sent:
            try:
                P.decode(data)
            except P.ProtocolError:
                bad += 1
        assert bad == expected


def test_service_times_are_kept_in_bounded_memory():
    stats = RigStats()
    for i in range(SERVICE_WINDOW + 500):
        stats.add_service(1e-6 * (i % 100))
    stats.add_service(5e-3)
    assert len(stats.service) == SERVICE_WINDOW and stats.service_count == SERVICE_WINDOW + 501
    d = stats.as_dict()["service_us"]
    assert d["max"] == pytest.approx(5000.0) and d["n"] == SERVICE_WINDOW + 501
    assert d["p50"] == pytest.approx(49.5, abs=1.0)


def test_session_timeout_must_exceed_the_watchdog(system):
    with pytest.raises(ConfigError, match="must exceed the watchdog"):
        server(system, apparatus=ApparatusModel(watchdog=0.5), session_timeout=0.2)


# ------------------------------------------------------------------------------------- sessions
def test_a_second_hello_is_refused_while_a_session_is_live(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal())
    nonce = session(srv, cap)
    srv.handle(P.command(3, [1.0], nonce=nonce), PEER, 0.001)
    srv.handle(P.hello(1, 4, 1, 1000), OTHER, 0.002)
    err = cap.last(to=OTHER)
    assert err.type == P.MsgType.ERROR and P.decode_message(err) == P.ErrorCode.BUSY and err.nonce == 0
    assert srv.stats.refused == 1 and srv.peer == PEER
    # the other process cannot drive or stop the cart, even with the session's nonce
    srv.handle(P.command(50, [9.0], nonce=nonce), OTHER, 0.003)
    srv.handle(P.stop(51, nonce=nonce), OTHER, 0.004)
    assert srv.plant.u.tolist() == [1.0] and srv.plant.running
    assert P.decode_message(cap.last(to=OTHER)) == P.ErrorCode.NOT_READY and srv.stats.foreign == 2
    # the peer's STOP ends the session; then the other process may open one, with a new nonce
    srv.handle(P.stop(4, nonce=nonce), PEER, 0.005)
    assert not srv.plant.running and srv.peer is None
    srv.handle(P.hello(2, 4, 1, 1000), OTHER, 0.006)
    w = cap.last(to=OTHER)
    assert w.type == P.MsgType.WELCOME and w.nonce not in (0, nonce) and srv.peer == OTHER


def test_the_peers_stop_is_accepted_whatever_its_nonce_or_sequence_number(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal())
    nonce = session(srv, cap)
    srv.handle(P.command(30, [1.0], nonce=nonce), PEER, 0.001)
    srv.handle(P.stop(1, P.StopReason.USER, nonce=nonce ^ 1), PEER, 0.002)  # old seq, wrong nonce
    assert not srv.plant.running and state_of(cap).status & P.Status.STOPPED
    n_sent = len(cap.sent)
    srv.handle(P.stop(2, nonce=nonce), PEER, 0.003)  # a repeated STOP after the session ended
    assert len(cap.sent) == n_sent + 1 and state_of(cap).status & P.Status.STOPPED and cap.last().nonce == nonce


def test_wrong_nonces_replays_and_reordering_are_dropped_and_counted(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal())
    nonce = session(srv, cap)  # HELLO seq 1, RESET seq 2
    srv.handle(P.command(3, [7.0], nonce=nonce ^ 0xFF), PEER, 0.001)
    srv.handle(P.command(3, [7.0], nonce=0), PEER, 0.001)
    assert srv.stats.bad_nonce == 2 and srv.plant.u.tolist() == [0.0]
    srv.handle(P.command(10, [1.0], nonce=nonce), PEER, 0.002)
    srv.handle(P.command(10, [2.0], nonce=nonce), PEER, 0.003)  # the same seq again
    srv.handle(P.command(9, [3.0], nonce=nonce), PEER, 0.004)  # an older one, arriving late
    n_sent = len(cap.sent)
    srv.handle(P.sample(5, nonce=nonce), PEER, 0.005)  # an old SAMPLE: no answer
    srv.handle(P.reset(2, X0, nonce=nonce), PEER, 0.006)  # a replayed RESET: no effect
    assert srv.stats.replayed == 4 and len(cap.sent) == n_sent
    assert srv.plant.u.tolist() == [1.0] and srv.stats.commands == 1
    srv.handle(P.command(11, [4.0], nonce=nonce), PEER, 0.007)
    assert srv.plant.u.tolist() == [4.0]


def test_a_repeated_hello_of_the_peer_gets_the_same_session(system):
    srv, cap = server(system)
    srv.handle(P.hello(1, 4, 1, 1000), PEER, 0.0)
    first = cap.last()
    srv.handle(P.hello(2, 4, 1, 1000), PEER, 0.1)  # its WELCOME was lost
    again = cap.last()
    assert again.type == P.MsgType.WELCOME and again.nonce == first.nonce and again.ack == 2
    n_sent = len(cap.sent)
    srv.handle(P.hello(2, 4, 1, 1000), PEER, 0.2)  # a replay of that HELLO
    assert len(cap.sent) == n_sent and srv.stats.replayed == 1 and srv.stats.sessions == 1


def test_a_silent_session_ends_and_frees_the_rig(system):
    srv, cap = server(system, apparatus=ApparatusModel.ideal(), session_timeout=0.5)
    nonce = session(srv, cap, t=1.0)
    srv.handle(P.command(3, [1.0], nonce=nonce), PEER, 1.01)
    srv.tick(1.4)
    assert srv.peer == PEER and not srv.plant.running  # the watchdog first
    srv.tick(1.52)
    assert srv.peer is None and srv.stats.sessions_expired == 1
    srv.handle(P.hello(1, 4, 1, 1000), OTHER, 1.6)
    assert cap.last(to=OTHER).type == P.MsgType.WELCOME


def test_requests_outside_a_session_are_refused(system):
    srv, cap = server(system)
    for i, make in enumerate((lambda s: P.sample(s), lambda s: P.reset(s, X0), lambda s: P.command(s, [1.0]), lambda s: P.stop(s))):
        srv.handle(make(i + 1), PEER, 0.0)
        assert P.decode_message(cap.last()) == P.ErrorCode.NOT_READY
    srv.handle(P.hello(9, 3, 1, 1000), PEER, 0.0)
    assert P.decode_message(cap.last()) == P.ErrorCode.DIMENSION and srv.peer is None
    srv.handle(P.state(1, 0, 1, [0.0] * 4), PEER, 0.0)  # a rig -> controller message
    assert srv.stats.malformed == 1 and srv.stats.foreign == 4


def test_a_version_1_controller_gets_a_clear_version_error(system):
    srv, cap = server(system)
    payload = struct.pack("<HHI", 4, 1, 1000)
    head = struct.pack("<4sBBHIIQHH", b"SWRG", 1, 1, 0, 7, 0, 0, len(payload), 0)
    srv.handle(head + payload + struct.pack("<I", zlib.crc32(head + payload)), PEER, 0.0)
    reply = cap.sent[-1][0]
    # decoded as a version-1 controller decodes: header of 28 bytes, type 8 = ERROR, code 1 = VERSION
    magic, version, mtype, _f, _seq, ack, _t, plen, _r = struct.unpack_from("<4sBBHIIQHH", reply)
    assert (magic, version, mtype, ack, plen) == (b"SWRG", 1, 8, 7, 4) and struct.unpack_from("<H", reply, 28)[0] == 1
    assert srv.stats.version_mismatch == 1 and srv.peer is None


# ------------------------------------------------------------------------------------- authentication
def test_a_keyed_rig_accepts_only_authenticated_datagrams(system):
    srv, cap = server(system, key=KEY, apparatus=ApparatusModel.ideal())
    srv.handle(P.hello(1, 4, 1, 1000), PEER, 0.0)  # no MAC
    err = P.decode(cap.sent[-1][0])  # unsigned, so that a controller without the key reads why
    assert err.type == P.MsgType.ERROR and P.decode_message(err) == P.ErrorCode.AUTH and err.ack == 1
    srv.handle(P.hello(2, 4, 1, 1000, key=b"another key of 32 bytes........."), PEER, 0.0)
    assert P.decode_message(P.decode(cap.sent[-1][0])) == P.ErrorCode.AUTH
    assert srv.stats.unauthenticated == 2 and srv.peer is None
    nonce = session(srv, cap, key=KEY, seq=3)
    with pytest.raises(P.AuthError):
        P.decode(cap.sent[-1][0])  # the rig signs its answers
    srv.handle(P.command(5, [2.0], nonce=nonce, key=KEY), PEER, 0.001)
    assert srv.plant.u.tolist() == [2.0]
    for forged in (P.command(6, [9.0], nonce=nonce), P.command(7, [9.0], nonce=nonce, key=b"k" * 32), P.stop(8, nonce=nonce)):
        srv.handle(forged, PEER, 0.002)
    assert srv.plant.u.tolist() == [2.0] and srv.plant.running and srv.stats.unauthenticated == 5
    srv.handle(P.stop(9, nonce=nonce, key=KEY), PEER, 0.003)
    assert not srv.plant.running


def test_an_unkeyed_rig_refuses_a_keyed_hello(system):
    srv, cap = server(system)
    srv.handle(P.hello(1, 4, 1, 1000, key=KEY), PEER, 0.0)
    assert P.decode_message(P.decode(cap.sent[-1][0])) == P.ErrorCode.AUTH and srv.peer is None


class WallClock:
    """The rig's wall clock (seconds since 1970), moved by the test."""

    def __init__(self, t: float = 1.7e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def keyed_hello(seq, clock, **kw):
    return P.hello(seq, 4, 1, 1000, key=KEY, wall=int(clock.t * 1e6), **kw)


def test_a_replayed_hello_opens_no_session(system):
    """On a keyed link an eavesdropper replayed a captured HELLO from its own port: the rig opened a
    session for it (and the controller got BUSY). A HELLO is now fresh or dropped."""
    wall = WallClock()
    srv, cap = server(system, key=KEY, apparatus=ApparatusModel.ideal(), wall_clock=wall)
    captured = keyed_hello(1, wall)
    srv.handle(captured, PEER, 0.0)
    welcome = cap.last(KEY)
    assert welcome.type == P.MsgType.WELCOME and P.decode_message(welcome).client_nonce == P.decode_message(P.decode(captured, KEY)).client_nonce
    srv.handle(P.stop(2, nonce=welcome.nonce, key=KEY), PEER, 0.01)
    assert srv.peer is None
    sent = len(cap.sent)
    wall.t += 5.0
    for t, addr in ((0.02, OTHER), (0.03, PEER), (0.04, OTHER)):  # from the attacker's port, and in the peer's name
        srv.handle(captured, addr, t)
    assert srv.peer is None and len(cap.sent) == sent  # no session, not even an answer
    assert srv.stats.replayed == 3 and srv.stats.sessions == 1 and "replays the client nonce" in srv.stats.last_error
    srv.handle(keyed_hello(3, wall), PEER, 0.05)  # the controller's next HELLO is fresh: a new session
    assert cap.last(KEY).type == P.MsgType.WELCOME and srv.peer == PEER and srv.stats.sessions == 2


def test_a_hello_of_another_time_or_without_freshness_gets_error_stale(system):
    wall = WallClock()
    srv, cap = server(system, key=KEY, apparatus=ApparatusModel.ideal(), wall_clock=wall)
    for seq, skew in ((1, P.HELLO_WINDOW + 1.0), (2, -P.HELLO_WINDOW - 1.0)):
        srv.handle(P.hello(seq, 4, 1, 1000, key=KEY, wall=int((wall.t + skew) * 1e6)), PEER, 0.0)
        err = cap.last(KEY)
        assert err.type == P.MsgType.ERROR and P.decode_message(err) == P.ErrorCode.STALE and err.ack == seq
    assert "from the rig's clock (window 30 s)" in srv.stats.last_error
    stale_free = P.encode(P.MsgType.HELLO, 3, struct.pack("<HHI", 4, 1, 1000), key=KEY)  # signed, but no nonce and time
    srv.handle(stale_free, PEER, 0.0)
    assert P.decode_message(cap.last(KEY)) == P.ErrorCode.STALE and srv.peer is None and srv.stats.refused == 3
    srv.handle(P.hello(4, 4, 1, 1000, key=KEY, wall=int((wall.t + P.HELLO_WINDOW - 1.0) * 1e6)), PEER, 0.0)  # within the window
    assert cap.last(KEY).type == P.MsgType.WELCOME


def test_the_remembered_hellos_are_bounded_in_time_and_number(system, monkeypatch):
    import swingup.rig.server as server_module

    wall = WallClock()
    srv, cap = server(system, key=KEY, apparatus=ApparatusModel.ideal(), wall_clock=wall)
    first = keyed_hello(1, wall)
    srv.handle(first, PEER, 0.0)
    srv.handle(P.stop(2, nonce=cap.last(KEY).nonce, key=KEY), PEER, 0.0)
    wall.t += 2 * P.HELLO_WINDOW + 1.0  # forgotten now: its time, far outside the window, refuses it instead
    srv.handle(first, OTHER, 0.1)
    assert P.decode_message(cap.last(KEY, to=OTHER)) == P.ErrorCode.STALE and srv.peer is None
    assert len(srv._hellos) == 0
    monkeypatch.setattr(server_module, "MAX_HELLO_NONCES", 3)
    for seq in range(3, 6):  # three fresh HELLOs of a busy key holder: remembered (the later ones get BUSY)
        srv.handle(keyed_hello(seq, wall), PEER if seq == 3 else OTHER, 0.2)
    assert len(srv._hellos) == 3
    srv.handle(keyed_hello(6, wall), OTHER, 0.2)
    assert srv.stats.last_error == "3 HELLOs in the last 60 s; refusing more" and len(srv._hellos) == 3


def test_a_short_key_is_refused(system):
    with pytest.raises(ConfigError, match="at least 16"):
        server(system, key=b"short")


# ------------------------------------------------------------------------------------- fuzz
def _mutate(data: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    b = bytearray(data)
    for kind, pos, val in ops:
        if kind == 0 and b:
            b[pos % len(b)] ^= 1 + val % 255
        elif kind == 1:
            b = b[: pos % (len(b) + 1)]
        elif kind == 2:
            b[pos % (len(b) + 1) : pos % (len(b) + 1)] = bytes([val % 256]) * (1 + val % 7)
        elif kind == 3 and len(b) > 8:  # keep the frame's CRC valid over the change
            end = len(b) - (P.MAC_SIZE if b[6] & P.FLAG_MAC else 0)
            if end >= 40:
                b[pos % (end - 4)] ^= 1 + val % 255
                b[end - 4 : end] = struct.pack("<I", zlib.crc32(bytes(b[: end - 4])))
    return bytes(b)


class _Fuzzed:
    """One keyed rig with a live session whose command is 7.0, shared by the examples."""

    def __init__(self, system) -> None:
        self.srv, self.cap = server(system, key=KEY, apparatus=ApparatusModel.ideal(watchdog=0.5), session_timeout=1.0)
        self.nonce = session(self.srv, self.cap, key=KEY)
        self.srv.handle(P.command(3, [7.0], nonce=self.nonce, key=KEY), PEER, 0.0)
        self.seq = 3
        n = self.nonce
        self.valid = [
            P.command(100, [1.0], nonce=n, key=KEY),
            P.stop(100, nonce=n, key=KEY),
            P.reset(100, X0, nonce=n, key=KEY),
            P.sample(100, nonce=n, key=KEY),
            P.hello(100, 4, 1, 1000, key=KEY),
            P.command(100, [1.0], nonce=n),
            P.stop(100, nonce=n),
        ]


@pytest.fixture(scope="module")
def fuzzed(system):
    return _Fuzzed(system)


@settings(max_examples=400, derandomize=True, deadline=None)
@given(
    which=st.integers(0, 6),
    ops=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2000), st.integers(0, 10_000)), min_size=1, max_size=4),
    junk=st.binary(max_size=200),
    from_peer=st.booleans(),
)
def test_fuzz_no_datagram_but_an_authenticated_command_of_the_peer_changes_the_drive(fuzzed, which, ops, junk, from_peer):
    srv = fuzzed.srv
    addr = PEER if from_peer else OTHER
    for data in (junk, _mutate(fuzzed.valid[which], ops)):
        if data == fuzzed.valid[which]:
            continue
        srv.handle(data, addr, 0.001)  # never raises
        assert srv.plant.u.tolist() == [7.0] and srv.plant.running and srv.peer == PEER
    # and the session still works: a valid COMMAND of the peer is applied
    fuzzed.seq += 1
    srv.handle(P.command(fuzzed.seq, [7.0], nonce=fuzzed.nonce, key=KEY), PEER, 0.001)
    assert srv.stats.commands == 1 + (fuzzed.seq - 3)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(
    junk=st.binary(max_size=300),
    mtype=st.integers(0, 255),
    payload=st.binary(max_size=100),
    nonce=st.integers(0, 2**64 - 1),
    seq=st.integers(0, 2**32 - 1),
    from_peer=st.booleans(),
)
def test_fuzz_an_unkeyed_rig_takes_commands_only_from_its_session(system, junk, mtype, payload, nonce, seq, from_peer):
    """Random bytes, and well-framed datagrams of any type, content, nonce and sequence number: only
    a STOP of the session's peer changes the drive (it stops it); a COMMAND would need the nonce."""
    srv, cap = server(system, apparatus=ApparatusModel.ideal())
    good = session(srv, cap)
    srv.handle(P.command(3, [7.0], nonce=good), PEER, 0.0)
    addr = PEER if from_peer else OTHER
    srv.handle(junk, addr, 0.001)
    srv.handle(P.encode(mtype, seq, payload, nonce=nonce if nonce != good else nonce ^ 1), addr, 0.001)
    stopped = from_peer and mtype == P.MsgType.STOP and len(payload) == 4
    assert srv.plant.running is not stopped
    assert srv.plant.u.tolist() == ([0.0] if stopped else [7.0])
