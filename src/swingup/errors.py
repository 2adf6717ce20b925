"""The project's exceptions, all of them (one taxonomy).

Every check on user input raises one of these, with a message that says what to change.
All subclass :class:`SwingupError` and a matching built-in (``ValueError``, ``RuntimeError``),
so ``except ValueError`` keeps working for callers who do not know this module.
"""

from __future__ import annotations

__all__ = [
    "SwingupError",
    "ShapeError",
    "WeightError",
    "NotStabilizableError",
    "TransitionInfeasibleError",
    "SolverError",
    "ConfigError",
    "NumericalError",
    "DesignFileError",
    "OutputError",
    "ResourceLimitError",
    "ProtocolError",
    "VersionError",
    "AuthError",
    "RigLinkError",
    "RiccatiBlowUpError",
    "CCompilerError",
    "CCompilerNotFoundError",
]


class SwingupError(Exception):
    """Base class of every error raised by swingup."""


class ShapeError(SwingupError, ValueError):
    """An array has the wrong shape or size."""


class WeightError(SwingupError, ValueError):
    """LQR weights are invalid: ``Q`` not symmetric positive semi-definite, ``R`` not positive definite."""


class NotStabilizableError(SwingupError, ValueError):
    """The pair ``(A, B)`` is not stabilisable, or ``(A, Q)`` is not detectable."""


class TransitionInfeasibleError(SwingupError, ValueError):
    """The transition problem has no solution (bounds, horizon, boundary conditions)."""


class SolverError(SwingupError, RuntimeError):
    """A numerical solver failed (iteration limit, restoration failure, ...)."""


class ConfigError(SwingupError, ValueError):
    """An experiment configuration is invalid (unknown key, wrong type, bad value)."""


class NumericalError(SwingupError, FloatingPointError):
    """A result contains NaN or Inf, or a computation diverged."""


class DesignFileError(SwingupError, ValueError):
    """A design file or table is malformed, truncated, inconsistent or unsafe (names that are not
    identifiers, members too large for their declared size, non-uniform time grid, ...)."""


class OutputError(SwingupError, OSError):
    """An output location cannot be used: not writable, names a file, or is in use by another run."""


class ResourceLimitError(SwingupError, ValueError):
    """A request would need more memory or work than the configured limit; the message gives the
    estimate, the limit and how to raise it."""


class ProtocolError(SwingupError, ValueError):
    """A datagram is malformed: truncated, wrong magic or version, bad checksum, MAC or payload."""


class VersionError(ProtocolError):
    """A datagram of another protocol version (``version`` holds it)."""

    def __init__(self, message: str, version: int) -> None:
        super().__init__(message)
        self.version = version


class AuthError(ProtocolError):
    """A datagram that does not authenticate: no MAC on a keyed link, a MAC on an unkeyed one, or a
    wrong MAC. ``mtype`` and ``seq`` are its (checksummed but unauthenticated) header fields."""

    def __init__(self, message: str, mtype: int, seq: int) -> None:
        super().__init__(message)
        self.mtype = mtype
        self.seq = seq


class RigLinkError(SwingupError, RuntimeError):
    """The rig does not answer the handshake or refuses the session."""


class RiccatiBlowUpError(NumericalError):
    """The backward Riccati sweep produced NaN or Inf."""


class CCompilerError(SwingupError, RuntimeError):
    """The C compiler failed on the generated module (the message holds the compiler's output)."""


class CCompilerNotFoundError(CCompilerError):
    """No C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``) was found on the ``PATH``."""
