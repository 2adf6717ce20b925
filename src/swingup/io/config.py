"""TOML experiment files <-> objects.

An experiment file names a built-in case (``preset``) and overrides parts of it, section by section::

    preset = "paper"          # "paper", "double", "triple", "quadruple", "quintuple" or "chain"
    links = 6                 # only with preset = "chain": the number of links
    name = "heavy"            # optional: the output folder out/<name>/ (default: the file's stem)

    [model]                   # the plant
    g = 9.81
    links = [{L = 0.3, a = 0.15, m = 0.1}]   # per-link overrides (one entry per link of the preset)
    # or, for the paper's single pendulum: l = 0.15, b = 0.07

    [problem]                 # the transition
    T = 2.0                   # or "min": the shortest horizon, with T_bounds = [0.5, 6.0]
    free_start = false        # u(0) free (the chains' default) or 0 (the paper's)
    track = 0.5               # |x| <= track along the reference
    u_max = 25.0              # |u| <= u_max
    n_intervals = 100         # collocation mesh
    transcription = "hermite_simpson"   # the method (a registered transcription)
    transcription_options = {tol = 1e-10, max_iter = 1000}   # its options (see transcription_schema)
    defect_tol = 1e-3         # refine until the reference meets the dynamics to this (relative dense defect)
    reference = "dense"       # or "paper": 10 ms samples interpolated linearly
    paper_sample_dt = 0.01

    [lqr]
    Q = [10, 10, 50, 180]     # the diagonal, or a full matrix [[...], ...]
    R = 1.0                   # a number (m = 1), the diagonal or a full matrix
    discrete = false          # true: gains designed in discrete time, one per controller sample

    [simulation]
    dt = 0.001                # grid of the gain tables and of the simulation
    t_end = 4.0

    [output]
    dir = "out/heavy"         # relative to the current working directory
    animation = true
    formats = ["npz", "csv", "mat"]

    [trajectory]              # the multi-start: every local optimum, the best kept
    multistart = true
    guesses = ["linear", "smooth", "swing", "rest"]
    criterion = "objective"
    workers = 1

Every key is optional; what is not given keeps the preset's value. The rules of the overrides:

* ``[model] links``: entry ``i`` overrides the given keys of the preset's link ``i`` (``L``, ``a``,
  ``m``, ``J``, ``d``). For a preset link that is a homogeneous rod (``a = L/2``, ``J = m L^2/12``, as
  in all presets) the keys ``a`` and ``J`` follow a changed ``L`` or ``m`` unless given. ``l`` and
  ``b`` (the paper's pivot-to-centre length and friction term of eq. 20) apply to the one-link preset
  only and rebuild its link as the paper does (``L = 2 l``, ``a = l``, ``d = b (4/3) m l^2``).
* ``[problem] T`` changes the horizon; unless given, ``n_intervals`` scales with it (same mesh
  density) and ``[simulation] t_end`` keeps the preset's time after the horizon.
* ``[problem] transcription`` picks the method from
  :data:`swingup.trajectory.transcription.TRANSCRIPTIONS` (default: the preset's,
  ``hermite_simpson``); another one starts from its default options on the preset's number of
  intervals. Files without the key run as before.

Parsing is strict: an unknown section or key raises :class:`~swingup.errors.ConfigError` listing the
valid ones, and every value is type-checked against the annotation of its dataclass field. A section
is a frozen dataclass; its keys, their types, defaults and descriptions come from the dataclass
(:mod:`swingup.io.schema`). The sections are registered in one place: :data:`BUILTIN_SECTIONS` lists
the built-in ones (``[plant]``, ``[sensors]`` and ``[scenario]`` are defined in
:mod:`swingup.io.config_apparatus`), and :func:`register_section` adds another one; importing a
module never registers a section. Value checks belong in the dataclass's ``__post_init__`` and raise
:class:`~swingup.errors.ConfigError`; a message that does not start with ``[`` is prefixed with the
section and key path by the parser.

:meth:`ExperimentConfig.resolved` fills every value from the case it builds and
:meth:`ExperimentConfig.to_toml` writes a file that :func:`load_config` reads back to an equal
configuration, so a run can save the exact configuration that produced it.

Examples
--------
>>> from swingup.io import load_config
>>> cfg = load_config('preset = "paper"\\n[problem]\\nT = 2.5\\n[lqr]\\nQ = [10, 10, 50, 180]')
>>> case = cfg.to_case()
>>> case.problem.T, case.collocation.n_intervals, case.t_end
(2.5, 125, 4.5)
>>> load_config("[problem]\\nhorizon = 2")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
swingup.errors.ConfigError: unknown key 'horizon' in [problem]; valid keys: T, track, track_end, ..., xT, free_start, T_bounds, min_time_energy
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import re
import tomllib
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .._util.files import atomic_write_text
from ..errors import ConfigError, NumericalError, ResourceLimitError, ShapeError, SwingupError, WeightError
from .config_apparatus import PlantConfig, ScenarioConfig, SensorsConfig
from .schema import Schema, coerce, parse_section, plain, schema_of, section_to_dict, shown, toml_key, toml_value

if TYPE_CHECKING:  # pragma: no cover
    from ..pipeline import Case

# ---------------------------------------------------------------------------------------------- checks
log = logging.getLogger(__name__)


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise ConfigError(message)


def _positive(value: float | int | None, label: str) -> None:
    if value is not None:
        _require(math.isfinite(value) and value > 0, f"{label} must be a positive number, got {value}")


MODEL_MAX = 1e6
"""The largest magnitude of a ``[model]`` parameter (SI units): far beyond any cart pendulum, small
enough that the derived values (``J = m L^2 / 12``, the friction term) stay finite."""


def _physical(value: float | None, label: str, *, zero: bool = False) -> None:
    """A ``[model]`` parameter: finite, positive (``zero``: or 0) and at most :data:`MODEL_MAX`."""
    if value is None:
        return
    low = "non-negative" if zero else "positive"
    _require(
        math.isfinite(value) and (value >= 0 if zero else value > 0) and value <= MODEL_MAX,
        f"{label} must be a {low} number of at most {MODEL_MAX:g} (SI units), got {value}",
    )


_FOLDER_NAME = re.compile(r"[A-Za-z0-9_.+-]{1,100}")


def _folder_name(name: object, what: str, *, fix: str = "") -> str:
    """``name`` if it is one folder name (letters, digits, ``_ - . +``, not ``.`` or ``..``), else raise."""
    if not isinstance(name, str) or _FOLDER_NAME.fullmatch(name) is None or name in (".", ".."):
        raise ConfigError(
            f"{what} must be a single folder name of at most 100 letters, digits, '_', '-', '.', '+' "
            f"(not '.' or '..'), got {name!r}" + (f"; {fix}" if fix else "")
        )
    return name


# ---------------------------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class LinkConfig:
    """Overrides of one link of a cart pendulum (any subset of ``L, a, m, J, d``; SI units)."""

    L: float | None = None
    a: float | None = None
    m: float | None = None
    J: float | None = None
    d: float | None = None

    def __post_init__(self) -> None:
        _physical(self.L, "L")
        _physical(self.m, "m")
        for k in ("a", "J", "d"):
            _physical(getattr(self, k), k, zero=True)


@dataclass(frozen=True)
class ModelConfig:
    """``[model]``: gravity and per-link parameters of the preset's plant.

    Parameters
    ----------
    g : float, optional
        Gravitational acceleration (m/s^2).
    links : tuple of LinkConfig, optional
        One entry per link of the preset (from the cart upward), each overriding the keys it gives.
    l, b : float, optional
        The paper's single pendulum: pivot-to-centre length (m) and friction term (1/s) of eq. (20).
    """

    g: float | None = None
    links: tuple[LinkConfig, ...] | None = None
    l: float | None = None  # noqa: E741 - the paper's symbol, the TOML key [model] l
    b: float | None = None

    def __post_init__(self) -> None:
        _physical(self.g, "[model] g")
        _physical(self.l, "[model] l")
        _physical(self.b, "[model] b", zero=True)
        if self.links is not None and (self.l is not None or self.b is not None):
            raise ConfigError("[model] give either links = [...] or the paper's l and b, not both")
        if self.links is not None:
            _require(len(self.links) >= 1, "[model] links must list at least one link")


@dataclass(frozen=True)
class ProblemConfig:
    """``[problem]``: the transition problem.

    Parameters
    ----------
    T : float or "min", optional
        Horizon (s); ``"min"``: the shortest horizon within ``T_bounds`` on the controller's grid
        (:func:`~swingup.trajectory.solve_min_time`, solved when the case is built; the mesh keeps the
        preset's step).
    track : float, optional
        Bound on the cart position along the reference, ``|x| <= track`` (m).
    track_end : float, optional
        Where the physical track ends, ``|x| = track_end`` (m; default ``track + 0.02``): a run whose
        cart passes it fails, in every simulation (design model, apparatus, tuning). Plan with a
        reserve by giving a ``track`` below it.
    u_max : float, optional
        Bound on the input, ``|u| <= u_max``.
    n_intervals : int, optional
        Collocation mesh intervals (default: the preset's density times ``T``).
    transcription : str, optional
        The method that solves the transition, a name of
        :data:`~swingup.trajectory.transcription.TRANSCRIPTIONS` (default: the preset's,
        ``"hermite_simpson"`` for every built-in case).
    transcription_options : table, optional
        Options of the transcription: the fields of its options dataclass that TOML can express, but
        ``n_intervals`` (for ``hermite_simpson``, :class:`~swingup.trajectory.CollocationOptions`:
        ``tol``, ``constr_viol_tol``, ``max_iter``, ``scaling``); the others keep their defaults.
    defect_tol : float, optional
        The tolerance on the relative dense defect that the refinement meets (default: the
        preset's, ``1e-3`` for the chains; the paper's case is solved once on its mesh, and a
        tolerance makes it refine too).
    reference : {"dense", "paper"}, optional
        What the controller tracks: the collocation interpolant, or the paper's 10 ms samples
        interpolated linearly.
    paper_sample_dt : float, optional
        Sample spacing of the ``paper`` reference (s).
    x0, xT : tuple of float, optional
        Start and end states (default: the preset's, hanging to upright at rest).
    free_start : bool, optional
        Leave the input at ``t = 0`` free (default: the preset's; ``true`` for the chains, ``false``
        for the paper's case); the end input stays 0.
    T_bounds : (float, float), optional
        ``T_min, T_max`` of ``T = "min"`` (default 0.5, 6 s).
    min_time_energy : float, optional
        The weight ``eps`` of ``T + eps * integral (u/u_max)^2 dt`` for ``T = "min"`` (default 1e-3).
    """

    T: float | Literal["min"] | None = None
    track: float | None = None
    track_end: float | None = None
    u_max: float | None = None
    n_intervals: int | None = None
    transcription: str | None = None
    transcription_options: dict[str, Any] | None = None
    defect_tol: float | None = None
    reference: Literal["dense", "paper"] | None = None
    paper_sample_dt: float | None = None
    x0: tuple[float, ...] | None = None
    xT: tuple[float, ...] | None = None
    free_start: bool | None = None
    T_bounds: tuple[float, float] | None = None
    min_time_energy: float | None = None

    def __post_init__(self) -> None:
        for k in ("track", "track_end", "u_max", "paper_sample_dt", "defect_tol"):
            _positive(getattr(self, k), f"[problem] {k}")
        if self.T != "min":
            _positive(self.T, "[problem] T")
        elif self.T_bounds is not None:
            _require(0 < self.T_bounds[0] < self.T_bounds[1], f"[problem] T_bounds need 0 < T_min < T_max, got {list(self.T_bounds)}")
        if self.T != "min" and (self.T_bounds is not None or self.min_time_energy is not None):
            raise ConfigError('[problem] T_bounds and min_time_energy belong to T = "min"; set T = "min" or remove them')
        if self.min_time_energy is not None:
            _require(math.isfinite(self.min_time_energy) and self.min_time_energy >= 0, f"[problem] min_time_energy must be >= 0, got {self.min_time_energy}")
        if self.track is not None and self.track_end is not None:
            _require(
                self.track_end >= self.track,
                f"[problem] track_end = {self.track_end:g} m is inside the planned track = {self.track:g} m; "
                "the physical track must be at least as long as the planning bound",
            )
        if self.n_intervals is not None:
            _require(self.n_intervals >= 2, f"[problem] n_intervals must be at least 2, got {self.n_intervals}")


@dataclass(frozen=True)
class LQRConfig:
    """``[lqr]``: the weights and the design.

    Parameters
    ----------
    Q : list of float or list of lists, optional
        The diagonal of ``Q`` (one entry per state) or the full ``n x n`` matrix.
    R : float, list of float or list of lists, optional
        A number (one input), the diagonal or the full ``m x m`` matrix.
    discrete : bool, optional
        Design the gains in discrete time, one per controller sample (default: the continuous sweep).
    """

    Q: tuple[float, ...] | tuple[tuple[float, ...], ...] | None = None
    R: float | tuple[float, ...] | tuple[tuple[float, ...], ...] | None = None
    discrete: bool | None = None


@dataclass(frozen=True)
class SimulationConfig:
    """``[simulation]``: the step (also the grid of the gain tables) and the run length (s)."""

    dt: float | None = None
    t_end: float | None = None

    def __post_init__(self) -> None:
        _positive(self.dt, "[simulation] dt")
        _positive(self.t_end, "[simulation] t_end")


@dataclass(frozen=True)
class OutputConfig:
    """``[output]``: where and what to write.

    Parameters
    ----------
    dir : str, optional
        Output folder, a relative path that stays below the current working directory (no ``..``
        part, not absolute; default ``out/<name>``): an experiment file may come from someone
        else, and must not choose where on the machine a run writes. ``--out`` on the command line
        takes any folder.
    animation : bool
        Write the animated GIF of the closed loop.
    formats : tuple of str
        Design-table formats (see :data:`swingup.io.tables.FORMATS`).
    """

    dir: str | None = None
    animation: bool = True
    formats: tuple[str, ...] = ("npz", "csv", "mat")

    @staticmethod
    def dir_problem(path: str | os.PathLike[str]) -> str | None:
        """Why ``path`` cannot be an ``[output] dir`` (``None``: it can)."""
        p = PurePath(path)
        if p.is_absolute() or p.anchor:
            return "is absolute"
        if ".." in p.parts:
            return "leaves the current folder through '..'"
        return None

    def __post_init__(self) -> None:
        from .tables import FORMATS

        if self.dir is not None:
            _require(self.dir.strip() != "", "[output] dir must not be empty")
            problem = self.dir_problem(self.dir)
            _require(
                problem is None,
                f"[output] dir {self.dir!r} {problem}: an experiment file writes only below the current folder "
                "(a relative path without '..'); use --out on the command line for another place",
            )
        bad = [f for f in self.formats if f not in FORMATS]
        _require(not bad, f"[output] formats: unknown {bad}; valid formats: {', '.join(FORMATS)}")


@dataclass(frozen=True)
class TrajectoryConfig:
    """``[trajectory]``: how the transition is solved: the multi-start.

    Parameters
    ----------
    multistart : bool, optional
        Solve from every start and keep the best optimum (default: the preset's; on for ``double``).
        Any other key of the section turns it on.
    guesses : list of str, optional
        The named guesses to start from (``linear``, ``smooth``, ``swing``, ``rest``).
    swing_seeds : int, optional
        Sign patterns of the ``swing`` guess.
    horizons : list of float, optional
        Horizon factors (``!= 1``): solved at ``factor * T``, then continued to ``T``.
    criterion : str, optional
        Which optimum is kept: ``objective`` (default), ``largest_gain``, ``peak_input``,
        ``peak_rate``, ``robust`` (the Monte Carlo success on the apparatus, see Notes) or a
        registered one.
    workers : int, optional
        Processes (default 1).
    scheduler : str, optional
        A Dask scheduler address (``"local"`` or ``[tcp://]HOST:PORT``).
    max_iter : int, optional
        IPOPT iteration limit of each start.
    robust_runs : int, optional
        With ``criterion = "robust"``: Monte Carlo runs of each optimum's score (default 200).
    robust_seed : int, optional
        With ``criterion = "robust"``: the seed of the common draws of the scores (default 1).

    Notes
    -----
    ``criterion = "robust"`` scores each local optimum on the apparatus of the file's ``[plant]``,
    ``[sensors]`` and ``[scenario]`` (the paper's rig for what is not given) under its
    ``[scenario.uncertainty]`` (:class:`swingup.analysis.RobustCriterion`).
    """

    multistart: bool | None = None
    guesses: tuple[str, ...] | None = None
    swing_seeds: int | None = None
    horizons: tuple[float, ...] | None = None
    criterion: str | None = None
    workers: int | None = None
    scheduler: str | None = None
    max_iter: int | None = None
    robust_runs: int | None = None
    robust_seed: int | None = None

    def options(self, base: Any) -> Any:
        """The multi-start options: ``base`` (the preset's, or ``None``) with this section's changes."""
        from ..trajectory.multistart import MultiStartOptions

        given = {k: getattr(self, k) for k in ("guesses", "swing_seeds", "horizons", "criterion", "workers", "scheduler", "max_iter")}
        given = {k: v for k, v in given.items() if v is not None}
        if (self.robust_runs is not None or self.robust_seed is not None) and given.get("criterion", getattr(base, "criterion", None)) != "robust":
            raise ConfigError('[trajectory] robust_runs and robust_seed belong to criterion = "robust"; set it or remove them')
        if self.multistart is False:
            if given:
                raise ConfigError(f"[trajectory] multistart = false with {', '.join(sorted(given))}: remove them or the switch")
            return None
        if self.multistart is None and not given:
            return base
        try:
            return dataclasses.replace(base or MultiStartOptions(), **given)
        except ConfigError as exc:
            raise ConfigError(f"[trajectory] {exc}") from None


@dataclass(frozen=True)
class EnsembleConfig:
    """``[ensemble]``: the reference shaped for robustness (:func:`swingup.analysis.robust_reference`).

    The design's reference is re-solved by the ensemble transcription: one input for the nominal
    model and parameter draws from the Monte Carlo's uncertainty, each draw in closed loop with the
    design's gains, their tracking cost in the objective. Used by ``swingup robust``.

    Parameters
    ----------
    enabled : bool, optional
        Turn it on (``--ensemble`` does the same); any other key of the section turns it on too.
    draws : int, optional
        Even number of parameter draws (antithetic pairs; default 4).
    weight : float, optional
        Weight of the draws' mean tracking cost (default 3).
    iterations : int, optional
        Ensemble solves, each with the gains of the previous design (default 1).
    n_intervals : int, optional
        Uniform Hermite-Simpson intervals (default: the design's mesh size).
    seed : int, optional
        Seed of the draws (default 0).
    open_loop : bool, optional
        Draws without feedback (for comparison; over-constrains an unstable swing-up).
    """

    enabled: bool | None = None
    draws: int | None = None
    weight: float | None = None
    iterations: int | None = None
    n_intervals: int | None = None
    seed: int | None = None
    open_loop: bool | None = None

    def __post_init__(self) -> None:
        if self.draws is not None and (self.draws < 2 or self.draws % 2):
            raise ConfigError(f"[ensemble] draws must be an even number >= 2 (antithetic pairs), got {self.draws}")
        if self.weight is not None and not (math.isfinite(self.weight) and self.weight >= 0):
            raise ConfigError(f"[ensemble] weight must be a number >= 0, got {self.weight}")
        if self.iterations is not None and self.iterations < 1:
            raise ConfigError(f"[ensemble] iterations must be >= 1, got {self.iterations}")
        if self.n_intervals is not None and self.n_intervals < 2:
            raise ConfigError(f"[ensemble] n_intervals must be >= 2, got {self.n_intervals}")
        if self.seed is not None and self.seed < 0:
            raise ConfigError(f"[ensemble] seed must be >= 0, got {self.seed}")

    def options(self, *, force: bool = False) -> dict[str, Any] | None:
        """The keyword arguments of :func:`~swingup.analysis.robust_reference`, or ``None`` when off
        (``force``: on, as ``--ensemble`` asks)."""
        given = {k: getattr(self, k) for k in ("draws", "weight", "iterations", "n_intervals", "seed", "open_loop")}
        given = {k: v for k, v in given.items() if v is not None}
        if self.enabled is False and not force:
            if given:
                raise ConfigError(f"[ensemble] enabled = false with {', '.join(sorted(given))}: remove them or the switch")
            return None
        if not (force or self.enabled or given):
            return None
        return {"draws": 4, "weight": 3.0, **given}


@dataclass(frozen=True)
class TuningConfig:
    """``[tuning]``: the weight search of ``swingup tune`` (see :mod:`swingup.tuning`).

    Parameters
    ----------
    variants : tuple of str
        Rows of Table 1 to search: ``"all"`` and/or ``"fixed-R"``.
    free : tuple of str, optional
        Instead of the variants: the names of the free weights (``q11``, ..., ``R``).
    method : {"multistart", "de"}
        Multi-start Nelder-Mead (in the spirit of GlobalSearch) or differential evolution.
    seed : int
    lower, upper : float
        Bounds as factors of the initial weights.
    maxiter, popsize : int
        Differential evolution: generations and population per free weight.
    n_trial, n_local, local_maxfev : int
        Multi-start: Sobol trial points, local searches, evaluations per local search.
    require_success : bool
        A candidate that does not swing up counts as failed (penalty).
    reference : {"dense", "paper"}, optional
        The reference tuned on (default ``"paper"``: 10 ms samples, as the paper); ``None`` keeps
        ``[problem] reference``.
    energy_weight : float, optional
        ``w`` of the energy term (default: the case's, 1e-4).
    feedback_only : bool
        Energy of the feedback part ``u - u_ref`` (default) or of the total command.
    scenarios : {"nominal", "robust", "rig"}
        A named scenario set; ``offset`` and ``mismatch`` add one scenario each.
    offset : dict, optional
        Initial-state offset by state name (an extra scenario).
    mismatch : dict, optional
        Plant parameter factors by parameter name (an extra scenario).
    workers : int, optional
        Local worker processes (default: the CPUs available).
    scheduler : str, optional
        Address of a Dask scheduler to run the evaluations on.
    """

    variants: tuple[str, ...] = ("all", "fixed-R")
    free: tuple[str, ...] | None = None
    method: Literal["multistart", "de"] = "multistart"
    seed: int = 0
    lower: float = 0.01
    upper: float = 10.0
    maxiter: int = 30
    popsize: int = 10
    n_trial: int = 256
    n_local: int = 4
    local_maxfev: int = 300
    require_success: bool = True
    reference: Literal["dense", "paper"] | None = "paper"
    energy_weight: float | None = None
    feedback_only: bool = True
    scenarios: Literal["nominal", "robust", "rig"] = "nominal"
    offset: dict[str, float] | None = None
    mismatch: dict[str, float] | None = None
    workers: int | None = None
    scheduler: str | None = None

    def __post_init__(self) -> None:
        bad = [v for v in self.variants if v not in ("all", "fixed-R")]
        _require(bool(self.variants) and not bad, f"[tuning] variants: unknown {bad}; valid: all, fixed-R")
        _require(0 < self.lower < self.upper, f"[tuning] need 0 < lower < upper, got {self.lower}, {self.upper}")
        _require(self.maxiter >= 1 and self.popsize >= 2, "[tuning] maxiter must be >= 1 and popsize >= 2")
        _require(self.n_trial >= 2 and self.n_local >= 1 and self.local_maxfev >= 1, "[tuning] need n_trial >= 2, n_local >= 1, local_maxfev >= 1")
        _require(self.energy_weight is None or self.energy_weight >= 0, "[tuning] energy_weight must be >= 0")
        _require(self.workers is None or self.workers >= 1, "[tuning] workers must be at least 1")
        _require(self.seed >= 0, f"[tuning] seed must be a whole number >= 0, got {self.seed}")
        if self.scheduler is not None:
            from ..simulation.batch import check_scheduler_address

            check_scheduler_address(self.scheduler)


BUILTIN_SECTIONS: tuple[tuple[str, type], ...] = (
    ("model", ModelConfig),
    ("problem", ProblemConfig),
    ("lqr", LQRConfig),
    ("simulation", SimulationConfig),
    ("output", OutputConfig),
    ("trajectory", TrajectoryConfig),
    ("ensemble", EnsembleConfig),
    ("tuning", TuningConfig),
    ("plant", PlantConfig),  # the apparatus (swingup.io.config_apparatus)
    ("sensors", SensorsConfig),
    ("scenario", ScenarioConfig),
)
"""Every built-in section of an experiment file, in the order a file is written: the one list of them."""

TOP_LEVEL_KEYS: tuple[str, ...] = ("preset", "links", "name")
"""Keys allowed outside any section."""

SECTIONS: dict[str, type] = {}
"""The section registry: name -> frozen dataclass. It holds :data:`BUILTIN_SECTIONS` (registered at the
end of this module, and nowhere else) and whatever :func:`register_section` adds."""


def register_section(name: str, cls: type | None = None, *, replace: bool = False) -> Any:
    """Register a section ``[name]`` parsed into the frozen dataclass ``cls``.

    Usable as a call, ``register_section("tuning", TuningConfig)``, or as a class decorator,
    ``@register_section("tuning")``. Registering the same class again is a no-op; ``replace``
    registers another class under a taken name (a section rebuilt from a registry). The keys of the
    section are the dataclass's init fields (:func:`swingup.io.schema.schema_of`: their types,
    defaults and docstring descriptions).

    Raises
    ------
    ConfigError
        If ``name`` is not a bare TOML key, clashes with a top-level key or another section, or
        ``cls`` is not a frozen dataclass whose fields TOML can express.
    """

    def add(c: type) -> type:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in TOP_LEVEL_KEYS:
            raise ConfigError(f"cannot register a section named {name!r}")
        if not (isinstance(c, type) and dataclasses.is_dataclass(c)):
            raise ConfigError(f"section [{name}] needs a dataclass, got {c!r}")
        if not c.__dataclass_params__.frozen:  # type: ignore[attr-defined]
            raise ConfigError(f"section [{name}] needs a frozen dataclass, @dataclass(frozen=True); {c.__name__} is not frozen")
        if name in SECTIONS and SECTIONS[name] is not c and not replace:
            raise ConfigError(f"section [{name}] is already registered to {SECTIONS[name].__name__}")
        schema_of(c)  # every field readable from TOML, or a ConfigError naming the field
        SECTIONS[name] = c
        return c

    return add if cls is None else add(cls)


# ---------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class ExperimentConfig:
    """A parsed experiment file: the preset and one dataclass per section.

    Parameters
    ----------
    preset : str
        A built-in case of :data:`swingup.pipeline.CASES` (``paper``, ``double``, ``triple``,
        ``quadruple``, ``quintuple``, ``chain``).
    links : int, optional
        The number of links of the ``chain`` preset (default 4); another preset takes only its own.
    name : str, optional
        Case name, used for the output folder ``out/<name>/``.
    sections : mapping of str to dataclass
        Section name -> parsed section; missing sections are filled with their defaults.
    source : str, optional
        The file the configuration was read from (not part of equality).
    plant_file : str, optional
        A plant file named on the command line (``--plant-file``; not part of equality); it takes
        the place of ``[plant] file``.

    Notes
    -----
    With a plant file (:mod:`swingup.io.plant_file`) the case is the plant file's, and ``preset``
    and ``[model]`` do not apply (a ``[model]`` section is an error). Sections are attributes: ``cfg.model``, ``cfg.problem``, ``cfg.lqr``, ``cfg.simulation``,
    ``cfg.output`` and any registered section (``cfg.tuning``, ...).
    """

    preset: str = "paper"
    name: str | None = None
    sections: Mapping[str, Any] = field(default_factory=dict)
    links: int | None = None
    source: str | None = field(default=None, compare=False)
    plant_file: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        from ..pipeline import CASES

        if not isinstance(self.preset, str) or self.preset not in CASES:
            raise ConfigError(f"unknown preset {self.preset!r}; valid presets: {', '.join(CASES)}")
        if self.links is not None:
            from ..models.families.presets import MAX_CHAIN_LINKS

            if isinstance(self.links, bool) or not isinstance(self.links, int) or not 2 <= self.links <= MAX_CHAIN_LINKS:
                raise ConfigError(f"links must be a whole number from 2 to {MAX_CHAIN_LINKS}, got {self.links!r}")
        if self.name is not None:
            _folder_name(self.name, "name")
        given = dict(self.sections)
        unknown = [k for k in given if k not in SECTIONS]
        if unknown:
            raise ConfigError(f"unknown section [{unknown[0]}]; valid sections: {', '.join(SECTIONS)}")
        full: dict[str, Any] = {}
        for key, cls in SECTIONS.items():
            obj = given.get(key)
            if obj is None:
                obj = cls()
            elif isinstance(obj, Mapping):
                obj = parse_section(cls, obj, key)
            elif not isinstance(obj, cls):
                raise ConfigError(f"section [{key}] must be a {cls.__name__}, got {type(obj).__name__}")
            full[key] = obj
        object.__setattr__(self, "sections", types.MappingProxyType(full))

    def __getattr__(self, name: str) -> Any:
        sections = self.__dict__.get("sections")
        if sections is not None and name in sections:
            return sections[name]
        raise AttributeError(f"{type(self).__name__!s} has no attribute or section {name!r}")

    # typed access to the built-in sections
    @property
    def model(self) -> ModelConfig:
        """``[model]``."""
        return self.sections["model"]

    @property
    def problem(self) -> ProblemConfig:
        """``[problem]``."""
        return self.sections["problem"]

    @property
    def trajectory(self) -> TrajectoryConfig:
        """``[trajectory]``."""
        return self.sections["trajectory"]

    @property
    def lqr(self) -> LQRConfig:
        """``[lqr]``."""
        return self.sections["lqr"]

    @property
    def simulation(self) -> SimulationConfig:
        """``[simulation]``."""
        return self.sections["simulation"]

    @property
    def output(self) -> OutputConfig:
        """``[output]``."""
        return self.sections["output"]

    @property
    def case_name(self) -> str:
        """``name``, else the stem of the source file (or of the plant file), else the preset (a chain:
        by its number of links)."""
        if self.name is not None:
            return self.name
        named = Path(self.source) if self.source is not None else self.plant_file_path()
        if named is not None:
            stem = named.stem
            return _folder_name(stem, f"the case name {stem!r} from the file name {named.name!r}", fix="set name = \"...\" in the file")
        if self.preset == "chain" and self.links is not None:
            from ..models.families.presets import CHAIN_NAMES

            return CHAIN_NAMES.get(self.links, f"chain{self.links}")
        return self.preset

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str | None = None) -> ExperimentConfig:
        """Parse a decoded TOML document (top-level keys and section tables)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a configuration must be a table, got {type(data).__name__}")
        top: dict[str, Any] = {}
        sections: dict[str, Any] = {}
        for key, value in data.items():
            if key == "links":
                top[key] = coerce(value, int, key)
            elif key in TOP_LEVEL_KEYS:
                top[key] = coerce(value, str, key)
            elif key in SECTIONS:
                if not isinstance(value, Mapping):
                    raise ConfigError(f"{key} must be a section [{key}], got {shown(value)}")
                sections[key] = parse_section(SECTIONS[key], value, key)
            elif isinstance(value, Mapping):
                raise ConfigError(f"unknown section [{key}]; valid sections: {', '.join(SECTIONS)}")
            else:
                raise ConfigError(
                    f"unknown top-level key {key!r}; valid top-level keys: {', '.join(TOP_LEVEL_KEYS)}; "
                    f"sections: {', '.join(SECTIONS)}"
                )
        return cls(preset=top.get("preset", "paper"), name=top.get("name"), sections=sections, source=source, links=top.get("links"))

    def with_values(self, section: str, **changes: Any) -> ExperimentConfig:
        """A copy with some keys of one section changed (values are type-checked like the file's).

        Examples
        --------
        >>> from swingup.io import ExperimentConfig
        >>> ExperimentConfig().with_values("problem", reference="paper").problem.reference
        'paper'
        """
        if section not in SECTIONS:
            raise ConfigError(f"unknown section [{section}]; valid sections: {', '.join(SECTIONS)}")
        table = section_to_dict(self.sections[section])
        table.update({k: plain(v) for k, v in changes.items()})
        table = {k: v for k, v in table.items() if v is not None}
        new: object = parse_section(SECTIONS[section], table, section)
        return dataclasses.replace(self, sections={**self.sections, section: new})

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """The configuration as plain data (``None`` values and empty sections left out)."""
        out: dict[str, Any] = {"preset": self.preset}
        if self.links is not None:
            out["links"] = self.links
        if self.name is not None:
            out["name"] = self.name
        for key, obj in self.sections.items():
            table = section_to_dict(obj)
            if table:
                out[key] = table
        return out

    def to_toml(self, *, comment: str | None = None) -> str:
        """The configuration as a TOML document that :func:`load_config` reads back equal."""
        lines: list[str] = []
        if comment:
            lines += [f"# {c}" if c else "#" for c in comment.splitlines()]
        data = self.to_dict()
        for key in TOP_LEVEL_KEYS:
            if key in data:
                lines.append(f"{key} = {toml_value(data[key])}")
        for key in SECTIONS:
            if key not in data:
                continue
            lines += ["", f"[{key}]"]
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in data[key].items()]
        return "\n".join(lines) + "\n"

    def write_toml(self, path: str | os.PathLike[str], *, comment: str | None = None) -> Path:
        """Write :meth:`to_toml` to ``path`` (atomically: a temporary file in its folder, renamed); returns the path."""
        return atomic_write_text(path, self.to_toml(comment=comment))

    # ------------------------------------------------------------------ case
    def plant_file_path(self) -> Path | None:
        """The plant file of this configuration: ``--plant-file``, else ``[plant] file`` relative to the
        experiment file's folder (``None``: the preset's plant)."""
        if self.plant_file is not None:
            return Path(self.plant_file)
        plant = self.sections.get("plant")
        name = getattr(plant, "file", None)
        if name is None:
            return None
        return (Path(self.source).parent if self.source else Path(".")) / name

    def base_case(self) -> Case:
        """The case the sections override: the plant file's (:meth:`plant_file_path`), else the preset's."""
        from ..pipeline import get_case

        path = self.plant_file_path()
        if path is None:
            return get_case(self.preset, links=self.links)
        if self.model != ModelConfig():
            raise ConfigError(
                "[model] overrides the parameters of the cart-pendulum presets; a plant file's parameters are its own: "
                "change them in the plant file"
            )
        from .plant_file import load_plant_file

        return load_plant_file(path).case(self.name)

    def _robust_criterion(self) -> Any:
        """The multi-start criterion ``robust`` on this file's apparatus and uncertainty."""
        from ..analysis.robustness import SCORE_RUNS, SCORE_SEED, RobustCriterion
        from .config_apparatus import scenario_from_config, uncertainty_from_config

        tc = self.trajectory
        return RobustCriterion(
            scenario=scenario_from_config(self, rig_defaults=True),
            uncertainty=uncertainty_from_config(self)[0],
            runs=SCORE_RUNS if tc.robust_runs is None else tc.robust_runs,
            seed=SCORE_SEED if tc.robust_seed is None else tc.robust_seed,
        )

    def to_case(self) -> Case:
        """Build the :class:`~swingup.pipeline.Case`: the preset's case with this file's overrides.

        Raises
        ------
        ConfigError
            For overrides that do not fit the preset (number of links, size of ``Q``, a step that
            does not divide the horizon, ...).
        """
        from ..trajectory.retry import RetryOptions

        base = self.base_case()
        system = _build_system(base.system, self.model, self.preset)
        pc = self.problem
        prob0 = base.problem
        T0 = prob0.T
        T = pc.T if isinstance(pc.T, (int, float)) else T0
        changes: dict[str, Any] = {"system": system, "T": T}
        if pc.free_start is not None:
            changes["u0"] = None if pc.free_start else np.zeros(system.n_inputs)
        if pc.u_max is not None:
            m = system.n_inputs
            changes["u_bounds"] = (-pc.u_max * np.ones(m), pc.u_max * np.ones(m))
        if pc.track is not None:
            if "x" not in system.state_names:
                raise ConfigError(f"[problem] track bounds the state 'x', which preset {self.preset!r} does not have")
            changes["state_bounds"] = {**prob0.state_bounds, "x": (-pc.track, pc.track)}
        n = system.n_states
        for key in ("x0", "xT"):
            v = getattr(pc, key)
            if v is not None:
                if len(v) != n:
                    raise ConfigError(
                        f"[problem] {key} needs {n} entries ({', '.join(system.state_names)}), got {len(v)}"
                    )
                changes[key] = np.asarray(v, dtype=float)
        try:
            problem = prob0.replace(**changes)
        except SwingupError as exc:
            raise ConfigError(f"[problem] {exc}") from exc

        transcription = pc.transcription if pc.transcription is not None else base.transcription
        coll = base.collocation
        if transcription != base.transcription:  # the new method's defaults on the preset's mesh size
            from ..trajectory.transcription import get_transcription, options_intervals

            try:
                member = get_transcription(transcription)
            except ConfigError as exc:
                raise ConfigError(f"[problem] {exc}") from None
            coll = dataclasses.replace(member.options_type(), n_intervals=options_intervals(coll))
        if pc.n_intervals is not None:
            coll = dataclasses.replace(coll, n_intervals=pc.n_intervals, mesh=None)
        elif T != T0 and coll.mesh is None:
            coll = dataclasses.replace(coll, n_intervals=max(2, int(round(coll.n_intervals * T / T0))))
        if pc.transcription_options:
            if "n_intervals" in pc.transcription_options:
                raise ConfigError("[problem] transcription_options: the mesh is [problem] n_intervals; give n_intervals there")
            coll = transcription_schema(transcription).replace(coll, pc.transcription_options, "[problem] transcription_options")

        sc = self.simulation
        dt = sc.dt if sc.dt is not None else base.dt
        reference = pc.reference if pc.reference is not None else base.reference
        sample_dt = pc.paper_sample_dt if pc.paper_sample_dt is not None else base.paper_sample_dt
        robust = base.robust
        multistart = self.trajectory.options(None if robust is None else robust.multistart)
        if multistart is not None and multistart.criterion == "robust":  # scored on this file's apparatus
            multistart = dataclasses.replace(multistart, criterion=self._robust_criterion())
        if robust is not None or multistart is not None:
            robust = dataclasses.replace(robust or RetryOptions(), multistart=multistart)
        if pc.defect_tol is not None:
            robust = dataclasses.replace(robust or RetryOptions(), defect_tol=pc.defect_tol)
        if pc.T == "min":
            T, problem, coll = _min_time(problem, coll, transcription, pc, sample_dt if reference == "paper" else dt)
        t_end = sc.t_end if sc.t_end is not None else base.t_end - T0 + T
        _check_divides(T, dt, "[problem] T", "[simulation] dt")
        _check_divides(t_end, dt, "[simulation] t_end", "[simulation] dt")
        if t_end < T:
            raise ConfigError(f"[simulation] t_end = {t_end:g} s is shorter than the horizon T = {T:g} s; raise it")
        if reference == "paper":
            _check_divides(T, sample_dt, "[problem] T", "[problem] paper_sample_dt")
        margin = base.track_margin
        if pc.track_end is not None:
            xb = problem.state_bounds.get("x")
            if xb is None:
                raise ConfigError("[problem] track_end needs a track (a bound on 'x'), which this case does not have")
            margin = pc.track_end - float(min(-xb[0], xb[1]))
            _require(margin >= 0, f"[problem] track_end = {pc.track_end:g} m is inside the planned track {float(xb[1]):g} m")

        Q, R = base.Q, base.R
        if self.lqr.Q is not None:
            Q = _weight(self.lqr.Q, n, "Q", system.state_names)
        elif n != base.Q.shape[0]:  # pragma: no cover - the number of states follows the preset
            raise ConfigError(f"[lqr] give Q for the {n} states {', '.join(system.state_names)}")
        if self.lqr.R is not None:
            R = _weight(self.lqr.R, system.n_inputs, "R", system.input_names)
        from .._util.checks import check_weights

        try:
            check_weights(Q, R, n, system.n_inputs)
        except (ShapeError, WeightError, NumericalError) as exc:
            raise ConfigError(f"[lqr] {exc}") from exc
        try:
            case = base.replace(
                name=self.case_name,
                problem=problem,
                Q=Q,
                R=R,
                reference=reference,
                paper_sample_dt=sample_dt,
                dt=dt,
                t_end=t_end,
                collocation=coll,
                track_margin=margin,
                transcription=transcription,
                discrete=base.discrete if self.lqr.discrete is None else bool(self.lqr.discrete),
                robust=robust,
            )
        except (ConfigError, ResourceLimitError):
            raise
        except SwingupError as exc:
            raise ConfigError(str(exc)) from exc
        # the names in [plant] mismatch and [scenario] are checked whether or not an apparatus stage runs
        from .config_apparatus import scenario_from_config

        scenario_from_config(self, rig_defaults=True).check_names(case.system, case.t_end)
        return case

    def resolved(self, case: Case | None = None) -> ExperimentConfig:
        """This configuration with every value filled in from the case it builds.

        Writing the result with :meth:`to_toml` records exactly what a run used; loading that file
        builds the same case again. Sections other than the built-in five are kept as they are.
        """
        c = self.to_case() if case is None else case
        system = c.system
        model = self.model
        from ..models.families.cart_pendulum import is_cart_pendulum

        if is_cart_pendulum(system):
            from ..models import links_from_params

            g, links = links_from_params(system.params)
            model = ModelConfig(
                g=g, links=tuple(LinkConfig(L=ln.L, a=ln.a, m=ln.m, J=ln.J, d=ln.d) for ln in links)
            )
        prob = c.problem
        xb = prob.state_bounds.get("x")
        problem = ProblemConfig(
            T=prob.T,
            free_start=prob.u0 is None,
            track=None if xb is None else float(min(-xb[0], xb[1])),
            track_end=c.track,
            u_max=None if prob.u_bounds is None else float(np.min(np.abs(np.concatenate(prob.u_bounds)))),
            n_intervals=int(c.collocation.n_intervals) if c.collocation.mesh is None else None,
            transcription=c.transcription,
            transcription_options=transcription_schema(c.transcription).to_dict(c.collocation, changed_only=True) or None,
            defect_tol=None if c.robust is None else float(c.robust.defect_tol),
            reference=c.reference,  # type: ignore[arg-type]
            paper_sample_dt=float(c.paper_sample_dt),
            x0=tuple(float(v) for v in prob.x0),
            xT=tuple(float(v) for v in prob.xT),
        )
        lqr = LQRConfig(Q=_weight_out(c.Q), R=_weight_out(c.R), discrete=c.discrete or None)
        sim = SimulationConfig(dt=float(c.dt), t_end=float(c.t_end))
        sections = {**self.sections, "model": model, "problem": problem, "lqr": lqr, "simulation": sim}
        if getattr(self.sections.get("plant"), "file", None) is not None:
            # a path relative to this file's folder means nothing next to the written copy: the run's
            # summary records the plant file (name, SHA-256), and --plant-file names it again
            sections["plant"] = dataclasses.replace(self.sections["plant"], file=None)
        return ExperimentConfig(
            preset=self.preset, name=c.name, sections=sections, source=self.source, plant_file=self.plant_file, links=self.links
        )


def transcription_schema(name: str) -> Schema:
    """The keys of ``[problem] transcription_options`` for the transcription ``name``: the fields of its
    options dataclass that TOML can express, but ``n_intervals`` (``[problem] n_intervals``).

    Raises
    ------
    ConfigError
        For a name that is not a registered transcription (the message lists the valid ones).

    Examples
    --------
    >>> from swingup.io import transcription_schema
    >>> transcription_schema("hermite_simpson").names
    ('tol', 'constr_viol_tol', 'max_iter', 'scaling', 'path_bounds', 'warm_start')
    """
    from ..trajectory.transcription import get_transcription

    try:
        member = get_transcription(name)
    except ConfigError as exc:
        raise ConfigError(f"[problem] {exc}") from None
    return schema_of(member.options_type, toml_only=True, exclude=("n_intervals",))


def _min_time(problem: Any, coll: Any, transcription: str, pc: ProblemConfig, grid: float) -> tuple[float, Any, Any]:
    """``[problem] T = "min"``: the shortest horizon, the problem at it and options starting from its solution."""
    from ..trajectory import MinTimeOptions, solve_min_time
    from ..trajectory.transcription import options_intervals

    h = problem.T / options_intervals(coll)
    kw: dict[str, Any] = {"dt": grid, "interval": h}
    if pc.T_bounds is not None:
        kw["T_bounds"] = pc.T_bounds
    if pc.min_time_energy is not None:
        kw["energy_weight"] = pc.min_time_energy
    res = solve_min_time(problem, coll, MinTimeOptions(**kw), transcription=transcription)
    log.info("[problem] T = \"min\": %s", res.summary())
    n = max(2, int(round(res.T / h)))
    return res.T, problem.replace(T=res.T), dataclasses.replace(coll, n_intervals=n, mesh=None, initial_guess=res.trajectory)


def _check_divides(T: float, dt: float, what: str, step: str) -> None:
    k = T / dt
    if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
        raise ConfigError(f"{what} = {T:g} s is not a whole number of {step} = {dt:g} s steps; pick values that divide")


def _weight(value: Any, size: int, name: str, names: tuple[str, ...]) -> np.ndarray:
    if isinstance(value, (list, tuple)) and any(isinstance(row, (list, tuple)) for row in value):
        lengths = [len(row) if isinstance(row, (list, tuple)) else 1 for row in value]
        if len(value) != size or any(k != size for k in lengths):
            raise ConfigError(
                f"[lqr] {name} as a matrix must be {size} x {size} ({', '.join(names)}); got {len(value)} rows "
                f"of lengths {', '.join(map(str, lengths))}"
            )
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 1:
        if arr.shape != (size,):
            raise ConfigError(
                f"[lqr] {name} as a list is the diagonal and needs {size} entries ({', '.join(names)}), got {arr.size}"
            )
        return np.diag(arr)
    if arr.shape != (size, size):
        raise ConfigError(f"[lqr] {name} as a matrix must be {size} x {size} ({', '.join(names)}), got {arr.shape}")
    return arr


def _weight_out(M: np.ndarray) -> tuple[float, ...] | tuple[tuple[float, ...], ...]:
    M = np.asarray(M, dtype=float)
    if np.array_equal(M, np.diag(np.diag(M))):
        return tuple(float(v) for v in np.diag(M))
    return tuple(tuple(float(v) for v in row) for row in M)


def _is_rod(L: float, a: float, m: float, J: float) -> bool:
    return math.isclose(a, L / 2.0, rel_tol=1e-12) and math.isclose(J, m * L**2 / 12.0, rel_tol=1e-12)


def _build_system(system0: Any, model: ModelConfig, preset: str) -> Any:
    """The preset's plant with the ``[model]`` overrides (same symbolic model, new parameter values)."""
    if model == ModelConfig():
        return system0
    from ..models.families.cart_pendulum import is_cart_pendulum

    if not is_cart_pendulum(system0):  # pragma: no cover - all presets are cart pendulums
        raise ConfigError(f"[model] overrides need a cart-pendulum preset; {preset!r} is not one")
    from ..models import Link, links_from_params

    g0, links0 = links_from_params(system0.params)
    n = len(links0)
    g = model.g if model.g is not None else g0
    links = list(links0)
    if model.l is not None or model.b is not None:
        if n != 1:
            raise ConfigError(
                f"[model] l and b describe the paper's single pendulum; preset {preset!r} has {n} links: "
                "give links = [{L = .., a = .., m = .., J = .., d = ..}, ...] instead"
            )
        ln = links0[0]
        a = model.l if model.l is not None else ln.a  # the paper's l: pivot to centre
        b = model.b if model.b is not None else (ln.d / ((4.0 / 3.0) * ln.m * ln.a**2) if ln.a > 0 else 0.0)
        L = 2.0 * a
        links = [Link(L=L, a=a, m=ln.m, J=ln.m * L**2 / 12.0, d=b * (4.0 / 3.0) * ln.m * a**2)]
    elif model.links is not None:
        if len(model.links) != n:
            raise ConfigError(
                f"[model] links lists {len(model.links)} links, preset {preset!r} has {n}; "
                "give one entry per link (or choose the preset with that many links: paper, double, triple)"
            )
        links = []
        for i, (ln, ov) in enumerate(zip(links0, model.links, strict=True)):
            L = ov.L if ov.L is not None else ln.L
            m = ov.m if ov.m is not None else ln.m
            rod = _is_rod(ln.L, ln.a, ln.m, ln.J)
            a = ov.a if ov.a is not None else (L / 2.0 if rod else ln.a)
            J = ov.J if ov.J is not None else (m * L**2 / 12.0 if rod else ln.J)
            d = ov.d if ov.d is not None else ln.d
            try:
                links.append(Link(L=L, a=a, m=m, J=J, d=d))
            except SwingupError as exc:
                raise ConfigError(f"[model] links[{i}]: {exc}") from exc
    values = {"g": g}
    for i, ln in enumerate(links):
        for k in ("L", "a", "m", "J", "d"):
            values[f"{k}{i + 1}"] = float(getattr(ln, k))
    return system0.with_params(**values)


def _is_file(text: str) -> bool:
    try:
        return Path(text).is_file()
    except (OSError, ValueError):
        return False


def load_config(source: str | os.PathLike[str] | Mapping[str, Any]) -> ExperimentConfig:
    """Read an experiment configuration.

    Parameters
    ----------
    source : path-like, str or mapping
        A path to a TOML file (a :class:`~pathlib.Path`, or a string naming an existing file or
        ending in ``.toml``), TOML text, or an already decoded mapping.

    Returns
    -------
    ExperimentConfig

    Raises
    ------
    ConfigError
        If the file is missing or not valid TOML, or for unknown sections/keys and wrong types.
    """
    if isinstance(source, Mapping):
        return ExperimentConfig.from_dict(source)
    path: Path | None = None
    if isinstance(source, os.PathLike):
        path = Path(source)
    elif isinstance(source, str):
        if "\n" not in source and (source.strip().endswith(".toml") or _is_file(source)):
            path = Path(source.strip())
    else:
        raise ConfigError(f"load_config needs a path, TOML text or a mapping, got {type(source).__name__}")
    if path is None:
        return ExperimentConfig.from_dict(_parse_toml(str(source), "the configuration"))
    if not path.is_file():
        raise ConfigError(f"configuration file {str(path)!r} not found")
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{path}: {size} bytes is not an experiment file (at most {MAX_CONFIG_BYTES // 1024**2} MiB); check the path"
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the configuration file {str(path)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (some Windows editors write one) is not part of the text
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}): TOML files are UTF-8; "
            "save it as UTF-8 (or check that it is the configuration and not a binary file)"
        ) from None
    data = _parse_toml(text, str(path))
    try:
        return ExperimentConfig.from_dict(data, source=str(path))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


MAX_CONFIG_BYTES = 16 * 1024**2
"""The largest experiment file read (an experiment file is a few hundred bytes)."""

MAX_NESTING = 16
"""The deepest nesting of tables and arrays in an experiment file (the deepest valid key is 4 levels)."""


def _parse_toml(text: str, where: str) -> dict[str, Any]:
    """Decode TOML text; every fault is a :class:`ConfigError` that names ``where``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: arrays or tables nested too deeply (at most {MAX_NESTING} levels)") from None
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:  # without recursion: a deep document must not exhaust the stack here either
        value, depth = stack.pop()
        if depth > MAX_NESTING:
            raise ConfigError(f"{where}: arrays or tables nested more than {MAX_NESTING} levels deep; no key needs that")
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return data


# ---------------------------------------------------------------------------------------------- registry
for _name, _cls in BUILTIN_SECTIONS:
    register_section(_name, _cls)
del _name, _cls
