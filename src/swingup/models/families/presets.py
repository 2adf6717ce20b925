"""Built-in plants.

``paper``: the single pendulum of the paper (eq. 19-22): ``l = 0.15 m`` (pivot to centre of mass),
``b = 0.07 1/s``, ``g = 9.81 m/s^2``, built as the one-link cart pendulum with ``L = 0.3``,
``a = 0.15``, ``J = m L^2 / 12`` and ``d = b (4/3) m a^2`` (the mass cancels; 0.1 kg is used).

``double``, ``triple``, ``quadruple``, ``quintuple`` and any chain (:func:`chain_pendulum`): identical
homogeneous rods on a cart, ``L = 0.25 m``, ``a = 0.125 m``, ``m = 0.1 kg``, ``J = m L^2 / 12``, joint
damping ``d = 1e-4 N m s``.
"""

from __future__ import annotations

from ...errors import ShapeError
from ..system import System
from .cart_pendulum import Link, cart_pendulum

PAPER_L = 0.15  # pivot to centre of mass (m): the paper's l
PAPER_B = 0.07  # the paper's friction term b (1/s)
PAPER_G = 9.81  # m/s^2
PAPER_MASS = 0.1  # kg: any value gives the same equation (20)


def paper_pendulum(*, l: float = PAPER_L, b: float = PAPER_B, g: float = PAPER_G, m: float = PAPER_MASS) -> System:  # noqa: E741 - the paper's l
    """The paper's single inverted pendulum on a cart, eq. (19)-(22).

    ``x2' = 3/4 g/l sin x1 + 3/4 (1/l) u cos x1 - b x2``, ``x4' = u``.
    """
    L = 2.0 * l
    link = Link(L=L, a=l, m=m, J=m * L**2 / 12.0, d=b * (4.0 / 3.0) * m * l**2)
    return cart_pendulum([link], g=g, name="paper")


CHAIN_L = 0.25  # link length (m) of the double and triple presets
CHAIN_MASS = 0.1  # link mass (kg)
CHAIN_D = 1e-4  # joint viscous damping (N m s)


CHAIN_NAMES = {2: "double", 3: "triple", 4: "quadruple", 5: "quintuple"}
"""The names of the chains by their number of links (others are ``chain<N>``)."""

MAX_CHAIN_LINKS = 8
"""The longest chain :func:`chain_pendulum` builds."""


def _chain_links(n: int) -> list[Link]:
    return [Link.rod(CHAIN_L, m=CHAIN_MASS, d=CHAIN_D) for _ in range(n)]


def chain_pendulum(n_links: int, *, g: float = PAPER_G) -> System:
    """A chain of ``n_links`` identical homogeneous rods on a cart (the links of :func:`double_pendulum`).

    Named ``double``, ``triple``, ``quadruple``, ``quintuple`` for 2 to 5 links, ``chain<N>`` otherwise.

    Raises
    ------
    ShapeError
        ``n_links`` is not a whole number from 1 to :data:`MAX_CHAIN_LINKS`.

    Examples
    --------
    >>> chain_pendulum(4).n_states, chain_pendulum(4).name
    (10, 'quadruple')
    """
    if isinstance(n_links, bool) or not isinstance(n_links, int) or not 1 <= n_links <= MAX_CHAIN_LINKS:
        raise ShapeError(f"a chain has 1 to {MAX_CHAIN_LINKS} links, got {n_links!r}")
    return cart_pendulum(_chain_links(n_links), g=g, name=CHAIN_NAMES.get(n_links, f"chain{n_links}"))


def double_pendulum(*, g: float = PAPER_G) -> System:
    """A double pendulum on a cart: two identical homogeneous rods.

    Each link has ``L = 0.25 m``, ``a = 0.125 m``, ``m = 0.1 kg``, ``J = m L^2 / 12`` and joint
    damping ``d = 1e-4 N m s``; ``g = 9.81 m/s^2``.
    """
    return chain_pendulum(2, g=g)


def triple_pendulum(*, g: float = PAPER_G) -> System:
    """A triple pendulum on a cart: three identical homogeneous rods.

    Each link has ``L = 0.25 m``, ``a = 0.125 m``, ``m = 0.1 kg``, ``J = m L^2 / 12`` and joint
    damping ``d = 1e-4 N m s``; ``g = 9.81 m/s^2``.
    """
    return chain_pendulum(3, g=g)
