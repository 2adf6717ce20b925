"""Benchmark: Monte Carlo in lanes against one run at a time, 1000 triple runs on the rig.

The triple preset on the paper's rig (speed loop ``tau`` = 10 ms, 2048-count angle encoders, 10 um
cart encoder) under :data:`swingup.analysis.STANDARD_UNCERTAINTY`, seed 0, 5 s runs at 1 ms, with
backward-difference velocities and with the Kalman filter. Every batch is
:func:`swingup.analysis.monte_carlo`:

* ``one_at_a_time``: ``lanes=False``, one call of the compiled step loop per run (the path before
  the lanes), with 1 thread;
* ``lanes``: the default, several runs per call of the compiled vector code
  (:mod:`swingup.codegen.lanes`), with 1 and 2 threads (``--workers``).

Each version runs in a process of its own, after a warm-up that compiles both kernels; every lane
batch is timed ``--repeat`` times and the best kept. The machine is shared: besides the wall time,
the CPU time of the process (every thread) is recorded, and ``cpu_s / workers`` is what the batch
takes on otherwise idle cores; ``/proc/loadavg`` is recorded next to every timing. The lanes'
summaries are checked to be bit-identical to those of one run at a time, and every batch's
summaries are reduced to a SHA-256 digest of their bits.

``--against SRC`` (another checkout's ``src`` folder, e.g. the main checkout's) runs the same
measurement with that code: the two versions alternate in fresh processes, ``--rounds`` times each;
the ratios ``against / this`` of the best times are reported, and the digests of the two versions
must agree (the same numbers to the last bit).

Usage (from the repository root): ``python benchmarks/bench_lanes.py [--against ../main/src]
[--rounds 2] [--runs 1000] [--repeat 2] [--velocity backward kalman] [--workers 1 2]
[--preset triple] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _loadavg() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _same(u: Any, v: Any) -> bool:
    """Equal values, NaN equal to NaN where the values are numbers (text fields compare as they are)."""
    x, y = np.asarray(u), np.asarray(v)
    numeric = x.dtype.kind in "biufc" and y.dtype.kind in "biufc"
    return bool(np.array_equal(x, y, equal_nan=numeric))


def _identical(a: Any, b: Any) -> bool:
    return all(
        all(_same(getattr(x, f.name), getattr(y, f.name)) for f in dataclasses.fields(x))
        for x, y in zip(a.summaries, b.summaries, strict=True)
    )


def _digest(mc: Any) -> str:
    """SHA-256 of every summary field's bits, in the order of the runs."""
    h = hashlib.sha256()
    for s in mc.summaries:
        for f in dataclasses.fields(s):
            v = getattr(s, f.name)
            h.update(f.name.encode())
            h.update(repr(v).encode() if v is None or isinstance(v, str) else np.ascontiguousarray(np.asarray(v)).tobytes())
    return h.hexdigest()


def worker(args: argparse.Namespace) -> dict[str, Any]:
    """Every batch with the ``swingup`` on ``sys.path``."""
    from swingup.analysis import monte_carlo
    from swingup.codegen.lanes import ISAS, cpu_isa
    from swingup.pipeline import design
    from swingup.simulation.apparatus import Scenario, Sensors

    d = design(args.preset)
    out: dict[str, Any] = {"lanes_isa": cpu_isa(), "lanes_per_vector": ISAS[cpu_isa()][0], "rows": []}
    for velocity in args.velocity:
        scenario = Scenario.paper_rig(sensors=Sensors.paper_rig().replace(velocity=velocity))
        for lanes in (False, True):
            monte_carlo(d, scenario, runs=16, seed=0, lanes=lanes)  # compile and warm up
        load = _loadavg()
        t0, c0 = time.perf_counter(), time.process_time()
        alone = monte_carlo(d, scenario, runs=args.runs, seed=0, workers=1, lanes=False)
        base = {"one_at_a_time_s": time.perf_counter() - t0, "one_at_a_time_cpu_s": time.process_time() - c0, "one_at_a_time_load": load}
        for workers in args.workers:
            row: dict[str, Any] = {"velocity": velocity, "workers": workers, **base}
            best, best_cpu, loads = float("inf"), float("inf"), []
            for _ in range(max(1, args.repeat)):
                loads.append(_loadavg())
                t0, c0 = time.perf_counter(), time.process_time()
                mc = monte_carlo(d, scenario, runs=args.runs, seed=0, workers=workers, lanes=True)
                best = min(best, time.perf_counter() - t0)
                best_cpu = min(best_cpu, time.process_time() - c0)
            row.update(lanes_s=best, lanes_cpu_s=best_cpu, lanes_load=loads)
            row["speedup"] = row["one_at_a_time_s"] / row["lanes_s"]
            row["cpu_speedup"] = row["one_at_a_time_cpu_s"] / row["lanes_cpu_s"]
            row["bit_identical"] = _identical(alone, mc)
            row["digest"] = _digest(mc)
            row["success_rate"] = mc.success_rate
            print(
                f"{velocity:9s} workers {workers}: one at a time {row['one_at_a_time_s']:.2f} s (CPU {row['one_at_a_time_cpu_s']:.2f} s), "
                f"lanes {row['lanes_s']:.2f} s (CPU {row['lanes_cpu_s']:.2f} s), x{row['speedup']:.2f}, bit-identical {row['bit_identical']}, "
                f"load {loads[-1][0]}",
                file=sys.stderr,
                flush=True,
            )
            out["rows"].append(row)
    return out


def _run(src: str, argv: list[str]) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=src)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", *argv]
    proc = subprocess.run(cmd, env=env, check=True, stdout=subprocess.PIPE, text=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--preset", default="triple")
    ap.add_argument("--velocity", nargs="+", default=["backward", "kalman"])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--against", help="another checkout's src folder to compare with")
    ap.add_argument("--rounds", type=int, default=1, help="processes per version (alternating)")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args)))
        return 0
    passed = [
        "--runs", str(args.runs), "--repeat", str(args.repeat), "--preset", args.preset,
        "--velocity", *args.velocity, "--workers", *map(str, args.workers),
    ]
    versions = {"this": str(ROOT / "src"), **({"against": str(Path(args.against).resolve())} if args.against else {})}
    out: dict[str, Any] = {
        "machine": {"cpu": _cpu(), "cores": os.cpu_count(), "load_average_before": _loadavg()},
        "preset": args.preset,
        "runs": args.runs,
        "versions": {"this": "src", **({"against": args.against} if args.against else {})},  # as given
        "processes": {k: [] for k in versions},
    }
    for _ in range(max(1, args.rounds)):
        for k, src in versions.items():
            print(f"-- {k}", file=sys.stderr, flush=True)
            out["processes"][k].append(_run(src, passed))
    out["machine"]["load_average_after"] = _loadavg()
    first = out["processes"]["this"][0]
    out["machine"].update(lanes_isa=first["lanes_isa"], lanes_per_vector=first["lanes_per_vector"])
    rows = []
    for i, row in enumerate(first["rows"]):
        best = {k: {f: min(p["rows"][i][f] for p in procs) for f in ("one_at_a_time_s", "one_at_a_time_cpu_s", "lanes_s", "lanes_cpu_s")}
                for k, procs in out["processes"].items()}
        r: dict[str, Any] = {"velocity": row["velocity"], "workers": row["workers"], **best["this"]}
        r["speedup"] = r["one_at_a_time_s"] / r["lanes_s"]
        r["cpu_speedup"] = r["one_at_a_time_cpu_s"] / r["lanes_cpu_s"]
        r["bit_identical"] = all(p["rows"][i]["bit_identical"] for procs in out["processes"].values() for p in procs)
        r["success_rate"] = row["success_rate"]
        if "against" in best:
            r["against"] = best["against"]
            r["against_over_this"] = best["against"]["lanes_s"] / r["lanes_s"]
            r["against_over_this_cpu"] = best["against"]["lanes_cpu_s"] / r["lanes_cpu_s"]
            r["same_digest"] = len({p["rows"][i]["digest"] for procs in out["processes"].values() for p in procs}) == 1
        rows.append(r)
        extra = (
            f", against {r['against']['lanes_s']:.2f} s (CPU {r['against']['lanes_cpu_s']:.2f} s): "
            f"x{r['against_over_this']:.2f} (CPU x{r['against_over_this_cpu']:.2f}), same digest {r['same_digest']}"
            if "against" in r
            else ""
        )
        print(
            f"{r['velocity']:9s} workers {r['workers']}: lanes {r['lanes_s']:.2f} s (CPU {r['lanes_cpu_s']:.2f} s), "
            f"one at a time {r['one_at_a_time_s']:.2f} s{extra}",
            file=sys.stderr,
        )
    out["rows"] = rows
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    ok = all(r["bit_identical"] and r.get("same_digest", True) for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
