"""Formation tables (follower slots in the leader trajectory frame) and their geometric checks."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Formation:
    """A named formation: offsets_m[i] = (x fwd, y up, z right) [m] of follower i+1 relative to the leader."""

    name: str
    offsets_m: tuple[tuple[float, float, float], ...]

    @property
    def n_followers(self) -> int:
        """Number of follower slots."""
        return len(self.offsets_m)

    def array(self) -> FloatArray:
        """Slots as an (nf, 3) array [m]."""
        return np.array(self.offsets_m, dtype=float).reshape(-1, 3)

    def with_leader(self) -> FloatArray:
        """(nf + 1, 3) positions including the leader at the origin (row 0)."""
        return np.vstack([np.zeros((1, 3)), self.array()])

    def closest_pair(self) -> tuple[float, int, int]:
        """Smallest distance between two members (leader = 0) and their indices."""
        pts = self.with_leader()
        n = len(pts)
        if n <= 200:
            d = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1))
            d[np.tril_indices(n)] = np.inf
            i, j = divmod(int(np.argmin(d)), n)
            return float(d[i, j]), i, j
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(pts).query(pts, k=2)  # k=2 always returns (n, 2) arrays
        dd, ii = np.asarray(dist, dtype=float), np.asarray(idx)
        i = int(np.argmin(dd[:, 1]))
        j = int(ii[i, 1])
        return float(dd[i, 1]), min(i, j), max(i, j)

    def contains(self, other: Formation) -> bool:
        """R31: every slot of ``other`` lies component-wise between the leader and this formation's slot."""
        a, b = self.array(), other.array()
        if a.shape != b.shape:
            return False
        same_side = (np.sign(a) == np.sign(b)) | (b == 0)
        return bool(np.all(same_side & (np.abs(b) <= np.abs(a))))


def transition_clearance_m(a: Formation, b: Formation, inflation_m: float = 0.0) -> tuple[float, int, int]:
    """Smallest box-to-box distance between members while switching a -> b (reconstruction 6.3).

    Each follower's box spans its two slots (inflated by ``inflation_m``); the leader is the point 0. This is
    conservative because the timing of each motion is ignored. Returns (distance, i, j) with leader = 0.
    """
    pa, pb = a.with_leader(), b.with_leader()
    lo = np.minimum(pa, pb) - inflation_m
    hi = np.maximum(pa, pb) + inflation_m
    lo[0] = hi[0] = 0.0
    best = (float("inf"), 0, 0)
    for i, j in itertools.combinations(range(len(pa)), 2):
        gap = np.maximum(0.0, np.maximum(lo[i] - hi[j], lo[j] - hi[i]))
        d = float(np.linalg.norm(gap))
        if d < best[0]:
            best = (d, i, j)
    return best
