"""Table 1 as files: ``table.csv``, ``table.md`` and the convergence plot ``convergence.png``.

``table.md`` says what each weight weighs: the state or input with its label and unit, as the design
declares them (``Table1.states``, ``Table1.inputs``).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._util.files import atomic_open, atomic_write_text
from .._util.outputs import ensure_dir, save_figure
from ..models.system import InputInfo, StateInfo
from ..tuning.search import Table1, TuningResult
from .figures import check_dpi, draw_in_formats

PAPER_TABLE_1: list[dict[str, float | str]] = [
    {"variant": "initial", "q11": 10.0, "q22": 10.0, "q33": 50.0, "q44": 180.0, "R": 1.0, "J": 67.50},
    {"variant": "all", "q11": 78.7, "q22": 98.7, "q33": 417.6, "q44": 364.3, "R": 0.12, "J": 38.83},
    {"variant": "fixed-R", "q11": 71.8, "q22": 97.8, "q33": 342.8, "q44": 91.3, "R": 1.0, "J": 41.83},
]
"""The paper's Table 1 (its J: PyTrajectory reference, MATLAB/Simulink, unstated energy weight)."""


def table_columns(table: Table1) -> list[str]:
    """Column names: variant, the weights, J, J / J_initial, each part, evaluations, failures, wall time, success."""
    r0 = table.initial
    parts = [f"track_{k}" for k in r0.parts.tracking] + ["energy"]
    return ["variant", *r0.names, "J", "J_ratio", *parts, "evaluations", "failures", "wall_time_s", "swings_up"]


def _row(r: TuningResult, J0: float) -> dict[str, object]:
    out: dict[str, object] = {"variant": r.variant}
    out.update({k: float(v) for k, v in zip(r.names, r.diagonal, strict=True)})
    out["J"] = r.J
    out["J_ratio"] = r.J / J0
    out.update({f"track_{k}": float(v) for k, v in r.parts.tracking.items()})
    out["energy"] = r.parts.energy
    out["evaluations"] = r.evaluations
    out["failures"] = int(sum(r.failures.values()))
    out["wall_time_s"] = r.wall_time
    out["swings_up"] = bool(r.success)
    return out


def table_rows(table: Table1) -> list[dict[str, object]]:
    """One dict per row (initial first)."""
    return [_row(r, table.initial.J) for r in table.rows]


def write_table_csv(table: Table1, path: str | os.PathLike[str]) -> Path:
    """Write the table as CSV (full precision)."""
    p = Path(path)
    cols = table_columns(table)
    with atomic_open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in table_rows(table):
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return p


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
    return str(v)


def write_table_md(table: Table1, path: str | os.PathLike[str], *, title: str = "Table 1") -> Path:
    """Write the table as Markdown, with the cost definition and the paper's table for comparison."""
    cols = table_columns(table)
    lines = [f"# {title}", "", table.cost.describe() + ".", ""]
    lines.append("Scenarios: " + ", ".join(s.name for s in table.scenarios) + f" (mean); backend: {table.backend}; "
                 f"total wall time {table.wall_time:.1f} s.")
    weighs = weights_text(table)
    if weighs:
        lines += ["", weighs]
    lines += ["", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table_rows(table):
        lines.append("| " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    names = table.initial.names
    if tuple(names) == ("q11", "q22", "q33", "q44", "R"):
        lines += ["", "The paper's Table 1 (its own cost scale):", ""]
        lines += ["| variant | q11 | q22 | q33 | q44 | R | J | J_ratio |", "|---|---|---|---|---|---|---|---|"]
        J0 = float(PAPER_TABLE_1[0]["J"])
        for r in PAPER_TABLE_1:
            lines.append("| " + " | ".join(_fmt(r[c]) for c in ("variant", "q11", "q22", "q33", "q44", "R", "J")) + f" | {float(r['J']) / J0:.3f} |")
    lines.append("")
    return atomic_write_text(path, "\n".join(lines))


def weights_text(table: Table1) -> str:
    """``Weights: q11 on phi1 (angle of link 1, rad), ..., R on u (cart acceleration, m/s^2).``
    (empty when the table does not carry the design's states and inputs)."""
    names = table.initial.names
    things: list[StateInfo | InputInfo] = [*table.states, *table.inputs]
    if len(things) != len(names):
        return ""

    def what(info: StateInfo | InputInfo) -> str:
        extra = [t for t in (info.label if info.label != info.name else "", info.unit) if t]
        return info.name + (f" ({', '.join(extra)})" if extra else "")

    return "Weights: " + ", ".join(f"{w} on {what(info)}" for w, info in zip(names, things, strict=True)) + "."


def plot_convergence(table: Table1, path: str | os.PathLike[str], *, dpi: float | None = None) -> Path:
    """Best J so far against evaluations, one line per variant, the initial J dashed; the format from
    the suffix of ``path``, at ``dpi`` (default 120)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    for r in table.results:
        ax.plot(np.arange(1, r.history.size + 1), r.best_history, label=f"{r.variant}: J = {r.J:.4g}")
    ax.axhline(table.initial.J, color="0.5", ls="--", lw=1, label=f"initial: J = {table.initial.J:.4g}")
    ax.set_yscale("log")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best J so far")
    ax.set_title("Weight search: convergence")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, path, dpi=check_dpi(dpi) or 120)


def write_tuning_outputs(
    table: Table1, out_dir: str | os.PathLike[str], *, title: str = "Table 1", formats: Sequence[str] = ("png",), dpi: float | None = None
) -> dict[str, Path]:
    """``table.csv``, ``table.md`` and ``convergence.png`` in ``out_dir`` (created if needed); the plot in
    each format of ``formats`` at ``dpi`` (keys as in :func:`swingup.viz.figures.save_in_formats`)."""
    d = ensure_dir(out_dir)
    return {
        "table_csv": write_table_csv(table, d / "table.csv"),
        "table_md": write_table_md(table, d / "table.md", title=title),
        **draw_in_formats(lambda p: plot_convergence(table, p, dpi=dpi), d / "convergence.png", key="convergence", formats=formats),
    }
