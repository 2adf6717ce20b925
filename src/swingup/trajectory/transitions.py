"""Transitions between equilibria of the cart pendulum, selected by the start and end link states.

Each link is ``"up"`` (``phi = 0``) or ``"down"`` (``phi = pi``); the cart is at rest at ``x = 0``
at both ends. Examples: the full swing-up (``start="down", end="up"``), the swing-down
(``start="up", end="down"``), and for the double pendulum lower link up, upper link down to all up
(``start=("up", "down"), end="up"``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError, ShapeError
from ..models.system import System
from .problem import TransitionProblem

_ANGLE = {"up": 0.0, "down": np.pi}


def link_state(system: System, links: str | Sequence[str]) -> np.ndarray:
    """The rest state of a cart pendulum with each link ``"up"`` or ``"down"`` (cart at ``x = 0``)."""
    from ..models.families.cart_pendulum import is_cart_pendulum

    if not is_cart_pendulum(system):
        raise ShapeError(f"link_state needs a cart-pendulum system, got {system.name!r}; give x0 and xT directly")
    n_links = int(system.info["n_links"])
    spec = [links] * n_links if isinstance(links, str) else list(links)
    if len(spec) != n_links:
        raise ConfigError(f"give one of 'up'/'down' per link ({n_links}), got {spec}")
    x = np.zeros(system.n_states)
    for i, s in enumerate(spec):
        if s not in _ANGLE:
            raise ConfigError(f"link {i + 1}: unknown position {s!r}; valid: up, down")
        x[2 * i] = _ANGLE[s]
    return x


def equilibrium_transition(
    system: System,
    start: str | Sequence[str] = "down",
    end: str | Sequence[str] = "up",
    *,
    T: float = 2.0,
    track: float = 0.5,
    u_max: float = 25.0,
) -> TransitionProblem:
    """A rest-to-rest transition between two equilibria of a cart pendulum.

    Bounds as the paper's: ``|x| <= track``, ``|u| <= u_max``, ``u(0) = u(T) = 0``; cost ``u^2``.

    Examples
    --------
    >>> from swingup.models import double_pendulum
    >>> prob = equilibrium_transition(double_pendulum(), ("up", "down"), "up", T=2.0)
    >>> prob.x0.round(3).tolist()
    [0.0, 0.0, 3.142, 0.0, 0.0, 0.0]
    """
    x0 = link_state(system, start)
    xT = link_state(system, end)
    if np.array_equal(x0, xT):
        raise ConfigError("start and end are the same equilibrium; choose different link positions")
    m = system.n_inputs
    return TransitionProblem(
        system=system,
        x0=x0,
        xT=xT,
        T=T,
        u0=np.zeros(m),
        uT=np.zeros(m),
        u_bounds=(-u_max * np.ones(m), u_max * np.ones(m)),
        state_bounds={"x": (-track, track)},
    )
