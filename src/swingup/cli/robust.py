"""``swingup robust [CONFIG.toml] [--preset NAME] [--runs N] [--seed S] [--workers N] [--scheduler ADDRESS]``.

Monte Carlo robustness of a design on the apparatus (drive, encoders, velocity estimation): every
run draws the plant parameters, ``tau``, the initial offset and the measurement noise
(:mod:`swingup.analysis.robust`), runs the compiled closed loop, and is judged by the apparatus
criteria (upright and balancing over the final window, no track end hit). Written to
``out/<case>/robust/`` (``robust-aware/`` for ``--aware``):

* ``summary.json``: success rate with its Wilson 95 % interval, quantiles of the final errors and of the
  track use, the worst runs with their seeds, the uncertainty and the scenario;
* ``runs.csv``: one row per run (draws and outcome);
* ``envelope.png`` (angle envelopes with the worst runs), ``distributions.png``;
* ``worst_<index>.png``: the worst runs replayed, what the controller saw next to the true state;
* ``design.npz``, ``design.csv``, ``design.mat``: the design that was tested (with ``vsp`` as its last
  state for ``--aware``);
* ``config.toml``: the configuration of the batch; ``report.html``: all of it in one offline page.

``summary.json`` is written last, with the manifest of the files (name, size, SHA-256); the folder is
checked and locked before the design starts. ``--replay INDEX`` runs one draw of the batch again
(same ``--seed``) and adds its figure and metrics (``run_<index>.png``, ``.json``) to the folder,
leaving the batch's summary as it is.
Without a configuration the apparatus is the paper's rig (speed loop 10 ms, 2048 counts per revolution,
10 um per count, backward differences) and the draws are the standard ones (+/-5 % parameters, ``tau``
in [5, 20] ms, 0.01 rad initial offsets).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from .._util.outputs import SUMMARY_NAME, RunFolder
from ._common import check_case_size, check_common_options, help_text, images_in, json_safe, load_experiment

__all__ = ["register", "run"]


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``robust`` subcommand."""
    p = subparsers.add_parser(
        "robust",
        help="Monte Carlo robustness on the apparatus (speed loop, encoders, mismatch)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="experiment file ([plant], [sensors], [scenario])")
    p.add_argument("--preset", metavar="NAME", help="built-in case: paper (default), double or triple")
    p.add_argument("--runs", type=int, metavar="N", help="number of runs (default 1000)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the draws (default 0)")
    p.add_argument("--workers", type=int, default=0, metavar="N", help="local threads (default: one per CPU)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address ('local': in-process cluster)")
    p.add_argument("--aware", action="store_true", help="design on the speed-loop model (state vsp)")
    p.add_argument("--design-tau", type=float, metavar="TAU", help="tau of the aware design model (s)")
    p.add_argument("--tau", type=float, metavar="TAU", help="nominal speed-loop time constant of the plant (s)")
    p.add_argument("--replay", type=int, metavar="INDEX", help="replay one run of the batch and plot it")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/<case>/robust/)")
    p.add_argument("--worst", type=int, default=3, metavar="K", help="worst runs to replay and plot (default 3)")
    p.add_argument("--no-figures", action="store_true", help="write only summary.json and runs.csv")
    p.set_defaults(func=run)
    return p



def run(args: argparse.Namespace) -> int:
    """Run the ``robust`` subcommand; returns the exit status."""
    from ..errors import ConfigError
    from ..io.config_apparatus import scenario_from_config, uncertainty_from_config

    t0 = time.perf_counter()
    check_common_options(args)
    for flag, value in (("--tau", args.tau), ("--design-tau", args.design_tau)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{flag} must be a positive time constant in seconds, got {value}")
    if args.worst < 0:
        raise ConfigError(f"--worst must be >= 0, got {args.worst}")
    cfg = load_experiment(args)
    case = cfg.to_case()
    scenario = scenario_from_config(cfg, rig_defaults=True)
    scenario.check_names(case.system, case.t_end)
    if args.tau is not None:
        scenario = scenario.replace(drive=scenario.drive.replace(tau=args.tau))
    uncertainty, cfg_runs, cfg_seed = uncertainty_from_config(cfg)
    runs = args.runs if args.runs is not None else (cfg_runs or 1000)
    seed = args.seed if args.seed is not None else (cfg_seed or 0)
    if args.replay is not None and not 0 <= args.replay < runs:
        raise ConfigError(f"--replay {args.replay} is not a run of the batch (0 .. {runs - 1}); pick one of those or raise --runs")
    aware = True if args.aware else None
    design_tau = args.design_tau if args.design_tau is not None else (getattr(scenario.drive, "tau", None) if args.aware else None)
    sub = "robust-aware" if (args.aware or getattr(cfg.sections.get("plant"), "design", None) == "aware") else "robust"
    # sizes, before the design: the case's stages, one run on the apparatus, the batch
    check_case_size(case)
    check_apparatus_size(case, scenario, aware=sub.endswith("aware"), runs=None if args.replay is not None else runs, workers=args.workers)
    out_dir = Path(args.out) if args.out else Path("out") / case.name / sub
    # checked and locked before the design; a replay adds to its batch's folder and keeps its summary
    summary = None if args.replay is not None else SUMMARY_NAME
    with RunFolder(out_dir, what="--out" if args.out else "output folder", summary=summary) as folder:
        return _robust(args, cfg, case, scenario, uncertainty, runs, seed, aware, design_tau, sub, folder, t0)


def _robust(
    args: argparse.Namespace, cfg: Any, case: Any, scenario: Any, uncertainty: Any, runs: int, seed: int,
    aware: bool | None, design_tau: float | None, sub: str, folder: RunFolder, t0: float,
) -> int:
    from tqdm import tqdm

    from ..analysis.robust import monte_carlo, replay
    from ..io.config_apparatus import apparatus_design
    from ..viz.robust import plot_apparatus_run, write_robust

    base = case.name
    out_dir = folder.path
    print(f"swingup robust: designing {base!r}{' (actuator-aware)' if sub.endswith('aware') else ''} ...", file=sys.stderr)
    d = apparatus_design(case, cfg, aware=aware, design_tau=design_tau)
    t_design = time.perf_counter() - t0

    if args.replay is not None:
        res = replay(d, scenario, uncertainty, seed, args.replay)
        fig = plot_apparatus_run(res, out_dir / f"run_{args.replay}.png", title=f"{base}: run {args.replay} (seed {seed})")
        folder.write_json(f"run_{args.replay}.json", json_safe(res.metrics()))
        print(f"run {args.replay} (seed {seed}): {'success' if res.success else 'FAILED'}; figure {fig}")
        return 0 if res.success else 1

    bar = tqdm(total=runs, file=sys.stderr, unit="run", desc=f"{base} robust", dynamic_ncols=True, leave=False)
    try:
        mc = monte_carlo(
            d, scenario, uncertainty, runs=runs, seed=seed, workers=args.workers, scheduler=args.scheduler, progress=bar.update
        )
    finally:
        bar.close()
    files = folder.record(write_robust(mc, out_dir, figures=not args.no_figures, k_worst=max(args.worst, 1), summary=False))
    from ..io.tables import write_design

    # the design that was tested (for an actuator-aware one, with its extra state vsp), ready for the rig
    files.update({f"design_{k}": p for k, p in folder.record(write_design(d, out_dir)).items()})
    if not args.no_figures:
        for s in mc.worst(args.worst):
            res = replay(d, scenario, mc.uncertainty, seed, s.index)
            files[f"worst_{s.index}"] = folder.record(plot_apparatus_run(
                res, out_dir / f"worst_{s.index}.png", title=f"{base}: run {s.index} (seed {seed}), score {s.score:.3g}"
            ))
    data = json_safe(mc.report(max(args.worst, 1)))
    data["scenario"] = json_safe(scenario.as_dict())
    data["design"] = {"aware": sub.endswith("aware"), "design_tau": design_tau, "state_names": list(d.gains.state_names)}
    data["timings_s"] = {"design": t_design, "monte_carlo": mc.wall_time, "total": time.perf_counter() - t0}
    # -- report.html: figures, tables and configuration in one offline file
    from ..viz.report import write_report

    # the configuration that produced the batch (with the command's overrides), as swingup run writes it
    command = " ".join(["swingup", "robust", *(a for a in (args.config,) if a), f"--runs {runs}", f"--seed {seed}"])
    files["config"] = folder.record(cfg.resolved(case).write_toml(out_dir / "config.toml", comment=f"configuration of `{command}`"))
    files["report"] = folder.record(write_report(
        out_dir, title=f"swingup robust: {base}", system=d.system, summary=data, images=images_in(files),
        config_text=(out_dir / "config.toml").read_text(encoding="utf-8"),
    ))
    files["summary"] = folder.finish(data)  # last: summary.json with the manifest marks the batch complete

    lo, hi = mc.interval
    tau = getattr(scenario.drive, "tau", None)
    print(f"swingup robust: {base} on {scenario.drive.name}" + (f" (tau {1e3 * tau:g} ms nominal)" if tau is not None else "") + ", "
          f"{scenario.sensors.velocity} velocities, {mc.uncertainty.describe()}")
    print(f"  {mc.successes}/{mc.runs} swing-ups = {100 * mc.success_rate:.1f} %  "
          f"(95 % Wilson interval [{100 * lo:.1f}, {100 * hi:.1f}] %), track end hit in {data['hit_stop']} runs")
    print(f"  {mc.runs} runs in {mc.wall_time:.2f} s; worst: " + ", ".join(f"#{s.index} ({s.score:.3g})" for s in mc.worst(3)))
    print(f"  files in {out_dir}/: " + ", ".join(sorted(p.name for p in files.values())))
    return 0


def check_apparatus_config(cfg: Any, case: Any, plant: str | None = None) -> None:
    """Check the apparatus part of a configuration against the case's plant (its names and its
    sizes, :func:`check_apparatus_size`) before anything runs."""
    from ..io.config_apparatus import apparatus_requested, scenario_from_config

    pc = cfg.sections.get("plant")
    engine = plant or (pc.engine if pc is not None and pc.engine else None)
    if engine is not None or apparatus_requested(cfg):
        scenario = scenario_from_config(cfg, rig_defaults=True, engine=plant)
        scenario.check_names(case.system, case.t_end)
        check_apparatus_size(case, scenario, aware=pc is not None and pc.design == "aware")


def check_apparatus_size(case: Any, scenario: Any, *, aware: bool, runs: int | None = None, workers: int = 1) -> None:
    """Refuse, before anything runs, a run of ``case`` on the apparatus (and a batch of ``runs``)
    that is larger than the limits: the delay, the substeps, the compiled step, the batch."""
    from .._util.grid import grid_steps
    from ..simulation.apparatus import check_apparatus_size as check_run
    from ..simulation.batch import check_batch_size

    plant = case.system
    n_ctrl = plant.n_states + len(scenario.drive.memory) if aware else plant.n_states
    t_end = scenario.t_end if scenario.t_end is not None else case.t_end
    n_steps = grid_steps(t_end, case.dt, what="the run length t_end", step="dt")
    check_run(plant, scenario, n_ctrl=n_ctrl, n_steps=n_steps)
    if runs is not None:
        check_batch_size(plant, scenario, runs, n_steps=n_steps, n_ctrl=n_ctrl, workers=workers)


def apparatus_stage(cfg: Any, case: Any, d: Any, folder: RunFolder, plant: str | None) -> dict[str, Any] | None:
    """The apparatus part of ``swingup run``: run the design on ``[plant]``/``[sensors]`` (or ``--plant``).

    Returns ``None`` when neither is asked for; otherwise writes ``apparatus.png`` (what the controller
    saw next to the true state) and ``apparatus.json`` into the run's folder (recorded in its
    manifest) and returns the metrics.
    """
    from ..io.config_apparatus import apparatus_design, apparatus_requested, scenario_from_config
    from ..simulation.apparatus import simulate_apparatus
    from ..viz.robust import plot_apparatus_run

    pc = cfg.sections.get("plant")
    engine = plant or (pc.engine if pc is not None and pc.engine else None)
    if engine is None and not apparatus_requested(cfg):
        return None
    scenario = scenario_from_config(cfg, rig_defaults=True, engine=plant)
    scenario.check_names(case.system, case.t_end)
    engine = scenario.backend.name
    aware = pc is not None and pc.design == "aware"
    dd = apparatus_design(case, cfg) if aware else d
    res = simulate_apparatus(dd, scenario)
    out_dir = folder.path
    fig = folder.record(plot_apparatus_run(res, out_dir / "apparatus.png", title=f"{case.name} on the {engine} apparatus"))
    metrics = {
        "engine": engine,
        "design": "aware" if aware else "plain",
        **res.metrics(),
        "scenario": scenario.as_dict(),
    }
    if aware:  # the design that ran on the apparatus, with its extra state vsp, for the rig
        from ..io.tables import write_design

        written = folder.record(write_design(dd, out_dir / "aware"))
        metrics["design_files"] = {k: str(p.relative_to(out_dir)) for k, p in written.items()}
    folder.write_json("apparatus.json", json_safe(metrics))
    return {
        "success": res.success,
        "failure": res.failure(),
        "hit_stop": res.hit_stop,
        "figure": fig.name,
        "engine": engine,
        "design_files": metrics.get("design_files"),
    }
