"""A self-contained HTML report of an output folder (``report.html``).

:func:`write_report` collects what a run left in its folder and writes one HTML file that opens
offline in any browser: no script, no stylesheet or font from the network, every image inline.

* **verdict** first: success (or the success rate with its Wilson interval), the errors, costs and
  timings a user checks first (:mod:`swingup.viz.verdict`);
* **figures** in the paper's order (Figs. 7/8, 9, 10, then the others): SVG and PNG embedded as
  base64 data URIs, a figure written only as PDF linked;
* **animation**: every ``*.gif`` (the closed-loop animation), embedded the same way;
* **results**: the command's result tables with units (:mod:`swingup.viz.report_tables`), plus
  tables given by the caller;
* **states and inputs**: what each state and input of the plant is, as it declares it
  (:class:`~swingup.models.StateInfo`, :class:`~swingup.models.InputInfo`): its symbol typeset with
  mathtext, kind, unit, label and, for a rate, the state it is the rate of;
* **equations**: the model's equations of motion, one equation per image, typeset offline with
  matplotlib's mathtext from :func:`swingup.models.symbolic_twin.equation_lines` and embedded as base64 PNG;
  the LaTeX source (:func:`swingup.models.symbolic_twin.equations_latex`) in a collapsible block and the
  parameter values in a table. An equation mathtext cannot typeset is shown as text. A plant outside
  the cart-pendulum family gets its right-hand side printed from the CasADi expression instead;
* **details**: every entry of ``summary.json`` (nested entries flattened to dotted keys), folded;
* **configuration**: ``config.toml`` verbatim (or the ``config`` entry of ``summary.json``).

The file names it looks for are those written by ``swingup run``, ``tune``, ``robust`` and
``realtime``; any of them may be missing.
"""

from __future__ import annotations

import base64
import datetime as _dt
import functools
import html
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._util.files import atomic_write_text
from .._util.outputs import ensure_dir, read_json_file
from ..errors import ConfigError, SwingupError
from ..models.system import System
from .report_tables import result_tables
from .verdict import Verdict, format_seconds, verdict_of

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
details { margin: 0.5rem 0 1rem 0; }
summary { cursor: pointer; color: #444; }
.equations { margin: 0.5rem 0 1rem 0; }
img.equation { display: block; margin: 0.35rem 0 0.55rem 0; max-width: 100%; height: auto; }
img.symbol { vertical-align: middle; }
pre.equation-text { margin: 0.35rem 0; }
.ok { color: #137333; font-weight: 600; }
.fail { color: #b3261e; font-weight: 600; }
section.verdict { border: 1px solid #ccd; border-left: 0.5rem solid #5b6b8c; border-radius: 6px; padding: 0.6rem 1rem;
                  margin: 1rem 0; background: #f6f7fb; }
section.verdict.passed { border-left-color: #137333; background: #f1f8f3; }
section.verdict.failed { border-left-color: #b3261e; background: #fcf1f0; }
section.verdict.passed p.headline { color: #137333; }
section.verdict.failed p.headline { color: #b3261e; }
section.verdict p.headline { font-size: 1.15rem; font-weight: 600; margin: 0.2rem 0 0.6rem 0; }
section.verdict .panels { display: flex; flex-wrap: wrap; gap: 1.5rem; align-items: flex-start; }
section.verdict table { margin: 0; background: #fff; }
section.verdict th { font-weight: normal; color: #444; }
section.verdict caption { text-align: left; color: #555; font-size: 0.85rem; }
table.result th { vertical-align: bottom; }
span.unit { color: #666; font-weight: normal; font-size: 0.8rem; }
figure.file p.pdf { border: 1px dashed #bbb; padding: 1rem; background: #fafafa; }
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


_MATH_SIZE = 13.0  # font size of the typeset equations (pt)
_MATH_DPI = 200
_MATH_OVERSAMPLE = 2  # the images are shown at half their pixel size: sharp on high-density screens
_MATH_COLOR = (29, 29, 31)
_MATH_FONTSET = "cm"  # Computer Modern, as in a LaTeX document
_SPEED_LOOP_LINES = (
    r"u = \dfrac{v_{\mathrm{sp}} - \dot{x}}{\tau}",
    r"\dot{v}_{\mathrm{sp}} = u_{\mathrm{sp}}",
)
_SPEED_LOOP_LATEX = (
    "% With the rig's speed loop: the cart acceleration u follows the set-point v_sp, the integral of the input.\n"
    "\\begin{equation}\n"
    "  u = \\frac{v_{\\mathrm{sp}} - \\dot{x}}{\\tau}, \\qquad \\dot{v}_{\\mathrm{sp}} = u_{\\mathrm{sp}}\n"
    "\\end{equation}\n"
)


@functools.lru_cache(maxsize=1)
def _math_parser() -> Any:
    """One mathtext parser for all equations (it caches the parsed expressions)."""
    from matplotlib.mathtext import MathTextParser

    return MathTextParser("agg")


def _math_png(equation: str, *, size: float = _MATH_SIZE, dpi: int = _MATH_DPI) -> tuple[bytes, int, int]:
    """Typeset one equation with matplotlib's mathtext into a transparent PNG.

    Parameters
    ----------
    equation : str
        Mathtext without the ``$`` delimiters; lines separated by ``"\\n"`` are stacked.
    size : float
        Font size (pt).
    dpi : int
        Resolution of the image.

    Returns
    -------
    bytes, int, int
        The PNG and its width and height in pixels.

    Raises
    ------
    ValueError
        If mathtext cannot parse a line.
    """
    import io

    from matplotlib.font_manager import FontProperties
    from PIL import Image

    parser = _math_parser()
    prop = FontProperties(size=size, math_fontfamily=_MATH_FONTSET)
    rows = []
    for line in equation.split("\n"):
        if not line.strip():
            continue
        parsed = parser.parse(f"${line}$", dpi=dpi, prop=prop)
        rows.append(np.asarray(parsed.image, dtype=np.uint8))
    if not rows:
        raise ValueError("empty equation")
    px = size * dpi / 72.0
    pad, gap = round(0.15 * px), round(0.3 * px)
    width = max(r.shape[1] for r in rows) + 2 * pad
    height = sum(r.shape[0] for r in rows) + gap * (len(rows) - 1) + 2 * pad
    alpha = np.zeros((height, width), dtype=np.uint8)
    y = pad
    for r in rows:
        alpha[y : y + r.shape[0], pad : pad + r.shape[1]] = r
        y += r.shape[0] + gap
    rgba = np.empty((height, width, 4), dtype=np.uint8)
    rgba[..., :3] = _MATH_COLOR
    rgba[..., 3] = alpha
    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="PNG")
    return buf.getvalue(), width, height


def _equation_html(equation: str) -> str:
    """An ``<img>`` of the typeset equation, or the equation as text when mathtext fails on it."""
    try:
        png, width, height = _math_png(equation)
    except Exception:  # noqa: BLE001 - any failure of the typesetting shows the source instead
        return f'<pre class="equation-text">{html.escape(equation)}</pre>'
    uri = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    alt = html.escape(" ".join(equation.split()), quote=True)
    return (
        f'<img class="equation" alt="{alt}" title="{alt}" width="{-(-width // _MATH_OVERSAMPLE)}" '
        f'height="{-(-height // _MATH_OVERSAMPLE)}" src="{uri}">'
    )


def _symbol_html(math: str, name: str) -> str:
    """An ``<img>`` of a declared symbol (TeX math), or the name as code when mathtext cannot typeset it."""
    try:
        png, width, height = _math_png(math, size=_MATH_SIZE * 0.85)
    except Exception:  # noqa: BLE001 - any failure of the typesetting shows the name instead
        return f"<code>{html.escape(name)}</code>"
    uri = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    alt = html.escape(math, quote=True)
    return (
        f'<img class="symbol" alt="{alt}" title="{alt}" width="{-(-width // _MATH_OVERSAMPLE)}" '
        f'height="{-(-height // _MATH_OVERSAMPLE)}" src="{uri}">'
    )


def _states_table(system: System) -> str:
    """What each state and input is, as the plant declares it: name, symbol, kind, unit, label, rate of."""

    def row(cells: Sequence[str]) -> str:
        return "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>"

    def head(cells: Sequence[str]) -> str:
        return "<thead><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr></thead>"

    esc = html.escape
    states = "".join(
        row([esc(st.name), _symbol_html(st.symbol, st.name), esc(st.kind), esc(st.unit or "-"), esc(st.label), esc(st.rate_of or "-")])
        for st in system.states
    )
    inputs = "".join(
        row([esc(inp.name), _symbol_html(inp.symbol, inp.name), esc(inp.unit or "-"), esc(inp.label)]) for inp in system.inputs
    )
    return (
        f'<table class="states">{head(("state", "symbol", "kind", "unit", "label", "rate of"))}<tbody>{states}</tbody></table>'
        f'<table class="inputs">{head(("input", "symbol", "unit", "label"))}<tbody>{inputs}</tbody></table>'
    )


def _params_table(system: System) -> str:
    rows = [(k, float(v)) for k, v in system.params.items()]
    return "<h3>Parameters</h3>" + _table(rows, ("parameter", "value")) if rows else ""


def _named_rhs(system: System) -> Any:
    """``system.f_expr`` written in symbols named after the states, inputs and parameters."""
    import casadi as ca

    old = [system.x_sym, system.u_sym, system.p_sym]
    new = [ca.vertcat(*(ca.SX.sym(n) for n in names)) for names in (system.state_names, system.input_names, system.param_names)]
    keep = [k for k in range(3) if old[k].numel() > 0 and old[k].shape == new[k].shape]
    return ca.substitute([system.f_expr], [old[k] for k in keep], [new[k] for k in keep])[0]


def _rhs_text(system: System) -> str:
    """The right-hand side printed from the CasADi expression, one line per state."""
    try:
        f = _named_rhs(system)
    except Exception:  # noqa: BLE001 - print the expression as stored when the renaming fails
        f = system.f_expr
    lines = [
        f"state      ({', '.join(system.state_names)})",
        f"input      ({', '.join(system.input_names)})",
        f"parameters ({', '.join(system.param_names)})",
        "",
    ]
    lines += [f"d{name}/dt = {f[i]}" for i, name in enumerate(system.state_names)]
    return "\n".join(lines)


def _equations(system: System | None) -> str | None:
    """The body of the "Model equations" section (``None`` without a system)."""
    if system is None:
        return None
    try:
        from ..models.actuator import base_model, is_speed_loop_model
        from ..models.symbolic_twin import equation_lines, equations_latex

        speed_loop = is_speed_loop_model(system)
        base = base_model(system) if speed_loop else system
        lines = equation_lines(base)
        latex = equations_latex(base)
        n = int(base.info["n_links"])
    except (SwingupError, ImportError, KeyError, ValueError, TypeError):
        return (
            '<p class="fallback">This plant is not a member of the cart-pendulum family, so its equations are '
            "not typeset: the right-hand side <code>dx/dt = f(x, u, p)</code> below is printed from the "
            "CasADi expression.</p>"
            f'<pre class="rhs">{html.escape(_rhs_text(system))}</pre>' + _params_table(system)
        )
    intro = (
        f"Equations of motion of {html.escape(repr(base.name))}: {n}-link pendulum on a cart driven by its "
        "acceleration <i>u</i>; absolute link angles from the upright vertical, joint damping on the relative rates."
    )
    if n > 1:
        intro += " The mass matrix <i>M</i> is symmetric (<i>M</i><sub>ji</sub> = <i>M</i><sub>ij</sub>)."
    parts = [f"<p>{intro}</p>", '<div class="equations">', *(_equation_html(e) for e in lines), "</div>"]
    if speed_loop:
        parts += [
            (
                "<p>With the rig's speed loop, the cart acceleration <i>u</i> follows the speed set-point "
                "<i>v</i><sub>sp</sub> (time constant &tau;), the integral of the model's input "
                "<i>u</i><sub>sp</sub>:</p>"
            ),
            '<div class="equations">',
            *(_equation_html(e) for e in _SPEED_LOOP_LINES),
            "</div>",
        ]
        latex += _SPEED_LOOP_LATEX
    parts.append(_params_table(system))
    parts.append(
        "<details><summary>LaTeX source (needs <code>amsmath</code>)</summary>"
        f'<pre class="latex">{html.escape(latex)}</pre></details>'
    )
    return "".join(parts)


FIGURE_CAPTIONS: dict[str, str] = {
    "fig7_8_reference": "Figs. 7 and 8: the reference states and control",
    "fig9_open_vs_closed": "Fig. 9: open loop (feed-forward alone) vs closed loop",
    "fig10_tracking": "Fig. 10: reference vs simulated angles and control, and the tracking errors",
    "gains": "The gains K(t) of the time-varying LQR, with K_inf",
    "apparatus": "On the apparatus: what the controller saw next to the true state",
    "convergence": "The weight search: best J against evaluations",
    "envelope": "The angles over all runs (bands) and the worst runs",
    "distributions": "Final errors and track use over the runs",
    "realtime_states": "The real-time run: measured states and command against the reference",
    "realtime_timing": "The real-time loop: period, round trip and compute time",
    "swingup": "The closed-loop swing-up",
}
"""Captions of the figures the commands write, by file stem (other figures are captioned by their stem)."""

_SHOWN = (".svg", ".png")  # the figure formats an <img> shows, in the order preferred
_FIG_NUMBER = re.compile(r"^fig(\d+)")


def _caption(stem: str) -> str:
    if stem in FIGURE_CAPTIONS:
        return FIGURE_CAPTIONS[stem]
    m = re.fullmatch(r"(worst|run)_(\d+)", stem)
    if m:
        return f"{'A worst run' if m.group(1) == 'worst' else 'Run'} {m.group(2)}, replayed: what the controller saw next to the true state"
    return stem.replace("_", " ")


def figure_order(paths: Sequence[Path]) -> list[list[Path]]:
    """The figures grouped by file stem (the formats of one figure together) in the paper's order:
    its Figs. 7/8, 9 and 10 by number, then the others in the order given (the order a run wrote them)."""
    groups: dict[str, list[Path]] = {}
    for p in paths:
        groups.setdefault(p.stem, []).append(p)
    stems = list(groups)

    def key(stem: str) -> tuple[int, int, int]:
        m = _FIG_NUMBER.match(stem)
        return (0, int(m.group(1)), stems.index(stem)) if m else (1, 0, stems.index(stem))

    return [groups[s] for s in sorted(stems, key=key)]


def _figure_html(group: Sequence[Path]) -> str:
    """One figure: the first browser-shown format (SVG, else PNG) inline; a PDF-only figure as a link."""
    by_suffix = {p.suffix.lower(): p for p in group}
    stem = group[0].stem
    names = ", ".join(html.escape(p.name) for p in group)
    shown = next((by_suffix[s] for s in _SHOWN if s in by_suffix), None)
    caption = f"{html.escape(_caption(stem))} ({names})"
    if shown is None:  # PDF only: browsers do not show a PDF in an image
        links = " ".join(f'<a href="{html.escape(p.name, quote=True)}">{html.escape(p.name)}</a>' for p in group)
        return (
            f'<figure class="file"><p class="pdf">Written as PDF, next to this report: {links}. '
            "Add png or svg to <code>--format</code> (<code>--format pdf,png</code>) to see it here.</p>"
            f"<figcaption>{caption}</figcaption></figure>"
        )
    return f'<figure><img class="figure" alt="{html.escape(shown.name, quote=True)}" src="{_data_uri(shown)}"><figcaption>{caption}</figcaption></figure>'


def _verdict_html(v: Verdict) -> str:
    state = "neutral" if v.success is None else ("passed" if v.success else "failed")
    facts = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(t)}</td></tr>" for k, t in v.facts)
    timings = "".join(f"<tr><th>{html.escape(k)}</th><td class=\"num\">{html.escape(format_seconds(t))}</td></tr>" for k, t in v.timings)
    parts = [f'<p class="headline">{html.escape(v.headline)}</p>', '<div class="panels">']
    if facts:
        parts.append(f'<table class="facts"><tbody>{facts}</tbody></table>')
    if timings:
        parts.append(f'<table class="timings"><caption>wall time, measured</caption><tbody>{timings}</tbody></table>')
    parts.append("</div>")
    return f'<section id="verdict" class="verdict {state}">{"".join(parts)}</section>'


def render_report(
    folder: str | os.PathLike[str],
    *,
    title: str | None = None,
    system: System | None = None,
    summary: Mapping[str, Any] | None = None,
    config_text: str | None = None,
    tables: Mapping[str, Mapping[str, Any] | Sequence[tuple[str, Any]]] | None = None,
    notes: str | None = None,
    images: Sequence[str | os.PathLike[str]] | None = None,
    verdict: Verdict | None = None,
) -> str:
    """The HTML text of the report of ``folder`` (see :func:`write_report`)."""
    root = Path(folder)
    if not root.is_dir():
        raise ConfigError(f"report folder {str(root)!r} does not exist")
    if summary is None:
        sp = root / "summary.json"
        if sp.is_file():
            try:
                summary = read_json_file(sp)
            except (OSError, ValueError):
                summary = None
            if not isinstance(summary, dict):
                summary = None
    summary = dict(summary or {})
    if config_text is None:
        cp = root / "config.toml"
        if cp.is_file():
            config_text = cp.read_text(encoding="utf-8")
        elif "config" in summary:
            config_text = json.dumps(summary["config"], indent=2)
    title = title or f"swingup report: {summary.get('case', root.name)}"
    if images is None:
        found = sorted(p for p in root.glob("*") if p.suffix.lower() in (*_SHOWN, ".pdf", ".gif") and p.is_file())
    else:  # only what the run wrote: a folder reused by several runs may hold older figures
        found = [p if p.is_absolute() else root / p for p in map(Path, images)]
        missing = [str(p) for p in found if not p.is_file()]
        if missing:
            raise ConfigError(f"report images not found: {', '.join(missing)}")
    figures = figure_order([p for p in found if p.suffix.lower() != ".gif"])
    gifs = [p for p in found if p.suffix.lower() == ".gif"]
    eq = _equations(system)

    sections: list[tuple[str, str, str]] = []  # id, heading, body
    if notes:
        sections.append(("notes", "Notes", f"<p>{html.escape(notes)}</p>"))
    if figures:
        sections.append(("figures", "Figures", "".join(_figure_html(g) for g in figures)))
    if gifs:
        anim = "".join(
            f'<figure><img class="animation" alt="{html.escape(p.name)}" src="{_data_uri(p)}">'
            f"<figcaption>{html.escape(_caption(p.stem))} ({html.escape(p.name)})</figcaption></figure>"
            for p in gifs
        )
        sections.append(("animation", "Animation", anim))
    results = result_tables(summary, system)
    extra = [(str(name), _table(flatten(block) if isinstance(block, Mapping) else list(block))) for name, block in (tables or {}).items()]
    if results or extra:
        sections.append(("results", "Results", "".join(f"<h3>{html.escape(h)}</h3>{t}" for h, t in [*results, *extra])))
    if system is not None:
        sections.append(("states", "States and inputs", _states_table(system)))
    if eq:
        sections.append(("equations", "Model equations", eq))
    detail_parts = []
    if isinstance(summary.get("timings_s"), Mapping):
        rows = [(k, float(v)) for k, v in summary["timings_s"].items() if isinstance(v, (int, float))]
        detail_parts.append("<h3>Timings (wall time, s)</h3>" + _table(rows, ("stage", "seconds")))
    for key, block in summary.items():
        if key in ("timings_s", "config", "versions", "files") or not isinstance(block, Mapping):
            continue
        detail_parts.append(f"<h3>{html.escape(str(key))}</h3>" + _table(flatten(block)))
    if detail_parts:
        sections.append(("details", "Details", "<details><summary>every entry of the summary</summary>" + "".join(detail_parts) + "</details>"))
    if config_text:
        sections.append(("configuration", "Configuration", f"<pre>{html.escape(config_text)}</pre>"))
    other = {k: summary[k] for k in ("files", "versions") if isinstance(summary.get(k), Mapping)}
    if other:
        sections.append(("files", "Files and versions", "".join(f"<h3>{html.escape(k)}</h3>" + _table(flatten(v)) for k, v in other.items())))

    panel = _verdict_html(verdict if verdict is not None else verdict_of(summary, system))
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    nav = "".join(f'<a href="#{sid}">{html.escape(head)}</a>' for sid, head, _ in sections)
    body = "".join(f'<section id="{sid}"><h2>{html.escape(head)}</h2>{content}</section>' for sid, head, content in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{panel}<p class=\"meta\">Folder {html.escape(str(root))} &middot; written {stamp}</p>"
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
    images: Sequence[str | os.PathLike[str]] | None = None,
    verdict: Verdict | None = None,
    filename: str = "report.html",
) -> Path:
    """Write the self-contained ``report.html`` of an output folder.

    The report opens with the verdict (:func:`swingup.viz.verdict.verdict_of`: success, or the
    success rate with its interval; the errors and costs a user checks first; the measured wall
    times), then the figures in the paper's order (its Figs. 7/8, 9 and 10, then the others), the
    result tables with units, what each state and input is, the model's equations, every entry of
    the summary (folded), the configuration, and the files and versions.

    Parameters
    ----------
    folder : path-like
        The output folder (its figures, ``*.gif``, ``summary.json`` and ``config.toml`` are used;
        created if missing). The report is written to a temporary name in it and renamed.
    title : str, optional
    system : System, optional
        The plant, for its states and inputs (as it declares them), their units in the tables and
        its equations of motion.
    summary : mapping, optional
        Used instead of ``summary.json`` (the commands pass theirs: they write ``summary.json`` last).
    config_text : str, optional
        Used instead of ``config.toml``.
    tables : mapping, optional
        Extra tables: name -> mapping (flattened) or ``(key, value)`` rows.
    notes : str, optional
        A paragraph shown after the verdict.
    images : sequence of path-like, optional
        The figures (PNG, SVG, PDF; the formats of one figure are shown as one) and animations
        (GIF) to embed (names in ``folder`` or paths). Default: every such file in the folder; the
        commands pass what their run wrote, so that figures left in a reused folder by an earlier
        run never appear in this run's report. An SVG or PNG is shown inline; a figure written only
        as PDF is linked.
    verdict : Verdict, optional
        The panel the report opens with; default :func:`~swingup.viz.verdict.verdict_of` of the summary.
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
    ensure_dir(folder, what="report folder")
    text = render_report(
        folder, title=title, system=system, summary=summary, config_text=config_text, tables=tables, notes=notes, images=images, verdict=verdict
    )
    return atomic_write_text(Path(folder) / filename, text)
