"""Footprint clearance (R32-R37): exact S4 geometry, exact cylinders, and the raster test vs brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.footprint import FootprintChecker, FormationShape, bruteforce_margin_m, leg_footprint
from planner.maps import random_map
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M
from planner.raster import build_raster
from planner.terrain import BaseTerrain, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map

F1 = FormationShape.of(PAPER_F1_OFFSETS_M)
F2 = FormationShape.of(PAPER_F2_OFFSETS_M)
R_SAFE = 10.0


def test_extents_level_flight_match_formation_tables() -> None:
    xf, xb, zl, zr, yd = F1.extents(np.array([0.0]))
    assert (xf[0], xb[0], zl[0], zr[0], yd[0]) == (0.0, -90.0, -45.0, 45.0, -20.0)
    xf, xb, zl, zr, yd = F2.extents(np.array([0.0]))
    assert (xb[0], zl[0], zr[0], yd[0]) == (-90.0, -25.0, 25.0, 0.0)


def test_extents_rotate_with_theta() -> None:
    th = math.radians(15.0)
    xf, xb, _, _, yd = F1.extents(np.array([th]))
    # follower 6 at (-90, -20, 0): x' = -90 cos + 20 sin, y' = -90 sin - 20 cos (the lowest point when climbing)
    assert xb[0] == pytest.approx(-90 * math.cos(th) + 20 * math.sin(th))
    assert yd[0] == pytest.approx(-90 * math.sin(th) - 20 * math.cos(th))
    assert xf[0] == pytest.approx(0.0)


def test_lower_envelope_is_below_the_planar_quad_when_climbing() -> None:
    th = math.radians(15.0)
    fp = leg_footprint(F1, np.zeros((1, 3)), np.array([th]), np.array([0.0]), np.array([400.0]), R_SAFE)
    a = np.linspace(fp.a_lo[0], fp.a_hi[0], 200)
    exact = fp.lower_y_m(a, 0)
    y_lo, y_hi = exact[0], exact[-1]
    quad = y_lo + (a - a[0]) * (y_hi - y_lo) / (a[-1] - a[0])
    assert np.all(exact <= quad + 1e-9)
    assert np.max(quad - exact) > 5.0  # the quad would be optimistic by metres


def test_exact_envelope_catches_obstacle_the_quad_misses() -> None:
    th = math.radians(15.0)
    p0 = np.array([500.0, 100.0, 500.0])
    fp = leg_footprint(F1, p0[None], np.array([th]), np.array([0.0]), np.array([400.0]), R_SAFE)
    a_obs = fp.a_ref[0] + 5.0  # just past the front of the start footprint, where the exact surface is lowest
    exact = float(fp.lower_y_m(np.array([a_obs]), 0)[0])
    quad = fp.y_base[0] + (a_obs - fp.a_lo[0]) * (400 * math.sin(th)) / (fp.a_hi[0] - fp.a_lo[0])
    top = 0.5 * (exact + quad)  # between the two surfaces
    cyl = Cylinder(p0[0] + a_obs, p0[2], 3.0, top)
    ch = FootprintChecker(TerrainMap(base=None, cylinders=(cyl,)), R_SAFE, F1.extent_m, 5.0)
    assert not ch.safe(F1, p0[None], np.array([th]), np.array([0.0]), 400.0)[0]


@pytest.mark.parametrize("shape, half_width", [(F1, 45.0 + R_SAFE), (F2, 25.0 + R_SAFE)])
def test_cylinder_beside_leg_is_exact(shape: FormationShape, half_width: float) -> None:
    r = 50.0
    p0 = np.array([[200.0, 100.0, 1000.0]])
    for gap, expect in ((0.01, True), (-0.01, False)):
        cyl = Cylinder(400.0, 1000.0 + half_width + r + gap, r, 300.0)
        ch = FootprintChecker(TerrainMap(base=None, cylinders=(cyl,)), R_SAFE, shape.extent_m, 5.0)
        assert ch.safe(shape, p0, np.array([0.0]), np.array([0.0]), 400.0)[0] is np.bool_(expect)


def test_cylinder_below_footprint_is_safe_and_above_is_not() -> None:
    p0 = np.array([[200.0, 100.0, 1000.0]])
    low = FootprintChecker(TerrainMap(base=None, cylinders=(Cylinder(400, 1000, 50, 69.9),)), R_SAFE, 110, 5.0)
    high = FootprintChecker(TerrainMap(base=None, cylinders=(Cylinder(400, 1000, 50, 70.0),)), R_SAFE, 110, 5.0)
    # F1 lowest point: y0 - 20 - R_safe = 70 m
    assert low.safe(F1, p0, np.array([0.0]), np.array([0.0]), 400.0)[0]
    assert not high.safe(F1, p0, np.array([0.0]), np.array([0.0]), 400.0)[0]


def test_raster_bounds_enclose_terrain() -> None:
    tm = TerrainMap(
        base=BaseTerrain(), peaks=(GaussianPeak(300, 400, 500, 80, 120),), x_range_m=(0, 800), z_range_m=(0, 800)
    )
    r = build_raster(tm, 5.0, 50.0)
    rng = np.random.default_rng(3)
    x = rng.uniform(-40, 840, 20000)
    z = rng.uniform(-40, 840, 20000)
    h = tm.height_m(x, z)
    zero = np.zeros_like(x)
    assert np.all(r.upper_box_m(0, x, z, zero, zero) >= h)
    assert np.all(r.lower_point_m(0, x, z) <= h)
    for lv in range(1, len(r.levels)):
        assert np.all(r.upper_box_m(lv, x, z, zero, zero) >= h)


@st.composite
def _legs(draw: st.DrawFn) -> tuple[int, int, float, float, float, float, float, float]:
    seed = draw(st.integers(0, 5))
    which = draw(st.integers(0, 1000))
    return (
        seed,
        which,
        draw(st.floats(-250.0, 250.0)),
        draw(st.floats(-250.0, 250.0)),
        draw(st.floats(0.0, 700.0)),
        draw(st.sampled_from([-15.0, -7.5, 0.0, 7.5, 15.0])),
        draw(st.floats(-180.0, 180.0)),
        draw(st.sampled_from([400.0, 250.0, 40.0])),
    )


_MAPS: dict[int, tuple[TerrainMap, FootprintChecker]] = {}


def _map(seed: int) -> tuple[TerrainMap, FootprintChecker]:
    if seed not in _MAPS:
        tm = random_map(np.random.default_rng(seed), size_m=2000.0, n_obstacles=8, cylinder_fraction=0.4)
        _MAPS[seed] = (tm, FootprintChecker(tm, R_SAFE, F1.extent_m, 5.0))
    return _MAPS[seed]


def _check_never_optimistic(leg: tuple[int, int, float, float, float, float, float, float]) -> int:
    """Brute-force every shape the fast test calls safe on this leg; return how many were checked (0..2)."""
    seed, which, dx, dz, y, th_deg, psi_deg, length = leg
    tm, ch = _map(seed)
    obstacles = [(p.x_m, p.z_m) for p in tm.peaks] + [(c.x_m, c.z_m) for c in tm.cylinders]
    ox, oz = obstacles[which % len(obstacles)]  # start near an obstacle, where the test matters
    p0 = np.array([ox + dx, y, oz + dz])
    th, ps = math.radians(th_deg), math.radians(psi_deg)
    checked = 0
    for shape in (F1, F2):
        if ch.safe(shape, p0[None], np.array([th]), np.array([ps]), length)[0]:
            margin = bruteforce_margin_m(tm, shape, p0, th, ps, length, R_SAFE, spacing_m=2.0)
            assert margin > -1e-6, f"raster test said safe but brute force finds {margin:.3f} m"
            checked += 1
    return checked


def _never_optimistic_counts(max_examples: int, derandomize: bool) -> tuple[int, int]:
    """Run the property on ``max_examples`` legs; return (legs x shapes tried, legs x shapes brute-forced)."""
    counts = [0, 0]

    @settings(max_examples=max_examples, derandomize=derandomize, database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(_legs())
    def prop(leg: tuple[int, int, float, float, float, float, float, float]) -> None:
        counts[0] += 2
        counts[1] += _check_never_optimistic(leg)

    prop()
    return counts[0], counts[1]


def _fixed_legs(n: int) -> list[tuple[int, int, float, float, float, float, float, float]]:
    """n legs drawn as _legs draws them, from a fixed numpy seed (Hypothesis's derandomized draws change with the
    modules loaded before: it mines their source for constants, so the count below varied with test order)."""
    rng = np.random.default_rng(7)
    return [(int(rng.integers(0, 6)), int(rng.integers(0, 1001)), float(rng.uniform(-250.0, 250.0)),
             float(rng.uniform(-250.0, 250.0)), float(rng.uniform(0.0, 700.0)),
             float(rng.choice([-15.0, -7.5, 0.0, 7.5, 15.0])), float(rng.uniform(-180.0, 180.0)),
             float(rng.choice([400.0, 250.0, 40.0]))) for _ in range(n)]


def test_raster_test_never_optimistic() -> None:
    """Property: a leg the fast test calls safe has positive clearance under dense brute-force sampling.

    Only legs called safe are checked, so the count of those is asserted: 60 fixed legs x 2 shapes, of which at
    least 20 must reach the brute-force comparison (63 do).
    """
    checked = sum(_check_never_optimistic(leg) for leg in _fixed_legs(60))
    assert checked >= 20, checked


@pytest.mark.slow
def test_raster_test_never_optimistic_long() -> None:
    """The same property over 1500 freshly drawn legs (pytest -m slow); at least 15 % brute-forced (measured 28 %)."""
    tried, checked = _never_optimistic_counts(1500, derandomize=False)
    assert checked >= 0.15 * tried, (tried, checked)


def test_raster_test_pessimism_is_bounded_on_smooth_terrain() -> None:
    """Legs clearing gentle terrain by > 5 m (brute force) are accepted: the test is not uselessly conservative."""
    tm = TerrainMap(base=BaseTerrain(), peaks=(GaussianPeak(1000, 1000, 200, 300, 300),))
    ch = FootprintChecker(tm, R_SAFE, F1.extent_m, 2.5)
    rng = np.random.default_rng(5)
    n_checked = 0
    for _ in range(200):
        p0 = np.array([rng.uniform(300, 1700), rng.uniform(0, 300), rng.uniform(300, 1700)])
        th = math.radians(rng.choice([-15.0, 0.0, 15.0]))
        ps = rng.uniform(-math.pi, math.pi)
        m = bruteforce_margin_m(tm, F1, p0, th, ps, 400.0, R_SAFE, spacing_m=2.0)
        if m > 5.0:
            n_checked += 1
            assert ch.safe(F1, p0[None], np.array([th]), np.array([ps]), 400.0)[0]
    assert n_checked > 50


def test_flat_ground_threshold() -> None:
    ch = FootprintChecker(flat_map(), R_SAFE, F2.extent_m, 2.5)
    # F2 is flat: lowest point is the leader's height - R_safe; ground at 0
    ys = np.array([10.5, 9.5])
    p0 = np.column_stack([np.full(2, 500.0), ys, np.full(2, 500.0)])
    ok = ch.safe(F2, p0, np.zeros(2), np.zeros(2), 400.0)
    assert ok.tolist() == [True, False]


@settings(max_examples=40, deadline=None)
@given(
    offsets=st.lists(st.tuples(st.floats(-120, 60), st.floats(-40, 40), st.floats(-80, 80)), min_size=1, max_size=9),
    level=st.booleans(),
)
def test_extents_from_hull_match_every_slot(offsets: list[tuple[float, float, float]], level: bool) -> None:
    """The extents evaluated on the convex hull of the slots' (x, y) equal those over all slots."""
    o = np.array(offsets)
    if level:
        o[:, 1] = 0.0
    shape = FormationShape(o)
    th = np.linspace(-0.4, 0.4, 17)
    x, y, z = (shape.offsets_m[:, i] for i in range(3))
    ct, st_ = np.cos(th)[:, None], np.sin(th)[:, None]
    xp, yp = x * ct - y * st_, x * st_ + y * ct
    xf, xb, zl, zr, yd = shape.extents(th)
    assert np.allclose(xf, xp.max(axis=1), atol=1e-9) and np.allclose(xb, xp.min(axis=1), atol=1e-9)
    assert np.allclose(yd, yp.min(axis=1), atol=1e-9)
    assert np.all(zl == z.min()) and np.all(zr == z.max())


def test_raster_edge_clipping_does_not_change_verdicts() -> None:
    """Legs well inside the raster are judged the same with and without the numpy test's edge-clipping path."""
    tm = default_map()
    chk = FootprintChecker(tm, R_SAFE, F1.extent_m, 5.0)
    rng = np.random.default_rng(3)
    k = 300
    p0 = np.column_stack([rng.uniform(200, 1800, k), rng.uniform(60, 320, k), rng.uniform(200, 1800, k)])
    th, ps = rng.uniform(-0.25, 0.25, k), rng.uniform(-math.pi, math.pi, k)
    inside = chk.safe_numpy(F1, p0, th, ps, 400.0)
    far = np.vstack([p0, [[-50_000.0, 200.0, -50_000.0]]])  # a leg far outside forces index clipping
    both = chk.safe_numpy(F1, far, np.append(th, 0.0), np.append(ps, 0.0), 400.0)
    assert 0 < inside.sum() < k
    assert np.array_equal(inside, both[:k])
    # the compiled test clips every index (a no-op inside the raster): same verdicts
    assert np.array_equal(chk.safe(F1, far, np.append(th, 0.0), np.append(ps, 0.0), 400.0), both)
