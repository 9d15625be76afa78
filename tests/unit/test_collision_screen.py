"""sim.checks.may_collide, the big-fleet collision screen: never rules out a pair closer than the distance."""

from __future__ import annotations

import numpy as np
import pytest

from sim.checks import collision, may_collide
from sim.metrics import closest_pair


def test_the_screen_never_misses_a_close_pair():
    rng = np.random.default_rng(11)
    for _ in range(2000):
        d = float(rng.uniform(0.5, 5.0))
        a = rng.uniform(-1e4, 1e4, 3)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        p = np.vstack([rng.uniform(-1e4, 1e4, (int(rng.integers(0, 80)), 3)), a, a + u * d * rng.uniform(0, 0.9999)])
        assert may_collide(rng.permutation(p), d)


def test_the_screen_agrees_with_the_closest_pair_on_random_clouds():
    rng = np.random.default_rng(12)
    cleared = 0
    for _ in range(2000):
        n, d = int(rng.integers(2, 150)), float(rng.uniform(0.5, 5.0))
        p = rng.uniform(-40.0, 40.0, (n, 3)) * rng.uniform(0.3, 4.0)
        if not may_collide(p, d):
            cleared += 1
            assert closest_pair(p)[0] >= d
    assert cleared > 200  # the screen does clear most sparse clouds


def test_a_grid_fleet_is_cleared_and_a_close_pair_reported_as_before():
    grid = np.stack(np.meshgrid(*(np.arange(10) * 20.0,) * 3), -1).reshape(-1, 3)
    x = np.zeros((grid.shape[0], 6))
    x[:, :3] = grid
    assert not may_collide(grid, 3.0) and collision(x, 3.0) == ""
    x[500, :3] = x[501, :3] + [0.3, 1.0, -0.5]
    d, i, j = closest_pair(x[:, :3])
    assert may_collide(x[:, :3], 3.0)
    assert collision(x, 3.0) == f"UAVs {i} and {j} came within {d:.2f} m (collision distance 3 m)"


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_positions_are_never_cleared(bad):
    p = np.arange(300.0).reshape(100, 3) * 10.0
    p[7, 1] = bad
    assert may_collide(p, 1.0)
