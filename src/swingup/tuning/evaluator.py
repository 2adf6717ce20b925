"""One evaluation of the weight search: (Q, R) -> TV-LQR -> closed-loop runs -> J.

:class:`Evaluator` keeps everything that does not depend on the weights (the reference sampled at
the Riccati integration nodes, the Jacobians ``B(t)`` on the gain grid, the end-state
linearisation, the compiled step loops), so an evaluation is a CARE, one compiled backward sweep,
one gain product and one compiled simulation per scenario. The gains are identical to
:func:`swingup.lqr.tvlqr`'s (the same integrator on the same nodes; tested).

A design that fails gets the finite ``penalty`` instead of its cost and a failure kind:

* ``"care"``: no stabilising CARE solution at the end state (or a LAPACK failure);
* ``"riccati"``: the backward Riccati sweep blew up (NaN/Inf);
* ``"diverged"``: a simulated state or command became NaN/Inf (or the cost overflowed);
* ``"track"``: the cart passed the end of the track;
* ``"no-swing-up"``: with ``require_success`` (the default), a run of a scenario that requires it
  ended outside the success tolerances of :class:`~swingup.simulation.SuccessCriteria` (so a tuned controller always swings up).

A finite cost above the penalty is clipped to it (not a failure).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util.blas import single_thread_blas
from .._util.checks import check_weights
from .._util.grid import uniform_grid
from ..control.tables import TwoDofController
from ..errors import ConfigError, NumericalError, SwingupError
from ..lqr import GainSchedule
from ..lqr.care import lqr
from ..lqr.riccati import RiccatiBlowUpError, RiccatiSweep, _schedule, solve_sweep
from ..models.system import System, dumps, loads
from ..pipeline import Design
from ..simulation import SimulationResult, SuccessCriteria, simulate
from .cost import CostDefinition, CostParts, closed_loop_cost, mean_parts
from .scenarios import TuningScenario

FAILURE_KINDS = ("care", "riccati", "diverged", "track", "no-swing-up")
"""The ways a candidate design can fail (see the module docstring)."""


@dataclass(frozen=True)
class Evaluation:
    """The result of one candidate.

    Attributes
    ----------
    J : float
        The (scenario-mean) cost, or the penalty for a failed design; always finite once a penalty is set.
    parts : CostParts or None
        The mean parts (``None`` for a failure).
    failure : str or None
        One of :data:`FAILURE_KINDS`, or ``None``.
    success : bool
        Every scenario's run met the success criteria (swing-up completed, cart on the track).
    """

    J: float
    parts: CostParts | None
    failure: str | None
    success: bool


class GainSweep:
    """The finite-horizon TV-LQR of :func:`swingup.lqr.tvlqr` with the weight-independent work done once.

    Parameters
    ----------
    system : System
    reference : Reference
    dt : float
        Gain grid spacing.
    max_step : float, optional
        Largest backward RK4 step (default: the rule of :func:`swingup.lqr.riccati.step_rule`, as ``tvlqr``).
    """

    def __init__(self, system: System, reference: Any, *, dt: float = 1e-3, max_step: float | None = None) -> None:
        self.system = system
        self.reference = reference
        pv = system.param_values
        self._p = pv
        T = float(reference.horizon)
        self._sweep = RiccatiSweep(system, reference, uniform_grid(T, dt), max_step=max_step, p=pv)
        self.t = self._sweep.t
        self.x_ref, self.u_ref = self._sweep.x_ref, self._sweep.u_ref
        xT, uT = (np.asarray(v)[-1] for v in reference.evaluate(np.array([T])))
        fx = system.f(xT, uT, pv)
        if np.max(np.abs(fx)) > 1e-8:
            raise ConfigError(f"the reference does not end at an equilibrium (f = {fx}); the CARE needs one")
        self._AT, self._BT = system.linearize(xT, uT, pv)

    def __call__(self, Q: object, R: object) -> GainSchedule:
        """The gain schedule for ``(Q, R)``.

        Raises
        ------
        NotStabilizableError, NumericalError
            CARE failure.
        RiccatiBlowUpError
            The backward sweep blew up (a :class:`~swingup.errors.NumericalError`).
        """
        t0 = time.perf_counter()
        system = self.system
        n, m = system.n_states, system.n_inputs
        Qa, Ra = check_weights(Q, R, n, m)
        terminal = lqr(self._AT, self._BT, Qa, Ra)
        Sa = terminal.S
        Rinv = np.linalg.inv(Ra)
        _, P = solve_sweep(self._sweep, Sa, Qa, Rinv)  # the steps as tvlqr's (its closed-loop check too)
        return _schedule(
            system, self.t, P, self.x_ref, self.u_ref, self._p, Qa, Ra, Sa, Rinv, terminal,
            symmetric=bool(np.array_equal(Sa, Sa.T)), t0=t0,
        )


class Evaluator:
    """Scores weights on a design's trajectory over one or more scenarios.

    Parameters
    ----------
    design : Design
        Supplies the plant model, the reference and the grids (``case.dt``, ``case.max_step``,
        ``case.t_end``, the track).
    scenarios : sequence of TuningScenario
        Default: the nominal plant from the reference's start.
    cost : CostDefinition, optional
        Default: the feedback part with ``w = design.case.energy_weight``.
    penalty : float, optional
        The cost given to a failed design (``None``: ``inf``; the search sets a finite one).
    require_success : bool
        Count a run that does not swing up (final state outside the success tolerances) as a
        failure.

    Examples
    --------
    >>> from swingup.pipeline import design, get_case
    >>> from swingup.tuning import Evaluator
    >>> d = design(get_case("paper").replace(reference="paper"))
    >>> ev = Evaluator(d)
    >>> e = ev.evaluate(d.case.Q, d.case.R)
    >>> e.failure is None and e.success
    True
    """

    def __init__(
        self,
        design: Design,
        scenarios: Sequence[TuningScenario] = (),
        *,
        cost: CostDefinition | None = None,
        penalty: float | None = None,
        require_success: bool = True,
    ) -> None:
        self.design = design
        self.require_success = bool(require_success)
        self.scenarios: tuple[TuningScenario, ...] = tuple(scenarios) or (TuningScenario(),)
        self.cost = cost or CostDefinition(energy_weight=float(design.case.energy_weight))
        if penalty is not None and not (np.isfinite(penalty) and penalty > 0):
            raise ConfigError(f"the failure penalty must be finite and positive, got {penalty}")
        self.penalty = penalty
        case = design.case
        sys_ = design.system
        with single_thread_blas():
            self.sweep = GainSweep(sys_, design.reference, dt=case.dt, max_step=case.max_step)
        x_start = self.sweep.x_ref[0]
        self._x0 = [s.initial_state(x_start, sys_.state_names) for s in self.scenarios]
        self._params = [s.params(sys_.param_names, sys_.param_values) for s in self.scenarios]
        self._criteria = SuccessCriteria(track=case.track)

    # ------------------------------------------------------------------ pieces
    def gains(self, Q: object, R: object) -> GainSchedule:
        """The TV-LQR gains for ``(Q, R)`` (raises on CARE / Riccati failure)."""
        return self.sweep(Q, R)

    def with_weights(self, Q: object, R: object) -> Design:
        """The design with these weights (a :class:`~swingup.pipeline.Design`, as ``design.with_weights``)."""
        d = self.design
        g = self.gains(Q, R)
        if g.terminal is None:  # pragma: no cover - the sweep always solves the CARE for S
            raise NumericalError("internal: the gain schedule has no terminal LQR")
        return Design(d.case.replace(Q=g.Q, R=g.R), d.trajectory, d.reference, g, g.terminal, dict(d.timings, tvlqr=g.compute_time))

    def simulate(self, gains: GainSchedule, index: int = 0) -> SimulationResult:
        """The closed-loop run of scenario ``index`` with these gains."""
        sc = self.scenarios[index]
        ctrl = TwoDofController.from_schedule(gains, feedback=True)
        sim = sc.simulator or simulate
        case = self.design.case
        return sim(
            self.design.system,
            ctrl,
            self._x0[index],
            t_end=case.t_end,
            dt=case.dt,
            params=self._params[index],
            criteria=self._criteria,
        )

    # ------------------------------------------------------------------ the cost
    def _fail(self, kind: str) -> Evaluation:
        return Evaluation(J=float("inf") if self.penalty is None else float(self.penalty), parts=None, failure=kind, success=False)

    def evaluate(self, Q: object, R: object) -> Evaluation:
        """The cost of ``(Q, R)``: mean over the scenarios, or the penalty for a failed design.

        Invalid weights (wrong shape, not PSD/PD) raise; numerical failures never do.
        """
        n, m = self.design.system.n_states, self.design.system.n_inputs
        Qa, Ra = check_weights(Q, R, n, m)  # user errors raise here
        with single_thread_blas(), np.errstate(all="ignore"):
            try:
                gains = self.sweep(Qa, Ra)
            except RiccatiBlowUpError:
                return self._fail("riccati")
            except (SwingupError, np.linalg.LinAlgError, ValueError):
                return self._fail("care")
            parts: list[CostParts] = []
            success = True
            for i in range(len(self.scenarios)):
                try:
                    res = self.simulate(gains, i)
                except (np.linalg.LinAlgError, FloatingPointError, OverflowError):
                    return self._fail("diverged")
                if res.diverged:
                    return self._fail("diverged")
                if res.left_track:
                    return self._fail("track")
                p = closed_loop_cost(res, self.cost)
                if not p.finite:
                    return self._fail("diverged")
                if self.require_success and self.scenarios[i].require_success and not res.success:
                    return self._fail("no-swing-up")
                parts.append(p)
                success = success and res.success
            mean = mean_parts(parts, [s.weight for s in self.scenarios])
        J = mean.J
        if self.penalty is not None:
            J = min(J, float(self.penalty))
        return Evaluation(J=float(J), parts=mean, failure=None, success=bool(success))

    # ------------------------------------------------------------------ transport
    def to_bytes(self) -> bytes:
        """A self-contained serialisation (the CasADi models included; compiled kernels are rebuilt
        from the disk cache on the other side)."""
        state = {
            "design": self.design,
            "scenarios": self.scenarios,
            "cost": self.cost,
            "penalty": self.penalty,
            "require_success": self.require_success,
        }
        return dumps(state)

    @classmethod
    def from_bytes(cls, payload: bytes) -> Evaluator:
        """Rebuild an evaluator from :meth:`to_bytes`."""
        state = loads(payload)
        return cls(
            state["design"], state["scenarios"], cost=state["cost"], penalty=state["penalty"], require_success=state["require_success"]
        )
