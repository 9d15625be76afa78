"""Digital elevation models in the scenario frame: SRTM ``.hgt`` and GeoTIFF readers, mosaic, crop, voids.

A DEM is a grid of heights above mean sea level at geographic nodes (lat, lon). :func:`load_dem` reads one or
more tiles, mosaics them, crops the nodes to the planning box (padded) around the scenario origin and places them
in the scenario frame with the flat-earth tangent-plane mapping the exports use (:mod:`sim.frames`):
x = M (lat - lat0) north, z = N cos(lat0) (lon - lon0) east (M, N: WGS-84 radii at lat0). That mapping is affine
in (lat, lon), so the DEM's nodes stay nodes (no resampling loss) and the scenario-frame bilinear surface is the
DEM's own bilinear surface. Its error against the exact local tangent plane (ECEF -> ENU) grows with the box:
:func:`flat_earth_error_m` (at 47.4 deg N: 0.19 m at the corners of a 2 km box centred on the origin, 0.76 m for
the paper's box 0..2000 m with the origin at a corner, 19 m for a centred 20 km box; the exports use the same
mapping, so tracks and terrain agree with each other exactly). Heights become metres above the
scenario frame's y = 0, which is at the origin's altitude ``alt_m`` above mean sea level.

Readers: SRTM ``.hgt`` (1 and 3 arc-second; raw big-endian int16, rows north to south, void -32768, the file name
gives the south-west corner) with numpy alone; GeoTIFF (geographic WGS-84, e.g. Copernicus GLO-30) with
tifffile and the GeoTIFF tags (ModelTiepoint, ModelPixelScale or ModelTransformation, GeoKeyDirectory,
GDAL_NODATA). Every failure is a :class:`DemError` with one line naming the file, the cause and the fix.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from planner.grid import HeightGrid

FloatArray = npt.NDArray[np.float64]

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3
#: SRTM tile sizes: nodes per side -> product name
HGT_SIZES = {1201: "SRTM3 (3 arc-second)", 3601: "SRTM1 (1 arc-second)"}
HGT_VOID = -32768
_HGT_NAME = re.compile(r"^([NS])(\d{2})([EW])(\d{3})", re.IGNORECASE)
#: nodes must line up between tiles to this fraction of a node spacing
_ALIGN_TOL = 1e-3
VoidPolicy = Literal["fill", "refuse"]


class DemError(ValueError):
    """A DEM file or its placement is unusable; the message is one line naming the cause and the fix."""


@dataclass(frozen=True, slots=True, eq=False)
class GeoRaster:
    """Heights at geographic nodes: row r at lat north_deg - r dlat_deg, column c at lon west_deg + c dlon_deg.

    ``values`` (rows north to south, columns west to east) may be a lazy memory map of the file; ``void`` is the
    no-data value (None: none).
    """

    path: str
    north_deg: float
    west_deg: float
    dlat_deg: float
    dlon_deg: float
    values: npt.NDArray[np.generic]
    void: float | None
    kind: str

    @property
    def south_deg(self) -> float:
        """Latitude of the last row [deg]."""
        return self.north_deg - self.dlat_deg * (self.values.shape[0] - 1)

    @property
    def east_deg(self) -> float:
        """Longitude of the last column [deg]."""
        return self.west_deg + self.dlon_deg * (self.values.shape[1] - 1)


# ---- readers ---------------------------------------------------------------------------------------------------
def hgt_corner_deg(path: Path) -> tuple[float, float]:
    """(lat, lon) of the south-west corner node from an SRTM file name such as ``N47E008.hgt``."""
    m = _HGT_NAME.match(path.name)
    if m is None:
        raise DemError(
            f"{path}: an SRTM .hgt file name must start with its south-west corner, e.g. N47E008.hgt; rename it"
        )
    lat = int(m.group(2)) * (1 if m.group(1).upper() == "N" else -1)
    lon = int(m.group(4)) * (1 if m.group(3).upper() == "E" else -1)
    if lat < -90 or lat > 89 or lon < -180 or lon > 179:
        raise DemError(f"{path}: corner {m.group(0)} is not a place on Earth; check the file name")
    return float(lat), float(lon)


def read_hgt(path: str | Path) -> GeoRaster:
    """Open an SRTM ``.hgt`` tile lazily (size-checked: 1201^2 or 3601^2 big-endian int16)."""
    p = Path(path)
    if not p.is_file():
        raise DemError(f"{p}: DEM file not found; check terrain.dem_path (relative paths are from the scenario file)")
    size = p.stat().st_size
    n = next((k for k in HGT_SIZES if 2 * k * k == size), None)
    if n is None:
        raise DemError(
            f"{p}: {size} bytes is not an SRTM tile (SRTM3 1201 x 1201 = 2884802 bytes, SRTM1 3601 x 3601 = "
            "25934402 bytes); give an unmodified .hgt file"
        )
    lat, lon = hgt_corner_deg(p)
    values = np.memmap(p, dtype=">i2", mode="r", shape=(n, n))
    step = 1.0 / (n - 1)
    return GeoRaster(str(p), lat + 1.0, lon, step, step, values, float(HGT_VOID), HGT_SIZES[n])


def _geokeys(tag_value: tuple[int, ...]) -> dict[int, int]:
    """Short-valued keys of a GeoKeyDirectory (the ones needed here: model, raster and CRS types)."""
    keys: dict[int, int] = {}
    v = [int(x) for x in tag_value]
    for k in range(4, 4 + 4 * v[3], 4):
        if k + 3 < len(v) and v[k + 1] == 0:
            keys[v[k]] = v[k + 3]
    return keys


def read_geotiff(path: str | Path) -> GeoRaster:
    """Read a single-band GeoTIFF in geographic WGS-84 coordinates (north-up, no rotation)."""
    import tifffile  # the GeoTIFF reader; imported here so that .hgt users do not pay for it

    p = Path(path)
    if not p.is_file():
        raise DemError(f"{p}: DEM file not found; check terrain.dem_path (relative paths are from the scenario file)")
    try:
        with tifffile.TiffFile(p) as tif:
            page = tif.pages.first
            tags = {t.code: t.value for t in page.tags}
            values = page.asarray()
    except (tifffile.TiffFileError, ValueError, OSError) as exc:
        raise DemError(f"{p}: not a readable TIFF file ({exc}); give a GeoTIFF or an SRTM .hgt file") from None
    if values.ndim != 2:
        raise DemError(f"{p}: image of shape {values.shape} is not a single-band height grid; give one band")
    if values.shape[0] < 2 or values.shape[1] < 2:
        raise DemError(f"{p}: {values.shape[0]} x {values.shape[1]} pixels; a DEM needs at least 2 x 2")
    if 34735 not in tags:
        raise DemError(f"{p}: no GeoKeyDirectory tag, not a GeoTIFF; georeference it (e.g. gdal_translate -a_srs)")
    keys = _geokeys(tuple(tags[34735]))
    model, raster, crs = keys.get(1024), keys.get(1025, 1), keys.get(2048)
    if model != 2 or (crs is not None and crs not in (4326, 4979, 32767)):
        raise DemError(
            f"{p}: CRS is not geographic WGS-84 (model type {model}, geographic type {crs}); reproject it, e.g. "
            "gdalwarp -t_srs EPSG:4326 in.tif out.tif"
        )
    if 33550 in tags and 33922 in tags:
        sx, sy = float(tags[33550][0]), float(tags[33550][1])
        i0, j0, x0, y0 = (float(tags[33922][k]) for k in (0, 1, 3, 4))
    elif 34264 in tags:
        t = [float(v) for v in tags[34264]]
        if t[1] != 0.0 or t[4] != 0.0:
            raise DemError(f"{p}: rotated ModelTransformation is not supported; warp it north-up with gdalwarp")
        sx, sy, i0, j0, x0, y0 = t[0], -t[5], 0.0, 0.0, t[3], t[7]
    else:
        raise DemError(f"{p}: no ModelTiepoint/ModelPixelScale or ModelTransformation tag; georeference the file")
    if not (sx > 0 and sy > 0):
        raise DemError(f"{p}: pixel scale ({sx}, {sy}) must be positive (north-up, east-right rows); warp it")
    off = 0.5 if raster == 1 else 0.0  # PixelIsArea: the tiepoint is a pixel's corner, heights are at centres
    west = x0 + (off - i0) * sx
    north = y0 - (off - j0) * sy
    void: float | None = None
    if 42113 in tags:
        try:
            void = float(str(tags[42113]).strip("\x00 "))
        except ValueError:
            raise DemError(f"{p}: GDAL_NODATA tag {tags[42113]!r} is not a number; fix the file") from None
    kind = f"GeoTIFF {values.dtype} ({sx * 3600:.3g} x {sy * 3600:.3g} arc-second)"
    return GeoRaster(str(p), north, west, sy, sx, values, void, kind)


def read_dem_file(path: str | Path) -> GeoRaster:
    """Read one DEM tile by its extension: ``.hgt`` (SRTM) or ``.tif``/``.tiff`` (GeoTIFF)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".hgt":
        return read_hgt(p)
    if suffix in (".tif", ".tiff"):
        return read_geotiff(p)
    raise DemError(f"{p}: unknown DEM format {suffix!r}; give an SRTM .hgt or a GeoTIFF .tif file")


# ---- writers (tests, benchmarks, the shipped sample) ------------------------------------------------------------
def write_hgt(path: str | Path, heights_m: npt.ArrayLike) -> Path:
    """Write an SRTM tile (rows north to south; NaN -> void); the caller names it by its south-west corner."""
    h = np.asarray(heights_m, dtype=np.float64)
    if h.shape[0] != h.shape[1] or h.shape[0] not in HGT_SIZES:
        raise DemError(f"SRTM tile shape {h.shape} must be 1201 x 1201 or 3601 x 3601")
    out = np.where(np.isfinite(h), np.rint(h), HGT_VOID).astype(">i2")
    p = Path(path)
    out.tofile(p)
    return p


def write_geotiff(
    path: str | Path,
    heights_m: npt.ArrayLike,
    *,
    north_deg: float,
    west_deg: float,
    dlat_deg: float,
    dlon_deg: float,
    nodata: float | None = None,
    pixel_is_area: bool = True,
    dtype: npt.DTypeLike = np.float32,
) -> Path:
    """Write a deflate-compressed GeoTIFF in EPSG:4326; (north_deg, west_deg) is the first pixel's centre (node)."""
    import tifffile

    h = np.asarray(heights_m).astype(dtype)
    off = 0.5 if pixel_is_area else 0.0
    keys = [1, 1, 0, 4, 1024, 0, 1, 2, 1025, 0, 1, 1 if pixel_is_area else 2, 2048, 0, 1, 4326, 2054, 0, 1, 9102]
    tags: list[tuple[int, str, int, object, bool]] = [
        (33550, "d", 3, (dlon_deg, dlat_deg, 0.0), True),
        (33922, "d", 6, (0.0, 0.0, 0.0, west_deg - off * dlon_deg, north_deg + off * dlat_deg, 0.0), True),
        (34735, "H", len(keys), tuple(keys), True),
    ]
    if nodata is not None:
        tags.append((42113, "s", 0, f"{nodata:g}", True))
    p = Path(path)
    tifffile.imwrite(p, h, extratags=tags, metadata=None, compression="zlib")
    return p


# ---- placement in the scenario frame ----------------------------------------------------------------------------
def wgs84_radii_m(lat_deg: float) -> tuple[float, float]:
    """Meridian (M) and prime-vertical (N) radii of curvature [m] at ``lat_deg`` (as :mod:`sim.frames`)."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - _WGS84_E2 * s * s
    return _WGS84_A_M * (1.0 - _WGS84_E2) / (w * math.sqrt(w)), _WGS84_A_M / math.sqrt(w)


def _metres_per_deg(lat0_deg: float) -> tuple[float, float]:
    r_m, r_n = wgs84_radii_m(lat0_deg)
    return math.radians(1.0) * r_m, math.radians(1.0) * r_n * math.cos(math.radians(lat0_deg))


def flat_earth_error_m(
    lat0_deg: float, lon0_deg: float, x_range_m: tuple[float, float], z_range_m: tuple[float, float]
) -> float:
    """Largest horizontal distance [m] between the flat-earth position of a point and its exact local tangent-plane
    (ECEF -> ENU) position, over a 9 x 9 sample of the box (the maximum is at a corner).
    """
    mx, mz = _metres_per_deg(lat0_deg)
    x, z = np.meshgrid(np.linspace(*x_range_m, 9), np.linspace(*z_range_m, 9), indexing="ij")
    lat = np.radians(lat0_deg + x / mx)
    lon = np.radians(lon0_deg + z / mz)

    def ecef(la: FloatArray, lo: FloatArray) -> FloatArray:
        n = _WGS84_A_M / np.sqrt(1.0 - _WGS84_E2 * np.sin(la) ** 2)
        return np.stack(
            [n * np.cos(la) * np.cos(lo), n * np.cos(la) * np.sin(lo), n * (1.0 - _WGS84_E2) * np.sin(la)], axis=-1
        )

    la0, lo0 = math.radians(lat0_deg), math.radians(lon0_deg)
    d = ecef(lat, lon) - ecef(np.array(la0), np.array(lo0))
    east = -math.sin(lo0) * d[..., 0] + math.cos(lo0) * d[..., 1]
    north = (
        -math.sin(la0) * math.cos(lo0) * d[..., 0]
        - math.sin(la0) * math.sin(lo0) * d[..., 1]
        + math.cos(la0) * d[..., 2]
    )
    return float(np.max(np.hypot(north - x, east - z)))


@dataclass(frozen=True, slots=True)
class DemPlacement:
    """Where the DEM goes: origin on the globe, planning box in the scenario frame, padding and void policy."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float
    x_range_m: tuple[float, float]
    z_range_m: tuple[float, float]
    pad_m: float = 1000.0
    void: VoidPolicy = "fill"

    def __post_init__(self) -> None:
        if self.void not in ("fill", "refuse"):
            raise DemError(f"void = {self.void!r}: give 'fill' or 'refuse'")
        if not (self.x_range_m[0] < self.x_range_m[1] and self.z_range_m[0] < self.z_range_m[1]):
            raise DemError("x_range_m and z_range_m must be [min, max] with min < max")


def _fill_voids(h: FloatArray, void: npt.NDArray[np.bool_]) -> None:
    """Fill void nodes (in place) with the nearest valid node's height."""
    from scipy import ndimage  # only when a DEM has voids

    idx = ndimage.distance_transform_edt(void, return_distances=False, return_indices=True)
    h[void] = h[tuple(idx)][void]


def mosaic_window(
    rasters: tuple[GeoRaster, ...], lat_range_deg: tuple[float, float], lon_range_deg: tuple[float, float]
) -> tuple[GeoRaster, npt.NDArray[np.bool_]]:
    """Mosaic the tiles' nodes inside a lat/lon window (clipped to the tiles' joint extent).

    Returns the window as a float64 raster (voids and uncovered nodes NaN, ``void`` None) and the mask of nodes no
    tile covers. All tiles must share one node spacing and lattice.
    """
    r0 = rasters[0]
    for r in rasters[1:]:
        if abs(r.dlat_deg - r0.dlat_deg) > 1e-9 * r0.dlat_deg or abs(r.dlon_deg - r0.dlon_deg) > 1e-9 * r0.dlon_deg:
            raise DemError(
                f'{r.path}: node spacing {r.dlat_deg * 3600:.4g}" x {r.dlon_deg * 3600:.4g}" differs from '
                f"{r0.path}'s; give tiles of one resolution"
            )
    dlat, dlon = r0.dlat_deg, r0.dlon_deg
    north = max(r.north_deg for r in rasters)
    west = min(r.west_deg for r in rasters)
    south = min(r.south_deg for r in rasters)
    east = max(r.east_deg for r in rasters)
    # window rows/cols on the joint lattice (row 0 at `north`), clipped to the joint extent
    n_rows = int(round((north - south) / dlat)) + 1
    n_cols = int(round((east - west) / dlon)) + 1
    r_lo = max(0, int(math.floor((north - lat_range_deg[1]) / dlat + 1e-9)))
    r_hi = min(n_rows - 1, int(math.ceil((north - lat_range_deg[0]) / dlat - 1e-9)))
    c_lo = max(0, int(math.floor((lon_range_deg[0] - west) / dlon + 1e-9)))
    c_hi = min(n_cols - 1, int(math.ceil((lon_range_deg[1] - west) / dlon - 1e-9)))
    if r_hi - r_lo < 1 or c_hi - c_lo < 1:
        raise DemError(
            f"{r0.path}: the DEM (lat {south:.4f}..{north:.4f}, lon {west:.4f}..{east:.4f}) does not cover the "
            f"scenario area (lat {lat_range_deg[0]:.4f}..{lat_range_deg[1]:.4f}, lon {lon_range_deg[0]:.4f}.."
            f"{lon_range_deg[1]:.4f}); move [origin] or give the tiles of that area"
        )
    out = np.full((r_hi - r_lo + 1, c_hi - c_lo + 1), np.nan)
    covered = np.zeros(out.shape, dtype=bool)
    for r in rasters:
        fr, fc = (north - r.north_deg) / dlat, (r.west_deg - west) / dlon
        tr, tc = int(round(fr)), int(round(fc))
        if abs(fr - tr) > _ALIGN_TOL or abs(fc - tc) > _ALIGN_TOL:
            raise DemError(f"{r.path}: its nodes do not line up with {r0.path}'s; give tiles of one lattice")
        a0, a1 = max(r_lo, tr), min(r_hi, tr + r.values.shape[0] - 1)
        b0, b1 = max(c_lo, tc), min(c_hi, tc + r.values.shape[1] - 1)
        if a0 > a1 or b0 > b1:
            continue
        block = np.asarray(r.values[a0 - tr : a1 - tr + 1, b0 - tc : b1 - tc + 1], dtype=np.float64)
        if r.void is not None:
            block[block == r.void] = np.nan
        block[~np.isfinite(block)] = np.nan
        dst = out[a0 - r_lo : a1 - r_lo + 1, b0 - c_lo : b1 - c_lo + 1]
        keep = ~np.isnan(dst)  # shared edge nodes: the first tile's valid value stays
        dst[~keep] = block[~keep]
        covered[a0 - r_lo : a1 - r_lo + 1, b0 - c_lo : b1 - c_lo + 1] = True
    window = GeoRaster(r0.path, north - r_lo * dlat, west + c_lo * dlon, dlat, dlon, out, None, r0.kind)
    return window, ~covered


def place_dem(rasters: tuple[GeoRaster, ...], where: DemPlacement) -> HeightGrid:
    """Crop the tiles to the padded planning box and place them in the scenario frame (see the module docstring)."""
    mx, mz = _metres_per_deg(where.lat0_deg)
    (x_lo, x_hi), (z_lo, z_hi), pad = where.x_range_m, where.z_range_m, where.pad_m
    names = ", ".join(Path(r.path).name for r in rasters)
    if not any(
        r.south_deg <= where.lat0_deg <= r.north_deg and r.west_deg <= where.lon0_deg <= r.east_deg for r in rasters
    ):
        span = "; ".join(
            f"{Path(r.path).name}: lat {r.south_deg:.4f}..{r.north_deg:.4f}, lon {r.west_deg:.4f}..{r.east_deg:.4f}"
            for r in rasters
        )
        raise DemError(
            f"origin (lat_deg = {where.lat0_deg:g}, lon_deg = {where.lon0_deg:g}) is outside the DEM ({span}); "
            "move [origin] onto the DEM or give the tile that holds it"
        )
    lat_rng = (where.lat0_deg + (x_lo - pad) / mx, where.lat0_deg + (x_hi + pad) / mx)
    lon_rng = (where.lon0_deg + (z_lo - pad) / mz, where.lon0_deg + (z_hi + pad) / mz)
    win, uncovered = mosaic_window(rasters, lat_rng, lon_rng)
    h = np.ascontiguousarray(win.values[::-1], dtype=np.float64)  # rows south to north: x increasing
    uncovered = uncovered[::-1]
    x0 = (win.south_deg - where.lat0_deg) * mx
    z0 = (win.west_deg - where.lon0_deg) * mz
    dx, dz = win.dlat_deg * mx, win.dlon_deg * mz
    x_last, z_last = x0 + dx * (h.shape[0] - 1), z0 + dz * (h.shape[1] - 1)
    tol = 1e-6 * max(dx, dz)
    if x0 > x_lo + tol or x_last < x_hi - tol or z0 > z_lo + tol or z_last < z_hi - tol:
        raise DemError(
            f"{names}: the planning box x {x_lo:g}..{x_hi:g} m, z {z_lo:g}..{z_hi:g} m reaches outside the DEM "
            f"(x {x0:.0f}..{x_last:.0f} m, z {z0:.0f}..{z_last:.0f} m about the origin); give the neighbouring "
            "tiles or shrink terrain.x_range_m / z_range_m"
        )
    if uncovered.any():
        i, j = np.argwhere(uncovered)[0]
        raise DemError(
            f"{names}: no tile covers lat {where.lat0_deg + (x0 + i * dx) / mx:.4f}, "
            f"lon {where.lon0_deg + (z0 + j * dz) / mz:.4f} inside the scenario area; add the missing tile"
        )
    void = np.isnan(h)
    n_void = int(void.sum())
    if n_void:
        if where.void == "refuse" or n_void == void.size:
            i, j = np.argwhere(void)[0]
            raise DemError(
                f"{names}: {n_void} void nodes in the scenario area (first at x {x0 + i * dx:.0f} m, "
                f"z {z0 + j * dz:.0f} m); set terrain.void = 'fill' or use a void-filled DEM"
                if n_void < void.size
                else f"{names}: every node in the scenario area is void; give a DEM with data there"
            )
        _fill_voids(h, void)
    h -= where.alt0_m
    err = flat_earth_error_m(where.lat0_deg, where.lon0_deg, where.x_range_m, where.z_range_m)
    source = (
        f"{names} ({win.kind}), {h.shape[0]} x {h.shape[1]} nodes of {dx:.1f} x {dz:.1f} m, "
        f"{n_void} voids {'filled' if n_void else ''}".rstrip()
        + f", heights - {where.alt0_m:g} m AMSL, flat-earth error <= {err:.2f} m over the box"
    )
    return HeightGrid(float(x0), float(z0), float(dx), float(dz), h, source)


def load_dem(paths: tuple[str | Path, ...], where: DemPlacement) -> HeightGrid:
    """Read, mosaic, crop and place DEM tiles (cached per file list, file sizes/times and placement)."""
    if not paths:
        raise DemError("terrain.dem_path is empty; give a .hgt or .tif file (or a list of tiles)")
    resolved = tuple(str(Path(p).resolve()) for p in paths)
    stamps = []
    for p in resolved:
        try:
            st = Path(p).stat()
        except OSError:
            raise DemError(
                f"{p}: DEM file not found; check terrain.dem_path (relative paths are from the scenario file)"
            ) from None
        stamps.append((st.st_size, st.st_mtime_ns))
    return _load_cached(resolved, tuple(stamps), where)


@functools.lru_cache(maxsize=8)
def _load_cached(paths: tuple[str, ...], stamps: tuple[tuple[int, int], ...], where: DemPlacement) -> HeightGrid:
    del stamps  # part of the cache key only: a rewritten file is read again
    return place_dem(tuple(read_dem_file(p) for p in paths), where)
