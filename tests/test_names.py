"""One name for one thing: the renamed classes, and the old names that keep working."""

from __future__ import annotations

import importlib

import pytest


def test_retry_options_keep_their_old_name():
    from swingup.trajectory import RetryOptions, RobustOptions, retry

    assert RobustOptions is RetryOptions is retry.RobustOptions is retry.RetryOptions
    assert RetryOptions.__name__ == "RetryOptions"


def test_the_tuning_scenario_is_not_the_apparatus_scenario():
    import swingup.tuning as tuning
    from swingup.simulation.apparatus import Scenario as ApparatusScenario

    assert tuning.TuningScenario is not ApparatusScenario and "Scenario" not in tuning.__all__
    for module in ("swingup.tuning", "swingup.tuning.scenarios"):
        with pytest.warns(DeprecationWarning, match=r"swingup\.tuning\.Scenario is now TuningScenario"):
            old = importlib.import_module(module).Scenario
        assert old is tuning.TuningScenario
    with pytest.raises(AttributeError, match="has no attribute 'Scenarios'"):
        tuning.Scenarios  # noqa: B018
