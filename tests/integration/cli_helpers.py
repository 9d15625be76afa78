"""Helpers shared by the CLI tests: a scenario file edited in one place, and the one-line error a bad input gives."""

from __future__ import annotations

from pathlib import Path

import pytest


def edited(tmp_path: Path, src: Path, old: str, new: str, name: str = "s.toml") -> str:
    """``src`` with its first ``old`` replaced by ``new``, written to tmp_path / name (``old`` must be there)."""
    text = src.read_text()
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return str(p)


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    """The captured stderr: exactly one ``formflight: error: ...`` line, no traceback, no "OK" on stdout."""
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("formflight: error: "), err
    assert "Traceback" not in cap.err and "OK" not in cap.out
    return err
