"""Compiled step loops: a CasADi step function run over many steps in C (internal).

The Riccati sweep and the closed-loop simulations are long sequential loops of a small step
function. Calling a CasADi function once per step from Python costs microseconds per call, and
CasADi's own ``mapaccum`` runs in its virtual machine. Here the step function is generated as C by
CasADi, a short driver loop is added, and the whole is compiled once and kept in the verified cache
(:mod:`swingup.codegen.cache`). Without a C compiler (or with ``SWINGUP_NO_COMPILE=1``) the same loop
runs in CasADi's ``mapaccum``: identical results, slower.

Layout conventions: the step function's input 0 and output 0 are the carried state (a column);
every other input is either per-step (an array of shape ``(n_steps, size)``) or constant (shape
``(size,)``); every other output is per-step. Matrices are flattened column-major, as CasADi does.
A per-step input whose rows are contiguous is read in place whatever its row stride (a reversed or
strided view costs no copy).
"""

from __future__ import annotations

import ctypes
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import Future
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ShapeError
from .cache import compile_in_background, compiler_available, load_library

_DRIVER = r"""
#include <stdlib.h>
#include <string.h>

typedef long long sw_int;

int %(prefix)s_loop(sw_int n_steps, sw_int n_in, sw_int n_out,
                    const double** base_in, const sw_int* in_stride,
                    double** base_out, const sw_int* out_stride,
                    sw_int state_size, double* state, double* states_out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
  double* next;
  sw_int k, i;
  int flag = 0;
  %(fun)s_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  if (sz_arg < n_in) sz_arg = n_in;
  if (sz_res < n_out) sz_res = n_out;
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (size_t) (sz_iw > 0 ? sz_iw : 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (size_t) (sz_w > 0 ? sz_w : 1));
  next = (double*) malloc(sizeof(double) * (size_t) (state_size > 0 ? state_size : 1));
  if (!arg || !res || !iw || !w || !next) { flag = -1; goto done; }
  for (i = 0; i < sz_arg; ++i) arg[i] = 0;
  for (i = 0; i < sz_res; ++i) res[i] = 0;
  for (k = 0; k < n_steps; ++k) {
    arg[0] = state;
    for (i = 1; i < n_in; ++i) arg[i] = base_in[i] + k * in_stride[i];
    res[0] = next;
    for (i = 1; i < n_out; ++i) res[i] = base_out[i] ? base_out[i] + k * out_stride[i] : 0;
    if (%(fun)s(arg, res, iw, w, 0)) { flag = 1; goto done; }
    memcpy(state, next, sizeof(double) * (size_t) state_size);
    if (states_out) memcpy(states_out + k * state_size, next, sizeof(double) * (size_t) state_size);
  }
done:
  free(arg); free(res); free(iw); free(w); free(next);
  return flag;
}
"""


def _prefix(fun: ca.Function) -> str:
    return "swl_" + hashlib.sha1(fun.name().encode()).hexdigest()[:8]


_SOURCES: OrderedDict[int, tuple[ca.Function, str, str]] = OrderedDict()
_SOURCES_KEPT = 32
_sources_lock = threading.Lock()


def _loop_source(fun: ca.Function, prefix: str) -> tuple[str, str]:
    """The C of the step function with its driver loop, and its optimisation flag.

    The last few are kept by function object, so a loop prepared in the background
    (:func:`prepare_loop`) and then built (:class:`StepLoop`) generates its C once."""
    with _sources_lock:
        hit = _SOURCES.get(id(fun))
        if hit is not None and hit[0] is fun:
            return hit[1], hit[2]
    cg = ca.CodeGenerator(f"{prefix}.c", {"with_header": False, "casadi_int": "long long int"})
    cg.add(fun)
    src = cg.dump() + (_DRIVER % {"prefix": prefix, "fun": fun.name()})
    n_instr = fun.n_instructions() if hasattr(fun, "n_instructions") else 0
    opt = "-O2" if n_instr < 20000 else "-O1"
    with _sources_lock:
        _SOURCES[id(fun)] = (fun, src, opt)  # the function is kept with it: its id is not reused meanwhile
        while len(_SOURCES) > _SOURCES_KEPT:
            _SOURCES.popitem(last=False)
    return src, opt


def _build(fun: ca.Function, prefix: str) -> ctypes.CDLL | None:
    """The step function with its driver loop as a loaded library, or ``None`` (the VM runs it)."""
    src, opt = _loop_source(fun, prefix)
    dll = load_library(src, prefix, opt=opt)
    return None if dll is None else _declare(dll, prefix)  # type: ignore[arg-type]


def prepare_loop(step: ca.Function) -> Future[Path | None] | None:
    """Start compiling the :class:`StepLoop` of ``step`` in the background (``None``: no compiler).

    A later ``StepLoop(step)`` finds the library in the compile cache, verified as always (or waits
    for the build that is still running).
    """
    if not compiler_available():
        return None
    prefix = _prefix(step)
    src, opt = _loop_source(step, prefix)
    return compile_in_background(src, prefix, opt=opt)


def _declare(dll: ctypes.CDLL, prefix: str) -> ctypes.CDLL:
    """Declare a compiled loop's entry point."""
    loop = getattr(dll, f"{prefix}_loop")
    loop.restype = ctypes.c_int
    loop.argtypes = [
        ctypes.c_longlong,
        ctypes.c_longlong,
        ctypes.c_longlong,
        ctypes.POINTER(ctypes.c_void_p),
        ctypes.POINTER(ctypes.c_longlong),
        ctypes.POINTER(ctypes.c_void_p),
        ctypes.POINTER(ctypes.c_longlong),
        ctypes.c_longlong,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    return dll


class StepLoop:
    """Run ``state_{k+1}, out_k = step(state_k, in_k...)`` for ``k = 0 .. n_steps - 1``.

    Parameters
    ----------
    step : casadi.Function
        Input 0 / output 0: the carried state (dense column). Other inputs: per-step or constant
        (decided at call time by the array's dimension). Other outputs: per-step.
    compile : bool
        Compile to C when a compiler is available (default); otherwise use CasADi's ``mapaccum``.
    """

    def __init__(self, step: ca.Function, *, compile: bool = True) -> None:
        self.step = step
        self.n_in = step.n_in()
        self.n_out = step.n_out()
        self.state_size = int(step.numel_in(0))
        if int(step.numel_out(0)) != self.state_size:
            raise ShapeError("the step function's first output must have the size of its first input")
        self.in_sizes = [int(step.numel_in(i)) for i in range(self.n_in)]
        self.out_sizes = [int(step.numel_out(j)) for j in range(self.n_out)]
        prefix = _prefix(step)
        self._dll = _build(step, prefix) if compile else None
        self._loop = getattr(self._dll, f"{prefix}_loop") if self._dll is not None else None
        self._vm_cache: dict[int, ca.Function] = {}

    @property
    def compiled(self) -> bool:
        """Whether the loop runs as compiled C."""
        return self._loop is not None

    def __call__(
        self, state0: np.ndarray, inputs: Sequence[np.ndarray], n_steps: int, *, record: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, list[np.ndarray]]:
        """Run the loop.

        Returns
        -------
        final_state : ndarray (state_size,)
        states : ndarray (n_steps, state_size) or None
            The state after each step (``record=True``).
        outputs : list of ndarray (n_steps, size_j)
            Per-step outputs ``1 ..``.
        """
        if len(inputs) != self.n_in - 1:
            raise ShapeError(f"the step function takes {self.n_in - 1} inputs besides the state, got {len(inputs)}")
        state = np.array(state0, dtype=float).reshape(-1).copy()
        if state.size != self.state_size:
            raise ShapeError(f"state of size {self.state_size} expected, got {state.size}")
        arrs: list[np.ndarray] = []
        strides: list[int] = [0]
        item = np.dtype(float).itemsize
        for i, a in enumerate(inputs, start=1):
            a = np.asarray(a, dtype=float)
            size = self.in_sizes[i]
            if a.ndim == 2 and a.shape == (n_steps, size):
                if (
                    self._loop is not None
                    and size > 0
                    and a.flags.aligned
                    and (size == 1 or a.strides[1] == item)
                    and a.strides[0] % item == 0
                ):
                    strides.append(a.strides[0] // item)  # rows read in place: any row stride, also reversed
                else:
                    a = np.ascontiguousarray(a)
                    strides.append(size)
            elif a.size == size:
                a = np.ascontiguousarray(a).reshape(-1)
                strides.append(0)
            else:
                raise ShapeError(f"input {i} of the step must be ({n_steps}, {size}) or ({size},), got {a.shape}")
            arrs.append(a)
        outs = [np.zeros((n_steps, self.out_sizes[j])) for j in range(1, self.n_out)]
        states = np.zeros((n_steps, self.state_size)) if record else None
        if n_steps == 0:
            return state, states, outs
        if self._loop is not None:
            base_in = (ctypes.c_void_p * self.n_in)(None, *[a.ctypes.data for a in arrs])
            in_stride = (ctypes.c_longlong * self.n_in)(*strides)
            base_out = (ctypes.c_void_p * self.n_out)(None, *[o.ctypes.data for o in outs])
            out_stride = (ctypes.c_longlong * self.n_out)(0, *self.out_sizes[1:])
            flag = self._loop(
                n_steps,
                self.n_in,
                self.n_out,
                base_in,
                in_stride,
                base_out,
                out_stride,
                self.state_size,
                state.ctypes.data,
                states.ctypes.data if states is not None else None,
            )
            if flag != 0:
                raise RuntimeError(f"the compiled step loop failed with code {flag}")
            return state, states, outs
        fun = self._vm_cache.get(n_steps)
        if fun is None:
            fun = self.step.mapaccum("loop", n_steps)
            self._vm_cache = {n_steps: fun}
        args = [state]
        for a, s in zip(arrs, strides[1:], strict=True):
            args.append(a.reshape(n_steps, -1).T if s else a)
        res = fun(*args)
        res = res if isinstance(res, (list, tuple)) else [res]
        all_states = np.asarray(res[0]).reshape(self.state_size, n_steps, order="F").T
        outs = [np.asarray(r).reshape(self.out_sizes[j + 1], n_steps, order="F").T for j, r in enumerate(res[1:])]
        return all_states[-1].copy(), (all_states.copy() if record else None), outs
