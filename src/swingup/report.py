"""A self-contained HTML report of an output folder (``report.html``).

:func:`write_report` collects what a run left in its folder and writes one HTML file that opens
offline in any browser: no script, no stylesheet or font from the network, every image inline.

* **figures**: every ``*.png`` of the folder, embedded as base64 data URIs;
* **animation**: every ``*.gif`` (the closed-loop animation), embedded the same way;
* **tables**: the timings (``timings_s``) and every other table of ``summary.json`` (nested entries are
  flattened to dotted keys), plus tables given by the caller;
* **equations**: the model's equations of motion as LaTeX source
  (:func:`swingup.models.latex.equations_latex`), shown verbatim in a ``<pre>`` block;
* **configuration**: ``config.toml`` verbatim (or the ``config`` entry of ``summary.json``).

The file names it looks for are those written by ``swingup run``, ``tune``, ``robust`` and
``realtime``; any of them may be missing.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from .errors import ConfigError, SwingupError
from .models.system import System

__all__ = ["write_report", "render_report", "flatten"]

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2rem auto;
       max-width: 1100px; padding: 0 1rem; color: #1d1d1f; background: #fff; line-height: 1.45; }
h1 { font-size: 1.6rem; margin-bottom: 0.2rem; }
h2 { font-size: 1.25rem; border-bottom: 1px solid #ddd; padding-bottom: 0.2rem; margin-top: 2rem; }
h3 { font-size: 1.05rem; margin-bottom: 0.3rem; }
.meta { color: #666; font-size: 0.9rem; }
nav a { margin-right: 1rem; }
table { border-collapse: collapse; margin: 0.5rem 0 1rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #ddd; padding: 0.25rem 0.6rem; text-align: left; vertical-align: top; }
th { background: #f4f4f6; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, monospace; }
figure { margin: 1rem 0 2rem 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.9rem; }
pre { background: #f6f8fa; border: 1px solid #e1e4e8; padding: 0.8rem; overflow-x: auto; font-size: 0.82rem; }
.ok { color: #137333; font-weight: 600; }
.fail { color: #b3261e; font-weight: 600; }
"""


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e6):
            return f"{value:.4e}"
        return f"{value:.6g}"
    if value is None:
        return "-"
    return str(value)


def flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """``(dotted key, value)`` rows of a nested mapping; short lists of scalars stay one value."""
    rows: list[tuple[str, Any]] = []
    if isinstance(data, Mapping):
        for k, v in data.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            rows += flatten(v, key)
    elif isinstance(data, (list, tuple)) and data and all(isinstance(v, Mapping) for v in data):
        for i, v in enumerate(data):
            rows += flatten(v, f"{prefix}[{i}]")
    elif isinstance(data, (list, tuple)):
        if all(not isinstance(v, (Mapping, list, tuple)) for v in data):
            rows.append((prefix, ", ".join(_fmt(v) for v in data)))
        else:
            rows.append((prefix, json.dumps(data)))
    else:
        rows.append((prefix, data))
    return rows


def _table(rows: Sequence[tuple[str, Any]], head: tuple[str, str] = ("quantity", "value")) -> str:
    out = [f"<table><thead><tr><th>{html.escape(head[0])}</th><th>{html.escape(head[1])}</th></tr></thead><tbody>"]
    for k, v in rows:
        cls = ' class="num"' if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
        if isinstance(v, bool):
            cls = f' class="{"ok" if v else "fail"}"'
        out.append(f"<tr><td>{html.escape(str(k))}</td><td{cls}>{html.escape(_fmt(v))}</td></tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _data_uri(path: Path) -> str:
    mime = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
    kind = mime.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _caption(path: Path) -> str:
    return path.stem.replace("_", " ")


def _equations(system: System | None) -> str | None:
    if system is None:
        return None
    try:
        from .models.latex import equations_latex

        base = system
        if system.info.get("actuator") == "speed_loop":
            from .models.actuator import base_model

            base = base_model(system)
        return equations_latex(base)
    except (SwingupError, ImportError, KeyError, ValueError):
        names = ", ".join(system.state_names)
        rows = "\n".join(f"d{n}/dt = {system.f_expr[i]}" for i, n in enumerate(system.state_names))
        return f"% state ({names})\n{rows}"


def render_report(
    folder: str | os.PathLike[str],
    *,
    title: str | None = None,
    system: System | None = None,
    summary: Mapping[str, Any] | None = None,
    config_text: str | None = None,
    tables: Mapping[str, Mapping[str, Any] | Sequence[tuple[str, Any]]] | None = None,
    notes: str | None = None,
) -> str:
    """The HTML text of the report of ``folder`` (see :func:`write_report`)."""
    root = Path(folder)
    if not root.is_dir():
        raise ConfigError(f"report folder {str(root)!r} does not exist")
    if summary is None:
        sp = root / "summary.json"
        if sp.is_file():
            try:
                summary = json.loads(sp.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                summary = None
    summary = dict(summary or {})
    if config_text is None:
        cp = root / "config.toml"
        if cp.is_file():
            config_text = cp.read_text(encoding="utf-8")
        elif "config" in summary:
            config_text = json.dumps(summary["config"], indent=2)
    title = title or f"swingup report: {summary.get('case', root.name)}"
    pngs = sorted(p for p in root.glob("*.png") if p.is_file())
    gifs = sorted(p for p in root.glob("*.gif") if p.is_file())
    eq = _equations(system)

    sections: list[tuple[str, str, str]] = []  # id, heading, body
    outcome: list[tuple[str, Any]] = []
    for key in ("case", "preset", "success", "completed"):
        if key in summary:
            outcome.append((key, summary[key]))
    for key in ("closed_loop", "open_loop", "metrics"):
        block = summary.get(key)
        if isinstance(block, Mapping) and "success" in block:
            outcome.append((f"{key} success", block["success"]))
    if notes:
        sections.append(("notes", "Notes", f"<p>{html.escape(notes)}</p>"))
    if outcome:
        sections.append(("outcome", "Outcome", _table(outcome)))
    if isinstance(summary.get("timings_s"), Mapping):
        rows = [(k, float(v)) for k, v in summary["timings_s"].items() if isinstance(v, (int, float))]
        sections.append(("timings", "Timings (s)", _table(rows, ("stage", "seconds"))))
    metric_parts = []
    for key, block in summary.items():
        if key in ("timings_s", "config", "versions", "files") or not isinstance(block, Mapping):
            continue
        metric_parts.append(f"<h3>{html.escape(str(key))}</h3>" + _table(flatten(block)))
    for name, block in (tables or {}).items():
        rows = flatten(block) if isinstance(block, Mapping) else list(block)
        metric_parts.append(f"<h3>{html.escape(str(name))}</h3>" + _table(rows))
    if metric_parts:
        sections.append(("metrics", "Metrics", "".join(metric_parts)))
    if pngs:
        figs = "".join(
            f'<figure><img class="figure" alt="{html.escape(p.name)}" src="{_data_uri(p)}">'
            f"<figcaption>{html.escape(_caption(p))} ({html.escape(p.name)})</figcaption></figure>"
            for p in pngs
        )
        sections.append(("figures", "Figures", figs))
    if gifs:
        anim = "".join(
            f'<figure><img class="animation" alt="{html.escape(p.name)}" src="{_data_uri(p)}">'
            f"<figcaption>{html.escape(_caption(p))} ({html.escape(p.name)})</figcaption></figure>"
            for p in gifs
        )
        sections.append(("animation", "Animation", anim))
    if eq:
        sections.append(
            (
                "equations",
                "Model equations",
                "<p>Equations of motion of the plant (LaTeX source, <code>amsmath</code>).</p>"
                f"<pre class=\"latex\">{html.escape(eq)}</pre>",
            )
        )
    if config_text:
        sections.append(("configuration", "Configuration", f"<pre>{html.escape(config_text)}</pre>"))
    other = {k: summary[k] for k in ("files", "versions") if isinstance(summary.get(k), Mapping)}
    if other:
        sections.append(("files", "Files and versions", "".join(f"<h3>{html.escape(k)}</h3>" + _table(flatten(v)) for k, v in other.items())))

    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    nav = "".join(f'<a href="#{sid}">{html.escape(head)}</a>' for sid, head, _ in sections)
    body = "".join(f'<section id="{sid}"><h2>{html.escape(head)}</h2>{content}</section>' for sid, head, content in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p class=\"meta\">Folder {html.escape(str(root))} &middot; written {stamp}</p>"
        f"<nav>{nav}</nav>{body}</body></html>\n"
    )


def write_report(
    folder: str | os.PathLike[str],
    *,
    title: str | None = None,
    system: System | None = None,
    summary: Mapping[str, Any] | None = None,
    config_text: str | None = None,
    tables: Mapping[str, Mapping[str, Any] | Sequence[tuple[str, Any]]] | None = None,
    notes: str | None = None,
    filename: str = "report.html",
) -> Path:
    """Write the self-contained ``report.html`` of an output folder.

    Parameters
    ----------
    folder : path-like
        The output folder (its ``*.png``, ``*.gif``, ``summary.json`` and ``config.toml`` are used).
    title : str, optional
    system : System, optional
        The plant, for the equations of motion.
    summary : mapping, optional
        Used instead of ``summary.json``.
    config_text : str, optional
        Used instead of ``config.toml``.
    tables : mapping, optional
        Extra tables: name -> mapping (flattened) or ``(key, value)`` rows.
    notes : str, optional
        A paragraph shown first.
    filename : str

    Returns
    -------
    Path
        The written file.

    Examples
    --------
    >>> import tempfile
    >>> path = write_report(tempfile.mkdtemp(), summary={"case": "demo", "timings_s": {"total": 1.0}})
    >>> path.name
    'report.html'
    """
    text = render_report(
        folder, title=title, system=system, summary=summary, config_text=config_text, tables=tables, notes=notes
    )
    out = Path(folder) / filename
    out.write_text(text, encoding="utf-8")
    return out
