"""What limits the triple's robust designs on the paper's encoders: the chatter once balanced, the filter's model.

With backward-difference rates, the robust design of the triple reached 63 % of 1000 runs with the
paper's 2048-count angle encoders and 92 % with exact sensors; its successor, the default of
``swingup robust --preset triple`` (:data:`swingup.io.ROBUST_PRESETS`), adds a Kalman filter that
trusts its model for the links and stiffer cart weights (``benchmarks/robust_ablation.py``). This
study measures where the failures of each come from, on the paper's rig (speed loop, 10 um cart
encoder), seed 0. Per row: the success rate, for each state the fraction of runs (those that did
not hit a track end) whose largest error over the final 0.5 s window exceeds its tolerance, and the
median and 90th percentile of that largest error for the rate of link 1 (``dphi1``, tolerance
0.5 rad/s). Rows, on two designs of the same reference:

* ``backward design`` (the default before the filter: its weights, backward differences):
  * ``2048 / 4096 counts, exact sensors``: the angle encoders' resolution;
  * ``nominal plant``: no parameter mismatch and ``tau`` = 10 ms (the design's), with backward
    differences and with the Kalman filter at its defaults: does an estimator remove the chatter?
  * ``upright gains``: the stabilising LQR after the horizon (and the sweep's terminal cost, so the
    gains stay continuous at ``T``) from other state weights: the angles' ``Q`` x 0.03 (the smallest
    gains, near the minimum-energy stabiliser) and the link rates' ``Q`` x 30 (more damping);
* ``filter design`` (the default): under the standard uncertainty, with ``tau`` exact, with the link
  parameters exact, on the nominal plant, and with the links known to +/-2 % and ``tau`` to +/-2 ms
  (what an identification of the rig leaves, ``swingup identify``); and its actuator-aware design
  (on the speed-loop model of ``tau`` = 12.5 and 11.5 ms).

Every row also gives the success of its runs by the speed loop's ``tau`` (5-10, 10-15, 15-20 ms).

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
from robust_ablation import without_filter
from tqdm import tqdm

from swingup.analysis import monte_carlo, score_of
from swingup.io import ROBUST_PRESETS, apparatus_setup, load_config, uncertainty_from_config
from swingup.lqr import equilibrium_lqr, tvlqr
from swingup.pipeline import Design, apparatus_design
from swingup.simulation.apparatus import Sensors
from swingup.simulation.result import state_tolerances

HERE = Path(__file__).resolve().parent
NOMINAL = {"param_rel": 0.0, "tau_range": (0.01, 0.01)}


@dataclass(frozen=True)
class Row:
    label: str
    design: str = "backward"  # "backward" (the default before the filter) or "filter" (the default)
    sensors: dict[str, Any] = field(default_factory=dict)  # Sensors.replace keywords; {"exact": True}
    uncertainty: dict[str, Any] = field(default_factory=dict)
    upright_q: tuple[float, ...] | None = None  # factors on Q of the stabilising LQR (per state)
    aware_tau: float | None = None  # the design on the speed-loop model of this tau instead


def experiments() -> dict[str, str]:
    """The experiment file of each design: the default, and the default before its Kalman filter."""
    return {"backward": without_filter("triple"), "filter": ROBUST_PRESETS["triple"]}


def rows(n: int) -> list[Row]:
    links = (n - 2) // 2
    angles = tuple([0.03, 1.0] * links + [1.0, 1.0])
    rates = tuple([1.0, 30.0] * links + [1.0, 1.0])
    return [
        Row("backward design, 2048 counts (the paper's rig)"),
        Row("backward design, 4096 counts", sensors={"angle_counts": 4096}),
        Row("backward design, exact sensors", sensors={"exact": True}),
        Row("backward design, nominal plant", uncertainty=NOMINAL),
        Row("backward design, nominal plant, Kalman filter at its defaults", sensors={"velocity": "kalman"}, uncertainty=NOMINAL),
        Row("backward design, upright gains: Q of the angles x 0.03", upright_q=angles),
        Row("backward design, upright gains: Q of the link rates x 30", upright_q=rates),
        Row("filter design (the default), 2048 counts", "filter"),
        Row("filter design, tau exact", "filter", uncertainty={"tau_range": (0.01, 0.01)}),
        Row("filter design, link parameters exact", "filter", uncertainty={"param_rel": 0.0}),
        Row("filter design, nominal plant", "filter", uncertainty=NOMINAL),
        Row("filter design, links +/-2 %, tau +/-2 ms", "filter", uncertainty={"param_rel": 0.02, "tau_range": (0.008, 0.012)}),
        Row("filter design, actuator-aware (tau 12.5 ms)", "filter", aware_tau=0.0125),
        Row("filter design, actuator-aware (tau 11.5 ms)", "filter", aware_tau=0.0115),
    ]


TAU_BINS = ((0.005, 0.010), (0.010, 0.015), (0.015, 0.020))
"""The speed loop's ``tau`` ranges of the success by ``tau`` (s; the last one includes 20 ms)."""


def _success_by_tau(mc: Any) -> list[float | None]:
    """The success rate of the runs whose speed loop's ``tau`` is in each of :data:`TAU_BINS`."""
    ok = mc.array("success").astype(bool)
    tau = np.array([np.nan if spec.tau is None else spec.tau for spec in mc.specs])
    out: list[float | None] = []
    for i, (lo, hi) in enumerate(TAU_BINS):
        m = (tau >= lo) & ((tau <= hi) if i == len(TAU_BINS) - 1 else (tau < hi))
        out.append(float(ok[m].mean()) if m.any() else None)
    return out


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
    made: dict[str, tuple[Any, Any, Any]] = {}
    info: dict[str, Any] = {}
    cases = {}
    for key, text in experiments().items():
        cfg = load_config(text)
        setup = apparatus_setup(cfg)
        cases[key] = cfg.to_case()
        t0 = time.perf_counter()
        d = apparatus_design(cases[key], tau=setup.design_tau)
        made[key] = (d, setup.scenario, uncertainty_from_config(cfg)[0])
        info[key] = {"design_time_s": time.perf_counter() - t0, "objective": float(d.trajectory.stats.objective)}
    system = made["filter"][0].system
    names = [s.name for s in system.states]
    rate1 = names.index("dphi1")
    out = []
    for row in rows(system.n_states):
        base, scenario0, unc = made[row.design]
        if row.aware_tau is not None:
            t0 = time.perf_counter()
            base = apparatus_design(cases[row.design], aware=True, tau=row.aware_tau)
            info[row.label] = {"design_time_s": time.perf_counter() - t0, "objective": float(base.trajectory.stats.objective)}
        d = base if row.upright_q is None else _with_upright_weights(base, row.upright_q)
        kw = dict(row.sensors)
        # exact sensors, or the design's with some fields changed (a new estimator from its defaults)
        sensors = Sensors() if kw.pop("exact", False) else scenario0.sensors.replace(**kw)
        scenario = scenario0.replace(sensors=sensors)
        u = replace(unc, **row.uncertainty)
        with tqdm(total=runs, desc=row.label, unit="run", leave=False, file=sys.stderr) as bar:
            mc = monte_carlo(d, scenario, u, runs=runs, seed=seed, workers=workers, progress=bar.update)
        s = score_of(mc)
        hit = mc.array("hit_stop").astype(bool)
        we = np.abs(mc.array("window_error"))[~hit]
        tol = state_tolerances(system.states, scenario.criteria)
        over = (we > tol).mean(axis=0) if we.size else np.full(len(names), np.nan)
        peak = np.quantile(we[:, rate1], [0.5, 0.9]) if we.size else np.full(2, np.nan)
        by_tau = _success_by_tau(mc)
        out.append(
            {
                "label": row.label,
                "design": row.design,
                "velocity": sensors.velocity,
                **s.as_dict(),
                "outside_tolerance": dict(zip(names, map(float, over), strict=True)),
                "dphi1_peak_median": float(peak[0]),
                "dphi1_peak_p90": float(peak[1]),
                "success_by_tau": by_tau,
                "objective": float(d.trajectory.stats.objective),
                "upright_gain": d.terminal.K.tolist(),
                "monte_carlo_s": mc.wall_time,
                "loadavg": os.getloadavg()[0],
            }
        )
        print(f"{row.label}: {s.describe()}; dphi1 peak median {peak[0]:.3f} p90 {peak[1]:.3f}", file=sys.stderr)
    return out, {**info, "states": names}


def _markdown(data: dict[str, Any]) -> str:
    names = data["design"]["states"]
    lines = [
        f"triple, the robust designs ({data['runs']} runs, seed {data['seed']}):",
        "",
        "| row | success [95 % Wilson] | by tau 5-10 / 10-15 / 15-20 ms | track end | final error | dphi1 peak median / p90 (rad/s) | outside tolerance |",
        "| --- | --- | --- | ---: | ---: | --- | --- |",
    ]
    for r in data["rows"]:
        lo, hi = r["wilson_interval"]
        f = r["failures"]
        over = ", ".join(f"{k} {100 * v:.0f} %" for k, v in r["outside_tolerance"].items() if v >= 0.005) or "none"
        by = " / ".join("-" if v is None else f"{100 * v:.0f} %" for v in r["success_by_tau"])
        lines.append(
            f"| {r['label']} | {100 * r['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | {by} | {f['track_end']} | "
            f"{f['final_error']} | {r['dphi1_peak_median']:.3f} / {r['dphi1_peak_p90']:.3f} | {over} |"
        )
    for design in ("backward", "filter"):
        k = np.asarray(next(r for r in data["rows"] if r["design"] == design)["upright_gain"]).ravel()
        lines += ["", f"upright gain ({design} design): " + ", ".join(f"{n} {v:.1f}" for n, v in zip(names, k, strict=True))]
    lines.append("")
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
