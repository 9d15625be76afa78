"""min_obstacle_distance_m: the horizontal distance to the walls of cylinders and boxes a UAV is below the top of."""

from __future__ import annotations

import numpy as np

from planner.terrain import Box, Cylinder, TerrainMap
from sim.metrics import obstacle_wall_distance_m


def _x(points: list[tuple[float, float, float]]) -> np.ndarray:
    x = np.zeros((1, len(points), 6))
    x[0, :, :3] = points
    return x


def test_box_walls_count_like_cylinder_walls():
    box = Box(x_min_m=100.0, x_max_m=200.0, z_min_m=-20.0, z_max_m=-10.0, height_m=300.0)
    t = TerrainMap(base=None, boxes=(box,))
    d = obstacle_wall_distance_m(t, _x([
        (150.0, 100.0, -7.0),   # beside the long wall: 3 m
        (203.0, 100.0, -6.0),   # off the corner: hypot(3, 4) = 5 m
        (150.0, 100.0, -15.0),  # inside (a strike): 0
        (150.0, 350.0, -7.0),   # above the top: the wall does not count
    ]))
    assert d is not None
    np.testing.assert_allclose(d[0, :3], [3.0, 5.0, 0.0], atol=1e-12)
    assert d[0, 3] == np.inf


def test_the_nearest_of_cylinders_and_boxes_and_none_without_walls():
    cyl = Cylinder(x_m=0.0, z_m=0.0, radius_m=10.0, height_m=300.0)
    box = Box(x_min_m=30.0, x_max_m=40.0, z_min_m=-5.0, z_max_m=5.0, height_m=300.0)
    t = TerrainMap(base=None, cylinders=(cyl,), boxes=(box,))
    d = obstacle_wall_distance_m(t, _x([(22.0, 50.0, 0.0), (14.0, 50.0, 0.0)]))
    assert d is not None
    np.testing.assert_allclose(d[0], [8.0, 4.0], atol=1e-12)  # the box's wall at 30 m, then the cylinder's
    assert obstacle_wall_distance_m(TerrainMap(base=None), _x([(0.0, 50.0, 0.0)])) is None
