"""Benchmark: 1000 closed-loop runs of the single pendulum on the apparatus (4 s at 1 ms).

The apparatus is the paper's rig: speed loop ``1/(tau s + 1)``, 2048-count angle encoder, 10 um cart
encoder, backward-difference velocities; every run draws +/-5 % parameters, ``tau`` in [5, 20] ms and
a 0.01 rad initial offset (:mod:`swingup.analysis.robust`).

* ``compiled``: :func:`swingup.analysis.monte_carlo` (one compiled C loop per run, threads);
* ``baseline``: the same scenarios one by one in the style of ``benchmarks/baseline.py``'s
  ``baseline_simulate`` (a Python loop over the time grid, ``np.interp`` of the tables at every step,
  a Python right-hand side per RK4 stage), extended by the speed loop and the encoders. It is timed
  on a subset of runs and extrapolated; its states are compared with the compiled runs.

Usage: ``python benchmarks/bench_robust.py [--runs 1000] [--baseline-runs 5] [--workers 0]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import baseline as bl  # noqa: E402

from swingup.analysis import STANDARD_UNCERTAINTY, draw_specs, monte_carlo  # noqa: E402
from swingup.pipeline import design  # noqa: E402
from swingup.simulation.apparatus import Scenario, apparatus_for  # noqa: E402


def baseline_apparatus_simulate(
    ref: bl.PaperReference,
    t_table: np.ndarray,
    K_table: np.ndarray,
    x0: np.ndarray,
    t_end: float,
    *,
    l_eff: float,
    b: float,
    g: float,
    tau: float,
    counts: int = 2048,
    cart_res: float = 10e-6,
    dt: float = 1e-3,
) -> np.ndarray:
    """The paper's rig in the style of ``baseline_simulate``: Python loop, ``np.interp``, RK4 of eq. (19)-(22).

    The controller sees the encoder readings (rounded to counts) and backward differences; its
    acceleration is integrated to ``vsp`` and the cart follows ``(vsp - dx)/tau``.
    """
    M = int(round(t_end / dt))
    x = np.empty((M + 1, 4))
    x[0] = x0
    vsp = x0[3]
    res_a = 2 * math.pi / counts
    q_prev = np.array([res_a * math.floor(x0[0] / res_a + 0.5), cart_res * math.floor(x0[2] / cart_res + 0.5)])

    def rhs(s: np.ndarray, u: float) -> np.ndarray:
        a = (s[4] - s[3]) / tau
        d = bl.plant_rhs(s[:4], a, l_eff, b, g)
        return np.append(d, u)

    for k in range(M):
        xk = x[k]
        q = np.array([res_a * math.floor(xk[0] / res_a + 0.5), cart_res * math.floor(xk[2] / cart_res + 0.5)])
        v = (q - q_prev) / dt
        q_prev = q
        xm = np.array([q[0], v[0], q[1], v[1]])
        u = bl.baseline_controller_step(k * dt, xm, ref, t_table, K_table, True)
        s = np.append(xk, vsp)
        k1 = rhs(s, u)
        k2 = rhs(s + 0.5 * dt * k1, u)
        k3 = rhs(s + 0.5 * dt * k2, u)
        k4 = rhs(s + dt * k3, u)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[k + 1] = s[:4]
        vsp = s[4]
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--baseline-runs", type=int, default=5)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)

    d = design("paper")
    scenario = Scenario.paper_rig(tau=0.01)
    monte_carlo(d, scenario, runs=4, seed=args.seed)  # compile and warm up
    t0 = time.perf_counter()
    mc = monte_carlo(d, scenario, runs=args.runs, seed=args.seed, workers=args.workers)
    t_compiled = time.perf_counter() - t0

    app = apparatus_for(d, scenario)
    specs = draw_specs(app, STANDARD_UNCERTAINTY, args.baseline_runs, args.seed)
    ctrl = d.controller()
    ref = bl.PaperReference(ctrl.t, *ctrl.x_ref.T, ctrl.u_ref[:, 0])
    names = app.plant.param_names
    t_base = 0.0
    max_dev = 0.0
    for spec in specs:
        p = dict(zip(names, spec.params, strict=True))
        inertia = p["J1"] + p["m1"] * p["a1"] ** 2
        # eq. (20) with the drawn link: 3/4 g/l -> m a g / I, 3/4 / l -> m a / I, b -> d / I
        l_eff = inertia / (p["m1"] * p["a1"]) * 0.75
        b_eff = p["d1"] / inertia
        t1 = time.perf_counter()
        xb = baseline_apparatus_simulate(
            ref, ctrl.t, ctrl.K[:, 0, :], spec.x0, app.t_end, l_eff=l_eff, b=b_eff, g=p["g"], tau=spec.tau
        )
        t_base += time.perf_counter() - t1
        res = app.run(params=spec.params, tau=spec.tau, x0=spec.x0)
        max_dev = max(max_dev, float(np.max(np.abs(xb[:, [0, 2]] - res.x[:, [0, 2]]))))
    per_base = t_base / len(specs)
    est_base = per_base * args.runs
    lo, hi = mc.interval
    out = {
        "runs": args.runs,
        "steps_per_run": int(app.n_steps),
        "compiled_s": t_compiled,
        "compiled_per_run_ms": 1e3 * t_compiled / args.runs,
        "baseline_per_run_s": per_base,
        "baseline_estimated_s": est_base,
        "speedup": est_base / t_compiled,
        "baseline_vs_compiled_max_position_deviation": max_dev,
        "success_rate": mc.success_rate,
        "wilson_95": [lo, hi],
        "workers": args.workers,
    }
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
