"""Every registered transcription on every built-in case, with the defaults the product uses.

For each case of :data:`swingup.pipeline.CASES` and each member of
:data:`swingup.trajectory.TRANSCRIPTIONS` (a member added to the package is picked up without a
change here; multiple shooting is run with each of its solvers), the case is switched to the
transcription as ``[problem] transcription = ...`` does it (the member's default options on the
case's number of intervals) and solved as ``swingup run`` solves it (``solve_case``: with the case's
retries and refinement), then the TV-LQR is designed. Measured:

* ``cold_s``: the first solve in a fresh process with an empty compile cache (the C kernels are
  generated and compiled); ``compile_s = cold_s - first_s`` is the hidden cost of a cold compile;
* ``first_s``: the first solve in a fresh process with the kernels in the disk cache;
* ``warm_s``: the second solve in that process (the NLP built, the kernels loaded);
* IPOPT's (or fatrop's) iterations, the dense defect (relative, the refinement's measure), the
  objective, the largest TV-LQR gain and the track use (``max |x| / track``).

Each (case, transcription) runs in its own processes, with a time limit (``--timeout``, default
900 s); a failure or a timeout is a result. Writes ``benchmarks/transcriptions.json`` and prints a
Markdown table. Run from the repository root: ``python benchmarks/transcriptions.py``
(``--cases paper double``, ``--members multiple_shooting`` to select).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

OUT = Path(__file__).with_name("transcriptions.json")


def _variants() -> list[tuple[str, dict[str, Any]]]:
    """``(member, option changes)`` for every registered member (and every solver a member offers)."""
    import dataclasses

    from swingup.trajectory import TRANSCRIPTIONS

    out: list[tuple[str, dict[str, Any]]] = []
    for name, member in TRANSCRIPTIONS.items():
        fields = {f.name for f in dataclasses.fields(member.options_type)}
        if "solver" in fields:
            from swingup.trajectory.transcription import multiple_shooting

            out += [(name, {"solver": s}) for s in multiple_shooting.SOLVERS]
        else:
            out.append((name, {}))
    return out


def _label(name: str, changes: dict[str, Any]) -> str:
    return name + "".join(f"[{v}]" for v in changes.values())


def worker(case_name: str, member: str, changes: dict[str, Any], repeats: int) -> dict[str, Any]:
    """Solve the case ``repeats`` times in this process; the measurements of the first and the last."""
    import dataclasses

    import numpy as np

    from swingup.pipeline import design, get_case, solve_case
    from swingup.trajectory import get_transcription
    from swingup.trajectory.refine import dense_defect_report
    from swingup.trajectory.transcription import options_intervals

    base = get_case(case_name)
    m = get_transcription(member)
    opts = base.collocation
    if member != base.transcription:
        opts = dataclasses.replace(m.options_type(), n_intervals=options_intervals(base.collocation))
    opts = dataclasses.replace(opts, **changes)
    case = base.replace(transcription=member, collocation=opts)
    times = []
    traj = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = solve_case(case)
        times.append(time.perf_counter() - t0)
    assert traj is not None
    d = design(case, trajectory=traj)
    report = getattr(traj, "report", None)
    _, X, _ = traj.sample(1e-3)
    track = case.problem.state_bounds.get("x")
    xi = case.system.state_index("x") if "x" in case.system.state_names else None
    closed = d.simulate()
    return {
        "first_s": times[0],
        "warm_s": times[-1] if repeats > 1 else None,
        "iterations": report.total_iterations if report is not None else traj.stats.iterations,
        "intervals": int(traj.knots.size - 1),
        "dense_defect": dense_defect_report(traj).max_relative,
        "objective": traj.stats.objective,
        "max_abs_K": float(np.max(np.abs(d.gains.K))),
        "track_use": None if track is None or xi is None else float(np.max(np.abs(X[:, xi])) / track[1]),
        "closed_loop_success": bool(closed.success),
        "options": {k: v for k, v in dataclasses.asdict(opts).items() if k in ("n_intervals", "substeps", "sample_time", "solver")},
    }


def _run_worker(case_name: str, member: str, changes: dict[str, Any], repeats: int, cache: str, timeout: float) -> dict[str, Any]:
    env = dict(os.environ, SWINGUP_CACHE_DIR=cache)
    cmd = [sys.executable, __file__, "--worker", case_name, member, json.dumps(changes), str(repeats)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:g} s"}
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:400], "wall_s": time.perf_counter() - t0}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(cases: list[str], members: list[str] | None, timeout: float) -> dict[str, Any]:
    from swingup.pipeline import CASES

    rows = []
    for case_name in cases or list(CASES):
        for member, changes in _variants():
            if members and member not in members:
                continue
            label = _label(member, changes)
            with tempfile.TemporaryDirectory(prefix="swingup-bench-") as cache:
                cold = _run_worker(case_name, member, changes, 1, cache, timeout)
                warm = _run_worker(case_name, member, changes, 2, cache, timeout) if "error" not in cold else {}
            row: dict[str, Any] = {"case": case_name, "transcription": label}
            if "error" in cold or "error" in warm:
                row["error"] = cold.get("error") or warm.get("error")
            else:
                row.update(warm, cold_s=cold["first_s"], compile_s=max(0.0, cold["first_s"] - warm["first_s"]))
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    import casadi

    return {
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "load_average_end": os.getloadavg(),
            "python": platform.python_version(),
            "casadi": casadi.__version__,
        },
        "rows": rows,
    }


def table(result: dict[str, Any]) -> str:
    head = "| case | transcription | intervals | cold (compile) | first | warm | iterations | dense defect | objective | max abs K | track use | closed loop |"
    lines = [head, "|" + "---|" * 12]
    for r in result["rows"]:
        if "error" in r:
            lines.append(f"| {r['case']} | {r['transcription']} | failed: {r['error']} |" + " |" * 9)
            continue
        lines.append(
            f"| {r['case']} | {r['transcription']} | {r['intervals']} | {r['cold_s']:.2f} s ({r['compile_s']:.2f} s) | "
            f"{r['first_s']:.2f} s | {r['warm_s']:.2f} s | {r['iterations']} | {r['dense_defect']:.1e} | "
            f"{r['objective']:.4f} | {r['max_abs_K']:.1f} | {r['track_use']:.2f} | {'ok' if r['closed_loop_success'] else 'fails'} |"
        )
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        case_name, member, changes, repeats = sys.argv[2], sys.argv[3], json.loads(sys.argv[4]), int(sys.argv[5])
        print(json.dumps(worker(case_name, member, changes, repeats)))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=[])
    ap.add_argument("--members", nargs="*", default=None)
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    result = run(args.cases, args.members, args.timeout)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(table(result))


if __name__ == "__main__":
    main()
