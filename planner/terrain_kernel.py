"""Terrain heights compiled with numba: :meth:`planner.terrain.TerrainMap.height_m` one point at a time.

For loops that query the terrain point by point inside compiled code (the datalink's line of sight in the
compiled point-mass loop). Every ground kind and obstacle of :class:`~planner.terrain.TerrainMap` is handled: the
base terrain (R43), a DEM grid (bilinear, clamped), Gaussian peaks (max or sum, the sum in numpy's pairwise order),
cylinders and boxes, with numpy's operations in numpy's order; the values agree with numpy's to the last bits of
its ``exp``/``sin``/``cos`` (a few ulp; tests/unit/test_terrain_kernel.py). :func:`upper_bound_m` bounds the
terrain over a box from above, so that a segment clearly above it needs no samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from planner.terrain import TerrainMap

FloatArray = npt.NDArray[np.float64]

# fields of the packed parameters (PackedTerrain.prm)
T_GROUND, T_A, T_S, T_PA, T_B, T_C, T_D, T_EG, T_F, T_SUM, T_X0, T_Z0, T_IDX, T_IDZ, T_BASE_UB = range(15)
N_TPRM = 15
#: ground kinds (prm[T_GROUND])
GROUND_FLAT, GROUND_BASE, GROUND_DEM = 0.0, 1.0, 2.0
#: a DEM box bound scans at most this many nodes (else no bound: the caller samples)
_MAX_BOUND_NODES = 256
#: a peak this many squared sigmas from a box is bounded by height x exp(-_FAR) over it (no exp to take)
_FAR = 36.0
_EXP_FAR = math.exp(-_FAR)


@dataclass(frozen=True, slots=True)
class PackedTerrain:
    """A TerrainMap as arrays for the kernels: ``prm`` (N_TPRM,) scalars (T_* fields), ``peaks`` (P, 5) rows
    (x, z, sigma_x, sigma_z, height), ``cylinders`` (C, 4) (x, z, radius^2, top), ``boxes`` (B, 5)
    (x_min, x_max, z_min, z_max, top), ``dem`` (nx, nz) heights ((2, 2) zeros without a DEM).
    """

    prm: FloatArray
    peaks: FloatArray
    cylinders: FloatArray
    boxes: FloatArray
    dem: FloatArray

    def __post_init__(self) -> None:
        if self.prm.shape != (N_TPRM,):
            raise ValueError(f"PackedTerrain.prm: shape {self.prm.shape}, expected ({N_TPRM},)")
        for name, cols in (("peaks", 5), ("cylinders", 4), ("boxes", 5)):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[1] != cols:
                raise ValueError(f"PackedTerrain.{name}: shape {a.shape}, expected (n, {cols})")
        if self.dem.ndim != 2 or min(self.dem.shape) < 2:
            raise ValueError(f"PackedTerrain.dem: shape {self.dem.shape}, expected (nx >= 2, nz >= 2)")

    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(prm, peaks, cylinders, boxes, dem): the kernels' arguments in their order."""
        return self.prm, self.peaks, self.cylinders, self.boxes, self.dem


def pack_terrain(terrain: TerrainMap) -> PackedTerrain:
    """The kernels' view of ``terrain`` (the same constants numpy's height_m computes with)."""
    prm = np.zeros(N_TPRM)
    dem = np.zeros((2, 2))
    if terrain.base is not None:
        b = terrain.base
        prm[T_GROUND] = GROUND_BASE
        prm[T_A], prm[T_S], prm[T_PA], prm[T_B], prm[T_C], prm[T_D] = b.amplitude_m, b.scale_m, b.a, b.b, b.c, b.d
        prm[T_EG], prm[T_F] = b.e + b.g, b.f
        prm[T_BASE_UB] = abs(b.amplitude_m) * (1.0 + abs(b.b) + abs(b.c) + abs(b.e + b.g) + abs(b.f))
    elif terrain.dem is not None:
        grid = terrain.dem
        prm[T_GROUND] = GROUND_DEM
        prm[T_X0], prm[T_Z0], prm[T_IDX], prm[T_IDZ] = grid.x0_m, grid.z0_m, 1.0 / grid.dx_m, 1.0 / grid.dz_m
        dem = np.ascontiguousarray(grid.heights_m, dtype=np.float64)
    prm[T_SUM] = 1.0 if terrain.peaks_combine == "sum" else 0.0
    peaks = np.array([[p.x_m, p.z_m, p.sigma_x_m, p.sigma_z_m, p.height_m] for p in terrain.peaks],
                     dtype=np.float64).reshape(-1, 5)
    cyl = np.array([[c.x_m, c.z_m, c.radius_m**2, c.height_m] for c in terrain.cylinders],
                   dtype=np.float64).reshape(-1, 4)
    boxes = np.array([[bx.x_min_m, bx.x_max_m, bx.z_min_m, bx.z_max_m, bx.height_m] for bx in terrain.boxes],
                     dtype=np.float64).reshape(-1, 5)
    return PackedTerrain(prm, peaks, cyl, boxes, dem)


@njit(cache=True)
def _block_sum(a: FloatArray, lo: int, n: int) -> float:  # pragma: no cover
    """numpy's pairwise summation of a block a[lo:lo + n], n <= 128 (numpy/_core/src/umath/loops_utils.h)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a: FloatArray, n: int) -> float:  # pragma: no cover
    """numpy's pairwise sum of a[:n], the same order: blocks of <= 128 split in halves (multiples of 8) above.

    Without recursion (numba's cache cannot reload recursive functions): an explicit stack of (lo, n, left sum).
    """
    if n <= 128:
        return _block_sum(a, 0, n)
    st_lo = np.empty(64, dtype=np.int64)
    st_n = np.empty(64, dtype=np.int64)
    st_left = np.empty(64)
    st_stage = np.zeros(64, dtype=np.int64)  # 0: left half to do, 1: right half to do
    top = 0
    st_lo[0], st_n[0], st_stage[0] = 0, n, 0
    val = 0.0
    while True:
        lo_t, n_t = st_lo[top], st_n[top]
        n2 = n_t // 2
        n2 -= n2 % 8
        if st_stage[top] == 0:
            c_lo, c_n = lo_t, n2
        else:
            c_lo, c_n = lo_t + n2, n_t - n2
        if c_n > 128:  # descend
            top += 1
            st_lo[top], st_n[top], st_stage[top] = c_lo, c_n, 0
            continue
        val = _block_sum(a, c_lo, c_n)
        while True:  # hand the value up
            if st_stage[top] == 0:
                st_left[top] = val
                st_stage[top] = 1
                break
            val = st_left[top] + val
            if top == 0:
                return val
            top -= 1
        continue


@njit(cache=True)
def height_at(
    x: float, z: float, prm: FloatArray, peaks: FloatArray, cyl: FloatArray, boxes: FloatArray, dem: FloatArray,
    work: FloatArray,
) -> float:  # pragma: no cover
    """Terrain height [m] at (x, z), as TerrainMap.height_m computes it; ``work`` (>= P,) scratch for a peak sum."""
    kind = prm[T_GROUND]
    if kind == GROUND_BASE:
        s = prm[T_S]
        xi, ze = x / s, z / s
        r = math.sqrt(xi * xi + ze * ze)
        h = prm[T_A] * (
            math.sin(ze + prm[T_PA])
            + prm[T_B] * math.sin(xi)
            + prm[T_C] * math.cos(prm[T_D] * r)
            + prm[T_EG] * math.cos(ze)
            + prm[T_F] * math.sin(prm[T_F] * r)
        )
    elif kind == GROUND_DEM:
        nx, nz = dem.shape
        fx = min(max((x - prm[T_X0]) * prm[T_IDX], 0.0), nx - 1.0)
        fz = min(max((z - prm[T_Z0]) * prm[T_IDZ], 0.0), nz - 1.0)
        if not (math.isfinite(fx) and math.isfinite(fz)):  # a diverged state: no index out of the grid
            return math.nan
        i = min(int(fx), nx - 2)
        j = min(int(fz), nz - 2)
        fx -= i
        fz -= j
        h00, h01, h10, h11 = dem[i, j], dem[i, j + 1], dem[i + 1, j], dem[i + 1, j + 1]
        a = (h01 - h00) * fz + h00
        b = (h11 - h10) * fz + h10
        h = (b - a) * fx + a
    else:
        h = 0.0
    n_pk = peaks.shape[0]
    if n_pk:
        y2 = -math.inf
        for p in range(n_pk):
            dx = (x - peaks[p, 0]) / peaks[p, 2]
            dz = (z - peaks[p, 1]) / peaks[p, 3]
            dx *= dx
            dz *= dz
            g = peaks[p, 4] * math.exp(-dx - dz)
            work[p] = g
            if g > y2:
                y2 = g
        if prm[T_SUM] != 0.0:
            y2 = _pairwise_sum(work, n_pk)
        h = max(h, y2)
    n_cy = cyl.shape[0]
    if n_cy:
        top = -math.inf
        for c in range(n_cy):
            dx, dz = x - cyl[c, 0], z - cyl[c, 1]
            if dx * dx + dz * dz <= cyl[c, 2] and cyl[c, 3] > top:
                top = cyl[c, 3]
        h = max(h, top)
    for b in range(boxes.shape[0]):
        if boxes[b, 0] <= x <= boxes[b, 1] and boxes[b, 2] <= z <= boxes[b, 3]:
            h = max(h, boxes[b, 4])
    return h


@njit(cache=True)
def _gap(q: float, lo: float, hi: float) -> float:  # pragma: no cover
    """Distance from q to the interval [lo, hi] (0 inside)."""
    if q < lo:
        return lo - q
    if q > hi:
        return q - hi
    return 0.0


@njit(cache=True)
def upper_bound_m(
    x_lo: float, x_hi: float, z_lo: float, z_hi: float, prm: FloatArray, peaks: FloatArray, cyl: FloatArray,
    boxes: FloatArray, dem: FloatArray,
) -> float:  # pragma: no cover
    """An upper bound [m] of the terrain over the box [x_lo, x_hi] x [z_lo, z_hi] (inf: none cheaply found).

    Base terrain: its global bound |A| (1 + |b| + |c| + |e + g| + |f|); DEM: the largest node of the cells the box
    touches (a bilinear cell lies below its largest corner); a peak: its height at the box point nearest its
    centre (0 for a negative peak), max or summed; a cylinder or a box touching the box: its top.
    """
    kind = prm[T_GROUND]
    if kind == GROUND_BASE:
        ub = prm[T_BASE_UB]
    elif kind == GROUND_DEM:
        nx, nz = dem.shape
        if not (math.isfinite(x_lo) and math.isfinite(x_hi) and math.isfinite(z_lo) and math.isfinite(z_hi)):
            return math.inf
        i0 = min(int(min(max((x_lo - prm[T_X0]) * prm[T_IDX], 0.0), nx - 1.0)), nx - 2)
        i1 = min(int(min(max((x_hi - prm[T_X0]) * prm[T_IDX], 0.0), nx - 1.0)) + 1, nx - 1)
        j0 = min(int(min(max((z_lo - prm[T_Z0]) * prm[T_IDZ], 0.0), nz - 1.0)), nz - 2)
        j1 = min(int(min(max((z_hi - prm[T_Z0]) * prm[T_IDZ], 0.0), nz - 1.0)) + 1, nz - 1)
        if (i1 - i0 + 1) * (j1 - j0 + 1) > _MAX_BOUND_NODES:
            return math.inf
        ub = -math.inf
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                ub = max(ub, dem[i, j])
    else:
        ub = 0.0
    n_pk = peaks.shape[0]
    if n_pk:
        y2 = 0.0
        for p in range(n_pk):
            hp = peaks[p, 4]
            if hp <= 0.0:
                continue
            dx = _gap(peaks[p, 0], x_lo, x_hi) / peaks[p, 2]
            dz = _gap(peaks[p, 1], z_lo, z_hi) / peaks[p, 3]
            e = dx * dx + dz * dz
            g = hp * (math.exp(-e) if e < _FAR else _EXP_FAR)  # a far peak: bounded without its exp
            y2 = y2 + g if prm[T_SUM] != 0.0 else max(y2, g)
        ub = max(ub, y2)
    for c in range(cyl.shape[0]):
        dx, dz = _gap(cyl[c, 0], x_lo, x_hi), _gap(cyl[c, 1], z_lo, z_hi)
        if dx * dx + dz * dz <= cyl[c, 2] * (1.0 + 1e-9) + 1e-9:
            ub = max(ub, cyl[c, 3])
    for b in range(boxes.shape[0]):
        if boxes[b, 0] <= x_hi and boxes[b, 1] >= x_lo and boxes[b, 2] <= z_hi and boxes[b, 3] >= z_lo:
            ub = max(ub, boxes[b, 4])
    return ub


@njit(cache=True)
def heights_at(
    x: FloatArray, z: FloatArray, prm: FloatArray, peaks: FloatArray, cyl: FloatArray, boxes: FloatArray,
    dem: FloatArray,
) -> FloatArray:  # pragma: no cover
    """:func:`height_at` at every point of the 1-D arrays x, z [m]."""
    out = np.empty(x.shape[0])
    work = np.empty(max(1, peaks.shape[0]))
    for i in range(x.shape[0]):
        out[i] = height_at(x[i], z[i], prm, peaks, cyl, boxes, dem, work)
    return out


class CompiledHeight:
    """``TerrainMap.height_m`` for a few points at a time on the compiled kernel (within a few ulp of numpy's).

    For callers that query a handful of points many times (the 6-DOF model's ground under each aircraft, every
    guidance step), where numpy's per-call overhead is the whole cost: the terrain packed once, one compiled call.
    """

    __slots__ = ("_args",)

    def __init__(self, terrain: TerrainMap) -> None:
        self._args = pack_terrain(terrain).arrays()

    def __call__(self, x_m: FloatArray, z_m: FloatArray) -> FloatArray:
        """Heights [m] at the points (x_m, z_m) (any shape, the same for both), shaped like them."""
        x = np.ascontiguousarray(x_m, dtype=np.float64).reshape(-1)
        z = np.ascontiguousarray(z_m, dtype=np.float64).reshape(-1)
        if x.shape != z.shape:
            raise ValueError(f"CompiledHeight: x and z of {x.shape[0]} and {z.shape[0]} points")
        return heights_at(x, z, *self._args).reshape(np.shape(x_m))


__all__ = ["CompiledHeight", "PackedTerrain", "height_at", "heights_at", "pack_terrain", "upper_bound_m"]
