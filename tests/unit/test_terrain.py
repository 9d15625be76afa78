"""The paper's terrain map (R43-R46) with the reconstruction's default parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.terrain import BaseTerrain, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map


def test_base_terrain_range_matches_reconstruction():
    x = np.linspace(0, 2000, 801)
    X, Z = np.meshgrid(x, x)
    h = TerrainMap(base=BaseTerrain()).height_m(X, Z)
    assert h.min() == pytest.approx(-13.7, abs=0.1) and h.max() == pytest.approx(13.4, abs=0.1)


def test_default_map_gap_is_90m_between_cylinder_surfaces():
    m = default_map()
    a, b = m.cylinders
    centre_gap = math.hypot(a.x_m - b.x_m, a.z_m - b.z_m) - a.radius_m - b.radius_m
    assert centre_gap == pytest.approx(90.0, abs=0.2)
    assert m.height_m(a.x_m, a.z_m) == pytest.approx(600.0)
    # mid-gap the ground is only the base terrain + Gaussian flanks, far below the cylinders
    assert m.height_m(1000.0, 1000.0) < 30.0


def test_peaks_max_and_sum():
    peaks = (GaussianPeak(0, 0, 100, 50, 50), GaussianPeak(30, 0, 100, 50, 50))
    hm = TerrainMap(base=None, peaks=peaks).height_m(15.0, 0.0)
    hs = TerrainMap(base=None, peaks=peaks, peaks_combine="sum").height_m(15.0, 0.0)
    one = 100 * math.exp(-((15 / 50) ** 2))
    assert float(hm) == pytest.approx(one) and float(hs) == pytest.approx(2 * one)


def test_vectorised_query_and_clearance():
    m = default_map()
    p = np.array([[0.0, 100.0, 0.0], [1116.7, 100.0, 883.3], [1000.0, 100.0, 1000.0]])
    h = m.height_m(p[:, 0], p[:, 2])
    np.testing.assert_allclose(m.clearance_m(p), p[:, 1] - h)
    assert m.clearance_m(p)[1] < 0  # inside a cylinder
    for i in range(3):
        assert float(m.height_m(p[i, 0], p[i, 2])) == pytest.approx(h[i])


def test_flat_map_and_validation():
    assert float(flat_map().height_m(5.0, 7.0)) == 0.0
    with pytest.raises(ValueError, match="radius_m"):
        Cylinder(0, 0, 0.0, 10)
    with pytest.raises(ValueError, match="peaks_combine"):
        TerrainMap(peaks_combine="min")
