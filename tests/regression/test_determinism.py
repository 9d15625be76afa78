"""Determinism where something is random: the same seed gives byte-identical outputs, another seed does not.

The built-in point-mass scenarios draw nothing from the seed, so a same-seed test on them proves nothing; here
the followers' start is perturbed (``followers.initial_sigma_m = 0.5`` m), which the seed drives. (The 6-DOF
counterpart, with MIL-spec turbulence, is in tests/integration/test_jsbsim_compare.py.)
"""

from __future__ import annotations

import json
from pathlib import Path

from scenarios import SCENARIO_DIR
from sim.cli import main

TIMING_KEYS = ("wall_time_s", "real_time_factor")


def _summary(run_dir: Path) -> dict[str, object]:
    s = json.loads((run_dir / "summary.json").read_text())
    for k in TIMING_KEYS:
        s.pop(k, None)
    return s


def test_same_seed_same_bytes_other_seed_differs_with_a_perturbed_start(tmp_path: Path) -> None:
    src = (SCENARIO_DIR / "paper_scenario1.toml").read_text()
    assert 'initial = "F1"' in src
    scn = tmp_path / "perturbed.toml"
    scn.write_text(src.replace('initial = "F1"', 'initial = "F1"\ninitial_sigma_m = 0.5'))
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        code = main(["run", str(scn), "--seed", seed, "--duration", "12", "--out", str(tmp_path / name),
                     "--no-figures"])
        assert code == 0, f"run {name} (seed {seed}) exited {code}"
    a, b, c = (tmp_path / n for n in "abc")
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    assert _summary(a) == _summary(b)
    assert (a / "timeseries.csv").read_bytes() != (c / "timeseries.csv").read_bytes()
    sa, sc = _summary(a), _summary(c)
    assert (sa["seed"], sc["seed"]) == (7, 8)
    assert sa["followers"] != sc["followers"]  # the per-follower metrics move with the drawn start
