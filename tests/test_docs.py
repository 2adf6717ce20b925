"""The documentation site's sources (``mkdocs.yml``, ``docs/``, ``tools/docs_hooks.py``) hold together
without building it: every page in the navigation exists and every page is in it, the API reference
covers the public modules and only them, the tutorials are committed without outputs (the build
executes them), and the build hooks typeset equations, fill in the command-line help and turn the
docstrings' Sphinx roles into references. ``make docs`` builds the site itself (MkDocs, strict)."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest
from tests.test_public_api import PUBLIC

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "tools" / "docs_hooks.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


hooks = _hooks()


def _nav() -> list[str]:
    text = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    section = text.split("\nnav:\n", 1)[1]
    return re.findall(r"^\s+- (?:[^:\n]+: )?(\S+\.(?:md|ipynb))\s*$", section, re.M)


def test_every_page_is_in_the_navigation_and_exists():
    nav = _nav()
    assert len(nav) == len(set(nav))
    assert [p for p in nav if not (DOCS / p).is_file()] == []
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*") if p.suffix in (".md", ".ipynb"))
    assert sorted(nav) == pages


def test_the_reference_documents_exactly_the_public_modules():
    documented = []
    for page in sorted((DOCS / "reference").glob("*.md")):
        documented += re.findall(r"^::: (\S+)\s*$", page.read_text(encoding="utf-8"), re.M)
    assert sorted(documented) == sorted(PUBLIC)


TUTORIALS = sorted((DOCS / "tutorials").glob("*.ipynb"))


def test_there_are_the_six_tutorials():
    assert [p.stem for p in TUTORIALS] == [
        "01_paper_case", "02_own_plant", "03_tuning", "04_apparatus", "05_export", "06_rig",
    ]


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_a_tutorial_is_committed_clean(path: Path):
    book = json.loads(path.read_text(encoding="utf-8"))
    assert book["nbformat"] == 4
    assert book["metadata"]["kernelspec"]["name"] == "python3"
    cells = book["cells"]
    assert cells[0]["cell_type"] == "markdown" and "".join(cells[0]["source"]).startswith("# ")
    code = [c for c in cells if c["cell_type"] == "code"]
    assert len(code) >= 3
    # the build executes them: what is committed has no outputs that could be out of date
    assert [c["outputs"] for c in code if c["outputs"]] == []
    assert [c["execution_count"] for c in code if c["execution_count"] is not None] == []


def test_the_tutorials_import_public_names_from_public_modules():
    imports = set()
    for path in TUTORIALS:
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            if cell["cell_type"] == "code":
                imports |= set(re.findall(r"^from (swingup\S*) import", "".join(cell["source"]), re.M))
    assert imports and imports <= set(PUBLIC)


def test_display_equations_are_typeset_with_their_number():
    out = hooks.render_math("Before\n\n$$\nP(t_f) = S \\tag{10}\n$$\n\nafter.\n")
    assert '<div class="equation">' in out and '<span class="eqno">(10)</span>' in out
    [src] = re.findall(r'src="data:image/svg\+xml;base64,([^"]+)"', out)
    assert src and "$$" not in out and out.startswith("Before") and out.rstrip().endswith("after.")


def test_inline_math_is_typeset_and_code_is_left_alone():
    text = "the gain \\(K(t)\\) and `\\(not math\\)`\n\n```\n$$\nx\n$$\n```\n"
    out = hooks.render_math(text)
    assert out.count('class="math-inline"') == 1
    assert "`\\(not math\\)`" in out and "```\n$$\nx\n$$\n```" in out


def test_an_equation_mathtext_cannot_typeset_fails_the_build():
    with pytest.raises(hooks.PluginError, match="method.md"):
        hooks.render_math("$$\n\\frac{1}{\n$$\n", "method.md")


def test_the_command_line_page_is_the_parser_s_help():
    page = hooks.on_page_markdown("<!-- swingup-help run -->", None, None, None)
    assert page.startswith("```text\nusage: swingup run") and "--format" in page
    assert "usage: swingup" in hooks.help_text("")
    with pytest.raises(hooks.PluginError, match="no subcommand 'fly'"):
        hooks.help_text("fly")


def test_sphinx_roles_become_references_or_code():
    html = "a :class:<code>~swingup.pipeline.Design</code> from :func:<code>design</code>"
    linked = hooks.link_roles(html)
    assert linked == (
        'a <autoref identifier="swingup.pipeline.Design" optional><code>Design</code></autoref> '
        'from <autoref identifier="design" optional><code>design</code></autoref>'
    )
    assert hooks.plain_roles(html) == "a <code>Design</code> from <code>design</code>"
    assert hooks.plain_roles("no role: <code>x</code>") == "no role: <code>x</code>"


def test_a_tutorial_page_links_its_notebook():
    class Page:
        class file:  # noqa: N801 - the shape of MkDocs' page.file
            src_path = "tutorials/03_tuning.ipynb"

    out = hooks.on_page_content("<h1>Tuning</h1>", Page(), None, None)
    assert out.startswith('<p class="notebook-download"><a href="03_tuning.ipynb" download>')
    Page.file.src_path = "method.md"
    assert hooks.on_page_content("<p>x</p>", Page(), None, None) == "<p>x</p>"
