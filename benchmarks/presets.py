"""The reference of every preset with its default settings: time, iterations, dense defect.

For each built-in case (``paper``, ``double``, ``triple``, ``quadruple``, ``quintuple``) the
trajectory of ``solve_case(get_case(name))`` is solved twice in one process: the first call (the
compiled kernels loaded from the disk cache, or compiled when the cache is cold, and the NLPs of
every mesh built) and the warm call (everything built: IPOPT's iterations and the refinement).
Recorded per case: the transcription, both wall times, IPOPT iterations over all solves, the
number of solves, the relative dense defect (:func:`~swingup.trajectory.refine.dense_defect_report`),
the objective, the mesh (intervals, collocation points) and the largest feedback gain of the TV-LQR.

For comparison, in the same run, the triple on uniform Hermite-Simpson meshes of 600 and 900
intervals (the retries' guesses, no refinement; first call and warm), what meeting the bar cost
before.

Writes ``benchmarks/presets.json`` (with the load average of the machine at the start and the end:
the times are wall times on a shared machine) and prints a Markdown table. Run from the repository
root: ``python benchmarks/presets.py`` (``--cases double triple`` for a subset).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from swingup.errors import SwingupError
from swingup.lqr import tvlqr
from swingup.pipeline import get_case, solve_case
from swingup.trajectory import CollocationOptions, RetryOptions, solve_robust
from swingup.trajectory.refine import dense_defect_report

CASES = ("paper", "double", "triple", "quadruple", "quintuple")


def _points(traj: Any) -> int:
    degrees = getattr(traj.reference, "degrees", None)
    return int(sum(degrees)) if degrees is not None else int(2 * (traj.knots.size - 1) + 1)


def measure(name: str) -> dict[str, Any]:
    """The first and the warm solve of a preset's reference, and what they produced."""
    case = get_case(name)
    t0 = time.perf_counter()
    first = solve_case(case)
    t1 = time.perf_counter()
    warm = solve_case(case)
    t2 = time.perf_counter()
    report = getattr(warm, "report", None)
    gains = tvlqr(case.system, warm.reference, case.Q, case.R, dt=case.dt)
    grid = np.linspace(0.0, case.problem.T, 301)
    return {
        "case": name,
        "links": int(case.system.info["n_links"]),
        "T": case.problem.T,
        "transcription": case.transcription,
        "first_s": t1 - t0,
        "warm_s": t2 - t1,
        "iterations": report.total_iterations if report is not None else warm.stats.iterations,
        "solves": len(report.attempts) if report is not None else 1,
        "dense_defect": dense_defect_report(warm).max_relative,
        "objective": warm.stats.objective,
        "intervals": int(warm.knots.size - 1),
        "points": _points(warm),
        "max_abs_K": float(np.max(np.abs(gains.K))),
        "same_first_and_warm": bool(np.allclose(first.evaluate(grid)[0], warm.evaluate(grid)[0], atol=1e-6)),
    }


def uniform_triple(n_intervals: int) -> dict[str, Any]:
    """The triple on a uniform Hermite-Simpson mesh of ``n_intervals``: the retries' guesses, no
    refinement (the NLP built by a first solve, then timed warm)."""
    case = get_case("triple")
    opts = CollocationOptions(n_intervals=n_intervals)
    ro = RetryOptions(max_refinements=0)
    row: dict[str, Any] = {"case": f"triple, Hermite-Simpson {n_intervals} uniform", "transcription": "hermite_simpson"}
    try:
        t0 = time.perf_counter()
        solve_robust(case.problem, opts, ro)
        t1 = time.perf_counter()
        traj = solve_robust(case.problem, opts, ro)
    except SwingupError as exc:
        return {**row, "error": str(exc)}
    return {
        **row,
        "first_s": t1 - t0,
        "warm_s": time.perf_counter() - t1,
        "iterations": traj.report.total_iterations if traj.report is not None else traj.stats.iterations,
        "dense_defect": dense_defect_report(traj).max_relative,
        "objective": traj.stats.objective,
        "intervals": n_intervals,
        "points": 2 * n_intervals + 1,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=CASES)
    ap.add_argument("--no-uniform", action="store_true", help="skip the uniform Hermite-Simpson comparison")
    ap.add_argument("--out", default=str(Path(__file__).with_name("presets.json")))
    args = ap.parse_args()
    load0 = os.getloadavg()
    rows: list[dict[str, Any]] = []
    uniform: list[dict[str, Any]] = []

    def write() -> tuple[float, float, float]:  # after every measurement: a long run keeps what it measured
        load1 = os.getloadavg()
        out = {
            "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "loadavg_start": load0, "loadavg_end": load1},
            "presets": rows,
            "uniform_triple": uniform,
        }
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        return load1

    for name in args.cases:
        rows.append(measure(name))
        write()
        if name == "triple" and not args.no_uniform:
            for n in (600, 900):
                uniform.append(uniform_triple(n))
                write()
    load1 = write()
    print(f"load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end ({os.cpu_count()} cores)\n")
    print("| case | method | first call | warm | iterations (solves) | dense defect | objective | intervals / points | max abs K |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['transcription']} | {r['first_s']:.2f} s | {r['warm_s']:.2f} s | {r['iterations']} ({r['solves']}) "
            f"| {r['dense_defect']:.1e} | {r['objective']:.2f} | {r['intervals']} / {r['points']} | {r['max_abs_K']:.0f} |"
        )
    for r in uniform:
        if "error" in r:
            print(f"| {r['case']} | {r['transcription']} | failed: {r['error']} |")
            continue
        print(
            f"| {r['case']} | {r['transcription']} | {r['first_s']:.2f} s | {r['warm_s']:.2f} s | {r['iterations']} | "
            f"{r['dense_defect']:.1e} | {r['objective']:.2f} | {r['intervals']} / {r['points']} | |"
        )


if __name__ == "__main__":
    main()
