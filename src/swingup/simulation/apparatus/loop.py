"""The apparatus loop: one control period composed from the members, with named inputs, and its runner.

One period ``[t_k, t_k+1)`` of the apparatus is

1. **measure** (:class:`~.sensors.EncoderModel`): the encoders read the state at ``t_k`` (noise
   before the quantiser); the delay line hands on the reading of ``t_{k-d}``;
2. **estimate** (:class:`~.estimators.Estimator`): the controller's estimate of the state;
3. **control** (:mod:`swingup.control.law`): the 2-DOF law on the estimate (and, for a design on a
   model with the drive's states, e.g. actuator-aware with ``vsp``, on those too); the command
   ``u_k`` is held over the period; the estimator is told it;
4. **plant** (:class:`~.drives.Drive` and the plant backend's right-hand side): velocity jumps are
   added, then ``substeps`` RK4 steps of the plant and the drive's memory; a position state beyond
   the track ends the run there (the state is frozen).

:func:`controller_function` is steps 1-3 alone (for a plant integrated elsewhere: MuJoCo),
:func:`sensor_function` steps 1-2 (:func:`run_sensors`); :func:`step_function` is the whole period for the compiled loop
(:class:`swingup.codegen.steploop.StepLoop`). Their inputs are named (:func:`input_values` gives the
numbers of a run by name): ``x_ref``, ``u_ref``, ``K``, ``exo`` per step (the reference, the gains,
and ``exo = [noise of each encoder, velocity jumps (n), added accelerations (n)]``), and the
constants ``p`` (the plant's parameters), ``dt``, ``track``, ``feedback``, ``u_min``, ``u_max``,
``res`` (one count of each encoder), ``drive_<name>`` for every parameter of the drive and
``est_<name>`` for every input of the estimator.

:class:`Apparatus` is the runner: the members, the controller tables, the scenario, the inputs of
a run and its :class:`~swingup.simulation.result.ClosedLoopRun`; the plant backend
(:mod:`swingup.simulation.backends`) executes it.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..._util.checks import as_vector
from ..._util.grid import grid_steps, uniform_grid
from ..._util.limits import COMPILE_BYTES_PER_OP, check_budget, current_limit, format_count, linear_ops
from ...codegen.steploop import StepLoop
from ...control.law import law_function
from ...control.tables import TwoDofController
from ...errors import ConfigError, ShapeError
from ...models.actuator import SPEED_STATE, base_model, is_speed_loop_model
from ...models.integrators import rk4_step
from ...models.system import System
from ..result import ClosedLoopRun
from .drives import Drive
from .drives.ideal import IdealDrive
from .drives.speed_loop import SpeedLoop
from .estimators import Estimator, EstimatorContext
from .layout import Layout
from .scenario import Scenario
from .sensors import EncoderModel, Sensors, delay_line

PlantRhs = Callable[[System, Any, Any, Any], Any]
"""``rhs(plant, x, a, p) -> xdot``: the plant's right-hand side under the applied input ``a``."""


def own_rhs(plant: System, x: Any, a: Any, p: Any) -> Any:
    """The project's model: ``plant.casadi_f(x, a, p)``."""
    return plant.casadi_f(x, a, p)


# ------------------------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class LoopSpec:
    """What a compiled period of the apparatus depends on (no numbers: those are runtime inputs).

    Attributes
    ----------
    plant : System
        The plant model (without a speed loop).
    encoders : EncoderModel
    drive : Drive
    estimator : Estimator
    context : EstimatorContext
    n_ctrl : int
        States of the controller: the plant's, or the plant's and the drive's (actuator-aware).
    controller_angles : tuple of bool
        Angle flags of the controller's states.
    delay, substeps : int
    layout : Layout
        The carried state.
    """

    plant: System
    encoders: EncoderModel
    drive: Drive
    estimator: Estimator
    context: EstimatorContext
    n_ctrl: int
    controller_angles: tuple[bool, ...]
    delay: int
    substeps: int
    layout: Layout

    @property
    def rate_index(self) -> int | None:
        """The rate state the plant's input accelerates (what the drive acts on)."""
        return self.context.rate_index

    @property
    def with_drive_states(self) -> bool:
        """Whether the controller's estimate is followed by the drive's states."""
        return self.n_ctrl > self.plant.n_states

    @property
    def key(self) -> str:
        """A short identifier of the structure (for kernel caches and function names)."""
        enc = ";".join(f"{e.state}>{e.relative_to or ''}" for e in self.encoders.encoders)
        text = "|".join(
            [
                str(self.n_ctrl), "".join("1" if a else "0" for a in self.controller_angles), self.drive.structure_key(),
                self.estimator.structure_key(self.context), str(self.delay), str(self.substeps), enc,
            ]
        )
        return f"{self.plant.structure_key}_{hashlib.sha1(text.encode()).hexdigest()[:12]}"

    def drive_inputs(self) -> list[str]:
        """The names of the drive's runtime inputs."""
        return [f"drive_{k}" for k in self.drive.parameter_names()]

    def estimator_inputs(self) -> dict[str, int]:
        """The estimator's runtime inputs, name -> size."""
        return {f"est_{k}": size for k, size in self.estimator.inputs(self.context).items()}


def loop_spec(
    plant: System,
    *,
    n_ctrl: int,
    drive: Drive,
    sensors: Sensors,
    substeps: int = 1,
    design_drive: Drive | None = None,
    controller_angles: Sequence[bool] | None = None,
) -> LoopSpec:
    """The :class:`LoopSpec` of a plant (without a speed loop), a controller size, a drive and the sensors.

    Raises
    ------
    ShapeError
        A plant with more than one input, a controller size that is neither the plant's nor the
        plant's and the drive's, encoders that do not fit.
    ConfigError
        A drive or estimator that cannot serve this plant (a drive that acts on a rate the input
        does not accelerate; a model-based estimator whose model the drive cannot feed).
    """
    n = plant.n_states
    if plant.n_inputs != 1:
        raise ShapeError(f"the apparatus drives plants with one input; {plant.name!r} has {plant.n_inputs}")
    nd = len(drive.memory)
    if n_ctrl not in (n, n + nd) or (n_ctrl != n and nd == 0):
        if n_ctrl == n + 1 and nd == 0:
            raise ConfigError(
                f"a design on the speed-loop model (with {SPEED_STATE}) needs the speed_loop drive; the {drive.name!r} drive carries no state"
            )
        raise ShapeError(f"the controller must have {n} states (or {n + nd} with the drive's {', '.join(drive.memory)}), got {n_ctrl}")
    encoders = EncoderModel(plant)
    ctx = EstimatorContext(plant=plant, encoders=encoders, sensors=sensors, delay=int(sensors.delay), drive=drive, design_drive=design_drive)
    if drive.requires_rate and ctx.rate_index is None:
        raise ConfigError(
            f"the {drive.name!r} drive acts on the rate the plant's input accelerates; the input {plant.input_names[0]!r} of "
            f"{plant.name!r} accelerates none (declare it: accelerates={{{plant.input_names[0]!r}: 'd...'}}, or run it on the ideal drive: "
            '[plant] drive = "ideal")'
        )
    estimator = sensors.estimator
    estimator.check(ctx)
    flags = tuple(bool(a) for a in controller_angles) if controller_angles is not None else (*plant.angle_states, *([False] * nd))[:n_ctrl]
    if len(flags) != n_ctrl:
        raise ShapeError(f"controller_angles needs {n_ctrl} flags, got {len(flags)}")
    nb = encoders.n * (2 if estimator.uses_true_rates else 1)
    layout = Layout(x=n, drive=nd, estimator=estimator.memory_size(ctx), buffer=int(sensors.delay) * nb)
    return LoopSpec(plant, encoders, drive, estimator, ctx, int(n_ctrl), flags, int(sensors.delay), int(substeps), layout)


# ------------------------------------------------------------------------------------- named inputs


class _Symbols:
    """The named symbolic inputs of a loop function, in order."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.syms: list[Any] = []

    def add(self, name: str, size: int = 1) -> Any:
        s = ca.SX.sym(name, size)
        self.names.append(name)
        self.syms.append(s)
        return s

    def add_many(self, sizes: Mapping[str, int]) -> dict[str, Any]:
        return {k: self.add(k, v) for k, v in sizes.items()}


def _constants(spec: LoopSpec, sym: _Symbols, *, plant: bool = True) -> dict[str, Any]:
    """The constant inputs of a loop function (after the per-step ones); ``plant``: also those of the
    plant side and the controller (the parameters, the track, the law's, the drive's)."""
    c: dict[str, Any] = {}
    if plant:
        c["p"] = sym.add("p", int(spec.plant.p_sym.numel()))
    c["dt"] = sym.add("dt")[0]
    if plant:
        for name in ("track", "feedback"):
            c[name] = sym.add(name)[0]
        c["u_min"] = sym.add("u_min")
        c["u_max"] = sym.add("u_max")
    c["res"] = sym.add("res", spec.encoders.n)
    drive = {k: sym.add(name)[0] for k, name in zip(spec.drive.parameter_names(), spec.drive_inputs(), strict=True)} if plant else {}
    est_syms = sym.add_many(spec.estimator_inputs())
    c["drive"] = drive
    c["est"] = {k[len("est_") :]: v for k, v in est_syms.items()}
    return c


def _measure_and_estimate(
    spec: LoopSpec, est_mem: Any, buffer: Any, x: Any, noise: Any, c: Mapping[str, Any]
) -> tuple[Any, Any, Any]:
    """Steps 1-2: ``(xhat, estimator memory, buffer)`` of the next period."""
    enc = spec.encoders
    y_now = enc.measure(x, noise, c["res"])
    slot = ca.vertcat(y_now, ca.vertcat(*[x[i] for i in enc.rates])) if spec.estimator.uses_true_rates else y_now
    used, buffer_next = delay_line(buffer, slot, spec.delay)
    nq = enc.n
    y = used[0:nq]
    rates = used[nq:] if spec.estimator.uses_true_rates else None
    xhat, est_next = spec.estimator.update(spec.context, est_mem, y, rates, c["dt"], c["est"])
    return xhat, est_next, buffer_next


def _control(spec: LoopSpec, xhat: Any, drive_mem: Any, xr: Any, ur: Any, Kv: Any, c: Mapping[str, Any]) -> tuple[Any, Any]:
    """Step 3: ``(xc, u)``: the controller's state and its command."""
    xc = ca.vertcat(xhat, drive_mem) if spec.with_drive_states else xhat
    u = law_function(list(spec.controller_angles), 1)(xc, xr, ur, Kv, c["feedback"], c["u_min"], c["u_max"])
    return xc, u


def _rate(spec: LoopSpec, x: Any) -> Any:
    r = spec.rate_index
    return None if r is None else x[r]


def _function_name(prefix: str, spec: LoopSpec, extra: str = "") -> str:
    return f"{prefix}_{spec.key}" + (f"_{extra}" if extra else "")


def step_function(spec: LoopSpec, *, rhs: PlantRhs = own_rhs, name: str = "own") -> ca.Function:
    """One control period of the apparatus as a CasADi function (for :class:`StepLoop`).

    Parameters
    ----------
    spec : LoopSpec
    rhs : callable
        The plant's right-hand side (the backend's; default the project's model).
    name : str
        The backend's key, part of the function's name.

    Returns
    -------
    casadi.Function
        Inputs ``S`` (the carried state, :class:`Layout`), ``x_ref (n_ctrl)``, ``u_ref (1)``,
        ``K (n_ctrl)``, ``exo (nq + 2 n)`` per step and the named constants (module notes);
        outputs ``S_next``, ``u``, ``xhat (n_ctrl)``, ``a`` (the drive's applied input at the start of
        the period, after a velocity jump).
    """
    plant, lay, drive = spec.plant, spec.layout, spec.drive
    n, nq = plant.n_states, spec.encoders.n
    sym = _Symbols()
    S = sym.add("S", lay.size)
    xr = sym.add("x_ref", spec.n_ctrl)
    ur = sym.add("u_ref", 1)
    Kv = sym.add("K", spec.n_ctrl)
    exo = sym.add("exo", nq + 2 * n)
    c = _constants(spec, sym)
    parts = lay.split(S)
    x, dmem, k, failed = parts["x"], parts["drive"], parts["k"][0], parts["failed"][0]
    noise, jump, accd = exo[0:nq], exo[nq : nq + n], exo[nq + n :]

    xhat, est_next, buf_next = _measure_and_estimate(spec, parts["estimator"], parts["buffer"], x, noise, c)
    xc, u = _control(spec, xhat, dmem, xr, ur, Kv, c)
    est_next = spec.estimator.with_command(spec.context, est_next, u, dmem, c["est"])

    dp, p, dt = c["drive"], c["p"], c["dt"]
    xs = x + jump
    a0, _ = drive.rhs(_rate(spec, xs), dmem, u, dp)
    h = dt / spec.substeps
    ms = dmem
    if lay.drive:

        def f(y: tuple[Any, Any]) -> tuple[Any, Any]:
            a, m_dot = drive.rhs(_rate(spec, y[0]), y[1], u, dp)
            return rhs(plant, y[0], a, p) + accd, m_dot

        for _ in range(spec.substeps):  # u held over the period
            xs, ms = rk4_step(lambda cc, y: f(y), (xs, ms), h)
        ms = drive.after_step(ms, u, dp)
    else:
        for _ in range(spec.substeps):
            xs = rk4_step(lambda cc, xx: rhs(plant, xx, drive.rhs(_rate(spec, xx), dmem, u, dp)[0], p) + accd, xs, h)
    hit: Any = 0.0
    for i in plant.states_of_kind("position"):  # the track bounds the position states (the cart's x)
        beyond = ca.fabs(xs[i]) > c["track"]
        hit = beyond if isinstance(hit, float) else ca.logic_or(hit, beyond)
    x_next = ca.if_else(failed > 0, x, xs)
    m_next = ca.if_else(failed > 0, dmem, ms) if lay.drive else dmem
    failed_next = ca.if_else(failed > 0, failed, ca.if_else(hit, k + 1.0, 0.0))
    S_next = lay.join(x=x_next, drive=m_next, k=k + 1.0, failed=failed_next, estimator=est_next, buffer=buf_next)
    return ca.Function(_function_name("apparatus", spec, name), [S, *sym.syms[1:]], [S_next, u, xc, a0], sym.names, ["S_next", "u", "xhat", "a"])


def controller_function(spec: LoopSpec) -> ca.Function:
    """Steps 1-3 of a period alone, for a plant integrated elsewhere (the MuJoCo backend).

    Inputs: ``M`` (the controller side's memory: the estimator's, then the delay line, as in
    :class:`Layout`), ``x`` (the true state), ``drive`` (the drive's states), ``x_ref``, ``u_ref``,
    ``K``, ``noise`` (nq) and the named constants (module notes). Outputs: ``M_next``, ``u``,
    ``xhat (n_ctrl)``, ``a`` (the drive's applied input at ``x``).
    """
    plant, lay = spec.plant, spec.layout
    nq = spec.encoders.n
    sym = _Symbols()
    M = sym.add("M", lay.estimator + lay.buffer)
    x = sym.add("x", plant.n_states)
    dmem = sym.add("drive", lay.drive) if lay.drive else ca.SX(0, 1)
    xr = sym.add("x_ref", spec.n_ctrl)
    ur = sym.add("u_ref", 1)
    Kv = sym.add("K", spec.n_ctrl)
    noise = sym.add("noise", nq)
    c = _constants(spec, sym)
    xhat, est_next, buf_next = _measure_and_estimate(spec, M[0 : lay.estimator], M[lay.estimator :], x, noise, c)
    xc, u = _control(spec, xhat, dmem, xr, ur, Kv, c)
    est_next = spec.estimator.with_command(spec.context, est_next, u, dmem, c["est"])
    a, _ = spec.drive.rhs(_rate(spec, x), dmem, u, c["drive"])
    return ca.Function(
        _function_name("controller", spec), sym.syms, [ca.vertcat(est_next, buf_next), u, xc, a], sym.names, ["M_next", "u", "xhat", "a"]
    )


def sensor_function(spec: LoopSpec) -> ca.Function:
    """Steps 1-2 alone, with a given command: what the controller would see of given true states.

    Inputs: ``M`` (the estimator's memory and the delay line), ``x``, ``noise``, ``u`` (the command
    held over the period), ``drive`` (the drive's states at the period's start, when it has any),
    ``dt``, ``res`` and the estimator's inputs; outputs ``M_next``, ``xhat (n)``.
    """
    plant, lay = spec.plant, spec.layout
    sym = _Symbols()
    M = sym.add("M", lay.estimator + lay.buffer)
    x = sym.add("x", plant.n_states)
    noise = sym.add("noise", spec.encoders.n)
    u = sym.add("u", 1)
    dmem = sym.add("drive", lay.drive) if lay.drive else ca.SX(0, 1)
    c = _constants(spec, sym, plant=False)
    xhat, est_next, buf_next = _measure_and_estimate(spec, M[0 : lay.estimator], M[lay.estimator :], x, noise, c)
    est_next = spec.estimator.with_command(spec.context, est_next, u, dmem, c["est"])
    return ca.Function(_function_name("sensors", spec), sym.syms, [ca.vertcat(est_next, buf_next), xhat], sym.names, ["M_next", "xhat"])


def apparatus_step_function(
    plant: System,
    *,
    n_ctrl: int,
    drive: Drive | str = "ideal",
    velocity: str = "exact",
    delay: int = 0,
    substeps: int = 1,
    controller_angles: Sequence[bool] | None = None,
    sensors: Sensors | None = None,
) -> ca.Function:
    """One period of the apparatus on the project's model (:func:`step_function` of a :func:`loop_spec`).

    ``velocity`` and ``delay`` build the sensors (exact encoders) unless ``sensors`` is given.
    """
    from .drives import make_drive

    sens = sensors if sensors is not None else Sensors(velocity=velocity, delay=delay)
    spec = loop_spec(base_model(plant), n_ctrl=n_ctrl, drive=make_drive(drive), sensors=sens, substeps=substeps,
                     controller_angles=controller_angles)
    return step_function(spec)


def input_values(function: ca.Function, values: Mapping[str, Any], first: int) -> list[Any]:
    """The inputs of ``function`` from input ``first`` on, by name from ``values``."""
    names = function.name_in()[first:]
    missing = [k for k in names if k not in values]
    if missing:  # pragma: no cover - the runner provides every input it builds
        raise ShapeError(f"internal: no value for the inputs {missing} of {function.name()}")
    return [values[k] for k in names]


# ---------------------------------------------------------------------------------------- the runner


@dataclass(frozen=True)
class RunInputs:
    """The inputs of one run: the carried state at ``t = 0``, the per-step ``exo`` (or ``None``) and the
    named constants (:func:`input_values`)."""

    S0: np.ndarray
    exo: np.ndarray | None
    values: Mapping[str, Any]


@dataclass(frozen=True)
class RunRecord:
    """What a plant backend returns for a run: the arrays of :class:`~swingup.simulation.result.ClosedLoopRun`.

    Attributes
    ----------
    x : ndarray (M+1, n)
        The true plant state at the samples.
    drive : ndarray (M+1, nd)
        The drive's states.
    u, xhat, applied : ndarray (M, .)
        The command, what the controller saw and the applied input of every period.
    failed_step : int
        The sample at which a track end was hit (0: none).
    """

    x: np.ndarray
    drive: np.ndarray
    u: np.ndarray
    xhat: np.ndarray
    applied: np.ndarray
    failed_step: int = 0


@dataclass(frozen=True)
class LaneRecord:
    """What a plant backend returns for several runs at once (:meth:`PlantBackend.execute_lanes`): what a
    batch summarises of each run.

    Attributes
    ----------
    x : ndarray (L, M+1, n)
        The true plant state of every run at the samples.
    u : ndarray (L, M, 1)
        The command of every run and period.
    failed_step : ndarray (L,) of int
        The sample at which each run hit a track end (0: none).
    x_peak, u_peak : ndarray (L, n) and (L, 1), optional
        The largest magnitude of every state over the samples and of the command over the periods
        (NaN once a value was NaN), where the backend keeps them as it runs.
    """

    x: np.ndarray
    u: np.ndarray
    failed_step: np.ndarray
    x_peak: np.ndarray | None = None
    u_peak: np.ndarray | None = None


def check_apparatus_size(
    plant: System,
    scenario: Scenario,
    *,
    n_ctrl: int,
    n_steps: int,
    design_drive: Drive | None = None,
    kernel: bool = True,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> None:
    """Refuse a run of the apparatus that is larger than the limits, before anything is built.

    Checked from the sizes alone: the measurement delay against the run, the arrays of one recorded
    run (their rows grow with the delay buffer), the integrator steps (``n_steps`` times
    ``substeps``) and, with ``kernel``, the size of the compiled step, which unrolls the substeps and
    the delay (its operations are extrapolated from builds at delay 0 and 1, substeps 1 and 2).

    Parameters
    ----------
    plant : System
        The plant model (without the speed loop).
    scenario : Scenario
    n_ctrl : int
        States of the controller (``n``, or ``n + 1`` for an actuator-aware design).
    n_steps : int
        Control periods of the run.
    design_drive : Drive, optional
        The drive of an actuator-aware design model (default: the scenario's drive when the
        controller has its states).
    kernel : bool
        Also check the compiled step.
    max_bytes, max_steps : float, optional
        The limits (default: those in force, :func:`swingup.resource_limits`).

    Raises
    ------
    ConfigError
        For a delay that is not shorter than the run.
    ResourceLimitError
        For a run or a compiled step larger than the limits.
    """
    s = scenario.sensors
    delay, substeps = int(s.delay), int(scenario.substeps)
    if delay >= n_steps:
        raise ConfigError(
            f"a measurement delay of {format_count(delay)} samples is not shorter than the run ({format_count(n_steps)} samples): "
            "the controller would never see a measurement; lower the delay"
        )
    n = plant.n_states
    if design_drive is None and n_ctrl > n:
        design_drive = scenario.drive

    def spec_at(delay: int, substeps: int) -> LoopSpec:
        return loop_spec(plant, n_ctrl=n_ctrl, drive=scenario.drive, sensors=s.replace(delay=delay), substeps=substeps, design_drive=design_drive)

    spec = spec_at(delay, substeps)
    lay, nq = spec.layout, spec.encoders.n
    # grid; controller tables sampled and copied; noise and disturbances (twice); the recorded carried
    # state (twice: the loop's output and the assembled result); the per-step outputs
    row = 1 + 2 * (2 * n_ctrl + 1) + 2 * (nq + 2 * n) + 2 * lay.size + n_ctrl + 2 + nq
    what = f"the apparatus run ({format_count(n_steps)} steps"
    check_budget(
        f"{what}, a carried state of {format_count(lay.size)} values with the delay of {format_count(delay)} samples)",
        8.0 * (n_steps + 1) * row,
        "shorten the run or lower the delay",
        limit=max_bytes,
    )
    check_budget(f"{what} x {substeps} substeps)", float(n_steps) * substeps, "lower substeps or shorten the run", limit=max_steps, kind="work")
    if kernel and (delay > 1 or substeps > 2):

        def ops(delay: int, substeps: int) -> int:
            return step_function(spec_at(delay, substeps)).n_instructions()

        size = linear_ops(ops, {"delay": 0, "substeps": 1}, {"delay": delay, "substeps": substeps})
        check_budget(
            f"the compiled step of the apparatus (delay {format_count(delay)} samples, {substeps} substeps, "
            f"{s.velocity} velocities: about {format_count(size)} operations)",
            size * COMPILE_BYTES_PER_OP,
            "lower the delay or substeps",
            limit=max_bytes,
        )


def design_drive_of(plant: System, drive: Drive, n_ctrl: int) -> Drive | None:
    """The drive in the model a controller was designed on: the speed loop of a speed-loop model (its
    ``tau``), the apparatus's drive for a controller with the drive's states, else ``None``."""
    if is_speed_loop_model(plant):
        return SpeedLoop(tau=float(plant.params["tau"]))
    if n_ctrl > base_model(plant).n_states:
        return drive
    return None


class Apparatus:
    """A design on the apparatus: the members, the controller tables, the scenario and the runner.

    Parameters
    ----------
    plant : System
        The design model; a speed-loop model (actuator-aware) is reduced to its base, at the design's
        parameters (the nominal parameters of the plant).
    controller : TwoDofController
        Designed on the plant's states, or on them and the drive's (``vsp`` of the speed loop).
    scenario : Scenario
    track : float
        Half-length of the track (overridden by ``scenario.track``).
    t_end : float
        Length of the run (overridden by ``scenario.t_end``).
    dt : float
        Control period (the tables' grid).
    max_bytes, max_steps : float, optional
        Limits of the run's arrays and compiled step (bytes) and of its integrator steps (default: the
        limits in force, :func:`swingup.resource_limits`); see :func:`check_apparatus_size`.

    Attributes
    ----------
    spec : LoopSpec
        The members and the carried state (:attr:`layout`).
    backend : PlantBackend
        What integrates the plant (``scenario.engine``).
    """

    def __init__(
        self,
        plant: System,
        controller: TwoDofController,
        scenario: Scenario,
        *,
        track: float | None,
        t_end: float,
        dt: float = 1e-3,
        max_bytes: float | None = None,
        max_steps: float | None = None,
    ) -> None:
        self.design_plant = base_model(plant)
        self.plant = self.design_plant
        n = self.plant.n_states
        nc = controller.n_states
        if controller.n_inputs != 1:
            raise ShapeError("the apparatus drives one input")
        self.controller = controller
        self.scenario = scenario
        self.dt = float(dt)
        self.t_end = float(scenario.t_end if scenario.t_end is not None else t_end)
        tr = scenario.track if scenario.track is not None else track
        self.track = float("inf") if tr is None else float(tr)
        self.n_ctrl = nc
        self.design_drive = design_drive_of(plant, scenario.drive, nc)
        self.spec = loop_spec(
            self.plant, n_ctrl=nc, drive=scenario.drive, sensors=scenario.sensors, substeps=int(scenario.substeps),
            design_drive=self.design_drive, controller_angles=controller.angle_mask.tolist(),
        )
        self.layout = self.spec.layout
        self.backend = scenario.backend
        self.max_bytes = current_limit("memory", max_bytes)
        self.max_steps = current_limit("work", max_steps)
        steps = grid_steps(self.t_end, self.dt, what="the run length t_end", step="dt")
        self.check_size(steps, kernel=False)
        self.backend.check(self)
        self.t = uniform_grid(self.t_end, self.dt, what="the run length t_end", step="dt")
        self.n_steps = self.t.size - 1
        xr, ur, K = controller.sample(self.t)
        self.x_ref = xr
        self.u_ref = ur
        self.tables = {
            "x_ref": np.ascontiguousarray(xr[:-1]),
            "u_ref": np.ascontiguousarray(ur[:-1]),
            "K": np.ascontiguousarray(K[:-1].reshape(self.t.size - 1, -1)),
        }
        self._exo_size = self.spec.encoders.n + 2 * n
        self._disturbance_exo = self._disturbances()

    def check_size(self, n_steps: int, *, kernel: bool = True) -> None:
        """:func:`check_apparatus_size` of this apparatus for ``n_steps`` periods."""
        check_apparatus_size(
            self.plant, self.scenario, n_ctrl=self.n_ctrl, n_steps=n_steps, design_drive=self.design_drive, kernel=kernel,
            max_bytes=self.max_bytes, max_steps=self.max_steps,
        )

    # -------------------------------------------------------------- members
    @property
    def drive(self) -> Drive:
        """The drive."""
        return self.spec.drive

    @property
    def sensors(self) -> Sensors:
        """The sensors."""
        return self.scenario.sensors

    @property
    def estimator(self) -> Estimator:
        """The velocity estimator."""
        return self.spec.estimator

    @property
    def context(self) -> EstimatorContext:
        """What the estimator is built on."""
        return self.spec.context

    @property
    def encoders(self) -> EncoderModel:
        """The encoders."""
        return self.spec.encoders

    # -------------------------------------------------------------- per-run pieces
    @property
    def nominal_params(self) -> np.ndarray:
        """The design's parameter vector of the plant."""
        return self.design_plant.param_values

    def params_with(self, mismatch: Mapping[str, float] | None = None) -> np.ndarray:
        """The plant's parameters with relative deviations ``{name: rel}``."""
        pv = self.nominal_params.copy()
        for k, v in dict(self.scenario.mismatch if mismatch is None else mismatch).items():
            if k not in self.plant.param_names:
                raise ConfigError(f"unknown parameter {k!r} in the mismatch; valid: {', '.join(self.plant.param_names)}")
            pv[self.plant.param_names.index(k)] *= 1.0 + float(v)
        return pv

    def x0_with(self, offset: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """The start state: the reference's plus ``offset`` (mapping by state name or an (n,) array)."""
        n = self.plant.n_states
        x0 = self.x_ref[0, :n].copy()
        off = self.scenario.x0_offset if offset is None else offset
        if isinstance(off, Mapping):
            for k, v in off.items():
                if k not in self.plant.state_names:
                    raise ConfigError(f"unknown state {k!r} in the initial offset; valid: {', '.join(self.plant.state_names)}")
                x0[self.plant.state_names.index(k)] += float(v)
        else:
            x0 = x0 + as_vector(off, n, "x0 offset")
        return x0

    def _disturbances(self) -> np.ndarray | None:
        dist = self.scenario.disturbances
        if not dist:
            return None
        n, nq = self.plant.n_states, self.spec.encoders.n
        exo = np.zeros((self.n_steps, self._exo_size))
        self.scenario.check_names(self.plant, self.n_steps * self.dt)
        for d in dist:
            i = self.plant.state_names.index(d.state)
            k0 = int(round(d.time / self.dt))
            if d.kind == "impulse":
                exo[k0, nq + i] += d.value
            else:
                k1 = self.n_steps if d.duration is None else min(self.n_steps, k0 + int(round(d.duration / self.dt)))
                exo[k0:k1, nq + n + i] += d.value
        return exo

    def noise(self, rng: np.random.Generator) -> np.ndarray:
        """White measurement noise of every encoder for every step, (n_steps, nq)."""
        enc = self.spec.encoders
        return rng.standard_normal((self.n_steps, enc.n)) * enc.noise_std(self.sensors)

    def resolutions(self) -> np.ndarray:
        """One count of every encoder (0: exact)."""
        return self.spec.encoders.resolutions(self.sensors)

    def values(self, *, params: np.ndarray | None = None, tau: float | None = None) -> dict[str, Any]:
        """The named constants of a run (module notes of :mod:`.loop`)."""
        cu = self.controller
        inf = float("inf")
        out: dict[str, Any] = {
            "p": self.params_with() if params is None else np.asarray(params, dtype=float),
            "dt": self.dt,
            "track": self.track,
            "feedback": 1.0 if cu.feedback else 0.0,
            "u_min": cu.u_min if cu.u_min is not None else np.array([-inf]),
            "u_max": cu.u_max if cu.u_max is not None else np.array([inf]),
            "res": self.resolutions(),
        }
        drive_params = self.drive.parameters()
        if tau is not None:
            if "tau" not in drive_params:
                raise ConfigError(f"the {self.drive.name!r} drive has no time constant tau to vary")
            drive_params["tau"] = float(tau)
        out.update({f"drive_{k}": v for k, v in drive_params.items()})
        out.update({f"est_{k}": v for k, v in self.estimator.values(self.context, self.dt).items()})
        return out

    def initial_state(self, x0: np.ndarray, values: Mapping[str, Any] | None = None) -> np.ndarray:
        """The carried state at ``t = 0``: the sensors initialised with the noise-free reading of ``x0``."""
        vals = self.values() if values is None else values
        spec = self.spec
        enc = spec.encoders
        y0 = enc.read(x0, vals["res"])
        d0 = self.drive.initial_memory(x0, spec.rate_index)
        est = {k[len("est_") :]: v for k, v in vals.items() if k.startswith("est_")}
        mem = self.estimator.initial_memory(self.context, y0, x0, d0, est)
        slot = np.concatenate([y0, x0[list(enc.rates)]]) if self.estimator.uses_true_rates else y0
        buffer = np.tile(slot, spec.delay) if spec.delay else np.zeros(0)
        return self.layout.assemble(x=x0, drive=d0, k=[0.0], failed=[0.0], estimator=mem, buffer=buffer)

    def run_inputs(
        self,
        *,
        params: np.ndarray | None = None,
        tau: float | None = None,
        x0: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        noise: np.ndarray | None = None,
    ) -> RunInputs:
        """The inputs of one run (defaults: the scenario's mismatch, ``tau`` and offset)."""
        x0v = self.x0_with() if x0 is None else np.asarray(x0, dtype=float)
        exo = self._disturbance_exo
        if noise is None and self.sensors.noisy:
            noise = self.noise(rng if rng is not None else np.random.default_rng(0))
        if noise is not None:
            base = np.zeros((self.n_steps, self._exo_size)) if exo is None else exo.copy()
            base[:, : self.spec.encoders.n] += noise
            exo = base
        vals = self.values(params=params, tau=tau)
        return RunInputs(self.initial_state(x0v, vals), exo, vals)

    def exo_array(self, ri: RunInputs) -> np.ndarray:
        """The per-step ``exo`` of a run (a zero row when there is none)."""
        return ri.exo if ri.exo is not None else np.zeros(self._exo_size)

    def execute(self, ri: RunInputs) -> RunRecord:
        """Run the backend on prepared inputs."""
        return self.backend.execute(self, ri)

    def result(self, ri: RunInputs, record: RunRecord, wall: float = 0.0, **info: Any) -> ClosedLoopRun:
        """The :class:`~swingup.simulation.result.ClosedLoopRun` of a recorded run."""
        def last(a: np.ndarray) -> np.ndarray:
            return np.vstack([a, a[-1:]])

        n = self.plant.n_states
        ctrl_names = self.plant.state_names + (self.drive.memory if self.spec.with_drive_states else ())
        return ClosedLoopRun(
            t=self.t,
            x=record.x,
            u=last(record.u),
            x_ref=self.x_ref,
            u_ref=self.u_ref,
            closed_loop=bool(self.controller.feedback),
            states=self.plant.states,
            inputs=self.plant.inputs,
            criteria=self.scenario.criteria,
            wall_time=wall,
            info=dict(info),
            horizon=self.controller.horizon,
            x_end=self.controller.x_ref[-1, :n],
            dt=self.dt,
            xhat=last(record.xhat),
            ctrl_names=ctrl_names,
            drive_state=record.drive,
            drive_names=self.drive.memory,
            applied=last(record.applied),
            track=self.track,
            failed_at=float(self.t[record.failed_step]) if record.failed_step else None,
        )

    def run(
        self,
        *,
        params: np.ndarray | None = None,
        tau: float | None = None,
        x0: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
    ) -> ClosedLoopRun:
        """One run (defaults: the scenario's mismatch, ``tau``, offset; noise from ``seed`` or ``rng``)."""
        t0 = time.perf_counter()
        if rng is None:
            rng = np.random.default_rng(seed)
        ri = self.run_inputs(params=params, tau=tau, x0=x0, rng=rng)
        record = self.execute(ri)
        return self.result(ri, record, time.perf_counter() - t0, **self.backend.run_info())


def simulate_apparatus(
    design: Any,
    scenario: Scenario | None = None,
    *,
    seed: int | None = 0,
    params: np.ndarray | None = None,
    tau: float | None = None,
    x0: np.ndarray | None = None,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> ClosedLoopRun:
    """Run a :class:`~swingup.pipeline.Design` on the apparatus.

    Parameters
    ----------
    design : swingup.pipeline.Design
        Designed on a plant model or on its speed-loop model (actuator-aware).
    scenario : Scenario, optional
        Default: the ideal drive with exact sensors (the model-in-the-loop run).
    seed : int, optional
        Seed of the measurement noise.
    params, x0 : ndarray, optional
        Override the plant's parameter vector (of the model without the speed loop) and start state.
    tau : float, optional
        Override the drive's time constant.
    max_bytes, max_steps : float, optional
        Limits of the run (see :class:`Apparatus`).

    Returns
    -------
    ClosedLoopRun

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.simulation.apparatus import Scenario, simulate_apparatus
    >>> res = simulate_apparatus(design("paper"), Scenario.paper_rig(tau=0.01))
    >>> res.success
    True
    """
    apparatus = apparatus_for(design, scenario or Scenario(), max_bytes=max_bytes, max_steps=max_steps)
    return apparatus.run(params=params, tau=tau, x0=x0, seed=seed)


def apparatus_for(design: Any, scenario: Scenario, *, max_bytes: float | None = None, max_steps: float | None = None) -> Apparatus:
    """The :class:`Apparatus` of a design and a scenario (``max_bytes``, ``max_steps``: its limits)."""
    case = design.case
    return Apparatus(
        design.system, design.controller(), scenario, track=case.track, t_end=case.t_end, dt=case.dt,
        max_bytes=max_bytes, max_steps=max_steps,
    )


def run_sensors(
    plant: System,
    sensors: Sensors,
    X: np.ndarray,
    dt: float,
    *,
    rng: np.random.Generator | None = None,
    u: np.ndarray | None = None,
    vsp: np.ndarray | None = None,
) -> np.ndarray:
    """What the controller would see of a given true state sequence.

    Parameters
    ----------
    plant : System
        The plant model (for the encoders; for a model-based estimator also its model at these
        parameters, with the speed loop when it is a speed-loop model).
    sensors : Sensors
    X : ndarray (M, n)
        True states at the samples.
    dt : float
        Sample period.
    rng : numpy.random.Generator, optional
        For the noise (default: seed 0).
    u : ndarray (M,), optional
        The command held over ``[t_k, t_k+1)`` (required by an estimator that uses the commands).
    vsp : ndarray (M,), optional
        The speed set-point at ``t_k`` (required by an estimator whose model has the speed loop).

    Returns
    -------
    ndarray (M, n)
        The estimates (row ``k`` is what the controller uses at sample ``k``); the sensors start from
        the noise-free reading of ``X[0]``.
    """
    design_drive = SpeedLoop(tau=float(plant.params["tau"])) if is_speed_loop_model(plant) else None
    base = base_model(plant)
    X = np.atleast_2d(np.asarray(X, dtype=float))
    if X.ndim != 2 or X.shape[1] != base.n_states:
        raise ShapeError(f"X must have shape (M, {base.n_states}), got {X.shape}")
    m = X.shape[0]
    est = sensors.estimator
    probe = EstimatorContext(base, EncoderModel(base), sensors, int(sensors.delay), IdealDrive(), design_drive)
    needs = est.drive_states(probe)
    drive: Drive = SpeedLoop() if needs else IdealDrive()

    def per_sample(v: np.ndarray | None, what: str, needed: bool) -> np.ndarray:
        if v is None:
            if needed:
                raise ConfigError(f"the {est.name} estimator needs {what} at every sample (run_sensors(..., {what}=...))")
            return np.zeros(m)
        arr = np.asarray(v, dtype=float).reshape(-1)
        if arr.size != m:
            raise ShapeError(f"{what} must have one entry per sample ({m}), got {np.asarray(v).shape}")
        return arr

    U = per_sample(u, "u", est.uses_commands)
    V = per_sample(vsp, "vsp", bool(needs))
    spec = loop_spec(base, n_ctrl=base.n_states, drive=drive, sensors=sensors, design_drive=design_drive)
    fun = sensor_function(spec)
    enc = spec.encoders
    res = enc.resolutions(sensors)
    rng = rng if rng is not None else np.random.default_rng(0)
    noise = rng.standard_normal((m, enc.n)) * enc.noise_std(sensors)
    values: dict[str, Any] = {"dt": float(dt), "res": res}
    est_values = est.values(spec.context, float(dt))
    values.update({f"est_{k}": v for k, v in est_values.items()})
    y0 = enc.read(X[0], res)
    d0 = np.array([V[0]]) if drive.memory else np.zeros(0)
    mem = est.initial_memory(spec.context, y0, X[0], d0, est_values)
    slot = np.concatenate([y0, X[0, list(enc.rates)]]) if est.uses_true_rates else y0
    M0 = np.concatenate([mem, np.tile(slot, spec.delay) if spec.delay else np.zeros(0)])
    # the carried state is the sensor memory; the true states, the noise and the commands are per-step inputs
    loop = StepLoop(fun, compile=False)
    per_step = {"x": X, "noise": noise, "u": U[:, None], "drive": V[:, None]}
    _, _, outs = loop(M0, input_values(fun, {**per_step, **values}, 1), m, record=False)
    return outs[0]
