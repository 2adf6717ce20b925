"""``swingup model [CONFIG.toml] [--preset NAME [--links N]] [--latex] [--numeric]``: describe a case's plant.

Prints the states (in order, angles marked), the inputs and the parameter values of the plant of a
built-in case (``--preset``, default ``paper``) or of an experiment file, the links of a cart
pendulum, and the case's transition problem and weights. ``--latex`` prints the equations of motion
as a LaTeX fragment instead (:func:`swingup.models.symbolic_twin.equations_latex`; needs ``amsmath``),
``--numeric`` with the parameter values substituted.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from ._common import add_preset_options, help_text, load_experiment


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``model`` subcommand."""
    p = subparsers.add_parser(
        "model",
        help="print a plant's states, inputs and parameters (or its equations as LaTeX)",
        description=help_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="experiment file whose plant to describe")
    add_preset_options(p)
    p.add_argument("--latex", action="store_true", help="print the equations of motion as LaTeX")
    p.add_argument("--numeric", action="store_true", help="with --latex: substitute the parameter values")
    p.add_argument("--digits", type=int, default=4, help="with --numeric: significant digits (default 4)")
    p.set_defaults(func=model)
    return p


def _matrix_text(M: np.ndarray) -> str:
    M = np.asarray(M, dtype=float)
    if M.size == 1:
        return f"{M.item():g}"
    if np.array_equal(M, np.diag(np.diag(M))):
        return "diag(" + ", ".join(f"{v:g}" for v in np.diag(M)) + ")"
    return "[" + "; ".join(" ".join(f"{v:g}" for v in row) for row in M) + "]"


def model(args: argparse.Namespace) -> int:
    """Run the ``model`` subcommand; returns the exit status."""
    from ..errors import ConfigError
    from ..models.symbolic_twin import equations_latex

    if args.numeric and not args.latex:
        raise ConfigError("--numeric substitutes the parameter values into the LaTeX equations: add --latex")
    if not 1 <= args.digits <= 17:
        raise ConfigError(f"--digits must be at least 1 (and at most 17, the digits of a double), got {args.digits}")
    cfg = load_experiment(args)
    case = cfg.to_case()
    system = case.system
    if args.latex:
        print(equations_latex(system, numeric=args.numeric, digits=args.digits))
        return 0

    info = system.info
    from ..models import is_cart_pendulum

    cart = is_cart_pendulum(system)
    title = f"model {system.name!r}"
    if cart:
        n_links = int(info["n_links"])
        title += f": {n_links}-link pendulum on a cart driven by its acceleration"
    print(title)
    states = ", ".join(f"{s} (angle)" if a else s for s, a in zip(system.state_names, system.angle_states, strict=True))
    print(f"states (n = {system.n_states}): {states}")
    print(f"inputs (m = {system.n_inputs}): {', '.join(system.input_names)}")
    if cart:
        from ..models import links_from_params

        g, links = links_from_params(system.params)
        print(f"parameters: g = {g:g} m/s^2")
        print(f"  {'link':<5}{'L (m)':>10}{'a (m)':>10}{'m (kg)':>10}{'J (kg m^2)':>13}{'d (N m s)':>12}")
        for i, ln in enumerate(links, start=1):
            print(f"  {i:<5}{ln.L:>10.4g}{ln.a:>10.4g}{ln.m:>10.4g}{ln.J:>13.4g}{ln.d:>12.4g}")
        print("conventions: phi = 0 upright, phi = pi hanging (absolute angles); u > 0 accelerates the cart to +x")
    else:
        print("parameters:")
        for k, v in system.params.items():
            print(f"  {k} = {v:g}")
    prob = case.problem
    x0 = ", ".join(f"{v:.4g}" for v in prob.x0)
    xT = ", ".join(f"{v:.4g}" for v in prob.xT)
    print(f"case {case.name!r}: x0 = [{x0}] -> xT = [{xT}], {prob.describe()}")
    print(f"  Q = {_matrix_text(case.Q)}, R = {_matrix_text(case.R)}, dt = {case.dt:g} s, t_end = {case.t_end:g} s")
    return 0
