"""Each ingredient's share of the success of ``swingup robust --preset double|triple`` (ablation).

For the double and the triple, Monte Carlo runs on the paper's rig (speed loop, ``tau`` = 10 ms
nominal, 2048 counts per revolution, 10 um per count; backward-difference velocities, except the
triple's default, whose experiment file has a Kalman filter, and where a row says otherwise) under
the standard uncertainty (+/-5 % on every link parameter, ``tau`` uniform in [5, 20] ms, 0.01 rad
initial angle offsets), seed 0, judged by the apparatus criteria. Rows:

* ``preset``: the built-in case as ``swingup run`` designs it (``swingup robust --preset NAME
  --plain-preset``);
* ``+ <ingredient>``: the preset with one ingredient of the apparatus design added: the horizon and
  mesh (``T`` = 4 s, 600 Hermite-Simpson intervals), the track reserve (the reference planned
  within 0.30 m, the stops kept at 0.52 m), the weights of the robust design, the robust criterion
  over the multi-start (the optimum kept by its success on common draws of seed 1, not of the seed 0
  measured here), the Kalman filter (the double: at its defaults; the triple: the robust design's
  ``[sensors]``), the actuator-aware design;
* ``all``: the default of ``swingup robust --preset NAME`` (:data:`swingup.io.ROBUST_PRESETS`; a
  preset without an entry: the preset itself); ``all but`` one ingredient: the Kalman filter
  (backward differences on the same design), the filter with the cart weights raised for it (the
  default before the filter: its weights, its criterion scored on backward differences), the
  filter's tuning (its defaults);
* ``all`` with other sensors (4096- and 8192-count angle encoders, exact sensors): what limits it.

Every row runs through the batch engine (lanes; ``--workers`` threads, ``--scheduler`` for Dask) and
is reproducible from its seed. Explore with ``--runs 200``; the README's numbers are ``--runs 1000``.

Usage: ``python benchmarks/robust_ablation.py [--runs 1000] [--seed 0] [--only double|triple]
[--workers N] [--scheduler ADDRESS]``; writes ``benchmarks/robust_ablation.json`` and prints
Markdown tables.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apparatus_study import write_study
from tqdm import tqdm

from swingup.analysis import monte_carlo, score_of
from swingup.io import ROBUST_PRESETS, apparatus_setup, load_config, uncertainty_from_config
from swingup.pipeline import apparatus_design
from swingup.simulation.apparatus import Sensors

HERE = Path(__file__).resolve().parent

HORIZON = '[problem]\nT = 4.0\nn_intervals = 600\ntranscription = "hermite_simpson"\ndefect_tol = 0.05\n[simulation]\nt_end = 6.0\n'
RESERVE = "[problem]\ntrack = 0.30\ntrack_end = 0.52\n"
CRITERION = '[trajectory]\ncriterion = "robust"\nguesses = ["linear", "smooth", "swing"]\nswing_seeds = 2\nmax_iter = 800\n'


@dataclass(frozen=True)
class Row:
    label: str
    toml: str  # the experiment file, or "@all": the preset's ROBUST_PRESETS entry
    aware: bool = False
    sensors: str = ""  # "", "4096", "8192", "exact"
    velocity: str = ""  # the estimator when not the file's


def _merge(*parts: str) -> str:
    """TOML fragments merged by section (a later key replaces an earlier one)."""
    sections: dict[str, dict[str, str]] = {"": {}}
    current = ""
    for part in parts:
        current = ""
        for line in part.splitlines():
            s = line.split("#", 1)[0].strip()
            if not s:
                continue
            if s.startswith("["):
                current = s
                sections.setdefault(current, {})
            else:
                sections[current][s.split("=", 1)[0].strip()] = s
    out = list(sections[""].values())
    for name, keys in sections.items():
        if name:
            out += ["", name, *keys.values()]
    return "\n".join(out) + "\n"


def _section(preset: str, name: str) -> str:
    """The ``[name]`` section of the preset's ROBUST_PRESETS entry (up to the next section)."""
    text = ROBUST_PRESETS[preset]
    start = text.index(f"[{name}]")
    return text[start : text.index("\n[", start + 1) + 1]


FORMER_CART_WEIGHTS = ("1100.0, 23.0]", "110.0, 4.03]")  # the default's x and dx weights, and those before the filter


def without_filter(preset: str) -> str:
    """The preset's ROBUST_PRESETS entry with backward differences and the cart weights tuned for them
    (the default before the Kalman filter; its criterion then scores on backward differences too)."""
    text = ROBUST_PRESETS[preset].replace(*FORMER_CART_WEIGHTS).replace(_section(preset, "sensors"), "")
    if "[sensors]" in text or FORMER_CART_WEIGHTS[1] not in text:  # pragma: no cover - the entry changed
        raise SystemExit("ROBUST_PRESETS changed: update _without_filter")
    return text


def rows(preset: str) -> list[Row]:
    base = f'preset = "{preset}"\nname = "{preset}"\n'
    if preset not in ROBUST_PRESETS:
        return [
            Row("preset (= the default of swingup robust)", base),
            Row("+ Kalman filter", base, velocity="kalman"),
            Row("+ actuator-aware design", base, aware=True),
            Row("preset, exact sensors", base, sensors="exact"),
        ]
    return [
        Row("preset", base),
        Row("+ horizon and mesh (T 4 s, 600 intervals)", _merge(base, HORIZON)),
        Row("+ track reserve (0.30 m planned, stops at 0.52 m)", _merge(base, RESERVE)),
        Row("+ weights of the robust design", _merge(base, _section(preset, "lqr"))),
        Row("+ robust criterion over the multi-start", _merge(base, CRITERION)),
        Row("+ Kalman filter of the robust design", _merge(base, _section(preset, "sensors"))),
        Row("+ actuator-aware design", base, aware=True),
        Row("all but the robust criterion (the cheapest optimum kept)", ROBUST_PRESETS[preset].replace('criterion = "robust"', 'criterion = "objective"')),
        Row("all (the default of swingup robust)", "@all"),
        Row("all but the Kalman filter (backward differences)", "@all", velocity="backward"),
        Row("all but the Kalman filter and its cart weights (Q x 110, dx 4.03)", without_filter(preset)),
        Row("all, the Kalman filter at its defaults", "@all", velocity="kalman-defaults"),
        Row("all + actuator-aware design", "@all", aware=True),
        Row("all, 4096-count angle encoders", "@all", sensors="4096"),
        Row("all, 8192-count angle encoders", "@all", sensors="8192"),
        Row("all, exact sensors", "@all", sensors="exact"),
    ]


def _scenario(scenario: Any, row: Row) -> Any:
    sensors = scenario.sensors
    if row.sensors == "exact":
        return scenario.replace(sensors=Sensors())
    if row.sensors:
        sensors = sensors.replace(angle_counts=int(row.sensors))
    if row.velocity == "kalman-defaults":
        sensors = sensors.replace(velocity="backward").replace(velocity="kalman")
    elif row.velocity:
        sensors = sensors.replace(velocity=row.velocity)
    return scenario.replace(sensors=sensors)


def measure(preset: str, runs: int, seed: int, workers: int, scheduler: str | None) -> list[dict[str, Any]]:
    designs: dict[tuple[str, bool], tuple[Any, Any, Any, float, Any]] = {}
    out = []
    for row in rows(preset):
        text = ROBUST_PRESETS[preset] if row.toml == "@all" else row.toml
        key = (text, row.aware)
        if key not in designs:
            cfg = load_config(text)
            setup = apparatus_setup(cfg)
            t0 = time.perf_counter()
            d = apparatus_design(cfg.to_case(), aware=row.aware, tau=setup.design_tau)
            designs[key] = (d, setup.scenario, uncertainty_from_config(cfg)[0], time.perf_counter() - t0, cfg)
        d, scenario, unc, t_design, _ = designs[key]
        scenario = _scenario(scenario, row)
        with tqdm(total=runs, desc=f"{preset}: {row.label}", unit="run", leave=False, file=sys.stderr) as bar:
            mc = monte_carlo(d, scenario, unc, runs=runs, seed=seed, workers=workers, scheduler=scheduler, progress=bar.update)
        s = score_of(mc)
        ms = getattr(getattr(d.trajectory, "report", None), "multistart", None)
        out.append(
            {
                "label": row.label,
                "aware": row.aware,
                "sensors": row.sensors or "rig",
                "velocity": row.velocity or scenario.sensors.velocity,
                **s.as_dict(),
                "objective": float(d.trajectory.stats.objective),
                "multistart": None if ms is None else ms.rows(),
                "design_time_s": t_design,
                "monte_carlo_s": mc.wall_time,
                "loadavg": os.getloadavg()[0],
            }
        )
        print(f"{preset}: {row.label}: {s.describe()}", file=sys.stderr)
    return out


def _markdown(data: dict[str, Any]) -> str:
    lines = []
    for preset, table in data["presets"].items():
        lines += [
            f"{preset} ({data['runs']} runs, seed {data['seed']}):",
            "",
            "| design | success [95 % Wilson] | track end | diverged | final error |",
            "| --- | --- | ---: | ---: | ---: |",
        ]
        for r in table:
            lo, hi = r["wilson_interval"]
            f = r["failures"]
            lines.append(
                f"| {r['label']} | {100 * r['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | {f['track_end']} | "
                f"{f['diverged']} | {f['final_error']} |"
            )
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per row (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    ap.add_argument("--only", choices=("double", "triple"), help="one preset only")
    ap.add_argument("--workers", type=int, default=0, help="threads of the Monte Carlo (default: one per CPU)")
    ap.add_argument("--scheduler", help="Dask scheduler address ('local': in-process cluster)")
    ap.add_argument("--out", default=str(HERE / "robust_ablation.json"), help="JSON output file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    t0 = time.perf_counter()
    presets = (args.only,) if args.only else ("double", "triple")
    data: dict[str, Any] = {
        "description": (__doc__ or "").split("\n\n")[0],
        "runs": args.runs,
        "seed": args.seed,
        "presets": {p: measure(p, args.runs, args.seed, args.workers, args.scheduler) for p in presets},
    }
    data["wall_time_s"] = time.perf_counter() - t0
    write_study(data, args.out, _markdown, "robust_ablation.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
