"""Formation-transition rule (R42, paper Fig. 9) on hand-made leg sequences."""

from __future__ import annotations

import pytest

from planner.transition import commanded_formations, fill_single_f1, formation_commands


def test_single_f1_between_f2_becomes_f2() -> None:
    assert fill_single_f1([1, 2, 1, 2, 1]) == [1, 2, 2, 2, 1]
    assert fill_single_f1([2, 1, 1, 2]) == [2, 1, 1, 2]  # two F1 legs stay
    assert fill_single_f1([1, 2, 1]) == [1, 2, 1]  # the goal leg is not between two F2 legs


def test_f2_commanded_one_leg_early_and_f1_after_the_run() -> None:
    raw = [1, 1, 1, 2, 1, 1, 1]  # reconstruction prototype, c = 0
    assert commanded_formations(raw) == [1, 1, 2, 2, 1, 1, 1]
    starts = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    assert formation_commands(raw, starts) == [(20.0, 2), (40.0, 1)]


def test_first_leg_f2_starts_in_f2() -> None:
    assert formation_commands([2, 2, 1], [0.0, 10.0, 20.0]) == [(0.0, 2), (20.0, 1)]


def test_f1_f2_at_start_commands_at_zero() -> None:
    assert formation_commands([1, 2, 1], [0.0, 10.0, 20.0]) == [(0.0, 2), (20.0, 1)]


def test_two_f2_runs_with_gap_of_two_f1_legs() -> None:
    raw = [1, 2, 1, 1, 2, 1]
    # after the first run F1 is commanded at leg 2; leg 3 already precedes the second run -> F2 again
    assert commanded_formations(raw) == [2, 2, 1, 2, 2, 1]
    assert formation_commands(raw, [0, 1, 2, 3, 4, 5]) == [(0.0, 2), (2.0, 1), (3.0, 2), (5.0, 1)]


def test_single_f1_gap_merges_runs() -> None:
    raw = [1, 1, 2, 1, 2, 1]
    assert commanded_formations(raw) == [1, 2, 2, 2, 2, 1]
    assert formation_commands(raw, [0, 1, 2, 3, 4, 5]) == [(1.0, 2), (5.0, 1)]


def test_all_f1_has_no_commands() -> None:
    assert formation_commands([1, 1, 1], [0.0, 1.0, 2.0]) == []


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="must be 1 or 2"):
        fill_single_f1([1, 3])
    with pytest.raises(ValueError, match="leg start times"):
        formation_commands([1, 2], [0.0])
