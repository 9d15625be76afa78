"""`formflight run` and `formflight check` end to end: outputs, exit codes, determinism, bad input."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios import SCENARIO_DIR
from sim.cli import main
from sim.scenario import with_overrides

REQUIRED = {
    "outcome", "model", "controller", "sim_time_s", "wall_time_s", "formation_time_s", "max_bound_violation_m",
    "max_overshoot_m", "min_separation_m", "min_terrain_clearance_m", "max_accel_ratio", "followers",
}


def run_cli(*args: str) -> int:
    return main(list(args))


S1 = str(SCENARIO_DIR / "paper_scenario1.toml")


@pytest.fixture(scope="module")
def default_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "s1"
    assert run_cli("run", S1, "--out", str(out)) == 0
    return out


def test_scenario1_outputs_and_paper_targets(default_run: Path):
    s = json.loads((default_run / "summary.json").read_text())
    assert REQUIRED <= s.keys()
    assert s["outcome"] == "completed" and s["model"] == "point-mass" and s["controller"] == "ppfc"
    assert s["formation_time_s"] is not None and s["formation_time_s"] <= 10.0
    assert s["max_bound_violation_m"] == 0.0
    assert s["max_accel_ratio"] <= 1.0
    assert len(s["followers"]) == 6
    for f in s["followers"]:
        assert {"formation_time_s", "max_bound_violation_m", "max_overshoot_m", "min_separation_m"} <= f.keys()
    # six followers switching F1 -> F2 keep the safety distance (reconstruction: 25.0 m, followers 3 and 4)
    assert s["min_separation_m"] >= 10.0
    assert s["other_controller"]["controller"] == "dsfc"
    assert s["other_controller"]["max_overshoot_m"] > 5.0 > s["max_overshoot_m"]
    for fig in ("trajectories_3d.png", "errors.png", "states.png", "accels.png", "ppfc_vs_dsfc.png"):
        assert (default_run / fig).stat().st_size > 10_000


def test_timeseries_csv_columns(default_run: Path):
    with (default_run / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    cols = rows[0].keys()
    for c in ("t_s", "id", "role", "x_m", "y_m", "z_m", "V_mps", "theta_rad", "psi_rad", "ax_cmd_mps2",
              "ay_cmd_mps2", "az_cmd_mps2", "e_x_m", "e_y_m", "e_z_m", "bound_lo_x_m", "bound_up_z_m"):
        assert c in cols
    assert {r["role"] for r in rows} == {"leader", "follower"}
    assert len(rows) == 7 * (int(30.0 / 0.05) + 1)
    f3 = [r for r in rows if r["id"] == "3"]
    assert float(f3[0]["e_z_m"]) == pytest.approx(20.0, abs=1e-6)
    assert float(f3[0]["bound_up_z_m"]) == pytest.approx(30.0)


def test_dsfc_shows_the_larger_overshoot_and_breaks_the_safety_distance(tmp_path, capsys):
    """DSFC on scenario 1 completes but brings F1 and F2 within 8.7 m (< 10 m): requirements not met, exit 3."""
    out = tmp_path / "d"
    code = run_cli("run", S1, "--controller", "dsfc", "--out", str(out), "--no-figures")
    s = json.loads((out / "summary.json").read_text())
    assert code == 3 and s["controller"] == "dsfc" and s["outcome"] == "completed"
    assert s["max_overshoot_m"] > 8.0  # paper 14 m; reconstruction 13.5-13.9 m
    assert s["max_bound_violation_m"] > 1.0  # leaves the PPFC envelope
    assert s["min_separation_m"] < s["safety_distance_m"] == 10.0
    assert s["requirements_met"] is False
    assert s["requirements"] == {
        "completed": True, "formed_by_deadline": True, "safety_distance_kept": False, "envelope_kept": None,
    }
    assert len(s["requirements_failed"]) == 1
    assert s["requirements_failed"][0].startswith("min separation 8.67 m < safety distance 10 m")
    line = capsys.readouterr().out.splitlines()[0]
    assert "completed, requirements NOT met (min separation 8.67 m < safety distance 10 m" in line


def test_ppfc_scenario1_meets_its_requirements(default_run: Path):
    s = json.loads((default_run / "summary.json").read_text())
    assert s["requirements_met"] is True and s["requirements_failed"] == []
    assert s["requirements"] == {
        "completed": True, "formed_by_deadline": True, "safety_distance_kept": True, "envelope_kept": True,
    }
    assert s["envelope_tolerance_m"] == s["formed_tolerance_m"] == 0.4  # point-mass default


def test_run_that_never_forms_is_not_met_exit_3(tmp_path, capsys):
    """A formed tolerance of 1 cm is never reached (the errors settle at a few cm): F2 misses its 10 s deadline,
    the run completes, the verdict is not met and the one-line summary says why."""
    p = tmp_path / "strict.toml"
    p.write_text((SCENARIO_DIR / "paper_scenario1.toml").read_text().replace(
        "formed_tolerance_m = 0.4", "formed_tolerance_m = 0.01"))
    out = tmp_path / "strict"
    assert run_cli("run", str(p), "--out", str(out), "--no-figures") == 3
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "completed" and s["formation_time_s"] is None
    assert s["requirements_met"] is False and s["requirements"]["formed_by_deadline"] is False
    assert s["requirements_failed"] == ["F2 commanded at 0 s not formed by its deadline 10 s, never formed"]
    assert "requirements NOT met (F2 commanded at 0 s not formed by its deadline 10 s, never formed)" in (
        capsys.readouterr().out)


def test_run_ending_before_the_deadline_does_not_judge_it(tmp_path):
    """4 s is too short to form F2 (6.5 s) but also ends before its 10 s deadline: not judged (null), exit 0."""
    out = tmp_path / "short"
    assert run_cli("run", S1, "--duration", "4", "--out", str(out), "--no-figures") == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["formation_time_s"] is None and s["requirements"]["formed_by_deadline"] is None
    assert s["requirements_met"] is True


def test_commands_after_a_short_runs_end_are_listed_as_not_judged(tmp_path):
    """The mission cut to 15 s never reaches its F2 (20 s) and F1 (40 s) commands: both are in commands_not_flown
    and requirements_not_judged (what `check` promises), the flown F1 is judged, exit 0 (a short run)."""
    out = tmp_path / "cut"
    assert run_cli("run", "paper_mission", "--duration", "15", "--out", str(out), "--no-figures") == 0
    s = json.loads((out / "summary.json").read_text())
    assert [(c["formation"], c["t_command_s"], c["deadline_s"]) for c in s["commands_not_flown"]] == [
        ("F2", 20.0, 30.0), ("F1", 40.0, 50.0)]
    assert s["requirements_not_judged"] == [
        "F2 due at 20 s never commanded: the run ended at 15 s, before it (deadline 30 s)",
        "F1 due at 40 s never commanded: the run ended at 15 s, before it (deadline 50 s)"]
    assert [e["formed_by_deadline"] for e in s["formation_events"]] == [True]
    full = tmp_path / "full"
    assert run_cli("run", "paper_mission", "--out", str(full), "--no-figures") == 0
    assert json.loads((full / "summary.json").read_text())["commands_not_flown"] == []


def test_a_command_after_the_exact_end_of_a_run_was_never_flown(tmp_path):
    """The leader strikes a mast at 10.25 s; the loop's once-per-second check fires the F1 command of 10.6 s before
    it sees the strike at 11 s, but the exact check ends the run at 10.25 s: F1 is a command never flown."""
    p = tmp_path / "mast.toml"
    p.write_text((SCENARIO_DIR / "paper_scenario1.toml").read_text()
                 + '\n[[schedule]]\nt_s = 10.6\nformation = "F1"\n\n[[terrain.cylinders]]\nx_m = 420.0\nz_m = 0.0\n'
                 'radius_m = 10.0\nheight_m = 300.0\n')
    out = tmp_path / "mast"
    assert run_cli("run", str(p), "--out", str(out), "--no-figures") == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "terrain_strike" and s["sim_time_s"] == pytest.approx(10.25)
    assert [e["t_command_s"] for e in s["formation_events"]] == [0.0]
    assert [c["t_command_s"] for c in s["commands_not_flown"]] == [10.6]


def test_command_superseded_before_its_deadline_is_not_judged(tmp_path):
    """F2 (0 s, deadline 10 s, forms at ~6.5 s) is replaced by F1 at 4 s: it cannot have missed its deadline, so it
    is listed as not judged instead of failing the verdict; F1 (deadline 14 s) is judged as usual."""
    p = tmp_path / "switch.toml"
    p.write_text((SCENARIO_DIR / "paper_scenario1.toml").read_text()
                 + '\n[[schedule]]\nt_s = 4.0\nformation = "F1"\n')
    out = tmp_path / "switch"
    code = run_cli("run", str(p), "--out", str(out), "--no-figures")
    s = json.loads((out / "summary.json").read_text())
    f2, f1 = s["formation_events"]
    assert f2["formed_at_s"] is None and f2["formed_by_deadline"] is None  # not judged: null, not false
    assert s["requirements_not_judged"] == [
        "F2 commanded at 0 s not formed when the next command came at 4 s, before its deadline 10 s"]
    assert not any(r.startswith("F2") for r in s["requirements_failed"])
    assert f1["formed_at_s"] is not None and s["requirements"]["formed_by_deadline"] is f1["formed_by_deadline"]
    assert code == (0 if s["requirements_met"] else 3)


def test_requirements_table_sets_the_tolerance_and_switches_checks_off(tmp_path):
    """[requirements]: a tolerance below scenario 1's measured violation fails the envelope check; a switched-off
    safety check is null, so DSFC then meets its (remaining) requirements."""
    p = tmp_path / "tight.toml"
    p.write_text((SCENARIO_DIR / "paper_scenario1.toml").read_text()
                 + "\n[requirements]\nenvelope_tolerance_m = 0.5\nsafety_distance_kept = false\n")
    out = tmp_path / "p"
    assert run_cli("run", str(p), "--no-figures", "--out", str(out)) == 0
    out_d = tmp_path / "d"
    assert run_cli("run", str(p), "--controller", "dsfc", "--out", str(out_d), "--no-figures") == 0
    s = json.loads((out_d / "summary.json").read_text())
    assert s["requirements"]["safety_distance_kept"] is None and s["requirements_met"] is True
    fast = tmp_path / "fast.toml"
    fast.write_text(p.read_text().replace("p_per_s = 0.6", "p_per_s = 0.9"))
    out_f = tmp_path / "f"
    assert run_cli("run", str(fast), "--out", str(out_f), "--no-figures") == 3
    s = json.loads((out_f / "summary.json").read_text())
    assert s["envelope_tolerance_m"] == 0.5 and s["max_bound_violation_m"] > 0.5
    assert s["requirements"]["envelope_kept"] is False
    assert s["requirements_failed"][0].startswith("max envelope violation 0.776 m > tolerance 0.5 m")


def test_same_seed_same_outputs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert run_cli("run", S1, "--out", str(d), "--no-figures", "--seed", "7") == 0
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("wall_time_s"), s.pop("real_time_factor")
    assert sa == sb
    with np.load(a / "timeseries.npz") as za, np.load(b / "timeseries.npz") as zb:
        np.testing.assert_array_equal(za["x"], zb["x"])


def test_seed_changes_perturbed_start(tmp_path):
    src = (SCENARIO_DIR / "paper_scenario1.toml").read_text().replace(
        'initial = "F1"', 'initial = "F1"\ninitial_sigma_m = 0.5'
    )
    p = tmp_path / "s.toml"
    p.write_text(src)
    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"r{seed}"
        assert run_cli("run", str(p), "--out", str(out), "--no-figures", "--seed", seed) == 0
        outs.append((out / "timeseries.csv").read_bytes())
    assert outs[0] != outs[1]


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("speed_mps = 40.0", "speed_mps = -1.0"), "leader.speed_mps"),
        (("dt_s = 0.05 ", "dt_s = 0.0 "), "scenario.dt_s"),
        (("p_per_s = 0.6", "p_per_s = 0.3"), "minimum is 0.5700"),
        (('type = "ppfc"', 'type = "lqr"'), "controller.type"),
        (("speed_mps = 40.0", "sped_mps = 40.0"), "Did you mean 'speed_mps'"),
        (("[-60.0, 0.0, 0.0], [-60.0, 0.0, -25.0]", "[-60.0, 0.0, 20.0], [-60.0, 0.0, -25.0]"), "closer than"),
        (("[scenario]", "[scenario"), "not valid TOML"),
    ],
)
def test_bad_input_exit_2_one_line_no_output(tmp_path, capsys, edit, needle):
    src = (SCENARIO_DIR / "paper_scenario1.toml").read_text()
    assert edit[0] in src
    p = tmp_path / "bad.toml"
    p.write_text(src.replace(edit[0], edit[1], 1))
    out = tmp_path / "out"
    assert run_cli("run", str(p), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()
    assert not list(tmp_path.glob(".out*"))


def test_bad_cli_option_is_one_line_exit_2(capsys):
    assert run_cli("run", "--controller", "pid") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--controller" in err


def test_failure_part_way_leaves_no_directory(tmp_path, monkeypatch, capsys):
    import sim.output.plots

    def boom(*a, **k):
        raise RuntimeError("disk full while drawing")

    monkeypatch.setattr(sim.output.plots, "run_figures", boom)
    out = tmp_path / "r"
    assert run_cli("run", S1, "--out", str(out)) == 1
    assert "disk full" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_refuses_foreign_directory(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("x")
    assert run_cli("run", S1, "--out", str(out), "--no-figures") == 2
    assert (out / "thesis.tex").exists()


def test_rerun_replaces_previous_run(tmp_path):
    out = tmp_path / "r"
    assert run_cli("run", S1, "--out", str(out), "--no-figures", "--duration", "8") == 0
    assert run_cli("run", S1, "--out", str(out), "--no-figures", "--duration", "9") == 0
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == 9.0


def test_terrain_strike_outcome_exit_1(tmp_path):
    # a leader descending at 5 deg from a start clear of the terrain (a start under it is refused, exit 2)
    src = (SCENARIO_DIR / "paper_scenario1.toml").read_text().replace("theta_deg = 0.0", "theta_deg = -5.0", 1)
    p = tmp_path / "low.toml"
    p.write_text(src)
    out = tmp_path / "r"
    assert run_cli("run", str(p), "--out", str(out), "--no-figures") == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "terrain_strike" and "hit the terrain" in s["outcome_detail"]
    assert s["sim_time_s"] < 30.0
    # the UAV that ended the run: the one its detail names (it was null after a strike or a collision)
    assert s["fault_uav"] is not None and s["outcome_detail"].startswith(f"UAV {s['fault_uav']} hit the terrain")


def test_diverging_simulation_is_reported(monkeypatch, scenario1):
    from sim import runner
    from sim.models.point_mass import PointMassModel

    real = PointMassModel.step
    calls = {"n": 0}

    def bad_step(self, u, dt):
        calls["n"] += 1
        x = real(self, u, dt)
        if calls["n"] > 10:
            x = x.copy()
            x[2, 1] = np.nan
            self.x = x
        return x

    monkeypatch.setattr(PointMassModel, "step", bad_step)
    # the numpy path steps the model object (the compiled path: test_kernel_paths.py)
    out = runner.run_scenario(with_overrides(scenario1, **{"scenario.kernel": "numpy"}))
    assert out.summary.outcome.value == "diverged"
    assert "non-finite" in out.summary.outcome_detail
    assert out.summary.sim_time_s <= 0.5 + 10 * 0.05  # caught at the next periodic check


def test_check_prints_plan_of_run(capsys):
    assert run_cli("check", str(SCENARIO_DIR / "paper_scenario1.toml")) == 0
    out = capsys.readouterr().out
    assert "p >= 0.5700" in out and "F2 lies inside F1" in out and out.strip().endswith("OK")


def test_check_bad_file_exit_2(tmp_path, capsys):
    p = tmp_path / "x.toml"
    p.write_text("[leader]\nspeed_mps = 'fast'\n")
    assert run_cli("check", str(p)) == 2
    err = capsys.readouterr().err
    assert "leader.speed_mps" in err and "give a number" in err and "(and 1 more problem)" in err


def test_console_script_installed():
    exe = shutil.which("formflight") or str(Path(sys.executable).parent / "formflight")
    r = subprocess.run([exe, "check", "paper_scenario1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "OK" in r.stdout


@pytest.mark.jsbsim
@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("[terrain]", '[jsbsim]\naircraft = "cessna"\n\n[terrain]'),
         "available: J3Cub, c172p, c172r, c182, formflight_uav"),
        (("speed_mps = 40.0", "speed_mps = 80.0"), "trim failed for UAV 0"),
    ],
    ids=["unknown_aircraft", "trim_failure"],
)
def test_jsbsim_input_errors_exit_2_without_output(tmp_path, capsys, edit, needle):
    src = (SCENARIO_DIR / "paper_scenario1.toml").read_text().replace(edit[0], edit[1], 1)
    p = tmp_path / "s.toml"
    p.write_text(src)
    out = tmp_path / "out"
    assert run_cli("run", str(p), "--model", "jsbsim", "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_manifest_records_the_guidance_path_taken(default_run: Path, tmp_path: Path):
    """manifest.json says which guidance path flew the run ("auto" resolved), and the versions that made it."""
    m = json.loads((default_run / "manifest.json").read_text())
    assert m["kernel"] == "numba" and m["numba"] and m["numpy"] and "aircraft" not in m
    out = tmp_path / "numpy"
    assert run_cli("run", S1, "--duration", "2", "--no-figures", "--set", "scenario.kernel=numpy",
                   "--out", str(out)) == 0
    assert json.loads((out / "manifest.json").read_text())["kernel"] == "numpy"


@pytest.mark.jsbsim
def test_manifest_of_a_6dof_run_names_its_autopilot_file(tmp_path: Path):
    """A 6-DOF run's manifest points at the autopilot configuration it flew, with the file's SHA-256."""
    import hashlib

    out = tmp_path / "six"
    assert run_cli("run", S1, "--model", "jsbsim", "--duration", "1", "--no-figures", "--out", str(out)) in (0, 3)
    a = json.loads((out / "manifest.json").read_text())["aircraft"]
    cfg = Path(a["autopilot_config"])
    assert a["name"] == "formflight_uav" and cfg.name == "autopilot.toml" and Path(a["xml"]).is_file()
    assert a["autopilot_config_sha256"] == hashlib.sha256(cfg.read_bytes()).hexdigest()
    assert (a["autopilot"], a["autopilot_hz"], a["outer_hz"]) == ("system", 120.0, 30.0)  # the default, resolved


JSBSIM_INTO_HILL = """
[scenario]
name = "into-hill"
duration_s = 20.0
model = "jsbsim"
seed = 1

[leader]
position_m = [0.0, 80.0, 1500.0]
speed_mps = 35.0
path = "straight"

[followers]
initial = "offsets"
initial_offsets_m = [[-25.0, 5.0, -20.0], [-45.0, -5.0, 25.0]]

[formations.E]
offsets_m = [[-30.0, 0.0, -30.0], [-30.0, 0.0, 30.0]]

[[schedule]]
t_s = 0.0
formation = "E"

[jsbsim]
turbulence = "none"
"""


def test_6dof_flown_into_a_hill_is_a_terrain_strike_not_a_stall(tmp_path):
    """JSBSim's ground reactions on an aircraft fed a ground above it trip the stall limits in the next step; the
    verdict names the strike (it came first), with its UAV in fault_uav (was: 'stall', alpha -44 deg)."""
    p = tmp_path / "hill.toml"
    p.write_text(JSBSIM_INTO_HILL)
    out = tmp_path / "r"
    assert run_cli("run", str(p), "--out", str(out), "--no-figures") == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] in ("terrain_strike", "ground_contact"), s["outcome_detail"]
    assert s["fault_uav"] == 0 and s["outcome_detail"].startswith("UAV 0 ")
