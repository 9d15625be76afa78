"""The compiled terrain height (planner.terrain_kernel) against TerrainMap.height_m on every terrain kind, its upper
bound over boxes, and the compiled line of sight (sim.fast_link.segment_clear) against
sim.info.datalink.line_of_sight: the same verdicts.

Heights: the same operations in the same order; numba's libm exp/sin/cos may differ from numpy's by an ulp, so
the heights agree within HEIGHT_TOL_M (measured: 0 to ~1e-13 m); the verdicts are equal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.grid import HeightGrid
from planner.terrain import BaseTerrain, Box, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map
from planner.terrain_kernel import PackedTerrain, height_at, pack_terrain, upper_bound_m
from sim.fast_link import segment_clear
from sim.info.datalink import line_of_sight
from sim.scenario import load_scenario

HEIGHT_TOL_M = 1e-9


def _dem_grid(rng: np.random.Generator) -> HeightGrid:
    return HeightGrid(-100.0, 50.0, 30.0, 25.0, rng.uniform(0.0, 300.0, (40, 50)), "random test grid")


def maps() -> dict[str, TerrainMap]:
    rng = np.random.default_rng(7)
    ring = tuple(GaussianPeak(float(x), float(z), float(h), 80.0, 120.0)
                 for x, z, h in zip(rng.uniform(0, 2000, 20), rng.uniform(0, 2000, 20), rng.uniform(-50, 300, 20),
                                    strict=True))
    boxes = (Box(500.0, 560.0, 240.0, 360.0, 160.0), Box(900.0, 1000.0, 900.0, 950.0, 60.0))
    return {
        "default (base, peaks max, cylinders)": default_map(),
        "flat": flat_map(),
        "flat + boxes": TerrainMap(base=None, boxes=boxes),
        "base + 20 peaks summed (pairwise)": TerrainMap(base=BaseTerrain(), peaks=ring, peaks_combine="sum"),
        "base + 20 peaks max, negative ones": TerrainMap(base=BaseTerrain(amplitude_m=-6.0), peaks=ring),
        "custom base + cylinders + boxes": TerrainMap(
            base=BaseTerrain(amplitude_m=10.0, scale_m=200.0, b=-0.3), boxes=boxes,
            cylinders=(Cylinder(700.0, 700.0, 30.0, 250.0), Cylinder(1200.0, 300.0, 5.0, 400.0)),
        ),
        "random DEM + boxes + peaks": TerrainMap(base=None, dem=_dem_grid(rng), boxes=boxes, peaks=ring[:3]),
        "dem_valley scenario": load_scenario("dem_valley").terrain_map(),
    }


MAPS = maps()


def kernel_heights(terrain: TerrainMap, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    prm, peaks, cyl, boxes, dem = pack_terrain(terrain).arrays()
    work = np.zeros(max(1, peaks.shape[0]))
    return np.array([height_at(float(a), float(b), prm, peaks, cyl, boxes, dem, work) for a, b in zip(x, z,
                                                                                                        strict=True)])


@pytest.mark.parametrize("name", list(MAPS))
def test_kernel_height_is_numpys_height(name):
    terrain = MAPS[name]
    rng = np.random.default_rng(1)
    x = rng.uniform(-500.0, 2500.0, 4000)  # outside the map box and the DEM too (clamped)
    z = rng.uniform(-500.0, 2500.0, 4000)
    if terrain.boxes:  # on box and cylinder edges exactly
        bx = terrain.boxes[0]
        x = np.concatenate([x, [bx.x_min_m, bx.x_max_m, bx.x_min_m, bx.x_max_m]])
        z = np.concatenate([z, [bx.z_min_m, bx.z_max_m, bx.z_max_m, bx.z_min_m]])
    if terrain.cylinders:
        c = terrain.cylinders[0]
        x = np.concatenate([x, [c.x_m + c.radius_m, c.x_m]])
        z = np.concatenate([z, [c.z_m, c.z_m - c.radius_m]])
    ref = terrain.height_m(x, z)
    got = kernel_heights(terrain, x, z)
    assert np.abs(got - ref).max() <= HEIGHT_TOL_M
    assert np.ptp(ref) > 0 or name.startswith("flat")  # a map with relief: the comparison tests something


def test_the_kernel_height_differs_when_the_terrain_differs():
    """The packed constants are the map's own: another map's pack gives other heights."""
    x = np.linspace(100.0, 1900.0, 50)
    a = kernel_heights(default_map(), x, x[::-1])
    b = kernel_heights(TerrainMap(base=BaseTerrain(amplitude_m=5.0)), x, x[::-1])
    assert np.abs(a - b).max() > 1.0


@pytest.mark.parametrize("name", list(MAPS))
def test_upper_bound_is_above_the_terrain_in_its_box(name):
    terrain = MAPS[name]
    prm, peaks, cyl, boxes, dem = pack_terrain(terrain).arrays()
    rng = np.random.default_rng(2)
    tight = 0
    for _ in range(150):
        x0, z0 = rng.uniform(-200.0, 2200.0, 2)
        w, d = rng.uniform(0.5, 150.0, 2)
        ub = upper_bound_m(x0, x0 + w, z0, z0 + d, prm, peaks, cyl, boxes, dem)
        gx, gz = np.meshgrid(np.linspace(x0, x0 + w, 41), np.linspace(z0, z0 + d, 41))
        h = terrain.height_m(gx, gz).max()
        assert h <= ub + 1e-9, (x0, z0, w, d)
        tight += ub - h < 50.0
    assert tight > 0  # the bound is not vacuous


@pytest.mark.parametrize("name", list(MAPS))
def test_compiled_line_of_sight_gives_numpys_verdicts(name):
    terrain = MAPS[name]
    prm, peaks, cyl, boxes, dem = pack_terrain(terrain).arrays()
    work = np.zeros(max(1, peaks.shape[0]))
    rng = np.random.default_rng(3)
    n = 400
    a = np.column_stack([rng.uniform(0, 2000, n), rng.uniform(-20.0, 350.0, n), rng.uniform(0, 2000, n)])
    b = a + np.column_stack([rng.uniform(-300, 300, n), rng.uniform(-60, 60, n), rng.uniform(-300, 300, n)])
    b[: n // 4] = a[: n // 4] + rng.uniform(-40, 40, (n // 4, 3))  # short lines too
    spacing = 10.0
    blocked = 0
    for i in range(n):
        ref = bool(line_of_sight(terrain.height_m, a[i : i + 1], b[i : i + 1], spacing)[0])
        length = math.sqrt(float(((b[i] - a[i]) ** 2).sum()))
        m = max(2, int(math.ceil(length / spacing)) + 1)
        got = segment_clear(*a[i].tolist(), *b[i].tolist(), m, prm, peaks, cyl, boxes, dem, work)
        assert got == ref, (name, a[i], b[i])
        blocked += not ref
    assert 0 < blocked < n or name.startswith("flat")  # both verdicts occur


def test_line_of_sight_samples_follow_the_longest_line_of_the_packet():
    """line_of_sight takes one sample count for all the packet's lines: a thin mast missed by a short line's own
    count is hit with the longer line's count; the compiled test with that count agrees."""
    mast = TerrainMap(base=None, cylinders=(Cylinder(5.0, 0.0, 0.3, 100.0),))
    prm, peaks, cyl, boxes, dem = pack_terrain(mast).arrays()
    work = np.zeros(1)
    a = np.array([[0.0, 50.0, 0.0], [0.0, 50.0, 0.0]])
    b = np.array([[10.0, 50.0, 0.0], [0.0, 50.0, 1000.0]])  # the first line crosses the mast at x = 5
    together = line_of_sight(mast.height_m, a, b, 10.0)
    alone = line_of_sight(mast.height_m, a[:1], b[:1], 10.0)
    assert alone[0] and not together[0]  # alone: 2 samples, the end points only; with the 1 km line: x = 5 too
    for m, want in ((2, True), (101, False)):
        assert segment_clear(0.0, 50.0, 0.0, 10.0, 50.0, 0.0, m, prm, peaks, cyl, boxes, dem, work) == want


def test_packed_terrain_is_validated():
    good = pack_terrain(default_map())
    with pytest.raises(ValueError, match="prm"):
        PackedTerrain(np.zeros(3), good.peaks, good.cylinders, good.boxes, good.dem)
    with pytest.raises(ValueError, match="peaks"):
        PackedTerrain(good.prm, np.zeros((2, 4)), good.cylinders, good.boxes, good.dem)
    with pytest.raises(ValueError, match="dem"):
        PackedTerrain(good.prm, good.peaks, good.cylinders, good.boxes, np.zeros((1, 5)))


def test_fan_clear_cache_serves_nearby_packets_and_never_clears_a_blocked_fan():
    """sim.fast_link.fan_clear keeps one bound over a grown box for the next packets: a packet inside that box
    reuses it, one outside renews it, and a cached bound too high for the packet falls back to the packet's own
    (so the verdicts are the uncached ones: checked against the bound over each packet's box along a path)."""
    from sim.fast_link import L_CUB, L_CX0, LOS_CACHE_EMPTY, N_LPRM, fan_clear

    mast = TerrainMap(base=None, cylinders=(Cylinder(500.0, 0.0, 2.0, 80.0),))
    tp = pack_terrain(mast).arrays()
    lf = np.zeros(N_LPRM)
    lf[L_CX0:] = LOS_CACHE_EMPTY
    li = np.ones(4, dtype=np.int64)
    renewals, verdicts = 0, []
    for step in range(120):  # a 3-UAV fan flying along x at 50 m, past the 80 m mast at x = 500
        x0 = 300.0 + 4.0 * step
        x = np.array([[x0, 50.0, 0.0, 0, 0, 0], [x0 - 30.0, 50.0, -20.0, 0, 0, 0], [x0 - 30.0, 50.0, 20.0, 0, 0, 0]])
        before = lf[L_CX0:].copy()
        got = fan_clear(x, li, 0, lf, *tp)
        renewals += not np.array_equal(before, lf[L_CX0:])
        ub = upper_bound_m(x[:, 0].min() - 1e-6, x[:, 0].max() + 1e-6, x[:, 2].min() - 1e-6, x[:, 2].max() + 1e-6,
                           *tp)
        assert got == (50.0 > ub + 1e-6), step  # the uncached verdict
        assert lf[L_CUB] >= ub  # the cache bounds a box that holds this packet's
        verdicts.append(got)
    assert 0 < renewals < 30  # reused: 120 packets, 4 m apart, in boxes grown by 40 m
    assert True in verdicts and False in verdicts  # clear before and after the mast, not beside it


@pytest.mark.parametrize("name", list(MAPS))
def test_compiled_height_callable_is_numpys_height(name):
    """planner.terrain_kernel.CompiledHeight (the 6-DOF model's ground query on the compiled path)."""
    from planner.terrain_kernel import CompiledHeight

    terrain = MAPS[name]
    rng = np.random.default_rng(7)
    x, z = rng.uniform(-100.0, 2100.0, (2, 7))
    h = CompiledHeight(terrain)
    assert np.allclose(h(x, z), terrain.height_m(x, z), rtol=0.0, atol=HEIGHT_TOL_M)
    assert h(x[:1], z[:1]).shape == (1,) and h(x.reshape(7, 1), z.reshape(7, 1)).shape == (7, 1)
    with pytest.raises(ValueError, match="points"):
        h(x, z[:3])


def test_the_6dof_ground_query_follows_the_kernel_setting():
    from planner.terrain_kernel import CompiledHeight
    from sim.runner import ground_height_fn
    from sim.scenario import with_overrides

    scn = load_scenario("paper_mission")
    assert isinstance(ground_height_fn(scn), CompiledHeight)
    ref = ground_height_fn(with_overrides(scn, **{"scenario.kernel": "numpy"}))
    assert not isinstance(ref, CompiledHeight) and ref.__name__ == "height_m"


def test_link_cut_finds_what_the_stepped_link_would_cut():
    """sim.fast_link.link_cut (a range / line-of-sight link flown on its plan): a receiver beyond the range or behind a
    mast cuts; one in the open within range does not; the LinkCheck record refuses malformed buffers."""
    from sim.fast_link import link_cut
    from sim.info.datalink import DatalinkConfig
    from sim.info.live import LinkCheck, build_link_check

    mast = TerrainMap(base=None, cylinders=(Cylinder(50.0, 0.0, 1.0, 200.0),))
    tp = pack_terrain(mast).arrays()
    x = np.zeros((3, 6))
    x[:, 1] = 100.0
    x[1, 0], x[2, 0] = -30.0, -60.0  # both behind the leader, in the open
    for cfg, want in ((DatalinkConfig(range_m=100.0), False), (DatalinkConfig(range_m=50.0), True),
                      (DatalinkConfig(line_of_sight=True), False)):
        c = build_link_check(cfg, 2, 10, 0.05, tp)
        assert link_cut(x, c.vlf, c.vint, *c.terrain) is want, cfg
    x[2, 0] = 120.0  # beyond the mast at x = 50
    c = build_link_check(DatalinkConfig(line_of_sight=True), 2, 10, 0.05, tp)
    assert link_cut(x, c.vlf, c.vint, *c.terrain)
    assert c.cut_step is None and c.sends.sum() > 0
    with pytest.raises(ValueError, match="vint"):
        LinkCheck(c.vlf, c.vint[:2], c.sends, c.terrain)
