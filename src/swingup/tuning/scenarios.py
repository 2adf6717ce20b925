"""What a candidate design is simulated on: tuning scenarios.

A :class:`TuningScenario` is one closed-loop run of the design: the initial state (the reference's start
plus an optional offset), the plant (the design model with optional parameter factors, a mismatch),
and the simulator. The cost of several scenarios is their weighted mean.

Hook for other plants (speed loop, encoders)
--------------------------------------------
``TuningScenario.simulator`` replaces :func:`swingup.simulation.ideal` for that scenario. It is called
as ``simulator(plant, controller, x0, t_end=..., dt=..., params=..., criteria=...)`` with the design
model as ``plant``, the 2-DOF :class:`~swingup.control.TwoDofController`, the initial state and the
plant parameter vector (nominal values times the scenario's factors), and must return a
:class:`~swingup.simulation.SimulationResult` whose ``x``, ``x_ref``, ``u`` and ``u_ref`` are on the
design's states and on the ``dt`` grid of ``[0, t_end]`` (the cost reads them). A plant with more
states (a speed loop's lag, a quantised encoder) wraps its own model inside such a function. It
must be a module-level function (picklable) to run in worker processes or on a Dask cluster.

(:class:`TuningScenario` was called ``Scenario``, like the apparatus's
:class:`swingup.simulation.apparatus.Scenario`, which is something else; the old name still works and
warns.)
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError

Simulator = Callable[..., Any]
"""``simulator(plant, controller, x0, *, t_end, dt, params, criteria) -> SimulationResult``."""


@dataclass(frozen=True)
class TuningScenario:
    """One closed-loop run that a candidate design is scored on.

    Parameters
    ----------
    name : str
    x0_offset : sequence of float or mapping, optional
        Added to the reference's initial state: a full vector, or ``{state name: offset}``.
    param_scale : mapping, optional
        Plant parameter factors by name (e.g. ``{"a1": 1.1}``: the real pendulum's centre of mass
        10 % further out than in the model); parameters not named keep their nominal values.
    weight : float
        Weight of this scenario in the mean cost.
    simulator : callable, optional
        Replaces :func:`swingup.simulation.ideal` (see the module docstring).
    require_success : bool
        Whether this run must swing up (end within the success tolerances) for the candidate to
        count (when the evaluator requires success). Perturbed runs usually settle more slowly than
        the tolerances allow within ``t_end``; they still fail on divergence or leaving the track.
    """

    name: str = "nominal"
    x0_offset: Sequence[float] | Mapping[str, float] | None = None
    param_scale: Mapping[str, float] = field(default_factory=dict)
    weight: float = 1.0
    simulator: Simulator | None = None
    require_success: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise ConfigError(f"scenario {self.name!r}: the weight must be positive, got {self.weight}")
        for k, v in dict(self.param_scale).items():
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"scenario {self.name!r}: the factor of parameter {k!r} must be positive, got {v}")
        object.__setattr__(self, "param_scale", dict(self.param_scale))
        if isinstance(self.x0_offset, Mapping):
            object.__setattr__(self, "x0_offset", dict(self.x0_offset))
        elif self.x0_offset is not None:
            object.__setattr__(self, "x0_offset", tuple(float(v) for v in self.x0_offset))

    def initial_state(self, x_start: np.ndarray, state_names: Sequence[str]) -> np.ndarray | None:
        """The initial state (``None`` when there is no offset: the reference's start)."""
        if self.x0_offset is None:
            return None
        x0 = np.array(x_start, dtype=float)
        if isinstance(self.x0_offset, Mapping):
            for k, v in self.x0_offset.items():
                if k not in state_names:
                    raise ConfigError(f"scenario {self.name!r}: unknown state {k!r}; valid: {', '.join(state_names)}")
                x0[list(state_names).index(k)] += float(v)
        else:
            off = np.asarray(self.x0_offset, dtype=float)
            if off.shape != x0.shape:
                raise ConfigError(f"scenario {self.name!r}: x0_offset needs {x0.size} entries, got {off.size}")
            x0 = x0 + off
        return x0

    def params(self, names: Sequence[str], nominal: np.ndarray) -> np.ndarray | None:
        """The plant parameter vector (``None`` when nominal)."""
        return parameter_vector(names, nominal, self.param_scale, self.name)


def parameter_vector(
    names: Sequence[str], nominal: np.ndarray, scale: Mapping[str, float], what: str = "scenario"
) -> np.ndarray | None:
    """``nominal`` with the named entries multiplied by their factors (``None`` if no factor)."""
    if not scale:
        return None
    p = np.array(nominal, dtype=float)
    for k, v in scale.items():
        if k not in names:
            raise ConfigError(f"{what}: unknown parameter {k!r}; valid: {', '.join(names)}")
        p[list(names).index(k)] *= float(v)
    return p


def rig_simulator(
    plant: Any,
    controller: Any,
    x0: np.ndarray | None,
    *,
    t_end: float,
    dt: float,
    params: np.ndarray | None = None,
    criteria: Any = None,
) -> Any:
    """The paper's rig as a tuning simulator: speed loop ``tau`` = 10 ms, 2048-count angle encoders,
    10 um cart encoder, backward-difference velocities (:meth:`swingup.simulation.apparatus.Scenario.paper_rig`).

    The controller sees only what the sensors give; the result is the
    :class:`~swingup.simulation.result.ClosedLoopRun` of the apparatus (the true plant states, the
    command the drive received). Its success tolerances are the apparatus's (0.05 rad, 0.05 m, 0.5
    per second; :func:`~swingup.simulation.ApparatusCriteria`) judged at the last sample,
    since encoders of 2048 counts cannot meet the design model's 1e-3. Deterministic (no noise
    beyond the quantisation).
    """
    from ..simulation import ApparatusCriteria
    from ..simulation.apparatus import Apparatus
    from ..simulation.apparatus import Scenario as RigScenario

    track = criteria.track if criteria is not None else None
    app = Apparatus(plant, controller, RigScenario.paper_rig(), track=track, t_end=t_end, dt=dt)
    res = app.run(params=params, x0=x0, seed=0)
    # the apparatus's tolerances, judged at the end of the run like the design model's runs
    return dataclasses.replace(res, criteria=ApparatusCriteria(window=0.0, track=track))


def _nominal() -> list[TuningScenario]:
    return [TuningScenario("nominal")]


def _robust() -> list[TuningScenario]:
    # the paper's plant is a one-link cart pendulum: a1 the pivot-to-centre-of-mass distance, d1 the
    # joint damping; the chain presets have the same names for their first link.
    return [
        TuningScenario("nominal"),
        TuningScenario("offset", x0_offset={"phi1": 0.05, "x": 0.01}, require_success=False),
        TuningScenario("mismatch", param_scale={"a1": 1.05, "d1": 1.5}, require_success=False),
    ]


def _rig() -> list[TuningScenario]:
    return [TuningScenario("nominal"), TuningScenario("paper rig", simulator=rig_simulator, require_success=False)]


SCENARIO_SETS: dict[str, Callable[[], list[TuningScenario]]] = {"nominal": _nominal, "robust": _robust, "rig": _rig}
"""Named scenario sets: ``nominal`` (the paper's: the design model, the reference's start),
``robust`` (nominal, an initial offset of 0.05 rad / 1 cm, and the centre of mass 5 % further out
with 50 % more joint damping, averaged with equal weights; only the nominal run must end within
the success tolerances) and ``rig`` (nominal and the paper's rig, :func:`rig_simulator`: the speed
loop and the encoders of the apparatus, with the controller seeing only the sensors)."""


def scenario_set(name: str) -> list[TuningScenario]:
    """A named scenario set (see :data:`SCENARIO_SETS`)."""
    try:
        return SCENARIO_SETS[name]()
    except KeyError:
        raise ConfigError(f"unknown scenario set {name!r}; valid: {', '.join(SCENARIO_SETS)}") from None


def _renamed_scenario(stacklevel: int = 2) -> type[TuningScenario]:
    """:class:`TuningScenario`, with a :class:`DeprecationWarning` for its old name ``Scenario``."""
    warnings.warn(
        "swingup.tuning.Scenario is now TuningScenario (swingup.simulation.apparatus.Scenario is the apparatus's); "
        "the old name will be removed",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )
    return TuningScenario


def __getattr__(name: str) -> Any:
    """The deprecated name ``Scenario`` of :class:`TuningScenario`."""
    if name == "Scenario":
        return _renamed_scenario(stacklevel=2)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
