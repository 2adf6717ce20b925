"""Path bounds of the collocation transcriptions: ``path_bounds="hull"`` (Hermite-Simpson's default) bounds the
Bernstein coefficients of each interval's polynomials, so the dense interpolant keeps the bounds
between the points; ``"points"`` bounds the values at the points only, and its interpolant passes
them (the check of the shared bound test can fail)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swingup.errors import ConfigError
from swingup.trajectory import CollocationOptions, LGROptions, get_transcription, paper_problem
from swingup.trajectory.transcription.lgr import bernstein_matrix, lgr_support

COLLOCATION = {"hermite_simpson": CollocationOptions, "lgr": LGROptions}


def _excess(name: str, path_bounds: str) -> tuple[float, float, float]:
    prob = paper_problem(track=0.25, u_max=7.0)
    traj = get_transcription(name).solve(prob, COLLOCATION[name](path_bounds=path_bounds))
    _, X, U = traj.sample(1e-3)
    return float(np.max(np.abs(X[:, prob.system.state_index("x")])) - 0.25), float(np.max(np.abs(U)) - 7.0), traj.stats.objective


@pytest.mark.parametrize("name", sorted(COLLOCATION))
def test_points_pass_the_bounds_between_the_points_and_the_hull_does_not(name) -> None:
    dx_p, du_p, J_p = _excess(name, "points")
    dx_h, du_h, J_h = _excess(name, "hull")
    assert dx_p > 1e-5 and du_p > 1e-3  # measured: HS 7.9e-5 m, 0.012 m/s^2; LGR 1.2e-3 m, 0.21 m/s^2
    assert dx_h <= 1e-9 and du_h <= 1e-9
    assert J_p <= J_h <= J_p * 1.01  # the hull restricts the points' problem: it costs a little more


def test_bernstein_coefficients_bound_the_polynomial() -> None:
    """The coefficients of a polynomial through random values at the LGR support points reproduce it
    (Bernstein sum at 201 points) and contain it."""
    rng = np.random.default_rng(5)
    tau = np.linspace(-1.0, 1.0, 201)
    r = (tau + 1.0) / 2.0
    for N in (3, 5, 8):
        s = lgr_support(N)
        vals = rng.normal(size=N + 1)
        b = bernstein_matrix(s) @ vals
        dense = sum(b[j] * math.comb(N, j) * r**j * (1 - r) ** (N - j) for j in range(N + 1))
        np.testing.assert_allclose(np.polyval(np.polyfit(s, vals, N), tau), dense, atol=1e-10)
        assert b.min() - 1e-12 <= dense.min() and dense.max() <= b.max() + 1e-12
        assert b[0] == pytest.approx(vals[0]) and b[-1] == pytest.approx(vals[-1])


@pytest.mark.parametrize("options", [CollocationOptions, LGROptions])
def test_an_unknown_mode_is_refused(options) -> None:
    with pytest.raises(ConfigError, match=r"unknown path_bounds 'convex'; valid: hull, points"):
        options(path_bounds="convex")


def test_the_config_keys_reach_the_options() -> None:
    from swingup.io import load_config

    hs = load_config('preset = "paper"\n[problem]\ntranscription_options = {path_bounds = "points"}\n').to_case()
    assert hs.collocation.path_bounds == "points" and CollocationOptions().path_bounds == "hull"
    ms = load_config(
        'preset = "paper"\n[problem]\ntranscription = "multiple_shooting"\ntranscription_options = {input_hold = "foh"}\n'
    ).to_case()
    assert ms.collocation.input_hold == "foh"
    with pytest.raises(ConfigError, match=r"transcription_options.unknown path_bounds 'x'; valid: hull, points"):
        load_config('preset = "paper"\n[problem]\ntranscription_options = {path_bounds = "x"}\n').to_case()
