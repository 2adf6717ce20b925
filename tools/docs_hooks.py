"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks``).

* **Equations, typeset offline.** ``$$ ... $$`` blocks (a ``\\tag{9}`` inside numbers one) and
  inline ``\\( ... \\)`` are typeset at build time with matplotlib's mathtext (as the HTML report
  does) into SVG embedded in the page: the site needs no script and no network to show them. An
  equation mathtext cannot typeset fails the build with the page and the equation.
* **The command line, from the parser.** ``<!-- swingup-help COMMAND -->`` is replaced by the output
  of ``swingup COMMAND --help`` (``<!-- swingup-help -->``: ``swingup --help``), so the page is the
  program's own text.
* **Cross-references in the docstrings.** The docstrings use Sphinx's roles (``:class:`~swingup.Design```,
  ``:func:`design```); in the API reference they become links to the object's entry where the site
  has one (``~`` shows the last part of the name only), and code otherwise.
"""

from __future__ import annotations

import base64
import functools
import html
import io
import os
import re
from typing import Any

try:
    from mkdocs.exceptions import PluginError
except ImportError:  # checked without MkDocs too (tests/test_docs.py)

    class PluginError(Exception):  # type: ignore[no-redef]
        """An error that stops the build."""

_FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.M | re.S)
_INLINE_CODE = re.compile(r"`[^`\n]+`")
_DISPLAY = re.compile(r"^\$\$[ \t]*\n(.*?)\n\$\$[ \t]*$", re.M | re.S)
_INLINE = re.compile(r"\\\((.+?)\\\)")
_TAG = re.compile(r"\\tag\{([^}]*)\}")
_ROLE = re.compile(r":(?:py:)?(?:mod|class|func|meth|data|attr|exc|obj|const):<code>(~?)([^<]+)</code>")
_HELP = re.compile(r"<!--\s*swingup-help\s*([A-Za-z_-]*)\s*-->")

MATH_SIZE = 13.0  # pt, as the body text
MATH_DPI = 100.0  # SVG: 1 pt = 100/72 px, the size matplotlib writes


@functools.cache
def typeset(tex: str, size: float = MATH_SIZE) -> tuple[str, float, float, float]:
    """One equation as SVG text (mathtext, Computer Modern), with its width, height and depth in px."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.mathtext import math_to_image

    buf = io.BytesIO()
    prop = FontProperties(size=size, math_fontfamily="cm")
    depth = math_to_image(f"${tex}$", buf, prop=prop, dpi=MATH_DPI, format="svg")
    svg = buf.getvalue().decode("utf-8")
    m = re.search(r'<svg[^>]*width="([\d.]+)pt"[^>]*height="([\d.]+)pt"', svg, re.S)
    if not m:
        raise ValueError("mathtext wrote no SVG size")
    scale = MATH_DPI / 72.0
    return svg, float(m.group(1)) * scale, float(m.group(2)) * scale, float(depth or 0.0) * scale


def _img(tex: str, cls: str) -> str:
    svg, w, h, depth = typeset(" ".join(tex.split()))
    uri = "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")
    alt = html.escape(" ".join(tex.split()), quote=True)
    style = f"width:{w:.1f}px;height:{h:.1f}px" + (f";vertical-align:-{depth:.1f}px" if cls == "math-inline" else "")
    return f'<img class="{cls}" alt="{alt}" title="{alt}" style="{style}" src="{uri}">'


def _protected(markdown: str) -> list[tuple[int, int]]:
    return [m.span() for m in _FENCE.finditer(markdown)] + [m.span() for m in _INLINE_CODE.finditer(markdown)]


def _outside(spans: list[tuple[int, int]], pos: int) -> bool:
    return not any(a <= pos < b for a, b in spans)


def render_math(markdown: str, where: str = "page") -> str:
    """``markdown`` with its display and inline equations replaced by typeset SVG images."""

    def display(m: re.Match[str]) -> str:
        if not _outside(spans, m.start()):
            return m.group(0)
        body = m.group(1)
        tag = _TAG.search(body)
        body = _TAG.sub("", body).strip()
        lines = [ln.strip() for ln in body.split("\\\\") if ln.strip()]
        try:
            imgs = "".join(_img(ln, "math-display") for ln in lines)
        except ValueError as exc:
            raise PluginError(f"{where}: mathtext cannot typeset the equation {body!r}: {exc}") from None
        number = f'<span class="eqno">({html.escape(tag.group(1))})</span>' if tag else ""
        return f'\n<div class="equation"><div class="lines">{imgs}</div>{number}</div>\n'

    spans = _protected(markdown)
    markdown = _DISPLAY.sub(display, markdown)

    def inline(m: re.Match[str]) -> str:
        if not _outside(spans, m.start()):
            return m.group(0)
        try:
            return _img(m.group(1), "math-inline")
        except ValueError as exc:
            raise PluginError(f"{where}: mathtext cannot typeset {m.group(1)!r}: {exc}") from None

    spans = _protected(markdown)
    return _INLINE.sub(inline, markdown)


def help_text(command: str) -> str:
    """``swingup COMMAND --help`` (``swingup --help`` for an empty command), 100 columns wide."""
    from swingup.cli import build_parser

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        parser = build_parser()
        if not command:
            return parser.format_help()
        sub = next(a for a in parser._actions if a.dest == "command")  # the subparsers action
        choices: dict[str, Any] = getattr(sub, "choices", {})
        if command not in choices:
            raise PluginError(f"swingup-help: no subcommand {command!r} (valid: {', '.join(choices)})")
        return choices[command].format_help()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """Typeset the equations and fill in the command-line help of a page."""
    where = getattr(getattr(page, "file", None), "src_path", "page")
    markdown = _HELP.sub(lambda m: "```text\n" + help_text(m.group(1)).rstrip() + "\n```", markdown)
    return render_math(markdown, where)


def link_roles(content: str) -> str:
    """The page's HTML with the Sphinx roles of its docstrings turned into cross-references.

    ``:class:<code>~a.b.C</code>`` (a role as Markdown renders it) becomes a reference to ``a.b.C``
    titled ``C``; a name the site does not document stays plain code (the reference is optional).
    """

    def ref(m: re.Match[str]) -> str:
        target, title = _role_target(m)
        return f'<autoref identifier="{html.escape(target, quote=True)}" optional><code>{title}</code></autoref>'

    return _ROLE.sub(ref, content)


def _role_target(m: re.Match[str]) -> tuple[str, str]:
    target = m.group(2).strip()
    return target.rstrip("()"), (target.rsplit(".", 1)[-1] if m.group(1) else target)


def plain_roles(output: str) -> str:
    """What :func:`link_roles` could not reach (text the handler adds after the page's content is
    built): the role's name dropped, the code kept."""
    return _ROLE.sub(lambda m: f"<code>{_role_target(m)[1]}</code>", output)


def download_link(src_path: str) -> str:
    """The link to a tutorial's notebook, copied next to its page (``use_directory_urls: false``)."""
    name = html.escape(src_path.rsplit("/", 1)[-1], quote=True)
    return f'<p class="notebook-download"><a href="{name}" download>Download this notebook ({name})</a> and run it yourself.</p>\n'


def on_page_content(html_text: str, page: Any, config: Any, files: Any) -> str:
    """Cross-references for the Sphinx roles of the docstrings (:func:`link_roles`); a tutorial's
    page starts with the link to its notebook."""
    src = str(getattr(getattr(page, "file", None), "src_path", ""))
    head = download_link(src) if src.endswith(".ipynb") else ""
    return head + link_roles(html_text)


def on_post_page(output: str, page: Any, config: Any) -> str:
    """No Sphinx role left in the page (:func:`plain_roles`)."""
    return plain_roles(output)
