"""The rig: a documented UDP protocol, a simulated apparatus serving it, and the 1 kHz controller loop.

* :mod:`swingup.rig.protocol`: the datagrams (version 2: header with session nonce and sequence
  numbers, CRC-32, optional HMAC-SHA256), message types; the specification for drivers of real rigs
  is ``docs/protocol.md``.
* :mod:`swingup.rig.server`: :class:`RigServer`, the plant with speed loop and encoders integrated in
  time behind a UDP socket (``swingup rig``); its :meth:`~RigServer.handle` and
  :meth:`~RigServer.tick` take the time as an argument.
* :mod:`swingup.rig.client`: :func:`run_realtime`, the 2-DOF controller paced by the wall clock with
  loop statistics, command limits, a sanity envelope and fault handling (``swingup realtime``).
"""

from __future__ import annotations

from .client import (
    CommandGuard,
    LoopOptions,
    RealtimeClient,
    RealtimeResult,
    RigLinkError,
    Safety,
    check_run_length,
    parse_address,
    rig_criteria,
    run_realtime,
)
from .protocol import AuthError, ProtocolError, VersionError, read_key_file
from .server import ApparatusModel, FaultPlan, RigServer

__all__ = [
    # the simulated rig
    "RigServer",
    "ApparatusModel",
    "FaultPlan",
    # the real-time loop
    "run_realtime",
    "RealtimeClient",
    "RealtimeResult",
    "LoopOptions",
    "Safety",
    "CommandGuard",
    "rig_criteria",
    "check_run_length",
    "parse_address",
    # the link
    "read_key_file",
    "ProtocolError",
    "VersionError",
    "AuthError",
    "RigLinkError",
]
