"""The compiled screen of the once-per-second checks: "clear" only when the numpy checks find nothing, and the
same outcome and message as the numpy checks with or without it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.terrain import Box, Cylinder, GaussianPeak, TerrainMap, default_map
from sim.checks import SCREEN_ALL, SCREEN_CLEAR, SCREEN_PAIRS, early_stop
from sim.fast_checks import MAX_SCREENED_PAIRS_N, CompiledScreen
from sim.state import Outcome

V0 = 40.0
COLL_M = 3.0


def _fleet(n: int, y_m: float = 400.0) -> np.ndarray:
    x = np.zeros((n, 6))
    x[:, 0] = 30.0 * np.arange(n)
    x[:, 1] = y_m
    x[:, 2] = 25.0 * (np.arange(n) % 5)
    x[:, 3] = V0
    return x


def _both(terrain: TerrainMap, x: np.ndarray, e: np.ndarray) -> tuple[object, object]:
    screen = CompiledScreen(terrain, V0, COLL_M)
    return (early_stop(7.0, x, e, V0, terrain, COLL_M, 0.0, None),
            early_stop(7.0, x, e, V0, terrain, COLL_M, 0.0, None, screen))


def test_a_healthy_fleet_is_clear_and_early_stop_agrees() -> None:
    terrain = default_map()
    x, e = _fleet(7), np.zeros((6, 3))
    assert CompiledScreen(terrain, V0, COLL_M)(x, e) == SCREEN_CLEAR
    assert _both(terrain, x, e) == (None, None)


@pytest.mark.parametrize("what", ["nan", "slow", "fast", "steep", "error", "error_nan", "below", "grazing",
                                  "pair", "pair_at_limit"])
def test_anything_that_may_trip_goes_to_the_numpy_checks(what: str) -> None:
    terrain = TerrainMap(base=None, boxes=(Box(50.0, 70.0, -10.0, 10.0, 120.0),))
    x, e = _fleet(4, 200.0), np.zeros((3, 3))
    if what == "nan":
        x[2, 4] = math.nan
    elif what == "slow":
        x[1, 3] = 0.25 * V0 - 1e-9
    elif what == "fast":
        x[1, 3] = 3.0 * V0 + 1e-9
    elif what == "steep":
        x[3, 4] = math.radians(80.0) + 1e-9
    elif what == "error":
        e[1, 2] = 2000.0 + 1e-6
    elif what == "error_nan":
        e[0, 0] = math.nan
    elif what == "below":
        x[2, :3] = (60.0, 100.0, 0.0)  # inside the box's footprint, under its 120 m top
    elif what == "grazing":
        x[2, :3] = (60.0, 120.0 + 1e-7, 0.0)  # above the top by less than the screen's margin
    elif what == "pair":
        x[1, :3] = x[0, :3] + (1.0, 0.0, 0.0)
    else:  # exactly one collision distance apart: numpy says no collision, the screen leaves it to numpy
        x[1, :3] = x[0, :3] + (COLL_M, 0.0, 0.0)
    assert CompiledScreen(terrain, V0, COLL_M)(x, e) == SCREEN_ALL
    plain, screened = _both(terrain, x, e)
    assert screened == plain
    expected = {"nan": Outcome.DIVERGED, "slow": Outcome.DIVERGED, "fast": Outcome.DIVERGED,
                "steep": Outcome.DIVERGED, "error": Outcome.DIVERGED, "below": Outcome.TERRAIN_STRIKE,
                "pair": Outcome.COLLISION}
    if what in expected:
        assert plain is not None and plain[0] is expected[what]
    else:  # NaN error, a graze above the top, a pair at the limit: the numpy checks find nothing
        assert plain is None


def test_a_large_fleet_leaves_the_pairs_to_the_numpy_collision_check() -> None:
    n = MAX_SCREENED_PAIRS_N + 6
    x, e = _fleet(n), np.zeros((n - 1, 3))
    x[:, 2] = 25.0 * np.arange(n)  # spread: no pair within 3 m
    terrain = TerrainMap(base=None)
    assert CompiledScreen(terrain, V0, COLL_M)(x, e) == SCREEN_PAIRS
    assert _both(terrain, x, e) == (None, None)
    x[40, :3] = x[39, :3] + (0.0, 0.0, 2.0)
    plain, screened = _both(terrain, x, e)
    assert screened == plain and plain is not None and plain[0] is Outcome.COLLISION


def test_random_fleets_near_every_limit_give_the_numpy_outcomes() -> None:
    """Fleets drawn around the terrain, each other and the health limits: the screened early_stop returns what the
    numpy early_stop returns, every time (and the screen is not trivially sending everything to numpy)."""
    rng = np.random.default_rng(3)
    terrain = TerrainMap(base=default_map().base, peaks=(GaussianPeak(300.0, 0.0, 150.0, 60.0, 40.0),),
                         cylinders=(Cylinder(100.0, 50.0, 20.0, 90.0),))
    screen = CompiledScreen(terrain, V0, COLL_M)
    levels = []
    for _ in range(400):
        n = int(rng.integers(2, 9))
        x = np.zeros((n, 6))
        x[:, 0] = rng.uniform(0.0, 400.0, n)
        x[:, 2] = rng.uniform(-60.0, 120.0, n)
        x[:, 1] = terrain.height_m(x[:, 0], x[:, 2]) + rng.choice([-5.0, 1e-3, 5.0, 80.0], n)
        x[:, 3] = rng.choice([V0, 0.2 * V0, 3.1 * V0], n, p=[0.9, 0.05, 0.05])
        x[:, 4] = rng.choice([0.0, 1.5], n, p=[0.95, 0.05])
        if rng.random() < 0.3:
            x[1, :3] = x[0, :3] + rng.normal(0.0, 2.0, 3)
        e = rng.normal(0.0, 5.0, (n - 1, 3))
        levels.append(screen(x, e))
        assert early_stop(1.0, x, e, V0, terrain, COLL_M, 0.0, None, screen) == early_stop(
            1.0, x, e, V0, terrain, COLL_M, 0.0, None)
    assert SCREEN_CLEAR in levels and SCREEN_ALL in levels


def test_the_screen_refuses_bad_set_up() -> None:
    with pytest.raises(ValueError, match="v0_mps"):
        CompiledScreen(TerrainMap(base=None), 0.0, COLL_M)
    with pytest.raises(ValueError, match="collision_distance_m"):
        CompiledScreen(TerrainMap(base=None), V0, math.nan)
