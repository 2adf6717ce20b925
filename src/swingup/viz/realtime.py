"""Figures of a real-time run: states against the reference, and the loop timing.

The panels are labelled with the symbols and units the plant declares (:mod:`swingup.viz.labels`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .._util.outputs import ensure_dir
from ..rig.client import RealtimeResult
from .figures import save_in_formats
from .labels import input_labels, inputs_of, state_labels


def states_figure(res: RealtimeResult) -> Figure:
    """Measured states and command against the reference, one panel each; held ticks marked."""
    n, m = res.x.shape[1], res.u.shape[1]
    fig = Figure(figsize=(9.0, 1.9 * (n + m)), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(n + m, 1, sharex=True, squeeze=False)[:, 0]
    held = ~res.fresh
    slab, ilab = state_labels(res.states), input_labels(inputs_of(res))
    for i in range(n):
        ax = axes[i]
        ax.plot(res.t, res.x_ref[:, i], "k--", lw=1.0, label="reference")
        ax.plot(res.t, res.x[:, i], lw=1.0, label="measured (rig)")
        if held.any():
            ax.plot(res.t[held], res.x[held, i], "rx", ms=3, label="held (no fresh state)")
        ax.set_ylabel(slab[i].axis)
    for j in range(m):
        ax = axes[n + j]
        ax.plot(res.t, res.u_ref[:, j], "k--", lw=1.0, label="feed-forward")
        ax.plot(res.t, res.u[:, j], lw=0.8, label="command")
        ax.set_ylabel(ilab[j].axis)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Real-time run over UDP: " + ("swing-up succeeded" if res.success else "no success"))
    return fig


def timing_figure(res: RealtimeResult) -> Figure:
    """Histograms of the period, the wake-up lateness and the round-trip latency; latency over time."""
    fig = Figure(figsize=(10.0, 6.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.subplots(2, 2)
    us = 1e6
    for a, data, title in (
        (ax[0, 0], res.period * us, "period (us)"),
        (ax[0, 1], res.lateness * us, "wake-up after the grid time (us)"),
        (ax[1, 0], res.rtt * us, "round trip SAMPLE -> STATE (us)"),
    ):
        d = data[np.isfinite(data)]
        if d.size:
            a.hist(d, bins=80, log=True)
            a.axvline(np.percentile(d, 50), color="k", lw=1, label="p50")
            a.axvline(np.percentile(d, 99), color="r", lw=1, label="p99")
            a.legend(fontsize=8)
        a.set_title(title)
    a = ax[1, 1]
    a.plot(res.t, res.rtt * us, ".", ms=1.5)
    a.set_xlabel("t (s)")
    a.set_title("round trip over the run (us)")
    c = res.counters
    fig.suptitle(
        f"{c['ticks']} ticks, {c['missed']} without fresh state, {c['late']} late, {c['malformed']} malformed, "
        f"{c['overruns']} overruns"
    )
    return fig


def save_realtime_figures(
    res: RealtimeResult, out_dir: str | os.PathLike[str], *, formats: Sequence[str] = ("png",), dpi: float | None = None
) -> dict[str, Path]:
    """Write ``realtime_states.png`` and ``realtime_timing.png`` (each whole or not at all; in each
    format of ``formats``, at ``dpi``, default 100); returns the paths (keys as in
    :func:`swingup.viz.figures.save_in_formats`)."""
    out = ensure_dir(out_dir)
    paths: dict[str, Path] = {}
    for key, fig in (("realtime_states", states_figure(res)), ("realtime_timing", timing_figure(res))):
        paths.update(save_in_formats(fig, out / f"{key}.png", key=key, formats=formats, dpi=dpi or 100))
    return paths
