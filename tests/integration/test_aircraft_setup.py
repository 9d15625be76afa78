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
from sim.models.jsbsim.setup.identify import linearize, measure_responses, measure_signs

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


def _verified_label() -> str:
    """How the set-up and check name the autopilot they verify with by default (the 6-DOF runs' defaults)."""
    from sim.models.defaults import AUTOPILOT_HZ, JSBSIM_AUTOPILOT, default_outer_hz

    return (f"{'JSBSim system' if JSBSIM_AUTOPILOT == 'system' else 'Python'} autopilot at {AUTOPILOT_HZ:g} Hz "
            f"(outer loops {default_outer_hz(AUTOPILOT_HZ):g} Hz)")


def test_generated_configuration_is_loadable_and_reverifies(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c172r" / "autopilot.toml"
    assert main(["aircraft", "setup", "c172r", "--speeds", "20:80:5", "--out", str(out)]) == 0
    label = _verified_label()
    assert label in capsys.readouterr().out
    # the report and the configuration's header say which autopilot, at which rate, was verified
    assert f"verified with the {label}" in (out.parent / "setup_report.md").read_text()
    assert f"verification ({label}): every target met" in out.read_text()
    p = load_autopilot_params(out)
    assert p.elevator_nose_up_sign == -1.0 and p.load_factor_max > 1.5
    assert {f.name for f in out.parent.iterdir()} >= {"autopilot.toml", "guidance_limits.toml", "setup_report.md",
                                                       "setup_verification.png"}
    text = out.read_text()
    assert all("#" in line for line in text.splitlines() if "=" in line), "every value carries a comment"
    assert main(["aircraft", "check", "c172r", "--aircraft-dir", str(tmp_path), "--speeds", "20:80:5"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()  # JSBSim's trim may print between them
    assert any(ln.startswith("c172r: verifying") and ln.endswith(f"with the {label}") for ln in lines), lines
    assert any(ln.endswith(f"verified, 12 cases, {label}") for ln in lines), lines


def test_bench_flies_the_autopilot_and_rate_of_the_6dof_runs_by_default() -> None:
    """The bench's autopilot kind and rate are the 6-DOF defaults (sim.models.defaults), not a rate of its own:
    its default closed loop is, bit for bit, the generated system at AUTOPILOT_HZ, and differs from the Python
    loop at 30 Hz the set-up verified with before."""
    import math

    import numpy as np

    from guidance.constants import G_MPS2
    from sim.models.defaults import AUTOPILOT_HZ, JSBSIM_AUTOPILOT, JSBSIM_PHYSICS_HZ
    from sim.models.jsbsim.setup.harness import PHI, PHYSICS_HZ

    p = load_autopilot_params(AIRCRAFT_DIR / "formflight_uav" / "autopilot.toml")
    bench = Bench("formflight_uav")
    assert (bench.autopilot, bench.autopilot_hz, PHYSICS_HZ) == (JSBSIM_AUTOPILOT, AUTOPILOT_HZ, JSBSIM_PHYSICS_HZ)
    assert bench.autopilot_every == round(JSBSIM_PHYSICS_HZ / AUTOPILOT_HZ)

    def turn(t: float, _r: list[float]) -> tuple[float, float, float]:
        return 0.0, G_MPS2, G_MPS2 * math.tan(math.radians(30.0)) if t >= 0.5 else 0.0

    runs = {(kind, hz): Bench("formflight_uav", autopilot=kind, autopilot_hz=hz).closed_loop(p, 40.0, 3.0, turn)
            for kind, hz in (("system", AUTOPILOT_HZ), ("python", AUTOPILOT_HZ), ("python", 30.0))}
    assert not any(r.fault for r in runs.values())
    default = bench.closed_loop(p, 40.0, 3.0, turn).data
    assert np.array_equal(default, runs[(JSBSIM_AUTOPILOT, AUTOPILOT_HZ)].data)
    phi = {k: np.degrees(r.data[:, PHI]) for k, r in runs.items()}
    # the system flies the Python loop (JSBSim's update order aside); the rate is what moves the bank
    d_kind = np.max(np.abs(phi[("system", AUTOPILOT_HZ)] - phi[("python", AUTOPILOT_HZ)]))
    d_rate = np.max(np.abs(phi[("python", 30.0)] - phi[("python", AUTOPILOT_HZ)]))
    assert d_kind < 1.0 and d_kind < d_rate, (d_kind, d_rate)  # 0.55 and 1.28 deg on the 30 deg step


@pytest.mark.parametrize(("opts", "word"), [(["--autopilot-hz", "50"], "--autopilot-hz 50"),
                                            (["--autopilot-hz", "0"], "--autopilot-hz 0"),
                                            (["--autopilot", "rust"], "--autopilot")])
def test_bad_autopilot_options_exit_2_naming_the_option(opts: list[str], word: str,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("setup", "check"):
        assert main(["aircraft", cmd, "c172p", *opts]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert word in err[-1], err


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

    with pytest.raises(ModelLoadError, match="formflight aircraft setup c310"):
        resolve_aircraft("c310", [tmp_path])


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
@pytest.mark.parametrize("name", ["J3Cub", "pa28"])
def test_generated_configuration_flies_the_airframe_matched_mission(tmp_path: Path, name: str) -> None:
    """A generated configuration on the paper mission with the guidance limits of its guidance_limits.toml,
    long enough for the last formation's deadline: completed, every formation by its deadline, separation kept."""
    import json
    import tomllib

    env = tomllib.loads((AIRCRAFT_DIR / name / "guidance_limits.toml").read_text())
    lim, pp = env["limits"], env["controller"]["ppfc"]
    sets = [f"limits.{k}={lim[k]}" for k in ("nx_max", "ny_max", "nz_max")]
    sets += [f"controller.ppfc.{k}={pp[k]}" for k in ("p_per_s", "ts_s", "k3_per_s")]
    # the autopilot the set-up verified: the runs' default (the generated JSBSim system at 120 Hz)
    args = ["run", "paper_mission", "--model", "jsbsim", "--set", f"jsbsim.aircraft={name}", "--set",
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


def test_variable_pitch_propellers_fly_at_their_fine_pitch_stop() -> None:
    """A constant-speed propeller left to JSBSim's default advance (0) sat at minimum RPM and coarse pitch: pa28
    trimmed at 0.89 throttle with 0.1 m/s^2 to spare. At the fine-pitch stop it has its power."""
    from sim.models.jsbsim import props as jp
    from sim.models.jsbsim.loading import _jsbsim_root, fine_pitch_stops_deg

    root = _jsbsim_root()
    stops = {n: fine_pitch_stops_deg(root / "aircraft" / n, n, root / "engine")
             for n in ("pa28", "c182", "c172p", "pc7")}
    assert stops == {"pa28": (11.0,), "c182": (17.0,), "c172p": (None,), "pc7": (None,)}  # fixed pitch; reversing
    bench = Bench("pa28")
    tp = bench.trimmed(45.0)
    assert bench.fdm[jp.PROP_BLADE_ANGLE_DEG.format(i=0)] == pytest.approx(11.0)
    assert bench.fdm["propulsion/engine/propeller-rpm"] > 2400.0 and tp.throttle < 0.86
    resp = measure_responses(bench, 45.0, measure_signs(bench, 45.0))
    assert resp.ax_up_mps2 > 0.4  # 0.11 at the coarse-pitch governor setting


def test_pa28_is_configured_unattended_with_its_thrust_feedforward_detuned() -> None:
    """pa28 (JSBSim's Piper Cherokee) verifies with the default sweep on the Python autopilot at 30 Hz: its piston
    engine's thrust rises faster near the trim throttle than the full-throttle average, so the set-up de-tunes the
    thrust feedforward until the a_x steps stop overshooting (57 % before). At the runs' autopilot (the system at
    120 Hz) its pitch loop is slower: only load-factor 63 % times miss (0.73 s > 1.5 x 0.47 s; aircraft/README.md).
    """
    from sim.cli.aircraft import DEFAULT_SPEEDS, _speeds

    r_runs = setup("pa28", _speeds(DEFAULT_SPEEDS))
    assert r_runs.misses and all(m.startswith("load-factor step") and ": t63 " in m for m in r_runs.misses), \
        r_runs.misses
    r = setup("pa28", _speeds(DEFAULT_SPEEDS), autopilot="python", autopilot_hz=30.0)
    assert (r.autopilot, r.autopilot_hz) == ("python", 30.0)
    assert r.misses == [], r.misses
    assert any("thrust feedforward x0.8" in n for n in r.design.notes), r.design.notes
    assert all(dict(c.figures)["overshoot [%]"] <= 50.0 for c in r.cases if c.name.startswith("a_x"))
    assert r.elapsed_s < 300.0
    assert r.envelope.ts_s * 40.0 <= 2300.0  # legs the 2 km paper map still has room for at 40 m/s


def test_setup_writes_to_the_user_aircraft_dir_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Not into formflight's package folder (site-packages in an installed copy); scenarios and `aircraft list`
    search it after formflight's own directory, and the set-up says so when the shipped one is used instead."""
    from sim.models.jsbsim import resolve_aircraft
    from sim.models.jsbsim.loading import catalogue

    user = tmp_path / "user"
    monkeypatch.setenv("FORMFLIGHT_AIRCRAFT_DIR", str(user))
    shipped = (AIRCRAFT_DIR / "J3Cub" / "autopilot.toml").read_bytes()
    assert main(["aircraft", "setup", "J3Cub"]) == 0
    assert (user / "J3Cub" / "autopilot.toml").is_file() and (user / "J3Cub" / "setup_verification.png").is_file()
    assert (AIRCRAFT_DIR / "J3Cub" / "autopilot.toml").read_bytes() == shipped
    assert f"note: scenarios naming J3Cub use {AIRCRAFT_DIR / 'J3Cub' / 'autopilot.toml'}" in capsys.readouterr().err
    # an airframe formflight does not configure is found there
    (user / "c310").mkdir()
    shutil.copy(user / "J3Cub" / "autopilot.toml", user / "c310" / "autopilot.toml")
    assert resolve_aircraft("c310")[1] == user / "c310" / "autopilot.toml"
    assert ("c310", "JSBSim shipped", str(user / "c310" / "autopilot.toml")) in catalogue()


def test_setup_refuses_to_replace_a_file_it_did_not_write(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine" / "autopilot.toml"
    out.parent.mkdir()
    out.write_text("# my hand-tuned gains\n")
    assert main(["aircraft", "setup", "J3Cub", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "not written by `formflight aircraft setup`" in err[0]
    assert out.read_text() == "# my hand-tuned gains\n" and sorted(p.name for p in out.parent.iterdir()) == [
        "autopilot.toml"]
    # its own files it replaces (a second set-up into the same place)
    out2 = tmp_path / "gen" / "autopilot.toml"
    assert main(["aircraft", "setup", "J3Cub", "--out", str(out2)]) == 0
    assert main(["aircraft", "setup", "J3Cub", "--out", str(out2)]) == 0


def test_level_flight_hold_has_no_load_factor_bias_without_the_nz_feedback() -> None:
    """Body-axis Nz reads cos(alpha) in level flight: fed back (pitch_k_n 1, pitch_k_nz 0.2, the former design),
    c172r at 40 m/s (alpha 5 deg) answered a level command with a steady climb; the generated configuration
    (feedback off) holds the path."""
    from dataclasses import replace

    import numpy as np

    from guidance.constants import G_MPS2
    from sim.models.jsbsim.setup.harness import H, T

    p = load_autopilot_params(AIRCRAFT_DIR / "c172r" / "autopilot.toml")
    assert p.pitch_k_n == 0.0 and p.pitch_k_nz == 0.0
    bench = Bench("c172r")
    out = {}
    for label, q in (("generated", p), ("nz feedback", replace(p, pitch_k_n=1.0, pitch_k_nz=0.2))):
        tr = bench.closed_loop(q, 40.0, 20.0, lambda _t, _r: (0.0, G_MPS2, 0.0))
        t = tr.col(T) - tr.col(T)[0]
        late = t >= 5.0
        out[label] = (float(np.mean(tr.a_up_mps2()[late]) - G_MPS2), float(np.mean(np.gradient(tr.col(H), t)[late])))
    assert abs(out["generated"][0]) < 0.01 and abs(out["generated"][1]) < 0.2, out
    assert out["nz feedback"][0] > 0.02 and out["nz feedback"][1] > 0.3, out  # the bias the design removes
