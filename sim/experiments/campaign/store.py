"""Campaign results on disk: Parquet datasets of part files, written as cases finish, merged when complete.

``cases.parquet/`` holds one row per case, ``followers.parquet/`` one row per case per follower. Each flush writes
a new part file atomically (temporary name, then rename), so a killed campaign loses at most the cases that had
not been flushed. When the campaign completes the parts are merged into one part sorted by case index, with a
fixed column order, so the final dataset is the same whatever the worker count and order of completion.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from sim.output.atomic import CAMPAIGN_MARKER

CASES_DIR = "cases.parquet"
FOLLOWERS_DIR = "followers.parquet"
CAMPAIGN_JSON = "campaign.json"
#: marks a directory as a formflight campaign (what ``--resume`` and re-runs look for)
MARKER = CAMPAIGN_MARKER
FINAL_PART = "part-final.parquet"

#: columns in this order first; factor columns follow, then outcome columns, metrics (sorted) and timing last
LEAD_COLUMNS = ("index", "hash", "grid_index", "sample", "seed")
OUTCOME_COLUMNS = ("outcome", "outcome_detail", "requirements_met")
#: columns that depend on the machine, not on the case (left out when datasets are compared)
TIMING_COLUMNS = ("wall_time_s", "real_time_factor", "plan.planning_time_s", "worker", "attempts")
_INT_COLUMNS = frozenset({"index", "grid_index", "sample", "seed", "follower", "attempts"})
_PART = re.compile(r"^part-(\d{5})\.parquet$")


def _coerce(key: str, value: Any) -> Any:
    """One arrow type per column whatever the row: numbers are float64 except the integer id columns."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return int(value) if key in _INT_COLUMNS else float(value)
    if isinstance(value, list | tuple):
        return [_coerce("", v) for v in value]
    return str(value)


def ordered_columns(rows: Sequence[Mapping[str, Any]], factors: Sequence[str]) -> list[str]:
    """The deterministic column order of a dataset holding ``rows``."""
    keys: set[str] = set()
    for r in rows:
        keys.update(r)
    lead = [c for c in LEAD_COLUMNS if c in keys] + (["follower"] if "follower" in keys else [])
    fac = [c for c in factors if c in keys]
    fac += sorted(c for c in keys if any(c.startswith(f + ".") for f in factors) and c not in fac)
    out = [c for c in OUTCOME_COLUMNS if c in keys]
    timing = [c for c in TIMING_COLUMNS if c in keys]
    used = set(lead) | set(fac) | set(out) | set(timing)
    return lead + fac + out + sorted(keys - used) + timing


def to_table(rows: Sequence[Mapping[str, Any]], factors: Sequence[str]) -> pa.Table:
    """An arrow table of ``rows`` (missing keys are nulls) in :func:`ordered_columns` order."""
    cols = ordered_columns(rows, factors)
    data = [{c: _coerce(c, r.get(c)) for c in cols} for r in rows]
    return pa.Table.from_pylist(data) if data else pa.table({c: pa.array([], pa.null()) for c in cols})


def _parts(root: Path) -> list[Path]:
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if _PART.match(p.name) or p.name == FINAL_PART)


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class PartWriter:
    """Appends rows to a Parquet dataset directory, one new part file per :meth:`flush`."""

    def __init__(self, root: Path, factors: Sequence[str]) -> None:
        self.root = root
        self.factors = tuple(factors)
        root.mkdir(parents=True, exist_ok=True)
        nums = [int(m.group(1)) for p in _parts(root) if (m := _PART.match(p.name))]
        self._next = max(nums, default=0) + 1
        self._rows: list[dict[str, Any]] = []

    def add(self, rows: Iterable[Mapping[str, Any]]) -> None:
        """Buffer rows until the next flush."""
        self._rows.extend(dict(r) for r in rows)

    def flush(self) -> None:
        """Write the buffered rows as a new part file (nothing when the buffer is empty)."""
        if not self._rows:
            return
        _write_atomic(to_table(self._rows, self.factors), self.root / f"part-{self._next:05d}.parquet")
        self._next += 1
        self._rows.clear()


def flush_parts(cases: PartWriter, followers: PartWriter) -> None:
    """Flush the followers' rows before the cases' rows, so a case counts as finished only when both are on disk.

    ``--resume`` skips the cases found in ``cases.parquet``; with the cases written first, a kill between the two
    writes left finished cases without their follower rows for good (a resumed dataset then lacked them). Now
    such a kill leaves follower rows of unfinished cases, which the resumed run writes again (the same rows: the
    reader keeps the latest per case and follower).
    """
    followers.flush()
    cases.flush()


def read_rows(root: Path) -> list[dict[str, Any]]:
    """Every row of a dataset directory, one per (case hash, follower), the most recent part winning."""
    tables = [pq.read_table(p) for p in _parts(root)]
    if not tables:
        return []
    rows = pa.concat_tables(tables, promote_options="permissive").to_pylist()
    latest: dict[tuple[Any, Any], dict[str, Any]] = {}
    for r in rows:
        latest[(r.get("hash"), r.get("follower"))] = r
    return sorted(latest.values(), key=lambda r: (r.get("index", 0), r.get("follower") or 0))


def finished_hashes(out_dir: Path) -> set[str]:
    """Case hashes already in ``cases.parquet`` (what ``--resume`` skips)."""
    return {str(r["hash"]) for r in read_rows(out_dir / CASES_DIR) if r.get("hash")}


def merge(root: Path, factors: Sequence[str]) -> int:
    """Rewrite a dataset as one part sorted by case index; returns the row count.

    The merged part replaces ``part-final.parquet`` before the numbered parts are removed, and readers keep the
    row of the last part (``part-final`` sorts last), so a kill at any point leaves the complete dataset.
    """
    rows = read_rows(root)
    old = [p for p in _parts(root) if p.name != FINAL_PART]
    _write_atomic(to_table(rows, factors), root / FINAL_PART)
    for p in old:
        p.unlink()
    return len(rows)


def write_campaign_json(out_dir: Path, data: Mapping[str, Any]) -> None:
    """campaign.json, atomically."""
    tmp = out_dir / f".{CAMPAIGN_JSON}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, out_dir / CAMPAIGN_JSON)


def read_campaign_json(out_dir: Path) -> dict[str, Any]:
    """campaign.json of a campaign directory."""
    return dict(json.loads((out_dir / CAMPAIGN_JSON).read_text(encoding="utf-8")))
