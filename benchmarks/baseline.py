"""Literal baseline: the paper's finite-horizon LQR procedure, translated line by line.

This module is a plain Python translation of the MATLAB procedure of the paper's section
"Algorithm for computation of finite-horizon LQR" and of its MIL simulation:

* ``care(A0, B0, Q, R)`` for the upright position  ->  :func:`baseline_care`;
* the ``getlinsys`` listing (``interp1`` of the reference ``u`` and ``x1``, Jacobians ``A`` and
  ``B`` of eq. (19)-(22))  ->  :func:`getlinsys`;
* the ``riccatiEquation`` listing (16-vector reshaped to 4x4 in MATLAB column-major order,
  ``dZ = -(Z A + A' Z - Z B inv(R) B' Z + Q)``, back to a column)  ->  :func:`riccati_equation`;
* ``ode45(@riccatiEquation, tf:-0.001:ti, S, opt)``, ``flipud`` and the ``for k=1:length(t)``
  gain loop ``K(k,:) = -inv(R) B' P``  ->  :func:`baseline_tvlqr`;
* the Simulink model (eq. (19)-(22), fixed step 1 ms, ``ode4``) with the 2-DOF controller
  ``u = u_ref + K (x - x_ref)``  ->  :func:`plant_rhs`, :func:`baseline_controller_step`,
  :func:`baseline_simulate`.

It is deliberately written the straightforward way the paper does it (a Python callback per
right-hand-side evaluation, ``np.interp`` at every call, an explicit Python loop over the time
grid), because the benchmarks use it as the reference point for the project's fast
implementation. It is also an independent check of that implementation, so it must be correct;
it depends on numpy and scipy only and imports nothing from ``swingup``.

Conventions
-----------
* State ``x = (x1, x2, x3, x4)`` = (pendulum angle from the upright position [rad], angular
  speed [rad/s], cart position [m], cart speed [m/s]); input ``u`` = cart acceleration [m/s^2].
* Gains have the paper's sign (eq. (11)): ``u = u_ref + K (x - x_ref)`` with
  ``K = -inv(R) B' P``.
* The paper's listing uses ``g = 10``; here ``g`` is a parameter with default 9.81 (the
  project's model). ``l = 0.15`` and ``b = 0.07`` as in the listing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

__all__ = [
    "PaperReference",
    "getlinsys",
    "riccati_equation",
    "baseline_care",
    "baseline_tvlqr",
    "plant_rhs",
    "baseline_controller_step",
    "baseline_simulate",
    "matlab_colon",
]

L_DEFAULT = 0.15  # pivot to centre of mass (m), the listing's l
B_DEFAULT = 0.07  # friction term b (1/s), the listing's b
G_DEFAULT = 9.81  # gravity (m/s^2); the listing has g = 10


@dataclass
class PaperReference:
    """Reference trajectory and reference input on a common time grid.

    The counterpart of the paper's Simulink time series ``u_opt``, ``x1_opt``, ``x2_opt``, ...
    (e.g. PyTrajectory output, 10 ms step). Values between grid points are obtained by linear
    interpolation (``np.interp`` in place of ``interp1``); outside the grid ``np.interp`` holds
    the first/last value.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Strictly increasing time grid [s].
    x1, x2, x3, x4 : ndarray, shape (N,)
        Reference states: angle [rad], angular speed [rad/s], cart position [m],
        cart speed [m/s].
    u : ndarray, shape (N,)
        Reference input (cart acceleration) [m/s^2].
    """

    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    x3: np.ndarray
    x4: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        for name in ("t", "x1", "x2", "x3", "x4", "u"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        n = self.t.shape[0]
        for name in ("x1", "x2", "x3", "x4", "u"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"PaperReference.{name} must have the length of t ({n})")
        if n < 2 or np.any(np.diff(self.t) <= 0.0):
            raise ValueError("PaperReference.t must be strictly increasing with at least 2 points")


def getlinsys(
    t: float,
    ref: PaperReference,
    l: float = L_DEFAULT,
    b: float = B_DEFAULT,
    g: float = G_DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of eq. (19)-(22) along the reference at time ``t`` (the paper's ``getlinsys``).

    Parameters
    ----------
    t : float
        Time [s] at which the reference is interpolated.
    ref : PaperReference
        Reference trajectory and input.
    l, b, g : float
        Pendulum length to the centre of mass [m], friction term [1/s], gravity [m/s^2].

    Returns
    -------
    A : ndarray, shape (4, 4)
    B : ndarray, shape (4, 1)

    Notes
    -----
    As in the listing, ``x2`` is interpolated too although the Jacobians do not depend on it.
    """
    uopt_current = np.interp(t, ref.t, ref.u)  # reference control (u)
    x1opt_current = np.interp(t, ref.t, ref.x1)  # reference trajectory (x1)
    _x2opt_current = np.interp(t, ref.t, ref.x2)  # reference trajectory (x2), unused as in the listing
    # A, B: Jacobi matrices
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [
                3 / 4 * g / l * np.cos(x1opt_current) - 3 / 4 * 1 / l * uopt_current * np.sin(x1opt_current),
                -b,
                0.0,
                0.0,
            ],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )
    B = np.array([[0.0], [3 / 4 * 1 / l * np.cos(x1opt_current)], [0.0], [1.0]])
    return A, B


def riccati_equation(
    t: float,
    P: np.ndarray,
    ref: PaperReference,
    Q: np.ndarray,
    R,
    l: float = L_DEFAULT,
    b: float = B_DEFAULT,
    g: float = G_DEFAULT,
) -> np.ndarray:
    """Right-hand side of the differential Riccati equation (9) (the paper's ``riccatiEquation``).

    Parameters
    ----------
    t : float
        Time [s].
    P : ndarray, shape (16,)
        The solution stacked as a column in MATLAB (column-major) order.
    ref : PaperReference
        Reference along which the system is linearised (:func:`getlinsys`).
    Q : ndarray, shape (4, 4)
        State weight.
    R : float or ndarray, shape (1, 1)
        Input weight.
    l, b, g : float
        Model parameters passed to :func:`getlinsys`.

    Returns
    -------
    dP : ndarray, shape (16,)
        ``dZ = -(Z A + A' Z - Z B inv(R) B' Z + Q)`` stacked column-major.
    """
    A, B = getlinsys(t, ref, l, b, g)
    Rm = np.atleast_2d(np.asarray(R, dtype=float))
    Z = np.reshape(P, (4, 4), order="F")  # rear. into 4 x 4 matrix
    dZ = -(Z @ A + A.T @ Z - Z @ B @ np.linalg.inv(Rm) @ B.T @ Z + Q)  # solut.
    dP = np.reshape(dZ, (16,), order="F")  # rear. to col. vect.
    return dP


def baseline_care(A0: np.ndarray, B0: np.ndarray, Q: np.ndarray, R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Infinite-horizon LQR at one operating point (MATLAB's ``care``).

    Parameters
    ----------
    A0 : ndarray, shape (4, 4)
    B0 : ndarray, shape (4, 1)
        Linearisation at the operating point (the upright position in the paper).
    Q : ndarray, shape (4, 4)
    R : float or ndarray, shape (1, 1)

    Returns
    -------
    P : ndarray, shape (4, 4)
        Stabilising solution of ``A' P + P A - P B inv(R) B' P + Q = 0``.
    K : ndarray, shape (1, 4)
        Gain with the paper's sign, ``K = -inv(R) B' P`` (``u = K x``).
    eig : ndarray, shape (4,)
        Closed-loop eigenvalues, eigenvalues of ``A0 + B0 K``.
    """
    A0 = np.asarray(A0, dtype=float)
    B0 = np.asarray(B0, dtype=float).reshape(A0.shape[0], -1)
    Rm = np.atleast_2d(np.asarray(R, dtype=float))
    P = solve_continuous_are(A0, B0, np.asarray(Q, dtype=float), Rm)
    K = -np.linalg.inv(Rm) @ B0.T @ P
    eig = np.linalg.eigvals(A0 + B0 @ K)
    return P, K, eig


def matlab_colon(a: float, step: float, b: float) -> np.ndarray:
    """The MATLAB colon ``a:step:b`` (``step`` may be negative).

    The number of intervals is ``floor((b - a) / step)`` up to a relative tolerance of a few
    ulps, so that e.g. ``0.3:-0.1:0`` has 4 elements; when ``(b - a) / step`` is (numerically)
    an integer the last element is exactly ``b``.

    Parameters
    ----------
    a, step, b : float

    Returns
    -------
    ndarray, shape (n + 1,)
    """
    if step == 0.0 or (b - a) / step < 0.0:
        return np.empty(0)
    ratio = (b - a) / step
    n_exact = np.rint(ratio)
    tol = 1e-10 * max(1.0, abs(ratio))
    if abs(ratio - n_exact) <= tol:
        n = int(n_exact)
        out = a + step * np.arange(n + 1, dtype=float)
        out[-1] = b
    else:
        n = int(np.floor(ratio))
        out = a + step * np.arange(n + 1, dtype=float)
    return out


def baseline_tvlqr(
    ref: PaperReference,
    Q: np.ndarray,
    R,
    S: np.ndarray,
    ti: float,
    tf: float,
    dt: float = 0.001,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    method: str = "RK45",
    l: float = L_DEFAULT,
    b: float = B_DEFAULT,
    g: float = G_DEFAULT,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finite-horizon time-varying LQR along ``ref`` (the paper's ``ode45`` call and ``K`` loop).

    Integrates the differential Riccati equation backward from ``P(tf) = S`` with
    ``solve_ivp`` (``ode45`` with ``AbsTol = RelTol = 1e-8``) and output times
    ``tf:-dt:ti``, flips the result to ascending time, then computes
    ``K(k,:) = -inv(R) B(t_k)' P(t_k)`` in a loop over the grid.

    Parameters
    ----------
    ref : PaperReference
        Reference trajectory and input.
    Q : ndarray, shape (4, 4)
        State weight.
    R : float or ndarray, shape (1, 1)
        Input weight.
    S : ndarray, shape (4, 4)
        Terminal value ``P(tf)`` (the CARE solution in the paper).
    ti, tf : float
        Start and end of the horizon [s], ``ti < tf``.
    dt : float, optional
        Output step [s] (1 ms in the paper).
    rtol, atol : float, optional
        Integrator tolerances.
    method : str, optional
        ``solve_ivp`` method; ``"RK45"`` (Dormand-Prince, as ``ode45``).
    l, b, g : float, optional
        Model parameters.

    Returns
    -------
    t : ndarray, shape (N,)
        Ascending time grid, ``t[0] = ti`` and ``t[-1] = tf`` when ``(tf - ti) / dt`` is an
        integer (otherwise it starts at the last point of ``tf:-dt:ti``).
    P : ndarray, shape (N, 4, 4)
        Riccati solution on the grid.
    K : ndarray, shape (N, 4)
        Gains with the paper's sign, ``u = u_ref + K (x - x_ref)``.

    Raises
    ------
    RuntimeError
        If the integration fails.
    """
    t_eval = matlab_colon(float(tf), -float(dt), float(ti))
    S0 = np.reshape(np.asarray(S, dtype=float), (16,), order="F")  # S = reshape(Plqr, 16, 1)
    sol = solve_ivp(
        riccati_equation,
        (float(tf), float(t_eval[-1])),
        S0,
        method=method,
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
        args=(ref, np.asarray(Q, dtype=float), R, l, b, g),
    )
    if not sol.success:
        raise RuntimeError(f"Riccati integration failed: {sol.message}")
    t = np.flipud(sol.t)  # t = flipud(t)
    P_rows = np.flipud(sol.y.T)  # P = flipud(P), one 16-row per time
    Rm = np.atleast_2d(np.asarray(R, dtype=float))
    N = t.shape[0]
    P = np.empty((N, 4, 4))
    K = np.empty((N, 4))
    for k in range(N):
        A, B = getlinsys(t[k], ref, l, b, g)
        Ptmp = np.reshape(P_rows[k, :], (4, 4), order="F")
        P[k] = Ptmp
        K[k, :] = (-np.linalg.inv(Rm) @ B.T @ Ptmp)[0]
    return t, P, K


def plant_rhs(
    x: np.ndarray,
    u: float,
    l: float = L_DEFAULT,
    b: float = B_DEFAULT,
    g: float = G_DEFAULT,
) -> np.ndarray:
    """The pendulum on the cart, eq. (19)-(22).

    Parameters
    ----------
    x : ndarray, shape (4,)
        State (angle from upright, angular speed, cart position, cart speed).
    u : float
        Cart acceleration [m/s^2].
    l, b, g : float, optional
        Model parameters.

    Returns
    -------
    dx : ndarray, shape (4,)
    """
    x1, x2, x3, x4 = x
    dx1 = x2  # (19)
    dx2 = 3 / 4 * g / l * np.sin(x1) + 3 / 4 * 1 / l * u * np.cos(x1) - b * x2  # (20)
    dx3 = x4  # (21)
    dx4 = u  # (22)
    return np.array([dx1, dx2, dx3, dx4])


def baseline_controller_step(
    t: float,
    x: np.ndarray,
    ref: PaperReference,
    t_table: np.ndarray,
    K_table: np.ndarray,
    closed_loop: bool = True,
) -> float:
    """The 2-DOF controller at one time and state, ``u = u_ref(t) + K(t) (x - x_ref(t))``.

    ``x_ref``, ``u_ref`` and every gain component are interpolated with ``np.interp``; after
    the last grid point ``np.interp`` holds the last value (the paper keeps the last gains,
    i.e. the infinite-horizon LQR, and the final reference after the swing-up). The angle
    error ``x1 - x1_ref`` is wrapped to (-pi, pi].

    Parameters
    ----------
    t : float
        Time [s].
    x : ndarray, shape (4,)
        Measured state.
    ref : PaperReference
        Reference trajectory and input.
    t_table : ndarray, shape (N,)
        Ascending time grid of the gains (e.g. ``t`` of :func:`baseline_tvlqr`).
    K_table : ndarray, shape (N, 4)
        Gains on ``t_table``.
    closed_loop : bool, optional
        When False, return the feed-forward ``u_ref(t)`` only.

    Returns
    -------
    u : float
    """
    u_ref = np.interp(t, ref.t, ref.u)
    if not closed_loop:
        return float(u_ref)
    x_ref = np.array(
        [
            np.interp(t, ref.t, ref.x1),
            np.interp(t, ref.t, ref.x2),
            np.interp(t, ref.t, ref.x3),
            np.interp(t, ref.t, ref.x4),
        ]
    )
    K = np.array([np.interp(t, t_table, K_table[:, j]) for j in range(4)])
    e = np.asarray(x, dtype=float) - x_ref
    e[0] = np.pi - np.mod(np.pi - e[0], 2.0 * np.pi)  # wrap the angle error to (-pi, pi]
    return float(u_ref + K @ e)


def baseline_simulate(
    ref: PaperReference,
    t_table: np.ndarray,
    K_table: np.ndarray,
    x0: np.ndarray,
    t_end: float,
    dt: float = 1e-3,
    closed_loop: bool = True,
    l: float = L_DEFAULT,
    b: float = B_DEFAULT,
    g: float = G_DEFAULT,
) -> dict[str, np.ndarray]:
    """MIL simulation as in Simulink: fixed step ``dt``, classical RK4 (``ode4``).

    At each step ``k`` (``t_k = k dt``) the controller (:func:`baseline_controller_step`)
    computes ``u_k`` from ``x_k``; ``u_k`` is held over ``[t_k, t_k + dt]`` and the plant
    (:func:`plant_rhs`) is advanced by one RK4 step.

    Parameters
    ----------
    ref : PaperReference
        Reference trajectory and input.
    t_table : ndarray, shape (N,)
        Ascending time grid of the gains.
    K_table : ndarray, shape (N, 4)
        Gains on ``t_table`` (paper's sign).
    x0 : ndarray, shape (4,)
        Initial state at ``t = 0``.
    t_end : float
        Final time [s]; the number of steps is ``M = round(t_end / dt)``.
    dt : float, optional
        Fixed step [s].
    closed_loop : bool, optional
        If False, apply the feed-forward ``u_ref`` only (open loop).
    l, b, g : float, optional
        Model parameters.

    Returns
    -------
    dict
        ``"t"``: ndarray (M + 1,), the times ``k dt``;
        ``"x"``: ndarray (M + 1, 4), the state at those times (``x[0] = x0``);
        ``"u"``: ndarray (M,), the input held over ``[t_k, t_{k+1}]``.
    """
    M = int(round(float(t_end) / dt))
    t = np.arange(M + 1, dtype=float) * dt
    x = np.empty((M + 1, 4))
    u = np.empty(M)
    x[0] = np.asarray(x0, dtype=float)
    t_table = np.asarray(t_table, dtype=float)
    K_table = np.asarray(K_table, dtype=float)
    for k in range(M):
        t_k = k * dt
        xk = x[k]
        uk = baseline_controller_step(t_k, xk, ref, t_table, K_table, closed_loop)
        k1 = plant_rhs(xk, uk, l, b, g)
        k2 = plant_rhs(xk + 0.5 * dt * k1, uk, l, b, g)
        k3 = plant_rhs(xk + 0.5 * dt * k2, uk, l, b, g)
        k4 = plant_rhs(xk + dt * k3, uk, l, b, g)
        x[k + 1] = xk + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        u[k] = uk
    return {"t": t, "x": x, "u": u}
