"""The sparse A*'s open list pops exactly what a plain-array open list with a stable selection pops.

Tied ranks are common in the search (equal-cost lattice nodes) and the order they pop in decides which of two
equal-cost paths is returned, so the buffered open list must reproduce the plain one id for id, tie order
included. ``_ArrayOpenList`` below is the version of commit d19a8f3 with its pop's np.argpartition replaced by
the definition the search now follows on every machine: the n smallest by (rank, position in the front).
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
            order = np.argsort(fr, kind="stable")  # by rank, ties by position: the definition
            take, rest = order[:n], np.sort(order[n:])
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


@pytest.mark.parametrize("seed", range(3))
def test_stable_selection_is_the_n_smallest_by_rank_then_position(seed: int) -> None:
    """numpy and compiled selections: the n smallest by (rank, position), the rest ascending; ties the earlier."""
    from planner import astar_kernel as ak
    from planner.sparse_astar import stable_selection

    rng = np.random.default_rng(seed)
    for _ in range(50):
        m = int(rng.integers(2, 3000))
        rank = np.round(rng.uniform(0.0, 5.0, m), 0)  # few distinct values: ties everywhere
        n = int(rng.integers(1, m))
        take, rest = stable_selection(rank, n)
        order = np.argsort(rank, kind="stable")
        assert np.array_equal(np.sort(take), np.sort(order[:n])) and np.array_equal(rest, np.sort(order[n:]))
        part = ak._stable_selection(rank, m, n)
        assert np.array_equal(part[:n], take) and np.array_equal(part[n:], rest)
    # ties at the threshold: the earlier positions are taken
    take, rest = stable_selection(np.array([1.0, 0.0, 1.0, 1.0, 0.0]), 3)
    assert take.tolist() == [0, 1, 4] and rest.tolist() == [2, 3]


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
            part = ak._stable_selection(self.fr, nf, n)  # what run_search selects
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
