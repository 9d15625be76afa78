"""The footprint clearance test of one leg compiled with numba (the search's hot path, R37).

Same verdicts as :class:`planner.footprint.FootprintChecker`'s numpy test (same arithmetic, in the same order):
cylinders exactly, the smooth terrain through the raster pyramid with 2 x 2 refinement. Per leg it stops at the
first violation and refines one box at a time (depth first), so it allocates nothing; the numpy test refines whole
batches level by level. :func:`pack_raster` flattens a :class:`planner.raster.HeightRaster` for it once per raster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from planner.raster import HeightRaster

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_SQRT1_2 = math.sqrt(0.5)


@dataclass(frozen=True, slots=True)
class PackedRaster:
    """A HeightRaster flattened for the kernel: level k's upper2 at upper[off[k]:off[k] + ni[k] * nj[k]]."""

    upper: FloatArray
    off: IntArray
    ni: IntArray
    nj: IntArray
    cell_m: FloatArray
    lower0: FloatArray  # (n0i, n0j), level 0 lower bounds
    x0_m: float
    z0_m: float


_PACKED: dict[int, tuple[HeightRaster, PackedRaster]] = {}


def pack_raster(raster: HeightRaster) -> PackedRaster:
    """The kernel's view of ``raster`` (cached per raster object, like the raster itself is per map)."""
    hit = _PACKED.get(id(raster))
    if hit is not None and hit[0] is raster:
        return hit[1]
    ups = [np.ascontiguousarray(lv.upper2).ravel() for lv in raster.levels]
    off = np.cumsum([0] + [u.size for u in ups[:-1]]).astype(np.int64)
    packed = PackedRaster(
        upper=np.concatenate(ups),
        off=off,
        ni=np.array([lv.upper2.shape[0] for lv in raster.levels], dtype=np.int64),
        nj=np.array([lv.upper2.shape[1] for lv in raster.levels], dtype=np.int64),
        cell_m=np.array([lv.cell_m for lv in raster.levels], dtype=np.float64),
        lower0=np.ascontiguousarray(raster.levels[0].lower, dtype=np.float64),
        x0_m=float(raster.x0_m),
        z0_m=float(raster.z0_m),
    )
    if len(_PACKED) >= 8:
        _PACKED.clear()
    _PACKED[id(raster)] = (raster, packed)
    return packed


@njit(cache=True)
def new_stack(n_levels: int) -> FloatArray:
    """Scratch space of :func:`leg_safe`: 5 rows, flat; depth first, a refinement replaces one box by 4 (3 more per
    level).
    """
    return np.empty(5 * (3 * n_levels + 4))


@njit(cache=True)
def _clip_index(i: int, n: int) -> int:
    if i < 0:
        return 0
    if i > n - 1:
        return n - 1
    return i


_CLEAR, _VIOLATION, _UNDECIDED = 0, 1, 2


@njit(cache=True, inline="always")
def _judge(
    u: float,
    qx: float,
    qz: float,
    d: int,
    top: int,
    p0a: float,
    p4: float,
    p5: float,
    run: float,
    tt: float,
    y_base: float,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
) -> tuple[int, float]:
    """Judge the box centred at (u, qx, qz), d levels below the top: (code, upper bound - envelope minimum)."""
    level = max(0, top - d)
    scale = 1.0
    for _ in range(d):
        scale *= 0.5
    inv = 1.0 / cell_m[level]
    x = min(max(u - p0a * scale, 0.0), run) * tt + y_base
    i = _clip_index(int((qx - p4 * scale) * inv), ni[level])
    j = _clip_index(int((qz - p5 * scale) * inv), nj[level])
    ub = upper[off[level] + i * nj[level] + j]
    if not (x <= ub):
        return _CLEAR, 0.0
    if level == 0:
        return _VIOLATION, 0.0  # undecided at the finest level
    xc = min(max(u, 0.0), run) * tt + y_base
    i = _clip_index(int(qx * (1.0 / cell_m[0])), lower0.shape[0])
    j = _clip_index(int(qz * (1.0 / cell_m[0])), lower0.shape[1])
    if xc <= lower0[i, j]:
        return _VIOLATION, 0.0  # certain violation at the box centre
    return _UNDECIDED, ub - x


@njit(cache=True, inline="always")  # a wrapper: its callers call leg_safe_trig directly
def leg_safe(
    p0x: float,
    p0y: float,
    p0z: float,
    th: float,
    ps: float,
    ln: float,
    hull_x: FloatArray,
    hull_y: FloatArray,
    z_min: float,
    z_max: float,
    r_safe: float,
    cyl_x: FloatArray,
    cyl_z: FloatArray,
    cyl_r: FloatArray,
    cyl_h: FloatArray,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
    x0_m: float,
    z0_m: float,
    stack: FloatArray,
) -> bool:
    """True when the leg's swept footprint S4 (R32-R35) clears the terrain (R37); see FootprintChecker.

    ``stack`` is scratch space (see :func:`new_stack`).
    """
    return leg_safe_trig(
        p0x, p0y, p0z, th, math.cos(th), math.sin(th), math.tan(th), math.cos(ps), math.sin(ps), ln, hull_x, hull_y,
        z_min, z_max, r_safe, cyl_x, cyl_z, cyl_r, cyl_h, upper, off, ni, nj, cell_m, lower0, x0_m, z0_m, stack,
    )  # fmt: skip


@njit(cache=True)
def leg_safe_trig(
    p0x: float,
    p0y: float,
    p0z: float,
    th: float,
    ct: float,
    st: float,
    tt: float,
    cpsi: float,
    spsi: float,
    ln: float,
    hull_x: FloatArray,
    hull_y: FloatArray,
    z_min: float,
    z_max: float,
    r_safe: float,
    cyl_x: FloatArray,
    cyl_z: FloatArray,
    cyl_r: FloatArray,
    cyl_h: FloatArray,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
    x0_m: float,
    z0_m: float,
    stack: FloatArray,
) -> bool:
    """:func:`leg_safe` given cos, sin, tan of theta and cos, sin of psi (the search computes them once per leg,
    when it makes the node, and shares them across a fan).
    """
    # extents of the heading-horizontal frame (FormationShape.extents) and the leg footprint (leg_footprint)
    xf = 0.0
    xb = 0.0
    yd = 0.0
    for q in range(hull_x.size):
        xp = hull_x[q] * ct - hull_y[q] * st
        yp = hull_x[q] * st + hull_y[q] * ct
        if q == 0:
            xf = xp
            xb = xp
            yd = yp
        else:
            xf = max(xf, xp)
            xb = min(xb, xp)
            yd = min(yd, yp)
    run = ln * ct
    a_lo = xb - r_safe
    a_hi = xf + r_safe + run
    b_lo = z_min - r_safe
    b_hi = z_max + r_safe
    y_base = p0y + yd - r_safe
    a_ref = xf + r_safe if th >= 0.0 else xb - r_safe

    # cylinders: exact disc-rectangle intersection, envelope minimum at one end of the along-track interval
    for q in range(cyl_x.size):
        dx = cyl_x[q] - p0x
        dz = cyl_z[q] - p0z
        ac = dx * cpsi - dz * spsi
        bc = dx * spsi + dz * cpsi
        db = max(max(b_lo - bc, bc - b_hi), 0.0)
        w2 = cyl_r[q] * cyl_r[q] - db * db
        w = math.sqrt(max(w2, 0.0))
        lo = max(a_lo, ac - w)
        hi = min(a_hi, ac + w)
        if w2 >= 0.0 and lo <= hi:
            a_low = lo if tt >= 0.0 else hi
            y_min = y_base + tt * min(max(a_low - a_ref, 0.0), run)
            if y_min <= cyl_h[q]:
                return False

    # smooth terrain: top-level boxes of <= cell/sqrt(2), each refined depth first while undecided
    top = cell_m.size - 1
    side = cell_m[top] * _SQRT1_2
    length_a = a_hi - a_lo
    length_b = b_hi - b_lo
    na = max(1, int(math.ceil(length_a / side)))
    nb = max(1, int(math.ceil(length_b / side)))
    ha0 = length_a / (2 * na)
    hb0 = length_b / (2 * nb)
    p0a = ha0 if tt >= 0.0 else -ha0
    p4 = ha0 * abs(cpsi) + hb0 * abs(spsi)
    p5 = ha0 * abs(spsi) + hb0 * abs(cpsi)
    p7 = ha0 * cpsi
    p8 = -ha0 * spsi
    p9 = hb0 * spsi
    p10 = hb0 * cpsi
    bx = p0x - x0_m
    bz = p0z - z0_m
    # Boxes are judged when they are made: clear (dropped), violating (the leg is unsafe: undecided at the finest
    # level, or a certain violation at the centre) or undecided (refined later). The verdict is the numpy test's
    # (the same boxes are made); only the order differs: all top-level boxes first, then depth first, the most
    # violating child first, so unsafe legs end early.
    # stack rows of w entries: u, qx, qz, depth, margin (one flat array indexed in place: row views would cost
    # reference counting on every call)
    w = stack.size // 5
    for sweep in range(2):
        for ia in range(na):
            ac = a_lo + (2 * ia + 1) * ha0
            for ib in range(nb):
                bc = b_lo + (2 * ib + 1) * hb0
                u = ac - a_ref
                qx = bx + ac * cpsi + bc * spsi
                qz = bz - ac * spsi + bc * cpsi
                code, _ = _judge(u, qx, qz, 0, top, p0a, p4, p5, run, tt, y_base, upper, off, ni, nj, cell_m, lower0)
                if code == _VIOLATION:
                    return False
                if sweep == 0 or code == _CLEAR:
                    continue
                n = 1
                stack[0] = u
                stack[w + 0] = qx
                stack[2 * w + 0] = qz
                stack[3 * w + 0] = 0
                while n > 0:
                    n -= 1
                    u = stack[n]
                    qx = stack[w + n]
                    qz = stack[2 * w + n]
                    d = int(stack[3 * w + n])
                    scale = 1.0
                    for _ in range(d):
                        scale *= 0.5
                    ha = ha0 * scale
                    a7 = p7 * scale
                    a8 = p8 * scale
                    a9 = p9 * scale
                    a10 = p10 * scale
                    n0 = n
                    for oa in (-0.5, 0.5):
                        for ob in (-0.5, 0.5):
                            cu = u + ha * oa
                            cx = qx + a7 * oa + a9 * ob
                            cz = qz + a8 * oa + a10 * ob
                            code, m = _judge(
                                cu, cx, cz, d + 1, top, p0a, p4, p5, run, tt, y_base, upper, off, ni, nj, cell_m, lower0
                            )
                            if code == _VIOLATION:
                                return False
                            if code == _CLEAR:
                                continue
                            # insert by margin: ascending, so the most violating child is popped first
                            k = n
                            while k > n0 and stack[4 * w + k - 1] > m:
                                stack[k] = stack[k - 1]
                                stack[w + k] = stack[w + k - 1]
                                stack[2 * w + k] = stack[2 * w + k - 1]
                                stack[3 * w + k] = stack[3 * w + k - 1]
                                stack[4 * w + k] = stack[4 * w + k - 1]
                                k -= 1
                            stack[k] = cu
                            stack[w + k] = cx
                            stack[2 * w + k] = cz
                            stack[3 * w + k] = d + 1
                            stack[4 * w + k] = m
                            n += 1
    return True


@njit(cache=True)
def legs_safe(
    p0: FloatArray,
    th: FloatArray,
    ps: FloatArray,
    ln: FloatArray,
    hull_x: FloatArray,
    hull_y: FloatArray,
    z_min: float,
    z_max: float,
    r_safe: float,
    cyl_x: FloatArray,
    cyl_z: FloatArray,
    cyl_r: FloatArray,
    cyl_h: FloatArray,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
    x0_m: float,
    z0_m: float,
) -> npt.NDArray[np.bool_]:
    """:func:`leg_safe` for k legs: p0 (k, 3), th, ps, ln (k,)."""
    k = p0.shape[0]
    out = np.empty(k, dtype=np.bool_)
    stack = new_stack(cell_m.size)
    for q in range(k):
        out[q] = leg_safe(
            p0[q, 0], p0[q, 1], p0[q, 2], th[q], ps[q], ln[q], hull_x, hull_y, z_min, z_max, r_safe,
            cyl_x, cyl_z, cyl_r, cyl_h, upper, off, ni, nj, cell_m, lower0, x0_m, z0_m, stack,
        )  # fmt: skip
    return out
