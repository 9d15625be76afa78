"""B-spline smoothing and the leader reference (reconstruction section 10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.leader import ReferencePoint
from planner.plan import PlannerConfig, plan_paper_example
from planner.smoothing import SmoothedPath, SplineLeaderReference, densified_control_points, polyline_distance_m

WPS = np.array([[0.0, 100.0, 0.0], [400.0, 100.0, 0.0], [786.4, 203.5, -103.5], [1186.4, 203.5, -103.5]])


def test_control_polygon_has_quarter_points() -> None:
    c = densified_control_points(WPS[:2])
    assert c.tolist() == [[0, 100, 0], [100, 100, 0], [300, 100, 0], [400, 100, 0]]


def test_curve_ends_at_the_waypoints_and_stays_close() -> None:
    path = SmoothedPath(WPS)
    p, _, _ = path.geometry(np.array([0.0, path.length_m]))
    assert np.allclose(p, WPS[[0, -1]], atol=1e-6)
    s = np.linspace(0, path.length_m, 500)
    dev = polyline_distance_m(path.geometry(s)[0], WPS)
    assert dev.max() < 15.0
    assert path.length_m < np.sum(np.linalg.norm(np.diff(WPS, axis=0), axis=1)) + 1e-6


def test_reference_is_consistent_by_finite_differences() -> None:
    ref = SplineLeaderReference(SmoothedPath(WPS), 40.0)
    t = np.linspace(1.0, ref.duration_s - 1.0, 50)
    h = 1e-3
    p0, v0, a0 = ref.sample_many(t)
    pp, vp, _ = ref.sample_many(t + h)
    pm, vm, _ = ref.sample_many(t - h)
    assert np.allclose(np.linalg.norm(v0, axis=1), 40.0, rtol=1e-9)
    assert np.allclose((pp - pm) / (2 * h), v0, atol=2e-3)
    assert np.allclose((vp - vm) / (2 * h), a0, atol=2e-2)
    th, ps, thd, psd = ref.angles(t)
    thp, psp, _, _ = ref.angles(t + h)
    thm, psm, _, _ = ref.angles(t - h)
    assert np.allclose((thp - thm) / (2 * h), thd, atol=1e-4)
    assert np.allclose((psp - psm) / (2 * h), psd, atol=1e-4)


def test_reference_protocol_and_end_hold() -> None:
    ref = SplineLeaderReference(SmoothedPath(WPS), 40.0)
    r = ref.sample(0.0)
    assert isinstance(r, ReferencePoint)
    assert np.allclose(r.p_m, WPS[0])
    end = ref.sample(ref.duration_s)
    later = ref.sample(ref.duration_s + 2.0)
    assert np.allclose(end.p_m, WPS[-1], atol=1e-6)
    assert np.allclose(later.v_mps, end.v_mps) and np.allclose(later.a_mps2, 0.0)
    assert np.allclose(later.p_m, end.p_m + 2.0 * end.v_mps)
    assert ref.duration_s == pytest.approx(ref.path.length_m / 40.0)
    with pytest.raises(ValueError, match="speed_mps"):
        SplineLeaderReference(SmoothedPath(WPS), 0.0)


def test_detour_smoothing_matches_reconstruction_checks() -> None:
    sm = plan_paper_example(cfg=PlannerConfig(cost_c_m=400.0)).smoothing
    assert sm.max_deviation_m < 10.0  # < R_safe (reconstruction: 6.0 m)
    assert sm.max_curvature_per_m < sm.curvature_limit_per_m  # reconstruction: 0.0038 < 0.0092 1/m
    assert math.degrees(sm.max_abs_theta_rad) < 15.5  # reconstruction: 15.1 deg
    assert sm.clearance_ok


def test_recheck_resolves_raster_pessimism_by_brute_force() -> None:
    """A coarser raster flags curve samples near the peaks; dense sampling of the analytic map clears them."""
    sm = plan_paper_example(cfg=PlannerConfig(cost_c_m=400.0, footprint_raster_m=5.0)).smoothing
    assert sm.n_flagged_samples > 0
    assert sm.min_flagged_margin_m > 0.0
    assert sm.clearance_ok and sm.n_unsafe_samples == 0
