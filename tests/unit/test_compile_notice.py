"""The compile notice: one line on a terminal at the first real numba compilation, nothing on a pipe."""

from __future__ import annotations

import io

import pytest

from sim.cli import notice


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def fresh(monkeypatch):
    state = {"installed": False, "said": False, "listener": None}
    monkeypatch.setattr(notice, "_state", state)
    yield
    if state["listener"] is not None:
        from numba.core import event

        event.unregister("numba:compile", state["listener"])


def _compile_something(k: int) -> None:
    from numba import njit

    njit(cache=False)(lambda a: a * k + 1)(2)  # a new function: a real compilation, never from the cache


def test_notice_once_on_a_terminal(fresh, monkeypatch):
    err = _Tty()
    monkeypatch.setattr("sys.stderr", err)
    notice.announce_compiles()
    notice.announce_compiles()  # installed once
    _compile_something(3)
    _compile_something(4)
    assert err.getvalue() == notice.NOTICE + "\n"


def test_no_notice_on_a_pipe(fresh, monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    notice.announce_compiles()
    _compile_something(5)
    assert err.getvalue() == "" and not notice._state["installed"]
