"""The rig link in simulated time: a clock, and a network joining a RealtimeClient to a RigServer.

Nothing here reads the wall clock: the client's waits advance the simulated clock, datagrams arrive
``latency`` seconds after they are sent, and the server handles each one at its arrival time. A
test can schedule extra datagrams for the server (garbage, a second controller, replays) at given
times. Runs are therefore exactly repeatable and independent of the machine's load.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import Any

RIG = ("127.0.0.1", 47000)
CLIENT = ("127.0.0.1", 50000)
OTHER_ADDR = ("127.0.0.1", 50001)
"""Another process on the machine."""


class SimClock:
    """A monotonic clock in seconds; each reading costs ``cost`` seconds (the loop's own work)."""

    def __init__(self, t0: float = 100.0, cost: float = 1e-6) -> None:
        self.t = t0
        self.cost = cost

    def __call__(self) -> float:
        self.t += self.cost
        return self.t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.t += seconds


class SimNet:
    """The client's transport (``sendto``, ``settimeout``, ``recvfrom_into``) and the server's
    (:attr:`rig_side`), joined through a queue of timed deliveries."""

    def __init__(self, clock: SimClock, latency: float = 50e-6) -> None:
        self.clock = clock
        self.latency = latency
        self.server: Any = None
        self.now = clock.t  # the server's clock: the time of the datagram it handles
        self._events: list[tuple[float, int, str, bytes, tuple[str, int]]] = []
        self._order = itertools.count()
        self._timeout: float | None = None
        self.to_others: list[tuple[bytes, tuple[str, int]]] = []
        """What the server sent to addresses other than the client's."""
        self.rig_side = _RigSide(self)

    # the server's side
    def server_clock(self) -> float:
        return self.now

    def _push(self, when: float, kind: str, data: bytes, src: tuple[str, int]) -> None:
        heapq.heappush(self._events, (when, next(self._order), kind, bytes(data), src))

    def inject(self, when: float, data: bytes, src: tuple[str, int]) -> None:
        """Deliver ``data`` from ``src`` to the server at time ``when``."""
        self._push(when, "rig", data, src)

    # the client's side
    def sendto(self, data: bytes, address: Any) -> int:
        self._push(self.clock.t + self.latency, "rig", data, CLIENT)
        return len(data)

    def settimeout(self, seconds: float | None) -> None:
        self._timeout = seconds

    def recvfrom_into(self, buf: bytearray) -> tuple[int, tuple[str, int]]:
        limit = self.clock.t + (self._timeout or 0.0)
        while self._events and self._events[0][0] <= limit:
            when, _, kind, data, src = heapq.heappop(self._events)
            if kind == "rig":
                self.now = when
                self.server.handle(data, src, when)
                continue
            self.clock.t = max(self.clock.t, when)
            buf[: len(data)] = data
            return len(data), src
        self.clock.t = max(self.clock.t, limit)
        self.now = max(self.now, limit)
        self.server.tick(self.now)
        raise TimeoutError("timed out")

    def run_until(self, t: float) -> None:
        """Deliver everything due until ``t`` to the server (the client does nothing meanwhile)."""
        while self._events and self._events[0][0] <= t:
            when, _, kind, data, src = heapq.heappop(self._events)
            if kind == "rig":
                self.now = when
                self.server.handle(data, src, when)
        self.clock.t = max(self.clock.t, t)
        self.now = max(self.now, t)
        self.server.tick(self.now)


class _RigSide:
    def __init__(self, net: SimNet) -> None:
        self.net = net

    def sendto(self, data: bytes, address: Any) -> int:
        net = self.net
        if tuple(address) == CLIENT:
            net._push(net.now + net.latency, "client", data, RIG)
        else:
            net.to_others.append((bytes(data), tuple(address)))
        return len(data)


def sim_pair(system: Any, *, latency: float = 50e-6, make_server: Callable[..., Any] | None = None, **server_kw: Any):
    """A clock, a network and a server on it: ``(clock, net, server)``."""
    from swingup.rig import RigServer

    clock = SimClock()
    net = SimNet(clock, latency)
    server = (make_server or RigServer)(system, transport=net.rig_side, clock=net.server_clock, **server_kw)
    net.server = server
    return clock, net, server


def sim_client(clock: SimClock, net: SimNet, **kw: Any):
    """A RealtimeClient on the simulated network (no spin: the simulated sleep is exact)."""
    from swingup.rig import LoopOptions, RealtimeClient

    options = kw.pop("options", None) or LoopOptions(spin=0.0)
    return RealtimeClient(RIG, options=options, clock=clock, sleep=clock.sleep, transport=net, **kw)
