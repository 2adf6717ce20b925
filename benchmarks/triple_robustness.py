"""What makes the triple preset robust on the simulated apparatus: screening and final Monte Carlo.

The triple preset swings up in only about a quarter of the Monte Carlo runs of
``benchmarks/apparatus_study.py`` under the standard uncertainty. This study measures what a user can
change (the planning bound on the track, the horizon, the collocation mesh, the running cost, the
LQR weights) and which combination to ship (``examples/triple_robust.toml``).

Every candidate runs on the paper's rig (speed loop, nominal ``tau`` = 10 ms, 2048 counts per
revolution, 10 um per count, backward-difference velocities) with the **physical track kept at
0.52 m** (``[plant] track = 0.52``) whatever the planning bound, under the standard uncertainty of
:data:`swingup.analysis.STANDARD_UNCERTAINTY` (+/-5 % on every link parameter, ``tau``
uniform in [5, 20] ms, initial angle offsets within +/-0.01 rad), seed 0. Screening: 200 runs per
candidate; final: 1000 runs for the baseline and the best three candidates of the screening. A run is
judged by the default :class:`~swingup.simulation.ApparatusCriteria` (over the last 0.5 s
every angle within 0.05 rad, the cart within 5 cm, every rate within 0.5 per second; no track end
hit). Success rates come with their 95 % Wilson interval; a failed run is classified as a track-end
hit (with the runaways among them: ``|u|`` above 1000 m/s^2), divergence, or a final error (with the
states outside their tolerance).

Candidates (the letter is the group of the question they answer):

* ``baseline``: the triple preset as shipped (``T`` = 3 s, ``|x| <= 0.5`` m planned, 300 intervals).
* (a) a reserve on the track: ``[problem] track`` = 0.40 / 0.35 m, physical track 0.52 m; and the
  pitfall row ``track 0.40, no [plant] track``: the library then puts the hard stop at
  ``track + Case.track_margin`` = 0.42 m.
* (b) horizons ``T`` = 3.5 and 4 s.
* (c) running cost ``u^2 + w x^2`` (``w`` = 30, 100; Python API only, there is no TOML key for it).
* (d) weights: ``R`` = 0.1 and 3 (higher and lower gains), ``Q`` on the angles x 10, on ``x`` x 10;
  ``Q``/``R`` tuned by :func:`swingup.tuning.tune` against mismatch scenarios (``L1`` +5 %, ``L2``
  -5 %, both, an initial offset) on the design model (with ``Case.track_margin`` set so that the
  tuning's track end is the physical 0.52 m). On the preset's trajectory the tuner refuses to start:
  the preset's weights already diverge on a mismatch scenario; the row records its message.
* (m) the collocation mesh: ``n_intervals`` = 600 at ``T`` = 3 s (the solver then lands in another
  local optimum of the transition).
* (e) combinations: ``T`` = 4 s with a reserve (track 0.35 m on 600 intervals, track 0.30 m on the
  default 400), and those trajectories with weights found by a random search that maximises the
  Monte Carlo success rate on **seed 1** (independent draws; the screening and the final numbers are
  on seed 0).
* (h) not a design change, for reference: the recommended design with 4096-count angle encoders.

Usage: ``python benchmarks/triple_robustness.py [--screen-runs 200] [--final-runs 1000] [--quick]``;
writes ``benchmarks/triple_robustness.json`` and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from apparatus_study import write_study

from swingup.analysis import STANDARD_UNCERTAINTY, monte_carlo, wilson_interval
from swingup.errors import ConfigError
from swingup.io import ExperimentConfig, load_config, scenario_from_config, uncertainty_from_config
from swingup.pipeline import Case, Design, design
from swingup.simulation.apparatus import apparatus_for
from swingup.tuning import Scenario as TuningScenario
from swingup.tuning import SearchOptions, tune

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RECOMMENDED = ROOT / "examples" / "triple_robust.toml"
PHYSICAL_TRACK = 0.52  # m, the rig's hard stops (the triple preset's 0.5 m plus its 0.02 m margin)
RUNAWAY_U = 1e3  # m/s^2
SEED = 0  # draws of the screening and of the final runs
SEARCH_SEED = 1  # draws the weight search scores its candidates on
RIG = f"[plant]\ntrack = {PHYSICAL_TRACK}\n"


# ------------------------------------------------------------------------------------------- helpers




def _diag_toml(Q: np.ndarray, R: np.ndarray) -> str:
    q = ", ".join(f"{v:.4g}" for v in np.diag(Q))
    return f"[lqr]\nQ = [{q}]\nR = {float(R[0, 0]):.4g}\n"


def _x_cost(w: float, xi: int) -> Callable[[Any, Any, Any], Any]:
    def cost(x: Any, u: Any, p: Any) -> Any:
        return ca.sumsqr(u) + w * x[xi] ** 2

    return cost


@dataclasses.dataclass
class Candidate:
    key: str
    group: str
    label: str
    toml: str  # the experiment file (without the preset line)
    x_cost: float | None = None  # running cost u^2 + w x^2 (Python API)
    weights: str | None = None  # "tune:<base key>" or "search:<base key>": weights from a search on that design
    note: str = ""


def candidates() -> list[Candidate]:
    return [
        Candidate("baseline", "-", "triple preset (T 3 s, track 0.5 m planned, 300 intervals)", RIG),
        Candidate("track0.40", "a", "track 0.40 m planned", RIG + "[problem]\ntrack = 0.40\n"),
        Candidate("track0.35", "a", "track 0.35 m planned", RIG + "[problem]\ntrack = 0.35\n"),
        Candidate(
            "track0.40_tied",
            "a",
            "track 0.40 m planned, no [plant] track (stop at 0.42 m)",
            "[problem]\ntrack = 0.40\n",
            note="pitfall: without [plant] track the hard stop follows the planning bound (+ track_margin 0.02 m)",
        ),
        Candidate("T3.5", "b", "T 3.5 s", RIG + "[problem]\nT = 3.5\n"),
        Candidate("T4", "b", "T 4 s", RIG + "[problem]\nT = 4.0\n"),
        Candidate("xcost30", "c", "running cost u^2 + 30 x^2", RIG, x_cost=30.0),
        Candidate("xcost100", "c", "running cost u^2 + 100 x^2", RIG, x_cost=100.0),
        Candidate("R0.1", "d", "R 0.1 (higher gains)", RIG + "[lqr]\nR = 0.1\n"),
        Candidate("R3", "d", "R 3 (lower gains)", RIG + "[lqr]\nR = 3.0\n"),
        Candidate("Qang10", "d", "Q on the angles x 10", RIG + "[lqr]\nQ = [100, 1, 100, 1, 100, 1, 50, 1]\n"),
        Candidate("Qx10", "d", "Q on x x 10", RIG + "[lqr]\nQ = [10, 1, 10, 1, 10, 1, 500, 1]\n"),
        Candidate("tuned", "d", "Q/R by swingup.tuning vs mismatch scenarios", RIG, weights="tune:baseline"),
        Candidate("n600", "m", "600 intervals (T 3 s)", RIG + "[problem]\nn_intervals = 600\n"),
        Candidate("T4_track0.35_n600", "e", "T 4 s, track 0.35 m, 600 intervals", RIG + "[problem]\nT = 4.0\ntrack = 0.35\nn_intervals = 600\n"),
        Candidate("T4_track0.30", "e", "T 4 s, track 0.30 m", RIG + "[problem]\nT = 4.0\ntrack = 0.30\n"),
        Candidate(
            "T4_track0.30_tuned",
            "e",
            "T 4 s, track 0.30 m, Q/R by swingup.tuning vs mismatch",
            RIG + "[problem]\nT = 4.0\ntrack = 0.30\n",
            weights="tune:T4_track0.30",
        ),
        Candidate(
            "T4_track0.35_n600_search",
            "e",
            "T 4 s, track 0.35 m, 600 intervals, Q/R searched on MC (seed 1)",
            RIG + "[problem]\nT = 4.0\ntrack = 0.35\nn_intervals = 600\n",
            weights="search:T4_track0.35_n600",
        ),
        Candidate(
            "T4_track0.30_search",
            "e",
            "T 4 s, track 0.30 m, Q/R searched on MC (seed 1)",
            RIG + "[problem]\nT = 4.0\ntrack = 0.30\n",
            weights="search:T4_track0.30",
        ),
        Candidate("recommended", "e", "examples/triple_robust.toml", "@recommended"),
        Candidate(
            "recommended_4096",
            "h",
            "examples/triple_robust.toml with 4096-count angle encoders",
            "@recommended\nangle_counts = 4096\n",
            note="hardware, not a design change: shows what limits the recommended design",
        ),
    ]


def _config(c: Candidate) -> ExperimentConfig:
    if c.toml.startswith("@recommended"):
        text = RECOMMENDED.read_text(encoding="utf-8")
        for line in c.toml[len("@recommended") :].strip().splitlines():  # "key = value" lines replace the file's
            key = line.split("=")[0].strip()
            lines = text.splitlines()
            idx = [i for i, ln in enumerate(lines) if ln.split("=")[0].strip() == key]
            assert len(idx) == 1, key
            lines[idx[0]] = line
            text = "\n".join(lines) + "\n"
        return load_config(text)
    return load_config('preset = "triple"\nname = "triple"\n' + c.toml)


def _case(c: Candidate, cfg: ExperimentConfig) -> Case:
    case = cfg.to_case()
    if c.x_cost is not None:
        xi = case.system.state_index("x")
        case = case.replace(problem=case.problem.replace(running_cost=_x_cost(c.x_cost, xi)))
    return case


def _design_info(d: Design, physical_track: float) -> dict[str, Any]:
    case = d.case
    t = np.arange(0.0, case.problem.T + 1e-9, 1e-3)
    X, U = d.trajectory.evaluate(t)
    xi = case.system.state_index("x")
    rate = [i for i, n in enumerate(case.system.state_names) if n.startswith("dphi")]
    rep = getattr(d.trajectory, "report", None)
    planned = case.problem.state_bounds["x"][1]
    return {
        "T_s": case.problem.T,
        "n_intervals": int(case.collocation.n_intervals),
        "planned_track_m": planned,
        "case_track_m": case.track,
        "physical_track_m": physical_track,
        "reserve_m": physical_track - planned,
        "reference_max_abs_x_m": float(np.abs(X[:, xi]).max()),
        "reference_max_abs_u": float(np.abs(U).max()),
        "reference_max_abs_link_rate": float(np.abs(X[:, rate]).max()),
        "objective": float(d.trajectory.stats.objective),
        "dense_defect": None if rep is None else float(rep.defect.max_relative),
        "max_abs_K": float(np.abs(d.gains.K).max()),
        "Q_diag": np.diag(d.case.Q).tolist(),
        "R": float(d.case.R[0, 0]),
        "t_end_s": case.t_end,
    }


def _mc(d: Design, cfg: ExperimentConfig, runs: int, seed: int, workers: int) -> dict[str, Any]:
    scenario = scenario_from_config(cfg, rig_defaults=True)
    unc, _, _ = uncertainty_from_config(cfg)
    assert unc == STANDARD_UNCERTAINTY, unc
    mc = monte_carlo(d, scenario, unc, runs=runs, seed=seed, workers=workers)
    ok = mc.array("success").astype(bool)
    hit = mc.array("hit_stop").astype(bool)
    div = mc.array("diverged").astype(bool)
    runaway = mc.array("max_abs_u") > RUNAWAY_U
    names = mc.state_names
    crit = mc.apparatus.scenario.criteria
    tol = np.where(mc.apparatus.plant.angle_mask, crit.angle_tol, crit.position_tol)
    tol = np.where(np.array([n.startswith("d") for n in names]), crit.rate_tol, tol)
    we = mc.array("window_error")
    final_only = ~ok & ~hit & ~div
    outside = {k: int(np.sum(final_only & ~(we[:, i] <= tol[i]))) for i, k in enumerate(names)}
    lo, hi = mc.interval
    assert (lo, hi) == wilson_interval(mc.successes, mc.runs, 0.95)
    tu = mc.array("track_use")
    return {
        "runs": mc.runs,
        "seed": seed,
        "successes": mc.successes,
        "success_rate": mc.success_rate,
        "wilson_95": [lo, hi],
        "failures": {
            "total": int(np.sum(~ok)),
            "track_end": int(hit.sum()),
            "track_end_after_runaway": int(np.sum(hit & runaway)),
            "diverged": int(np.sum(div & ~hit)),
            "final_error": int(final_only.sum()),
            "final_error_states_outside_tolerance": {k: v for k, v in outside.items() if v},
        },
        "median_window_error": {k: float(np.nanmedian(we[~hit, i])) if np.any(~hit) else None for i, k in enumerate(names)},
        "track_use_p50": float(np.nanmedian(tu)),
        "max_abs_x_p50_m": float(np.nanmedian(tu) * mc.apparatus.track),
        "physical_track_m": float(mc.apparatus.track),
        "wall_time_s": mc.wall_time,
    }


# ---------------------------------------------------------------------------------------- weight work


def _tuning_scenarios() -> list[TuningScenario]:
    """The mismatch that breaks the triple (the link lengths), on the design model."""
    return [
        TuningScenario("nominal"),
        TuningScenario("L1+5%", param_scale={"L1": 1.05}, require_success=False),
        TuningScenario("L2-5%", param_scale={"L2": 0.95}, require_success=False),
        TuningScenario("L1+5%,L2-5%", param_scale={"L1": 1.05, "L2": 0.95}, require_success=False),
        TuningScenario("offset", x0_offset={"phi1": 0.01, "phi2": -0.01, "phi3": 0.01}, require_success=False),
    ]


def tuned_weights(d: Design, physical_track: float, workers: int) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """``swingup.tuning.tune`` (all weights free) against the mismatch scenarios.

    The tuning judges the track at ``Case.track`` (planning bound + ``track_margin``); the case is
    given the margin that puts that end at the physical 0.52 m, as on the apparatus.
    """
    planned = d.case.problem.state_bounds["x"][1]
    d = dataclasses.replace(d, case=d.case.replace(track_margin=physical_track - planned))
    t0 = time.perf_counter()
    opts = SearchOptions(n_trial=32, n_local=2, local_maxfev=60, seed=0)
    r = tune(d, "all", scenarios=_tuning_scenarios(), options=opts, workers=workers or os.cpu_count() or 1)
    info = {
        "method": "swingup.tuning.tune(variant='all', multistart n_trial=32, n_local=2, local_maxfev=60, seed=0)",
        "scenarios": [s.name for s in _tuning_scenarios()],
        "J_initial": float(r.history[0]),
        "J_tuned": float(r.J),
        "evaluations": int(r.evaluations),
        "failures": dict(r.failures),
        "wall_time_s": time.perf_counter() - t0,
    }
    return r.Q, r.R, info


def searched_weights(
    d: Design, cfg: ExperimentConfig, n_random: int, n_local: int, runs: int, workers: int
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Random search of the diagonal weights maximising the Monte Carlo successes on SEARCH_SEED.

    ``n_random`` log-uniform candidates within a decade of the preset's weights, then ``n_local``
    perturbations (0.2 decades) of the best so far; each scored by ``runs`` apparatus runs.
    """
    scenario = scenario_from_config(cfg, rig_defaults=True)
    rng = np.random.default_rng(12345)
    w0 = np.concatenate([np.diag(d.case.Q), np.diag(d.case.R)])
    n = d.case.Q.shape[0]
    t0 = time.perf_counter()

    def score(w: np.ndarray) -> int:
        dd = d.with_weights(np.diag(w[:n]), np.diag(w[n:]))
        return monte_carlo(dd, scenario, STANDARD_UNCERTAINTY, runs=runs, seed=SEARCH_SEED, workers=workers).successes

    best_s, best_w = score(w0), w0
    first = best_s
    for k in range(n_random + n_local):
        if k < n_random:  # noqa: SIM108 - the two phases of the search
            w = w0 * 10.0 ** rng.uniform(-1.0, 1.0, w0.size)
        else:
            w = best_w * 10.0 ** rng.normal(0.0, 0.2, w0.size)
        s = score(w)
        if s > best_s:
            best_s, best_w = s, w
    best_w = np.array([float(f"{v:.3g}") for v in best_w])  # what a TOML file states
    info = {
        "method": f"random search: {n_random} log-uniform within a decade of the preset's weights, then {n_local} "
        f"perturbations of 0.2 decades; each scored by {runs} runs on seed {SEARCH_SEED}",
        "successes_initial_on_search_seed": first,
        "successes_best_on_search_seed": best_s,
        "runs_per_candidate": runs,
        "wall_time_s": time.perf_counter() - t0,
    }
    return np.diag(best_w[:n]), np.diag(best_w[n:]), info


# ---------------------------------------------------------------------------------------------- study


def run_candidate(
    c: Candidate, runs: int, workers: int, designs: dict[str, Design], search: dict[str, int]
) -> tuple[dict[str, Any], Design]:
    cfg = _config(c)
    case = _case(c, cfg)
    t0 = time.perf_counter()
    extra: dict[str, Any] = {}
    if c.weights is not None:
        how, base_key = c.weights.split(":")
        base = designs[base_key]
        if how == "tune":
            try:
                Q, R, extra = tuned_weights(base, PHYSICAL_TRACK, workers)
            except ConfigError as exc:  # the tuner refuses initial weights that fail a scenario
                row = {"key": c.key, "group": c.group, "label": c.label, "toml": c.toml, "running_cost_x_weight": None,
                       "note": c.note, "design": None, "weights": {"refused": str(exc)}, "screen": None}
                return row, base
        else:
            Q, R, extra = searched_weights(base, cfg, search["random"], search["local"], search["runs"], workers)
        d = base.with_weights(Q, R)
        extra["lqr_toml"] = _diag_toml(Q, R)
    else:
        d = design(case)
    t_design = time.perf_counter() - t0
    app = apparatus_for(d, scenario_from_config(cfg, rig_defaults=True))
    row = {
        "key": c.key,
        "group": c.group,
        "label": c.label,
        "toml": c.toml if not c.toml.startswith("@") else str(RECOMMENDED.relative_to(ROOT)) + c.toml[len("@recommended") :],
        "running_cost_x_weight": c.x_cost,
        "note": c.note,
        "design": {**_design_info(d, app.track), "design_time_s": t_design},
        "weights": extra or None,
        "screen": _mc(d, cfg, runs, SEED, workers),
    }
    return row, d


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _causes(e: dict[str, Any]) -> str:
    f = e["failures"]
    parts = [f"track end {f['track_end']} ({f['track_end_after_runaway']} runaway)"]
    if f["diverged"]:
        parts.append(f"diverged {f['diverged']}")
    st = ", ".join(f"{k} {v}" for k, v in f["final_error_states_outside_tolerance"].items())
    parts.append(f"final error {f['final_error']}" + (f" ({st})" if st else ""))
    return "; ".join(parts)


def markdown(data: dict[str, Any]) -> str:
    lines = [
        f"### Screening: {data['screen_runs']} runs per candidate (seed {SEED})",
        "",
        f"Paper's rig, {data['uncertainty']}; physical track {PHYSICAL_TRACK} m unless noted.",
        "",
        "| | candidate | planned track | reserve | ref. max rate | max K | success | 95 % Wilson | failures |",
        "|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in data["screening"]:
        e, dz = r["screen"], r["design"]
        if e is None:
            lines.append(f"| {r['group']} | {r['label']} | | | | | not run | | {r['weights']['refused']} |")
            continue
        lo, hi = e["wilson_95"]
        lines.append(
            f"| {r['group']} | {r['label']} | {dz['planned_track_m']:.2f} m | {100 * dz['reserve_m']:.0f} cm | "
            f"{dz['reference_max_abs_link_rate']:.1f} rad/s | {dz['max_abs_K']:.0f} | "
            f"{e['successes']}/{e['runs']} = {_pct(e['success_rate'])} | [{_pct(lo)}, {_pct(hi)}] | {_causes(e)} |"
        )
    lines += [
        "",
        f"### Final: {data['final_runs']} runs (seed {SEED})",
        "",
        "| candidate | success | 95 % Wilson | failures | median track use |",
        "|---|---:|---|---|---:|",
    ]
    for r in data["final"]:
        e = r["final"]
        lo, hi = e["wilson_95"]
        lines.append(
            f"| {r['label']} | {e['successes']}/{e['runs']} = {_pct(e['success_rate'])} | [{_pct(lo)}, {_pct(hi)}] | "
            f"{_causes(e)} | {_pct(e['track_use_p50'])} of {e['physical_track_m']:g} m |"
        )
    lines += [
        "",
        f"Runaway: a failed run whose command exceeded |u| = {RUNAWAY_U:g} m/s^2. Total wall time {data['wall_time_s']:.0f} s "
        f"on {data['machine']['cpus']} CPUs.",
    ]
    return "\n".join(lines)




def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--screen-runs", type=int, default=200, help="Monte Carlo runs per screened candidate (default 200)")
    ap.add_argument("--final-runs", type=int, default=1000, help="runs of the final comparison (default 1000)")
    ap.add_argument("--final", type=int, default=3, help="best screened candidates rerun in the final (default 3)")
    ap.add_argument("--search-random", type=int, default=40, help="random candidates of the weight search (default 40)")
    ap.add_argument("--search-local", type=int, default=40, help="local candidates of the weight search (default 40)")
    ap.add_argument("--search-runs", type=int, default=100, help="runs per candidate of the weight search (default 100)")
    ap.add_argument("--workers", type=int, default=0, help="threads of the Monte Carlo (default: one per CPU)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 20 screening / 40 final runs, a tiny weight search")
    ap.add_argument("--only", nargs="*", help="screen only these candidate keys (plus the ones their weights need)")
    ap.add_argument("--out", default=str(HERE / "triple_robustness.json"), help="JSON output file")
    args = ap.parse_args(argv)
    if args.quick:
        args.screen_runs, args.final_runs, args.search_random, args.search_local, args.search_runs = 20, 40, 2, 2, 20
    search = {"random": args.search_random, "local": args.search_local, "runs": args.search_runs}

    t0 = time.perf_counter()
    cands = candidates()
    if args.only:
        need = set(args.only) | {"baseline"}
        need |= {c.weights.split(":")[1] for c in cands if c.key in need and c.weights}
        cands = [c for c in cands if c.key in need]
    rows: list[dict[str, Any]] = []
    designs: dict[str, Design] = {}
    for c in cands:
        print(f"  screening {c.key} ...", file=sys.stderr, flush=True)
        row, d = run_candidate(c, args.screen_runs, args.workers, designs, search)
        designs[c.key] = d
        rows.append(row)
        e = row["screen"]
        msg = f"{e['successes']}/{e['runs']}  {_causes(e)}" if e else f"not run: {row['weights']['refused']}"
        print(f"    {msg}", file=sys.stderr, flush=True)

    # final: the baseline, the recommended file and the best design candidates of the screening
    design_rows = [r for r in rows if r["screen"] is not None and r["group"] != "h" and r["key"] not in ("baseline", "recommended")]
    best = sorted(design_rows, key=lambda r: -r["screen"]["successes"])[: args.final]
    final_keys = ["baseline"] + [r["key"] for r in best] + [k for k in ("recommended",) if k in designs]
    final_keys = list(dict.fromkeys(final_keys))
    by_key = {c.key: c for c in cands}
    finals = []
    for k in final_keys:
        print(f"  final {k} ({args.final_runs} runs) ...", file=sys.stderr, flush=True)
        row = next(r for r in rows if r["key"] == k)
        e = _mc(designs[k], _config(by_key[k]), args.final_runs, SEED, args.workers)
        finals.append({"key": k, "label": row["label"], "final": e})
        print(f"    {e['successes']}/{e['runs']}  {_causes(e)}", file=sys.stderr, flush=True)

    data: dict[str, Any] = {
        "description": (__doc__ or "").split("\n\n")[0],
        "quick": bool(args.quick),
        "screen_runs": args.screen_runs,
        "final_runs": args.final_runs,
        "seed": SEED,
        "search_seed": SEARCH_SEED,
        "search": search,
        "uncertainty": STANDARD_UNCERTAINTY.describe(),
        "rig": "speed loop tau 10 ms nominal, 2048 counts/rev, 10 um/count, backward differences",
        "physical_track_m": PHYSICAL_TRACK,
        "screening": rows,
        "final": finals,
        "wall_time_s": time.perf_counter() - t0,
    }
    write_study(data, args.out, markdown, "triple_robustness.py", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
