"""Conservative height rasters of the smooth terrain (base + peaks) for the footprint test's hot path.

The footprint test (reconstruction 6.2, R37) must never call a leg safe when the analytic terrain pierces the
formation's lower envelope. This module precomputes, once per map, a pyramid of per-cell UPPER and LOWER bounds of
the smooth part of h(x, z) (base terrain y1 and Gaussian peaks y2; cylinders are tested exactly elsewhere):

- level 0: nodes on a square grid of spacing ``cell_m``; a cell's upper bound is the max of its 4 corner nodes
  plus a curvature margin M * cell^2 / 4 (M = bound on the Hessian norm; linear interpolation error on a square of
  circumradius cell/sqrt(2)), plus the truncation of each peak outside its evaluation patch;
- level k: cells of 2^k * cell_m, upper = max of the 2 x 2 children, lower = min of them;
- for queries, ``upper2`` holds the max over the 2 x 2 cells starting at (i, j), so any axis-aligned box of side
  <= the level's cell size is bounded by one lookup.

A DEM ground (:class:`planner.grid.HeightGrid`) enters with the exact extremes of its bilinear surface per cell;
boxes (buildings) raise the upper bound of every cell they touch and the lower bound of every cell they cover.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.terrain import TerrainMap

FloatArray = npt.NDArray[np.float64]

#: A peak is evaluated only where it exceeds this height [m]; the rest is added to the margin.
PEAK_TRUNCATION_M = 1e-3


@dataclass(frozen=True, slots=True)
class RasterLevel:
    """One pyramid level: cells of ``cell_m`` starting at the raster origin.

    upper2 (nx - 1, nz - 1): max of the upper bounds of cells (i..i+1, j..j+1) [m];
    lower (nx, nz): lower bound of the terrain in cell (i, j) [m].
    """

    cell_m: float
    upper2: FloatArray
    lower: FloatArray


def curvature_margin_m(terrain: TerrainMap, cell_m: float) -> float:
    """Bound on (max of h over a cell) - (max of h at its 4 corners) for the smooth part of ``terrain`` [m].

    Uses Hessian-norm bounds: base terrain A/s^2 (1 + |b| + |c| d^2 + |e + g| + |f|^3) plus a Lipschitz term for
    the cone of f sin(f r) at r = 0; Gaussian peaks 3 h / min(sigma)^2 (Frobenius bound of the Gaussian Hessian
    is 2 sqrt(2) h / sigma^2 at the centre).
    """
    m = 0.0
    lip = 0.0
    b = terrain.base
    if b is not None:
        m += abs(b.amplitude_m) / b.scale_m**2 * (1.0 + abs(b.b) + abs(b.c) * b.d**2 + abs(b.e + b.g) + abs(b.f) ** 3)
        lip += abs(b.amplitude_m) * b.f**2 / b.scale_m
    if terrain.peaks:
        per_peak = [3.0 * abs(p.height_m) / min(p.sigma_x_m, p.sigma_z_m) ** 2 for p in terrain.peaks]
        m += sum(per_peak) if terrain.peaks_combine == "sum" else max(per_peak)
    return m * cell_m**2 / 4.0 + lip * cell_m * math.sqrt(2.0)


@dataclass(frozen=True, slots=True)
class HeightRaster:
    """Pyramid of conservative cell bounds of the smooth terrain over a padded map box.

    Attributes
    ----------
    x0_m, z0_m : raster origin (corner of cell (0, 0)) [m].
    levels : level k has cells of ``cell_m * 2**k``.
    margin_m : margin added to the corner maxima at level 0 [m].
    """

    x0_m: float
    z0_m: float
    levels: tuple[RasterLevel, ...]
    margin_m: float

    @property
    def cell_m(self) -> float:
        """Finest cell size [m]."""
        return self.levels[0].cell_m

    def upper_box_m(self, level: int, qx: FloatArray, qz: FloatArray, ex: FloatArray, ez: FloatArray) -> FloatArray:
        """Upper bound of the smooth terrain over axis-aligned boxes [qx +- ex] x [qz +- ez].

        Valid when 2 ex and 2 ez are <= the level's cell size (the box then spans at most 2 x 2 cells).
        Boxes outside the raster are clipped to its edge cells (the raster is padded so that this does not happen
        for footprints of legs inside the map box).
        """
        lv = self.levels[level]
        inv = 1.0 / lv.cell_m
        i = np.floor((qx - ex - self.x0_m) * inv).astype(np.intp)
        j = np.floor((qz - ez - self.z0_m) * inv).astype(np.intp)
        np.clip(i, 0, lv.upper2.shape[0] - 1, out=i)
        np.clip(j, 0, lv.upper2.shape[1] - 1, out=j)
        return lv.upper2[i, j]

    def lower_point_m(self, level: int, qx: FloatArray, qz: FloatArray) -> FloatArray:
        """Lower bound of the smooth terrain at points (the min over the cell containing each point)."""
        lv = self.levels[level]
        inv = 1.0 / lv.cell_m
        i = np.floor((qx - self.x0_m) * inv).astype(np.intp)
        j = np.floor((qz - self.z0_m) * inv).astype(np.intp)
        np.clip(i, 0, lv.lower.shape[0] - 1, out=i)
        np.clip(j, 0, lv.lower.shape[1] - 1, out=j)
        return lv.lower[i, j]


def _smooth_heights(terrain: TerrainMap, xs: FloatArray, zs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Upper and lower bounds of the smooth terrain (base, peaks; no cylinders) at the nodes xs x zs.

    Peaks are evaluated only in local patches; outside, each contributes at most PEAK_TRUNCATION_M (upper bound)
    and at least 0 (lower bound, for positive heights). Returns (upper, lower), each (nx, nz) [m].
    """
    base = dataclasses.replace(terrain, cylinders=(), peaks=(), boxes=(), dem=None)
    if terrain.dem is not None:
        b = np.full((xs.size, zs.size), -np.inf)  # the DEM ground is bounded exactly by build_raster
    elif terrain.base is None:
        b = np.zeros((xs.size, zs.size))
    else:
        b = base.height_m(xs[:, None], zs[None, :])
    if not terrain.peaks:
        return b, b
    layer = np.zeros_like(b)
    add = terrain.peaks_combine == "sum"
    for p in terrain.peaks:
        if p.height_m <= PEAK_TRUNCATION_M:
            continue
        r = math.sqrt(math.log(p.height_m / PEAK_TRUNCATION_M))
        i0 = max(0, int(np.searchsorted(xs, p.x_m - r * p.sigma_x_m)) - 1)
        i1 = min(xs.size, int(np.searchsorted(xs, p.x_m + r * p.sigma_x_m)) + 1)
        j0 = max(0, int(np.searchsorted(zs, p.z_m - r * p.sigma_z_m)) - 1)
        j1 = min(zs.size, int(np.searchsorted(zs, p.z_m + r * p.sigma_z_m)) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        u = ((xs[i0:i1] - p.x_m) / p.sigma_x_m) ** 2
        v = ((zs[j0:j1] - p.z_m) / p.sigma_z_m) ** 2
        g = p.height_m * np.exp(-u)[:, None] * np.exp(-v)[None, :]
        if add:
            layer[i0:i1, j0:j1] += g
        else:
            np.maximum(layer[i0:i1, j0:j1], g, out=layer[i0:i1, j0:j1])
    trunc = PEAK_TRUNCATION_M * (len(terrain.peaks) if add else 1)
    upper = np.maximum(b, layer + trunc)
    lower = b if any(p.height_m < 0 for p in terrain.peaks) else np.maximum(b, layer)
    return upper, lower


def _block(a: FloatArray, op: np.ufunc) -> FloatArray:
    """2 x 2 block reduction (edge row/column replicated when the size is odd)."""
    if a.shape[0] % 2:
        a = np.concatenate([a, a[-1:]], axis=0)
    if a.shape[1] % 2:
        a = np.concatenate([a, a[:, -1:]], axis=1)
    out: FloatArray = op.reduce(op.reduce(a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2), axis=3), axis=1)
    return out


def _pair_max(u: FloatArray) -> FloatArray:
    """upper2[i, j] = max(u[i..i+1, j..j+1]); a single cell row/column is kept as is."""
    if u.shape[0] > 1:
        u = np.maximum(u[:-1], u[1:])
    if u.shape[1] > 1:
        u = np.maximum(u[:, :-1], u[:, 1:])
    return u


def _add_boxes(terrain: TerrainMap, xs: FloatArray, zs: FloatArray, cmax: FloatArray, cmin: FloatArray) -> None:
    """Raise the cell bounds (in place) by the boxes: upper on every cell touching a box, lower on cells inside it."""
    for b in terrain.boxes:
        i0, i1 = int(np.searchsorted(xs[1:], b.x_min_m, "left")), int(np.searchsorted(xs[:-1], b.x_max_m, "right"))
        j0, j1 = int(np.searchsorted(zs[1:], b.z_min_m, "left")), int(np.searchsorted(zs[:-1], b.z_max_m, "right"))
        np.maximum(cmax[i0:i1, j0:j1], b.height_m, out=cmax[i0:i1, j0:j1])
        k0, k1 = int(np.searchsorted(xs[:-1], b.x_min_m, "left")), int(np.searchsorted(xs[1:], b.x_max_m, "right"))
        l0, l1 = int(np.searchsorted(zs[:-1], b.z_min_m, "left")), int(np.searchsorted(zs[1:], b.z_max_m, "right"))
        np.maximum(cmin[k0:k1, l0:l1], b.height_m, out=cmin[k0:k1, l0:l1])


@functools.lru_cache(maxsize=8)
def build_raster(terrain: TerrainMap, cell_m: float, pad_m: float, top_cell_m: float = 160.0) -> HeightRaster:
    """Build (and cache per map) the bound pyramid of the smooth terrain over the map box padded by ``pad_m``.

    Parameters
    ----------
    terrain : the analytic map.
    cell_m : finest cell size [m] (> 0).
    pad_m : padding around the map box [m] (footprints reach this far outside the box).
    top_cell_m : coarsest cell size wanted [m]; levels double from ``cell_m`` up to at least this.
    """
    if cell_m <= 0 or not math.isfinite(cell_m):
        raise ValueError(f"raster cell_m={cell_m} must be a finite number > 0 (try 2.5)")
    x_lo, x_hi = terrain.x_range_m[0] - pad_m, terrain.x_range_m[1] + pad_m
    z_lo, z_hi = terrain.z_range_m[0] - pad_m, terrain.z_range_m[1] + pad_m
    nx = int(math.ceil((x_hi - x_lo) / cell_m))
    nz = int(math.ceil((z_hi - z_lo) / cell_m))
    xs: FloatArray = (x_lo + cell_m * np.arange(nx + 1)).astype(np.float64)
    zs: FloatArray = (z_lo + cell_m * np.arange(nz + 1)).astype(np.float64)
    hu, hl = _smooth_heights(terrain, xs, zs)
    scale_m = float(np.max(np.abs(hu), where=np.isfinite(hu), initial=0.0))
    margin = curvature_margin_m(terrain, cell_m) + 1e-9 * (1.0 + scale_m)
    cmax = np.maximum(np.maximum(hu[:-1, :-1], hu[1:, :-1]), np.maximum(hu[:-1, 1:], hu[1:, 1:])) + margin
    cmin = np.minimum(np.minimum(hl[:-1, :-1], hl[1:, :-1]), np.minimum(hl[:-1, 1:], hl[1:, 1:])) - margin
    if terrain.dem is not None:
        # the DEM's own bilinear surface: exact per-cell extremes (no curvature margin needed), max with the peaks
        du, dl = terrain.dem.cell_bounds_m(xs, zs)
        tiny = 1e-9 * (1.0 + float(np.max(np.abs(du))))
        cmax = np.maximum(cmax, du + tiny)
        cmin = np.maximum(cmin, dl - tiny)
    _add_boxes(terrain, xs, zs, cmax, cmin)
    levels = [RasterLevel(cell_m, _pair_max(cmax), cmin)]
    c = cell_m
    while c < top_cell_m and min(cmax.shape) > 2:
        cmax = _block(cmax, np.maximum)
        cmin = _block(cmin, np.minimum)
        c *= 2.0
        levels.append(RasterLevel(c, _pair_max(cmax), cmin))
    return HeightRaster(float(x_lo), float(z_lo), tuple(levels), float(margin))
