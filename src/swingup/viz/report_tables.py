"""The result tables of the HTML report, as HTML tables with units (internal to :mod:`swingup.viz.report`).

Each command's summary gets its tables (:func:`result_tables`): the final errors of ``swingup run``
state by state, Table 1 of ``swingup tune`` (each weight with the state or input it weighs, the
tracking sums in the squared units), the final-error quantiles and the worst runs of ``swingup
robust``, the loop timing of ``swingup realtime``. Units come from what the plant declares
(:class:`~swingup.models.StateInfo`, :class:`~swingup.models.InputInfo`).
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

from ..models.system import System
from .verdict import format_value, report_kind

_QUANTILES = (("p0", "min"), ("p5", "5 %"), ("p50", "median"), ("p95", "95 %"), ("p100", "max"))


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return f'<td class="{"ok" if value else "fail"}">{"yes" if value else "no"}</td>'
    if isinstance(value, (int, float)):
        return f'<td class="num">{html.escape(format_value(value))}</td>'
    return f"<td>{html.escape(format_value(value))}</td>"


def html_table(head: Sequence[str], rows: Sequence[Sequence[Any]], *, units: Sequence[str] | None = None, cls: str = "result") -> str:
    """An HTML table: a header row (each column's unit under its name), then one row per entry.

    Numbers are right-aligned with 4 significant digits, booleans as yes/no in colour; text is escaped.
    """
    units = list(units) if units is not None else [""] * len(head)
    cells = "".join(
        f"<th>{html.escape(h)}" + (f'<br><span class="unit">{html.escape(u)}</span>' if u else "") + "</th>" for h, u in zip(head, units, strict=True)
    )
    body = "".join("<tr>" + "".join(_cell(v) for v in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{cells}</tr></thead><tbody>{body}</tbody></table>'


def _infos(system: System | None) -> tuple[dict[str, Any], list[Any]]:
    if system is None:
        return {}, []
    return {st.name: st for st in system.states}, list(system.inputs)


def _unit(infos: Mapping[str, Any], name: str) -> str:
    info = infos.get(name)
    return getattr(info, "unit", "") if info is not None else ""


def _squared(unit: str) -> str:
    if not unit:
        return ""
    return f"{unit}²" if "/" not in unit and " " not in unit else f"({unit})²"


def _run_tables(summary: Mapping[str, Any], system: System | None) -> list[tuple[str, str]]:
    states, _ = _infos(system)
    closed = summary.get("closed_loop") or {}
    open_ = summary.get("open_loop") or {}
    fe = closed.get("final_error")
    if not isinstance(fe, Mapping):
        return []
    ofe: Mapping[str, Any] = open_["final_error"] if isinstance(open_.get("final_error"), Mapping) else {}
    mte: Mapping[str, Any] = closed["max_tracking_error"] if isinstance(closed.get("max_tracking_error"), Mapping) else {}
    head = ["state", "what", "unit", "final error, closed loop", "final error, open loop", "largest tracking error, closed loop"]
    rows = []
    for name, v in fe.items():
        info = states.get(name)
        rows.append([name, getattr(info, "label", "") or "", _unit(states, name) or "-", v, ofe.get(name), mte.get(name)])
    out = [("Final errors", html_table(head, rows))]
    traj = summary.get("trajectory")
    dd = traj.get("max_dense_defect") if isinstance(traj, Mapping) else None
    if isinstance(dd, Mapping) and dd:
        rows = [[name, f"{_unit(states, name)}/s" if _unit(states, name) else "-", v] for name, v in dd.items()]
        out.append(("Reference: how well it satisfies the dynamics", html_table(["state equation", "unit", "largest dense defect"], rows)))
    return out


def _tune_tables(summary: Mapping[str, Any], system: System | None) -> list[tuple[str, str]]:
    rows = [r for r in summary.get("table", ()) if isinstance(r, Mapping)]
    if not rows:
        return []
    states, inputs = _infos(system)
    order = list(states.values()) + inputs
    cols = list(rows[0])
    weights = cols[1 : cols.index("J")] if "J" in cols else []  # variant, the weights (q11 .. R), J, ...
    units: list[str] = []
    head: list[str] = []
    for c in cols:
        if c in weights:
            k = weights.index(c)
            info = order[k] if len(order) == len(weights) else None
            head.append(c)
            units.append(f"on {info.name}" + (f" ({info.unit})" if info.unit else "") if info is not None else "")
        elif c.startswith("track_"):
            name = c[len("track_") :]
            head.append(f"Σ e² of {name}")
            units.append(_squared(_unit(states, name)))
        else:
            head.append({"J_ratio": "J / J0", "wall_time_s": "wall time", "swings_up": "swings up"}.get(c, c))
            units.append("s" if c == "wall_time_s" else "")
    table = html_table(head, [[r.get(c) for c in cols] for r in rows], units=units, cls="result table1")
    parts = []
    if summary.get("cost_definition"):
        parts.append(f"<p>{html.escape(str(summary['cost_definition']))}.</p>")
    parts.append(table)
    out = [("Table 1: the weight search", "".join(parts))]
    if tuple(weights) == ("q11", "q22", "q33", "q44", "R"):
        from .tuning import PAPER_TABLE_1

        J0 = float(PAPER_TABLE_1[0]["J"])
        paper = [[r["variant"], r["q11"], r["q22"], r["q33"], r["q44"], r["R"], r["J"], float(r["J"]) / J0] for r in PAPER_TABLE_1]
        out.append((
            "The paper's Table 1 (its own cost scale: only the ratios compare)",
            html_table(["variant", "q11", "q22", "q33", "q44", "R", "J", "J / J0"], paper),
        ))
    return out


def _robust_tables(summary: Mapping[str, Any], system: System | None) -> list[tuple[str, str]]:
    states, _ = _infos(system)
    out = []
    fe = summary.get("final_error_abs")
    if isinstance(fe, Mapping) and fe:
        head = ["state", "unit", *(label for _, label in _QUANTILES)]
        rows = [[name, _unit(states, name) or "-", *(q.get(k) for k, _ in _QUANTILES)] for name, q in fe.items() if isinstance(q, Mapping)]
        out.append(("Final |error| over the runs", html_table(head, rows)))
    tu = summary.get("track_use")
    if isinstance(tu, Mapping) and tu:
        quantiles = html_table([label for _, label in _QUANTILES], [[tu.get(k) for k, _ in _QUANTILES]])
        out.append(("Track use over the runs (largest |position| / track)", quantiles))
    worst = [w for w in summary.get("worst", ()) if isinstance(w, Mapping)]
    if worst:
        head = ["run", "seed", "success", "score", "track end hit", "failed at", "track use", "tau", "replay with"]
        units = ["", "", "", "", "", "s", "", "s", ""]
        keys = ("index", "seed", "success", "score", "hit_stop", "failed_at", "track_use", "tau", "replay")
        rows = [[w.get(k) for k in keys] for w in worst]
        out.append(("The worst runs", html_table(head, rows, units=units)))
    return out


def _realtime_tables(summary: Mapping[str, Any], system: System | None) -> list[tuple[str, str]]:
    loop = summary.get("loop")
    if not isinstance(loop, Mapping):
        return []
    rows = []
    quantities = (
        ("period_us", "period"), ("jitter_us", "|period - dt|"), ("wake_lateness_us", "wake-up lateness"), ("rtt_us", "round trip"), ("compute_us", "compute"),
    )
    for key, label in quantities:
        q = loop.get(key)
        if isinstance(q, Mapping):
            rows.append([label, q.get("p50"), q.get("p99"), q.get("max")])
    out = [("Loop timing", html_table(["quantity", "p50", "p99", "max"], rows, units=["", "µs", "µs", "µs"]))] if rows else []
    counters = loop.get("counters")
    if isinstance(counters, Mapping) and counters:
        out.append(("Counters", html_table(list(counters), [list(counters.values())])))
    m = summary.get("metrics")
    if isinstance(m, Mapping) and isinstance(m.get("final_error_mean_100ms"), Mapping):
        states, _ = _infos(system)
        rows = [[n, _unit(states, n) or "-", v, (m.get("window_error") or {}).get(n)] for n, v in m["final_error_mean_100ms"].items()]
        out.append(("Final errors", html_table(["state", "unit", "mean of the last 100 ms", "over the final window"], rows)))
    return out


def result_tables(summary: Mapping[str, Any], system: System | None = None) -> list[tuple[str, str]]:
    """``(heading, HTML)`` of each result table of a command's summary (none for an unknown summary)."""
    kind = report_kind(summary)
    build = {"run": _run_tables, "tune": _tune_tables, "robust": _robust_tables, "realtime": _realtime_tables}.get(kind or "")
    return build(summary, system) if build is not None else []
