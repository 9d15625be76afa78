"""Flying a campaign on Dask: cases in Dask tasks, results streamed back into Parquet as they finish.

The embedded default is a ``LocalCluster`` of single-threaded worker processes; ``scheduler`` connects to any
running Dask cluster instead (``dask scheduler`` + ``dask worker``, dask-jobqueue, Kubernetes). A task flies a
batch of consecutive cases sized to about :data:`TASK_TARGET_S` of work (one 10-15 ms point-mass case per task paid
5-6 ms of worker time and 7-9 ms of client CPU besides; a 6-DOF case still gets a task of its own). A case that
raises is recorded as ``error``, one past its time limit as ``timeout``; a case whose worker dies is retried once
on its own, then recorded as ``worker_lost`` (the other cases of a batch whose worker died are flown again, one
task each). No case's failure loses another's result.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.experiments.campaign.spec import CampaignPlan, Case, Wind
from sim.experiments.campaign.store import (
    CAMPAIGN_JSON,
    CASES_DIR,
    FOLLOWERS_DIR,
    MARKER,
    PartWriter,
    finished_hashes,
    flush_parts,
    merge,
    read_campaign_json,
    write_campaign_json,
)
from sim.results import RunSummary

#: outcomes a case can have besides the physical ones of sim.state.Outcome
ERROR, TIMEOUT, WORKER_LOST = "error", "timeout", "worker_lost"
#: flush buffered rows to a new part file after this many cases or seconds, whichever comes first
FLUSH_CASES, FLUSH_S = 25, 5.0
#: a task flies consecutive cases worth about this much worker time [s], at most MAX_BATCH of them
TASK_TARGET_S, MAX_BATCH = 0.25, 32
#: tasks submitted ahead hold at least this much work per worker thread [s] (and at least two tasks)
QUEUED_S = 0.1
#: the batches that shrink towards the end of a campaign on several workers still hold this much work [s]
TAIL_S = 0.05


class CampaignDirError(RuntimeError):
    """The output directory cannot take this campaign (a user's directory, or a different campaign)."""


@dataclass(frozen=True, slots=True)
class CaseResult:
    """What one case produced: its run summary, or (``summary`` None) why it produced none."""

    index: int
    hash: str
    outcome: str  #: the physical outcome, or error / timeout / worker_lost
    detail: str
    summary: RunSummary | None
    wall_time_s: float
    worker: str
    attempts: int = 1


@dataclass(frozen=True, slots=True)
class CaseTask:
    """Everything a worker needs to fly a case (picklable; the base scenario travels as a dict once)."""

    case: Case
    model: str
    timeout_s: float | None
    run_dir: str | None  #: write the case's run directory here (``--keep-runs``)


def run_case(base_data: Mapping[str, Any], task: CaseTask) -> CaseResult:
    """Fly one case on a worker; every exception becomes an ``error`` record (never raised)."""
    from sim.checks import WallTimeout
    from sim.experiments.campaign.reuse import base_scenario, planned_mission
    from sim.runner import run_scenario
    from sim.scenario import with_overrides

    case = task.case
    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        scn = with_overrides(base_scenario(base_data), **case.override_dict(), **{"scenario.model": task.model})
        out = run_scenario(scn, wall_timeout_s=task.timeout_s, mission=planned_mission(scn))
        if task.run_dir is not None:
            from sim.output.rundir import write_run_dir

            write_run_dir(Path(task.run_dir), out, figures=False)
        summary = out.summary
        return CaseResult(case.index, case.hash, summary.outcome.value, summary.outcome_detail, summary,
                          time.perf_counter() - t0, worker)
    except WallTimeout as exc:
        return CaseResult(case.index, case.hash, TIMEOUT, str(exc), None, time.perf_counter() - t0, worker)
    except Exception as exc:  # noqa: BLE001 - one failing case must not lose the others
        return CaseResult(case.index, case.hash, ERROR, f"{type(exc).__name__}: {exc}", None,
                          time.perf_counter() - t0, worker)


def run_batch(
    case_fn: Callable[[Mapping[str, Any], CaseTask], CaseResult], base_data: Mapping[str, Any],
    tasks: Sequence[CaseTask],
) -> list[CaseResult]:
    """Fly consecutive cases in one Dask task, one after the other.

    A ``case_fn`` that raises gives that case the ``error`` record a raising task gave it; the batch goes on.
    """
    out = []
    for t in tasks:
        try:
            out.append(case_fn(base_data, t))
        except Exception as exc:  # noqa: BLE001 - one failing case must not lose the others
            out.append(_error(t.case, exc))
    return out


def _error(case: Case, exc: BaseException) -> CaseResult:
    return CaseResult(case.index, case.hash, ERROR, f"{type(exc).__name__}: {exc}", None, math.nan, "")


# ---- rows ----------------------------------------------------------------------------------------------------

_SKIP = frozenset({"followers", "formation_events", "figures", "commands_not_flown"})


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | float | str)


def summary_row(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The case-level metrics of a summary.json as flat columns (``plan.length_m``, ``requirements.*``)."""
    row: dict[str, Any] = {}
    for key, val in summary.items():
        if key in _SKIP:
            continue
        if _scalar(val):
            row[key] = val
        elif isinstance(val, Mapping):
            for k2, v2 in val.items():
                if _scalar(v2):
                    row[f"{key}.{k2}"] = v2
                elif isinstance(v2, list) and all(isinstance(x, str) for x in v2):
                    row[f"{key}.{k2}"] = " ".join(v2)
        elif isinstance(val, list) and all(isinstance(x, str) for x in val):
            row[key] = "; ".join(val)
        elif isinstance(val, list) and all(isinstance(x, int | float) and not isinstance(x, bool) for x in val):
            row[key] = list(val)
    events = summary.get("formation_events") or []
    row["n_formation_commands"] = len(events)
    row["n_commands_not_flown"] = len(summary.get("commands_not_flown") or [])
    row["n_formed_by_deadline"] = sum(1 for e in events if e.get("formed_by_deadline"))
    times = [e["forming_time_s"] for e in events if e.get("forming_time_s") is not None]
    row["max_forming_time_s"] = max(times) if times else None
    return row


def case_rows(plan: CampaignPlan, res: CaseResult) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The ``cases.parquet`` row and the ``followers.parquet`` rows of one result."""
    case = plan.cases[res.index]
    row: dict[str, Any] = {"index": case.index, "hash": case.hash, "grid_index": case.grid_index,
                           "sample": case.sample, "seed": case.seed}
    for key, value in case.overrides:
        row[key] = value
        dist = plan.spec.random.get(key)
        if isinstance(dist, Wind) and isinstance(value, list):
            row[f"{key}.speed_mps"], row[f"{key}.from_deg"] = Wind.describe(value)
    summary = res.summary.to_json() if res.summary is not None else None
    if summary is not None:
        row.update(summary_row(summary))
    row["outcome"], row["outcome_detail"] = res.outcome, res.detail
    # a case that did not fly to the end of its run cannot have met its requirements
    row["requirements_met"] = res.summary.requirements_met if res.summary is not None else False
    row["wall_time_s"], row["worker"], row["attempts"] = res.wall_time_s, res.worker, res.attempts
    followers = []
    for f in (summary or {}).get("followers", []) or []:
        fr = {"index": case.index, "hash": case.hash, "follower": int(f.get("id", 0))}
        fr.update({k: v for k, v in f.items() if k != "id" and (_scalar(v) or isinstance(v, list))})
        followers.append(fr)
    return row, followers


# ---- the run ---------------------------------------------------------------------------------------------------


@dataclass(slots=True)
class CampaignCounts:
    """How the cases of a campaign ended."""

    total: int
    skipped: int = 0
    done: int = 0
    failed: int = 0  #: error, timeout or worker_lost
    met: int = 0
    by_outcome: dict[str, int] = field(default_factory=dict)

    def add(self, row: Mapping[str, Any]) -> None:
        """Count one finished case."""
        self.done += 1
        outcome = str(row["outcome"])
        self.by_outcome[outcome] = self.by_outcome.get(outcome, 0) + 1
        if outcome in (ERROR, TIMEOUT, WORKER_LOST):
            self.failed += 1
        if row.get("requirements_met"):
            self.met += 1


def prepare_out_dir(out_dir: Path, plan: CampaignPlan, *, resume: bool) -> set[str]:
    """Check the output directory and return the case hashes already done (``--resume``).

    Never deletes anything: a directory that is not empty must be this campaign's (``--resume``) or is refused.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignDirError(f"--out {out_dir}: exists and is not a directory; choose another --out")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not (out_dir / MARKER).is_file():
            raise CampaignDirError(f"--out {out_dir}: not empty and not a formflight campaign directory; "
                                   "choose a new or empty --out (formflight never deletes files it did not write)")
        if not resume:
            raise CampaignDirError(f"--out {out_dir}: holds a campaign already; add --resume to continue it, or "
                                   "choose another --out")
        try:
            previous = read_campaign_json(out_dir)
        except (OSError, ValueError):
            previous = {}
        if previous.get("fingerprint") not in (None, plan.fingerprint):
            name = previous.get("campaign", {}).get("name")
            raise CampaignDirError(f"--out {out_dir}: holds campaign {name!r} with other cases (its file, seed, "
                                   "grid, distributions or base scenario differ); --resume continues the same "
                                   "campaign only: choose another --out")
        return finished_hashes(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MARKER).write_text("formflight campaign directory\n", encoding="utf-8")
    return set()


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client``: on the cluster at ``scheduler``, else on a new LocalCluster of ``workers``."""
    import dask
    from distributed import Client, LocalCluster

    for name in ("distributed", "distributed.worker", "distributed.scheduler", "distributed.nanny",
                 "distributed.core", "distributed.comm", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler is not None:
        client = Client(scheduler, timeout="10s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # the scheduler's HTTP server (and the dashboard, when bokeh is installed) on a free loopback port
    dashboard = "127.0.0.1:0"
    # one task per single-threaded worker at a time (no queue on the worker): a worker that dies then takes
    # only its own task with it. No retry by Dask (allowed-failures 0): fly_cases retries the cases of a task
    # whose worker died, one task each, and a single case once.
    # The workers' statistical profiler (a stack sample every 10 ms, for the dashboard's profile page) and the
    # nanny's MALLOC_TRIM_THRESHOLD_ (which pins glibc's mmap threshold: a fresh mmap and page faults for every
    # array over 128 kB) are off: with the trim setting a point-mass case took 1,520 page faults instead of 477.
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ": environ,
                          "distributed.admin.log-level": "error"}):
        cluster = None
        # the workers start with SIGINT ignored, so a Ctrl-C to the terminal's process group is this process's
        # to handle (exit 130, finished cases kept) and no worker prints a traceback
        with _workers_ignore_sigint():
            try:
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=dashboard, silence_logs=logging.ERROR)
                client = Client(cluster)
                try:
                    yield client
                finally:
                    client.close()
            finally:
                if cluster is not None:
                    cluster.close()


@contextlib.contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Spawned worker processes start through ``sh -c "trap '' INT; exec python ..."``: SIGINT ignored.

    An ignored signal stays ignored across exec (POSIX) and Python then installs no KeyboardInterrupt handler;
    this process's own handler is untouched, so no Ctrl-C is lost. Uses multiprocessing's documented
    ``set_executable`` for the spawn context, restored afterwards.
    """
    import multiprocessing
    import stat
    import sys
    import tempfile
    from multiprocessing import spawn

    previous = os.fsdecode(spawn.get_executable() or sys.executable)
    with tempfile.TemporaryDirectory(prefix="formflight-worker-") as tmp:
        launcher = Path(tmp) / "python"
        launcher.write_text(f"#!/bin/sh\ntrap '' INT\nexec {shlex_quote(previous)} \"$@\"\n")
        launcher.chmod(stat.S_IRWXU)
        multiprocessing.get_context("spawn").set_executable(str(launcher))
        try:
            yield
        finally:
            multiprocessing.get_context("spawn").set_executable(previous)


def shlex_quote(text: str) -> str:
    """A word for /bin/sh."""
    import shlex

    return shlex.quote(text)


def run_campaign(
    plan: CampaignPlan,
    out_dir: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    keep_runs: bool = False,
    progress: bool = False,
    echo: Callable[[str], None] = print,
    versions: Mapping[str, Any] | None = None,
    flush_cases: int = FLUSH_CASES,
    flush_s: float = FLUSH_S,
    case_fn: Callable[[Mapping[str, Any], CaseTask], CaseResult] = run_case,
    client: Any | None = None,
    batch: int | None = None,
) -> CampaignCounts:
    """Fly every case of ``plan`` not already in ``out_dir`` and write the Parquet datasets and campaign.json.

    Rows are flushed to a new part file every ``flush_cases`` cases or ``flush_s`` seconds. ``case_fn`` is what
    a worker runs per case (tests inject faults through it; it must be importable on the workers); ``client``
    reuses a running Dask client; ``batch`` fixes the cases per Dask task (None: sized by :func:`fly_cases`).
    An external ``scheduler`` is reached before a new campaign directory is made: an unreachable one (OSError,
    TimeoutError) leaves none behind (a resumed campaign reaches it only if cases are left to fly).
    """
    if scheduler is not None and client is None and not (out_dir / MARKER).is_file():
        with dask_client(None, scheduler) as reached:
            return run_campaign(plan, out_dir, workers=workers, scheduler=scheduler, resume=resume,
                                keep_runs=keep_runs, progress=progress, echo=echo, versions=versions,
                                flush_cases=flush_cases, flush_s=flush_s, case_fn=case_fn, client=reached,
                                batch=batch)
    done_hashes = prepare_out_dir(out_dir, plan, resume=resume)
    # the sessions before this one (--resume), kept: a resumed campaign's record adds to them, never replaces them
    sessions = _earlier_sessions(out_dir) if resume else []
    todo = [c for c in plan.cases if c.hash not in done_hashes]
    counts = CampaignCounts(total=len(plan.cases), skipped=len(plan.cases) - len(todo))
    factors = list(plan.grid_keys) + list(plan.random_keys)
    t0 = time.time()
    dumped = plan.spec.model_dump(mode="json")
    meta = {"campaign": dumped["campaign"], "source": plan.source, "base_scenario": plan.base_spec,
            "model": plan.model, "n_cases": len(plan.cases), "grid": dumped["grid"], "random": dumped["random"],
            "factors": factors, "fingerprint": plan.fingerprint, "status": "running",
            "versions": dict(versions or {}), "sessions": list(sessions)}
    write_campaign_json(out_dir, meta)
    cases_w, foll_w = PartWriter(out_dir / CASES_DIR, factors), PartWriter(out_dir / FOLLOWERS_DIR, factors)
    runs_root = out_dir / "runs" if keep_runs else None
    timeout = plan.spec.campaign.case_timeout_s
    tasks = [CaseTask(c, plan.model, timeout, None if runs_root is None else str(runs_root / f"case-{c.index:05d}"))
             for c in todo]
    bar = _bar(len(todo)) if progress else None
    flushed = {"t": time.monotonic(), "n": 0}

    def on_result(res: CaseResult) -> None:
        row, frows = case_rows(plan, res)
        cases_w.add([row])
        foll_w.add(frows)
        counts.add(row)
        flushed["n"] += 1
        if bar is not None:
            bar.set_postfix_str(f"failed {counts.failed}, met {counts.met}", refresh=False)
            bar.update()
        if flushed["n"] >= flush_cases or time.monotonic() - flushed["t"] > flush_s:
            flush_parts(cases_w, foll_w)
            flushed.update(t=time.monotonic(), n=0)

    def started(n_workers: int, link: str | None) -> None:
        where = f"; dashboard {link}" if link else ""
        echo(f"campaign {plan.spec.campaign.name}: {len(todo)} case(s) to fly ({counts.skipped} already done) "
             f"on {n_workers} worker(s){where}")

    try:
        if tasks:
            fly_cases(plan.base.model_dump(mode="python"), tasks, on_result, workers=workers, scheduler=scheduler,
                      case_fn=case_fn, started=started, client=client, batch=batch)
    finally:
        if bar is not None:
            bar.close()
        flush_parts(cases_w, foll_w)
    n_rows = merge(out_dir / CASES_DIR, factors)
    merge(out_dir / FOLLOWERS_DIR, factors)
    wall = round(time.time() - t0, 3)
    sessions.append({"flown": counts.done, "skipped": counts.skipped, "failed": counts.failed, "wall_time_s": wall})
    meta.update(status="complete", wall_time_s=wall, n_rows=n_rows,
                counts={"flown": counts.done, "skipped": counts.skipped, "failed": counts.failed,
                        "requirements_met_in_this_session": counts.met, "by_outcome": counts.by_outcome},
                sessions=sessions,
                wall_time_s_all_sessions=round(sum(x.get("wall_time_s") or 0.0 for x in sessions), 3))
    write_campaign_json(out_dir, meta)
    return counts


def _earlier_sessions(out_dir: Path) -> list[dict[str, Any]]:
    """The finished sessions campaign.json records (a record written before sessions were kept: its one session)."""
    try:
        data = read_campaign_json(out_dir)
    except (OSError, ValueError):
        return []
    if "sessions" in data:
        return [dict(x) for x in data["sessions"]]
    c = data.get("counts")
    if data.get("status") != "complete" or not isinstance(c, dict):
        return []
    return [{"flown": c.get("flown"), "skipped": c.get("skipped"), "failed": c.get("failed"),
             "wall_time_s": data.get("wall_time_s")}]


def fly_cases(
    base_data: Mapping[str, Any],
    tasks: Sequence[CaseTask],
    on_result: Callable[[CaseResult], None],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    case_fn: Callable[[Mapping[str, Any], CaseTask], CaseResult] = run_case,
    started: Callable[[int, str | None], None] | None = None,
    client: Any | None = None,
    batch: int | None = None,
) -> None:
    """Fly ``tasks`` as Dask tasks and hand each result to ``on_result`` as it finishes (any order).

    The engine of ``formflight campaign`` and ``formflight sweep``. The base scenario travels with each task (a
    few kB): data scattered to the cluster would die with its worker. ``client`` reuses a running
    ``distributed.Client`` (benchmarks, notebooks) instead of starting a cluster. ``batch`` fixes the cases per
    Dask task; None sizes the batches from the cases' measured wall time (:class:`_Batcher`).
    """
    from distributed import as_completed

    with contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler) as client:
        if started is not None:
            started(len(client.scheduler_info().get("workers", {})), _dashboard_link(client))
        batcher = _Batcher(tasks, client, batch)
        queue = as_completed()
        running: dict[Any, list[tuple[CaseTask, int]]] = {}

        def submit() -> None:
            while len(running) < batcher.in_flight() and (items := batcher.take()):
                cases = [t for t, _ in items]
                first, lost = cases[0].case, items[0][1]
                key = f"cases-{first.index}-{len(cases)}-{first.hash[:16]}-{lost}"
                fut = client.submit(run_batch, case_fn, base_data, cases, key=key, pure=False)
                running[fut] = items
                queue.add(fut)

        submit()
        for fut in queue:
            items = running.pop(fut)
            for res in batcher.finished(fut, items):
                on_result(res)
            fut.release()
            submit()


class _Batcher:
    """Which cases the next Dask task flies, and what a finished task's future gives.

    Batches follow the case order. The first tasks hold one case each; then a batch holds about
    :data:`TASK_TARGET_S` of the mean case wall time seen so far, at most :data:`MAX_BATCH` cases and, on more than one
    worker thread, at most half of an equal share of the cases left per thread but :data:`TAIL_S` of work (guided
    self-scheduling: the batches shrink towards the end, so no worker is left with a long last task while the others
    idle). A case whose worker
    died is flown again in a task of its own: once more when Dask itself does not retry (the embedded cluster), else
    never.
    """

    def __init__(self, tasks: Sequence[CaseTask], client: Any, batch: int | None) -> None:
        self.todo: collections.deque[tuple[CaseTask, int]] = collections.deque((t, 0) for t in tasks)
        self.client = client
        self.fixed = batch
        self.wall_s, self.n_timed, self.last_size = 0.0, 0, 1
        self.threads, self.threads_at = 1, -math.inf
        self.engine_retries = 1 if _allowed_failures(client) == 0 else 0

    def in_flight(self) -> int:
        """Tasks to keep submitted: per worker thread at least two and :data:`QUEUED_S` of work.

        A freed worker then finds a task queued on the scheduler, and short tasks do not wait on the client's
        round trip (a result back, the next task submitted).
        """
        now = time.monotonic()
        if now - self.threads_at > 1.0:  # clusters that scale: asked at most once a second
            self.threads_at = now
            with contextlib.suppress(Exception):
                info = self.client.scheduler_info().get("workers", {})
                self.threads = max(1, sum(int(w.get("nthreads", 1)) for w in info.values()))
        depth = 2
        if self.n_timed:
            task_s = max(self.wall_s / self.n_timed * self.last_size, 1e-6)
            depth = min(16, max(2, math.ceil(QUEUED_S / task_s)))
        return depth * self.threads

    def size(self) -> int:
        """Cases in the next batch."""
        if self.fixed is not None:
            return max(1, self.fixed)
        if self.n_timed == 0:
            return 1
        per_case = max(self.wall_s / self.n_timed, 1e-6)
        # one worker thread has no one to balance against: no shrinking tail of small tasks; on more, the tail's
        # tasks still hold TAIL_S of work (a worker idles at most that long at the end, and pays less Dask per case)
        share = len(self.todo) // (2 * self.threads) if self.threads > 1 else len(self.todo)
        share = max(share, int(TAIL_S / per_case))
        return max(1, min(int(TASK_TARGET_S / per_case), MAX_BATCH, share))

    def take(self) -> list[tuple[CaseTask, int]]:
        """The next batch (empty when every case is submitted): retried cases alone, others by :meth:`size`."""
        if not self.todo:
            return []
        if self.todo[0][1] > 0:
            return [self.todo.popleft()]
        n = self.size()
        out: list[tuple[CaseTask, int]] = []
        while self.todo and len(out) < n and self.todo[0][1] == 0:
            out.append(self.todo.popleft())
        self.last_size = len(out)
        return out

    def finished(self, fut: Any, items: list[tuple[CaseTask, int]]) -> list[CaseResult]:
        """The results of a finished task; its cases queued again (front) when its worker died and they may retry."""
        from distributed import KilledWorker

        try:
            results = fut.result()
        except KilledWorker as exc:
            if len(items) > 1:  # which case killed it is unknown: each is flown again alone
                self.todo.extendleft(reversed([(t, lost + 1) for t, lost in items]))
                return []
            task, lost = items[0]
            if lost < self.engine_retries:
                self.todo.appendleft((task, lost + 1))
                return []
            case = task.case
            return [CaseResult(case.index, case.hash, WORKER_LOST, f"worker died twice running this case ({exc})",
                               None, math.nan, "", 2)]
        except Exception as exc:  # noqa: BLE001 - e.g. a cancelled future or a worker-side unpickling error
            return [_error(t.case, exc) for t, _ in items]
        assert isinstance(results, list) and len(results) == len(items)
        for r in results:
            if math.isfinite(r.wall_time_s):
                self.wall_s += r.wall_time_s
                self.n_timed += 1
        return results


def _allowed_failures(client: Any) -> int | None:
    """The scheduler's ``allowed-failures`` (how often Dask itself retries a task whose worker died), if it says."""
    try:
        return int(client.run_on_scheduler(_scheduler_allowed_failures))
    except Exception:  # noqa: BLE001 - a scheduler that runs no functions: assume Dask retries
        return None


def _scheduler_allowed_failures(dask_scheduler: Any) -> int:
    return int(dask_scheduler.allowed_failures)


def _dashboard_link(client: Any) -> str | None:
    """The dashboard's address when one is served (it needs bokeh), else None."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return None
    return str(client.dashboard_link)


def _bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="campaign", unit="case", disable=None, smoothing=0.05)


def existing_campaign(out_dir: Path) -> bool:
    """True for a directory that holds a campaign's datasets."""
    return (out_dir / MARKER).is_file() and (out_dir / CAMPAIGN_JSON).is_file()


__all__: Sequence[str] = ("CaseResult", "CaseTask", "fly_cases", "run_batch", "run_campaign", "run_case",
                          "summary_row")
