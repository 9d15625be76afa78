"""`formflight reproduce`: the table is written and our numbers match the PAPER's, with tolerances stated here.

The paper values and tolerances below are written in the test, not read from the code's own ``within`` flags, so
a change of a tolerance (or of a paper value) in sim/experiments/reproduce.py cannot make this pass. Rows the
reconstruction says cannot match are asserted to miss the paper and to sit at the value the reconstruction
predicts. The default suite flies at the scenarios' step (0.05 s); the command's default 0.01 s is slow.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sim.cli import main


def _numbers(ours: Any) -> list[float]:
    """The numbers in a value: a number itself, or every number in a string such as '15 / 15'."""
    if isinstance(ours, bool) or ours is None:
        return []
    if isinstance(ours, int | float):
        return [float(ours)]
    return [float(m) for m in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", str(ours))]


def _near(paper: float, tol: float) -> Callable[[Any], bool]:
    """Every number of our value within tol of the paper's."""
    def ok(ours: Any) -> bool:
        nums = _numbers(ours)
        return bool(nums) and all(math.isfinite(v) and abs(v - paper) <= tol for v in nums)
    return ok


def _at_most(limit: float) -> Callable[[Any], bool]:
    return lambda ours: ours is not None and float(ours) <= limit


def _is(value: str) -> Callable[[Any], bool]:
    return lambda ours: ours == value


#: id -> (what the paper reports, the check of our value against it). Section 11 of the reconstruction.
PAPER: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "1a": ("p >= 0.57 1/s from T_s (R25), +-0.005", _near(0.57, 0.005)),
    "1c": ("p = 0.6 1/s chosen", _near(0.6, 1e-12)),
    "2": ("formed within 0.4 m per axis", _near(0.4, 1e-12)),
    "3a": ("F3 e_z(0) = 20 m, +-0.01", _near(20.0, 0.01)),
    "3b": ("F3 e_z upper bound 30 m at t = 0, +-0.01", _near(30.0, 0.01)),
    "3d": ("F3 e_z never overshoots", _is("yes")),
    "3e": ("F3 e_z within 0.4 m at 6.65 s, +-0.5", _near(6.65, 0.5)),
    "4a": ("F6 e_y(0) = -20 m, +-0.01", _near(-20.0, 0.01)),
    "4b": ("F6 e_y within 0.4 m at 6.65 s, +-0.5", _near(6.65, 0.5)),
    "5a": ("F2 formed within 10 s", _at_most(10.0)),
    "5b": ("no pair closer than the 10 m safety distance", lambda ours: float(ours) >= 10.0),
    "5c": ("controls inside the overload limits (|a|/limit <= 1)", _at_most(1.0 + 1e-9)),
    "5d": ("follower speeds equal the leader's at the end, +-0.05 m/s", _near(0.0, 0.05)),
    "6a": ("DSFC F6 e_y overshoot 14 m, +-3", _near(14.0, 3.0)),
    "6b": ("DSFC F6 settles in 14 s, +-3", _near(14.0, 3.0)),
    "7a": ("DSFC closest pair 8.4 m, +-1.5", _near(8.4, 1.5)),
    "7b": ("DSFC formation width 64 m, +-5", _near(64.0, 5.0)),
    "8a": ("turning limit 150 deg for l = 400 m, +-2", _near(150.0, 2.0)),
    "8b": ("15 deg turn and climb per step", _near(15.0, 1e-12)),
    "9a": ("c = 400 detour 3346 m, +-10 %", _near(3346.0, 334.6)),
    "9b": ("c = 400 flies all F1", _is("all F1")),
    "10a": ("c = 0 through-gap 2873 m, +-10 %", _near(2873.0, 287.3)),
    "10b": ("length ratio 2873 / 3346 = 0.859, +-0.04", _near(2873.0 / 3346.0, 0.04)),
    "11b": ("mission: F2 formed before the gap, within 10 s", _at_most(10.0)),
    "11c": ("mission: back to F1 at 40 s, +-2", _near(40.0, 2.0)),
    "12": ("DSFC mission response > 10 s", lambda ours: float(ours) > 10.0),
    "13": ("l = 200 m: formation not ready in time", _is("late")),
}
#: rows the reconstruction says cannot match the paper: id -> (paper value, paper tolerance, our predicted value,
#: tolerance on it, why). Each must miss the paper AND sit at the prediction.
KNOWN_MISMATCH: dict[str, tuple[float, float, float, float, str]] = {
    "1b": (0.57, 0.005, 0.4602, 1e-4, "the natural reading R24 gives 0.4602 1/s, not 0.57"),
    "3c": (-0.4, 0.01, -0.3, 1e-9, "-l_down varpi0 = -0.01 x 30 m by the paper's own formula"),
    "10c": (473.0, 0.25 * 473.0, 345.2, 1.0, "our invented map (Table 1 is lost) saves less by shrinking"),
    "10d": (11.8, 0.25 * 11.8, 8.63, 0.05, "the same saving at 40 m/s"),
    "11a": (8.58, 1.0, 7.35, 0.2, "8.58 s needs ~69 m initial error, infeasible under the overload limits"),
}
#: 10e planning time is not reported by the paper; 11d (every pair >= 10 m, no terrain strike) is checked on
#: the mission's own summary.json below
NOT_JUDGED = {"10e", "11d"}


def _check_rows(out: Path) -> None:
    rows = {r["id"]: r for r in json.loads((out / "reproduction.json").read_text())["rows"]}
    assert set(rows) == set(PAPER) | set(KNOWN_MISMATCH) | NOT_JUDGED, "a row without a paper value in this test"
    bad = [f"{k}: paper {what}, ours {rows[k]['ours']}" for k, (what, ok) in PAPER.items() if not ok(rows[k]["ours"])]
    assert not bad, "rows off the paper:\n  " + "\n  ".join(bad)
    for k, (paper, tol, predicted, tol_pred, why) in KNOWN_MISMATCH.items():
        ours = float(rows[k]["ours"])
        assert abs(ours - paper) > tol, f"{k} now matches the paper ({ours}): update the reconstruction note"
        assert abs(ours - predicted) <= tol_pred, f"{k}: ours {ours}, predicted {predicted} ({why})"
    mission = json.loads((out / "mission-ppfc" / "summary.json").read_text())
    assert mission["outcome"] == "completed"
    assert mission["min_separation_m"] >= 10.0 and mission["min_terrain_clearance_m"] > 0.0, mission


@pytest.mark.parametrize("dt", [pytest.param("0.05", id="dt0.05"),
                                pytest.param("0.01", id="dt0.01-command-default", marks=pytest.mark.slow)])
def test_reproduce_writes_table_and_matches_the_paper(tmp_path: Path, dt: str) -> None:
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--no-figures", "--dt", dt]) == 0
    _check_rows(out)
    md = (out / "reproduction.md").read_text()
    assert "| 1a |" in md and "within tolerance" in md
    assert (out / "scenario1-ppfc" / "summary.json").exists()
    assert (out / "mission-ppfc" / "plan.json").exists()


def test_reproduction_md_escapes_pipes_in_cells() -> None:
    """Row 1b's item holds '|e0|': unescaped, it would split the markdown row into extra columns."""
    from sim.experiments.reproduce import PAPER, Row, to_markdown

    assert any("|" in e.item for e in PAPER)
    md = to_markdown([Row("1b", "bound with delta |e0|", 0.57, 0.46, "1/s", "+-0.005", False, "a | b")])
    line = next(ln for ln in md.splitlines() if ln.startswith("| 1b "))
    assert len(re.findall(r"(?<!\\)\|", line)) == 9  # 8 cells
    assert "delta \\|e0\\|" in line and "a \\| b" in line


def test_tolerances_judge_and_print_themselves() -> None:
    from sim.experiments.reproduce import EXACT, Tolerance, pct, pm

    assert pm(0.5).within(7.1, 6.65) is True and pm(0.5).within(7.2, 6.65) is False and pm(0.5).text == "+-0.5"
    assert pct(0.1).within(3046.0, 3346.0) is True and pct(0.1).within(3000.0, 3346.0) is False
    assert pct(0.1).text == "+-10 %"
    assert Tolerance("at_most", 1.0).within(1.0 + 1e-12, "yes") is True
    assert Tolerance("at_most", 1.0).within(1.01, "yes") is False
    assert Tolerance("above", 10.0, none_passes=True).within(None, "> 10 s") is True
    assert Tolerance("above", 10.0).within(None, "> 10 s") is False
    assert Tolerance("between", 0.80, 0.92).text == "0.80-0.92"
    assert EXACT.within("all F1", "all F1") is True and EXACT.within("2 F2 legs", "all F1") is False
    assert Tolerance("is", target="late").within("in time", "never steady") is False
    assert Tolerance("none").within(3.0, "n/a") is None
