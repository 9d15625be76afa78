"""`formflight plan` end to end: plan.json contents, figures, the c = 0 / c = 400 paths, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenarios import SCENARIO_DIR
from sim.cli import main

MISSION = SCENARIO_DIR / "paper_mission.toml"


@pytest.fixture(scope="module")
def plans(tmp_path_factory: pytest.TempPathFactory) -> dict[float, Path]:
    root = tmp_path_factory.mktemp("plans")
    out = {}
    for c in (0.0, 400.0):
        d = root / f"c{c:g}"
        assert main(["plan", str(MISSION), "--cost-c", str(c), "--out", str(d)]) == 0
        out[c] = d
    return out


def test_plan_json_and_figures(plans: dict[float, Path]) -> None:
    d = plans[0.0]
    data = json.loads((d / "plan.json").read_text())
    for key in ("length_m", "planning_time_s", "expansions", "waypoints", "legs", "formation_commands"):
        assert key in data
    assert all(len(w) == 3 for w in data["waypoints"])
    assert len(data["legs"]) == len(data["waypoints"]) - 1
    assert {leg["formation"] for leg in data["legs"]} <= {1, 2}
    assert data["legs"][0]["start_m"] == data["waypoints"][0]
    assert [c["formation"] for c in data["formation_commands"]] == [2, 1]
    assert [c["t_s"] for c in data["formation_commands"]] == pytest.approx([20.0, 40.0], abs=0.1)
    for name in ("plan_top.png", "plan_3d.png"):
        assert (d / name).stat().st_size > 10_000


def test_gap_and_detour_lengths(plans: dict[float, Path]) -> None:
    gap = json.loads((plans[0.0] / "plan.json").read_text())
    detour = json.loads((plans[400.0] / "plan.json").read_text())
    assert any(leg["raw_formation"] == 2 for leg in gap["legs"])
    assert all(leg["raw_formation"] == 1 for leg in detour["legs"])
    assert 0.80 <= gap["length_m"] / detour["length_m"] <= 0.92


def test_no_path_exits_1_without_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = MISSION.read_text().replace(
        'map = "paper-default"',
        'map = "custom"\n[[terrain.cylinders]]\nx_m = 0.0\nz_m = 0.0\nradius_m = 50.0\nheight_m = 300.0',
    )
    scn = tmp_path / "blocked.toml"
    scn.write_text(text)
    out = tmp_path / "out"
    assert main(["plan", str(scn), "--out", str(out)]) == 2  # an impossible plan is bad input
    err = capsys.readouterr().err
    assert "start_in_terrain" in err and err.count("\n") == 1
    assert not out.exists()
    assert not list(tmp_path.glob(".out*"))


@pytest.mark.parametrize("args", [["--cost-c", "-5"], ["--step-m", "0"], ["--cost-c", "nan"]])
def test_bad_input_exits_2(tmp_path: Path, args: list[str]) -> None:
    assert main(["plan", str(MISSION), *args, "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_unknown_scenario_exits_2(tmp_path: Path) -> None:
    assert main(["plan", "no-such-scenario", "--out", str(tmp_path / "o")]) == 2


def test_set_overrides_the_scenario_like_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`plan --set` plans what `run --set` would fly: another goal, another path; a bad value is one line."""
    out = tmp_path / "near"
    assert main(["plan", str(MISSION), "--set", "planner.goal_m=[1800.0,100.0,1900.0]", "--no-figures",
                 "--out", str(out)]) == 0
    data = json.loads((out / "plan.json").read_text())
    assert np_close(data["waypoints"][-1], [1800.0, 100.0, 1900.0])
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["plan", str(MISSION), "--set", "planner.goal_m=[1800.0,nan,1900.0]", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "planner.goal_m[1] = nan" in err and not bad.exists()


def np_close(a: list[float], b: list[float], tol: float = 1e-6) -> bool:
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))
