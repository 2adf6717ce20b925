"""The cart-pendulum family: N rigid links in a chain on a cart driven by its acceleration.

Conventions (documented once, used everywhere):

* absolute link angles from the upright vertical: ``phi = 0`` up, ``phi = pi`` hanging;
* state order ``[phi1, dphi1, ..., phiN, dphiN, x, dx]``; input ``u`` = cart acceleration (m/s^2),
  a positive ``u`` accelerates the cart toward ``+x``;
* link ``i`` has length ``L``, pivot-to-centre distance ``a``, mass ``m``, inertia about its centre
  ``J`` and joint viscous damping ``d`` (torque ``-d * relative rate``; link 1's joint is on the cart);
* link ``i``'s far end is at ``(x_{i-1} - L_i sin(phi_i), y_{i-1} + L_i cos(phi_i))``, starting from the
  cart pivot ``(x, 0)``.

The one-link member with ``L = 0.3, a = 0.15, J = m L^2/12, d = b (4/3) m a^2`` is the paper's
equation (20) for any mass ``m``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ...errors import ShapeError
from ..system import System
from . import Encoder, family_of, register_family


@dataclass(frozen=True)
class Link:
    """One rigid link of the chain.

    Parameters
    ----------
    L : float
        Length (m), pivot to far end.
    a : float
        Distance from the pivot to the centre of mass (m).
    m : float
        Mass (kg).
    J : float
        Moment of inertia about the centre of mass (kg m^2).
    d : float
        Viscous damping of the joint (N m s); the torque is ``-d`` times the joint's relative rate.
    """

    L: float
    a: float
    m: float
    J: float
    d: float = 0.0

    def __post_init__(self) -> None:
        for k in ("L", "a", "m", "J", "d"):
            v = getattr(self, k)
            if not np.isfinite(v):
                raise ShapeError(f"link parameter {k} must be finite, got {v}")
        if self.L <= 0 or self.m <= 0:
            raise ShapeError(f"a link needs L > 0 and m > 0, got L={self.L}, m={self.m}")
        if self.J < 0 or self.d < 0 or self.a < 0:
            raise ShapeError(f"a link needs J >= 0, d >= 0 and a >= 0, got J={self.J}, d={self.d}, a={self.a}")

    @classmethod
    def rod(cls, L: float, m: float, d: float = 0.0) -> Link:
        """A homogeneous rod: ``a = L/2``, ``J = m L^2 / 12``."""
        return cls(L=L, a=L / 2.0, m=m, J=m * L**2 / 12.0, d=d)


_LINK_KEYS = ("L", "a", "m", "J", "d")


def _param_names(n: int) -> list[str]:
    return ["g"] + [f"{k}{i + 1}" for i in range(n) for k in _LINK_KEYS]


def links_from_params(params: Mapping[str, float]) -> tuple[float, list[Link]]:
    """Recover ``g`` and the links from a cart-pendulum parameter mapping."""
    n = sum(1 for k in params if k.startswith("L") and k[1:].isdigit())
    links = [Link(**{k: float(params[f"{k}{i + 1}"]) for k in _LINK_KEYS}) for i in range(n)]
    return float(params["g"]), links


def _state_names(n: int) -> list[str]:
    names: list[str] = []
    for i in range(n):
        names += [f"phi{i + 1}", f"dphi{i + 1}"]
    return names + ["x", "dx"]


def cart_pendulum(links: Sequence[Link], g: float = 9.81, *, name: str | None = None) -> System:
    """The N-link pendulum on a cart as a :class:`~swingup.models.System`.

    Parameters
    ----------
    links : sequence of Link
        The links from the cart upward (at least one).
    g : float
        Gravitational acceleration (m/s^2).
    name : str, optional
        Name of the system (default ``"cart_pendulum_<N>"``).

    Examples
    --------
    >>> from swingup.models import Link, cart_pendulum
    >>> sys1 = cart_pendulum([Link.rod(0.3, m=0.2, d=0.0)])
    >>> sys1.state_names
    ('phi1', 'dphi1', 'x', 'dx')
    """
    links = list(links)
    if len(links) < 1:
        raise ShapeError("cart_pendulum needs at least one link")
    n = len(links)
    names = _state_names(n)
    pnames = _param_names(n)
    x = ca.SX.sym("x", 2 * n + 2)
    u = ca.SX.sym("u", 1)
    psyms = [ca.SX.sym(k) for k in pnames]
    p = ca.vertcat(*psyms)
    P = dict(zip(pnames, psyms, strict=True))
    if n == 1:
        f = _one_link_rhs(x, u, P)
    else:
        from .lagrange import chain_rhs

        f = chain_rhs(x, u, P, n)
    values = [g] + [float(getattr(ln, k)) for ln in links for k in _LINK_KEYS]
    return System.from_expressions(
        x,
        u,
        p,
        f,
        state_names=names,
        input_names=["u"],
        param_names=pnames,
        param_values=values,
        angles=[f"phi{i + 1}" for i in range(n)],
        rates={**{f"dphi{i + 1}": f"phi{i + 1}" for i in range(n)}, "dx": "x"},
        units={"x": "m", "u": "m/s^2"},
        labels={**{f"phi{i + 1}": f"angle of link {i + 1}" for i in range(n)},
                **{f"dphi{i + 1}": f"rate of link {i + 1}" for i in range(n)},
                "x": "cart position", "dx": "cart speed", "u": "cart acceleration"},
        symbols={**{f"phi{i + 1}": rf"\varphi_{{{i + 1}}}" for i in range(n)},
                 **{f"dphi{i + 1}": rf"\dot\varphi_{{{i + 1}}}" for i in range(n)},
                 "x": "x", "dx": r"\dot x", "u": "u"},
        accelerates={"u": "dx"},
        name=name or f"cart_pendulum_{n}",
        info={"family": FAMILY.name, "n_links": n},
    )


def _one_link_rhs(x: ca.SX, u: ca.SX, P: Mapping[str, ca.SX]) -> ca.SX:
    """Closed form for one link (Lagrange): ``I phi'' = m a (g sin phi + u cos phi) - d phi'``."""
    phi, dphi, dx = x[0], x[1], x[3]
    m, a, J, d, g = P["m1"], P["a1"], P["J1"], P["d1"], P["g"]
    inertia = J + m * a**2
    ddphi = (m * a * (g * ca.sin(phi) + u[0] * ca.cos(phi)) - d * dphi) / inertia
    return ca.vertcat(dphi, ddphi, dx, u[0])


def link_positions(system: System, X: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    """Positions of the cart pivot and of each link's far end.

    Parameters
    ----------
    system : System
        A member of the cart-pendulum family.
    X : ndarray, shape (N, n)
        States.
    params : mapping, optional
        Parameters (default: the system's).

    Returns
    -------
    ndarray, shape (N, n_links + 1, 2)
        ``[:, 0]`` is the pivot on the cart ``(x, 0)``, ``[:, i]`` the far end of link ``i``.
    """
    if not is_cart_pendulum(system):
        raise ShapeError(f"link_positions needs a cart-pendulum system, got {system.name!r}")
    X = np.atleast_2d(np.asarray(X, dtype=float))
    _, links = links_from_params(params or system.params)
    nl = len(links)
    out = np.zeros((X.shape[0], nl + 1, 2))
    out[:, 0, 0] = X[:, 2 * nl]
    for i, ln in enumerate(links):
        phi = X[:, 2 * i]
        out[:, i + 1, 0] = out[:, i, 0] - ln.L * np.sin(phi)
        out[:, i + 1, 1] = out[:, i, 1] + ln.L * np.cos(phi)
    return out


class CartPendulumFamily:
    """The cart-pendulum family as a :class:`~swingup.models.families.Family` member.

    Its apparatus has an encoder on every joint, reading the angle of link ``i`` relative to link
    ``i - 1`` (link 1's joint is on the cart, so its reading is absolute), and one on the cart's
    position ``x``; the parameters are ``{"g": .., "links": [{"L", "a", "m", "J", "d"}, ..]}``.
    """

    name = "cart_pendulum"

    def encoders(self, system: System) -> tuple[Encoder, ...]:
        """``phi1``, ``phi2`` relative to ``phi1``, ..., then ``x``."""
        n = int(system.info["n_links"])
        joints = [Encoder("phi1")] + [Encoder(f"phi{i + 1}", relative_to=f"phi{i}") for i in range(1, n)]
        return (*joints, Encoder("x"))

    def params_data(self, params: Mapping[str, float]) -> dict[str, Any]:
        """``{"g": .., "links": [..]}``."""
        g, links = links_from_params(params)
        return {"g": g, "links": [{k: getattr(ln, k) for k in _LINK_KEYS} for ln in links]}

    def from_params(self, data: Mapping[str, Any]) -> System:
        """The cart pendulum of :meth:`params_data`."""
        return cart_pendulum([Link(**{k: float(ln[k]) for k in _LINK_KEYS}) for ln in data["links"]], g=float(data["g"]))


FAMILY = register_family(CartPendulumFamily())
"""The registered cart-pendulum family."""


def is_cart_pendulum(system: System) -> bool:
    """Whether ``system`` is a member of the cart-pendulum family (or a model augmented from one)."""
    return family_of(system) is FAMILY
