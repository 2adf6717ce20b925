"""The figure of a parameter identification: the logged angles against the fitted model's response."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from .._util.outputs import save_figure
from .figures import check_dpi

if TYPE_CHECKING:  # pragma: no cover
    from ..analysis.identify import IdentResult


def plot_identification(result: IdentResult, path: str | Path, *, title: str | None = None, dpi: float | None = None) -> Path:
    """Per link, the logged angle and the fitted response (left) and their difference (right).

    Parameters
    ----------
    result : IdentResult
    path : path-like
        The file; its suffix gives the format (``.png``, ``.svg``, ``.pdf``).
    title : str, optional
    dpi : float, optional
        The resolution (default: the figure's own).
    """
    n = result.data.shape[1]
    fig = Figure(figsize=(10, 2.6 * n + 0.6))
    axes = fig.subplots(n, 2, squeeze=False)
    for i in range(n):
        ax, bx = axes[i]
        ax.plot(result.t, result.data[:, i], ".", ms=2, color="0.4", label="log")
        ax.plot(result.t, result.fit[:, i], color="tab:blue", lw=1.0, label="fit")
        ax.set_ylabel(rf"$\varphi_{{{i + 1}}}$ (rad)")
        ax.grid(alpha=0.3)
        bx.plot(result.t, 1e3 * (result.data[:, i] - result.fit[:, i]), color="tab:red", lw=0.6)
        bx.set_ylabel("log - fit (mrad)")
        bx.grid(alpha=0.3)
        if i == 0:
            ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    half = {k: 0.5 * (result.interval(k)[1] - result.interval(k)[0]) for k in result.names}
    names = ", ".join(f"{k} = {result.values[k]:.4g} ± {half[k]:.2g}" for k in result.names)
    fig.suptitle(title or f"identified {names}", fontsize=9)
    fig.tight_layout()
    res = check_dpi(dpi)
    return save_figure(fig, path, **({} if res is None else {"dpi": res}))
