"""DEM ground behind the TerrainMap interface: exact cell bounds of the bilinear surface, the footprint guarantee on
random DEMs with boxes (never safe where dense sampling of the DEM's own surface is unsafe), the paper map as a
DEM plans like the analytic map, boxes and cylinders change plans."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.footprint import FootprintChecker, FormationShape, bruteforce_margin_m
from planner.grid import HeightGrid
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M, PlannerConfig, plan_leader_path
from planner.raster import build_raster
from planner.terrain import Box, TerrainMap, default_map

F1 = FormationShape.of(PAPER_F1_OFFSETS_M)
F2 = FormationShape.of(PAPER_F2_OFFSETS_M)
R_SAFE = 10.0


def _spikes(seed: int) -> np.ndarray:
    """Node indices (k, 2) of the single-node spikes of :func:`_rough_grid`, all inside the map box 0..2000 m."""
    rng = np.random.default_rng(seed + 7)
    i = rng.integers(int(620 / 23.0), int(2580 / 23.0), 40)
    j = rng.integers(int(620 / 29.9), int(2580 / 29.9), 40)
    return np.stack([i, j], axis=1)


def _rough_grid(seed: int, spacing_m: float = 23.0, relief_m: float = 120.0) -> HeightGrid:
    """A rough random DEM over about -600..2600 m: smooth hills plus single-node spikes (worst case for bounds)."""
    rng = np.random.default_rng(seed)
    n = int(3200 / spacing_m) + 2
    h = rng.normal(0.0, 1.0, (n, n)).cumsum(axis=0).cumsum(axis=1)
    h = relief_m * (h - h.min()) / (h.max() - h.min())
    spikes = _spikes(seed)
    h[spikes[:, 0], spikes[:, 1]] += rng.uniform(50.0, 300.0, len(spikes))
    return HeightGrid(-600.0 + rng.uniform(0, 5), -600.0 + rng.uniform(0, 5), spacing_m, spacing_m * 1.3, h, "random")


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.floats(0.3, 40.0), st.floats(0.3, 40.0))
def test_cell_bounds_are_the_exact_extremes(seed: int, cell_x: float, cell_z: float) -> None:
    rng = np.random.default_rng(seed)
    g = HeightGrid(
        rng.uniform(-5, 5),
        rng.uniform(-5, 5),
        rng.uniform(2, 20),
        rng.uniform(2, 20),
        rng.uniform(-50, 50, (8, 9)),
        "t",
    )
    xs = np.sort(rng.uniform(-30, 200, 1))[0] + cell_x * np.arange(6)
    zs = np.sort(rng.uniform(-30, 200, 1))[0] + cell_z * np.arange(5)
    up, lo = g.cell_bounds_m(xs, zs)
    for i in range(5):
        for j in range(4):
            a = np.linspace(xs[i], xs[i + 1], 61)
            b = np.linspace(zs[j], zs[j + 1], 61)
            h = g.height_m(a[:, None], b[None, :])
            assert up[i, j] >= h.max() - 1e-9 and lo[i, j] <= h.min() + 1e-9
            # exact, not just conservative: the extremes are attained (at grid-line crossings)
            gx = g.x0_m + g.dx_m * np.arange(8)
            gz = g.z0_m + g.dz_m * np.arange(9)
            a2 = np.concatenate([a, gx[(gx > xs[i]) & (gx < xs[i + 1])]])
            b2 = np.concatenate([b, gz[(gz > zs[j]) & (gz < zs[j + 1])]])
            h2 = g.height_m(a2[:, None], b2[None, :])
            assert up[i, j] == pytest.approx(h2.max(), abs=1e-9) and lo[i, j] == pytest.approx(h2.min(), abs=1e-9)


def test_raster_holds_a_spike_between_its_nodes() -> None:
    """A DEM spike between raster nodes: sampling the surface at the raster nodes misses it, the bound does not."""
    h = np.zeros((50, 50))
    h[20, 20] = 300.0
    g = HeightGrid(-101.0, -101.0, 7.0, 7.0, h, "spike")  # node (20, 20) at x = z = 39 m
    tm = TerrainMap(base=None, dem=g, x_range_m=(0.0, 200.0), z_range_m=(0.0, 200.0))
    r = build_raster(tm, 10.0, 20.0)
    assert r.levels[0].upper2.max() == pytest.approx(300.0, abs=1e-6)
    at_nodes = tm.height_m(r.x0_m + 10.0 * np.arange(25)[:, None], r.z0_m + 10.0 * np.arange(25)[None, :])
    assert at_nodes.max() < 250.0  # what a node-sampled bound would have used


_CHECKERS: dict[int, tuple[TerrainMap, FootprintChecker]] = {}


def _dem_map(seed: int) -> tuple[TerrainMap, FootprintChecker]:
    if seed not in _CHECKERS:
        rng = np.random.default_rng(seed + 100)
        boxes = []
        for _ in range(6):
            x, z = rng.uniform(100, 1900, 2)
            w, d = rng.uniform(5, 60, 2)
            boxes.append(Box(x, x + w, z, z + d, rng.uniform(100, 250)))
        tm = TerrainMap(base=None, dem=_rough_grid(seed), boxes=tuple(boxes))
        _CHECKERS[seed] = (tm, FootprintChecker(tm, R_SAFE, F1.extent_m, 5.0))
    return _CHECKERS[seed]


@st.composite
def _legs(draw: st.DrawFn) -> tuple[int, int, float, float, float, float, float, float]:
    return (
        draw(st.integers(0, 3)),
        draw(st.integers(0, 1000)),
        draw(st.floats(-120.0, 120.0)),
        draw(st.floats(-120.0, 120.0)),
        draw(st.floats(0.0, 1.0)),
        draw(st.sampled_from([-15.0, -7.5, 0.0, 7.5, 15.0])),
        draw(st.floats(-180.0, 180.0)),
        draw(st.sampled_from([400.0, 250.0, 40.0])),
    )


def test_dem_footprint_never_optimistic() -> None:
    """Property: a leg called safe over a random rough DEM with boxes clears the DEM's own bilinear surface under
    dense (2 m) sampling; legs start near spikes and boxes at heights around their tops, so that many are close
    calls (measured 56 of 160 called safe, 99 unsafe by brute force). With bounds sampled at the raster's nodes
    instead of the exact cell extremes this test fails (a leg called safe 2.7 m into the surface)."""
    counts = [0, 0, 0]

    @settings(
        max_examples=80, derandomize=True, database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow]
    )
    @given(_legs())
    def prop(leg: tuple[int, int, float, float, float, float, float, float]) -> None:
        seed, which, dx, dz, frac, th_deg, psi_deg, length = leg
        tm, ch = _dem_map(seed)
        g = tm.dem
        assert g is not None
        # start near a local high (a spike node or a box), where a node-sampled bound would be optimistic
        highs = [(g.x0_m + i * g.dx_m, g.z0_m + j * g.dz_m) for i, j in _spikes(seed)]
        highs += [((b.x_min_m + b.x_max_m) / 2, (b.z_min_m + b.z_max_m) / 2) for b in tm.boxes]
        hx, hz = highs[which % len(highs)]
        x, z = float(np.clip(hx + dx, 0.0, 2000.0)), float(np.clip(hz + dz, 0.0, 2000.0))  # starts in the box
        y = float(tm.height_m(hx, hz)) - 40.0 + 120.0 * frac
        p0 = np.array([x, y, z])
        th, ps = math.radians(th_deg), math.radians(psi_deg)
        for shape in (F1, F2):
            counts[0] += 1
            margin = bruteforce_margin_m(tm, shape, p0, th, ps, length, R_SAFE, spacing_m=2.0)
            counts[2] += margin < 0
            if ch.safe(shape, p0[None], np.array([th]), np.array([ps]), length)[0]:
                assert margin > -1e-6, f"raster test said safe but brute force finds {margin:.3f} m"
                counts[1] += 1

    prop()
    tried, safe, unsafe = counts
    assert tried == 160 and safe >= 25 and unsafe >= 25, counts  # both verdicts well represented


def _paper_plan(tm: TerrainMap, cost_c_m: float = 0.0):  # noqa: ANN202
    return plan_leader_path(
        tm,
        PlannerConfig(cost_c_m=cost_c_m),
        f1_offsets_m=PAPER_F1_OFFSETS_M,
        f2_offsets_m=PAPER_F2_OFFSETS_M,
        safety_distance_m=R_SAFE,
        speed_mps=40.0,
        ts_s=10.0,
        nz_max=1.5,
        ny_max=1.5,
        g_mps2=9.8,
    )


@functools.cache
def paper_map_as_dem(spacing_m: float = 2.5) -> TerrainMap:
    """The paper map's smooth part (base + peaks) sampled on a grid, its cylinders kept on top (composition)."""
    ref = default_map()
    smooth = dataclasses.replace(ref, cylinders=())
    xs = np.arange(-500.0, 2500.0 + spacing_m, spacing_m)  # the box and the footprints' reach beyond it
    g = HeightGrid(-500.0, -500.0, spacing_m, spacing_m, smooth.height_m(xs[:, None], xs[None, :]), "paper map")
    return TerrainMap(base=None, dem=g, peaks=(), cylinders=ref.cylinders)


@pytest.mark.parametrize("cost_c_m", [0.0, 400.0])
def test_paper_map_as_dem_gives_the_same_plan(cost_c_m: float) -> None:
    """Same formation on every leg and length within 1 % (measured: identical legs, 0.0 % at c = 0 and 400)."""
    a = _paper_plan(default_map(), cost_c_m)
    b = _paper_plan(paper_map_as_dem(), cost_c_m)
    assert [leg.formation for leg in a.legs] == [leg.formation for leg in b.legs]
    assert b.length_m == pytest.approx(a.length_m, rel=0.01)


def test_a_box_on_the_paper_map_changes_the_plan() -> None:
    """A building across the gap between the cylinders (the paper plan flies through it) forces another path."""
    ref = default_map()
    a = _paper_plan(ref)
    gap = Box(960.0, 1040.0, 960.0, 1040.0, 700.0)
    b = _paper_plan(dataclasses.replace(ref, boxes=(gap,)))
    assert b.length_m > a.length_m + 1.0 or [leg.formation for leg in a.legs] != [leg.formation for leg in b.legs]
    boxed = dataclasses.replace(ref, boxes=(gap,))
    for leg in b.legs:  # every leg clears the map with the box under dense sampling, in its guaranteed formation
        shape = F1 if leg.raw_formation == 1 else F2
        m = bruteforce_margin_m(boxed, shape, np.array(leg.start_m), leg.theta_rad, leg.psi_rad, leg.length_m, R_SAFE)
        assert m > -1e-6
    # the same check fails for the unboxed plan: it flies through the box
    worst = min(
        bruteforce_margin_m(
            boxed,
            F1 if leg.raw_formation == 1 else F2,
            np.array(leg.start_m),
            leg.theta_rad,
            leg.psi_rad,
            leg.length_m,
            R_SAFE,
        )
        for leg in a.legs
    )
    assert worst < 0
