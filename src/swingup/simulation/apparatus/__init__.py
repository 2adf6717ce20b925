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

from typing import Any

from ...models.actuator import base_model
from ...models.system import System
from ..result import DIVERGENCE_BOUND, ApparatusCriteria, ClosedLoopRun, SuccessCriteria
from .drives import DRIVES, Drive, get_drive, make_drive, register_drive
from .drives.ideal import IdealDrive
from .drives.speed_loop import SpeedLoop
from .estimators import ESTIMATORS, Estimator, EstimatorContext, assemble_state, get_estimator, make_estimator, register_estimator
from .estimators.backward import Backward
from .estimators.exact import Exact
from .estimators.filtered import Filtered
from .estimators.kalman import ESTIMATOR_MODELS, KALMAN_RATE0_STD, KALMAN_VARIANCE_FLOOR, Kalman, estimator_model
from .layout import Layout
from .loop import (
    Apparatus,
    LoopSpec,
    RunInputs,
    RunRecord,
    apparatus_for,
    apparatus_step_function,
    check_apparatus_size,
    controller_function,
    loop_spec,
    run_sensors,
    sensor_function,
    simulate_apparatus,
    step_function,
)
from .scenario import DISTURBANCE_KINDS, Disturbance, Scenario
from .sensors import EncoderModel, Sensors

__all__ = [
    "DRIVES",
    "VELOCITY_ESTIMATORS",
    "ESTIMATORS",
    "Drive",
    "IdealDrive",
    "SpeedLoop",
    "register_drive",
    "get_drive",
    "make_drive",
    "Estimator",
    "EstimatorContext",
    "Exact",
    "Backward",
    "Filtered",
    "Kalman",
    "register_estimator",
    "get_estimator",
    "make_estimator",
    "assemble_state",
    "Sensors",
    "EncoderModel",
    "Disturbance",
    "DISTURBANCE_KINDS",
    "Scenario",
    "SuccessCriteria",
    "ApparatusCriteria",
    "ApparatusResult",
    "ClosedLoopRun",
    "Layout",
    "LoopSpec",
    "loop_spec",
    "step_function",
    "controller_function",
    "sensor_function",
    "sensor_step_function",
    "RunInputs",
    "RunRecord",
    "Apparatus",
    "apparatus_step_function",
    "simulate_apparatus",
    "apparatus_for",
    "check_apparatus_size",
    "run_sensors",
    "estimator_model",
    "ESTIMATOR_MODELS",
    "KALMAN_RATE0_STD",
    "KALMAN_VARIANCE_FLOOR",
    "DIVERGENCE_BOUND",
]

VELOCITY_ESTIMATORS = ESTIMATORS
"""The registered velocity estimators (``[sensors] velocity``)."""

ApparatusResult = ClosedLoopRun
"""A run on the apparatus: a :class:`~swingup.simulation.result.ClosedLoopRun` (one type for every simulator)."""


def sensor_step_function(plant: System, sensors: Sensors, **kw: Any) -> Any:
    """The sensor side of ``plant``'s apparatus alone (:func:`sensor_function` of its :func:`loop_spec`;
    keyword arguments as for :func:`loop_spec`, default the ideal drive)."""
    base = base_model(plant)
    kw.setdefault("drive", IdealDrive())
    return sensor_function(loop_spec(base, n_ctrl=kw.pop("n_ctrl", base.n_states), sensors=sensors, **kw))
