"""Real-time loop statistics on this machine: ``swingup realtime paper --rig local`` (rig in its own process).

Runs the paper's design against the simulated apparatus over loopback UDP at 1 kHz for the case's
4 s, once at normal priority and once under ``SCHED_FIFO`` (when permitted), and writes the loop
statistics (period, jitter, wake-up lateness, round trip, compute: p50 / p99 / max in us; counters;
success) to ``benchmarks/realtime.json``. Usage: ``python benchmarks/bench_realtime.py``.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
from pathlib import Path

from swingup.cli import main


def run_once(priority: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="swingup-rt-"))
    argv = ["realtime", "paper", "--rig", "local", "--out", str(out)]
    if priority:
        argv += ["--rt-priority", str(priority)]
    code = main(argv)
    data = json.loads((out / "realtime.json").read_text())
    return {"exit": code, "success": data["success"], "priority": data["rig"].get("priority"), "loop": data["loop"]}


def main_bench() -> None:
    results = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg": os.getloadavg()},
        "normal": run_once(0),
        "sched_fifo": run_once(50),
    }
    path = Path(__file__).with_name("realtime.json")
    path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main_bench()
