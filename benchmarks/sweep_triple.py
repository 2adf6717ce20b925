"""Sweep of the triple-pendulum swing-up (and of 4 and 5 links) over the horizon and the link masses and lengths.

Varied: the horizon ``T`` in {2.5, 3.0, 3.5, 4.0} s, and, independently, a mass factor and a length
factor in {0.8, 1.0, 1.2} applied to all three links of the ``triple`` preset (``m = 0.1 kg * f_m``,
``L = 0.25 m * f_L``, ``a = L/2``, ``J = m L^2 / 12``; damping ``d = 1e-4 N m s`` and the bounds
``|x| <= 0.5 m``, ``|u| <= 25 m/s^2`` unchanged): 4 x 3 x 3 = 36 cases. Each case is solved cold
(no solution of another case as guess) by the robust solver with the triple case's settings
(``T / 0.01`` intervals, dense-defect tolerance 5 %), then the TV-LQR is designed and the closed
loop simulated for ``T + 2 s``.

``--links 4 5`` runs the same sweep on chains of 4 and 5 such links (the triple case's settings
and weights, 10 and 1 per link, 50 and 1 for the cart); ``--factors 1.0`` keeps the nominal links
only (4 horizons). Each chain's summary holds the trajectory time's median and maximum and their
ratio (an outlier is a case above 3x the median), of the wall time and of the CPU time of this
process (``time.process_time``: on a machine shared with other work the wall time also measures
how much of a core the process got).

``--preset`` solves every case with the chain preset's own settings instead (``get_case("chain",
links=N)``: its mesh step, multi-start, free start input and dense-defect tolerance of 1e-3, at
each horizon ``T``); its results go to ``sweep_chain<N>_preset.json``.

Writes ``benchmarks/sweep_triple.json`` (``sweep_chain4.json``, ``sweep_chain5.json`` for 4 and 5
links) and prints a Markdown table. Run from the repository root: ``python benchmarks/sweep_triple.py
[--links 3 4 5] [--factors 0.8 1.0 1.2] [--preset]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from swingup.models import Link, cart_pendulum
from swingup.models.families import presets
from swingup.pipeline import design, get_case, solve_case
from swingup.pipeline.core import CHAIN_STEP
from swingup.trajectory import CollocationOptions, RetryOptions, paper_problem

HORIZONS = (2.5, 3.0, 3.5, 4.0)
FACTORS = (0.8, 1.0, 1.2)


def run(n_links: int = 3, factors: tuple[float, ...] = FACTORS, preset: bool = False) -> dict:
    base = get_case("triple")
    if preset:
        base = get_case("chain", links=n_links)
        nominal = base.system
    elif n_links == 3:
        nominal = presets.triple_pendulum()
    else:
        nominal = cart_pendulum([Link.rod(presets.CHAIN_L, m=presets.CHAIN_MASS, d=presets.CHAIN_D)] * n_links, name=f"chain{n_links}")
        base = base.replace(problem=paper_problem(nominal, T=base.problem.T), Q=np.diag([10.0, 1.0] * n_links + [50.0, 1.0]))
    rows = []
    design(base)  # warm-up: loads the compiled kernels once, as any later call in a session would
    for T in HORIZONS:
        for fm in factors:
            for fl in factors:
                L, m = presets.CHAIN_L * fl, presets.CHAIN_MASS * fm
                vals = {}
                for i in range(1, n_links + 1):
                    vals.update({f"L{i}": L, f"a{i}": L / 2, f"m{i}": m, f"J{i}": m * L**2 / 12})
                sys_ = nominal.with_params(**vals)
                if preset:
                    case = base.replace(
                        problem=paper_problem(sys_, T=T, free_start=True),
                        t_end=T + 2.0,
                        collocation=base.collocation.replace(n_intervals=int(round(T / CHAIN_STEP))),
                    )
                else:
                    case = base.replace(
                        problem=paper_problem(sys_, T=T),
                        t_end=T + 2.0,
                        transcription="hermite_simpson",  # the study's method
                        collocation=CollocationOptions(n_intervals=int(round(T / 0.01))),
                        robust=RetryOptions(),
                    )
                row = {"T": T, "mass_factor": fm, "length_factor": fl, "loadavg": __import__("os").getloadavg()[0]}
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    traj = solve_case(case)
                    t1, c1 = time.perf_counter(), time.process_time()
                    d = design(case, trajectory=traj)
                except Exception as exc:  # noqa: BLE001 - a failed case is a result of the sweep
                    row.update(solved=False, error=f"{type(exc).__name__}: {exc}"[:500], time_s=time.perf_counter() - t0)
                    rows.append(row)
                    continue
                rep = d.trajectory.report
                closed = d.simulate()
                row.update(
                    solved=True,
                    trajectory_time_s=t1 - t0,
                    trajectory_cpu_s=c1 - c0,
                    tvlqr_time_s=d.timings["tvlqr"],
                    time_s=time.perf_counter() - t0,
                    solves=len(rep.attempts),
                    ipopt_iterations=rep.total_iterations,
                    n_intervals=int(d.trajectory.knots.size - 1),
                    dense_defect=rep.defect.max_relative,
                    met_tolerance=rep.met_tolerance,
                    objective=d.trajectory.stats.objective,
                    max_abs_K=float(np.max(np.abs(d.gains.K))),
                    closed_loop_success=closed.success,
                    open_loop_success=d.simulate(closed_loop=False).success,
                    attempts=rep.summary().splitlines(),
                )
                rows.append(row)
    solved = [r for r in rows if r["solved"]]
    times = [r["trajectory_time_s"] for r in solved]
    cpu = [r["trajectory_cpu_s"] for r in solved]
    return {
        "what": f"{n_links}-link swing-up: T x mass factor x length factor (all links), cold robust solve, TV-LQR, closed loop"
        + (" (the chain preset's settings)" if preset else ""),
        "n_links": n_links,
        "max_over_median_trajectory_time": float(np.max(times) / np.median(times)) if solved else None,
        "max_over_median_trajectory_cpu": float(np.max(cpu) / np.median(cpu)) if solved else None,
        "machine": {"python": platform.python_version(), "processor": platform.processor(), "cores": __import__("os").cpu_count()},
        "cases": len(rows),
        "fraction_solved": len(solved) / len(rows),
        "fraction_closed_loop_success": sum(r["closed_loop_success"] for r in solved) / len(rows),
        "fraction_met_defect_tolerance": sum(r["met_tolerance"] for r in solved) / len(rows),
        "trajectory_time_s": {
            "median": float(np.median([r["trajectory_time_s"] for r in solved])) if solved else None,
            "max": float(np.max([r["trajectory_time_s"] for r in solved])) if solved else None,
        },
        "rows": rows,
    }


def markdown(res: dict) -> str:
    lines = [
        f"{res.get('n_links', 3)}-link swing-up sweep: {res['cases']} cases, solved {res['fraction_solved']:.0%}, "
        f"closed-loop success {res['fraction_closed_loop_success']:.0%}, "
        f"defect tolerance met {res['fraction_met_defect_tolerance']:.0%}; trajectory time median "
        f"{res['trajectory_time_s']['median']:.2f} s, max {res['trajectory_time_s']['max']:.2f} s.",
        "",
        "| T (s) | mass x | length x | solved | closed loop | solves | IPOPT it | N | defect | trajectory (s) | CPU (s) | TV-LQR (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        if not r["solved"]:
            lines.append(f"| {r['T']:g} | {r['mass_factor']:g} | {r['length_factor']:g} | no | - | - | - | - | - | {r['time_s']:.2f} | - | - |")
            continue
        lines.append(
            f"| {r['T']:g} | {r['mass_factor']:g} | {r['length_factor']:g} | yes | "
            f"{'yes' if r['closed_loop_success'] else 'no'} | {r['solves']} | {r['ipopt_iterations']} | "
            f"{r['n_intervals']} | {r['dense_defect']:.3f} | {r['trajectory_time_s']:.2f} | {r['trajectory_cpu_s']:.2f} | "
            f"{r['tvlqr_time_s']:.3f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--links", type=int, nargs="+", default=[3])
    ap.add_argument("--factors", type=float, nargs="+", default=list(FACTORS))
    ap.add_argument("--preset", action="store_true", help="the chain preset's settings (mesh step, multi-start, tolerance 1e-3)")
    args = ap.parse_args()
    for n in args.links:
        result = run(n, tuple(args.factors), args.preset)
        stem = "sweep_triple" if n == 3 else f"sweep_chain{n}"
        out = Path(__file__).with_name(f"{stem}_preset.json" if args.preset else f"{stem}.json")
        out.write_text(json.dumps(result, indent=1))
        print(markdown(result))
        print(
            f"max / median trajectory time: {result['max_over_median_trajectory_time']:.2f} (wall), "
            f"{result['max_over_median_trajectory_cpu']:.2f} (CPU)\n"
        )
