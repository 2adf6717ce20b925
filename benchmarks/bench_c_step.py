"""Time the generated C step function in a loop inside C (``clock_gettime``).

:func:`time_c_step` writes the controller module with :func:`swingup.io.write_c_controller`,
compiles it with a small timing driver (``-O2 -std=c99``, the step in its own translation unit, as a
library call on the rig) and runs it. The driver calls the step ``n_calls`` times in ``n_batches``
batches with ``t`` from an integer tick counter at 1 ms (sweeping before, inside and after the
horizon) and a loop-carried dependency of the state on the last command, so each call's latency is
measured, not the throughput of independent calls.

Run ``python benchmarks/bench_c_step.py`` for a random 4-state table of 2001 rows in double and
single precision; it prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from swingup.codegen import find_c_compiler
from swingup.errors import CCompilerError, CCompilerNotFoundError
from swingup.io import BASE_FLAGS, write_c_controller

__all__ = ["time_c_step", "random_tables"]


def _driver(prefix: str) -> str:
    P = prefix.upper()
    r = f"{prefix}_real"
    return f"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{prefix}_controller.h"

static double now_ns(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}}

int main(int argc, char **argv)
{{
    long n_calls = argc > 1 ? atol(argv[1]) : 200000;
    long n_batches = argc > 2 ? atol(argv[2]) : 100;
    long per = n_calls / n_batches;
    long n_ticks = (long)(({P}_HORIZON - {P}_T0 + 0.5) / 0.001) + 1;
    long tick = 0, b, k;
    {r} x[{P}_N_STATES], u[{P}_N_INPUTS];
    double total = 0.0;
    volatile {r} sink;
    int j;

    if (per < 1) {{
        per = 1;
    }}
    for (j = 0; j < {P}_N_STATES; ++j) {{
        x[j] = ({r})(0.1 * (j + 1));
    }}
    for (j = 0; j < {P}_N_INPUTS; ++j) {{
        u[j] = ({r})0;
    }}
    for (k = 0; k < per; ++k) {{ /* warm-up */
        {prefix}_step(({r})(k % n_ticks) * ({r})0.001 - ({r})0.1, x, u);
    }}
    for (b = 0; b < n_batches; ++b) {{
        double t0 = now_ns(), dt;
        for (k = 0; k < per; ++k) {{
            x[0] = ({r})0.1 + ({r})1e-6 * u[0];
            {prefix}_step(({r})tick * ({r})0.001 - ({r})0.1, x, u);
            if (++tick == n_ticks) {{
                tick = 0;
            }}
        }}
        dt = now_ns() - t0;
        total += dt;
        printf("%.6f\\n", dt / (double)per);
    }}
    sink = u[0];
    (void)sink;
    printf("total %.3f %ld\\n", total, per * n_batches);
    return 0;
}}
"""


def random_tables(N: int = 2001, n_links: int = 1, m: int = 1, T: float = 3.0, seed: int = 0) -> dict[str, Any]:
    """Smooth random swing-up-like tables: ``n = 2 n_links + 2`` states, angles from pi to 0.

    Parameters
    ----------
    N : int
        Number of rows.
    n_links : int
        Number of pendulum links.
    m : int
        Number of inputs.
    T : float
        Horizon (s).
    seed : int
        Random seed.

    Returns
    -------
    dict
        ``t, x_ref, u_ref, K, angle_mask, state_names, input_names``.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, N)
    n = 2 * n_links + 2
    names = [f"{p}{i + 1}" for i in range(n_links) for p in ("phi", "dphi")] + ["x", "dx"]
    mask = np.array([s.startswith("phi") for s in names])
    x_ref = 0.5 * np.sin(2 * np.pi * rng.uniform(0.2, 2.0, n) * t[:, None] + rng.uniform(0, 6.3, n))
    x_ref[:, mask] += np.pi * 0.5 * (1 + np.cos(np.pi * np.clip(t / (0.8 * T), 0, 1)))[:, None]
    u_ref = 8.0 * np.sin(2 * np.pi * rng.uniform(0.2, 2.0, m) * t[:, None])
    K = rng.uniform(-60.0, 60.0, (m, n))[None] * (1 + 0.2 * np.sin(t))[:, None, None]
    return {
        "t": t,
        "x_ref": x_ref,
        "u_ref": u_ref,
        "K": K,
        "angle_mask": mask,
        "state_names": names,
        "input_names": ["u"] if m == 1 else [f"u{i + 1}" for i in range(m)],
    }


def time_c_step(
    tables: Any,
    n_calls: int = 200000,
    *,
    precision: str = "double",
    n_batches: int = 100,
    u_min: Any = None,
    u_max: Any = None,
) -> dict[str, Any]:
    """Nanoseconds per call of the generated C step function, timed inside C.

    Parameters
    ----------
    tables : mapping, object or TwoDofController
        Tables accepted by :func:`swingup.io.write_c_controller`.
    n_calls : int
        Total number of timed calls (split evenly into ``n_batches``).
    precision : {"double", "float", "single"}
        Precision of the generated module.
    n_batches : int
        Number of batches; each gives one ns-per-call sample.
    u_min, u_max : array_like, optional
        Saturation of the command.

    Returns
    -------
    dict
        ``ns_per_call_mean`` (total time over all calls), ``ns_per_call_p99``, ``ns_per_call_median``
        and ``ns_per_call_min`` (over the batch means), plus ``n_calls``, ``n_batches``, ``precision``,
        ``n_rows``, ``n_states``, ``n_inputs``, ``footprint_bytes``, ``compiler`` and ``flags``.

    Raises
    ------
    CCompilerNotFoundError
        No C compiler found.
    CCompilerError
        Compilation or the run failed.
    """
    if n_calls < 1 or n_batches < 1:
        raise ValueError(f"n_calls and n_batches must be >= 1, got {n_calls}, {n_batches}")
    n_batches = min(n_batches, n_calls)
    cc = find_c_compiler()
    if cc is None:
        raise CCompilerNotFoundError("no C compiler found: set $CC or install cc, gcc or clang")
    with tempfile.TemporaryDirectory(prefix="bench_c_step_") as tmp:
        work = Path(tmp)
        mod = write_c_controller(tables, work, precision=precision, prefix="bench", u_min=u_min, u_max=u_max)
        driver = work / "bench_main.c"
        driver.write_text(_driver(mod.prefix), encoding="utf-8")
        exe = work / "bench_step"
        flags = list(BASE_FLAGS)
        cmd = [*cc, *flags, "-I", str(work), "-o", str(exe), str(mod.source), str(driver), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise CCompilerError(f"compilation failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
        run = subprocess.run([str(exe), str(n_calls), str(n_batches)], capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise CCompilerError(f"the timing driver failed with code {run.returncode}: {run.stderr.strip()}")
        version = subprocess.run([*cc, "--version"], capture_output=True, text=True, check=False).stdout.splitlines()
    lines = run.stdout.split("\n")
    batches = np.array([float(s) for s in lines if s and not s.startswith("total")])
    total_line = next(s for s in lines if s.startswith("total"))
    _, total_ns, calls = total_line.split()
    return {
        "ns_per_call_mean": float(total_ns) / int(calls),
        "ns_per_call_p99": float(np.percentile(batches, 99)),
        "ns_per_call_median": float(np.median(batches)),
        "ns_per_call_min": float(batches.min()),
        "n_calls": int(calls),
        "n_batches": int(batches.size),
        "precision": mod.precision,
        "n_rows": mod.n_rows,
        "n_states": mod.n_states,
        "n_inputs": mod.n_inputs,
        "footprint_bytes": mod.footprint_bytes,
        "compiler": version[0] if version else os.path.basename(cc[0]),
        "flags": " ".join(flags),
    }


def main(argv: list[str] | None = None) -> None:
    """Time double and single precision on a random 4-state table of 2001 rows; print JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2001)
    ap.add_argument("--links", type=int, default=1)
    ap.add_argument("--inputs", type=int, default=1)
    ap.add_argument("--n-calls", type=int, default=200000)
    ap.add_argument("--n-batches", type=int, default=100)
    args = ap.parse_args(argv)
    tables = random_tables(args.rows, args.links, args.inputs)
    out = {p: time_c_step(tables, args.n_calls, precision=p, n_batches=args.n_batches) for p in ("double", "float")}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
