"""The real-time loop in simulated time: the client and the rig joined by a simulated network.

The swing-up over the protocol, the hold bound, the stalls, the watchdog seen from the controller,
the command limits and the sanity envelope, authentication and a busy rig: all exactly repeatable,
whatever the machine's load (no wall clock anywhere; see rig_sim.py).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from rig_sim import OTHER_ADDR, sim_client, sim_pair
from swingup.control import TwoDofController
from swingup.errors import ConfigError
from swingup.models import StateInfo, paper_pendulum
from swingup.rig import ApparatusModel, CommandGuard, FaultPlan, LoopOptions, RigLinkError, Safety
from swingup.rig import protocol as P

KEY = b"0123456789abcdef0123456789abcdef"


def _run(paper, clock, net, controller=None, **kw):
    names = dict(states=paper.system.states, input_names=paper.system.input_names, track=paper.case.track)
    client_kw = {k: kw.pop(k) for k in ("options", "key") if k in kw}
    with sim_client(clock, net, **client_kw) as client:
        return client.run(controller or paper.controller(), **names, **kw)


def test_the_design_swings_up_over_the_protocol_in_simulated_time(paper):
    """As `swingup realtime paper` runs it: commands clipped to the case's 25 m/s^2, the track as
    the envelope, the paper's rig (speed loop, encoders)."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    res = _run(paper, clock, net, t_end=paper.case.t_end, safety=Safety(u_max=25.0, track=0.52, max_speed=5.0, max_rate=100.0))
    assert res.completed and res.stop_reason == "finished", res.stop_reason
    assert res.success, res.summary()["metrics"]
    c = res.counters
    assert c["ticks"] == 4001 and c["missed"] == c["malformed"] == c["overruns"] == c["late"] == 0
    assert srv.stats.samples == srv.stats.commands == 4001 and srv.stats.malformed == 0
    assert res.fresh.all() and np.allclose(np.diff(res.t), 1e-3, rtol=0, atol=2e-6)
    assert res.rig_info["final_status"] & P.Status.STOPPED and srv.peer is None  # the STOP ended the session
    assert np.all(np.abs(res.u) <= 25.0) and c["clipped"] > 0  # the encoder-based rates kick the law beyond the bound


def test_a_run_that_ends_before_the_horizon_is_not_a_swing_up(paper):
    """`--t-end 0.001` was reported as a success: the pendulum hangs, as the reference does at 1 ms."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    res = _run(paper, clock, net, t_end=0.001)
    assert res.completed and not res.success
    assert re.fullmatch(r"not a swing-up: the run ended at t = 0\.00\d+ s, before the end of the horizon \(T = 2 s\)", res.failure()), res.failure()
    assert res.summary()["failure"] == res.failure() and res.summary()["horizon"] == 2.0
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    res = _run(paper, clock, net, t_end=2.0)  # to the horizon, but its last 0.5 s are the swing, not balancing
    assert res.completed and not res.success and res.failure().startswith("over the last 0.5 s: phi1 ")


def test_lost_replies_hold_the_command_then_stop_safely(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), faults=FaultPlan(drop_replies=(0.3, 10.0)))
    res = _run(paper, clock, net, t_end=1.0, options=LoopOptions(spin=0.0, hold_limit=15))
    assert res.stopped_early and "hold limit 15 = 15 ms" in res.stop_reason and res.stop_reason.startswith("safe stop")
    assert res.counters["max_hold"] == 16 and srv.stats.dropped == 16
    last_fresh = int(np.nonzero(res.fresh)[0][-1])
    assert res.t[last_fresh] == pytest.approx(0.3, abs=1.5e-3)
    assert not res.fresh[last_fresh + 1 :].any()
    assert np.all(res.u[last_fresh + 1 : -1] == res.u[last_fresh])  # held: the last computed command
    assert res.t[-1] - res.t[last_fresh] == pytest.approx(0.016, abs=1e-5)  # the 16th miss stops
    assert res.u[-1, 0] == 0.0
    assert not srv.plant.running and srv.plant.u.tolist() == [0.0] and res.rig_info["final_status"] & P.Status.STOPPED


def test_a_short_outage_and_corrupt_packets_are_ridden_through(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), faults=FaultPlan(drop_replies=(0.2, 0.21), corrupt_every=50))
    res = _run(paper, clock, net, t_end=0.5)
    assert res.completed, res.stop_reason
    assert srv.stats.dropped == 10 and res.counters["missed"] == 10 and res.counters["max_hold"] == 10
    replies = 1 + (srv.stats.samples - srv.stats.dropped) + 1  # RESET, the SAMPLEs answered, STOP
    assert res.counters["malformed"] == srv.stats.corrupted_sent == 2 * (replies // 50)
    assert (~res.fresh).sum() == 10


def test_a_stalled_controller_counts_the_skipped_periods_toward_the_hold_bound(paper):
    """A controller that stalls for 30 ms leaves the rig holding its command for 30 periods: the
    loop counts them, and stops safely instead of resuming past the 20 ms bound."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    stalled: list[float] = []

    class Stalling(TwoDofController):
        def __call__(self, t, x):
            if t > 0.2 and not stalled:
                stalled.append(t)
                clock.sleep(0.03)
            return super().__call__(t, x)

    ctrl = paper.controller()
    slow = Stalling(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl) if f.init})
    res = _run(paper, clock, net, controller=slow, t_end=0.6)
    assert res.stopped_early and "hold limit 20" in res.stop_reason and "fell 30 periods behind" in res.stop_reason, res.stop_reason
    assert res.counters["skipped"] == 30 and res.counters["max_hold"] == 30
    assert res.u[-1, 0] == 0.0 and stalled[0] + 0.03 <= res.t[-1] < stalled[0] + 0.031


def test_a_stall_longer_than_the_rigs_watchdog_meets_both_bounds(paper):
    """A stall of 80 ms (> the 50 ms watchdog) with the longest hold bound the rig allows (49 ms):
    the rig has stopped the drive on its own, and the loop stops on its bound when it wakes."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    stalled: list[float] = []

    class Stalling(TwoDofController):
        def __call__(self, t, x):
            if t > 0.2 and not stalled:
                stalled.append(t)
                clock.sleep(0.08)
            return super().__call__(t, x)

    ctrl = paper.controller()
    slow = Stalling(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl) if f.init})
    res = _run(paper, clock, net, controller=slow, t_end=0.6, options=LoopOptions(spin=0.0, hold_limit=49))
    assert res.stopped_early and "hold limit 49" in res.stop_reason and "fell 80 periods behind" in res.stop_reason, res.stop_reason
    assert srv.stats.watchdog_stops == 1 and res.u[-1, 0] == 0.0


@pytest.mark.parametrize("hold_limit", [50, 200, 10**9])
def test_a_hold_bound_the_rigs_watchdog_would_not_end_is_refused_before_the_drive_moves(paper, hold_limit):
    """Held commands are sent again and feed the rig's watchdog: a bound of 200 ms against a 50 ms
    watchdog let the cart run blind for 200 ms (and 1e9 periods forever)."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    hold = re.escape(f"{hold_limit:g}")
    refusal = rf"the hold limit of {hold_limit} periods \({hold} ms\) is not below the rig's watchdog \(50 ms\).*at most 49 periods"
    with pytest.raises(ConfigError, match=refusal + r" \(--hold-limit\)"):
        _run(paper, clock, net, t_end=0.5, options=LoopOptions(spin=0.0, hold_limit=hold_limit))
    net.run_until(clock.t + 0.01)
    assert srv.stats.sessions == 1 and srv.peer is None  # the session ended at once with a STOP
    assert not srv.plant.started  # no RESET: the drive never moved


def test_a_long_outage_ends_in_a_safe_stop_and_a_watchdog_stop(paper):
    """The link goes silent both ways at 0.3 s: the loop holds 20 periods, then stops safely (its STOP
    is lost too), and the rig, hearing no more commands, stops the drive 50 ms after the last one."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    down = (100.0 + 0.3, 100.0 + 60.0)  # the simulated clock starts at 100 s
    to_rig, to_client = net.sendto, net.rig_side.sendto

    def lossy_to_rig(data, address):
        return len(data) if down[0] <= clock.t < down[1] else to_rig(data, address)

    def lossy_to_client(data, address):
        return len(data) if down[0] <= net.now < down[1] else to_client(data, address)

    net.sendto, net.rig_side.sendto = lossy_to_rig, lossy_to_client
    res = _run(paper, clock, net, t_end=1.0)
    assert res.stopped_early and res.stop_reason.startswith("safe stop: no fresh state for 21 periods (hold limit 20 = 20 ms)")
    last_command = srv._session.last_command if srv.peer is not None else None
    net.run_until(clock.t + 2.0)  # the rig alone, on its clock
    assert srv.stats.watchdog_stops == 1 and srv.plant.status & P.Status.WATCHDOG and not srv.plant.running
    assert srv.stats.sessions_expired == 1 and srv.peer is None  # the silent session ended too
    assert last_command is not None and last_command < down[0] + 1e-3
    assert srv.plant.u.tolist() == [0.0] and abs(srv.plant.x[3]) < 1e-6  # the cart braked to rest


def test_a_session_the_rig_ended_is_a_safe_stop(paper):
    """A rig that ended the session under the loop (here a STOP in the peer's name at 0.2 s, which it
    always obeys) answers the next SAMPLE with ERROR NOT_READY, and the loop stops instead of holding."""
    from rig_sim import CLIENT

    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    net.inject(clock.t + 0.2, P.stop(1, P.StopReason.USER), CLIENT)
    res = _run(paper, clock, net, t_end=2.0)
    assert res.stop_reason == "safe stop: the rig answered the SAMPLE with ERROR NOT_READY"
    assert 0.19 < res.t[-1] < 0.21 and not srv.plant.running and srv.peer is None


class _Absurd:
    """Wraps a rig plant: from ``t_bad`` on it reports the cart at x = 1e300 (a finite, absurd state)."""

    def __init__(self, srv, t_bad: float) -> None:
        self.measure = srv.plant.measure
        self.t_reset: float | None = None
        self.t_bad = t_bad
        self.commands: list[float] = []
        cmd = srv.plant.command
        srv.plant.measure = self
        srv.plant.command = lambda u: (self.commands.append(float(u[0])), cmd(u))

    def __call__(self, t):
        y = self.measure(t)
        if self.t_reset is None:  # the first measurement answers the RESET
            self.t_reset = t
        if t - self.t_reset >= self.t_bad:
            y = y.copy()
            y[2] = 1e300
        return y


def test_an_absurd_state_is_a_safe_stop_not_a_finished_run(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    rig = _Absurd(srv, 0.1)
    res = _run(paper, clock, net, t_end=0.5)
    assert res.stopped_early and not res.completed and not res.success
    assert res.stop_reason == "safe stop: x = 1e+300 m is at or beyond the track end 0.52 m"
    assert res.t[-1] == pytest.approx(0.1, abs=1.5e-3) and res.u[-1, 0] == 0.0
    assert max(map(abs, rig.commands)) < 25.0  # nothing absurd reached the drive


def test_without_a_track_the_command_is_still_clipped_to_u_max(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    rig = _Absurd(srv, 0.1)
    res = _run(paper, clock, net, t_end=0.3, safety=Safety(u_max=25.0))
    assert max(map(abs, rig.commands)) == 25.0 and res.counters["clipped"] >= 199
    assert np.all(np.abs(res.u) <= 25.0)


def test_commands_are_clipped_and_rate_limited(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    x0 = paper.controller().x_ref[0] + np.array([0.3, 0.0, 0.05, 0.0])  # a large initial error
    res = _run(paper, clock, net, t_end=0.3, x0=x0, safety=Safety(u_max=5.0, du_max=2000.0, track=0.52))
    assert np.all(np.abs(res.u) <= 5.0) and np.all(np.abs(np.diff(res.u[:-1, 0])) <= 2.0 + 1e-12)
    assert abs(res.u[0, 0]) <= 2.0 + 1e-12  # the first step from the rig's 0
    assert res.counters["clipped"] > 0 and res.safety.u_max == (5.0,)


def test_a_keyed_link_runs_and_a_wrong_or_missing_key_is_told(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), key=KEY)
    res = _run(paper, clock, net, t_end=0.2, key=KEY)
    assert res.completed and res.counters["unauthenticated"] == 0 and res.rig_info["authenticated"] is True
    assert srv.stats.unauthenticated == 0 and srv.stats.commands == res.counters["ticks"]
    for key in (None, b"another key of 32 bytes........."):
        clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), key=KEY)
        with pytest.raises(RigLinkError, match="refused the HELLO: AUTH .*same --key-file"):
            _run(paper, clock, net, t_end=0.2, key=key)
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())  # a rig without a key
    with pytest.raises(RigLinkError, match="AUTH"):
        _run(paper, clock, net, t_end=0.2, key=KEY)


def test_a_keyed_handshake_is_fresh_both_ways(paper, monkeypatch):
    """The controller's HELLO carries a fresh nonce and its wall clock; a rig whose clock is 100 s
    off says STALE (told as a clock problem), and a WELCOME that does not echo the nonce is refused."""
    import time

    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), key=KEY, wall_clock=lambda: time.time() + 100.0)
    with pytest.raises(RigLinkError, match=r"refused the HELLO: STALE \(the clocks of the two machines differ by more than 30 s"):
        _run(paper, clock, net, t_end=0.2, key=KEY)
    assert srv.stats.refused == 1 and srv.peer is None
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel(), key=KEY)
    real = P.welcome
    monkeypatch.setattr(P, "welcome", lambda *a, **k: real(*a, **{**k, "client_nonce": 12345}))
    with pytest.raises(RigLinkError, match="does not echo this controller's HELLO"):
        _run(paper, clock, net, t_end=0.2, key=KEY)
    net.run_until(clock.t + 0.01)
    assert not srv.plant.started and srv.peer is None  # no RESET, and the session the rig opened ended


def test_a_busy_rig_is_waited_out_then_told(paper):
    """Another controller opened a session and went silent: the handshake retries until the rig
    ends that session (1 s of silence), or says the rig is busy."""
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())
    net.inject(clock.t, P.hello(1, 4, 1, 1000), OTHER_ADDR)
    net.run_until(clock.t + 1e-3)
    assert srv.peer == OTHER_ADDR
    with pytest.raises(RigLinkError, match="busy with another controller"):
        _run(paper, clock, net, t_end=0.1, options=LoopOptions(spin=0.0, handshake_retries=1))
    res = _run(paper, clock, net, t_end=0.1, options=LoopOptions(spin=0.0, handshake_retries=4, handshake_timeout=0.5))
    assert res.completed and srv.stats.refused >= 2 and srv.stats.sessions_expired == 1


def test_an_interrupted_run_stops_the_drive(paper):
    clock, net, srv = sim_pair(paper.system, apparatus=ApparatusModel())

    class Interrupting(TwoDofController):
        def __call__(self, t, x):
            if t > 0.1:
                raise KeyboardInterrupt
            return super().__call__(t, x)

    ctrl = paper.controller()
    bad = Interrupting(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl) if f.init})
    with pytest.raises(KeyboardInterrupt):
        _run(paper, clock, net, controller=bad, t_end=0.5)
    assert not srv.plant.running and srv.peer is None


def test_the_run_length_must_be_finite(paper):
    clock, net, srv = sim_pair(paper.system)
    for t_end in (float("inf"), float("nan"), 0.0):
        with pytest.raises(ConfigError, match="t_end must be a finite number > 0"):
            _run(paper, clock, net, t_end=t_end)
    assert srv.stats.received == 0  # refused before any datagram


def test_a_run_longer_than_a_session_or_the_memory_limit_is_refused_before_the_session(paper):
    """`--t-end 1e300` was an internal error (np.full of 1e303 ticks); 1e5 s would allocate 8 GiB of traces."""
    from swingup import resource_limits
    from swingup.errors import ResourceLimitError
    from swingup.rig import check_run_length

    clock, net, srv = sim_pair(paper.system)
    with pytest.raises(ConfigError, match=r"t_end = 1e\+300 s is 1e\+303 periods of 1 ms, more than one session can last"):
        _run(paper, clock, net, t_end=1e300)
    traces = r"the real-time run's traces \(t_end = 100000 s at 1 ms, 1e\+08 ticks of 4 states\) would need about 7.92 GiB"
    with pytest.raises(ResourceLimitError, match=traces):
        _run(paper, clock, net, t_end=1e5)
    assert srv.stats.received == 0
    assert check_run_length(2.0, 1e-3, 4, 1) == 2001
    with resource_limits(max_bytes=math.inf):  # lifted: the sizes alone decide
        assert check_run_length(1e5, 1e-3, 4, 1) == 100_000_001


# ------------------------------------------------------------------------------------- the guard alone
def _law(t, x):
    with np.errstate(over="ignore"):  # 100 * 1e307 overflows to inf, on purpose
        return np.array([100.0 * x[0]])


def _guard(hold_limit=3, **safety):
    return CommandGuard(_law, 1, safety=Safety(**safety), hold_limit=hold_limit, period=1e-3, states=paper_pendulum().states)


def test_the_guard_holds_then_stops_past_the_bound():
    g = _guard(hold_limit=3)
    assert g.fresh(0.0, np.array([0.1, 0, 0, 0]), int(P.Status.RUNNING)).u.tolist() == [10.0]
    for _ in range(3):
        step = g.missed()
        assert not step.stop and step.u.tolist() == [10.0]
    step = g.missed()
    assert step.stop and step.code == P.StopReason.LINK_LOST and step.u.tolist() == [0.0]
    g = _guard(hold_limit=3)
    g.missed(), g.missed()
    g.fresh(0.0, np.zeros(4), 1)  # a fresh state resets the count
    assert not g.missed().stop and not g.skipped(2).stop and g.skipped(1).stop


@pytest.mark.parametrize(
    "x, status, safety, reason",
    [
        ([np.nan, 0, 0, 0], 1, {}, "the state is not finite (phi1)"),
        ([0, 0, 0.52, 0], 1, {"track": 0.52}, "x = 0.52 m is at or beyond the track end 0.52 m"),
        ([0, 0, -0.6, 0], 1, {"track": 0.52}, "x = -0.6 m is at or beyond the track end 0.52 m"),
        ([0, 0, 0, 6.0], 1, {"max_speed": 5.0}, "dx = 6 m/s is beyond the speed limit 5 m/s"),
        ([0, -150.0, 0, 0], 1, {"max_rate": 100.0}, "dphi1 = -150 rad/s is beyond the rate limit 100 rad/s"),
        ([0, 0, 0, 0], int(P.Status.STOPPED | P.Status.WATCHDOG), {}, "the rig stopped the drive (STOPPED, WATCHDOG)"),
        ([0, 0, 0, 0], int(P.Status.RUNNING | P.Status.TRACK_LIMIT), {}, "the rig reports the cart at an end stop (TRACK_LIMIT)"),
        ([1e307, 0, 0, 0], 1, {}, "the control law gave a command that is not finite ([inf])"),
    ],
)
def test_the_guard_stops_on_a_state_outside_the_envelope(x, status, safety, reason):
    step = _guard(**safety).fresh(0.0, np.array(x, dtype=float), status)
    assert step.stop == "safe stop: " + reason and step.code == P.StopReason.FAULT and step.u.tolist() == [0.0]


def test_the_guard_clips_and_rate_limits():
    g = _guard(u_max=5.0, du_max=1000.0)
    assert g.fresh(0.0, np.array([1.0, 0, 0, 0]), 1).u.tolist() == [1.0]  # 100 -> 5 -> 0 + 1 per ms
    assert g.fresh(0.0, np.array([1.0, 0, 0, 0]), 1).u.tolist() == [2.0]
    assert g.fresh(0.0, np.array([-1.0, 0, 0, 0]), 1).u.tolist() == [1.0]
    assert g.fresh(0.0, np.array([0.011, 0, 0, 0]), 1).u.tolist() == pytest.approx([1.1])
    assert g.counters["clipped"] == 3


def test_safety_limits_are_checked():
    for bad in ({"u_max": 0.0}, {"u_max": float("nan")}, {"u_max": (1.0, -1.0)}, {"du_max": float("inf")}, {"track": -1.0}, {"max_rate": 0}):
        with pytest.raises(ConfigError):
            Safety(**bad)
    angles_only = (StateInfo("q", "angle"), StateInfo("dq", "rate", "rad/s", rate_of="q"))
    with pytest.raises(ConfigError, match="the safety track bounds the position states"):
        CommandGuard(lambda t, x: x, 1, safety=Safety(track=0.5), hold_limit=1, period=1e-3, states=angles_only)
    with pytest.raises(ConfigError, match="max_speed bounds the rates of positions"):
        CommandGuard(lambda t, x: x, 1, safety=Safety(max_speed=1.0), hold_limit=1, period=1e-3, states=angles_only)
