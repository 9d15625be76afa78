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
                    "UAV 1 hit the terrain at t=15.00 s, x=600 m, z=0 m (50.0 m below the surface)")
