"""The N-link cart pendulum: Lagrange derivation in CasADi, its sympy twin, presets and LaTeX."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.errors import ShapeError
from swingup.models import Link, System, cart_pendulum, double_pendulum, paper_pendulum, triple_pendulum
from swingup.models.families.cart_pendulum import _one_link_rhs, link_positions
from swingup.models.families.lagrange import chain_points, chain_rhs
from swingup.models.symbolic_twin import chain_equations, equations_latex

KEYS = ("L", "a", "m", "J", "d")


def _param_names(n: int) -> list[str]:
    return ["g"] + [f"{k}{i + 1}" for i in range(n) for k in KEYS]


def _chain_function(n: int, rhs=chain_rhs) -> tuple[ca.Function, list[str]]:
    """``(x, u, p) -> xdot`` of the chain, compiled from ``rhs`` (parameters in the family's order)."""
    names = _param_names(n)
    P = {k: ca.SX.sym(k) for k in names}
    x, u = ca.SX.sym("x", 2 * n + 2), ca.SX.sym("u", 1)
    f = rhs(x, u, P, n) if rhs is chain_rhs else rhs(x, u, P)
    return ca.Function("f", [x, u, ca.vertcat(*P.values())], [f]), names


def _random_links(rng: np.random.Generator, n: int, damped: bool = True) -> list[Link]:
    links = []
    for _ in range(n):
        L = rng.uniform(0.15, 0.4)
        m = rng.uniform(0.05, 0.5)
        links.append(
            Link(L=L, a=rng.uniform(0.2, 0.8) * L, m=m, J=rng.uniform(0.5, 1.5) * m * L**2 / 12.0,
                 d=rng.uniform(1e-4, 1e-2) if damped else 0.0)
        )
    return links


def _random_params(rng: np.random.Generator, n: int) -> dict[str, float]:
    vals = {"g": rng.uniform(5.0, 12.0)}
    for i, ln in enumerate(_random_links(rng, n)):
        for k in KEYS:
            vals[f"{k}{i + 1}"] = getattr(ln, k)
    return vals


def _energy(system: System, X: np.ndarray) -> np.ndarray:
    """Total mechanical energy of the links, from the centres of mass, in plain NumPy."""
    n = system.info["n_links"]
    P = system.params
    X = np.atleast_2d(X)
    px = X[:, 2 * n].copy()
    py = np.zeros(X.shape[0])
    vx = X[:, 2 * n + 1].copy()
    vy = np.zeros(X.shape[0])
    E = np.zeros(X.shape[0])
    for i in range(n):
        L, a, m, J = (P[f"{k}{i + 1}"] for k in ("L", "a", "m", "J"))
        phi, dphi = X[:, 2 * i], X[:, 2 * i + 1]
        e = np.array([-np.sin(phi), np.cos(phi)])  # unit vector along the link, pivot to far end
        de = np.array([-np.cos(phi), -np.sin(phi)]) * dphi
        cy = py + a * e[1]
        cvx, cvy = vx + a * de[0], vy + a * de[1]
        E += 0.5 * m * (cvx**2 + cvy**2) + 0.5 * J * dphi**2 + m * P["g"] * cy
        px, py = px + L * e[0], py + L * e[1]
        vx, vy = vx + L * de[0], vy + L * de[1]
    return E


# ---------------------------------------------------------------------------------- (a) one link
def test_one_link_matches_closed_form() -> None:
    rng = np.random.default_rng(1)
    F, _ = _chain_function(1)
    G, _ = _chain_function(1, _one_link_rhs)
    for _ in range(50):
        x = rng.normal(size=4) * 3.0
        u = rng.normal() * 5.0
        p = list(_random_params(rng, 1).values())
        np.testing.assert_allclose(np.asarray(F(x, u, p)), np.asarray(G(x, u, p)), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("mass", [0.1, 2.5])
def test_one_link_is_paper_eq20(mass: float) -> None:
    plant = paper_pendulum(m=mass)
    F, names = _chain_function(1)
    p = [plant.params[k] for k in names]
    lc, b, g = 0.15, 0.07, 9.81
    assert plant.params["L1"] == pytest.approx(0.3) and plant.params["a1"] == pytest.approx(0.15)
    rng = np.random.default_rng(2)
    for _ in range(30):
        x = rng.normal(size=4) * 3.0
        u = rng.normal() * 5.0
        xdot = np.asarray(F(x, u, p)).reshape(-1)
        x2dot = 0.75 * g / lc * np.sin(x[0]) + 0.75 / lc * u * np.cos(x[0]) - b * x[1]
        np.testing.assert_allclose(xdot, [x[1], x2dot, x[3], u], rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------- (b) energy
@pytest.mark.parametrize(
    "n, x0",
    [
        (2, [2.5, 1.0, -1.5, -2.0]),
        (3, [2.0, 1.5, -1.0, -2.0, 2.5, 0.5]),
    ],
)
def test_undamped_energy_is_conserved(n: int, x0: list[float]) -> None:
    links = _random_links(np.random.default_rng(10 + n), n, damped=False)
    plant = cart_pendulum(links)
    f = plant.casadi_f
    p = plant.param_values

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(f(x, 0.0, p)).reshape(-1)

    x_init = np.array(x0 + [0.3, 0.0])  # cart held still at x = 0.3: u = 0 and dx = 0
    sol = solve_ivp(rhs, (0.0, 10.0), x_init, method="DOP853", rtol=1e-11, atol=1e-11, t_eval=np.linspace(0, 10, 401))
    assert sol.success
    E = _energy(plant, sol.y.T)
    scale = sum(ln.m for ln in links) * 9.81 * sum(ln.L for ln in links)  # energy scale of the chain
    assert np.max(np.abs(E - E[0])) / scale < 1e-8
    # The motion is large: the links go far from the start and the kinetic energy varies a lot.
    assert np.ptp(sol.y[0]) > 1.0
    np.testing.assert_allclose(sol.y[2 * n], 0.3, atol=1e-12)


# ---------------------------------------------------------------------------------- (c) linearisation
def test_double_pendulum_linearisation_at_top() -> None:
    links = [Link(L=0.3, a=0.12, m=0.2, J=0.002, d=0.003), Link(L=0.22, a=0.1, m=0.15, J=0.0007, d=0.001)]
    g = 9.7
    plant = cart_pendulum(links, g=g)
    A, B = plant.linearize(np.zeros(6), [0.0])
    l1, l2 = links
    # Mass matrix at phi = 0 and the stiffness of gravity (upright: destabilising).
    M0 = np.array(
        [
            [l1.J + l1.m * l1.a**2 + l2.m * l1.L**2, l2.m * l2.a * l1.L],
            [l2.m * l2.a * l1.L, l2.J + l2.m * l2.a**2],
        ]
    )
    k = np.array([l1.m * l1.a + l2.m * l1.L, l2.m * l2.a])  # first moments: gravity and cart input
    K = g * np.diag(k)
    D = np.array([[l1.d + l2.d, -l2.d], [-l2.d, l2.d]])
    Minv = np.linalg.inv(M0)
    A_ref = np.zeros((6, 6))
    B_ref = np.zeros((6, 1))
    pos, vel = [0, 2], [1, 3]
    A_ref[0, 1] = A_ref[2, 3] = A_ref[4, 5] = 1.0
    A_ref[np.ix_(vel, pos)] = Minv @ K
    A_ref[np.ix_(vel, vel)] = -Minv @ D
    B_ref[vel, 0] = Minv @ k
    B_ref[5, 0] = 1.0
    np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, B_ref, rtol=1e-12, atol=1e-12)
    # The upright equilibrium is an equilibrium.
    np.testing.assert_allclose(plant.f(np.zeros(6), [0.0]), 0.0, atol=1e-15)


# ---------------------------------------------------------------------------------- (d) sympy twin
@pytest.mark.parametrize("n", [1, 2, 3])
def test_sympy_twin_agrees_with_casadi(n: int) -> None:
    F, names = _chain_function(n)
    twin = chain_equations(n).numeric_rhs()
    rng = np.random.default_rng(20 + n)
    for _ in range(25):
        params = _random_params(rng, n)
        x = rng.normal(size=2 * n + 2) * 2.0
        u = rng.normal() * 5.0
        ref = np.asarray(F(x, u, [params[k] for k in names])).reshape(-1)
        np.testing.assert_allclose(twin(x, u, params), ref, rtol=1e-10, atol=1e-10)


def test_sympy_mass_matrix_is_symmetric_and_structured() -> None:
    eq = chain_equations(3)
    assert (eq.M - eq.M.T).is_zero_matrix
    assert not eq.f.free_symbols & {eq.dxc, eq.xc}  # the cart velocity and position drop out


# ---------------------------------------------------------------------------------- (e) damping
@pytest.mark.parametrize("n", [2, 3])
def test_damped_energy_decreases(n: int) -> None:
    rng = np.random.default_rng(30 + n)
    links = _random_links(rng, n, damped=True)
    plant = cart_pendulum(links)
    f, p = plant.casadi_f, plant.param_values
    x_init = np.concatenate([np.column_stack([rng.uniform(-2.5, 2.5, n), rng.uniform(-2, 2, n)]).ravel(), [0.0, 0.0]])
    sol = solve_ivp(
        lambda t, x: np.asarray(f(x, 0.0, p)).reshape(-1),
        (0.0, 5.0),
        x_init,
        method="DOP853",
        rtol=1e-10,
        atol=1e-10,
        t_eval=np.linspace(0, 5, 501),
    )
    assert sol.success
    E = _energy(plant, sol.y.T)
    scale = sum(ln.m for ln in links) * 9.81 * sum(ln.L for ln in links)
    assert np.all(np.diff(E) <= 1e-10 * scale)
    assert E[-1] < E[0] - 1e-3 * scale
    # Power balance at random states: dE/dt = -sum d_i (relative rate_i)^2.
    for _ in range(10):
        x = np.concatenate([rng.normal(size=2 * n) * 2.0, [0.0, 0.0]])
        xdot = plant.f(x, [0.0])
        h = 1e-6
        dE = (_energy(plant, x + h * xdot)[0] - _energy(plant, x - h * xdot)[0]) / (2 * h)
        rates = x[1 : 2 * n : 2]
        rel = rates - np.concatenate([[0.0], rates[:-1]])
        power = -sum(ln.d * r**2 for ln, r in zip(links, rel, strict=True))
        assert dE == pytest.approx(power, rel=1e-5, abs=1e-9)


# ---------------------------------------------------------------------------------- (f) kinematics
def test_link_positions_far_end_convention() -> None:
    plant = triple_pendulum()
    L = 0.25
    X = np.array([[np.pi / 2, 0, 0, 0, np.pi, 0, 0.4, 0]])
    pts = link_positions(plant, X)[0]
    # Link 1 horizontal toward -x, link 2 up, link 3 hanging back down.
    np.testing.assert_allclose(pts, [[0.4, 0.0], [0.4 - L, 0.0], [0.4 - L, L], [0.4 - L, 0.0]], atol=1e-15)
    # Random states: agree with the kinematics of the Lagrange derivation.
    n = 3
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    xc, dxc = ca.SX.sym("xc"), ca.SX.sym("dxc")
    P = {k: ca.SX.sym(k) for k in _param_names(n)}
    ends, centres, _ = chain_points(q, dq, xc, dxc, P, n)
    F = ca.Function(
        "pts", [q, xc, ca.vertcat(*P.values())],
        [ca.vertcat(*[ca.horzcat(*e) for e in ends]), ca.vertcat(*[ca.horzcat(*c) for c in centres])],
    )
    rng = np.random.default_rng(5)
    params = _random_params(rng, n)
    Xr = rng.normal(size=(20, 2 * n + 2)) * 2.0
    got = link_positions(plant, Xr, params)
    for row, x in zip(got, Xr, strict=True):
        e, c = F(x[0 : 2 * n : 2], x[2 * n], [params[k] for k in _param_names(n)])
        np.testing.assert_allclose(row[1:], np.asarray(e), atol=1e-14)
        # Each centre of mass lies on its link at distance a_i from the pivot.
        for i in range(n):
            frac = params[f"a{i + 1}"] / params[f"L{i + 1}"]
            np.testing.assert_allclose(np.asarray(c)[i], row[i] + frac * (row[i + 1] - row[i]), atol=1e-14)


# ---------------------------------------------------------------------------------- presets, errors, LaTeX
def test_presets() -> None:
    for plant, n, name in ((double_pendulum(), 2, "double"), (triple_pendulum(), 3, "triple")):
        assert plant.name == name
        assert plant.n_states == 2 * n + 2
        assert plant.angle_mask.tolist() == [True, False] * n + [False, False]
        for i in range(1, n + 1):
            P = plant.params
            assert (P[f"L{i}"], P[f"a{i}"], P[f"m{i}"], P[f"d{i}"]) == (0.25, 0.125, 0.1, 1e-4)
            assert P[f"J{i}"] == pytest.approx(0.1 * 0.25**2 / 12.0)
        assert plant.params["g"] == 9.81


def test_four_links_build_and_linearise() -> None:
    plant = cart_pendulum([Link.rod(0.2, 0.1, 1e-4)] * 4)
    A, B = plant.linearize(np.zeros(10), [0.0])
    assert A.shape == (10, 10) and B.shape == (10, 1)
    assert np.max(np.linalg.eigvals(A).real) > 0.0  # upright is unstable


def test_chain_rhs_errors() -> None:
    P = {k: ca.SX.sym(k) for k in _param_names(2)}
    with pytest.raises(ShapeError, match="2n \\+ 2"):
        chain_rhs(ca.SX.sym("x", 5), ca.SX.sym("u"), P, 2)
    with pytest.raises(ShapeError, match="missing"):
        chain_rhs(ca.SX.sym("x", 8), ca.SX.sym("u"), P, 3)
    with pytest.raises(ShapeError, match=">= 1"):
        chain_rhs(ca.SX.sym("x", 2), ca.SX.sym("u"), P, 0)
    with pytest.raises(ShapeError, match=">= 1"):
        chain_equations(0)


def test_equations_latex() -> None:
    tex = equations_latex(triple_pendulum())
    assert tex.count(r"\begin{align}") == 1 and tex.count(r"\end{align}") == 1
    assert r"M_{12} &= L_{1} \left(a_{2} m_{2} + L_{2} m_{3}\right) \cos{\left(\phi_{1} - \phi_{2} \right)}" in tex
    assert r"d_{2} \left(\dot{\phi}_{2} - \dot{\phi}_{1}\right)" in tex
    assert r"\ddot{\phi}_{3}" in tex and r"\dot{x} \\ u" in tex
    assert "casadi" not in tex.lower()
    one = equations_latex(paper_pendulum())
    assert r"\left(J_{1} + m_{1} a_{1}^{2}\right) \ddot{\phi}_{1}" in one
    num = equations_latex(double_pendulum(), numeric=True)
    assert "9.81" in num and "L_{1}" not in num
    osc = System.from_callable(lambda x, u, p: [x[1], -x[0] + u[0]], states=["q", "dq"], inputs=["F"])
    with pytest.raises(ShapeError, match="cart-pendulum"):
        equations_latex(osc)
