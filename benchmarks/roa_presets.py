"""Region of attraction of every preset on the paper's rig, nominal and actuator-aware designs.

For each design, :func:`swingup.analysis.region_of_attraction` on the paper's rig (speed loop,
``tau`` = 10 ms, 2048 counts per revolution, 10 um per count, backward-difference velocities) at the
nominal parameters: the level set ``{e : e' P(0) e < rho}`` by falsification (``--samples``
successful uniform starts required inside), the box per state, the funnel and ``--validate`` fresh
starts inside the final set. The designs: the built-in ``paper``, ``double`` and ``triple`` cases
(nominal: on the cart-acceleration model; aware: on the speed-loop model of ``tau`` = 10 ms), and
the recipe ``examples/triple_robust.toml``; the triple's designs also with exact sensors (the ideal
encoders and the true rates), which separates the encoders' share.

``rho`` is in each design's own metric (its ``P(0)``), so it compares designs of one preset only
through the extents (the half-width of the set along each state) and the boxes, which are in the
states' units.

Usage: ``python benchmarks/roa_presets.py [--samples 100] [--validate 100] [--seed 0] [--only NAME]``;
writes ``benchmarks/roa_presets.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from apparatus_study import write_study

from swingup.analysis import region_of_attraction
from swingup.io import apparatus_setup, load_config
from swingup.pipeline import apparatus_design, get_case
from swingup.simulation.apparatus import Scenario, Sensors

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = (  # label, case or file, actuator-aware, exact sensors
    ("paper", "paper", False, False),
    ("paper aware", "paper", True, False),
    ("double", "double", False, False),
    ("double aware", "double", True, False),
    ("triple", "triple", False, False),
    ("triple aware", "triple", True, False),
    ("triple_robust.toml", "examples/triple_robust.toml", False, False),
    ("triple aware, exact sensors", "triple", True, True),
    ("triple_robust.toml, exact sensors", "examples/triple_robust.toml", False, True),
)


def _design(source: str, aware: bool, exact: bool) -> tuple[Any, Scenario]:
    if source.endswith(".toml"):
        cfg = load_config(ROOT / source)
        setup = apparatus_setup(cfg)
        d, scenario = apparatus_design(cfg.to_case(), aware=setup.aware, tau=setup.design_tau), setup.scenario
    else:
        d, scenario = apparatus_design(get_case(source), aware=aware, tau=0.01), Scenario.paper_rig(tau=0.01)
    return d, scenario.replace(sensors=Sensors()) if exact else scenario


def _markdown(data: dict[str, Any]) -> str:
    lines = [
        "| design | rho | level set: max angle extent (rad) | cart extent (m) | box phi1 (rad) | box x (m) | validation | runs | time (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in data["rows"]:
        if row["rho"] <= 0:
            lines.append(f"| {row['design']} | 0 (nominal start fails) | - | - | - | - | - | {row['runs']} | {row['time_s']:.1f} |")
            continue
        ext = row["extent"]
        ang = max(v for k, v in ext.items() if k.startswith("phi"))
        val = row.get("validation")
        v = f"{val['successes']}/{val['runs']}" if val else "-"
        bp, bx = row["box"]["phi1"], row["box"]["x"]
        cap = " (cap)" if row["at_cap"] else ("" if row["converged"] else " (not converged)")
        lines.append(
            f"| {row['design']} | {row['rho']:.4g}{cap} | {ang:.3g} | {ext['x']:.3g} | [{bp[0]:.3g}, {bp[1]:.3g}] | "
            f"[{bx[0]:.3g}, {bx[1]:.3g}] | {v} | {row['runs']} | {row['time_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--validate", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--only", action="append", help="a design label (repeatable)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("roa_presets.json")))
    args = ap.parse_args(argv)
    rows = []
    for label, source, aware, exact in DESIGNS:
        if args.only and label not in args.only:
            continue
        t0 = time.perf_counter()
        d, scenario = _design(source, aware, exact)
        t_design = time.perf_counter() - t0
        roa = region_of_attraction(d, scenario, samples=args.samples, seed=args.seed, validate=args.validate, workers=args.workers)
        rows.append({"design": label, "design_s": t_design, "time_s": roa.wall_time, **roa.report()})
        print(f"{label}: rho {roa.rho:.4g}, {roa.runs} runs in {roa.wall_time:.1f} s", file=sys.stderr)
    data = {"samples": args.samples, "validate": args.validate, "seed": args.seed, "rows": rows}
    write_study(data, args.out, _markdown, "roa_presets.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
