"""``swingup identify LOG [--model PRESET|CONFIG.toml] [--fit NAMES] [--speed-loop] [--out DIR]``.

Fits parameters of the cart-pendulum model to recorded encoder data by least squares on the simulated
response (multiple shooting, IPOPT; :mod:`swingup.analysis.identify`) and reports them with 95 %
confidence intervals. ``LOG`` is a CSV file with the columns ``t, phi1, ..., phiN`` (absolute link
angles, rad) and optionally ``u`` (the commanded cart acceleration, m/s^2; without it the cart was held)
and ``x`` (the cart position, m), or the ``realtime.npz`` of ``swingup realtime``. By default ``J`` and
``d`` of every link are fitted, the rest held at the model's values; ``--fit`` names others
(``a1,d1``, ``tau`` with ``--speed-loop``). A set that the log cannot determine is refused (the rank of
the sensitivity matrix is checked). Written to ``out/<case>/identify/`` (or ``--out DIR``):

* ``identified.toml``: a ``[model]`` fragment for an experiment file (``[plant] tau`` too with
  ``--speed-loop``), the intervals as comments;
* ``identify.png``: the log against the fitted response, and the residuals (``--format svg,pdf``
  for other formats, ``--dpi N`` for the resolution);
* ``summary.json``: every fitted value with its standard error, interval and starting value.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from .._util.outputs import RunFolder
from ._common import add_figure_options, help_text, json_safe


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``identify`` subcommand."""
    p = subparsers.add_parser(
        "identify",
        help="fit the model's link parameters (and the speed loop's tau) to recorded encoder data",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="CSV log (t, phi1..phiN[, u][, x]) or realtime.npz")
    p.add_argument(
        "--model", default="paper", metavar="PRESET|CONFIG.toml", help="the model: a preset (paper, double, triple) or an experiment file (default paper)"
    )
    p.add_argument("--fit", metavar="NAMES", help="comma-separated parameters to fit (default J and d of every link)")
    p.add_argument("--speed-loop", action="store_true", help="the model with the rig's speed loop (parameter tau, from [plant] tau or --tau)")
    p.add_argument("--tau", type=float, metavar="S", help="starting value of the speed loop's tau (s; default [plant] tau, else 0.01)")
    p.add_argument("--angle-counts", type=int, metavar="N", help="counts per revolution of the joint encoders (default [sensors], else 2048)")
    p.add_argument("--cart-resolution", type=float, metavar="M", help="metres per count of the cart encoder (default [sensors], else 1e-5)")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/<case>/identify/)")
    add_figure_options(p)
    p.set_defaults(func=run)
    return p


def _experiment(spec: str) -> Any:
    from ..io import ExperimentConfig, load_config

    if spec.endswith(".toml") or Path(spec).is_file():
        return load_config(spec)
    return ExperimentConfig(preset=spec)


def run(args: argparse.Namespace) -> int:
    """Run ``swingup identify``."""
    from ..analysis import identify, read_log
    from ..errors import ConfigError
    from ..models import with_speed_loop
    from ..viz import plot_identification
    from ..viz.figures import draw_in_formats

    data = read_log(args.log)
    cfg = _experiment(args.model)
    system = cfg.to_case().system
    sections = getattr(cfg, "sections", {}) or {}
    plant, sensors = sections.get("plant"), sections.get("sensors")
    if args.speed_loop:
        tau = args.tau or getattr(plant, "tau", None) or 0.01
        system = with_speed_loop(system, tau)
    elif args.tau is not None:
        raise ConfigError("--tau is the speed loop's; give --speed-loop with it")
    counts = args.angle_counts or getattr(sensors, "angle_counts", None) or 2048
    cart = args.cart_resolution or getattr(sensors, "cart_resolution", None) or 1e-5
    if counts < 1 or not cart > 0:
        raise ConfigError("--angle-counts must be at least 1 and --cart-resolution positive")
    fit = [k.strip() for k in args.fit.split(",") if k.strip()] if args.fit else None
    res = identify(system, data, fit, angle_resolution=2 * math.pi / counts, cart_resolution=cart)
    out = Path(args.out) if args.out else Path("out") / cfg.case_name / "identify"
    with RunFolder(out, what="--out" if args.out else "output folder") as folder:
        folder.write_text("identified.toml", res.to_toml())
        figures = folder.record(draw_in_formats(
            lambda p: plot_identification(res, p, dpi=args.dpi), folder.path / "identify.png", key="identify", formats=args.formats
        ))
        folder.finish(json_safe({"model": system.name, **res.summary()}))
    for k in res.names:
        lo, hi = res.interval(k)
        print(f"{k:>6} = {res.values[k]:.6g}   95 % [{lo:.6g}, {hi:.6g}]   (start {res.nominal[k]:.6g})")
    print(f"angle residual rms {res.rms:.3g} rad over {res.t.size} samples")
    print(f"files in {out}/: identified.toml, {', '.join(Path(f).name for f in figures.values())}, summary.json")
    return 0
