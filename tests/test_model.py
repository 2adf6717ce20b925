"""The symbolic System: exact Jacobians against finite differences, batched evaluation, eq. (20)."""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest

from swingup.errors import NumericalError, ShapeError
from swingup.models import Link, System, cart_pendulum, double_pendulum, paper_pendulum, triple_pendulum

G, L_PAPER, B_PAPER = 9.81, 0.15, 0.07

PRESETS = {"paper": paper_pendulum, "double": double_pendulum, "triple": triple_pendulum}


def _eq20(x: np.ndarray, u: float, lc: float = L_PAPER, b: float = B_PAPER, g: float = G) -> np.ndarray:
    """The paper's state-space model, eq. (19)-(22), written out by hand."""
    x1, x2, _, x4 = x
    return np.array(
        [x2, 0.75 * g / lc * np.sin(x1) + 0.75 / lc * u * np.cos(x1) - b * x2, x4, u]
    )


def _random_points(sys_: System, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    X = rng.uniform(-1.0, 1.0, (k, sys_.n_states))
    X[:, sys_.angle_mask] = rng.uniform(-np.pi, np.pi, (k, int(sys_.angle_mask.sum())))
    U = rng.uniform(-20.0, 20.0, (k, sys_.n_inputs))
    return X, U


def _central_fd(sys_: System, x: np.ndarray, u: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central finite differences of f (test-only reference for the exact Jacobians)."""
    n, m = sys_.n_states, sys_.n_inputs
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        A[:, j] = (sys_.f(x + e, u) - sys_.f(x - e, u)) / (2 * h)
    for j in range(m):
        e = np.zeros(m)
        e[j] = h
        B[:, j] = (sys_.f(x, u + e) - sys_.f(x, u - e)) / (2 * h)
    return A, B


@pytest.fixture(scope="module", params=list(PRESETS))
def preset(request: pytest.FixtureRequest) -> System:
    return PRESETS[request.param]()


# ---------------------------------------------------------------------------------------- Jacobians
def test_jacobians_match_central_differences(preset: System) -> None:
    rng = np.random.default_rng(1)
    X, U = _random_points(preset, rng, 6)
    for x, u in zip(X, U, strict=True):
        A, B = preset.linearize(x, u)
        Afd, Bfd = _central_fd(preset, x, u)
        scale = max(1.0, np.max(np.abs(A)))
        # central differences with h = 1e-6: truncation ~h^2 |f'''|, rounding ~eps |f| / h ~ 1e-8 |f|
        np.testing.assert_allclose(A, Afd, rtol=0, atol=2e-6 * scale)
        np.testing.assert_allclose(B, Bfd, rtol=0, atol=2e-6 * max(1.0, np.max(np.abs(B))))


def test_linearize_many_and_f_many_match_pointwise(preset: System) -> None:
    rng = np.random.default_rng(2)
    X, U = _random_points(preset, rng, 7)
    A, B = preset.linearize_many(X, U)
    F = preset.f_many(X, U)
    assert A.shape == (7, preset.n_states, preset.n_states)
    assert B.shape == (7, preset.n_states, preset.n_inputs)
    assert F.shape == (7, preset.n_states)
    for k in range(7):
        Ak, Bk = preset.linearize(X[k], U[k])
        np.testing.assert_allclose(A[k], Ak, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(B[k], Bk, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(F[k], preset.f(X[k], U[k]), rtol=1e-14, atol=1e-14)
    # a 1-D input column is accepted for single-input systems, and an empty batch works
    np.testing.assert_allclose(preset.f_many(X, U[:, 0]), F, rtol=1e-15)
    assert preset.f_many(np.zeros((0, preset.n_states)), np.zeros((0, 1))).shape == (0, preset.n_states)


def test_paper_jacobian_closed_form() -> None:
    """A and B of eq. (19)-(22) by hand, at an arbitrary point."""
    sys1 = paper_pendulum()
    x = np.array([0.7, -1.3, 0.2, 0.4])
    u = 3.5
    A, B = sys1.linearize(x, [u])
    c = 0.75 / L_PAPER
    A_ref = np.array(
        [
            [0, 1, 0, 0],
            [c * (G * np.cos(x[0]) - u * np.sin(x[0])), -B_PAPER, 0, 0],
            [0, 0, 0, 1],
            [0, 0, 0, 0],
        ]
    )
    B_ref = np.array([[0.0], [c * np.cos(x[0])], [0.0], [1.0]])
    np.testing.assert_allclose(A, A_ref, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(B, B_ref, rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------------------------- eq. (20)
@pytest.mark.parametrize("mass", [0.01, 0.1, 1.0, 7.3])
def test_one_link_member_reproduces_eq20(mass: float) -> None:
    L, a = 0.3, 0.15
    link = Link(L=L, a=a, m=mass, J=mass * L**2 / 12.0, d=B_PAPER * (4.0 / 3.0) * mass * a**2)
    fam = cart_pendulum([link], g=G)
    preset = paper_pendulum(m=mass)
    rng = np.random.default_rng(3)
    X, U = _random_points(fam, rng, 20)
    for x, u in zip(X, U, strict=True):
        ref = _eq20(x, float(u[0]))
        np.testing.assert_allclose(fam.f(x, u), ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(preset.f(x, u), ref, rtol=1e-12, atol=1e-12)


def test_paper_preset_parameters_and_conventions() -> None:
    sys1 = paper_pendulum()
    assert sys1.state_names == ("phi1", "dphi1", "x", "dx")
    assert sys1.input_names == ("u",)
    assert sys1.angle_states == (True, False, False, False)
    p = sys1.params
    assert p["L1"] == pytest.approx(0.3) and p["a1"] == pytest.approx(0.15) and p["g"] == pytest.approx(9.81)
    # positive u accelerates the cart toward +x; hanging and upright at rest are equilibria
    assert sys1.f([np.pi, 0, 0, 0], [2.0])[3] == pytest.approx(2.0)
    np.testing.assert_allclose(sys1.f([np.pi, 0, 0, 0], [0.0]), 0.0, atol=1e-14)
    np.testing.assert_allclose(sys1.f([0, 0, 0, 0], [0.0]), 0.0, atol=1e-14)
    # upright: lambda^2 + b lambda - 3 g / (4 l) = 0 for the pendulum block; hanging: stable
    A_up, _ = sys1.linearize([0, 0, 0, 0], [0.0])
    lam = (-B_PAPER + np.sqrt(B_PAPER**2 + 3 * G / L_PAPER)) / 2
    assert np.max(np.linalg.eigvals(A_up).real) == pytest.approx(lam, rel=1e-12)
    A_down, _ = sys1.linearize([np.pi, 0, 0, 0], [0.0])
    pend = np.linalg.eigvals(A_down[:2, :2])
    np.testing.assert_allclose(pend.real, -B_PAPER / 2, rtol=1e-12)


def test_with_params_changes_values_and_shares_compiled_model() -> None:
    sys1 = paper_pendulum()
    heavy_g = sys1.with_params(g=2 * G)
    x = np.array([0.3, 0.0, 0.0, 0.0])
    # the gravity term doubles, the rest is unchanged
    f1, f2 = sys1.f(x, [0.0]), heavy_g.f(x, [0.0])
    assert f2[1] == pytest.approx(2 * f1[1], rel=1e-13)
    assert heavy_g.structure_key == sys1.structure_key
    assert sys1.params["g"] == pytest.approx(G)  # the original is untouched
    # an explicit parameter vector overrides the nominal one
    np.testing.assert_allclose(sys1.f(x, [0.0], heavy_g.param_values), f2, rtol=1e-15)


def test_from_callable_custom_system() -> None:
    def rhs(x, u, p):
        return [x[1], -p["k"] * ca.sin(x[0]) + u[0] - p["c"] * x[1]]

    osc = System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={"k": 4.0, "c": 0.5}, angles=["q"])
    assert osc.angle_states == (True, False)
    np.testing.assert_allclose(osc.f([0.5, 2.0], [1.0]), [2.0, -4.0 * np.sin(0.5) + 1.0 - 1.0], rtol=1e-14)
    A, B = osc.linearize([0.5, 2.0], [1.0])
    np.testing.assert_allclose(A, [[0, 1], [-4.0 * np.cos(0.5), -0.5]], rtol=1e-14)
    np.testing.assert_allclose(B, [[0.0], [1.0]])
    assert osc.state_index("dq") == 1 and osc.input_index("F") == 0


# ---------------------------------------------------------------------------------------- bad inputs
def test_bad_model_inputs_raise() -> None:
    sys1 = paper_pendulum()
    with pytest.raises(ShapeError, match=r"x must have shape \(4,\), got \(3,\)"):
        sys1.f([0.0, 0.0, 0.0], [0.0])
    with pytest.raises(ShapeError, match=r"u must have shape \(1,\)"):
        sys1.linearize(np.zeros(4), [0.0, 1.0])
    with pytest.raises(NumericalError, match="x contains NaN"):
        sys1.f([np.nan, 0.0, 0.0, 0.0], [0.0])
    with pytest.raises(ShapeError, match=r"X must have shape \(N, 4\)"):
        sys1.f_many(np.zeros((3, 5)), np.zeros((3, 1)))
    with pytest.raises(ShapeError, match=r"U must have shape \(3, 1\)"):
        sys1.linearize_many(np.zeros((3, 4)), np.zeros((2, 1)))
    with pytest.raises(ShapeError, match="unknown parameter 'mass'; valid names: g, L1"):
        sys1.with_params(mass=1.0)
    with pytest.raises(ShapeError, match="unknown state 'theta'"):
        sys1.state_index("theta")
    with pytest.raises(ShapeError, match="must return 2 expressions"):
        System.from_callable(lambda x, u, p: [x[1]], states=["q", "dq"], inputs=["F"])
    with pytest.raises(ShapeError, match="state names must be unique"):
        System.from_callable(lambda x, u, p: [x[1], u[0]], states=["q", "q"], inputs=["F"])
    with pytest.raises(ShapeError, match="needs L > 0 and m > 0"):
        Link(L=0.3, a=0.15, m=0.0, J=0.0)
    with pytest.raises(ShapeError, match="at least one link"):
        cart_pendulum([])


def test_a_right_hand_side_of_mx_expressions_is_refused_in_one_line():
    """An MX expression cannot be turned into the model's SX (CasADi raised its own NotImplementedError)."""
    for rhs in (lambda x, u, p: ca.MX.zeros(2), lambda x, u, p: [x[1], ca.MX(1.0)]):
        with pytest.raises(ShapeError, match=r"^the right-hand side returned a CasADi MX expression; write it with"):
            System.from_callable(rhs, states=["q", "dq"], inputs=["F"])


def test_a_right_hand_side_written_as_for_pytrajectory():
    """Unpacked states and sympy's sin/cos, as PyTrajectory users write them, give the same model."""
    import casadi as ca
    from sympy import cos, sin

    from swingup.models import System

    def f_pytrajectory(x, u, p):
        x1, x2, x3, x4 = x
        (u1,) = u
        return [x2, 3 / 4 * p["g"] / p["l"] * sin(x1) + 3 / 4 / p["l"] * u1 * cos(x1) - p["b"] * x2, x4, u1]

    def f_casadi(x, u, p):
        return ca.vertcat(x[1], 3 / 4 * p["g"] / p["l"] * ca.sin(x[0]) + 3 / 4 / p["l"] * u[0] * ca.cos(x[0]) - p["b"] * x[1], x[3], u[0])

    kw = dict(states=["phi1", "dphi1", "x", "dx"], inputs=["u"], params={"g": 9.81, "l": 0.15, "b": 0.07}, angles=["phi1"])
    a, b = System.from_callable(f_pytrajectory, **kw), System.from_callable(f_casadi, **kw)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = rng.normal(size=4), rng.normal(size=1)
        np.testing.assert_allclose(a.f(x, u), b.f(x, u), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(a.linearize(x, u)[0], b.linearize(x, u)[0], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(a.f([0.3, 0.1, 0, 0], [2.0]), paper_pendulum().f([0.3, 0.1, 0, 0], [2.0]), rtol=1e-12)


def test_pytrajectorys_two_argument_right_hand_side():
    """PyTrajectory's literal ``f(x, u)`` (numbers inside, sympy's sin/cos) builds the paper's pendulum."""
    from sympy import cos, sin

    from swingup.models import System

    def f(x, u):
        x1, x2, x3, x4 = x
        (u1,) = u
        g, length, b = 9.81, 0.15, 0.07
        return [x2, 3 / 4 * g / length * sin(x1) + 3 / 4 / length * u1 * cos(x1) - b * x2, x4, u1]

    sys_ = System.from_callable(f, states=["phi1", "dphi1", "x", "dx"], inputs=["u"], angles=["phi1"])
    rng = np.random.default_rng(4)
    for _ in range(5):
        x, u = rng.normal(size=4), rng.normal(size=1)
        np.testing.assert_allclose(sys_.f(x, u), paper_pendulum().f(x, u), rtol=1e-12, atol=1e-12)
    with pytest.raises(ShapeError, match=r"f\(x, u\) takes no parameters.*g"):
        System.from_callable(f, states=["phi1", "dphi1", "x", "dx"], inputs=["u"], params={"g": 9.81})
    with pytest.raises(ShapeError, match=r"write it as f\(x, u, p\)"):
        System.from_callable(lambda x: [x[1], x[0]], states=["q", "dq"], inputs=["F"])


# ---------------------------------------------------------------------------------------- user plants that compute NaN
def _pendulum(rhs, params=None):
    return System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={"g": 9.81} if params is None else params)


@pytest.mark.parametrize(
    "rhs",
    [
        lambda x, u, p: [x[1], -p["g"] * math.sin(x[0]) + u[0]],  # math.sin of a symbol is NaN in CasADi
        lambda x, u, p: [x[1], -p["g"] * np.sin(float(x[0])) + u[0]],
        lambda x, u, p: [x[1], -p["g"] * math.sqrt(x[0] ** 2 + 1.0) + u[0]],
    ],
    ids=["math.sin", "float()", "math.sqrt"],
)
def test_a_symbol_turned_into_a_number_is_refused_with_what_to_write(rhs):
    def unpacked(x, u, p):  # the same, written with unpacked states
        q, dq = x
        return rhs([q, dq], u, p)

    for f in (rhs, unpacked):
        with pytest.raises(ShapeError) as info:
            _pendulum(f)
        text = str(info.value)
        assert "the right-hand side computes NaN (the derivative of 'dq') for any state" in text
        assert "casadi.sin, casadi.cos" in text and "not math.sin/math.sqrt or float()" in text


def test_a_state_lost_to_a_number_is_found_against_the_function_on_numbers():
    """min(1, float(x)) folds the NaN away: the model is the constant 1; the function on numbers is not."""
    with pytest.raises(ShapeError, match=r"gives 1 for the derivative of 'dq' where the function on numbers gives -?\d"):
        _pendulum(lambda x, u, p: [x[1], min(1.0, float(x[0]))])
    with pytest.raises(ShapeError, match=r"the right-hand side of 'dq' is NaN or infinite at every test point"):
        _pendulum(lambda x, u, p: [x[1], 1.0 / (x[0] - x[0]) + u[0]])


def test_a_missing_parameter_is_named():
    msg = r"the right-hand side reads the parameter 'gg', which params does not give \(given: g\); add it: params=\{\.\.\., 'gg': value\}"
    with pytest.raises(ShapeError, match=msg):
        _pendulum(lambda x, u, p: [x[1], -p["gg"] * ca.sin(x[0]) + u[0]])
    with pytest.raises(ShapeError, match=r"reads the parameter 'k', which params does not give \(given: none\)"):
        _pendulum(lambda x, u, p: [x[1], -p["k"] * x[0]], params={})


def test_a_right_hand_side_that_returns_nothing_gets_the_usual_advice():
    def forgot(x, u, p):
        [x[1], -p["g"] * ca.sin(x[0]) + u[0]]  # noqa: B018 - the missing return, on purpose

    expected = r"^the right-hand side returned None instead of the 2 derivatives \(a list or a column of 2 expressions, one per state: did it miss a return\?\)"
    with pytest.raises(ShapeError, match=expected + "; write it with casadi's functions"):
        _pendulum(forgot)
    with pytest.raises(ShapeError, match=r"returned float instead of the 2 derivatives"):
        _pendulum(lambda x, u, p: 1.0)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), None, "9.81"])
def test_a_parameter_that_is_not_a_finite_number_is_named(value):
    """A NaN parameter made every derivative NaN and was reported as a problem with the right-hand side."""
    with pytest.raises(ShapeError, match=rf"^parameter 'g' is {re.escape(repr(value))}: every parameter value must be a finite number$"):
        _pendulum(lambda x, u, p: [x[1], -p["g"] * ca.sin(x[0]) + u[0]], params={"g": value})
    good = _pendulum(lambda x, u, p: [x[1], -p["g"] * ca.sin(x[0]) + u[0]])
    if value is not None and not isinstance(value, str):
        with pytest.raises(ShapeError, match="parameter 'g' is"):
            good.with_params(g=value)


@pytest.mark.filterwarnings("ignore::FutureWarning")  # casadi's notice on numpy.sin of a symbol
def test_valid_plants_pass_the_check():
    """Functions that are NaN on part of the space, integrators, sympy and numpy on symbols all build."""
    import sympy

    for rhs, x, expect in (
        (lambda x, u, p: [x[1], ca.sqrt(x[0]) + u[0]], [0.25, 0.0], [0.0, 0.5]),
        (lambda x, u, p: [x[1], ca.log(x[0]) + u[0]], [1.0, 2.0], [2.0, 0.0]),
        (lambda x, u, p: ca.vertcat(x[1], u[0]), [0.0, 3.0], [3.0, 0.0]),
        (lambda x, u, p: [x[1], -p["g"] * np.sin(x[0]) + u[0]], [0.5, 0.0], [0.0, -9.81 * math.sin(0.5)]),
        (lambda x, u, p: [x[1], -p["g"] * sympy.sin(x[0]) + u[0]], [0.5, 0.0], [0.0, -9.81 * math.sin(0.5)]),
    ):
        np.testing.assert_allclose(_pendulum(rhs).f(x, [0.0]), expect, rtol=1e-14)
