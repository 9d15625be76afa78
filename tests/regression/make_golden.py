"""Regenerate the golden regression files in tests/data/golden/ (only on purpose).

Run this only when a change of the simulated numbers is intended (a model, guidance or planner change that you
have checked and mean to keep): it overwrites what ``tests/regression/test_golden.py`` compares against. Say in
the commit message why the numbers moved, and commit the .npz files with the change that moved them.

    python tests/regression/make_golden.py              # every case
    python tests/regression/make_golden.py --case scenario1_point_mass
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from datetime import UTC, datetime
from importlib.metadata import version

import numpy as np
from golden import CASE_BY_NAME, CASES, GOLDEN_DIR, fly, subsample


def _git_head() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=GOLDEN_DIR).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    """Fly the chosen cases and write their subsampled arrays with the versions that produced them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", choices=sorted(CASE_BY_NAME), help="only this case (repeatable)")
    args = ap.parse_args(argv)
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    for case in [CASE_BY_NAME[n] for n in args.case] if args.case else CASES:
        arrays = subsample(fly(case), case)
        meta = {
            "case": case.name, "scenario": case.scenario, "model": case.model, "overrides": case.overrides,
            "stride": case.stride, "git_head": _git_head(),
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "numpy": np.__version__, "jsbsim": version("jsbsim"), "python": platform.python_version(),
        }
        # numpy types **kwds as if allow_pickle could be among them
        np.savez_compressed(case.path, meta_json=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
        print(f"{case.path}: {len(arrays['t_s'])} samples, {case.path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
