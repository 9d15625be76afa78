"""`formflight compare` and `formflight run --model jsbsim` end to end (JSBSim 6-DOF against the point-mass model).

Stated bounds on the default mission (PPFC, funnel reset on): the 6-DOF mission completes, no pair closer than the
safety distance, leader tracks of the two models within 1 m, 6-DOF acceleration tracking RMS <= 0.2 m/s^2
outside the 10 s after each formation command (the formation transients saturate the guidance).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.cli import main

pytestmark = pytest.mark.jsbsim


def test_short_comparison_writes_both_runs_and_the_report(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "4", "--out", str(out), "--no-figures"]) == 0
    for name in ("point-mass", "jsbsim"):
        assert (out / name / "summary.json").is_file()
        assert (out / name / "timeseries.npz").is_file()
    rep = json.loads((out / "comparison.json").read_text())
    assert set(rep["models"]) == {"point-mass", "jsbsim"}
    assert json.loads((out / "jsbsim" / "summary.json").read_text())["model"] == "jsbsim"
    f = rep["models"]["jsbsim"]["followers"]
    assert len(f) == 6 and {"rms_error_m", "max_error_m", "max_violation_of_point_mass_envelope_m",
                            "min_separation_m", "min_terrain_clearance_m", "formation_time_s"} <= f[0].keys()
    assert rep["leader_path_deviation"]["max_m"] < 0.5
    acc = rep["acceleration_tracking_jsbsim"]
    assert acc is not None and len(acc["per_uav"]) == 7
    md = (out / "comparison.md").read_text()
    assert "| follower | model |" in md and "Acceleration tracking" in md
    for name in ("point-mass", "jsbsim"):
        block = rep["models"][name]  # 4 s ends before F1's 10 s deadline: not judged
        assert block["outcome"] == "completed" and block["requirements_met"] is True
        assert block["requirements"]["formed_by_deadline"] is None
    assert "| requirements met | yes | yes |" in md


def test_compare_exit_code_follows_the_verdict_of_both_runs(tmp_path: Path, capsys) -> None:
    """DSFC on scenario 1 breaks the safety distance (point-mass 8.7 m < 10 m): exit 3, not 0."""
    out = tmp_path / "cmp"
    code = main(["compare", "paper_scenario1", "--controller", "dsfc", "--duration", "12", "--out", str(out),
                 "--no-figures"])
    assert code == 3
    rep = json.loads((out / "comparison.json").read_text())
    pm = rep["models"]["point-mass"]
    assert pm["outcome"] == "completed" and pm["requirements"]["safety_distance_kept"] is False
    assert "point-mass: completed, requirements NOT met (min separation" in capsys.readouterr().out
    md = (out / "comparison.md").read_text()
    assert "| requirements met | **no** |" in md and "point-mass run, requirements not met: min separation" in md
    ok = tmp_path / "ok"
    assert main(["compare", "paper_scenario1", "--duration", "12", "--out", str(ok), "--no-figures"]) == 0
    rep = json.loads((ok / "comparison.json").read_text())
    assert all(rep["models"][m]["requirements_met"] for m in ("point-mass", "jsbsim"))


def test_comparison_refuses_a_foreign_output_directory(tmp_path: Path) -> None:
    (tmp_path / "mine.txt").write_text("not formflight's")
    assert main(["compare", "--duration", "1", "--out", str(tmp_path), "--no-figures"]) == 2
    assert (tmp_path / "mine.txt").exists() and not (tmp_path / "comparison.json").exists()


def test_unknown_aircraft_is_bad_input_listing_the_available_ones(tmp_path: Path, capsys) -> None:
    scn = tmp_path / "s.toml"
    from scenarios import SCENARIO_DIR

    text = (SCENARIO_DIR / "paper_scenario1.toml").read_text()
    scn.write_text(text + '\n[jsbsim]\naircraft = "no_such_plane"\n')
    assert main(["compare", str(scn), "--duration", "1", "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "unknown aircraft 'no_such_plane'" in err and "c172p, c172r, c182, formflight_uav" in err
    assert not (tmp_path / "o").exists()
    assert main(["run", str(scn), "--model", "jsbsim", "--out", str(tmp_path / "r"), "--no-figures"]) == 2
    assert "available: J3Cub, c172p, c172r, c182, formflight_uav" in capsys.readouterr().err


def test_default_mission_in_6dof_completes_and_tracks(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", "--out", str(out)]) == 0
    rep = json.loads((out / "comparison.json").read_text())
    six = rep["models"]["jsbsim"]
    assert six["outcome"] == "completed"
    assert len(six["formation_events"]) == 3 and all(e["formed_by_deadline"] for e in six["formation_events"])
    assert six["min_separation_m"] >= 10.0
    assert six["min_terrain_clearance_m"] > 0.0
    assert rep["leader_path_deviation"]["max_m"] < 1.0
    assert rep["acceleration_tracking_jsbsim"]["rms_outside_transients_mps2"] <= 0.2
    assert (out / "compare_trajectories.png").is_file() and (out / "compare_errors.png").is_file()


def test_same_seed_gives_identical_6dof_runs_with_turbulence(tmp_path: Path) -> None:
    import numpy as np

    from scenarios import SCENARIO_DIR

    scn = tmp_path / "turb.toml"
    text = (SCENARIO_DIR / "paper_scenario1.toml").read_text()
    scn.write_text(text + '\n[jsbsim]\nturbulence = "milspec"\nwind_ned_mps = [3.0, -2.0, 0.0]\n')
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        code = main(["run", str(scn), "--model", "jsbsim", "--duration", "10", "--seed", seed,
                     "--out", str(tmp_path / name), "--no-figures"])
        # completed (0), or completed with a follower just outside the 0.4 m formed tolerance at the 10 s deadline
        # in turbulence (3; seed 8 at the 120 Hz autopilot, Python reference and system alike); never a fault
        assert code in (0, 3), f"run {name} (seed {seed}) exited {code}"
    xa, xb, xc = (np.load(tmp_path / name / "timeseries.npz")["x"] for name in ("a", "b", "c"))
    np.testing.assert_array_equal(xa, xb)
    # the turbulence is really drawn from the seed: another seed flies another run (measured 1.3 m apart in 10 s)
    assert xa.shape == xc.shape and np.abs(xa - xc).max() > 0.1


def test_c172p_flies_the_mission_under_guidance_matched_to_it(tmp_path: Path) -> None:
    """The second airframe with the same autopilot (scenarios/c172p_mission.toml): the paper mission with guidance
    slowed to a Cessna's roll rate (60 deg/s), thrust lag (~1 s) and acceleration limits completes without a
    close pair, every formation command is met by its deadline and the followers stay near the envelope
    (stated bound 4 m; measured 2.5 m)."""
    from scenarios import SCENARIO_DIR

    scn = SCENARIO_DIR / "c172p_mission.toml"
    out = tmp_path / "run"
    assert main(["run", str(scn), "--model", "jsbsim", "--out", str(out), "--no-figures"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "completed" and s["min_separation_m"] >= 10.0
    assert len(s["formation_events"]) >= 2 and all(e["formed_by_deadline"] for e in s["formation_events"]), s[
        "formation_events"]
    assert s["max_bound_violation_m"] <= 4.0, s["max_bound_violation_m"]
    assert s["min_terrain_clearance_m"] > 0.0
