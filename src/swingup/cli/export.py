"""``swingup export DESIGN.npz --c DIR [--precision double|single] [--prefix NAME] [--u-max A|none] [--max-design-bytes SIZE]``.

Loads a design file written by ``swingup run`` (``design.npz`` or ``design.mat``) and writes the
2-DOF controller as a dependency-free C99 module ``DIR/<prefix>_controller.h`` and ``.c``
(:func:`swingup.io.c_controller.write_c_controller`): the reference and gain tables on the design grid and
a step function computing exactly what :class:`swingup.control.TwoDofController` computes. The
command is saturated to the design's input bounds recorded in the file (``u_min``, ``u_max``), or to
``|u| <= A`` with ``--u-max A``; ``--u-max none``, or a file that records no bounds, gives a module
without saturation. Prints the files, the saturation and the memory footprint of the tables.

DIR is checked (a writable folder, not a file) and locked before the design file is read; the two
files are written under temporary names and renamed, so an existing module is replaced whole. A
design file whose folder has no ``summary.json``, or does not match its manifest, is loaded with a
warning. The design file is checked before it is used (:func:`swingup.io.tables.load_design`);
``--max-design-bytes`` raises its size limit (default 1G).
"""

from __future__ import annotations

import argparse
from typing import Any

from ._common import NO_BOUND, add_design_limit, bound_or_none, help_text


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand."""
    p = subparsers.add_parser(
        "export",
        help="export a design file to a C99 controller module",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("design", metavar="DESIGN.npz", help="design file (design.npz or design.mat of a run)")
    p.add_argument("--c", dest="c_dir", metavar="DIR", required=True, help="folder of the generated C module")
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
    add_design_limit(p)
    p.set_defaults(func=export)
    return p


def _bytes_text(n: int) -> str:
    return f"{n} bytes ({n / 1024:.1f} KiB)" if n >= 1024 else f"{n} bytes"


def export(args: argparse.Namespace) -> int:
    """Run the ``export`` subcommand; returns the exit status."""
    from .._util.checks import positive_finite
    from .._util.outputs import RunFolder
    from ..io import load_design, write_c_controller

    if isinstance(args.u_max, float):
        positive_finite(args.u_max, "--u-max")
    # a source folder: checked and locked first, but it gets no summary.json of its own
    with RunFolder(args.c_dir, what="--c", summary=None) as folder:
        tables = load_design(args.design, max_bytes=args.max_design_bytes)
        bounds = tables.bounds
        u_min = u_max = None
        if isinstance(args.u_max, float):
            u_min, u_max = [-args.u_max] * tables.n_inputs, [args.u_max] * tables.n_inputs
            saturation = f"|u| <= {args.u_max:g} (--u-max)"
        elif args.u_max == NO_BOUND:
            saturation = "none (--u-max none)"
        elif bounds is not None and bounds.u_min is not None:
            u_min, u_max = list(bounds.u_min), list(bounds.u_max or ())
            saturation = f"u in [{', '.join(f'{v:g}' for v in u_min)}; {', '.join(f'{v:g}' for v in u_max)}] (the design's bounds)"
        else:
            saturation = f"none: {args.design} records no input bounds (--u-max A)"
        module = write_c_controller(tables, folder.path, precision=args.precision, prefix=args.prefix, u_min=u_min, u_max=u_max)
    print(f"wrote {module.header}")
    print(f"wrote {module.source}")
    print(
        f"tables: {module.n_rows} rows x {module.n_states} states x {module.n_inputs} inputs "
        f"(t = 0 .. {tables.horizon:g} s, dt = {tables.dt * 1e3:g} ms), {module.precision}: "
        f"{_bytes_text(module.footprint_bytes)}"
    )
    print(f"saturation: {saturation}")
    angles = [st.name for st in tables.states if st.kind == "angle"]
    print(f"angle states (errors wrapped to (-pi, pi]): {', '.join(angles) if angles else 'none'}")
    return 0
