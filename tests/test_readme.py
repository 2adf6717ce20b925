"""The README's examples run as written: its Python blocks, and its TOML block loads and builds a case."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("index", range(len(_blocks("python"))))
def test_python_examples_run(index, capsys):
    namespace: dict = {}
    exec(compile(_blocks("python")[index], f"README.md python block {index}", "exec"), namespace)
    if "run" in namespace:  # the API walk-through ends with a successful closed loop
        assert namespace["run"].success


def test_toml_example_builds_its_case():
    from swingup.io import load_config

    (text,) = _blocks("toml")
    case = load_config(text).to_case()
    assert case.problem.T == 2.0 and case.track == pytest.approx(0.52) and case.reference == "paper"
