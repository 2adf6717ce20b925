"""``swingup tune [CONFIG] [--preset NAME [--links N]] [--variant all|fixed-R|both] [--workers N] [--scheduler ADDRESS] [--seed S] [--out DIR]``.

Searches the diagonal LQR weights that minimise the closed-loop cost of the paper's eq. (23) (the
paper's Table 1; see :mod:`swingup.tuning` for the cost definition and the search). By default it
tunes the paper's scenario: the reference sampled every 10 ms and interpolated to 1 ms, tracked on
the nominal plant, both variants of Table 1 (all weights free; R fixed), on all local CPUs.

Written to ``out/<case>/tuning/`` (or ``--out DIR``):

* ``table.csv``, ``table.md``: Table 1 (variant, each weight, R, J, J / J_initial, the tracking sum
  of each state, the energy term, evaluations, failed candidates, wall time, swing-up);
* ``convergence.png``: best J against evaluations;
* the tuned design (the best variant) as ``swingup run`` writes it: ``design.npz/csv/mat`` and the
  paper's figures redrawn for it;
* ``config.toml``: the configuration with the tuned weights (``swingup run`` on it redoes the design);
* ``report.html``: all of it in one page that opens offline;
* ``summary.json``, written last: the table, the cost definition, the scenarios, the timings and the
  manifest of the files (name, size, SHA-256).

The folder is checked (a writable folder, not a file) and locked before the design starts.

Progress (evaluations, best J so far) goes to stderr, the table to stdout. Exit status 0 when the
tuned controller swings up, 1 when it does not, 2 on bad input, 3 on an internal error.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from .._util.outputs import RunFolder
from ._common import add_figure_options, add_plant_file, add_preset_options, check_common_options, help_text, images_in, json_safe, load_experiment


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``tune`` subcommand."""
    p = subparsers.add_parser(
        "tune",
        help="optimise the Q and R weights by global search (the paper's Table 1)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 if the tuned controller swings up, 1 if not, 2 on bad input, 3 on an internal error.",
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="experiment file with an optional [tuning] section")
    add_preset_options(p)
    add_plant_file(p)
    p.add_argument("--variant", choices=("all", "fixed-R", "both"), help="Table 1 rows to search (default: both)")
    p.add_argument("--free", metavar="NAMES", help="comma-separated free weights instead of a variant (q11,q22,...,R)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all CPUs; 1: in process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the evaluations on this Dask scheduler (tcp://host:8786)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the search (default 0)")
    p.add_argument("--method", choices=("multistart", "de"), help="multi-start local search (default) or differential evolution")
    p.add_argument("--scenarios", choices=("nominal", "robust", "rig"), help="scenario set (default nominal; rig: also on the paper's speed loop and encoders)")
    p.add_argument("--maxiter", type=int, metavar="N", help="generations of differential evolution")
    p.add_argument("--out", metavar="DIR", help="write the files directly into DIR (default out/<case>/tuning/)")
    p.add_argument("--no-export", action="store_true", help="skip the export and figures of the tuned design")
    add_figure_options(p)
    p.set_defaults(func=tune)
    return p


def tune(args: argparse.Namespace) -> int:
    """Run the ``tune`` subcommand; returns the exit status."""
    from ..errors import ConfigError
    from ..pipeline import check_case_size
    from ..tuning import CostDefinition, SearchOptions, TuningScenario, scenario_set

    t_start = time.perf_counter()
    check_common_options(args, min_workers=1)
    if args.maxiter is not None and args.maxiter < 1:
        raise ConfigError(f"--maxiter must be at least 1, got {args.maxiter}")
    cfg = load_experiment(args)
    tc = cfg.tuning
    changes = {k: getattr(args, k) for k in ("seed", "method", "scenarios", "maxiter", "workers", "scheduler") if getattr(args, k) is not None}
    if args.variant:
        changes["variants"] = ("all", "fixed-R") if args.variant == "both" else (args.variant,)
    if changes:
        tc = dataclasses.replace(tc, **changes)
    case = cfg.to_case()
    if tc.reference is not None:
        case = case.replace(reference=tc.reference)
    check_case_size(case)
    if getattr(args, "allow_large", False) and (tc.workers != 1 or tc.scheduler):
        _check_workers_fit(case)
    if args.out:
        out_dir, what = Path(args.out), "--out"
    else:
        out_dir, what = Path(cfg.output.dir or Path("out") / case.name) / "tuning", "output folder"
    variants: list[Any] = list(tc.variants)
    free = args.free.split(",") if args.free is not None else (list(tc.free) if tc.free else None)
    if free is not None:
        variants = [[s.strip() for s in free if s.strip()]]
        if not variants[0]:
            raise ConfigError("--free needs at least one weight name, e.g. --free q11,q22,R (got none)")
    scenarios = scenario_set(tc.scenarios)
    if tc.offset:
        scenarios.append(TuningScenario("offset (config)", x0_offset=dict(tc.offset), require_success=False))
    if tc.mismatch:
        scenarios.append(TuningScenario("mismatch (config)", param_scale=dict(tc.mismatch), require_success=False))
    cost = CostDefinition(case.energy_weight if tc.energy_weight is None else tc.energy_weight, tc.feedback_only)
    opts = SearchOptions(
        method=tc.method,
        seed=tc.seed,
        lower=tc.lower,
        upper=tc.upper,
        maxiter=tc.maxiter,
        popsize=tc.popsize,
        n_trial=tc.n_trial,
        n_local=tc.n_local,
        local_maxfev=tc.local_maxfev,
        require_success=tc.require_success,
    )

    with RunFolder(out_dir, what=what) as folder:  # checked and locked before the design
        return _tune(args, cfg, tc, case, variants, free, scenarios, cost, opts, folder, t_start)


def _tune(
    args: argparse.Namespace, cfg: Any, tc: Any, case: Any, variants: list[Any], free: list[str] | None,
    scenarios: list[Any], cost: Any, opts: Any, folder: RunFolder, t_start: float,
) -> int:
    from tqdm import tqdm

    from ..pipeline import design
    from ..tuning import table_1
    from ..viz import table_rows, write_tuning_outputs

    out_dir = folder.path
    print(f"swingup tune: case {case.name!r}, reference {case.reference}, scenarios {', '.join(s.name for s in scenarios)}", file=sys.stderr)
    t0 = time.perf_counter()
    d = design(case)
    t_design = time.perf_counter() - t0
    bars: dict[str, Any] = {}
    n_weights = case.system.n_states + case.system.n_inputs

    def progress(variant: str, n: int, best: float) -> None:
        bar = bars.get(variant)
        if bar is None:
            for other in bars.values():  # the previous variant is done
                other.total = other.n
                other.refresh()
                other.close()
            dim = len(variants[0]) if free else (n_weights if variant == "all" else case.system.n_states)
            est = (opts.maxiter + 1) * opts.popsize * dim + 1 if opts.method == "de" else opts.n_trial + 1 + opts.n_local * opts.local_maxfev
            bar = bars[variant] = tqdm(total=est, desc=f"tune {variant}", unit="eval", file=sys.stderr, leave=True, dynamic_ncols=True)
        bar.update(n - bar.n)
        bar.set_postfix_str(f"best J {best:.5g}")

    try:
        table = table_1(d, variants, scenarios=scenarios, cost=cost, options=opts, workers=tc.workers, scheduler=tc.scheduler, progress=progress)
    finally:
        for bar in bars.values():
            bar.total = bar.n
            bar.close()
    outputs = write_tuning_outputs(table, out_dir, title=f"Table 1: {case.name}", formats=args.formats, dpi=args.dpi)
    files = {k: p.name for k, p in folder.record(outputs).items()}

    best = table.best()
    tuned = d.with_weights(best.Q, best.R)
    closed = tuned.simulate()
    if not args.no_export:
        try:
            from ..io import write_design
            from ..viz import save_figures
        except ImportError:  # pragma: no cover - optional stages not installed
            pass
        else:
            open_ = tuned.simulate(closed_loop=False)
            figures = save_figures(tuned, closed, open_, out_dir, animation=False, formats=args.formats, dpi=args.dpi)
            files.update({k: p.name for k, p in folder.record(figures).items()})
            files.update({f"design_{k}": p.name for k, p in folder.record(write_design(tuned, out_dir, formats=cfg.output.formats)).items()})
    resolved = dataclasses.replace(cfg, sections={**cfg.sections, "tuning": tc}).resolved(tuned.case)
    files["config"] = folder.record(resolved.write_toml(
        out_dir / "config.toml",
        comment=f"The tuned design ({best.variant}) of `swingup tune`; swingup run <this file> redoes it",
    )).name
    files["report"] = "report.html"
    summary = {
        "case": case.name,
        "reference": case.reference,
        "cost_definition": cost.describe(),
        "energy_weight": cost.energy_weight,
        "feedback_only": cost.feedback_only,
        "scenarios": [s.name for s in table.scenarios],
        "backend": table.backend,
        "method": opts.method,
        "seed": opts.seed,
        "table": table_rows(table),
        "best_variant": best.variant,
        "tuned_swings_up": bool(closed.success),
        "timings_s": {"design": t_design, "table_1": table.wall_time, "total": time.perf_counter() - t_start},
        "files": files,
    }
    # -- report.html: the table, the convergence plot, the tuned design's figures and the configuration
    from ..viz import write_report

    folder.record(write_report(out_dir, images=images_in(files), title=f"swingup tune: {case.name}", system=case.system, summary=json_safe(summary)))
    folder.finish(json_safe(summary))  # last: summary.json with the manifest marks the run complete
    _print_table(table)
    print(f"tuned design ({best.variant}): {'swings up' if closed.success else 'FAILS to swing up'}; files in {out_dir}/")
    return 0 if closed.success else 1


def _check_workers_fit(case: Any) -> None:
    """The evaluations in worker processes keep the default limits (``--allow-large`` lifts them in
    this process only): refuse a case over them unless the evaluations run here."""
    from .._util.limits import DEFAULT_MAX_BYTES, DEFAULT_MAX_STEPS, resource_limits
    from ..errors import ConfigError, ResourceLimitError
    from ..pipeline import check_case_size

    try:
        with resource_limits(max_bytes=DEFAULT_MAX_BYTES, max_steps=DEFAULT_MAX_STEPS):
            check_case_size(case)
    except ResourceLimitError as exc:
        estimate = str(exc).split(";")[0]
        raise ConfigError(
            f"--allow-large lifts the limits in this process only, and the evaluations run in worker processes "
            f"with the default limits: {estimate}; add --workers 1 to evaluate in this process"
        ) from None


def _print_table(table: Any) -> None:
    names = table.initial.names
    head = f"{'variant':<10}" + "".join(f"{n:>10}" for n in names) + f"{'J':>12}{'J/J0':>7}{'evals':>7}{'fail':>6}{'time':>8}"
    print(table.cost.describe())
    print(head)
    for r in table.rows:
        w = "".join(f"{v:>10.4g}" for v in r.diagonal)
        print(f"{r.variant:<10}{w}{r.J:>12.5g}{r.J / table.initial.J:>7.3f}{r.evaluations:>7}{sum(r.failures.values()):>6}{r.wall_time:>7.1f}s")
