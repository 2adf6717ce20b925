"""Output folders that are checked first, locked while in use, and marked complete last (internal).

The commands write a run's files into one folder through a :class:`RunFolder`:

1. :meth:`RunFolder.open`, before any work, checks that the folder is (or can be made) a writable
   directory (:func:`check_output_dir`) and takes its lock ``.swingup.lock``: a second run into a
   folder in use is refused, naming the run that holds it. The lock is opened without following a
   symbolic link, and an existing one is written only if it is a regular file of one link owned
   by the user (anything else is refused: it may be planted to make the run overwrite another file);
2. it removes the previous run's ``summary.json`` (a symbolic link of that name is removed, not
   followed) and the temporary files of a killed run (its own regular files only), so a run killed
   from here on never leaves an old summary beside new files;
3. every file is written to a temporary name in the folder and renamed into place
   (:mod:`swingup._util.files`), and recorded with :meth:`RunFolder.record`;
4. :meth:`RunFolder.finish` writes ``summary.json`` last, with a ``manifest``: each recorded file's
   name, size and SHA-256. Its presence marks the run complete.

:func:`verify_manifest` checks a folder (or one file of it) against its manifest; readers of design
files log the problems it finds (:func:`warn_if_unverified`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import json
import logging
import os
import re
import socket
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path, PurePosixPath
from types import TracebackType
from typing import IO, Any, TypeVar

from ..errors import OutputError
from .files import atomic_open, atomic_write_text

try:  # POSIX; elsewhere the lock relies on its O_EXCL file and the process id alone
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

_log = logging.getLogger(__name__)

LOCK_NAME = ".swingup.lock"
"""The lock file of a folder in use (pid, host and start time of the run that holds it)."""

SUMMARY_NAME = "summary.json"
"""The file written last by a run, with its ``manifest``."""

_TEMPORARY = re.compile(r"\..+\.[A-Za-z0-9_]{8}\.tmp")
"""Names of the temporary files of :func:`swingup._util.files.atomic_open` (left by a killed run)."""

_T = TypeVar("_T")

MAX_SUMMARY_BYTES = 16 * 1024**2
"""The largest ``summary.json`` a reader decodes (a run's summary is a few KiB)."""

MAX_JSON_DEPTH = 64
"""The deepest nesting of a summary or lock a reader accepts (a run's summary nests about 6 levels)."""

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
"""Open flag: fail on a symbolic link instead of following it (POSIX)."""


# ---------------------------------------------------------------------------------------------- checks
def check_output_dir(path: str | os.PathLike[str], *, what: str = "output folder", probe: bool = True) -> Path:
    """Make sure ``path`` is a writable directory, creating it (and its parents) if missing.

    Parameters
    ----------
    path : path-like
        The folder.
    what : str
        How the message names it (``"--out"``, ``"--c"``, ``"[output] dir"``).
    probe : bool
        Also create and remove a probe file in it (catches read-only mounts and ACLs that
        :func:`os.access` does not see).

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    OutputError
        One line: the path names a file, lies under a file, is too long, cannot be created or is not
        writable (a long path is shortened in the message).
    """
    p = Path(path)
    try:
        return _check_output_dir(p, what, probe)
    except OutputError:
        raise
    except OSError as exc:  # from the checks themselves, e.g. a name the file system cannot hold
        if exc.errno == errno.ENAMETOOLONG:
            raise OutputError(
                f"{what} {shortened(p)} is too long for the file system ({exc.strerror}: on most systems a folder name has at most 255 "
                "bytes and a path 4096); choose a shorter path"
            ) from None
        raise OutputError(f"{what} {shortened(p)} cannot be used ({exc.strerror or exc}): choose another folder") from None


def shortened(path: str | os.PathLike[str], limit: int = 100) -> str:
    """``path`` for a message: whole up to ``limit`` characters, else its start and end with the length.

    Examples
    --------
    >>> shortened("/tmp/" + "a" * 300 + "/out")
    '/tmp/aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa...aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa/out (309 characters)'
    """
    text = str(path)
    if len(text) <= limit:
        return text
    head = (limit * 3) // 5
    tail = limit - head - 3
    return f"{text[:head]}...{text[-tail:]} ({len(text)} characters)"


def _check_output_dir(p: Path, what: str, probe: bool) -> Path:
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p} is a file, not a folder: give a folder (missing folders are created)")
    if not p.exists():
        for parent in p.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise OutputError(f"{what} {p} cannot be created: {parent} is a file, not a folder")
                break
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{what} {p} cannot be created ({exc.strerror or exc}): choose a writable place") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {p} is not writable: choose another folder or change its permissions")
    if probe:
        try:
            fd, name = tempfile.mkstemp(prefix=".swingup-probe.", suffix=".tmp", dir=p)
            os.close(fd)
            os.unlink(name)
        except OSError as exc:
            raise OutputError(f"{what} {p} is not writable ({exc.strerror or exc}): choose another folder") from None
    return p


def ensure_dir(path: str | os.PathLike[str], *, what: str = "output folder") -> Path:
    """The check of the library's writers: :func:`check_output_dir` without the probe file."""
    return check_output_dir(path, what=what, probe=False)


def save_figure(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """``fig.savefig`` into ``path`` atomically (the format from the suffix, PNG without one); returns the path."""
    p = Path(path)
    kwargs.setdefault("format", p.suffix.lstrip(".").lower() or "png")
    with atomic_open(p, "wb") as fh:
        fig.savefig(fh, **kwargs)
    return p


def file_digest(path: str | os.PathLike[str]) -> tuple[int, str]:
    """Size in bytes and SHA-256 (hex) of a file."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def _own_regular_file(path: Path) -> bool:
    """Whether ``path`` itself (not what a symbolic link points to) is a regular file owned by us."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and (not hasattr(os, "getuid") or st.st_uid == os.getuid())


# ---------------------------------------------------------------------------------------------- lock
def _lock_info() -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def _read_info(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json_document(os.read(fd, 4096), "the lock")
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def _holder(info: Mapping[str, Any]) -> str:
    if not info:
        return "a run that left no details"
    return f"pid {info.get('pid', '?')} on {info.get('host', '?')}, started {info.get('started', '?')}"


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class _Lock:
    """The exclusive lock of a folder: ``.swingup.lock`` held with ``flock`` and naming its holder."""

    def __init__(self, folder: Path, what: str) -> None:
        self.path = folder / LOCK_NAME
        self.folder = folder
        self.what = what
        self._fd: int | None = None

    def _in_use(self, info: Mapping[str, Any]) -> OutputError:
        return OutputError(
            f"{self.what} {self.folder} is in use by another run ({_holder(info)}): "
            "wait for it to finish or choose another folder"
        )

    def acquire(self) -> None:
        flags = os.O_RDWR | _NOFOLLOW | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
        for _ in range(5):
            created = True
            try:
                fd = os.open(self.path, flags | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                created = False
                try:
                    fd = os.open(self.path, flags)
                except FileNotFoundError:  # released in between: try again
                    continue
                except OSError as exc:
                    if exc.errno == errno.ELOOP or self.path.is_symlink():
                        raise self._foreign("is a symbolic link") from None
                    raise OutputError(f"{self.what} {self.folder}: cannot open its lock {self.path.name} ({exc.strerror})") from None
            except OSError as exc:
                raise OutputError(f"{self.what} {self.folder}: cannot create its lock {self.path.name} ({exc.strerror})") from None
            try:
                if not created:
                    self._check_ours(fd)
                self._take(fd, created)
            except BaseException:
                os.close(fd)
                raise
            if self._fd is not None:
                return
            os.close(fd)  # the file was replaced or removed while we took it: try again
        raise OutputError(f"{self.what} {self.folder}: its lock {self.path.name} keeps changing; try again")

    def _foreign(self, why: str) -> OutputError:
        return OutputError(
            f"{self.what} {self.folder}: its lock {self.path.name} {why}, not a lock of a swingup run; "
            f"remove {self.path} (what it points to is left alone) or choose another folder"
        )

    def _check_ours(self, fd: int) -> None:
        """An existing lock is written to only if it is a regular file of one link, owned by us."""
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise self._foreign("is not a regular file")
        if st.st_nlink != 1:
            raise self._foreign(f"has {st.st_nlink} hard links")
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            raise self._foreign(f"belongs to another user (uid {st.st_uid})")

    def _take(self, fd: int, created: bool) -> None:
        flocked = False
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                flocked = True
            except OSError as exc:
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise self._in_use(_read_info(fd)) from None
                # a file system without flock: the O_EXCL file and the process id decide alone
        if not _same_file(fd, self.path):
            return
        if not created:
            info = _read_info(fd)
            host, pid = info.get("host"), info.get("pid")
            if info and host != socket.gethostname():
                raise OutputError(
                    f"{self.what} {self.folder} is locked by a run on another host ({_holder(info)}); "
                    f"if that run is gone, delete {self.path}"
                )
            if info and pid != os.getpid() and _pid_alive(pid):
                if flocked:  # alive but not holding the lock: most likely a reused process id
                    raise OutputError(
                        f"{self.what} {self.folder} is locked by {_holder(info)}, which is still running; "
                        f"if it is not a swingup run, delete {self.path}"
                    )
                raise self._in_use(info)
            _log.warning("%s %s: taking over the lock of an earlier run that did not finish (%s)", self.what, self.folder, _holder(info))
        data = json.dumps(_lock_info()).encode("utf-8")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, data)
        os.fsync(fd)
        self._fd = fd

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if _same_file(fd, self.path):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path)
        finally:
            os.close(fd)  # releases the flock


# ---------------------------------------------------------------------------------------------- folder
class RunFolder:
    """The output folder of one run: checked, locked, every file recorded, ``summary.json`` last.

    Parameters
    ----------
    path : path-like
        The folder (created if missing).
    what : str
        How error messages name it (``"--out"``, ``"[output] dir"``, ``"--c"``).
    summary : str or None
        The file :meth:`finish` writes last with the manifest; removed by :meth:`open`. ``None``: this
        writer adds files to a folder without marking a run (``swingup robust --replay`` into its
        batch's folder, ``swingup export --c`` into a source tree); the folder is still checked and
        locked, and nothing is removed.

    Examples
    --------
    >>> import tempfile
    >>> with RunFolder(tempfile.mkdtemp()) as folder:
    ...     _ = folder.write_text("notes.txt", "hello")
    ...     summary = folder.finish({"case": "demo"})
    >>> verify_manifest(folder.path)
    []
    """

    def __init__(self, path: str | os.PathLike[str], *, what: str = "output folder", summary: str | None = SUMMARY_NAME) -> None:
        self.path = Path(path)
        self.what = what
        self.summary = summary
        self._files: dict[str, Path] = {}
        self._lock: _Lock | None = None
        self._finished = False

    # ------------------------------------------------------------------ lifetime
    def open(self) -> RunFolder:
        """Check the folder, take its lock, clear what a killed run left and the previous summary.

        Raises
        ------
        OutputError
            The folder is not usable (:func:`check_output_dir`) or another run holds its lock.
        """
        check_output_dir(self.path, what=self.what)
        lock = _Lock(self.path, self.what)
        lock.acquire()
        self._lock = lock
        try:
            self._remove_temporaries()
            if self.summary is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path / self.summary)
                    _fsync_dir(self.path)
        except OSError as exc:
            self.close()
            raise OutputError(f"{self.what} {self.path}: cannot remove {exc.filename} ({exc.strerror})") from None
        return self

    def close(self) -> None:
        """Release the lock (the summary stays unwritten unless :meth:`finish` ran)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> RunFolder:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc is not None and self.summary is not None and not self._finished:
            _log.info("%s %s: the run stopped before its %s was written", self.what, self.path, self.summary)
        self.close()

    def _remove_temporaries(self) -> None:
        # only this folder: a sub-folder may be another run's, under its own lock; only our own
        # regular files (a symbolic link or another user's file of that name is left alone)
        for p in self.path.iterdir():
            if _TEMPORARY.fullmatch(p.name) and _own_regular_file(p):
                _log.info("removing %s, left by an interrupted run", p)
                os.unlink(p)

    # ------------------------------------------------------------------ files

    def record(self, written: _T) -> _T:
        """Record the file(s) a writer returned (a path, a mapping of paths, or an iterable of paths).

        In a mapping or an iterable, values that are not path objects (plain names, numbers) are
        skipped; a bare name (``"notes.txt"``) is a file of this folder. Returns ``written``
        unchanged, so a writer's call can be wrapped: ``files = folder.record(write_design(d, folder.path))``.

        Raises
        ------
        OutputError
            A path lies outside the folder.
        """
        if isinstance(written, (str, os.PathLike)):
            self._record_one(Path(written))
            return written
        values: Iterable[Any] = written.values() if isinstance(written, Mapping) else written if isinstance(written, Iterable) else ()
        for v in values:
            if isinstance(v, os.PathLike):
                self._record_one(Path(v))
        return written

    def _record_one(self, path: Path) -> None:
        full = path if path.is_absolute() or path.parent != Path(".") else self.path / path
        try:
            rel = full.resolve().relative_to(self.path.resolve())
        except ValueError:
            raise OutputError(f"{full} is not inside the output folder {self.path}") from None
        self._files[PurePosixPath(*rel.parts).as_posix()] = full

    @contextlib.contextmanager
    def open_file(self, name: str, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
        """:func:`~swingup._util.files.atomic_open` of ``folder/name``, recorded when it completes."""
        path = self.path / name
        with atomic_open(path, mode, **kwargs) as fh:
            yield fh
        self._record_one(path)

    def write_text(self, name: str, text: str) -> Path:
        """Write ``folder/name`` atomically and record it; returns its path."""
        return self.record(atomic_write_text(self.path / name, text))

    def write_json(self, name: str, data: Any) -> Path:
        """Write JSON-ready ``data`` (no NaN) to ``folder/name`` atomically and record it."""
        return self.write_text(name, _json_text(data))

    def manifest(self) -> list[dict[str, Any]]:
        """Name, size and SHA-256 of every recorded file, as they are now."""
        out = []
        for name, path in self._files.items():
            try:
                size, sha = file_digest(path)
            except OSError as exc:
                raise OutputError(f"{path} was written by this run but cannot be read back ({exc.strerror})") from None
            out.append({"name": name, "size": size, "sha256": sha})
        return out

    def finish(self, summary: Mapping[str, Any]) -> Path:
        """Write the summary file last, with the ``manifest`` of every recorded file: the run is complete.

        Parameters
        ----------
        summary : mapping
            JSON-ready content (no NaN); a ``manifest`` entry is added.

        Returns
        -------
        Path
            The summary file.
        """
        if self.summary is None:
            raise ValueError(f"{self.path} was opened without a summary file (summary=None); there is nothing to finish")
        if self._lock is None:
            raise ValueError(f"{self.path} is not open; use the RunFolder as a context manager")
        data = {**summary, "manifest": self.manifest()}
        path = atomic_write_text(self.path / self.summary, _json_text(data))
        _fsync_dir(self.path)
        self._finished = True
        return path


def _json_text(data: Any) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def _fsync_dir(path: Path) -> None:
    """Make a rename or removal in ``path`` durable (best effort: not every platform opens folders)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------- readers
def _run_folder_of(path: Path, summary: str) -> tuple[Path, str | None]:
    """The run folder of a path and the name of the file in it (``None`` for a folder).

    A file in a sub-folder of a run (``aware/design.npz``) belongs to the parent's run when the
    sub-folder has no summary of its own and the parent's lists it.
    """
    if path.is_dir():
        return path, None
    folder, name = path.parent, path.name
    if not (folder / summary).exists() and (folder.parent / summary).is_file():
        inner = f"{folder.name}/{name}"
        if any(e.get("name") == inner for e in _entries(folder.parent / summary)[0]):
            return folder.parent, inner
    return folder, name


def json_document(raw: bytes, what: str, *, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Decode a small JSON document of our own (a summary, a lock) that anyone may have replaced.

    Raises
    ------
    ValueError
        One line: not UTF-8 JSON, or nested more than ``max_depth`` levels (decoded without
        exhausting the stack, whatever the nesting).
    """
    try:
        data = json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ValueError(f"{what} nests more than {max_depth} levels deep") from None
    except ValueError as exc:
        text = " ".join(str(exc).split())
        raise ValueError(f"{what} is not JSON ({text[:120]})") from None
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:  # without recursion
        value, depth = stack.pop()
        if depth > max_depth:
            raise ValueError(f"{what} nests more than {max_depth} levels deep")
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return data


def read_json_file(path: str | os.PathLike[str], *, max_bytes: int = MAX_SUMMARY_BYTES) -> Any:
    """A small JSON file (a run's summary): at most ``max_bytes``, a regular file, never blocking on a
    FIFO, shallow (:func:`json_document`).

    Raises
    ------
    OSError
        It cannot be opened or read.
    ValueError
        One line: not a regular file, larger than ``max_bytes``, not JSON or nested too deeply.
    """
    p = Path(path)
    fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{p.name} is not a regular file")
        if st.st_size > max_bytes:
            raise ValueError(f"{p.name} has {st.st_size:,d} bytes, more than the {max_bytes:,d} of a summary")
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(raw) > max_bytes:
        raise ValueError(f"{p.name} has more than the {max_bytes:,d} bytes of a summary")
    return json_document(raw, p.name)


def _entries(summary_path: Path) -> tuple[list[dict[str, Any]], str | None]:
    """The manifest's entries, or a problem."""
    try:
        data = read_json_file(summary_path)
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        return [], f"{summary_path} cannot be read as JSON ({why}): the run that wrote it may not have finished"
    manifest = data.get("manifest") if isinstance(data, dict) else None
    if not isinstance(manifest, list):
        return [], f"{summary_path} has no manifest (written by an older swingup, or by hand): its files cannot be checked"
    entries = []
    for e in manifest:
        ok = isinstance(e, dict) and isinstance(e.get("name"), str) and isinstance(e.get("size"), int) and isinstance(e.get("sha256"), str)
        name = PurePosixPath(e["name"]) if ok else None
        if not ok or name is None or name.is_absolute() or ".." in name.parts or not name.parts:
            return [], f"{summary_path} has a malformed manifest entry {str(e)[:80]!r}"
        entries.append(e)
    return entries, None


def verify_manifest(path: str | os.PathLike[str], *, summary: str = SUMMARY_NAME) -> list[str]:
    """Check an output folder, or one file in it, against the manifest of its ``summary.json``.

    Parameters
    ----------
    path : path-like
        A run's folder (every file of the manifest is checked) or one file of it (that file only,
        and that the folder's run finished).
    summary : str
        The name of the summary file.

    Returns
    -------
    list of str
        One line per problem; empty when everything matches. Problems: no summary (the run did not
        finish, or the folder was not written by a command), no or a malformed manifest, a file that
        is missing, or whose size or SHA-256 differs, a file the manifest does not list.
    """
    folder, name = _run_folder_of(Path(path), summary)
    sp = folder / summary
    if not sp.is_file():
        note = ""
        lock = folder / LOCK_NAME
        if lock.is_file():
            with contextlib.suppress(OSError, ValueError):
                info = read_json_file(lock, max_bytes=4096)
                note = f"; its lock names {_holder(info if isinstance(info, dict) else {})}"
        return [
            f"{folder} has no {summary}: the run that wrote it did not finish or is still running "
            f"(or the files were not written by a swingup command){note}"
        ]
    entries, problem = _entries(sp)
    if problem is not None:
        return [problem]
    if name is not None:
        entries = [e for e in entries if e["name"] == name]
        if not entries:
            return [f"{name} is not in the manifest of {sp}: it was not written by the run the summary describes"]
    problems = []
    for e in entries:
        p = folder / e["name"]
        if not p.is_file():
            problems.append(f"{e['name']} is missing (the manifest of {sp} lists it)")
            continue
        try:
            size, sha = file_digest(p)
        except OSError as exc:
            problems.append(f"{e['name']} cannot be read ({exc.strerror})")
            continue
        if size != e["size"]:
            problems.append(f"{e['name']} has {size} bytes, the manifest of {sp} says {e['size']}")
        elif sha != e["sha256"]:
            problems.append(f"{e['name']} differs from the manifest of {sp} (SHA-256)")
    return problems


def warn_if_unverified(path: str | os.PathLike[str], logger: logging.Logger) -> list[str]:
    """Log one warning line when an existing file's folder does not match its manifest; returns the problems."""
    p = Path(path)
    if not p.is_file():
        return []
    problems = verify_manifest(p)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        logger.warning("%s may not be what its run wrote: %s%s", p, problems[0], more)
    return problems
