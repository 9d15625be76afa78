"""`formflight reproduce`: the table is written and the reproducible rows match the paper."""

from __future__ import annotations

import json

from sim.cli import main


def test_reproduce_writes_table_and_matches_core_rows(tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--no-figures"]) == 0
    data = json.loads((out / "reproduction.json").read_text())
    rows = {r["id"]: r for r in data["rows"]}
    for key in ("1a", "3e", "4b", "5a", "5b", "5c", "6a", "6b", "8a", "9b", "10b", "11b", "11d", "13"):
        assert rows[key]["within"] is True, rows[key]
    # honest mismatches the reconstruction predicts stay flagged
    assert rows["1b"]["within"] is False and rows["3c"]["within"] is False
    md = (out / "reproduction.md").read_text()
    assert "| 1a |" in md and "within tolerance" in md
    assert (out / "scenario1-ppfc" / "summary.json").exists()
    assert (out / "mission-ppfc" / "plan.json").exists()
