"""Transcriptions of a transition problem into a nonlinear program: the protocol and the registry.

A *transcription* turns a :class:`~swingup.trajectory.problem.TransitionProblem` into an NLP on a
mesh of knots ``0 = t_0 < ... < t_N = T``, solves it and returns a
:class:`~swingup.trajectory.result.Trajectory` whose ``reference`` is the method's own interpolant
(any :class:`~swingup.trajectory.reference.Reference`). Everything above this layer (the retries,
the continuation, the refinement, :class:`~swingup.pipeline.Case`) talks to a transcription only
through :class:`Transcription`, so a new method is one file:

1. write a module with an options dataclass (with the fields of :class:`TranscriptionOptions`) and
   a class with ``name``, ``options_type``, ``guesses``, ``solve`` and ``refine``; reuse
   :mod:`swingup.trajectory.nlp` (mesh, bounds, scales, IPOPT options and status, statistics) and
   :mod:`swingup.trajectory.guesses` (:func:`~swingup.trajectory.guesses.initial_values`);
2. end it with ``register_transcription(member.name, member)``;
3. add the module to the import list at the end of this file (a member defined elsewhere, e.g. in a
   user's script or a test, registers itself the same way, without touching this package).

The built-in members: ``hermite_simpson``
(:mod:`~swingup.trajectory.transcription.hermite_simpson`), ``multiple_shooting``
(:mod:`~swingup.trajectory.transcription.multiple_shooting`) and ``lgr``, Legendre-Gauss-Radau
collocation with hp mesh refinement (:mod:`~swingup.trajectory.transcription.lgr`).

Examples
--------
>>> from swingup.trajectory import TRANSCRIPTIONS, get_transcription
>>> sorted(TRANSCRIPTIONS)
['hermite_simpson', 'lgr', 'multiple_shooting']
>>> get_transcription("hermite_simpson").options_type.__name__
'CollocationOptions'
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from ..._util.names import check_identifier
from ...errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from ..guesses import GuessLike
    from ..problem import TransitionProblem
    from ..refine import DefectReport
    from ..result import Trajectory

@runtime_checkable
class TranscriptionOptions(Protocol):
    """The fields every transcription's options dataclass has (the layer above uses only these).

    Attributes
    ----------
    n_intervals : int
        Number of mesh intervals (uniform mesh unless ``mesh`` is given).
    mesh : ndarray or None
        Explicit knot times from 0 to ``T`` (overrides ``n_intervals``); the refinement sets it.
    max_iter : int
        The solver's iteration limit (the retries lower it for their attempts).
    initial_guess : Trajectory or None
        A previous solution to start from (the retries try it first).
    """

    n_intervals: int
    mesh: np.ndarray | None
    max_iter: int
    initial_guess: Trajectory | None


@runtime_checkable
class Transcription(Protocol):
    """A method that turns a transition problem into a solved :class:`~swingup.trajectory.result.Trajectory`.

    Attributes
    ----------
    name : str
        The registry name (an identifier), also recorded as ``Trajectory.transcription``.
    options_type : type
        A frozen dataclass, constructible without arguments (the defaults), with the fields of
        :class:`TranscriptionOptions`; ``Case.collocation`` holds one.
    guesses : tuple of str
        The named guesses (:data:`~swingup.trajectory.guesses.GUESSES`) it accepts; a function
        ``(problem, mesh) -> (X, U, Uc)`` and a previous :class:`Trajectory` (of any
        transcription) are always accepted.
    """

    name: str
    options_type: type
    guesses: tuple[str, ...]

    def solve(
        self, problem: TransitionProblem, options: Any | None = None, *, guess: GuessLike | None = None
    ) -> Trajectory:  # pragma: no cover - protocol
        """Solve ``problem`` once on the options' mesh.

        Parameters
        ----------
        problem : TransitionProblem
        options : options_type, optional
            Default: ``options_type()``.
        guess : str, callable or Trajectory, optional
            Overrides the guess the options name (``initial_guess`` and the method's default).

        Returns
        -------
        Trajectory
            With ``transcription`` set to :attr:`name`, ``knots`` the mesh, the boundary conditions
            met exactly at ``0`` and ``T`` and ``stats.max_knot_defect`` the method's constraint
            violation at the solution.

        Raises
        ------
        TransitionInfeasibleError, SolverError
            As :func:`swingup.trajectory.nlp.run_ipopt` (or the method's own solver) reports them.
        """

    def refine(
        self, traj: Trajectory, options: Any, defect: DefectReport, tol: float
    ) -> Any | None:  # pragma: no cover - protocol
        """Options for a finer solve of the same problem, or ``None`` when the method cannot refine further.

        Parameters
        ----------
        traj : Trajectory
            The current solution (solved with ``options``); the next solve starts from it.
        options : options_type
        defect : DefectReport
            Its dense defect, with the worst relative defect per mesh interval (``per_interval``,
            one per interval of ``traj.knots``).
        tol : float
            The tolerance on the relative dense defect.
        """


TRANSCRIPTIONS: dict[str, Transcription] = {}
"""The registered transcriptions by name (filled by :func:`register_transcription`)."""


def register_transcription(name: str, member: Transcription, *, replace: bool = False) -> Transcription:
    """Add a transcription to :data:`TRANSCRIPTIONS` under ``name`` (which must be ``member.name``).

    Parameters
    ----------
    name : str
        An identifier (letters, digits, ``_``; at most 64 characters).
    member : Transcription
    replace : bool
        Allow replacing a member registered under the same name.

    Returns
    -------
    Transcription
        ``member``.

    Raises
    ------
    ConfigError
        A bad name, a member that does not have the protocol's attributes, options that are not a
        default-constructible dataclass with the shared fields, an unknown named guess, or a name
        already taken (without ``replace``).
    """
    check_identifier(name, "transcription name", error=ConfigError)
    if not isinstance(member, Transcription):
        missing = [a for a in ("name", "options_type", "guesses", "solve", "refine") if not hasattr(member, a)]
        raise ConfigError(f"transcription {name!r} lacks {', '.join(missing)} of the Transcription protocol")
    if member.name != name:
        raise ConfigError(f"transcription {name!r} must be registered under its own name {member.name!r}")
    opts_type = member.options_type
    if not (isinstance(opts_type, type) and dataclasses.is_dataclass(opts_type)):
        raise ConfigError(f"transcription {name!r}: options_type must be a dataclass, got {opts_type!r}")
    fields = {f.name for f in dataclasses.fields(opts_type)}
    lacking = [k for k in ("n_intervals", "mesh", "max_iter", "initial_guess") if k not in fields]
    if lacking:
        raise ConfigError(f"transcription {name!r}: options_type {opts_type.__name__} lacks the fields {', '.join(lacking)}")
    from ..guesses import GUESSES

    bad = [g for g in member.guesses if g not in GUESSES]
    if bad:
        raise ConfigError(f"transcription {name!r} accepts unknown guesses {bad}; valid: {', '.join(GUESSES)}")
    if name in TRANSCRIPTIONS and TRANSCRIPTIONS[name] is not member and not replace:
        raise ConfigError(f"a transcription named {name!r} is already registered; pick another name or pass replace=True")
    TRANSCRIPTIONS[name] = member
    return member


def get_transcription(name: str | Transcription) -> Transcription:
    """The registered transcription of a name (a member is returned as it is).

    Raises
    ------
    ConfigError
        An unknown name (the message lists the valid ones).
    """
    if not isinstance(name, str):
        if isinstance(name, Transcription):
            return name
        raise ConfigError(f"a transcription is a name ({', '.join(TRANSCRIPTIONS)}) or a member, got {type(name).__name__}")
    try:
        return TRANSCRIPTIONS[name]
    except KeyError:
        raise ConfigError(f"unknown transcription {name!r}; valid: {', '.join(TRANSCRIPTIONS)}") from None


def transcription_options(member: Transcription, options: Any | None) -> Any:
    """``options`` checked to be the member's options type (``None``: its defaults).

    Raises
    ------
    ConfigError
        Options of another type (for example another transcription's).
    """
    if options is None:
        return member.options_type()
    if not isinstance(options, member.options_type):
        raise ConfigError(
            f"transcription {member.name!r} takes {member.options_type.__name__}, got {type(options).__name__}: "
            f"pass {member.options_type.__name__}(...) as its options"
        )
    return options


def options_intervals(options: TranscriptionOptions) -> int:
    """The number of mesh intervals the options describe (``mesh`` if given, else ``n_intervals``)."""
    return int(options.n_intervals) if options.mesh is None else int(np.asarray(options.mesh).size - 1)


# the built-in members, each registered by its own module (this list is the only place they are imported)
from . import hermite_simpson, lgr, multiple_shooting  # noqa: E402,F401
