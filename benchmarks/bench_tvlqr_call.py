"""The whole TV-LQR call on the 1 ms grid, part by part, against another checkout's implementation.

``tvlqr(system, reference, Q, R)`` as ``swingup run`` calls it, for the paper's, the double and the
triple preset (their designed swing-ups) and 4 and 5 links (the synthetic reference of
``bench_riccati.py``), timed whole and in its parts:

* ``care``: the terminal design (:func:`swingup.lqr.equilibrium_lqr`: checks, stabilisability,
  the algebraic Riccati equation, the closed loop);
* ``step``: the default Runge-Kutta step (:func:`swingup.lqr.riccati.step_rule`, interval by
  interval; in a version without it, the one step of :func:`swingup.lqr.riccati.default_max_step`);
* ``sweep_setup``: the sweep's nodes (by that default) and the reference on them
  (:class:`swingup.lqr.RiccatiSweep`);
* ``sweep``: the backward sweep (:meth:`swingup.lqr.RiccatiSweep.solve`);
* ``gains``: ``K = -R^-1 B^T P`` on the output grid.

The parts are timed on their own, with the public functions both versions have, so their sum is
not the whole call (which shares work between them). ``--against SRC`` (a ``src`` folder, e.g. the
main checkout's) runs the same measurement with that code: the two alternate in fresh processes,
``--rounds`` times each, and the ratios ``against / this`` of the medians are reported. Every
process records ``/proc/loadavg``; under load the absolute times grow, the ratios much less. The
whole call's CPU time on the calling thread (``time.thread_time``; the compiled code and the
single-threaded BLAS run there) is recorded too: time spent waiting for a core under load is not in
it, so it is close to what an idle machine takes.
Writes ``benchmarks/tvlqr_call.json`` and prints a table.

Run from the repository root: ``python benchmarks/bench_tvlqr_call.py [--against ../main/src] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _loadavg() -> list[float]:
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def _cases(quick: bool) -> list[tuple[str, Any, Any, np.ndarray, np.ndarray]]:
    sys.path.insert(0, str(HERE))
    from bench_riccati import _synthetic_case

    from swingup.pipeline import design, get_case

    out = []
    for name in ("paper", "double", "triple"):
        d = design(get_case(name))
        out.append((name, d.system, d.reference, np.asarray(d.case.Q, dtype=float), np.atleast_2d(d.case.R)))
    if not quick:
        for k in (4, 5):
            out.append((f"{k} links", *_synthetic_case(k)))
    return out


def _best(fn: Any, reps: int) -> list[float]:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return ts


def _time_case(system: Any, ref: Any, Q: np.ndarray, R: np.ndarray, reps: int) -> dict[str, Any]:
    import inspect

    from swingup._util.blas import single_thread_blas
    from swingup.lqr import RiccatiSweep, equilibrium_lqr, tvlqr
    from swingup.lqr import riccati as lr

    g = tvlqr(system, ref, Q, R)  # loads the compiled kernels
    pv, T, Rinv = system.param_values, float(ref.horizon), np.linalg.inv(R)
    xT, uT = (v[-1] for v in ref.evaluate(np.array([T])))
    # the default step: interval by interval (step_rule) where the version has it, else one step
    by_interval = inspect.signature(RiccatiSweep).parameters["max_step"].default is None
    if by_interval:
        step_fn = lambda: lr.step_rule(system, ref, pv)  # noqa: E731
        setup = lambda: RiccatiSweep(system, ref, g.t, p=pv)  # noqa: E731
    else:
        step = lr.default_max_step(system, ref, pv)
        step_fn = lambda: lr.default_max_step(system, ref, pv)  # noqa: E731
        setup = lambda: RiccatiSweep(system, ref, g.t, max_step=step, p=pv)  # noqa: E731
    sweep = setup()
    parts = {
        "whole": lambda: tvlqr(system, ref, Q, R),
        "care": lambda: equilibrium_lqr(system, xT, uT, Q, R, pv),
        "step": step_fn,
        "sweep_setup": setup,
        "sweep": lambda: sweep.solve(g.S, Q, Rinv),
        "gains": lambda: lr._gains(system, g.P, g.x_ref, g.u_ref, pv, Rinv, symmetric=True),
    }
    ts: dict[str, list[float]] = {k: [] for k in parts}
    cpu: list[float] = []  # the whole call's CPU time on this thread: what an idle core would take
    with single_thread_blas():
        for _ in range(reps):  # interleaved
            for k, fn in parts.items():
                c0 = time.thread_time()
                ts[k] += _best(fn, 1)
                if k == "whole":
                    cpu.append(time.thread_time() - c0)
    return {
        "n_states": system.n_states,
        "steps": int(sweep._n_steps),
        "min_ms": {k: 1e3 * min(v) for k, v in ts.items()},
        "median_ms": {k: 1e3 * float(np.median(v)) for k, v in ts.items()},
        "whole_cpu_ms": {"min": 1e3 * min(cpu), "median": 1e3 * float(np.median(cpu))},
    }


def worker(quick: bool, reps: int) -> dict[str, Any]:
    """Time every case's call and parts with the ``swingup`` on ``sys.path``."""
    rows = {name: _time_case(system, ref, Q, R, reps) for name, system, ref, Q, R in _cases(quick)}
    return {"loadavg": _loadavg(), "cases": rows}


def _run(src: str, quick: bool, reps: int) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=src)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--reps", str(reps)] + (["--quick"] if quick else [])
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="another checkout's src folder to compare with")
    ap.add_argument("--rounds", type=int, default=2, help="processes per version (alternating)")
    ap.add_argument("--reps", type=int, default=15, help="calls per part and process")
    ap.add_argument("--quick", action="store_true", help="the presets only (no 4 and 5 links)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "tvlqr_call.json"))
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.quick, args.reps)))
        return
    versions = {"this": str(ROOT / "src")}
    if args.against:
        versions["against"] = str(Path(args.against).resolve())
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in versions}
    for _ in range(args.rounds):
        for k, src in versions.items():
            runs[k].append(_run(src, args.quick, args.reps))
            print(f"done {k}", file=sys.stderr, flush=True)
    summary: dict[str, Any] = {}
    for k, rs in runs.items():
        cases = rs[0]["cases"]
        summary[k] = {
            c: {p: float(np.median([r["cases"][c]["median_ms"][p] for r in rs])) for p in cases[c]["median_ms"]} for c in cases
        }
        summary[k + "_min"] = {c: {p: min(r["cases"][c]["min_ms"][p] for r in rs) for p in cases[c]["min_ms"]} for c in cases}
    labels = {"this": "src", **({"against": args.against} if args.against else {})}  # as given, not this machine's paths
    result = {"versions": labels, "loadavg": {k: [r["loadavg"] for r in rs] for k, rs in runs.items()}, "median_ms": summary, "runs": runs}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    parts = ("whole", "care", "step", "sweep_setup", "sweep", "gains")
    print("| case | version | " + " | ".join(f"{p} (ms)" for p in parts) + " |")
    print("|" + "---|" * (len(parts) + 2))
    for c in summary["this"]:
        for k in versions:
            cells = " | ".join(f"{summary[k][c][p]:.2f} (min {summary[k + '_min'][c][p]:.2f})" for p in parts)
            print(f"| {c} | {k} ({runs[k][0]['cases'][c].get('steps', '?')} steps) | {cells} |")
        if "against" in versions:
            ratios = " | ".join(f"{summary['against'][c][p] / summary['this'][c][p]:.2f}x" for p in parts)
            print(f"| {c} | against / this | {ratios} |")
    print("whole call, CPU time of the calling thread (ms, median of the processes' medians):")
    for c in summary["this"]:
        print(f"  {c}: " + ", ".join(f"{k} {np.median([r['cases'][c]['whole_cpu_ms']['median'] for r in runs[k]]):.2f}" for k in versions))
    print("load average per process:", {k: [r[0] for r in v] for k, v in result["loadavg"].items()})


if __name__ == "__main__":
    main()
