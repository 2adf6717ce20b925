"""The project's own model in the compiled loop: the default plant backend (``engine = "own"``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import casadi as ca
import numpy as np

from ...codegen.steploop import StepLoop
from ...models.system import System
from . import PlantBackend, register_backend

if TYPE_CHECKING:  # pragma: no cover
    from ..apparatus.loop import Apparatus, LoopSpec, RunInputs, RunRecord

@dataclass(frozen=True)
class CompiledBackend(PlantBackend):
    """The whole period (encoders, estimator, controller, drive, ``substeps`` RK4 steps of the plant)
    as one CasADi function, run over the steps as compiled C (:class:`~swingup.codegen.steploop.StepLoop`):
    one call per run, no Python per step.

    A variant of the plant model subclasses this and overrides :meth:`plant_rhs` (give it another
    ``name``: the compiled kernel is kept per backend).
    """

    name: ClassVar[str] = "own"

    def plant_rhs(self, plant: System, x: Any, a: Any, p: Any) -> Any:
        """The plant's right-hand side under the applied input ``a``: the project's model."""
        return plant.casadi_f(x, a, p)

    def step_function(self, spec: LoopSpec) -> ca.Function:
        """One period of the apparatus with this backend's plant (:func:`~swingup.simulation.apparatus.loop.step_function`)."""
        from ..apparatus.loop import step_function

        return step_function(spec, rhs=self.plant_rhs, name=self.structure_key())

    def loop(self, apparatus: Apparatus) -> StepLoop:
        """The compiled loop of an apparatus (built once per model structure and members, cached on the plant)."""
        spec = apparatus.spec

        def build() -> StepLoop:
            apparatus.check_size(apparatus.n_steps)  # the compiled step, before it is built
            return StepLoop(self.step_function(spec))

        return apparatus.plant.kernel(f"apparatus_{spec.key}_{self.structure_key()}", build)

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
