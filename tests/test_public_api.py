"""The public surface is the curated one (docs/architecture.md, "The public API"): only ``swingup``,
``swingup.errors`` and the layer packages declare ``__all__``; every name they declare exists; the
table in the docs lists exactly those names; and the README, the docs, the examples, the benchmarks
and the tests import a public name from a public module, never through an implementation module."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "swingup"

PUBLIC = (
    "swingup",
    "swingup.errors",
    "swingup.models",
    "swingup.trajectory",
    "swingup.lqr",
    "swingup.control",
    "swingup.simulation",
    "swingup.simulation.apparatus",
    "swingup.pipeline",
    "swingup.tuning",
    "swingup.analysis",
    "swingup.io",
    "swingup.viz",
    "swingup.rig",
    "swingup.codegen",
    "swingup.interop",
)


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _declares_all(tree: ast.Module) -> bool:
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            return True
    return False


def test_only_the_public_modules_declare_all():
    declaring = {_module_name(p) for p in SRC.rglob("*.py") if _declares_all(ast.parse(p.read_text(encoding="utf-8")))}
    assert declaring == set(PUBLIC)


@pytest.mark.parametrize("module", PUBLIC)
def test_every_public_name_exists_once(module):
    mod = importlib.import_module(module)
    assert len(mod.__all__) == len(set(mod.__all__)), [n for n in mod.__all__ if mod.__all__.count(n) > 1]
    assert [n for n in mod.__all__ if not hasattr(mod, n)] == []


def _documented() -> dict[str, list[str]]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## The public API", 1)[1].split("\n## ", 1)[0]
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`swingup"):
            table[cells[0].strip("`")] = re.findall(r"`([^`]+)`", cells[2])
    return table


def test_the_docs_list_exactly_the_public_names():
    table = _documented()
    assert list(table) == list(PUBLIC)
    for module, names in table.items():
        assert names == list(importlib.import_module(module).__all__), module


def _public_objects() -> dict[int, str]:
    """``id(object) -> a public module`` of every public name (modules and plain values left out)."""
    out: dict[int, str] = {}
    for module in PUBLIC:
        mod = importlib.import_module(module)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if callable(obj) and not isinstance(obj, type(mod)):
                out.setdefault(id(obj), module)
    return out


def _python_of_markdown(text: str) -> str:
    blocks = re.findall(r"```(?:python|pycon)\n(.*?)```", text, re.S)
    return "\n".join(ln[4:] if ln.startswith((">>> ", "... ")) else ln for block in blocks for ln in block.splitlines())


def _imports(source: str) -> list[tuple[int, str, str]]:
    tree = ast.parse(source)
    return [
        (node.lineno, node.module, a.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("swingup")
        for a in node.names
    ]


def _sources() -> list[tuple[str, str]]:
    out = [(p.name, _python_of_markdown(p.read_text(encoding="utf-8"))) for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]]
    for folder in ("examples", "benchmarks", "tests"):
        out += [(f"{folder}/{p.name}", p.read_text(encoding="utf-8")) for p in sorted((ROOT / folder).glob("*.py"))]
    return out


def test_public_names_are_imported_from_public_modules():
    public = _public_objects()
    found = []
    for where, source in _sources():
        for line, module, name in _imports(source):
            if module in PUBLIC:
                continue
            obj = getattr(importlib.import_module(module), name, None)
            if obj is not None and id(obj) in public:
                found.append(f"{where}:{line}: from {module} import {name} (public in {public[id(obj)]})")
    assert found == []


def test_the_check_finds_a_public_name_imported_through_its_module():
    public = _public_objects()
    [(_, module, name)] = _imports("from swingup.io.tables import load_design\n")
    assert public[id(getattr(importlib.import_module(module), name))] == "swingup"
