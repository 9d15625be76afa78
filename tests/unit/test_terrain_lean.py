"""TerrainMap.height_m (x and z stacked, constant columns built once) gives the per-axis form's values bit for bit.

The per-axis form below is the implementation it replaced (before the 6-DOF ground feed was made cheaper): the
built-in scenarios' outputs depend on these values, so they must not move by a bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.terrain import BaseTerrain, Box, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map


def _per_axis(m: TerrainMap, x_m: np.ndarray | float, z_m: np.ndarray | float) -> np.ndarray:
    """The former TerrainMap.height_m, written out per axis and per cylinder."""
    x, z = np.broadcast_arrays(np.asarray(x_m, dtype=float), np.asarray(z_m, dtype=float))
    if m.base is not None:
        b = m.base
        xi, ze = x / b.scale_m, z / b.scale_m
        r = np.sqrt(xi * xi + ze * ze)
        h = b.amplitude_m * (np.sin(ze + b.a) + b.b * np.sin(xi) + b.c * np.cos(b.d * r)
                             + (b.e + b.g) * np.cos(ze) + b.f * np.sin(b.f * r))
    elif m.dem is not None:
        h = m.dem.height_m(x, z)
    else:
        h = np.zeros(x.shape)
    if m.peaks:
        px = np.array([p.x_m for p in m.peaks])
        pz = np.array([p.z_m for p in m.peaks])
        ph = np.array([p.height_m for p in m.peaks])
        sx = np.array([p.sigma_x_m for p in m.peaks])
        sz = np.array([p.sigma_z_m for p in m.peaks])
        dx = (x[..., None] - px) / sx
        dz = (z[..., None] - pz) / sz
        g = ph * np.exp(-(dx * dx) - dz * dz)
        h = np.maximum(h, g.max(axis=-1) if m.peaks_combine == "max" else g.sum(axis=-1))
    for c in m.cylinders:
        inside = (x - c.x_m) ** 2 + (z - c.z_m) ** 2 <= c.radius_m**2
        h = np.where(inside, np.maximum(h, c.height_m), h)
    for bx in m.boxes:
        inside = (x >= bx.x_min_m) & (x <= bx.x_max_m) & (z >= bx.z_min_m) & (z <= bx.z_max_m)
        h = np.where(inside, np.maximum(h, bx.height_m), h)
    return h


_PEAKS = (GaussianPeak(500.0, 700.0, 300.0, 80.0, 150.0), GaussianPeak(900.0, 400.0, -20.0, 200.0, 60.0),
          GaussianPeak(510.0, 690.0, 310.0, 40.0, 40.0))
_BOXES = (Box(100.0, 300.0, 1200.0, 1500.0, 55.0), Box(250.0, 400.0, 1400.0, 1600.0, 35.0))
_CYLS = (Cylinder(1500.0, 1500.0, 80.0, 120.0), Cylinder(1550.0, 1500.0, 60.0, 160.0), Cylinder(1520.0, 1450.0,
                                                                                               30.0, 90.0))
MAPS = {
    "default": default_map(),
    "flat": flat_map(),
    "peaks": TerrainMap(base=None, peaks=_PEAKS),
    "sum": TerrainMap(base=None, peaks=_PEAKS, peaks_combine="sum"),
    "all": TerrainMap(base=BaseTerrain(amplitude_m=9.0, scale_m=75.0, a=0.3), peaks=_PEAKS, cylinders=_CYLS,
                      boxes=_BOXES),
    "obstacles": TerrainMap(base=BaseTerrain(), boxes=_BOXES, cylinders=_CYLS),
}


@pytest.mark.parametrize("name", sorted(MAPS))
def test_same_values_as_the_per_axis_form(name: str) -> None:
    m = MAPS[name]
    rng = np.random.default_rng(len(name))
    for shape in ((1,), (7,), (30,), (200,), (9, 11), (3, 4, 5)):
        for _ in range(10):
            x = rng.uniform(-300.0, 2300.0, shape)
            z = rng.uniform(-300.0, 2300.0, shape)
            h = m.height_m(x, z)
            assert h.shape == shape and h.dtype == np.float64
            np.testing.assert_array_equal(h, _per_axis(m, x, z))


def test_edges_scalars_broadcasting_and_non_finite() -> None:
    m = MAPS["all"]
    # on the boxes' edges and corners, on and inside the cylinders' rims (overlapping ones), at the peaks' centres
    x = np.array([100.0, 300.0, 250.0, 400.0, 1580.0, 1500.0, 1610.0, 500.0, 510.0, 900.0, 200.0, 1550.0, 1520.0])
    z = np.array([1200.0, 1500.0, 1400.0, 1600.0, 1500.0, 1420.0, 1500.0, 700.0, 690.0, 400.0, 1450.0, 1500.0, 1450.0])
    h = m.height_m(x, z)
    np.testing.assert_array_equal(h, _per_axis(m, x, z))
    assert h[0] == 55.0 and h[11] == 160.0 and h[12] == 160.0  # the highest of the overlapping cylinders
    d = default_map()
    xr = np.array([1116.7, 883.3, 1000.0, 1201.5, 1116.7 + 120.0, 1116.7 + 120.0 + 1e-9])
    zr = np.array([883.3, 1116.7, 1000.0, 798.5, 883.3, 883.3])
    np.testing.assert_array_equal(d.height_m(xr, zr), _per_axis(d, xr, zr))
    for mm in (d, m):
        assert mm.height_m(100.0, 200.0).shape == ()
        np.testing.assert_array_equal(mm.height_m(100.0, 200.0), _per_axis(mm, 100.0, 200.0))
        xb, zb = np.linspace(0.0, 2000.0, 6)[:, None], np.linspace(0.0, 2000.0, 4)[None, :]
        np.testing.assert_array_equal(mm.height_m(xb, zb), _per_axis(mm, xb, zb))
        with np.errstate(invalid="ignore"):
            xn, zn = np.array([np.nan, 100.0, np.inf, 1500.0]), np.array([10.0, np.nan, 5.0, 1500.0])
            np.testing.assert_array_equal(mm.height_m(xn, zn), _per_axis(mm, xn, zn))  # NaN where it was NaN
