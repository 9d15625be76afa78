"""The runner pauses Python's cyclic garbage collector while it flies, and gives it back as it found it."""

from __future__ import annotations

import gc
import threading

import pytest

from sim.runner import gc_paused


def test_gc_off_inside_and_restored_after() -> None:
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()


def test_gc_left_off_when_the_caller_had_it_off() -> None:
    gc.disable()
    try:
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_restored_after_an_exception() -> None:
    with pytest.raises(RuntimeError), gc_paused():
        raise RuntimeError("diverged")
    assert gc.isenabled()


def test_nested_threads_keep_it_off_until_the_last_one_ends() -> None:
    inside, release, seen = threading.Event(), threading.Event(), []

    def other() -> None:
        with gc_paused():
            inside.set()
            release.wait(5.0)

    t = threading.Thread(target=other)
    t.start()
    assert inside.wait(5.0)
    with gc_paused():
        pass
    seen.append(gc.isenabled())  # the other thread still flies: still off
    release.set()
    t.join(5.0)
    assert seen == [False]
    assert gc.isenabled()


def test_a_run_flies_with_it_off(monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.runner as runner
    from sim.scenario import load_scenario, with_overrides

    states = []
    orig = runner._fly

    def spy(*a, **k):  # type: ignore[no-untyped-def]
        states.append(gc.isenabled())
        return orig(*a, **k)

    monkeypatch.setattr(runner, "_fly", spy)
    runner.run_scenario(with_overrides(load_scenario("paper_scenario1"), **{"scenario.duration_s": 1.0}))
    assert states == [False] and gc.isenabled()
