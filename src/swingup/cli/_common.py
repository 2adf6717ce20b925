"""Helpers shared by the subcommands (internal)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

__all__ = ["json_safe", "images_in", "help_text", "load_experiment"]


def json_safe(value: Any) -> Any:
    """A JSON-ready copy: NaN and infinities become ``None``, NumPy scalars and arrays plain numbers
    and lists, paths strings, mapping keys strings."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            return json_safe(value.item())
        except (TypeError, ValueError):
            return json_safe(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def images_in(files: Any) -> list[str]:
    """The names of the PNG and GIF files among the values of a ``name -> path`` mapping (or a
    sequence of paths), all in the run's folder: what a run wrote, for :func:`swingup.report.write_report`."""
    values = files.values() if hasattr(files, "values") else files
    return [Path(v).name for v in values if isinstance(v, (str, Path)) and Path(v).suffix in (".png", ".gif")]


def help_text(doc: str | None) -> str | None:
    """A subcommand's ``--help`` description from its module docstring: everything after the first
    paragraph (the usage line), with the reStructuredText markup taken out; print it with
    ``argparse.RawDescriptionHelpFormatter`` so the lists keep their lines."""
    if not doc:
        return None
    body = doc.strip().split("\n\n", 1)
    text = body[1] if len(body) > 1 else body[0]
    text = re.sub(r":(?:func|class|meth|mod|data|attr):`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def load_experiment(args: Any) -> Any:
    """The experiment of a subcommand: ``args.config`` (a TOML file) or the preset ``args.preset``
    (default ``paper``); ``--preset`` given with a file replaces the file's preset."""
    import dataclasses

    from ..config import ExperimentConfig, load_config

    preset = getattr(args, "preset", None)
    if not args.config:
        return ExperimentConfig(preset=preset or "paper")
    cfg = load_config(args.config)
    return dataclasses.replace(cfg, preset=preset) if preset else cfg
