"""Output directories: a re-run replaces only formflight's own files, refuses to overwrite a user's, cleans the
stale partials of dead runs, and gives its files the modes the umask asks for."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios import SCENARIO_DIR
from sim.cli import main
from sim.output.atomic import MARKER, OutputError, atomic_dir, read_marker

S1 = str(SCENARIO_DIR / "paper_scenario1.toml")
#: exit codes of a run that completed (its requirements met, or not: short runs may miss a deadline)
DONE = (0, 3)


def marker_files(d: Path) -> set[str]:
    """The files the marker of ``d`` says formflight wrote."""
    m = read_marker(d)
    assert m is not None and m.complete and m.files is not None
    return set(m.files)


def files_under(d: Path) -> set[str]:
    return {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file() and p.name != MARKER}


def partials(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.*"))


def test_rerun_keeps_user_files_and_replaces_only_its_own(tmp_path: Path):
    out = tmp_path / "R"
    assert main(["run", S1, "--out", str(out), "--duration", "8"]) in DONE
    first = marker_files(out)
    assert first == files_under(out) and "summary.json" in first and "states.png" in first
    # README's own example, then a user's note and folder
    assert main(["mavlink", "export", str(out), "--out", str(out / "setpoints.tlog")]) == 0
    tlog = (out / "setpoints.tlog").read_bytes()
    (out / "notes.md").write_text("my notes\n")
    (out / "mine").mkdir()
    (out / "mine" / "data.txt").write_text("keep me\n")

    assert main(["run", S1, "--out", str(out), "--duration", "6", "--no-figures"]) in DONE
    assert (out / "setpoints.tlog").read_bytes() == tlog
    assert (out / "notes.md").read_text() == "my notes\n"
    assert (out / "mine" / "data.txt").read_text() == "keep me\n"
    second = marker_files(out)
    # the new run's files exactly; the first run's figures (formflight's, not written this time) are gone
    assert second == files_under(out) - {"setpoints.tlog", "notes.md", "mine/data.txt"}
    assert not (out / "states.png").exists() and "states.png" not in second
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == pytest.approx(6.0, abs=0.1)
    assert partials(out) == []


def test_user_file_named_like_an_output_is_refused_and_nothing_changes(tmp_path: Path, capsys):
    out = tmp_path / "R"
    assert main(["run", S1, "--out", str(out), "--duration", "5", "--no-figures"]) in DONE
    summary = (out / "summary.json").read_bytes()
    (out / "plan.json").write_text('{"mine": true}\n')  # scenario 1 writes no plan.json; the mission does
    capsys.readouterr()
    rc = main(["run", "paper_mission", "--out", str(out), "--duration", "5", "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("formflight: error: ") and "plan.json" in err and "move it" in err
    assert (out / "plan.json").read_text() == '{"mine": true}\n'
    assert (out / "summary.json").read_bytes() == summary
    assert marker_files(out) == files_under(out) - {"plan.json"}
    assert partials(out) == []


def test_foreign_directory_still_refused(tmp_path: Path, capsys):
    out = tmp_path / "R"
    out.mkdir()
    (out / "thesis.tex").write_text("x")
    assert main(["run", S1, "--out", str(out), "--duration", "2", "--no-figures"]) == 2
    assert "did not write" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_nested_outputs_keep_user_files_in_subdirectories(tmp_path: Path):
    """compare/reproduce write run directories inside their own: a user file inside one of them stays."""
    out = tmp_path / "C"

    def fill(version: str):
        def inner(d: Path) -> None:
            (d / "run.txt").write_text(version)

        def outer(d: Path) -> None:
            atomic_dir(d / "point-mass", inner)
            (d / "report.json").write_text(version)

        return outer

    atomic_dir(out, fill("1"))
    (out / "point-mass" / "user.txt").write_text("u")
    atomic_dir(out, fill("2"))
    assert (out / "point-mass" / "user.txt").read_text() == "u"
    assert (out / "point-mass" / "run.txt").read_text() == "2"
    assert marker_files(out) == {"report.json", "point-mass/run.txt", f"point-mass/{MARKER}"}
    assert marker_files(out / "point-mass") == {"run.txt"}


def test_failed_write_leaves_the_previous_output_and_no_partial(tmp_path: Path):
    out = tmp_path / "R"
    atomic_dir(out, lambda d: (d / "summary.json").write_text("old"))

    def broken(d: Path) -> None:
        (d / "summary.json").write_text("new")
        raise RuntimeError("figure failed")

    with pytest.raises(RuntimeError):
        atomic_dir(out, broken)
    assert (out / "summary.json").read_text() == "old"
    assert partials(out) == []


def test_legacy_marker_replaces_same_named_files_only(tmp_path: Path):
    """A directory written before the manifest existed: outputs of the same name are formflight's, others stay."""
    out = tmp_path / "R"
    out.mkdir()
    (out / MARKER).write_text("formflight output directory\n")
    (out / "summary.json").write_text("old")
    (out / "notes.md").write_text("mine")
    atomic_dir(out, lambda d: (d / "summary.json").write_text("new"))
    assert (out / "summary.json").read_text() == "new"
    assert (out / "notes.md").read_text() == "mine"
    assert marker_files(out) == {"summary.json"}


def test_output_dir_in_place_of_a_user_directory_is_refused(tmp_path: Path):
    out = tmp_path / "R"
    atomic_dir(out, lambda d: (d / "a.txt").write_text("1"))
    (out / "figs").mkdir()

    def fill(d: Path) -> None:
        (d / "figs").write_text("a file where the user has a folder")

    with pytest.raises(OutputError, match="figs"):
        atomic_dir(out, fill)
    assert (out / "figs").is_dir() and (out / "a.txt").read_text() == "1"


def test_stale_partials_of_dead_runs_are_removed_others_kept(tmp_path: Path):
    out = tmp_path / "R"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()

    def fake_partial(suffix: str, pid: int | None) -> Path:
        p = tmp_path / f".R.partial-{suffix}"
        p.mkdir()
        (p / "timeseries.csv").write_text("x" * 1000)
        if pid is not None:
            (p / MARKER).write_text(json.dumps({"complete": False, "pid": pid, "start": None, "files": []}))
        return p

    stale = fake_partial("dead", dead.pid)
    live = fake_partial("live", os.getpid())  # a concurrent writer that is still running
    unmarked = fake_partial("unmarked", None)  # not recognisably formflight's
    other = tmp_path / ".S.partial-dead"  # another target's
    stale.rename(other)
    stale = fake_partial("dead", dead.pid)
    empty = tmp_path / ".R.partial-empty"  # SIGKILL between mkdtemp and the marker
    empty.mkdir()
    atomic_dir(out, lambda d: (d / "a.txt").write_text("1"))
    assert not stale.exists() and not empty.exists()
    assert live.exists() and unmarked.exists() and other.exists()


def write_in_sub(d: Path, sub: str) -> None:
    (d / sub).mkdir()
    (d / sub / "f.txt").write_text(sub)


@pytest.mark.parametrize(("umask", "dmode", "fmode"), [(0o022, 0o755, 0o644), (0o077, 0o700, 0o600)])
def test_output_modes_follow_the_umask(tmp_path: Path, umask: int, dmode: int, fmode: int):
    out = tmp_path / "R"
    old = os.umask(umask)
    try:
        assert main(["run", S1, "--out", str(out), "--duration", "2", "--no-figures"]) in DONE
        atomic_dir(tmp_path / "N", lambda d: write_in_sub(d, "sub"))  # new directory: renamed into place
        atomic_dir(tmp_path / "N", lambda d: write_in_sub(d, "sub2"))  # replaced: sub2/ made by the commit
    finally:
        os.umask(old)
    paths = [out, *out.rglob("*"), tmp_path / "N", *(tmp_path / "N").rglob("*")]
    for p in paths:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == (dmode if p.is_dir() else fmode), (p, oct(mode))


@pytest.mark.parametrize(
    ("args", "product"),
    [
        (["plan", "paper_mission", "--no-figures"], "plan.json"),
        (["sweep", S1, "--set", "scenario.duration_s=2", "--jobs", "1"], "sweep.csv"),
    ],
)
def test_every_directory_command_keeps_user_files(tmp_path: Path, args: list[str], product: str):
    out = tmp_path / "D"
    assert main([*args, "--out", str(out)]) in DONE
    (out / "notes.md").write_text("mine")
    (out / "extra").mkdir()
    assert main([*args, "--out", str(out)]) in DONE
    assert (out / "notes.md").read_text() == "mine" and (out / "extra").is_dir()
    assert product in marker_files(out) and "notes.md" not in marker_files(out)


def test_single_file_outputs_follow_the_umask(tmp_path: Path):
    run = tmp_path / "R"
    old = os.umask(0o022)
    try:
        assert main(["run", S1, "--out", str(run), "--duration", "2", "--no-figures"]) in DONE
        assert main(["export", str(run), "--format", "kml", "--out", str(tmp_path / "r.kml")]) == 0
        assert main(["mavlink", "export", str(run), "--out", str(tmp_path / "r.tlog")]) == 0
    finally:
        os.umask(old)
    modes = {name: stat.S_IMODE((tmp_path / name).stat().st_mode) for name in ("r.kml", "r.tlog")}
    assert modes == {"r.kml": 0o644, "r.tlog": 0o644}


def test_a_partial_killed_while_writing_its_marker_is_removed(tmp_path: Path):
    from sim.output.atomic import MARKER, remove_stale_partials

    out = tmp_path / "R"
    stale = tmp_path / ".R.partial-abcd1234"
    stale.mkdir()
    (stale / f"{MARKER}.tmp-99999").write_text('{"complete": fal')  # SIGKILL inside the marker's write
    assert remove_stale_partials(out) == [stale] and not stale.exists()
    keep = tmp_path / ".R.partial-efgh5678"
    keep.mkdir()
    (keep / "summary.json").write_text("{}")  # no marker and other content: not provably formflight's
    assert remove_stale_partials(out) == [] and keep.exists()


def test_a_command_never_writes_over_another_commands_output(tmp_path: Path, capsys):
    """A run into a plan's directory (or a plan into a run's) is refused before any work, and nothing changes; the
    same command writes over its own earlier output as before."""
    plan_dir, run_dir = tmp_path / "P", tmp_path / "R"
    assert main(["plan", "paper_mission", "--out", str(plan_dir), "--no-figures"]) == 0
    assert main(["run", S1, "--out", str(run_dir), "--duration", "3", "--no-figures"]) in DONE
    before = {d: {f: (d / f).read_bytes() for f in files_under(d)} for d in (plan_dir, run_dir)}
    capsys.readouterr()
    for args, where, was in ((["run", S1, "--duration", "3", "--no-figures"], plan_dir, "plan"),
                             (["plan", "paper_mission", "--no-figures"], run_dir, "run")):
        assert main([*args, "--out", str(where)]) == 2
        err = capsys.readouterr().err
        assert f"holds a formflight {was} output" in err and "choose another --out" in err, err
    assert {d: {f: (d / f).read_bytes() for f in files_under(d)} for d in (plan_dir, run_dir)} == before
    assert partials(plan_dir) == [] and partials(run_dir) == []
    assert main(["plan", "paper_mission", "--out", str(plan_dir), "--no-figures"]) == 0


def test_atomic_dir_refuses_an_output_of_another_kind_at_commit(tmp_path: Path):
    """The commit checks too (a caller that skipped the pre-flight check): a reproduction stays a reproduction."""
    out = tmp_path / "X"
    atomic_dir(out, lambda d: (d / "reproduction.json").write_text("{}\n"))
    with pytest.raises(OutputError, match="holds a formflight reproduce output"):
        atomic_dir(out, lambda d: (d / "summary.json").write_text("{}\n"))
    assert files_under(out) == {"reproduction.json"} and partials(out) == []
    atomic_dir(out, lambda d: (d / "reproduction.json").write_text('{"again": 1}\n'))
    assert (out / "reproduction.json").read_text() == '{"again": 1}\n'


def test_a_run_inside_another_commands_output_is_refused(tmp_path: Path, capsys):
    """A reproduction's or comparison's run directory is part of that output: `run --out` into it is refused (its
    record would describe files that are gone); the directory itself stays as it was."""
    cmp_dir = tmp_path / "C"
    assert main(["compare", S1, "--duration", "2", "--no-figures", "--out", str(cmp_dir)]) in DONE
    inner = next(p for p in cmp_dir.iterdir() if p.is_dir())
    before = {f: (inner / f).read_bytes() for f in files_under(inner)}
    capsys.readouterr()
    assert main(["run", S1, "--duration", "2", "--no-figures", "--out", str(inner)]) == 2
    err = capsys.readouterr().err
    assert "lies inside the formflight compare output" in err and "choose an --out outside it" in err, err
    assert {f: (inner / f).read_bytes() for f in files_under(inner)} == before
