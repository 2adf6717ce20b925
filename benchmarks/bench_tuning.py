"""Benchmark of the weight tuning (issue: Table 1 by global search), ratios against the baseline in one run.

On the paper's scenario (the reference sampled every 10 ms and interpolated to 1 ms, nominal plant):

(a) one evaluation, TV-LQR plus one 4 s closed-loop simulation at 1 ms plus the cost of eq. (23):
    :meth:`swingup.tuning.Evaluator.evaluate` against the same evaluation built on the literal
    baseline (:func:`baseline.baseline_care` + :func:`baseline.baseline_tvlqr` +
    :func:`baseline.baseline_simulate`, the cost computed on its output with the same definition);
    interleaved rounds, medians; the two costs are compared as a check;
(b) the whole Table 1 (both variants, the default multi-start search) on ``--workers`` processes
    (default 2), wall time from the design to the last row;
(c) with ``--compare``: both search methods (multi-start, differential evolution) for seeds 0, 1, 2:
    J, evaluations and wall time per variant.

Usage: ``python benchmarks/bench_tuning.py [--rounds 5] [--baseline-rounds 2] [--workers 2] [--compare]``.
Writes ``benchmarks/tuning.json`` and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import baseline as bl  # noqa: E402

from swingup.pipeline import design, get_case  # noqa: E402
from swingup.tuning import CostDefinition, Evaluator, SearchOptions, table_1  # noqa: E402


def baseline_evaluation(ref: bl.PaperReference, Q: np.ndarray, R: np.ndarray, t_end: float, w: float) -> float:
    """The evaluation on the literal baseline: CARE, ode45-style Riccati sweep, Python MIL loop, cost."""
    T = float(ref.t[-1])
    A0, B0 = bl.getlinsys(T, ref)
    S, _, _ = bl.baseline_care(A0, B0, Q, R)
    t_tab, _, K_tab = bl.baseline_tvlqr(ref, Q, R, S, 0.0, T)
    x0 = np.array([ref.x1[0], ref.x2[0], ref.x3[0], ref.x4[0]])
    sim = bl.baseline_simulate(ref, t_tab, K_tab, x0, t_end)
    t, x = sim["t"], sim["x"]
    u_last = bl.baseline_controller_step(t[-1], x[-1], ref, t_tab, K_tab, True)
    u = np.concatenate([sim["u"], [u_last]])
    xr = np.column_stack([np.interp(t, ref.t, c) for c in (ref.x1, ref.x2, ref.x3, ref.x4)])
    ur = np.interp(t, ref.t, ref.u)
    e = x - xr
    e[:, 0] = np.pi - np.mod(np.pi - e[:, 0], 2.0 * np.pi)
    return float(np.sum(e**2) + w * np.sum((u - ur) ** 2))


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of the evaluation timing (20 project calls each)")
    ap.add_argument("--baseline-rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--compare", action="store_true", help="also compare the search methods over seeds 0, 1, 2")
    ap.add_argument("--out", default=str(HERE / "tuning.json"))
    args = ap.parse_args()

    d = design(get_case("paper").replace(reference="paper"))
    case = d.case
    ref = d.reference
    pref = bl.PaperReference(t=ref.t, x1=ref.x[:, 0], x2=ref.x[:, 1], x3=ref.x[:, 2], x4=ref.x[:, 3], u=ref.u[:, 0])
    cost = CostDefinition(case.energy_weight)
    ev = Evaluator(d, cost=cost)
    Q, R = case.Q, case.R
    ev.evaluate(Q, R)  # warm-up (compiled kernels)

    ours: list[float] = []
    base: list[float] = []
    pipeline: list[float] = []
    J_ours = J_base = float("nan")
    for r in range(max(args.rounds, args.baseline_rounds)):
        if r < args.rounds:
            for _ in range(20):
                t0 = time.perf_counter()
                J_ours = ev.evaluate(Q, R).J
                ours.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            d.with_weights(Q, R).simulate().cost(case.energy_weight, feedback_only=True)
            pipeline.append(time.perf_counter() - t0)
        if r < args.baseline_rounds:
            t0 = time.perf_counter()
            J_base = baseline_evaluation(pref, Q, R, case.t_end, case.energy_weight)
            base.append(time.perf_counter() - t0)
    t_ours, t_base = _median(ours), _median(base)

    t0 = time.perf_counter()
    d2 = design(get_case("paper").replace(reference="paper"))
    tab = table_1(d2, workers=args.workers)
    t_table = time.perf_counter() - t0

    result: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor(), "machine": platform.machine()},
        "evaluation": {
            "project_median_s": t_ours,
            "project_min_s": min(ours),
            "design_with_weights_plus_simulate_median_s": _median(pipeline),
            "baseline_median_s": t_base,
            "speedup": t_base / t_ours,
            "J_project": J_ours,
            "J_baseline": J_base,
            "J_relative_difference": abs(J_ours - J_base) / J_base,
            "target": "<= 15 ms and >= 30x the baseline",
        },
        "table_1": {
            "workers": args.workers,
            "wall_time_s": t_table,
            "target": "<= 60 s on 2 cores",
            "rows": [
                {
                    "variant": r.variant,
                    "weights": r.weights,
                    "J": r.J,
                    "J_ratio": r.J / tab.initial.J,
                    "parts": r.parts.as_dict(),
                    "evaluations": r.evaluations,
                    "failures": r.failures,
                    "wall_time_s": r.wall_time,
                    "swings_up": r.success,
                }
                for r in tab.rows
            ],
        },
    }
    print(f"one evaluation: project {t_ours * 1e3:.2f} ms (median; min {min(ours) * 1e3:.2f} ms), "
          f"baseline {t_base:.3f} s -> {t_base / t_ours:.0f}x; J {J_ours:.6g} vs baseline {J_base:.6g}")
    print(f"Table 1 ({args.workers} workers): {t_table:.1f} s")
    for r in tab.rows:
        print(f"  {r.variant:<8} " + " ".join(f"{k}={v:.4g}" for k, v in r.weights.items())
              + f"  J={r.J:.5g} ({r.J / tab.initial.J:.3f})  {r.evaluations} evals  {r.wall_time:.1f} s")

    if args.compare:
        comp = []
        for method in ("multistart", "de"):
            for seed in (0, 1, 2):
                t0 = time.perf_counter()
                tb = table_1(d2, options=SearchOptions(method=method, seed=seed), workers=args.workers)
                wall = time.perf_counter() - t0
                row = {"method": method, "seed": seed, "wall_time_s": wall}
                for r in tb.results:
                    row[r.variant] = {"J": r.J, "evaluations": r.evaluations, "wall_time_s": r.wall_time, "weights": r.weights}
                comp.append(row)
                print(f"  {method:<10} seed {seed}: " + "; ".join(
                    f"{r.variant} J={r.J:.7g} {r.evaluations} evals {r.wall_time:.1f} s" for r in tb.results) + f"; total {wall:.1f} s")
        result["methods"] = comp
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
