"""Helpers shared by the subcommands (internal)."""

from __future__ import annotations

import contextlib
import math
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

IMAGE_SUFFIXES = (".png", ".svg", ".pdf", ".gif")
"""The files of a run that its report shows (figures in every format, the animation)."""

_BYTE_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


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
    """The names of the figures (PNG, SVG, PDF) and animations (GIF) among the values of a
    ``name -> path`` mapping (or a sequence of paths), all in the run's folder, in the order written:
    what a run wrote, for :func:`swingup.viz.report.write_report`."""
    values = files.values() if hasattr(files, "values") else files
    return [Path(v).name for v in values if isinstance(v, (str, Path)) and Path(v).suffix in IMAGE_SUFFIXES]


def _formats_arg(text: str) -> tuple[str, ...]:
    import argparse

    from ..errors import ConfigError
    from ..viz.figures import figure_formats

    try:
        return figure_formats(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _dpi_arg(text: str) -> float:
    import argparse

    from ..errors import ConfigError
    from ..viz.figures import check_dpi

    try:
        value = check_dpi(float(text))
    except (ValueError, ConfigError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a resolution in dots per inch (a number in (0, 1200], e.g. 300)") from None
    return float(value or 0.0)


def add_figure_options(parser: Any) -> None:
    """``--format`` (one or more of png, svg, pdf) and ``--dpi`` of the subcommands that write figures."""
    parser.add_argument(
        "--format",
        dest="formats",
        type=_formats_arg,
        default=("png",),
        metavar="FMT",
        help="figure format: png (default), svg or pdf, or several separated by commas (svg,pdf)",
    )
    parser.add_argument("--dpi", type=_dpi_arg, metavar="N", help="resolution of the figures in dots per inch (default: each figure's, 100-120)")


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


def byte_count(text: str) -> int:
    """A positive number of bytes from the command line: ``1073741824``, ``512M``, ``4G`` (powers of 1024)."""
    import argparse

    match = re.fullmatch(r"\s*(\d+)\s*([KMGT]?)(?:i?B)?\s*", text, re.IGNORECASE)
    value = int(match.group(1)) * _BYTE_UNITS[match.group(2).upper()] if match else 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of bytes (e.g. 1073741824, 512M or 4G)")
    return value


NO_BOUND = "none"
"""What :func:`bound_or_none` returns for ``none``: the limit is switched off on purpose."""


def bound_or_none(text: str) -> float | str:
    """A command-line bound: a number (its range is checked where it is used), or ``none``
    (:data:`NO_BOUND`) to switch the bound off."""
    import argparse

    if text.strip().lower() == NO_BOUND:
        return NO_BOUND
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (or 'none' for no bound)") from None


def add_design_limit(parser: Any) -> None:
    """The ``--max-design-bytes`` option of the subcommands that read design files."""
    parser.add_argument(
        "--max-design-bytes",
        type=byte_count,
        metavar="SIZE",
        help="refuse a design file that declares more data than this (bytes, or with K/M/G; default 1G)",
    )


def add_preset_options(parser: Any) -> None:
    """The ``--preset`` and ``--links`` options of the subcommands that design a case."""
    parser.add_argument(
        "--preset", metavar="NAME", help="built-in case: paper (default), double, triple, quadruple, quintuple or chain"
    )
    parser.add_argument("--links", type=int, metavar="N", help="the number of links of --preset chain (default 4)")


def load_experiment(args: Any) -> Any:
    """The experiment of a subcommand: ``args.config`` (a TOML file) or the preset ``args.preset``
    (default ``paper``); ``--preset`` given with a file replaces the file's preset, ``--links`` its
    number of links (for the ``chain`` preset), ``--plant-file`` (``args.plant_file``) its ``[plant] file``."""
    import dataclasses

    from ..io import ExperimentConfig, load_config

    preset = getattr(args, "preset", None)
    links = getattr(args, "links", None)
    plant_file = getattr(args, "plant_file", None)
    if plant_file is not None and preset is not None:
        from ..errors import ConfigError

        raise ConfigError("--preset and --plant-file both name the plant; give one")
    if not args.config:
        return ExperimentConfig(preset=preset or "paper", plant_file=plant_file, links=links)
    cfg = load_config(args.config)
    if plant_file is not None:
        cfg = dataclasses.replace(cfg, plant_file=plant_file)
    if preset:
        cfg = dataclasses.replace(cfg, preset=preset, links=links)
    elif links is not None:
        cfg = dataclasses.replace(cfg, links=links)
    return cfg


def add_plant_file(parser: Any) -> None:
    """The ``--plant-file`` option: the design model from a plant file (it is code, run as named)."""
    parser.add_argument(
        "--plant-file",
        metavar="PLANT.py",
        help="your own plant: a Python module defining system() and optionally problem(), Q, R (it runs: it is code)",
    )


def check_common_options(args: Any, *, min_workers: int = 0) -> None:
    """Check the options several subcommands share (``--seed``, ``--runs``, ``--workers`` (at least
    ``min_workers``), ``--scheduler``) where they are given, naming the option in the message."""
    from ..errors import ConfigError
    from ..simulation.batch import check_runs, check_scheduler_address, check_seed

    if getattr(args, "seed", None) is not None:
        check_seed(args.seed, "--seed")
    if getattr(args, "runs", None) is not None:
        check_runs(args.runs, "--runs")
    workers = getattr(args, "workers", None)
    if workers is not None and workers < min_workers:
        meaning = " (0: one per CPU)" if min_workers == 0 else ""
        raise ConfigError(f"--workers must be >= {min_workers}{meaning}, got {workers}")
    if getattr(args, "scheduler", None) is not None:
        args.scheduler = check_scheduler_address(args.scheduler, "--scheduler")


@contextlib.contextmanager
def score_progress(case: Any, desc: str, *, workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """``case`` with a progress bar (stderr) on the Monte Carlo scores of its multi-start criterion
    ``robust`` (and, where given, their threads ``workers`` or Dask ``scheduler``); the case as it
    is for any other criterion."""
    import dataclasses

    ms = case.robust.multistart if case.robust is not None else None
    crit: Any = getattr(ms, "criterion", None)
    if ms is None or not hasattr(crit, "for_case") or not hasattr(crit, "progress"):
        yield case
        return
    from tqdm import tqdm

    bar = tqdm(file=sys.stderr, unit="run", desc=desc, dynamic_ncols=True, leave=False)
    try:
        where = {k: v for k, v in (("workers", workers), ("scheduler", scheduler)) if v is not None}
        scored = dataclasses.replace(ms, criterion=dataclasses.replace(crit, progress=bar.update, **where))
        yield case.replace(robust=dataclasses.replace(case.robust, multistart=scored))
    finally:
        bar.close()
