"""The run-time checks' one-line messages: what a user reads in summary.json and on the run line."""

from __future__ import annotations

import numpy as np

from planner.terrain import Box, TerrainMap
from sim.checks import early_stop, terrain_strike
from sim.state import Outcome


def _fleet(y_m: float) -> np.ndarray:
    return np.array([[0.0, 100.0, 0.0, 40.0, 0.0, 0.0], [600.0, y_m, 0.0, 40.0, 0.0, 0.0]])


def test_terrain_strike_names_the_uav_time_and_a_positive_depth() -> None:
    wall = TerrainMap(base=None, boxes=(Box(590.0, 610.0, -50.0, 50.0, 80.0),))
    msg = terrain_strike(wall, _fleet(30.0), 15.0)
    assert msg == "UAV 1 hit the terrain at t=15.00 s, x=600 m, z=0 m (50.0 m below the surface)"
    assert terrain_strike(wall, _fleet(90.0), 15.0) == ""


def test_early_stop_reports_the_strike_with_its_time() -> None:
    wall = TerrainMap(base=None, boxes=(Box(590.0, 610.0, -50.0, 50.0, 80.0),))
    stop = early_stop(15.0, _fleet(30.0), np.zeros((1, 3)), 40.0, wall, 3.0, 0.0, None)
    assert stop == (Outcome.TERRAIN_STRIKE,
                    "UAV 1 hit the terrain at t=15.00 s, x=600 m, z=0 m (50.0 m below the surface)", 1)


def test_early_stop_names_a_collision_with_its_time_and_lower_uav() -> None:
    x = _fleet(100.0)
    x[1, 0] = 1.5
    x = np.vstack([x, x[1] + np.array([0.0, 0.0, 30.0, 0, 0, 0])])
    stop = early_stop(3.0, x, np.zeros((2, 3)), 40.0, TerrainMap(base=None), 3.0, 0.0, None)
    assert stop == (Outcome.COLLISION, "UAVs 0 and 1 came within 1.50 m at t=3.00 s (collision distance 3 m)", 0)


def test_named_uav() -> None:
    from sim.checks import named_uav

    assert named_uav("UAV 12 speed 3.0 m/s left [10, 120] m/s") == 12
    assert named_uav("UAVs 3 and 5 came within 1.00 m") == 3
    assert named_uav("non-finite state (NaN or inf) in the fleet") is None


def test_exact_outcome_names_the_uav_that_ended_the_run() -> None:
    from sim.checks import exact_outcome

    xs = np.zeros((10, 3, 6))
    xs[:, :, 1] = 100.0
    xs[:, 1, 0], xs[:, 2, 0] = 50.0, 50.0 + np.linspace(20.0, 0.0, 10)  # UAVs 1 and 2 close in
    flat = TerrainMap(base=None)
    k, outcome, detail, uav = exact_outcome(xs, flat, 3.0, 10, Outcome.COMPLETED, "", 0.1)
    assert (k, outcome, uav) == (9, Outcome.COLLISION, 1) and detail.startswith("UAVs 1 and 2 came within")
    # an event the loop found (a stall of UAV 2 at the last step) stands when nothing came earlier
    ok = xs.copy()
    ok[:, 2, 0] = 80.0
    assert exact_outcome(ok, flat, 3.0, 10, Outcome.STALL, "UAV 2 stalled", 0.1, fault_uav=2) == (
        10, Outcome.STALL, "UAV 2 stalled", 2)


def test_a_strike_before_a_vehicle_fault_explains_it() -> None:
    """A 6-DOF aircraft flown into the ground trips JSBSim's stall limits in the step after its last recorded
    state (contact forces): the strike at that state is the verdict, not the stall (after_last). An event the
    loop found on the last state itself (early_stop) stands."""
    from sim.checks import exact_outcome

    xs = np.zeros((5, 2, 6))
    xs[:, :, 1] = 100.0
    xs[:, 1, 0] = 60.0
    xs[-1, 1, 1] = 70.0  # UAV 1 inside the block at the last kept step
    block = TerrainMap(base=None, boxes=(Box(50.0, 70.0, -10.0, 10.0, 80.0),))
    k, outcome, detail, uav = exact_outcome(xs, block, 3.0, 5, Outcome.STALL, "UAV 1 stalled", 0.1, fault_uav=1,
                                            after_last=True)
    assert (k, outcome, uav) == (5, Outcome.TERRAIN_STRIKE, 1) and "10.0 m below the surface" in detail
    assert exact_outcome(xs, block, 3.0, 5, Outcome.DIVERGED, "UAV 1 speed", 0.1, fault_uav=1)[1] is Outcome.DIVERGED
