"""Shared fixtures: the default scenario and small builders."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import numpy as np
import pytest

from sim.scenario import Scenario, load_scenario

# the user aircraft directory (formflight aircraft setup's default output, searched after formflight's aircraft/)
# is a fresh empty one for the whole run, inherited by every worker process: no test reads or writes yours
_USER_AIRCRAFT = tempfile.mkdtemp(prefix="formflight-test-aircraft-")
atexit.register(shutil.rmtree, _USER_AIRCRAFT, ignore_errors=True)
os.environ["FORMFLIGHT_AIRCRAFT_DIR"] = _USER_AIRCRAFT


@pytest.fixture(scope="session")
def scenario1() -> Scenario:
    """The paper's scenario 1 (built-in file)."""
    return load_scenario("paper_scenario1")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator."""
    return np.random.default_rng(1234)
