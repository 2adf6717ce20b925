"""Every stage for N = 1..5 links and horizons T = 2, 4, 8 s, cold and warm, with fitted growth exponents.

The plant is a chain of N identical rods on a cart (the double and triple presets' links:
``L = 0.25 m``, ``m = 0.1 kg``, ``d = 1e-4 N m s``), the problem the presets' swing-up (``|x| <= 0.5
m``, ``|u| <= 25 m/s^2``, ``T / 0.01`` intervals, the robust solver's retries), the weights the
presets' (10, 1 per link, 50, 1 for the cart). Each (N, T) runs in a fresh process with an empty
compile cache of its own:

* **cold**: the first call of each stage in that process, compiling included: the trajectory
  (``solve_case``), the TV-LQR on the 1 ms grid (``design`` on that trajectory: the reference, the
  CARE at the end state, the sweep and the gains), the closed-loop simulation for
  ``T + 2 s`` (``Design.simulate``); ``compile_s`` is the compiler's own time (from the compile
  cache's log), per library;
* **warm**: the same three stages again in the same process (the compiled libraries loaded, the
  trajectory's NLP built for this mesh reused), the median of ``--repeats`` runs.

A stage that fails (an infeasible horizon) is recorded with its error. The growth exponents are the
least-squares fit ``log t = c + a log N + b log T`` over the cells that succeeded, per stage, cold
and warm. Writes ``benchmarks/scaling.json`` and prints Markdown tables.

Run from the repository root: ``python benchmarks/scaling.py`` (about 10-20 minutes on 2 cores);
``--links 1 2 3 --horizons 2 4`` for a subset.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
STAGES = ("trajectory", "tvlqr", "simulation")


def _case(n_links: int, T: float) -> Any:
    from swingup.models import Link, cart_pendulum
    from swingup.pipeline import Case
    from swingup.trajectory import CollocationOptions, RetryOptions, paper_problem

    system = cart_pendulum([Link.rod(0.25, m=0.1, d=1e-4)] * n_links, name=f"chain{n_links}")
    q = [10.0, 1.0] * n_links + [50.0, 1.0]
    return Case(
        name=f"chain{n_links}_T{T:g}",
        problem=paper_problem(system, T=T),
        Q=np.diag(q),
        R=np.array([[1.0]]),
        t_end=T + 2.0,
        collocation=CollocationOptions(n_intervals=int(round(T / 0.01))),
        robust=RetryOptions(),
    )


class _Compiles(logging.Handler):
    """Collects the compile cache's ``compiled NAME into PATH in S s`` records."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.seen: list[tuple[str, float]] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.msg.startswith("compiled %s into %s in"):
            self.seen.append((str(record.args[0]), float(record.args[2])))  # type: ignore[index]


def _stages(case: Any) -> tuple[dict[str, float], Any]:
    from swingup.pipeline import design, solve_case

    t: dict[str, float] = {}
    t0 = time.perf_counter()
    traj = solve_case(case)
    t["trajectory"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = design(case, trajectory=traj)  # the reference on the 1 ms grid, the CARE and the TV-LQR
    t["tvlqr"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim = d.simulate()
    t["simulation"] = time.perf_counter() - t0
    return t, {"success": bool(sim.success), "ipopt_iterations": int(getattr(traj.report, "total_iterations", -1))}


def one(n_links: int, T: float, repeats: int) -> dict[str, Any]:
    """Cold then warm stages of one cell, in this process (its compile cache must be empty)."""
    handler = _Compiles()
    logger = logging.getLogger("swingup.codegen.cache")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    row: dict[str, Any] = {"N": n_links, "T": T}
    t0 = time.perf_counter()
    try:
        case = _case(n_links, T)
        cold, info = _stages(case)
    except Exception as exc:  # noqa: BLE001 - a failed cell is a result of the sweep
        row.update(error=f"{type(exc).__name__}: {exc}"[:300], cold_total_s=time.perf_counter() - t0)
        return row
    row["cold"] = cold
    row["cold_total_s"] = time.perf_counter() - t0
    row["compile_s"] = {name: round(s, 3) for name, s in handler.seen}
    row.update(info)
    warm = [_stages(case)[0] for _ in range(repeats)]
    row["warm"] = {k: float(np.median([w[k] for w in warm])) for k in STAGES}
    return row


def fit(rows: list[dict[str, Any]], key: str, stage: str) -> dict[str, float] | None:
    """``log t = c + a log N + b log T`` by least squares over the cells with a time."""
    pts = [(r["N"], r["T"], r[key][stage]) for r in rows if key in r and r[key].get(stage, 0) > 0]
    if len(pts) < 3 or len({p[0] for p in pts}) < 2 or len({p[1] for p in pts}) < 2:
        return None
    A = np.array([[1.0, np.log(n), np.log(T)] for n, T, _ in pts])
    y = np.log([p[2] for p in pts])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return {"exponent_N": float(coef[1]), "exponent_T": float(coef[2]), "cells": len(pts)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--links", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--horizons", type=float, nargs="+", default=[2.0, 4.0, 8.0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "scaling.json"), help="written after every cell, complete at the end")
    ap.add_argument("--one", type=float, nargs=2, metavar=("N", "T"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(one(int(args.one[0]), args.one[1], args.repeats)))
        return
    sys.path.insert(0, str(HERE))
    from run import machine_info

    rows = []
    for n_links in args.links:
        for T in args.horizons:
            with tempfile.TemporaryDirectory(prefix="swingup-scaling-") as cache:
                env = dict(os.environ, SWINGUP_CACHE_DIR=cache)
                cmd = [sys.executable, __file__, "--one", str(n_links), str(T), "--repeats", str(args.repeats)]
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            try:
                row = json.loads(proc.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                row = {"N": n_links, "T": T, "error": f"the run failed: {proc.stderr.strip()[-300:]}"}
            rows.append(row)
            print(f"N = {n_links}, T = {T:g}: {row.get('cold_total_s', float('nan')):.1f} s cold", file=sys.stderr, flush=True)
            Path(args.out).write_text(json.dumps({"machine": machine_info(), "cells": rows, "partial": True}, indent=1) + "\n")
    fits = {f"{key}_{stage}": fit(rows, key, stage) for key in ("cold", "warm") for stage in STAGES}
    Path(args.out).write_text(json.dumps({"machine": machine_info(), "cells": rows, "fits": fits}, indent=1) + "\n")
    print("| N | T (s) | trajectory cold / warm (s) | TV-LQR cold / warm (ms) | simulation cold / warm (ms) | compile (s) | closed loop |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['N']} | {r['T']:g} | failed: {r['error'][:80]} | | | | |")
            continue
        c, w = r["cold"], r["warm"]
        print(
            f"| {r['N']} | {r['T']:g} | {c['trajectory']:.2f} / {w['trajectory']:.2f} | {1e3 * c['tvlqr']:.0f} / {1e3 * w['tvlqr']:.1f} "
            f"| {1e3 * c['simulation']:.0f} / {1e3 * w['simulation']:.1f} | {sum(r['compile_s'].values()):.2f} "
            f"| {'success' if r['success'] else 'failed'} |"
        )
    print("\n| stage | cold: exponent in N, in T | warm: exponent in N, in T |\n|---|---|---|")
    for stage in STAGES:
        cells = []
        for key in ("cold", "warm"):
            f = fits[f"{key}_{stage}"]
            cells.append("-" if f is None else f"{f['exponent_N']:.2f}, {f['exponent_T']:.2f}")
        print(f"| {stage} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
