"""What bounding the whole interpolant costs: ``path_bounds = "points"`` against ``"hull"``.

For each preset (``paper``, ``double``, ``triple``) the reference of ``solve_case`` with its default
settings, once with the bounds at the collocation points only and once on the Bernstein
coefficients (the hull; Hermite-Simpson's default, LGR's is the points), in the same run: the warm wall time (a first call builds and
compiles; it is made and not recorded; the faster of two warm calls), IPOPT's iterations, the mesh, the objective, the relative dense
defect, and how far the dense interpolant passes the input and the track bound on the controller's
1 ms grid (negative: inside). Then the paper case's minimum-time swing-up under |u| <= 25 m/s^2 and
|x| <= 0.5 m (mesh step 20 ms), where the input rides its bound, both ways.

Writes ``benchmarks/path_bounds.json`` (with the load average at the start and the end: the times
are wall times on a shared machine, compare within a row) and prints a Markdown table. Run from
the repository root: ``python benchmarks/path_bounds.py`` (``--cases paper`` for a subset).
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

from swingup.pipeline import get_case, solve_case
from swingup.trajectory import MinTimeOptions, solve_min_time
from swingup.trajectory.nlp import input_bounds
from swingup.trajectory.refine import dense_defect_report

CASES = ("paper", "double", "triple")
MODES = ("points", "hull")


def excess(traj: Any) -> tuple[float, float]:
    """How far the interpolant passes the input and the state bounds on the 1 ms grid (max over them)."""
    prob = traj.problem
    _, X, U = traj.sample(1e-3)
    lo, hi = input_bounds(prob)
    du = float(np.max(np.maximum(U - hi, lo - U)))
    dx = -np.inf
    for name, (a, b) in prob.state_bounds.items():
        x = X[:, prob.system.state_index(name)]
        dx = max(dx, float(np.max(np.maximum(x - b, a - x))))
    return du, dx


def measure(name: str, mode: str) -> dict[str, Any]:
    base = get_case(name)
    case = base.replace(collocation=base.collocation.replace(path_bounds=mode))
    solve_case(case)  # builds the NLPs of every mesh
    walls = []
    for _ in range(2):
        t0 = time.perf_counter()
        traj = solve_case(case)
        walls.append(time.perf_counter() - t0)
    degrees = getattr(traj.reference, "degrees", None)
    report = getattr(traj, "report", None)
    du, dx = excess(traj)
    return {
        "case": name,
        "path_bounds": mode,
        "transcription": case.transcription,
        "warm_s": min(walls),
        "intervals": int(traj.knots.size - 1),
        "points": int(sum(degrees)) if degrees is not None else int(2 * (traj.knots.size - 1) + 1),
        "iterations": report.total_iterations if report is not None else traj.stats.iterations,
        "objective": traj.stats.objective,
        "dense_defect": dense_defect_report(traj).max_relative,
        "input_excess": du,
        "track_excess": dx,
    }


def min_time(mode: str) -> dict[str, Any]:
    case = get_case("paper")
    opts = case.collocation.replace(path_bounds=mode)
    t0 = time.perf_counter()
    res = solve_min_time(case.problem, opts, MinTimeOptions(T_bounds=(0.5, 6.0), interval=0.02))
    wall = time.perf_counter() - t0
    du, dx = excess(res.trajectory)
    return {"case": "paper, minimum time", "path_bounds": mode, "T_min_s": res.T, "time_s": wall, "input_excess": du, "track_excess": dx}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=CASES)
    ap.add_argument("--out", default=str(Path(__file__).with_name("path_bounds.json")))
    args = ap.parse_args()
    load0 = os.getloadavg()
    rows: list[dict[str, Any]] = []
    extra: list[dict[str, Any]] = []

    def write() -> tuple[float, float, float]:
        load1 = os.getloadavg()
        out = {
            "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "loadavg_start": load0, "loadavg_end": load1},
            "presets": rows,
            "min_time": extra,
        }
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        return load1

    for name in args.cases:
        for mode in MODES:
            rows.append(measure(name, mode))
            write()
    for mode in MODES:
        extra.append(min_time(mode))
        write()
    load1 = write()
    print(f"load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end ({os.cpu_count()} cores)\n")
    print("| case | method | path bounds | warm | iterations | points | objective | dense defect | input excess | track excess |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['transcription']} | {r['path_bounds']} | {r['warm_s']:.2f} s | {r['iterations']} | {r['points']} | {r['objective']:.4f} "
            f"| {r['dense_defect']:.1e} | {r['input_excess']:.1e} | {r['track_excess']:.1e} |"
        )
    for r in extra:
        print(
            f"| {r['case']} | | {r['path_bounds']} | {r['time_s']:.2f} s | T = {r['T_min_s']:.3f} s | | | "
            f"| {r['input_excess']:.1e} | {r['track_excess']:.1e} |"
        )


if __name__ == "__main__":
    main()
