"""Rotary (Furuta) pendulum swing-up: a user-defined plant derived by Lagrange in CasADi.

A horizontal arm of length ``r`` turns about a vertical axis (motor torque ``tau``); a pendulum of
mass ``m``, centre of mass at ``l`` from its pivot and inertia ``Jc`` about its centre (a thin rod)
swings at the arm's tip in the plane perpendicular to the arm. States
``[theta, dtheta, alpha, dalpha]``: arm angle, pendulum angle from the upright vertical (0 up, pi
hanging). With the arm's inertia ``Ja`` about the axis, the kinetic and potential energies are::

    T = 1/2 Ja theta'^2 + 1/2 m |v_c|^2 + 1/2 Jc (alpha'^2 + theta'^2 sin(alpha)^2)
    V = m g l cos(alpha)

where ``v_c`` is the velocity of the pendulum's centre, ``p_c = r e_r + l (sin(alpha) e_t +
cos(alpha) e_z)`` with ``e_r = (cos theta, sin theta, 0)``, ``e_t = (-sin theta, cos theta, 0)``.
The right-hand side below forms the Lagrangian from these expressions and lets CasADi
differentiate it (``M(q) q'' = dL/dq - d2L/dq'dq q' + tau_gen``); viscous friction ``b_a``, ``b_p``
acts on both joints.

The transition: hanging at rest to upright at rest in ``T = 1.5 s``, ``|tau| <= 0.25 N m`` and the
arm within ``|theta| <= 2.5 rad`` (cable). Run ``python examples/furuta.py``: it prints the metrics
and writes figures into ``out/furuta/``; as a plant file, ``swingup run --plant-file
examples/furuta.py`` runs the same case.
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np

from swingup.models import System
from swingup.pipeline import Case, design
from swingup.trajectory import CollocationOptions, RetryOptions, TransitionProblem

PARAMS = {
    "r": 0.085, "Ja": 0.095 * 0.085**2 / 3, "m": 0.024, "l": 0.129 / 2, "Jc": 0.024 * 0.129**2 / 12,
    "b_a": 5e-4, "b_p": 5e-5, "g": 9.81,
}
T = 1.5
TAU_MAX = 0.25
ARM_MAX = 2.5


def rhs(x: ca.SX, u: ca.SX, p: dict) -> ca.SX:
    """The Furuta pendulum's right-hand side from its Lagrangian (CasADi expressions)."""
    theta, dtheta, alpha, dalpha = x[0], x[1], x[2], x[3]
    q, dq = ca.vertcat(theta, alpha), ca.vertcat(dtheta, dalpha)
    e_r = ca.vertcat(ca.cos(theta), ca.sin(theta), 0)
    e_t = ca.vertcat(-ca.sin(theta), ca.cos(theta), 0)
    e_z = ca.vertcat(0, 0, 1)
    pc = p["r"] * e_r + p["l"] * (ca.sin(alpha) * e_t + ca.cos(alpha) * e_z)
    vc = ca.jtimes(pc, q, dq)
    kin = 0.5 * p["Ja"] * dtheta**2 + 0.5 * p["m"] * ca.dot(vc, vc) + 0.5 * p["Jc"] * (dalpha**2 + dtheta**2 * ca.sin(alpha) ** 2)
    pot = p["m"] * p["g"] * p["l"] * ca.cos(alpha)
    lag = kin - pot
    M = ca.hessian(kin, dq)[0]
    dL_dq = ca.gradient(lag, q)
    dL_ddq = ca.gradient(lag, dq)
    tau = ca.vertcat(u[0] - p["b_a"] * dtheta, -p["b_p"] * dalpha)
    ddq = ca.solve(M, dL_dq - ca.jacobian(dL_ddq, q) @ dq + tau)
    return ca.vertcat(dtheta, ddq[0], dalpha, ddq[1])


def furuta() -> System:
    """The Furuta pendulum as a :class:`~swingup.models.System`."""
    return System.from_callable(
        rhs, states=["theta", "dtheta", "alpha", "dalpha"], inputs=["tau"], params=PARAMS, angles=["alpha"], name="furuta"
    )


# what a plant file defines (`swingup run --plant-file examples/furuta.py`, swingup.io.plant_file)
Q = np.diag([10.0, 0.1, 10.0, 0.1])
R = np.array([[100.0]])
t_end = T + 2.5
n_intervals = int(round(T / 0.01))


def system() -> System:
    """The plant of this plant file."""
    return furuta()


def problem(plant: System | None = None) -> TransitionProblem:
    """The transition: hanging -> upright, rest to rest, ``|tau| <= 0.25 N m``, ``|theta| <= 2.5 rad``."""
    return TransitionProblem(
        system=plant if plant is not None else furuta(),
        x0=[0.0, 0.0, np.pi, 0.0],
        xT=[0.0, 0.0, 0.0, 0.0],
        T=T,
        u_bounds=(-TAU_MAX, TAU_MAX),
        state_bounds={"theta": (-ARM_MAX, ARM_MAX)},
    )


def build_case() -> Case:
    """The Furuta swing-up case."""
    return Case(
        name="furuta",
        problem=problem(),
        Q=Q,
        R=R,
        t_end=t_end,
        collocation=CollocationOptions(n_intervals=n_intervals),
        robust=RetryOptions(),
    )


def main(out_dir: str | Path = "out/furuta") -> dict:
    """Design, simulate open and closed loop, print the metrics and save the figures."""
    from swingup.viz import save_figures

    d = design(build_case())
    metrics = d.verify()
    figures = save_figures(d, d.simulate(), d.simulate(closed_loop=False), out_dir)
    metrics["figures"] = {k: str(p) for k, p in figures.items()}
    for k, v in metrics.items():
        print(f"{k}: {v}")
    return metrics


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out/furuta")
