"""Shared test configuration: the designs and trajectories many test files use, built once per
session (every one is immutable), the ``slow`` marker and the list of skipped tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def paper_design():
    """The paper's single pendulum, designed with the built-in case (``design("paper")``)."""
    from swingup.pipeline import design

    return design("paper")


@pytest.fixture(scope="session")
def paper(paper_design):
    """The same design, under the short name the apparatus, export, rig and result tests use."""
    return paper_design


@pytest.fixture(scope="session")
def double_design():
    from swingup.pipeline import design

    return design("double")


@pytest.fixture(scope="session")
def triple_design():
    from swingup.pipeline import design

    return design("triple")


@pytest.fixture(scope="session")
def paper_trajectory():
    """The paper problem solved with the default options (``solve_transition(paper_problem())``)."""
    from swingup.trajectory import paper_problem, solve_transition

    return solve_transition(paper_problem())


def pytest_terminal_summary(terminalreporter, exitstatus, config):  # noqa: ARG001 - pytest's hook signature
    """A visible list of what was skipped and why, so that a skip on a busy machine is not mistaken
    for a pass."""
    skipped = terminalreporter.stats.get("skipped", [])
    if not skipped:
        return
    terminalreporter.section(f"{len(skipped)} skipped", sep="=", yellow=True, bold=True)
    for rep in skipped:
        reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        terminalreporter.write_line(f"SKIPPED {rep.nodeid}: {reason.removeprefix('Skipped: ')}", yellow=True)
