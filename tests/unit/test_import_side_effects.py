"""Importing formflight changes nothing global: no environment writes, no matplotlib backend, no JSBSim load.

Each case imports modules in a fresh interpreter and reports what the import touched.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, os, sys
import matplotlib
env0, backend0 = dict(os.environ), dict.__getitem__(matplotlib.rcParams, "backend")
for name in sys.argv[1:]:
    __import__(name)
print(json.dumps({
    "env_changed": sorted(k for k in set(env0) | set(os.environ) if env0.get(k) != os.environ.get(k)),
    "backend_changed": dict.__getitem__(matplotlib.rcParams, "backend") != backend0,
    "loaded": [m for m in ("jsbsim", "pymavlink", "matplotlib.pyplot", "scipy.interpolate") if m in sys.modules],
}))
"""


def probe(*modules: str) -> tuple[list[str], bool, list[str]]:
    """(environment variables changed, matplotlib backend changed, heavy modules loaded) by importing modules."""
    # a clean environment: an earlier test in this process may have imported the adapter (and set its variables)
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *modules], capture_output=True, text=True, timeout=120, check=True, env=env
    )
    r = json.loads(out.stdout)
    return list(r["env_changed"]), bool(r["backend_changed"]), list(r["loaded"])


def test_loading_a_scenario_and_planning_load_nothing_heavy() -> None:
    # the schema takes its [planner] and [jsbsim] defaults from planner.plan and sim.models.defaults: neither
    # may drag in JSBSim or scipy.interpolate (0.5 s; loaded when a path is smoothed)
    assert probe("sim.scenario", "planner.plan") == ([], False, [])


def test_the_run_loop_and_the_figure_modules_change_nothing_global() -> None:
    env, backend, loaded = probe("sim.runner", "sim.output.plots", "sim.output.plan_plots", "sim.experiments.reproduce")
    assert env == [] and not backend
    assert "matplotlib.pyplot" not in loaded and "jsbsim" not in loaded


def test_the_console_module_changes_nothing() -> None:
    # sim.cli is what the console script imports first: it loads the application only when it runs
    assert probe("sim.cli") == ([], False, [])


def test_the_cli_writes_at_most_the_mavlink_variable() -> None:
    env, backend, loaded = probe("sim.cli.app")
    # MAVLINK20: sim.mavlink._pymav (below); MAVLINK_DIALECT: pymavlink.mavutil sets it itself on import
    assert set(env) <= {"MAVLINK20", "MAVLINK_DIALECT"} and not backend
    assert "jsbsim" not in loaded and "matplotlib.pyplot" not in loaded


@pytest.mark.xfail(
    strict=True,
    reason="sim.mavlink._pymav sets MAVLINK20=1 before importing pymavlink (mavutil reads it to pick the v2 "
    "dialect, and sets MAVLINK_DIALECT itself); the CLI application imports sim.mavlink",
)
def test_the_mavlink_adapter_changes_no_environment_variable() -> None:
    assert probe("sim.mavlink")[0] == []
