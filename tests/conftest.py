"""Shared fixtures: the default scenario and small builders."""

from __future__ import annotations

import numpy as np
import pytest

from sim.scenario import Scenario, load_scenario


@pytest.fixture(scope="session")
def scenario1() -> Scenario:
    """The paper's scenario 1 (built-in file)."""
    return load_scenario("paper_scenario1")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator."""
    return np.random.default_rng(1234)
