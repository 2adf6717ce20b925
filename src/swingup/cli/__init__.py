"""The ``swingup`` command line: the only part of the project that prints, shows or saves by default.

Each subcommand lives in its own module of this package with two functions:
``register(subparsers)`` adds its parser, and the parser's ``func`` default runs it and returns the
exit code. :data:`SUBCOMMANDS` lists the modules in the order of ``swingup --help``.

Every subcommand ends with one of the exit codes of :data:`EXIT_CODES`. An error is one line on
stderr, ``swingup COMMAND: error: ...``, that says what to change; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import sys
import textwrap
import traceback
from collections.abc import Sequence

from .._util.limits import DEFAULT_MAX_BYTES, DEFAULT_MAX_STEPS, format_bytes, resource_limits
from .._version import __version__
from ..errors import SwingupError

SUBCOMMANDS: tuple[str, ...] = ("run", "model", "export", "rig", "realtime", "robust", "tune", "identify")
"""Modules of :mod:`swingup.cli` that define a subcommand."""

EXIT_SUCCESS, EXIT_FAILED, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3

EXIT_CODES: dict[int, str] = {
    EXIT_SUCCESS: "success",
    EXIT_FAILED: "the command ran, but its result failed its success criteria (the swing-up failed)",
    EXIT_INPUT: "bad input or environment: an option, configuration or design file that is not valid, a file "
    "that cannot be read or written, a request over the memory and work limits, not enough memory",
    EXIT_INTERNAL: "internal error: a bug in swingup (--debug prints the traceback to report)",
}
"""What each exit code of ``swingup`` means."""

REPORT_HINT = "this is a bug in swingup; please report it with the command and its `--debug` output"
"""Said with every internal error."""

LIMITS_HELP = (
    f"lift the memory and work limits ({format_bytes(DEFAULT_MAX_BYTES)} of arrays, {DEFAULT_MAX_STEPS:.0e} "
    "integrator steps per request)"
)


def _epilog() -> str:
    lines = ["exit codes:"]
    for code, text in EXIT_CODES.items():
        lines += textwrap.wrap(text, 96, initial_indent=f"  {code}  ", subsequent_indent="     ")
    lines += [
        "",
        "Sizes are checked before anything is allocated: a request over the limits fails with its estimate",
        "(exit 2); --allow-large lifts them. --debug and --allow-large go before or after COMMAND.",
    ]
    return "\n".join(lines)


def _add_common(parser: argparse.ArgumentParser, default: object) -> None:
    """``--debug`` and ``--allow-large``, on the top-level parser (``default=False``) and on every
    subcommand (``default=SUPPRESS``, so that a flag given before the subcommand is kept)."""
    parser.add_argument("--debug", action="store_true", default=default, help="on an error, also print the traceback")
    parser.add_argument("--allow-large", action="store_true", default=default, help=LIMITS_HELP)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="swingup",
        description="Design and verify 2-DOF swing-up control (trajectory + finite-horizon TV-LQR).",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}", help="print the version of swingup and exit")
    _add_common(parser, False)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        p = module.register(sub)
        _add_common(p, argparse.SUPPRESS)
        if p.epilog is None:
            p.epilog = "Exit status: 0 on success, 2 on bad input, 3 on an internal error (swingup --help lists the codes)."
    return parser


def _one_line(text: str) -> str:
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _os_text(exc: OSError) -> str:
    """An error of the operating system as a sentence: ``'Permission denied: out/paper'``."""
    text = exc.strerror or str(exc) or type(exc).__name__
    names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
    return f"{text}: {' -> '.join(names)}" if names else text


def _fail(command: str, message: str, code: int, debug: bool) -> int:
    if debug:
        traceback.print_exc(file=sys.stderr)
    print(f"swingup {command}: error: {_one_line(message)}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swingup`` console script; returns the exit code (:data:`EXIT_CODES`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    level = logging.WARNING - 10 * min(int(args.verbose), 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    command, debug = str(args.command), bool(args.debug)
    try:
        if args.allow_large:
            with resource_limits(max_bytes=math.inf, max_steps=math.inf):
                return int(args.func(args) or 0)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SwingupError as exc:
        return _fail(command, str(exc) or type(exc).__name__, EXIT_INPUT, debug)
    except MemoryError as exc:
        detail = f" ({_one_line(str(exc))})" if str(exc) else ""
        advice = "ask for less (a shorter run, a coarser step, fewer runs) or free memory"
        return _fail(command, f"not enough memory{detail}; {advice}", EXIT_INPUT, debug)
    except OSError as exc:
        return _fail(command, _os_text(exc), EXIT_INPUT, debug)
    except Exception as exc:  # noqa: BLE001 - anything else is a bug: one line, the traceback with --debug
        text = _one_line(str(exc))
        text = text if len(text) <= 300 else text[:300] + " ..."
        what = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        return _fail(command, f"internal error ({what}); {REPORT_HINT}", EXIT_INTERNAL, debug)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
