"""The shipped examples (acrobot, Furuta pendulum): user plants through the whole pipeline."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from swingup.pipeline import design

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module", params=["acrobot", "furuta"])
def example_design(request):
    mod = _load(request.param)
    return mod, design(mod.build_case())


@pytest.mark.slow
def test_example_closed_loop_succeeds_open_loop_fails(example_design):
    _, d = example_design
    assert d.trajectory.report.met_tolerance
    closed, opened = d.simulate(), d.simulate(closed_loop=False)
    assert closed.success
    assert not opened.success
    np.testing.assert_allclose(d.trajectory.reference.x[-1], d.case.problem.xT, atol=1e-9)


def test_example_respects_its_bounds(example_design):
    _, d = example_design
    prob = d.case.problem
    t, X, U = d.trajectory.sample(1e-3)
    lo, hi = prob.u_bounds
    assert np.all(U >= lo - 1e-6) and np.all(U <= hi + 1e-6)
    for name, (blo, bhi) in prob.state_bounds.items():
        i = d.system.state_index(name)
        assert np.all(X[:, i] >= blo - 1e-3) and np.all(X[:, i] <= bhi + 1e-3)


def test_furuta_lagrangian_conserves_energy_without_friction_and_torque():
    from scipy.integrate import solve_ivp

    mod = _load("furuta")
    sys_ = mod.furuta().with_params(b_a=0.0, b_p=0.0)
    p = sys_.params

    def energy(x):
        th, dth, al, dal = x
        r, lp, m, Ja, Jc, g = (p[k] for k in ("r", "l", "m", "Ja", "Jc", "g"))
        # closed form of the same kinetic energy: v_c = r th' e_t + lp (al' cos al e_t - th' sin al e_r - al' sin al e_z)
        v2 = (r * dth + lp * dal * np.cos(al)) ** 2 + (lp * dth * np.sin(al)) ** 2 + (lp * dal * np.sin(al)) ** 2
        return 0.5 * Ja * dth**2 + 0.5 * m * v2 + 0.5 * Jc * (dal**2 + dth**2 * np.sin(al) ** 2) + m * g * lp * np.cos(al)

    x0 = np.array([0.0, 3.0, 2.0, 0.0])
    sol = solve_ivp(lambda t, x: sys_.f(x, [0.0]), (0.0, 3.0), x0, rtol=1e-11, atol=1e-12)
    e = np.array([energy(x) for x in sol.y.T])
    assert np.max(np.abs(e - e[0])) < 1e-8 * max(1.0, abs(e[0]))


@pytest.mark.parametrize("name", ["acrobot", "furuta"])
def test_example_main_prints_metrics(name, tmp_path, capsys, monkeypatch):
    mod = _load(name)
    # reuse the solved case: main() designs again, which hits the cached NLP
    metrics = mod.main(tmp_path / name)
    out = capsys.readouterr().out
    assert "closed_loop_success: True" in out
    assert metrics["closed_loop_success"] and not metrics["open_loop_success"]
