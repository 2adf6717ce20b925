"""The project's own model in the compiled loop: the default plant backend (``engine = "own"``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import casadi as ca
import numpy as np

from ...codegen.lanes import LaneLoop, lanes_exact
from ...codegen.steploop import StepLoop
from ...models.system import System
from . import PlantBackend, register_backend

if TYPE_CHECKING:  # pragma: no cover
    from ..apparatus.loop import Apparatus, LaneRecord, LoopSpec, RunInputs, RunRecord

@dataclass(frozen=True)
class CompiledBackend(PlantBackend):
    """The whole period (encoders, estimator, controller, drive, ``substeps`` RK4 steps of the plant)
    as one CasADi function, run over the steps as compiled C (:class:`~swingup.codegen.steploop.StepLoop`):
    one call per run, no Python per step.

    A variant of the plant model subclasses this and overrides :meth:`plant_rhs` (give it another
    ``name``: the compiled kernel is kept per backend).

    Several runs also go in lanes (:meth:`execute_lanes`, :class:`~swingup.codegen.lanes.LaneLoop`):
    the same period generated as vector C, several runs per vector, every run's numbers those of
    :meth:`execute` to the last bit.
    """

    name: ClassVar[str] = "own"

    def plant_rhs(self, plant: System, x: Any, a: Any, p: Any) -> Any:
        """The plant's right-hand side under the applied input ``a``: the project's model."""
        return plant.casadi_f(x, a, p)

    def step_function(self, spec: LoopSpec) -> ca.Function:
        """One period of the apparatus with this backend's plant (:func:`~swingup.simulation.apparatus.loop.step_function`)."""
        from ..apparatus.loop import step_function

        return step_function(spec, rhs=self.plant_rhs, name=self.structure_key())

    def _step(self, apparatus: Apparatus) -> ca.Function:
        """The period's function (built once per model structure and members, cached on the plant)."""
        spec = apparatus.spec

        def build() -> ca.Function:
            apparatus.check_size(apparatus.n_steps)  # the compiled step, before it is built
            return self.step_function(spec)

        return apparatus.plant.kernel(f"apparatus_step_{spec.key}_{self.structure_key()}", build)

    def loop(self, apparatus: Apparatus) -> StepLoop:
        """The compiled loop of an apparatus (built once per model structure and members, cached on the plant)."""
        name = f"apparatus_{apparatus.spec.key}_{self.structure_key()}"
        return apparatus.plant.kernel(name, lambda: StepLoop(self._step(apparatus)))

    def lane_loop(self, apparatus: Apparatus) -> LaneLoop:
        """The compiled lane loop of an apparatus (built once, cached on the plant; see :attr:`LaneLoop.compiled`)."""
        name = f"apparatus_lanes_{apparatus.spec.key}_{self.structure_key()}"
        return apparatus.plant.kernel(name, lambda: LaneLoop(self._step(apparatus)))

    def lane_width(self, apparatus: Apparatus) -> int:
        """Runs per vector of the lane loop (0 without a C compiler, or where lanes would not give the
        one-run numbers, :func:`~swingup.codegen.lanes.lanes_exact`: then one run at a time)."""
        if not lanes_exact():
            return 0
        loop = self.lane_loop(apparatus)
        return loop.width if loop.compiled else 0

    def execute_lanes(self, apparatus: Apparatus, inputs: Sequence[RunInputs]) -> LaneRecord:
        """Several runs in one call of the lane loop; an input equal in every run is passed once. The
        record holds the loop's arrays as views (no copy) and the peaks the loop kept."""
        from ..apparatus.loop import LaneRecord

        loop = self.lane_loop(apparatus)
        n_steps = apparatus.n_steps
        names = loop.step.name_in()[1:]
        shared = {**apparatus.tables}
        values: list[np.ndarray] = []
        per_lane: list[bool] = []
        for name in names:
            if name in shared:
                values.append(shared[name])
                per_lane.append(False)
                continue
            if name == "exo":
                exos = [ri.exo for ri in inputs]
                if all(e is exos[0] for e in exos):
                    values.append(apparatus.exo_array(inputs[0]))
                    per_lane.append(False)
                else:
                    zero = np.zeros((n_steps, apparatus.exo_array(inputs[0]).shape[-1]))
                    values.append(np.stack([zero if e is None else e for e in exos]))
                    per_lane.append(True)
                continue
            vs = [np.asarray(ri.values[name], dtype=float) for ri in inputs]
            if all(np.array_equal(vs[0], v) for v in vs[1:]):
                values.append(vs[0])
                per_lane.append(False)
            else:
                values.append(np.stack([v.reshape(-1) for v in vs]))
                per_lane.append(True)
        sl = apparatus.layout.slices()
        x_index = list(range(sl["x"].start, sl["x"].stop))
        S0 = np.stack([ri.S0 for ri in inputs])
        peaks: dict[int | str, np.ndarray] = {}
        final, x, kept = loop(S0, values, per_lane, n_steps, record=x_index, outputs=[1], start=True, peaks=peaks)
        x_peak = np.maximum(peaks["record"], np.abs(S0[:, sl["x"]]))  # and the start: NaN stays NaN
        return LaneRecord(x=x, u=kept[1], failed_step=final[:, sl["failed"]][:, 0].astype(int), x_peak=x_peak, u_peak=peaks[1])

    def execute(self, apparatus: Apparatus, inputs: RunInputs) -> RunRecord:
        """One call of the compiled loop."""
        from ..apparatus.loop import RunRecord, input_values

        loop = self.loop(apparatus)
        values = {**apparatus.tables, "exo": apparatus.exo_array(inputs), **inputs.values}
        _, states, outs = loop(inputs.S0, input_values(loop.step, values, 1), apparatus.n_steps, record=True)
        if states is None:  # pragma: no cover - the loop records the states
            raise RuntimeError("internal: the apparatus loop recorded no states")
        sl = apparatus.layout.slices()
        S0 = inputs.S0
        failed = float(states[-1, sl["failed"]][0]) if states.shape[0] else 0.0
        return RunRecord(
            x=np.vstack([S0[sl["x"]], states[:, sl["x"]]]),
            drive=np.vstack([S0[sl["drive"]], states[:, sl["drive"]]]),
            u=outs[0],
            xhat=outs[1],
            applied=outs[2],
            failed_step=int(failed),
        )


register_backend(CompiledBackend)
