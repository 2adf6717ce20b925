"""``swingup run [CONFIG.toml] [--preset NAME [--links N] | --plant-file PLANT.py] [--out DIR] [--reference dense|paper] [--no-animation]``.

Runs a case end to end: trajectory, TV-LQR, closed- and open-loop simulation, figures and export.
Without a configuration file it runs the paper's case into ``out/paper/`` (``out/<case name>/`` in
general; ``--out DIR`` writes the files directly into ``DIR``). ``--plant-file PLANT.py`` (or
``[plant] file`` in the configuration) designs your own plant: a Python module that defines
``system()`` and optionally ``problem()``, ``Q``, ``R`` (swingup.io.plant_file; it is code and runs);
the design files record its name and SHA-256. Written files:

* the figures of :func:`swingup.viz.save_figures` (PNG, and the GIF unless ``--no-animation``);
* ``design.npz``, ``design.csv``, ``design.mat`` (:func:`swingup.io.tables.write_design`);
* ``summary.json``, written last: stage timings, trajectory solver statistics, the metrics of both
  runs, the configuration used and the manifest of the files (name, size, SHA-256);
* ``config.toml``: the resolved configuration (``swingup run DIR/config.toml`` repeats the run);
* ``report.html``: figures, animation, tables, equations and configuration in one offline page;
* with ``--plant`` or ``[plant]``/``[sensors]``: ``apparatus.png``, ``apparatus.json`` (and, for an
  actuator-aware design, its tables in ``aware/``).

Before any work the output folder is checked (a writable folder, not a file) and locked: a second
run into it is refused until this one ends. Every file is written under a temporary name and
renamed. Progress goes to stderr (tqdm), the summary to stdout. The exit status is 0 when the
closed loop succeeds (and, with ``--plant`` or ``[plant]``/``[sensors]``, also on the apparatus)
and 1 when it does not (2 for bad input, 3 for an internal error; see ``swingup --help``).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._util.outputs import RunFolder
from ..errors import ConfigError
from ._common import (
    add_figure_options,
    add_plant_file,
    add_preset_options,
    help_text,
    images_in,
    json_safe,
    load_experiment,
    score_progress,
)

STAGES: tuple[str, ...] = ("trajectory", "TV-LQR", "closed loop", "open loop", "figures", "export")
"""The stages of a run, in order (the keys of ``summary.json["timings_s"]``, with ``apparatus`` when
the design also ran on the apparatus, and ``total``)."""


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``run`` subcommand."""
    p = subparsers.add_parser(
        "run",
        help="design and verify a case end to end (default: the paper's case)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 if the closed loop succeeds (on the apparatus too, when asked for), 1 if it does not, "
        "2 on bad input, 3 on an internal error.",
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="experiment file (see swingup.io.config)")
    add_preset_options(p)
    add_plant_file(p)
    p.add_argument("--out", metavar="DIR", help="write the files directly into DIR (default out/<case name>/)")
    p.add_argument("--reference", choices=("dense", "paper"), help="reference tracked by the controller")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF of the closed loop")
    # the trajectory: every local optimum from many starts; the shortest horizon
    p.add_argument(
        "--multistart", action="store_true",
        help="solve from every start ([trajectory]: guesses, sign patterns, horizons), report every local optimum, keep the best",
    )
    p.add_argument("--workers", type=int, metavar="N", help="processes of the multi-start (with --multistart; default 1)")
    p.add_argument("--min-time", action="store_true", help='the shortest horizon within [problem] T_bounds ([problem] T = "min")')
    add_figure_options(p)
    p.add_argument("--transcription", metavar="NAME", help="the trajectory's method ([problem] transcription), e.g. multiple_shooting")
    p.add_argument("--discrete-lqr", action="store_true", help="design the gains in discrete time per sample ([lqr] discrete)")
    # the apparatus stage (swingup.pipeline.apparatus): also run the design on the rig model or MuJoCo
    p.add_argument("--plant", choices=("own", "mujoco"), help="also run on the apparatus ([plant], [sensors]): own or mujoco")
    p.set_defaults(func=run)
    return p


def _fmt_s(seconds: float) -> str:
    return f"{seconds * 1e3:8.1f} ms" if seconds < 1.0 else f"{seconds:8.2f} s "


def run(args: argparse.Namespace) -> int:
    """Run the ``run`` subcommand; returns the exit status."""
    t_start = time.perf_counter()
    cfg = load_experiment(args)
    if args.reference:
        cfg = cfg.with_values("problem", reference=args.reference)
    if args.no_animation:
        cfg = cfg.with_values("output", animation=False)
    if args.workers is not None and not args.multistart:
        raise ConfigError("--workers sets the processes of the multi-start: add --multistart")
    if args.multistart:
        cfg = cfg.with_values("trajectory", multistart=True, **({} if args.workers is None else {"workers": args.workers}))
    if args.min_time:
        cfg = cfg.with_values("problem", T="min")
    if args.transcription:
        cfg = cfg.with_values("problem", transcription=args.transcription)
    if args.discrete_lqr:
        cfg = cfg.with_values("lqr", discrete=True)
    case = cfg.to_case()
    from ..io import apparatus_requested, apparatus_setup
    from ..io.config import OutputConfig
    from ..pipeline import check_apparatus, check_case_size

    setup = apparatus_setup(cfg, engine=args.plant) if apparatus_requested(cfg, args.plant) else None
    if setup is not None:  # before anything runs
        check_apparatus(case, setup.scenario, aware=setup.aware)
    check_case_size(case)
    if args.out:
        out_dir, what = Path(args.out), "--out"
    elif cfg.output.dir:
        out_dir, what = Path(cfg.output.dir), "[output] dir"
    else:
        out_dir, what = Path("out") / case.name, "output folder"
    # config.toml records the folder when an experiment file may name it (else a re-run needs --out)
    cfg = cfg.with_values("output", dir=str(out_dir) if OutputConfig.dir_problem(out_dir) is None else None)
    resolved = cfg.resolved(case)
    with RunFolder(out_dir, what=what) as folder:  # checked and locked before anything runs
        return _run(cfg, case, setup, resolved, folder, t_start, args)


def _run(cfg: Any, case: Any, setup: Any, resolved: Any, folder: RunFolder, t_start: float, args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .._version import __version__
    from ..io import write_design
    from ..pipeline import design, solve_case
    from ..viz import save_figures

    out_dir = folder.path
    timings: dict[str, float] = {}
    bar = tqdm(total=len(STAGES), file=sys.stderr, unit="stage", desc=f"{case.name}", leave=False, dynamic_ncols=True)

    @contextmanager
    def stage(name: str) -> Iterator[None]:
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        yield
        timings[name] = time.perf_counter() - t0
        bar.update(1)

    try:
        with stage("trajectory"), score_progress(case, f"{case.name}: scoring the local optima") as scored:
            traj = solve_case(scored)
        with stage("TV-LQR"):
            d = design(case, trajectory=traj)
        with stage("closed loop"):
            closed = d.simulate()
        with stage("open loop"):
            open_ = d.simulate(closed_loop=False)
        with stage("figures"):
            figures = folder.record(
                save_figures(d, closed, open_, out_dir, animation=cfg.output.animation, formats=args.formats, dpi=args.dpi)
            )
        with stage("export"):
            sensors = None if setup is None or setup.aware else setup.scenario.sensors  # the rig runs this design with them
            files = folder.record(write_design(d, out_dir, formats=cfg.output.formats, sensors=sensors))
            config_path = folder.record(resolved.write_toml(
                out_dir / "config.toml",
                comment=f"Configuration of `swingup run` (swingup {__version__}); "
                "run it again with: swingup run <this file>",
            ))
    finally:
        bar.close()
    # --- the apparatus ([plant], [sensors], --plant): before the report, which shows its outcome and figure
    app = None
    if setup is not None:
        t0 = time.perf_counter()
        app = _apparatus(case, d, setup, folder, args)
        timings["apparatus"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start

    stats = traj.stats
    defect = traj.dense_defect(case.dt)
    from ..trajectory.refine import dense_defect_report

    robust_report = getattr(traj, "report", None)
    relative = robust_report.defect if robust_report is not None else dense_defect_report(traj, case.dt)
    summary: dict[str, Any] = {
        "case": case.name,
        "preset": cfg.preset,
        "output_dir": str(out_dir),
        "timings_s": timings,
        "trajectory": {
            **dataclasses.asdict(stats),
            "transcription": traj.transcription,
            "n_intervals": int(traj.knots.size - 1),
            "dense_defect": relative.max_relative,
            "dense_defect_tol": None if robust_report is None else robust_report.defect_tol,
            "max_dense_defect": dict(zip(case.system.state_names, map(float, defect), strict=True)),
        },
        "tvlqr": {
            "n_points": int(d.gains.t.size),
            "dt": float(d.gains.dt),
            "method": d.gains.method,
            "K_inf": d.terminal.K.tolist(),
            "terminal_eigenvalues": [[float(z.real), float(z.imag)] for z in d.terminal.eigenvalues],
            "max_abs_K": float(abs(d.gains.K).max()),
        },
        "closed_loop": closed.metrics(case.energy_weight),
        "open_loop": open_.metrics(case.energy_weight),
        **_multistart(traj),
        **({} if app is None else {"apparatus": {k: app[k] for k in ("success", "failure", "engine", "design")}}),
        "files": {
            **{k: p.name for k, p in figures.items()},
            **({} if app is None else {k: p.name for k, p in app["figures"].items()}),
            **{f"design_{k}": p.name for k, p in files.items()},
            "config": config_path.name,
            "report": "report.html",
            "summary": "summary.json",
        },
        "config": resolved.to_dict(),
        "versions": _versions(__version__),
        **_plant_file_entry(cfg, case),
    }
    # -- report.html: figures, animation, tables, equations and configuration in one offline file
    from ..viz import write_report

    images = images_in(figures) + ([] if app is None else images_in(app["figures"]))
    folder.record(write_report(out_dir, title=f"swingup run: {case.name}", system=case.system, summary=json_safe(summary), images=images))
    _print_summary(case, out_dir, timings, d, closed, open_, summary["files"])
    if app is not None:
        verdict = "success" if app["success"] else f"FAILED ({app['failure']})"
        print(f"apparatus ({app['engine']}): {verdict}; {app['figure']}, apparatus.json")
        if app.get("design_files"):
            print(f"actuator-aware design (state vsp appended): {', '.join(app['design_files'].values())}")
    folder.finish(json_safe(summary))  # last: summary.json with the manifest marks the run complete
    return 0 if closed.success and (app is None or app["success"]) else 1


def _apparatus(case: Any, d: Any, setup: Any, folder: RunFolder, args: argparse.Namespace) -> dict[str, Any]:
    """Run the design (or its actuator-aware variant) on the apparatus; write ``apparatus.png`` (what
    the controller saw next to the true state), ``apparatus.json`` and, for an actuator-aware design,
    its tables in ``aware/``; return what the summary prints."""
    from ..io import write_design
    from ..pipeline import apparatus_design, run_on_apparatus
    from ..viz import plot_apparatus_run
    from ..viz.figures import draw_in_formats

    dd = apparatus_design(case, aware=setup.aware, tau=setup.design_tau, plain=d)
    res = run_on_apparatus(dd, setup.scenario)
    out_dir = folder.path
    title = f"{case.name} on the {setup.engine} apparatus"
    figs = folder.record(
        draw_in_formats(lambda p: plot_apparatus_run(res, p, title=title, dpi=args.dpi), out_dir / "apparatus.png", key="apparatus", formats=args.formats)
    )
    metrics = {
        "engine": setup.engine,
        "design": "aware" if setup.aware else "plain",
        **res.metrics(),
        "scenario": dataclasses.asdict(setup.scenario),
    }
    if setup.aware:  # the design that ran on the apparatus, with its extra state vsp, for the rig
        written = folder.record(write_design(dd, out_dir / "aware", sensors=setup.scenario.sensors))
        metrics["design_files"] = {k: str(p.relative_to(out_dir)) for k, p in written.items()}
    folder.write_json("apparatus.json", json_safe(metrics))
    return {
        "success": res.success,
        "failure": res.failure(),
        "figure": ", ".join(p.name for p in figs.values()),
        "figures": figs,
        "engine": setup.engine,
        "design": metrics["design"],
        "design_files": metrics.get("design_files"),
    }


def _multistart(traj: Any) -> dict[str, Any]:
    """The multi-start's block of the summary: every local optimum (``{}`` without a multi-start)."""
    report = getattr(traj, "report", None)
    ms = getattr(report, "multistart", None)
    if ms is None:
        return {}
    return {
        "multistart": {
            "criterion": ms.criterion,
            "backend": ms.backend,
            "time_s": ms.total_time,
            "starts": len(ms.starts),
            "failed": [s.label for s in ms.starts if not s.success],
            "optima": ms.rows(),
        }
    }


def _plant_file_entry(cfg: Any, case: Any) -> dict[str, Any]:
    """``{"plant_file": {"path", "sha256"}}`` for a design from a plant file (else nothing)."""
    path = cfg.plant_file_path()
    source = case.system.info.get("plant_file")
    if path is None or source is None:
        return {}
    return {"plant_file": {"path": str(path), "sha256": source["sha256"]}}


def _versions(own: str) -> dict[str, str]:
    from importlib.metadata import version  # the installed distributions (casadi's stub has no __version__)

    return {"swingup": own, "python": platform.python_version(), **{name: version(name) for name in ("numpy", "scipy", "casadi")}}


def _print_summary(
    case: Any, out_dir: Path, timings: dict[str, float], d: Any, closed: Any, open_: Any, files: dict[str, str]
) -> None:
    names = list(case.system.state_names)
    stats = d.trajectory.stats
    print(f"swingup run: case {case.name!r}  ({case.problem.describe()}, reference {case.reference})")
    print("stage timings:")
    notes = {
        "trajectory": f"IPOPT {stats.status}, {stats.iterations} iterations, knot defect {stats.max_knot_defect:.1e}",
        "TV-LQR": f"{d.gains.t.size} gains on a {d.gains.dt * 1e3:g} ms grid",
        "closed loop": f"{closed.t.size - 1} steps",
    }
    report = getattr(d.trajectory, "report", None)
    notes["trajectory"] = f"{d.trajectory.transcription}, " + notes["trajectory"]
    if report is not None:
        notes["trajectory"] += f"; dense defect {report.defect.max_relative:.2g} (tolerance {report.defect_tol:g})"
    else:
        from ..trajectory.refine import dense_defect_report

        notes["trajectory"] += f"; dense defect {dense_defect_report(d.trajectory, case.dt).max_relative:.2g}"
    for name, sec in timings.items():
        note = notes.get(name, "")
        print(f"  {name:<12} {_fmt_s(sec)}" + (f"  {note}" if note else ""))
    if report is not None and not report.met_tolerance:
        print(
            f"warning: the reference misses its dense-defect tolerance after {len(report.attempts)} solves "
            f"({100 * report.defect.max_relative:.2g} % > {100 * report.defect_tol:g} %): the controller tracks a "
            "reference that satisfies the dynamics less well; more [problem] n_intervals may help"
        )
    width = max(10, *(len(n) + 2 for n in names))
    ms = getattr(report, "multistart", None)
    if ms is not None:
        print(ms.summary())
        print(ms.table())
    print("final error " + "".join(f"{n:>{width}}" for n in names) + "   result")
    for label, res in (("closed loop", closed), ("open loop", open_)):
        err = "".join(f"{v:>{width}.2e}" for v in res.final_error)
        verdict = "success" if res.success else ("FAILED (left the track)" if res.left_track else "failed")
        print(f"{label:<12}{err}   {verdict}")
    print(f"files in {out_dir}/: " + ", ".join(files.values()))
