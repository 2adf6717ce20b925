"""The apparatus stage: which design runs on the apparatus, its checks before anything runs, one run.

``swingup run`` (with ``[plant]``/``[sensors]`` or ``--plant``) and ``swingup robust`` take their
apparatus from :class:`ApparatusSetup` (built from a configuration by
:func:`swingup.io.config_apparatus.apparatus_setup`) and call, in this order:

1. :func:`check_apparatus`: the scenario's names and the sizes of a run (and of a batch), before any
   work;
2. :func:`apparatus_design`: the design the apparatus runs, on the model or actuator-aware (on the
   model augmented with the speed loop, :func:`actuator_aware_case`);
3. :func:`run_on_apparatus`: one run on the compiled apparatus or on MuJoCo (a Monte Carlo batch is
   :func:`swingup.analysis.robust.monte_carlo`).

Nothing here plots or writes files; the figures are :mod:`swingup.viz.robust`'s.

Examples
--------
>>> from swingup.pipeline import get_case
>>> from swingup.pipeline import apparatus_design, run_on_apparatus
>>> from swingup.simulation.apparatus import Scenario
>>> d = apparatus_design(get_case("paper"))
>>> run_on_apparatus(d, Scenario.paper_rig()).success
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError
from ..models.actuator import with_speed_loop
from .core import Case, Design, design

if TYPE_CHECKING:  # pragma: no cover
    from ..simulation.apparatus import Scenario
    from ..simulation.result import ClosedLoopRun

@dataclass(frozen=True)
class ApparatusSetup:
    """What a design meets on the apparatus and which design it is.

    Parameters
    ----------
    scenario : swingup.simulation.apparatus.Scenario
        Drive, sensors, the plant backend (``scenario.engine``: the own compiled model, MuJoCo, ...),
        mismatch, initial offset, disturbances, success criteria. A Monte Carlo batch always runs
        on the own model.
    aware : bool
        Design on the model augmented with the speed loop (:func:`actuator_aware_case`) instead of
        on the plant model.
    design_tau : float
        The speed-loop time constant of the actuator-aware design model (s).
    """

    scenario: Any
    aware: bool = False
    design_tau: float = 0.01

    @property
    def engine(self) -> str:
        """The name of the plant backend of a single run (``scenario.engine``)."""
        return str(self.scenario.backend.name)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.design_tau) and self.design_tau > 0):
            raise ConfigError(f"the design's speed-loop time constant must be a positive number of seconds, got {self.design_tau}")


def actuator_aware_case(case: Case, tau: float, *, q_vsp: float | None = None, name: str | None = None) -> Case:
    """The actuator-aware variant of a design case: the same transition on the speed-loop model.

    The start and end states get ``vsp = 0`` (at rest), the weight ``Q`` gets one more diagonal entry
    for ``vsp`` (default: the weight of ``dx``), everything else (horizon, bounds on ``u`` and ``x``,
    ``R``, grids) is kept. ``u`` is now the rate of the speed set-point, which is what the rig's
    controller outputs.

    Parameters
    ----------
    case : Case
    tau : float
        Speed-loop time constant of the design model (s).
    q_vsp : float, optional
        Weight of ``vsp`` in ``Q``.
    name : str, optional
        Case name (default ``"<case>_aware"``).

    Returns
    -------
    Case

    Examples
    --------
    >>> from swingup.pipeline import get_case
    >>> from swingup.pipeline import actuator_aware_case
    >>> aware = actuator_aware_case(get_case("paper"), 0.01)
    >>> aware.name, aware.system.state_names[-1], aware.Q.shape
    ('paper_aware', 'vsp', (5, 5))
    """
    system = case.system
    aug = with_speed_loop(system, tau)
    n = system.n_states
    prob = case.problem
    new_prob = prob.replace(system=aug, x0=np.append(prob.x0, 0.0), xT=np.append(prob.xT, 0.0))
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] = case.Q
    Q[n, n] = float(case.Q[system.state_index("dx"), system.state_index("dx")]) if q_vsp is None else float(q_vsp)
    return case.replace(name=name or f"{case.name}_aware", problem=new_prob, Q=Q)


def apparatus_design(case: Case, *, aware: bool = False, tau: float = 0.01, plain: Design | None = None) -> Design:
    """The design that runs on the apparatus: on the plant model, or actuator-aware.

    Parameters
    ----------
    case : Case
    aware : bool
        Design on the model augmented with the speed loop of time constant ``tau``.
    tau : float
        Speed-loop time constant of the actuator-aware design model (s).
    plain : Design, optional
        The design of ``case`` when it is already made (returned as it is unless ``aware``).
    """
    if aware:
        return design(actuator_aware_case(case, tau))
    return plain if plain is not None else design(case)


def check_apparatus(case: Case, scenario: Scenario, *, aware: bool = False, runs: int | None = None, workers: int = 1) -> None:
    """Refuse, before anything runs, an apparatus run of ``case`` (and a batch of ``runs``) that
    cannot work or is larger than the limits.

    Checked: the scenario's names against the plant (mismatch, offsets, disturbances), the delay, the
    substeps, the compiled step and, with ``runs``, the batch.

    Raises
    ------
    ConfigError
        For a name the plant does not have.
    ResourceLimitError
        For a run or a batch over the limits (:func:`swingup.resource_limits`).
    """
    from .._util.grid import grid_steps
    from ..simulation.apparatus.loop import check_apparatus_size
    from ..simulation.batch import check_batch_size

    plant = case.system
    scenario.check_names(plant, case.t_end)
    n_ctrl = plant.n_states + len(scenario.drive.memory) if aware else plant.n_states
    t_end = scenario.t_end if scenario.t_end is not None else case.t_end
    n_steps = grid_steps(t_end, case.dt, what="the run length t_end", step="dt")
    check_apparatus_size(plant, scenario, n_ctrl=n_ctrl, n_steps=n_steps)
    if runs is not None:
        check_batch_size(plant, scenario, runs, n_steps=n_steps, n_ctrl=n_ctrl, workers=workers)


def run_on_apparatus(d: Design, scenario: Scenario) -> ClosedLoopRun:
    """One run of a design on the apparatus, on the scenario's plant backend (``scenario.engine``)."""
    from ..simulation.apparatus import simulate_apparatus

    return simulate_apparatus(d, scenario)
