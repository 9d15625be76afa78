"""Output directories that are never half-written and never lose a file formflight did not write.

How a directory is written (``atomic_dir``):

1. Everything is written into a hidden sibling ``.<name>.partial-<random>`` on the same file system. Its marker
   file (:data:`MARKER`) names the owning process, so a partial left by a killed process (SIGKILL, power loss) is
   recognised by name + marker + dead PID and removed by the next write to the same target.
2. If ``<name>`` does not exist, the partial is renamed into place: one atomic step.
3. If ``<name>`` is an earlier formflight output of the same kind (a run over a run, not over a reproduction:
   :data:`OUTPUT_KINDS`), its marker lists exactly the files formflight wrote there (the manifest). Only those
   are replaced or removed; every other file and folder (a user's note, a
   ``setpoints.tlog`` exported into it) stays. A new output whose name is taken by a file formflight did not
   write is refused before anything in ``<name>`` changes, with a message that says how to proceed. The commit
   then runs with SIGINT/SIGTERM deferred: the marker is first rewritten as *incomplete* (listing the old and the
   new files, so a crash mid-way never turns formflight's files into "user" files), the old files are removed,
   the new ones are renamed in (top-level ``*.json`` last), and the marker is rewritten as *complete*. A user's
   files cannot be part of an atomic directory swap, so "atomic" here means: a reader sees either a complete
   output (marker says complete) or none, never a mix of an old run and a new one.

Signals (``interrupt_handlers``): SIGINT raises KeyboardInterrupt and SIGTERM raises :class:`Terminated` (a
KeyboardInterrupt), so every ``finally`` and cleanup runs. An interrupt that lands in a finalizer or weakref
callback (where Python would print "Exception ignored" and carry on) is sent to the main thread again 10 ms
later, and a pending interrupt always stops an output from being committed. After the top-level output is
complete, a late interrupt no longer turns a finished run into a failure: the command reports its result and
exit code normally.

Permissions: the partial directory is made with mode 0700 by ``mkdtemp``; every directory formflight writes is
set to ``0o777 & ~umask`` (files to ``0o666 & ~umask``), as for files the user makes.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from sim.files import chmod_like_new_file, new_dir_mode, new_file_mode

#: A directory holding this file is a formflight output; its JSON lists the files formflight wrote there.
MARKER = ".formflight"
#: Marker text written by formflight before output manifests existed (its file list is unknown).
LEGACY_MARKER_TEXT = "formflight output directory"
_PARTIAL = ".partial-"
_OLD = ".old-"


class OutputError(RuntimeError):
    """The output directory cannot be used (exists with foreign content, a name clash, not writable)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: unwinds like Ctrl-C (cleanup runs), exit code 143."""


#: exit codes of an interrupted command, as a shell reports them: 128 + SIGINT, 128 + SIGTERM
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


def interrupt_exit_code(exc: BaseException) -> int:
    """130 for Ctrl-C (KeyboardInterrupt), 143 for SIGTERM (:class:`Terminated`, also as a click.Abort cause)."""
    cause = exc.__cause__ or exc.__context__
    return EXIT_SIGTERM if isinstance(exc, Terminated) or isinstance(cause, Terminated) else EXIT_SIGINT


# --------------------------------------------------------------------------------------------------- permissions


def apply_umask(root: Path) -> None:
    """Set ``root`` and everything under it to the modes the umask gives new files (0o666) and dirs (0o777)."""
    dmode, fmode = new_dir_mode(), new_file_mode()
    os.chmod(root, dmode)
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            p = os.path.join(dirpath, d)
            if not os.path.islink(p):
                os.chmod(p, dmode)
        for f in filenames:
            p = os.path.join(dirpath, f)
            if not os.path.islink(p):
                os.chmod(p, fmode)


# ------------------------------------------------------------------------------------------------------- markers


@dataclass(frozen=True, slots=True)
class Marker:
    """What an output directory's marker file says.

    ``files`` are the paths (relative, ``/``-separated) formflight wrote there; ``None`` for a legacy marker
    that predates the manifest. ``complete`` is False while a commit is in progress or for a partial directory;
    ``pid``/``start`` identify the process that owns an incomplete directory.
    """

    files: frozenset[str] | None
    complete: bool
    pid: int | None = None
    start: int | None = None

    def to_json(self) -> dict[str, Any]:
        """The marker file's content (sorted file list, so two identical outputs have identical markers)."""
        owner = {} if self.pid is None else {"pid": self.pid, "start": self.start}
        return {
            "formflight": "output directory: a re-run replaces or removes only the files listed here",
            "complete": self.complete,
            **owner,
            "files": sorted(self.files or ()),
        }


def read_marker(d: Path) -> Marker | None:
    """The marker of directory ``d``, or None if it has none (or an unreadable one)."""
    p = d / MARKER
    try:
        text = p.read_text()
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError, UnicodeDecodeError):
        return None
    if text.strip() == LEGACY_MARKER_TEXT:
        return Marker(files=None, complete=True)
    try:
        data = json.loads(text)
        files = frozenset(str(f) for f in data["files"])
        pid, start = data.get("pid"), data.get("start")
        return Marker(files, bool(data["complete"]), int(pid) if pid is not None else None,
                      int(start) if start is not None else None)
    except (ValueError, KeyError, TypeError):
        return None


def _write_marker(d: Path, marker: Marker) -> None:
    """Write the marker via a temp file + rename, so a reader never sees half a marker."""
    tmp = d / f"{MARKER}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(marker.to_json(), indent=1) + "\n")
    chmod_like_new_file(tmp)
    os.replace(tmp, d / MARKER)


def _proc_start(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot (Linux), to tell a live owner from a reused PID."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def _owner_alive(pid: int | None, start: int | None) -> bool:
    if pid is None:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    now = _proc_start(pid)
    return start is None or now is None or now == start


def _files_under(d: Path) -> set[str]:
    """Relative paths of every file (and symlink) under ``d``, except ``d``'s own marker."""
    out = set()
    for dirpath, dirnames, filenames in os.walk(d):
        rel = Path(dirpath).relative_to(d)
        for name in filenames + [n for n in dirnames if os.path.islink(os.path.join(dirpath, n))]:
            out.add((rel / name).as_posix())
    out.discard(MARKER)
    return out


def remove_stale_partials(out_dir: Path) -> list[Path]:
    """Remove hidden ``.<name>.partial-*`` / ``.<name>.old-*`` siblings of ``out_dir`` left by dead formflights.

    Only directories recognisable as formflight's are touched: the name pattern, a formflight marker inside, and
    an owning process that no longer exists; or the name pattern and nothing inside (a SIGKILL between
    ``mkdtemp`` and the marker). Returns what was removed.
    """
    out_dir = Path(out_dir)
    parent = out_dir.parent
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    for kind in (_PARTIAL, _OLD):
        for p in parent.glob(f".{out_dir.name}{kind}*"):
            if p.is_symlink() or not p.is_dir():
                continue
            m = read_marker(p)
            if m is None:  # killed between mkdtemp and its marker: removable while it holds nothing else
                with contextlib.suppress(OSError):
                    for leftover in p.glob(f"{MARKER}.tmp-*"):  # the marker's own temporary file, half-written
                        leftover.unlink()
                    p.rmdir()
                    removed.append(p)
                continue
            if _owner_alive(m.pid, m.start):
                continue
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


# ---------------------------------------------------------------------------------------------------- checks

#: what an output directory holds, by the first of these top-level files it lists: a command writes over an
#: earlier output of its own kind only (a run into a reproduction's directory would remove the reproduction)
OUTPUT_KINDS = (("guide.json", "guide"), ("summary.json", "run"), ("comparison.json", "compare"),
                ("reproduction.json", "reproduce"), ("sweep.json", "sweep"), ("plan.json", "plan"))
#: a campaign directory's own marker (sim.experiments.campaign.store): its case directories are the campaign's
CAMPAIGN_MARKER = ".formflight-campaign"


def output_kind(files: frozenset[str] | set[str] | None) -> str | None:
    """The kind of output (OUTPUT_KINDS) a directory's file list makes, None when it names none (or is unknown)."""
    if files is None:
        return None
    return next((kind for name, kind in OUTPUT_KINDS if name in files), None)


def _kind_clash(out_dir: Path, old: Marker | None, kind: str | None) -> None:
    """Refuse to write a ``kind`` output over an earlier formflight output of another kind."""
    was = output_kind(old.files) if old is not None else None
    if kind is not None and was is not None and was != kind:
        key = next(name for name, k in OUTPUT_KINDS if k == was)
        raise OutputError(
            f"--out {out_dir}: holds a formflight {was} output ({key}); this {kind} would remove it: choose "
            f"another --out, or delete {out_dir} first"
        )


def check_out_dir(out_dir: Path, kind: str | None = None) -> None:
    """Refuse an ``--out`` that cannot be used, before any work is done.

    Accepted: a new path, an empty directory, or an earlier formflight output of the same ``kind`` (one of
    OUTPUT_KINDS' kinds; None: any) whose user files are kept.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() or out_dir.is_symlink():
        if not out_dir.is_dir():
            raise OutputError(f"--out {out_dir}: exists and is not a directory; choose another path")
        marker = read_marker(out_dir)
        if any(out_dir.iterdir()) and marker is None:
            raise OutputError(
                f"--out {out_dir}: exists and holds files formflight did not write (no {MARKER} marker); "
                "choose an empty or new directory, or an earlier formflight output directory"
            )
        _kind_clash(out_dir, marker, kind)
    if kind is not None:  # a command's own --out, not a directory inside another output (its record would go stale)
        _inside_another_output(out_dir)
    check_out_parent(out_dir)


def _inside_another_output(out_dir: Path) -> None:
    """Refuse an ``--out`` inside another formflight output (a reproduction's or comparison's run, a campaign's
    case): replacing it would leave that output's record (reproduction.json, the campaign's rows) describing
    files that are gone.
    """
    for parent in list(Path(os.path.abspath(out_dir)).parents)[:3]:
        m = read_marker(parent)
        was = "campaign" if (parent / CAMPAIGN_MARKER).is_file() else (output_kind(m.files) if m else None)
        if was is not None:
            raise OutputError(f"--out {out_dir}: lies inside the formflight {was} output {parent}; writing here "
                              "would make that output's record wrong: choose an --out outside it")


def check_out_parent(out_dir: Path) -> None:
    """Refuse an ``--out`` whose directory cannot be made, before any work is done (nothing is left behind).

    The nearest existing ancestor must be a directory (``afile/sub`` under a file is refused) in which a directory
    can be made: tried with an empty probe directory, removed at once (``os.access`` says yes to root, and on
    read-only or virtual file systems such as /proc).
    """
    out_dir = Path(out_dir)
    base = Path(os.path.abspath(out_dir)).parent
    while not (base.exists() or base.is_symlink()) and base != base.parent:
        base = base.parent
    if not base.is_dir():
        what = "a file, not a directory" if base.is_file() else "not a directory"
        raise OutputError(f"--out {out_dir}: {base} is {what}; choose another path")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".formflight-probe-", dir=base))
    except OSError as exc:
        raise OutputError(
            f"--out {out_dir}: cannot make a directory in {base} ({exc.strerror or exc}); choose a writable location"
        ) from None


def check_out_file(path: Path, *, ours: Callable[[Path], bool] | None = None, force: bool = False) -> None:
    """Refuse a single-file ``--out`` that would replace a file formflight did not write, before any work is done.

    An existing file is replaced only when ``ours(path)`` recognises it as formflight's own earlier output (its
    header) or with ``force`` (the user's ``--force``); a directory is never a file output.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"--out {path}: is a directory; give a file name")
    if not (path.exists() or path.is_symlink()) or force:
        return
    if ours is not None and path.is_file():
        try:
            if ours(path):
                return
        except OSError:
            pass
    what = "formflight did not write it" if ours is not None else "formflight cannot tell whether it wrote it"
    raise OutputError(f"--out {path}: exists and {what}; choose another file name, or pass --force to replace it")


def _clashes(out_dir: Path, new: set[str], ours: frozenset[str] | None) -> list[str]:
    """New output paths that would overwrite, or need to replace, something formflight did not write."""
    bad = []
    for rel in sorted(new):
        parts = rel.split("/")
        for i in range(1, len(parts)):  # each parent must be a real directory (or absent)
            q = out_dir.joinpath(*parts[:i])
            if q.is_symlink() or (q.exists() and not q.is_dir()):
                if ours is None or "/".join(parts[:i]) not in ours:
                    bad.append("/".join(parts[:i]))
                break
        else:
            q = out_dir / rel
            if q.is_symlink() or q.exists():
                mine = rel in ours if ours is not None else (q.is_file() or q.is_symlink())
                if not mine or (q.is_dir() and not q.is_symlink()):
                    bad.append(rel)
    return sorted(set(bad))


# ------------------------------------------------------------------------------------------------- interrupts


@dataclass(slots=True)
class _SignalState:
    """Per-process interrupt bookkeeping (one CLI command at a time)."""

    pending: int | None = None
    complete: bool = False
    deferring: int = 0
    rearming: bool = False
    depth: int = 0
    active: bool = False
    saved: dict[int, Any] = field(default_factory=dict)
    saved_hook: Any = None


_STATE = _SignalState()


def _exception_for(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _handler(signum: int, frame: FrameType | None) -> None:
    _STATE.pending = signum
    if _STATE.deferring or _STATE.complete or _STATE.rearming:
        return  # recorded: raised after the commit, by the re-delivery, or ignored once the output is complete
    raise _exception_for(signum)


def _unraisable(unraisable: Any) -> None:
    """An interrupt swallowed in a finalizer/weakref callback is sent again to the main thread, a moment later.

    Not from inside this hook (still within the finalizer: it would be swallowed again), but by a short-lived
    thread that signals the main thread 10 ms later; if that lands in a finalizer too, this repeats.
    """
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _STATE.pending is not None:
        if not (_STATE.deferring or _STATE.complete):
            _STATE.rearming = True
            try:
                threading.Thread(
                    target=_redeliver, args=(_STATE.pending, threading.main_thread().ident), daemon=True
                ).start()
            finally:
                _STATE.rearming = False
        return
    hook = _STATE.saved_hook or sys.__unraisablehook__
    hook(unraisable)


def _redeliver(signum: int, main_ident: int | None) -> None:
    time.sleep(0.01)
    if main_ident is not None and _STATE.active and not _STATE.complete:
        signal.pthread_kill(main_ident, signum)  # a real signal: also wakes a blocking call


@contextlib.contextmanager
def interrupt_handlers() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for one command (main thread only; restored on exit)."""
    if threading.current_thread() is not threading.main_thread() or _STATE.active:
        yield
        return
    _STATE.pending, _STATE.complete, _STATE.deferring, _STATE.depth = None, False, 0, 0
    _STATE.saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _STATE.saved_hook = sys.unraisablehook
    _STATE.active = True
    try:
        for s in _STATE.saved:
            signal.signal(s, _handler)
        sys.unraisablehook = _unraisable
        yield
    finally:
        for s, h in _STATE.saved.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        sys.unraisablehook = _STATE.saved_hook
        _STATE.active, _STATE.pending, _STATE.complete = False, None, False


def pending_interrupt() -> int | None:
    """The signal number of an interrupt that arrived and has not been acted on, if any (None after completion)."""
    return None if _STATE.complete else _STATE.pending


def outputs_complete() -> bool:
    """True once the command's top-level output directory has been committed."""
    return _STATE.complete


def raise_if_interrupted() -> None:
    """Raise the pending interrupt (one that was swallowed somewhere) before anything is committed."""
    if _STATE.pending is not None and not _STATE.complete:
        raise _exception_for(_STATE.pending)


@contextlib.contextmanager
def _deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM while files are moved; a signal that arrived meanwhile is honoured afterwards."""
    _STATE.deferring += 1
    try:
        yield
    finally:
        _STATE.deferring -= 1


# ----------------------------------------------------------------------------------------------------- writing


def atomic_dir(out_dir: Path, fill: Callable[[Path], object]) -> Path:
    """Call ``fill(tmp)`` on a fresh hidden sibling, then move its files into ``out_dir`` (see module docstring).

    Raises
    ------
    OutputError
        ``out_dir`` is not usable, or a new output file would overwrite a file formflight did not write.
    """
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    raise_if_interrupted()
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # checked above; a file system that changed since (or refuses late) still says one line
        raise OutputError(f"--out {out_dir}: cannot make {out_dir.parent} ({exc.strerror or exc})") from None
    remove_stale_partials(out_dir)
    with _deferred_signals():  # the partial exists only with its owner's marker (SIGKILL aside: see below)
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}{_PARTIAL}", dir=out_dir.parent))
        except OSError as exc:
            raise OutputError(f"--out {out_dir}: cannot write in {out_dir.parent} ({exc.strerror or exc})") from None
        try:
            _write_marker(tmp, _in_progress(frozenset()))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    top = _STATE.depth == 0
    _STATE.depth += 1
    try:
        raise_if_interrupted()
        fill(tmp)
        new = _files_under(tmp)
        apply_umask(tmp)
        raise_if_interrupted()
        with _deferred_signals():
            _commit(tmp, out_dir, new)
            if top:
                _STATE.complete = _STATE.active
    except BaseException:
        with _deferred_signals():  # a second Ctrl-C must not leave half a partial behind
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        _STATE.depth -= 1
    raise_if_interrupted()  # arrived during a nested commit: stop now (a no-op once the output is complete)
    return out_dir


def _in_progress(files: frozenset[str]) -> Marker:
    """The marker of a directory this process is writing (its PID and start time name the owner)."""
    return Marker(files, complete=False, pid=os.getpid(), start=_proc_start(os.getpid()))


def _commit(tmp: Path, out_dir: Path, new: set[str]) -> None:
    """Move the finished ``tmp`` into ``out_dir``: a rename if it is new or empty, else the file-by-file swap."""
    is_real_dir = out_dir.is_dir() and not out_dir.is_symlink()
    if not (out_dir.exists() or out_dir.is_symlink()) or (is_real_dir and not any(out_dir.iterdir())):
        _write_marker(tmp, Marker(frozenset(new), complete=True))
        os.rename(tmp, out_dir)  # rename(2) replaces an empty directory atomically
        return
    old = read_marker(out_dir)
    if old is None:
        if any(out_dir.iterdir()):
            raise OutputError(
                f"--out {out_dir}: holds files formflight did not write (no {MARKER} marker); "
                "choose another directory"
            )
        old = Marker(frozenset(), complete=True)
    _kind_clash(out_dir, old, output_kind(new))
    clash = _clashes(out_dir, new, old.files)
    if clash:
        one = len(clash) == 1
        shown = ", ".join(clash[:3]) + (f" and {len(clash) - 3} more" if len(clash) > 3 else "")
        raise OutputError(
            f"--out {out_dir}: {shown} would be overwritten but {'was' if one else 'were'} not written by "
            f"formflight; move {'it' if one else 'them'} out of {out_dir} or choose another --out"
        )
    listed = set(old.files) if old.files is not None else set(new)
    ours_old = {f for f in listed if (out_dir / f).is_file() or (out_dir / f).is_symlink()}
    _write_marker(out_dir, _in_progress(frozenset(ours_old | new)))
    for rel in sorted(ours_old, key=lambda r: (not _completes(r), r)):
        (out_dir / rel).unlink(missing_ok=True)  # completion files (top-level *.json) go first
    for rel in sorted(ours_old - new):
        _prune_empty_parents(out_dir, out_dir / rel)
    dmode = new_dir_mode()
    for rel in sorted(new, key=lambda r: (_completes(r), r)):  # ... and come last
        dst = out_dir / rel
        for parent in reversed(Path(rel).parents):
            p = out_dir / parent
            if parent != Path(".") and not p.is_dir():
                p.mkdir()
                os.chmod(p, dmode)
        os.replace(tmp / rel, dst)
    _write_marker(out_dir, Marker(frozenset(new), complete=True))
    shutil.rmtree(tmp, ignore_errors=True)


def _completes(rel: str) -> bool:
    """Top-level JSON files (summary.json, plan.json, comparison.json, ...) say an output is there."""
    return rel.endswith(".json") and "/" not in rel


def _prune_empty_parents(root: Path, path: Path) -> None:
    """Remove the now-empty folders that held a removed output file, up to (not including) ``root``."""
    p = path.parent
    while p != root and root in p.parents:
        try:
            p.rmdir()
        except OSError:
            return
        p = p.parent
