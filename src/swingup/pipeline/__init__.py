"""The design pipeline: what defines an experiment, its stages in one call, and the apparatus stage.

* :mod:`~swingup.pipeline.core`: :class:`Case`, :func:`design` -> :class:`Design` (trajectory, CARE,
  TV-LQR, controller), the built-in cases (:data:`CASES`), the size checks of a case;
* :mod:`~swingup.pipeline.apparatus`: the design that runs on the apparatus (on the model or
  actuator-aware), its checks and one run (:class:`~swingup.pipeline.apparatus.ApparatusSetup`).

The pipeline sits above the stages it runs (models, trajectory, lqr, control, simulation) and below
everything that reads its results: tuning and analysis, then io (files), viz (figures), rig, and the
command line. It never plots and never writes a file.
"""

from .apparatus import ApparatusSetup, actuator_aware_case, apparatus_design, check_apparatus, run_on_apparatus
from .core import CASES, Case, Design, check_case_size, design, get_case, solve_case

__all__ = [
    "Case",
    "Design",
    "design",
    "solve_case",
    "check_case_size",
    "get_case",
    "CASES",
    "ApparatusSetup",
    "actuator_aware_case",
    "apparatus_design",
    "check_apparatus",
    "run_on_apparatus",
]
