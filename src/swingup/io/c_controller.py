"""Export a two-degree-of-freedom controller to a dependency-free C99 module for the rig.

:func:`write_c_controller` writes ``<prefix>_controller.h`` and ``<prefix>_controller.c``: the tables
``x_ref``, ``u_ref`` and ``K`` on the design grid as ``static const`` arrays, their sizes as macros and
a step function

.. code-block:: c

    void <prefix>_step(<prefix>_real t, const <prefix>_real x[N_STATES], <prefix>_real u[N_INPUTS]);

that computes exactly what :meth:`swingup.control.TwoDofController.__call__` computes:
``u = u_ref(t) + K(t) (x - x_ref(t))`` with the same floor-based row index and interpolation weight,
the first row before the grid, the last row held at and after the horizon ``T``, and the law itself
rendered from its one definition, :mod:`swingup.control.law` (angle errors wrapped by
``e - 2 pi ceil((e - pi) / (2 pi))``, ``K e`` summed from the first state, the same optional
saturation). In double precision the C command is the Python one to the last bit; in single
precision the tables and the arithmetic are ``float``.

The generated code includes only ``<math.h>`` and ``<stddef.h>``, has no mutable static state
(reentrant, safe in an interrupt) and does constant work per call (``O(n m)``, independent of the
table length).

Names and text are data, never code: the prefix and the state and input names must be identifiers
(``[A-Za-z_][A-Za-z0-9_]*``, at most 64 characters) and reach the C text only through one function
that checks them again; free text such as units is printed into comments as printable ASCII without
``\\`` or ``?`` (anything else as ``<U+hhhh>``, hhhh its hexadecimal code point), with ``/*`` and ``*/`` broken apart, so no name or unit
can end a comment, splice a line or add code.

:func:`compile_shared` builds the module plus a small batch driver into a shared library with the
system C compiler, and :func:`load_shared` wraps that library with :mod:`ctypes` for tests and
benchmarks.
"""

from __future__ import annotations

import ctypes
import os
import re
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._util.files import atomic_write_text, current_umask
from .._util.names import check_identifier, check_identifiers
from .._util.outputs import ensure_dir
from ..codegen.compiler import compile_timeout, find_c_compiler, run_compiler
from ..control.law import render_c, render_c_rate_limit
from ..control.tables import TwoDofController
from ..errors import CCompilerError, CCompilerNotFoundError, ConfigError, NumericalError, ShapeError

#: Valid names of the ``precision`` argument and the C type each one selects.
PRECISIONS: Mapping[str, str] = {"double": "double", "float": "float", "single": "float"}

_COMMENT_SAFE = re.compile(r"[ -~]")  # printable ASCII
_COMMENT_DELIMITER = re.compile(r"\*(?=/)|/(?=\*)")
_FLOAT_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class CModule:
    """The files of a generated C controller module.

    Parameters
    ----------
    header : Path
        ``<prefix>_controller.h``.
    source : Path
        ``<prefix>_controller.c``.
    footprint_bytes : int
        Size in bytes of all constant tables of the module (``x_ref``, ``u_ref``, ``K`` and the
        saturation bounds), as stored in the target's memory; the angle states are in the code.
    precision : str
        ``"double"`` or ``"float"``: the C type of the tables and of the arithmetic.
    prefix : str
        Prefix of every C identifier of the module.
    n_rows, n_states, n_inputs : int
        Number of table rows ``N``, of states ``n`` and of inputs ``m``.
    extra_sources : tuple of Path
        ``<prefix>_estimator.c`` (and its header beside it) for a module with a rig-side estimator.
    estimator : RigEstimator, optional
        The rig-side estimator (:mod:`swingup.io.c_estimator`).
    n_in : int
        Inputs of ``<prefix>_controller_step``: the state, or the readings and the drive's states.
    period : float
        The control period of the controller object (its rate limit and estimator).
    """

    header: Path
    source: Path
    footprint_bytes: int
    precision: str
    prefix: str = "swingup"
    n_rows: int = 0
    n_states: int = 0
    n_inputs: int = 0
    extra_sources: tuple[Path, ...] = ()
    estimator: Any = None
    n_in: int = 0
    period: float = 0.0


# ---------------------------------------------------------------------------------------------- inputs
def _get(tables: Any, key: str, default: Any = None) -> Any:
    """``tables[key]`` for a mapping, ``tables.key`` otherwise, ``default`` when absent."""
    if isinstance(tables, Mapping):
        return tables.get(key, default)
    return getattr(tables, key, default)


def _names(value: Any, size: int, kind: str, default_stem: str) -> tuple[str, ...]:
    if value is None:
        return tuple(f"{default_stem}{i}" for i in range(size))
    names = tuple(value)
    if len(names) != size:
        raise ShapeError(f"{len(names)} {kind} names for {size} {kind}s; pass one name per {kind}")
    return tuple(check_identifiers(names, f"{kind} name", error=ConfigError))


def _c_name(name: str) -> str:
    """A state or input name as it goes into the C text: the only way one gets there.

    Checked again here (an identifier, see :func:`swingup._util.names.check_identifier`), so no
    caller can print anything else into a comment or a macro name.
    """
    return check_identifier(name, "name", error=ConfigError)


def _macro_suffix(name: str) -> str:
    return _c_name(name).upper()


def _comment_text(text: str) -> str:
    """Free text for a C block comment: printable ASCII except ``\\`` and ``?``, anything else as
    ``<U+hhhh>``; ``/*`` and ``*/`` are broken apart. Nothing in the result can end the comment or
    splice lines (no backslash, no ``??/`` trigraph, no line break)."""
    out = "".join(
        ch if _COMMENT_SAFE.fullmatch(ch) and ch not in "\\?" else f"<U+{ord(ch):04X}>" for ch in str(text)
    )
    return _COMMENT_DELIMITER.sub(lambda m: m.group(0) + " ", out)


def _cart_pendulum_family(tables: Any) -> bool:
    """Whether the tables are of a cart-pendulum design: a design file whose parameters hold the
    family's ``links``, or a model of the family."""
    params = _get(tables, "params_dict")
    if isinstance(params, Mapping) and "links" in params:
        return True
    from ..models.families.cart_pendulum import FAMILY

    info = _get(_get(tables, "system"), "info") or _get(tables, "info")
    return isinstance(info, Mapping) and info.get("family") == FAMILY.name


def _declared_units(tables: Any, attr: str, names: Sequence[str]) -> list[str]:
    """The units the tables declare (``states`` / ``inputs`` of a design or its file), else
    ``"model units"``; an angle without a declared unit is in rad."""
    infos = _get(tables, attr)
    if infos is None or len(infos) != len(names):
        return ["model units"] * len(names)
    return [info.unit or ("rad" if getattr(info, "kind", "") == "angle" else "model units") for info in infos]


def _units(value: Any, names: Sequence[str], kind: str, fallback: Sequence[str]) -> tuple[str, ...]:
    if value is None:
        return tuple(fallback)
    if isinstance(value, Mapping):
        return tuple(str(value.get(nm, fb)) for nm, fb in zip(names, fallback, strict=True))
    units = tuple(str(v) for v in value)
    if len(units) != len(names):
        raise ShapeError(f"{len(units)} {kind} units for {len(names)} {kind}s")
    return units


def _controller_of(tables: Any, u_min: Any, u_max: Any) -> TwoDofController:
    """Validate the tables by building the Python controller they define."""
    if isinstance(tables, TwoDofController):
        lo = tables.u_min if u_min is None else u_min
        hi = tables.u_max if u_max is None else u_max
        if lo is tables.u_min and hi is tables.u_max:
            return tables
        return TwoDofController(tables.t, tables.x_ref, tables.u_ref, tables.K, tables.angle_mask, lo, hi, tables.feedback)
    missing = [k for k in ("t", "x_ref", "u_ref", "K") if _get(tables, k) is None]
    if missing:
        raise ShapeError(
            f"the tables lack {', '.join(missing)}; pass a mapping or object with t (N,), x_ref (N, n), "
            "u_ref (N, m), K (N, m, n) and angle_mask (n,)"
        )
    x_ref = np.asarray(_get(tables, "x_ref"), dtype=float)
    mask = _get(tables, "angle_mask")
    if mask is None:
        if _get(tables, "angle_states") is not None:
            mask = _get(tables, "angle_states")
        elif x_ref.ndim == 2:
            mask = np.zeros(x_ref.shape[1], dtype=bool)
        else:
            mask = np.zeros(0, dtype=bool)
    return TwoDofController(
        t=_get(tables, "t"),
        x_ref=x_ref,
        u_ref=_get(tables, "u_ref"),
        K=_get(tables, "K"),
        angle_mask=mask,
        u_min=_get(tables, "u_min") if u_min is None else u_min,
        u_max=_get(tables, "u_max") if u_max is None else u_max,
        feedback=bool(_get(tables, "feedback", True)),
    )


def _precision(precision: str) -> str:
    key = str(precision).strip().lower() if isinstance(precision, str) else precision
    if key not in PRECISIONS:
        raise ConfigError(f"unknown precision {precision!r}; valid names: {', '.join(PRECISIONS)}")
    return PRECISIONS[key]


# ---------------------------------------------------------------------------------------------- format
def _literal(value: float, ctype: str) -> str:
    """A C floating literal that parses back to exactly ``value`` in ``ctype``."""
    s = format(float(value), ".17g") if ctype == "double" else format(float(np.float32(value)), ".9g")
    if not any(c in s for c in ".en"):
        s += ".0"
    return s + ("f" if ctype == "float" else "")


def _row(values: np.ndarray, ctype: str) -> str:
    return "{" + ", ".join(_literal(v, ctype) for v in values) + "}"


def _array_2d(name: str, tname: str, ctype: str, arr: np.ndarray, dims: str) -> str:
    lines = [f"static const {tname} {name}{dims} = {{"]
    lines += [f"    {_row(r, ctype)}," for r in arr]
    lines.append("};")
    return "\n".join(lines)


def _array_3d(name: str, tname: str, ctype: str, arr: np.ndarray, dims: str) -> str:
    lines = [f"static const {tname} {name}{dims} = {{"]
    for block in arr:
        lines.append("    {" + ", ".join(_row(r, ctype) for r in block) + "},")
    lines.append("};")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- writer
def write_c_controller(
    tables: Any,
    out_dir: str | os.PathLike[str],
    *,
    precision: str = "double",
    prefix: str = "swingup",
    u_min: Any = None,
    u_max: Any = None,
    du_max: float | None = None,
    estimator: Any = None,
    period: float | None = None,
) -> CModule:
    """Write the controller as a C99 module ``<prefix>_controller.h`` / ``<prefix>_controller.c``.

    Besides the pure step function the module has a *controller object* for the rig
    (``<prefix>_controller``: ``_init``, ``_step``, ``_set_limits``): the saturation (changeable at
    run time), an optional rate limit ``|u_k - u_{k-1}| <= du_max * period``
    (:func:`swingup.control.law.rate_limit`, as ``swingup realtime --du-max`` has it) and, with
    ``estimator``, the rig-side estimator of the apparatus (:mod:`swingup.io.c_estimator`): its
    step takes the encoder readings (and the drive's states it uses) instead of the state.

    Parameters
    ----------
    tables : TwoDofController, mapping or object
        The controller tables: ``t`` (N,) uniform grid from ``t[0]`` (normally 0) to the horizon ``T``,
        ``x_ref`` (N, n), ``u_ref`` (N, m), ``K`` (N, m, n) with ``u = u_ref + K (x - x_ref)``,
        ``angle_mask`` (n,) bool, and optionally ``state_names``, ``input_names`` (identifiers),
        ``state_units``, ``input_units`` (free text, sequences or name-to-unit mappings, escaped for the
        comments), ``u_min``, ``u_max`` and ``feedback``.
        A :class:`~swingup.control.TwoDofController`, a gain schedule or a plain ``dict`` all work.
    out_dir : path-like
        Folder of the two files (created if needed; existing files are overwritten).
    precision : {"double", "float", "single"}
        C type of the tables and of the arithmetic (``"single"`` is ``"float"``).
    prefix : str
        Prefix of the file names and of every C identifier (a C identifier itself).
    u_min, u_max : array_like, optional
        Saturation of the command; default: the bounds of ``tables`` (none for a plain table set).
    du_max : float, optional
        Rate limit of the controller object (units of ``u`` per second); default none.
    estimator : RigEstimator, optional
        The rig-side estimator (:func:`swingup.io.c_estimator.rig_estimator`); double precision only.
    period : float, optional
        The control period of the controller object (default: the estimator's, else the table step).

    Returns
    -------
    CModule
        Paths of the header and source, table footprint in bytes and the precision.

    Raises
    ------
    ConfigError
        Unknown ``precision``, a ``prefix`` that is not an identifier, ``u_min > u_max``, state or input
        names that are not identifiers (``[A-Za-z_][A-Za-z0-9_]*``, at most 64 characters), repeat or
        collide as C macros.
    ShapeError
        Tables of inconsistent shapes, a non-uniform grid, names of the wrong count.
    NumericalError
        A table value does not fit in a ``float`` in single precision.

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> from swingup.io import write_c_controller
    >>> N = 11
    >>> tables = {"t": np.linspace(0.0, 1.0, N), "x_ref": np.zeros((N, 2)), "u_ref": np.zeros((N, 1)),
    ...           "K": -np.ones((N, 1, 2)), "angle_mask": [True, False]}
    >>> mod = write_c_controller(tables, tempfile.mkdtemp())
    >>> mod.footprint_bytes  # 8 * (N*2 + N*1 + N*1*2): x_ref, u_ref, K (which states are angles is in the code)
    440
    """
    ctype = _precision(precision)
    try:
        check_identifier(prefix, "prefix", error=ConfigError)
    except ConfigError:
        raise ConfigError(
            "prefix must be a C identifier (ASCII letters, digits and '_', not starting with a digit, "
            f"at most 64 characters), got {prefix!r}"
        ) from None
    ctrl = _controller_of(tables, u_min, u_max)
    N, n, m = ctrl.t.size, ctrl.n_states, ctrl.n_inputs
    if du_max is not None and not (isinstance(du_max, (int, float)) and not isinstance(du_max, bool) and np.isfinite(du_max) and du_max > 0):
        raise ConfigError(f"du_max (the rate limit, units of u per second) must be a positive number, got {du_max!r}")
    if estimator is not None:
        if ctype != "double":
            raise ConfigError("a module with a rig-side estimator is generated in double precision only; use precision='double'")
        if estimator.n_states + estimator.n_drive != n or (estimator.n_drive and estimator.n_states != n - estimator.n_drive):
            raise ShapeError(f"the estimator gives {estimator.n_states} states (+ {estimator.n_drive} of the drive), the tables have {n}")
        if period is not None and not np.isclose(period, estimator.period, rtol=1e-12, atol=0.0):
            raise ConfigError(f"period = {period} s differs from the estimator's {estimator.period} s")
    ctrl_period = float(estimator.period if estimator is not None else (period if period is not None else ctrl.dt))
    if not (np.isfinite(ctrl_period) and ctrl_period > 0):
        raise ConfigError(f"the control period must be a positive number of seconds, got {ctrl_period!r}")
    if ctrl.u_min is not None and ctrl.u_max is not None and np.any(ctrl.u_min > ctrl.u_max):
        raise ConfigError(f"u_min must not exceed u_max, got u_min={ctrl.u_min.tolist()}, u_max={ctrl.u_max.tolist()}")
    src_names = tables if not isinstance(tables, TwoDofController) else {}
    state_names = _names(_get(src_names, "state_names"), n, "state", "x")
    input_names = _names(_get(src_names, "input_names"), m, "input", "u")
    family = _cart_pendulum_family(src_names)
    state_units = _units(_get(src_names, "state_units"), state_names, "state", _declared_units(src_names, "states", state_names))
    input_units = _units(_get(src_names, "input_units"), input_names, "input", _declared_units(src_names, "inputs", input_names))
    for names, kind in ((state_names, "state"), (input_names, "input")):
        macros = [_macro_suffix(s) for s in names]
        if len(set(macros)) != len(macros):
            raise ConfigError(f"{kind} names {list(names)} collide as C macro names {macros}; rename them")

    feedback = bool(ctrl.feedback)
    arrays: list[tuple[str, np.ndarray]] = [("x_ref", ctrl.x_ref), ("u_ref", ctrl.u_ref)]
    if feedback:
        arrays.append(("K", ctrl.K))
    if ctrl.u_min is not None:
        arrays.append(("u_min", ctrl.u_min))
    if ctrl.u_max is not None:
        arrays.append(("u_max", ctrl.u_max))
    if estimator is not None:
        arrays.append(("init", np.hstack([estimator.init_constant[:, None], estimator.init_readings, estimator.init_drive])))
    if ctype == "float":
        for name, arr in arrays:
            if np.any(np.abs(arr) > _FLOAT_MAX):
                raise NumericalError(f"{name} has values beyond the float range (|v| > {_FLOAT_MAX:.3g}); use precision='double'")
    real_size = 8 if ctype == "double" else 4
    sizes = {name: int(arr.size) * real_size for name, arr in arrays}
    footprint = int(sum(sizes.values()))

    P = prefix.upper()
    t0, dt = float(ctrl.t[0]), float(ctrl.dt)
    horizon = float(ctrl.t[-1])
    ctx = _Context(
        prefix=prefix,
        P=P,
        ctype=ctype,
        N=N,
        n=n,
        m=m,
        t0=t0,
        dt=dt,
        horizon=horizon,
        state_names=state_names,
        input_names=input_names,
        state_units=state_units,
        input_units=input_units,
        angle_mask=ctrl.angle_mask,
        feedback=feedback,
        has_min=ctrl.u_min is not None,
        has_max=ctrl.u_max is not None,
        u_min=ctrl.u_min,
        u_max=ctrl.u_max,
        sizes=sizes,
        footprint=footprint,
        family=family,
        du_max=None if du_max is None else float(du_max),
        period=ctrl_period,
        estimator=estimator,
    )
    out = ensure_dir(out_dir)
    extra: tuple[Path, ...] = ()
    if estimator is not None:
        est_h, est_c = estimator.c_sources(prefix, ctype)
        atomic_write_text(out / f"{prefix}_estimator.h", est_h)
        extra = (atomic_write_text(out / f"{prefix}_estimator.c", est_c),)
    header = atomic_write_text(out / f"{prefix}_controller.h", _header_text(ctx))
    source = atomic_write_text(out / f"{prefix}_controller.c", _source_text(ctx, ctrl))
    return CModule(
        header=header,
        source=source,
        footprint_bytes=footprint,
        precision=ctype,
        prefix=prefix,
        n_rows=N,
        n_states=n,
        n_inputs=m,
        extra_sources=extra,
        estimator=estimator,
        n_in=ctx.n_in,
        period=ctrl_period,
    )


@dataclass(frozen=True)
class _Context:
    prefix: str
    P: str
    ctype: str
    N: int
    n: int
    m: int
    t0: float
    dt: float
    horizon: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    angle_mask: np.ndarray
    feedback: bool
    has_min: bool
    has_max: bool
    u_min: np.ndarray | None
    u_max: np.ndarray | None
    sizes: Mapping[str, int]
    footprint: int
    family: bool
    du_max: float | None = None
    period: float = 0.0
    estimator: Any = None

    @property
    def n_in(self) -> int:
        """Inputs of the controller object's step: the state, or the readings and the drive's states."""
        est = self.estimator
        return self.n if est is None else est.n_readings + est.n_drive


def _version() -> str:
    try:
        from .._version import __version__

        return str(__version__)
    except Exception:  # pragma: no cover - partial installs
        return "unknown"


def _header_text(c: _Context) -> str:
    p, P, r = c.prefix, c.P, f"{c.prefix}_real"
    lit = lambda v: _literal(v, c.ctype)  # noqa: E731
    w = max(len(s) for s in c.state_names + c.input_names)
    state_lines = "\n".join(
        f" *     x[{i}]  {_c_name(s):<{w}}  [{_comment_text(u)}]{'  angle: error wrapped to (-pi, pi]' if a else ''}"
        for i, (s, u, a) in enumerate(zip(c.state_names, c.state_units, c.angle_mask, strict=True))
    )
    input_lines = "\n".join(
        f" *     u[{i}]  {_c_name(s):<{w}}  [{_comment_text(u)}]" for i, (s, u) in enumerate(zip(c.input_names, c.input_units, strict=True))
    )
    size_lines = "\n".join(f" *     {k:<10} {v:>12,d} bytes" for k, v in c.sizes.items())
    family_note = (
        " * Conventions of the cart-pendulum family: absolute link angles from the upright vertical\n"
        " * (phi = 0 up, phi = pi hanging), a positive u accelerates the cart toward +x.\n"
        if c.family
        else ""
    )
    if c.has_min or c.has_max:
        lo = ", ".join(lit(v) for v in c.u_min) if c.u_min is not None else "none"
        hi = ", ".join(lit(v) for v in c.u_max) if c.u_max is not None else "none"
        sat = f" * Saturation: u is clipped to u_min = [{lo}], u_max = [{hi}] (first max with u_min, then min with u_max).\n"
    else:
        sat = " * Saturation: none (clip u on the drive side if needed).\n"
    fb = (
        " *     u = u_ref(t) + K(t) * (x - x_ref(t))      (K with this sign: no minus in front)\n"
        if c.feedback
        else " *     u = u_ref(t)      (feed-forward only: this module was exported without feedback)\n"
    )
    idx_states = "\n".join(f"#define {P}_STATE_{_macro_suffix(s)} {i}" for i, s in enumerate(c.state_names))
    idx_inputs = "\n".join(f"#define {P}_INPUT_{_macro_suffix(s)} {i}" for i, s in enumerate(c.input_names))
    dt_ms = c.dt * 1e3
    return f"""/*
 * {p}_controller.h -- two-degree-of-freedom swing-up controller (feed-forward + time-varying LQR).
 *
 * Generated by swingup {_version()} (swingup.io.c_controller); do not edit, regenerate from the design.
 * Pure C99: includes only <math.h> and <stddef.h>; no allocation, no mutable static state (reentrant).
 *
 * Control law, at time t (s) since the start of the manoeuvre:
{fb} *
 * Tables on a uniform grid of {P}_N_ROWS = {c.N} rows, t_k = {P}_T0 + k * {P}_DT, k = 0 .. N-1,
 * from t = {c.t0:.17g} s to the horizon T = {c.horizon:.17g} s (dt = {c.dt:.17g} s = {dt_ms:.6g} ms):
 *   - for t strictly inside the grid, each table is interpolated linearly between rows
 *     i = floor((t - T0) / DT) and i + 1, weight w = (t - T0) / DT - i (on a grid point: the row itself);
 *   - before the grid (t <= T0, or t = NaN) the first row is used;
 *   - at and after T the last row is held (reference at its end state and input, gain K(T)).
 * Angle errors e = x - x_ref are wrapped to (-pi, pi] by e - 2 pi ceil((e - pi) / (2 pi)).
{sat} *
 * State vector x ({P}_N_STATES = {c.n}), in this order, with units:
{state_lines}
 * Command u ({P}_N_INPUTS = {c.m}):
{input_lines}
{family_note} *
 * Memory footprint of the constant tables ({c.ctype}, {8 if c.ctype == 'double' else 4} bytes per value):
{size_lines}
 *     total      {c.footprint:>12,d} bytes  ({P}_FOOTPRINT_BYTES)
 *
 * Calling it at 1 kHz: keep an integer tick counter started at the first sample of the manoeuvre and
 * compute t from it (do not accumulate t += 0.001, which drifts), e.g. in the 1 ms timer interrupt:
 *
 *     static unsigned long tick = 0;
 *     {r} x[{P}_N_STATES], u[{P}_N_INPUTS];
 *     read_sensors(x);                             (order and units as listed above)
 *     {p}_step(({r})tick * ({r})0.001, x, u);
 *     write_actuator(u);
 *     ++tick;
 *
 * The cost per call is constant (O(n m) work, independent of the table length), so the worst case
 * equals the typical case. The control rate need not equal the table rate: any t is interpolated.
 * After T the controller keeps stabilising the end state with K(T). Compile with -std=c99 -O2 and
 * link -lm; with -ffp-contract=off double precision reproduces the design-side arithmetic to rounding
 * (only the summation order of K e may differ).
 */
#ifndef {P}_CONTROLLER_H
#define {P}_CONTROLLER_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {{
#endif

/** Floating-point type of the tables and of the arithmetic. */
typedef {c.ctype} {r};

#define {P}_PRECISION_{c.ctype.upper()} 1
#define {P}_N_ROWS {c.N}
#define {P}_N_STATES {c.n}
#define {P}_N_INPUTS {c.m}
/** First time of the grid (s). */
#define {P}_T0 ({lit(c.t0)})
/** Spacing of the grid (s). */
#define {P}_DT ({lit(c.dt)})
/** Horizon T, the last time of the grid (s). */
#define {P}_HORIZON ({lit(c.horizon)})
#define {P}_FEEDBACK {1 if c.feedback else 0}
#define {P}_HAS_U_MIN {1 if c.has_min else 0}
#define {P}_HAS_U_MAX {1 if c.has_max else 0}
/** Bytes of constant tables in {p}_controller.c. */
#define {P}_FOOTPRINT_BYTES {c.footprint}

/* Indices into x and u. */
{idx_states}
{idx_inputs}

/**
 * The command u at time t (s) for the measured state x.
 *
 * @param t  time since the start of the manoeuvre (s); any value, NaN counts as before the grid
 * @param x  measured state, {P}_N_STATES values in the order above
 * @param u  output, {P}_N_INPUTS values (may not alias x)
 */
void {p}_step({r} t, const {r} x[{P}_N_STATES], {r} u[{P}_N_INPUTS]);

/** Bytes of constant tables (equals {P}_FOOTPRINT_BYTES; computed with sizeof). */
size_t {p}_footprint_bytes(void);
{_object_header(c)}
#ifdef __cplusplus
}}
#endif

#endif /* {P}_CONTROLLER_H */
"""


def _object_header(c: _Context) -> str:
    """The controller object's part of the header: sizes, the struct and its functions."""
    p, P, r = c.prefix, c.P, f"{c.prefix}_real"
    est = c.estimator
    lit = lambda v: _literal(v, c.ctype)  # noqa: E731
    if est is None:
        what = f" * in: the measured state, {P}_N_STATES values in the order of x above.\n"
        idx = ""
        est_macros = f"#define {P}_ESTIMATOR_NONE 1\n"
    else:
        names = ", ".join(_c_name(s) for s in est.readings)
        what = (
            f" * in: the encoder readings of {names} ({P}_N_READINGS values: absolute positions, as the apparatus's encoders give\n"
            f" *     them{', a joint angle as the sum of the readings below it' if est.n_readings > 1 else ''})"
            + (f", then the drive's states {', '.join(_c_name(s) for s in est.drive_states)} ({P}_N_DRIVE values)" if est.n_drive else "")
            + f";\n *     the {_comment_text(est.name)} estimator gives the state (xhat) the law uses.\n"
        )
        idx = "\n".join(f"#define {P}_READING_{_macro_suffix(s)} {j}" for j, s in enumerate(est.readings))
        idx += "".join(f"\n#define {P}_DRIVE_{_macro_suffix(s)} {est.n_readings + j}" for j, s in enumerate(est.drive_states))
        idx = "/* Indices into in. */\n" + idx + "\n"
        est_macros = (
            f"#define {P}_ESTIMATOR_{_macro_suffix(est.name)} 1\n#define {P}_N_READINGS {est.n_readings}\n#define {P}_N_DRIVE {est.n_drive}\n"
        )
    memory = max(1, est.memory_size if est is not None else 1)
    du = lit(c.du_max) if c.du_max is not None else lit(0.0)
    return f"""
/* ---------------------------------------------------------------- the controller object (for the rig)
 * {p}_controller_step(c, t, in, u, xhat) once per period of {P}_PERIOD s:
{what} * The command is the law's, saturated to c->u_min, c->u_max (set with {p}_controller_set_limits; default
 * the bounds above, +-INFINITY where there are none) and rate limited to |u_k - u_(k-1)| <= c->du_max * {P}_PERIOD
 * (du_max <= 0: no rate limit; default {du}); u_(-1) = 0. xhat (may be NULL) receives the state the law used.
 * {p}_controller_init(c) first, and again to restart a manoeuvre.
 */
#define {P}_PERIOD ({lit(c.period)})
#define {P}_N_IN {c.n_in}
#define {P}_MEMORY {memory}
{est_macros}{idx}
typedef struct {{
    {r} u_min[{P}_N_INPUTS];
    {r} u_max[{P}_N_INPUTS];
    {r} du_max;
    {r} u_last[{P}_N_INPUTS];
    {r} memory[{P}_MEMORY];
    int started;
}} {p}_controller;

void {p}_controller_init({p}_controller *c);
void {p}_controller_set_limits({p}_controller *c, const {r} u_min[{P}_N_INPUTS], const {r} u_max[{P}_N_INPUTS], {r} du_max);
void {p}_controller_step({p}_controller *c, {r} t, const {r} in[{P}_N_IN], {r} u[{P}_N_INPUTS], {r} xhat[{P}_N_STATES]);
/** sizeof({p}_controller), for callers that allocate it. */
size_t {p}_controller_size(void);
"""


def _source_text(c: _Context, ctrl: TwoDofController) -> str:
    p, P, r, ct = c.prefix, c.P, f"{c.prefix}_real", c.ctype
    ceil = "ceil" if ct == "double" else "ceilf"
    zero, one = _literal(0.0, ct), _literal(1.0, ct)
    parts: list[str] = [
        f"/* {p}_controller.c -- tables and step function; see {p}_controller.h. Generated by swingup; do not edit. */",
        f'#include "{p}_controller.h"',
        "",
        "#include <math.h>",
        "#include <stddef.h>",
        "",
        f"/* x_ref[k][j]: reference state j at t_k; {c.sizes['x_ref']} bytes. */",
        _array_2d(f"{p}_x_ref", r, ct, ctrl.x_ref, f"[{P}_N_ROWS][{P}_N_STATES]"),
        "",
        f"/* u_ref[k][i]: feed-forward input i at t_k; {c.sizes['u_ref']} bytes. */",
        _array_2d(f"{p}_u_ref", r, ct, ctrl.u_ref, f"[{P}_N_ROWS][{P}_N_INPUTS]"),
        "",
    ]
    if c.feedback:
        parts += [
            f"/* K[k][i][j]: gain from state error j to input i at t_k; {c.sizes['K']} bytes. */",
            _array_3d(f"{p}_K", r, ct, ctrl.K, f"[{P}_N_ROWS][{P}_N_INPUTS][{P}_N_STATES]"),
            "",
        ]
    if c.has_min:
        parts += [f"static const {r} {p}_u_min[{P}_N_INPUTS] = {_row(ctrl.u_min, ct)};", ""]  # type: ignore[arg-type]
    if c.has_max:
        parts += [f"static const {r} {p}_u_max[{P}_N_INPUTS] = {_row(ctrl.u_max, ct)};", ""]  # type: ignore[arg-type]
    est = c.estimator
    if est is not None:
        parts += [
            f"/* The estimator's memory at the first sample: init[k][0] + sum_j init[k][1 + j] in[j] ({est.memory_size} x"
            f" (1 + {est.n_readings} + {est.n_drive})); {c.sizes['init']} bytes. */",
            _array_2d(f"{p}_init", r, ct, np.hstack([est.init_constant[:, None], est.init_readings, est.init_drive]),
                      f"[{P}_MEMORY][1 + {P}_N_IN]"),
            "",
        ]
    sizeof_terms = " + ".join(
        f"sizeof({p}_{k})" for k in (["x_ref", "u_ref"] + (["K"] if c.feedback else []) + (["u_min"] if c.has_min else [])
                                     + (["u_max"] if c.has_max else []) + (["init"] if est is not None else []))
    )
    parts += [f"size_t {p}_footprint_bytes(void)", "{", f"    return {sizeof_terms};", "}", ""]

    def law(interp: bool, lo: Any = None, hi: Any = None, bounds: bool = False) -> list[str]:
        """The law of :mod:`swingup.control.law`, rendered on the row ``i`` (or between ``i`` and ``i + 1``);
        ``bounds``: with the bounds ``lo``, ``hi`` (C names) instead of the module's."""

        def tab(name: str, idx: str) -> str:
            return f"(v * {p}_{name}[i]{idx} + w * {p}_{name}[i + 1]{idx})" if interp else f"{p}_{name}[i]{idx}"

        lines = render_c(
            ctrl.n_states,
            ctrl.n_inputs,
            [bool(a) for a in c.angle_mask],
            x=lambda j: f"x[{j}]",
            x_ref=lambda j: tab("x_ref", f"[{j}]"),
            u_ref=lambda k: tab("u_ref", f"[{k}]"),
            K=lambda k, j: tab("K", f"[{k}][{j}]"),
            e=lambda j: f"e[{j}]",
            out=lambda k: f"out[{k}]",
            u_min=(lambda k: f"{lo}[{k}]") if bounds else ((lambda k: f"{p}_u_min[{k}]") if c.has_min else None),
            u_max=(lambda k: f"{hi}[{k}]") if bounds else ((lambda k: f"{p}_u_max[{k}]") if c.has_max else None),
            feedback=c.feedback,
            literal=lambda v: _literal(v, ct),
            ceil=ceil,
        )
        return [f"        {ln}" for ln in lines]

    def body(lo: Any = None, hi: Any = None, bounds: bool = False) -> list[str]:
        decl = ["    size_t i;", "    (void)x; /* feed-forward only: the state is not used */"]
        if c.feedback:
            decl = ["    size_t i;", f"    {r} e[{P}_N_STATES];"]
        return [
            f"    const {r} s = (t - {P}_T0) / {P}_DT;",
            f"    {r} w;",
            *decl,
            "",
            "    /* Row and weight: first row before the grid (and for NaN), last row at and after T. */",
            f"    if (!(s > {zero})) {{",
            "        i = 0;",
            f"        w = {zero};",
            f"    }} else if (s >= ({r})({P}_N_ROWS - 1)) {{",
            f"        i = {P}_N_ROWS - 1;",
            f"        w = {zero};",
            "    } else {",
            "        i = (size_t)s;",
            f"        w = s - ({r})i;",
            "    }",
            "",
            "    /* The law (swingup.control.law): e = x - x_ref, angle errors wrapped to (-pi, pi] by",
            "       e - 2 pi ceil((e - pi) / (2 pi)); out = u_ref + K e summed from the first state; bounds. */",
            f"    if (w == {zero}) {{",
            *law(False, lo, hi, bounds),
            "    } else {",
            f"        const {r} v = {one} - w;",
            *law(True, lo, hi, bounds),
            "    }",
        ]

    parts += [
        f"void {p}_step({r} t, const {r} x[{P}_N_STATES], {r} u[{P}_N_INPUTS])",
        "{",
        f"    {r} out[{P}_N_INPUTS];",
        "    size_t k;",
        *body(),
        f"    for (k = 0; k < {P}_N_INPUTS; ++k) {{",
        "        u[k] = out[k];",
        "    }",
        "}",
        "",
        *_object_source(c, body),
    ]
    return "\n".join(parts)


def _object_source(c: _Context, body: Callable[..., list[str]]) -> list[str]:
    """The controller object: the law with its bounds, the rate limit, the estimator (module notes)."""
    p, P, r, ct = c.prefix, c.P, f"{c.prefix}_real", c.ctype
    est = c.estimator
    zero = _literal(0.0, ct)
    lo_default = [_literal(v, ct) for v in c.u_min] if c.u_min is not None else ["-INFINITY"] * c.m
    hi_default = [_literal(v, ct) for v in c.u_max] if c.u_max is not None else ["INFINITY"] * c.m
    du = _literal(c.du_max, ct) if c.du_max is not None else zero
    out: list[str] = []
    if est is not None:
        out += [f'#include "{p}_estimator.h"', ""]
    out += [
        f"static void {p}_law({r} t, const {r} x[{P}_N_STATES], const {r} lo[{P}_N_INPUTS], const {r} hi[{P}_N_INPUTS], {r} out[{P}_N_INPUTS])",
        "{",
        *body("lo", "hi", True),
        "}",
        "",
        f"size_t {p}_controller_size(void)",
        "{",
        f"    return sizeof({p}_controller);",
        "}",
        "",
        f"void {p}_controller_init({p}_controller *c)",
        "{",
        f"    static const {r} lo[{P}_N_INPUTS] = {{{', '.join(lo_default)}}};",
        f"    static const {r} hi[{P}_N_INPUTS] = {{{', '.join(hi_default)}}};",
        "    size_t k;",
        f"    for (k = 0; k < {P}_N_INPUTS; ++k) {{",
        "        c->u_min[k] = lo[k];",
        "        c->u_max[k] = hi[k];",
        f"        c->u_last[k] = {zero};",
        "    }",
        f"    for (k = 0; k < {P}_MEMORY; ++k) {{",
        f"        c->memory[k] = {zero};",
        "    }",
        f"    c->du_max = {du};",
        "    c->started = 0;",
        "}",
        "",
        f"void {p}_controller_set_limits({p}_controller *c, const {r} u_min[{P}_N_INPUTS], const {r} u_max[{P}_N_INPUTS], {r} du_max)",
        "{",
        "    size_t k;",
        f"    for (k = 0; k < {P}_N_INPUTS; ++k) {{",
        "        c->u_min[k] = u_min[k];",
        "        c->u_max[k] = u_max[k];",
        "    }",
        "    c->du_max = du_max;",
        "}",
        "",
        f"void {p}_controller_step({p}_controller *c, {r} t, const {r} in[{P}_N_IN], {r} u[{P}_N_INPUTS], {r} xhat[{P}_N_STATES])",
        "{",
        f"    {r} x[{P}_N_STATES];",
        f"    {r} out[{P}_N_INPUTS];",
        "    size_t k;",
    ]
    if est is None:
        out += [f"    for (k = 0; k < {P}_N_STATES; ++k) {{", "        x[k] = in[k];", "    }"]
    else:
        fu, fc = est.update, est.command
        sz = {
            "arg": max(fu.sz_arg(), fc.sz_arg()), "res": max(fu.sz_res(), fc.sz_res()),
            "iw": max(1, fu.sz_iw(), fc.sz_iw()), "w": max(1, fu.sz_w(), fc.sz_w()),
        }
        out += [
            f"    {r} mid[{P}_MEMORY];",
            f"    const {r} *arg[{sz['arg']}];",
            f"    {r} *res[{sz['res']}];",
            f"    long int iw[{sz['iw']}];",
            f"    {r} w[{sz['w']}];",
            "    if (!c->started) {",
            "        size_t j;",
            f"        for (k = 0; k < {P}_MEMORY; ++k) {{",
            f"            {r} m = {p}_init[k][0];",
            f"            for (j = 0; j < {P}_N_IN; ++j) {{",
            f"                m += {p}_init[k][1 + j] * in[j];",
            "            }",
            "            c->memory[k] = m;",
            "        }",
            "    }",
            "    /* the estimate from the readings (the apparatus's estimator, generated by CasADi) */",
            "    arg[0] = c->memory;",
            "    arg[1] = in;",
            "    res[0] = x;",
            "    res[1] = mid;",
            f"    {p}_est_update(arg, res, iw, w, 0);",
        ]
        if est.n_drive and c.n > est.n_states:
            out += [f"    for (k = 0; k < {P}_N_DRIVE; ++k) {{", f"        x[{est.n_states} + k] = in[{P}_N_READINGS + k];", "    }"]
    out += [
        f"    {p}_law(t, x, c->u_min, c->u_max, out);",
        f"    if (c->du_max > {zero}) {{  /* the rate limit (swingup.control.law.rate_limit) */",
        f"        const {r} step = c->du_max * {P}_PERIOD;",
        *[f"        {ln}" for ln in render_c_rate_limit(c.m, u=lambda k: f"out[{k}]", last=lambda k: f"c->u_last[{k}]", step="step",
                                                        literal=lambda v: _literal(v, ct))],
        "    }",
        f"    for (k = 0; k < {P}_N_INPUTS; ++k) {{",
        "        u[k] = out[k];",
        "        c->u_last[k] = out[k];",
        "    }",
    ]
    if est is not None:
        out += [
            "    /* the estimator told the command it gave (a model-based one predicts with it) */",
            "    arg[0] = mid;",
            "    arg[1] = out;",
            f"    arg[2] = in + {P}_N_READINGS;",
            "    res[0] = c->memory;",
            f"    {p}_est_command(arg, res, iw, w, 0);",
        ]
    out += [
        "    if (xhat != NULL) {",
        f"        for (k = 0; k < {P}_N_STATES; ++k) {{",
        "            xhat[k] = x[k];",
        "        }",
        "    }",
        "    c->started = 1;",
        "}",
        "",
    ]
    return out


# ---------------------------------------------------------------------------------------------- build
def _driver_text(module: CModule) -> str:
    p, r = module.prefix, f"{module.prefix}_real"
    P = p.upper()
    return f"""/* Batch driver for {p}_controller (tests and benchmarks). */
#include "{p}_controller.h"

void {p}_step_many(size_t count, const {r} *t, const {r} *x, {r} *u)
{{
    size_t k;
    for (k = 0; k < count; ++k) {{
        {p}_step(t[k], x + k * {P}_N_STATES, u + k * {P}_N_INPUTS);
    }}
}}
"""


BASE_FLAGS: tuple[str, ...] = ("-O2", "-std=c99", "-ffp-contract=off")


def compile_shared(
    module: CModule,
    workdir: str | os.PathLike[str],
    *,
    extra_flags: Sequence[str] = (),
    compiler: Sequence[str] | None = None,
) -> Path:
    """Compile the module plus a batch driver into a shared library.

    The library exports ``<prefix>_step``, ``<prefix>_footprint_bytes`` and
    ``<prefix>_step_many(size_t count, const real *t, const real *x, real *u)`` (``x`` and ``u`` row-major,
    ``count`` rows), compiled with ``-O2 -std=c99 -ffp-contract=off -fPIC -shared ... -lm``.

    Parameters
    ----------
    module : CModule
        The generated module.
    workdir : path-like
        Folder for the driver and the library (created if needed).
    extra_flags : sequence of str
        More compiler flags (e.g. ``("-Wall", "-Wextra", "-pedantic", "-Werror")``).
    compiler : sequence of str, optional
        The compiler command (default :func:`find_c_compiler`).

    Returns
    -------
    Path
        The shared library ``lib<prefix>_controller.so`` (``.dylib`` on macOS, ``.dll`` on Windows).

    Raises
    ------
    CCompilerNotFoundError
        No C compiler was found (set ``$CC`` or install ``cc``/``gcc``/``clang``).
    CCompilerError
        The compiler failed (the message holds the command and its output), or did not finish within
        ``$SWINGUP_COMPILE_TIMEOUT`` seconds (default 120; it is then killed).
    """
    cmd0 = list(compiler) if compiler is not None else find_c_compiler()
    if not cmd0:
        raise CCompilerNotFoundError("no C compiler found: set $CC or install cc, gcc or clang")
    work = ensure_dir(workdir)
    driver = atomic_write_text(work / f"{module.prefix}_driver.c", _driver_text(module))
    ext = {"darwin": ".dylib", "win32": ".dll"}.get(sys.platform, ".so")
    lib = work / f"lib{module.prefix}_controller{ext}"
    # built under a temporary name and renamed: a reader never loads a half-written library
    fd, tmp_name = tempfile.mkstemp(prefix=f".{lib.name}.", suffix=".tmp", dir=work)
    os.close(fd)
    tmp = Path(tmp_name)
    cmd = [
        *cmd0,
        *BASE_FLAGS,
        "-fPIC",
        "-shared",
        *extra_flags,
        "-I",
        str(module.header.parent),
        "-o",
        str(tmp),
        str(module.source),
        *map(str, module.extra_sources),
        str(driver),
        "-lm",
    ]
    limit = compile_timeout()
    try:
        try:
            proc = run_compiler(cmd, timeout=limit)
        except subprocess.TimeoutExpired:
            raise CCompilerError(
                f"the C compiler {cmd0[0]!r} did not finish within {limit:g} s (raise SWINGUP_COMPILE_TIMEOUT, or set CC to a working compiler)"
            ) from None
        except OSError as exc:
            raise CCompilerNotFoundError(f"could not run the C compiler {cmd0[0]!r}: {exc}") from exc
        if proc.returncode != 0:
            raise CCompilerError(f"compilation failed ({shlex.join(cmd).replace(str(tmp), str(lib))}):\n{proc.stderr.strip()}")
        if tmp.stat().st_size == 0:
            raise CCompilerError(f"the C compiler {cmd0[0]!r} reported success but wrote no library (set CC to a working compiler)")
        os.chmod(tmp, 0o755 & ~current_umask())
        os.replace(tmp, lib)
    finally:
        tmp.unlink(missing_ok=True)
    return lib


class SharedController:
    """A compiled C controller loaded with :mod:`ctypes`, callable like a ``TwoDofController``.

    Parameters
    ----------
    lib_path : path-like
        The library from :func:`compile_shared`.
    module : CModule
        The module it was built from (prefix, sizes, precision).
    """

    def __init__(self, lib_path: str | os.PathLike[str], module: CModule) -> None:
        self.module = module
        self._lib = ctypes.CDLL(str(Path(lib_path).resolve()))
        self._ctype = ctypes.c_double if module.precision == "double" else ctypes.c_float
        self._dtype = np.float64 if module.precision == "double" else np.float32
        ptr = ctypes.POINTER(self._ctype)
        p = module.prefix
        self._step = getattr(self._lib, f"{p}_step")
        self._step.argtypes = [self._ctype, ptr, ptr]
        self._step.restype = None
        self._many = getattr(self._lib, f"{p}_step_many")
        self._many.argtypes = [ctypes.c_size_t, ptr, ptr, ptr]
        self._many.restype = None
        fp = getattr(self._lib, f"{p}_footprint_bytes")
        fp.argtypes = []
        fp.restype = ctypes.c_size_t
        self._fp = fp

    @property
    def footprint_bytes(self) -> int:
        """Table bytes as computed by the C compiler (``sizeof``)."""
        return int(self._fp())

    def run_object(
        self,
        t: np.ndarray,
        inputs: np.ndarray,
        *,
        u_min: Any = None,
        u_max: Any = None,
        du_max: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The controller object (``<prefix>_controller``) over a sequence: initialised, limits set when
        given, then one ``_step`` per row. ``t`` (M,), ``inputs`` (M, n_in) -> ``u`` (M, m), ``xhat`` (M, n)."""
        p, mod = self.module.prefix, self.module
        ptr = ctypes.POINTER(self._ctype)
        size = getattr(self._lib, f"{p}_controller_size")
        size.restype = ctypes.c_size_t
        obj = ctypes.create_string_buffer(int(size()))
        init = getattr(self._lib, f"{p}_controller_init")
        init.argtypes = [ctypes.c_void_p]
        init(obj)
        if u_min is not None or u_max is not None or du_max is not None:
            lo = np.ascontiguousarray(np.broadcast_to(np.asarray(-np.inf if u_min is None else u_min, dtype=self._dtype), (mod.n_inputs,)))
            hi = np.ascontiguousarray(np.broadcast_to(np.asarray(np.inf if u_max is None else u_max, dtype=self._dtype), (mod.n_inputs,)))
            limits = getattr(self._lib, f"{p}_controller_set_limits")
            limits.argtypes = [ctypes.c_void_p, ptr, ptr, self._ctype]
            limits(obj, self._ptr(lo), self._ptr(hi), self._ctype(0.0 if du_max is None else du_max))
        step = getattr(self._lib, f"{p}_controller_step")
        step.argtypes = [ctypes.c_void_p, self._ctype, ptr, ptr, ptr]
        ta = np.asarray(t, dtype=float).reshape(-1)
        X = np.ascontiguousarray(np.asarray(inputs, dtype=self._dtype))
        if X.shape != (ta.size, mod.n_in):
            raise ShapeError(f"inputs must have shape ({ta.size}, {mod.n_in}), got {X.shape}")
        U = np.zeros((ta.size, mod.n_inputs), dtype=self._dtype)
        XH = np.zeros((ta.size, mod.n_states), dtype=self._dtype)
        for k in range(ta.size):
            step(obj, self._ctype(ta[k]), self._ptr(X[k]), self._ptr(U[k]), self._ptr(XH[k]))
        return U.astype(float), XH.astype(float)

    def _ptr(self, a: np.ndarray) -> Any:
        return a.ctypes.data_as(ctypes.POINTER(self._ctype))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The command ``u`` (shape (m,)) of the C step function."""
        xa = np.ascontiguousarray(np.asarray(x, dtype=self._dtype).reshape(-1))
        if xa.shape != (self.module.n_states,):
            raise ShapeError(f"x must have shape ({self.module.n_states},), got {np.shape(x)}")
        u = np.zeros(self.module.n_inputs, dtype=self._dtype)
        self._step(self._ctype(t), self._ptr(xa), self._ptr(u))
        return u.astype(float)

    def step_many(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Commands for many ``(t, x)`` pairs in one C loop: ``t`` (M,), ``x`` (M, n) -> ``u`` (M, m)."""
        ta = np.ascontiguousarray(np.asarray(t, dtype=self._dtype).reshape(-1))
        xa = np.ascontiguousarray(np.asarray(x, dtype=self._dtype))
        if xa.shape != (ta.size, self.module.n_states):
            raise ShapeError(f"x must have shape ({ta.size}, {self.module.n_states}), got {xa.shape}")
        u = np.zeros((ta.size, self.module.n_inputs), dtype=self._dtype)
        self._many(ctypes.c_size_t(ta.size), self._ptr(ta), self._ptr(xa), self._ptr(u))
        return u.astype(float)


def load_shared(lib_path: str | os.PathLike[str], module: CModule) -> SharedController:
    """Load a library built by :func:`compile_shared` as a :class:`SharedController`."""
    return SharedController(lib_path, module)
