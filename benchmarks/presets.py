"""The reference of every preset with its default settings: time, iterations, dense defect, optimum.

For each built-in case (``paper``, ``double``, ``triple``, ``quadruple``, ``quintuple``) the
trajectory of ``solve_case(get_case(name))`` is solved twice in one process: the first call (the
compiled kernels loaded from the disk cache, or compiled when the cache is cold, and the NLPs of
every mesh built) and the warm call (everything built: IPOPT's iterations and the refinement).
Recorded per case: the transcription, both wall times and the warm call's CPU time of this process
(user + system: less sensitive than the wall time to other work on a shared machine), IPOPT
iterations over all solves, the number of solves, the relative dense defect
(:func:`~swingup.trajectory.refine.dense_defect_report`), the objective, the mesh (intervals,
collocation points) and the largest feedback gain of the TV-LQR.

In the same run, the chains with their **former** defaults (``--former``, on by default): hp-LGR
from the meshes and first guesses below (the double with the multi-start on its 20 intervals of
degree 5), the lead-in of long horizons, halving refinement; the ratios former / now are printed.

Writes ``benchmarks/presets.json`` (with the load average of the machine at the start and the end:
the times are wall times on a shared machine) and prints a Markdown table. Run from the repository
root: ``python benchmarks/presets.py`` (``--cases double triple`` for a subset, ``--no-former``
for the current defaults only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from swingup.lqr import tvlqr
from swingup.pipeline import Case, get_case, solve_case
from swingup.trajectory import LGROptions, MultiStartOptions, RetryOptions
from swingup.trajectory.refine import dense_defect_report

CASES = ("paper", "double", "triple", "quadruple", "quintuple")

FORMER_LGR: dict[str, tuple[int, int, int, str]] = {
    "double": (20, 5, 10, "linear"),
    "triple": (100, 3, 6, "smooth"),
    "quadruple": (120, 3, 6, "smooth"),
    "quintuple": (140, 3, 6, "smooth"),
}
"""The chains' former defaults: LGR ``(n_intervals, degree, max_degree, first guess)``."""


def former_case(name: str) -> Case:
    """A chain preset with its former default: hp-LGR, the first converging guess (the double: the
    multi-start on the LGR mesh), the lead-in, every other setting as now."""
    case = get_case(name)
    K, degree, max_degree, first = FORMER_LGR[name]
    robust = RetryOptions(
        defect_tol=case.robust.defect_tol if case.robust is not None else 1e-3,
        max_refinements=12,
        guesses=(first, *[g for g in ("linear", "smooth", "swing") if g != first]),
        multistart=MultiStartOptions(guesses=("linear", "smooth", "swing")) if name == "double" else None,
    )
    return dataclasses.replace(
        case, transcription="lgr", collocation=LGROptions(n_intervals=K, degree=degree, max_degree=max_degree), robust=robust
    )


def _points(traj: Any) -> int:
    degrees = getattr(traj.reference, "degrees", None)
    return int(sum(degrees)) if degrees is not None else int(2 * (traj.knots.size - 1) + 1)


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def measure(case: Case, label: str) -> dict[str, Any]:
    """The first and the warm solve of a case's reference, and what they produced."""
    t0 = time.perf_counter()
    first = solve_case(case)
    t1 = time.perf_counter()
    c1 = _cpu()
    warm = solve_case(case)
    t2 = time.perf_counter()
    c2 = _cpu()
    report = getattr(warm, "report", None)
    gains = tvlqr(case.system, warm.reference, case.Q, case.R, dt=case.dt)
    grid = np.linspace(0.0, case.problem.T, 301)
    return {
        "case": label,
        "links": int(case.system.info["n_links"]),
        "T": case.problem.T,
        "transcription": case.transcription,
        "first_s": t1 - t0,
        "warm_s": t2 - t1,
        "warm_cpu_s": c2 - c1,
        "loadavg": os.getloadavg()[0],
        "iterations": report.total_iterations if report is not None else warm.stats.iterations,
        "solves": len(report.attempts) if report is not None else 1,
        "dense_defect": dense_defect_report(warm).max_relative,
        "objective": warm.stats.objective,
        "intervals": int(warm.knots.size - 1),
        "points": _points(warm),
        "max_abs_K": float(np.max(np.abs(gains.K))),
        "same_first_and_warm": bool(np.allclose(first.evaluate(grid)[0], warm.evaluate(grid)[0], atol=1e-6)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=CASES)
    ap.add_argument("--no-former", action="store_true", help="skip the chains' former defaults")
    ap.add_argument("--out", default=str(Path(__file__).with_name("presets.json")))
    args = ap.parse_args()
    load0 = os.getloadavg()
    rows: list[dict[str, Any]] = []
    former: list[dict[str, Any]] = []

    def write() -> tuple[float, float, float]:  # after every measurement: a long run keeps what it measured
        load1 = os.getloadavg()
        out = {
            "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "loadavg_start": load0, "loadavg_end": load1},
            "presets": rows,
            "former": former,
        }
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        return load1

    for name in args.cases:
        rows.append(measure(get_case(name), name))
        write()
        if name in FORMER_LGR and not args.no_former:
            former.append(measure(former_case(name), f"{name}, former"))
            write()
    load1 = write()
    print(f"load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end ({os.cpu_count()} cores)\n")
    print("| case | method | warm (CPU) | first call | iterations (solves) | dense defect | objective | intervals / points | max abs K | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows + former:
        print(
            f"| {r['case']} | {r['transcription']} | {r['warm_s']:.2f} s ({r['warm_cpu_s']:.2f} s) | {r['first_s']:.2f} s "
            f"| {r['iterations']} ({r['solves']}) | {r['dense_defect']:.1e} | {r['objective']:.2f} | {r['intervals']} / {r['points']} "
            f"| {r['max_abs_K']:.0f} | {r['loadavg']:.1f} |"
        )
    by_name = {r["case"]: r for r in rows}
    for f in former:
        now = by_name[f["case"].split(",")[0]]
        print(f"{f['case'].split(',')[0]}: former / now, warm wall {f['warm_s'] / now['warm_s']:.1f}x, CPU {f['warm_cpu_s'] / now['warm_cpu_s']:.1f}x")


if __name__ == "__main__":
    main()
