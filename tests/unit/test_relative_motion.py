"""Relative motion model (reconstruction 1.2-1.3 and section 12 checks)."""

from __future__ import annotations

import math

import numpy as np

from guidance.relative import LeaderInfo, follower_force_from_leader_axes, g2_matrix, relative_state
from sim.models.integrate import rk4_step
from sim.models.point_mass import angle_rates, point_mass_rhs

G = 9.8


def _states(rng, n):
    xf = np.zeros((n, 6))
    xf[:, :3] = rng.uniform(-100, 100, (n, 3))
    xf[:, 3] = rng.uniform(30, 50, n)
    xf[:, 4] = rng.uniform(-0.4, 0.4, n)
    xf[:, 5] = rng.uniform(-1, 1, n)
    return xf


def test_f1_plus_x2_equals_scalar_relative_kinematics_r5(rng):
    for _ in range(50):
        th_l, ps_l = rng.uniform(-0.4, 0.4), rng.uniform(-3, 3)
        thd, psd = rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)
        v_l = rng.uniform(30, 50)
        lead = LeaderInfo(rng.uniform(-50, 50, 3), v_l, th_l, ps_l, thd, psd)
        xf = _states(rng, 4)
        rel = relative_state(lead, xf, G)
        got = rel.f1_mps + rel.x2_mps
        x, y, z = rel.x1_m.T
        v_f, th_f, dps = xf[:, 3], xf[:, 4], xf[:, 5] - ps_l
        ctl, stl = math.cos(th_l), math.sin(th_l)
        exp = np.stack(
            [
                v_f * (ctl * np.cos(th_f) * np.cos(dps) + stl * np.sin(th_f)) - v_l + thd * y - psd * ctl * z,
                v_f * (ctl * np.sin(th_f) - stl * np.cos(th_f) * np.cos(dps)) - thd * x + psd * stl * z,
                -v_f * np.cos(th_f) * np.sin(dps) + psd * ctl * x - psd * stl * y,
            ],
            axis=1,
        )
        np.testing.assert_allclose(got, exp, atol=1e-10)


def test_g2_is_a_rotation_and_matches_elementwise_product(rng):
    lead = LeaderInfo(np.zeros(3), 40.0, 0.2, -0.7, 0.0, 0.0)
    xf = _states(rng, 6)
    rel = relative_state(lead, xf, G)
    g2 = g2_matrix(rel.c_l, rel.theta_f_rad, rel.psi_f_rad)
    for m in g2:
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    w = rng.normal(size=(6, 3))
    u = follower_force_from_leader_axes(w, rel)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", g2, w), u, atol=1e-12)  # u = G2^T w


def test_cascade_derivatives_match_inertial_simulation(rng):
    """Finite-difference X1 and X2 from an inertial two-body simulation agree with F1 + X2 and F2 + G2 u."""
    x = np.zeros((2, 6))
    x[0] = [0, 100, 0, 40, 0.1, 0.3]
    x[1] = [-30, 90, 20, 42, 0.05, 0.25]
    u = np.array([[G * math.sin(0.1) + 0.5, G * math.cos(0.1) + 1.0, 2.0], [1.0, 11.0, -3.0]])
    dt = 1e-4

    def rel_of(xx):
        thd, psd = angle_rates(xx[:1], u[:1], G)
        lead = LeaderInfo(xx[0, :3], xx[0, 3], xx[0, 4], xx[0, 5], float(thd[0]), float(psd[0]))
        return relative_state(lead, xx[1:], G)

    r0 = rel_of(x)
    xp = rk4_step(point_mass_rhs, x, u, dt, G)
    xm = rk4_step(point_mass_rhs, x, u, -dt, G)
    rp, rm = rel_of(xp), rel_of(xm)
    dx1 = (rp.x1_m - rm.x1_m) / (2 * dt)
    dx2 = (rp.x2_mps - rm.x2_mps) / (2 * dt)
    np.testing.assert_allclose(dx1, r0.f1_mps + r0.x2_mps, rtol=1e-5, atol=1e-6)
    g2 = g2_matrix(r0.c_l, r0.theta_f_rad, r0.psi_f_rad)
    np.testing.assert_allclose(dx2, r0.f2_mps2 + np.einsum("nij,nj->ni", g2, u[1:]), rtol=1e-5, atol=1e-5)
