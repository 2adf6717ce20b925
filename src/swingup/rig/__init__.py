"""The rig: a documented UDP protocol, a simulated apparatus serving it, and the 1 kHz controller loop.

* :mod:`swingup.rig.protocol`: the datagrams (header, sequence numbers, CRC-32, message types);
  the specification for drivers of real rigs is ``docs/protocol.md``.
* :mod:`swingup.rig.server`: :class:`RigServer`, the plant with speed loop and encoders integrated in
  wall-clock time behind a UDP socket (``swingup rig``).
* :mod:`swingup.rig.client`: :func:`run_realtime`, the 2-DOF controller paced by the wall clock with
  loop statistics and fault handling (``swingup realtime``).
"""

from __future__ import annotations

from .client import LoopOptions, RealtimeClient, RealtimeResult, RigLinkError, parse_address, rig_criteria, run_realtime
from .protocol import ProtocolError
from .server import ApparatusModel, FaultPlan, RigPlant, RigServer, RigStats

__all__ = [
    "ApparatusModel",
    "FaultPlan",
    "LoopOptions",
    "ProtocolError",
    "RealtimeClient",
    "RealtimeResult",
    "RigLinkError",
    "RigPlant",
    "RigServer",
    "RigStats",
    "parse_address",
    "rig_criteria",
    "run_realtime",
]
