"""The real apparatus in the loop: drive, encoders, velocity estimation, mismatch, disturbances.

The model-in-the-loop simulation (:mod:`swingup.simulation.ideal`) gives the controller the exact
state and applies its command exactly. The paper's rig (its Figs. 2-5) does neither. The apparatus is
composed of members of registries, each one module:

* **drive** (:mod:`.drives`, ``[plant] drive``): ``ideal`` applies ``u`` as the plant's input
  (the cart acceleration); ``speed_loop`` integrates ``u`` to the set-point ``vsp`` and the cart
  follows it through ``1 / (tau s + 1)``; optional limits on the speed and the acceleration;
* **encoders** (:mod:`.sensors`, ``[sensors]``): one incremental encoder per position the plant's
  family declares (the cart pendulum: a joint encoder per link, reading the angle relative to the
  link below, and the cart's), rounded to the nearest count; white noise before the quantiser; a
  delay of whole samples;
* **velocity estimator** (:mod:`.estimators`, ``[sensors] velocity``): the rates are not measured
  but estimated from the positions: ``backward`` differences as on the paper's rig, ``filtered``
  differences, ``kalman`` (an extended Kalman filter on the design model), or ``exact``;
* **plant backend** (:mod:`swingup.simulation.backends`, ``[plant] engine``): the project's model
  compiled (``own``) or MuJoCo;
* **mismatch** and **disturbances** (:class:`Scenario`): plant parameters relative to the design's,
  an initial offset, velocity jumps (impulsive pushes) and added accelerations (step disturbances).

The track ends are hard stops: a position state beyond the track ends the run as a failure. The
controller sees only what the sensors give (plus the drive's states when it was designed on a model
with them, :mod:`swingup.models.actuator`). One control period is one call of a CasADi function
composed from the members (:mod:`.loop`): measure, estimate, control, integrate the plant with RK4
(``substeps`` steps, ``u`` held); the carried state is :class:`~.layout.Layout`.

Timing within a period ``[t_k, t_k+1)``: the encoders are read at ``t_k``; with ``delay = d`` the
controller gets the reading of ``t_{k-d}``; the command ``u_k`` is held over the period.

Every run is a :class:`~swingup.simulation.result.ClosedLoopRun` (``ApparatusResult``), judged by
the apparatus's criteria (:func:`ApparatusCriteria`: upright and balancing over the last 0.5 s).
"""

from __future__ import annotations

from ..backends import BACKENDS, PlantBackend, get_backend, register_backend
from ..backends.compiled import CompiledBackend
from ..result import ClosedLoopRun
from .drives import DRIVES, Drive, register_drive
from .estimators import ESTIMATORS, Estimator, EstimatorContext, assemble_state, register_estimator
from .loop import (
    Apparatus,
    LoopSpec,
    RunInputs,
    RunRecord,
    apparatus_for,
    controller_function,
    input_values,
    run_sensors,
    simulate_apparatus,
)
from .scenario import Disturbance, Scenario
from .sensors import EncoderModel, Sensors

__all__ = [
    # a run on the apparatus
    "Scenario",
    "Disturbance",
    "Drive",
    "Sensors",
    "EncoderModel",
    "simulate_apparatus",
    "Apparatus",
    "apparatus_for",
    "ApparatusResult",
    "run_sensors",
    # drives
    "DRIVES",
    "register_drive",
    # velocity estimators
    "Estimator",
    "EstimatorContext",
    "ESTIMATORS",
    "register_estimator",
    "assemble_state",
    # plant backends
    "PlantBackend",
    "CompiledBackend",
    "BACKENDS",
    "register_backend",
    "get_backend",
    "LoopSpec",
    "RunInputs",
    "RunRecord",
    "controller_function",
    "input_values",
]

ApparatusResult = ClosedLoopRun
"""A run on the apparatus: a :class:`~swingup.simulation.result.ClosedLoopRun` (one type for every simulator)."""
