"""The discrete-time TV-LQR against the continuous design, in the closed loop and on the apparatus.

The paper's swing-up with the multiple-shooting reference at the controller's sample time ``dt``
(input held over each sample, the plant integrated at 1 ms inside a sample: ``substeps = dt / 1 ms``),
for ``dt`` in {1, 5, 10, 20} ms; at 1 ms also the Hermite-Simpson reference. Per reference three
gain designs on the same reference:

* ``continuous``: the backward RK4 sweep of the differential Riccati equation, gains sampled at ``dt``;
* ``discrete``: :func:`swingup.lqr.discrete.discrete_tvlqr` on the Jacobians of the sample map;
* ``discrete_expm``: the same recursion on the matrix exponential of the frozen linearisation.

Each design runs (a) in the closed loop on the design model (:func:`swingup.simulation.simulate`
with the same ``substeps``) from the reference's start and from a start 0.02 rad off, and (b) on the
simulated apparatus of the paper's rig (speed loop 10 ms, 2048-count encoders, backward differences;
:meth:`Scenario.paper_rig`). Reported: success, and the closed-loop cost of eq. (23) as an integral,
``dt * J`` (``J`` of :func:`swingup.tuning.closed_loop_cost` sums over the samples, so ``dt * J`` is
comparable across sample times).

Writes ``benchmarks/discrete_lqr_study.json`` and prints a Markdown table. Run from the repository
root: ``python benchmarks/discrete_lqr_study.py``.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from swingup.lqr import tvlqr
from swingup.pipeline import Design, design, get_case
from swingup.simulation import SuccessCriteria, simulate
from swingup.simulation.apparatus import Scenario, simulate_apparatus
from swingup.trajectory import ShootingOptions
from swingup.tuning.cost import closed_loop_cost

OUT = Path(__file__).with_name("discrete_lqr_study.json")
SAMPLE_TIMES = (1e-3, 5e-3, 10e-3, 20e-3)
OFFSET = np.array([0.02, 0.0, 0.0, 0.0])


def _designs(dt: float, transcription: str) -> dict[str, Design]:
    base = get_case("paper")
    substeps = int(round(dt / 1e-3))
    if transcription == "multiple_shooting":
        coll = ShootingOptions(n_intervals=int(round(base.problem.T / dt)), sample_time=dt, substeps=substeps)
        case = base.replace(transcription="multiple_shooting", collocation=coll, dt=dt)
    else:
        case = base.replace(dt=dt)
    cont = design(case)
    out = {"continuous": cont}
    for label, disc in (("discrete", "rk4"), ("discrete_expm", "expm")):
        g = tvlqr(case.system, cont.reference, case.Q, case.R, dt=dt, discrete=True, substeps=substeps, discretisation=disc)
        out[label] = Design(case.replace(discrete=True), cont.trajectory, cont.reference, g, g.terminal, cont.timings)
    return out


def _run(d: Design, dt: float, x0: np.ndarray | None) -> dict[str, Any]:
    substeps = int(round(dt / 1e-3))
    run = simulate(d.system, d.controller(), x0=x0, t_end=d.case.t_end, dt=dt, substeps=substeps,
                   criteria=SuccessCriteria(track=d.case.track))
    return {"success": bool(run.success), "cost": float(dt * closed_loop_cost(run).J)}


def run() -> dict[str, Any]:
    rows = []
    for dt in SAMPLE_TIMES:
        for transcription in ("multiple_shooting", "hermite_simpson") if dt == 1e-3 else ("multiple_shooting",):
            t0 = time.perf_counter()
            designs = _designs(dt, transcription)
            t_design = time.perf_counter() - t0
            for label, d in designs.items():
                row: dict[str, Any] = {"dt_ms": dt * 1e3, "reference": transcription, "design": label}
                row["nominal"] = _run(d, dt, None)
                row["offset"] = _run(d, dt, d.trajectory.problem.x0 + OFFSET)
                try:
                    app = simulate_apparatus(d, Scenario.paper_rig(tau=0.01), seed=0)
                    row["apparatus"] = {"success": bool(app.success), "cost": float(dt * closed_loop_cost(app).J)}
                except Exception as exc:  # noqa: BLE001 - a refused run is a result of the study
                    row["apparatus"] = {"error": f"{type(exc).__name__}: {exc}"[:300]}
                row["max_abs_K"] = float(np.max(np.abs(d.gains.K)))
                row["design_time_s"] = t_design
                rows.append(row)
                print(json.dumps(row), flush=True)
    return {"machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "load_average_end": os.getloadavg()}, "rows": rows}


def table(result: dict[str, Any]) -> str:
    lines = [
        "| dt | reference | design | closed loop (cost) | 0.02 rad off (cost) | apparatus (cost) | max abs K |",
        "|---|---|---|---|---|---|---|",
    ]

    def cell(r: dict[str, Any]) -> str:
        if "error" in r:
            return "refused"
        return f"{'ok' if r['success'] else 'fails'} ({r['cost']:.3g})"

    for r in result["rows"]:
        lines.append(
            f"| {r['dt_ms']:g} ms | {r['reference']} | {r['design']} | {cell(r['nominal'])} | {cell(r['offset'])} | "
            f"{cell(r['apparatus'])} | {r['max_abs_K']:.1f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    res = run()
    OUT.write_text(json.dumps(res, indent=1) + "\n")
    print(table(res))
