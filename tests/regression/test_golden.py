"""Golden regression: fresh runs against tests/data/golden/*.npz within the tolerances stated in golden.py.

Tolerances (absolute, per column; golden.py says why):
* point-mass (paper scenario 1, planned mission): positions, errors, commands 1e-4 (m, m/s^2), V 1e-5 m/s,
  theta/psi 1e-6 rad, envelope 1e-6 m;
* JSBSim (paper scenario 1, 10 s): positions and errors 0.02 m, V 0.005 m/s, angles 2e-4 rad, commands 0.01 and
  achieved accelerations 0.02 m/s^2, throttle/elevator 2e-3, envelope 1e-6 m.
A failure lists every array beyond tolerance, worst first. If the change is intended, regenerate on purpose:
``python tests/regression/make_golden.py --case NAME`` and commit the new file with the change.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from golden import CASE_BY_NAME, CASES, GoldenCase, compare, fly, load_golden, subsample

_PARAMS = [pytest.param(c, id=c.name, marks=[pytest.mark.jsbsim] if c.model == "jsbsim" else []) for c in CASES]


@pytest.mark.parametrize("case", _PARAMS)
def test_run_matches_golden(case: GoldenCase) -> None:
    problems = compare(load_golden(case), subsample(fly(case), case), case)
    assert not problems, (
        f"{case.name} differs from {case.path.name} ({len(problems)} arrays):\n  " + "\n  ".join(problems)
        + f"\nIf intended: python tests/regression/make_golden.py --case {case.name}"
    )


@pytest.mark.parametrize("case", _PARAMS)
def test_golden_file_is_small_and_describes_its_case(case: GoldenCase) -> None:
    """A golden file made for other settings (CASES edited, file not regenerated) is caught here."""
    assert case.path.stat().st_size < 300_000
    meta = json.loads(str(load_golden(case)["meta_json"]))
    assert (meta["scenario"], meta["model"], meta["overrides"], meta["stride"]) == (
        case.scenario, case.model, case.overrides, case.stride)


def test_report_names_the_worst_array_column_uav_and_time() -> None:
    case = CASE_BY_NAME["scenario1_point_mass"]
    golden = load_golden(case)
    new = {k: v.copy() for k, v in golden.items()}
    new["x"][40, 3, 1] += 0.5  # UAV 3 half a metre higher at sample 40
    new["err_m"][60:, 1, 2] += 0.001  # a small drift of follower 2's lateral error from sample 60 on
    lines = compare(golden, new, case)
    t40, t60 = golden["t_s"][40], golden["t_s"][60]
    assert len(lines) == 2
    assert lines[0].startswith(f"x[y_m] UAV 3 at t = {t40:g} s") and "|diff| 0.5 > tol 0.0001" in lines[0]
    assert lines[1].startswith("err_m[z_m] follower 2") and f"first beyond tolerance at t = {t60:g} s" in lines[1]


def test_a_run_that_ends_early_is_reported_as_such() -> None:
    case = CASE_BY_NAME["scenario1_point_mass"]
    golden = load_golden(case)
    short = {k: (v[:100] if v.ndim and len(v) == len(golden["t_s"]) else v) for k, v in golden.items()}
    (line,) = compare(golden, short, case)
    assert "ended early or late" in line and "100 samples" in line


@pytest.mark.parametrize("case", [pytest.param(CASE_BY_NAME["scenario1_point_mass"], id="point-mass"),
                                  pytest.param(CASE_BY_NAME["scenario1_jsbsim_10s"], id="jsbsim",
                                               marks=pytest.mark.jsbsim)])
def test_tolerances_catch_a_one_percent_gain_change(case: GoldenCase) -> None:
    """The tolerances are tight enough for a 1 % change of the filter gain k3 (3.0 -> 3.03 1/s).

    Measured: point-mass 630x its tolerance (a_z command), JSBSim 50x (bank angle).
    """
    lines = compare(load_golden(case), subsample(fly(case, **{"controller.ppfc.k3_per_s": 3.03}), case), case)
    assert lines and any(line.startswith(("x[", "extra__")) for line in lines), lines
    assert np.isfinite(float(lines[0].split("(")[1].split("x)")[0]))  # a finite ratio, not a length mismatch
