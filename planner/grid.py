"""Terrain as data: heights on a regular grid of the scenario frame, bilinear between the nodes.

A :class:`HeightGrid` is the surface a DEM defines once it is placed in the scenario frame (see
:mod:`planner.dem`): node (i, j) at x = x0 + i dx (north), z = z0 + j dz (east), height ``heights_m[i, j]``
[m above the frame's y = 0]; between nodes the surface is the bilinear interpolant, outside the grid the edge
values continue (clamped coordinates). The planner's conservative raster needs the exact maximum and minimum of
that surface over arbitrary axis-aligned cells: :meth:`HeightGrid.cell_bounds_m` gives them (a bilinear function
restricted to a rectangle takes its extremes at the rectangle's corners, so evaluating it on the union of the
query lines and the grid lines and reducing is exact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class HeightGrid:
    """Bilinear height surface on a regular (x north, z east) grid; compared and hashed by identity.

    Attributes
    ----------
    x0_m, z0_m : position of node (0, 0) [m] (its south-west corner node).
    dx_m, dz_m : node spacing north and east [m] (> 0).
    heights_m : (nx, nz) heights [m] above the scenario frame's y = 0, finite, nx and nz >= 2; read-only.
    source : one line saying where the heights came from (file names, crop, datum), for messages and exports.
    """

    x0_m: float
    z0_m: float
    dx_m: float
    dz_m: float
    heights_m: FloatArray = field(repr=False)
    source: str = ""

    def __post_init__(self) -> None:
        h = np.ascontiguousarray(self.heights_m, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"height grid shape {h.shape} must be 2-D with at least 2 x 2 nodes")
        if not (self.dx_m > 0 and self.dz_m > 0 and math.isfinite(self.dx_m) and math.isfinite(self.dz_m)):
            raise ValueError(f"height grid spacing ({self.dx_m}, {self.dz_m}) m must be finite and > 0")
        if not np.all(np.isfinite(h)):
            raise ValueError("height grid holds NaN or infinite heights (voids must be filled or refused first)")
        if h is self.heights_m:
            h = h.copy()
        h.setflags(write=False)
        object.__setattr__(self, "heights_m", h)

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, nz) node counts."""
        return (int(self.heights_m.shape[0]), int(self.heights_m.shape[1]))

    @property
    def x_extent_m(self) -> tuple[float, float]:
        """First and last node x [m] (south and north edge)."""
        return (self.x0_m, self.x0_m + self.dx_m * (self.shape[0] - 1))

    @property
    def z_extent_m(self) -> tuple[float, float]:
        """First and last node z [m] (west and east edge)."""
        return (self.z0_m, self.z0_m + self.dz_m * (self.shape[1] - 1))

    def height_m(self, x_m: FloatArray | float, z_m: FloatArray | float) -> FloatArray:
        """Bilinear height [m] at horizontal positions (any broadcastable shapes; clamped outside the grid)."""
        x = np.asarray(x_m, dtype=np.float64)
        z = np.asarray(z_m, dtype=np.float64)
        if x.shape != z.shape:
            x, z = np.broadcast_arrays(x, z)
        shape = x.shape
        if x.ndim == 0:
            x, z = x.reshape(1), z.reshape(1)
        nx, nz = self.shape
        fx = (x - self.x0_m) * (1.0 / self.dx_m)
        fz = (z - self.z0_m) * (1.0 / self.dz_m)
        np.clip(fx, 0.0, nx - 1.0, out=fx)
        np.clip(fz, 0.0, nz - 1.0, out=fz)
        i = fx.astype(np.intp)
        j = fz.astype(np.intp)
        np.minimum(i, nx - 2, out=i)
        np.minimum(j, nz - 2, out=j)
        fx -= i
        fz -= j
        k = i * nz
        k += j
        flat = self.heights_m.reshape(-1)
        h00 = flat.take(k)
        h01 = flat.take(k + 1)
        k += nz
        h10 = flat.take(k)
        h11 = flat.take(k + 1)
        # (1-tx)(1-tz) h00 + (1-tx) tz h01 + tx (1-tz) h10 + tx tz h11, factored
        a = h01 - h00
        a *= fz
        a += h00
        b = h11 - h10
        b *= fz
        b += h10
        b -= a
        b *= fx
        b += a
        return b.reshape(shape)

    def _weights(self, q: FloatArray, q0: float, dq: float, n: int) -> tuple[npt.NDArray[np.intp], FloatArray]:
        f = np.clip((q - q0) * (1.0 / dq), 0.0, n - 1.0)
        i = np.minimum(f.astype(np.intp), n - 2)
        return i, f - i

    def height_on_grid_m(self, xs_m: FloatArray, zs_m: FloatArray) -> FloatArray:
        """The surface on the grid xs x zs, (len(xs), len(zs)) [m]; the values of :meth:`height_m`.

        Separable (interpolate along z at the DEM rows, then along x): a large grid costs two 2-tap passes.
        """
        nx, nz = self.shape
        i, tx = self._weights(np.asarray(xs_m, dtype=np.float64), self.x0_m, self.dx_m, nx)
        j, tz = self._weights(np.asarray(zs_m, dtype=np.float64), self.z0_m, self.dz_m, nz)
        rows = np.unique(np.concatenate([i, i + 1]))  # only the DEM rows the query touches
        hz = self.heights_m[rows][:, j]
        hz += (self.heights_m[rows][:, j + 1] - hz) * tz
        k = np.searchsorted(rows, i)
        a = hz[k]
        b = hz[k + 1]
        b -= a
        b *= tx[:, None]
        b += a
        return b

    def cell_bounds_m(self, xs_m: FloatArray, zs_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Exact max and min of the surface over the cells [xs[i], xs[i+1]] x [zs[j], zs[j+1]].

        ``xs_m`` (n + 1,) and ``zs_m`` (m + 1,) are strictly increasing cell edges; returns (upper, lower), each
        (n, m) [m]. The surface is bilinear on every piece cut by the query and grid lines, so its extremes over a
        cell are among the surface values at those lines' crossings inside the cell (closed).
        """
        xs = np.asarray(xs_m, dtype=np.float64)
        zs = np.asarray(zs_m, dtype=np.float64)
        if xs.ndim != 1 or zs.ndim != 1 or xs.size < 2 or zs.size < 2:
            raise ValueError("cell edges must be 1-D arrays of at least 2 values")
        if np.any(np.diff(xs) <= 0) or np.any(np.diff(zs) <= 0):
            raise ValueError("cell edges must be strictly increasing")
        nx, nz = self.shape
        gx = self.x0_m + self.dx_m * np.arange(nx)
        gz = self.z0_m + self.dz_m * np.arange(nz)
        uz = np.union1d(zs, gz[(gz > zs[0]) & (gz < zs[-1])])
        jz = np.searchsorted(uz, zs)
        upper = np.empty((xs.size - 1, zs.size - 1))
        lower = np.empty_like(upper)
        step = max(1, (1 << 21) // uz.size)  # cells of x per block: ~2 M surface values (16 MB) at a time
        for c0 in range(0, xs.size - 1, step):
            c1 = min(xs.size - 1, c0 + step)
            xb = xs[c0 : c1 + 1]
            ux = np.union1d(xb, gx[(gx > xb[0]) & (gx < xb[-1])])
            h = self.height_on_grid_m(ux, uz)
            ix = np.searchsorted(ux, xb)
            for op, dst in ((np.maximum, upper), (np.minimum, lower)):
                r = op(op.reduceat(h, ix[:-1], axis=0), h[ix[1:]])
                dst[c0:c1] = op(op.reduceat(r, jz[:-1], axis=1), r[:, jz[1:]])
        return upper, lower
