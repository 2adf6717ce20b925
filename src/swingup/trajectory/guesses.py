"""Initial guesses for the trajectory NLP, whatever the transcription.

A guess is a function ``guess(problem, mesh) -> (X, U, Uc)`` giving the states at the knots
(N+1, n), the inputs at the knots (N+1, m) and at the interval midpoints (N, m); a transcription
uses what it needs of them. The named ones:

``linear``
    every state on the straight line from ``x0`` to ``xT``, inputs zero;
``smooth``
    positions on a quintic rest-to-rest blend (zero rate and acceleration at both ends) and each
    rate consistent with its position (pairs found by :func:`rate_pairs`), inputs zero;
``swing``
    ``smooth`` plus ``k`` half-swings of amplitude ``A`` on every angle (a pumping motion), with a
    deterministic sign pattern per ``seed``; used by the retries when the plain guesses fail.

A previous solution (continuation in ``T`` or in the parameters, refinement) is a guess too
(:func:`trajectory_guess`): pass the :class:`~swingup.trajectory.result.Trajectory` as ``guess=`` to a
transcription's ``solve`` (or as ``CollocationOptions.initial_guess``). :func:`initial_values`
turns any of the three forms into checked arrays.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import ConfigError, ShapeError
from ..models.system import System
from .problem import TransitionProblem
from .result import Trajectory

Guess = Callable[[TransitionProblem, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``guess(problem, mesh) -> (X, U, Uc)``: states and inputs at the knots, inputs at the midpoints."""

GuessLike = str | Guess | Trajectory
"""What a transcription accepts as a guess: a name of :data:`GUESSES`, a :data:`Guess` or a previous
solution."""


def rate_pairs(system: System) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` where ``d/dt x_i = x_j`` exactly (:meth:`System.rate_pairs`)."""
    return system.rate_pairs()


def _zeros_u(problem: TransitionProblem, mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = problem.n_inputs
    U = np.zeros((mesh.size, m))
    Uc = np.zeros((mesh.size - 1, m))
    if problem.u0 is not None:
        U[0] = problem.u0
    if problem.uT is not None:
        U[-1] = problem.uT
    return U, Uc


def linear_guess(problem: TransitionProblem, mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Straight line from ``x0`` to ``xT`` in every state; zero inputs."""
    s = (np.asarray(mesh, dtype=float) / problem.T)[:, None]
    X = problem.x0 + (problem.xT - problem.x0) * s
    U, Uc = _zeros_u(problem, mesh)
    return X, U, Uc


def _blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic rest-to-rest blend and its derivative in ``s``."""
    b = s**3 * (10 - 15 * s + 6 * s**2)
    db = 30 * s**2 * (1 - s) ** 2
    return b, db


def smooth_guess(problem: TransitionProblem, mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic blend of the positions with consistent rates; zero inputs."""
    return swing_guess(problem, mesh, amplitude=0.0)


def swing_guess(
    problem: TransitionProblem,
    mesh: np.ndarray,
    *,
    amplitude: float = 0.6,
    half_swings: int = 2,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``smooth`` plus ``half_swings`` half-periods of ``amplitude`` (rad) on every angle state.

    The swing vanishes at both ends (``sin(pi s)`` envelope), so the boundary values are kept; the
    sign of each angle's swing alternates with ``seed``'s bits.
    """
    sys_ = problem.system
    T = problem.T
    s = np.asarray(mesh, dtype=float) / T
    b, db = _blend(s)
    X = problem.x0 + (problem.xT - problem.x0) * b[:, None]
    pairs = rate_pairs(sys_)
    rate_of = dict(pairs)
    positions = {i for i, _ in pairs}
    rates = {j for _, j in pairs}
    for j in rates:  # rates from the blend, not from a straight line
        X[:, j] = 0.0
    angles = [i for i in range(sys_.n_states) if sys_.angle_states[i] and i not in rates]
    for k, i in enumerate(angles):
        sign = -1.0 if (seed >> k) & 1 else 1.0
        if amplitude:
            w = np.pi * max(1, int(half_swings))
            X[:, i] += sign * amplitude * np.sin(np.pi * s) * np.sin(w * s)
    for i in positions:
        j = rate_of[i]
        dq = (problem.xT[i] - problem.x0[i]) * db / T
        if sys_.angle_states[i] and amplitude and i in angles:
            k = angles.index(i)
            sign = -1.0 if (seed >> k) & 1 else 1.0
            w = np.pi * max(1, int(half_swings))
            dq = dq + sign * amplitude / T * (
                np.pi * np.cos(np.pi * s) * np.sin(w * s) + w * np.sin(np.pi * s) * np.cos(w * s)
            )
        X[:, j] = dq
    X[0], X[-1] = problem.x0, problem.xT
    U, Uc = _zeros_u(problem, mesh)
    return X, U, Uc


GUESSES: dict[str, Guess] = {"linear": linear_guess, "smooth": smooth_guess, "swing": swing_guess}
"""The named guesses."""


def get_guess(name: str) -> Guess:
    """A named guess (``linear``, ``smooth``, ``swing``)."""
    try:
        return GUESSES[name]
    except KeyError:
        raise ConfigError(f"unknown initial guess {name!r}; valid: {', '.join(GUESSES)}") from None


def trajectory_guess(traj: Trajectory) -> Guess:
    """A guess that samples a previous solution on the new mesh.

    Its time axis is stretched to the new horizon, ``x(t) = x_old(t s)`` with ``s = T_old / T``, so
    the rates are multiplied by ``s`` and the inputs (accelerations) by ``s^2`` (see
    :func:`rate_pairs`).
    """

    def guess(problem: TransitionProblem, mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, m = problem.n_states, problem.n_inputs
        if traj.problem.n_states != n or traj.problem.n_inputs != m:
            raise ShapeError(
                f"the initial guess has {traj.problem.n_states} states / {traj.problem.n_inputs} inputs, the "
                f"problem {n} / {m}: pass a trajectory of the same system"
            )
        ref = traj.reference
        tm = 0.5 * (mesh[:-1] + mesh[1:])
        scale = ref.horizon / problem.T
        X, U = ref.evaluate(mesh * scale)
        _, Uc = ref.evaluate(tm * scale)
        if abs(scale - 1.0) > 1e-12:  # time-stretched: rates and inputs change with the time scale
            X = X.copy()
            for _, j in rate_pairs(problem.system):
                X[:, j] *= scale
            U, Uc = U * scale**2, Uc * scale**2
        return X, U, Uc

    return guess


def resolve_guess(guess: GuessLike) -> Guess:
    """The guess function of a name, a function or a previous solution.

    Raises
    ------
    ConfigError
        An unknown name, or something that is none of the three.
    """
    if isinstance(guess, Trajectory):
        return trajectory_guess(guess)
    if isinstance(guess, str):
        return get_guess(guess)
    if callable(guess):
        return guess
    raise ConfigError(
        f"a guess is a name ({', '.join(GUESSES)}), a function (problem, mesh) -> (X, U, Uc) or a "
        f"Trajectory, got {type(guess).__name__}"
    )


def initial_values(
    problem: TransitionProblem, mesh: np.ndarray, guess: GuessLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, U, Uc)`` of ``guess`` on the knot times ``mesh``, checked for their shapes.

    Raises
    ------
    ShapeError
        The guess returned arrays of the wrong shapes (or a trajectory of another system).
    """
    n, m = problem.n_states, problem.n_inputs
    X, U, Uc = resolve_guess(guess)(problem, mesh)
    X, U, Uc = (np.asarray(a, dtype=float) for a in (X, U, Uc))
    if X.shape != (mesh.size, n) or U.shape != (mesh.size, m) or Uc.shape != (mesh.size - 1, m):
        raise ShapeError(
            f"the initial guess must return X {(mesh.size, n)}, U {(mesh.size, m)} and Uc {(mesh.size - 1, m)}, "
            f"got {X.shape}, {U.shape}, {Uc.shape}"
        )
    return X, U, Uc
