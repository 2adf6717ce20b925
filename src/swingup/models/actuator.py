"""The cart-pendulum model augmented with the rig's speed loop (the paper's Figs. 3-4).

On the rig the controller's acceleration ``u`` is integrated to a speed set-point ``v_sp``, and a fast
PI speed loop makes the cart speed follow it like ``1 / (tau s + 1)``. The augmented model has the
state ``[..., x, dx, vsp]`` (``vsp`` appended after ``dx``), the input ``u = d vsp / dt`` and the cart
acceleration ``(vsp - dx) / tau``:

    ``x' = f(x, (vsp - dx) / tau, p)``,   ``vsp' = u``.

``tau`` is the last parameter, so a design on this model (trajectory and TV-LQR) sees the lag, and
plants with another ``tau`` reuse the same compiled functions (:meth:`System.with_params`).

This module augments a :class:`System` only; the actuator-aware variant of a design case is the
pipeline's (:func:`swingup.pipeline.apparatus.actuator_aware_case`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ConfigError, ShapeError
from .system import System

SPEED_STATE = "vsp"
"""Name of the appended state (the speed set-point, the integral of ``u``)."""


def is_speed_loop_model(system: System) -> bool:
    """Whether ``system`` was built by :func:`with_speed_loop`."""
    return system.info.get("actuator") == "speed_loop"


def base_model(system: System) -> System:
    """The model without the speed loop (``system`` itself when it has none), at its parameter values."""
    if not is_speed_loop_model(system):
        return system
    base: System = system.info["base_system"]
    values = {k: v for k, v in system.params.items() if k != "tau"}
    return base.with_params(**values)


def with_speed_loop(system: System, tau: float, *, name: str | None = None) -> System:
    """The model augmented with the speed loop ``1 / (tau s + 1)`` driven by the integral of ``u``.

    Parameters
    ----------
    system : System
        A model whose single input accelerates a rate state (:attr:`InputInfo.accelerates`; the
        cart-pendulum family's ``u`` accelerates the cart speed ``dx``).
    tau : float
        Time constant of the speed loop (s), the nominal value of the new parameter ``tau``.
    name : str, optional
        Name of the new system (default ``"<name>_speed_loop"``).

    Returns
    -------
    System
        States ``system.state_names + ("vsp",)``, input ``u`` (the set-point's rate, m/s^2),
        parameters ``system.param_names + ("tau",)``.

    Raises
    ------
    ShapeError
        For a model with more than one input, whose input accelerates no rate state, or already augmented.
    ConfigError
        For ``tau <= 0``.

    Examples
    --------
    >>> from swingup.models import paper_pendulum
    >>> from swingup.models import with_speed_loop
    >>> aug = with_speed_loop(paper_pendulum(), 0.01)
    >>> aug.state_names, aug.f([0, 0, 0, 0, 1.0], [0.0]).tolist()[-2:]
    (('phi1', 'dphi1', 'x', 'dx', 'vsp'), [100.0, 0.0])
    """
    if is_speed_loop_model(system):
        raise ShapeError(f"{system.name!r} already includes the speed loop")
    if system.n_inputs != 1:
        raise ShapeError(f"the speed loop drives one input (the cart acceleration); {system.name!r} has {system.n_inputs}")
    rate = system.inputs[0].accelerates
    if rate is None:
        raise ShapeError(
            f"the speed loop acts on the rate state the input accelerates (the cart speed 'dx'); the input of {system.name!r} "
            "accelerates none (declare it: accelerates={'u': 'dx'})"
        )
    if SPEED_STATE in system.state_names or "tau" in system.param_names:
        raise ShapeError(f"{system.name!r} already has a state {SPEED_STATE!r} or a parameter 'tau'")
    if not (np.isfinite(tau) and tau > 0):
        raise ConfigError(f"the speed-loop time constant tau must be positive, got {tau}")
    vsp = ca.SX.sym(SPEED_STATE)
    tau_s = ca.SX.sym("tau")
    u = ca.SX.sym("u_sp", 1)
    dx = system.x_sym[system.state_index(rate)]
    accel = (vsp - dx) / tau_s
    f = ca.substitute(system.f_expr, system.u_sym, ca.vertcat(accel))
    x_aug = ca.vertcat(system.x_sym, vsp)
    p_aug = ca.vertcat(system.p_sym, tau_s)
    uname = system.input_names[0]
    info = dict(system.info)
    info.update({"actuator": "speed_loop", "base_system": system, "added_params": ("tau",)})
    return System.from_expressions(
        x_aug,
        u,
        p_aug,
        ca.vertcat(f, u),
        state_names=[*system.state_names, SPEED_STATE],
        input_names=list(system.input_names),
        param_names=[*system.param_names, "tau"],
        param_values=[*system.param_values.tolist(), float(tau)],
        angles=[*system.angle_states, False],
        rates={st.name: st.rate_of for st in system.states if st.rate_of is not None},
        kinds={**{st.name: st.kind for st in system.states}, SPEED_STATE: "other"},
        units={**{st.name: st.unit for st in system.states}, SPEED_STATE: "m/s", uname: "m/s^2"},
        labels={**{st.name: st.label for st in system.states}, SPEED_STATE: "speed set-point", uname: "set-point rate"},
        symbols={**{st.name: st.symbol for st in system.states}, SPEED_STATE: r"v_{\mathrm{sp}}", uname: r"\dot v_{\mathrm{sp}}"},
        name=name or f"{system.name}_speed_loop",
        info=info,
    )
