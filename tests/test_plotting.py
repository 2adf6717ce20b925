"""Figures and animation: the plotted data are the design's arrays, files are valid images."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from PIL import Image, ImageChops, ImageSequence

from swingup.errors import ShapeError
from swingup.models import System, double_pendulum
from swingup.pipeline import Case, design, get_case
from swingup.simulation import SimulationResult
from swingup.trajectory import TransitionProblem
from swingup.viz import FIGURE_FILES, gains_figure, open_closed_figure, reference_figure, save_animation, save_figures, tracking_figure
from swingup.viz.animation import frame_times
from swingup.viz.figures import DPI, infer_horizon


# ------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def paper(paper_design):
    d = paper_design
    return d, d.simulate(), d.simulate(closed_loop=False)


@pytest.fixture(scope="module")
def oscillator_design():
    """A plant outside the cart-pendulum family: a damped oscillator driven by a force."""

    def rhs(x, u, p):
        return ca.vertcat(x[1], -p["k"] * x[0] - 0.5 * x[1] + u[0])

    osc = System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={"k": 4.0}, name="oscillator")
    prob = TransitionProblem(system=osc, x0=np.array([1.0, 0.0]), xT=np.array([0.0, 0.0]), T=1.0, u0=None)
    case = Case(name="osc", problem=prob, Q=np.eye(2), R=np.array([[1.0]]), t_end=2.0)
    d = design(case)
    return d, d.simulate(), d.simulate(closed_loop=False)


@pytest.fixture(scope="module")
def declared_design():
    """A user plant that declares its symbols, units and labels: a mass on a spring pushed by a force."""

    def rhs(x, u, p):
        return ca.vertcat(x[1], -p["k"] * x[0] - 0.5 * x[1] + u[0])

    plant = System.from_callable(
        rhs, states=["pos", "vel"], inputs=["F"], params={"k": 4.0}, name="spring",
        units={"pos": "m", "F": "N"}, symbols={"pos": "s", "vel": r"\dot s", "F": "F"},
        labels={"pos": "mass position", "vel": "mass speed", "F": "spring force"},
    )
    prob = TransitionProblem(system=plant, x0=np.array([1.0, 0.0]), xT=np.array([0.0, 0.0]), T=1.0, u0=None)
    d = design(Case(name="spring", problem=prob, Q=np.eye(2), R=np.array([[1.0]]), t_end=2.0))
    return d, d.simulate(), d.simulate(closed_loop=False)


def _lines(ax, gid):
    return [ln for ln in ax.lines if ln.get_gid() == gid]


def _frames(path: Path) -> list[Image.Image]:
    with Image.open(path) as im:
        return [f.convert("RGB") for f in ImageSequence.Iterator(im)]


def _synthetic_double_run(n_samples: int = 301, dt: float = 0.01) -> SimulationResult:
    """A made-up two-link run (no simulation needed): both links swing from hanging to upright."""
    t = np.arange(n_samples) * dt
    s = np.clip(t / t[-1], 0.0, 1.0)
    X = np.zeros((n_samples, 6))
    X[:, 0] = np.pi * (1 - s)
    X[:, 2] = np.pi * (1 - s) ** 2
    X[:, 4] = 0.2 * np.sin(np.pi * s)
    Xr = X + 0.01 * np.sin(5 * t)[:, None]
    U = np.sin(3 * t)[:, None]
    sysd = double_pendulum()
    return SimulationResult(
        t=t,
        x=X,
        u=U,
        x_ref=Xr,
        u_ref=U * 0.9,
        closed_loop=True,
        states=sysd.states,
        inputs=sysd.inputs,
    )


# ------------------------------------------------------------------------------------------ Figs. 7/8
def test_reference_figure_plots_the_trajectory_at_1ms(paper):
    d, _, _ = paper
    fig = reference_figure(d)
    t, X, U = d.trajectory.sample(1e-3)
    axes = fig.axes
    assert len(axes) == d.system.n_states + d.system.n_inputs == 5
    for j in range(4):
        (ref,) = _lines(axes[j], "reference")
        np.testing.assert_array_equal(ref.get_xdata(), t)
        np.testing.assert_array_equal(ref.get_ydata(), X[:, j])
        (knots,) = _lines(axes[j], "knots")
        np.testing.assert_array_equal(knots.get_xdata(), d.trajectory.knots)
        np.testing.assert_array_equal(knots.get_ydata(), d.trajectory.reference.evaluate(d.trajectory.knots)[0][:, j])
        assert not _lines(axes[j], "samples")  # the dense reference has no sample grid
    (uref,) = _lines(axes[4], "reference")
    np.testing.assert_array_equal(uref.get_ydata(), U[:, 0])
    units = [ax.get_ylabel() for ax in axes]
    assert units[0].endswith("(rad)") and units[1].endswith("(rad/s)")
    assert units[2].endswith("(m)") and units[3].endswith("(m/s)") and "m/s$^2$" in units[4]
    # the track bound and the input limits are drawn
    assert sorted(float(ln.get_ydata()[0]) for ln in _lines(axes[2], "bound")) == [-0.5, 0.5]
    assert sorted(float(ln.get_ydata()[0]) for ln in _lines(axes[4], "bound")) == [-25.0, 25.0]
    assert axes[-1].get_xlabel() == "time t (s)"


def test_reference_figure_shows_the_paper_grid_samples(paper):
    d, _, _ = paper
    dp = design(get_case("paper").replace(reference="paper"), trajectory=d.trajectory)
    fig = reference_figure(dp)
    for j in range(4):
        (smp,) = _lines(fig.axes[j], "samples")
        np.testing.assert_allclose(smp.get_xdata(), np.linspace(0.0, 2.0, 201))
        np.testing.assert_array_equal(smp.get_ydata(), dp.reference.x[:, j])
    (smp,) = _lines(fig.axes[4], "samples")
    np.testing.assert_array_equal(smp.get_ydata(), dp.reference.u[:, 0])


def test_reference_figure_generic_names(oscillator_design):
    d, _, _ = oscillator_design
    fig = reference_figure(d)
    assert len(fig.axes) == 3
    # nothing declared: the names in upright letters, no units
    assert [ax.get_ylabel() for ax in fig.axes] == [r"$\mathrm{q}_{\mathrm{ref}}$", r"$\mathrm{dq}_{\mathrm{ref}}$", r"$\mathrm{F}_{\mathrm{ref}}$"]
    t, X, _ = d.trajectory.sample(1e-3)
    np.testing.assert_array_equal(_lines(fig.axes[1], "reference")[0].get_ydata(), X[:, 1])


def test_figures_label_a_user_plant_with_what_it_declares(declared_design):
    """Symbols, units and labels of a user plant, read back from every figure's axes."""
    d, closed, open_ = declared_design
    fig = reference_figure(d)
    assert [ax.get_ylabel() for ax in fig.axes] == [r"$s_{\mathrm{ref}}$ (m)", r"$\dot s_{\mathrm{ref}}$ (m/s)", r"$F_{\mathrm{ref}}$ (N)"]
    assert [ax.get_title(loc="left") for ax in fig.axes] == ["(a) mass position", "(b) mass speed", "(c) spring force"]
    (ax,) = open_closed_figure(closed, open_).axes
    assert ax.get_ylabel() == "$s$ (m)" and "mass position" in ax.get_title(loc="left")
    assert [t.get_text() for t in ax.get_legend().get_texts()][0] == r"$s_{\mathrm{ref}}$ (reference)"
    axa, axb, axc = tracking_figure(closed).axes
    assert (axa.get_ylabel(), axb.get_ylabel()) == ("$s$ (m)", "$F$ (N)")
    assert [t.get_text() for t in axc.get_legend().get_texts()] == ["$s$ error (m)"]
    titles = [ax.get_title(loc="left") for ax in gains_figure(d.gains).axes]
    assert titles == [r"(a) $K_{F,\,s}$  [N/m]", r"(b) $K_{F,\,\dot s}$  [N/(m/s)]"]
    for f in (fig, gains_figure(d.gains), tracking_figure(closed)):
        f.canvas.draw()  # the mathtext of every label typesets


def test_a_symbol_mathtext_cannot_typeset_falls_back_to_the_name():
    def rhs(x, u, p):
        return ca.vertcat(x[1], -x[0] + u[0])

    plant = System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={}, symbols={"q": r"\frac{1", "F": "F"}, units={"q": "m", "F": "N"})
    gains = design(Case(name="fb", problem=TransitionProblem(system=plant, x0=[1.0, 0.0], xT=[0.0, 0.0], T=1.0), Q=np.eye(2),
                        R=np.array([[1.0]]), t_end=2.0)).gains
    fig = gains_figure(gains)
    assert fig.axes[0].get_title(loc="left") == r"(a) $K_{F,\,\mathrm{q}}$  [N/m]"
    fig.canvas.draw()


def test_the_panels_follow_the_kinds_not_the_names():
    """A cart pendulum by its kinds, with names of its own: the errors of the angle and of the position."""
    sysd = double_pendulum()
    renamed = System.from_expressions(
        sysd.x_sym, sysd.u_sym, sysd.p_sym, sysd.f_expr, state_names=["a", "da", "b", "db", "pos", "vel"], input_names=["acc"],
        param_names=list(sysd.param_names), param_values=sysd.param_values.tolist(), angles=["a", "b"],
        rates={"da": "a", "db": "b", "vel": "pos"}, units={"pos": "m", "acc": "m/s^2"},
    )
    run = dataclasses.replace(_synthetic_double_run(), states=renamed.states, inputs=renamed.inputs)
    axa, axb, axc = tracking_figure(run).axes
    assert len(_lines(axa, "simulated")) == 2 and axa.get_ylabel() == "angle (rad)"
    err = _lines(axc, "error")
    np.testing.assert_array_equal(err[2].get_ydata(), run.error[:, 4])  # pos, the position state
    assert len(err) == 3 and axb.get_ylabel() == r"$\mathrm{acc}$ (m/s$^2$)"


# ------------------------------------------------------------------------------------------ Fig. 9
def test_open_closed_figure(paper):
    _, closed, open_ = paper
    assert infer_horizon(closed) == pytest.approx(2.0)
    fig = open_closed_figure(closed, open_)
    (ax,) = fig.axes
    (c,) = _lines(ax, "closed")
    (o,) = _lines(ax, "open")
    (r,) = _lines(ax, "reference")
    (h,) = _lines(ax, "horizon")
    np.testing.assert_array_equal(c.get_xdata(), closed.t)
    np.testing.assert_array_equal(c.get_ydata(), closed.x[:, 0])
    np.testing.assert_array_equal(o.get_ydata(), open_.x[:, 0])
    np.testing.assert_array_equal(r.get_ydata(), closed.x_ref[:, 0])
    np.testing.assert_allclose(h.get_xdata(), [2.0, 2.0])
    assert ax.get_ylabel() == r"$\varphi_{1}$ (rad)"
    # an explicit horizon wins
    fig = open_closed_figure(closed, open_, horizon=1.5)
    np.testing.assert_allclose(_lines(fig.axes[0], "horizon")[0].get_xdata(), [1.5, 1.5])


def test_open_closed_figure_rejects_runs_of_different_systems(paper, oscillator_design):
    _, closed, _ = paper
    _, _, osc_open = oscillator_design
    with pytest.raises(ShapeError, match="different states"):
        open_closed_figure(closed, osc_open)
    with pytest.raises(ShapeError, match="SimulationResult"):
        open_closed_figure(closed, np.zeros(3))  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ Fig. 10
def test_tracking_figure(paper):
    _, closed, _ = paper
    fig = tracking_figure(closed)
    axa, axb, axc = fig.axes
    (sim,) = _lines(axa, "simulated")
    (ref,) = _lines(axa, "reference")
    np.testing.assert_array_equal(sim.get_ydata(), closed.x[:, 0])
    np.testing.assert_array_equal(ref.get_ydata(), closed.x_ref[:, 0])
    (usim,) = _lines(axb, "simulated")
    (uref,) = _lines(axb, "reference")
    np.testing.assert_array_equal(usim.get_ydata(), closed.u[:, 0])
    np.testing.assert_array_equal(uref.get_ydata(), closed.u_ref[:, 0])
    err = _lines(axc, "error")
    assert len(err) == 2  # phi1 and x
    np.testing.assert_array_equal(err[0].get_ydata(), closed.error[:, 0])
    np.testing.assert_array_equal(err[1].get_ydata(), closed.error[:, 2])
    for ax in fig.axes:
        np.testing.assert_allclose(_lines(ax, "horizon")[0].get_xdata(), [2.0, 2.0])


def test_tracking_figure_shows_every_angle_of_a_chain():
    run = _synthetic_double_run()
    fig = tracking_figure(run)
    axa, _, axc = fig.axes
    sims = _lines(axa, "simulated")
    assert len(sims) == 2 and len(_lines(axa, "reference")) == 2
    np.testing.assert_array_equal(sims[1].get_ydata(), run.x[:, 2])
    assert axa.get_ylabel() == "angle (rad)"
    assert len(_lines(axc, "error")) == 3  # phi1, phi2, x
    # the made-up reference moves up to the end: no horizon to mark
    assert infer_horizon(run) is None and not _lines(axa, "horizon")


# ------------------------------------------------------------------------------------------ gains
def test_gains_figure(paper):
    d, _, _ = paper
    g = d.gains
    fig = gains_figure(g)
    assert len(fig.axes) == 4
    for j, ax in enumerate(fig.axes):
        (k,) = _lines(ax, "gain")
        np.testing.assert_array_equal(k.get_xdata(), g.t)
        np.testing.assert_array_equal(k.get_ydata(), g.K[:, 0, j])
        (kinf,) = _lines(ax, "K_inf")
        assert kinf.get_linestyle() == "--"
        np.testing.assert_allclose(kinf.get_ydata(), [g.terminal.K[0, j]] * 2)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert "varphi_{1}" in titles[0] and "(m/s$^2$)/rad" in titles[0] and "1/s$^2$" in titles[2]
    # without the terminal design there are no K_inf lines
    fig = gains_figure(dataclasses.replace(g, terminal=None))
    assert all(not _lines(ax, "K_inf") for ax in fig.axes)


def test_figures_are_independent_of_pyplot_and_threads(paper):
    d, closed, _ = paper
    out: list[object] = []
    threads = [threading.Thread(target=lambda: out.append(gains_figure(d.gains).axes)) for _ in range(3)]
    threads.append(threading.Thread(target=lambda: out.append(tracking_figure(closed).axes)))
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(out) == 4
    code = "import sys, swingup.viz; sys.exit('matplotlib.pyplot' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


# ------------------------------------------------------------------------------------------ animation
def test_frame_times():
    np.testing.assert_allclose(frame_times(4.0, 25), np.arange(101) / 25)
    assert frame_times(0.0, 25).tolist() == [0.0]
    with pytest.raises(ShapeError, match="fps"):
        frame_times(1.0, 0)


def test_save_animation_paper(paper, tmp_path):
    d, closed, _ = paper
    path = save_animation(d.system, closed, tmp_path / "sub" / "run.gif")
    assert path == tmp_path / "sub" / "run.gif" and path.is_file()
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 101  # 0 .. 4 s at 25 fps
        assert im.info["duration"] == 40 and im.info.get("loop") == 0
        size = im.size
    assert size[0] == 480 and 150 <= size[1] <= 480
    frames = _frames(path)
    assert ImageChops.difference(frames[0], frames[-1]).getbbox() is not None
    # the background stays pure white in every frame (one shared palette, exact colours)
    assert frames[0].getpixel((2, size[1] - 2)) == frames[-1].getpixel((2, size[1] - 2)) == (255, 255, 255)
    # hanging at the start, upright at the end: the dark joint marker of the rod's end moves to the top half
    def dark_rows(img):
        a = np.asarray(img).astype(int).sum(axis=2)
        return np.flatnonzero((a < 150).any(axis=1))

    centre_row = size[1] / 2
    assert dark_rows(frames[0]).max() > centre_row + 30
    assert dark_rows(frames[-1]).min() < centre_row - 30


def test_save_animation_options(paper, tmp_path):
    d, closed, open_ = paper
    p = save_animation(d.system, closed, tmp_path / "a.gif", fps=10, max_seconds=1.0)
    with Image.open(p) as im:
        assert im.n_frames == 11 and im.info["duration"] == 100
    # a longer rod (parameter mapping) changes the picture
    p1 = save_animation(d.system, open_, tmp_path / "b.gif", max_seconds=0.2)
    p2 = save_animation(d.system, open_, tmp_path / "c.gif", max_seconds=0.2, params={"L1": 0.6})
    assert ImageChops.difference(_frames(p1)[0], _frames(p2)[0]).getbbox() is not None
    p3 = save_animation(d.system, open_, tmp_path / "d.gif", max_seconds=0.2, params=d.system.param_values)
    assert ImageChops.difference(_frames(p1)[0], _frames(p3)[0]).getbbox() is None


def test_save_animation_double_pendulum(tmp_path):
    run = _synthetic_double_run()
    p = save_animation(double_pendulum(), run, tmp_path / "double.gif")
    frames = _frames(p)
    assert len(frames) == 76  # 3 s at 25 fps
    assert ImageChops.difference(frames[0], frames[-1]).getbbox() is not None


def test_save_animation_errors(paper, oscillator_design, tmp_path):
    d, closed, _ = paper
    osc, osc_closed, _ = oscillator_design
    with pytest.raises(ShapeError, match="cart-pendulum"):
        save_animation(osc.system, osc_closed, tmp_path / "x.gif")
    with pytest.raises(ShapeError, match="does not fit"):
        save_animation(double_pendulum(), closed, tmp_path / "x.gif")
    with pytest.raises(ShapeError, match="fps"):
        save_animation(d.system, closed, tmp_path / "x.gif", fps=-1)
    with pytest.raises(ShapeError, match="max_seconds"):
        save_animation(d.system, closed, tmp_path / "x.gif", max_seconds=0.0)
    with pytest.raises(ShapeError, match="unknown parameter"):
        save_animation(d.system, closed, tmp_path / "x.gif", params={"L9": 1.0})
    with pytest.raises(ShapeError, match="entries"):
        save_animation(d.system, closed, tmp_path / "x.gif", params=[1.0, 2.0])
    assert not (tmp_path / "x.gif").exists()


# ------------------------------------------------------------------------------------------ save_figures
def test_a_run_on_the_design_model_plots_like_one_on_the_apparatus(paper, tmp_path):
    """A model run records neither what the controller saw nor the applied input (the plot failed on them)."""
    from swingup.viz import plot_apparatus_run

    _, closed, _ = paper
    assert closed.xhat is None and closed.a is None
    path = plot_apparatus_run(closed, tmp_path / "model_run.png")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (9 * 110, round(1.7 * 5 * 110))  # 9 in wide, 1.7 in per panel (4 states, u) at 110 dpi


def test_save_figures_paper(paper, tmp_path):
    d, closed, open_ = paper
    out = tmp_path / "out" / "paper"
    paths = save_figures(d, closed, open_, out)
    assert set(paths) == set(FIGURE_FILES)
    for key, p in paths.items():
        assert p == out / FIGURE_FILES[key] and p.is_file()
    expected = {
        "fig7_8_reference": reference_figure(d),
        "fig9_open_vs_closed": open_closed_figure(closed, open_),
        "fig10_tracking": tracking_figure(closed),
        "gains": gains_figure(d.gains),
    }
    for key, fig in expected.items():
        w, h = fig.get_size_inches()
        with Image.open(paths[key]) as im:
            im.load()
            assert im.format == "PNG"
            assert im.size == (round(w * DPI), round(h * DPI))
            assert len(set(np.asarray(im.convert("L")).reshape(-1)[::97].tolist())) > 10  # not blank
    with Image.open(paths["swingup"]) as im:
        assert im.n_frames == 101


def test_save_figures_without_animation_and_for_other_plants(paper, oscillator_design, tmp_path, monkeypatch):
    import swingup.viz.animation as animation_module
    import swingup.viz.figures as figures_module

    d, closed, open_ = paper

    def tiny(*args, **kwargs):
        fig = figures_module._new_figure(1.0, 1.0)
        fig.add_subplot().plot([0, 1])
        return fig

    def no_gif(*args, **kwargs):
        raise AssertionError("no animation was asked for")

    with monkeypatch.context() as mp:
        for name in ("reference_figure", "open_closed_figure", "tracking_figure", "gains_figure"):
            mp.setattr(figures_module, name, tiny)
        mp.setattr(animation_module, "save_animation", no_gif)
        paths = save_figures(d, closed, open_, tmp_path / "a", animation=False)
    assert "swingup" not in paths and not (tmp_path / "a" / "swingup.gif").exists()
    assert len(list((tmp_path / "a").iterdir())) == 4
    od, oc, oo = oscillator_design
    paths = save_figures(od, oc, oo, tmp_path / "b")
    assert sorted(paths) == ["fig10_tracking", "fig7_8_reference", "fig9_open_vs_closed", "gains"]
    for p in paths.values():
        with Image.open(p) as im:
            im.verify()


# ------------------------------------------------------------------------------------------ formats and resolution
def test_save_figures_in_svg_and_pdf_and_at_a_resolution(paper, tmp_path):
    d, closed, open_ = paper
    paths = save_figures(d, closed, open_, tmp_path, animation=False, formats=("svg", "pdf"))
    stems = [Path(FIGURE_FILES[k]).stem for k in ("fig7_8_reference", "fig9_open_vs_closed", "fig10_tracking", "gains")]
    assert sorted(paths) == sorted([*(s for s in stems), *(f"{s}_pdf" for s in stems)])
    for s in stems:
        assert paths[s].name == f"{s}.svg" and b"<svg" in paths[s].read_bytes()[:2000]
        assert paths[f"{s}_pdf"].name == f"{s}.pdf" and paths[f"{s}_pdf"].read_bytes().startswith(b"%PDF-")
    assert not list(tmp_path.glob("*.png"))
    low = save_figures(d, closed, open_, tmp_path / "low", animation=False, dpi=60)
    w, h = gains_figure(d.gains).get_size_inches()
    with Image.open(low["gains"]) as im:
        assert im.size == (round(w * 60), round(h * 60))  # half the default 120 dpi


def test_figure_formats_and_resolutions_are_checked():
    from swingup.errors import ConfigError
    from swingup.viz.figures import check_dpi, figure_formats

    assert figure_formats("png") == ("png",) and figure_formats(["PDF", "svg", "pdf"]) == ("pdf", "svg")
    for bad in ("jpeg", "", "png,eps"):
        with pytest.raises(ConfigError, match="png, svg, pdf"):
            figure_formats(bad)
    assert check_dpi(None) is None and check_dpi(300) == 300.0
    for bad in (0, -5, float("nan"), 5000, "many"):
        with pytest.raises(ConfigError, match="dots per inch"):
            check_dpi(bad)
