"""Processes that die cleanly: SIGTERM/SIGKILL while writing, a killed sweep parent, Ctrl-C that is never lost.

Every case starts its own formflight process and waits a bounded time; nothing here relies on a terminal.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from scenarios import SCENARIO_DIR
from sim.cli import main

S1 = str(SCENARIO_DIR / "paper_scenario1.toml")
CLI = [sys.executable, "-c", "import sys; from sim.cli import main; sys.exit(main(sys.argv[1:]))"]
#: every wait in this file is bounded by this [s]
TIMEOUT_S = 60.0
#: exit codes of a run that completed (requirements met, or not: short runs may miss a deadline)
DONE = (0, 3)


def start(*args: str, code: str | None = None) -> subprocess.Popen[str]:
    """A formflight process (or a Python snippet) in its own session, so a stray signal cannot hit pytest."""
    cmd = [sys.executable, "-c", code, *args] if code is not None else [*CLI, *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for(pred, what: str, timeout_s: float = TIMEOUT_S, period_s: float = 0.005) -> None:
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(period_s)


def partials(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.partial-*"))


def _stat(pid: int) -> list[str]:
    """Fields of /proc/PID/stat after the command name (state is [0], ppid [1], utime [11], stime [12])."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (a pool's workers, or Dask's nannies and their workers)."""
    parent_of: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent_of[int(d.name)] = int(_stat(int(d.name))[1])
            except (OSError, IndexError, ValueError):
                continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent_of.items() if pp == p]
        out += kids
        todo += kids
    return out


def cpu_s(pid: int) -> float:
    try:
        f = _stat(pid)
    except (OSError, IndexError):
        return 0.0
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def kill_all(pids: list[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def test_sigterm_while_writing_cleans_up_and_exits_143(tmp_path: Path):
    out = tmp_path / "R"
    proc = start("run", S1, "--out", str(out))  # figures on: the write takes a while
    try:
        wait_for(lambda: bool(partials(out)) or proc.poll() is not None, "the partial directory")
        assert proc.poll() is None, "the run ended before its partial could be seen"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert err.count("\n") == 1 and ("terminated" in err or "interrupted" in err), err
    assert partials(out) == [] and not out.exists()


def test_sigkill_while_writing_leaves_a_partial_the_next_run_removes(tmp_path: Path):
    out = tmp_path / "R"
    proc = start("run", S1, "--out", str(out))
    try:
        wait_for(lambda: bool(partials(out)) or proc.poll() is not None, "the partial directory")
        assert proc.poll() is None
        proc.kill()
        proc.communicate(timeout=TIMEOUT_S)
    finally:
        proc.kill()
    left = partials(out)
    assert len(left) == 1 and not out.exists()  # SIGKILL cannot be handled: the next run must clean up
    assert main(["run", S1, "--out", str(out), "--duration", "2", "--no-figures"]) in DONE
    assert partials(out) == [] and (out / "summary.json").exists()


def _sweep(out: Path) -> subprocess.Popen[str]:
    # 8 cases of ~300 s simulated each: the workers are busy (and the queue not empty) when the parent dies
    # the numpy guidance path: the compiled one flies a 300 s case in ~0.1 s, before a signal could reach it
    return start("sweep", S1, "--seeds", "0-7", "--jobs", "2", "--set", "scenario.duration_s=300",
                 "--set", "scenario.kernel=numpy", "--out", str(out))


def _workers_of(proc: subprocess.Popen[str]) -> list[int]:
    """The sweep's processes, once two of them are flying cases (past start-up: > 3 s of CPU each)."""
    found: list[int] = []

    def flying() -> bool:
        found[:] = descendants(proc.pid)
        return sum(cpu_s(p) > 3.0 for p in found) >= 2 or proc.poll() is not None

    wait_for(flying, "two sweep workers flying cases", period_s=0.1)
    assert proc.poll() is None, proc.communicate()
    return descendants(proc.pid)


def test_sweep_workers_exit_when_the_parent_is_killed(tmp_path: Path):
    proc = _sweep(tmp_path / "S")
    workers: list[int] = []
    try:
        workers = _workers_of(proc)
        proc.kill()
        proc.communicate(timeout=TIMEOUT_S)
        t0 = time.monotonic()
        while any(alive(w) for w in workers) and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        assert not any(alive(w) for w in workers), "sweep workers outlived their killed parent by 5 s"
    finally:
        proc.kill()
        kill_all(workers)


def test_sigterm_to_sweep_terminates_its_workers(tmp_path: Path):
    out = tmp_path / "S"
    proc = _sweep(out)
    workers: list[int] = []
    try:
        workers = _workers_of(proc)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 143, err
        wait_for(lambda: not any(alive(w) for w in workers), "the workers to exit", timeout_s=5.0, period_s=0.05)
        assert not out.exists() and partials(out) == []
    finally:
        proc.kill()
        kill_all(workers)


def test_ctrl_c_to_the_sweep_process_group_stops_everything(tmp_path: Path):
    """A terminal's Ctrl-C reaches the parent and its workers: exit 130, the workers gone, nothing written.

    (Tracebacks are not checked: on a loaded machine Dask's client can log a comm error while it shuts down.)
    """
    out = tmp_path / "S"
    proc = _sweep(out)
    workers: list[int] = []
    try:
        workers = _workers_of(proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130, err
        assert "KeyboardInterrupt" not in err, err  # the workers ignore SIGINT: no worker traceback
        wait_for(lambda: not any(alive(w) for w in workers), "the workers to exit", timeout_s=5.0, period_s=0.05)
        assert not out.exists() and partials(out) == []
    finally:
        proc.kill()
        kill_all(workers)


# A KeyboardInterrupt raised while a finalizer or weakref callback runs is printed as "Exception ignored" and
# lost. This reproduces it deterministically: 0.5 s into the run loop, SIGINT arrives inside a weakref.finalize
# callback (run from a setpoint sink, the one hook the loop calls every step).
SWALLOWED = textwrap.dedent(
    """
    import os, signal, sys, time, weakref
    import sim.runner
    from sim.cli import main

    real = sim.runner.run_scenario
    t = {}

    class Obj:
        pass

    def finalizer():
        t["sig"] = time.monotonic()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs here, inside the callback

    class Sink:
        def send(self, frame):
            if "sig" not in t and time.monotonic() > t["loop"] + 0.5:
                o = Obj()
                weakref.finalize(o, finalizer)
                del o

        def close(self):
            pass

    def run_scenario(*a, **k):
        t["loop"] = time.monotonic()
        return real(*a, **{**k, "sinks": (Sink(),)})

    sim.runner.run_scenario = run_scenario
    rc = main(sys.argv[1:])
    print(f"stopped {time.monotonic() - t.get('sig', float('nan')):.3f} s after the signal", file=sys.stderr)
    sys.exit(rc)
    """
)

LATE = textwrap.dedent(
    """
    import os, signal, sys, time
    import sim.output.rundir
    from sim.cli import main

    real = sim.output.rundir.write_run_dir

    def write_run_dir(*a, **k):
        out = real(*a, **k)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C just after the outputs are complete
        time.sleep(0.2)
        return out

    sim.output.rundir.write_run_dir = write_run_dir
    sys.exit(main(sys.argv[1:]))
    """
)


def test_ctrl_c_swallowed_in_a_finalizer_still_stops_the_run_at_once(tmp_path: Path):
    out = tmp_path / "R"
    # 3000 s simulated: several seconds of run loop, so "at once" is distinguishable from "at the end"
    proc = start("run", S1, "--out", str(out), "--duration", "3000", "--no-figures", "--set", "scenario.kernel=numpy",
                 code=SWALLOWED)
    stdout, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 130, err
    assert not out.exists() and partials(out) == []
    assert "outputs:" not in stdout
    lag_s = float(err.rsplit("stopped ", 1)[1].split()[0])
    assert lag_s < 5.0, err  # re-delivered within ms (10 ms + unwinding; more on a loaded machine), not at the end


def test_ctrl_c_after_the_outputs_are_complete_reports_normally(tmp_path: Path):
    out = tmp_path / "R"
    proc = start("run", S1, "--out", str(out), "--duration", "3", "--no-figures", code=LATE)
    stdout, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode in DONE, err
    assert "completed" in stdout and f"outputs: {out}" in stdout
    assert (out / "summary.json").exists()


def test_ctrl_c_during_the_run_exits_130_and_writes_nothing(tmp_path: Path):
    out = tmp_path / "R"
    proc = start("run", S1, "--out", str(out), "--duration", "600", "--no-figures", "--set", "scenario.kernel=numpy")
    try:
        time.sleep(1.5)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not out.exists() and partials(out) == []


STARTUP = textwrap.dedent(
    """
    import builtins, os, signal, sys, time
    real = builtins.__import__

    def slow_import(name, *a, **k):  # Ctrl-C while the application's libraries load
        if name == "sim.cli.app":
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        return real(name, *a, **k)

    builtins.__import__ = slow_import
    from sim.cli import console
    console()
    """
)


def test_ctrl_c_while_the_cli_starts_exits_130_without_a_traceback():
    proc = subprocess.run([sys.executable, "-c", STARTUP, "scenarios"], capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr and "interrupted" in proc.stderr
