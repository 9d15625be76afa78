"""``formflight aircraft export-system``: the generated autopilot as a file JSBSim loads and flies on its own."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from sim.cli.app import main
from sim.models.jsbsim import autopilot_system as aps
from sim.models.jsbsim import loading
from sim.models.jsbsim import props as jp

pytestmark = pytest.mark.jsbsim


def _trimmed(system: Path) -> Any:
    """formflight_uav at 600 m, 40 m/s, trimmed with the autopilot off, its loop state seeded (the header's steps)."""
    fdm = loading.load_fdm("formflight_uav", loading.resolve_aircraft("formflight_uav")[0], 120.0, system)
    fdm[jp.IC_H_SL_FT] = jp.ft_from_m(600.0)
    fdm[jp.IC_VT_FPS] = jp.fps_from_mps(40.0)
    fdm.run_ic()
    loading.start_engines(fdm)
    fdm[jp.DO_SIMPLE_TRIM] = jp.TRIM_FULL
    fdm[aps.STATE_PROPS[3]] = fdm[jp.VT[0]] * jp.VT[1]
    fdm[aps.STATE_PROPS[4]] = fdm[jp.THROTTLE_CMD]
    return fdm


def test_exported_system_flies_a_bank_command_in_plain_jsbsim(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ap.xml"
    assert main(["aircraft", "export-system", "formflight_uav", "--out", str(out)]) == 0
    assert "written to" in capsys.readouterr().out
    fdm = _trimmed(out)  # what the header asks for: the state near the trim, then the switch and the commands
    fdm[aps.ENABLE] = 1.0
    fdm[aps.AZ_CMD] = 9.8 * math.tan(math.radians(20.0))
    for _ in range(360):  # 3 s
        fdm.run()
    assert abs(math.degrees(fdm[jp.PHI[0]]) - 20.0) < 3.0
    assert abs(fdm[jp.VT[0]] * jp.VT[1] - 40.0) < 2.0


def test_export_refuses_a_foreign_file_and_bad_rates(tmp_path: Path, capsys) -> None:
    mine = tmp_path / "notes.xml"
    mine.write_text("<mine/>")
    assert main(["aircraft", "export-system", "c172p", "--out", str(mine)]) == 2
    assert "not a system file formflight wrote" in capsys.readouterr().err and mine.read_text() == "<mine/>"
    assert main(["aircraft", "export-system", "c172p", "--out", str(mine), "--force"]) == 0  # the user's consent
    assert "<system" in mine.read_text()
    assert main(["aircraft", "export-system", "c172p", "--autopilot-hz", "50", "--out", str(tmp_path / "a.xml")]) == 2
    assert "--autopilot-hz 50 must divide --physics-hz 120" in capsys.readouterr().err
    assert main(["aircraft", "export-system", "c172p", "--outer-hz", "50", "--out", str(tmp_path / "a.xml")]) == 2
    assert "--outer-hz 50 must divide --autopilot-hz 120 (e.g. 40 or 60 with 120" in capsys.readouterr().err
    assert main(["aircraft", "export-system", "no_such_plane", "--out", str(tmp_path / "a.xml")]) == 2
    assert not (tmp_path / "a.xml").exists()
    # its own file is replaced (here by the 30 Hz variant with its clock channel)
    own = tmp_path / "own.xml"
    assert main(["aircraft", "export-system", "c172p", "--out", str(own)]) == 0
    assert main(["aircraft", "export-system", "c172p", "--autopilot-hz", "30", "--out", str(own)]) == 0
    assert aps.PHASE in own.read_text() and sorted(p.name for p in tmp_path.iterdir()) == ["notes.xml", "own.xml"]


@pytest.mark.parametrize(("inner", "outer"), [(1, 4), (2, 6)])
def test_the_clock_channel_runs_what_the_fleet_flags_run(tmp_path: Path, inner: int, outer: int) -> None:
    """An exported file (its clock sets the due flags) and the fleet's file (Python sets them on _schedule's
    ticks) fly the same controls, tick for tick, at two rates; switched off mid-period, nothing moves."""
    from guidance.autopilot import load_autopilot_params

    params = load_autopilot_params(loading.resolve_aircraft("formflight_uav")[1])
    kw = {"dt_s": inner / 120.0, "execrate": inner, "outer_execrate": outer}
    a = _trimmed(loading.write_system_file(aps.system_xml(params, 9.8, **kw, clock=True)))
    b = _trimmed(loading.write_system_file(aps.system_xml(params, 9.8, **kw, clock=False)))
    a[aps.PHASE] = outer - 1.0  # the first updates on the first tick
    for fdm in (a, b):
        fdm[aps.ENABLE] = 1.0
        fdm[aps.AZ_CMD] = 9.8 * math.tan(math.radians(20.0))
        fdm[aps.AX_CMD] = 1.0
    for t in range(121):
        b[aps.OUTER_DUE] = float(t % outer == 0)
        if inner > 1:
            b[aps.INNER_DUE] = float(t % inner == 0)
        a.run()
        b.run()
        assert [a[p] for p in jp.CONTROL_PROPS] == [b[p] for p in jp.CONTROL_PROPS], t
    assert abs(math.degrees(a[jp.PHI[0]])) > 10.0  # it banked: the comparison is not of two idle files
    a.run()  # t = 122: inside a period, after a due tick at 120
    a[aps.ENABLE] = 0.0
    before = [a[p] for p in (*aps.STATE_PROPS, *jp.CONTROL_PROPS)]
    for _ in range(2 * outer):  # due ticks pass: the switch keeps every loop still
        a.run()
    assert [a[p] for p in (*aps.STATE_PROPS, *jp.CONTROL_PROPS)] == before
    assert a[aps.OUTER_DUE] == 0.0
