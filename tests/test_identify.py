"""Parameter identification from recorded data (swingup.analysis.identify, ``swingup identify``).

The logs are made here from known parameters: the plant integrated by SciPy's ``solve_ivp`` (not the
fit's RK4) and read by the apparatus's encoder model (2048 counts per revolution, 10 um per cart
count), so the fit meets the quantisation the rig's encoders give.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.analysis import IdentLog, default_fit, identify, read_log
from swingup.cli import main
from swingup.errors import ConfigError
from swingup.io import load_config
from swingup.models import double_pendulum, paper_pendulum, with_speed_loop
from swingup.simulation.apparatus import EncoderModel

COUNTS = 2048
RES = np.array([2 * math.pi / COUNTS, 1e-5])
DT = 0.005


def _free_swing(system, x0, T=4.0):
    """Exact states at the samples of a free swing with the cart held (u = 0)."""
    t = np.arange(0.0, T, DT)
    sol = solve_ivp(lambda s, x: system.f(x, [0.0]), (0.0, t[-1]), x0, t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    return t, sol.y.T


def _driven(system, x0, u_of_t, T=4.0):
    """Exact states at the samples with the input held from each sample to the next."""
    t = np.arange(0.0, T, DT)
    X = np.zeros((t.size, len(x0)))
    X[0] = x0
    for k in range(t.size - 1):
        uk = float(u_of_t(t[k]))
        X[k + 1] = solve_ivp(lambda s, x, uk=uk: system.f(x, [uk]), (t[k], t[k + 1]), X[k], rtol=1e-11, atol=1e-12).y[:, -1]
    return t, X


def _read(system, X, res):
    """Absolute link angles (and the cart position) through the apparatus's encoders."""
    enc = EncoderModel(system)
    return enc.read(X, np.array([res[0]] * (enc.n - 1) + [res[1]]))


@pytest.fixture(scope="module")
def single():
    """The paper's pendulum with J and d off the preset's values; its free swing from 0.6 rad off hanging."""
    model = paper_pendulum()
    p = model.params
    true = model.with_params(J1=p["J1"] * 1.08, d1=p["d1"] * 0.85)
    t, X = _free_swing(true, [math.pi - 0.6, 0.0, 0.0, 0.0])
    return model, true, t, X


def _within(res, true, names):
    for k in names:
        lo, hi = res.interval(k)
        assert lo <= true.params[k] <= hi, f"{k}: true {true.params[k]} not in [{lo}, {hi}]"


def test_noise_free_swing_recovers_the_parameters_to_high_precision(single):
    model, true, t, X = single
    res = identify(model, IdentLog(t=t, angles=X[:, [0]]))
    assert res.names == ("J1", "d1") == default_fit(model)
    for k in res.names:
        assert res.values[k] == pytest.approx(true.params[k], rel=1e-6)
        assert res.values[k] != pytest.approx(res.nominal[k], rel=1e-3)  # it moved from the start
    assert res.rms < 1e-8


def test_quantised_swing_true_values_within_the_intervals(single):
    model, true, t, X = single
    Y = _read(true, X, RES)
    assert np.max(np.abs(Y[:, 0] - X[:, 0])) > 1e-3  # the readings are quantised
    res = identify(model, IdentLog(t=t, angles=Y[:, [0]]))
    _within(res, true, res.names)
    for k in res.names:  # the intervals say something: a few percent at most
        lo, hi = res.interval(k)
        assert hi - lo < 0.05 * true.params[k]
    # the residuals are the quantisation's: rms near q / sqrt(12)
    assert 0.5 * RES[0] / math.sqrt(12) < res.rms < 2 * RES[0] / math.sqrt(12)
    assert res.fit.shape == res.data.shape == (t.size, 1)


def test_unidentifiable_set_is_refused_by_the_jacobian_rank(single):
    model, _, t, X = single
    with pytest.raises(ConfigError, match=r"not identifiable together.*rank 4 of 5") as info:
        identify(model, IdentLog(t=t, angles=X[:, [0]]), ["a1", "J1", "d1"])
    assert "\n" not in str(info.value)
    # two of the three are identifiable with the third held
    res = identify(model, IdentLog(t=t, angles=X[:, [0]]), ["a1", "d1"])
    assert res.rank == 4


def test_tau_of_a_held_cart_is_refused(single):
    model, _, t, X = single
    aug = with_speed_loop(model, 0.01)
    with pytest.raises(ConfigError, match="does not depend on tau"):
        identify(aug, IdentLog(t=t, angles=X[:, [0]]), ["J1", "d1", "tau"])


def test_driven_run_with_speed_loop_recovers_tau_within_the_intervals():
    model = paper_pendulum()
    p = model.params
    true = with_speed_loop(model.with_params(J1=p["J1"] * 0.95, d1=p["d1"] * 1.1), 0.013)

    def u(s):
        return 3.0 * math.sin(2 * math.pi * 0.9 * s) + 2.0 * math.sin(2 * math.pi * 2.3 * s + 1.0)

    t, X = _driven(true, [math.pi, 0.0, 0.0, 0.0, 0.0], u, T=3.0)
    Y = _read(model, X[:, :4], RES)
    log = IdentLog(t=t, angles=Y[:, [0]], u=np.array([u(s) for s in t]), x=Y[:, 1])
    res = identify(with_speed_loop(model, 0.01), log, ["J1", "d1", "tau"])
    _within(res, true, res.names)
    assert res.values["tau"] == pytest.approx(0.013, rel=0.01)
    assert "tau = " in res.to_toml().split("[plant]")[1]


def test_closed_loop_apparatus_run_recovers_links_and_tau(paper_design):
    """A swing-up on the apparatus simulator (speed loop 13 ms, the paper's encoders, J1 +6 %, d1 -10 %):
    the first second of what the controller read and commanded, fitted with the speed-loop model."""
    from swingup.simulation.apparatus import Scenario, simulate_apparatus

    model = paper_design.system
    p = model.params
    true = model.with_params(J1=p["J1"] * 1.06, d1=p["d1"] * 0.9)
    run = simulate_apparatus(paper_design, Scenario.paper_rig(tau=0.013), params=true.param_values, seed=0)
    names = list(run.ctrl_names)
    K = int(np.searchsorted(run.t, 1.0)) + 1
    phi = run.xhat[:K, names.index("phi1")]
    assert np.allclose(phi / RES[0], np.round(phi / RES[0]))  # encoder counts
    log = IdentLog(t=run.t[:K], angles=phi[:, None], u=run.u[:K, 0], x=run.xhat[:K, names.index("x")])
    res = identify(with_speed_loop(model, 0.01), log, ["J1", "d1", "tau"], substeps=1)
    _within(res, true, ["J1", "d1"])
    lo, hi = res.interval("tau")
    assert lo <= 0.013 <= hi and hi - lo < 1e-4


@pytest.fixture(scope="module")
def double():
    model = double_pendulum()
    p = model.params
    true = model.with_params(J1=p["J1"] * 1.05, d1=p["d1"] * 0.9, J2=p["J2"] * 0.96, d2=p["d2"] * 1.1)
    t, X = _free_swing(true, [math.pi - 0.5, 0.0, math.pi + 0.4, 0.0, 0.0, 0.0], T=3.0)
    return model, true, t, _read(true, X, RES)


def test_double_pendulum_quantised_within_the_intervals(double):
    model, true, t, Y = double
    res = identify(model, IdentLog(t=t, angles=Y[:, :2]))
    assert res.names == ("J1", "d1", "J2", "d2")
    _within(res, true, res.names)


def test_double_pendulum_a_j_d_of_both_links_leave_one_combination(double):
    model, _, t, Y = double
    with pytest.raises(ConfigError, match="rank 9 of 10"):
        identify(model, IdentLog(t=t, angles=Y[:, :2]), ["a1", "J1", "d1", "a2", "J2", "d2"])


# ---------------------------------------------------------------------------------------------- files


def _write_csv(path, t, Y, extra=None):
    cols = {"t": t, **{f"phi{i + 1}": Y[:, i] for i in range(Y.shape[1])}, **(extra or {})}
    data = np.column_stack([np.asarray(v, dtype=float) for v in cols.values()])
    rows = "\n".join(",".join(repr(float(v)) for v in row) for row in data)
    path.write_text("# a free swing\n" + ",".join(cols) + "\n" + rows + "\n")
    return path


def test_read_log_csv_round_trip(tmp_path, single):
    _, _, t, X = single
    p = _write_csv(tmp_path / "log.csv", t, X[:, [0]], {"dphi1": X[:, 1], "u": np.zeros(t.size)})
    log = read_log(p)
    assert log.n_links == 1 and log.x is None
    np.testing.assert_array_equal(log.angles[:, 0], X[:, 0])
    np.testing.assert_array_equal(log.u, np.zeros(t.size))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("1,2\n3,4\n", "first row must name the columns"),
        ("t,phi1\n" + "".join(f"{0.01 * k},0.1\n" for k in range(5)), "needs at least 20"),
        ("t,phi1\n" + "".join(f"{0.01 * k},abc\n" for k in range(30)), "not a number"),
        ("t,phi1\n" + "".join(f"{0.01 * (k % 10)},0.1\n" for k in range(30)), "increase strictly"),
        ("t,phi1\n" + "".join(f"{0.01 * k},0.1,3\n" for k in range(30)), "has 3 values"),
        ("t,phi1\n" + "".join(f"{0.01 * k},nan\n" for k in range(30)), "finite"),
    ],
)
def test_bad_logs_are_refused_with_one_line(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        read_log(p)
    assert "\n" not in str(info.value)


def test_missing_file_and_wrong_link_count(tmp_path, single):
    with pytest.raises(ConfigError, match="no such file"):
        read_log(tmp_path / "nothing.csv")
    model, _, t, X = single
    with pytest.raises(ConfigError, match="2 link angles, the model .* has 1 links"):
        identify(model, IdentLog(t=t, angles=np.column_stack([X[:, 0], X[:, 0]])))
    with pytest.raises(ConfigError, match="not parameters of"):
        identify(model, IdentLog(t=t, angles=X[:, [0]]), ["J9"])
    long = np.arange(50_001) * 1e-3
    with pytest.raises(ConfigError, match="at most 50000"):
        identify(model, IdentLog(t=long, angles=np.zeros((long.size, 1))))


def test_realtime_npz_is_read_and_held_ticks_refused(tmp_path, single):
    _, _, t, X = single
    arrays = {"t": t, "x": X, "u": np.zeros((t.size, 1)), "state_names": np.array(["phi1", "dphi1", "x", "dx"]), "fresh": np.ones(t.size, bool)}
    np.savez(tmp_path / "realtime.npz", **arrays)
    log = read_log(tmp_path / "realtime.npz")
    np.testing.assert_array_equal(log.angles[:, 0], X[:, 0])
    np.testing.assert_array_equal(log.x, X[:, 2])
    arrays["fresh"][5] = False
    np.savez(tmp_path / "held.npz", **arrays)
    with pytest.raises(ConfigError, match="1 ticks had no fresh state"):
        read_log(tmp_path / "held.npz")


# ---------------------------------------------------------------------------------------------- CLI


def test_cli_writes_the_fragment_figure_and_summary(tmp_path, single, capsys):
    model, true, t, X = single
    Y = _read(true, X, RES)
    log = _write_csv(tmp_path / "swing.csv", t, Y[:, [0]])
    out = tmp_path / "ident"
    assert main(["identify", str(log), "--model", "paper", "--out", str(out)]) == 0
    assert "J1 =" in capsys.readouterr().out
    assert (out / "identify.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    for k in ("J1", "d1"):
        lo, hi = summary["parameters"][k]["ci95"]
        assert lo <= true.params[k] <= hi
    fragment = tomllib.loads((out / "identified.toml").read_text())
    cfg = load_config({"preset": "paper", **fragment})
    fitted = cfg.to_case().system.params
    for k in ("J1", "d1"):
        assert fitted[k] == pytest.approx(summary["parameters"][k]["value"], rel=1e-12)
        assert fitted[k] != pytest.approx(model.params[k], rel=1e-3)
    # the Monte Carlo's `from` reads the estimates and their 95 % half-widths
    from swingup.analysis.identify import identified_intervals

    ident = identified_intervals(out / "identified.toml")
    assert set(ident) == {"J1", "d1"}
    for k, (c, h) in ident.items():
        lo, hi = summary["parameters"][k]["ci95"]
        assert c == summary["parameters"][k]["value"] and c - h == pytest.approx(lo, rel=1e-12) and c + h == pytest.approx(hi, rel=1e-12)
    assert identified_intervals(out) == ident


def test_cli_figure_formats_and_dpi(tmp_path, single, capsys):
    _, true, t, X = single
    log = _write_csv(tmp_path / "swing.csv", t, _read(true, X, RES)[:, [0]])
    out = tmp_path / "ident"
    assert main(["identify", str(log), "--out", str(out), "--format", "svg,pdf", "--dpi", "50"]) == 0
    assert "identify.svg, identify.pdf" in capsys.readouterr().out
    assert (out / "identify.svg").read_text().lstrip().startswith("<?xml")
    assert (out / "identify.pdf").read_bytes()[:5] == b"%PDF-"
    assert not (out / "identify.png").exists()
    main(["identify", str(log), "--out", str(tmp_path / "lo"), "--dpi", "40"])
    main(["identify", str(log), "--out", str(tmp_path / "hi"), "--dpi", "80"])
    from PIL import Image

    with Image.open(tmp_path / "lo" / "identify.png") as lo, Image.open(tmp_path / "hi" / "identify.png") as hi:
        assert hi.size[0] == pytest.approx(2 * lo.size[0], abs=2)
    with pytest.raises(SystemExit):
        main(["identify", str(log), "--format", "gif"])
    assert "not one of png, svg, pdf" in capsys.readouterr().err


def test_cli_bad_log_and_unidentifiable_fit_exit_2(tmp_path, single, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,angle\n1,2\n")
    assert main(["identify", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swingup identify: error:") and "t and phi1" in err and "\n" not in err
    _, _, t, X = single
    log = _write_csv(tmp_path / "swing.csv", t, X[:, [0]])
    assert main(["identify", str(log), "--fit", "a1,J1,d1", "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip()
    assert "not identifiable" in err and "\n" not in err
