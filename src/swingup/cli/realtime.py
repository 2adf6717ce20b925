"""``swingup realtime DESIGN --rig ADDRESS [--t-end S] [--out DIR] [--hold-limit N] [--key-file F] [--u-max A] ...``.

Runs the 2-DOF controller of DESIGN against a rig at 1 kHz, paced by the wall clock, over the
protocol of ``docs/protocol.md``. DESIGN is a built-in case (``paper``, ``double``, ``triple``;
designed on the fly) or a design file (``design.npz`` / ``design.mat`` of ``swingup run``).
ADDRESS is ``HOST:PORT`` of a running ``swingup rig``, or ``local`` to start a simulated rig for
the run in a separate process. Every command is clipped to ``--u-max`` (default: the design's input
bound, from the case or the design file's ``bounds``; ``--u-max none`` does not clip) and, with
``--du-max``, rate limited; a state outside the sanity envelope (the cart at the track end
``--track``, default the design's, ``|dx|`` beyond ``--max-speed``, a joint rate beyond
``--max-rate``, anything not finite) stops the run safely and says why. Writes ``realtime.json``
(loop statistics, counters, metrics), ``realtime.npz`` (per-tick traces), two figures and
``report.html`` into ``out/<case>/realtime/`` (or ``--out DIR``). Exit status 0 when the swing-up
succeeded, 1 when not (a safe stop included), 2 on bad input, 3 on an internal error.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._common import NO_BOUND, add_design_limit, add_figure_options, bound_or_none, help_text, images_in, json_safe


@dataclass(frozen=True, eq=False)
class ResolvedDesign:
    """What the rig and the loop need of a design argument."""

    name: str
    controller: Any
    system: Any
    track: float | None
    t_end: float
    u_max: tuple[float, ...] | None = None
    """The design's bound on ``|u|`` per input (``None``: none known, e.g. a design file without
    ``"bounds"``)."""


def resolve_design(spec: str, *, max_bytes: int | None = None) -> ResolvedDesign:
    """A built-in case name or a design file as controller, plant model, track, run length and
    command bound (``max_bytes``: the size limit of :func:`swingup.io.tables.load_design`).

    A design file's ``params`` must describe the chain of its states (:func:`_chain_states`),
    checked before the model is built.
    """
    from ..errors import ConfigError
    from ..io.tables import symmetric_bound
    from ..pipeline import CASES, design

    if spec in CASES:
        d = design(spec)
        ub = d.case.problem.u_bounds
        u_max = None if ub is None else symmetric_bound(*ub)
        return ResolvedDesign(spec, d.controller(), d.system, d.case.track, d.case.t_end, u_max)
    path = Path(spec)
    if not path.exists():
        raise ConfigError(f"{spec!r} is neither a built-in case ({', '.join(CASES)}) nor a design file")
    from ..io import load_design
    from ..models import SPEED_STATE, Link, cart_pendulum, with_speed_loop

    tables = load_design(path, max_bytes=max_bytes)
    params = tables.params_dict
    links = params.get("links")
    if not isinstance(links, list) or "g" not in params:
        raise ConfigError(f"{spec}: the rig simulates the cart-pendulum family; its params are not a chain (no \"g\" and \"links\")")
    speed_loop = bool(tables.state_names) and tables.state_names[-1] == SPEED_STATE
    _check_chain(spec, tables, len(links), speed_loop)  # before a model of len(links) links is built
    try:
        system = cart_pendulum([Link(**{k: float(ln[k]) for k in ("L", "a", "m", "J", "d")}) for ln in links], g=float(params["g"]))
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"{spec}: the rig simulates the cart-pendulum family; its params are not a chain") from None
    if speed_loop:
        system = with_speed_loop(system, float(params.get("tau", 0.01)))
    if tuple(system.state_names) != tuple(tables.state_names):
        raise ConfigError(f"{spec}: states {tables.state_names} do not match the model's {system.state_names}")
    name = path.parent.name or path.stem
    b = tables.bounds
    return ResolvedDesign(
        name, tables.controller(), system, None if b is None else b.track, tables.horizon + 2.0, None if b is None else b.symmetric_u_max
    )


def _chain_states(n_links: int, speed_loop: bool) -> list[tuple[str, str, str | None]]:
    """Name, kind and ``rate_of`` of the states of a cart pendulum of ``n_links`` links (``vsp`` last
    on the speed-loop model), as :func:`~swingup.models.cart_pendulum` declares them."""
    out: list[tuple[str, str, str | None]] = []
    for i in range(1, n_links + 1):
        out += [(f"phi{i}", "angle", None), (f"dphi{i}", "rate", f"phi{i}")]
    out += [("x", "position", None), ("dx", "rate", "x")]
    return out + ([("vsp", "other", None)] if speed_loop else [])


def _names_text(names: Any) -> str:
    names = list(names)
    return ", ".join(names) if len(names) <= 8 else ", ".join(names[:6]) + f", ... ({len(names)} states)"


def _check_chain(spec: str, tables: Any, n_links: int, speed_loop: bool) -> None:
    """The file's states are exactly those of a chain of its ``n_links`` links (2 N + 2, with ``vsp``
    2 N + 3), and of the kinds the chain has when the file records them."""
    from ..errors import ConfigError

    expected = _chain_states(n_links, speed_loop)
    names = tuple(tables.state_names)
    if tuple(e[0] for e in expected) != names:
        raise ConfigError(
            f"{spec}: its params describe {n_links} links, whose cart pendulum has the {len(expected)} states "
            f"{_names_text(e[0] for e in expected)}; the tables have the {len(names)} states {_names_text(names)}: "
            "the file is inconsistent (or not of the cart-pendulum family the rig simulates)"
        )
    if "states" in tables.params_dict:
        for st, (name, kind, rate_of) in zip(tables.states, expected, strict=True):
            if (st.kind, st.rate_of) != (kind, rate_of):
                raise ConfigError(
                    f"{spec}: its params record {name} as a state of kind {st.kind!r} (rate of {st.rate_of}); in the "
                    f"cart pendulum it is of kind {kind!r} (rate of {rate_of}): the file is inconsistent"
                )


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``realtime`` subcommand."""
    p = subparsers.add_parser(
        "realtime",
        help="run a design against a rig over UDP at 1 kHz (wall clock)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 if the swing-up succeeded, 1 if not, 2 on bad input, 3 on an internal error.",
    )
    p.add_argument("design", metavar="DESIGN", help="built-in case (paper, double, triple) or design.npz")
    p.add_argument("--rig", required=True, metavar="ADDRESS", help="HOST:PORT of `swingup rig`, or 'local'")
    p.add_argument("--t-end", type=float, metavar="S", help="run length (default: the case's, or horizon + 2 s)")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/<case>/realtime/)")
    p.add_argument(
        "--hold-limit", type=int, default=20, metavar="N",
        help="periods a command is held without a fresh state before a safe stop (default 20); "
        "N periods must stay below the rig's watchdog (50 ms for `swingup rig`)",
    )
    p.add_argument("--reply-timeout", type=float, default=0.6, metavar="MS", help="how long a STATE may take after the grid time (ms, default 0.6)")
    p.add_argument("--rt-priority", type=int, default=0, metavar="P", help="run the loop (and a local rig) under SCHED_FIFO priority P (Linux, privileged)")
    p.add_argument("--ideal", action="store_true", help="with --rig local: ideal drive and exact sensors (the design model)")
    add_design_limit(p)
    add_figure_options(p)
    p.add_argument("--key-file", metavar="FILE", help="shared key of an authenticated link (the rig's --key-file)")
    p.add_argument(
        "--u-max", type=bound_or_none, metavar="A",
        help="clip every command to |u| <= A; 'none': do not clip (default: the design's input bound, from the case or the design file)",
    )
    p.add_argument("--du-max", type=float, metavar="A_PER_S", help="rate limit of the command, |du/dt| <= A_PER_S (default: none)")
    p.add_argument("--track", type=float, metavar="M", help="half-length of the track: |x| >= M is a safe stop (default: the case's)")
    p.add_argument("--max-speed", type=float, default=5.0, metavar="M_PER_S", help="|dx| beyond it is a safe stop (default 5 m/s)")
    p.add_argument("--max-rate", type=float, default=100.0, metavar="RAD_PER_S", help="a joint rate beyond it is a safe stop (default 100 rad/s)")
    p.set_defaults(func=realtime)
    return p


def _spawn_rig(args: argparse.Namespace, track: float | None) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    from ..errors import ConfigError

    entry = "import sys; from swingup.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", entry, "rig", "--plant", args.design, "--port", "0", "--once", "--duration", "600"]
    if track is not None:
        cmd += ["--track", repr(track)]
    if args.key_file:
        cmd += ["--key-file", args.key_file]
    if args.ideal:
        cmd += ["--ideal"]
    if args.rt_priority:
        cmd += ["--rt-priority", str(args.rt_priority)]
    if args.max_design_bytes is not None:
        cmd += ["--max-design-bytes", str(args.max_design_bytes)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    if proc.stdout is None:  # pragma: no cover - stdout=PIPE always gives one
        raise RuntimeError("internal: the rig process has no output pipe")
    line = proc.stdout.readline()
    if not line.startswith("rig listening on "):
        proc.kill()
        raise ConfigError(f"the local rig did not start (its first line: {line.strip()!r})")
    host, _, port = line.split()[-1].rpartition(":")
    return proc, (host, int(port))


def realtime(args: argparse.Namespace) -> int:
    """Run the ``realtime`` subcommand; returns the exit status."""
    from .._util.checks import positive_finite
    from .._util.outputs import RunFolder
    from ..errors import ConfigError
    from ..rig import ApparatusModel, LoopOptions, Safety, parse_address
    from ..rig import protocol as P
    from ..rig.client import hold_problem

    # every argument is checked before the design is resolved (which may take seconds)
    if args.t_end is not None:
        positive_finite(args.t_end, "--t-end")
    address = None
    if args.rig != "local":
        host, port = parse_address(args.rig)
        address = (P.resolve_host(host), port)
    key = P.read_key_file(args.key_file) if args.key_file else None
    options = LoopOptions(hold_limit=args.hold_limit, reply_timeout=args.reply_timeout * 1e-3, rt_priority=args.rt_priority)
    if address is None:  # the local rig's watchdog is known now; a remote rig's comes with its WELCOME
        problem = hold_problem(options, int(round(ApparatusModel().watchdog * 1e6)))
        if problem:
            raise ConfigError(problem)
    u_max = None if args.u_max in (None, NO_BOUND) else args.u_max
    safety = Safety(u_max=u_max, du_max=args.du_max, track=args.track, max_speed=args.max_speed, max_rate=args.max_rate)

    # the output folder is checked and locked before the design and the session, not after them
    if args.out:
        with RunFolder(args.out, what="--out", summary="realtime.json") as folder:
            rd = _resolved(args, options)
            return _session(args, rd, folder, address, key, options, safety)
    rd = _resolved(args, options)
    with RunFolder(Path("out") / rd.name / "realtime", summary="realtime.json") as folder:
        return _session(args, rd, folder, address, key, options, safety)


def _resolved(args: argparse.Namespace, options: Any) -> ResolvedDesign:
    """The design, with its run length checked against the session and the memory limit (from the
    design's sizes, before a rig is started or a byte of the traces allocated)."""
    from ..rig import check_run_length

    rd = resolve_design(args.design, max_bytes=args.max_design_bytes)
    what = "--t-end" if args.t_end is not None else f"the default run length of {rd.name} (the design's, --t-end S)"
    check_run_length(args.t_end or rd.t_end, options.period, rd.system.n_states, rd.system.n_inputs, what=what)
    return rd


def _session(args: argparse.Namespace, rd: ResolvedDesign, folder: Any, address: Any, key: Any, options: Any, safety: Any) -> int:
    """The session and its outputs (into ``folder``, a locked :class:`RunFolder`)."""
    import dataclasses

    from ..rig import rig_criteria, run_realtime
    from ..viz import save_realtime_figures, write_report

    safety = dataclasses.replace(
        safety,
        u_max=safety.u_max if args.u_max is not None else rd.u_max,
        track=safety.track if args.track is not None else rd.track,
    )
    if args.u_max == NO_BOUND:
        print("note: --u-max none: commands are not clipped (the rig's drive limit still applies)")
    elif safety.u_max is None:
        print(f"note: {args.design} carries no bound on the command and none was given: commands are not clipped (--u-max A)")
    if safety.track is None:
        print(f"note: {args.design} carries no track length and none was given: the cart position is not checked (--track M)")
    proc = None
    if address is None:
        proc, address = _spawn_rig(args, safety.track)
    try:
        res = run_realtime(
            rd.controller,
            address,
            t_end=args.t_end or rd.t_end,
            options=options,
            states=rd.system.states,
            input_names=tuple(rd.system.input_names),
            criteria=rig_criteria(),
            track=safety.track,
            safety=safety,
            key=key,
        )
    finally:
        if proc is not None:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
    out = folder.path
    summary = {"case": rd.name, "design": args.design, "rig_address": f"{address[0]}:{address[1]}", **res.summary()}
    with folder.open_file("realtime.npz", "wb") as fh:
        np.savez(fh, allow_pickle=False, **res.arrays())
    figures = folder.record(save_realtime_figures(res, out, formats=args.formats, dpi=args.dpi))
    report = folder.record(
        write_report(out, title=f"swingup realtime: {rd.name}", system=rd.system, summary=json_safe(summary), images=images_in(figures),
                     config_text=" ".join(["swingup", "realtime", args.design, "--rig", args.rig]) + "\n" + json.dumps(json_safe(options.__dict__), indent=2))
    )
    folder.finish(json_safe(summary))  # realtime.json, with the manifest, last
    s = res.stats()
    c = s["counters"]
    print(f"real-time run of {rd.name} against {address[0]}:{address[1]}: {c['ticks']} ticks of {options.period * 1e3:g} ms ({res.rig_info.get('priority')})")
    timings = (
        ("period_us", "period"), ("jitter_us", "|period - dt|"), ("wake_lateness_us", "wake-up lateness"), ("rtt_us", "round trip"), ("compute_us", "compute")
    )
    for key, label in timings:
        q = s[key]
        print(f"  {label:<17} p50 {q['p50']:8.1f} us   p99 {q['p99']:8.1f} us   max {q['max']:8.1f} us")
    print(f"  missed {c['missed']} (late {c['late']}), malformed {c['malformed']}, overruns {c['overruns']} (skipped {c['skipped']}), "
          f"longest hold {c['max_hold']} periods, clipped {c['clipped']}")
    fe = res.final_error()
    print("  final error (mean of the last 100 ms): " + ", ".join(f"{n} {v:+.4g}" for n, v in zip(res.state_names, fe, strict=True)))
    why = res.failure()
    print(f"  {'swing-up succeeded' if why is None else 'swing-up FAILED'}" + ("" if why is None else f" ({why})"))
    print(f"files in {out}/: realtime.json, realtime.npz, {', '.join(p.name for p in figures.values())}, {report.name}")
    return 0 if res.success else 1
