"""Acrobot swing-up with the 2-DOF controller: a user-defined plant through the whole pipeline.

The acrobot is two links in a vertical plane, a passive shoulder and a motor at the elbow.
States ``[th1, dth1, th2, dth2]``: ``th1`` is link 1's angle from the upright vertical (0 up, pi
hanging), ``th2`` link 2's angle relative to link 1; input ``tau`` (N m) at the elbow. With
``h = m2 l1 lc2 sin(th2)`` the equations of motion are (Spong's, with angles from the top)::

    M11 th1'' + M12 th2'' - h (2 th1' th2' + th2'^2) + dV/dth1 = -b th1'
    M12 th1'' + M22 th2'' + h th1'^2                 + dV/dth2 = tau - b th2'

    M11 = I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos th2)
    M12 = I2 + m2 (lc2^2 + l1 lc2 cos th2),   M22 = I2 + m2 lc2^2
    V = g ((m1 lc1 + m2 l1) cos th1 + m2 lc2 cos(th1 + th2))

The transition goes from hanging at rest to upright at rest in ``T = 4 s`` with ``|tau| <= 15 N m``.

Run ``python examples/acrobot.py`` to solve, design and simulate; it prints the metrics and writes
figures into ``out/acrobot/`` (:func:`swingup.viz.save_figures`). It is a plant file as well
(``system()``, ``problem()``, ``Q``, ``R``): ``swingup run --plant-file examples/acrobot.py`` runs the
same case end to end.
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np

from swingup.models import System
from swingup.pipeline import Case, design
from swingup.trajectory import CollocationOptions, RetryOptions, TransitionProblem

PARAMS = {"m1": 1.0, "m2": 1.0, "l1": 1.0, "lc1": 0.5, "lc2": 0.5, "I1": 1.0 / 12, "I2": 1.0 / 12, "b": 0.02, "g": 9.81}
T = 4.0
TAU_MAX = 15.0


def rhs(x: ca.SX, u: ca.SX, p: dict) -> list:
    """The acrobot's right-hand side (CasADi expressions)."""
    th1, dth1, th2, dth2 = x[0], x[1], x[2], x[3]
    m1, m2, l1, lc1, lc2, I1, I2, b, g = (p[k] for k in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "b", "g"))
    c2 = ca.cos(th2)
    M11 = I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2)
    M12 = I2 + m2 * (lc2**2 + l1 * lc2 * c2)
    M22 = I2 + m2 * lc2**2
    h = m2 * l1 * lc2 * ca.sin(th2)
    dV1 = -g * ((m1 * lc1 + m2 * l1) * ca.sin(th1) + m2 * lc2 * ca.sin(th1 + th2))
    dV2 = -g * m2 * lc2 * ca.sin(th1 + th2)
    r1 = h * (2 * dth1 * dth2 + dth2**2) - dV1 - b * dth1
    r2 = -h * dth1**2 - dV2 + u[0] - b * dth2
    det = M11 * M22 - M12**2
    ddth1 = (M22 * r1 - M12 * r2) / det
    ddth2 = (M11 * r2 - M12 * r1) / det
    return [dth1, ddth1, dth2, ddth2]


def acrobot() -> System:
    """The acrobot as a :class:`~swingup.models.System`."""
    return System.from_callable(
        rhs, states=["th1", "dth1", "th2", "dth2"], inputs=["tau"], params=PARAMS, angles=["th1", "th2"], name="acrobot"
    )


# what a plant file defines (`swingup run --plant-file examples/acrobot.py`, swingup.io.plant_file)
Q = np.diag([10.0, 1.0, 10.0, 1.0])
R = np.array([[0.1]])
t_end = T + 3.0
n_intervals = int(round(T / 0.02))


def system() -> System:
    """The plant of this plant file."""
    return acrobot()


def problem(plant: System | None = None) -> TransitionProblem:
    """The transition: hanging -> upright, rest to rest, ``|tau| <= 15 N m``."""
    return TransitionProblem(
        system=plant if plant is not None else acrobot(),
        x0=[np.pi, 0.0, 0.0, 0.0],
        xT=[0.0, 0.0, 0.0, 0.0],
        T=T,
        u_bounds=(-TAU_MAX, TAU_MAX),
    )


def build_case() -> Case:
    """The acrobot swing-up case: hanging -> upright, rest to rest."""
    return Case(
        name="acrobot",
        problem=problem(),
        Q=Q,
        R=R,
        t_end=t_end,
        collocation=CollocationOptions(n_intervals=n_intervals),
        robust=RetryOptions(),
    )


def main(out_dir: str | Path = "out/acrobot") -> dict:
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
    main(sys.argv[1] if len(sys.argv) > 1 else "out/acrobot")
