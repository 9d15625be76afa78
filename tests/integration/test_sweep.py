"""`formflight sweep`: grid x seeds in a process pool, validated up front, deterministic order."""

from __future__ import annotations

import csv
import json

from sim.cli import main


def test_sweep_grid_in_parallel_matches_serial(tmp_path):
    """p = 0.9 forms faster but saturates and leaves its envelope by 0.78 m (> the 0.4 m point-mass tolerance):
    that case misses its requirements, so the sweep exits 3 and sweep.csv says which case."""
    args = ["sweep", "paper_scenario1", "--set", "controller.ppfc.p_per_s=0.6,0.9", "--set", "scenario.duration_s=12"]
    assert main([*args, "--jobs", "2", "--out", str(tmp_path / "par")]) == 3
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "ser")]) == 3
    rows = list(csv.DictReader((tmp_path / "par" / "sweep.csv").open()))
    assert [r["controller.ppfc.p_per_s"] for r in rows] == ["0.6", "0.9"]
    assert float(rows[1]["formation_time_s"]) < float(rows[0]["formation_time_s"])  # faster envelope, faster forming
    assert [r["outcome"] for r in rows] == ["completed", "completed"]
    assert [r["requirements_met"] for r in rows] == ["True", "False"]
    assert rows[0]["requirements_failed"] == ""
    assert rows[1]["requirements_failed"].startswith("max envelope violation 0.776 m > tolerance 0.4 m")
    par = json.loads((tmp_path / "par" / "sweep.json").read_text())["records"]
    ser = json.loads((tmp_path / "ser" / "sweep.json").read_text())["records"]
    for a, b in zip(par, ser, strict=True):
        a["summary"].pop("wall_time_s"), b["summary"].pop("wall_time_s")
        a["summary"].pop("real_time_factor"), b["summary"].pop("real_time_factor")
        assert a == b
    assert [r["summary"]["requirements_met"] for r in par] == [True, False]


def test_sweep_of_met_cases_exits_0(tmp_path):
    args = ["sweep", "paper_scenario1", "--set", "controller.ppfc.p_per_s=0.6,0.7", "--set", "scenario.duration_s=12"]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "ok")]) == 0
    rows = list(csv.DictReader((tmp_path / "ok" / "sweep.csv").open()))
    assert [r["requirements_met"] for r in rows] == ["True", "True"]


def test_seeds_without_randomness_warn_and_change_nothing(tmp_path, capsys):
    """Nothing in paper scenario 1 is random: two seeds fly the same run, and the sweep says so."""
    base = ["sweep", "paper_scenario1", "--set", "scenario.duration_s=8", "--seeds", "0-1", "--jobs", "1"]
    assert main([*base, "--out", str(tmp_path / "same")]) == 0
    err = capsys.readouterr().err
    assert "formflight: warning: 2 seeds, but nothing in paper-scenario-1 is random" in err
    rows = list(csv.DictReader((tmp_path / "same" / "sweep.csv").open()))
    same = [{k: v for k, v in r.items() if k not in ("case", "seed", "wall_time_s")} for r in rows]
    assert same[0] == same[1]
    # an initial-error spread makes the seeds matter: no warning, different runs
    assert main([*base, "--set", "followers.initial_sigma_m=2", "--out", str(tmp_path / "spread")]) in (0, 3)
    assert "warning" not in capsys.readouterr().err
    spread = json.loads((tmp_path / "spread" / "sweep.json").read_text())["records"]
    assert spread[0]["summary"]["followers"] != spread[1]["summary"]["followers"]


def test_sweep_bad_key_or_value_fails_before_running(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "--set", "controller.ppfc.p_perr_s=0.6", "--out", str(out)]) == 2
    assert "Did you mean 'p_per_s'" in capsys.readouterr().err
    assert main(["sweep", "paper_scenario1", "--set", "controller.ppfc.p_per_s=0.6,0.3", "--out", str(out)]) == 2
    assert "minimum is 0.5700" in capsys.readouterr().err
    assert main(["sweep", "--set", "nonsense", "--out", str(out)]) == 2
    assert not out.exists()
