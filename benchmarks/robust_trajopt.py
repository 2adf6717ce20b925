"""Robust trajectory optimisation: the ensemble reference against the nominal design, by Monte Carlo.

For each preset (``paper``, ``double``, ``triple``): the preset's design as shipped (``nominal``), the
same case's reference re-solved by the ensemble transcription with the draws' weight 0 (``hs
control``: the nominal Hermite-Simpson problem on the ensemble's mesh, so a difference between the
two is the mesh and the transcription, not the robustness) and ensemble references
(:func:`swingup.analysis.robust_reference`) over a grid of draw weights and numbers of draws, plus
the open-loop ensemble (the draws without feedback) at one setting, and the nominal optimum of the best
ensemble's basin (``basin``: the nominal problem solved from the best ensemble solution, which
separates the shaping from the choice of a local optimum). Every design keeps the preset's
``Q``, ``R``, estimator (backward differences) and model (the cart acceleration as input); only the
reference differs.

The Monte Carlo is the standard uncertainty of :data:`swingup.analysis.STANDARD_UNCERTAINTY` (+/-5 %
on every link parameter, speed-loop ``tau`` uniform in [5, 20] ms, 0.01 rad initial angle offsets)
on the paper's rig (speed loop, 2048 counts per revolution, 10 um cart encoder, backward
differences). The ensemble's draws come from the same +/-5 % (seed 0 of
:func:`~swingup.analysis.ensemble_draws`, not the Monte Carlo's draws). Screening: ``--screen-runs``
(200) on **seed 1**; the best variant of the screening per preset, the nominal and the control are
then run on **seed 0** with ``--runs`` (200 and ``--final-runs``, 1000), so the final numbers are not
those the choice was made on; the final designs also with exact sensors (standard uncertainty) and
on the link parameters alone (ideal drive, exact sensors, no offsets), which is what the ensemble
models.

Usage: ``python benchmarks/robust_trajopt.py [--presets paper,double,triple] [--weights 3,10,30]
[--draws 4,8] [--screen-runs 200] [--runs 200] [--final-runs 1000]``; writes
``benchmarks/robust_trajopt.json`` and prints Markdown tables. ``--roa PRESET:DRAWS:WEIGHT``
instead estimates the region of attraction (:func:`swingup.analysis.region_of_attraction`, on the
paper's rig at nominal parameters) of the preset's nominal design and of that ensemble design
(``benchmarks/robust_trajopt_roa.json``). ``--aware`` makes every design actuator-aware (the model
with the speed loop, ``tau`` = 10 ms), whose draws vary ``tau`` within [5, 20] ms as well
(``benchmarks/robust_trajopt_aware.json``: ``--presets triple --aware --weights 3 --draws 4``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from apparatus_study import write_study

from swingup.analysis import STANDARD_UNCERTAINTY, Uncertainty, monte_carlo, region_of_attraction, robust_reference
from swingup.pipeline import Design, apparatus_design, design, get_case
from swingup.simulation.apparatus import Scenario, Sensors
from swingup.trajectory import EnsembleOptions, solve_ensemble

HERE = Path(__file__).resolve().parent
INTERVALS = {"paper": 100, "double": 200, "triple": 300}  # uniform Hermite-Simpson intervals of the ensemble
SCREEN_SEED, FINAL_SEED = 1, 0
PARAMS_ONLY = Uncertainty(tau_range=None, angle_offset=0.0)  # the +/-5 % link parameters alone


def _loadavg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return "n/a"


def _info(d: Design) -> dict[str, Any]:
    t = np.arange(0.0, d.case.problem.T + 1e-9, 1e-3)
    X, U = d.trajectory.evaluate(t)
    xi = d.system.state_index("x")
    return {
        "objective": float(d.trajectory.stats.objective),
        "max_abs_x_m": float(np.abs(X[:, xi]).max()),
        "max_abs_u": float(np.abs(U).max()),
        "max_abs_K": float(np.abs(d.gains.K).max()),
    }


def _mc(d: Design, runs: int, seed: int, scenario: Scenario | None = None, uncertainty: Uncertainty = STANDARD_UNCERTAINTY) -> dict[str, Any]:
    t0 = time.perf_counter()
    sc = Scenario.paper_rig(tau=0.01) if scenario is None else scenario
    r = monte_carlo(d, sc, uncertainty, runs=runs, seed=seed, workers=1)
    lo, hi = r.interval
    return {"runs": runs, "seed": seed, "success": r.success_rate, "ci95": [lo, hi], "time_s": time.perf_counter() - t0, "load": _loadavg()}


def study(name: str, weights: list[float], draws: list[int], screen_runs: int, runs: list[int], aware: bool = False) -> dict[str, Any]:
    print(f"{name}: nominal design ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    d0 = apparatus_design(get_case(name), aware=True, tau=0.01) if aware else design(get_case(name))
    rows: list[dict[str, Any]] = [{"key": "nominal", "label": f"{name} preset as shipped", "design_s": time.perf_counter() - t0, **_info(d0)}]
    designs: dict[str, Design] = {"nominal": d0}
    N = INTERVALS[name]
    variants: list[tuple[str, str, dict[str, Any]]] = [("hs_control", f"ensemble weight 0 (Hermite-Simpson, {N} intervals)", {"draws": 4, "weight": 0.0})]
    for k in draws:
        for w in weights:
            variants.append((f"ens_K{k}_w{w:g}", f"ensemble, {k} draws, weight {w:g}", {"draws": k, "weight": w}))
    mid = weights[len(weights) // 2]
    open_kw = {"draws": draws[0], "weight": mid, "open_loop": True}
    variants.append((f"open_K{draws[0]}_w{mid:g}", f"open-loop ensemble, {draws[0]} draws, weight {mid:g}", open_kw))
    for key, label, kw in variants:
        print(f"{name}: {label} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            res = robust_reference(d0, n_intervals=N, **kw)
        except Exception as exc:  # noqa: BLE001 - a failed solve is a result of the study
            rows.append({"key": key, "label": label, "error": f"{type(exc).__name__}: {exc}", "design_s": time.perf_counter() - t0})
            continue
        designs[key] = res.design
        it = res.report()["iterations"][-1]
        rows.append(
            {
                "key": key, "label": label, "design_s": time.perf_counter() - t0, "load": _loadavg(),
                "ipopt_iterations": it["ipopt_iterations"], "nominal_cost": it["nominal_cost"],
                "mean_draw_cost": it["mean_draw_cost"], **_info(res.design),
            }
        )
    for row in rows:
        if row["key"] in designs:
            row["screen"] = _mc(designs[row["key"]], screen_runs, SCREEN_SEED)
    ens = [r for r in rows if r["key"].startswith("ens_") and "screen" in r]
    best = max(ens, key=lambda r: r["screen"]["success"]) if ens else None
    final_keys = ["nominal", "hs_control"]
    if best:
        # the nominal optimum of the best ensemble's basin: without draws, from its solution
        bd = designs[best["key"]]
        q = bd.system.param_values.size
        t0 = time.perf_counter()
        traj = solve_ensemble(bd.case.problem, np.zeros((0, q)), None, EnsembleOptions(n_intervals=N), guess=bd.trajectory)
        designs["basin"] = design(bd.case, trajectory=traj)
        rows.append(
            {"key": "basin", "label": "nominal optimum in the best ensemble's basin", "design_s": time.perf_counter() - t0,
             "ipopt_iterations": traj.stats.iterations, "nominal_cost": traj.nominal_cost, **_info(designs["basin"])}
        )
        final_keys += ["basin", best["key"]]
    for row in rows:
        if row["key"] in final_keys and row["key"] in designs:
            row["final"] = [_mc(designs[row["key"]], n, FINAL_SEED) for n in runs]
            row["final_exact_sensors"] = _mc(designs[row["key"]], runs[-1], FINAL_SEED, Scenario.paper_rig(tau=0.01).replace(sensors=Sensors()))
            # the parameters alone: an ideal drive, or for an aware design its speed loop at the nominal tau
            ideal = Scenario.paper_rig(tau=0.01).replace(sensors=Sensors()) if aware else Scenario()
            row["final_params_only"] = _mc(designs[row["key"]], runs[-1], FINAL_SEED, ideal, PARAMS_ONLY)
    return {"preset": name, "intervals": N, "best": best["key"] if best else None, "rows": rows}


def roa_study(spec: str, samples: int, validate: int) -> dict[str, Any]:
    """The region of attraction (:func:`swingup.analysis.region_of_attraction`) of the nominal design
    and of one ensemble design (``PRESET:DRAWS:WEIGHT``) on the paper's rig at nominal parameters."""
    name, k, w = spec.split(":")
    d0 = design(get_case(name))
    res = robust_reference(d0, n_intervals=INTERVALS[name], draws=int(k), weight=float(w))
    q = d0.system.param_values.size
    basin = solve_ensemble(d0.case.problem, np.zeros((0, q)), None, EnsembleOptions(n_intervals=INTERVALS[name]), guess=res.design.trajectory)
    rows = []
    designs = (
        ("nominal", d0),
        ("nominal optimum in the ensemble's basin", design(d0.case, trajectory=basin)),
        (f"ensemble, {k} draws, weight {w}", res.design),
    )
    for label, d in designs:
        print(f"{name}: region of attraction, {label} ...", file=sys.stderr, flush=True)
        roa = region_of_attraction(d, Scenario.paper_rig(tau=0.01), samples=samples, seed=0, validate=validate, workers=1)
        rep = roa.report()
        rows.append({"design": label, "time_s": roa.wall_time, "load": _loadavg(), "objective": float(d.trajectory.stats.objective), **rep})
    return {"preset": name, "samples": samples, "validate": validate, "rows": rows}


def _roa_markdown(data: dict[str, Any]) -> str:
    out = [f"\n### Region of attraction, {data['preset']} ({data['samples']} successes inside, seed 0)\n"]
    out.append("| design | rho | max angle extent (rad) | cart extent (m) | box phi1 (rad) | validation | runs |")
    out.append("|---|---|---|---|---|---|---|")
    for r in data["rows"]:
        if r["rho"] <= 0:
            out.append(f"| {r['design']} | 0 (nominal start fails) | - | - | - | - | {r['runs']} |")
            continue
        ext = r["extent"]
        ang = max(v for kk, v in ext.items() if kk.startswith("phi"))
        val = r.get("validation")
        v = f"{val['successes']}/{val['runs']}" if val else "-"
        bp = r["box"]["phi1"]
        out.append(f"| {r['design']} | {r['rho']:.4g} | {ang:.3g} | {ext['x']:.3g} | [{bp[0]:.3g}, {bp[1]:.3g}] | {v} | {r['runs']} |")
    return "\n".join(out)


def _pct(m: dict[str, Any]) -> str:
    lo, hi = m["ci95"]
    return f"{100 * m['success']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _markdown(data: dict[str, Any]) -> str:
    out = []
    for st in data["studies"]:
        out.append(f"\n### {st['preset']} (screening: {data['screen_runs']} runs, seed {SCREEN_SEED})\n")
        out.append("| design | nominal running cost | mean draw cost | max abs K | max abs x (m) | IPOPT its | design (s) | screening success |")
        out.append("|---|---|---|---|---|---|---|---|")
        for r in st["rows"]:
            if "error" in r:
                out.append(f"| {r['label']} | failed: {r['error'][:80]} | | | | | {r['design_s']:.1f} | - |")
                continue
            out.append(
                f"| {r['label']}{' (best)' if r['key'] == st['best'] else ''} | {r.get('nominal_cost', r['objective']):.2f} | "
                f"{r.get('mean_draw_cost', float('nan')):.3g} | {r['max_abs_K']:.0f} | {r['max_abs_x_m']:.3f} | "
                f"{r.get('ipopt_iterations', '-')} | {r['design_s']:.1f} | {_pct(r['screen']) if 'screen' in r else '-'} |"
            )
        out.append(f"\nFinal (seed {FINAL_SEED}):\n")
        n_last = data["runs"][-1]
        drive = "speed loop at the nominal tau" if data.get("aware") else "ideal drive"
        out.append(
            "| design | " + " | ".join(f"paper's rig, {n} runs" for n in data["runs"])
            + f" | exact sensors, {n_last} runs | link parameters only ({drive}, exact sensors), {n_last} runs |"
        )
        out.append("|---|" + "---|" * (len(data["runs"]) + 2))
        for r in st["rows"]:
            if "final" in r:
                cells = [_pct(m) for m in r["final"]] + [_pct(r["final_exact_sensors"]), _pct(r["final_params_only"])]
                out.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--presets", default="paper,double,triple")
    ap.add_argument("--weights", default="3,10,30")
    ap.add_argument("--draws", default="4,8")
    ap.add_argument("--screen-runs", type=int, default=200)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--final-runs", type=int, default=1000)
    ap.add_argument("--aware", action="store_true", help="actuator-aware designs (tau = 10 ms); the draws then vary tau too")
    ap.add_argument("--roa", metavar="PRESET:DRAWS:WEIGHT", help="only the region of attraction of the nominal and this ensemble design")
    ap.add_argument("--roa-samples", type=int, default=100)
    ap.add_argument("--out", default=None, help="JSON output (default robust_trajopt.json, with --roa robust_trajopt_roa.json)")
    args = ap.parse_args(argv)
    if args.roa:
        data = roa_study(args.roa, args.roa_samples, 100)
        write_study(data, args.out or str(HERE / "robust_trajopt_roa.json"), _roa_markdown, "robust_trajopt.py", argv)
        return 0
    weights = [float(v) for v in args.weights.split(",")]
    draws = [int(v) for v in args.draws.split(",")]
    runs = [args.runs, args.final_runs]
    t0 = time.perf_counter()
    studies = [study(p, weights, draws, args.screen_runs, runs, args.aware) for p in args.presets.split(",")]
    data = {
        "aware": args.aware,
        "screen_runs": args.screen_runs, "runs": runs, "weights": weights, "draws": draws,
        "uncertainty": STANDARD_UNCERTAINTY.describe(), "studies": studies, "wall_time_s": time.perf_counter() - t0,
    }
    write_study(data, args.out or str(HERE / "robust_trajopt.json"), _markdown, "robust_trajopt.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
