"""python-control interop: plants and controllers as ``control.NonlinearIOSystem`` blocks.

:func:`to_control` turns a :class:`~swingup.models.System` (a plant) or a
:class:`~swingup.control.TwoDofController` (a controller; also a design, a gain schedule or a loaded
design file, which give theirs) into a python-control input/output system (``pip install
'swingup[control]'``). The signals are named like the states and inputs, so ``control.interconnect``
wires a plant and its controller by name::

    import control as ct
    from swingup.interop import to_control

    d = design("paper")
    plant = to_control(d.system, dt=d.case.dt)   # the RK4 step with u held over 1 ms: a sampled plant
    ctrl = to_control(d)                         # the 2-DOF law, sampled every 1 ms (d.case.dt)
    loop = ct.interconnect([plant, ctrl], inputs=[], outputs=list(d.system.state_names))
    run = d.simulate()
    resp = ct.input_output_response(loop, run.t, 0.0, d.gains.x_ref[0])   # resp.outputs.T == run.x

**The timebase.** The 2-DOF controller is a sampled controller: it computes its command every
period (1 ms) and the drive holds it. python-control does not connect a discrete block to a
continuous one (``ValueError: Systems have incompatible timebases``) and has no sampled-data
simulation. The sound way, taken here, is the one the project's own simulations take: sample the
plant too. ``to_control(system, dt=...)`` is the plant over one period with the command held (a
zero-order hold), integrated by the same RK4 step as :func:`swingup.simulation.simulate`
(``substeps`` per period), so the discrete closed loop is :func:`~swingup.simulation.simulate`'s,
equal to rounding. ``to_control(system)`` (``dt=0``) is the continuous model ``x' = f(x, u)`` (for
``control.linearize`` or a continuous controller); ``to_control(controller, dt=0)`` the law as a
continuous static block: a loop of the two (solved by ``solve_ivp``) has no hold and differs from the
rig's by ``O(dt)``.

The parameters of a plant are python-control parameters, defaulting to the model's values
(``input_output_response(..., params={"m1": 0.12})`` runs it with another mass, as
``simulate(..., params=...)``). As in python-control, keys the plant does not have are left to the
other blocks of an interconnection.

Examples
--------
>>> import numpy as np
>>> from swingup.models import paper_pendulum
>>> plant = to_control(paper_pendulum())
>>> plant.nstates, plant.input_labels, plant.isctime()
(4, ['u'], True)
>>> xdot = plant.dynamics(0.0, np.array([0.1, 0.0, 0.0, 0.0]), np.array([1.0]))
>>> bool(np.allclose(xdot, paper_pendulum().f([0.1, 0.0, 0.0, 0.0], [1.0])))
True
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from .control.tables import TwoDofController
from .errors import ConfigError
from .models.system import System
from .simulation.ideal import check_substeps, held_input_step

__all__ = ["to_control"]


def _control_module() -> Any:
    """The ``control`` package (python-control), else :class:`ConfigError` saying how to install it."""
    try:
        import control
    except ImportError:
        raise ConfigError("the python-control interop needs python-control: pip install 'swingup[control]'") from None
    return control


def _dt(dt: object) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)) or not np.isfinite(dt) or dt < 0:
        raise ConfigError(f"dt must be 0 (continuous time) or a sampling period > 0 in seconds, got {dt!r}")
    return float(dt)


def _plant(system: System, dt: float, substeps: object, name: str | None) -> Any:
    ct = _control_module()
    defaults = system.params
    names = list(system.param_names)

    def params_of(params: Mapping[str, Any] | None) -> np.ndarray:
        given = params or {}
        return np.array([float(given.get(k, defaults[k])) for k in names], dtype=float)

    f = system.casadi_f
    if dt == 0:

        def update(t: float, x: np.ndarray, u: np.ndarray, params: Mapping[str, Any] | None) -> np.ndarray:
            return np.asarray(f(x, u, params_of(params))).reshape(-1)

    else:
        xs, us = ca.SX.sym("x", system.n_states), ca.SX.sym("u", system.n_inputs)
        ps = ca.SX.sym("p", int(system.p_sym.numel()))
        step = ca.Function("zoh_rk4", [xs, us, ps], [held_input_step(system, xs, us, ps, dt, check_substeps(substeps))])

        def update(t: float, x: np.ndarray, u: np.ndarray, params: Mapping[str, Any] | None) -> np.ndarray:
            return np.asarray(step(x, u, params_of(params))).reshape(-1)

    return ct.nlsys(
        update, None, states=list(system.state_names), inputs=list(system.input_names), outputs=list(system.state_names),
        params=defaults, dt=dt, name=name or system.name,
    )


def _controller(ctrl: TwoDofController, dt: float, state_names: Sequence[str] | None, input_names: Sequence[str] | None,
                name: str | None) -> Any:
    ct = _control_module()
    n, m = ctrl.n_states, ctrl.n_inputs
    states = [str(s) for s in state_names] if state_names is not None else [f"x{i}" for i in range(n)]
    inputs = [str(s) for s in input_names] if input_names is not None else [f"u{i}" for i in range(m)]
    if len(states) != n or len(inputs) != m:
        raise ConfigError(f"the controller has {n} states and {m} inputs; got {len(states)} state and {len(inputs)} input names")

    def law(t: float, x: np.ndarray, y: np.ndarray, params: Any) -> np.ndarray:
        return ctrl(float(t), np.asarray(y, dtype=float).reshape(-1))

    return ct.nlsys(None, law, inputs=states, outputs=inputs, dt=dt, name=name or "controller")


def _is_tables(obj: object) -> bool:
    return all(hasattr(obj, k) for k in ("t", "x_ref", "u_ref", "K", "angle_mask"))


def to_control(
    obj: Any,
    *,
    dt: float | None = None,
    substeps: int = 1,
    state_names: Sequence[str] | None = None,
    input_names: Sequence[str] | None = None,
    name: str | None = None,
) -> Any:
    """A python-control ``NonlinearIOSystem`` of a plant or a controller (module notes).

    Parameters
    ----------
    obj : System, TwoDofController, Design, GainSchedule or DesignTables
        A plant model; or a controller (a design, a gain schedule or a loaded design file gives its
        controller, without saturation as :meth:`~swingup.pipeline.Design.simulate` runs it, with its
        state and input names).
    dt : float, optional
        The timebase: 0 continuous, > 0 sampled with this period (s). Default: a plant continuous, a
        design's controller at the design's control period (``case.dt``), any other controller at its
        table step.
    substeps : int
        RK4 steps per period of a sampled plant (as ``simulate(..., substeps=...)``).
    state_names, input_names : sequence of str, optional
        The signal names of a bare :class:`~swingup.control.TwoDofController` (default ``x0, ...``
        and ``u0, ...``; the other kinds bring their own).
    name : str, optional
        The block's name (default the system's, or ``"controller"``).

    Returns
    -------
    control.NonlinearIOSystem
        A plant: states, inputs and outputs named like the model's states and inputs (the output is
        the state, so a loop has no algebraic loop), parameters the model's. A controller: a static
        block from the state signals to the input signals, ``u = sat(u_ref(t) + K(t) (x - x_ref(t)))``.

    Raises
    ------
    ConfigError
        python-control is not installed; an object of another kind; ``dt`` negative or not a number;
        wrong numbers of names.
    ShapeError
        ``substeps`` not a whole number >= 1.

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.control import TwoDofController
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> c = TwoDofController(t, np.zeros((11, 1)), np.zeros((11, 1)), np.full((11, 1, 1), -2.0), [False])
    >>> block = to_control(c, state_names=["x"], input_names=["u"])
    >>> block.dt, block.input_labels, block.output_labels
    (0.1, ['x'], ['u'])
    >>> block.output(0.0, [], np.array([0.5]))
    array([-1.])
    """
    if isinstance(obj, System):
        return _plant(obj, _dt(0.0 if dt is None else dt), substeps, name)
    if isinstance(obj, TwoDofController):
        return _controller(obj, _dt(obj.dt if dt is None else dt), state_names, input_names, name)
    if hasattr(obj, "controller") and hasattr(obj, "gains") and hasattr(obj, "case"):  # a Design
        gains = obj.gains
        return _controller(obj.controller(), _dt(obj.case.dt if dt is None else dt), gains.state_names, gains.input_names, name)
    if _is_tables(obj):  # a GainSchedule or a loaded design file
        ctrl = TwoDofController.from_schedule(obj)
        return _controller(ctrl, _dt(ctrl.dt if dt is None else dt), state_names or getattr(obj, "state_names", None),
                           input_names or getattr(obj, "input_names", None), name)
    raise ConfigError(
        f"to_control takes a System, a TwoDofController, a Design, a GainSchedule or a loaded design file, got {type(obj).__name__}"
    )
