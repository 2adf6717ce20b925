"""Files that are never half-written (internal).

Every file the tool writes goes to a temporary name in the same folder and is renamed into place
(``os.replace`` is atomic on POSIX within one file system), so a reader, or a run killed with
``kill -9``, sees either the old file or the whole new one, never a truncated mix.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from ..errors import OutputError


def current_umask() -> int:
    """The process's umask, read without changing it where the system tells it (Linux's
    ``/proc/self/status``); elsewhere by setting and restoring it (a brief window in which another
    thread's new files would get the wrong mode)."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = "utf-8", newline: str | None = None, perms: int | None = None
) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it replaces ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : path-like
        The final name.
    mode : {"w", "wb"}
        Text or binary.
    encoding, newline
        As for :func:`open` (text mode only).
    perms : int, optional
        The permission bits of the final file whatever the umask (e.g. ``0o600``); by default those
        a plain :func:`open` would give.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_open(d / "a.txt") as fh:
    ...     _ = fh.write("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes only ('w' or 'wb'), not {mode!r}")
    final = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    except OSError as exc:
        raise OutputError(f"cannot write into {final.parent}: {exc.strerror or exc}") from exc
    ok = False
    try:
        if mode == "wb":
            fh: IO = os.fdopen(fd, "wb")
        else:
            fh = os.fdopen(fd, "w", encoding=encoding, newline=newline)
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if perms is None:  # mkstemp creates 0600; give the file the mode a plain open() would have had
            perms = 0o666 & ~current_umask()
        os.chmod(tmp, perms)
        os.replace(tmp, final)
        ok = True
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write {final}: {exc.strerror or exc}") from exc
    finally:
        if not ok:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, perms: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically (``perms`` as for :func:`atomic_open`); returns the path."""
    with atomic_open(path, "wb", perms=perms) as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8", perms: int | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (``perms`` as for :func:`atomic_open`); returns the path."""
    with atomic_open(path, "w", encoding=encoding, newline="", perms=perms) as fh:
        fh.write(text)
    return Path(path)
