"""Bad input a new user meets: the commands agree with `check`, `--set` repairs a file, the fixes offered work.

Every case is exit 2 with one line naming the key or option and the fix, and nothing written.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import Any

import pytest
from cli_helpers import edited, one_line_error  # type: ignore[import-not-found]

from scenarios import SCENARIO_DIR
from sim.cli import main
from sim.scenario import Scenario, ScenarioError, load_scenario
from sim.scenario.errors import _first_model

S1 = SCENARIO_DIR / "paper_scenario1.toml"
COLLIDING = ("[[-30.0, 0.0, -30.0], [-30.0, 0.0, -29.0], [-60.0, 0.0, 45.0], [-60.0, 20.0, 0.0], "
             "[-60.0, 0.0, -45.0], [-90.0, -20.0, 0.0]]")


def nothing_written(tmp_path: Path, *keep: str) -> None:
    """Only the inputs the test wrote are in tmp_path (no run directory, no hidden partial)."""
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)


# ------------------------------------------------------------------------------------ A: a bad start, as check says


START_CASES = [
    pytest.param(["--set", "leader.position_m=[0,-50,0]"], "the start is under the terrain: UAV 6", id="under"),
    pytest.param(["--set", f"followers.initial_offsets_m={COLLIDING}", "--controller", "dsfc"],
                 "the start is a collision: UAVs 1 and 2 start within 1.00 m", id="collision"),
]


@pytest.mark.parametrize(("opts", "needle"), START_CASES)
def test_run_refuses_the_start_check_refuses(tmp_path, capsys, opts, needle):
    assert main(["check", str(S1), "--quick", *opts]) == 2
    said = one_line_error(capsys)
    assert needle in said
    assert main(["run", str(S1), "--out", str(tmp_path / "r"), "--no-figures", *opts]) == 2
    assert one_line_error(capsys) == said
    nothing_written(tmp_path)


def test_compare_refuses_a_start_under_the_terrain(tmp_path, capsys):
    p = edited(tmp_path, S1, "position_m = [0.0, 100.0, 0.0]", "position_m = [0.0, -50.0, 0.0]")
    assert main(["compare", p, "--out", str(tmp_path / "c"), "--no-figures"]) == 2
    assert "the start is under the terrain: UAV 6 starts 79.0 m below the surface" in one_line_error(capsys)
    nothing_written(tmp_path, "s.toml")


# ------------------------------------------------------------------- B: --set applies before the file is validated


def test_set_repairs_a_file_value_the_file_alone_fails_on(tmp_path, capsys):
    late = edited(tmp_path, S1, "ts_s = 10.0", "ts_s = 7.0", name="late.toml")
    assert main(["check", late, "--quick"]) == 2
    assert "late.toml: controller.ppfc.p_per_s = 0.6 is too small for ts_s = 7 s" in one_line_error(capsys)
    out = tmp_path / "r"
    assert main(["run", late, "--set", "controller.ppfc.p_per_s=0.9", "--out", str(out), "--no-figures",
                 "--duration", "2"]) in (0, 3)
    assert (out / "summary.json").is_file()


def test_set_repairs_a_value_out_of_range(tmp_path, capsys):
    fast = edited(tmp_path, S1, "speed_mps = 40.0", "speed_mps = 400.0", name="fast.toml")
    assert main(["check", fast, "--quick"]) == 2
    assert "fast.toml: leader.speed_mps = 400.0: outside the allowed range" in one_line_error(capsys)
    assert main(["check", fast, "--quick", "--set", "leader.speed_mps=40"]) == 0


def test_an_error_says_whether_the_value_came_from_set_or_the_file(tmp_path, capsys):
    late = edited(tmp_path, S1, "ts_s = 10.0", "ts_s = 7.0", name="late.toml")
    assert main(["check", late, "--quick", "--set", "controller.ppfc.p_per_s=0.72"]) == 2
    assert one_line_error(capsys).startswith(
        "formflight: error: " + late + " (--set controller.ppfc.p_per_s): controller.ppfc.p_per_s = 0.72 is too small")
    assert main(["check", str(S1), "--quick", "--set", "controller.ppfc.ts_s=6"]) == 2
    assert f"{S1} (with --set controller.ppfc.ts_s): controller.ppfc.p_per_s = 0.6 is too small" in one_line_error(
        capsys)
    assert main(["check", str(S1), "--quick", "--duration", "1e9"]) == 2
    assert one_line_error(capsys).startswith(f"formflight: error: {S1} (--duration): scenario.duration_s = 1000000000")


# --------------------------------------------------------------------- C: the fix a step-ratio error offers passes


def refused(overrides: dict) -> str:
    with pytest.raises(ScenarioError) as err:
        load_scenario("c172p_mission", overrides)
    return str(err.value)


@pytest.mark.parametrize("start", [{"jsbsim.physics_hz": 90}, {"jsbsim.physics_hz": 30}, {"jsbsim.physics_hz": 47},
                                   {"jsbsim.physics_hz": 90, "scenario.dt_s": 0.0444444},
                                   {"jsbsim.physics_hz": 90, "scenario.dt_s": 0.025}])
def test_every_dt_fix_offered_is_accepted(start):
    msg = refused(start)
    assert "must be a whole number of JSBSim steps" in msg
    dts = re.findall(r"dt_s = ([0-9.e-]+) \(\d+ steps?\)(?: with output\.sample_dt_s = ([0-9.e-]+))?", msg)
    rates = re.search(r"jsbsim\.physics_hz = ([0-9.]+)(?: or ([0-9.]+))? \(whole", msg)
    assert dts, msg
    for dt, sample in dts:
        extra = {"output.sample_dt_s": float(sample)} if sample else {}
        load_scenario("c172p_mission", {**start, "scenario.dt_s": float(dt), **extra})  # accepted
    for hz in (rates.groups() if rates else ()):
        if hz is not None:
            load_scenario("c172p_mission", {**start, "jsbsim.physics_hz": float(hz)})


def test_the_autopilot_and_sample_fixes_offered_are_accepted():
    msg = refused({"jsbsim.physics_hz": 100, "jsbsim.autopilot_hz": 30})
    rates = re.search(r"e\.g\. ([0-9., ]+) with 100", msg)
    assert rates, msg
    for hz in rates.group(1).split(", "):
        load_scenario("c172p_mission", {"jsbsim.physics_hz": 100, "jsbsim.autopilot_hz": float(hz)})
    msg = refused({"scenario.dt_s": 1 / 60, "jsbsim.physics_hz": 120, "output.sample_dt_s": 0.05 + 1e-3})
    sample = re.search(r"e\.g\. ([0-9.e-]+)$", msg)
    assert sample, msg
    load_scenario("c172p_mission", {"scenario.dt_s": 1 / 60, "output.sample_dt_s": float(sample.group(1))})


# ----------------------------------------------------------------- D: the keys a message names exist in the schema

#: ``section.key`` (and deeper) for every table of the scenario, as messages name them
KEY_REF = re.compile(r"(?<![\w./])(" + "|".join(sorted(Scenario.model_fields)) + r")\.([a-z_][a-z0-9_]*"
                     r"(?:\.[a-z_][a-z0-9_]*)*)")


def unknown_keys(text: str) -> list[str]:
    """The dotted scenario keys text names that the schema does not have (file names and modules aside)."""
    bad = []
    for m in KEY_REF.finditer(text):
        parts = [m.group(1), *m.group(2).split(".")]
        if parts[-1] in ("json", "parquet", "csv", "npz", "toml") or (SRC / "/".join(parts[:2])).with_suffix(
                ".py").exists():
            continue
        model: Any = Scenario
        for p in parts:
            fields = getattr(model, "model_fields", None)
            if fields is None:
                break  # a table of free keys (a formation's name): cannot tell
            if p not in fields:
                bad.append(m.group(0))
                break
            model = _first_model(fields[p].annotation)
    return bad


SRC = Path(__file__).resolve().parents[2]


def test_a_search_that_runs_out_names_keys_the_scenario_has(capsys):
    assert main(["check", str(SCENARIO_DIR / "paper_mission.toml"), "--set", "planner.max_expansions=5"]) == 2
    err = one_line_error(capsys)
    assert "raise planner.max_expansions, coarsen planner.closed_xyz_m/planner.closed_angle_deg" in err
    assert "closed_angle_rad" not in err and unknown_keys(err) == []
    assert main(["check", str(SCENARIO_DIR / "paper_mission.toml"), "--set", "planner.y_max_m=50"]) == 2
    err = one_line_error(capsys)
    assert "y <= planner.y_max_m=50 m; move it inside or raise planner.y_max_m" in err and unknown_keys(err) == []


def test_every_key_a_message_names_exists():
    """Every ``section.key`` in a string of sim/, planner/ and guidance/ (docstrings aside) is a scenario key."""
    bad = []
    for root in ("sim", "planner", "guidance"):
        for path in sorted((SRC / root).rglob("*.py")):
            tree = ast.parse(path.read_text())
            docs = {id(n.body[0].value) for n in ast.walk(tree)
                    if isinstance(n, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
                    and n.body and isinstance(n.body[0], ast.Expr)}
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                    bad += [f"{path.relative_to(SRC)}:{node.lineno}: {k}" for k in unknown_keys(node.value)]
    assert bad == []


# ---------------------------------------------------------------- E: an --out that cannot be made: one line, exit 2

MISSION = str(SCENARIO_DIR / "paper_mission.toml")
OUT_COMMANDS = [
    pytest.param(["run", str(S1), "--no-figures"], id="run"),
    pytest.param(["compare", str(S1), "--no-figures"], id="compare"),
    pytest.param(["plan", MISSION, "--no-figures"], id="plan"),
    pytest.param(["sweep", str(S1), "--set", "controller.ppfc.p_per_s=0.6,0.7"], id="sweep"),
    pytest.param(["reproduce", "--no-figures"], id="reproduce"),
    pytest.param(["campaign", "run", "switching_cost"], id="campaign"),
    pytest.param(["guide", str(S1), "--vehicle", "udpout:127.0.0.1:9", "--profile", "ardupilot"], id="guide"),
]


@pytest.mark.parametrize("cmd", OUT_COMMANDS)
def test_an_out_under_a_file_is_refused_in_one_line(tmp_path, capsys, monkeypatch, cmd):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("mine\n")
    assert main([*cmd, "--out", "afile/sub"]) == 2
    err = one_line_error(capsys)
    assert err.startswith("formflight: error: --out afile/sub: ") and "afile is a file, not a directory" in err
    nothing_written(tmp_path, "afile")
    assert (tmp_path / "afile").read_text() == "mine\n"


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("cmd", OUT_COMMANDS[:4])
def test_an_out_where_no_directory_can_be_made_is_refused_in_one_line(capsys, cmd):
    assert main([*cmd, "--out", "/proc/formflight-test/sub"]) == 2
    err = one_line_error(capsys)
    assert err.startswith("formflight: error: --out /proc/formflight-test/sub: cannot make a directory in /proc (")


def test_the_out_check_leaves_nothing_behind(tmp_path):
    from sim.output.atomic import check_out_dir

    check_out_dir(tmp_path / "new" / "deeper")
    assert list(tmp_path.iterdir()) == []
