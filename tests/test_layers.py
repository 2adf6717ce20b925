"""The layers point down only: a module imports from its own layer or lower ones (docs/architecture.md).

``errors, _util, codegen -> models -> trajectory -> lqr -> control -> simulation -> pipeline ->
{tuning, analysis} -> {io, viz, rig} -> cli``. Every ``import`` of the package is read from the source
(also those inside functions), so a lazy import that reaches up is found too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "swingup"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "_version", "_util", "codegen"),
    ("models",),
    ("trajectory",),
    ("lqr",),
    ("control",),
    ("simulation",),
    ("pipeline",),
    ("tuning", "analysis"),
    ("io", "viz", "rig", "interop"),
    ("cli",),
)
RANK = {name: i for i, group in enumerate(LAYERS) for name in group}

KNOWN: set[tuple[str, str]] = set()
"""Upward imports still to be removed (module, imported module): none."""


def _module_name(path: Path, root: Path) -> tuple[str, str]:
    """The dotted name of a source file of the package in ``root`` and the package its relative imports start from."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        name = ".".join(parts[:-1])
        return name, name
    name = ".".join(parts)
    return name, name.rsplit(".", 1)[0]


def _imports(path: Path, root: Path = SRC) -> list[tuple[str, int]]:
    """``(imported module, line)`` of every import of the package in a file."""
    _, package = _module_name(path, root)
    out: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if node.module is None:  # from . import name: each name may be a module
                out += [(f"{target}.{a.name}", node.lineno) for a in node.names]
            else:
                out.append((target, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
    return [(t, line) for t, line in out if t == "swingup" or t.startswith("swingup.")]


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in RANK else None


def upward_imports(root: Path = SRC) -> list[tuple[str, str, int]]:
    """``(module, imported module, line)`` of every import that reaches a higher layer."""
    found = []
    for path in sorted(root.rglob("*.py")):
        module, _ = _module_name(path, root)
        own = _layer(module)
        if own is None:
            continue
        for target, line in _imports(path, root):
            other = _layer(target)
            if other is not None and RANK[other] > RANK[own]:
                found.append((module, target, line))
    return found


def test_every_subpackage_has_a_layer():
    top = {p.name if p.is_dir() else p.stem for p in SRC.iterdir() if not p.name.startswith("__") and p.name != "py.typed"}
    assert top - set(RANK) == set()


def test_no_module_imports_from_a_higher_layer():
    bad = [f"{m} imports {t} (line {line})" for m, t, line in upward_imports() if (m, t) not in KNOWN]
    assert bad == []


def test_the_checker_finds_an_upward_import(tmp_path):
    pkg = tmp_path / "swingup"
    (pkg / "pipeline").mkdir(parents=True)
    (pkg / "pipeline" / "__init__.py").write_text("def f():\n    from ..viz import save_figures\n")
    (pkg / "models.py").write_text("from .errors import ShapeError\nimport swingup.cli\n")
    assert upward_imports(pkg) == [("swingup.models", "swingup.cli", 2), ("swingup.pipeline", "swingup.viz", 2)]


@pytest.mark.parametrize("module", ["swingup.pipeline", "swingup.pipeline.core", "swingup.pipeline.apparatus"])
def test_the_pipeline_neither_plots_nor_writes(module):
    path = SRC.joinpath(*module.split(".")[1:])
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    targets = {t for t, _ in _imports(path)}
    assert not {t for t in targets if _layer(t) in ("io", "viz", "cli")}
    assert "matplotlib" not in path.read_text(encoding="utf-8")


def _import_time_imports(path: Path, root: Path = SRC) -> set[str]:
    """The package modules ``path`` imports when it is imported: the statements of its module body
    (not those inside functions, which run later, nor those under ``if TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    lines = set()
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            lines.add(node.lineno)
        elif isinstance(node, ast.Try):
            lines |= {n.lineno for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return {t for t, line in _imports(path, root) if line in lines}


def test_no_import_cycle_between_modules():
    """Tarjan's strongly connected components of the graph of what each module imports when it is
    imported: none larger than one module, except a package with its own modules (its ``__init__``
    re-exports them). Imports inside functions must still point down (the test above)."""
    graph: dict[str, set[str]] = {}
    for path in sorted(SRC.rglob("*.py")):
        name, _ = _module_name(path, SRC)
        graph[name] = {t for t in _import_time_imports(path) if t != name}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = [c for c in components if not all(m == min(c, key=len) or m.startswith(min(c, key=len) + ".") for m in c)]
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_check_finds_a_cycle(tmp_path):
    pkg = tmp_path / "swingup"
    (pkg / "models").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "models" / "__init__.py").write_text("")
    (pkg / "models" / "a.py").write_text("from .b import x\n")
    (pkg / "models" / "b.py").write_text("from .a import y\n")
    graph = {_module_name(p, pkg)[0]: _import_time_imports(p, pkg) for p in pkg.rglob("*.py")}
    assert "swingup.models.b" in graph["swingup.models.a"] and "swingup.models.a" in graph["swingup.models.b"]
