"""sim.metrics' pair distances from the i < j pairs only, against the full distance matrix they replaced (the same
bits, the same first closest pair on ties), and the Proximity record the exact check and the summary share."""

from __future__ import annotations

import numpy as np
import pytest

from planner.terrain import default_map
from sim.metrics import Proximity, closest_pairs, nearest_neighbour_m


def _full_matrix(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The previous implementation: the (T, n, n) matrix, its diagonal at inf."""
    t_n, n = p.shape[:2]
    d = np.sqrt(((p[:, :, None, :] - p[:, None, :, :]) ** 2).sum(-1))
    idx = np.arange(n)
    d[:, idx, idx] = np.inf
    flat = d.reshape(t_n, -1).argmin(axis=1)
    i, j = np.divmod(flat, n)
    return d.reshape(t_n, -1)[np.arange(t_n), flat], np.minimum(i, j), np.maximum(i, j), d.min(axis=2)


@pytest.mark.parametrize("n", [2, 3, 7, 20, 48])
def test_pairs_give_the_full_matrix_bits(n: int) -> None:
    rng = np.random.default_rng(n)
    p = rng.normal(0.0, 50.0, (300, n, 3)) + rng.uniform(-1e4, 1e4, (1, n, 3))
    p[::7, 1] = p[::7, 0]  # coincident points
    p[::5, -1] = p[::5, 0] + (p[::5, 1] - p[::5, 0])[:, ::-1] * np.array([1.0, 1.0, 1.0])  # ties between pairs
    p[3, :, :] = 0.0  # every pair tied at 0
    dmin, pi, pj = closest_pairs(p)
    ref_d, ref_i, ref_j, ref_nn = _full_matrix(p)
    assert np.array_equal(dmin, ref_d) and np.array_equal(pi, ref_i) and np.array_equal(pj, ref_j)
    assert np.array_equal(nearest_neighbour_m(p), ref_nn)
    prox = Proximity.of(np.concatenate([p, np.zeros((300, n, 3))], axis=-1), default_map())
    assert np.array_equal(prox.closest_m, ref_d) and np.array_equal(prox.nearest_m, ref_nn)
    assert np.array_equal(prox.clearance_m, default_map().clearance_m(p))
    assert pi[3] == 0 and pj[3] == 1  # all tied: the first pair, as the full matrix's first argmin


def test_nan_states_pick_the_same_pair() -> None:
    p = np.random.default_rng(1).normal(size=(4, 5, 3))
    p[1, 2] = np.nan
    d, i, j = closest_pairs(p)
    ref_d, ref_i, ref_j, _ = _full_matrix(p)
    assert np.array_equal(i, ref_i) and np.array_equal(j, ref_j)
    assert np.array_equal(np.isnan(d), np.isnan(ref_d))


def test_head_and_validation() -> None:
    x = np.random.default_rng(2).normal(0.0, 30.0, (10, 4, 6)) + np.array([0.0, 200.0, 0.0, 0, 0, 0])
    prox = Proximity.of(x, default_map())
    h = prox.head(4)
    assert h.closest_m.shape == (4,) and h.clearance_m.shape == (4, 4)
    assert np.array_equal(h.nearest_m, prox.nearest_m[:4])
    with pytest.raises(ValueError, match="Proximity"):
        Proximity(prox.closest_m, prox.closest_i, prox.closest_j, prox.nearest_m[:3], prox.clearance_m)
