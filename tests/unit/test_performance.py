"""Prescribed-performance envelope, error transformation and the decay-rate bound (sections 2 and 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.performance import Funnel, FunnelParams, min_decay_rate_per_s, transform


def test_envelope_follows_r11_and_chooses_sides_by_sign():
    f = Funnel.start(np.array([[20.0, -20.0, 0.0]]), 0.0, FunnelParams())
    np.testing.assert_allclose(f.varpi0_m, [[30.0, 30.0, 1.5]])
    np.testing.assert_allclose(f.l_up, [[1.0, 0.01, 1.0]])
    np.testing.assert_allclose(f.l_down, [[0.01, 1.0, 1.0]])
    w, wd = f.varpi(5.0)
    np.testing.assert_allclose(w[0, 0], 29.9 * math.exp(-3.0) + 0.1)
    np.testing.assert_allclose(wd[0, 0], -0.6 * 29.9 * math.exp(-3.0))
    lo, up = f.bounds(0.0)
    assert lo[0, 0] == pytest.approx(-0.3)  # the paper's "-0.4 m" is -l_down * varpi0 = -0.3 m by formula
    assert up[0, 1] == pytest.approx(0.3)


def test_transform_inverts_s_and_gain_is_derivative():
    f = Funnel.start(np.array([[20.0, -5.0, 0.0]]), 0.0, FunnelParams())
    w, _ = f.varpi(1.0)
    e = np.array([[10.0, -3.0, 0.4]])
    eps, r, clamped = transform(e, w, f)
    assert not clamped.any()
    s = (f.l_up * np.exp(eps) - f.l_down * np.exp(-eps)) / (np.exp(eps) + np.exp(-eps))  # R13
    np.testing.assert_allclose(w * s, e, rtol=1e-12)
    h = 1e-6
    eps2, _, _ = transform(e + h, w, f)
    np.testing.assert_allclose((eps2 - eps) / h, r, rtol=1e-4)
    # initial lambda = 1/1.5 gives eps0 = 0.354 whatever e0 (reconstruction 2.1)
    e0 = np.array([[20.0, -7.0, 0.0]])
    f0 = Funnel.start(e0, 0.0, FunnelParams())
    eps0, _, _ = transform(e0, f0.varpi(0.0)[0], f0)
    np.testing.assert_allclose(eps0[0, :2], [0.354, -0.354], atol=1e-3)  # mirrored for e0 < 0


def test_transform_clamps_and_reports_violations():
    f = Funnel.start(np.array([[20.0, 0.0, 0.0]]), 0.0, FunnelParams())
    w, _ = f.varpi(0.0)
    eps, r, clamped = transform(np.array([[40.0, 0.0, -5.0]]), w, f)
    assert clamped[0, 0] and clamped[0, 2] and not clamped[0, 1]
    assert np.isfinite(eps).all() and np.isfinite(r).all()


def test_p_bound_paper_and_natural():
    assert min_decay_rate_per_s(30.0, 0.1, 10.0, 0.02, 20.0, "paper") == pytest.approx(0.5700, abs=1e-4)
    assert min_decay_rate_per_s(30.0, 0.1, 10.0, 0.02, 20.0, "natural") == pytest.approx(0.4602, abs=1e-4)
    with pytest.raises(ValueError, match="delta"):
        min_decay_rate_per_s(7.5, 0.1, 10.0, 0.02, 5.0, "natural")


def test_funnel_params_validate():
    with pytest.raises(ValueError, match="varpi0_factor"):
        FunnelParams(varpi0_factor=0.9)
    with pytest.raises(ValueError, match="l_down"):
        FunnelParams(l_up=0.01, l_down=1.0)
