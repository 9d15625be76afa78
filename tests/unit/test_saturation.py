"""Overload saturation (reconstruction 2.3): readings B (manoeuvre) and A (total)."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.saturation import OverloadLimits, accel_ratio, saturate

G = 9.8


def test_reading_b_is_centred_on_gravity_trim():
    lim = OverloadLimits()
    th = np.array([0.0, 0.2])
    u = np.array([[100.0, 100.0, -100.0], [-100.0, -100.0, 3.0]])
    s = saturate(u, th, lim)
    np.testing.assert_allclose(s[0], [0.8 * G, G + 1.5 * G, -1.5 * G])
    np.testing.assert_allclose(s[1], [G * np.sin(0.2) - 0.8 * G, G * np.cos(0.2) - 1.5 * G, 3.0])
    assert accel_ratio(s, th, lim).max() == pytest.approx(1.0)


def test_reading_a_limits_total_force():
    lim = OverloadLimits(saturation="total")
    s = saturate(np.array([[0.0, 30.0, 0.0]]), np.array([0.0]), lim)
    np.testing.assert_allclose(s, [[0.0, 1.5 * G, 0.0]])
    # level flight already uses n_y = 1 of the 1.5 available
    assert accel_ratio(np.array([[0.0, G, 0.0]]), np.array([0.0]), lim)[0, 1] == pytest.approx(1 / 1.5)


def test_inside_box_untouched():
    lim = OverloadLimits()
    u = np.array([[1.0, 12.0, -4.0]])
    np.testing.assert_array_equal(saturate(u, np.array([0.05]), lim), u)
