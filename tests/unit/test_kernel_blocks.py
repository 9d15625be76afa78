"""The blocked (vectorising) kernels give, bit for bit, what they give one UAV at a time.

guidance.kernel.formation_rows and sim.models.point_mass_kernel.rk4_point_mass_trig work on blocks of LANES UAVs
in passes over a scratch laid out by quantity; per UAV they must do the one-UAV operations, so a fleet spanning
several blocks (and a partial last block) flies exactly as each of its UAVs would alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from guidance.kernel import LANES, N_ISTATE, N_VIEW, S_RESETS, formation_step, pack_params
from guidance.leader import LeaderTrackingParams
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits
from sim.models import point_mass_kernel as pmk
from sim.models.point_mass_kernel import rk4_one, rk4_point_mass_trig

G = 9.8


def states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = np.empty((n, 6))
    x[:, :3] = rng.uniform(-200, 200, (n, 3))
    x[:, 3] = rng.uniform(25, 60, n)
    x[:, 4] = rng.uniform(-0.3, 0.3, n)
    x[:, 5] = rng.uniform(-np.pi, np.pi, n)
    return x


@pytest.mark.parametrize("n", [1, pmk.LANES - 1, pmk.LANES, pmk.LANES + 1, 3 * pmk.LANES + 5])
def test_blocked_rk4_is_rk4_one_for_every_uav(rng, n):
    x = states(rng, n)
    u = rng.normal(0, 8, (n, 3)) + [0.0, G, 0.0]
    fast = np.arange(n) % 7 == 3  # slow and turning hard: stage increments beyond the series (the libm step)
    x[fast, 3] = 5.0
    u[fast, 2] = 400.0
    trig = np.stack([np.cos(x[:, 4]), np.sin(x[:, 4]), np.cos(x[:, 5]), np.sin(x[:, 5])], axis=1)
    want = x.copy()
    for i in range(n):
        rk4_one(want, i, u[i, 0], u[i, 1], u[i, 2], 0.05, G, trig[i, 0], trig[i, 1], trig[i, 2], trig[i, 3])
    got = x.copy()
    rk4_point_mass_trig(got, u, 0.05, G, trig)
    np.testing.assert_array_equal(got, want)
    assert not np.array_equal(got, x)
    if fast.any():  # psi moved by more than 2 x 0.1 rad: the fallback ran
        assert (np.abs(got[fast, 5] - x[fast, 5]) > 0.2).all()


def repeating_views(rng: np.random.Generator, nf: int) -> np.ndarray:
    """Per-follower views drawn from a few (as on a lossy link): the same rows, rows with the same angles but
    another position, speed and rates, the same theta but another psi, and angles that differ only in the sign of a
    zero (sin(-0.0) = -0.0)."""
    pool = np.empty((3, N_VIEW))
    pool[:, :6] = states(rng, 3)
    pool[:, 6:] = rng.normal(0, 0.05, (3, 2))
    pool[2, 4] = 0.0
    views = pool[rng.integers(0, 3, nf)]
    views[5::7, :4] += rng.normal(0, 5.0, (len(views[5::7]), 4))  # same angles, another position and speed
    views[6::7, 6:] += 0.01  # same angles, other rates
    views[2::11, 5] += 0.3  # the same theta, another psi
    views[3::5, 4] = np.where(views[3::5, 4] == 0.0, -0.0, views[3::5, 4])
    return views


@pytest.mark.parametrize("shared", ["one", "each", "repeating"], ids=["one-view", "view-each", "views-repeat"])
@pytest.mark.parametrize(
    "params", [PpfcParams(), PpfcParams(cross_term=True, barrier_limit_mps=0.2), DsfcParams(cross_term=True)],
    ids=["ppfc", "ppfc-cross-clip", "dsfc-cross"],
)
def test_formation_step_on_a_fleet_is_each_follower_alone(rng, params, shared):
    """Several blocks and a partial one; a command, then kicks that push errors out of the envelope (resets).

    views-repeat: followers on equal views copy an earlier follower's frame (VIEW_MEMO): still each one's own bits.
    """
    nf = 2 * LANES + 7
    nv = 1 if shared == "one" else nf
    views = np.empty((nv, N_VIEW))
    views[:, :6] = states(rng, nv)
    views[:, 6:] = rng.normal(0, 0.05, (nv, 2))
    if shared == "repeating":
        views = repeating_views(rng, nf)
    shared = shared == "one"
    x_f = views[np.zeros(nf, dtype=int) if shared else np.arange(nf), :6] + np.concatenate(
        [rng.normal(0, 20, (nf, 3)), rng.normal(0, 0.05, (nf, 3))], axis=1)
    tables = rng.normal(0, 30, (1, nf, 3))
    prm, iprm = pack_params(params, OverloadLimits(), LeaderTrackingParams(), 0.05, G)

    def controller(m: int) -> list[np.ndarray]:
        return [np.zeros((m, 3)), np.zeros((4, m, 3)), np.zeros((m, 3)), np.zeros(N_ISTATE, dtype=np.int64)]

    fleet = controller(nf)
    alone = [controller(1) for _ in range(nf)]
    for step in range(6):
        t, cmd = step * 0.05, 0 if step == 0 else -1
        out = [np.empty((nf, 3)), np.empty((nf, 3)), np.empty((nf, 3)), np.empty((nf, 4))]
        formation_step(t, views, x_f, cmd, tables, *fleet[:3], fleet[3], prm, iprm, *out)
        for i in range(nf):
            one = [np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 4))]
            view_i = views[:1] if shared else views[i : i + 1]
            slots, funnel, filt, istate = alone[i]
            formation_step(t, view_i, x_f[i : i + 1], cmd, tables[:, i : i + 1], slots, funnel, filt, istate,
                           prm, iprm, *one)
            for got, want in zip(out, one, strict=True):
                np.testing.assert_array_equal(got[i : i + 1], want)
            np.testing.assert_array_equal(fleet[0][i], slots[0])
            np.testing.assert_array_equal(fleet[1][:, i], funnel[:, 0])
            np.testing.assert_array_equal(fleet[2][i], filt[0])
        x_f[:, :3] += rng.normal(0, 3.0, (nf, 3))  # kick the followers so errors leave the shrinking envelope
    assert fleet[3][S_RESETS] == sum(int(a[3][S_RESETS]) for a in alone)
    if isinstance(params, PpfcParams):
        assert fleet[3][S_RESETS] > 0
