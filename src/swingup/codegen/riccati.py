"""The backward Runge-Kutta sweep of the Riccati equation as one hand-written C loop (internal).

The sweep integrates ``dP/dtau = P A + A^T P - P B R^-1 B^T P + Q`` (``tau = T - t``) with the
classical RK4 method over given step boundaries, the model's Jacobians ``A(t), B(t)`` evaluated
inside the loop at every step's end and midpoint (the end of one step is the start of the next, so
each step evaluates them twice). What is generated per model is only that Jacobian function
(CasADi's C of ``(x, u, p) -> (nonzeros of A, nonzeros of B)``); the sweep itself is written once,
for any ``n`` and ``m``, with loops over the matrices' columns and over the nonzeros of ``A`` and
``B`` (their sparsity passed at run time), so its code size does not grow with the model.

* ``P`` and every stage matrix are kept exactly symmetric: each right-hand side is computed as whole
  columns and its upper triangle copied onto its lower one, so ``P(t)`` is symmetric bit for bit.
* Matrices are stored column-major with the leading dimension rounded up to 8 doubles (64 bytes;
  4 for a model of at most 4 states) and zero padding, so every inner loop is a whole number of
  SIMD vectors; the sizes and the sparsity are compile-time constants, so the compiler keeps a
  column chunk in registers, and the loops stay loops.
* The loop exists three times in the library: portable C, AVX2 with fused multiply-add and AVX-512
  with fused multiply-add (x86-64 with GCC or Clang), chosen at run time from what the CPU reports
  (``__builtin_cpu_supports``); ``isa`` picks one by hand (the tests compare them). The portable path
  rounds every product and sum separately; the FMA paths round once per multiply-add, so they agree
  with it to rounding (a few units of 1e-16 relative per step).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import re

import casadi as ca
import numpy as np

from ..errors import NumericalError, ShapeError
from .cache import load_library

log = logging.getLogger(__name__)

ISA_NAMES = ("portable", "avx2", "avx512")
"""The paths of the compiled sweep by their number (``isa`` argument)."""

LANE = 8
"""Points whose Jacobians are evaluated in one call (vector lanes); doubles per column chunk."""

_HEADER = r"""
#include <stdlib.h>
#include <string.h>
typedef long long sw_int;
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define SW_X86 1
#endif

/* The Jacobians at SW_LANE points at once, in lanes: out[q * SW_LANE + l] is nonzero q at point l
   (the nonzeros of A, then those of B). In vector types where the model allows it, else point by point. */
typedef struct { const void** arg; void** res; casadi_int* iw; void* w; const double* p; const double* pv; sw_int na, nb, nx, nu; void* raw; } sw_ab_t;

/* n doubles aligned to 64 bytes from malloc; *raw is what to free */
static double* sw_alloc(sw_int n, void** raw) {
  *raw = malloc(sizeof(double) * (size_t) n + 64);
  return *raw ? (double*) (((size_t) *raw + 63) & ~(size_t) 63) : 0;
}

static int sw_ab8(sw_ab_t* ab, const double* x, const double* u, double* out) {
#ifdef SW_VEC
  ab->arg[0] = x; ab->arg[1] = u; ab->arg[2] = ab->pv;
  ab->res[0] = out; ab->res[1] = out + SW_LANE * ab->na;
  return casadi_f0((const sw_v**) ab->arg, (sw_v**) ab->res, ab->iw, (sw_v*) ab->w, 0);
#else
  double xs[SW_NX], us[SW_NU], o[SW_NZ]; sw_int l, i;
  for (l = 0; l < SW_LANE; ++l) {
    for (i = 0; i < ab->nx; ++i) xs[i] = x[i * SW_LANE + l];
    for (i = 0; i < ab->nu; ++i) us[i] = u[i * SW_LANE + l];
    ab->arg[0] = xs; ab->arg[1] = us; ab->arg[2] = ab->p;
    ab->res[0] = o; ab->res[1] = o + ab->na;
    if (%(ab)s((const casadi_real**) ab->arg, (casadi_real**) ab->res, ab->iw, (casadi_real*) ab->w, 0)) return 1;
    for (i = 0; i < ab->na + ab->nb; ++i) out[i * SW_LANE + l] = o[i];
  }
  return 0;
#endif
}

/* The call's buffers: CasADi's argument, result, integer and real work arrays, the parameters in
   lanes. Returns 0, or -1 when out of memory (sw_ab_close frees what was taken either way). */
static int sw_ab_open(sw_ab_t* ab, const double* p, sw_int na, sw_int nb, sw_int n, sw_int m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  sw_int i, l;
  double* pv;
#ifdef SW_VEC
  sz_arg = 3; sz_res = 2; sz_iw = 0; sz_w = 0;
#else
  %(ab)s_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
#endif
  ab->arg = (const void**) malloc(sizeof(void*) * (size_t) (sz_arg > 3 ? sz_arg : 3));
  ab->res = (void**) malloc(sizeof(void*) * (size_t) (sz_res > 2 ? sz_res : 2));
  ab->iw = (casadi_int*) malloc(sizeof(casadi_int) * (size_t) (sz_iw > 0 ? sz_iw : 1));
  pv = sw_alloc(SW_LANE * SW_NP + sz_w + 8, &ab->raw);
  ab->pv = pv; ab->w = (void*) (pv ? pv + SW_LANE * SW_NP : 0);
  ab->p = p; ab->na = na; ab->nb = nb; ab->nx = n; ab->nu = m;
  if (!ab->arg || !ab->res || !ab->iw || !pv) return -1;
  for (i = 0; i < SW_NP; ++i)
    for (l = 0; l < SW_LANE; ++l) pv[i * SW_LANE + l] = (i < SW_NP_REAL) ? p[i] : 0.0;
  return 0;
}

static void sw_ab_close(sw_ab_t* ab) {
  free(ab->arg); free(ab->res); free(ab->iw); free(ab->raw);
}

typedef struct {
  sw_int n, m, ld, n_steps;
  const sw_int *a_col, *a_row, *b_col, *b_row;
  const double *xn, *un, *xm, *um, *hs, *Q, *Ri;
  const sw_int* out_row;
  double* P_out;
  double *P, *Y, *acc, *K, *M, *T, *W, *V;
  double *ab0, *abm, *abn[2], *xs, *us;
  sw_ab_t* ab;
} sw_job_t;
"""

# One instance per instruction set: %(sfx)s names it, %(attr)s is its target attribute, FMA(a, b, c)
# is a * b + c (fused where the instruction set has it).
_BODY = r"""
%(attr)s static void sw_rhs_%(sfx)s(const sw_job_t* J, const double* restrict Y, const double* restrict a,
                                    double* restrict G) {
  const sw_int n = SW_N, m = SW_M, ld = SW_LD;
  double* restrict M = J->M; double* restrict T = J->T; double* restrict W = J->W; double* restrict V = J->V;
  const double* restrict b = a + SW_LANE * SW_NA;
  sw_int i, j, c, d, q, i0;
  double t[SW_CH];                      /* one column chunk, kept in registers */
  for (i0 = 0; i0 < ld; i0 += SW_CH) {
    for (j = 0; j < n; ++j) {             /* M = Y A, column by column over the nonzeros of A */
      for (i = 0; i < SW_CH; ++i) t[i] = 0.0;
      for (q = sw_a_col[j]; q < sw_a_col[j + 1]; ++q) {
        const double s = a[SW_LANE * q]; const double* restrict y = Y + ld * sw_a_row[q] + i0;
        for (i = 0; i < SW_CH; ++i) t[i] = FMA(s, y[i], t[i]);
      }
      for (i = 0; i < SW_CH; ++i) M[i0 + ld * j + i] = t[i];
    }
    for (c = 0; c < m; ++c) {             /* W = Y B */
      for (i = 0; i < SW_CH; ++i) t[i] = 0.0;
      for (q = sw_b_col[c]; q < sw_b_col[c + 1]; ++q) {
        const double s = b[SW_LANE * q]; const double* restrict y = Y + ld * sw_b_row[q] + i0;
        for (i = 0; i < SW_CH; ++i) t[i] = FMA(s, y[i], t[i]);
      }
      for (i = 0; i < SW_CH; ++i) W[i0 + ld * c + i] = t[i];
    }
    for (c = 0; c < m; ++c) {             /* V = W R^-1 */
      for (i = 0; i < SW_CH; ++i) t[i] = 0.0;
      for (d = 0; d < m; ++d) {
        const double s = J->Ri[d + m * c]; const double* restrict w = W + ld * d + i0;
        for (i = 0; i < SW_CH; ++i) t[i] = FMA(w[i], s, t[i]);
      }
      for (i = 0; i < SW_CH; ++i) V[i0 + ld * c + i] = t[i];
    }
  }
  for (j = 0; j < n; ++j)                 /* T = M^T */
    for (i = 0; i < n; ++i) T[i + ld * j] = M[j + ld * i];
  for (j = 0; j < n; ++j) {               /* G = M + M^T + Q - V W^T */
    for (i0 = 0; i0 < ld; i0 += SW_CH) {
      const double* restrict mj = M + ld * j + i0; const double* restrict tj = T + ld * j + i0;
      const double* restrict qj = J->Q + ld * j + i0;
      for (i = 0; i < SW_CH; ++i) t[i] = (mj[i] + tj[i]) + qj[i];
      for (c = 0; c < m; ++c) {
        const double s = -W[j + ld * c]; const double* restrict v = V + ld * c + i0;
        for (i = 0; i < SW_CH; ++i) t[i] = FMA(v[i], s, t[i]);
      }
      for (i = 0; i < SW_CH; ++i) G[i0 + ld * j + i] = t[i];
    }
  }
  for (j = 1; j < n; ++j)                 /* exactly symmetric: the upper triangle onto the lower */
    for (i = 0; i < j; ++i) G[j + ld * i] = G[i + ld * j];
}

%(attr)s static void sw_axpy_%(sfx)s(sw_int len, double s, const double* restrict x, const double* restrict y, double* restrict z) {
  sw_int i;
  for (i = 0; i < len; ++i) z[i] = FMA(s, x[i], y[i]);
}

%(attr)s static int sw_sweep_%(sfx)s(sw_job_t* J) {
  const sw_int n = SW_N, m = SW_M, ld = SW_LD, len = ld * n;
  sw_int k, i, j, l, r, kk;
  const double *a1 = J->ab0, *a2 = 0, *a3 = 0;
  double* restrict P = J->P; double* restrict Y = J->Y; double* restrict acc = J->acc; double* restrict K = J->K;
  int blk = 0;
  for (k = J->n_steps - 1; k >= 0; --k) {   /* from node k + 1 back to node k */
    const double h = J->hs[k];
    l = (J->n_steps - 1 - k) %% SW_LANE;
    if (l == 0) {                            /* the Jacobians of the next SW_LANE steps, in lanes */
      for (r = 0; r < SW_LANE; ++r) {
        kk = k - r < 0 ? 0 : k - r;
        for (i = 0; i < n; ++i) J->xs[i * SW_LANE + r] = J->xm[n * kk + i];
        for (i = 0; i < m; ++i) J->us[i * SW_LANE + r] = J->um[m * kk + i];
      }
      if (sw_ab8(J->ab, J->xs, J->us, J->abm)) return 1;
      for (r = 0; r < SW_LANE; ++r) {
        kk = k - r < 0 ? 0 : k - r;
        for (i = 0; i < n; ++i) J->xs[i * SW_LANE + r] = J->xn[n * kk + i];
        for (i = 0; i < m; ++i) J->us[i * SW_LANE + r] = J->un[m * kk + i];
      }
      blk ^= 1;
      if (sw_ab8(J->ab, J->xs, J->us, J->abn[blk])) return 1;
    }
    a2 = J->abm + l; a3 = J->abn[blk] + l;
    sw_rhs_%(sfx)s(J, P, a1, K);                                       /* k1 */
    memcpy(acc, K, sizeof(double) * (size_t) len);
    sw_axpy_%(sfx)s(len, 0.5 * h, K, P, Y);
    sw_rhs_%(sfx)s(J, Y, a2, K);                                       /* k2 */
    sw_axpy_%(sfx)s(len, 2.0, K, acc, acc);
    sw_axpy_%(sfx)s(len, 0.5 * h, K, P, Y);
    sw_rhs_%(sfx)s(J, Y, a2, K);                                       /* k3 */
    sw_axpy_%(sfx)s(len, 2.0, K, acc, acc);
    sw_axpy_%(sfx)s(len, h, K, P, Y);
    sw_rhs_%(sfx)s(J, Y, a3, K);                                       /* k4 */
    for (i = 0; i < len; ++i) acc[i] += K[i];
    sw_axpy_%(sfx)s(len, h / 6.0, acc, P, P);
    if (J->out_row[k] >= 0) {
      double* out = J->P_out + J->out_row[k] * n * n;
      for (j = 0; j < n; ++j) memcpy(out + n * j, P + ld * j, sizeof(double) * (size_t) n);
    }
    a1 = a3;                                 /* the end node starts the next step */
  }
  return 0;
}
"""

_DISPATCH = r"""
int %(prefix)s_isa(void) {
#ifdef SW_X86
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f")) return 2;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return 1;
#endif
  return 0;
}

int %(prefix)s_sweep(int isa, sw_int n, sw_int m, sw_int n_steps,
                     const sw_int* a_col, const sw_int* a_row, const sw_int* b_col, const sw_int* b_row,
                     const double* xn, const double* un, const double* xm, const double* um, const double* hs,
                     const double* p, const double* S, const double* Q, const double* Ri,
                     const double* abT, const sw_int* out_row, double* P_out) {
  sw_job_t J; sw_ab_t ab;
  const sw_int ld = SW_LD, na = a_col[n], nb = b_col[m], nz = na + nb;
  double* mem; void* raw = 0; sw_int i, j, total; int flag = 0;
  if (n != SW_N || m != SW_M) return -2;
  /* P, Y, acc, K, M, T, Q (ld x n each), W, V (ld x m each), the lanes: nonzeros at the start, at
     the midpoints and (two blocks) at the nodes, the points */
  total = 7 * ld * n + 2 * ld * m + SW_LANE * (4 * nz + n + m) + 8;
  if (sw_ab_open(&ab, p, na, nb, n, m) || !(raw = malloc(sizeof(double) * (size_t) total + 64))) { flag = -1; goto done; }
  mem = (double*) (((size_t) raw + 63) & ~(size_t) 63);
  memset(mem, 0, sizeof(double) * (size_t) total);
  J.n = n; J.m = m; J.ld = ld; J.n_steps = n_steps;
  J.a_col = a_col; J.a_row = a_row; J.b_col = b_col; J.b_row = b_row;
  J.xn = xn; J.un = un; J.xm = xm; J.um = um; J.hs = hs; J.Ri = Ri; J.out_row = out_row; J.P_out = P_out;
  J.P = mem; J.Y = J.P + ld * n; J.acc = J.Y + ld * n; J.K = J.acc + ld * n; J.M = J.K + ld * n;
  J.T = J.M + ld * n; J.Q = J.T + ld * n; J.W = (double*) J.Q + ld * n; J.V = J.W + ld * m;
  J.ab0 = mem + (7 * ld * n + 2 * ld * m + 7) / 8 * 8;  /* the lanes 64-byte aligned */
  J.abm = J.ab0 + SW_LANE * nz; J.abn[0] = J.abm + SW_LANE * nz; J.abn[1] = J.abn[0] + SW_LANE * nz;
  J.xs = J.abn[1] + SW_LANE * nz; J.us = J.xs + SW_LANE * n;
  for (j = 0; j < n; ++j)
    for (i = 0; i < n; ++i) {
      J.P[i + ld * j] = 0.5 * (S[i + n * j] + S[j + n * i]);
      ((double*) J.Q)[i + ld * j] = Q[i + n * j];
    }
  for (i = 0; i < nz; ++i) J.ab0[i * SW_LANE] = abT[i];
  J.ab = &ab;
#ifdef SW_X86
  if (isa == 2) flag = sw_sweep_avx512(&J);
  else if (isa == 1) flag = sw_sweep_avx2(&J);
  else
#endif
  flag = sw_sweep_portable(&J);
done:
  sw_ab_close(&ab); free(raw);
  return flag;
}

/* The Jacobians' nonzeros (those of A, then those of B) at n_pts points, SW_LANE at a time in lanes:
   x (n_pts, n) and u (n_pts, m) row by row, out (n_pts, nz). */
int %(prefix)s_ab_many(sw_int n_pts, const double* x, const double* u, const double* p, sw_int na, sw_int nb, double* out) {
  sw_ab_t ab;
  const sw_int n = SW_N, m = SW_M, nz = na + nb;
  double *xs = 0, *us = 0, *o = 0; void* raw = 0; sw_int k0, r, i, kk; int flag = 0;
  if (nz != SW_NZ) return -2;
  xs = sw_alloc(SW_LANE * (n + m + nz), &raw);
  if (sw_ab_open(&ab, p, na, nb, n, m) || !xs) { flag = -1; goto done; }
  us = xs + SW_LANE * n; o = us + SW_LANE * m;
  for (k0 = 0; k0 < n_pts; k0 += SW_LANE) {
    for (r = 0; r < SW_LANE; ++r) {
      kk = k0 + r < n_pts ? k0 + r : n_pts - 1;
      for (i = 0; i < n; ++i) xs[i * SW_LANE + r] = x[n * kk + i];
      for (i = 0; i < m; ++i) us[i * SW_LANE + r] = u[m * kk + i];
    }
    if (sw_ab8(&ab, xs, us, o)) { flag = 1; goto done; }
    for (r = 0; r < SW_LANE && k0 + r < n_pts; ++r)
      for (i = 0; i < nz; ++i) out[nz * (k0 + r) + i] = o[i * SW_LANE + r];
  }
done:
  sw_ab_close(&ab); free(raw);
  return flag;
}
"""


_UNARY = ("sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "fabs", "floor", "ceil")
_BINARY = ("pow", "atan2", "fmin", "fmax")
_INPUT = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_CONST = re.compile(r"^(\s*a\d+)=([-+0-9.eE]+);$", re.M)
_CALL = re.compile(r"\b(" + "|".join(_UNARY + _BINARY) + r")\(")
_PLAIN = re.compile(r"^\s*(a\d+=[a-z0-9_(),.+*/ -]*;|a\d+=arg\[\d+\]\[\d+\];|if \(res\[\d+\]!=0\) res\[\d+\]\[\d+\]=a\d+;|casadi_real a[0-9, a]*;|)$")

_VEC_HEADER = (
    "typedef double sw_v __attribute__((vector_size(8 * SW_LANE)));\n"
    "static sw_v sw_bc(double s) { sw_v r; int l; for (l = 0; l < SW_LANE; ++l) r[l] = s; return r; }\n"
    + "".join(
        f"static sw_v sw_v{f}(sw_v x) {{ sw_v r; int l; for (l = 0; l < SW_LANE; ++l) r[l] = {f}(x[l]); return r; }}\n" for f in _UNARY
    )
    + "".join(
        f"static sw_v sw_v{f}(sw_v x, sw_v y) {{ sw_v r; int l; for (l = 0; l < SW_LANE; ++l) r[l] = {f}(x[l], y[l]); return r; }}\n"
        for f in _BINARY
    )
)


def _lane_source(ab: ca.Function) -> str | None:
    """The Jacobian function's C on vectors of ``LANE`` points (GCC/Clang vector types), or ``None``.

    CasADi writes a function of plain arithmetic and calls of the C library's mathematics as one
    assignment a line; with ``casadi_real`` a vector type, the arithmetic holds lane by lane, and the
    library calls and the constants are mapped onto lanes. Anything else (a comparison, a
    conditional, a helper of CasADi's runtime) is not rewritten: ``None``, and the points are taken
    one by one.
    """
    if ab.sz_iw() > 0:
        return None
    cg = ca.CodeGenerator("lanes.c", {"with_header": False, "casadi_int": "long long int", "casadi_real": "sw_v"})
    cg.add(ab)
    src = cg.dump()
    start = src.find("static int casadi_f0(")
    end = src.find("\n}\n", start)
    if start < 0 or end < 0:
        return None
    body = _INPUT.sub(r"arg[\1][\2]", src[start:end])
    body = _CONST.sub(r"\1=sw_bc(\2);", body)
    body = _CALL.sub(lambda mt: f"sw_v{mt.group(1)}(", body)
    lines = body.split("\n")[1:]
    if not all(_PLAIN.match(line.replace("sw_v", "")) or "return 0;" in line for line in lines):
        return None
    return src[:start] + body + "\n}\n"  # the function alone (CasADi's wrappers return scalars)


def _source(ab: ca.Function, prefix: str, sp_a: ca.Sparsity, sp_b: ca.Sparsity) -> tuple[str, bool]:
    """The library's C: the generated Jacobian function, then the sweep in its three instances;
    whether the Jacobians are evaluated on vectors of points."""
    lanes = _lane_source(ab)
    n, m = sp_a.size1(), sp_b.size2()
    chunk = 4 if n <= 4 else LANE  # doubles a column chunk: one AVX2 register for small models, else 8
    sizes = (
        f"#define SW_LANE {LANE}\n#define SW_NX {ab.nnz_in(0)}\n#define SW_NU {ab.nnz_in(1)}\n"
        f"#define SW_NP {max(ab.nnz_in(2), 1)}\n#define SW_NP_REAL {ab.nnz_in(2)}\n#define SW_NZ {ab.nnz_out(0) + ab.nnz_out(1)}\n"
        f"#define SW_N {n}\n#define SW_M {m}\n#define SW_CH {chunk}\n#define SW_LD {-(-n // chunk) * chunk}\n#define SW_NA {sp_a.nnz()}\n"
    )
    # the sparsity of A and B (CSC), so the loops over their nonzeros have constant bounds
    for name, sp in (("a", sp_a), ("b", sp_b)):
        for part, vals in (("col", sp.colind()), ("row", sp.row() or [0])):
            sizes += f"static const long long sw_{name}_{part}[{len(vals)}] = {{{', '.join(map(str, vals))}}};\n"
    if lanes is not None:
        gen = "#define SW_VEC 1\n" + sizes + _VEC_HEADER + lanes
    else:
        cg = ca.CodeGenerator("point.c", {"with_header": False, "casadi_int": "long long int"})
        cg.add(ab)
        gen = sizes + cg.dump()
    parts = ["#include <math.h>\n", gen, _HEADER % {"ab": ab.name(), "abv": ab.name()}]
    variants = [("portable", "", "((a) * (b) + (c))", False)]
    variants += [("avx2", '__attribute__((target("avx2,fma")))', "__builtin_fma(a, b, c)", True)]
    variants += [("avx512", '__attribute__((target("avx512f,fma")))', "__builtin_fma(a, b, c)", True)]
    for sfx, attr, fma, x86 in variants:
        body = _BODY % {"sfx": sfx, "attr": attr}
        text = f"#define FMA(a, b, c) {fma}\n{body}#undef FMA\n"
        parts.append(f"#ifdef SW_X86\n{text}#endif\n" if x86 else text)
    parts.append(_DISPATCH % {"prefix": prefix, "ab": ab.name(), "abv": ab.name()})
    return "".join(parts), lanes is not None


OPT = "-O3"
"""The optimisation flag the sweep's library is built with from :data:`OPT_MIN_STATES` states on
(:func:`sweep_opt`): ``-O3`` made the sweep 1.25x (triple, 8 states), 1.27x (4 links) and 1.15x
(5 links) as fast as ``-O2``, with the same bits (IEEE arithmetic either way, no contraction), for
up to 0.8 s more compile time (1.9 s and 2.6 s for the triple and 5 links at a load average of 4)."""

OPT_MIN_STATES = 8
"""Below this many states the library is built with ``-O2``: at ``-O3`` GCC 12 made the double's
(6 states) sweep 1.8x as slow (6.0 against 3.4 ms)."""


def sweep_opt(n_states: int) -> str:
    """The optimisation flag of the sweep's library for a model of ``n_states`` states."""
    return OPT if n_states >= OPT_MIN_STATES else "-O2"


def sweep_source(ab: ca.Function, sp_a: ca.Sparsity, sp_b: ca.Sparsity) -> tuple[str, str, bool]:
    """``(prefix, C source, Jacobians in lanes)`` of the sweep's library for the Jacobian function ``ab``."""
    prefix = "swr_" + hashlib.sha1(ab.name().encode()).hexdigest()[:8]
    src, lanes = _source(ab, prefix, sp_a, sp_b)
    return prefix, src, lanes


def _csc(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(sp.colind(), dtype=np.int64), np.asarray(sp.row(), dtype=np.int64)


_P = ctypes.c_void_p
_I = ctypes.c_longlong


class RiccatiKernel:
    """The compiled sweep of one model structure, or ``None`` from :meth:`build` without a compiler.

    Parameters
    ----------
    ab : casadi.Function
        ``(x, u, p) -> (nonzeros of A, nonzeros of B)``.
    sp_a, sp_b : casadi.Sparsity
        The sparsity of ``A`` (n, n) and ``B`` (n, m).
    dll : ctypes.CDLL
        The loaded library.
    prefix : str
        Its symbols' prefix.
    """

    def __init__(self, ab: ca.Function, sp_a: ca.Sparsity, sp_b: ca.Sparsity, dll: ctypes.CDLL, prefix: str) -> None:
        self.n, self.m = int(sp_a.size1()), int(sp_b.size2())
        self._a_col, self._a_row = _csc(sp_a)
        self._b_col, self._b_row = _csc(sp_b)
        self._sweep = getattr(dll, f"{prefix}_sweep")
        self._sweep.restype = ctypes.c_int
        self._sweep.argtypes = [ctypes.c_int, _I, _I, _I, *([_P] * 4), *([_P] * 5), *([_P] * 4), _P, _P, _P]
        self._ab_many = getattr(dll, f"{prefix}_ab_many")
        self._ab_many.restype = ctypes.c_int
        self._ab_many.argtypes = [_I, _P, _P, _P, _I, _I, _P]
        isa = getattr(dll, f"{prefix}_isa")
        isa.restype = ctypes.c_int
        self.best_isa = int(isa())
        self.nnz = (int(sp_a.nnz()), int(sp_b.nnz()))
        self.lanes = False  # whether the Jacobians are evaluated on vectors of points
        log.info("Riccati sweep: %s path", ISA_NAMES[self.best_isa])

    @classmethod
    def build(cls, ab: ca.Function, sp_a: ca.Sparsity, sp_b: ca.Sparsity, source: tuple[str, str, bool] | None = None) -> RiccatiKernel | None:
        """Compile (or load from the verified cache) the sweep for the Jacobian function ``ab``.

        ``source`` is :func:`sweep_source` of the same arguments, if already made.
        """
        prefix, src, lanes = sweep_source(ab, sp_a, sp_b) if source is None else source
        dll = load_library(src, prefix, opt=sweep_opt(int(sp_a.size1())))
        if dll is None:
            return None
        kernel = cls(ab, sp_a, sp_b, dll, prefix)  # type: ignore[arg-type]
        kernel.lanes = lanes
        return kernel

    def nonzeros(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The nonzeros of ``A`` then those of ``B`` (N, nnz) at the rows of ``X`` (N, n) and ``U`` (N, m):
        the model's compiled Jacobian function, several points a call (in vector lanes where the
        model allows it), the same arithmetic as :meth:`swingup.models.System.linearize_many`."""
        n, m = self.n, self.m
        X = np.ascontiguousarray(X, dtype=float)
        U = np.ascontiguousarray(U, dtype=float).reshape(X.shape[0], m)
        pv = np.ascontiguousarray(p, dtype=float)
        if X.ndim != 2 or X.shape[1] != n:
            raise ShapeError(f"X must have shape (N, {n}), got {X.shape}")
        na, nb = self.nnz
        nz = np.empty((X.shape[0], na + nb))
        if X.shape[0] and self._ab_many(X.shape[0], X.ctypes.data, U.ctypes.data, pv.ctypes.data, na, nb, nz.ctypes.data):
            raise NumericalError("the compiled Jacobians failed")
        return nz

    def jacobians(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A = df/dx`` (N, n, n) and ``B = df/du`` (N, n, m) at the rows of ``X`` (N, n) and ``U`` (N, m),
        from :meth:`nonzeros`."""
        n, m = self.n, self.m
        na = self.nnz[0]
        nz = self.nonzeros(X, U, p)
        A = np.zeros((nz.shape[0], n, n))
        B = np.zeros((nz.shape[0], n, m))
        cols_a = np.repeat(np.arange(n), np.diff(self._a_col))
        cols_b = np.repeat(np.arange(m), np.diff(self._b_col))
        A[:, self._a_row, cols_a] = nz[:, :na]
        B[:, self._b_row, cols_b] = nz[:, na:]
        return A, B

    def sweep(
        self,
        xn: np.ndarray,
        un: np.ndarray,
        xm: np.ndarray,
        um: np.ndarray,
        h: np.ndarray,
        p: np.ndarray,
        S: np.ndarray,
        Q: np.ndarray,
        Rinv: np.ndarray,
        ab_end: np.ndarray,
        out_row: np.ndarray,
        n_out: int,
        *,
        isa: int | None = None,
    ) -> np.ndarray:
        """``P`` at the nodes that ``out_row`` names, shape ``(n_out, n, n)``.

        Parameters
        ----------
        xn, un : ndarray (n_steps + 1, n), (n_steps + 1, m)
            The reference at the step boundaries (increasing time); the sweep starts at the last.
        xm, um : ndarray (n_steps, n), (n_steps, m)
            The reference at the midpoints.
        h : ndarray (n_steps,)
            The step lengths.
        p : ndarray
            Model parameters.
        S, Q, Rinv : ndarray
            Terminal cost, state weight, inverse input weight.
        ab_end : ndarray
            The Jacobians' nonzeros at the last boundary.
        out_row : ndarray of int (n_steps,)
            For each boundary but the last, the row of the output that receives its ``P``, or -1.
        n_out : int
            Rows of the output.
        isa : int, optional
            0 portable, 1 AVX2, 2 AVX-512 (default: the best the CPU has).
        """
        n, m = self.n, self.m
        use = self.best_isa if isa is None else int(isa)
        if not 0 <= use <= self.best_isa:
            raise ShapeError(f"isa must be in 0..{self.best_isa} on this CPU ({', '.join(ISA_NAMES[: self.best_isa + 1])}), got {isa}")
        n_steps = int(h.size)
        arrs = [np.ascontiguousarray(a, dtype=float) for a in (xn, un, xm, um, h, p)]
        if arrs[0].shape != (n_steps + 1, n) or arrs[2].shape != (n_steps, n):
            raise ShapeError(f"the reference at {n_steps + 1} boundaries and {n_steps} midpoints expected")
        mats = [np.ascontiguousarray(v, dtype=float).reshape(-1, order="F") for v in (S, Q, Rinv)]
        abT = np.ascontiguousarray(ab_end, dtype=float)
        rows = np.ascontiguousarray(out_row, dtype=np.int64)
        out = np.zeros((n_out, n, n))
        ptr = [a.ctypes.data for a in (self._a_col, self._a_row, self._b_col, self._b_row, *arrs, *mats, abT, rows, out)]
        flag = self._sweep(use, n, m, n_steps, *ptr)
        if flag != 0:
            raise NumericalError(f"the compiled Riccati sweep failed with code {flag}")
        return out  # column-major n x n blocks of a symmetric matrix: the same read either way
