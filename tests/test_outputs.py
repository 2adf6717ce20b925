"""Output folders: checked before the work, locked while in use, atomic files, summary.json last with
a manifest that readers verify."""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import swingup
from swingup._util.files import atomic_open
from swingup._util.outputs import LOCK_NAME, RunFolder, check_output_dir, ensure_dir
from swingup.cli import main
from swingup.errors import OutputError
from swingup.io import verify_manifest

SRC = str(Path(swingup.__file__).resolve().parents[1])
_CSV_WRITER = csv.writer


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _complete_run(folder: Path, files: dict[str, bytes]) -> None:
    """A finished run of the given files, written through a RunFolder."""
    with RunFolder(folder) as rf:
        for name, data in files.items():
            p = folder / name
            p.parent.mkdir(parents=True, exist_ok=True)
            with atomic_open(p, "wb") as fh:
                fh.write(data)
            rf.record(p)
        rf.finish({"case": "demo"})


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


# ---------------------------------------------------------------------------------------------- the location
def test_a_file_or_a_path_under_a_file_is_refused(tmp_path):
    f = tmp_path / "plain"
    f.write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_dir(f, what="--out")
    with pytest.raises(OutputError, match=r"cannot be created: .*plain is a file"):
        check_output_dir(f / "sub" / "deeper", what="--out")
    assert f.read_text() == "x"


def test_missing_folders_are_created(tmp_path):
    p = check_output_dir(tmp_path / "a" / "b")
    assert p.is_dir() and list(p.iterdir()) == []  # the probe file is gone


def test_an_unwritable_folder_is_refused(tmp_path, monkeypatch):
    # tests run as root here, so permissions do not stop writes: simulate both checks
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p) == tmp_path else real_access(p, mode, **kw))
    with pytest.raises(OutputError, match="is not writable"):
        check_output_dir(tmp_path, what="--out")
    monkeypatch.setattr(os, "access", real_access)

    def no_space(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("tempfile.mkstemp", no_space)
    with pytest.raises(OutputError, match=r"not writable \(No space left on device\)"):
        check_output_dir(tmp_path, what="--out")


def test_a_folder_that_cannot_be_made_is_refused():
    with pytest.raises(OutputError, match="cannot be created"):
        check_output_dir("/proc/swingup-no-such-folder/out", what="--out")


@pytest.fixture
def no_work(monkeypatch):
    """Make every design stage fail loudly: the checks must come before any of them."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the work started before the output location was checked")

    for target in ("swingup.pipeline.design", "swingup.pipeline.solve_case", "swingup.pipeline.apparatus_design",
                   "swingup.io.tables.load_design", "swingup.rig.run_realtime"):
        monkeypatch.setattr(target, forbidden)


def _commands(out: str) -> list[list[str]]:
    return [
        ["run", "--no-animation", "--out", out],
        ["tune", "--out", out],
        ["robust", "--runs", "2", "--out", out],
        ["robust", "--runs", "2", "--replay", "1", "--out", out],
        ["export", "design.npz", "--c", out],
        ["realtime", "paper", "--rig", "local", "--out", out],
    ]


@pytest.mark.parametrize("index", range(6))
@pytest.mark.parametrize("kind", ["file", "under a file", "unwritable"])
def test_every_writer_checks_its_location_before_the_work(tmp_path, monkeypatch, capsys, no_work, index, kind):
    f = tmp_path / "taken"
    f.write_text("x")
    if kind == "file":
        out = f
    elif kind == "under a file":
        out = f / "sub"
    else:
        out = tmp_path / "ro"
        out.mkdir()
        real_access = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p) == out else real_access(p, mode, **kw))
    argv = _commands(str(out))[index]
    assert main(argv) == 2
    line = _one_line(capsys.readouterr().err)
    flag = "--c" if argv[0] == "export" else "--out"
    assert line.startswith(f"swingup {argv[0]}: error: {flag} {out}")
    assert ("is a file" in line or "cannot be created" in line) if kind != "unwritable" else "is not writable" in line


# ---------------------------------------------------------------------------------------------- the lock
def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path, capsys, no_work):
    with RunFolder(tmp_path, what="--out"):
        info = json.loads((tmp_path / LOCK_NAME).read_text())
        assert info["pid"] == os.getpid() and info["host"] == socket.gethostname()
        with pytest.raises(OutputError, match=rf"in use by another run \(pid {os.getpid()} on "):
            RunFolder(tmp_path).open()
        assert main(["run", "--no-animation", "--out", str(tmp_path)]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"is in use by another run (pid {os.getpid()}" in line and "choose another folder" in line
    assert not (tmp_path / LOCK_NAME).exists()  # released on exit
    with RunFolder(tmp_path):  # free again
        pass


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_stale_lock_of_a_dead_run_is_taken_over_with_a_warning(tmp_path, caplog):
    pid = _dead_pid()
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "started": "then"}))
    with caplog.at_level(logging.WARNING, logger="swingup._util.outputs"), RunFolder(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert f"taking over the lock of an earlier run that did not finish (pid {pid} on" in caplog.text
    (tmp_path / LOCK_NAME).write_text("")  # killed between creating the lock and writing it
    with RunFolder(tmp_path):
        pass


def test_a_lock_of_a_live_process_or_of_another_host_is_kept(tmp_path):
    lock = tmp_path / LOCK_NAME
    lock.write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname(), "started": "now"}))
    with pytest.raises(OutputError, match=f"locked by pid {os.getppid()} .* still running; if it is not a swingup run, delete"):
        RunFolder(tmp_path).open()
    lock.write_text(json.dumps({"pid": 12345, "host": "elsewhere.example", "started": "now"}))
    with pytest.raises(OutputError, match="locked by a run on another host .*elsewhere.example.*; if that run is gone, delete"):
        RunFolder(tmp_path).open()
    assert lock.exists()  # neither was taken over


def test_a_lock_that_is_a_symbolic_link_is_refused_and_its_target_left_intact(tmp_path, capsys, no_work):
    """A `.swingup.lock` planted as a link to another file: the run is refused in one line and the
    file the link points to keeps its bytes (it was truncated and overwritten when the link was followed)."""
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious data\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).symlink_to(victim)
    with pytest.raises(OutputError, match=r"its lock \.swingup\.lock is a symbolic link, not a lock of a swingup run; remove"):
        RunFolder(out).open()
    assert main(["run", "--no-animation", "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"swingup run: error: --out {out}: its lock .swingup.lock is a symbolic link")
    assert victim.read_bytes() == b"precious data\n"
    (out / LOCK_NAME).unlink()
    (out / LOCK_NAME).symlink_to(tmp_path / "missing")  # a dangling link is not created through either
    with pytest.raises(OutputError, match="is a symbolic link"):
        RunFolder(out).open()
    assert not (tmp_path / "missing").exists()


def test_a_lock_that_is_a_hard_link_or_not_a_regular_file_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious data\n")
    out = tmp_path / "out"
    out.mkdir()
    os.link(victim, out / LOCK_NAME)
    with pytest.raises(OutputError, match="its lock .swingup.lock has 2 hard links, not a lock of a swingup run"):
        RunFolder(out).open()
    assert victim.read_bytes() == b"precious data\n"
    (out / LOCK_NAME).unlink()
    os.mkfifo(out / LOCK_NAME)
    with pytest.raises(OutputError, match="its lock .swingup.lock is not a regular file"):
        RunFolder(out).open()


def test_links_named_like_the_summary_or_a_temporary_never_touch_their_targets(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious data\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").symlink_to(victim)
    temp = out / ".design.npz.abcd1234.tmp"  # the name of a temporary a killed run left
    temp.symlink_to(victim)
    with RunFolder(out) as rf:
        assert not (out / "summary.json").exists() and not (out / "summary.json").is_symlink()  # the link went
        rf.finish({"case": "demo"})
    assert not (out / "summary.json").is_symlink() and json.loads((out / "summary.json").read_text())["case"] == "demo"
    assert temp.is_symlink()  # not a file of ours: left alone
    assert victim.read_bytes() == b"precious data\n"


# ---------------------------------------------------------------------------------------------- the manifest
def test_summary_last_with_a_manifest_of_every_file(tmp_path):
    files = {"a.bin": b"\x00\x01" * 1000, "notes.txt": b"hello\n", "aware/design.npz": b"sub-folder"}
    _complete_run(tmp_path, files)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["case"] == "demo"
    assert data["manifest"] == [{"name": n, "size": len(b), "sha256": _sha(b)} for n, b in files.items()]
    assert verify_manifest(tmp_path) == []
    assert verify_manifest(tmp_path / "notes.txt") == []
    assert verify_manifest(tmp_path / "aware" / "design.npz") == []  # found in the parent's manifest


def test_files_written_through_the_folder_are_recorded(tmp_path):
    import numpy as np

    with RunFolder(tmp_path / "run") as rf:
        with rf.open_file("traces.npz", "wb") as fh:
            np.savez(fh, t=np.arange(3.0))
        rf.write_json("metrics.json", {"ok": True})
        with pytest.raises(OutputError, match="is not inside the output folder"):
            rf.record(tmp_path / "elsewhere.txt")
        with pytest.raises(ValueError, match="not JSON compliant"):
            rf.write_json("bad.json", {"x": float("nan")})
        rf.finish({})
    manifest = json.loads((tmp_path / "run" / "summary.json").read_text())["manifest"]
    assert [e["name"] for e in manifest] == ["traces.npz", "metrics.json"]
    assert manifest[1]["sha256"] == _sha(b'{\n  "ok": true\n}\n')
    assert not (tmp_path / "run" / "bad.json").exists()
    with np.load(tmp_path / "run" / "traces.npz") as z:
        assert z["t"].tolist() == [0.0, 1.0, 2.0]


def test_verify_manifest_reports_what_differs(tmp_path):
    _complete_run(tmp_path, {"a.bin": b"abcdef", "b.bin": b"123456", "c.bin": b"xyz"})
    (tmp_path / "a.bin").write_bytes(b"abcdeF")  # same size, other content
    (tmp_path / "b.bin").write_bytes(b"1234")
    (tmp_path / "c.bin").unlink()
    (tmp_path / "stranger.bin").write_bytes(b"?")
    problems = verify_manifest(tmp_path)
    assert len(problems) == 3
    assert "a.bin differs from the manifest" in problems[0] and "SHA-256" in problems[0]
    assert "b.bin has 4 bytes, the manifest" in problems[1] and "says 6" in problems[1]
    assert "c.bin is missing" in problems[2]
    assert "is not in the manifest" in verify_manifest(tmp_path / "stranger.bin")[0]
    assert all("\n" not in p for p in problems)


def test_a_folder_without_summary_or_manifest(tmp_path):
    (tmp_path / "design.npz").write_bytes(b"x")
    assert "has no summary.json: the run that wrote it did not finish" in verify_manifest(tmp_path / "design.npz")[0]
    (tmp_path / "summary.json").write_text('{"case": "old"}')
    assert "has no manifest" in verify_manifest(tmp_path)[0]
    (tmp_path / "summary.json").write_text('{"manifest": [{"name": "../../etc/passwd", "size": 1, "sha256": "0"}]}')
    assert "malformed manifest entry" in verify_manifest(tmp_path)[0]
    (tmp_path / "summary.json").write_text('{"case": ')
    assert "cannot be read as JSON" in verify_manifest(tmp_path)[0]


def test_a_rerun_removes_the_old_summary_before_it_writes(tmp_path):
    _complete_run(tmp_path, {"design.csv": b"old design\n"})
    rf = RunFolder(tmp_path).open()
    try:
        assert not (tmp_path / "summary.json").exists()
        assert "has no summary.json" in verify_manifest(tmp_path / "design.csv")[0]
    finally:
        rf.close()


_CHILD = """
import sys, time
from pathlib import Path
from swingup._util.files import atomic_open
from swingup._util.outputs import RunFolder

folder = Path(sys.argv[1])
rf = RunFolder(folder).open()
rf.record(folder / "design.npz")
with atomic_open(folder / "design.npz", "wb") as fh:
    fh.write(b"new npz")
with atomic_open(folder / "design.csv", "w") as fh:
    fh.write("t,phi1\\n" * 1000)
    fh.flush()
    print("writing", flush=True)
    time.sleep(60)
"""


def test_kill_9_while_writing_leaves_no_partial_file_and_no_old_summary(tmp_path, caplog):
    old_csv = b"t,phi1\n0,3.14\n" * 50
    _complete_run(tmp_path, {"design.npz": b"old npz", "design.csv": old_csv})
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_CHILD), str(tmp_path)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    # the half-written file never took the real name; the old summary went before the new files came
    assert (tmp_path / "design.csv").read_bytes() == old_csv
    assert (tmp_path / "design.npz").read_bytes() == b"new npz"
    assert not (tmp_path / "summary.json").exists()
    assert all(p.stat().st_size > 0 for p in tmp_path.iterdir() if not p.name.startswith("."))
    assert "did not finish" in verify_manifest(tmp_path / "design.npz")[0]
    assert list(tmp_path.glob(".design.csv.*.tmp"))  # what the kill left, removed by the next run:
    with caplog.at_level(logging.WARNING, logger="swingup._util.outputs"), RunFolder(tmp_path):
        assert not list(tmp_path.glob(".design.csv.*.tmp"))
    assert f"pid {proc.pid} on" in caplog.text


# ---------------------------------------------------------------------------------------------- the commands
@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """One complete `swingup run` (no animation) into a folder; tests work on copies."""
    out = tmp_path_factory.mktemp("run") / "paper"
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["run", "--no-animation", "--out", str(out)]) == 0
    return out


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def test_a_clean_run_matches_its_manifest(run_folder, caplog):
    from swingup.io import load_design

    data = json.loads((run_folder / "summary.json").read_text())
    names = {e["name"] for e in data["manifest"]}
    on_disk = {p.name for p in run_folder.iterdir()}
    assert names == on_disk - {"summary.json"}  # every file of the run, and no lock or temporary left
    for e in data["manifest"]:
        content = (run_folder / e["name"]).read_bytes()
        assert e["size"] == len(content) and e["sha256"] == _sha(content)
    assert verify_manifest(run_folder) == []
    with caplog.at_level(logging.WARNING):
        load_design(run_folder / "design.npz")
    assert caplog.text == ""


def test_a_tampered_design_is_reported_and_warned_on(run_folder, tmp_path, caplog, capsys):
    from swingup.io import load_design

    out = _copy(run_folder, tmp_path)
    with open(out / "design.npz", "ab") as fh:  # still a valid archive, but not what the run wrote
        fh.write(b"\0" * 16)
    problems = verify_manifest(out)
    assert len(problems) == 1 and problems[0].startswith("design.npz has ")
    with caplog.at_level(logging.WARNING, logger="swingup.io.tables"):
        load_design(out / "design.npz")
        caplog_lines = [r.getMessage() for r in caplog.records]
    assert len(caplog_lines) == 1 and "design.npz may not be what its run wrote: design.npz has" in caplog_lines[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="swingup.io.tables"):
        load_design(out / "design.npz", verify=False)
    assert caplog.records == []
    # `swingup export` reads through load_design and so warns too
    with caplog.at_level(logging.WARNING, logger="swingup.io.tables"):
        assert main(["export", str(out / "design.npz"), "--c", str(tmp_path / "c")]) == 0
    assert "may not be what its run wrote" in caplog.text


class _FullDisk:
    """A csv writer whose 100th row fails as a full disk would."""

    def __init__(self, fh, *args, **kwargs):
        self._w = _CSV_WRITER(fh, *args, **kwargs)
        self._rows = 0

    def writerow(self, row):
        self._rows += 1
        if self._rows == 100:
            raise OSError(28, "No space left on device")
        return self._w.writerow(row)


@pytest.mark.parametrize("content", [b"[" * 100_000 + b"]" * 100_000, b'{"manifest": ' + b"[" * 500 + b"]" * 500 + b"}", b'{"a": ' * 3000 + b"1" + b"}" * 3000])
def test_a_deeply_nested_summary_is_one_warning_for_every_reader(run_folder, tmp_path, caplog, capsys, content):
    """A summary.json nested 100,000 deep crashed every reader of the folder's design (RecursionError)."""
    from swingup.io import load_design
    from swingup.viz import write_report

    out = _copy(run_folder, tmp_path)
    (out / "summary.json").write_bytes(content)
    problems = verify_manifest(out / "design.npz")
    assert len(problems) == 1 and "cannot be read as JSON" in problems[0]
    with caplog.at_level(logging.WARNING):
        load_design(out / "design.npz")
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "\n" not in warnings[0].getMessage() and "summary.json cannot be read" in warnings[0].getMessage()
    assert main(["export", str(out / "design.npz"), "--c", str(tmp_path / "c")]) == 0
    write_report(out)  # reads the summary for its title: falls back to the folder's name
    capsys.readouterr()


def test_an_oversized_summary_or_lock_is_not_read_whole(tmp_path):
    big = tmp_path / "summary.json"
    with open(big, "wb") as fh:
        fh.truncate(17 * 1024**2)  # sparse: 17 MiB of zeros
    problems = verify_manifest(tmp_path)
    assert len(problems) == 1 and "summary.json has 17,825,792 bytes, more than the 16,777,216 of a summary" in problems[0]
    big.unlink()
    (tmp_path / LOCK_NAME).write_bytes(b"[" * 4000)
    assert "its lock names" not in verify_manifest(tmp_path)[0]
    (tmp_path / LOCK_NAME).write_bytes(b"[" * 4096)  # a lock nested too deeply is a lock without details
    with RunFolder(tmp_path):
        pass


def test_a_rerun_that_fails_while_writing_keeps_old_files_whole(run_folder, tmp_path, monkeypatch, capsys, caplog):
    import swingup.io.tables as export

    out = _copy(run_folder, tmp_path)
    old_csv = (out / "design.csv").read_bytes()
    monkeypatch.setattr(export.csv, "writer", _FullDisk)
    assert main(["run", "--no-animation", "--out", str(out)]) == 2
    errors = [ln for ln in capsys.readouterr().err.split("\n") if "error:" in ln]  # (after the progress bar)
    assert len(errors) == 1 and errors[0].endswith("design.csv: No space left on device")
    assert (out / "design.csv").read_bytes() == old_csv  # not 0 bytes, not half a new design
    assert not (out / "summary.json").exists() and not (out / LOCK_NAME).exists()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert "did not finish" in verify_manifest(out)[0]
    with caplog.at_level(logging.WARNING, logger="swingup.io.tables"):
        export.load_design(out / "design.npz")
    assert "has no summary.json" in caplog.text


def test_summary_is_removed_first_and_written_last(run_folder, tmp_path, monkeypatch, capsys):
    out = _copy(run_folder, tmp_path).resolve()
    events: list[tuple[str, str]] = []
    real_replace, real_unlink = os.replace, os.unlink

    def replace(src, dst, *a, **k):
        if Path(dst).resolve().parent == out:
            events.append(("replace", Path(dst).name))
        return real_replace(src, dst, *a, **k)

    def unlink(p, *a, **k):
        if Path(p).resolve().parent == out:
            events.append(("unlink", Path(p).name))
        return real_unlink(p, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "unlink", unlink)
    assert main(["run", "--no-animation", "--out", str(out)]) == 0
    writes = [name for kind, name in events if kind == "replace"]
    assert events.index(("unlink", "summary.json")) < events.index(("replace", writes[0]))
    assert writes[-1] == "summary.json" and writes.count("summary.json") == 1
    assert {"design.npz", "design.csv", "design.mat", "config.toml", "report.html"} <= set(writes)
    assert verify_manifest(out) == []


def test_library_writers_refuse_a_file_as_folder(paper_design, tmp_path):
    from swingup.io import write_c_controller, write_design
    from swingup.viz import write_report

    f = tmp_path / "taken"
    f.write_text("x")
    d = paper_design
    with pytest.raises(OutputError, match="is a file, not a folder"):
        write_design(d, f)
    with pytest.raises(OutputError, match="cannot be created"):
        write_design(d, f / "sub")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        write_c_controller(d.gains, f)
    with pytest.raises(OutputError):
        write_report(f, summary={"case": "x"})
    with pytest.raises(OutputError):
        ensure_dir(f)
    assert f.read_text() == "x"


def test_a_replay_adds_to_its_batch_and_keeps_the_summary(tmp_path, capsys):
    out = tmp_path / "rob"
    base = ["robust", "--runs", "2", "--workers", "1", "--no-figures", "--out", str(out)]
    assert main(base) == 0
    summary = (out / "summary.json").read_bytes()
    names = {e["name"] for e in json.loads(summary)["manifest"]}
    assert {"runs.csv", "design.npz", "config.toml", "report.html"} <= names
    assert main([*base, "--replay", "1"]) in (0, 1)
    assert (out / "run_1.json").is_file() and (out / "run_1.png").is_file()
    assert (out / "summary.json").read_bytes() == summary
    assert verify_manifest(out) == []
    assert isinstance(json.loads((out / "run_1.json").read_text())["success"], bool)
