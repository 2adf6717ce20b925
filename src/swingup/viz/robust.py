"""Figures of apparatus runs and Monte Carlo batches, and the files of a batch (nothing is shown).

States are labelled with the symbols and units the plant declares (:mod:`swingup.viz.labels`); the
envelopes show its angle states and the distributions its position state, by kind.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from .._util.files import atomic_open, atomic_write_text
from .._util.outputs import ensure_dir, save_figure
from ..simulation.result import ClosedLoopRun
from .figures import check_dpi, draw_in_formats
from .labels import state_labels

if TYPE_CHECKING:  # pragma: no cover
    from ..analysis.robust import RobustResult

DPI = 110
"""The default resolution of these figures."""


def _save(fig: Figure, path: str | Path, dpi: float | None) -> Path:
    p = Path(path)
    ensure_dir(p.parent)
    return save_figure(fig, p, dpi=check_dpi(dpi) or DPI)


def plot_apparatus_run(result: ClosedLoopRun, path: str | Path, *, title: str | None = None, dpi: float | None = None) -> Path:
    """What the controller saw next to the true state, every state in its own panel, plus ``u``.

    Parameters
    ----------
    result : ClosedLoopRun
        A run on the apparatus (with what the controller saw, ``xhat``, and the applied input); a run
        on the design model records neither, and its panels show the true state and the reference.
    path : path-like
        The file; its suffix gives the format (``.png``, ``.svg``, ``.pdf``).
    title : str, optional
    dpi : float, optional
        The resolution (default :data:`DPI`).
    """
    labels = state_labels(result.states)
    n = len(labels)
    rows = n + 1
    fig = Figure(figsize=(9, 1.7 * rows))
    axes = fig.subplots(rows, 1, sharex=True)
    t = result.t
    xhat, applied = result.xhat, result.a  # what a run on the design model does not record
    for i, lab in enumerate(labels):
        ax = axes[i]
        if xhat is not None:
            ax.plot(t, xhat[:, i], color="tab:orange", lw=0.7, label="seen by the controller")
        ax.plot(t, result.x[:, i], color="tab:blue", lw=1.0, label="true")
        ax.plot(t, result.x_ref[:, i], color="k", lw=0.6, ls="--", label="reference")
        ax.set_ylabel(lab.axis)
        ax.grid(alpha=0.3)
    ax = axes[n]
    ax.plot(t, result.u, lw=0.7, color="tab:green", label="u (command)")
    if applied is not None:
        ax.plot(t, applied, lw=0.7, color="tab:red", label="cart acceleration")
    ax.set_ylabel("m/s$^2$")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    axes[0].legend(loc="upper right", fontsize=7)
    status = "swing-up" if result.success else ("hit a track end" if result.hit_stop else "failed")
    fig.suptitle(title or f"apparatus run: {status}")
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_envelope(mc: RobustResult, path: str | Path, *, k_worst: int = 3, dpi: float | None = None) -> Path:
    """Envelope of the link angles over the runs (min-max and 5-95 % bands, median, worst runs); the
    format from the suffix of ``path``."""
    t = mc.envelope_t
    env = mc.envelope((0.0, 0.05, 0.5, 0.95, 1.0))
    nl = env.shape[2]
    fig = Figure(figsize=(9, 2.6 * nl))
    axes = fig.subplots(nl, 1, sharex=True, squeeze=False)[:, 0]
    mask = mc.angle_mask
    angle_labels = [lab for lab, st in zip(state_labels(mc.states), mc.states, strict=True) if st.kind == "angle"]
    # the design's reference may carry more states than the plant (vsp of an actuator-aware design)
    ref = mc.x_ref[:: mc.envelope_every, : mask.size][:, mask]
    worst = mc.worst(k_worst)
    for j in range(nl):
        ax = axes[j]
        m = min(t.size, env.shape[1])
        ax.fill_between(t[:m], env[0, :m, j], env[4, :m, j], color="tab:blue", alpha=0.15, label="min-max")
        ax.fill_between(t[:m], env[1, :m, j], env[3, :m, j], color="tab:blue", alpha=0.35, label="5-95 %")
        ax.plot(t[:m], env[2, :m, j], color="tab:blue", lw=1.0, label="median")
        ax.plot(t[:m], ref[:m, j], color="k", lw=0.7, ls="--", label="reference")
        for s in worst:
            ax.plot(t[: s.angles.shape[0]], s.angles[:, j], lw=0.6, alpha=0.8, label=f"run {s.index} (seed {s.seed})")
        ax.set_ylabel(angle_labels[j].axis)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t (s)")
    lo, hi = mc.interval
    fig.suptitle(
        f"{mc.info.get('case', '')}: {mc.successes}/{mc.runs} swing-ups "
        f"({100 * mc.success_rate:.1f} %, {100 * mc.confidence:g} % CI [{100 * lo:.1f}, {100 * hi:.1f}] %)"
    )
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_distributions(mc: RobustResult, path: str | Path, *, dpi: float | None = None) -> Path:
    """Histograms of the final angle error and, for a plant with a cart (a state of kind ``position``),
    the final cart error and the track use; the format from the suffix of ``path``."""
    fe = np.abs(mc.array("final_error"))
    ang = mc.angle_mask
    angle_unit = next((st.unit for st in mc.states if st.kind == "angle"), "")
    data = [(np.max(fe[:, ang], axis=1), "final |angle error| (max over links" + (f", {angle_unit})" if angle_unit else ")"))]
    positions = [i for i, st in enumerate(mc.states) if st.kind == "position"]
    if positions:  # the cart's position
        xi = positions[0]
        cart = state_labels(mc.states)[xi]
        data += [
            (fe[:, xi], f"final |{cart.symbol} error|" + (f" ({cart.unit})" if cart.unit else "")),
            (mc.array("track_use"), f"track use max|{cart.symbol}| / track"),
        ]
    fig = Figure(figsize=(11 * len(data) / 3, 3.2))
    axes = list(np.atleast_1d(fig.subplots(1, len(data))))
    for ax, (vals, label) in zip(axes, data, strict=True):
        vals = vals[np.isfinite(vals)]
        if vals.size:
            pos = vals[vals > 0]
            if label.startswith("track") or pos.size == 0:
                ax.hist(vals, bins=40, color="tab:blue", alpha=0.8)
            else:
                bins = np.logspace(np.log10(pos.min()), np.log10(max(pos.max(), pos.min() * 1.01)), 40)
                ax.hist(np.clip(vals, pos.min(), None), bins=bins, color="tab:blue", alpha=0.8)
                ax.set_xscale("log")
        ax.set_xlabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("runs")
    if positions:
        axes[2].axvline(1.0, color="tab:red", lw=1.0)
    fig.suptitle(f"{mc.info.get('case', '')}: distributions over {mc.runs} runs")
    fig.tight_layout()
    return _save(fig, path, dpi)


def write_robust(
    mc: RobustResult,
    out_dir: str | Path,
    *,
    figures: bool = True,
    k_worst: int = 5,
    summary: bool = True,
    formats: Sequence[str] = ("png",),
    dpi: float | None = None,
) -> dict[str, Path]:
    """Write a Monte Carlo batch: ``summary.json`` (:meth:`RobustResult.report`), ``runs.csv`` (one row per
    run: its draws and outcome) and, with ``figures``, ``envelope.png`` and ``distributions.png`` (in
    each format of ``formats``, at ``dpi``; see :func:`swingup.viz.figures.save_in_formats` for the keys).

    Every file is written to a temporary name and renamed into place. ``summary=False`` leaves
    ``summary.json`` to the caller: ``swingup robust`` writes it last, with the manifest of the folder.

    Returns
    -------
    dict of str to Path
        The files written, by kind (``summary``, ``runs``, ``envelope``, ``distributions``).
    """
    out = ensure_dir(out_dir)
    files: dict[str, Path] = {}
    if summary:
        files["summary"] = atomic_write_text(out / "summary.json", json.dumps(mc.report(k_worst), indent=2, default=_json_default) + "\n")
    path = out / "runs.csv"
    names = mc.state_names
    with atomic_open(path) as fh:
        head = ["index", "seed", "success", "hit_stop", "failed_at", "diverged", "track_use", "score", "tau"]
        head += [f"final_{k}" for k in names] + [f"window_{k}" for k in names] + [f"x0_{k}" for k in names]
        head += [f"p_{k}" for k in mc.param_names]
        fh.write(",".join(head) + "\n")
        for s, spec in zip(mc.summaries, mc.specs, strict=True):
            row: list[Any] = [s.index, s.seed, int(s.success), int(s.hit_stop), s.failed_at, int(s.diverged)]
            row += [s.track_use, s.score, spec.tau, *s.final_error, *s.window_error, *spec.x0, *spec.params]
            fh.write(",".join(_fmt(v) for v in row) + "\n")
    files["runs"] = path
    if figures:
        files.update(draw_in_formats(lambda p: plot_envelope(mc, p, k_worst=min(k_worst, 3), dpi=dpi), out / "envelope.png", key="envelope", formats=formats))
        files.update(draw_in_formats(lambda p: plot_distributions(mc, p, dpi=dpi), out / "distributions.png", key="distributions", formats=formats))
    return files


def _fmt(v: Any) -> str:
    if v is None:  # no such value (the time constant of a drive without one)
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.10g}"


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
