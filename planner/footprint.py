"""Formation footprint clearance of one planning leg (reconstruction 6.2, R32-R37).

The swept footprint S4 of a formation flying a straight leg from p0 with flight-path angle theta and heading psi,
inflated by the safety distance R, is described in leg coordinates (a along the horizontal heading, b to the right)
by the rectangle a in [X_B - R, X_F + R + l cos(theta)], b in [Z_L - R, Z_R + R] and its EXACT lower envelope

    y'(a) = Y_D - R + tan(theta) * clip(a - a_ref, 0, l cos(theta)),
    a_ref = X_F + R (theta >= 0) or X_B - R (theta < 0)                                    (R35)

(not the planar quad through the four S4 corners, which is optimistic when climbing). A leg is safe when
y0 + y'(a) > h(x, z) over the whole rectangle (R37).

:class:`FootprintChecker` answers this for batches of legs: cylinders exactly (disc-rectangle intersection, the
lower envelope is monotone in a), the smooth terrain through the conservative pyramid of :mod:`planner.raster`
with adaptive 2 x 2 box refinement. It never calls a leg safe that the analytic map violates (up to the raster's
rigorous margins); it may call a leg unsafe that clears the terrain by less than about one finest cell of
horizontal distance (times the local slope).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.raster import HeightRaster, build_raster
from planner.terrain import TerrainMap

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_SQRT1_2 = math.sqrt(0.5)


@dataclass(frozen=True, slots=True)
class FormationShape:
    """Slots of a formation in leader trajectory axes, leader included at the origin.

    offsets_m : (n, 3) [m] (x forward, y up, z right); the leader row (0, 0, 0) is added if absent.
    """

    offsets_m: FloatArray

    def __post_init__(self) -> None:
        o = np.atleast_2d(np.asarray(self.offsets_m, dtype=float))
        if o.ndim != 2 or o.shape[1] != 3 or not np.all(np.isfinite(o)):
            raise ValueError(f"formation offsets_m must be a finite (n, 3) array [m], got shape {o.shape}")
        if not np.any(np.all(o == 0.0, axis=1)):
            o = np.vstack([np.zeros((1, 3)), o])
        object.__setattr__(self, "offsets_m", o)

    @classmethod
    def of(cls, offsets_m: npt.ArrayLike) -> FormationShape:
        """Shape from follower offsets (leader added)."""
        return cls(np.asarray(offsets_m, dtype=float))

    @property
    def extent_m(self) -> float:
        """Largest slot distance from the leader [m]."""
        return float(np.max(np.linalg.norm(self.offsets_m, axis=1)))

    def extents(self, theta_rad: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(X_F, X_B, Z_L, Z_R, Y_D) of the heading-horizontal frame (R32-R33) for each theta, each (k,) [m].

        The extremes of the linear maps x cos - y sin and x sin + y cos over the slots are attained at vertices of
        the convex hull of the slots' (x, y), so only those are evaluated (2 for a level formation).
        """
        th = np.asarray(theta_rad, dtype=float)
        ct, st = np.cos(th), np.sin(th)
        xf = xb = yd = None
        for x, y in _xy_hull(self.offsets_m).tolist():  # a few vertices: elementwise max/min beat axis reductions
            xp = x * ct - y * st
            yp = x * st + y * ct
            if xf is None or xb is None or yd is None:
                xf, xb, yd = xp, xp.copy(), yp
            else:
                np.maximum(xf, xp, out=xf)
                np.minimum(xb, xp, out=xb)
                np.minimum(yd, yp, out=yd)
        assert xf is not None and xb is not None and yd is not None
        k = th.shape[0]
        z = self.offsets_m[:, 2]
        return xf, xb, np.full(k, z.min()), np.full(k, z.max()), yd


_HULLS: dict[bytes, FloatArray] = {}


def _xy_hull(offsets_m: FloatArray) -> FloatArray:
    """Vertices (m, 2) of the convex hull of the slots' (x, y) (Andrew's monotone chain), cached per shape."""
    key = offsets_m.tobytes()
    hull = _HULLS.get(key)
    if hull is None:
        pts = sorted({(float(a), float(b)) for a, b in offsets_m[:, 0:2]})
        if len(pts) <= 2:
            hull = np.array(pts)
        else:

            def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
                return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

            lower: list[tuple[float, float]] = []
            for q in pts:
                while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
                    lower.pop()
                lower.append(q)
            upper: list[tuple[float, float]] = []
            for q in reversed(pts):
                while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
                    upper.pop()
                upper.append(q)
            hull = np.array(lower[:-1] + upper[:-1])
        if len(_HULLS) > 64:
            _HULLS.clear()
        _HULLS[key] = hull
    return hull


@dataclass(frozen=True, slots=True)
class LegFootprint:
    """S4 of k legs in leg coordinates (R35). All arrays (k,) [m] or [rad]."""

    p0_m: FloatArray  # (k, 3)
    theta_rad: FloatArray
    psi_rad: FloatArray
    a_lo: FloatArray
    a_hi: FloatArray
    b_lo: FloatArray
    b_hi: FloatArray
    y_base: FloatArray  # y0 + Y_D - R
    a_ref: FloatArray
    run: FloatArray  # l cos(theta)
    tan_theta: FloatArray

    def lower_y_m(self, a: FloatArray, leg: npt.NDArray[np.intp] | slice | int = slice(None)) -> FloatArray:
        """Inertial height [m] of the lower envelope at along-track a for legs ``leg``."""
        return self.y_base[leg] + self.tan_theta[leg] * np.clip(a - self.a_ref[leg], 0.0, self.run[leg])

    def to_xz(
        self, a: FloatArray, b: FloatArray, leg: npt.NDArray[np.intp] | slice | int = slice(None)
    ) -> tuple[FloatArray, FloatArray]:
        """Horizontal inertial (x, z) of leg coordinates (R36)."""
        c, s = np.cos(self.psi_rad[leg]), np.sin(self.psi_rad[leg])
        return self.p0_m[leg, 0] + a * c + b * s, self.p0_m[leg, 2] - a * s + b * c


def leg_footprint(
    shape: FormationShape,
    p0_m: FloatArray,
    theta_rad: FloatArray,
    psi_rad: FloatArray,
    length_m: FloatArray,
    safety_distance_m: float,
) -> LegFootprint:
    """S4 (R32-R35) of k legs starting at p0_m (k, 3) with angles and lengths (k,)."""
    p0 = np.atleast_2d(np.asarray(p0_m, dtype=float))
    th = np.broadcast_to(np.asarray(theta_rad, dtype=float), (p0.shape[0],))
    ps = np.broadcast_to(np.asarray(psi_rad, dtype=float), (p0.shape[0],))
    ln = np.broadcast_to(np.asarray(length_m, dtype=float), (p0.shape[0],))
    xf, xb, zl, zr, yd = shape.extents(th)
    r = safety_distance_m
    run = ln * np.cos(th)
    return LegFootprint(
        p0_m=p0,
        theta_rad=th,
        psi_rad=ps,
        a_lo=xb - r,
        a_hi=xf + r + run,
        b_lo=zl - r,
        b_hi=zr + r,
        y_base=p0[:, 1] + yd - r,
        a_ref=np.where(th >= 0.0, xf + r, xb - r),
        run=run,
        tan_theta=np.tan(th),
    )


def bruteforce_margin_m(
    terrain: TerrainMap,
    shape: FormationShape,
    p0_m: FloatArray,
    theta_rad: float,
    psi_rad: float,
    length_m: float,
    safety_distance_m: float,
    spacing_m: float = 1.0,
) -> float:
    """min over a dense sample of S4 of (lower envelope - h) [m], analytic terrain; > 0 means clear (reference)."""
    fp = leg_footprint(
        shape,
        np.asarray(p0_m, dtype=float)[None, :],
        np.array([theta_rad]),
        np.array([psi_rad]),
        np.array([length_m]),
        safety_distance_m,
    )
    na = max(2, int(math.ceil((fp.a_hi[0] - fp.a_lo[0]) / spacing_m)) + 1)
    nb = max(2, int(math.ceil((fp.b_hi[0] - fp.b_lo[0]) / spacing_m)) + 1)
    a = np.linspace(fp.a_lo[0], fp.a_hi[0], na)
    b = np.linspace(fp.b_lo[0], fp.b_hi[0], nb)
    # include the kinks of the envelope so the sample sees its exact minimum shape
    a = np.unique(np.concatenate([a, np.clip([fp.a_ref[0], fp.a_ref[0] + fp.run[0]], fp.a_lo[0], fp.a_hi[0])]))
    aa, bb = np.meshgrid(a, b, indexing="ij")
    x, z = fp.to_xz(aa, bb, 0)
    y = fp.lower_y_m(aa, 0)
    return float(np.min(y - terrain.height_m(x, z)))


class FootprintChecker:
    """Batched, conservative footprint clearance test (R37) for the planner's hot path.

    Parameters
    ----------
    terrain : analytic map.
    safety_distance_m : R_safe [m].
    max_extent_m : largest formation slot distance from the leader [m] (sets the raster padding).
    raster_m : finest raster cell [m]; the test's pessimism is about this much horizontal distance.
    """

    def __init__(
        self, terrain: TerrainMap, safety_distance_m: float, max_extent_m: float, raster_m: float = 2.5
    ) -> None:
        if safety_distance_m < 0 or not math.isfinite(safety_distance_m):
            raise ValueError(f"safety_distance_m={safety_distance_m} must be finite and >= 0")
        self.terrain = terrain
        self.safety_distance_m = float(safety_distance_m)
        pad = max_extent_m + safety_distance_m + 2.0 * 160.0
        pad = raster_m * math.ceil(pad / raster_m)
        self.raster: HeightRaster = build_raster(terrain, float(raster_m), float(pad))
        cyl = terrain.cylinders
        self._cx = np.array([c.x_m for c in cyl])
        self._cz = np.array([c.z_m for c in cyl])
        self._cr = np.array([c.radius_m for c in cyl])
        self._ch = np.array([c.height_m for c in cyl])
        self.n_tests = 0
        # every box whose axis-aligned hull lies in [0, lim) (raster coordinates) indexes all levels in range
        lv = self.raster.levels
        self._x_lim = min([lv[0].lower.shape[0] * lv[0].cell_m] + [v.upper2.shape[0] * v.cell_m for v in lv])
        self._z_lim = min([lv[0].lower.shape[1] * lv[0].cell_m] + [v.upper2.shape[1] * v.cell_m for v in lv])
        #: pyramid levels skipped per refinement (boxes split into 2^k x 2^k children); the compiled test does 1,
        #: other values run the numpy test
        self.refine_levels = 1
        from planner.footprint_kernel import pack_raster  # numba loads with the first checker, not on import

        pack_raster(self.raster)  # the compiled test's view of the raster, built with it (cached per raster)

    # -- cylinders: exact --------------------------------------------------------------------------------------
    def _cylinders_safe(self, fp: LegFootprint) -> BoolArray:
        k = fp.p0_m.shape[0]
        if self._cx.size == 0:
            return np.ones(k, dtype=bool)
        c, s = np.cos(fp.psi_rad)[:, None], np.sin(fp.psi_rad)[:, None]
        dx = self._cx[None, :] - fp.p0_m[:, 0:1]
        dz = self._cz[None, :] - fp.p0_m[:, 2:3]
        ac = dx * c - dz * s
        bc = dx * s + dz * c
        db = np.maximum(np.maximum(fp.b_lo[:, None] - bc, bc - fp.b_hi[:, None]), 0.0)
        w2 = self._cr[None, :] ** 2 - db * db
        w = np.sqrt(np.maximum(w2, 0.0))
        lo = np.maximum(fp.a_lo[:, None], ac - w)
        hi = np.minimum(fp.a_hi[:, None], ac + w)
        hit = (w2 >= 0.0) & (lo <= hi)
        a_low = np.where(fp.tan_theta[:, None] >= 0.0, lo, hi)
        y_min = fp.y_base[:, None] + fp.tan_theta[:, None] * np.clip(a_low - fp.a_ref[:, None], 0.0, fp.run[:, None])
        out: BoolArray = ~np.any(hit & (y_min <= self._ch[None, :]), axis=1)
        return out

    # -- smooth terrain: raster pyramid with adaptive refinement -----------------------------------------------
    def _smooth_safe(self, fp: LegFootprint, legs: npt.NDArray[np.intp]) -> BoolArray:
        """Adaptive box test of legs ``legs`` against the smooth terrain (see the module docstring).

        Boxes carry their centre in raster coordinates (qx, qz, relative to the raster origin) and their along-track
        centre u relative to the envelope kink a_ref; per-leg constants are packed in one (n, 11) array and
        gathered once per level. Children of a box are its 2 x 2 (or 2^k x 2^k) quarters.
        """
        k = fp.p0_m.shape[0]
        safe = np.ones(k, dtype=bool)
        if legs.size == 0:
            return safe
        r = self.raster
        top = len(r.levels) - 1
        side = r.levels[top].cell_m * _SQRT1_2
        nl = legs.size
        length_a = fp.a_hi[legs] - fp.a_lo[legs]
        length_b = fp.b_hi[legs] - fp.b_lo[legs]
        na = np.maximum(1, np.ceil(length_a / side).astype(np.intp))
        nb = np.maximum(1, np.ceil(length_b / side).astype(np.intp))
        ha0 = length_a / (2 * na)
        hb0 = length_b / (2 * nb)
        cpsi, spsi = np.cos(fp.psi_rad[legs]), np.sin(fp.psi_rad[legs])
        tt = fp.tan_theta[legs]
        # per-leg constants; columns 0 and 4..10 scale with the box half sizes (halved on each refinement)
        par = np.empty((nl, 11))
        par[:, 0] = np.where(tt >= 0.0, ha0, -ha0)  # along-track offset of the box's lowest envelope point
        par[:, 1] = fp.run[legs]
        par[:, 2] = fp.y_base[legs]
        par[:, 3] = tt
        par[:, 4] = ha0 * np.abs(cpsi) + hb0 * np.abs(spsi)  # axis-aligned half extents of the box
        par[:, 5] = ha0 * np.abs(spsi) + hb0 * np.abs(cpsi)
        par[:, 6] = ha0
        par[:, 7] = ha0 * cpsi  # x, z of the box's half-size vectors along a and b
        par[:, 8] = -ha0 * spsi
        par[:, 9] = hb0 * spsi
        par[:, 10] = hb0 * cpsi
        counts = na * nb
        L = np.repeat(np.arange(nl), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        m = np.arange(L.size) - first
        nbr = nb[L]
        ia, ib = m // nbr, m % nbr
        ac = fp.a_lo[legs][L] + (2 * ia + 1) * ha0[L]
        bc = fp.b_lo[legs][L] + (2 * ib + 1) * hb0[L]
        u = ac - fp.a_ref[legs][L]
        qx = fp.p0_m[legs, 0][L] - r.x0_m + ac * cpsi[L] + bc * spsi[L]
        qz = fp.p0_m[legs, 2][L] - r.z0_m - ac * spsi[L] + bc * cpsi[L]
        step = self.refine_levels
        sub = 1 << step  # children per axis on refinement
        offs = (2.0 * np.arange(sub) - (sub - 1)) / sub  # child centre offsets in units of the parent half size
        off_a = np.repeat(offs, sub)
        off_b = np.tile(offs, sub)
        scale = np.ones(11)
        scale[[0, 4, 5, 6, 7, 8, 9, 10]] = 1.0 / sub
        lv0 = r.levels[0]
        low0 = lv0.lower.ravel()
        n0i, n0j = lv0.lower.shape
        inv0 = 1.0 / lv0.cell_m
        level = top
        leg_ok = np.ones(nl, dtype=bool)
        run_l, base_l, tt_l = par[:, 1].copy(), par[:, 2].copy(), par[:, 3].copy()
        # Index clipping is needed only when some top-level box reaches the raster's edge (children lie inside their
        # parents, so their axis-aligned hulls do too); inside, truncation toward zero is the floor.
        ex_t, ez_t = par[:, 4].take(L), par[:, 5].take(L)
        clip = not (
            float(np.min(qx - ex_t)) >= 0.0
            and float(np.min(qz - ez_t)) >= 0.0
            and float(np.max(qx + ex_t)) < self._x_lim
            and float(np.max(qz + ez_t)) < self._z_lim
        )
        while True:
            lv = r.levels[level]
            inv = 1.0 / lv.cell_m
            ni, nj = lv.upper2.shape
            run_b = run_l.take(L)
            base_b = base_l.take(L)
            tt_b = tt_l.take(L)
            x = u - par[:, 0].take(L)
            np.maximum(x, 0.0, out=x)
            np.minimum(x, run_b, out=x)
            x *= tt_b
            x += base_b
            i = qx - par[:, 4].take(L)
            i *= inv
            i = i.astype(np.intp)  # truncation = floor after clipping at 0
            j = qz - par[:, 5].take(L)
            j *= inv
            j = j.astype(np.intp)
            if clip:
                np.clip(i, 0, ni - 1, out=i)
                np.clip(j, 0, nj - 1, out=j)
            i *= nj
            i += j
            undecided = x <= lv.upper2.ravel().take(i)
            if not undecided.any():
                break
            if level == 0:
                leg_ok[L[undecided]] = False
                break
            # a certain violation at a box centre (finest lower bound there) ends the leg early
            x = np.maximum(u, 0.0)
            np.minimum(x, run_b, out=x)
            x *= tt_b
            x += base_b
            i = (qx * inv0).astype(np.intp)
            j = (qz * inv0).astype(np.intp)
            if clip:
                np.clip(i, 0, n0i - 1, out=i)
                np.clip(j, 0, n0j - 1, out=j)
            i *= n0j
            i += j
            certain = x <= low0.take(i)
            certain &= undecided
            if certain.any():
                leg_ok[L[certain]] = False
                undecided &= leg_ok.take(L)
            keep = np.flatnonzero(undecided)
            if keep.size == 0:
                break
            Lk = L.take(keep)
            L = np.repeat(Lk, sub * sub)
            Pk = par[Lk]
            u = (u.take(keep)[:, None] + Pk[:, 6:7] * off_a[None, :]).ravel()
            qx = (qx.take(keep)[:, None] + Pk[:, 7:8] * off_a[None, :] + Pk[:, 9:10] * off_b[None, :]).ravel()
            qz = (qz.take(keep)[:, None] + Pk[:, 8:9] * off_a[None, :] + Pk[:, 10:11] * off_b[None, :]).ravel()
            par *= scale
            level = max(0, level - step)
        safe[legs] = leg_ok
        return safe

    def shape_args(self, shape: FormationShape) -> tuple[FloatArray, FloatArray, float, float, float]:
        """The formation and safety distance as :func:`planner.footprint_kernel.leg_safe` takes them."""
        hull = _xy_hull(shape.offsets_m)
        z = shape.offsets_m[:, 2]
        hx = np.ascontiguousarray(hull[:, 0], dtype=np.float64)
        hy = np.ascontiguousarray(hull[:, 1], dtype=np.float64)
        return hx, hy, float(z.min()), float(z.max()), self.safety_distance_m

    def map_args(self) -> tuple[Any, ...]:
        """Cylinders and the packed raster as :func:`planner.footprint_kernel.leg_safe` takes them."""
        from planner.footprint_kernel import pack_raster

        pk = pack_raster(self.raster)
        return (
            self._cx, self._cz, self._cr, self._ch, pk.upper, pk.off, pk.ni, pk.nj, pk.cell_m, pk.lower0, pk.x0_m,
            pk.z0_m,
        )  # fmt: skip

    def safe(
        self,
        shape: FormationShape,
        p0_m: FloatArray,
        theta_rad: FloatArray,
        psi_rad: FloatArray,
        length_m: FloatArray | float,
    ) -> BoolArray:
        """(k,) True where the leg's S4 clears the terrain (R37). p0_m (k, 3); angles, lengths (k,) or scalar.

        Compiled (planner.footprint_kernel); :meth:`safe_numpy` is the same test in numpy (same verdicts).
        """
        if self.refine_levels != 1:
            return self.safe_numpy(shape, p0_m, theta_rad, psi_rad, length_m)
        p0 = np.ascontiguousarray(np.atleast_2d(np.asarray(p0_m, dtype=np.float64)))
        k = p0.shape[0]
        th = np.ascontiguousarray(np.broadcast_to(np.asarray(theta_rad, dtype=np.float64), (k,)))
        ps = np.ascontiguousarray(np.broadcast_to(np.asarray(psi_rad, dtype=np.float64), (k,)))
        ln = np.ascontiguousarray(np.broadcast_to(np.asarray(length_m, dtype=np.float64), (k,)))
        self.n_tests += k
        from planner.footprint_kernel import legs_safe

        out: BoolArray = legs_safe(p0, th, ps, ln, *self.shape_args(shape), *self.map_args())
        return out

    def safe_numpy(
        self,
        shape: FormationShape,
        p0_m: FloatArray,
        theta_rad: FloatArray,
        psi_rad: FloatArray,
        length_m: FloatArray | float,
    ) -> BoolArray:
        """:meth:`safe` in numpy, batched level by level (the reference the compiled test is checked against)."""
        fp = leg_footprint(shape, p0_m, theta_rad, psi_rad, np.asarray(length_m, dtype=float), self.safety_distance_m)
        self.n_tests += fp.p0_m.shape[0]
        ok = self._cylinders_safe(fp)
        idx = np.flatnonzero(ok)
        sm = self._smooth_safe(fp, idx)
        return ok & sm
