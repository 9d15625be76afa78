"""The sparse A*'s open list pops exactly what the plain-array version before the issue-14 speed work popped.

Tied ranks are common in the search (equal-cost lattice nodes) and the order they pop in decides which of two
equal-cost paths is returned, so the buffered open list must reproduce the previous one id for id, tie order
included; ``_ArrayOpenList`` below is that version verbatim (commit d19a8f3).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from planner.sparse_astar import _kth_smallest, _OpenList


class _ArrayOpenList:
    """The previous open list: front/back as plain arrays and chunk lists (reference)."""

    FRONT = 4096

    def __init__(self) -> None:
        self.f_ids = np.empty(0, dtype=np.int64)
        self.f_rank = np.empty(0)
        self.b_ids: list[npt.NDArray[np.int64]] = []
        self.b_rank: list[npt.NDArray[np.float64]] = []
        self.thr = math.inf

    def push(self, ids: npt.NDArray[np.int64], rank: npt.NDArray[np.float64]) -> None:
        lo = rank <= self.thr
        if lo.all():
            self.f_ids = np.concatenate([self.f_ids, ids])
            self.f_rank = np.concatenate([self.f_rank, rank])
            if self.f_ids.size > 8 * self.FRONT:
                self._split(self.f_ids, self.f_rank, self.FRONT)
            return
        hi = ~lo
        self.b_ids.append(ids[hi])
        self.b_rank.append(rank[hi])
        if lo.any():
            self.f_ids = np.concatenate([self.f_ids, ids[lo]])
            self.f_rank = np.concatenate([self.f_rank, rank[lo]])

    def _split(self, ids: npt.NDArray[np.int64], rank: npt.NDArray[np.float64], keep: int) -> None:
        part = np.argpartition(rank, keep)
        t = float(rank[part[keep]])
        lo = rank <= t
        self.f_ids, self.f_rank = ids[lo], rank[lo]
        hi = ~lo
        if hi.any():
            self.b_ids.append(ids[hi])
            self.b_rank.append(rank[hi])
        self.thr = t

    def pop(self, n: int) -> npt.NDArray[np.int64]:
        if self.f_ids.size < n and self.b_ids:
            ids = np.concatenate([self.f_ids, *self.b_ids])
            rank = np.concatenate([self.f_rank, *self.b_rank])
            self.b_ids, self.b_rank = [], []
            keep = max(self.FRONT, 2 * n)
            if ids.size <= keep + 1:
                self.f_ids, self.f_rank, self.thr = ids, rank, math.inf
            else:
                self._split(ids, rank, keep)
        fr = self.f_rank
        if n < fr.size:
            part = np.argpartition(fr, n - 1)
            take, rest = part[:n], part[n:]
            take = take[np.argsort(fr[take], kind="stable")]
            out = self.f_ids[take]
            self.f_ids, self.f_rank = self.f_ids[rest], fr[rest]
            return out
        order = np.argsort(fr, kind="stable")
        out = self.f_ids[order]
        self.f_ids, self.f_rank = np.empty(0, dtype=np.int64), np.empty(0)
        return out


@pytest.mark.parametrize("seed", range(4))
def test_open_list_pops_the_same_ids_as_the_array_version(seed: int) -> None:
    """Growing ranks (as f-values grow) rounded to few values: many ties, trims and refills of the front."""
    rng = np.random.default_rng(seed)
    new, ref = _OpenList(), _ArrayOpenList()
    nxt = 0
    refills = 0
    for step in range(400):
        n_push = int(rng.integers(0, 3000))
        ids = np.arange(nxt, nxt + n_push, dtype=np.int64)
        rank = np.round(rng.uniform(0.0, 50.0, n_push) + 0.05 * step, 1 if seed % 2 else 0)
        nxt += n_push
        new.push(ids, rank)
        ref.push(ids, rank)
        n_pop = int(rng.choice([1, 8, 64, 1024]))
        refills += int(ref.f_ids.size < n_pop and bool(ref.b_ids))
        got, want = new.pop(n_pop), ref.pop(n_pop)
        assert np.array_equal(got, want), f"step {step}: popped ids differ"
        assert new.size == ref.f_ids.size + sum(b.size for b in ref.b_ids)
    assert refills > 5


def test_kth_smallest_matches_partition() -> None:
    rng = np.random.default_rng(9)
    for n, k in ((10, 3), (5000, 4096), (300_000, 4096), (300_000, 8191), (100_000, 0)):
        r = np.round(rng.exponential(1000.0, n), 0)
        assert _kth_smallest(r, k) == np.partition(r, k)[k]


class _CompiledOpenList:
    """The compiled search's open list (planner.astar_kernel), driven the way run_search drives it."""

    def __init__(self, capacity: int) -> None:
        self.fi, self.fr = np.empty(capacity, dtype=np.int64), np.empty(capacity)
        self.bi, self.br = np.empty(capacity, dtype=np.int64), np.empty(capacity)
        self.olc = np.zeros(4, dtype=np.int64)
        self.olf = np.array([math.inf])

    @property
    def size(self) -> int:
        return int(self.olc[0] + self.olc[1])

    def push(self, ids: npt.NDArray[np.int64], rank: npt.NDArray[np.float64]) -> None:
        from planner import astar_kernel as ak

        ak._push(ids, rank, self.olc, self.olf, self.fi, self.fr, self.bi, self.br, _OpenList.FRONT)

    def pop(self, n: int) -> npt.NDArray[np.int64]:
        from planner import astar_kernel as ak

        if self.olc[0] < n and self.olc[1] > 0:
            ak._refill(n, self.olc, self.olf, self.fi, self.fr, self.bi, self.br, _OpenList.FRONT)
        nf = int(self.olc[0])
        if n < nf:
            part = np.argpartition(self.fr[:nf], n - 1)  # what sparse_astar computes for RUN_PARTITION
            out: npt.NDArray[np.int64] = ak._take(part, n, self.olc, self.fi, self.fr)
            return out
        out = ak._take_all(self.olc, self.fi, self.fr)
        return out


@pytest.mark.parametrize("seed", range(3))
def test_compiled_open_list_pops_the_same_ids(seed: int) -> None:
    """The compiled search's open list against _OpenList, with many ties, splits of the front and refills."""
    rng = np.random.default_rng(100 + seed)
    new, ref = _CompiledOpenList(1_000_000), _OpenList()
    nxt = 0
    splits = refills = 0
    for step in range(600):
        n_push = int(rng.integers(0, 3000))
        ids = np.arange(nxt, nxt + n_push, dtype=np.int64)
        rank = np.round(rng.uniform(0.0, 50.0, n_push) + 0.05 * step, 1 if seed % 2 else 0)
        nxt += n_push
        thr_before = ref.thr
        if n_push:
            new.push(ids, rank)
            ref.push(ids, rank)
        splits += int(ref.thr != thr_before)  # the front grew too large and was trimmed
        n_pop = int(rng.choice([1, 8, 64, 1024, 4096]))
        refills += int(ref._nf < n_pop and ref._nb > 0)
        got, want = new.pop(n_pop), ref.pop(n_pop)
        assert np.array_equal(got, want), f"step {step}: popped ids differ"
        assert new.size == ref.size
        assert new.olf[0] == ref.thr
    assert splits >= 1 and refills >= 2, (splits, refills)
