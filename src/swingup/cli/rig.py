"""``swingup rig [--plant DESIGN] [--host H] [--port P] [--key-file F] [--tau S | --ideal] [--once] ...``.

Serves a simulated apparatus over UDP (loopback by default) for ``swingup realtime`` or any driver of
the protocol in ``docs/protocol.md``: the plant of DESIGN (a built-in case or a design file; default
``paper``) integrated in wall-clock time, with the paper's speed loop and encoders
(:mod:`swingup.rig.server`). The rig serves one controller at a time: the first HELLO opens a
session bound to its sender until its STOP (or a silence of ``--session-timeout``). An address other
than loopback (``--host 0.0.0.0``) needs ``--key-file``: a shared key (the same file on both sides)
with which every datagram is authenticated. Prints ``rig listening on HOST:PORT`` first, then serves
until interrupted (``--once``: until the first session ends; ``--duration``: at most that many
seconds) and prints the server's counters.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ._common import add_design_limit, help_text


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``rig`` subcommand."""
    p = subparsers.add_parser(
        "rig",
        help="serve a simulated apparatus over UDP (wall-clock plant, speed loop, encoders)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--plant", default="paper", metavar="DESIGN", help="built-in case or design.npz whose plant to serve (default paper)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; another than loopback needs --key-file)")
    p.add_argument("--port", type=int, default=47000, help="UDP port (default 47000; 0 picks a free one)")
    p.add_argument("--key-file", metavar="FILE", help="shared key (mode 0600, >= 16 bytes): authenticate every datagram (HMAC-SHA256)")
    p.add_argument("--tau", type=float, default=0.01, metavar="S", help="speed-loop time constant (default 0.01 s)")
    p.add_argument("--counts", type=int, default=2048, metavar="N", help="joint encoder counts per revolution (default 2048)")
    p.add_argument("--cart-resolution", type=float, default=1e-5, metavar="M", help="cart encoder metres per count (default 1e-5)")
    p.add_argument("--velocity", choices=("backward", "filtered", "exact"), default="backward", help="rate estimate (default backward)")
    p.add_argument("--ideal", action="store_true", help="ideal acceleration drive and exact sensors (the design model)")
    p.add_argument("--track", type=float, metavar="M", help="half-length of the track: end stops (default: the case's)")
    p.add_argument("--watchdog", type=float, default=0.05, metavar="S",
                   help="stop the drive after this long without a valid COMMAND (default 0.05 s)")
    p.add_argument("--u-limit", type=float, default=100.0, metavar="A",
                   help="largest |u| the drive accepts; beyond it a COMMAND counts as none (default 100 m/s^2)")
    p.add_argument("--session-timeout", type=float, default=1.0, metavar="S",
                   help="end a session after this long without a datagram from its controller (default 1 s)")
    p.add_argument("--once", action="store_true", help="exit after the first session ends")
    p.add_argument("--duration", type=float, metavar="S", help="exit after this many seconds")
    p.add_argument("--rt-priority", type=int, default=0, metavar="P", help="serve under SCHED_FIFO priority P (Linux, privileged)")
    p.add_argument("--drop", metavar="START:STOP", help="fault injection: no answer to SAMPLE between these times (s after RESET)")
    p.add_argument("--corrupt-every", type=int, default=0, metavar="N",
                   help="fault injection: a corrupt and a truncated datagram before every N-th STATE (default 0: never)")
    add_design_limit(p)
    p.set_defaults(func=rig)
    return p


def rig(args: argparse.Namespace) -> int:
    """Run the ``rig`` subcommand; returns the exit status."""
    import dataclasses

    from .._util.checks import positive_finite
    from ..errors import ConfigError
    from ..rig import ApparatusModel, FaultPlan, RigServer
    from ..rig import protocol as P
    from ..rig.client import realtime_section
    from ..rig.server import check_session_timeout
    from ..simulation.apparatus import Drive, Sensors
    from .realtime import resolve_design

    # every argument is checked before the design is resolved (which may take seconds)
    P.check_port(args.port, allow_any=True, what="--port")
    key = P.read_key_file(args.key_file) if args.key_file else None
    P.check_bind_host(args.host, key)
    if args.duration is not None:
        positive_finite(args.duration, "--duration")
    if args.rt_priority < 0:
        raise ConfigError(f"--rt-priority must be >= 0, got {args.rt_priority}")
    limits: dict[str, Any] = {"watchdog": args.watchdog, "u_limit": args.u_limit}
    if args.track is not None:
        limits["track"] = args.track
    if args.ideal:
        model = ApparatusModel.ideal(**limits)
    else:
        model = ApparatusModel(
            drive=Drive.speed_loop(args.tau),
            sensors=Sensors(angle_counts=args.counts, cart_resolution=args.cart_resolution, velocity=args.velocity),
            **limits,
        )
    drop = None
    if args.drop:
        try:
            a, b = (float(v) for v in args.drop.split(":"))
        except ValueError:
            raise ConfigError(f"--drop {args.drop!r} is not START:STOP in seconds") from None
        drop = (a, b)
    faults = FaultPlan(drop, args.corrupt_every)
    check_session_timeout(args.session_timeout, model.watchdog)

    rd = resolve_design(args.plant, max_bytes=args.max_design_bytes)
    if args.track is None and rd.track is not None:
        model = dataclasses.replace(model, track=rd.track)
    server = RigServer(
        rd.system, host=args.host, port=args.port, apparatus=model, faults=faults, record=False, key=key, session_timeout=args.session_timeout
    )
    host, port = server.address
    print(f"rig listening on {host}:{port}", flush=True)
    try:
        with realtime_section(args.rt_priority):
            stats = server.serve(once=args.once, duration=args.duration)
    except KeyboardInterrupt:
        stats = server.stats
    finally:
        server.close()
    print(json.dumps(stats.as_dict()), flush=True)
    return 0
