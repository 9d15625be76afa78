"""Fault-injecting case functions for the campaign tests (imported by the Dask workers, so a module of its own).

Set FORMFLIGHT_TEST_FAULT_DIR to a directory: case 1 raises; case 2 kills its worker on the first attempt only
(a marker file remembers it), so it is retried and completes; case 3 kills its worker every time.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sim.experiments.campaign.engine import CaseResult, CaseTask, run_case


def faulty_case(base: Mapping[str, Any], task: CaseTask) -> CaseResult:
    """run_case, except for the cases that raise or kill their worker (see the module docstring)."""
    marks = Path(os.environ["FORMFLIGHT_TEST_FAULT_DIR"])
    i = task.case.index
    if i == 1:
        raise RuntimeError("injected failure in case 1")
    if i == 2 and not (marks / "case2-killed-once").exists():
        (marks / "case2-killed-once").touch()
        os._exit(17)
    if i == 3:
        (marks / f"case3-attempt-{os.getpid()}").touch()
        os._exit(17)
    return run_case(base, task)
