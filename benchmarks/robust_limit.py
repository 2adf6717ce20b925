"""What limits the triple's default robust design on the paper's encoders: the upright phase's chatter.

``swingup robust --preset triple`` reaches 63 % of 1000 runs with the paper's 2048-count angle
encoders and 92 % with exact sensors (``benchmarks/robust_ablation.py``). This study measures where
the final-error failures come from. Every row runs the same reference (the default design of
``swingup robust --preset triple``, :data:`swingup.io.ROBUST_PRESETS`) on the paper's rig (speed
loop, 10 um cart encoder), seed 0, and reports, besides the success rate, for each state the
fraction of runs (those that did not hit a track end) whose largest error over the final 0.5 s
window exceeds its tolerance, and the median and 90th percentile of that largest error for the rate
of link 1 (``dphi1``, tolerance 0.5 rad/s), the state that fails. Rows:

* ``2048 / 4096 counts, exact sensors``: the angle encoders' resolution (backward differences;
  exact sensors: exact rates);
* ``nominal plant``: no parameter mismatch and ``tau`` = 10 ms (the design's), with backward
  differences and with the Kalman filter at its defaults and trusting its model more
  (``kalman_accel_angle`` = ``kalman_accel_cart`` = 0.3): does an estimator remove the chatter?
* ``upright gains``: the stabilising LQR after the horizon (and the sweep's terminal cost, so the
  gains stay continuous at ``T``) from other state weights: the angles' ``Q`` x 0.03 (the smallest
  gains, near the minimum-energy stabiliser) and the link rates' ``Q`` x 30 (more damping).

Usage: ``python benchmarks/robust_limit.py [--runs 300] [--seed 0] [--workers N]``; writes
``benchmarks/robust_limit.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from apparatus_study import write_study
from tqdm import tqdm

from swingup.analysis import monte_carlo, score_of
from swingup.io import ROBUST_PRESETS, apparatus_setup, load_config, uncertainty_from_config
from swingup.lqr import equilibrium_lqr, tvlqr
from swingup.pipeline import Design, apparatus_design
from swingup.simulation.apparatus import Sensors
from swingup.simulation.result import state_tolerances

HERE = Path(__file__).resolve().parent
NOMINAL = {"param_rel": 0.0, "tau_range": (0.01, 0.01)}
TRUSTING = {"velocity": "kalman", "kalman_accel_angle": 0.3, "kalman_accel_cart": 0.3}


@dataclass(frozen=True)
class Row:
    label: str
    sensors: dict[str, Any] = field(default_factory=dict)  # Sensors.replace keywords; {"exact": True}
    uncertainty: dict[str, Any] = field(default_factory=dict)
    upright_q: tuple[float, ...] | None = None  # factors on Q of the stabilising LQR (per state)


def rows(n: int) -> list[Row]:
    links = (n - 2) // 2
    angles = tuple([0.03, 1.0] * links + [1.0, 1.0])
    rates = tuple([1.0, 30.0] * links + [1.0, 1.0])
    return [
        Row("2048 counts (the paper's rig, the default)"),
        Row("4096 counts", {"angle_counts": 4096}),
        Row("exact sensors", {"exact": True}),
        Row("nominal plant, backward differences", {}, NOMINAL),
        Row("nominal plant, Kalman filter", {"velocity": "kalman"}, NOMINAL),
        Row("nominal plant, Kalman filter trusting its model", TRUSTING, NOMINAL),
        Row("Kalman filter trusting its model", TRUSTING),
        Row("upright gains: Q of the angles x 0.03", upright_q=angles),
        Row("upright gains: Q of the link rates x 30", upright_q=rates),
    ]


def _with_upright_weights(d: Any, factors: tuple[float, ...]) -> Any:
    """The design with its stabilising LQR (and the sweep's terminal cost) from ``Q * factors``."""
    c = d.case
    Q = np.asarray(c.Q, dtype=float)
    Q = np.diag(Q) if Q.ndim == 1 else Q
    Qf = Q * np.sqrt(np.outer(factors, factors))
    xT, uT = d.reference.evaluate(np.array([d.reference.horizon]))
    term = equilibrium_lqr(c.system, xT[0], uT[0], Qf, c.R)
    gains = tvlqr(c.system, d.reference, c.Q, c.R, term.S, dt=c.dt, max_step=c.max_step)
    return Design(c, d.trajectory, d.reference, gains, term, d.timings)


def measure(runs: int, seed: int, workers: int) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    cfg = load_config(ROBUST_PRESETS["triple"])
    setup = apparatus_setup(cfg)
    t0 = time.perf_counter()
    base = apparatus_design(cfg.to_case(), tau=setup.design_tau)
    t_design = time.perf_counter() - t0
    unc = uncertainty_from_config(cfg)[0]
    system = base.system
    names = [s.name for s in system.states]
    rate1 = names.index("dphi1")
    out = []
    for row in rows(system.n_states):
        d = base if row.upright_q is None else _with_upright_weights(base, row.upright_q)
        kw = dict(row.sensors)
        sensors = Sensors() if kw.pop("exact", False) else setup.scenario.sensors.replace(**kw)
        scenario = setup.scenario.replace(sensors=sensors)
        u = replace(unc, **row.uncertainty)
        with tqdm(total=runs, desc=row.label, unit="run", leave=False, file=sys.stderr) as bar:
            mc = monte_carlo(d, scenario, u, runs=runs, seed=seed, workers=workers, progress=bar.update)
        s = score_of(mc)
        hit = mc.array("hit_stop").astype(bool)
        we = np.abs(mc.array("window_error"))[~hit]
        tol = state_tolerances(system.states, scenario.criteria)
        over = (we > tol).mean(axis=0) if we.size else np.full(len(names), np.nan)
        peak = np.quantile(we[:, rate1], [0.5, 0.9]) if we.size else np.full(2, np.nan)
        out.append(
            {
                "label": row.label,
                **s.as_dict(),
                "outside_tolerance": dict(zip(names, map(float, over), strict=True)),
                "dphi1_peak_median": float(peak[0]),
                "dphi1_peak_p90": float(peak[1]),
                "upright_gain": d.terminal.K.tolist(),
                "monte_carlo_s": mc.wall_time,
                "loadavg": os.getloadavg()[0],
            }
        )
        print(f"{row.label}: {s.describe()}; dphi1 peak median {peak[0]:.3f} p90 {peak[1]:.3f}", file=sys.stderr)
    return out, {"design_time_s": t_design, "objective": float(base.trajectory.stats.objective), "states": names}


def _markdown(data: dict[str, Any]) -> str:
    names = data["design"]["states"]
    lines = [
        f"triple, default robust design ({data['runs']} runs, seed {data['seed']}):",
        "",
        "| row | success [95 % Wilson] | track end | final error | dphi1 peak median / p90 (rad/s) | outside tolerance |",
        "| --- | --- | ---: | ---: | --- | --- |",
    ]
    for r in data["rows"]:
        lo, hi = r["wilson_interval"]
        f = r["failures"]
        over = ", ".join(f"{k} {100 * v:.0f} %" for k, v in r["outside_tolerance"].items() if v >= 0.005) or "none"
        lines.append(
            f"| {r['label']} | {100 * r['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | {f['track_end']} | "
            f"{f['final_error']} | {r['dphi1_peak_median']:.3f} / {r['dphi1_peak_p90']:.3f} | {over} |"
        )
    k = np.asarray(data["rows"][0]["upright_gain"]).ravel()
    lines += ["", "upright gain (default): " + ", ".join(f"{n} {v:.1f}" for n, v in zip(names, k, strict=True)), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=300, help="Monte Carlo runs per row (default 300)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    ap.add_argument("--workers", type=int, default=0, help="threads of the Monte Carlo (default: one per CPU)")
    ap.add_argument("--out", default=str(HERE / "robust_limit.json"), help="JSON output file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    t0 = time.perf_counter()
    table, design = measure(args.runs, args.seed, args.workers)
    data: dict[str, Any] = {
        "description": (__doc__ or "").split("\n\n")[0],
        "runs": args.runs,
        "seed": args.seed,
        "design": design,
        "rows": table,
    }
    data["wall_time_s"] = time.perf_counter() - t0
    write_study(data, args.out, _markdown, "robust_limit.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
