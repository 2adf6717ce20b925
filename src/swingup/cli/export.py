"""``swingup export DESIGN.npz [--c DIR] [--fmu FILE.fmu] [--plant-fmu FILE.fmu] [--estimator NAME|none] [--u-max A|none] [--du-max R] ...``.

Loads a design file written by ``swingup run`` (``design.npz`` or ``design.mat``) and writes what a
rig or a simulation tool runs:

* ``--c DIR``: the 2-DOF controller as a dependency-free C99 module ``DIR/<prefix>_controller.h`` and
  ``.c`` (:func:`swingup.io.write_c_controller`): the reference and gain tables on the
  design grid, a step function computing exactly what :class:`swingup.control.TwoDofController`
  computes, and a controller object for the rig with the saturation, the rate limit ``--du-max`` and,
  with an estimator, the rig-side estimator (``DIR/<prefix>_estimator.c``, generated from the
  apparatus's estimator): it then takes the encoder readings instead of the state;
* ``--fmu FILE.fmu``: the same controller as an FMI 2.0 co-simulation FMU for Simulink, OpenModelica
  or any FMI tool (:func:`swingup.io.write_controller_fmu`; the saturation and the rate limit
  are its parameters);
* ``--plant-fmu FILE.fmu``: the design model as an FMU (:func:`swingup.io.write_plant_fmu`), with
  ``--speed-loop TAU`` behind the speed loop of time constant TAU.

The command is saturated to the design's input bounds recorded in the file (``u_min``, ``u_max``), or
to ``|u| <= A`` with ``--u-max A``; ``--u-max none``, or a file that records no bounds, gives no
saturation. The estimator is the one the design was run with (the file's ``sensors``, written by
``swingup run`` with ``[sensors]``), else none (the state is the input); ``--estimator
backward|filtered|kalman`` chooses one (with the file's encoders, else the paper's rig), ``--estimator
none`` none. A design from a plant file needs ``--plant-file`` for an estimator or the plant FMU
(its SHA-256 must be the recorded one). Prints the files, the saturation and the memory footprint.

DIR is checked (a writable folder, not a file) and locked before the design file is read; every file
is written under a temporary name and renamed, so an existing module or FMU is replaced whole. A
design file whose folder has no ``summary.json``, or does not match its manifest, is loaded with a
warning. The design file is checked before it is used (:func:`swingup.io.load_design`);
``--max-design-bytes`` raises its size limit (default 1G).
"""

from __future__ import annotations

import argparse
import contextlib
from typing import Any

from ._common import NO_BOUND, add_design_limit, add_plant_file, bound_or_none, help_text

ESTIMATOR_CHOICES = ("none", "backward", "filtered", "kalman")


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand."""
    p = subparsers.add_parser(
        "export",
        help="export a design file to a C99 controller module and FMI 2.0 FMUs",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("design", metavar="DESIGN.npz", help="design file (design.npz or design.mat of a run)")
    p.add_argument("--c", dest="c_dir", metavar="DIR", help="folder of the generated C module")
    p.add_argument("--fmu", metavar="FILE.fmu", help="the controller as an FMI 2.0 co-simulation FMU")
    p.add_argument("--plant-fmu", metavar="FILE.fmu", help="the design model as an FMI 2.0 co-simulation FMU")
    p.add_argument("--speed-loop", type=float, metavar="TAU", help="the plant FMU behind the speed loop of this time constant (s)")
    p.add_argument(
        "--precision",
        choices=("double", "single"),
        default="double",
        help="C type of the tables and the arithmetic (default double)",
    )
    p.add_argument("--prefix", default="swingup", help="prefix of the files and C identifiers (default swingup)")
    p.add_argument(
        "--u-max", type=bound_or_none, metavar="A",
        help="saturate the command to |u| <= A; 'none': no saturation (default: the design's input bounds, when the file records them)",
    )
    p.add_argument("--du-max", type=float, metavar="R", help="rate limit of the controller object and the FMU (units of u per second)")
    p.add_argument("--estimator", choices=ESTIMATOR_CHOICES, help="the rig-side estimator (default: the design's, else none)")
    add_plant_file(p)
    add_design_limit(p)
    p.set_defaults(func=export)
    return p


def _bytes_text(n: int) -> str:
    return f"{n} bytes ({n / 1024:.1f} KiB)" if n >= 1024 else f"{n} bytes"


def _saturation(args: argparse.Namespace, tables: Any) -> tuple[Any, Any, str]:
    """``(u_min, u_max, what)`` of the options and the design file."""
    bounds = tables.bounds
    if isinstance(args.u_max, float):
        return [-args.u_max] * tables.n_inputs, [args.u_max] * tables.n_inputs, f"|u| <= {args.u_max:g} (--u-max)"
    if args.u_max == NO_BOUND:
        return None, None, "none (--u-max none)"
    if bounds is not None and bounds.u_min is not None:
        lo, hi = list(bounds.u_min), list(bounds.u_max or ())
        return lo, hi, f"u in [{', '.join(f'{v:g}' for v in lo)}; {', '.join(f'{v:g}' for v in hi)}] (the design's bounds)"
    return None, None, f"none: {args.design} records no input bounds (--u-max A)"


def _estimator(args: argparse.Namespace, tables: Any, plant: Any) -> Any:
    """The rig-side estimator of the options and the design file (``None``: the state is the input)."""
    from ..io.c_estimator import rig_estimator
    from ..simulation.apparatus import Sensors

    recorded = tables.sensors
    name = args.estimator
    if name is None:
        if recorded is None or recorded.estimator.uses_true_rates:
            return None
        sensors = recorded
    elif name == "none":
        return None
    else:
        sensors = recorded.replace(velocity=name) if recorded is not None and recorded.velocity != name else (recorded or Sensors.paper_rig(velocity=name))
    return rig_estimator(plant(), sensors, n_ctrl=tables.n_states, period=tables.dt)


def export(args: argparse.Namespace) -> int:
    """Run the ``export`` subcommand; returns the exit status."""
    from .._util.checks import positive_finite
    from .._util.outputs import RunFolder
    from ..errors import ConfigError
    from ..io import load_design

    if not (args.c_dir or args.fmu or args.plant_fmu):
        raise ConfigError("nothing to export: give --c DIR, --fmu FILE.fmu and/or --plant-fmu FILE.fmu")
    if isinstance(args.u_max, float):
        positive_finite(args.u_max, "--u-max")
    if args.du_max is not None:
        positive_finite(args.du_max, "--du-max")
    if args.speed_loop is not None:
        positive_finite(args.speed_loop, "--speed-loop")
        if not args.plant_fmu:
            raise ConfigError("--speed-loop applies to the plant FMU: give --plant-fmu FILE.fmu")
    lines: list[str] = []
    with contextlib.ExitStack() as stack:
        # a source folder: checked and locked first, but it gets no summary.json of its own
        folder = stack.enter_context(RunFolder(args.c_dir, what="--c", summary=None)) if args.c_dir else None
        tables = load_design(args.design, max_bytes=args.max_design_bytes)
        cache: dict[str, Any] = {}

        def plant() -> Any:
            if "plant" not in cache:
                cache["plant"] = tables.plant(args.plant_file)
            return cache["plant"]

        u_min, u_max, saturation = _saturation(args, tables)
        estimator = _estimator(args, tables, plant) if (args.c_dir or args.fmu) else None
        if folder is not None:
            lines += _write_c(args, tables, folder.path, u_min, u_max, estimator)
        if args.fmu:
            from ..io.fmu import write_controller_fmu

            fmu = write_controller_fmu(
                tables, args.fmu, identifier=f"{args.prefix}_controller", u_min=u_min, u_max=u_max, du_max=args.du_max,
                estimator=estimator, t_end=tables.t_end,
            )
            step = f"step {fmu.step * 1e3:g} ms" if fmu.step else "any step"
            lines.append(f"wrote {fmu.path} (FMI 2.0 co-simulation, {step}): inputs {', '.join(fmu.inputs)}; outputs "
                         f"{', '.join(fmu.outputs)}; parameters {', '.join(fmu.parameters)}")
        if args.plant_fmu:
            from ..io.fmu import write_plant_fmu
            from ..models.actuator import base_model, with_speed_loop

            model = plant()
            if args.speed_loop is not None:
                model = with_speed_loop(base_model(model), args.speed_loop)
            x0 = tables.x_ref[0] if model.n_states == tables.n_states else None
            if x0 is None:
                from ..models.actuator import SPEED_STATE

                start = list(tables.x_ref[0]) + [0.0] * (model.n_states - tables.n_states)
                x0 = start if model.state_names[-1] == SPEED_STATE else None
            pf = write_plant_fmu(model, args.plant_fmu, identifier=f"{args.prefix}_plant", x0=x0, max_step=tables.dt, t_end=tables.t_end)
            lines.append(f"wrote {pf.path} (FMI 2.0 co-simulation, the model {model.name}): inputs {', '.join(pf.inputs)}; outputs {', '.join(pf.outputs)}")
    for line in lines:
        print(line)
    print(f"saturation: {saturation}" + (f"; rate limit {args.du_max:g} per s" if args.du_max else ""))
    if args.c_dir or args.fmu:
        print("estimator: " + (f"{estimator.name} from the readings of {', '.join(estimator.readings)}"
                               + (f" and {', '.join(estimator.drive_states)}" if estimator.drive_states else "") if estimator else
                               "none (the measured state is the input)"))
    angles = [st.name for st in tables.states if st.kind == "angle"]
    print(f"angle states (errors wrapped to (-pi, pi]): {', '.join(angles) if angles else 'none'}")
    return 0


def _write_c(args: argparse.Namespace, tables: Any, out: Any, u_min: Any, u_max: Any, estimator: Any) -> list[str]:
    from ..io.c_controller import write_c_controller

    module = write_c_controller(
        tables, out, precision=args.precision, prefix=args.prefix, u_min=u_min, u_max=u_max, du_max=args.du_max, estimator=estimator
    )
    return [
        f"wrote {module.header}",
        f"wrote {module.source}",
        *[f"wrote {p}" for p in module.extra_sources],
        f"tables: {module.n_rows} rows x {module.n_states} states x {module.n_inputs} inputs "
        f"(t = 0 .. {tables.horizon:g} s, dt = {tables.dt * 1e3:g} ms), {module.precision}: {_bytes_text(module.footprint_bytes)}",
    ]
