"""Parameter identification of the cart pendulum's links from recorded encoder data.

A log holds the sample times, the absolute link angles read by the encoders and, for a closed-loop
run, the cart acceleration that was commanded (without it the cart is taken as held, ``u = 0``).
:func:`identify` fits chosen parameters of the model (by default the inertia ``J`` and joint damping
``d`` of every link, the rest held at the model's values) by least squares on the simulated
response, transcribed by multiple shooting: the state at every sample is a decision variable, each
sample interval is integrated with RK4 steps (zero-order hold of the input), the continuity between
intervals is a constraint and IPOPT minimises the sum of squared angle residuals.

Confidence intervals come from the Gauss-Newton approximation at the solution: with ``S`` the
sensitivity of the simulated angles to the free variables (the fitted parameters and the links'
initial angles and rates), the covariance is ``s^2 (S' S)^-1`` with ``s^2`` the residual variance
(``RSS / (N - p)``); the intervals are ``+/- 1.96`` standard errors.

Identifiability: with the cart's acceleration as input, one link's motion depends on its parameters
only through ``m a / (J + m a^2)`` and ``d / (J + m a^2)``. Two of ``a, J, d`` (with ``m``, ``L``
known) can be fitted for a single link; ``a, J, d`` together cannot, and no parameter of a single link
is identifiable together with its mass. The rank of ``S`` (columns scaled by the parameters' values)
is checked before the fit, and a set that is not identifiable is refused with the combination that
is not determined.

Examples
--------
>>> import numpy as np
>>> from swingup.models import Link, cart_pendulum
>>> from swingup.analysis import IdentLog, identify
>>> true = cart_pendulum([Link(L=0.3, a=0.15, m=0.1, J=0.00075, d=0.0004)])
>>> t = np.arange(0.0, 3.0, 0.01)
>>> from scipy.integrate import solve_ivp
>>> sol = solve_ivp(lambda s, x: true.f(x, [0.0]), (0, 3.0), [2.6, 0, 0, 0], t_eval=t, rtol=1e-10, atol=1e-12)
>>> log = IdentLog(t=t, angles=sol.y[[0]].T)
>>> model = true.with_params(J1=0.001, d1=0.0)
>>> res = identify(model, log)
>>> bool(abs(res.values["J1"] - 0.00075) < 1e-6)
True
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ConfigError, SolverError
from ..models import System, is_cart_pendulum, links_from_params
from ..models.actuator import is_speed_loop_model

log = logging.getLogger(__name__)

MIN_SAMPLES = 20
"""The fewest samples a log may have."""

MAX_SAMPLES = 50_000
"""The most samples one fit takes (every sample's state is a decision variable): cut or thin longer logs."""

RANK_TOL = 1e-7
"""A singular value of the scaled sensitivity below this fraction of the largest counts as zero."""

Z95 = 1.959963984540054
"""The two-sided 95 % quantile of the normal distribution (the intervals' half width in standard errors)."""


@dataclass(frozen=True)
class IdentLog:
    """Recorded data for :func:`identify`.

    Parameters
    ----------
    t : ndarray (K,)
        Sample times (s), strictly increasing.
    angles : ndarray (K, N)
        Absolute angle of each link (rad, ``0`` up, ``pi`` hanging): the sum of the joint readings.
    u : ndarray (K,), optional
        The commanded cart acceleration, held from each sample to the next (m/s^2; with a speed-loop
        model the rate of the speed set-point); ``None``: the cart was held (``u = 0``).
    x : ndarray (K,), optional
        The cart position read by its encoder (m), fitted too when given (needed to see a speed loop's ``tau``).
    source : str
        Where the data came from (for messages and the fragment's comment).
    """

    t: np.ndarray
    angles: np.ndarray
    u: np.ndarray | None = None
    x: np.ndarray | None = None
    source: str = "data"

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        a = np.asarray(self.angles, dtype=float)
        a = a.reshape(-1, 1) if a.ndim == 1 else a
        where = self.source
        if t.ndim != 1 or a.ndim != 2 or a.shape[0] != t.shape[0]:
            raise ConfigError(f"{where}: times (K,) and angles (K, links) of the same rows expected, got {t.shape} and {a.shape}")
        if t.shape[0] < MIN_SAMPLES:
            raise ConfigError(f"{where}: {t.shape[0]} samples; identification needs at least {MIN_SAMPLES}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise ConfigError(f"{where}: times and angles must be finite numbers")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ConfigError(f"{where}: the times must increase strictly (row {k + 1} of the data does not)")
        u = None if self.u is None else np.asarray(self.u, dtype=float).reshape(-1)
        if u is not None and (u.shape[0] != t.shape[0] or not np.all(np.isfinite(u))):
            raise ConfigError(f"{where}: the input u needs one finite value per sample")
        x = None if self.x is None else np.asarray(self.x, dtype=float).reshape(-1)
        if x is not None and (x.shape[0] != t.shape[0] or not np.all(np.isfinite(x))):
            raise ConfigError(f"{where}: the cart position x needs one finite value per sample")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "angles", a)
        object.__setattr__(self, "u", u)

    @property
    def n_links(self) -> int:
        """Number of link angles in the log."""
        return int(self.angles.shape[1])


def read_log(path: str | os.PathLike[str], *, max_rows: int = 2_000_000) -> IdentLog:
    """Read a log for :func:`identify` from a CSV file.

    The first row names the columns: ``t`` (s), ``phi1`` ... ``phiN`` (the absolute link angles,
    rad) and optionally ``u`` (the commanded cart acceleration, m/s^2; without it the cart was held)
    and ``x`` (the cart position, m). Other columns (rates, ...) are ignored. Lines starting with ``#`` are comments.

    A ``.npz`` file is read as the ``realtime.npz`` of ``swingup realtime``: its angles and cart
    position are those the controller used (the encoders' readings), ``u`` the commands sent; a run with
    ticks that had no fresh state is refused (the held states are not measurements).

    Raises
    ------
    ConfigError
        A file that cannot be read, has no header with ``t`` and ``phi1``, a value that is not a
        number, fewer than :data:`MIN_SAMPLES` rows, more than ``max_rows``, or times that do not increase.
    """
    p = Path(path)
    if p.suffix.lower() == ".npz":
        return _read_realtime(p)
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(line for line in fh if not line.lstrip().startswith("#")) if r]
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file; give the CSV log of the swings (columns t, phi1, ..., [u])") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot be read as a text CSV file ({exc})") from None
    except csv.Error as exc:
        raise ConfigError(f"{p}: not a valid CSV file ({exc})") from None
    if not rows:
        raise ConfigError(f"{p}: empty; give the CSV log of the swings (columns t, phi1, ..., [u])")
    header = [h.strip() for h in rows[0]]
    if "t" not in header or "phi1" not in header:
        raise ConfigError(f"{p}: the first row must name the columns, with t and phi1 (got {', '.join(header[:8])})")
    n = 1
    while f"phi{n + 1}" in header:
        n += 1
    cols = [header.index("t")] + [header.index(f"phi{i + 1}") for i in range(n)]
    extra = [k for k in ("u", "x") if k in header]
    cols += [header.index(k) for k in extra]
    body = rows[1:]
    if len(body) > max_rows:
        raise ConfigError(f"{p}: {len(body)} rows, more than the {max_rows} allowed; thin the log")
    data = np.empty((len(body), len(cols)))
    for r, row in enumerate(body):
        if len(row) != len(header):
            raise ConfigError(f"{p}: line {r + 2} has {len(row)} values, the header {len(header)}")
        try:
            data[r] = [float(row[c]) for c in cols]
        except ValueError:
            raise ConfigError(f"{p}: line {r + 2} has a value that is not a number") from None
    col = {k: data[:, n + 1 + j] for j, k in enumerate(extra)}
    return IdentLog(t=data[:, 0], angles=data[:, 1 : n + 1], u=col.get("u"), x=col.get("x"), source=str(p))


def _read_realtime(p: Path) -> IdentLog:
    """A log from the ``realtime.npz`` of ``swingup realtime``."""
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in ("t", "x", "u", "state_names", "fresh") if k in z.files}
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file; give the realtime.npz of swingup realtime or a CSV log") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{p}: not a readable .npz file ({exc})") from None
    missing = [k for k in ("t", "x", "u", "state_names") if k not in arrays]
    if missing:
        raise ConfigError(f"{p}: not the realtime.npz of swingup realtime (no {', '.join(missing)})")
    names = [str(s) for s in arrays["state_names"]]
    X, U = arrays["x"], arrays["u"]
    if X.ndim != 2 or X.shape[1] != len(names) or U.ndim != 2 or U.shape[0] != X.shape[0]:
        raise ConfigError(f"{p}: the states and commands do not have matching rows")
    if "fresh" in arrays and not np.all(arrays["fresh"]):
        raise ConfigError(f"{p}: {int(np.sum(~arrays['fresh'].astype(bool)))} ticks had no fresh state; identify from a run without missed states")
    n = sum(1 for k in names if k.startswith("phi") and k[3:].isdigit())
    if n == 0 or "x" not in names:
        raise ConfigError(f"{p}: the run has no link angles phi1.. and cart position x")
    angles = X[:, [names.index(f"phi{i + 1}") for i in range(n)]]
    return IdentLog(t=arrays["t"], angles=angles, u=U[:, 0], x=X[:, names.index("x")], source=str(p))


def default_fit(system: System) -> tuple[str, ...]:
    """The parameters fitted by default: ``J`` and ``d`` of every link."""
    _, links = links_from_params(system.params)
    return tuple(f"{k}{i + 1}" for i in range(len(links)) for k in ("J", "d"))


@dataclass(frozen=True)
class IdentResult:
    """The outcome of :func:`identify`.

    Attributes
    ----------
    names : tuple of str
        The fitted parameters.
    values, nominal, stderr : dict
        Fitted value, the model's value it started from, standard error, per name.
    covariance : ndarray
        Covariance of the fitted parameters (in their order).
    t, data, fit : ndarray
        Sample times, measured and fitted link angles ``(K, N)``.
    rms : float
        Root mean square of the angle residuals (rad).
    rank : int
        Rank of the scaled sensitivity matrix (= number of free variables).
    system : System
        The model with the fitted values.
    """

    names: tuple[str, ...]
    values: dict[str, float]
    nominal: dict[str, float]
    stderr: dict[str, float]
    covariance: np.ndarray
    t: np.ndarray
    data: np.ndarray
    fit: np.ndarray
    rms: float
    rank: int
    system: System
    source: str = "data"
    info: dict[str, Any] = field(default_factory=dict)

    def interval(self, name: str, z: float = Z95) -> tuple[float, float]:
        """The confidence interval of a parameter (default 95 %)."""
        v, s = self.values[name], self.stderr[name]
        return v - z * s, v + z * s

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary: per parameter the value, interval, standard error and nominal value."""
        return {
            "source": self.source,
            "rms_rad": self.rms,
            "samples": int(self.t.shape[0]),
            "parameters": {
                k: {"value": self.values[k], "stderr": self.stderr[k], "ci95": list(self.interval(k)), "nominal": self.nominal[k]}
                for k in self.names
            },
            **self.info,
        }

    def to_toml(self) -> str:
        """A fragment of an experiment file: ``[model]`` with every link of the fitted model (and ``[plant] tau``
        for a model with the speed loop), the intervals as comments."""
        g, links = links_from_params(self.system.params)
        lines = [f"# identified from {self.source}: {len(self.t)} samples, residual rms {self.rms:.3g} rad", "# 95 % intervals:"]
        for k in self.names:
            lo, hi = self.interval(k)
            lines.append(f"#   {k} = {self.values[k]:.6g}  [{lo:.6g}, {hi:.6g}]")
        entries = ", ".join("{" + ", ".join(f"{k} = {getattr(ln, k)!r}" for k in ("L", "a", "m", "J", "d")) + "}" for ln in links)
        lines += ["[model]", f"g = {g!r}", f"links = [{entries}]", ""]
        if "tau" in self.system.param_names:
            lines += ["[plant]", 'drive = "speed_loop"', f"tau = {self.system.params['tau']!r}", ""]
        return "\n".join(lines)


def identified_intervals(path: str | os.PathLike[str]) -> dict[str, tuple[float, float]]:
    """The identified values of a ``swingup identify`` run as ``name -> (estimate, half-width of its
    95 % interval)``: the draws of :class:`~swingup.analysis.Uncertainty` ``identified``.

    Parameters
    ----------
    path : path-like
        The run's folder, its ``identified.toml`` or its ``summary.json`` (the values are read from
        the ``summary.json``: :meth:`IdentResult.summary`).

    Raises
    ------
    ConfigError
        No such file, or a file that is not the summary of an identification.
    """
    p = Path(path)
    where = p / "summary.json" if p.is_dir() else p.with_name("summary.json") if p.suffix.lower() == ".toml" else p
    fix = "name the folder (or identified.toml) that swingup identify wrote"
    try:
        doc = json.loads(where.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file; {fix}") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{where}: not a readable JSON file ({exc}); {fix}") from None
    params = doc.get("parameters") if isinstance(doc, dict) else None
    out: dict[str, tuple[float, float]] = {}
    try:
        for k, e in (params or {}).items():
            lo, hi = (float(v) for v in e["ci95"])
            out[str(k)] = (float(e["value"]), 0.5 * (hi - lo))
    except (TypeError, ValueError, KeyError, AttributeError):
        out = {}
    if not out:
        raise ConfigError(f"{where}: not the summary of swingup identify (no parameters with value and ci95); {fix}")
    return out


def _rk4(system: System, substeps: int) -> ca.Function:
    """One sample interval: ``(x, u, p, h) -> x(h)`` by ``substeps`` RK4 steps."""
    n, npar = system.n_states, int(system.p_sym.numel())
    x, u, p, h = ca.MX.sym("x", n), ca.MX.sym("u", 1), ca.MX.sym("p", npar), ca.MX.sym("h")
    f = system.casadi_f
    dt = h / substeps
    y = x
    for _ in range(substeps):
        k1 = f(y, u, p)
        k2 = f(y + dt / 2 * k1, u, p)
        k3 = f(y + dt / 2 * k2, u, p)
        k4 = f(y + dt * k3, u, p)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("interval", [x, u, p, h], [y]).expand()


def _check_fit(system: System, fit: Sequence[str]) -> list[int]:
    names = list(system.param_names)
    unknown = [k for k in fit if k not in names]
    if unknown:
        raise ConfigError(f"--fit names {', '.join(unknown)}, not parameters of {system.name!r} (they are {', '.join(names)})")
    if len(set(fit)) != len(fit) or not fit:
        raise ConfigError("--fit needs at least one parameter, each named once")
    return [names.index(k) for k in fit]


def _scales(p0: np.ndarray, idx: Sequence[int]) -> np.ndarray:
    """The size of each fitted parameter (its value; ``1e-3`` for one that is 0)."""
    return np.array([abs(p0[i]) if p0[i] != 0 else 1e-3 for i in idx])


def _sensitivity(F: ca.Function, X: np.ndarray, U: np.ndarray, H: np.ndarray, p: np.ndarray, idx: Sequence[int],
                 free_states: Sequence[int], rows: Sequence[int], scale: np.ndarray) -> np.ndarray:
    """``d (measured states) / d (initial free states, scaled parameters)`` along the trajectory ``X`` (K, n):
    rows sample-major, ``(K * len(rows), len(free_states) + len(idx))``."""
    xs, us, ps, hs = ca.MX.sym("x", X.shape[1]), ca.MX.sym("u", 1), ca.MX.sym("p", p.size), ca.MX.sym("h")
    y = F(xs, us, ps, hs)
    jac = ca.Function("interval_sens", [xs, us, ps, hs], [ca.jacobian(y, xs), ca.jacobian(y, ps)])
    K = X.shape[0]
    A, B = jac.map(K - 1)(X[:-1].T, U[:-1].reshape(1, -1), np.tile(p.reshape(-1, 1), (1, K - 1)), H.reshape(1, -1))
    A, B = np.asarray(A), np.asarray(B)
    n = X.shape[1]
    nf = len(free_states) + len(idx)
    S = np.zeros((n, nf))
    S[list(free_states), list(range(len(free_states)))] = 1.0
    out = np.zeros((K, len(rows), nf))
    out[0] = S[list(rows)]
    for k in range(K - 1):
        Ak = A[:, k * n : (k + 1) * n]
        Bk = B[:, k * p.size : (k + 1) * p.size][:, list(idx)] * scale
        S = Ak @ S
        S[:, len(free_states):] += Bk
        out[k + 1] = S[list(rows)]
    return out.reshape(K * len(rows), nf)


def _refuse_if_unidentifiable(S: np.ndarray, labels: Sequence[str], fit: Sequence[str]) -> tuple[int, np.ndarray]:
    """Check that ``S`` has full column rank (its columns normalised first: an unstable response makes
    their sizes differ by orders of magnitude); returns the rank and ``(S' S)^-1``."""
    norms = np.linalg.norm(S, axis=0)
    dead = [labels[j] for j in range(len(labels)) if not norms[j] > 0]
    if dead:
        raise ConfigError(f"the log does not depend on {', '.join(dead)}: it cannot be identified from it (fit fewer; does the link move?)")
    sv, vt = np.linalg.svd(S / norms, full_matrices=False)[1:]
    rank = int(np.sum(sv > RANK_TOL * sv[0]))
    if rank < len(labels):
        null = vt[-1]
        big = [labels[j] for j in np.argsort(-np.abs(null)) if abs(null[j]) > 0.1 * np.abs(null).max()]
        raise ConfigError(
            f"{', '.join(fit)} are not identifiable together from this log (sensitivity rank {rank} of {len(labels)}; "
            f"{', '.join(big)} change the response only together): fit fewer, e.g. hold a and m of each link and fit J and d"
        )
    inv = (vt.T / sv**2) @ vt
    return rank, inv / np.outer(norms, norms)


def _rate_guess(t: np.ndarray, y: np.ndarray, window: float = 0.01) -> np.ndarray:
    """Rates of the positions ``y`` (K, ...) by differences over about ``window`` seconds (counts do not
    become spikes at fast sampling)."""
    K = t.shape[0]
    w = max(1, int(round(window / max(float(np.median(np.diff(t))), 1e-12) / 2)))
    lo = np.clip(np.arange(K) - w, 0, K - 1)
    hi = np.clip(np.arange(K) + w, 0, K - 1)
    dt = (t[hi] - t[lo]).reshape((K,) + (1,) * (y.ndim - 1))
    return (y[hi] - y[lo]) / dt


def _simulate(F: ca.Function, x0: np.ndarray, U: np.ndarray, H: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The model's response from ``x0`` at the samples (the same RK4 intervals as the fit)."""
    K = U.shape[0]
    run = F.mapaccum("response", K - 1)
    rest = np.asarray(run(x0, U[:-1].reshape(1, -1), np.tile(p.reshape(-1, 1), (1, K - 1)), H.reshape(1, -1)))
    return np.vstack([x0.reshape(1, -1), rest.T])


def identify(
    system: System,
    data: IdentLog,
    fit: Sequence[str] | None = None,
    *,
    angle_resolution: float = 2 * math.pi / 2048,
    cart_resolution: float = 1e-5,
    substeps: int = 4,
    max_iter: int = 200,
) -> IdentResult:
    """Fit parameters of a cart-pendulum model to a log by multiple-shooting least squares.

    Parameters
    ----------
    system : System
        The model: a cart pendulum, or one with the speed loop
        (:func:`~swingup.models.with_speed_loop`, parameter ``tau``). Its parameter values are the
        start of the fit and the values of the parameters that are held.
    data : IdentLog
        The log (one angle per link of ``system``).
    fit : sequence of str, optional
        The parameters to fit (names of ``system.param_names``; default :func:`default_fit`).
    angle_resolution, cart_resolution : float
        One count of the angle and cart encoders (rad, m): the residuals of each are weighted by
        ``1 / count`` (the weights matter only when the log has the cart position; the intervals are
        scaled by the residual variance).
    substeps : int
        RK4 steps per sample interval.
    max_iter : int
        IPOPT iterations.

    Returns
    -------
    IdentResult

    Raises
    ------
    ConfigError
        A log that does not fit the model, unknown parameter names, or a set of parameters that is
        not identifiable from the log (the sensitivity matrix is rank deficient).
    SolverError
        When IPOPT does not converge or a fitted value leaves the physical range.
    """
    if not is_cart_pendulum(system):
        raise ConfigError(f"identification needs a cart-pendulum model, got {system.name!r}")
    _, links = links_from_params(system.params)
    nl = len(links)
    if data.n_links != nl:
        raise ConfigError(f"{data.source}: {data.n_links} link angles, the model {system.name!r} has {nl} links: give phi1 ... phi{nl}")
    if substeps < 1:
        raise ConfigError(f"substeps must be at least 1, got {substeps}")
    if data.t.shape[0] > MAX_SAMPLES:
        raise ConfigError(f"{data.source}: {data.t.shape[0]} samples; one fit takes at most {MAX_SAMPLES}: cut the log to the swings or thin it")
    if not (angle_resolution > 0 and cart_resolution > 0):
        raise ConfigError("the encoder resolutions must be positive")
    fit = tuple(fit) if fit is not None else default_fit(system)
    idx = _check_fit(system, fit)
    p0 = np.asarray(system.param_values, dtype=float).copy()
    scale = _scales(p0, idx)
    F = _rk4(system, substeps)
    t, Y = data.t, data.angles
    K, n = t.shape[0], system.n_states
    H = np.diff(t)
    U = np.zeros(K) if data.u is None else data.u
    ix, idx_dx = 2 * nl, 2 * nl + 1
    aware = is_speed_loop_model(system)
    rows = [2 * i for i in range(nl)] + ([ix] if data.x is not None else [])
    meas = Y if data.x is None else np.column_stack([Y, data.x])
    weight = np.array([1.0 / angle_resolution] * nl + ([1.0 / cart_resolution] if data.x is not None else []))
    free = list(range(2 * nl))
    if data.x is not None:
        free += [ix, idx_dx]
    if aware:
        free = sorted(set(free) | {idx_dx, n - 1})
    # the start: the measured positions, their finite-difference rates, the cart from the input
    X0 = np.zeros((K, n))
    X0[:, : 2 * nl : 2] = Y
    X0[:, 1 : 2 * nl : 2] = _rate_guess(t, Y)
    if data.x is not None:
        X0[:, ix] = data.x
        X0[:, idx_dx] = _rate_guess(t, data.x)
    else:
        X0[:, idx_dx] = np.concatenate([[0.0], np.cumsum(H * U[:-1])])
        X0[:, ix] = np.concatenate([[0.0], np.cumsum(H * X0[:-1, idx_dx])])
    if aware:
        X0[:, n - 1] = X0[:, idx_dx]
    labels = [f"{system.state_names[j]}(0)" for j in free] + list(fit)
    # identifiability at the start (single-shooting sensitivity from the measured start)
    Xsim = _simulate(F, X0[0], U, H, p0)
    if not np.all(np.isfinite(Xsim)):
        raise SolverError("the model's response from the log's start is not finite; check the model's starting values")
    W = np.tile(weight, K)[:, None]
    _refuse_if_unidentifiable(W * _sensitivity(F, Xsim, U, H, p0, idx, free, rows, scale), labels, fit)

    # multiple shooting: states at every sample, continuity constraints, scaled parameters; the cart's
    # states in units of the cart count per angle count, so that both kinds of residual are alike
    D = np.ones(n)
    D[2 * nl :] = cart_resolution / angle_resolution
    Dm = ca.repmat(ca.DM(D), 1, K)
    Zv = ca.MX.sym("Z", n, K)
    Xv = Zv * Dm
    th = ca.MX.sym("theta", len(idx))
    parts = [ca.MX(float(v)) for v in p0]
    for j, i in enumerate(idx):
        parts[i] = th[j] * scale[j]
    pvec = ca.vertcat(*parts)
    nxt = F.map(K - 1)(Xv[:, : K - 1], ca.DM(U[:-1]).T, ca.repmat(pvec, 1, K - 1), ca.DM(H).T)
    g = ca.vec((nxt - Xv[:, 1:]) / Dm[:, 1:])
    res = ca.vec((Xv[rows, :] - ca.DM(meas.T)) * ca.repmat(ca.DM(weight), 1, K))
    w = ca.vertcat(ca.vec(Zv), th)
    nlp: dict[str, Any] = {"x": w, "f": 0.5 * ca.sumsqr(res), "g": g}
    opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter, "ipopt.sb": "yes",
                            "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-8, "ipopt.acceptable_iter": 2}
    solver = ca.nlpsol("identify", "ipopt", nlp, opts)
    w0 = np.concatenate([(X0 / D).ravel(), p0[idx] / scale])
    # states that do not enter the measurements are pinned at the start
    lbw, ubw = np.full(w0.size, -np.inf), np.full(w0.size, np.inf)
    pinned = [j for j in range(n) if j not in free]
    lbw[pinned] = ubw[pinned] = X0[0, pinned] / D[pinned]
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    if not stats.get("success", False):
        raise SolverError(f"the identification did not converge ({stats.get('return_status')}); check the log and the model's starting values")
    wopt = np.asarray(sol["x"]).ravel()
    X = wopt[: n * K].reshape(K, n) * D
    theta = wopt[n * K :] * scale
    p = p0.copy()
    p[idx] = theta
    fitted = {k: float(v) for k, v in zip(fit, theta, strict=True)}
    bad = [k for k, v in fitted.items() if v < 0 and (k == "tau" or k.rstrip("0123456789") in ("L", "a", "m", "J", "d"))]
    if bad:
        raise SolverError(
            f"the fit gives negative {', '.join(bad)}: the log does not support the model with the held values "
            "(check them, the angle signs and units)"
        )
    r = ((X[:, rows] - meas) * weight).ravel()
    S = W * _sensitivity(F, X, U, H, p, idx, free, rows, scale)
    rank, info_inv = _refuse_if_unidentifiable(S, labels, fit)
    s2 = float(r @ r) / max(r.size - S.shape[1], 1)
    m = len(free)
    cov = s2 * info_inv[m:, m:] * np.outer(scale, scale)
    se = np.sqrt(np.diag(cov))
    ang = (X[:, rows[:nl]] - Y).ravel()
    rms = math.sqrt(float(ang @ ang) / ang.size)
    log.info("identified %s from %d samples: angle rms %.3g rad", ", ".join(fit), K, rms)
    return IdentResult(
        names=fit,
        values=fitted,
        nominal={k: float(p0[i]) for k, i in zip(fit, idx, strict=True)},
        stderr={k: float(v) for k, v in zip(fit, se, strict=True)},
        covariance=cov,
        t=t,
        data=Y,
        fit=X[:, rows[:nl]],
        rms=rms,
        rank=rank,
        system=system.with_params(**fitted),
        source=data.source,
        info={"iterations": int(stats.get("iter_count", 0)), "initial_state": dict(zip(system.state_names, X[0].tolist(), strict=True)),
              "cart_rms_m": (math.sqrt(float(np.mean((X[:, ix] - data.x) ** 2))) if data.x is not None else None)},
    )
