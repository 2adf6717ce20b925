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

import time
from typing import Any, Mapping

import numpy as np

from ...errors import ConfigError, ShapeError
from ...models.actuator import base_model
from ...models.families.cart_pendulum import links_from_params
from ...models.system import System

__all__ = ["mujoco_available", "mjcf", "MujocoPlant", "simulate_mujoco"]


def mujoco_available() -> bool:
    """Whether the ``mujoco`` package can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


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
        if base.info.get("family") != "cart_pendulum":
            raise ShapeError(f"the MuJoCo plant builds cart pendulums; {system.name!r} is not one")
        pv = base.param_values if params is None else np.asarray(params, dtype=float)
        self.system = base
        self.params = dict(zip(base.param_names, map(float, pv)))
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

    The controller side (encoders, velocity estimation, delay, the 2-DOF law) is the same CasADi code
    as in :func:`swingup.simulation.apparatus.simulate_apparatus`; the plant is MuJoCo's. The drive is
    the speed loop (``scenario.drive.tau``); velocity jumps are supported, added accelerations and an
    acceleration limit are not.

    Returns
    -------
    swingup.simulation.result.ClosedLoopRun
    """
    import casadi as ca

    from ..apparatus import Drive, Scenario, _control, _sensor_side, apparatus_for

    scenario = scenario or Scenario(drive=Drive.speed_loop())
    if scenario.drive.kind != "speed_loop":
        raise ConfigError("the MuJoCo plant is driven by its speed loop: use drive = 'speed_loop'")
    if scenario.drive.a_max is not None:
        raise ConfigError("the MuJoCo plant has no acceleration limit; remove a_max")
    if any(d.kind == "step" for d in scenario.disturbances):
        raise ConfigError("step disturbances are not supported on the MuJoCo plant (impulses are)")
    t_start = time.perf_counter()
    app = apparatus_for(design, scenario)
    plant = app.plant
    lay = app.layout
    n, nc = plant.n_states, app.n_ctrl
    key = f"mujoco_ctrl_{nc}_{lay.velocity}_{lay.delay}"

    def build() -> Any:
        nmem = lay.nq + lay.nv + lay.delay * lay.nb
        M = ca.SX.sym("mem", nmem)
        mem = {"ylast": M[0 : lay.nq], "vest": M[lay.nq : lay.nq + lay.nv], "buf": M[lay.nq + lay.nv :]}
        x = ca.SX.sym("x", n)
        vsp = ca.SX.sym("vsp")
        noise = ca.SX.sym("noise", lay.nq)
        res = ca.SX.sym("res", lay.nq)
        dt = ca.SX.sym("dt")
        alpha = ca.SX.sym("alpha")
        xr = ca.SX.sym("xr", nc)
        ur = ca.SX.sym("ur", 1)
        Kv = ca.SX.sym("K", nc)
        fb = ca.SX.sym("fb")
        umin = ca.SX.sym("umin", 1)
        umax = ca.SX.sym("umax", 1)
        xhat, nxt = _sensor_side(lay, mem, x, noise, res, dt, alpha)
        xc = ca.vertcat(xhat, vsp) if nc == n + 1 else xhat
        u = _control(app.controller.angle_mask.tolist(), xc, xr, ur, Kv, fb, umin, umax)
        return ca.Function(
            "mujoco_controller",
            [M, x, vsp, noise, res, dt, alpha, xr, ur, Kv, fb, umin, umax],
            [ca.vertcat(nxt["ylast"], nxt["vest"], nxt["buf"]), u, xc],
        )

    fun = plant.kernel(key, build)
    rng = np.random.default_rng(seed)
    ri = app.run_inputs(params=params, tau=tau, x0=x0, rng=rng)
    pv, dt, tau_v = ri.consts[0], ri.consts[1], ri.consts[2]
    fb, umin, umax, res, alpha = ri.consts[6], ri.consts[7], ri.consts[8], ri.consts[9], ri.consts[10]
    sl = lay.slices()
    S0 = ri.S0
    mem = np.concatenate([S0[sl["ylast"]], S0[sl["vest"]], S0[sl["buf"]]])
    x0v = S0[sl["x"]]
    mp = MujocoPlant(plant, params=pv, tau=tau_v, timestep=timestep, cart_mass=cart_mass, v_max=scenario.drive.v_max)
    mp.set_state(x0v, vsp=S0[sl["vsp"]][0])
    xr_t, ur_t, K_t = app._tables
    exo = ri.exo
    steps = app.n_steps
    X = np.empty((steps + 1, n))
    V = np.empty(steps + 1)
    XH = np.empty((steps + 1, nc))
    U = np.empty(steps + 1)
    A = np.empty(steps + 1)
    X[0], V[0] = x0v, mp.vsp
    failed_at = None
    xi = plant.state_index("x")
    dxi = plant.state_index("dx")
    k_end = steps
    for k in range(steps):
        noise = exo[k, : lay.nq] if exo is not None else np.zeros(lay.nq)
        mem_n, u, xc = fun(mem, X[k], V[k], noise, res, dt, alpha, xr_t[k], ur_t[k], K_t[k], fb, umin, umax)
        mem = np.asarray(mem_n).reshape(-1)
        uk = float(u)
        XH[k] = np.asarray(xc).reshape(-1)
        U[k] = uk
        A[k] = (V[k] - X[k, dxi]) / tau_v
        if exo is not None and np.any(exo[k, lay.nq : lay.nq + n]):
            mp.add_velocity(exo[k, lay.nq : lay.nq + n])
        mp.step(uk, dt)
        X[k + 1] = mp.state()
        V[k + 1] = mp.vsp
        if abs(X[k + 1, xi]) > app.track:
            failed_at = float(app.t[k + 1])
            k_end = k + 1
            break
    if k_end < steps:  # frozen at the stop, as in the compiled apparatus
        X[k_end + 1 :] = X[k_end]
        V[k_end + 1 :] = V[k_end]
        XH[k_end:] = XH[k_end - 1]
        U[k_end:] = U[k_end - 1]
        A[k_end:] = A[k_end - 1]
    else:
        XH[steps], U[steps], A[steps] = XH[steps - 1], U[steps - 1], A[steps - 1]
    from ...models.actuator import SPEED_STATE

    names = plant.state_names
    return app.run_record(
        x=X,
        u=U[:, None],
        xhat=XH,
        applied=A[:, None],
        drive_state=V[:, None],
        failed_at=failed_at,
        ctrl_names=names + ((SPEED_STATE,) if nc == n + 1 else ()),
        wall=time.perf_counter() - t_start,
        info={"plant": "mujoco", "timestep": timestep, "cart_mass": cart_mass},
    )
