"""`formflight sweep`: grid x seeds in a process pool, validated up front, deterministic order."""

from __future__ import annotations

import csv
import json

from sim.cli import main


def test_sweep_grid_in_parallel_matches_serial(tmp_path):
    args = ["sweep", "paper_scenario1", "--set", "controller.ppfc.p_per_s=0.6,0.9", "--set", "scenario.duration_s=12"]
    assert main([*args, "--jobs", "2", "--out", str(tmp_path / "par")]) == 0
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "ser")]) == 0
    rows = list(csv.DictReader((tmp_path / "par" / "sweep.csv").open()))
    assert [r["controller.ppfc.p_per_s"] for r in rows] == ["0.6", "0.9"]
    assert float(rows[1]["formation_time_s"]) < float(rows[0]["formation_time_s"])  # faster envelope, faster forming
    par = json.loads((tmp_path / "par" / "sweep.json").read_text())["records"]
    ser = json.loads((tmp_path / "ser" / "sweep.json").read_text())["records"]
    for a, b in zip(par, ser, strict=True):
        a["summary"].pop("wall_time_s"), b["summary"].pop("wall_time_s")
        a["summary"].pop("real_time_factor"), b["summary"].pop("real_time_factor")
        assert a == b


def test_sweep_bad_key_or_value_fails_before_running(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "--set", "controller.ppfc.p_perr_s=0.6", "--out", str(out)]) == 2
    assert "Did you mean 'p_per_s'" in capsys.readouterr().err
    assert main(["sweep", "paper_scenario1", "--set", "controller.ppfc.p_per_s=0.6,0.3", "--out", str(out)]) == 2
    assert "minimum is 0.5700" in capsys.readouterr().err
    assert main(["sweep", "--set", "nonsense", "--out", str(out)]) == 2
    assert not out.exists()
