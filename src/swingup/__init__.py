"""swingup: two-degree-of-freedom swing-up control with finite-horizon, time-varying LQR.

The public API is what this package exports (``swingup.__all__``), plus the ``__all__`` of
``swingup.errors`` and of the layer packages (``swingup.models``, ``swingup.trajectory``,
``swingup.lqr``, ``swingup.control``, ``swingup.simulation``, ``swingup.simulation.apparatus``,
``swingup.pipeline``, ``swingup.tuning``, ``swingup.analysis``, ``swingup.io``, ``swingup.viz``,
``swingup.rig``, ``swingup.codegen``; listed in ``docs/architecture.md``); every other module is an
implementation detail that may change.

The stages, one after another (each takes the previous one's immutable result):

>>> import numpy as np
>>> import swingup as su
>>> plant = su.paper_pendulum()                                   # the model, eq. (19)-(22)
>>> traj = su.solve_transition(su.paper_problem(plant))           # feed-forward: hanging -> upright
>>> gains = su.tvlqr(plant, traj.reference, Q=np.diag([10, 10, 50, 180]), R=1.0)   # feedback K(t)
>>> run = su.simulate(plant, su.TwoDofController.from_schedule(gains), t_end=4.0)  # closed loop
>>> run.success
True

or all of them at once: ``d = su.design("paper")``.
"""

from ._util.limits import resource_limits
from ._version import __version__
from .analysis import monte_carlo
from .control import TwoDofController
from .errors import (
    ConfigError,
    DesignFileError,
    NotStabilizableError,
    NumericalError,
    OutputError,
    ResourceLimitError,
    ShapeError,
    SolverError,
    SwingupError,
    TransitionInfeasibleError,
    WeightError,
)
from .io import load_design, write_design
from .lqr import GainSchedule, equilibrium_lqr, tvlqr
from .models import InputInfo, Link, StateInfo, System, cart_pendulum, double_pendulum, paper_pendulum, triple_pendulum
from .pipeline import Case, Design, design, get_case
from .simulation import ClosedLoopRun, SuccessCriteria, simulate
from .simulation.apparatus import Scenario, simulate_apparatus
from .trajectory import CollocationOptions, Trajectory, TransitionProblem, paper_problem, solve_transition

__all__ = [
    "__version__",
    # models
    "System",
    "StateInfo",
    "InputInfo",
    "Link",
    "cart_pendulum",
    "paper_pendulum",
    "double_pendulum",
    "triple_pendulum",
    # trajectory
    "TransitionProblem",
    "paper_problem",
    "solve_transition",
    "CollocationOptions",
    "Trajectory",
    # feedback
    "tvlqr",
    "equilibrium_lqr",
    "GainSchedule",
    "TwoDofController",
    # verification
    "simulate",
    "SuccessCriteria",
    "ClosedLoopRun",
    "Scenario",
    "simulate_apparatus",
    "monte_carlo",
    # the whole design
    "Case",
    "Design",
    "design",
    "get_case",
    # files
    "load_design",
    "write_design",
    # errors and limits
    "SwingupError",
    "ShapeError",
    "WeightError",
    "NotStabilizableError",
    "TransitionInfeasibleError",
    "SolverError",
    "ConfigError",
    "NumericalError",
    "DesignFileError",
    "OutputError",
    "ResourceLimitError",
    "resource_limits",
]
