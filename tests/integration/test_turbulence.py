"""[jsbsim] turbulence keys mean what they say: each one changes a 6-DOF run where JSBSim reads it (issue 15 A4).

JSBSim's MIL-F-8785C model (FGWinds::Turbulence) takes its intensity from the 20 ft wind below 1000 ft above
sea level and from the severity's exceedance curve above 2000 ft. Before the severity derived the 20 ft wind,
severities 1..7 gave byte-identical runs at the paper's ~100 m. Short runs: 2 UAVs, 3 s of simulated flight.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.models.jsbsim.fleet import milspec_wind_20ft_mps
from sim.runner import run_scenario
from sim.scenario import ScenarioError, parse_scenario

KT_MPS = 1852.0 / 3600.0


def _scenario(origin_alt_m: float = 0.0, seed: int = 0, **jsbsim: object) -> dict[str, object]:
    return {
        "scenario": {"name": "turbulence-probe", "duration_s": 3.0, "model": "jsbsim", "seed": seed},
        "origin": {"alt_m": origin_alt_m},
        "leader": {"position_m": [0.0, 100.0, 0.0], "speed_mps": 40.0},
        "formations": {"F1": {"offsets_m": [[-30.0, 0.0, -30.0]]}},
        "schedule": [{"t_s": 0.0, "formation": "F1"}],
        "output": {"figures": False},
        "jsbsim": {"turbulence": "milspec", **jsbsim},
    }


def _fly(origin_alt_m: float = 0.0, seed: int = 0, **jsbsim: object) -> np.ndarray:
    scn = parse_scenario(_scenario(origin_alt_m, seed, **jsbsim))
    out = run_scenario(scn)
    assert out.summary.outcome.value == "completed", out.summary.outcome_detail
    return np.asarray(out.result.x)


def _differ(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    return float(np.abs(a - b).max())


def test_severity_sets_the_20ft_wind_per_mil_f_8785c() -> None:
    """Light / moderate / severe are 15 / 30 / 45 kt at 20 ft (MIL-F-8785C); the others are ordered between."""
    assert milspec_wind_20ft_mps(3) == pytest.approx(15 * KT_MPS)
    assert milspec_wind_20ft_mps(4) == pytest.approx(30 * KT_MPS)
    assert milspec_wind_20ft_mps(6) == pytest.approx(45 * KT_MPS)
    w = [milspec_wind_20ft_mps(s) for s in range(1, 8)]
    assert all(a < b for a, b in zip(w, w[1:], strict=False)), w
    with pytest.raises(ValueError, match="1..7"):
        milspec_wind_20ft_mps(0)


def test_every_turbulence_key_changes_a_low_altitude_run() -> None:
    """At ~100 m above sea level: turbulence on/off, the severity (20 ft wind derived) and an explicit 20 ft wind."""
    base = _fly(turbulence_severity=3)
    calm = _fly(turbulence_severity=3, turbulence="none")
    severe = _fly(turbulence_severity=6)
    windy = _fly(turbulence_severity=3, turbulence_wind_20ft_mps=15.0)
    assert _differ(base, calm) > 0.01
    assert _differ(base, severe) > 0.01, "severity had no effect below 1000 ft (it used to be ignored there)"
    assert _differ(base, windy) > 0.01
    # more severe flies rougher: the followers' flight-path angle wanders further from level
    assert np.abs(severe[:, :, 4]).max() > np.abs(base[:, :, 4]).max()


def test_explicit_20ft_wind_overrides_severity_below_1000ft_and_severity_rules_above_2000ft() -> None:
    """The documented interplay, as JSBSim implements it (altitude above sea level, not above ground)."""
    low_3 = _fly(turbulence_severity=3, turbulence_wind_20ft_mps=7.5)
    low_6 = _fly(turbulence_severity=6, turbulence_wind_20ft_mps=7.5)
    np.testing.assert_array_equal(low_3, low_6)  # below 1000 ft ASL: only the explicit W20 counts
    # origin 700 m: flying at 800 m above sea level (2625 ft), where only the severity counts
    high_3 = _fly(700.0, turbulence_severity=3, turbulence_wind_20ft_mps=7.5)
    high_6 = _fly(700.0, turbulence_severity=6, turbulence_wind_20ft_mps=7.5)
    high_3_w = _fly(700.0, turbulence_severity=3, turbulence_wind_20ft_mps=15.0)
    assert _differ(high_3, high_6) > 0.01
    np.testing.assert_array_equal(high_3, high_3_w)


def test_same_seed_same_run_other_seed_other_run() -> None:
    a, b = _fly(seed=3, turbulence_severity=4), _fly(seed=3, turbulence_severity=4)
    c = _fly(seed=4, turbulence_severity=4)
    np.testing.assert_array_equal(a, b)
    assert _differ(a, c) > 0.01


def test_severity_zero_with_milspec_is_refused() -> None:
    with pytest.raises(ScenarioError, match="turbulence_severity = 0 turns JSBSim's MIL-spec turbulence off"):
        parse_scenario(_scenario(turbulence_severity=0))
    parse_scenario(_scenario(turbulence_severity=0, turbulence="none"))  # off is off: accepted
