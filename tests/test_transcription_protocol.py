"""The transcription extension point: a new member defined here, registered and run end to end.

The toy member is trapezoidal collocation (states and inputs at the knots, the defect
``x_{k+1} - x_k - h/2 (f_k + f_{k+1})``, the trapezoidal rule of the running cost), built with
plain ``ca.nlpsol`` on the shared pieces of :mod:`swingup.trajectory.nlp`. Nothing under ``src/``
knows about it: it reaches the pipeline, the retries, the refinement and the TOML loader through
the registry only. The contract test runs every registered member, the built-in ones and the toy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest

from swingup.errors import ConfigError, ShapeError
from swingup.io import load_config
from swingup.pipeline import design, get_case
from swingup.trajectory import (
    TRANSCRIPTIONS,
    CollocationOptions,
    Reference,
    RobustOptions,
    SampledReference,
    Trajectory,
    get_transcription,
    paper_problem,
    register_transcription,
    solve_robust,
    solve_transition,
)
from swingup.trajectory.guesses import initial_values
from swingup.trajectory.nlp import ipopt_options, knot_bounds, knot_mesh, run_ipopt, running_cost, solve_stats
from swingup.trajectory.refine import subdivide_options

BUILT_IN = sorted(TRANSCRIPTIONS)  # at collection time: the members src/ registers


# ---------------------------------------------------------------------------------------------- the toy member
@dataclass(frozen=True)
class ToyOptions:
    n_intervals: int = 100
    mesh: np.ndarray | None = None
    max_iter: int = 500
    initial_guess: Trajectory | None = None
    tol: float = 1e-10


@dataclass(frozen=True, eq=False)
class ToyReference:
    """On ``[t_k, t_{k+1}]`` the state's derivative is linear from ``f_k`` to ``f_{k+1}`` (the state is the
    quadratic from ``x_k`` that reaches ``x_{k+1}`` up to the knot defect); the input is linear."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    f: np.ndarray

    @property
    def horizon(self) -> float:
        return float(self.t[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        return self.t

    def _locate(self, t):
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(tq, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        return tq, k, (tc - self.t[k])[:, None], np.diff(self.t)[k][:, None]

    def evaluate(self, t):
        _, k, tau, h = self._locate(t)
        X = self.x[k] + tau * (self.f[k] + (self.f[k + 1] - self.f[k]) * (tau / (2 * h)))
        U = self.u[k] + (self.u[k + 1] - self.u[k]) * (tau / h)
        return X, U

    def derivative(self, t):
        tq, k, tau, h = self._locate(t)
        out = self.f[k] + (self.f[k + 1] - self.f[k]) * (tau / h)
        out[(tq < self.t[0]) | (tq > self.t[-1])] = 0.0
        return out


class Trapezoid:
    name = "toy"
    options_type = ToyOptions
    guesses = ("linear", "smooth")

    def solve(self, problem, options=None, *, guess=None):
        t_start = time.perf_counter()
        opts = options or ToyOptions()
        sys_ = problem.system
        n, m = sys_.n_states, sys_.n_inputs
        mesh = knot_mesh(problem, opts.n_intervals, opts.mesh)
        N = mesh.size - 1
        h = np.diff(mesh)
        if guess is None:
            guess = opts.initial_guess if opts.initial_guess is not None else "linear"
        X0, U0, _ = initial_values(problem, mesh, guess)
        cost, _ = running_cost(problem)
        X, U = ca.SX.sym("X", n, N + 1), ca.SX.sym("U", m, N + 1)
        p = ca.DM(sys_.param_values)
        F = sys_.casadi_f.map(N + 1)(X, U, ca.repmat(p, 1, N + 1))
        L = cost.map(N + 1)(X, U, ca.repmat(p, 1, N + 1))
        H = ca.DM(h).T
        g = X[:, 1:] - X[:, :-1] - ca.repmat(H / 2, n, 1) * (F[:, :-1] + F[:, 1:])
        J = ca.sum2(H / 2 * (L[:, :-1] + L[:, 1:]))
        w = ca.veccat(X, U)  # column-major: X knot by knot, then U knot by knot
        ipopt = ipopt_options(opts.tol, 1e-11, opts.max_iter)
        solver = ca.nlpsol("toy", "ipopt", {"x": w, "f": J, "g": ca.vec(g)}, {"ipopt": ipopt, "print_time": False, "error_on_fail": False})
        lbX, ubX, lbU, ubU = knot_bounds(problem, N + 1)
        pack = lambda A, B: np.concatenate([A.reshape(-1), B.reshape(-1)])  # noqa: E731 - (N+1, n) row-major = column-major of (n, N+1)
        lbw, ubw = pack(lbX, lbU), pack(ubX, ubU)
        sol = run_ipopt(
            solver, problem=problem, n_intervals=N, max_iter=opts.max_iter, method=self.name,
            x0=np.clip(pack(X0, U0), lbw, ubw), lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0,
        )
        Xs = sol.x[: n * (N + 1)].reshape(N + 1, n)
        Us = sol.x[n * (N + 1) :].reshape(N + 1, m)
        Fs = sys_.f_many(Xs, Us)
        defect = Xs[1:] - Xs[:-1] - h[:, None] / 2 * (Fs[:-1] + Fs[1:])
        ref = ToyReference(t=mesh, x=Xs, u=Us, f=Fs)
        stats = solve_stats(sol, t_start, float(np.max(np.abs(defect))))
        return Trajectory(problem=problem, reference=ref, stats=stats, transcription=self.name, knots=mesh)

    def refine(self, traj, options, defect, tol):
        return subdivide_options(traj, options, defect, tol)


TOY = Trapezoid()


@pytest.fixture(scope="module")
def toy():
    """The toy member, registered for this module's tests and removed afterwards."""
    register_transcription("toy", TOY)
    yield TOY
    del TRANSCRIPTIONS["toy"]


@pytest.fixture(scope="module")
def problem():
    return paper_problem()


@pytest.fixture(scope="module")
def toy_design(toy):
    case = get_case("paper").replace(transcription="toy", collocation=None)
    return design(case)


def _trapezoid_defect(traj: Trajectory) -> np.ndarray:
    """Recomputed here from the knot values the toy returned."""
    ref = traj.reference
    F = traj.problem.system.f_many(ref.x, ref.u)
    return ref.x[1:] - ref.x[:-1] - np.diff(ref.t)[:, None] / 2 * (F[:-1] + F[1:])


# ---------------------------------------------------------------------------------------------- end to end
def test_the_registry_lists_the_toy_and_refuses_unknown_names(toy) -> None:
    assert TRANSCRIPTIONS["toy"] is toy and get_transcription("toy") is toy
    assert get_transcription(toy) is toy
    assert "hermite_simpson" in TRANSCRIPTIONS and "toy" in TRANSCRIPTIONS
    with pytest.raises(ConfigError, match=r"^unknown transcription 'nope'; valid: hermite_simpson, (\w+, )*toy$"):
        get_transcription("nope")
    with pytest.raises(ConfigError, match=r"unknown transcription 'nope'; valid: hermite_simpson, (\w+, )*toy"):
        get_case("paper").replace(transcription="nope")


def test_the_toy_designs_the_paper_case_end_to_end(toy_design, problem) -> None:
    d = toy_design
    traj = d.trajectory
    assert d.case.transcription == "toy" and isinstance(d.case.collocation, ToyOptions)
    assert traj.transcription == "toy" and isinstance(traj.reference, ToyReference)
    assert traj.stats.success and traj.knots.size == 101
    # boundary conditions at the knots and in the dense reference
    np.testing.assert_array_equal(traj.reference.x[[0, -1]], [problem.x0, problem.xT])
    X, U = traj.evaluate([0.0, problem.T])
    np.testing.assert_allclose(X, [problem.x0, problem.xT], rtol=0, atol=1e-12)
    np.testing.assert_allclose(U, [[0.0], [0.0]], rtol=0, atol=1e-12)
    # the trapezoidal defect, recomputed from the knot values, is what the stats report and small
    defect = np.max(np.abs(_trapezoid_defect(traj)))
    assert defect < 1e-9 and defect == pytest.approx(traj.stats.max_knot_defect, abs=1e-14)
    # the same optimum as Hermite-Simpson: the objective's error shrinks at second order (observed
    # 0.267, 0.0670, 0.0168 for N = 50, 100, 200, against 17.5127 of Hermite-Simpson on 200 intervals)
    hs = solve_transition(problem, CollocationOptions(n_intervals=200))
    errors = np.array([TOY.solve(problem, ToyOptions(n_intervals=N)).stats.objective - hs.stats.objective for N in (50, 100, 200)])
    assert errors[1] == pytest.approx(traj.stats.objective - hs.stats.objective, rel=1e-9)
    assert np.all(errors > 0) and np.all((errors[:-1] / errors[1:] > 3.7) & (errors[:-1] / errors[1:] < 4.3)), errors
    assert np.max(np.abs(traj.reference.x[:, 0] - hs.evaluate(traj.knots)[0][:, 0])) < 0.1  # the angle, rad
    # the TV-LQR on the toy's reference and the closed loop (open loop fails, as in the paper)
    assert d.reference is traj.reference
    assert np.all(np.isfinite(d.gains.K)) and d.gains.K.shape[0] == round(problem.T / d.case.dt) + 1
    closed, opened = d.simulate(), d.simulate(closed_loop=False)
    assert closed.success and not opened.success
    assert np.max(np.abs(closed.final_error)) < 1e-2


def test_the_paper_reference_of_the_toy(toy_design, problem) -> None:
    """The paper's 10 ms samples of the toy's reference; on 200 intervals the closed loop tracks them
    to the success tolerances (on 100 the cart ends 1.2 mm off, above the 1 mm of the criteria)."""
    traj = TOY.solve(problem, ToyOptions(n_intervals=200))
    d = design(toy_design.case.replace(reference="paper"), trajectory=traj)
    assert isinstance(d.reference, SampledReference) and d.reference.t.size == 201
    X, U = traj.evaluate(d.reference.t)
    np.testing.assert_array_equal(d.reference.x, X)
    np.testing.assert_array_equal(d.reference.u, U)
    assert d.simulate().success


def test_retries_and_refinement_run_the_toy(toy, problem) -> None:
    """From a coarse mesh the dense defect is above the tolerance; the member's refine subdivides it."""
    ro = RobustOptions(guesses=("linear",), defect_tol=0.05, max_refinements=3)
    traj = solve_robust(problem, ToyOptions(n_intervals=10), ro, transcription="toy")
    stages = [(a.stage, a.n_intervals) for a in traj.attempts]
    assert stages[0] == ("guess", 10) and stages[1][0] == "refine" and stages[1][1] in (20, 30)
    assert traj.transcription == "toy" and traj.knots.size - 1 == stages[-1][1]
    assert traj.report.met_tolerance and traj.report.defect.max_relative <= 0.05
    assert traj.report.attempts[0].max_relative_defect > 0.05
    # the pipeline dispatches the robust path through the registry too
    case = get_case("paper").replace(transcription="toy", collocation=ToyOptions(n_intervals=10), robust=ro)
    from swingup.pipeline import solve_case

    again = solve_case(case)
    assert [(a.stage, a.n_intervals) for a in again.attempts] == stages
    assert again.stats.objective == pytest.approx(traj.stats.objective, rel=1e-9)


def test_retries_stop_when_the_member_cannot_refine(problem, caplog) -> None:
    class Fixed(Trapezoid):
        def refine(self, traj, options, defect, tol):
            return None

    ro = RobustOptions(guesses=("linear",), defect_tol=0.05, max_refinements=3)
    traj = solve_robust(problem, ToyOptions(n_intervals=10), ro, transcription=Fixed())  # a member, unregistered
    assert [a.stage for a in traj.attempts] == ["guess"] and not traj.report.met_tolerance
    assert "exceeds the tolerance 0.05 after 0 refinement passes (10 intervals)" in caplog.text


def test_retries_refuse_guesses_the_member_does_not_accept(toy, problem) -> None:
    with pytest.raises(ConfigError, match=r"transcription 'toy' does not accept the guesses \['swing'\]; set RetryOptions.guesses to some of linear, smooth"):
        solve_robust(problem, ToyOptions(n_intervals=10), RobustOptions(), transcription="toy")
    with pytest.raises(ConfigError, match=r"transcription 'toy' takes ToyOptions, got CollocationOptions"):
        solve_robust(problem, CollocationOptions(), RobustOptions(guesses=("linear",)), transcription=toy)


def test_case_options_must_be_the_transcriptions(toy) -> None:
    base = get_case("paper")
    assert base.transcription == "hermite_simpson" and isinstance(base.collocation, CollocationOptions)
    with pytest.raises(ConfigError, match=r"transcription 'toy' takes ToyOptions, got CollocationOptions: pass ToyOptions\(\.\.\.\)"):
        base.replace(transcription="toy")
    assert base.replace(transcription="toy", collocation=None).collocation == ToyOptions()
    with pytest.raises(ConfigError, match="Case.transcription is a registry name, got Trapezoid"):
        base.replace(transcription=toy)


def test_toml_selects_the_transcription(toy) -> None:
    case = load_config('preset = "paper"\n[problem]\ntranscription = "toy"\nT = 2.5\n').to_case()
    assert case.transcription == "toy" and isinstance(case.collocation, ToyOptions)
    assert case.collocation.n_intervals == 125  # the preset's mesh density, as for Hermite-Simpson
    cfg = load_config('preset = "paper"\n[problem]\ntranscription = "toy"\nn_intervals = 40\n')
    assert cfg.to_case().collocation.n_intervals == 40
    again = load_config(cfg.resolved().to_toml())
    assert again.problem.transcription == "toy" and again.to_case().collocation == ToyOptions(n_intervals=40)
    plain = load_config('preset = "paper"\n[problem]\nT = 2.0\n').to_case()
    assert plain.transcription == "hermite_simpson" and isinstance(plain.collocation, CollocationOptions)
    with pytest.raises(ConfigError, match=r"^\[problem\] unknown transcription 'trap'; valid: hermite_simpson, (\w+, )*toy$"):
        load_config('preset = "paper"\n[problem]\ntranscription = "trap"\n').to_case()


# ---------------------------------------------------------------------------------------------- registration
def test_registration_checks_the_member(toy) -> None:
    class NoRefine:
        name = "half"
        options_type = ToyOptions
        guesses = ("linear",)

        def solve(self, problem, options=None, *, guess=None):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(ConfigError, match=r"transcription 'half' lacks refine of the Transcription protocol"):
        register_transcription("half", NoRefine())

    @dataclass(frozen=True)
    class Bare:
        n_intervals: int = 10

    def member(name: str = "other", options_type: type = ToyOptions, guesses: tuple = ("linear",)) -> Trapezoid:
        m = Trapezoid()
        m.name, m.options_type, m.guesses = name, options_type, guesses
        return m

    with pytest.raises(ConfigError, match=r"transcription 'other' must be registered under its own name 'toy'"):
        register_transcription("other", Trapezoid())
    with pytest.raises(ConfigError, match=r"options_type Bare lacks the fields mesh, max_iter, initial_guess"):
        register_transcription("other", member(options_type=Bare))
    with pytest.raises(ConfigError, match=r"options_type must be a dataclass"):
        register_transcription("other", member(options_type=dict))
    with pytest.raises(ConfigError, match=r"accepts unknown guesses \['spiral'\]"):
        register_transcription("other", member(guesses=("spiral",)))
    with pytest.raises(ConfigError, match=r"transcription name 'two words' is not an identifier"):
        register_transcription("two words", member(name="two words"))
    with pytest.raises(ConfigError, match=r"a transcription named 'toy' is already registered"):
        register_transcription("toy", member(name="toy"))
    assert register_transcription("toy", toy) is toy  # the same member again is fine
    assert "other" not in TRANSCRIPTIONS and "half" not in TRANSCRIPTIONS
    with pytest.raises(ConfigError, match=r"a transcription is a name \(.*\) or a member, got int"):
        get_transcription(3)


# ---------------------------------------------------------------------------------------------- the contract
@pytest.fixture(scope="module")
def solved(toy, problem):
    """One solve of the paper problem by every registered member, with its default options."""
    return {name: get_transcription(name).solve(problem) for name in [*BUILT_IN, "toy"]}


@pytest.mark.parametrize("name", [*BUILT_IN, "toy"])
def test_every_transcription_meets_the_protocol(name, solved, problem) -> None:
    traj = solved[name]
    ref = traj.reference
    T = problem.T
    assert isinstance(ref, Reference) and traj.transcription == name
    assert ref.horizon == T and traj.horizon == T
    # boundary conditions: exact at 0 and T (up to the rounding of the interpolant), held outside
    X, U = ref.evaluate(np.array([-1.0, 0.0, T, T + 1.0]))
    np.testing.assert_allclose(X, [problem.x0, problem.x0, problem.xT, problem.xT], rtol=0, atol=1e-12)
    np.testing.assert_allclose(U, np.zeros((4, 1)), rtol=0, atol=1e-12)
    # breakpoints and knots: sorted, from 0 to T
    for times in (ref.breakpoints, traj.knots):
        assert np.all(np.diff(times) > 0) and times[0] == 0.0 and times[-1] == pytest.approx(T, abs=1e-12)
    # continuous state: across each interior breakpoint it moves by at most |x'| d (|x'| < 100 here);
    # the input may jump there (a held input does), within its bounds
    b = ref.breakpoints[1:-1]
    d = 1e-7
    (XL, UL), (XR, UR) = ref.evaluate(b - d), ref.evaluate(b + d)
    assert np.max(np.abs(XR - XL)) < 100 * 2 * d
    assert np.all(np.abs(np.vstack([UL, UR])) <= problem.u_bounds[1] + 1e-9)
    # derivative: central differences of evaluate at points between the breakpoints
    s = np.array([0.2, 0.5, 0.8])
    t = (ref.breakpoints[:-1, None] + np.diff(ref.breakpoints)[:, None] * s[None, :]).reshape(-1)
    e = 1e-6
    fd = (ref.evaluate(t + e)[0] - ref.evaluate(t - e)[0]) / (2 * e)
    np.testing.assert_allclose(ref.derivative(t), fd, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(ref.derivative(np.array([-0.5, T + 0.5])), np.zeros((2, problem.n_states)))
    # the measures written against the protocol work on it: the dense defect of a converged solve
    assert np.all(np.isfinite(traj.dense_defect())) and np.max(traj.dense_defect()) < 1.0
    assert traj.stats.max_knot_defect < 1e-8


def test_a_warm_start_crosses_transcriptions(solved, problem) -> None:
    """Any transcription's trajectory is a guess for any other (the guess samples its Reference)."""
    hs = solved["hermite_simpson"]
    warm = TOY.solve(problem, ToyOptions(n_intervals=100), guess=hs)
    assert warm.stats.iterations < solved["toy"].stats.iterations
    assert warm.stats.objective == pytest.approx(solved["toy"].stats.objective, rel=1e-9)
    back = solve_transition(problem, CollocationOptions(n_intervals=100), guess=solved["toy"])
    assert back.stats.objective == pytest.approx(hs.stats.objective, rel=1e-9)


# ---------------------------------------------------------------------------------------------- the sampled reference
def test_sampled_reference_derivative_is_the_chord_slope() -> None:
    t = np.array([0.0, 0.5, 1.5, 2.0])
    x = np.array([[0.0, 1.0], [1.0, 1.0], [3.0, 0.0], [2.0, 0.0]])
    ref = SampledReference(t=t, x=x, u=np.zeros((4, 1)))
    assert isinstance(ref, Reference)
    slopes = np.array([[2.0, 0.0], [2.0, -1.0], [-2.0, 0.0]])  # by hand: dx / dt per interval
    D = ref.derivative(np.array([0.0, 0.25, 0.5, 1.0, 1.5, 1.75, 2.0]))
    np.testing.assert_array_equal(D, slopes[[0, 0, 1, 1, 2, 2, 2]])  # right-continuous, T takes the last
    np.testing.assert_array_equal(ref.derivative(np.array([-0.1, 2.1])), np.zeros((2, 2)))
    # consistent with central differences of evaluate between the samples
    tq = np.array([0.1, 0.4, 0.9, 1.2, 1.8])
    e = 1e-6
    fd = (ref.evaluate(tq + e)[0] - ref.evaluate(tq - e)[0]) / (2 * e)
    np.testing.assert_allclose(ref.derivative(tq), fd, rtol=0, atol=1e-8)


def test_trajectory_knots_are_checked() -> None:
    ref = SampledReference(t=np.array([0.0, 1.0, 2.0]), x=np.zeros((3, 4)), u=np.zeros((3, 1)))
    prob = paper_problem()
    traj = Trajectory(problem=prob, reference=ref, stats=None)  # type: ignore[arg-type]
    np.testing.assert_array_equal(traj.knots, ref.breakpoints)  # default: the breakpoints
    assert traj.transcription is None
    with pytest.raises(ShapeError, match=r"the knots of a trajectory must run from 0 to T = 2.0, got \[0.0, 1.0\]"):
        Trajectory(problem=prob, reference=ref, stats=None, knots=np.array([0.0, 1.0]))  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="at least two increasing times"):
        Trajectory(problem=prob, reference=ref, stats=None, knots=np.array([0.0, 2.0, 1.0]))  # type: ignore[arg-type]
