"""Equations of motion of the N-link chain on a kinematic cart, derived by Lagrange in CasADi.

The generalised coordinates are the absolute link angles ``q = [phi1, ..., phiN]`` (``phi = 0`` up).
The cart position ``x`` is prescribed through its acceleration ``x'' = u``, so it enters the
Lagrangian as a known function of time. With the kinetic energy ``T(q, q', x')``, the potential
energy ``V(q)`` and the Rayleigh dissipation function ``R = 1/2 sum_i d_i (phi_i' - phi_{i-1}')^2``
(``phi_0' = 0``: link 1's joint is on the cart), Lagrange's equations read

.. math::

    M(q)\\,q'' = \\frac{\\partial L}{\\partial q}
        - \\frac{\\partial^2 L}{\\partial q' \\partial q}\\, q'
        - \\frac{\\partial^2 L}{\\partial q' \\partial x'}\\, u
        - \\frac{\\partial R}{\\partial q'},
    \\qquad M(q) = \\frac{\\partial^2 T}{\\partial q'^2}.

``M`` is symmetric positive definite; ``q''`` is obtained with a symbolic square-root-free
``L D L^T`` factorisation, which keeps the expression graph small (about 360 nodes for N = 3).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import casadi as ca

from ...errors import ShapeError

_LINK_KEYS = ("L", "a", "m", "J", "d")


def _check(x: ca.SX, u: ca.SX, P: Mapping[str, ca.SX], n: int) -> None:
    if not isinstance(n, numbers.Integral) or isinstance(n, bool) or n < 1:
        raise ShapeError(f"the number of links n must be an integer >= 1, got {n!r}")
    if x.numel() != 2 * n + 2:
        raise ShapeError(
            f"x must have 2n + 2 = {2 * n + 2} entries [phi1, dphi1, ..., phiN, dphiN, x, dx] for n = {n}, "
            f"got {x.numel()}"
        )
    if u.numel() != 1:
        raise ShapeError(f"u must have one entry (the cart acceleration), got {u.numel()}")
    missing = [k for k in ["g"] + [f"{k}{i + 1}" for i in range(n) for k in _LINK_KEYS] if k not in P]
    if missing:
        raise ShapeError(f"parameters missing from P for a {n}-link chain: {missing}")


def _split(x: ca.SX, n: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    q = ca.vertcat(*[x[2 * i] for i in range(n)])
    dq = ca.vertcat(*[x[2 * i + 1] for i in range(n)])
    return q, dq, x[2 * n + 1]


def chain_points(
    q: ca.SX, dq: ca.SX, xc: ca.SX, dxc: ca.SX, P: Mapping[str, ca.SX], n: int
) -> tuple[list[tuple[ca.SX, ca.SX]], list[tuple[ca.SX, ca.SX]], list[tuple[ca.SX, ca.SX]]]:
    """Far ends, centres of mass and centre-of-mass velocities of the links.

    Parameters
    ----------
    q, dq : casadi.SX
        Link angles and rates, ``n`` entries each.
    xc, dxc : casadi.SX
        Cart position and velocity (scalars).
    P : mapping of str to casadi.SX
        Parameters by name (``L{i}``, ``a{i}`` are used).
    n : int
        Number of links.

    Returns
    -------
    ends, centres, velocities : list of (SX, SX)
        ``ends[i]`` is the far end of link ``i + 1``, ``centres[i]`` its centre of mass and
        ``velocities[i]`` the velocity of that centre, each as an ``(x, y)`` pair.
    """
    px, py = xc, ca.SX(0)
    vx, vy = dxc, ca.SX(0)
    ends, centres, vels = [], [], []
    for i in range(n):
        s, c = ca.sin(q[i]), ca.cos(q[i])
        L, a = P[f"L{i + 1}"], P[f"a{i + 1}"]
        centres.append((px - a * s, py + a * c))
        vels.append((vx - a * c * dq[i], vy - a * s * dq[i]))
        px, py = px - L * s, py + L * c
        vx, vy = vx - L * c * dq[i], vy - L * s * dq[i]
        ends.append((px, py))
    return ends, centres, vels


def chain_energy(q: ca.SX, dq: ca.SX, dxc: ca.SX, P: Mapping[str, ca.SX], n: int) -> tuple[ca.SX, ca.SX]:
    """Kinetic and potential energy ``(T, V)`` of the links (the cart's own energy is not included).

    The potential energy is zero with every centre of mass at the height of the cart pivot.
    """
    _, centres, vels = chain_points(q, dq, ca.SX(0), dxc, P, n)
    T = ca.SX(0)
    V = ca.SX(0)
    for i in range(n):
        m, J = P[f"m{i + 1}"], P[f"J{i + 1}"]
        vx, vy = vels[i]
        T += 0.5 * m * (vx**2 + vy**2) + 0.5 * J * dq[i] ** 2
        V += m * P["g"] * centres[i][1]
    return T, V


def _ldl_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """Solve ``M z = b`` for a symmetric positive definite ``M`` by a symbolic ``L D L^T`` factorisation."""
    n = M.shape[0]
    Lf = [[ca.SX(0)] * n for _ in range(n)]
    D = [ca.SX(0)] * n
    for j in range(n):
        D[j] = M[j, j] - sum((Lf[j][k] ** 2 * D[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            Lf[i][j] = (M[i, j] - sum((Lf[i][k] * Lf[j][k] * D[k] for k in range(j)), ca.SX(0))) / D[j]
    y = [ca.SX(0)] * n
    for i in range(n):
        y[i] = b[i] - sum((Lf[i][k] * y[k] for k in range(i)), ca.SX(0))
    z = [ca.SX(0)] * n
    for i in reversed(range(n)):
        z[i] = y[i] / D[i] - sum((Lf[k][i] * z[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*z)


def chain_rhs(x: ca.SX, u: ca.SX, P: Mapping[str, ca.SX], n: int) -> ca.SX:
    """Right-hand side ``xdot`` of the N-link pendulum on a kinematic cart.

    Parameters
    ----------
    x : casadi.SX
        State, ``2n + 2`` entries in the order ``[phi1, dphi1, ..., phiN, dphiN, x, dx]``.
    u : casadi.SX
        Input, one entry: the cart acceleration ``x'' = u`` (m/s^2).
    P : mapping of str to casadi.SX
        Parameters by name: ``g`` and, for each link ``i = 1..n``, ``L{i}`` (length), ``a{i}``
        (pivot to centre of mass), ``m{i}`` (mass), ``J{i}`` (inertia about the centre of mass)
        and ``d{i}`` (viscous damping of joint ``i`` on its relative rate).
    n : int
        Number of links, ``n >= 1``.

    Returns
    -------
    casadi.SX, shape (2n + 2, 1)
        ``[dphi1, ddphi1, ..., dphiN, ddphiN, dx, u]``.

    Raises
    ------
    ShapeError
        If ``n`` is not a positive integer, ``x`` or ``u`` has the wrong size or a parameter is missing.

    Examples
    --------
    >>> import casadi as ca
    >>> names = ["g"] + [f"{k}{i}" for i in (1, 2) for k in "LamJd"]
    >>> P = {k: ca.SX.sym(k) for k in names}
    >>> chain_rhs(ca.SX.sym("x", 6), ca.SX.sym("u"), P, 2).shape
    (6, 1)
    """
    _check(x, u, P, n)
    n = int(n)
    q, dq, dxc = _split(x, n)
    T, V = chain_energy(q, dq, dxc, P, n)
    Lag = T - V
    dL_dq = ca.gradient(Lag, q)
    p_q = ca.gradient(Lag, dq)  # generalised momenta dL/dq'
    M = ca.jacobian(p_q, dq)
    # Rayleigh dissipation on the relative joint rates (phi_0' = 0 on the cart).
    R = ca.SX(0)
    for i in range(n):
        rel = dq[i] - (dq[i - 1] if i > 0 else 0)
        R += 0.5 * P[f"d{i + 1}"] * rel**2
    Q = -ca.gradient(R, dq)
    rhs = dL_dq - ca.mtimes(ca.jacobian(p_q, q), dq) - ca.jacobian(p_q, dxc) * u[0] + Q
    ddq = _ldl_solve(M, rhs)
    out = []
    for i in range(n):
        out += [dq[i], ddq[i]]
    f = ca.vertcat(*out, dxc, u[0])
    # Merge the repeated subexpressions of the derivation (about 10 % fewer nodes for N = 3).
    return ca.cse(f) if hasattr(ca, "cse") else f
