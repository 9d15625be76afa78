"""Campaigns on real Dask clusters: worker-count independence, a hand-started scheduler, resume after SIGKILL,
failure isolation, bad campaign files. Every cluster runs on 127.0.0.1 and is torn down by the test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from sim.cli import main
from sim.experiments.campaign.engine import ERROR, WORKER_LOST, run_campaign
from sim.experiments.campaign.spec import CampaignError, load_campaign, parse_campaign
from sim.experiments.campaign.store import CASES_DIR, FOLLOWERS_DIR, TIMING_COLUMNS, read_rows

SMALL = """
[campaign]
name = "small"
scenario = "paper_scenario1"
model = "point-mass"
seed = 3
samples = 3

[grid]
"controller.type" = ["ppfc", "dsfc"]
"scenario.duration_s" = [12.0]

[random."followers.initial_sigma_m"]
dist = "uniform"
low = 0.5
high = 4.0
"""


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def _values(out: Path, sub: str = CASES_DIR) -> list[dict[str, Any]]:
    """The dataset's rows without the machine-dependent columns, in case order."""
    rows = pq.read_table(out / sub).to_pylist()
    return sorted(({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows),
                  key=lambda r: (r["index"], r.get("follower") or 0))


def test_seeds_depend_on_the_index_only(tmp_path: Path) -> None:
    a = load_campaign(_write(tmp_path, SMALL))
    more = SMALL.replace("samples = 3", "samples = 5")
    b = load_campaign(_write(tmp_path, more, "d.toml"))
    # case 1 of the 3-sample campaign and case 1 of the 5-sample one are the same draw (same index)
    assert a.cases[1].seed == b.cases[1].seed
    assert a.cases[1].overrides == b.cases[1].overrides
    assert len({c.seed for c in a.cases}) == len(a.cases)
    assert len({c.hash for c in a.cases}) == len(a.cases)


def test_same_values_on_one_and_two_workers(tmp_path: Path) -> None:
    plan = load_campaign(_write(tmp_path, SMALL))
    c1 = run_campaign(plan, tmp_path / "w1", workers=1, echo=lambda s: None)
    c2 = run_campaign(plan, tmp_path / "w2", workers=2, echo=lambda s: None)
    assert c1.done == c2.done == 6 and c1.failed == c2.failed == 0
    v1, v2 = _values(tmp_path / "w1"), _values(tmp_path / "w2")
    assert v1 == v2
    assert len(v1) == 6 and {r["outcome"] for r in v1} == {"completed"}
    # the random factor really varies and the metrics follow it
    assert len({r["followers.initial_sigma_m"] for r in v1}) == 6
    assert len({r["max_bound_violation_m"] for r in v1 if r["controller.type"] == "dsfc"}) > 1
    assert _values(tmp_path / "w1", FOLLOWERS_DIR) == _values(tmp_path / "w2", FOLLOWERS_DIR)
    assert len(_values(tmp_path / "w1", FOLLOWERS_DIR)) == 6 * 6


def _start(cmd: list[str], **kw: Any) -> subprocess.Popen[bytes]:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, **kw)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def test_campaign_on_a_hand_started_scheduler(tmp_path: Path) -> None:
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, the campaign through --scheduler."""
    bindir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    procs = [_start([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(sched_file)])]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.exists(), "dask scheduler did not start"
        import json

        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(_start([str(bindir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                 "--no-dashboard", "--host", "127.0.0.1"], cwd=str(tmp_path)))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        camp = _write(tmp_path, SMALL)
        code = main(["campaign", str(camp), "--out", str(tmp_path / "remote"), "--scheduler", address,
                     "--no-report"])
        assert code == 0
        plan = load_campaign(camp)
        run_campaign(plan, tmp_path / "local", workers=2, echo=lambda s: None)
        assert _values(tmp_path / "remote") == _values(tmp_path / "local")
        workers = {r["worker"] for r in read_rows(tmp_path / "remote" / CASES_DIR)}
        assert len(workers) == 2, f"both hand-started workers should have flown cases, got {workers}"
    finally:
        _stop(procs)


def test_unreachable_scheduler_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["campaign", str(_write(tmp_path, SMALL)), "--out", str(tmp_path / "o"),
                 "--scheduler", "tcp://127.0.0.1:9"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the Dask scheduler" in err[0]
    assert not (tmp_path / "o").exists()  # nothing written: a later run needs no --resume
    # a finished campaign resumed with nothing left to fly needs no scheduler
    camp = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1"), "one.toml")
    assert main(["campaign", str(camp), "--out", str(tmp_path / "done"), "--workers", "1", "--no-report"]) == 0
    assert main(["campaign", str(camp), "--out", str(tmp_path / "done"), "--resume", "--no-report",
                 "--scheduler", "tcp://127.0.0.1:9"]) == 0


MISSION = """
[campaign]
name = "kill-and-resume"
scenario = "paper_scenario1"
model = "point-mass"
seed = 5
samples = 24

[random."followers.initial_sigma_m"]
dist = "uniform"
low = 0.0
high = 3.0
"""


def test_sigkill_then_resume_gives_the_uninterrupted_dataset(tmp_path: Path) -> None:
    camp = _write(tmp_path, MISSION)
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import time
        from sim.experiments.campaign.engine import run_case, run_campaign
        from sim.experiments.campaign.spec import load_campaign

        def slow(base, task):   # every case takes at least 0.3 s so the kill lands mid-way
            time.sleep(0.3)
            return run_case(base, task)

        run_campaign(load_campaign({str(camp)!r}), __import__('pathlib').Path({str(out)!r}), workers=2,
                     flush_cases=1, flush_s=0.0, case_fn=slow, echo=lambda s: None)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(tmp_path))
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            parts = list((out / CASES_DIR).glob("part-*.parquet")) if (out / CASES_DIR).is_dir() else []
            if len(parts) >= 3:
                break
            assert proc.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    partial = read_rows(out / CASES_DIR)
    assert 0 < len(partial) < 24, f"the kill should land mid-way, {len(partial)} rows were written"
    plan = load_campaign(camp)
    counts = run_campaign(plan, out, workers=2, resume=True, echo=lambda s: None)
    assert counts.skipped == len(partial) and counts.done == 24 - len(partial)
    run_campaign(plan, tmp_path / "whole", workers=2, echo=lambda s: None)
    assert _values(out) == _values(tmp_path / "whole")
    assert _values(out, FOLLOWERS_DIR) == _values(tmp_path / "whole", FOLLOWERS_DIR)


class _Killed(BaseException):
    """Stands for SIGKILL inside the test process: nothing after it runs, no later write reaches the disk."""


def test_a_kill_between_the_two_part_writes_loses_no_follower_rows(tmp_path: Path, monkeypatch) -> None:
    """The process dies right after the first of a flush's two part files: resume still completes both datasets.

    Cases count as finished by cases.parquet; were its part written before the followers' one, such a kill left
    finished cases whose follower rows a resume never writes.
    """
    from sim.experiments.campaign import store

    plan = load_campaign(_write(tmp_path, SMALL))
    out = tmp_path / "killed"
    real_flush = store.PartWriter.flush
    calls = {"n": 0}

    def flush_then_die(self: store.PartWriter) -> None:
        calls["n"] += 1
        if calls["n"] > 3:  # dead: the flushes in run_campaign's clean-up never happen
            raise _Killed
        real_flush(self)
        if calls["n"] == 3:  # the first write of the second case's flush is on disk, the second is not
            raise _Killed

    monkeypatch.setattr(store.PartWriter, "flush", flush_then_die)
    with pytest.raises(_Killed):
        run_campaign(plan, out, workers=1, flush_cases=1, flush_s=0.0, echo=lambda s: None)
    monkeypatch.setattr(store.PartWriter, "flush", real_flush)
    counts = run_campaign(plan, out, workers=1, resume=True, echo=lambda s: None)
    assert counts.skipped == 1 and counts.done == len(plan.cases) - 1  # only the first case's pair was complete
    run_campaign(plan, tmp_path / "whole", workers=1, echo=lambda s: None)
    assert _values(out) == _values(tmp_path / "whole")
    assert _values(out, FOLLOWERS_DIR) == _values(tmp_path / "whole", FOLLOWERS_DIR)


def _faulty_campaign(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, **kw: Any
) -> tuple[Any, dict[int, dict[str, Any]], Path]:
    """SMALL on 2 workers with campaign_faults.faulty_case (case 1 raises, 2 kills its worker once, 3 always):
    the counts, the cases' rows by index and the fault markers' directory."""
    from campaign_faults import faulty_case  # type: ignore[import-not-found]

    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("FORMFLIGHT_TEST_FAULT_DIR", str(marks))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    plan = load_campaign(_write(tmp_path, SMALL))
    counts = run_campaign(plan, tmp_path / "o", workers=2, case_fn=faulty_case, echo=lambda s: None, **kw)
    return counts, {r["index"]: r for r in read_rows(tmp_path / "o" / CASES_DIR)}, marks


def test_a_raising_case_and_a_killed_worker_are_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    counts, rows, marks = _faulty_campaign(tmp_path, monkeypatch)
    assert sorted(rows) == list(range(6))
    assert rows[1]["outcome"] == ERROR and "injected failure in case 1" in rows[1]["outcome_detail"]
    assert rows[2]["outcome"] == "completed", "a worker that died once: its case is retried and completes"
    assert (marks / "case2-killed-once").exists()
    assert rows[3]["outcome"] == WORKER_LOST
    assert len(list(marks.glob("case3-attempt-*"))) == 2, "retried exactly once"
    for i in (0, 4, 5):
        assert rows[i]["outcome"] == "completed"
    assert counts.failed == 2
    assert all(rows[i]["requirements_met"] is False for i in (1, 3))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (SMALL.replace("samples = 3", "samplez = 3"), "samplez: unknown key. Did you mean 'samples'?"),
        (SMALL.replace('dist = "uniform"', 'dist = "unifrom"'), "unknown distribution 'unifrom'"),
        (SMALL.replace("low = 0.5", "low = 9.0"), "low 9.0 > high 4.0"),
        (SMALL.replace('"scenario.duration_s" = [12.0]', '"scenario.duration_s" = []'), "the value list is empty"),
        (SMALL.replace('"controller.type" = ["ppfc", "dsfc"]', '"controller.typ" = ["ppfc"]'), "controller.typ"),
        (SMALL.replace('"controller.type" = ["ppfc", "dsfc"]', '"controller.type" = ["ppfc", "pid"]'), "case 3"),
    ],
)
def test_bad_campaign_files_exit_2_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    out = tmp_path / "out"
    code = main(["campaign", str(_write(tmp_path, text)), "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formflight: error: ") and needle in err[0], err
    assert not out.exists()


def test_refuses_a_user_directory_and_keeps_its_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["campaign", str(_write(tmp_path, SMALL)), "--out", str(out)]) == 2
    assert "not a formflight campaign directory" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_report_and_its_rebuild(tmp_path: Path) -> None:
    camp = _write(tmp_path, SMALL)
    out = tmp_path / "o"
    assert main(["campaign", str(camp), "--out", str(out), "--workers", "2"]) == 0
    report = (out / "report.md").read_text()
    assert "## controller.type" in report and "## followers.initial_sigma_m" in report
    assert "95 % CI" in report and "## Worst cases" in report
    assert "formflight run paper_scenario1 --model point-mass --set controller.type=" in report
    assert (out / "success_rate.png").stat().st_size > 1000 and (out / "distributions.png").is_file()
    (out / "report.md").unlink()
    assert main(["campaign", "report", str(out)]) == 0
    assert (out / "report.md").read_text() == report


def test_random_vectors_and_wind(tmp_path: Path) -> None:
    plan = parse_campaign({
        "campaign": {"name": "v", "scenario": "paper_scenario1", "model": "jsbsim", "samples": 4, "seed": 1},
        "random": {
            "jsbsim.wind_ned_mps": {"dist": "wind", "speed_mps": [2.0, 6.0], "from_deg": [0.0, 90.0]},
            # per-follower perturbations of the F1 slots the scenario starts in
            "followers.initial_offsets_m": {"dist": "normal", "mean": [[-30, 0, -30], [-30, 0, 30], [-60, 0, 45],
                                                                       [-60, 20, 0], [-60, 0, -45], [-90, -20, 0]],
                                            "sd": 1.0},
            "followers.initial": {"dist": "choice", "values": ["offsets"]},
        },
    }, source="t")
    import math

    for c in plan.cases:
        ov = dict(c.overrides)
        n, e, d = ov["jsbsim.wind_ned_mps"]  # type: ignore[misc]
        assert 2.0 <= math.hypot(n, e) <= 6.0 and d == 0.0
        assert n <= 1e-9 and e <= 1e-9  # blowing FROM the north-east quadrant: towards south-west
        offs = ov["followers.initial_offsets_m"]
        assert isinstance(offs, list) and len(offs) == 6 and all(len(o) == 3 for o in offs)
    with pytest.raises(CampaignError, match="sd = -1.0 is negative"):
        parse_campaign({"campaign": {"name": "v"}, "random": {"followers.initial_sigma_m": {"dist": "normal",
                                                                                            "mean": 1.0, "sd": -1.0}}})


def test_the_report_command_re_flies_the_case_exactly(tmp_path: Path) -> None:
    import json
    import shlex

    from sim.experiments.campaign.report import rerun_command
    from sim.experiments.campaign.store import read_campaign_json

    camp = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1"))
    out = tmp_path / "o"
    run_campaign(load_campaign(camp), out, workers=1, echo=lambda s: None)
    meta = read_campaign_json(out)
    for row in read_rows(out / CASES_DIR):
        cmd = shlex.split(rerun_command(meta, row))
        assert cmd[:2] == ["formflight", "run"]
        run_dir = tmp_path / f"rerun-{row['index']}"
        code = main([*cmd[1:], "--out", str(run_dir), "--no-figures"])
        summary = json.loads((run_dir / "summary.json").read_text())
        assert code == (0 if row["requirements_met"] else 3)
        for key in ("formation_time_s", "max_bound_violation_m", "min_separation_m", "min_terrain_clearance_m",
                    "seed", "requirements_met"):
            assert summary[key] == row[key], key


def test_a_case_past_its_time_limit_is_a_timeout(tmp_path: Path) -> None:
    """1 ms for 600 simulated seconds (a compiled point-mass flight of 12 s takes about 1 ms: the limit must be
    one no case can meet, or the test depends on the machine's speed)."""
    camp = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1\ncase_timeout_s = 0.001")
                  .replace('"scenario.duration_s" = [12.0]', '"scenario.duration_s" = [600.0]'))
    counts = run_campaign(load_campaign(camp), tmp_path / "o", workers=1, echo=lambda s: None)
    rows = read_rows(tmp_path / "o" / CASES_DIR)
    assert counts.failed == 2 and {r["outcome"] for r in rows} == {"timeout"}
    assert all("wall-time limit" in r["outcome_detail"] and r["requirements_met"] is False for r in rows)


def test_keep_runs_writes_each_case_run_directory(tmp_path: Path) -> None:
    import json

    camp = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1"))
    out = tmp_path / "o"
    assert main(["campaign", str(camp), "--out", str(out), "--workers", "1", "--keep-runs", "--no-report"]) == 0
    rows = {r["index"]: r for r in read_rows(out / CASES_DIR)}
    for i, row in rows.items():
        summary = json.loads((out / "runs" / f"case-{i:05d}" / "summary.json").read_text())
        assert summary["seed"] == row["seed"] and summary["max_bound_violation_m"] == row["max_bound_violation_m"]
        assert (out / "runs" / f"case-{i:05d}" / "timeseries.csv").is_file()


def test_resume_refuses_a_changed_campaign(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    camp = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1"))
    out = tmp_path / "o"
    assert main(["campaign", str(camp), "--out", str(out), "--workers", "1", "--no-report"]) == 0
    before = _values(out)
    changed = _write(tmp_path, SMALL.replace("samples = 3", "samples = 1").replace("seed = 3", "seed = 4"), "d.toml")
    assert main(["campaign", str(changed), "--out", str(out), "--resume"]) == 2
    assert "--resume continues the same campaign only" in capsys.readouterr().err
    assert main(["campaign", str(camp), "--out", str(out), "--resume", "--no-report"]) == 0  # nothing left to fly
    assert _values(out) == before
    # the record keeps the first session beside the empty resume (it kept only the resume's 'flown 0')
    rec = json.loads((out / "campaign.json").read_text())
    n = rec["n_cases"]
    assert [(x["flown"], x["skipped"]) for x in rec["sessions"]] == [(n, 0), (0, n)]
    assert rec["counts"]["flown"] == 0 and rec["wall_time_s_all_sessions"] >= rec["sessions"][0]["wall_time_s"]


def test_batches_give_the_datasets_of_one_case_per_task(tmp_path: Path) -> None:
    """Several cases per Dask task (on 2 workers) and one case per task (on 1) write the same datasets."""
    plan = load_campaign(_write(tmp_path, SMALL.replace("samples = 3", "samples = 5")))
    one = run_campaign(plan, tmp_path / "single", workers=1, batch=1, echo=lambda s: None)
    many = run_campaign(plan, tmp_path / "batched", workers=2, batch=4, echo=lambda s: None)
    assert one.done == many.done == 10 and one.failed == many.failed == 0
    assert _values(tmp_path / "batched") == _values(tmp_path / "single")
    assert _values(tmp_path / "batched", FOLLOWERS_DIR) == _values(tmp_path / "single", FOLLOWERS_DIR)
    assert [r["index"] for r in _values(tmp_path / "batched")] == list(range(10))


def test_a_killed_worker_in_a_batch_loses_only_its_killer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Batches of 3: the batch whose worker died is flown again one case per task; the killer is tried twice."""
    counts, rows, marks = _faulty_campaign(tmp_path, monkeypatch, batch=3)
    assert sorted(rows) == list(range(6))
    assert rows[1]["outcome"] == ERROR and "injected failure in case 1" in rows[1]["outcome_detail"]
    assert rows[2]["outcome"] == "completed" and (marks / "case2-killed-once").exists()
    assert rows[3]["outcome"] == WORKER_LOST and rows[3]["attempts"] == 2
    assert len(list(marks.glob("case3-attempt-*"))) == 2, "tried in its batch, then once alone"
    assert all(rows[i]["outcome"] == "completed" for i in (0, 4, 5))
    assert counts.failed == 2 and counts.done == 6
