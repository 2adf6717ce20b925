"""Velocity estimators on the simulated rig: rate errors and Monte Carlo success, backward differences vs the filter.

Two studies on :mod:`swingup.simulation.apparatus`, on the paper's rig (speed loop ``tau`` = 10 ms,
2048 counts per revolution, 10 um per count):

1. ``rate_errors``: the nominal run of every preset (paper, double, triple), plain and actuator-aware
   design (design ``tau`` = 10 ms), per velocity estimator: RMS error of every estimated rate against
   the true one over the run, the angle estimate's RMS error, success.
2. ``monte_carlo``: the study 3 of ``benchmarks/apparatus_study.py`` (``--runs`` runs per preset and
   design under :data:`swingup.analysis.STANDARD_UNCERTAINTY`: +/-5 % on every link parameter,
   ``tau`` uniform in [5, 20] ms, initial angle offsets within +/-0.01 rad; same seed, so the same
   draws for every estimator), per velocity estimator: success rate with its 95 % Wilson interval and
   the causes of failure. ``--kalman-tau T`` adds a row "kalman, speed loop T in the filter" for the
   plain designs (the filter models the drive although the controller does not).

Usage: ``python benchmarks/estimator_study.py [--runs 1000] [--seed 0] [--velocity backward kalman]
[--kalman-accel-angle A] [--kalman-accel-cart C] [--kalman-tau 0.01] [--quick] [--out FILE]``;
writes the numbers as JSON and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from apparatus_study import PRESETS, RIG_TAU, _design, _mc_entry, _pct, _single_run, write_study

from swingup.analysis import STANDARD_UNCERTAINTY
from swingup.pipeline import Design, actuator_aware_case, get_case
from swingup.simulation.apparatus import ESTIMATORS, Scenario, Sensors, simulate_apparatus

HERE = Path(__file__).resolve().parent


def _variants(velocities: list[str], kalman_kw: dict[str, float], kalman_tau: float | None) -> dict[str, tuple[Sensors, tuple[str, ...]]]:
    """Label -> (sensors, designs it applies to)."""
    out: dict[str, tuple[Sensors, tuple[str, ...]]] = {}
    for v in velocities:
        kw = kalman_kw if v == "kalman" else {}
        out[v] = (Sensors.paper_rig(velocity=v, **kw), ("plain", "aware"))
    if kalman_tau is not None:
        out[f"kalman, speed loop {1e3 * kalman_tau:g} ms in the filter"] = (
            Sensors.paper_rig(velocity="kalman", kalman_tau=kalman_tau, **kalman_kw),
            ("plain",),
        )
    return out


def _designs(name: str) -> dict[str, Design]:
    plain, _ = _design(name)
    aware, _ = _design(actuator_aware_case(get_case(name), RIG_TAU))
    return {"plain": plain, "aware": aware}


def study_rate_errors(designs: dict[str, dict[str, Design]], variants: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """1. The nominal run of every preset and design per estimator: RMS rate errors."""
    rows: list[dict[str, Any]] = []
    for name, ds in designs.items():
        for label, d in ds.items():
            for vkey, (sens, applies) in variants.items():
                if label not in applies:
                    continue
                res = simulate_apparatus(d, Scenario.paper_rig(tau=RIG_TAU, sensors=sens), seed=seed)
                r = _single_run(res)
                rows.append({"preset": name, "design": label, "velocity": vkey, **r})
    return rows


def study_monte_carlo(
    designs: dict[str, dict[str, Design]], variants: dict[str, Any], runs: int, seed: int, workers: int
) -> dict[str, Any]:
    """2. Monte Carlo per preset, design and estimator under the standard uncertainty."""
    unc = STANDARD_UNCERTAINTY
    out: dict[str, Any] = {
        "runs": runs,
        "seed": seed,
        "uncertainty": {**dataclasses.asdict(unc), "description": unc.describe()},
        "aware_design_tau": RIG_TAU,
        "rows": [],
    }
    for name, ds in designs.items():
        for label, d in ds.items():
            for vkey, (sens, applies) in variants.items():
                if label not in applies:
                    continue
                print(f"  monte carlo: {name} {label} {vkey} ({runs} runs) ...", file=sys.stderr, flush=True)
                e = _mc_entry(d, Scenario.paper_rig(tau=RIG_TAU, sensors=sens), unc, runs, seed, workers)
                for k in ("worst", "final_error_abs", "final_angle_error_abs_successful"):
                    e.pop(k)
                out["rows"].append({"preset": name, "design": label, "velocity": vkey, "sensors": dataclasses.asdict(sens), **e})
                print(f"    {e['successes']}/{e['runs']} in {e['wall_time_s']:.1f} s", file=sys.stderr, flush=True)
    return out


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "### Rate estimation errors (nominal run, paper's rig, tau = 10 ms)",
        "",
        "| preset | design | velocity | success | RMS rate errors (rad/s; cart m/s) | RMS angle errors (mrad) |",
        "|---|---|---|---|---|---|",
    ]
    for r in data["rate_errors"]:
        est = r["estimate_rms"] or {}
        rates = ", ".join(f"{k} {v:.3g}" for k, v in est.items() if k.startswith("d"))
        angles = ", ".join(f"{k} {1e3 * v:.2f}" for k, v in est.items() if k.startswith("phi"))
        lines.append(f"| {r['preset']} | {r['design']} | {r['velocity']} | {'yes' if r['success'] else 'no'} | {rates} | {angles} |")
    mc = data["monte_carlo"]
    lines += [
        "",
        f"### Monte Carlo, {mc['runs']} runs per row (seed {mc['seed']}), {mc['uncertainty']['description']}",
        "",
        "| preset | design | velocity | success | 95 % Wilson | track end | final error | states outside (final error) |",
        "|---|---|---|---:|---|---:|---:|---|",
    ]
    for e in mc["rows"]:
        f = e["failures"]
        lo, hi = e["wilson_95"]
        outside = ", ".join(f"{k} {v}" for k, v in f["final_error_states_outside_tolerance"].items() if v) or "-"
        lines.append(
            f"| {e['preset']} | {e['design']} | {e['velocity']} | {e['successes']}/{e['runs']} = {_pct(e['success_rate'])} | "
            f"[{_pct(lo)}, {_pct(hi)}] | {f['track_end']} | {f['final_error']} | {outside} |"
        )
    k = data["kalman_options"]
    lines += [
        "",
        f"Filter: kalman_accel_angle = {k['kalman_accel_angle']:g} rad/s^2, kalman_accel_cart = {k['kalman_accel_cart']:g} m/s^2. "
        f"Total wall time {data['wall_time_s']:.0f} s on {data['machine']['cpus']} CPUs.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per row (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the draws and of the noise (default 0)")
    ap.add_argument("--workers", type=int, default=0, help="threads of the Monte Carlo (default: one per CPU)")
    ap.add_argument("--velocity", nargs="+", default=["backward", "kalman"], choices=ESTIMATORS, help="estimators to compare")
    ap.add_argument("--kalman-accel-angle", type=float, default=None, help="process noise of the links (rad/s^2; default: Sensors')")
    ap.add_argument("--kalman-accel-cart", type=float, default=None, help="process noise of the cart (m/s^2; default: Sensors')")
    ap.add_argument("--kalman-tau", type=float, default=None, help="add rows: plain designs with this speed loop in the filter")
    ap.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    ap.add_argument("--quick", action="store_true", help="smoke run: at most 20 Monte Carlo runs")
    ap.add_argument("--out", default=str(HERE / "estimator_study.json"), help="JSON output file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    runs = min(args.runs, 20) if args.quick else args.runs
    kalman_kw = {k: v for k, v in (("kalman_accel_angle", args.kalman_accel_angle), ("kalman_accel_cart", args.kalman_accel_cart)) if v is not None}
    variants = _variants(list(args.velocity), kalman_kw, args.kalman_tau)
    ref = Sensors.paper_rig(velocity="kalman", **kalman_kw)

    t0 = time.perf_counter()
    designs = {name: _designs(name) for name in args.presets}
    print("1. rate estimation errors ...", file=sys.stderr, flush=True)
    s1 = study_rate_errors(designs, variants, args.seed)
    print("2. Monte Carlo ...", file=sys.stderr, flush=True)
    s2 = study_monte_carlo(designs, variants, runs, args.seed, args.workers)
    data: dict[str, Any] = {
        "description": (__doc__ or "").split("\n\n")[0],
        "quick": bool(args.quick),
        "kalman_options": {"kalman_accel_angle": ref.kalman_accel_angle, "kalman_accel_cart": ref.kalman_accel_cart, "kalman_tau": args.kalman_tau},
        "rate_errors": s1,
        "monte_carlo": s2,
        "wall_time_s": time.perf_counter() - t0,
    }
    write_study(data, args.out, markdown, "estimator_study.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
