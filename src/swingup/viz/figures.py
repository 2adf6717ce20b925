"""The paper's figures (Figs. 7-10) and the gain schedule, as :class:`matplotlib.figure.Figure` objects.

Every function here builds a new :class:`~matplotlib.figure.Figure` with an Agg canvas attached and
returns it; nothing touches :mod:`matplotlib.pyplot` or the global ``rcParams``, so the functions
are safe in threads and on headless machines. Save a figure with ``fig.savefig(path, dpi=120)``
or write all of them at once with :func:`save_figures`, in PNG, SVG or PDF (:data:`FIGURE_FORMATS`,
at the resolution you choose).

Lines that carry data have a ``gid`` (``"reference"``, ``"knots"``, ``"samples"``, ``"open"``,
``"closed"``, ``"simulated"``, ``"error"``, ``"gain"``, ``"K_inf"``, ``"horizon"``) so that scripts
and tests can find them with ``[ln for ln in ax.lines if ln.get_gid() == "reference"]``.

States and inputs are labelled with what the plant declares (:mod:`swingup.viz.labels`): the
symbol of each :class:`~swingup.models.StateInfo` / :class:`~swingup.models.InputInfo` as mathtext,
its unit and its label; which states a panel shows follows their kinds (the angles, else the
positions; the tracking errors of the angles and of every position). The gains' units are the
inputs' units per the states' units.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.gridspec import GridSpec, SubplotSpec

from .._util.outputs import ensure_dir, save_figure
from ..errors import ConfigError, ShapeError
from .animation import animates
from .labels import error_indices, gain_unit, input_labels, plot_indices, state_labels

if TYPE_CHECKING:  # pragma: no cover
    from ..lqr import GainSchedule
    from ..pipeline import Design
    from ..simulation import SimulationResult

DPI = 120
"""Resolution of the PNG files written by :func:`save_figures` (the default of ``dpi``)."""

FIGURE_FORMATS: tuple[str, ...] = ("png", "svg", "pdf")
"""The file formats the figure writers take (``formats=``; ``--format`` on the command line)."""

MAX_DPI = 1200.0
"""The largest resolution accepted (a 9 x 8 inch figure at 1200 dpi is already 100 megapixels)."""

FIGURE_FILES: dict[str, str] = {
    "fig7_8_reference": "fig7_8_reference.png",
    "fig9_open_vs_closed": "fig9_open_vs_closed.png",
    "fig10_tracking": "fig10_tracking.png",
    "gains": "gains.png",
    "swingup": "swingup.gif",
}
"""Key of :func:`save_figures`'s result -> file name."""

# colours (matplotlib's tab10, fixed so that figures look the same whatever the user's style)
_C = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]
_REF = "#222222"
_KNOT = "#9a9a9a"
_BOUND = "#c44e52"
_FS = 9  # base font size


def _panel_letter(i: int) -> str:
    return f"({chr(ord('a') + i)})" if i < 26 else f"({i + 1})"


# ---------------------------------------------------------------------------------------- formats
def figure_formats(formats: str | Sequence[str]) -> tuple[str, ...]:
    """The figure formats asked for, checked: ``"png"``, ``"svg,pdf"`` or a sequence of names.

    Parameters
    ----------
    formats : str or sequence of str
        Names from :data:`FIGURE_FORMATS`, as a sequence or separated by commas (any case).

    Returns
    -------
    tuple of str
        The formats in the order given, each once.

    Raises
    ------
    ConfigError
        On an empty list or a format that is not one of :data:`FIGURE_FORMATS`.

    Examples
    --------
    >>> figure_formats("SVG, pdf")
    ('svg', 'pdf')
    """
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    out: list[str] = []
    for item in items:
        name = str(item).strip().lower().lstrip(".")
        if name not in FIGURE_FORMATS:
            raise ConfigError(f"figure format {str(item).strip()!r} is not one of {', '.join(FIGURE_FORMATS)} (e.g. 'png' or 'svg,pdf')")
        if name not in out:
            out.append(name)
    if not out:
        raise ConfigError(f"no figure format given: name one or more of {', '.join(FIGURE_FORMATS)}")
    return tuple(out)


def check_dpi(dpi: float | None) -> float | None:
    """``dpi`` checked: ``None`` (each figure's default) or a finite resolution in (0, :data:`MAX_DPI`].

    Raises
    ------
    ConfigError
        On a resolution that is not a number, not finite, not positive or above :data:`MAX_DPI`.
    """
    if dpi is None:
        return None
    try:
        value = float(dpi)
    except (TypeError, ValueError):
        raise ConfigError(f"the figure resolution must be a number of dots per inch, got {dpi!r}") from None
    if not (math.isfinite(value) and 0 < value <= MAX_DPI):
        raise ConfigError(f"the figure resolution must be in (0, {MAX_DPI:g}] dots per inch, got {dpi!r}")
    return value


def _format_key(key: str, index: int, fmt: str) -> str:
    return key if index == 0 else f"{key}_{fmt}"


def save_in_formats(
    fig: Figure, path: str | Path, *, key: str, formats: Sequence[str] = ("png",), dpi: float | None = None, **kwargs: Any
) -> dict[str, Path]:
    """Save one figure in every format of ``formats``: ``path`` with its suffix replaced by each.

    Parameters
    ----------
    fig : Figure
    path : path-like
        The file; its suffix is replaced by the format's.
    key : str
        The key of the first format in the result; each further format gets ``f"{key}_{fmt}"``.
    formats : sequence of str
        From :data:`FIGURE_FORMATS` (checked with :func:`figure_formats`).
    dpi : float, optional
        The resolution (of the PNG; of the raster parts of SVG and PDF); ``None``: the figure's own.
    **kwargs
        Passed on to :meth:`matplotlib.figure.Figure.savefig`.

    Returns
    -------
    dict of str -> Path
        The files written, each written whole or not at all.
    """
    p = Path(path)
    res = check_dpi(dpi)
    if res is not None:
        kwargs["dpi"] = res
    return {
        _format_key(key, i, fmt): save_figure(fig, p.with_suffix(f".{fmt}"), **kwargs)
        for i, fmt in enumerate(figure_formats(formats))
    }


def draw_in_formats(draw: Callable[[Path], Path], path: str | Path, *, key: str, formats: Sequence[str] = ("png",)) -> dict[str, Path]:
    """Call a function that writes one figure file (``draw(path) -> path``, the format from the
    suffix) once per format of ``formats``; the keys as in :func:`save_in_formats`."""
    p = Path(path)
    return {_format_key(key, i, fmt): draw(p.with_suffix(f".{fmt}")) for i, fmt in enumerate(figure_formats(formats))}


# ---------------------------------------------------------------------------------------- helpers
def _new_figure(width: float, height: float) -> Figure:
    # fixed margins (see _grid) rather than a layout engine: a layout engine makes every savefig
    # render the figure twice
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _grid(
    fig: Figure,
    nrows: int,
    ncols: int,
    *,
    left: float = 0.8,
    right: float = 0.25,
    top: float = 0.6,
    bottom: float = 0.55,
    hgap: float = 0.45,
    wgap: float = 0.9,
    height_ratios: Sequence[float] | None = None,
) -> GridSpec:
    """A grid of panels with margins and gaps given in inches."""
    W, H = fig.get_size_inches()
    ax_w = (W - left - right - (ncols - 1) * wgap) / ncols
    ax_h = (H - top - bottom - (nrows - 1) * hgap) / nrows
    return fig.add_gridspec(
        nrows,
        ncols,
        left=left / W,
        right=1 - right / W,
        top=1 - top / H,
        bottom=bottom / H,
        hspace=hgap / ax_h,
        wspace=wgap / ax_w,
        height_ratios=height_ratios,
    )


def _suptitle(fig: Figure, text: str) -> None:
    H = fig.get_size_inches()[1]
    fig.text(0.1 / fig.get_size_inches()[0], 1 - 0.1 / H, text, fontsize=_FS + 1, ha="left", va="top")


def _style(ax: Axes) -> None:
    ax.grid(True, color="#e0e0e0", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.tick_params(labelsize=_FS - 1)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def _mark_horizon(ax: Axes, T: float | None, *, label: bool = False) -> None:
    if T is None:
        return
    ax.axvline(T, color="#777777", linestyle=":", linewidth=1.0, gid="horizon", label=f"horizon T = {T:g} s" if label else None)


def infer_horizon(result: SimulationResult) -> float | None:
    """The horizon ``T`` of a run: the time from which its reference is held constant.

    The controller holds the reference's end state and input after ``T``; this is the first sample
    time from which ``x_ref`` and ``u_ref`` no longer change. ``None`` if the reference changes up
    to the end of the run (or never changes).
    """
    t = np.asarray(result.t)
    ref = np.hstack([np.asarray(result.x_ref), np.asarray(result.u_ref)])
    if t.size < 2 or not np.all(np.isfinite(ref)):
        return None
    moving = np.any(ref != ref[-1], axis=1)
    if not moving.any():
        return None
    k = int(np.flatnonzero(moving)[-1]) + 1
    if k >= t.size - 1:
        return None
    return float(t[k])


def _check_result(result: object, what: str) -> None:
    for k in ("t", "x", "u", "x_ref", "u_ref", "states", "inputs"):
        if not hasattr(result, k):
            raise ShapeError(f"{what} must be a SimulationResult, got {type(result).__name__}")
    t, x, u = np.asarray(result.t), np.asarray(result.x), np.asarray(result.u)  # type: ignore[attr-defined]
    if x.ndim != 2 or u.ndim != 2 or x.shape[0] != t.size or u.shape[0] != t.size:
        raise ShapeError(f"{what}: x and u need one row per time sample ({t.size}), got {x.shape} and {u.shape}")


def _bounds_line(ax: Axes, lo: float, hi: float) -> None:
    for v in (lo, hi):
        if np.isfinite(v):
            ax.axhline(v, color=_BOUND, linestyle=(0, (4, 3)), linewidth=0.8, alpha=0.7, gid="bound")


# ---------------------------------------------------------------------------------------- Figs. 7/8
def reference_figure(design: Design, *, dt: float = 1e-3) -> Figure:
    """The paper's Figs. 7 and 8: every reference state and input against time.

    The curves are the trajectory's reference (any :class:`~swingup.trajectory.Reference`) sampled
    every ``dt`` (1 ms); its mesh knots (``trajectory.knots``) are marked lightly, the planning bounds
    (track, input limits) are dashed, and when the case tracks the paper's sampled grid
    (``reference = "paper"``: 10 ms samples, linear in between) its samples are shown as small
    markers.

    Parameters
    ----------
    design : Design
        A design from :func:`swingup.pipeline.design`.
    dt : float
        Sampling step of the curves (s).

    Returns
    -------
    matplotlib.figure.Figure
        One panel per state (two columns) and one full-width panel per input, sharing the time axis.

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.viz import reference_figure
    >>> fig = reference_figure(design("paper"))
    >>> len(fig.axes)
    5
    """
    traj = design.trajectory
    system = design.system
    t, X, U = traj.sample(dt)
    n, m = X.shape[1], U.shape[1]
    slab = state_labels(system.states)
    ilab = input_labels(system.inputs)
    ncols = 1 if n == 1 else 2
    srows = int(np.ceil(n / ncols))
    nrows = srows + m
    fig = _new_figure(10.0 if ncols == 2 else 7.0, 1.75 * nrows + 1.3)
    gs = _grid(fig, nrows, ncols, top=0.6, bottom=0.85, wgap=0.95)
    knots = traj.knots
    kx, ku = traj.reference.evaluate(knots)
    samples = None
    if design.case.reference == "paper":  # the sample times of the tracked grid are its breakpoints
        ts = np.asarray(design.reference.breakpoints, dtype=float)
        samples = (ts, *design.reference.evaluate(ts))
    problem = design.case.problem
    axes: list[Axes] = []
    first: Axes | None = None

    def panel(spec: SubplotSpec) -> Axes:
        nonlocal first
        ax = fig.add_subplot(spec, sharex=first)
        first = first or ax
        _style(ax)
        axes.append(ax)
        return ax

    for j in range(n):
        ax = panel(gs[j // ncols, j % ncols])
        lab = slab[j]
        ax.plot(knots, kx[:, j], "o", ms=2.6, color=_KNOT, alpha=0.55, zorder=1, gid="knots",
                label=f"collocation knots ({knots.size})")
        if samples is not None:
            ax.plot(samples[0], samples[1][:, j], ".", ms=2.0, color=_C[1], alpha=0.8, zorder=3, gid="samples",
                    label=f"paper grid ({1e3 * design.case.paper_sample_dt:g} ms samples)")
        ax.plot(t, X[:, j], color=_C[0], linewidth=1.4, zorder=2, gid="reference", label="reference")
        b = problem.state_bounds.get(system.state_names[j])
        if b is not None:
            _bounds_line(ax, float(b[0]), float(b[1]))
        ax.set_ylabel(lab.reference + (f" ({lab.unit})" if lab.unit else ""), fontsize=_FS)
        ax.set_title(f"{_panel_letter(j)} {lab.description}", fontsize=_FS, loc="left")
    for i in range(m):
        ax = panel(gs[srows + i, :])
        lab = ilab[i]
        ax.plot(knots, ku[:, i], "o", ms=2.6, color=_KNOT, alpha=0.55, zorder=1, gid="knots",
                label=f"collocation knots ({knots.size})")
        if samples is not None:
            ax.plot(samples[0], samples[2][:, i], ".", ms=2.0, color=_C[1], alpha=0.8, zorder=3, gid="samples",
                    label="paper grid samples")
        ax.plot(t, U[:, i], color=_C[0], linewidth=1.4, zorder=2, gid="reference", label="reference")
        if problem.u_bounds is not None:
            _bounds_line(ax, float(problem.u_bounds[0][i]), float(problem.u_bounds[1][i]))
        ax.set_ylabel(lab.reference + (f" ({lab.unit})" if lab.unit else ""), fontsize=_FS)
        ax.set_title(f"{_panel_letter(n + i)} {lab.description}", fontsize=_FS, loc="left")
    for ax in axes:
        ax.set_xlim(t[0], t[-1])
    # time labels on the bottom panel(s) only
    for ax in axes:
        ax.tick_params(labelbottom=False)
    axes[-1].tick_params(labelbottom=True)
    axes[-1].set_xlabel("time t (s)", fontsize=_FS)
    handles, labels = axes[0].get_legend_handles_labels()
    if problem.state_bounds or problem.u_bounds is not None:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color=_BOUND, linestyle=(0, (4, 3)), linewidth=0.8))
        labels.append("bounds")
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.01), ncols=len(labels), fontsize=_FS - 1,
               frameon=False)
    st = traj.stats
    _suptitle(
        fig,
        f"Reference trajectories and control signal ({system.name}, T = {traj.horizon:g} s; "
        f"IPOPT: {st.status}, {st.iterations} it.)",
    )
    return fig


# ---------------------------------------------------------------------------------------- Fig. 9
def open_closed_figure(closed: SimulationResult, open_: SimulationResult, *, horizon: float | None = None) -> Figure:
    """The paper's Fig. 9: the first angle (else position) of the open-loop and of the closed-loop run against time.

    Parameters
    ----------
    closed : SimulationResult
        The closed-loop (2-DOF) run.
    open_ : SimulationResult
        The open-loop (feed-forward only) run of the same design.
    horizon : float, optional
        The horizon ``T`` to mark (default: inferred from when the reference stops changing).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ShapeError
        If the runs are not simulation results of the same system.

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.viz import open_closed_figure
    >>> d = design("paper")
    >>> fig = open_closed_figure(d.simulate(), d.simulate(closed_loop=False))
    >>> sorted({ln.get_gid() for ln in fig.axes[0].lines} - {None})
    ['closed', 'horizon', 'open', 'reference']
    """
    _check_result(closed, "closed")
    _check_result(open_, "open_")
    if tuple(closed.states) != tuple(open_.states):
        raise ShapeError(f"the runs have different states: {closed.state_names} and {open_.state_names}")
    j = plot_indices(closed.states)[0]
    lab = state_labels(closed.states)[j]
    T = infer_horizon(closed) if horizon is None else float(horizon)
    fig = _new_figure(8.0, 3.8)
    ax = fig.add_subplot(_grid(fig, 1, 1, top=0.4, left=0.7)[0])
    _style(ax)
    ax.plot(closed.t, closed.x_ref[:, j], color=_REF, linestyle="--", linewidth=1.0, zorder=4, gid="reference",
            label=lab.reference + " (reference)")
    ax.plot(open_.t, open_.x[:, j], color=_C[1], linewidth=1.4, gid="open",
            label=f"open loop (feed-forward only), end {open_.x[-1, j]:+.3g} {lab.unit}".rstrip())
    ax.plot(closed.t, closed.x[:, j], color=_C[0], linewidth=1.6, gid="closed",
            label=f"closed loop (2-DOF), end {closed.x[-1, j]:+.1e} {lab.unit}".rstrip())
    _mark_horizon(ax, T, label=True)
    ax.set_xlim(closed.t[0], max(closed.t[-1], open_.t[-1]))
    ax.set_xlabel("time t (s)", fontsize=_FS)
    ax.set_ylabel(lab.axis, fontsize=_FS)
    ax.legend(fontsize=_FS - 1, loc="best", frameon=True, framealpha=0.9, edgecolor="none")
    ax.set_title(f"Comparison of the {lab.description} from the open- and closed-loop model", fontsize=_FS + 1, loc="left")
    return fig


# ---------------------------------------------------------------------------------------- Fig. 10
def tracking_figure(closed: SimulationResult, *, horizon: float | None = None) -> Figure:
    """The paper's Fig. 10: reference vs simulated angles (a) and input (b), plus the tracking error (c).

    Parameters
    ----------
    closed : SimulationResult
        The closed-loop run.
    horizon : float, optional
        The horizon ``T`` to mark (default: inferred from the run's reference).

    Returns
    -------
    matplotlib.figure.Figure
        Three panels sharing the time axis: (a) every angle state (for systems without angles:
        every position state, else the first state), reference dashed and simulation solid; (b)
        every input; (c) the tracking error ``x - x_ref`` of those states (angles wrapped) and of
        every other position state.

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.viz import tracking_figure
    >>> fig = tracking_figure(design("paper").simulate())
    >>> len(fig.axes)
    3
    """
    _check_result(closed, "closed")
    slab = state_labels(closed.states)
    ilab = input_labels(closed.inputs)
    angles = plot_indices(closed.states)
    T = infer_horizon(closed) if horizon is None else float(horizon)
    fig = _new_figure(8.0, 6.6)
    gs = _grid(fig, 3, 1, left=0.85, top=0.6, hgap=0.4, height_ratios=[3.0, 2.4, 1.5])
    axa = fig.add_subplot(gs[0])
    axb = fig.add_subplot(gs[1], sharex=axa)
    axc = fig.add_subplot(gs[2], sharex=axa)
    for ax in (axa, axb, axc):
        _style(ax)
    t = closed.t
    for c, j in enumerate(angles):
        col = _C[c % len(_C)]
        lab = slab[j]
        if len(angles) == 1:
            ref_label: str | None = lab.reference + " reference"
        else:
            ref_label = "references" if c == 0 else None
        axa.plot(t, closed.x_ref[:, j], color=_REF, linestyle="--", linewidth=0.9, zorder=4, gid="reference",
                 label=ref_label)
        axa.plot(t, closed.x[:, j], color=col, linewidth=1.8, alpha=0.8, gid="simulated", label=f"{lab.symbol} simulated")
    kind = closed.states[angles[0]].kind if closed.states[angles[0]].kind in ("angle", "position") else "state"
    units = {slab[j].unit for j in angles}
    unit = units.pop() if len(units) == 1 else ""
    axa.set_ylabel(kind + (f" ({unit})" if unit else "") if len(angles) > 1 else slab[angles[0]].axis, fontsize=_FS)
    axa.set_title("(a) reference and simulated " + (f"{kind}s" if len(angles) > 1 else slab[angles[0]].description),
                  fontsize=_FS, loc="left")
    for i, lab in enumerate(ilab):
        col = _C[(len(angles) + 1 + i) % len(_C)]
        axb.plot(t, closed.u_ref[:, i], color=_REF, linestyle="--", linewidth=0.9, zorder=4, gid="reference",
                 label=lab.reference + " reference")
        axb.plot(t, closed.u[:, i], color=col, linewidth=1.8, alpha=0.8, gid="simulated", label=f"{lab.symbol} simulated")
    axb.set_ylabel(ilab[0].axis if len(ilab) == 1 else "inputs", fontsize=_FS)
    axb.set_title("(b) reference and simulated control signal", fontsize=_FS, loc="left")
    err = np.asarray(closed.error)
    for c, j in enumerate(error_indices(closed.states)):
        lab = slab[j]
        col = _C[c % len(_C)] if j in angles else "#555555"
        axc.plot(t, err[:, j], color=col, linewidth=1.0, gid="error",
                 label=f"{lab.symbol} error" + (f" ({lab.unit})" if lab.unit else ""))
    axc.set_ylabel("error", fontsize=_FS)
    axc.set_title(r"(c) tracking error $x - x_{\mathrm{ref}}$", fontsize=_FS, loc="left")
    for ax in (axa, axb, axc):
        _mark_horizon(ax, T)
        ax.legend(fontsize=_FS - 1, frameon=False, loc="best", ncols=2 if len(ax.lines) > 4 else 1)
    for ax in (axa, axb):
        ax.tick_params(labelbottom=False)
    axc.set_xlabel("time t (s)", fontsize=_FS)
    axa.set_xlim(t[0], t[-1])
    _suptitle(fig, "Comparison of reference and simulated signals (closed loop)" + (f", horizon T = {T:g} s" if T else ""))
    return fig


# ---------------------------------------------------------------------------------------- gains
def _weights_text(Q: np.ndarray, R: np.ndarray) -> str:
    def fmt(M: np.ndarray) -> str:
        M = np.asarray(M, dtype=float)
        if M.size == 1:
            return f"{float(M.reshape(-1)[0]):g}"
        if np.allclose(M, np.diag(np.diag(M))):
            return "diag(" + ", ".join(f"{v:g}" for v in np.diag(M)) + ")"
        return "full matrix"

    return f"Q = {fmt(Q)}, R = {fmt(R)}"


def gains_figure(gains: GainSchedule) -> Figure:
    """Every component ``K_ij(t)`` of a gain schedule, with ``K_inf`` dashed.

    Parameters
    ----------
    gains : GainSchedule
        From :func:`swingup.lqr.tvlqr` (``design.gains``). When it carries the terminal CARE design
        (``gains.terminal``), its gain ``K_inf`` is drawn as a dashed line in each panel.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per component, labelled ``K[input, state]`` with its unit (the input's unit per
        the state's).

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.viz import gains_figure
    >>> fig = gains_figure(design("paper").gains)
    >>> len(fig.axes)
    4
    """
    K = np.asarray(gains.K)
    if K.ndim != 3 or K.shape[0] != np.asarray(gains.t).size:
        raise ShapeError(f"gains.K must have shape (N, m, n) with N = len(t), got {K.shape}")
    _, m, n = K.shape
    slab = state_labels(gains.states)
    ilab = input_labels(gains.inputs)
    Kinf = None
    if gains.terminal is not None:
        Kinf = np.asarray(gains.terminal.K, dtype=float).reshape(m, n)
    total = m * n
    if m == 1:  # noqa: SIM108 - clearer than a nested ternary
        ncols = 2 if n <= 4 else (3 if n % 3 == 0 else 4)
    else:
        ncols = min(n, 4)
    nrows = int(np.ceil(total / ncols))
    fig = _new_figure(min(3.4 * ncols, 13.6) + 0.4, 2.0 * nrows + 1.1)
    ragged = total % ncols != 0
    gs = _grid(fig, nrows, ncols, left=0.65, top=0.65, wgap=0.75, hgap=0.75 if ragged else 0.45)
    first: Axes | None = None
    axes: list[Axes] = []
    t = np.asarray(gains.t)
    for c in range(total):
        i, j = divmod(c, n)
        ax = fig.add_subplot(gs[c // ncols, c % ncols], sharex=first)
        first = first or ax
        _style(ax)
        axes.append(ax)
        col = _C[j % len(_C)]
        ax.plot(t, K[:, i, j], color=col, linewidth=1.4, gid="gain", label="K(t)")
        if Kinf is not None:
            ax.axhline(Kinf[i, j], color=_REF, linestyle="--", linewidth=1.0, gid="K_inf",
                       label=rf"$K_\infty$ = {Kinf[i, j]:.4g}")
        unit = gain_unit(gains.inputs[i].unit, gains.states[j].unit)
        sym = rf"$K_{{{ilab[i].math},\,{slab[j].math}}}$"
        ax.set_title(f"{_panel_letter(c)} {sym}" + (f"  [{unit}]" if unit else ""), fontsize=_FS, loc="left")
        ax.legend(fontsize=_FS - 1, frameon=False, loc="best")
        ax.set_xlim(t[0], t[-1])
    for c, ax in enumerate(axes):
        if c < total - ncols:
            ax.tick_params(labelbottom=False)
        else:
            ax.set_xlabel("time t (s)", fontsize=_FS)
    _suptitle(
        fig,
        r"Finite-horizon LQR gains $K(t) = -R^{-1} B(t)^T P(t)$,  $u = u_{\mathrm{ref}} + K\,(x - x_{\mathrm{ref}})$;  "
        + _weights_text(gains.Q, gains.R),
    )
    return fig


# ---------------------------------------------------------------------------------------- all
def save_figures(
    design: Design,
    closed: SimulationResult,
    open_: SimulationResult,
    out_dir: str | Path,
    *,
    animation: bool = True,
    formats: Sequence[str] = ("png",),
    dpi: float | None = None,
) -> dict[str, Path]:
    """Write the report's figures (and the swing-up animation) into a folder.

    Files (the folder is created if needed; the suffix is that of each format of ``formats``,
    ``.png`` by default):

    ``fig7_8_reference.png``
        :func:`reference_figure`
    ``fig9_open_vs_closed.png``
        :func:`open_closed_figure`
    ``fig10_tracking.png``
        :func:`tracking_figure`
    ``gains.png``
        :func:`gains_figure`
    ``swingup.gif``
        :func:`~swingup.viz.animation.save_animation` of the closed loop; only for systems the
        animation draws (:func:`~swingup.viz.animation.animates`: the cart-pendulum family) and
        when ``animation`` is true.

    Parameters
    ----------
    design : Design
    closed, open_ : SimulationResult
        The closed-loop and the open-loop run of ``design``.
    out_dir : str or Path
    animation : bool
        Also write the GIF.
    formats : sequence of str
        The figure formats, from :data:`FIGURE_FORMATS` (``("svg", "pdf")``: both); the animation
        is a GIF whatever they are.
    dpi : float, optional
        The resolution of the figures (default :data:`DPI`).

    Returns
    -------
    dict of str -> Path
        File stem (the keys of :data:`FIGURE_FILES`) -> path of the written file; the second and
        further formats as ``f"{stem}_{format}"`` (``"gains_pdf"``).

    Examples
    --------
    >>> import tempfile
    >>> from swingup.pipeline import design
    >>> from swingup.viz import save_figures
    >>> d = design("paper")
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     paths = save_figures(d, d.simulate(), d.simulate(closed_loop=False), tmp, animation=False)
    >>> sorted(paths)
    ['fig10_tracking', 'fig7_8_reference', 'fig9_open_vs_closed', 'gains']
    """
    formats = figure_formats(formats)
    res = check_dpi(dpi)
    out = ensure_dir(out_dir)
    T = float(design.trajectory.horizon)
    figures = {
        "fig7_8_reference": lambda: reference_figure(design),
        "fig9_open_vs_closed": lambda: open_closed_figure(closed, open_, horizon=T),
        "fig10_tracking": lambda: tracking_figure(closed, horizon=T),
        "gains": lambda: gains_figure(design.gains),
    }
    paths: dict[str, Path] = {}
    for key, build in figures.items():
        paths.update(save_in_formats(build(), out / FIGURE_FILES[key], key=key, formats=formats, dpi=res or DPI, facecolor="white"))
    if animation and animates(design.system):
        from .animation import save_animation

        paths["swingup"] = save_animation(design.system, closed, out / FIGURE_FILES["swingup"])
    return paths
