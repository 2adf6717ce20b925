"""The designs on the simulated real apparatus: the measured numbers behind the README (issue 5).

Three studies, all on :mod:`swingup.simulation.apparatus` (speed loop ``1/(tau s + 1)`` driven by the
integral of ``u``, encoders, numerical velocities, hard track ends):

1. ``paper_rig``: the paper's single-pendulum design (``design("paper")``) on the speed-loop plant
   (``tau`` = 10 ms) with the paper's encoders (2048 counts per revolution, 10 um per count) and
   backward-difference velocities: success, final errors, track use.
2. ``actuator``: the double and the triple preset on the speed-loop plant with ``tau`` = 50 ms, the plain
   design (on the acceleration model) against the actuator-aware design
   (``actuator_aware_case(get_case(name), 0.05)``), each with exact sensors, with the paper's encoders
   and backward differences, and with the encoders and the filtered derivative; the plain design on
   the ideal drive is the reference row. Success and why a run fails (track end, divergence, final
   error with the states outside their tolerance).
3. ``monte_carlo``: ``--runs`` runs per preset (paper, double, triple), plain against actuator-aware
   (design ``tau`` = 10 ms), on the paper's rig under the standard uncertainty of
   :data:`swingup.analysis.STANDARD_UNCERTAINTY` (+/-5 % on every link parameter, ``tau``
   uniform in [5, 20] ms, initial angle offsets uniform within +/-0.01 rad): success rate with its
   95 % Wilson interval, causes of failure, wall time (after a warm-up that compiles the loop).
4. ``attribution`` (supplementary): the triple preset on the same rig (``tau`` = 10 ms) with exact
   sensors and with the encoders, under one source of the standard uncertainty at a time
   (parameters, ``tau``, initial offsets), next to the nominal run: which source breaks it.

A failed run whose command exceeded ``|u|`` = 1000 m/s^2 is counted as a runaway as well: the closed
loop blew up numerically (finite but huge states) until the cart passed a track end.

Every run is judged by :class:`swingup.simulation.ApparatusCriteria` (defaults: over the last
0.5 s every angle within 0.05 rad of the upright, the cart within 5 cm, every rate within 0.5 per
second; no track end hit, no divergence). A Monte Carlo run ``i`` is replayed by
``swingup robust --preset NAME [--aware --design-tau 0.01] --seed S --replay i``.

Usage: ``python benchmarks/apparatus_study.py [--runs 1000] [--seed 0] [--quick] [--out FILE]``;
writes the numbers as JSON and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swingup import __version__
from swingup.analysis import STANDARD_UNCERTAINTY, Uncertainty, monte_carlo, wilson_interval
from swingup.cli._common import json_safe
from swingup.pipeline import Design, actuator_aware_case, design, get_case
from swingup.simulation import ApparatusCriteria
from swingup.simulation.apparatus import ApparatusResult, Drive, Scenario, Sensors, simulate_apparatus

HERE = Path(__file__).resolve().parent
PRESETS = ("paper", "double", "triple")
CHAIN_PRESETS = ("double", "triple")
RIG_TAU = 0.01  # study 1 and the design tau of the aware designs of study 3 (s)
SLOW_TAU = 0.05  # study 2 (s)
RUNAWAY_U = 1e3  # |u| (m/s^2) above which a failed run is a numerical runaway, not a physical motion


# ------------------------------------------------------------------------------------------- helpers




def _tolerances(names: tuple[str, ...], angle_mask: np.ndarray, crit: ApparatusCriteria) -> np.ndarray:
    """The tolerance of every state under the criteria (angles, rates, positions)."""
    tol = np.where(angle_mask, crit.angle_tol, crit.position_tol)
    return np.where(np.array([s.startswith("d") for s in names]), crit.rate_tol, tol)


def _unit(name: str, angles: dict[str, bool]) -> str:
    """The unit of a state; a rate ``dq`` takes the kind of its position ``q``."""
    if name.startswith("d") and name[1:] in angles:
        return "rad/s" if angles[name[1:]] else "m/s"
    return "rad" if angles.get(name, False) else "m"


def _cause(success: bool, hit_stop: bool, failed_at: float | None, diverged: bool, over: list[str]) -> str:
    """Why a run failed (or ``"-"``)."""
    if success:
        return "-"
    if hit_stop:
        return f"track end at t = {failed_at:.3f} s"
    if diverged:
        return "diverged"
    return "final error: " + ", ".join(over)


def _single_run(res: ApparatusResult) -> dict[str, Any]:
    """One apparatus run: outcome, the cause of a failure, final and window errors, track use."""
    with np.errstate(over="ignore", invalid="ignore"):
        m = res.metrics()
    names = res.state_names
    ang = dict(zip(names, res.angle_mask.tolist(), strict=True))
    tol = _tolerances(names, res.angle_mask, res.criteria)
    we = res.window_error()
    over = [
        f"{k} {we[i]:.3g} {_unit(k, ang)} > {tol[i]:g}"
        for i, k in enumerate(names)
        if not (np.isfinite(we[i]) and we[i] <= tol[i])
    ]
    xi = names.index("x")
    return {
        "success": bool(m["success"]),
        "cause": _cause(bool(m["success"]), bool(m["hit_stop"]), m["failed_at"], bool(m["diverged"]), over),
        "hit_stop": bool(m["hit_stop"]),
        "failed_at": m["failed_at"],
        "diverged": bool(m["diverged"]),
        "states_outside_tolerance": [k for i, k in enumerate(names) if not (np.isfinite(we[i]) and we[i] <= tol[i])],
        "track_use": m["track_use"],
        "max_abs_x_m": float(np.nanmax(np.abs(res.x[:, xi]))),
        "track_m": res.track,
        "final_error": m["final_error"],
        "window_error": m["window_error"],
        "tolerance": dict(zip(names, map(float, tol), strict=True)),
        "estimate_rms": m["estimate_rms"],
        "max_abs_u": m["max_abs_u"],
        "max_abs_a": m["max_abs_a"],
        "wall_time_s": res.wall_time,
    }


def _sensor_variants() -> dict[str, Sensors]:
    return {
        "exact": Sensors(),
        "encoders_backward": Sensors.paper_rig(),
        "encoders_filtered": Sensors.paper_rig(velocity="filtered"),
    }


SENSOR_LABEL = {
    "exact": "exact",
    "encoders_backward": "encoders + backward diff.",
    "encoders_filtered": "encoders + filtered diff.",
}


def _design(case: Any) -> tuple[Design, float]:
    t0 = time.perf_counter()
    d = design(case)
    return d, time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------- studies


def study_paper_rig(seed: int) -> dict[str, Any]:
    """1. The paper's design on the paper's rig (speed loop 10 ms, encoders, backward differences)."""
    d, t_design = _design("paper")
    scenario = Scenario.paper_rig(tau=RIG_TAU)
    res = simulate_apparatus(d, scenario, seed=seed)
    ideal = simulate_apparatus(d, Scenario(), seed=seed)
    return {
        "case": "paper",
        "scenario": dataclasses.asdict(scenario),
        "design_time_s": t_design,
        "result": _single_run(res),
        "reference_ideal_drive_exact_sensors": _single_run(ideal),
    }


def study_actuator(seed: int, presets: tuple[str, ...] = CHAIN_PRESETS) -> dict[str, Any]:
    """2. Plain against actuator-aware design on the 50 ms speed loop, per sensor set."""
    out: dict[str, Any] = {"tau": SLOW_TAU, "presets": {}}
    for name in presets:
        plain, tp = _design(name)
        aware, ta = _design(actuator_aware_case(get_case(name), SLOW_TAU))
        rows: list[dict[str, Any]] = []
        ref = simulate_apparatus(plain, Scenario(), seed=seed)
        rows.append({"design": "plain", "drive": "ideal", "sensors": "exact", **_single_run(ref)})
        for label, d in (("plain", plain), ("aware", aware)):
            for skey, sensors in _sensor_variants().items():
                sc = Scenario(drive=Drive.speed_loop(SLOW_TAU), sensors=sensors)
                res = simulate_apparatus(d, sc, seed=seed)
                rows.append({"design": label, "drive": f"speed_loop tau={SLOW_TAU:g}", "sensors": skey, **_single_run(res)})
        out["presets"][name] = {
            "design_time_s": {"plain": tp, "aware": ta},
            "aware_state_names": list(aware.gains.state_names),
            "filter_tc_s": Sensors.paper_rig(velocity="filtered").filter_tc,
            "runs": rows,
        }
    return out


def _mc_entry(d: Design, scenario: Scenario, uncertainty: Uncertainty, runs: int, seed: int, workers: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    monte_carlo(d, scenario, uncertainty, runs=2, seed=seed, workers=1)  # compile the loop, warm up
    t_warm = time.perf_counter() - t0
    mc = monte_carlo(d, scenario, uncertainty, runs=runs, seed=seed, workers=workers)
    rep = mc.report(k_worst=3)
    hit = mc.array("hit_stop").astype(bool)
    div = mc.array("diverged").astype(bool)
    ok = mc.array("success").astype(bool)
    names = mc.state_names
    tol = _tolerances(names, mc.angle_mask, scenario.criteria)
    we = mc.array("window_error")
    final_only = ~ok & ~hit & ~div
    outside = {k: int(np.sum(final_only & ~(we[:, i] <= tol[i]))) for i, k in enumerate(names)}
    fail_t = mc.array("failed_at")[hit]
    runaway = mc.array("max_abs_u") > RUNAWAY_U
    lo, hi = mc.interval
    assert (lo, hi) == wilson_interval(mc.successes, mc.runs, 0.95)
    return {
        "runs": mc.runs,
        "successes": mc.successes,
        "success_rate": mc.success_rate,
        "wilson_95": [lo, hi],
        "failures": {
            "total": int(np.sum(~ok)),
            "track_end": int(hit.sum()),
            "track_end_after_runaway": int(np.sum(hit & runaway)),
            "diverged": int(np.sum(div & ~hit)),
            "final_error": int(final_only.sum()),
            "final_error_states_outside_tolerance": outside,
        },
        "track_end_time_s": {
            "min": float(fail_t.min()) if fail_t.size else None,
            "median": float(np.median(fail_t)) if fail_t.size else None,
            "max": float(fail_t.max()) if fail_t.size else None,
        },
        "track_use": rep["track_use"],
        "final_error_abs": rep["final_error_abs"],
        "final_angle_error_abs_successful": rep["final_angle_error_abs_successful"],
        "worst": rep["worst"],
        "steps_per_run": int(mc.t.size - 1),
        "wall_time_s": mc.wall_time,
        "warmup_s": t_warm,
        "per_run_ms": 1e3 * mc.wall_time / mc.runs,
    }


def study_attribution(runs: int, seed: int, workers: int, preset: str = "triple") -> dict[str, Any]:
    """4. Which part of the standard uncertainty breaks a preset: one source at a time."""
    std = STANDARD_UNCERTAINTY
    sources = {
        "standard": std,
        "parameters only": Uncertainty(param_rel=std.param_rel, tau_range=None, angle_offset=0.0),
        "tau only": Uncertainty(param_rel=0.0, tau_range=std.tau_range, angle_offset=0.0),
        "offset only": Uncertainty(param_rel=0.0, tau_range=None, angle_offset=std.angle_offset),
    }
    sensors = {k: v for k, v in _sensor_variants().items() if k in ("exact", "encoders_backward")}
    plain, _ = _design(preset)
    aware, _ = _design(actuator_aware_case(get_case(preset), RIG_TAU))
    rows: list[dict[str, Any]] = []
    for label, d in (("plain", plain), ("aware", aware)):
        for skey, sens in sensors.items():
            sc = Scenario(drive=Drive.speed_loop(RIG_TAU), sensors=sens)
            nominal = _single_run(simulate_apparatus(d, sc, seed=seed))
            rows.append({"design": label, "sensors": skey, "uncertainty": "none (nominal run)", "nominal": nominal})
            for uname, unc in sources.items():
                print(f"  attribution: {preset} {label} {skey} {uname} ...", file=sys.stderr, flush=True)
                e = _mc_entry(d, sc, unc, runs, seed, workers)
                for k in ("worst", "final_error_abs", "final_angle_error_abs_successful"):
                    e.pop(k)
                rows.append({"design": label, "sensors": skey, "uncertainty": uname, **e})
    return {"preset": preset, "runs": runs, "seed": seed, "aware_design_tau": RIG_TAU, "rows": rows}


def study_monte_carlo(runs: int, seed: int, workers: int, presets: tuple[str, ...] = PRESETS) -> dict[str, Any]:
    """3. Monte Carlo on the paper's rig under the standard uncertainty, plain against aware."""
    scenario = Scenario.paper_rig(tau=RIG_TAU)
    unc = STANDARD_UNCERTAINTY
    out: dict[str, Any] = {
        "runs": runs,
        "seed": seed,
        "workers": workers,
        "scenario": dataclasses.asdict(scenario),
        "uncertainty": {**dataclasses.asdict(unc), "description": unc.describe()},
        "aware_design_tau": RIG_TAU,
        "presets": {},
    }
    for name in presets:
        plain, tp = _design(name)
        aware, ta = _design(actuator_aware_case(get_case(name), RIG_TAU))
        entry: dict[str, Any] = {"design_time_s": {"plain": tp, "aware": ta}}
        for label, d in (("plain", plain), ("aware", aware)):
            print(f"  monte carlo: {name} {label} ({runs} runs) ...", file=sys.stderr, flush=True)
            entry[label] = _mc_entry(d, scenario, unc, runs, seed, workers)
            e = entry[label]
            print(f"    {e['successes']}/{e['runs']} in {e['wall_time_s']:.1f} s", file=sys.stderr, flush=True)
        out["presets"][name] = entry
    return out


# ---------------------------------------------------------------------------------------------- tables


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def markdown(data: dict[str, Any]) -> str:
    lines: list[str] = []
    p = data["paper_rig"]
    r = p["result"]
    lines += [
        "### 1. The paper's design on the paper's rig",
        "",
        f"Speed loop tau = {1e3 * RIG_TAU:g} ms, 2048 counts/rev, 10 um/count, backward differences: "
        f"**{'swings up' if r['success'] else 'fails'}** ({r['cause']}); track use {100 * r['track_use']:.1f} % "
        f"(max |x| = {r['max_abs_x_m']:.4f} m of {r['track_m']:g} m), max |u| = {r['max_abs_u']:.2f} m/s^2.",
        "",
        "| state | error at t_end | max error, last 0.5 s | tolerance |",
        "|---|---:|---:|---:|",
    ]
    for k, v in r["final_error"].items():
        lines.append(f"| {k} | {v:.3g} | {r['window_error'][k]:.3g} | {r['tolerance'][k]:g} |")
    a = data["actuator"]
    lines += [
        "",
        f"### 2. Plain vs actuator-aware design on the speed loop, tau = {1e3 * a['tau']:g} ms",
        "",
        "| preset | design | drive | sensors | success | track use | cause of failure |",
        "|---|---|---|---|---|---:|---|",
    ]
    for name, pe in a["presets"].items():
        for row in pe["runs"]:
            drive = "ideal" if row["drive"] == "ideal" else f"speed loop {1e3 * a['tau']:g} ms"
            lines.append(
                f"| {name} | {row['design']} | {drive} | {SENSOR_LABEL[row['sensors']]} | "
                f"{'yes' if row['success'] else 'no'} | {100 * row['track_use']:.1f} % | {row['cause']} |"
            )
    mc = data["monte_carlo"]
    lines += [
        "",
        f"### 3. Monte Carlo, {mc['runs']} runs per preset and design (seed {mc['seed']})",
        "",
        f"Paper's rig (2048 counts/rev, 10 um/count, backward differences), {mc['uncertainty']['description']}; "
        f"aware designs on tau = {1e3 * mc['aware_design_tau']:g} ms.",
        "",
        "| preset | design | success | 95 % Wilson | track end (runaway) | diverged | final error | median track use | wall time |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for name, pe in mc["presets"].items():
        for label in ("plain", "aware"):
            e = pe[label]
            f = e["failures"]
            lo, hi = e["wilson_95"]
            tu = e["track_use"].get("p50")
            lines.append(
                f"| {name} | {label} | {e['successes']}/{e['runs']} = {_pct(e['success_rate'])} | "
                f"[{_pct(lo)}, {_pct(hi)}] | {f['track_end']} ({f['track_end_after_runaway']}) | {f['diverged']} | {f['final_error']} | "
                f"{'-' if tu is None else f'{100 * tu:.1f} %'} | {e['wall_time_s']:.1f} s |"
            )
    lines += [
        "",
        f"Runaway: a failed run whose command exceeded |u| = {RUNAWAY_U:g} m/s^2 (a numerical blow-up of the "
        "closed loop that ended when the cart passed a track end).",
    ]
    at = data.get("attribution")
    if at:
        lines += [
            "",
            f"### 4. {at['preset']}: one source of the standard uncertainty at a time ({at['runs']} runs each)",
            "",
            "| design | sensors | uncertainty | success | 95 % Wilson | track end (runaway) | final error |",
            "|---|---|---|---:|---|---:|---:|",
        ]
        for row in at["rows"]:
            if "nominal" in row:
                nm = row["nominal"]
                lines.append(
                    f"| {row['design']} | {SENSOR_LABEL[row['sensors']]} | none (nominal run) | "
                    f"{'yes' if nm['success'] else 'no'} | | | {nm['cause']} |"
                )
                continue
            f = row["failures"]
            lo, hi = row["wilson_95"]
            lines.append(
                f"| {row['design']} | {SENSOR_LABEL[row['sensors']]} | {row['uncertainty']} | "
                f"{row['successes']}/{row['runs']} = {_pct(row['success_rate'])} | [{_pct(lo)}, {_pct(hi)}] | "
                f"{f['track_end']} ({f['track_end_after_runaway']}) | {f['final_error']} |"
            )
    lines += ["", f"Total wall time of the study: {data['wall_time_s']:.0f} s on {data['machine']['cpus']} CPUs."]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ main


def _git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def machine() -> dict[str, Any]:
    """What a study ran on (shared by the studies in this folder)."""
    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "swingup": __version__,
        "commit": _git_commit(),
    }


def write_study(data: dict[str, Any], out: str | Path, markdown_of: Any, script: str, argv: list[str] | None) -> None:
    """Add the machine, the command and the Markdown tables to ``data``; write the JSON and print the tables."""
    data["machine"] = machine()
    data["command"] = " ".join(["python", f"benchmarks/{script}", *(argv if argv is not None else sys.argv[1:])])
    md = markdown_of(data)
    data["markdown"] = md
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(data), indent=2) + "\n")
    print(md)
    print(f"\nwritten {path}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per preset and design (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the draws and of the noise (default 0)")
    ap.add_argument("--quick", action="store_true", help="smoke run: at most 20 Monte Carlo runs, paper and double only")
    ap.add_argument("--workers", type=int, default=0, help="threads of the Monte Carlo (default: one per CPU)")
    ap.add_argument("--out", default=str(HERE / "apparatus_study.json"), help="JSON output file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    runs = min(args.runs, 20) if args.quick else args.runs
    presets = ("paper", "double") if args.quick else PRESETS
    chains = ("double",) if args.quick else CHAIN_PRESETS

    t0 = time.perf_counter()
    print("1. paper design on the paper's rig ...", file=sys.stderr, flush=True)
    s1 = study_paper_rig(args.seed)
    print("2. plain vs actuator-aware, tau = 50 ms ...", file=sys.stderr, flush=True)
    s2 = study_actuator(args.seed, chains)
    print("3. Monte Carlo ...", file=sys.stderr, flush=True)
    s3 = study_monte_carlo(runs, args.seed, args.workers, presets)
    print("4. triple: one source of the uncertainty at a time ...", file=sys.stderr, flush=True)
    s4 = study_attribution(runs, args.seed, args.workers, "double" if args.quick else "triple")
    data: dict[str, Any] = {
        "description": (__doc__ or "").split("\n\n")[0],
        "quick": bool(args.quick),
        "criteria": dataclasses.asdict(ApparatusCriteria()),
        "paper_rig": s1,
        "actuator": s2,
        "monte_carlo": s3,
        "attribution": s4,
        "runaway_abs_u": RUNAWAY_U,
        "wall_time_s": time.perf_counter() - t0,
    }
    write_study(data, args.out, markdown, "apparatus_study.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
