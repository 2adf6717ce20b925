"""The 2-DOF law has one definition: Python floats, CasADi (compiled and VM) and C agree to the last bit."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from swingup._util.angles import PI, wrap_angle, wrap_scalar, wrap_sx
from swingup._util.grid import lookup_row, lookup_rows
from swingup.codegen import StepLoop, compiler_available
from swingup.control import TwoDofController
from swingup.control.law import PYTHON, command, law_function, tracking_error


def _queries(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    X = rng.normal(0.0, 3.0, (k, n))
    X[: k // 4] *= 100.0  # errors many turns away
    X[k // 4 : k // 2, 0] = PI + rng.integers(-5, 5, k // 4) * 2 * PI  # on the branch cut
    return X


def test_the_wrap_is_one_formula_in_every_arithmetic():
    a = np.concatenate([np.linspace(-50, 50, 2001), [PI, -PI, 3 * PI, -3 * PI, 0.0, -0.0, 1e9, -1e9]])
    np_w = wrap_angle(a)
    sx = ca.SX.sym("a")
    f = ca.Function("w", [sx], [wrap_sx(sx)])
    ca_w = np.array([float(f(v)) for v in a])
    py_w = np.array([wrap_scalar(float(v)) for v in a])
    np.testing.assert_array_equal(np_w, py_w)
    np.testing.assert_array_equal(np_w, ca_w)
    assert np.all((np_w > -PI) & (np_w <= PI))
    assert wrap_scalar(PI) == PI and wrap_scalar(-PI) == PI  # (-pi, pi]
    assert math.isnan(wrap_scalar(math.inf)) and math.isnan(wrap_scalar(math.nan))


def test_law_definition_on_hand_computed_values():
    e = tracking_error([3.0, 1.0], [-3.0, 0.5], [True, False], PYTHON)
    assert e == [6.0 - 2 * PI, 0.5]
    # u = u_ref + (K00 e0 + K01 e1), then the bounds; NaN passes the bounds unchanged
    assert command([1.0], [[2.0, -4.0]], [0.25, 0.5], [-10.0], [10.0], True, PYTHON) == [1.0 + (0.0 + 0.5 - 2.0)]
    assert command([1.0], [[2.0, -4.0]], [0.25, 0.5], None, None, False, PYTHON) == [1.0]
    assert command([1.0], [[100.0]], [1.0], [-5.0], [5.0], True, PYTHON) == [5.0]
    assert command([1.0], [[-100.0]], [1.0], [-5.0], [5.0], True, PYTHON) == [-5.0]
    assert math.isnan(command([1.0], [[1.0]], [math.nan], [-5.0], [5.0], True, PYTHON)[0])


@pytest.mark.parametrize("compiled", [False, True])
def test_casadi_law_matches_the_python_controller_bitwise(compiled):
    if compiled and not compiler_available():
        pytest.skip("no C compiler")
    rng = np.random.default_rng(5)
    n, m, N = 6, 2, 50
    t = np.linspace(0.0, 0.49, N)
    flags = [True, False, True, False, False, False]
    ctrl = TwoDofController(t, rng.normal(size=(N, n)), rng.normal(size=(N, m)), rng.normal(0, 30, (N, m, n)), np.array(flags),
                            u_min=[-20.0, -1e9], u_max=[20.0, 15.0])
    X = _queries(rng, n, 400)
    tq = rng.uniform(-0.1, 0.6, 400)
    xr, ur, K = ctrl.sample(tq)
    fun = law_function(flags, m)
    Kc = K.transpose(0, 2, 1).reshape(-1, m * n)  # column-major flattening, as CasADi
    if compiled:  # the law inside a compiled step loop, as the simulations run it
        S = ca.SX.sym("S", 1)
        args = [ca.SX.sym(nm, sz) for nm, sz in (("x", n), ("xr", n), ("ur", m), ("K", m * n))]
        lo, hi = ca.SX.sym("lo", m), ca.SX.sym("hi", m)
        step = ca.Function("law_step_test", [S, *args, lo, hi], [S, fun(*args, 1.0, lo, hi)])
        loop = StepLoop(step)
        assert loop.compiled
        _, _, (u_ca,) = loop(np.zeros(1), [X, xr, ur, Kc, ctrl.u_min, ctrl.u_max], X.shape[0])
    else:
        u_ca = np.array([np.asarray(fun(X[k], xr[k], ur[k], Kc[k], 1.0, ctrl.u_min, ctrl.u_max)).ravel() for k in range(X.shape[0])])
    u_py = np.array([ctrl(tq[k], X[k]) for k in range(X.shape[0])])
    np.testing.assert_array_equal(u_ca, u_py)


def test_the_lookup_rule_and_its_vectorised_twin_agree():
    rng = np.random.default_rng(2)
    t0, dt, N = 0.0, 1e-3, 2001
    tq = np.concatenate([rng.uniform(-1, 3, 5000), np.arange(N) * dt, [np.nan, np.inf, -np.inf, 2.0, 2.0 + 1e-12, -0.0]])
    i_v, w_v = lookup_rows(tq, t0, dt, N)
    for t, i, w in zip(tq, i_v, w_v, strict=True):
        assert (i, w) == lookup_row(float(t), t0, dt, N)
