"""JSBSim sees the scenario's ground: the terrain height under each aircraft is fed to
``position/terrain-elevation-asl-ft``, so a 6-DOF aircraft flown into rising DEM terrain makes ground contact at
the DEM's height (and not where the y = 0 plane would be)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.grid import HeightGrid
from planner.terrain import TerrainMap
from sim.frames import GeoOrigin
from sim.models.jsbsim import JsbsimFleetModel
from sim.state import Outcome, VehicleFault

pytestmark = pytest.mark.jsbsim

ORIGIN = GeoOrigin(47.397742, 8.545594, 480.0)
G = 9.81


def _rising_dem() -> TerrainMap:
    """Flat at y = 0 for x < 400 m, then rising north at 25 % (a DEM grid of 30 m nodes)."""
    xs = -300.0 + 30.0 * np.arange(80)
    h = np.maximum(0.0, 0.25 * (xs - 400.0))[:, None] * np.ones((1, 40))
    return TerrainMap(base=None, dem=HeightGrid(-300.0, -600.0, 30.0, 30.0, h, "rising"))


def _fly_level(model: JsbsimFleetModel, seconds: float) -> tuple[np.ndarray, VehicleFault | None]:
    x = model.reset(np.array([[0.0, 100.0, 0.0, 40.0, 0.0, 0.0]]), np.zeros((1, 3)), rng=np.random.default_rng(0))
    u = np.array([[0.0, G, 0.0]])  # level flight demand, heading north (x)
    for _ in range(int(seconds / 0.05)):
        try:
            x = model.step(u, 0.05)
        except VehicleFault as fault:
            return x, fault
    return x, None


def test_aircraft_flown_into_rising_dem_touches_the_ground_at_the_dem_height() -> None:
    tm = _rising_dem()
    x, fault = _fly_level(JsbsimFleetModel(1, origin=ORIGIN, g_mps2=G, terrain_height_m=tm.height_m), 30.0)
    assert fault is not None and fault.outcome == Outcome.GROUND_CONTACT, fault
    assert "above the terrain" in str(fault)
    h = float(tm.height_m(x[0, 0], x[0, 2]))
    assert x[0, 0] > 700.0 and h > 70.0  # on the slope, far above the y = 0 plane
    assert abs(x[0, 1] - h) < 2.0, (x[0], h)  # last state before contact: within a step's travel of the DEM


def test_without_the_terrain_feed_the_same_flight_passes_through_the_dem() -> None:
    """The control: JSBSim's ground is then the y = 0 plane, and the flight ends without contact."""
    x, fault = _fly_level(JsbsimFleetModel(1, origin=ORIGIN, g_mps2=G), 30.0)
    assert fault is None and x[0, 0] > 1000.0 and abs(x[0, 1] - 100.0) < 10.0
