"""``make bench`` (benchmarks/run.py): an untracked results file unless --update, a non-zero exit when a target fails."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location("bench_run", BENCH / "run.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCH))
    return mod


def _fake_bench(bench, values):
    """The real Bench with its sections replaced by ones that only record ``values`` (no timing)."""

    class Fake(bench.Bench):
        def __init__(self, quick):
            super().__init__(quick)
            for name in ("trajectory", "tvlqr", "simulation", "controller_step", "c_step", "evaluation", "chains"):
                setattr(self, name, self._record)

        def _record(self):
            self.values.update(values)

    return Fake


@pytest.fixture
def places(bench, tmp_path, monkeypatch):
    tracked, local = tmp_path / "tracked" / "results.json", tmp_path / "out" / "bench" / "results.json"
    monkeypatch.setattr(bench, "TRACKED_RESULTS", tracked)
    monkeypatch.setattr(bench, "LOCAL_RESULTS", local)
    monkeypatch.setattr(bench, "machine_info", lambda: {})
    return tracked, local


def test_a_plain_run_leaves_the_tracked_file_alone(bench, places, monkeypatch, capsys):
    tracked, local = places
    monkeypatch.setattr(bench, "Bench", _fake_bench(bench, {"simulate_4s": 1e-3}))
    assert bench.main(["--quick"]) == 0
    assert local.is_file() and not tracked.exists()
    data = json.loads(local.read_text())
    (row,) = [t for t in data["targets"] if t["key"] == "simulate_4s"]
    assert row["pass"] is True
    assert bench.main(["--quick", "--update"]) == 0 and tracked.is_file()


def test_a_failed_target_fails_the_run(bench, places, monkeypatch, capsys):
    _, local = places
    monkeypatch.setattr(bench, "Bench", _fake_bench(bench, {"simulate_4s": 1e-3, "trajectory_paper": 5.0}))  # 5 s > 0.3 s
    assert bench.main(["--quick"]) == 1
    assert "targets FAILED: trajectory, paper problem" in capsys.readouterr().out
    assert [t["key"] for t in json.loads(local.read_text())["targets"] if t["pass"] is False] == ["trajectory_paper"]


def test_a_failed_section_fails_the_run(bench, places, monkeypatch):
    class Broken(_fake_bench(bench, {})):
        def __init__(self, quick):
            super().__init__(quick)
            self.tvlqr = self._broken

        def _broken(self):
            raise RuntimeError("no compiler")

    monkeypatch.setattr(bench, "Bench", Broken)
    assert bench.main(["--quick", "--skip-chains"]) == 1


def test_exit_status_ignores_targets_not_measured(bench):
    assert bench.exit_status([{"key": "a", "pass": None}, {"key": "b", "pass": True}], {}) == 0
    assert bench.exit_status([{"key": "a", "pass": False}], {}) == 1
    assert bench.exit_status([], {"tvlqr": "RuntimeError: x"}) == 1
