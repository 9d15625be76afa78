"""Frames: every conversion is written once (sim/frames.py) and tested here."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.frames import trajectory_rotation, velocity_paper
from sim.frames import (
    GeoOrigin,
    course_from_psi,
    geodetic_from_ned,
    ned_from_geodetic,
    ned_from_paper,
    paper_from_ned,
    psi_from_course,
)

angles = st.floats(-1.4, 1.4)
headings = st.floats(-math.pi, math.pi)


@given(angles, headings)
@settings(max_examples=60, deadline=None)
def test_rotation_is_proper_and_first_row_is_velocity_direction(theta, psi):
    c = trajectory_rotation(theta, psi)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(c) - 1.0) < 1e-12
    v = velocity_paper(np.array(1.0), np.array(theta), np.array(psi))
    np.testing.assert_allclose(c[0], v, atol=1e-12)
    # z axis = x cross y (right-handed trajectory frame)
    np.testing.assert_allclose(np.cross(c[0], c[1]), c[2], atol=1e-12)


def test_vectorised_rotation_matches_scalar():
    th = np.array([0.1, -0.3, 0.5])
    ps = np.array([1.0, -2.0, 0.2])
    cs = trajectory_rotation(th, ps)
    for i in range(3):
        np.testing.assert_allclose(cs[i], trajectory_rotation(float(th[i]), float(ps[i])), atol=1e-15)


def test_positive_psi_turns_left_and_ned_mapping():
    # psi > 0 rotates x towards -z (left): the velocity has a negative z (west) component
    v = velocity_paper(np.array(40.0), np.array(0.0), np.array(0.3))
    assert v[2] < 0
    ned = ned_from_paper(v)
    assert ned[1] < 0  # heading west of north
    chi = math.atan2(ned[1], ned[0])
    assert math.isclose(chi, course_from_psi(0.3), abs_tol=1e-12)
    assert psi_from_course(course_from_psi(0.7)) == 0.7
    # up in the paper frame is -down in NED
    np.testing.assert_allclose(ned_from_paper(np.array([0.0, 5.0, 0.0])), [0.0, 0.0, -5.0])


@given(st.lists(st.floats(-5e3, 5e3), min_size=3, max_size=3))
@settings(max_examples=50, deadline=None)
def test_paper_ned_roundtrip(p):
    p = np.array(p)
    np.testing.assert_allclose(paper_from_ned(ned_from_paper(p)), p)


@given(st.floats(-3e3, 3e3), st.floats(-3e3, 3e3), st.floats(-500, 500))
@settings(max_examples=50, deadline=None)
def test_geodetic_roundtrip(n, e, d):
    o = GeoOrigin(47.4, 8.5, 400.0)
    lat, lon, alt = geodetic_from_ned(np.array([n, e, d]), o)
    back = ned_from_geodetic(lat, lon, alt, o)
    np.testing.assert_allclose(back, [n, e, d], atol=1e-6)


def test_geodetic_scale_one_degree_of_latitude():
    o = GeoOrigin(0.0, 0.0, 0.0)
    lat, lon, alt = geodetic_from_ned(np.array([110574.0, 0.0, -10.0]), o)
    assert abs(lat - 1.0) < 2e-3  # ~110.57 km per degree at the equator
    assert alt == 10.0
