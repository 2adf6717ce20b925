"""The files of a region-of-attraction estimate: the funnel figure, the sampled starts and the table."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from .._util.files import atomic_open
from .._util.outputs import ensure_dir, save_figure
from .figures import check_dpi, draw_in_formats
from .labels import state_labels

if TYPE_CHECKING:  # pragma: no cover
    from ..analysis.roa import RoaResult


def plot_funnel(roa: RoaResult, path: str | Path, *, title: str | None = None, dpi: float | None = None) -> Path:
    """The funnel ``rho(t)`` with ``V(t)`` of the sampled successful runs (top), the sampled starts'
    levels and the falsified ``rho`` per round (bottom left), the box and the set's extent per state
    (bottom right).

    Parameters
    ----------
    roa : RoaResult
    path : path-like
        The file; its suffix gives the format (``.png``, ``.svg``, ``.pdf``).
    title : str, optional
    dpi : float, optional
        The resolution (default 110).
    """
    fig = Figure(figsize=(10, 7.5))
    grid = fig.add_gridspec(2, 2, height_ratios=(1.3, 1.0))
    ax = fig.add_subplot(grid[0, :])
    t = roa.funnel_t
    for v in roa.funnel_levels[:200]:
        ax.plot(t, np.maximum(v, 1e-300), color="tab:blue", lw=0.4, alpha=0.3)
    if roa.funnel_levels.size:
        ax.plot(t, np.maximum(roa.funnel_rho, 1e-300), color="k", lw=1.5, label=r"funnel $\rho(t)$ (max over the runs)")
        ax.axhline(roa.rho, color="tab:red", lw=0.8, ls="--", label=rf"$\rho$ = {roa.rho:.3g} at $t = 0$")
        ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$e(t)^T P(t)\, e(t)$")
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(grid[1, 0])
    idx = np.arange(roa.levels.size)
    ok = roa.success
    if idx.size:
        ax.semilogy(idx[ok], roa.levels[ok], ".", ms=3, color="tab:blue", label="swung up")
        ax.semilogy(idx[~ok], roa.levels[~ok], "x", ms=4, color="tab:red", label="failed")
        ax.axhline(roa.rho, color="k", lw=0.8, ls="--", label=r"$\rho$")
        ax.legend(loc="upper right", fontsize=7)
    ax.set_xlabel("sampled start (draw order)")
    ax.set_ylabel(r"$e_0^T P(0)\, e_0$")
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(grid[1, 1])
    labels = state_labels(roa.states)
    y = np.arange(len(labels))
    scale = np.where(roa.box_cap > 0, roa.box_cap, 1.0)
    ax.barh(y, (roa.box_plus + roa.box_minus) / scale, left=-roa.box_minus / scale, color="tab:green", alpha=0.5, label="box (axis search)")
    ext = roa.extent / scale
    ax.errorbar(np.zeros_like(ext), y, xerr=ext, fmt="none", ecolor="k", capsize=3, label="level set extent")
    ax.set_yticks(y, [lab.axis for lab in labels], fontsize=7)
    ax.set_xlim(-1.05, 1.05)
    ax.set_xlabel("start error / search bound")
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle(title or f"{roa.info.get('case', '')}: region of attraction ({roa.samples} successful starts in the set, seed {roa.seed})")
    fig.tight_layout()
    p = Path(path)
    ensure_dir(p.parent)
    return save_figure(fig, p, dpi=check_dpi(dpi) or 110)


def roa_table(roa: RoaResult) -> list[tuple[str, Any]]:
    """The per-state rows of the estimate: the box and the level set's extent (for the report)."""
    rows: list[tuple[str, Any]] = []
    for st, a, b, e in zip(roa.states, roa.box_minus, roa.box_plus, roa.extent, strict=True):
        unit = f" {st.unit}" if st.unit else ""
        rows.append((st.name, f"box [{-a:.4g}, {b:.4g}]{unit}; level set +/-{e:.4g}{unit}"))
    return rows


def write_roa(
    roa: RoaResult, out_dir: str | Path, *, figures: bool = True, formats: Sequence[str] = ("png",), dpi: float | None = None
) -> dict[str, Path]:
    """Write an estimate: ``starts.csv`` (every sampled start: its error, level and outcome),
    ``funnel.csv`` (``t``, ``rho(t)``) and, with ``figures``, ``funnel.png`` (in each format of
    ``formats``, at ``dpi``; keys as in :func:`swingup.viz.figures.save_in_formats`).

    Returns
    -------
    dict of str to Path
        The files written, by kind (``starts``, ``funnel``, ``funnel_figure``).
    """
    out = ensure_dir(out_dir)
    files: dict[str, Path] = {}
    path = out / "starts.csv"
    with atomic_open(path) as fh:
        fh.write(",".join(["draw", "level", "success", *(f"e_{k}" for k in roa.state_names)]) + "\n")
        for i, (v, s, e) in enumerate(zip(roa.levels, roa.success, roa.errors, strict=True)):
            fh.write(",".join([str(i), repr(float(v)), str(int(s)), *(repr(float(x)) for x in e)]) + "\n")
    files["starts"] = path
    path = out / "funnel.csv"
    with atomic_open(path) as fh:
        fh.write("t,rho\n")
        for t, r in zip(roa.funnel_t, roa.funnel_rho, strict=True):
            fh.write(f"{float(t)!r},{float(r)!r}\n")
    files["funnel"] = path
    if figures:
        files.update(draw_in_formats(lambda p: plot_funnel(roa, p, dpi=dpi), out / "funnel.png", key="funnel_figure", formats=formats))
    return files
