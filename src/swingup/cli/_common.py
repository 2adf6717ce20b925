"""Helpers shared by the subcommands (internal)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

__all__ = ["json_safe", "images_in"]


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
