"""DEM readers and placement: SRTM .hgt and GeoTIFF written from known functions read back at the right heights
and positions (row order north to south), tiles mosaic, voids fill or refuse, bad files fail with one line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.dem import (
    DemError,
    DemPlacement,
    flat_earth_error_m,
    load_dem,
    read_hgt,
    wgs84_radii_m,
    write_geotiff,
    write_hgt,
)

N3 = 1201
LAT0, LON0, ALT0 = 47.4, 8.5, 400.0


def _f(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Integer-valued at SRTM3 nodes of the 47N 8E tile, linear in lat/lon (so bilinear is exact), N-S asymmetric."""
    return 100.0 + 2.0 * (lat - 47.0) * (N3 - 1) + 3.0 * (lon - 8.0) * (N3 - 1)


def _tile(lat_s: float, lon_w: float) -> np.ndarray:
    lat = lat_s + 1.0 - np.arange(N3) / (N3 - 1)  # rows north to south
    lon = lon_w + np.arange(N3) / (N3 - 1)
    return _f(lat[:, None], lon[None, :])


def _truth_m(x: np.ndarray, z: np.ndarray, lat0: float = LAT0, lon0: float = LON0) -> np.ndarray:
    r_m, r_n = wgs84_radii_m(lat0)
    lat = lat0 + np.degrees(x / r_m)
    lon = lon0 + np.degrees(z / (r_n * math.cos(math.radians(lat0))))
    return _f(lat, lon) - ALT0


def _where(**kw: object) -> DemPlacement:
    args: dict[str, object] = dict(
        lat0_deg=LAT0, lon0_deg=LON0, alt0_m=ALT0, x_range_m=(0.0, 2000.0), z_range_m=(0.0, 2000.0)
    )
    args.update(kw)
    return DemPlacement(**args)  # type: ignore[arg-type]


def test_hgt_reads_back_heights_positions_and_row_order(tmp_path: Path) -> None:
    p = write_hgt(tmp_path / "N47E008.hgt", _tile(47.0, 8.0))
    assert p.stat().st_size == 2 * N3 * N3
    r = read_hgt(p)
    assert (r.north_deg, r.west_deg, r.south_deg) == (48.0, 8.0, 47.0)
    assert r.values[0, 0] == _f(np.array(48.0), np.array(8.0))  # first row is the north edge
    g = load_dem((p,), _where())
    rng = np.random.default_rng(1)
    x, z = rng.uniform(-900, 2900, 2000), rng.uniform(-900, 2900, 2000)
    np.testing.assert_allclose(g.height_m(x, z), _truth_m(x, z), atol=1e-6)
    # heights grow to the north (x) at 2 m per node: a south-to-north file would read the opposite slope
    assert g.height_m(1000.0, 0.0) - g.height_m(0.0, 0.0) > 0


def test_geotiff_known_geotransform_reads_back(tmp_path: Path) -> None:
    h = _tile(47.0, 8.0)[300:700, 400:800]  # rows from lat 47.75 south, cols from lon 8.333 east
    north, west = 48.0 - 300 / (N3 - 1), 8.0 + 400 / (N3 - 1)
    for area in (True, False):
        p = write_geotiff(
            tmp_path / f"dem_{area}.tif",
            h,
            north_deg=north,
            west_deg=west,
            dlat_deg=1 / 1200,
            dlon_deg=1 / 1200,
            pixel_is_area=area,
        )
        g = load_dem((p,), _where(lat0_deg=47.5, lon0_deg=8.5))
        x, z = np.linspace(-1000, 3000, 77), np.linspace(-1000, 3000, 81)
        np.testing.assert_allclose(
            g.height_m(x[:, None], z[None, :]), _truth_m(x[:, None], z[None, :], 47.5, 8.5), atol=1e-3
        )


def test_tiles_mosaic_across_the_seam(tmp_path: Path) -> None:
    a = write_hgt(tmp_path / "N47E008.hgt", _tile(47.0, 8.0))
    b = write_hgt(tmp_path / "N47E009.hgt", _tile(47.0, 9.0))
    where = _where(lon0_deg=8.99, z_range_m=(-1000.0, 3000.0))
    g = load_dem((a, b), where)
    z = np.linspace(-1000, 3000, 401)
    np.testing.assert_allclose(g.height_m(np.zeros_like(z), z), _truth_m(np.zeros_like(z), z, LAT0, 8.99), atol=1e-6)
    with pytest.raises(DemError, match="reaches outside the DEM"):
        load_dem((a,), where)


def test_voids_fill_or_refuse(tmp_path: Path) -> None:
    h = _tile(47.0, 8.0)
    h[1200 - 482, 600] = np.nan  # a node inside the box north of the origin
    p = write_hgt(tmp_path / "N47E008.hgt", h)
    with pytest.raises(DemError, match="void nodes"):
        load_dem((p,), _where(void="refuse"))
    g = load_dem((p,), _where(void="fill"))
    assert np.all(np.isfinite(g.heights_m)) and "1 voids filled" in g.source


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("size", "is not an SRTM tile"),
        ("missing", "DEM file not found"),
        ("name", "south-west corner"),
        ("outside", "origin .* is outside the DEM"),
        ("format", "unknown DEM format"),
        ("tiff", "not a readable TIFF"),
    ],
)
def test_bad_files_one_line(tmp_path: Path, case: str, match: str) -> None:
    good = write_hgt(tmp_path / "N47E008.hgt", _tile(47.0, 8.0))
    path, where = good, _where()
    if case == "size":
        path = tmp_path / "N46E008.hgt"
        path.write_bytes(good.read_bytes()[:-2])
    elif case == "missing":
        path = tmp_path / "N10E010.hgt"
    elif case == "name":
        path = tmp_path / "tile.hgt"
        path.write_bytes(good.read_bytes())
    elif case == "outside":
        where = _where(lat0_deg=46.5)
    elif case == "format":
        path = tmp_path / "dem.asc"
        path.write_text("ncols 2")
    elif case == "tiff":
        path = tmp_path / "dem.tif"
        path.write_bytes(b"not a tiff")
    with pytest.raises(DemError, match=match) as exc:
        load_dem((path,), where)
    assert "\n" not in str(exc.value)


def test_flat_earth_error_grows_with_the_box() -> None:
    small = flat_earth_error_m(LAT0, LON0, (-1000.0, 1000.0), (-1000.0, 1000.0))
    big = flat_earth_error_m(LAT0, LON0, (-10000.0, 10000.0), (-10000.0, 10000.0))
    assert 0.05 < small < 0.5 and 10.0 < big < 30.0
