"""``swingup robust [CONFIG.toml] [--preset NAME [--links N] [--plain-preset]] [--runs N] [--seed S] [--workers N] [--scheduler ADDRESS] [--roa]``.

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
``--roa`` estimates the region of attraction instead (:mod:`swingup.analysis.roa`, ``docs/apparatus.md``):
the largest level set ``e' P(0) e < rho`` of start errors from which the loop swings up (``--roa-samples``
successful uniform starts inside it), the box per state, the funnel ``rho(t)`` and ``--roa-validate``
fresh starts inside the set, at the nominal parameters, through the same batch engine; written to
``out/<case>/roa/`` (``roa-aware/``): ``summary.json``, ``starts.csv``, ``funnel.csv``, ``funnel.png``,
the design, ``config.toml`` and ``report.html``. The exit status is 1 when the nominal start fails.
``--preset NAME`` without a configuration tests the preset's design for the apparatus where it has
one (:data:`swingup.io.ROBUST_PRESETS`; ``triple``: a 4 s swing-up planned within 0.30 m of the
0.52 m track, weights for the quantised rates, the rates from a Kalman filter that trusts its model
for the links, the local optimum of the multi-start kept by its Monte Carlo success on common draws
of seed 1, ``[trajectory] criterion = "robust"``);
``--plain-preset`` tests the preset as ``swingup run`` designs it. The multi-start's optima, with
their scores, are in ``summary.json`` and the report.
Without a configuration the apparatus is the paper's rig (speed loop 10 ms, 2048 counts per revolution,
10 um per count, backward differences) and the draws are the standard ones (+/-5 % parameters, ``tau``
in [5, 20] ms, 0.01 rad initial offsets).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
import time
from pathlib import Path
from typing import Any

from .._util.outputs import SUMMARY_NAME, RunFolder
from ._common import (
    add_figure_options,
    add_plant_file,
    add_preset_options,
    check_common_options,
    help_text,
    images_in,
    json_safe,
    load_experiment,
    score_progress,
)


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``robust`` subcommand."""
    p = subparsers.add_parser(
        "robust",
        help="Monte Carlo robustness on the apparatus (speed loop, encoders, mismatch)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="experiment file ([plant], [sensors], [scenario])")
    add_preset_options(p)
    add_plant_file(p)
    p.add_argument("--runs", type=int, metavar="N", help="number of runs (default 1000)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the draws (default 0)")
    p.add_argument("--workers", type=int, default=0, metavar="N", help="local threads (default: one per CPU)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address ('local': in-process cluster)")
    p.add_argument("--plain-preset", action="store_true",
                   help="test --preset as `swingup run` designs it, not its design for the apparatus (ROBUST_PRESETS)")
    p.add_argument("--aware", action="store_true", help="design on the speed-loop model (state vsp)")
    p.add_argument(
        "--ensemble", action="store_true", help="shape the reference for robustness: the ensemble transcription over parameter draws ([ensemble])"
    )
    p.add_argument("--design-tau", type=float, metavar="TAU", help="tau of the aware design model (s)")
    p.add_argument("--tau", type=float, metavar="TAU", help="nominal speed-loop time constant of the plant (s)")
    p.add_argument("--replay", type=int, metavar="INDEX", help="replay one run of the batch and plot it")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/<case>/robust/)")
    p.add_argument("--worst", type=int, default=3, metavar="K", help="worst runs to replay and plot (default 3)")
    p.add_argument("--no-figures", action="store_true", help="write no figures (the report still states the result)")
    add_figure_options(p)
    p.add_argument("--roa", action="store_true", help="estimate the region of attraction instead (out/<case>/roa/)")
    p.add_argument("--roa-samples", type=int, default=100, metavar="M",
                   help="successful uniform starts required inside the level set (default 100)")
    p.add_argument("--roa-validate", type=int, default=100, metavar="N", help="fresh starts run inside the final set (default 100)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the ``robust`` subcommand; returns the exit status."""
    from ..errors import ConfigError
    from ..io import apparatus_setup, uncertainty_from_config
    from ..pipeline import check_apparatus, check_case_size

    t0 = time.perf_counter()
    check_common_options(args)
    for flag, value in (("--tau", args.tau), ("--design-tau", args.design_tau)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{flag} must be a positive time constant in seconds, got {value}")
    if args.worst < 0:
        raise ConfigError(f"--worst must be >= 0, got {args.worst}")
    cfg = _experiment(args)
    case = cfg.to_case()
    setup = apparatus_setup(cfg, design_tau=args.design_tau)
    if args.tau is not None:
        scenario = setup.scenario
        setup = dataclasses.replace(setup, scenario=scenario.replace(drive=scenario.drive.replace(tau=args.tau)))
    if args.aware:  # on the speed-loop model of --design-tau, else of the plant's nominal tau
        setup = dataclasses.replace(setup, aware=True, design_tau=args.design_tau or getattr(setup.scenario.drive, "tau", None) or setup.design_tau)
    uncertainty, cfg_runs, cfg_seed = uncertainty_from_config(cfg)
    runs = args.runs if args.runs is not None else (cfg_runs or 1000)
    seed = args.seed if args.seed is not None else (cfg_seed or 0)
    if args.roa and args.replay is not None:
        raise ConfigError("--roa estimates the region of attraction; --replay replays a Monte Carlo run: give one of them")
    if args.roa:
        from ..simulation.batch import check_runs

        check_runs(args.roa_samples, "--roa-samples")
        if args.roa_validate < 0:
            raise ConfigError(f"--roa-validate must be >= 0, got {args.roa_validate}")
        if any(setup.scenario.x0_offset.values()):
            raise ConfigError("--roa draws the start errors itself; remove [scenario] x0_offset from the experiment file")
    if args.replay is not None and not 0 <= args.replay < runs:
        raise ConfigError(f"--replay {args.replay} is not a run of the batch (0 .. {runs - 1}); pick one of those or raise --runs")
    sub = ("roa" if args.roa else "robust") + ("-aware" if setup.aware else "")
    # sizes, before the design: the case's stages, one run on the apparatus, the batch
    check_case_size(case)
    batch = None if args.replay is not None else (20 * args.roa_samples if args.roa else runs)
    check_apparatus(case, setup.scenario, aware=setup.aware, runs=batch, workers=args.workers)
    out_dir = Path(args.out) if args.out else Path("out") / case.name / sub
    # checked and locked before the design; a replay adds to its batch's folder and keeps its summary
    summary = None if args.replay is not None else SUMMARY_NAME
    with RunFolder(out_dir, what="--out" if args.out else "output folder", summary=summary) as folder:
        if args.roa:
            return _roa(args, cfg, case, setup, seed, folder, t0)
        return _robust(args, cfg, case, setup, uncertainty, runs, seed, folder, t0)


def _experiment(args: argparse.Namespace) -> Any:
    """The experiment: the file, else the preset's design for the apparatus
    (:data:`~swingup.io.ROBUST_PRESETS`), else (``--plain-preset``, or a preset without one) the preset."""
    from ..errors import ConfigError
    from ..io import robust_preset_config

    if args.plain_preset and (args.config or not args.preset):
        raise ConfigError("--plain-preset applies to --preset NAME without an experiment file; remove it or give --preset")
    if args.config or args.plain_preset or not args.preset or getattr(args, "plant_file", None) or args.links is not None:
        return load_experiment(args)
    cfg = robust_preset_config(args.preset)
    return load_experiment(args) if cfg is None else cfg


def _ensemble(args: argparse.Namespace, cfg: Any, d: Any, uncertainty: Any) -> tuple[Any, Any, dict[str, Any] | None]:
    """The design on the ensemble reference when ``[ensemble]`` or ``--ensemble`` asks for it (the draws
    from the Monte Carlo's uncertainty), the configuration that records it and the ensemble's numbers;
    else ``d``, ``cfg`` and ``None``."""
    kw = cfg.ensemble.options(force=bool(getattr(args, "ensemble", False)))
    if kw is None:
        return d, cfg, None
    from ..analysis import robust_reference

    print(f"swingup robust: ensemble reference ({kw['draws']} draws, weight {kw['weight']:g}) ...", file=sys.stderr)
    res = robust_reference(d, uncertainty, **kw)
    last = res.trajectories[-1]
    print(
        f"ensemble reference: nominal cost {last.nominal_cost:.4g}, mean draw cost {float(last.draw_cost.mean()):.4g}, "
        f"{res.wall_time:.1f} s",
        file=sys.stderr,
    )
    section = dataclasses.replace(cfg.ensemble, enabled=True, **{k: v for k, v in kw.items() if k in ("draws", "weight")})
    return res.design, dataclasses.replace(cfg, sections={**cfg.sections, "ensemble": section}), res.report()


def _robust(
    args: argparse.Namespace, cfg: Any, case: Any, setup: Any, uncertainty: Any, runs: int, seed: int, folder: RunFolder, t0: float
) -> int:
    from tqdm import tqdm

    from ..analysis import monte_carlo, replay
    from ..pipeline import apparatus_design
    from ..viz import plot_apparatus_run, write_robust
    from ..viz.figures import draw_in_formats
    from .run import _multistart

    base = case.name
    out_dir = folder.path
    scenario = setup.scenario
    print(f"swingup robust: designing {base!r}{' (actuator-aware)' if setup.aware else ''} ...", file=sys.stderr)
    with score_progress(case, f"{base}: scoring the local optima", workers=args.workers, scheduler=args.scheduler) as scored:
        d = apparatus_design(scored, aware=setup.aware, tau=setup.design_tau)
    d, cfg, ensemble = _ensemble(args, cfg, d, uncertainty)
    t_design = time.perf_counter() - t0

    if args.replay is not None:
        res = replay(d, scenario, uncertainty, seed, args.replay)
        title = f"{base}: run {args.replay} (seed {seed})"
        figs = folder.record(draw_in_formats(
            lambda p: plot_apparatus_run(res, p, title=title, dpi=args.dpi), out_dir / f"run_{args.replay}.png", key=f"run_{args.replay}", formats=args.formats
        ))
        folder.write_json(f"run_{args.replay}.json", json_safe(res.metrics()))
        print(f"run {args.replay} (seed {seed}): {'success' if res.success else 'FAILED'}; figure {', '.join(map(str, figs.values()))}")
        return 0 if res.success else 1

    bar = tqdm(total=runs, file=sys.stderr, unit="run", desc=f"{base} robust", dynamic_ncols=True, leave=False)
    try:
        mc = monte_carlo(
            d, scenario, uncertainty, runs=runs, seed=seed, workers=args.workers, scheduler=args.scheduler, progress=bar.update
        )
    finally:
        bar.close()
    files = folder.record(write_robust(
        mc, out_dir, figures=not args.no_figures, k_worst=max(args.worst, 1), summary=False, formats=args.formats, dpi=args.dpi
    ))
    from ..io import write_design

    # the design that was tested (for an actuator-aware one, with its extra state vsp), ready for the rig
    files.update({f"design_{k}": p for k, p in folder.record(write_design(d, out_dir, sensors=scenario.sensors)).items()})
    if not args.no_figures:
        for s in mc.worst(args.worst):
            res = replay(d, scenario, mc.uncertainty, seed, s.index)
            title = f"{base}: run {s.index} (seed {seed}), score {s.score:.3g}"
            draw = functools.partial(plot_apparatus_run, res, title=title, dpi=args.dpi)
            files.update(folder.record(draw_in_formats(draw, out_dir / f"worst_{s.index}.png", key=f"worst_{s.index}", formats=args.formats)))
    data = json_safe(mc.report(max(args.worst, 1)))
    data["scenario"] = json_safe(scenario.as_dict())
    data["design"] = {
        "aware": setup.aware,
        "design_tau": setup.design_tau if setup.aware else None,
        "state_names": list(d.gains.state_names),
        "ensemble": ensemble,
    }
    data.update(_multistart(d.trajectory))  # each local optimum (with its robustness score by criterion "robust")
    data["timings_s"] = {"design": t_design, "monte_carlo": mc.wall_time, "total": time.perf_counter() - t0}
    # -- report.html: figures, tables and configuration in one offline file
    from ..viz import write_report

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


def _roa(args: argparse.Namespace, cfg: Any, case: Any, setup: Any, seed: int, folder: RunFolder, t0: float) -> int:
    from tqdm import tqdm

    from ..analysis import region_of_attraction
    from ..io import uncertainty_from_config, write_design
    from ..pipeline import apparatus_design
    from ..viz import roa_table, write_report, write_roa

    base = case.name
    out_dir = folder.path
    scenario = setup.scenario
    print(f"swingup robust --roa: designing {base!r}{' (actuator-aware)' if setup.aware else ''} ...", file=sys.stderr)
    d = apparatus_design(case, aware=setup.aware, tau=setup.design_tau)
    d, cfg, _ = _ensemble(args, cfg, d, uncertainty_from_config(cfg)[0])
    t_design = time.perf_counter() - t0
    bar = tqdm(file=sys.stderr, unit="run", desc=f"{base} region of attraction", dynamic_ncols=True, leave=False)
    try:
        roa = region_of_attraction(
            d, scenario, samples=args.roa_samples, seed=seed, validate=args.roa_validate, workers=args.workers,
            scheduler=args.scheduler, progress=bar.update,
        )
    finally:
        bar.close()
    files = folder.record(write_roa(roa, out_dir, figures=not args.no_figures, formats=args.formats, dpi=args.dpi))
    files.update({f"design_{k}": p for k, p in folder.record(write_design(d, out_dir, sensors=scenario.sensors)).items()})
    data = json_safe(roa.report())
    data["scenario"] = json_safe(scenario.as_dict())
    data["design"] = {"aware": setup.aware, "design_tau": setup.design_tau if setup.aware else None, "state_names": list(d.gains.state_names)}
    data["timings_s"] = {"design": t_design, "region_of_attraction": roa.wall_time, "total": time.perf_counter() - t0}
    command = " ".join(["swingup", "robust", *(a for a in (args.config,) if a), "--roa", f"--roa-samples {roa.samples}", f"--seed {seed}"])
    files["config"] = folder.record(cfg.resolved(case).write_toml(out_dir / "config.toml", comment=f"configuration of `{command}`"))
    files["report"] = folder.record(write_report(
        out_dir, title=f"swingup robust --roa: {base}", system=d.system, summary=data, images=images_in(files),
        tables={"region of attraction per state": roa_table(roa)},
        config_text=(out_dir / "config.toml").read_text(encoding="utf-8"),
    ))
    files["summary"] = folder.finish(data)

    print(f"swingup robust --roa: {base}{' (actuator-aware)' if setup.aware else ''} on {scenario.drive.name}, {scenario.sensors.velocity} velocities")
    if roa.rho <= 0:
        print("  the nominal start does not swing up: the region of attraction is empty")
    else:
        cap = " (at the search bound)" if roa.at_cap else ""
        print(f"  level set e' P(0) e < {roa.rho:.4g}{cap}: {roa.samples} successful uniform starts inside, "
              f"failing share <= {100 * roa.failure_bound:.1f} % at {100 * roa.confidence:g} %"
              + ("" if roa.converged else f"; NOT converged within {roa.runs} runs"))
        ok, n_val = roa.validation
        if n_val:
            print(f"  validation: {ok}/{n_val} fresh starts inside the set swung up")
        for name, row in roa_table(roa):
            print(f"  {name}: {row}")
    print(f"  {roa.runs} runs in {roa.wall_time:.2f} s")
    print(f"  files in {out_dir}/: " + ", ".join(sorted(p.name for p in files.values())))
    return 0 if roa.rho > 0 else 1
