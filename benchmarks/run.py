"""Benchmarks of swingup against the literal baseline of the paper's procedure, in one process.

``make bench`` (or ``python benchmarks/run.py``) runs, on the paper's case:

(a) the whole TV-LQR (CARE plus the backward Riccati sweep plus the gains on the 1 ms grid): the
    project's :func:`swingup.lqr.tvlqr` with its default settings against :func:`baseline.baseline_care`
    + :func:`baseline.baseline_tvlqr` (``solve_ivp`` RK45, ``rtol = atol = 1e-8``, a Python right-hand
    side with ``np.interp``, the ``K`` loop), both on the same reference:

    * ``paper``: the paper's reference, 10 ms samples interpolated linearly; the baseline gets the very
      same samples as a ``PaperReference``, so both linearise on the same function of time;
    * ``dense``: the project on the collocation interpolant, the baseline on its 1 ms samples (the
      closest the baseline's ``np.interp`` can get to it).

    The accuracy of each is the largest relative gain deviation from a reference solution of the same
    Riccati problem (see :func:`gain_deviation`); the reference solutions are the project's DOP853
    path, ``tvlqr(method="scipy", rtol=1e-13)``, cross-checked against RK4 at a ten times smaller step
    (``max_step = 2.5e-5``); for the baseline's 1 ms samples the reference is that fine RK4 solution.
(b) one 4 s closed-loop simulation at 1 ms: :func:`swingup.simulation.simulate` against
    :func:`baseline.baseline_simulate` on the same tables;
(c) the trajectory: :func:`swingup.trajectory.solve_transition` on ``paper_problem()`` (the first call
    in the process and the repeated calls);
(d) the controller step: ``TwoDofController.__call__`` (per-call percentiles over many calls along a
    closed-loop run) against :func:`baseline.baseline_controller_step`, and the generated C step
    (:func:`bench_c_step.time_c_step`, timed inside C) on the paper design's tables;
(e) one evaluation (TV-LQR plus one closed-loop simulation), and the double and triple pendulum cases:
    trajectory of ``design("double")`` and ``design("triple")`` and their TV-LQR on the 1 ms grid.

Every timing is repeated (project and baseline interleaved, in rounds) and reported as the minimum
and the median; targets are judged on the median. Results go to ``out/bench/results.json`` (not
tracked), or with ``--update`` to the tracked ``benchmarks/results.json``, together with the machine
information; a table is printed. The exit status is 0 when every measured target is met, 1 when a
target fails or a section could not run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from baseline import (  # noqa: E402
    PaperReference,
    baseline_care,
    baseline_controller_step,
    baseline_simulate,
    baseline_tvlqr,
    getlinsys,
)

import swingup  # noqa: E402
from swingup.codegen import compiler_available  # noqa: E402
from swingup.control import TwoDofController  # noqa: E402
from swingup.lqr import tvlqr  # noqa: E402
from swingup.pipeline import design, get_case  # noqa: E402
from swingup.simulation import simulate  # noqa: E402
from swingup.trajectory import SampledReference, paper_problem, solve_transition  # noqa: E402

TARGETS: dict[str, tuple[str, str, float, str]] = {
    # key: (description, comparison, limit, unit)
    "tvlqr_paper_speedup": ("TV-LQR, paper reference: baseline / project", ">=", 30.0, "x"),
    "tvlqr_dense_speedup": ("TV-LQR, dense reference: baseline / project", ">=", 30.0, "x"),
    "tvlqr_paper_accuracy": ("TV-LQR, paper reference: max rel. gain deviation", "<=", 1e-6, ""),
    "tvlqr_dense_accuracy": ("TV-LQR, dense reference: max rel. gain deviation", "<=", 1e-6, ""),
    "simulate_4s": ("closed-loop simulation, 4 s at 1 ms", "<=", 5e-3, "s"),
    "trajectory_paper": ("trajectory, paper problem", "<=", 0.3, "s"),
    "controller_step_p99": ("Python controller step, p99 (median of passes)", "<=", 20e-6, "s"),
    "c_step": ("generated C step (double), p99 of batch means", "<=", 1e-6, "s"),
    "evaluation_time": ("evaluation (TV-LQR + simulation)", "<=", 15e-3, "s"),
    "evaluation_speedup": ("evaluation: baseline / project", ">=", 30.0, "x"),
    "trajectory_double": ("trajectory, double pendulum", "<=", 1.0, "s"),
    "trajectory_triple": ("trajectory, triple pendulum", "<=", 3.0, "s"),
    "tvlqr_triple": ("TV-LQR, triple pendulum, 1 ms grid", "<=", 50e-3, "s"),
}


# ------------------------------------------------------------------------------------------ helpers
def stats(samples: list[float]) -> dict[str, Any]:
    """Minimum, median and count of a list of durations (s)."""
    a = np.asarray(samples, dtype=float)
    return {"min_s": float(a.min()), "median_s": float(np.median(a)), "repeats": int(a.size)}


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """``(seconds, result)`` of one call."""
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def side_by_side(
    project: Callable[[], Any], baseline: Callable[[], Any], rounds: int, per_round: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Interleaved timing: each round runs the baseline once and the project ``per_round`` times."""
    tp: list[float] = []
    tb: list[float] = []
    project()  # warm-up: compiled kernels are built or loaded once per process
    for _ in range(rounds):
        tb.append(timed(baseline)[0])
        tp.extend(timed(project)[0] for _ in range(per_round))
    return stats(tp), stats(tb)


def ratios(base: dict[str, Any], proj: dict[str, Any]) -> dict[str, float]:
    """Speed-up of the project over the baseline (min over min, median over median)."""
    return {"min": base["min_s"] / proj["min_s"], "median": base["median_s"] / proj["median_s"]}


def gain_deviation(K: np.ndarray, K_ref: np.ndarray) -> float:
    """Largest relative gain deviation: ``max_j max_t |K_j(t) - K_ref_j(t)| / max_t |K_ref_j(t)|``.

    Each gain component ``j`` is scaled by its own largest magnitude over the horizon, so a small
    component is held to the same relative accuracy as a large one.
    """
    N = K_ref.shape[0]
    a = np.asarray(K, dtype=float).reshape(N, -1)
    b = np.asarray(K_ref, dtype=float).reshape(N, -1)
    scale = np.max(np.abs(b), axis=0)
    return float(np.max(np.max(np.abs(a - b), axis=0) / scale))


def paper_reference_for_baseline(t: np.ndarray, X: np.ndarray, U: np.ndarray) -> PaperReference:
    """The baseline's reference (``np.interp`` of the samples) from sampled states and inputs."""
    return PaperReference(t, X[:, 0], X[:, 1], X[:, 2], X[:, 3], U[:, 0])


def baseline_whole_tvlqr(ref: PaperReference, Q: np.ndarray, R: np.ndarray, T: float) -> tuple[np.ndarray, ...]:
    """The paper's procedure: ``care`` at the end of the reference, then ``ode45`` and the ``K`` loop."""
    A0, B0 = getlinsys(T, ref)
    S, _, _ = baseline_care(A0, B0, Q, R)
    return baseline_tvlqr(ref, Q, R, S, 0.0, T, dt=1e-3, rtol=1e-8, atol=1e-8)


def machine_info() -> dict[str, Any]:
    """Where and with what the benchmark ran."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = os.cpu_count()
    cc = os.environ.get("CC") or "cc"
    try:
        cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False).stdout.splitlines()[0]
    except (OSError, IndexError):
        cc_version = None
    try:
        commit = subprocess.run(
            ["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "-C", str(HERE), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                check=False,
            ).stdout.strip()
        )
    except OSError:
        commit, dirty = "", None
    import casadi
    import scipy

    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_available": affinity,
        "load_average_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "casadi": casadi.__version__,
        "swingup": swingup.__version__,
        "git_commit": commit,
        "git_worktree_modified": dirty,
        "c_compiler": cc_version,
        "compiled_loops": compiler_available(),
        "blas_threads_env": {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS") if k in os.environ},
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


# ------------------------------------------------------------------------------------------ sections
class Bench:
    """Collects measurements, accuracies, ratios and target values; each section is independent."""

    def __init__(self, quick: bool) -> None:
        self.quick = quick
        self.measurements: dict[str, Any] = {}
        self.accuracy: dict[str, Any] = {}
        self.ratios: dict[str, Any] = {}
        self.values: dict[str, float] = {}  # target key -> measured value (medians)
        self.values_min: dict[str, float] = {}  # the same on the minima, where that differs
        self.errors: dict[str, str] = {}
        self.case = get_case("paper")
        self.traj: Any = None
        self.gains_dense: Any = None

    def section(self, name: str, fn: Callable[[], None]) -> None:
        """Run one section; a failure is recorded and the other sections still run."""
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
            self.errors[name] = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
        print(f"[bench] {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

    # (c) ------------------------------------------------------------------------------------------
    def trajectory(self) -> None:
        problem = paper_problem()
        first, self.traj = timed(lambda: solve_transition(problem, self.case.collocation))
        reps = [timed(lambda: solve_transition(problem, self.case.collocation))[0] for _ in range(3 if self.quick else 5)]
        st = stats(reps)
        st["first_call_s"] = first
        st["ipopt_iterations"] = int(self.traj.stats.iterations)
        st["status"] = self.traj.stats.status
        self.measurements["trajectory_paper"] = st
        # the target is judged on the slower of the first call and the median of the repeats
        self.values["trajectory_paper"] = max(first, st["median_s"])
        self.values_min["trajectory_paper"] = min(first, st["min_s"])

    def _ensure_traj(self) -> Any:
        if self.traj is None:
            self.traj = solve_transition(paper_problem(), self.case.collocation)
        return self.traj

    # (a) ------------------------------------------------------------------------------------------
    def tvlqr(self) -> None:
        c = self.case
        traj = self._ensure_traj()
        sys1, Q, R, T = c.system, c.Q, c.R, float(traj.horizon)
        paper = traj.paper_reference(c.paper_sample_dt)
        dense = traj.reference
        t1, X1, U1 = traj.sample(c.dt)
        cases = {
            "paper": (paper, paper_reference_for_baseline(paper.t, paper.x, paper.u), paper),
            "dense": (dense, paper_reference_for_baseline(t1, X1, U1), SampledReference(t1, X1, U1)),
        }
        rounds, per = (3, 10) if self.quick else (7, 20)
        for name, (ref, bref, bref_project) in cases.items():
            proj, base = side_by_side(
                lambda ref=ref: tvlqr(sys1, ref, Q, R, dt=c.dt),
                lambda bref=bref: baseline_whole_tvlqr(bref, Q, R, T),
                rounds,
                per,
            )
            g = tvlqr(sys1, ref, Q, R, dt=c.dt)
            tb, _, Kb = baseline_whole_tvlqr(bref, Q, R, T)
            if tb.shape != g.t.shape or np.max(np.abs(tb - g.t)) > 1e-12:
                raise RuntimeError("the baseline and the project give gains on different grids")
            # reference solutions of the Riccati problem each one solves
            t_s, g_scipy = timed(lambda ref=ref: tvlqr(sys1, ref, Q, R, dt=c.dt, method="scipy", rtol=1e-13))
            g_fine = tvlqr(sys1, ref, Q, R, dt=c.dt, max_step=2.5e-5)
            # the baseline's own Riccati problem: the same one on the paper reference, else its 1 ms samples
            g_base_ref = g_scipy if name == "paper" else tvlqr(sys1, bref_project, Q, R, dt=c.dt, max_step=2.5e-5)
            self.measurements[f"tvlqr_{name}"] = {"project": proj, "baseline": base}
            self.ratios[f"tvlqr_{name}"] = ratios(base, proj)
            self.accuracy[f"tvlqr_{name}"] = {
                "project_vs_reference": gain_deviation(g.K, g_scipy.K),
                "baseline_vs_reference": gain_deviation(Kb, g_base_ref.K),
                "reference": "tvlqr(method='scipy', rtol=1e-13) (DOP853, piecewise between breakpoints)",
                "reference_time_s": t_s,
                "reference_check_rk4_max_step_2.5e-5": gain_deviation(g_fine.K, g_scipy.K),
                "baseline_reference": (
                    "the same reference solution (the baseline gets the very same 10 ms samples)"
                    if name == "paper"
                    else "RK4 at max_step = 2.5e-5 on the baseline's 1 ms samples of the dense reference"
                ),
                "baseline_problem_vs_project_problem": gain_deviation(g_base_ref.K, g_scipy.K),
                "project_settings": {"method": g.method, "max_step": 2.5e-4, "dt": c.dt},
                "baseline_settings": {"method": "RK45", "rtol": 1e-8, "atol": 1e-8, "dt": 1e-3},
            }
            self.values[f"tvlqr_{name}_speedup"] = self.ratios[f"tvlqr_{name}"]["median"]
            self.values[f"tvlqr_{name}_accuracy"] = self.accuracy[f"tvlqr_{name}"]["project_vs_reference"]
            self.values_min[f"tvlqr_{name}_speedup"] = self.ratios[f"tvlqr_{name}"]["min"]
            if name == "dense":
                self.gains_dense = g

    def _ensure_gains(self) -> Any:
        if self.gains_dense is None:
            c = self.case
            self.gains_dense = tvlqr(c.system, self._ensure_traj().reference, c.Q, c.R, dt=c.dt, max_step=c.max_step)
        return self.gains_dense

    # (b) ------------------------------------------------------------------------------------------
    def simulation(self) -> None:
        c = self.case
        g = self._ensure_gains()
        ctl = TwoDofController.from_schedule(g)
        bref = paper_reference_for_baseline(g.t, g.x_ref, g.u_ref)
        x0 = g.x_ref[0].copy()
        t_end = 4.0
        rounds, per = (3, 10) if self.quick else (7, 20)
        proj, base = side_by_side(
            lambda: simulate(c.system, ctl, x0=x0, t_end=t_end, dt=1e-3),
            lambda: baseline_simulate(bref, g.t, g.K[:, 0, :], x0, t_end, dt=1e-3),
            rounds,
            per,
        )
        res = simulate(c.system, ctl, x0=x0, t_end=t_end, dt=1e-3)
        bres = baseline_simulate(bref, g.t, g.K[:, 0, :], x0, t_end, dt=1e-3)
        self.measurements["simulate_4s"] = {
            "project": proj,
            "baseline": base,
            "steps": int(res.t.size - 1),
            "max_abs_state_difference": float(np.max(np.abs(res.x - bres["x"]))),
            "success": bool(res.success),
        }
        self.ratios["simulate_4s"] = ratios(base, proj)
        self.values["simulate_4s"] = proj["median_s"]
        self.values_min["simulate_4s"] = proj["min_s"]

    # (d) ------------------------------------------------------------------------------------------
    def controller_step(self) -> None:
        c = self.case
        g = self._ensure_gains()
        ctl = TwoDofController.from_schedule(g)
        res = simulate(c.system, ctl, t_end=4.0, dt=1e-3)
        ts = [float(t) for t in res.t]
        xs = [x.copy() for x in res.x]
        bref = paper_reference_for_baseline(g.t, g.x_ref, g.u_ref)
        Kt = g.K[:, 0, :]
        clock = time.perf_counter_ns
        n_pass = 3 if self.quick else 5
        proj_ns: list[int] = []
        base_ns: list[int] = []
        empty: list[int] = []
        for k in range(len(ts)):  # warm-up
            ctl(ts[k], xs[k])
        for p in range(n_pass):
            for k in range(len(ts)):
                t0 = clock()
                ctl(ts[k], xs[k])
                proj_ns.append(clock() - t0)
            if p < 2:
                for k in range(len(ts)):
                    t0 = clock()
                    baseline_controller_step(ts[k], xs[k], bref, g.t, Kt)
                    base_ns.append(clock() - t0)
            for _ in range(len(ts)):
                t0 = clock()
                empty.append(clock() - t0)
        du = max(abs(float(ctl(ts[k], xs[k])[0]) - baseline_controller_step(ts[k], xs[k], bref, g.t, Kt)) for k in range(len(ts)))

        def pct(a: list[int]) -> dict[str, Any]:
            v = np.asarray(a, dtype=float) * 1e-9
            return {
                "p50_s": float(np.percentile(v, 50)),
                "p99_s": float(np.percentile(v, 99)),
                "mean_s": float(v.mean()),
                "min_s": float(v.min()),
                "calls": int(v.size),
            }

        self.measurements["controller_step"] = {
            "project": {
                **pct(proj_ns),
                "p99_per_pass_s": [pct(proj_ns[k * len(ts) : (k + 1) * len(ts)])["p99_s"] for k in range(n_pass)],
            },
            "baseline": pct(base_ns),
            "timer_overhead_p50_s": float(np.percentile(empty, 50)) * 1e-9,
            "max_abs_command_difference": du,
            "calls_along": "the closed-loop run of the paper design, t = 0 .. 4 s at 1 ms (before, in and after the horizon)",
        }
        pp, bb = self.measurements["controller_step"]["project"], self.measurements["controller_step"]["baseline"]
        self.ratios["controller_step"] = {"p50": bb["p50_s"] / pp["p50_s"], "p99": bb["p99_s"] / pp["p99_s"]}
        # p99 of each pass along the run; the target takes their median (like the other medians over
        # repeats), so that one pass disturbed by another process does not decide it
        self.values["controller_step_p99"] = float(np.median(pp["p99_per_pass_s"]))
        self.values_min["controller_step_p99"] = float(np.min(pp["p99_per_pass_s"]))

    def c_step(self) -> None:
        from bench_c_step import time_c_step

        ctl = TwoDofController.from_schedule(self._ensure_gains())
        n_calls = 100000 if self.quick else 200000
        out = {p: time_c_step(ctl, n_calls, precision=p, n_batches=100) for p in ("double", "float")}
        self.measurements["c_step"] = out
        pm = self.measurements.get("controller_step", {}).get("project")
        if pm:
            self.ratios["c_step_vs_python_p50"] = pm["p50_s"] / (out["double"]["ns_per_call_median"] * 1e-9)
        bm = self.measurements.get("controller_step", {}).get("baseline")
        if bm:
            self.ratios["c_step_vs_baseline_p50"] = bm["p50_s"] / (out["double"]["ns_per_call_median"] * 1e-9)
        self.values["c_step"] = out["double"]["ns_per_call_p99"] * 1e-9

    # (e) ------------------------------------------------------------------------------------------
    def evaluation(self) -> None:
        c = self.case
        traj = self._ensure_traj()
        ref = traj.reference
        t1, X1, U1 = traj.sample(c.dt)
        bref = paper_reference_for_baseline(t1, X1, U1)
        T = float(traj.horizon)

        def project() -> Any:
            g = tvlqr(c.system, ref, c.Q, c.R, dt=c.dt, max_step=c.max_step)
            return simulate(c.system, TwoDofController.from_schedule(g), t_end=c.t_end, dt=c.dt)

        def baseline() -> Any:
            tb, _, Kb = baseline_whole_tvlqr(bref, c.Q, c.R, T)
            return baseline_simulate(bref, tb, Kb, X1[0], c.t_end, dt=c.dt)

        proj, base = side_by_side(project, baseline, 2 if self.quick else 4, 10)
        self.measurements["evaluation"] = {"project": proj, "baseline": base, "what": "TV-LQR (dense reference) + one 4 s closed-loop simulation"}
        self.ratios["evaluation"] = ratios(base, proj)
        self.values["evaluation_time"] = proj["median_s"]
        self.values["evaluation_speedup"] = self.ratios["evaluation"]["median"]
        self.values_min["evaluation_time"] = proj["min_s"]
        self.values_min["evaluation_speedup"] = self.ratios["evaluation"]["min"]

    def chains(self) -> None:
        for name in ("double", "triple"):
            case = get_case(name)
            d = design(case)
            traj_t = [d.timings["trajectory"]]
            if not self.quick and name == "double":
                traj_t.append(design(case).timings["trajectory"])
            def run(case=case, d=d):
                return tvlqr(case.system, d.reference, case.Q, case.R, dt=case.dt, max_step=case.max_step)

            run()
            tv = [timed(run)[0] for _ in range(5 if self.quick else 10)]
            self.measurements[f"{name}_trajectory"] = {**stats(traj_t), "status": d.trajectory.stats.status}
            self.measurements[f"{name}_tvlqr"] = {**stats(tv), "grid_points": int(d.gains.t.size)}
            self.values[f"trajectory_{name}"] = stats(traj_t)["median_s"]
            self.values_min[f"trajectory_{name}"] = stats(traj_t)["min_s"]
            if name == "triple":
                self.values["tvlqr_triple"] = stats(tv)["median_s"]
                self.values_min["tvlqr_triple"] = stats(tv)["min_s"]


# ------------------------------------------------------------------------------------------ report
def judge(values: dict[str, float], values_min: dict[str, float]) -> list[dict[str, Any]]:
    """Each target with its measured value and whether it is met (``None``: not measured).

    ``value``/``pass`` use the medians (the targets); ``value_min``/``pass_min`` the same on the minima
    over the repeats (accuracies and percentiles have one value).
    """

    def met(v: float | None, op: str, limit: float) -> bool | None:
        return None if v is None else bool(v >= limit if op == ">=" else v <= limit)

    rows = []
    for key, (desc, op, limit, unit) in TARGETS.items():
        v = values.get(key)
        vm = values_min.get(key, v)
        rows.append(
            {
                "key": key,
                "target": desc,
                "comparison": op,
                "limit": limit,
                "unit": unit,
                "value": v,
                "pass": met(v, op, limit),
                "value_min": vm,
                "pass_min": met(vm, op, limit),
            }
        )
    return rows


def _fmt_s(v: float | None) -> str:
    if v is None:
        return "-"
    if v >= 1.0:
        return f"{v:.2f} s"
    if v >= 1e-3:
        return f"{v * 1e3:.2f} ms"
    if v >= 1e-6:
        return f"{v * 1e6:.2f} us"
    return f"{v * 1e9:.0f} ns"


def _fmt_v(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    if unit == "s":
        return _fmt_s(v)
    if unit == "x":
        return f"{v:.1f}x"
    return f"{v:.2e}"


def print_table(b: Bench, targets: list[dict[str, Any]]) -> None:
    """A readable summary on stdout."""
    m = b.measurements
    lines = [f"{'measurement':44s} {'project min/median':>22s} {'baseline min/median':>22s} {'ratio (median)':>14s}"]

    def row(label: str, key: str) -> None:
        e = m.get(key)
        if not e:
            return
        p, q = e["project"], e["baseline"]
        r = b.ratios.get(key, {}).get("median")
        lines.append(
            f"{label:44s} {_fmt_s(p['min_s']) + ' / ' + _fmt_s(p['median_s']):>22s} "
            f"{_fmt_s(q['min_s']) + ' / ' + _fmt_s(q['median_s']):>22s} {(f'{r:.1f}x' if r else '-'):>14s}"
        )

    row("TV-LQR, paper reference (10 ms samples)", "tvlqr_paper")
    row("TV-LQR, dense reference (baseline: 1 ms)", "tvlqr_dense")
    row("closed-loop simulation, 4 s at 1 ms", "simulate_4s")
    row("evaluation (TV-LQR + simulation)", "evaluation")
    cs = m.get("controller_step")
    if cs:
        p, q = cs["project"], cs["baseline"]
        lines.append(
            f"{'controller step p50 / p99':44s} {_fmt_s(p['p50_s']) + ' / ' + _fmt_s(p['p99_s']):>22s} "
            f"{_fmt_s(q['p50_s']) + ' / ' + _fmt_s(q['p99_s']):>22s} {b.ratios['controller_step']['p50']:>13.1f}x"
        )
    c = m.get("c_step")
    if c:
        for prec in ("double", "float"):
            e = c[prec]
            lines.append(
                f"{'generated C step (' + prec + ') median / p99':44s} "
                f"{_fmt_s(e['ns_per_call_median'] * 1e-9) + ' / ' + _fmt_s(e['ns_per_call_p99'] * 1e-9):>22s}"
            )
    for key, label in (
        ("trajectory_paper", "trajectory, paper (min / median of repeats)"),
        ("double_trajectory", "trajectory, double pendulum"),
        ("triple_trajectory", "trajectory, triple pendulum"),
        ("double_tvlqr", "TV-LQR, double pendulum, 1 ms grid"),
        ("triple_tvlqr", "TV-LQR, triple pendulum, 1 ms grid"),
    ):
        e = m.get(key)
        if e:
            extra = f"   first call {_fmt_s(e['first_call_s'])}" if "first_call_s" in e else ""
            lines.append(f"{label:44s} {_fmt_s(e['min_s']) + ' / ' + _fmt_s(e['median_s']):>22s}{extra}")
    lines.append("")
    lines.append("accuracy (max relative gain deviation from a 1e-13-tolerance reference solution):")
    for key, a in b.accuracy.items():
        lines.append(
            f"  {key:14s} project {a['project_vs_reference']:.2e}   baseline {a['baseline_vs_reference']:.2e}   "
            f"(reference vs RK4 at 2.5e-5: {a['reference_check_rk4_max_step_2.5e-5']:.1e})"
        )
    lines.append("")
    lines.append(f"{'target':52s} {'limit':>12s} {'median':>12s}  result {'(on min)':>12s}")

    def verdict(ok: bool | None) -> str:
        return "n/a" if ok is None else ("PASS" if ok else "FAIL")

    for t in targets:
        lines.append(
            f"{t['target']:52s} {t['comparison'] + ' ' + _fmt_v(t['limit'], t['unit']):>12s} "
            f"{_fmt_v(t['value'], t['unit']):>12s}  {verdict(t['pass']):6s} "
            f"{_fmt_v(t['value_min'], t['unit']):>12s} {verdict(t['pass_min'])}"
        )
    if b.errors:
        lines.append("")
        for k, v in b.errors.items():
            lines.append(f"section {k} failed: {v}")
    print("\n".join(lines))


TRACKED_RESULTS = HERE / "results.json"
"""The results the README quotes (tracked; written only with ``--update``)."""

LOCAL_RESULTS = HERE.parent / "out" / "bench" / "results.json"
"""Where a plain run writes (``out/`` is not tracked)."""


def results_path(out: Path | None, update: bool) -> Path:
    """Where to write the JSON: ``--out``, else the tracked file with ``--update``, else the local one."""
    if out is not None:
        return out
    return TRACKED_RESULTS if update else LOCAL_RESULTS


def exit_status(targets: list[dict[str, Any]], errors: dict[str, str]) -> int:
    """0 when no section failed and every measured target is met (on the medians), else 1.

    A target that was not measured (``pass`` is ``None``, e.g. the chains with ``--skip-chains``)
    does not fail the run; a section that raised does.
    """
    failed = [t["key"] for t in targets if t["pass"] is False]
    return 1 if failed or errors else 0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, write the JSON and print the table; returns :func:`exit_status`."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="where to write the JSON (default out/bench/results.json, not tracked)")
    ap.add_argument("--update", action="store_true", help="write the tracked benchmarks/results.json that the README quotes")
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--skip-chains", action="store_true", help="skip the double and triple pendulum cases")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    info = machine_info()
    b = Bench(args.quick)
    b.section("trajectory", b.trajectory)
    b.section("tvlqr", b.tvlqr)
    b.section("simulation", b.simulation)
    b.section("controller_step", b.controller_step)
    b.section("c_step", b.c_step)
    b.section("evaluation", b.evaluation)
    if not args.skip_chains:
        b.section("chains", b.chains)
    targets = judge(b.values, b.values_min)
    info["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    out = {
        "machine": info,
        "settings": {
            "quick": args.quick,
            "statistic_for_targets": "median over repeats (project and baseline interleaved in rounds); pass_min: on the minima",
            "paper_case": {"Q": b.case.Q.diagonal().tolist(), "R": b.case.R.ravel().tolist(), "T": b.case.problem.T, "dt": b.case.dt},
        },
        "measurements": b.measurements,
        "accuracy": b.accuracy,
        "ratios": b.ratios,
        "targets": targets,
        "errors": b.errors,
        "total_wall_s": time.perf_counter() - t_start,
    }
    path = results_path(args.out, args.update)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print_table(b, targets)
    status = exit_status(targets, b.errors)
    failed = [t["target"] for t in targets if t["pass"] is False]
    print(f"\nwritten {path} in {out['total_wall_s']:.1f} s")
    if failed:
        print("targets FAILED: " + "; ".join(failed))
    return status


if __name__ == "__main__":
    sys.exit(main())
