"""`swingup rig` and `swingup realtime`: bad arguments are one-line errors (exit 2), found before
the design is built; a run that stops safely exits 1."""

from __future__ import annotations

import json
import re

import pytest

from swingup.cli import main


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--port", "-1"], "--port -1 is out of range 0..65535"),
        (["--port", "70000"], "--port 70000 is out of range 0..65535"),
        (["--duration", "nan"], "--duration must be a finite number > 0, got nan"),
        (["--duration", "inf"], "--duration must be a finite number > 0, got inf"),
        (["--watchdog", "inf"], "watchdog must be a finite number > 0, got inf"),
        (["--watchdog", "0"], "watchdog must be a finite number > 0"),
        (["--corrupt-every", "-1"], "corrupt_every must be a whole number >= 0 (0: never), got -1"),
        (["--drop", "0.5:nan"], "drop_replies must be (start, stop)"),
        (["--drop", "a:b"], "--drop 'a:b' is not START:STOP"),
        (["--track", "inf"], "track must be a finite number > 0"),
        (["--u-limit", "-3"], "u_limit must be a finite number > 0"),
        (["--session-timeout", "0.01"], "session_timeout (0.01 s) must exceed the watchdog (0.05 s)"),
        (["--host", "0.0.0.0"], "refusing to serve the rig on 0.0.0.0 (0.0.0.0) without a shared key"),
        (["--host", "nosuchhost.invalid"], "cannot resolve the host 'nosuchhost.invalid'"),
        (["--key-file", "/nonexistent/rig.key"], "cannot read the key file /nonexistent/rig.key"),
        (["--tau", "nan"], "tau must be positive"),
    ],
)
def test_rig_arguments_are_checked(capsys, argv, message):
    err = _error(capsys, ["rig", "--plant", "no-such-design", *argv])
    assert message in err, err  # the design ("no-such-design") was never looked at


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rig", "local", "--t-end", "inf"], "--t-end must be a finite number > 0, got inf"),
        (["--rig", "local", "--t-end", "nan"], "--t-end must be a finite number > 0, got nan"),
        (["--rig", "127.0.0.1:70000"], "rig port 70000 is out of range 1..65535"),
        (["--rig", "127.0.0.1:0"], "rig port 0 is out of range 1..65535"),
        (["--rig", "nosuchhost.invalid:47000"], "cannot resolve the host 'nosuchhost.invalid'"),
        (["--rig", "localhost"], "rig address 'localhost' is not HOST:PORT"),
        (["--rig", "local", "--u-max", "0"], "u_max must be finite and > 0"),
        (["--rig", "local", "--max-speed", "nan"], "max_speed must be a finite number > 0"),
        (["--rig", "local", "--hold-limit", "-1"], "hold_limit must be a whole number >= 0"),
        (["--rig", "local", "--hold-limit", "50"], "the hold limit of 50 periods (50 ms) is not below the rig's watchdog (50 ms)"),
        (["--rig", "local", "--hold-limit", "1000000000"], "use a hold limit of at most 49 periods (--hold-limit)"),
        (["--rig", "local", "--reply-timeout", "nan"], "reply_timeout must be in (0, period"),
    ],
)
def test_realtime_arguments_are_checked(capsys, argv, message):
    err = _error(capsys, ["realtime", "no-such-design", *argv])
    assert message in err, err


def test_a_key_file_open_to_others_is_refused(tmp_path, capsys):
    key = tmp_path / "rig.key"
    key.write_text("f" * 64)
    key.chmod(0o644)
    err = _error(capsys, ["rig", "--plant", "no-such-design", "--key-file", str(key)])
    assert f"run `chmod 600 {key}`" in err


def test_a_safe_stop_exits_1_with_its_reason(tmp_path, capsys):
    """Against a rig that answers no SAMPLE after 0.1 s the hold bound stops the run: exit 1, the
    reason in realtime.json and on the terminal. (In wall-clock time, but its outcome does not
    depend on the machine's load: a busy machine only brings the safe stop earlier.)"""
    import subprocess
    import sys

    out = tmp_path / "rt"
    code = "import sys; from swingup.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "rig", "--port", "0", "--once", "--duration", "60", "--drop", "0.1:100"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("rig listening on "), line
        assert main(["realtime", "paper", "--rig", line.split()[3], "--t-end", "0.5", "--out", str(out)]) == 1
    finally:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    summary = json.loads((out / "realtime.json").read_text())
    assert summary["completed"] is False and summary["success"] is False
    assert summary["stop_reason"].startswith("safe stop: no fresh state for"), summary["stop_reason"]
    assert summary["safety"]["u_max"] == [25.0] and summary["safety"]["track"] == 0.52
    assert f"swing-up FAILED (the run was stopped early: {summary['stop_reason']})" in capsys.readouterr().out


def test_a_run_too_short_to_swing_up_exits_1_and_says_why(tmp_path, capsys):
    # the run's last time depends on how many ticks a loaded machine keeps within 1 ms: 0.0009 s or 4.2e-05 s
    out = tmp_path / "rt"
    assert main(["realtime", "paper", "--rig", "local", "--t-end", "0.001", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    ended = r"the run ended at t = (0\.00\d*|\d(\.\d+)?e-0\d) s"
    assert re.search(r"swing-up FAILED \(not a swing-up: " + ended + r", before the end of the horizon \(T = 2 s\)\)", text), text
    summary = json.loads((out / "realtime.json").read_text())
    assert summary["completed"] is True and summary["success"] is False


def test_the_final_error_is_printed_in_four_significant_digits(paper_design, tmp_path, capsys, monkeypatch):
    """A state of 1e300 printed 300 digits on the final-error line."""
    import dataclasses

    import numpy as np

    import swingup.rig as rig
    from rig_sim import sim_client, sim_pair

    paper = paper_design
    clock, net, _ = sim_pair(paper.system)
    with sim_client(clock, net) as client:
        res = client.run(paper.controller(), t_end=0.05, states=paper.system.states)
    huge = dataclasses.replace(res, x=np.full_like(res.x, 1e300))
    monkeypatch.setattr(rig, "run_realtime", lambda *a, **k: huge)
    assert main(["realtime", "paper", "--rig", "127.0.0.1:9", "--out", str(tmp_path / "rt")]) == 1
    line = [ln for ln in capsys.readouterr().out.splitlines() if "final error" in ln][0]
    assert line.endswith(", dphi1 +1e+300, x +1e+300, dx +1e+300") and len(line) < 120, line  # phi1 is wrapped
