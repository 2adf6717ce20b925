"""Benchmark: Monte Carlo in lanes against one run at a time, 1000 triple runs on the rig.

The triple preset on the paper's rig (speed loop ``tau`` = 10 ms, 2048-count angle encoders, 10 um
cart encoder) under :data:`swingup.analysis.STANDARD_UNCERTAINTY`, seed 0, 5 s runs at 1 ms, with
backward-difference velocities and with the Kalman filter. Every batch is
:func:`swingup.analysis.monte_carlo`:

* ``one_at_a_time``: ``lanes=False``, one call of the compiled step loop per run (the path before
  the lanes);
* ``lanes``: the default, several runs per call of the compiled vector code
  (:mod:`swingup.codegen.lanes`).

Both with 1 and 2 threads (``--workers``), in the same process, after a warm-up that compiles both
kernels; every batch is timed ``--repeat`` times and the best kept. The machine is shared: besides the
wall time, the CPU time of the process (every thread) is recorded, and ``cpu_s / workers`` is what the
batch takes on otherwise idle cores. The lanes' summaries are checked to be bit-identical to those of
one run at a time. The machine (CPU, cores, the lanes' instruction set, the load average before and
after) is recorded.

Usage: ``python benchmarks/bench_lanes.py [--runs 1000] [--repeat 2] [--velocity backward kalman]
[--preset triple] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swingup.analysis import monte_carlo
from swingup.codegen.lanes import ISAS, cpu_isa
from swingup.pipeline import design
from swingup.simulation.apparatus import Scenario, Sensors


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--preset", default="triple")
    ap.add_argument("--velocity", nargs="+", default=["backward", "kalman"])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)

    d = design(args.preset)
    out: dict[str, Any] = {
        "machine": {
            "cpu": _cpu(),
            "cores": os.cpu_count(),
            "lanes_isa": cpu_isa(),
            "lanes_per_vector": ISAS[cpu_isa()][0],
            "load_average_before": list(os.getloadavg()),
        },
        "preset": args.preset,
        "runs": args.runs,
        "rows": [],
    }
    for velocity in args.velocity:
        scenario = Scenario.paper_rig(sensors=Sensors.paper_rig().replace(velocity=velocity))
        for lanes in (False, True):
            monte_carlo(d, scenario, runs=16, seed=0, lanes=lanes)  # compile and warm up
        for workers in args.workers:
            row: dict[str, Any] = {"velocity": velocity, "workers": workers}
            results = {}
            for lanes in (False, True):
                best, best_cpu = float("inf"), float("inf")
                for _ in range(max(1, args.repeat)):
                    t0, c0 = time.perf_counter(), time.process_time()
                    mc = monte_carlo(d, scenario, runs=args.runs, seed=0, workers=workers, lanes=lanes)
                    best = min(best, time.perf_counter() - t0)
                    best_cpu = min(best_cpu, time.process_time() - c0)
                results[lanes] = mc
                key = "lanes" if lanes else "one_at_a_time"
                row[f"{key}_s"] = best
                row[f"{key}_cpu_s"] = best_cpu
            row["speedup"] = row["one_at_a_time_s"] / row["lanes_s"]
            row["cpu_speedup"] = row["one_at_a_time_cpu_s"] / row["lanes_cpu_s"]
            row["bit_identical"] = _identical(results[False], results[True])
            row["success_rate"] = results[True].success_rate
            print(
                f"{velocity:9s} workers {workers}: one at a time {row['one_at_a_time_s']:.2f} s (CPU {row['one_at_a_time_cpu_s']:.2f} s), "
                f"lanes {row['lanes_s']:.2f} s (CPU {row['lanes_cpu_s']:.2f} s), x{row['speedup']:.2f} (CPU x{row['cpu_speedup']:.2f}), "
                f"bit-identical {row['bit_identical']}",
                file=sys.stderr,
                flush=True,
            )
            out["rows"].append(row)
    out["machine"]["load_average_after"] = list(os.getloadavg())
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0 if all(r["bit_identical"] for r in out["rows"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
