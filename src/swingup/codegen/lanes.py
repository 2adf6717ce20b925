"""Compiled step loops over lanes: several independent runs of one step function per call (internal).

:class:`~swingup.codegen.steploop.StepLoop` runs one sequence of steps per call. A Monte Carlo batch
runs the same step function many times on different numbers; here ``W`` runs (the *lanes* of a
group) advance together, every value of the step being a vector of ``W`` doubles (GCC's vector
extension: ``W`` = 8 with AVX-512, 4 with AVX2, 2 on any other machine, where the compiler lowers the
vectors to its SSE2 or scalar code). The C is generated from the step function's own operations
(an SX function's algorithm), one vector operation for each of them, in the same order; every
operation is the IEEE operation of the one-run code (``+ - * /`` and the comparisons lane by
lane, the C library's ``sin``, ``exp`` ... called on every lane, no contraction to fused
multiply-adds), so every lane's numbers are those of the one-run loop to the last bit. Three
rewrites keep those numbers and save work: the ``sin`` and ``cos`` of one value are computed in one
loop over the lanes (where the C library has ``sincos`` the compiler calls it, as it does in the
one-run code); a division by a constant power of two is the multiplication by its reciprocal (the
same rounding of the same exact value); ``fmin`` / ``fmax`` of two ordered unequal values (the only
result any library can give) is a compare and a select, a tie or a NaN going to the library.

The outputs and the recorded states are written step by step with the lanes of a value side by side
(whole vectors, no strided stores); :meth:`LaneLoop.__call__` returns them as ``(L, steps, size)``
views of those arrays, and can keep the largest magnitude of each of them as the loop runs.

Layout: input 0 / output 0 is the carried state; every other input is *shared* (the same for all
lanes: ``(size,)`` or per step ``(n_steps, size)``) or *per lane* (``(L, size)`` or
``(L, n_steps, size)``), as the caller says. Outputs and the recorded states come back per lane,
``(L, n_steps, size)``. Without a C compiler (or ``SWINGUP_NO_COMPILE=1``), or for a function that is
not an SX function of dense inputs and outputs and the supported operations, no lane loop is built
(:attr:`LaneLoop.compiled` is false) and the caller runs one run at a time.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import math
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ShapeError
from .cache import load_library
from .compiler import arch_flags

log = logging.getLogger(__name__)

ISAS: dict[str, tuple[int, str]] = {
    "avx512": (8, "avx512f"),
    "avx2": (4, "avx2"),
    "portable": (2, ""),
}
"""The instruction sets of a lane loop: name -> (lanes of a group, the compiler's target)."""

_BINARY = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
# the C library's functions, called on every lane as the one-run code calls them
_UNARY_CALL = {
    getattr(ca, f"OP_{name.upper()}"): name
    for name in (
        "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
        "exp", "log", "sqrt", "floor", "ceil", "erf", "log1p", "expm1",
    )
    if hasattr(ca, f"OP_{name.upper()}")
}
_BINARY_CALL = {
    getattr(ca, f"OP_{name.upper()}"): name
    for name in ("fmin", "fmax", "pow", "atan2", "fmod", "copysign", "hypot")
    if hasattr(ca, f"OP_{name.upper()}")
}
_BINARY_CALL[ca.OP_CONSTPOW] = "pow"
_MINMAX_OP = {"fmin": "<", "fmax": ">"}


def lanes_exact() -> bool:
    """Whether lanes give the one-run numbers on this machine: on x86-64, where the compiled code has
    no fused multiply-adds (SSE2 has none; with AVX the flags forbid contracting), so both round every
    operation alone. Elsewhere (e.g. AArch64, where the compiler may contract ``a * b + c`` in one
    code and not in the other) a batch runs one run at a time.
    """
    return platform.machine().lower() in ("x86_64", "amd64")


def cpu_isa() -> str:
    """The widest lane instruction set of this machine (:data:`ISAS`), found from the CPU's flags.

    Vector targets are used only where the compile flags forbid contracting to fused multiply-adds
    (:func:`~swingup.codegen.compiler.arch_flags`), so the lanes round as the one-run code does.
    """
    if "-ffp-contract=off" not in arch_flags() or not lanes_exact():
        return "portable"
    try:
        info = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return "portable"
    for line in info.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            if "avx512f" in flags:
                return "avx512"
            if "avx2" in flags:
                return "avx2"
            break
    return "portable"


def _const(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(float(v))


_PRELUDE = r"""
#include <math.h>
#include <string.h>
typedef long long sw_int;
#define SW_W %(w)d
#define SW_T %(target)s
typedef double swv __attribute__((vector_size(SW_W * 8)));
typedef long long swi __attribute__((vector_size(SW_W * 8)));
static inline SW_T swv sw_b(double x) { swv r; int i; for (i = 0; i < SW_W; ++i) r[i] = x; return r; }
static inline SW_T swv sw_t(swi m) { return (swv) (m & (swi) sw_b(1.0)); }
static inline SW_T swv sw_nz(swv c, swv x) { return (swv) ((swi) (c != sw_b(0.0)) & (swi) x); }
static inline SW_T swv sw_fabs(swv x) { swi m; int i; for (i = 0; i < SW_W; ++i) m[i] = 0x7fffffffffffffffLL; return (swv) ((swi) x & m); }
static inline SW_T swv sw_sign(swv x) {
  swv r; int i;
  for (i = 0; i < SW_W; ++i) r[i] = x[i] < 0 ? -1 : x[i] > 0 ? 1 : x[i];
  return r;
}
static inline SW_T swv sw_ld(const double* p, sw_int ls) {
  swv r; int i;
  if (ls == 0) return sw_b(*p);
  if (ls == 1) { memcpy(&r, p, sizeof r); return r; }
  for (i = 0; i < SW_W; ++i) r[i] = p[i * ls];
  return r;
}
static inline SW_T void sw_st(double* p, swv v) { memcpy(p, &v, sizeof v); }
/* the largest magnitude so far: NaN once a value was NaN */
static inline SW_T swv sw_peak(swv m, swv v) {
  swv a = sw_fabs(v);
  swi up = ~((swi) (a <= m)) & (swi) (m == m);
  return (swv) ((up & (swi) a) | (~up & (swi) m));
}
"""

_CALL1 = "static inline SW_T swv sw_%(f)s(swv x) { swv r; int i; for (i = 0; i < SW_W; ++i) r[i] = %(f)s(x[i]); return r; }\n"
_SINCOS = (
    "static inline SW_T void sw_sincos(swv x, swv* s, swv* c) {\n"
    "  swv a, b; int i;\n"
    "  for (i = 0; i < SW_W; ++i) { a[i] = sin(x[i]); b[i] = cos(x[i]); }\n"
    "  *s = a; *c = b;\n"
    "}\n"
)
# fmin / fmax: of two ordered unequal values every C library returns the smaller / the larger, so
# those lanes are a compare and a select; a tie or a NaN goes to the library, lane by lane
_MINMAX = r"""
static inline SW_T swv sw_%(f)s(swv x, swv y) {
  swi pick = x %(op)s y, tie = ~(pick | (y %(op)s x));
  swv r = (swv) ((pick & (swi) x) | (~pick & (swi) y));
  int i, any = 0;
  for (i = 0; i < SW_W; ++i) any |= tie[i] != 0;
  if (any)
    for (i = 0; i < SW_W; ++i)
      if (tie[i]) r[i] = %(f)s(x[i], y[i]);
  return r;
}
"""
_CALL2 = "static inline SW_T swv sw_%(f)s(swv x, swv y) { swv r; int i; for (i = 0; i < SW_W; ++i) r[i] = %(f)s(x[i], y[i]); return r; }\n"

_DRIVER = r"""
SW_T int %(prefix)s_lanes(sw_int n_steps, sw_int g0, sw_int g1, sw_int n_in, sw_int n_out,
                           const double** base_in, const sw_int* in_step, const sw_int* in_elem, const sw_int* in_lane,
                           double** base_out, sw_int n_rec, const sw_int* rec_index, double* rec,
                           double* state, sw_int n_lanes, double* peak) {
  static const sw_int in_size[%(n_in)d] = {%(in_sizes)s}, in_off[%(n_in)d] = {%(in_offs)s};
  static const sw_int out_size[%(n_out)d] = {%(out_sizes)s}, out_off[%(n_out)d] = {%(out_offs)s};
  swv S[%(ss)d + 1], N[%(ss)d + 1], I[%(n_iv)d + 1], Y[%(n_yv)d + 1], PR[%(ss)d + 1], PY[%(n_yv)d + 1];
  sw_int g, k, i, j;
  if (n_in != %(n_in)d || n_out != %(n_out)d) return 2;
  for (g = g0; g < g1; ++g) {
    sw_int lane0 = g * SW_W;
    for (j = 0; j < %(ss)d; ++j) PR[j] = sw_b(0.);
    for (j = 0; j < %(n_yv)d; ++j) PY[j] = sw_b(0.);
    for (j = 0; j < %(ss)d; ++j) S[j] = sw_ld(state + j * n_lanes + lane0, 1);
    for (i = 1; i < %(n_in)d; ++i)  /* the constant inputs, once */
      if (in_step[i] == 0)
        for (j = 0; j < in_size[i]; ++j) I[in_off[i] + j] = sw_ld(base_in[i] + j * in_elem[i] + lane0 * in_lane[i], in_lane[i]);
    for (k = 0; k < n_steps; ++k) {
      for (i = 1; i < %(n_in)d; ++i)
        if (in_step[i] != 0) {
          const double* p = base_in[i] + k * in_step[i] + lane0 * in_lane[i];
          for (j = 0; j < in_size[i]; ++j) I[in_off[i] + j] = sw_ld(p + j * in_elem[i], in_lane[i]);
        }
      {
%(body)s
      }
      for (j = 0; j < %(ss)d; ++j) S[j] = N[j];
      /* outputs and recorded states step by step, the lanes of a value side by side: whole vectors */
      for (i = 1; i < %(n_out)d; ++i)
        if (base_out[i]) {
          double* p = base_out[i] + k * out_size[i] * n_lanes + lane0;
          for (j = 0; j < out_size[i]; ++j) sw_st(p + j * n_lanes, Y[out_off[i] + j]);
        }
      if (rec) for (j = 0; j < n_rec; ++j) sw_st(rec + (k * n_rec + j) * n_lanes + lane0, S[rec_index[j]]);
      if (peak) {
        for (j = 0; j < n_rec; ++j) PR[j] = sw_peak(PR[j], S[rec_index[j]]);
        for (i = 1; i < %(n_out)d; ++i)
          if (base_out[i])
            for (j = 0; j < out_size[i]; ++j) PY[out_off[i] + j] = sw_peak(PY[out_off[i] + j], Y[out_off[i] + j]);
      }
    }
    for (j = 0; j < %(ss)d; ++j) sw_st(state + j * n_lanes + lane0, S[j]);
    if (peak) {  /* (n_rec + outputs, lanes): the recorded states, then every output by its offset */
      for (j = 0; j < n_rec; ++j) sw_st(peak + j * n_lanes + lane0, PR[j]);
      for (j = 0; j < %(n_yv)d; ++j) sw_st(peak + (n_rec + j) * n_lanes + lane0, PY[j]);
    }
  }
  return 0;
}
"""


def _sincos_pairs(fun: ca.Function) -> set[int]:
    """The instructions ``sin(v)`` whose argument value ``v`` has a ``cos`` too (or the reverse): the
    first of each pair, where both are computed (the C library's ``sincos`` on every lane)."""
    version: dict[int, int] = {}  # work slot -> instruction that wrote its current value
    seen: dict[tuple[int, int], int] = {}  # (value, op) -> first instruction
    first: set[int] = set()
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        if op in (ca.OP_SIN, ca.OP_COS):
            value = version.get(int(fun.instruction_input(k)[0]), -1)
            other = seen.get((value, ca.OP_COS if op == ca.OP_SIN else ca.OP_SIN))
            if other is not None:
                first.add(other)
            seen.setdefault((value, op), k)
        if op != ca.OP_OUTPUT:
            version[int(fun.instruction_output(k)[0])] = k
    return first


def _exact_reciprocal(c: float | None) -> bool:
    """Whether ``x / c`` is ``x * (1 / c)`` for every ``x``, to the last bit: ``c`` a power of two whose
    reciprocal is a normal number (both round the same exact value ``x 2^-k``)."""
    if c is None or not math.isfinite(c) or c == 0.0:
        return False
    mantissa, exp = math.frexp(c)
    return abs(mantissa) == 0.5 and -1022 <= 1 - exp <= 1023  # c = 2^(exp - 1), 1 / c = 2^(1 - exp)


def lane_source(fun: ca.Function, prefix: str, isa: str) -> str | None:
    """The C of the lane loop of an SX step function, or ``None`` for an operation it cannot run in lanes.

    Every operation's result is a new variable (single assignment), so the ``sin`` and ``cos`` of one
    value are found and computed together, lane by lane in one loop (the compiler's ``sincos`` where
    the C library has it, the same numbers as the two calls), and a division by a constant power of
    two is the multiplication by its reciprocal (the same rounding of the same exact value).
    """
    if not fun.is_a("SXFunction"):
        return None
    dense = all(fun.sparsity_in(i).is_dense() for i in range(fun.n_in())) and all(
        fun.sparsity_out(j).is_dense() for j in range(fun.n_out())
    )
    if not dense:
        return None
    width, target = ISAS[isa]
    in_sizes = [int(fun.numel_in(i)) for i in range(fun.n_in())]
    out_sizes = [int(fun.numel_out(j)) for j in range(fun.n_out())]
    in_off = [0, *np.cumsum([0, *in_sizes[1:]])[:-1].tolist()]
    out_off = [0, *np.cumsum([0, *out_sizes[1:]])[:-1].tolist()]
    lines: list[str] = []
    used1: set[str] = set()
    used2: set[str] = set()
    pairs = _sincos_pairs(fun)
    slot: dict[int, str] = {}  # work slot -> the variable holding its current value
    consts: dict[str, float] = {}  # variable -> its value, for the constants
    done: dict[tuple[str, int], str] = {}  # (argument, op) of a pair's second half -> its variable
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        ins = list(fun.instruction_input(k))
        outs = list(fun.instruction_output(k))
        if op == ca.OP_OUTPUT:
            j, nz = outs
            dst = f"N[{nz}]" if j == 0 else f"Y[{out_off[j] + nz}]"
            lines.append(f"{dst} = {slot[ins[0]]};")
            continue
        r = f"v{k}"
        if op == ca.OP_INPUT:
            i, nz = ins
            expr = f"S[{nz}]" if i == 0 else f"I[{in_off[i] + nz}]"
            lines.append(f"swv {r} = {expr};")
            slot[outs[0]] = r
            continue
        a = slot[ins[0]] if ins else ""
        b = slot[ins[1]] if len(ins) > 1 else ""
        if op in (ca.OP_SIN, ca.OP_COS) and (a, op) in done:
            slot[outs[0]] = done.pop((a, op))
            continue
        if k in pairs:
            other = ca.OP_COS if op == ca.OP_SIN else ca.OP_SIN
            mine, theirs = r, f"v{k}_{'c' if op == ca.OP_SIN else 's'}"
            s_var, c_var = (mine, theirs) if op == ca.OP_SIN else (theirs, mine)
            lines.append(f"swv {s_var}, {c_var}; sw_sincos({a}, &{s_var}, &{c_var});")
            done[(a, other)] = theirs
            slot[outs[0]] = r
            continue
        if op == ca.OP_CONST:
            consts[r] = float(fun.instruction_constant(k))
            expr = f"sw_b({_const(consts[r])})"
        elif op == ca.OP_DIV and _exact_reciprocal(consts.get(b)):
            expr = f"{a} * sw_b({_const(1.0 / consts[b])})"
        elif op in _BINARY:
            expr = f"{a} {_BINARY[op]} {b}"
        elif op in _COMPARE:
            expr = f"sw_t({a} {_COMPARE[op]} {b})"
        elif op == ca.OP_ASSIGN:
            expr = a
        elif op == ca.OP_NEG:
            expr = f"-{a}"
        elif op == ca.OP_TWICE:
            expr = f"sw_b(2.) * {a}"
        elif op == ca.OP_SQ:
            expr = f"{a} * {a}"
        elif op == ca.OP_INV:
            expr = f"sw_b(1.) / {a}"
        elif op == ca.OP_NOT:
            expr = f"sw_t({a} == sw_b(0.))"
        elif op == ca.OP_AND:
            expr = f"sw_t(({a} != sw_b(0.)) & ({b} != sw_b(0.)))"
        elif op == ca.OP_OR:
            expr = f"sw_t(({a} != sw_b(0.)) | ({b} != sw_b(0.)))"
        elif op == ca.OP_IF_ELSE_ZERO:
            expr = f"sw_nz({a}, {b})"
        elif op == ca.OP_FABS:
            expr = f"sw_fabs({a})"
        elif op == ca.OP_SIGN:
            expr = f"sw_sign({a})"
        elif op in _UNARY_CALL:
            used1.add(_UNARY_CALL[op])
            expr = f"sw_{_UNARY_CALL[op]}({a})"
        elif op in _BINARY_CALL:
            used2.add(_BINARY_CALL[op])
            expr = f"sw_{_BINARY_CALL[op]}({a}, {b})"
        else:
            log.info("operation %d of %s has no lane form; its runs go one at a time", op, fun.name())
            return None
        lines.append(f"swv {r} = {expr};")
        slot[outs[0]] = r
    body = "\n".join("        " + s for s in lines)
    head = _PRELUDE % {"w": width, "target": f'__attribute__((target("{target}")))' if target else ""}
    head += "".join(_CALL1 % {"f": f} for f in sorted(used1))
    head += "".join(_MINMAX % {"f": f, "op": _MINMAX_OP[f]} if f in _MINMAX_OP else _CALL2 % {"f": f} for f in sorted(used2))
    if pairs:
        head += _SINCOS
    ss = int(fun.numel_in(0))

    def ints(v: Sequence[int]) -> str:
        return ", ".join(str(int(x)) for x in v)

    return head + _DRIVER % {
        "prefix": prefix, "ss": ss, "n_in": fun.n_in(), "n_out": fun.n_out(), "body": body,
        "in_sizes": ints(in_sizes), "in_offs": ints(in_off), "out_sizes": ints(out_sizes), "out_offs": ints(out_off),
        "n_iv": sum(in_sizes[1:]), "n_yv": sum(out_sizes[1:]),
    }


def _declare(dll: ctypes.CDLL, prefix: str) -> Any:
    """Declare a lane loop's entry point."""
    ll, vp = ctypes.c_longlong, ctypes.c_void_p
    pll, pvp = ctypes.POINTER(ctypes.c_longlong), ctypes.POINTER(ctypes.c_void_p)
    fn = getattr(dll, f"{prefix}_lanes")
    fn.restype = ctypes.c_int
    fn.argtypes = [ll, ll, ll, ll, ll, pvp, pll, pll, pll, pvp, ll, pll, vp, vp, ll, vp]
    return fn


class LaneLoop:
    """Run ``L`` independent copies of ``state_{k+1}, out_k = step(state_k, in_k...)`` in lanes.

    Parameters
    ----------
    step : casadi.Function
        An SX function; input 0 / output 0: the carried state. Other inputs shared or per lane,
        constant or per step (decided at call time); other outputs per step.
    isa : str, optional
        A key of :data:`ISAS` (default: :func:`cpu_isa`, the widest this machine runs).

    Attributes
    ----------
    width : int
        Lanes of a group (runs that advance together).
    compiled : bool
        Whether the loop was built; if not, the caller runs the copies one at a time.
    """

    def __init__(self, step: ca.Function, *, isa: str | None = None) -> None:
        self.step = step
        self.isa = cpu_isa() if isa is None else isa
        if self.isa not in ISAS:
            raise ShapeError(f"unknown lane instruction set {self.isa!r}; valid: {', '.join(ISAS)}")
        self.width = ISAS[self.isa][0]
        self.n_in, self.n_out = step.n_in(), step.n_out()
        self.state_size = int(step.numel_in(0))
        self.in_sizes = [int(step.numel_in(i)) for i in range(self.n_in)]
        self.out_sizes = [int(step.numel_out(j)) for j in range(self.n_out)]
        prefix = "swln_" + hashlib.sha1(f"{step.name()}|{self.isa}".encode()).hexdigest()[:8]
        src = lane_source(step, prefix, self.isa)
        dll = None
        if src is not None:
            opt = "-O2" if step.n_instructions() < 20000 else "-O1"
            dll = load_library(src, prefix, opt=opt)
        self._fn = _declare(dll, prefix) if dll is not None else None  # type: ignore[arg-type]

    @property
    def compiled(self) -> bool:
        """Whether the lane loop runs as compiled C."""
        return self._fn is not None

    def __call__(
        self,
        state0: np.ndarray,
        inputs: Sequence[np.ndarray],
        per_lane: Sequence[bool],
        n_steps: int,
        *,
        record: Sequence[int] = (),
        outputs: Sequence[int] = (),
        start: bool = False,
        peaks: dict[int | str, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
        """Run the lanes.

        Parameters
        ----------
        state0 : ndarray (L, state_size)
            The carried state of every lane at step 0.
        inputs : sequence of ndarray
            Inputs ``1 ..``: shared ``(size,)`` or ``(n_steps, size)``; per lane ``(L, size)`` or
            ``(L, n_steps, size)``.
        per_lane : sequence of bool
            For every input, whether it is per lane.
        n_steps : int
        record : sequence of int
            Indices of the carried state to record after every step.
        outputs : sequence of int
            The per-step outputs to keep (indices ``>= 1``).
        start : bool
            Record the state at step 0 too, as the first row of ``recorded``.
        peaks : dict, optional
            Filled with the largest magnitude over the steps (NaN once a value was NaN, 0 without a
            step) of every recorded state, ``peaks["record"]`` ``(L, len(record))``, and of every
            kept output ``j``, ``peaks[j]`` ``(L, size)``: computed in the loop, without a pass over
            the recorded arrays.

        Returns
        -------
        final : ndarray (L, state_size)
        recorded : ndarray (L, n_steps + start, len(record))
        kept : dict of int to ndarray (L, n_steps, size)
            ``recorded`` and ``kept`` are views of arrays laid out step by step, the lanes innermost
            (``(steps, size, L)``, what the compiled loop writes in whole vectors).
        """
        if self._fn is None:
            raise RuntimeError("the lane loop was not built (no C compiler, or an operation without a lane form)")
        if len(inputs) != self.n_in - 1 or len(per_lane) != self.n_in - 1:
            raise ShapeError(f"the step function takes {self.n_in - 1} inputs besides the state, got {len(inputs)}")
        S0 = np.asarray(state0, dtype=float)
        if S0.ndim != 2 or S0.shape[1] != self.state_size:
            raise ShapeError(f"state0 must have shape (L, {self.state_size}), got {S0.shape}")
        n_lanes = S0.shape[0]
        w = self.width
        lp = n_lanes + (-n_lanes % w)

        def soa(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
            """``a`` (L, ...) with the lanes last, padded with copies of lane 0 to whole vectors."""
            out = np.empty((*shape, lp))
            out[..., :n_lanes] = np.moveaxis(a, 0, -1)
            out[..., n_lanes:] = out[..., :1]
            return out

        keep: list[np.ndarray] = []
        steps, elems, lanes = [0], [0], [0]
        for i, (a, lane) in enumerate(zip(inputs, per_lane, strict=True), start=1):
            a = np.asarray(a, dtype=float)
            size = self.in_sizes[i]
            if lane:
                if a.ndim >= 1 and a.shape[0] == n_lanes and a.size == n_lanes * size:
                    keep.append(soa(a.reshape(n_lanes, size), (size,)))
                    steps.append(0)
                elif a.shape == (n_lanes, n_steps, size):
                    keep.append(soa(a, (n_steps, size)))
                    steps.append(size * lp)
                else:
                    raise ShapeError(f"per-lane input {i} must be ({n_lanes}, {size}) or ({n_lanes}, {n_steps}, {size}), got {a.shape}")
                elems.append(lp)
                lanes.append(1)
            else:
                if a.ndim == 2 and a.shape == (n_steps, size):
                    steps.append(size)
                elif a.size == size:
                    steps.append(0)
                else:
                    raise ShapeError(f"shared input {i} must be ({n_steps}, {size}) or ({size},), got {a.shape}")
                elems.append(1)
                lanes.append(0)
                keep.append(np.ascontiguousarray(a).reshape(-1) if steps[-1] == 0 else np.ascontiguousarray(a))
        rec_index = np.asarray(list(record), dtype=np.int64)
        if rec_index.size and (rec_index.min() < 0 or rec_index.max() >= self.state_size):
            raise ShapeError(f"recorded state indices must be within 0 .. {self.state_size - 1}")
        if peaks is not None and rec_index.size > self.state_size:
            raise ShapeError(f"the peaks are kept for at most {self.state_size} recorded states, got {rec_index.size}")
        n_y = sum(self.out_sizes[1:])
        peak = np.zeros((rec_index.size + n_y, lp)) if peaks is not None else None
        state = soa(S0, (self.state_size,))
        rec = np.empty((n_steps + bool(start), rec_index.size, lp))
        if start:
            rec[0] = state[rec_index]
        kept = {}
        for j in outputs:
            if not 1 <= j < self.n_out:
                raise ShapeError(f"output {j} is not a per-step output (1 .. {self.n_out - 1})")
            kept[j] = np.empty((n_steps, self.out_sizes[j], lp))
        if n_steps > 0 and lp > 0:
            c_ll = ctypes.c_longlong
            base_in = (ctypes.c_void_p * self.n_in)(None, *[a.ctypes.data for a in keep])
            base_out = (ctypes.c_void_p * self.n_out)(None, *[kept[j].ctypes.data if j in kept else None for j in range(1, self.n_out)])
            flag = self._fn(
                n_steps, 0, lp // w, self.n_in, self.n_out,
                base_in, (c_ll * self.n_in)(*steps), (c_ll * self.n_in)(*elems), (c_ll * self.n_in)(*lanes),
                base_out, rec_index.size, rec_index.ctypes.data_as(ctypes.POINTER(c_ll)),
                rec[int(bool(start)):].ctypes.data if rec_index.size else None, state.ctypes.data, lp,
                None if peak is None else peak.ctypes.data,
            )
            if flag != 0:
                raise RuntimeError(f"the compiled lane loop failed with code {flag}")

        def lanes_first(a: np.ndarray) -> np.ndarray:
            return np.moveaxis(a[..., :n_lanes], -1, 0)

        if peaks is not None and peak is not None:
            peaks["record"] = lanes_first(peak[: rec_index.size])
            off = rec_index.size
            for j in range(1, self.n_out):
                if j in kept:
                    peaks[j] = lanes_first(peak[off : off + self.out_sizes[j]])
                off += self.out_sizes[j]
        return lanes_first(state).copy(), lanes_first(rec), {j: lanes_first(v) for j, v in kept.items()}
