"""The TV-LQR and its Riccati sweep for N = 1..5 links: the compiled sweep against the previous one, in one run.

For each case, the whole ``tvlqr`` call on the 1 ms grid (CARE, the sweep, the gains) and the sweep
alone (:meth:`swingup.lqr.RiccatiSweep.solve`) are timed, interleaved in rounds, for:

* ``new``: ``tvlqr`` as it is now (the hand-written C sweep, :mod:`swingup.codegen.riccati`, from
  5 states on; CasADi's unrolled step below), and the hand-written sweep alone on each
  instruction-set path the CPU has (portable, AVX2, AVX-512; the default is the best), for every
  model, the paper's too;
* ``previous``: the CasADi-generated RK4 step in the compiled step loop (the implementation before
  this sweep, rebuilt here from the VM fallback's step function, compiled the way it was).

The cases are the paper's (single pendulum, its dense reference), the double and the triple preset
(their designed swing-ups), and 4 and 5 links (identical rods as the presets', along a smooth
synthetic swinging reference of 3 s: no swing-up is solved for them here; the sweep's cost depends
on the grid and the model, not on the reference being optimal). ``--quick`` leaves out 4 and 5 links.

Reported per case: minimum and median times, the ratios previous / new, GFLOP/s executed by the
sweep's matrix arithmetic (the flop count of the sparse products it performs, the model's Jacobians
not counted) and on the dense model (every product dense, as if ``A`` were full), each as a
fraction of one core's double-precision peak (the CPU's clock from ``/proc/cpuinfo`` times 32
flops per cycle with AVX-512 and two FMA units, 16 with AVX2), and the largest relative gain
deviation from the high-accuracy reference (``tvlqr(method="scipy", rtol=1e-12)``) for the paper's
and the double's case. Writes ``benchmarks/riccati.json`` and prints a table.

Run from the repository root: ``python benchmarks/bench_riccati.py [--quick]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run import machine_info  # noqa: E402

from swingup.codegen import StepLoop  # noqa: E402
from swingup.codegen.riccati import ISA_NAMES, RiccatiKernel  # noqa: E402
from swingup.lqr import RiccatiSweep, tvlqr  # noqa: E402
from swingup.lqr.riccati import _rk4_carry_step_function, _sweep_source, default_max_step  # noqa: E402
from swingup.models import Link, cart_pendulum  # noqa: E402
from swingup.pipeline import design, get_case  # noqa: E402
from swingup.trajectory import SampledReference  # noqa: E402


def _synthetic_case(n_links: int) -> tuple[Any, Any, np.ndarray, np.ndarray]:
    system = cart_pendulum([Link.rod(0.25, m=0.1, d=1e-4)] * n_links, name=f"chain{n_links}")
    T = 3.0
    t = np.linspace(0.0, T, 301)
    n = system.n_states
    X = np.zeros((t.size, n))
    s = 1.0 - t / T  # the swing dies out: at rest upright at T (the CARE's equilibrium)
    for i in range(n_links):
        w = 2.0 + i
        X[:, i] = 0.4 * np.sin(w * t) * s**2
        X[:, n_links + 1 + i] = 0.4 * (w * np.cos(w * t) * s**2 - 2.0 * np.sin(w * t) * s / T)
    X[:, n_links] = 0.1 * np.sin(t) * s**2
    X[:, -1] = 0.1 * (np.cos(t) * s**2 - 2.0 * np.sin(t) * s / T)
    q = [10.0, 1.0] * n_links + [50.0, 1.0]
    return system, SampledReference(t, X, np.zeros((t.size, 1))), np.diag(q), np.array([[1.0]])


def _previous(system: Any) -> Any:
    """A copy of the model whose sweep is the previous implementation (compiled CasADi step)."""
    twin = dataclasses.replace(system, _kernels={})  # its own compiled helpers
    loop, ab_nz = _rk4_carry_step_function(twin)
    twin._kernels["riccati_sweep"] = (None, ab_nz)
    twin._kernels["riccati_rk4_carry"] = (StepLoop(loop.step), ab_nz)
    return twin


def _hand_written(system: Any) -> Any:
    """A copy of the model that runs the hand-written sweep whatever its size."""
    twin = dataclasses.replace(system, _kernels={})
    ab, sp_a, sp_b, src = _sweep_source(twin)
    twin._kernels["riccati_sweep"] = (RiccatiKernel.build(ab, sp_a, sp_b, src), ab)
    return twin


def _flops(n: int, m: int, nnz_a: int, nnz_b: int, dense: bool) -> float:
    """Flops of one RK4 step of the sweep: four right-hand sides and the stage sums."""
    na, nb = (n * n, n * m) if dense else (nnz_a, nnz_b)
    rhs = 2 * n * na + 2 * n * nb + 2 * n * m * m + n * n * (2 + 2 * m)
    return 4 * rhs + 6 * 2 * n * n + n * n


def _peak_gflops(isa: str) -> float | None:
    try:
        mhz = max(float(line.split(":")[1]) for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("cpu MHz"))
    except (OSError, ValueError):
        return None
    return mhz * 1e-3 * {"avx512": 32, "avx2": 16, "portable": 16}[isa]


def _time(fn: Any, rounds: int) -> list[float]:
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _stats(ts: list[float]) -> dict[str, float]:
    return {"min_ms": 1e3 * min(ts), "median_ms": 1e3 * float(np.median(ts))}


def bench_case(name: str, system: Any, ref: Any, Q: np.ndarray, R: np.ndarray, rounds: int, accuracy: bool) -> dict[str, Any]:
    old = _previous(system)
    g = tvlqr(system, ref, Q, R)  # loads the compiled sweep
    tvlqr(old, ref, Q, R)
    step = default_max_step(system, ref)
    sweep = RiccatiSweep(_hand_written(system), ref, g.t, max_step=step, p=system.param_values)
    sweep_old = RiccatiSweep(old, ref, g.t, max_step=step, p=system.param_values)
    Rinv = np.linalg.inv(R)
    kernel = sweep._kernel
    isas = list(range(kernel.best_isa + 1))
    res: dict[str, list[float]] = {k: [] for k in ["tvlqr_new", "tvlqr_previous", "sweep_previous"] + [f"sweep_{ISA_NAMES[i]}" for i in isas]}
    for _ in range(rounds):  # interleaved
        res["tvlqr_previous"] += _time(lambda: tvlqr(old, ref, Q, R), 1)
        res["tvlqr_new"] += _time(lambda: tvlqr(system, ref, Q, R), 3)
        res["sweep_previous"] += _time(lambda: sweep_old.solve(g.S, Q, Rinv), 1)
        for i in isas:
            res[f"sweep_{ISA_NAMES[i]}"] += _time(lambda i=i: sweep.solve(g.S, Q, Rinv, isa=i), 3)
    n, m = system.n_states, system.n_inputs
    P_old = sweep_old.solve(g.S, Q, Rinv)
    out: dict[str, Any] = {
        "case": name,
        "n_states": n,
        "rk4_steps": int(sweep._n_steps),
        "max_step_s": step,
        "jacobians_in_lanes": bool(kernel.lanes),
        "nnz_A_B": list(kernel.nnz),
        "timings": {k: _stats(v) for k, v in res.items()},
        "P_rel_dev_new_vs_previous": float(np.max(np.abs(sweep.solve(g.S, Q, Rinv) - P_old)) / np.max(np.abs(P_old))),
    }
    t = out["timings"]
    out["ratio_tvlqr_previous_over_new"] = t["tvlqr_previous"]["median_ms"] / t["tvlqr_new"]["median_ms"]
    best = ISA_NAMES[kernel.best_isa]
    out["ratio_sweep_previous_over_new"] = t["sweep_previous"]["median_ms"] / t[f"sweep_{best}"]["median_ms"]
    for dense in (False, True):
        fl = _flops(n, m, *kernel.nnz, dense) * sweep._n_steps
        key = "dense_model" if dense else "executed"
        rate = fl / (t[f"sweep_{best}"]["min_ms"] * 1e-3) * 1e-9
        peak = _peak_gflops(best)
        out[f"gflops_{key}"] = rate
        out[f"fraction_of_peak_{key}"] = None if peak is None else rate / peak
    if accuracy:
        hi = tvlqr(system, ref, Q, R, method="scipy", rtol=1e-12)
        scale = np.max(np.abs(hi.K), axis=0)
        out["max_rel_gain_dev_vs_reference"] = float(np.max(np.abs(g.K - hi.K) / scale))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds; 1 to 3 links only")
    ap.add_argument("--out", default=str(HERE / "riccati.json"))
    args = ap.parse_args()
    rounds = 3 if args.quick else 7
    cases = []
    for name in ("paper", "double", "triple"):
        d = design(get_case(name))
        cases.append((name, d.system, d.reference, d.case.Q, d.case.R, name != "triple"))
    if not args.quick:
        for k in (4, 5):
            cases.append((f"{k} links", *_synthetic_case(k), False))
    rows = []
    for name, system, ref, Q, R, acc in cases:
        rows.append(bench_case(name, system, ref, Q, R, rounds, acc))
        print(f"done {name}", file=sys.stderr, flush=True)
    result = {"machine": machine_info(), "cases": rows}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    hdr = (
        "| case | n | steps | TV-LQR new / previous (ms, median) | ratio | sweep " + " / ".join(ISA_NAMES)
        + " / previous (ms) | GFLOP/s executed (of peak) | dense model (of peak) | gain dev |"
    )
    print(hdr)
    print("|" + "---|" * 9)
    for r in rows:
        t = r["timings"]
        sw = " / ".join(f"{t[k]['median_ms']:.2f}" for k in t if k.startswith("sweep_") and k != "sweep_previous")
        fp, fd = r["fraction_of_peak_executed"], r["fraction_of_peak_dense_model"]
        print(
            f"| {r['case']} | {r['n_states']} | {r['rk4_steps']} | {t['tvlqr_new']['median_ms']:.2f} / {t['tvlqr_previous']['median_ms']:.2f} "
            f"| {r['ratio_tvlqr_previous_over_new']:.1f}x | {sw} / {t['sweep_previous']['median_ms']:.2f} "
            f"| {r['gflops_executed']:.2f} ({100 * (fp or 0):.1f} %) | {r['gflops_dense_model']:.2f} ({100 * (fd or 0):.1f} %) "
            f"| {r.get('max_rel_gain_dev_vs_reference', float('nan')):.1e} |"
        )


if __name__ == "__main__":
    main()
