"""The terrain map: a ground (the paper's base terrain R43, flat, or a DEM grid) with Gaussian peaks, cylinders and
boxes on top (reconstruction section 8, R43-R46; DEM ground: :mod:`planner.grid`, :mod:`planner.dem`).

Heights are metres above the paper frame's y = 0 plane, queried at horizontal positions (x_m, z_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planner.grid import HeightGrid

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class BaseTerrain:
    """Base terrain y1 (R43): A [sin(zeta + a) + b sin xi + c cos(d r) + e cos zeta + f sin(f r) + g cos zeta].

    xi = x / s, zeta = z / s, r = sqrt(xi^2 + zeta^2). ``g`` here is a shape coefficient, not gravity.
    """

    amplitude_m: float = 4.0
    scale_m: float = 120.0
    a: float = math.pi / 2
    b: float = 0.6
    c: float = 0.8
    d: float = 0.7
    e: float = 0.5
    f: float = 0.3
    g: float = 0.4

    def __post_init__(self) -> None:
        if self.scale_m <= 0:
            raise ValueError(f"terrain base scale_m={self.scale_m} must be > 0")


@dataclass(frozen=True, slots=True)
class GaussianPeak:
    """Peak h exp(-((x - x_c)/sx)^2 - ((z - z_c)/sz)^2) (R44)."""

    x_m: float
    z_m: float
    height_m: float
    sigma_x_m: float
    sigma_z_m: float

    def __post_init__(self) -> None:
        if self.sigma_x_m <= 0 or self.sigma_z_m <= 0:
            raise ValueError(f"peak at ({self.x_m}, {self.z_m}): sigma_x_m and sigma_z_m must be > 0")


@dataclass(frozen=True, slots=True)
class Cylinder:
    """Vertical cylinder of height h over the disc (x - x_c)^2 + (z - z_c)^2 <= R^2 (R45)."""

    x_m: float
    z_m: float
    radius_m: float
    height_m: float

    def __post_init__(self) -> None:
        if self.radius_m <= 0:
            raise ValueError(f"cylinder at ({self.x_m}, {self.z_m}): radius_m must be > 0")


@dataclass(frozen=True, slots=True)
class Box:
    """Axis-aligned block (a building) with its top at ``height_m`` over [x_min, x_max] x [z_min, z_max] (closed).

    Like a cylinder's, the height is the top's y [m above the frame's y = 0], not a height above the ground.
    """

    x_min_m: float
    x_max_m: float
    z_min_m: float
    z_max_m: float
    height_m: float

    def __post_init__(self) -> None:
        if not (self.x_min_m < self.x_max_m and self.z_min_m < self.z_max_m):
            raise ValueError(f"box x [{self.x_min_m}, {self.x_max_m}] z [{self.z_min_m}, {self.z_max_m}]: min < max")


@dataclass(frozen=True, slots=True)
class TerrainMap:
    """h(x, z) = max(ground, y2, y3, boxes) (R46) over the map box [x_min, x_max] x [z_min, z_max].

    The ground is the base terrain y1, the DEM grid ``dem`` (bilinear; then ``base`` must be None) or, with
    neither, flat at y = 0.
    """

    base: BaseTerrain | None = field(default_factory=BaseTerrain)
    peaks: tuple[GaussianPeak, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    peaks_combine: str = "max"  # "max" (R44 as used here) or "sum" (the classic form)
    x_range_m: tuple[float, float] = (0.0, 2000.0)
    z_range_m: tuple[float, float] = (0.0, 2000.0)
    boxes: tuple[Box, ...] = ()
    dem: HeightGrid | None = None
    #: constant columns built once, so that a query pays only its own arithmetic (a fleet's ground feed asks for a
    #: few points every guidance step): peak centres and sigmas (2, P) (x row, z row), peak heights (P,),
    #: cylinder centres (2, C), squared radii and tops (C,)
    _peak_c: FloatArray = field(init=False, repr=False, compare=False)
    _peak_s: FloatArray = field(init=False, repr=False, compare=False)
    _peak_h: FloatArray = field(init=False, repr=False, compare=False)
    _cyl_c: FloatArray = field(init=False, repr=False, compare=False)
    _cyl_r2: FloatArray = field(init=False, repr=False, compare=False)
    _cyl_top: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.dem is not None and self.base is not None:
            raise ValueError("a terrain has one ground: give base or dem, not both")
        if self.peaks_combine not in ("max", "sum"):
            raise ValueError(f"peaks_combine={self.peaks_combine!r} must be 'max' or 'sum'")
        if not (self.x_range_m[0] < self.x_range_m[1] and self.z_range_m[0] < self.z_range_m[1]):
            raise ValueError("terrain x_range_m and z_range_m must be increasing (min < max)")
        pk, cy = self.peaks, self.cylinders
        put = object.__setattr__
        put(self, "_peak_c", np.array([[p.x_m for p in pk], [p.z_m for p in pk]], dtype=float).reshape(2, -1))
        put(self, "_peak_s", np.array([[p.sigma_x_m for p in pk], [p.sigma_z_m for p in pk]], dtype=float)
            .reshape(2, -1))
        put(self, "_peak_h", np.array([p.height_m for p in pk], dtype=float))
        put(self, "_cyl_c", np.array([[c.x_m for c in cy], [c.z_m for c in cy]], dtype=float).reshape(2, -1))
        put(self, "_cyl_r2", np.array([c.radius_m**2 for c in cy], dtype=float))
        put(self, "_cyl_top", np.array([c.height_m for c in cy], dtype=float))

    def height_m(self, x_m: FloatArray | float, z_m: FloatArray | float) -> FloatArray:
        """Terrain height [m] at horizontal positions; any broadcastable shapes, vectorised.

        x and z go through the peaks and the cylinders as one stacked array (fewer numpy calls, which is what a
        few-point query costs); every element sees the same operations in the same order as written out per
        axis, so the values are bit for bit those of the per-axis form (tests/unit/test_terrain_lean.py keeps it).
        """
        x = np.asarray(x_m, dtype=float)
        z = np.asarray(z_m, dtype=float)
        if x.shape != z.shape:
            x, z = np.broadcast_arrays(x, z)
        if self.base is not None:
            b = self.base
            xi, ze = x / b.scale_m, z / b.scale_m
            r = np.sqrt(xi * xi + ze * ze)
            h = b.amplitude_m * (
                np.sin(ze + b.a)
                + b.b * np.sin(xi)
                + b.c * np.cos(b.d * r)
                + (b.e + b.g) * np.cos(ze)
                + b.f * np.sin(b.f * r)
            )
        elif self.dem is not None:
            h = self.dem.height_m(x, z)
        else:
            h = np.zeros(x.shape)
        if self.peaks or self.cylinders:
            xz = np.array((x, z))[..., None]  # (2, ..., 1)
            shape = (2,) + (1,) * x.ndim + (-1,)
        if self.peaks:
            d = (xz - self._peak_c.reshape(shape)) / self._peak_s.reshape(shape)  # (dx, dz) per peak
            d *= d
            g = self._peak_h * np.exp(-d[0] - d[1])
            y2 = np.maximum.reduce(g, axis=-1) if self.peaks_combine == "max" else g.sum(axis=-1)
            h = np.maximum(h, y2)
        if self.cylinders:
            d = xz - self._cyl_c.reshape(shape)
            d *= d
            top = np.where(d[0] + d[1] <= self._cyl_r2, self._cyl_top, -np.inf)  # the tops of the cylinders hit
            h = np.maximum(h, np.maximum.reduce(top, axis=-1))
        for bx in self.boxes:
            inside = (x >= bx.x_min_m) & (x <= bx.x_max_m) & (z >= bx.z_min_m) & (z <= bx.z_max_m)
            h = np.where(inside, np.maximum(h, bx.height_m), h)
        return h

    def clearance_m(self, p_m: FloatArray) -> FloatArray:
        """Height above terrain [m] of points p (..., 3) in the paper frame (x, y up, z)."""
        p = np.asarray(p_m, dtype=float)
        return p[..., 1] - self.height_m(p[..., 0], p[..., 2])


_DEFAULT_RIDGE_M = (
    (1201.5, 798.5),
    (1261.6, 738.4),
    (798.5, 1201.5),
    (703.0, 1297.0),
    (607.6, 1392.4),
    (512.1, 1487.9),
    (416.6, 1583.4),
    (321.2, 1678.8),
    (225.7, 1774.3),
    (130.3, 1869.7),
    (34.8, 1965.2),
    (-60.7, 2060.7),
)


def default_map() -> TerrainMap:
    """The reconstruction's default map (section 8): a ridge with a 90 m gap between two cylinders."""
    return TerrainMap(
        base=BaseTerrain(),
        peaks=tuple(GaussianPeak(x, z, 800.0, 110.0, 110.0) for x, z in _DEFAULT_RIDGE_M),
        cylinders=(Cylinder(1116.7, 883.3, 120.0, 600.0), Cylinder(883.3, 1116.7, 120.0, 600.0)),
    )


def flat_map() -> TerrainMap:
    """Flat ground at y = 0: no base terrain, no obstacles."""
    return TerrainMap(base=None)
