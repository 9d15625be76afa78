"""formflight aircraft setup (issue 11): signs, trims, verification and refusal measured on real JSBSim models."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from aircraft import AIRCRAFT_DIR
from guidance.autopilot import load_autopilot_params
from sim.cli import main
from sim.models.jsbsim.setup import UntrimmableError, setup
from sim.models.jsbsim.setup.harness import Bench
from sim.models.jsbsim.setup.identify import linearize, measure_signs

UAV_SPEEDS = [float(v) for v in range(15, 75, 5)]


def _inverted_elevator_copy(tmp_path: Path) -> Path:
    """formflight_uav with its elevator command negated in the FCS (a patched copy in tmp_path)."""
    src = AIRCRAFT_DIR / "formflight_uav"
    dst = tmp_path / "formflight_uav"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("autopilot.toml"))
    xml = (dst / "formflight_uav.xml").read_text()
    n = len(re.findall(r"<input>\s*fcs/elevator-cmd-norm\s*</input>", xml))
    assert n >= 1, "the FCS no longer reads fcs/elevator-cmd-norm as an <input>"
    xml = re.sub(r"<input>\s*fcs/elevator-cmd-norm\s*</input>", "<input>-fcs/elevator-cmd-norm</input>", xml)
    (dst / "formflight_uav.xml").write_text(xml)
    return tmp_path


def test_signs_detect_an_inverted_elevator(tmp_path: Path) -> None:
    shipped = measure_signs(Bench("formflight_uav"), 40.0)
    patched = measure_signs(Bench("formflight_uav", [_inverted_elevator_copy(tmp_path)]), 40.0)
    assert (shipped.elevator, shipped.aileron, shipped.rudder) == (-1.0, 1.0, -1.0)
    assert patched.elevator == 1.0 and (patched.aileron, patched.rudder) == (1.0, -1.0)
    # JSBSim's linearisation of the patched model agrees (the set-up's cross-check)
    assert linearize(Bench("formflight_uav", [tmp_path]), 40.0).signs == (1.0, 1.0, -1.0)


def test_setup_reproduces_the_uav_trim_table_and_meets_its_targets() -> None:
    r = setup("formflight_uav", UAV_SPEEDS)
    hand = load_autopilot_params(AIRCRAFT_DIR / "formflight_uav" / "autopilot.toml")
    gen = {p.speed_mps: p for p in r.sweep.points}
    for v, thr, elev in zip(hand.trim_speeds_mps, hand.trim_throttle, hand.trim_elevator, strict=True):
        assert v in gen, f"{v} m/s did not trim"
        assert gen[v].throttle == pytest.approx(thr, abs=0.02)
        assert gen[v].elevator == pytest.approx(elev, abs=0.03)
    assert 18.0 < r.sweep.stall_mps < 20.0 and 62.0 < r.sweep.vmax_mps < 66.0
    assert r.misses == [], r.misses
    assert r.elapsed_s < 60.0


def test_generated_configuration_is_loadable_and_reverifies(tmp_path: Path) -> None:
    out = tmp_path / "c172r" / "autopilot.toml"
    assert main(["aircraft", "setup", "c172r", "--speeds", "20:80:5", "--out", str(out)]) == 0
    p = load_autopilot_params(out)
    assert p.elevator_nose_up_sign == -1.0 and p.load_factor_max > 1.5
    assert {f.name for f in out.parent.iterdir()} >= {"autopilot.toml", "guidance_limits.toml", "setup_report.md",
                                                       "setup_verification.png"}
    text = out.read_text()
    assert all("#" in line for line in text.splitlines() if "=" in line), "every value carries a comment"
    assert main(["aircraft", "check", "c172r", "--aircraft-dir", str(tmp_path), "--speeds", "20:80:5"]) == 0


def test_untrimmable_glider_fails_with_one_line_and_writes_nothing(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(UntrimmableError, match="no engine"):
        setup("sgs233", UAV_SPEEDS)
    out = tmp_path / "g" / "autopilot.toml"
    assert main(["aircraft", "setup", "sgs233", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no engine" in err[0] and "nothing written" in err[0]
    assert not out.parent.exists()


def test_unconfigured_aircraft_error_suggests_setup(tmp_path: Path) -> None:
    from sim.models.jsbsim import ModelLoadError, resolve_aircraft

    with pytest.raises(ModelLoadError, match="formflight aircraft setup pa28"):
        resolve_aircraft("pa28", [tmp_path])


def test_check_warns_naming_keys_beyond_the_measured_authority(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    src = (Path(__file__).parents[2] / "scenarios" / "c172p_mission.toml").read_text()
    scn = tmp_path / "c172r.toml"
    scn.write_text(src.replace('aircraft = "c172p"', 'aircraft = "c172r"'))
    assert main(["check", str(scn), "--quick"]) == 0
    err = capsys.readouterr().err
    assert "limits.nx_max = 0.15 asks more of c172r" in err and "controller.ppfc.ts_s = 30" in err
    assert "limits.ny_max" not in err  # 0.6 g is within its 0.64


def test_list_shows_sources_and_configuration(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["aircraft", "list"]) == 0
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert "formflight aircraft/" in rows["formflight_uav"] and "autopilot.toml" in rows["formflight_uav"]
    assert "JSBSim shipped" in rows["c172r"] and "aircraft/c172r/autopilot.toml" in rows["c172r"]
    assert "not configured (formflight aircraft setup sgs233)" in rows["sgs233"]


@pytest.mark.slow
def test_generated_configuration_flies_the_airframe_matched_mission(tmp_path: Path) -> None:
    """J3Cub (generated configuration) on the paper mission with the guidance limits of its guidance_limits.toml,
    long enough for the last formation's deadline: completed, every formation by its deadline, separation kept."""
    import json
    import tomllib

    env = tomllib.loads((AIRCRAFT_DIR / "J3Cub" / "guidance_limits.toml").read_text())
    lim, pp = env["limits"], env["controller"]["ppfc"]
    sets = [f"limits.{k}={lim[k]}" for k in ("nx_max", "ny_max", "nz_max")]
    sets += [f"controller.ppfc.{k}={pp[k]}" for k in ("p_per_s", "ts_s", "k3_per_s")]
    args = ["run", "paper_mission", "--model", "jsbsim", "--set", "jsbsim.aircraft=J3Cub", "--set",
            "scenario.duration_s=160", "--no-figures", "--out", str(tmp_path / "r")]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["requirements_met"] and s["outcome"] == "completed"
    assert all(e["formed_by_deadline"] for e in s["formation_events"]) and len(s["formation_events"]) == 2


def test_a_model_that_needs_flightgear_properties_fails_with_one_line(tmp_path, capsys) -> None:
    # JSBSim's dr1 reads /sim/model/pushback/position-norm, a property only FlightGear provides
    from sim.cli import main

    out = tmp_path / "dr1" / "autopilot.toml"
    assert main(["aircraft", "setup", "dr1", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "JSBSim cannot run this model on its own" in err[0] and "pushback" in err[0]
    assert not out.parent.exists()
