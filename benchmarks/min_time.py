"""Minimal swing-up times of the presets under |u| <= 25 m/s^2 and |x| <= 0.5 m, and the multi-start.

Part 1, minimum time: for each preset (``paper``, ``double``, ``triple``) :func:`solve_min_time`
with ``T`` in [0.5, 6] s on the 1 ms grid, the objective ``T + 1e-3 * integral (u/25)^2 dt``, the mesh
step of the preset (20, 20, 10 ms; the number of intervals follows ``T``) and, as a check of the
mesh, the same at half the step. For each: the minimal ``T``, the longest horizon found infeasible,
``integral u^2``, the dense defect of the solution at 1 ms, the horizons probed, the IPOPT iterations
and the wall time.

Part 2, multi-start: the double preset (125 intervals) and the triple (300) from every start of
:class:`MultiStartOptions` (``linear``, ``smooth``, two ``swing`` sign patterns, ``rest``), serially
and in two processes: every local optimum, the one kept, the wall times.

Writes ``benchmarks/min_time.json`` and prints Markdown tables. Run from the repository root:
``python benchmarks/min_time.py`` (both parts), or ``... min_time`` / ``... multistart`` for one part
(the other part of an existing ``min_time.json`` is kept).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from swingup.pipeline import design, get_case
from swingup.trajectory import MinTimeOptions, MultiStartOptions, RetryOptions, solve_min_time

PRESETS = (("paper", 0.02), ("double", 0.02), ("triple", 0.01))


def relative_defect(traj) -> float:
    """The dense defect at 1 ms relative to each state equation's peak magnitude (the project's measure)."""
    t = np.arange(0.0, traj.horizon + 5e-4, 1e-3)
    X, U = traj.evaluate(t)
    peak = np.maximum(np.max(np.abs(traj.problem.system.f_many(X, U)), axis=0), 1e-9)
    return float(np.max(traj.dense_defect() / peak))


def min_times() -> list[dict]:
    rows = []
    for name, step in PRESETS:
        case = get_case(name)
        for h in (step, step / 2):
            t0 = time.perf_counter()
            res = solve_min_time(case.problem, case.collocation, MinTimeOptions(T_bounds=(0.5, 6.0), interval=h))
            wall = time.perf_counter() - t0
            rows.append(
                {
                    "preset": name,
                    "mesh_step_ms": 1e3 * h,
                    "T_min_s": res.T,
                    "T_infeasible_s": res.T_infeasible,
                    "energy": res.energy,
                    "objective": res.objective,
                    "dense_defect": relative_defect(res.trajectory),
                    "horizons_probed": len(res.probes),
                    "iterations": res.total_iterations,
                    "time_s": wall,
                }
            )
            print(rows[-1], flush=True)
    return rows


def multistart() -> list[dict]:
    rows = []
    for name in ("double", "triple"):
        base = get_case(name)
        for workers in (1, 2):
            case = base.replace(robust=RetryOptions(multistart=MultiStartOptions(workers=workers)))
            t0 = time.perf_counter()
            d = design(case)
            wall = time.perf_counter() - t0
            rep = d.trajectory.report.multistart
            rows.append(
                {
                    "preset": name,
                    "workers": workers,
                    "backend": rep.backend,
                    "time_s": wall,
                    "kept_objective": rep.kept.objective,
                    "optima": rep.rows(),
                    "failed": [s.label for s in rep.starts if not s.success],
                }
            )
            print(name, workers, f"{wall:.2f} s", flush=True)
            print(rep.table(), flush=True)
        one = design(base)  # the preset's own default, for the comparison
        rows.append({"preset": name, "default": True, "objective": one.trajectory.stats.objective})
    return rows


def main() -> None:
    parts = sys.argv[1:] or ["min_time", "multistart"]
    path = Path(__file__).with_name("min_time.json")
    out = json.loads(path.read_text()) if path.is_file() else {}
    design("paper")  # warm-up: the compiled kernels are loaded once, as in any later call of a session
    out.update({"machine": platform.machine(), "python": platform.python_version()})
    if "min_time" in parts:
        out["min_time"] = min_times()
    if "multistart" in parts:
        out["multistart"] = multistart()
    path.write_text(json.dumps(out, indent=1) + "\n")
    print("| preset | mesh step | T_min | infeasible at | integral u^2 | dense defect | horizons | iterations | time |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in out["min_time"]:
        print(
            f"| {r['preset']} | {r['mesh_step_ms']:g} ms | {r['T_min_s']:.3f} s | {r['T_infeasible_s']} s | {r['energy']:.1f} | "
            f"{r['dense_defect']:.2e} | {r['horizons_probed']} | {r['iterations']} | {r['time_s']:.1f} s |"
        )


if __name__ == "__main__":
    main()
