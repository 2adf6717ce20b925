"""The N-link cart pendulum on MuJoCo (``pip install swingup[mujoco]``), driven through the speed loop.

:func:`mjcf` writes a MuJoCo model of the cart-pendulum family from the same parameters as
:func:`swingup.models.families.cart_pendulum`: a cart on a slide joint along ``x``, a chain of hinges about
``-y`` (so a positive angle tilts a link toward ``-x``, as in the project's convention), each link with
its mass ``m``, its centre of mass at ``a`` from the pivot, its inertia ``J`` about the centre and the
joint damping ``d`` (MuJoCo's joint damping acts on the relative rate, like the model's). The cart is
driven by a velocity actuator with an integrator: the control is ``u``, the actuator's activation is
the speed set-point ``vsp`` (``vsp' = u``) and the force is ``kv (vsp - dx)`` with
``kv = M_total / tau``, so the cart acceleration is ``(vsp - dx) / tau`` -- the paper's speed loop.
The pendulum's reaction on the cart is the only difference from the project's model; a heavy cart
(``cart_mass``, default 1e6 kg, i.e. a stiff drive) makes it negligible, a light one makes the drive
feel the pendulum.

MuJoCo's joint angles are relative; :class:`MujocoPlant` converts to and from the project's state
``[phi1, dphi1, ..., x, dx]`` (absolute angles from the upright). Contacts are off; the integrator is
MuJoCo's RK4.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ...errors import ConfigError, ShapeError
from ...models.actuator import base_model
from ...models.families.cart_pendulum import is_cart_pendulum, links_from_params
from ...models.system import System
from . import PlantBackend, register_backend


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError:  # pragma: no cover - depends on the environment
        raise ConfigError("the MuJoCo plant needs the mujoco package: pip install 'swingup[mujoco]'") from None
    return mujoco


def mjcf(
    params: Mapping[str, float],
    *,
    tau: float = 0.01,
    timestep: float = 1e-4,
    cart_mass: float = 1e6,
    v_max: float | None = None,
) -> str:
    """The MJCF text of the cart pendulum with parameters ``params`` (``g``, ``L1``, ``a1``, ...).

    Parameters
    ----------
    params : mapping
        Cart-pendulum parameters (:func:`swingup.models.links_from_params`).
    tau : float
        Speed-loop time constant (s).
    timestep : float
        MuJoCo's integration step (s).
    cart_mass : float
        Mass of the cart (kg).
    v_max : float, optional
        Limit of the speed set-point (the actuator's activation range).
    """
    if not (tau > 0 and timestep > 0 and cart_mass > 0):
        raise ConfigError("tau, timestep and cart_mass must be positive")
    g, links = links_from_params(params)
    total = cart_mass + sum(ln.m for ln in links)
    kv = total / tau
    parts = []
    for i, ln in enumerate(links):
        pos = "0 0 0" if i == 0 else f"0 0 {links[i - 1].L!r}"
        J = max(ln.J, 1e-12)
        parts.append(
            f'<body name="link{i + 1}" pos="{pos}">'
            f'<joint name="hinge{i + 1}" type="hinge" axis="0 -1 0" damping="{ln.d!r}"/>'
            f'<inertial pos="0 0 {ln.a!r}" mass="{ln.m!r}" diaginertia="{J!r} {J!r} {J!r}"/>'
            f'<geom type="capsule" fromto="0 0 0 0 0 {ln.L!r}" size="0.006" rgba="0.2 0.4 0.8 1"/>'
        )
    body = "".join(parts) + "</body>" * len(links)
    act_range = "" if v_max is None else f' actlimited="true" actrange="{-v_max!r} {v_max!r}"'
    return f"""<mujoco model="cart_pendulum_{len(links)}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep!r}" gravity="0 0 {-g!r}" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="cart" pos="0 0 0">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="{cart_mass!r}" diaginertia="1 1 1"/>
      <geom type="box" size="0.05 0.03 0.02" rgba="0.3 0.3 0.3 1"/>
      {body}
    </body>
  </worldbody>
  <actuator>
    <general name="speed_loop" joint="slide" dyntype="integrator" gaintype="fixed" gainprm="{kv!r}"
             biastype="affine" biasprm="0 0 {-kv!r}"{act_range}/>
  </actuator>
</mujoco>
"""


class MujocoPlant:
    """A MuJoCo cart pendulum with the project's state convention.

    Parameters
    ----------
    system : System
        A cart-pendulum model (or its speed-loop model); its parameter values are used unless
        ``params`` is given.
    params : array_like, optional
        Parameter vector of the model without the speed loop.
    tau : float
        Speed-loop time constant (s).
    timestep : float
        MuJoCo's step (s).
    cart_mass : float
        Cart mass (kg); see the module notes.
    v_max : float, optional
        Limit of ``vsp``.
    """

    def __init__(
        self,
        system: System,
        *,
        params: Any = None,
        tau: float = 0.01,
        timestep: float = 1e-4,
        cart_mass: float = 1e6,
        v_max: float | None = None,
    ) -> None:
        mj = _mujoco()
        base = base_model(system)
        if not is_cart_pendulum(base):
            raise ShapeError(f"the MuJoCo plant builds cart pendulums; {system.name!r} is not one")
        pv = base.param_values if params is None else np.asarray(params, dtype=float)
        self.system = base
        self.params = dict(zip(base.param_names, map(float, pv), strict=True))
        self.n_links = int(base.info["n_links"])
        self.timestep = float(timestep)
        self.model = mj.MjModel.from_xml_string(mjcf(self.params, tau=tau, timestep=timestep, cart_mass=cart_mass, v_max=v_max))
        self.data = mj.MjData(self.model)
        self._mj = mj

    # ------------------------------------------------------------------ state conversion
    def set_state(self, x: Any, vsp: float | None = None) -> None:
        """Set the plant to the project's state ``x`` (and the set-point ``vsp``, default ``dx``)."""
        x = np.asarray(x, dtype=float)
        N = self.n_links
        if x.shape != (2 * N + 2,):
            raise ShapeError(f"state of {2 * N + 2} entries expected, got {x.shape}")
        phi = x[0 : 2 * N : 2]
        dphi = x[1 : 2 * N : 2]
        rel = np.diff(np.concatenate([[0.0], phi]))
        drel = np.diff(np.concatenate([[0.0], dphi]))
        self._mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = np.concatenate([[x[2 * N]], rel])
        self.data.qvel[:] = np.concatenate([[x[2 * N + 1]], drel])
        self.data.act[:] = [x[2 * N + 1] if vsp is None else vsp]
        self._mj.mj_forward(self.model, self.data)

    def state(self) -> np.ndarray:
        """The project's state ``[phi1, dphi1, ..., x, dx]``."""
        N = self.n_links
        phi = np.cumsum(self.data.qpos[1:])
        dphi = np.cumsum(self.data.qvel[1:])
        out = np.empty(2 * N + 2)
        out[0 : 2 * N : 2] = phi
        out[1 : 2 * N : 2] = dphi
        out[2 * N] = self.data.qpos[0]
        out[2 * N + 1] = self.data.qvel[0]
        return out

    @property
    def vsp(self) -> float:
        """The speed set-point (the actuator's activation)."""
        return float(self.data.act[0])

    @property
    def time(self) -> float:
        """MuJoCo's time."""
        return float(self.data.time)

    def add_velocity(self, dx: np.ndarray) -> None:
        """Add a jump ``dx`` (project's state layout; only the rates are used) to the velocities."""
        N = self.n_links
        dphi = np.asarray(dx, dtype=float)[1 : 2 * N : 2]
        self.data.qvel[1:] += np.diff(np.concatenate([[0.0], dphi]))
        self.data.qvel[0] += float(dx[2 * N + 1])

    def step(self, u: float, duration: float) -> None:
        """Hold ``u`` (the set-point's rate) for ``duration`` seconds (whole MuJoCo steps)."""
        n = max(1, int(round(duration / self.timestep)))
        self.data.ctrl[0] = float(u)
        for _ in range(n):
            self._mj.mj_step(self.model, self.data)


@dataclass(frozen=True)
class MujocoBackend(PlantBackend):
    """The cart pendulum on MuJoCo (``engine = "mujoco"``), driven through its speed loop.

    The controller side (encoders, estimator, delay, the 2-DOF law) is the apparatus's
    (:func:`~swingup.simulation.apparatus.loop.controller_function`, evaluated every period); the
    plant is MuJoCo's (:class:`MujocoPlant`). The drive must be the speed loop (MuJoCo's actuator
    models it) without an acceleration limit; velocity jumps are supported, added accelerations are
    not.

    Parameters
    ----------
    timestep : float
        MuJoCo's integration step (s).
    cart_mass : float
        Mass of the cart (kg); see the module notes.
    """

    name: ClassVar[str] = "mujoco"

    timestep: float = 1e-4
    cart_mass: float = 1e6

    def __post_init__(self) -> None:
        for k in ("timestep", "cart_mass"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"the MuJoCo {k} must be a positive number, got {v!r}")
            object.__setattr__(self, k, float(v))

    def check(self, apparatus: Any) -> None:
        """The cart pendulum on its speed loop, no acceleration limit, no step disturbances."""
        from ..apparatus.drives.speed_loop import SpeedLoop

        if not is_cart_pendulum(apparatus.plant):
            raise ShapeError(f"the MuJoCo plant builds cart pendulums; {apparatus.plant.name!r} is not one")
        drive = apparatus.drive
        if not isinstance(drive, SpeedLoop):
            raise ConfigError("the MuJoCo plant is driven by its speed loop: use drive = 'speed_loop'")
        if drive.a_max is not None:
            raise ConfigError("the MuJoCo plant has no acceleration limit; remove a_max")
        if any(d.kind == "step" for d in apparatus.scenario.disturbances):
            raise ConfigError("step disturbances are not supported on the MuJoCo plant (impulses are)")

    def run_info(self) -> dict[str, Any]:
        """The engine and its parameters."""
        return {"plant": "mujoco", "timestep": self.timestep, "cart_mass": self.cart_mass}

    def execute(self, apparatus: Any, inputs: Any) -> Any:
        """The run, one MuJoCo integration of ``dt`` per period."""
        from ..apparatus.loop import RunRecord, controller_function, input_values

        app = apparatus
        spec = app.spec
        plant = app.plant
        lay = app.layout
        n, nc, nq = plant.n_states, app.n_ctrl, spec.encoders.n
        fun = plant.kernel(f"mujoco_controller_{spec.key}", lambda: controller_function(spec))
        vals = inputs.values
        consts = input_values(fun, vals, 7)
        dt = float(vals["dt"])
        tau_v = float(vals["drive_tau"])
        sl = lay.slices()
        S0 = inputs.S0
        mem = np.concatenate([S0[sl["estimator"]], S0[sl["buffer"]]])
        x0v = S0[sl["x"]]
        mp = MujocoPlant(plant, params=vals["p"], tau=tau_v, timestep=self.timestep, cart_mass=self.cart_mass, v_max=app.drive.v_max)
        mp.set_state(x0v, vsp=S0[sl["drive"]][0])
        xr_t, ur_t, K_t = app.tables["x_ref"], app.tables["u_ref"], app.tables["K"]
        exo = inputs.exo
        steps = app.n_steps
        X = np.empty((steps + 1, n))
        V = np.empty((steps + 1, 1))
        XH = np.empty((steps, nc))
        U = np.empty((steps, 1))
        A = np.empty((steps, 1))
        X[0], V[0, 0] = x0v, mp.vsp
        failed_step = 0
        positions = plant.states_of_kind("position")
        k_end = steps
        for k in range(steps):
            noise = exo[k, :nq] if exo is not None else np.zeros(nq)
            mem_n, u, xc, a = fun(mem, X[k], V[k], xr_t[k], ur_t[k], K_t[k], noise, *consts)
            mem = np.asarray(mem_n).reshape(-1)
            uk = float(u)
            XH[k] = np.asarray(xc).reshape(-1)
            U[k, 0] = uk
            A[k, 0] = float(a)
            if exo is not None and np.any(exo[k, nq : nq + n]):
                mp.add_velocity(exo[k, nq : nq + n])
            mp.step(uk, dt)
            X[k + 1] = mp.state()
            V[k + 1, 0] = mp.vsp
            if any(abs(X[k + 1, i]) > app.track for i in positions):
                failed_step = k + 1
                k_end = k + 1
                break
        if k_end < steps:  # frozen at the stop, as in the compiled apparatus
            X[k_end + 1 :] = X[k_end]
            V[k_end + 1 :] = V[k_end]
            XH[k_end:] = XH[k_end - 1]
            U[k_end:] = U[k_end - 1]
            A[k_end:] = A[k_end - 1]
        return RunRecord(x=X, drive=V, u=U, xhat=XH, applied=A, failed_step=failed_step)


register_backend(MujocoBackend)


def simulate_mujoco(
    design: Any,
    scenario: Any = None,
    *,
    seed: int | None = 0,
    params: Any = None,
    tau: float | None = None,
    x0: Any = None,
    timestep: float = 1e-4,
    cart_mass: float = 1e6,
) -> Any:
    """Run a design with the apparatus's sensors and controller on the MuJoCo plant.

    The same as :func:`swingup.simulation.apparatus.simulate_apparatus` with the scenario's engine
    :class:`MujocoBackend` (``timestep``, ``cart_mass``); the default scenario is the speed loop
    with exact sensors.

    Returns
    -------
    swingup.simulation.result.ClosedLoopRun
    """
    from ..apparatus import Drive, Scenario, simulate_apparatus

    scenario = scenario or Scenario(drive=Drive.speed_loop())
    engine = MujocoBackend(timestep=timestep, cart_mass=cart_mass)
    return simulate_apparatus(design, scenario.replace(engine=engine), seed=seed, params=params, tau=tau, x0=x0)
