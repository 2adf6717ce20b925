"""The same tests for every registered transcription, on the paper's swing-up.

Each test is parametrised over :data:`swingup.trajectory.TRANSCRIPTIONS` as it stands when the
tests are collected, so a member added to the package is tested here without a change, and over
the variants of :data:`VARIANTS` (a member with options that change its method, e.g. multiple
shooting with a first-order hold). A member
declares ``defect_order`` (the order in its step of the dense defect of its reference); how to halve
its step and which options compare its optimum with the others' are in :data:`HALVE` and
:data:`FINE` when they are not the defaults (twice ``n_intervals``, the default options).

What the tests check, for every member:

* knot defect: the method's own constraint residual is at the solver's tolerance, and integrating
  the model accurately (DOP853) from each knot under the reference's input lands on the next knot
  within what the dense defect allows (``2 h max |x_ref' - f|``), an independent check;
* the dense defect falls at the member's order when its step is halved (measured at points that
  fall at no special place of any step: a grid of 7919 points);
* boundary conditions exact: ``x(0) = x0``, ``u(0) = u0``, ``x(T) = xT``, ``u(T) = uT``;
* bounds between the knots: the input and the track bound hold on the 1 ms grid of the controller,
  on a problem where both are active (the collocation members bound the Bernstein coefficients of
  their polynomials, which is conservative: where the path touches the track inside an interval it
  stays below the bound by up to the distance to its control polygon, 2.5e-3 m on LGR's default
  mesh of 250 ms intervals, so the track counts as active within 1 % of it);
* the optimal objective agrees across the members to 1e-3 (relative). Multiple shooting holds its
  input over whole samples, a restriction of the continuous problem: its optimum lies above the
  continuous one by O(h^2) in the hold ``h`` (the best piecewise-constant input is within O(h) of
  the optimal one, and at an optimum the cost grows with the square of the perturbation). It is
  compared with the input held over one controller sample (1 ms), where that gap is 5e-6 relative
  on the paper case (measured: 17.512814 against the collocation's 17.512724 at 100 intervals; held
  over 10 ms it is 17.524564, 7e-4 above). With the first-order hold the commands lie on lines
  between knots 10 ms apart, O(h^4) above the optimum of commands free at every sample (measured:
  17.512819): it is compared at its defaults, as the others. All start from the same guess, so they reach the same local optimum.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.trajectory import TRANSCRIPTIONS, get_transcription, paper_problem

MEMBERS = sorted(TRANSCRIPTIONS)

VARIANTS = {"multiple_shooting[foh]": ("multiple_shooting", {"input_hold": "foh"})}
"""Further cases: ``id -> (member name, option changes)``; the tables below are keyed by the id."""

CASES = MEMBERS + sorted(VARIANTS)


def _halve_substeps(opts: Any) -> Any:
    return dataclasses.replace(opts, substeps=2 * opts.substeps)


HALVE = {"multiple_shooting": _halve_substeps, "multiple_shooting[foh]": _halve_substeps}
"""How to halve a member's step (default: twice ``n_intervals``). Multiple shooting's reference is
its integrator's, so its step is the Runge-Kutta step (``substeps`` per sample)."""

START = {"multiple_shooting": {"n_intervals": 2000}, "multiple_shooting[foh]": {"n_intervals": 1000}, "lgr": {"degree": 3}}
"""The options the convergence starts from (default: the member's defaults). Held over one sample,
the input changes at every 1 ms, so the defect is not at the rounding floor from the start (with
the first-order hold over two samples too: each sample's command is on the line). LGR
at degree 3, the degree its ``defect_order`` is declared for (its order in the step is the degree)."""

FINE = {"multiple_shooting": {"n_intervals": 2000}}
"""The options of the objective comparison (default: the member's defaults)."""

BOUNDED = {"lgr": {"path_bounds": "hull"}}
"""The options of the bound test (default: the member's defaults): LGR keeps its bounds between its
points with ``path_bounds="hull"``, which is not its default (``tests/test_path_bounds.py`` shows
that its default passes them)."""

@pytest.fixture(scope="module")
def problem():
    return paper_problem()


def _member(case: str) -> Any:
    return get_transcription(VARIANTS[case][0] if case in VARIANTS else case)


def _options(case: str, changes: dict[str, dict[str, Any]]) -> Any:
    base = dataclasses.replace(_member(case).options_type(), **(VARIANTS[case][1] if case in VARIANTS else {}))
    return dataclasses.replace(base, **changes.get(case, {}))


@pytest.fixture(scope="module")
def default_solutions(problem):
    return {case: _member(case).solve(problem, _options(case, {})) for case in CASES}


def _generic_defect(traj: Any) -> float:
    """``max |x_ref' - f(x_ref, u_ref)| / s`` over 7919 points (a prime: no step's special points),
    per state relative to its peak rate ``s`` (floored as in :mod:`swingup.trajectory.refine`)."""
    t = np.linspace(0.0, traj.horizon, 7919)[1:-1]
    X, U = traj.reference.evaluate(t)
    F = traj.problem.system.f_many(X, U)
    peak = np.max(np.abs(F), axis=0)
    scale = np.maximum(peak, 1e-3 * float(np.max(peak)))
    return float(np.max(np.abs(traj.reference.derivative(t) - F) / scale))


# ---------------------------------------------------------------------------------------------- knot defect
@pytest.mark.parametrize("name", CASES)
def test_knot_defect(name, default_solutions, problem) -> None:
    traj = default_solutions[name]
    assert traj.stats.success and traj.stats.max_knot_defect < 1e-8
    sys_ = problem.system
    ref = traj.reference
    knots = traj.knots
    tq = np.linspace(0.0, problem.T, 4001)
    Xq, Uq = ref.evaluate(tq)
    resid = np.max(np.abs(ref.derivative(tq) - sys_.f_many(Xq, Uq)), axis=0)
    bp = np.asarray(ref.breakpoints)
    for k in range(0, knots.size - 1, max(1, (knots.size - 1) // 40)):  # 40 intervals along the horizon
        a, b = knots[k], knots[k + 1]
        x = ref.evaluate(np.array([a]))[0][0]
        # piece by piece between the reference's breakpoints (where its input may jump), each piece's
        # input from its inside
        cuts = np.concatenate([[a], bp[(bp > a + 1e-12) & (bp < b - 1e-12)], [b]])
        for a_, b_ in zip(cuts[:-1], cuts[1:], strict=True):
            def rhs(t: float, x: np.ndarray, a: float = a_, b: float = b_) -> np.ndarray:
                return sys_.f(x, ref.evaluate(np.array([min(max(t, a + 1e-12), b - 1e-12)]))[1][0])

            x = solve_ivp(rhs, (a_, b_), x, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        x_b = ref.evaluate(np.array([b - 1e-12]))[0][0]
        assert np.all(np.abs(x - x_b) <= 2 * (b - a) * resid + 1e-9), (k, x - x_b)


# ---------------------------------------------------------------------------------------------- dense defect order
@pytest.mark.parametrize("name", CASES)
def test_dense_defect_converges_at_its_order(name, problem) -> None:
    member = _member(name)
    order = member.defect_order  # every member declares it
    halve = HALVE.get(name, lambda o: dataclasses.replace(o, n_intervals=2 * o.n_intervals))
    opts = _options(name, START)
    defects = []
    prev = None
    for _ in range(3):
        traj = member.solve(problem, opts, guess=prev)
        defects.append(_generic_defect(traj))
        prev, opts = traj, halve(opts)
    rates = np.log2(np.array(defects[:-1]) / np.array(defects[1:]))
    assert defects[-1] < defects[0] and np.all(rates > order - 0.5) and np.all(rates < order + 1.5), (defects, rates)


# ---------------------------------------------------------------------------------------------- boundary conditions
@pytest.mark.parametrize("name", CASES)
def test_boundary_conditions_are_exact(name, default_solutions, problem) -> None:
    ref = default_solutions[name].reference
    X, U = ref.evaluate(np.array([0.0, problem.T]))
    np.testing.assert_allclose(X, [problem.x0, problem.xT], rtol=0, atol=1e-12)
    np.testing.assert_allclose(U, [problem.u0, problem.uT], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- bounds between knots
@pytest.mark.parametrize("name", CASES)
def test_bounds_hold_on_the_controller_grid(name) -> None:
    prob = paper_problem(track=0.25, u_max=7.0)  # both bounds active at the optimum
    traj = _member(name).solve(prob, _options(name, BOUNDED))
    t, X, U = traj.sample(1e-3)
    x = X[:, prob.system.state_index("x")]
    assert np.max(np.abs(x)) > 0.25 * 0.99 and np.max(np.abs(U)) > 7.0 - 1e-6  # active
    assert np.max(np.abs(x)) <= 0.25 + 1e-9 and np.max(np.abs(U)) <= 7.0 + 1e-9


# ---------------------------------------------------------------------------------------------- objective
def test_the_optimal_objectives_agree(problem) -> None:
    objectives = {name: _member(name).solve(problem, _options(name, FINE)).stats.objective for name in CASES}
    ref = objectives["hermite_simpson"]
    for name, J in objectives.items():
        assert abs(J - ref) <= 1e-3 * ref, (name, objectives)
