"""What a report says first: the verdict of a run, a weight search, a Monte Carlo batch or a real-time run.

:func:`verdict_of` reads the summary a command writes (``summary.json`` of ``swingup run``,
``tune``, ``robust``; ``realtime.json`` of ``swingup realtime``) and returns a :class:`Verdict`:
one headline (success, or the success rate with its Wilson interval), the few numbers a user
checks first (final errors with their units, ``J`` before and after tuning, the loop's timing) and
the measured wall times. :func:`report_kind` tells which command a summary comes from; the HTML
report (:mod:`swingup.viz.report`) shows the verdict as its first panel.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..models.system import System

REPORT_KINDS: tuple[str, ...] = ("run", "tune", "robust", "realtime")
"""The commands whose summaries :func:`verdict_of` reads."""

TOTAL_LABEL = "total (after Python's start-up and imports)"
"""How the panel names ``timings_s["total"]``: the command's own clock starts once the interpreter
is up and the command's modules are imported, so the wall time of the whole process is longer."""


@dataclass(frozen=True)
class Verdict:
    """The panel a report opens with.

    Attributes
    ----------
    headline : str
        One sentence: the outcome (``"Swing-up: success"``) or the success rate with its interval.
    success : bool or None
        Colours the panel (green, red); ``None`` for a result that is not pass or fail (a success
        rate, an unknown summary).
    facts : tuple of (str, str)
        The numbers a user checks first, each as a label and a text with its unit.
    timings : tuple of (str, float)
        Measured wall times in seconds (``perf_counter`` around each stage; ``total``: the command
        from its start, after the interpreter's start-up and imports, to the report).
    """

    headline: str
    success: bool | None
    facts: tuple[tuple[str, str], ...] = ()
    timings: tuple[tuple[str, float], ...] = ()


def format_seconds(seconds: float) -> str:
    """``0.0123`` -> ``'12.3 ms'``, ``2.5`` -> ``'2.50 s'``, ``0.0000042`` -> ``'4.2 µs'``.

    Examples
    --------
    >>> format_seconds(0.0123), format_seconds(2.5), format_seconds(95.0)
    ('12.3 ms', '2.50 s', '95.0 s')
    """
    s = float(seconds)
    if not math.isfinite(s):
        return str(s)
    if s >= 10:
        return f"{s:.1f} s"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.3g} ms"
    return f"{s * 1e6:.3g} µs"


def format_value(value: Any, unit: str = "") -> str:
    """A number with 4 significant digits and its unit: ``format_value(2e-6, "rad")`` -> ``'2e-06 rad'``.

    Examples
    --------
    >>> format_value(0.004751, "m"), format_value(12.0), format_value(None)
    ('0.004751 m', '12', '-')
    """
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    text = f"{value:.4g}" if isinstance(value, (int, float)) else str(value)
    return f"{text} {unit}".rstrip() if unit else text


def report_kind(summary: Mapping[str, Any]) -> str | None:
    """Which command wrote ``summary``: one of :data:`REPORT_KINDS`, or ``None``.

    Examples
    --------
    >>> report_kind({"success_rate": 0.9, "wilson_interval": [0.8, 0.95]})
    'robust'
    >>> report_kind({"closed_loop": {"success": True}}), report_kind({})
    ('run', None)
    """
    if "success_rate" in summary and "wilson_interval" in summary:
        return "robust"
    if isinstance(summary.get("table"), Sequence) and "best_variant" in summary:
        return "tune"
    if isinstance(summary.get("loop"), Mapping):
        return "realtime"
    if isinstance(summary.get("closed_loop"), Mapping):
        return "run"
    return None


def _units(system: System | None) -> dict[str, str]:
    """The unit of every state and input of ``system`` by name (empty without a system)."""
    if system is None:
        return {}
    return {**{st.name: st.unit for st in system.states}, **{inp.name: inp.unit for inp in system.inputs}}


def _input_unit(system: System | None) -> str:
    """The unit of the only input (``""`` for several inputs or none known)."""
    return system.inputs[0].unit if system is not None and len(system.inputs) == 1 else ""


def _errors_text(errors: Any, units: Mapping[str, str]) -> str:
    if not isinstance(errors, Mapping):
        return "-"
    return ", ".join(f"{name} {format_value(v, units.get(name, ''))}" for name, v in errors.items())


def _timings(summary: Mapping[str, Any], keys: Sequence[str] | None = None) -> tuple[tuple[str, float], ...]:
    block = summary.get("timings_s")
    if not isinstance(block, Mapping):
        return ()
    names = [k for k in (keys or block) if isinstance(block.get(k), (int, float)) and not isinstance(block.get(k), bool)]
    if "total" in block and "total" not in names and isinstance(block["total"], (int, float)):
        names.append("total")
    return tuple((TOTAL_LABEL if k == "total" else k, float(block[k])) for k in names)


def _run(summary: Mapping[str, Any], units: Mapping[str, str], u_unit: str) -> Verdict:
    closed = summary.get("closed_loop") or {}
    open_ = summary.get("open_loop") or {}
    app = summary.get("apparatus") if isinstance(summary.get("apparatus"), Mapping) else None
    ok = bool(closed.get("success"))
    if app is not None:
        ok = ok and bool(app.get("success"))
    if closed.get("success"):
        headline = "Swing-up: success. The closed loop ends at the top and stays there"
    else:
        headline = f"Swing-up: FAILED ({closed.get('failure') or 'the closed loop misses the end state'})"
    if open_:
        headline += "; the feed-forward alone " + ("also swings up" if open_.get("success") else "does not (as in the paper's Fig. 9)")
    facts: list[tuple[str, str]] = [("final error, closed loop", _errors_text(closed.get("final_error"), units))]
    if open_:
        facts.append(("final error, open loop", _errors_text(open_.get("final_error"), units)))
    if "cost_J" in closed:
        facts.append(("J (eq. 23), closed loop", format_value(closed["cost_J"])))
    if "max_abs_u" in closed:
        facts.append(("max |u|", format_value(closed["max_abs_u"], u_unit)))
    if "track_use" in closed:
        facts.append(("track use", f"{100 * float(closed['track_use']):.0f} % of the track"))
    if app is not None:
        facts.append((f"on the apparatus ({app.get('engine', 'own')})", "success" if app.get("success") else f"FAILED ({app.get('failure')})"))
    traj = summary.get("trajectory")
    if isinstance(traj, Mapping) and "iterations" in traj:
        facts.append(("trajectory", f"IPOPT {traj.get('status', '')}, {traj['iterations']} iterations".replace("  ", " ")))
    return Verdict(headline, ok, tuple(facts), _timings(summary))


def _tune(summary: Mapping[str, Any]) -> Verdict:
    rows = [r for r in summary.get("table", ()) if isinstance(r, Mapping)]
    initial = next((r for r in rows if r.get("variant") == "initial"), rows[0] if rows else {})
    best_name = summary.get("best_variant")
    best = next((r for r in rows if r.get("variant") == best_name), {})
    ok = bool(summary.get("tuned_swings_up"))
    J0, J1 = initial.get("J"), best.get("J")
    if isinstance(J0, (int, float)) and isinstance(J1, (int, float)) and J0:
        headline = f"Tuned weights ({best_name}): J {J0:.4g} -> {J1:.4g}, {J1 / J0:.3f} of the initial"
    else:
        headline = f"Tuned weights ({best_name})"
    headline += "; the tuned design " + ("swings up" if ok else "FAILS to swing up")
    facts: list[tuple[str, str]] = []
    for r in rows:
        if r is initial:
            continue
        J, ratio = r.get("J"), r.get("J_ratio")
        text = format_value(J)
        if isinstance(ratio, (int, float)):
            text += f" ({ratio:.3f} of J0), {r.get('evaluations')} evaluations"
        facts.append((f"J, {r.get('variant')}", text))
    facts.append(("J0, initial weights", format_value(J0)))
    if summary.get("scenarios"):
        facts.append(("scenarios", ", ".join(map(str, summary["scenarios"]))))
    return Verdict(headline, ok, tuple(facts), _timings(summary))


def _robust(summary: Mapping[str, Any]) -> Verdict:
    runs, successes = int(summary.get("runs", 0)), int(summary.get("successes", 0))
    rate = float(summary.get("success_rate", float("nan")))
    lo, hi = (float(v) for v in summary.get("wilson_interval", (float("nan"), float("nan"))))
    conf = float(summary.get("confidence", 0.95))
    headline = (
        f"{successes} of {runs} runs swing up: {100 * rate:.1f} % "
        f"({100 * conf:g} % Wilson interval {100 * lo:.1f} to {100 * hi:.1f} %)"
    )
    facts: list[tuple[str, str]] = [
        ("success rate", f"{100 * rate:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] %"),
        ("track end hit", f"{summary.get('hit_stop', 0)} runs"),
        ("diverged", f"{summary.get('diverged', 0)} runs"),
    ]
    unc = summary.get("uncertainty")
    if isinstance(unc, Mapping) and unc.get("description"):
        facts.append(("draws", str(unc["description"])))
    sc = summary.get("scenario")
    if isinstance(sc, Mapping):
        drive, sensors = sc.get("drive"), sc.get("sensors")
        parts = []
        if isinstance(drive, Mapping):
            tau = drive.get("tau")
            parts.append(f"drive {drive.get('kind', drive.get('name', ''))}" + (f" (tau {1e3 * float(tau):g} ms)" if isinstance(tau, (int, float)) else ""))
        if isinstance(sensors, Mapping) and sensors.get("velocity"):
            parts.append(f"{sensors['velocity']} velocities")
        if parts:
            facts.append(("apparatus", ", ".join(parts)))
    facts.append(("seed", str(summary.get("seed", "-"))))
    return Verdict(headline, None, tuple(facts), _timings(summary))


def _realtime(summary: Mapping[str, Any], units: Mapping[str, str]) -> Verdict:
    ok = bool(summary.get("success"))
    why = summary.get("failure")
    headline = "Real-time swing-up: success" if ok else f"Real-time swing-up: FAILED ({why or summary.get('stop_reason') or 'see below'})"
    loop = summary.get("loop") or {}
    facts: list[tuple[str, str]] = []
    for key, label in (("period_us", "period"), ("rtt_us", "round trip"), ("compute_us", "compute")):
        q = loop.get(key)
        if isinstance(q, Mapping) and "p50" in q:
            facts.append((f"{label} p50 / p99", f"{format_value(q['p50'])} / {format_value(q['p99'])} µs"))
    c = loop.get("counters")
    if isinstance(c, Mapping):
        facts.append(("periods", f"{c.get('ticks')} ticks; missed {c.get('missed')}, overruns {c.get('overruns')}, clipped {c.get('clipped')}"))
    m = summary.get("metrics")
    if isinstance(m, Mapping):
        facts.append(("final error (mean of the last 100 ms)", _errors_text(m.get("final_error_mean_100ms"), units)))
    timings: tuple[tuple[str, float], ...] = ()
    if isinstance(summary.get("t_end_run"), (int, float)):
        timings = (("run (wall clock)", float(summary["t_end_run"])),)
    return Verdict(headline, ok, tuple(facts), timings)


def verdict_of(summary: Mapping[str, Any], system: System | None = None) -> Verdict:
    """The verdict of a command's summary (see :func:`report_kind`).

    Parameters
    ----------
    summary : mapping
        ``summary.json`` of ``swingup run``, ``tune`` or ``robust``, or ``realtime.json``.
    system : System, optional
        The plant: its states' and inputs' units are written next to the errors.

    Returns
    -------
    Verdict
        For a summary of no known command: its ``success`` entry if it has one, else a headline
        saying that it holds no result.

    Examples
    --------
    >>> v = verdict_of({"runs": 200, "successes": 190, "success_rate": 0.95, "wilson_interval": [0.91, 0.97]})
    >>> v.headline
    '190 of 200 runs swing up: 95.0 % (95 % Wilson interval 91.0 to 97.0 %)'
    """
    kind = report_kind(summary)
    units = _units(system)
    if kind == "run":
        return _run(summary, units, _input_unit(system))
    if kind == "tune":
        return _tune(summary)
    if kind == "robust":
        return _robust(summary)
    if kind == "realtime":
        return _realtime(summary, units)
    if isinstance(summary.get("success"), bool):
        ok = bool(summary["success"])
        return Verdict("Result: success" if ok else "Result: FAILED", ok, (), _timings(summary))
    return Verdict("This folder's summary holds no result of swingup run, tune, robust or realtime", None, (), _timings(summary))
