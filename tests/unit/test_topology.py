"""[datalink] topology = "all": every UAV broadcasts; the leader's packets stay those of topology "leader"."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import sim.info.neighbours as neighbours
from sim.cli import main
from sim.info.layer import InfoLayer
from sim.output.rundir import write_run_dir
from sim.runner import run_scenario
from sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides

LOSSY = {"datalink.latency_ms": 100.0, "datalink.loss_p": 0.1}
#: flights compared bit for bit on one guidance path (the compiled one flies topology "all" step by step)
NUMPY = {"scenario.kernel": "numpy"}
ALL = {"datalink.topology": "all"}


@pytest.fixture(scope="module")
def s1() -> Scenario:
    return load_scenario("paper_scenario1")


def test_followers_broadcasting_leave_the_leaders_packets_and_the_flight_unchanged(s1: Scenario) -> None:
    lead = run_scenario(with_overrides(s1, **LOSSY, **NUMPY))
    phases = {"datalink.phase_offset_ms": [0, 10, 20, 30, 40, 50, 60]}
    every = run_scenario(with_overrides(s1, **LOSSY, **ALL, **phases, **NUMPY))
    np.testing.assert_array_equal(lead.result.x, every.result.x)
    for a, b in zip(lead.summary.followers, every.summary.followers, strict=True):
        assert a.link is not None and b.link is not None and a.link.neighbours is None
        nb = b.link.neighbours
        assert nb is not None and nb.count == len(lead.summary.followers) - 1
        assert {k: v for k, v in b.link.to_json().items() if k != "neighbours"} == a.link.to_json()
        # the same link model: ~10 % lost, ~100 ms old (+ up to a broadcast period), on their own draws
        assert 0.07 < nb.loss_fraction < 0.13 and nb.loss_fraction != b.link.loss_fraction
        assert 0.1 <= nb.msg_age_mean_s < 0.2 and nb.msg_age_max_s >= 0.15


def test_summary_json_has_neighbours_only_with_topology_all(s1: Scenario, tmp_path: Path) -> None:
    for name, extra in (("lead", {}), ("all", ALL)):
        write_run_dir(tmp_path / name, run_scenario(with_overrides(s1, **LOSSY, **extra)), figures=False)
    lead = json.loads((tmp_path / "lead" / "summary.json").read_text())["followers"][0]["link"]
    every = json.loads((tmp_path / "all" / "summary.json").read_text())["followers"][0]["link"]
    assert "neighbours" not in lead
    assert set(every["neighbours"]) == {"count", "msg_age_mean_s", "msg_age_max_s", "loss_fraction"}


def test_every_uav_holds_the_other_followers_estimates_with_their_own_phase(s1: Scenario) -> None:
    # 10 Hz broadcasts at a 20 Hz guidance step, follower 1 half a period after the others, no latency, no loss
    scn = with_overrides(s1, **ALL, **{"datalink.rate_hz": 10.0, "datalink.phase_offset_ms": [0, 50, 0, 0, 0, 0, 0],
                                       "datalink.timeout_ms": 500.0})
    n = scn.n_followers + 1
    info = InfoLayer(scn, 40)
    rng = np.random.default_rng(0)
    for k in range(40):
        x = rng.normal(size=(n, 6)) + 50.0
        info.estimate(k * 0.05, x)
        info.leader_rows(k, k * 0.05, [0.0] * 9, x)
        rows = info.neighbour_rows(k)
        assert rows is not None
        own = info.neighbours.own if info.neighbours is not None else None
        assert own is not None
        # follower 1 (row 0) sends at odd steps, the others at even steps; held by every other UAV at once
        expect = np.where(np.arange(n - 1) == 0, k - (k + 1) % 2 if k else 0, k - k % 2)
        for r in range(n):
            s_other = [s for s in range(n - 1) if s + 1 != r]
            np.testing.assert_array_equal(rows.held_step[s_other, r], expect[s_other], err_msg=f"step {k}")
        np.testing.assert_array_equal(rows.held_step[np.arange(n - 1), np.arange(1, n)], k)  # itself: now
        np.testing.assert_allclose(rows.age_s, (k - rows.held_step) * 0.05, atol=1e-12)
        held = rows.held_step[:, 0]  # what the leader holds: the followers' estimates at those steps
        np.testing.assert_array_equal(rows.messages[:, 0, :6], own[held, np.arange(1, n)])


def test_a_stepped_neighbour_link_gives_the_planned_ones_packets(s1: Scenario, monkeypatch: pytest.MonkeyPatch) -> None:
    scn = with_overrides(s1, **ALL, **NUMPY, **{"datalink.latency": "lognormal", "datalink.latency_ms": 60.0,
                                       "datalink.latency_log_sigma": 0.5, "datalink.loss": "gilbert-elliott",
                                       "datalink.loss_p": 0.2})
    planned = run_scenario(scn).summary
    monkeypatch.setattr(neighbours, "plan_applies", lambda cfg: False)
    stepped = run_scenario(scn).summary
    assert [f.link for f in planned.followers] == [f.link for f in stepped.followers]
    assert planned.followers[0].link is not None and planned.followers[0].link.neighbours is not None


def test_a_range_limited_neighbour_link_loses_far_followers(s1: Scenario) -> None:
    sm = run_scenario(with_overrides(s1, **ALL, **{"datalink.range_m": 45.0})).summary
    nb = [f.link.neighbours for f in sm.followers if f.link is not None and f.link.neighbours is not None]
    assert len(nb) == len(sm.followers) and max(n.loss_fraction for n in nb) > 0.2


def test_a_fleet_too_big_for_the_neighbour_record_is_refused_in_one_line(s1: Scenario) -> None:
    with pytest.raises(ScenarioError, match="topology = 'all'.*use topology = 'leader'"):
        InfoLayer(with_overrides(s1, **ALL), neighbours.MAX_LINK_STEPS // 30 + 1)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["datalink.topology=star"], "datalink.topology"),
        (["datalink.phase_offset_ms=[0, 10]"], "datalink.phase_offset_ms"),
        (["datalink.topology=all", "datalink.phase_offset_ms=[0, 10]"], "datalink.phase_offset_ms"),
    ],
)
def test_a_bad_topology_or_phase_count_is_a_one_line_error_exit_2(
    overrides: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    args = [a for o in overrides for a in ("--set", o)]
    rc = main(["run", "paper_scenario1", *args, "--out", str(out), "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and needle in err and err.startswith("formflight: error: "), err


def test_check_states_the_topology(s1: Scenario) -> None:
    from sim.cli.check import describe

    assert any("topology leader: leader -> followers" in ln for ln in describe(with_overrides(s1, **LOSSY)))
    text = "\n".join(describe(with_overrides(s1, **LOSSY, **ALL)))
    assert "topology all: every UAV -> every other UAV" in text and "link.neighbours" in text
