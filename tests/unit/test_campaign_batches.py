"""How the campaign engine cuts cases into Dask tasks (no cluster: a stand-in client and futures)."""

from __future__ import annotations

from typing import Any

import pytest
from distributed import KilledWorker

from sim.experiments.campaign.engine import (
    MAX_BATCH,
    TAIL_S,
    TASK_TARGET_S,
    WORKER_LOST,
    CaseResult,
    CaseTask,
    _Batcher,
    run_batch,
)
from sim.experiments.campaign.spec import Case


class _Client:
    def __init__(self, allowed_failures: int, threads: int = 2) -> None:
        self.af, self.threads = allowed_failures, threads

    def run_on_scheduler(self, fn: Any) -> int:
        return self.af

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": {f"w{i}": {"nthreads": 1} for i in range(self.threads)}}


class _Done:
    def __init__(self, items: list[tuple[CaseTask, int]], wall_s: float) -> None:
        self.items, self.wall_s = items, wall_s

    def result(self) -> list[CaseResult]:
        return [CaseResult(t.case.index, t.case.hash, "completed", "", None, self.wall_s, "w") for t, _ in self.items]


class _Worker:
    address = "tcp://127.0.0.1:1"


class _Killed:
    def result(self) -> None:
        raise KilledWorker("k", _Worker(), 0)  # type: ignore[arg-type]


def _tasks(n: int) -> list[CaseTask]:
    return [CaseTask(Case(i, 0, i, i, (), f"{i:064x}"), "point-mass", None, None) for i in range(n)]


def _drain(b: _Batcher, wall_s: float) -> list[list[int]]:
    batches = []
    while items := b.take():
        batches.append([t.case.index for t, _ in items])
        b.finished(_Done(items, wall_s), items)
    return batches


def test_short_cases_are_batched_every_case_once_in_order_and_the_batches_shrink() -> None:
    b = _Batcher(_tasks(200), _Client(0), None)
    assert b.in_flight() == 4
    batches = _drain(b, 0.015)
    assert [i for batch in batches for i in batch] == list(range(200))
    sizes = [len(x) for x in batches]
    assert sizes[0] == 1  # nothing measured yet
    assert sizes[1] == min(int(TASK_TARGET_S / 0.015), MAX_BATCH, 199 // 4)
    assert max(sizes) > 10 and sizes[1:] == sorted(sizes[1:], reverse=True)
    tail = int(TAIL_S / 0.015)  # the shrinking stops at TAIL_S of work (but the last batch takes what is left)
    assert min(sizes[1:-1]) == tail and sizes[-1] <= tail


def test_one_worker_thread_gets_no_shrinking_tail() -> None:
    b = _Batcher(_tasks(60), _Client(0, threads=1), None)
    assert b.in_flight() == 2
    k = int(TASK_TARGET_S / 0.015)
    assert [len(x) for x in _drain(b, 0.015)] == [1] + [k] * (59 // k) + ([59 % k] if 59 % k else [])


def test_short_tasks_are_queued_deeper() -> None:
    b = _Batcher(_tasks(50), _Client(0, threads=2), 1)
    assert b.in_flight() == 4  # nothing measured: two per thread
    items = b.take()
    b.finished(_Done(items, 0.01), items)  # 10 ms tasks: 0.1 s of work is 10 per thread
    assert b.in_flight() == 20
    long = _Batcher(_tasks(50), _Client(0, threads=2), 1)
    items = long.take()
    long.finished(_Done(items, 0.5), items)
    assert long.in_flight() == 4


def test_long_cases_and_a_fixed_batch() -> None:
    assert {len(x) for x in _drain(_Batcher(_tasks(40), _Client(0), None), 0.6)} == {1}  # 6-DOF: a task each
    assert [len(x) for x in _drain(_Batcher(_tasks(10), _Client(0), 4), 0.6)] == [4, 4, 2]


@pytest.mark.parametrize(("allowed_failures", "single_retries"), [(0, 1), (1, 0), (3, 0)])
def test_a_dead_batch_is_flown_again_one_case_per_task(allowed_failures: int, single_retries: int) -> None:
    b = _Batcher(_tasks(6), _Client(allowed_failures), 3)
    items = b.take()
    assert b.finished(_Killed(), items) == []  # no record yet: each case goes again, alone, first in line
    again = [b.take() for _ in range(3)]
    assert [[t.case.index for t, _ in x] for x in again] == [[0], [1], [2]]
    # the retried case dies again: lost (it was tried twice)
    lost = b.finished(_Killed(), again[0])
    assert len(lost) == 1 and lost[0].outcome == WORKER_LOST and lost[0].index == 0 and lost[0].attempts == 2
    # a case alone in its task from the start: retried by the engine only when Dask does not retry (0 allowed)
    single = _Batcher(_tasks(1), _Client(allowed_failures), 1)
    first = single.take()
    out = single.finished(_Killed(), first)
    assert (out == []) == (single_retries == 1)
    if single_retries:
        assert [t.case.index for t, _ in single.take()] == [0]


def test_a_raising_case_in_a_batch_is_its_own_error() -> None:
    def case_fn(base: Any, task: CaseTask) -> CaseResult:
        if task.case.index == 1:
            raise RuntimeError("boom")
        return CaseResult(task.case.index, task.case.hash, "completed", "", None, 0.01, "w")

    out = run_batch(case_fn, {}, _tasks(3))
    assert [r.outcome for r in out] == ["completed", "error", "completed"]
    assert out[1].detail == "RuntimeError: boom" and out[1].index == 1
