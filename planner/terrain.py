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

    def __post_init__(self) -> None:
        if self.dem is not None and self.base is not None:
            raise ValueError("a terrain has one ground: give base or dem, not both")
        if self.peaks_combine not in ("max", "sum"):
            raise ValueError(f"peaks_combine={self.peaks_combine!r} must be 'max' or 'sum'")
        if not (self.x_range_m[0] < self.x_range_m[1] and self.z_range_m[0] < self.z_range_m[1]):
            raise ValueError("terrain x_range_m and z_range_m must be increasing (min < max)")

    def height_m(self, x_m: FloatArray | float, z_m: FloatArray | float) -> FloatArray:
        """Terrain height [m] at horizontal positions; any broadcastable shapes, vectorised."""
        x = np.asarray(x_m, dtype=float)
        z = np.asarray(z_m, dtype=float)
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
        if self.peaks:
            px = np.array([p.x_m for p in self.peaks])
            pz = np.array([p.z_m for p in self.peaks])
            ph = np.array([p.height_m for p in self.peaks])
            sx = np.array([p.sigma_x_m for p in self.peaks])
            sz = np.array([p.sigma_z_m for p in self.peaks])
            dx = (x[..., None] - px) / sx
            dz = (z[..., None] - pz) / sz
            g = ph * np.exp(-(dx * dx) - dz * dz)
            y2 = g.max(axis=-1) if self.peaks_combine == "max" else g.sum(axis=-1)
            h = np.maximum(h, y2)
        for c in self.cylinders:
            inside = (x - c.x_m) ** 2 + (z - c.z_m) ** 2 <= c.radius_m**2
            h = np.where(inside, np.maximum(h, c.height_m), h)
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
