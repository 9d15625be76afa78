"""Point-mass model (R2-R3): dynamics, integrator, fleet vectorisation."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from sim.models.integrate import rk4_step
from sim.models.point_mass import PointMassModel, point_mass_rhs

G = 9.8


def _random_fleet(rng, n):
    x = np.zeros((n, 6))
    x[:, :3] = rng.uniform(-500, 500, (n, 3))
    x[:, 3] = rng.uniform(30, 45, n)
    x[:, 4] = rng.uniform(-0.3, 0.3, n)
    x[:, 5] = rng.uniform(-3, 3, n)
    u = rng.uniform(-10, 20, (n, 3))
    return x, u


def test_fleet_rhs_matches_per_uav_loop(rng):
    x, u = _random_fleet(rng, 50)
    whole = point_mass_rhs(x, u, G)
    for i in range(50):
        np.testing.assert_allclose(whole[i], point_mass_rhs(x[i : i + 1], u[i : i + 1], G)[0], rtol=1e-14)


def test_level_flight_trim_is_steady():
    x0 = np.array([[0.0, 100.0, 0.0, 40.0, 0.0, 0.0]])
    m = PointMassModel(1, G)
    m.reset(x0, None, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    for _ in range(400):
        x = m.step(np.array([[0.0, G, 0.0]]), 0.025)
    np.testing.assert_allclose(x[0], [400.0, 100.0, 0.0, 40.0, 0.0, 0.0], atol=1e-9)


def test_positive_az_turns_right():
    x = np.array([[0.0, 0.0, 0.0, 40.0, 0.0, 0.0]])
    for _ in range(100):
        x = rk4_step(point_mass_rhs, x, np.array([[0.0, G, 5.0]]), 0.02, G)
    assert x[0, 2] > 0 and x[0, 5] < 0  # moved to +z (right), heading decreased


def test_rk4_agrees_with_solve_ivp(rng):
    x, _ = _random_fleet(rng, 3)
    u = np.array([[0.5, G + 1.0, 2.0], [-0.5, G - 1.0, -3.0], [1.0, G, 4.0]])
    ref = solve_ivp(
        lambda t, y: point_mass_rhs(y.reshape(3, 6), u, G).ravel(), (0, 5), x.ravel(), rtol=1e-11, atol=1e-9
    ).y[:, -1]
    y = x.copy()
    for _ in range(200):
        y = rk4_step(point_mass_rhs, y, u, 0.025, G)
    np.testing.assert_allclose(y.ravel(), ref, rtol=1e-6, atol=1e-5)
