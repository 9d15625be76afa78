"""The 6-DOF golden (flown by the default autopilot, the generated JSBSim system: inner loops at 120 Hz, outer
loops at 30 Hz) against the Python autopilot it mirrors, on the same built-in scenario: they must agree within
stated tolerances.

Stated tolerances (absolute): positions and formation errors 0.1 m, commands 1.0 m/s^2, achieved specific force
1.5 m/s^2, bank 0.05 rad. Measured on paper scenario 1 (10 s, six followers pulling up to 1.8 g into Formation 2):
0.035 m, 0.37 m/s^2; the Python reference at its former 30 Hz default is 0.29 m and 2.1 m/s^2 away from it, so
these tolerances separate "the same loops" from "another rate".
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from golden import CASE_BY_NAME, Tolerance, compare, fly, load_golden, subsample

from sim.scenario.schema import JsbsimSection

pytestmark = pytest.mark.jsbsim

CASE = CASE_BY_NAME["scenario1_jsbsim_10s"]
TOL = {
    "x": Tolerance((0.1, 0.1, 0.1, 0.05, 0.01, 0.01)),
    "u_cmd_mps2": Tolerance((1.0,)),
    "err_m": Tolerance((0.1,)),
    "extra__accel_achieved_mps2": Tolerance((1.5,)),
    "extra__phi_rad": Tolerance((0.05,)),
}


def test_the_golden_is_flown_by_the_system_at_the_physics_rate() -> None:
    j = JsbsimSection()
    assert (j.autopilot, j.autopilot_hz, j.outer_hz, j.physics_hz) == ("system", 120.0, None, 120.0)


@pytest.mark.parametrize(("autopilot_hz", "agrees"), [(120.0, True), (30.0, False)])
def test_python_reference_agrees_with_the_system_golden(autopilot_hz: float, agrees: bool) -> None:
    """The reference at the same rate agrees; at 30 Hz it does not (the comparison can fail)."""
    case = dataclasses.replace(CASE, tolerances=TOL)
    golden = load_golden(case)
    ref = subsample(fly(CASE, **{"jsbsim.autopilot": "python", "jsbsim.autopilot_hz": autopilot_hz}), case)
    problems = compare({k: golden[k] for k in (*TOL, "t_s", "formation_index", "events_json")}, ref, case)
    assert (not problems) is agrees, problems
    if agrees:
        assert np.abs(ref["x"][:, :, :3] - golden["x"][:, :, :3]).max() < 0.1
