"""The compiled kernels stay small: the collocation derivatives written through the interpolation on the
model's own derivatives (called, not inlined), checked against the derivatives of the composed expression."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from swingup.models import double_pendulum, paper_pendulum
from swingup.trajectory import paper_problem
from swingup.trajectory.nlp import running_cost
from swingup.trajectory.transcription import hermite_simpson as hs


def _composed(system, cost, bounded, hull):
    """Constraints, cost and their derivatives by CasADi's AD of the whole interval (the reference)."""
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    zs, h, p, sx, su = ca.SX.sym("z", 2 * n + 3 * m), ca.SX.sym("h"), ca.SX.sym("p", q), ca.SX.sym("sx", n), ca.SX.sym("su", m)
    z = zs * ca.vertcat(sx, su, su, sx, su)
    s = n + 2 * m
    xk, uk, uc, xn, un = z[:n], z[n : n + m], z[n + m : s], z[s : s + n], z[s + n :]
    f = system.casadi_f
    fk, fn = f(xk, uk, p), f(xn, un, p)
    xc = 0.5 * (xk + xn) + h / 8.0 * (fk - fn)
    d = (xn - xk - h / 6.0 * (fk + 4.0 * f(xc, uc, p) + fn)) / sx
    if hull:  # the inner Bernstein coefficients of the cubic state, then of the quadratic input
        b1, b2 = xk + h / 3.0 * fk, xn - h / 3.0 * fn
        g = ca.vertcat(d, *[b1[i] for i in bounded], *[b2[i] for i in bounded], 2.0 * uc - 0.5 * (uk + un))
    else:
        g = ca.vertcat(d, *[xc[i] for i in bounded])
    J = h / 6.0 * (cost(xk, uk, p) + 4.0 * cost(xc, uc, p) + cost(xn, un, p))
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", g.numel())
    Jg = ca.jacobian(g, zs)
    H = ca.triu(ca.hessian(sigma * J + ca.dot(lam, g), zs)[0])
    fun = ca.Function("ref", [zs, h, p, sx, su, sigma, lam], [ca.vertcat(*Jg.nonzeros()), ca.gradient(J, zs), ca.vertcat(*H.nonzeros())])
    return fun, Jg.sparsity(), H.sparsity()


@pytest.mark.parametrize("hull", [True, False], ids=["hull", "points"])
@pytest.mark.parametrize("make", [paper_pendulum, double_pendulum], ids=["paper", "double"])
def test_interval_derivatives_equal_those_of_the_composed_expression(make, hull) -> None:
    system = make()
    problem = paper_problem(system, T=2.0)
    cost, key = running_cost(problem)
    bounded = tuple(system.state_index(k) for k in problem.state_bounds)
    _, grad, jac, hess, spJ, spH = hs._interval_kernels(system, cost, key, bounded, hull)
    ref, rJ, rH = _composed(system, cost, bounded, hull)
    assert spJ == rJ and spH == rH
    rng = np.random.default_rng(3)
    n, m = system.n_states, system.n_inputs
    for _ in range(3):
        args = [rng.normal(size=2 * n + 3 * m), 0.02, system.param_values * (1 + 0.1 * rng.random(system.param_values.size)),
                0.3 + rng.random(n), 25.0 * (0.5 + rng.random(m))]
        sigma, lam = float(rng.random()), rng.normal(size=n + (2 * len(bounded) + m if hull else len(bounded)))
        want_J, want_g, want_H = (np.asarray(v).ravel() for v in ref(*args, sigma, lam))
        got_J = np.asarray(jac(*args)).ravel()
        got_g = np.asarray(grad(*args)[1]).ravel()
        got_H = np.asarray(hess(*args, sigma, lam)).ravel()
        for got, want in ((got_J, want_J), (got_g, want_g), (got_H, want_H)):
            assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want))


def test_the_interval_values_are_compiled_with_their_reverse_derivative() -> None:
    """IPOPT evaluates the values at every trial point: compiled C, not CasADi's virtual machine, and
    their reverse derivative (which building the NLP asks for) from the same library, equal to the
    hand-written Jacobian kernel."""
    system = double_pendulum()
    problem = paper_problem(system, T=2.0)
    cost, key = running_cost(problem)
    bounded = tuple(system.state_index(k) for k in problem.state_bounds)
    ivl, grad, jac, _, spJ, _ = hs._interval_kernels(system, cost, key, bounded)
    assert ivl.class_name() == "External"
    assert ivl.reverse(1).class_name() == "External"
    rng = np.random.default_rng(5)
    n, m = system.n_states, system.n_inputs
    args = [rng.normal(size=2 * n + 3 * m), 0.02, system.param_values, 0.3 + rng.random(n), 25.0 * (0.5 + rng.random(m))]
    g, J = (np.asarray(v).ravel() for v in ivl(*args))
    np.testing.assert_allclose(J, np.asarray(grad(*args)[0]).ravel(), rtol=1e-14)
    # the Jacobian of the values through the compiled reverse derivative equals the hand-written kernel's
    zs = ca.MX.sym("z", 2 * n + 3 * m)
    G = ca.Function("G", [zs], [ivl(zs, *args[1:])[0]])
    jac_ad = np.asarray(ca.Function("JG", [zs], [ca.jacobian(G(zs), zs)])(args[0]))
    want = np.asarray(ca.DM(spJ, np.asarray(jac(*args)).ravel()))
    assert g.size == want.shape[0]
    np.testing.assert_allclose(jac_ad, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_the_model_derivatives_are_called_not_inlined() -> None:
    """Three points, one call each of the model's derivatives (and three of its weighted Hessian):
    the generated code holds the model once, whatever the interpolation."""
    system = double_pendulum()
    problem = paper_problem(system, T=2.0)
    cost, _ = running_cost(problem)
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    args = [ca.SX.sym("z", 2 * n + 3 * m), ca.SX.sym("h"), ca.SX.sym("p", q), ca.SX.sym("sx", n), ca.SX.sym("su", m)]
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", n + 2 + m)
    Jg, gradJ, H = hs._interval_derivatives(system, cost, "t", (system.state_index("x"),), True, args, sigma, lam)
    fun = ca.Function("h", [*args, sigma, lam], [ca.vertcat(*H.nonzeros())])
    calls = [fun.instruction_id(k) for k in range(fun.n_instructions())].count(ca.OP_CALL)
    assert calls == 6
