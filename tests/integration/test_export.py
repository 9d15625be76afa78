"""`formflight export`: Tacview ACMI and KML replays of a run directory."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sim.cli import main
from sim.frames import GeoOrigin, ned_from_geodetic, paper_from_ned
from sim.results import load_resolved_scenario, load_result

KML = "{http://www.opengis.net/kml/2.2}"
GX = "{http://www.google.com/kml/ext/2.2}"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("r") / "run"
    assert main(["run", "paper_scenario1", "--duration", "10", "--no-figures", "--out", str(out)]) == 0
    return out


def test_acmi_header_frames_objects_and_positions(run_dir, tmp_path):
    path = tmp_path / "a.acmi"
    assert main(["export", str(run_dir), "--format", "acmi", "--out", str(path)]) == 0
    lines = path.read_text().splitlines()
    assert lines[0] == "FileType=text/acmi/tacview" and lines[1] == "FileVersion=2.2"
    assert lines[2].startswith("0,ReferenceTime=")
    frames = [ln for ln in lines if ln.startswith("#")]
    assert len(frames) == 101  # 10 s at 10 Hz, both ends
    assert sum("Type=Air+FixedWing" in ln for ln in lines) == 7
    assert any("Event=Message" in ln and "F2" in ln for ln in lines)
    # follower 3 at the last frame maps back to the run's position through the frames module
    last = lines[len(lines) - 7 + 3]  # objects 0..6 are the last 7 lines
    lon_off, lat_off, alt = (float(v) for v in last.split("T=")[1].split("|")[:3])
    o = GeoOrigin(**load_resolved_scenario(run_dir)["origin"])  # altitudes AMSL = origin.alt_m + y
    p = paper_from_ned(ned_from_geodetic(o.lat_deg + lat_off, o.lon_deg + lon_off, alt, o))
    np.testing.assert_allclose(p, load_result(run_dir).x[-1, 3, :3], atol=0.02)


def test_kml_tracks(run_dir, tmp_path):
    path = tmp_path / "a.kml"
    assert main(["export", str(run_dir), "--format", "kml", "--out", str(path), "--rate-hz", "1"]) == 0
    root = ET.parse(path).getroot()
    tracks = root.findall(f".//{GX}Track")
    assert len(tracks) == 7
    for tr in tracks:
        n_when = len(tr.findall(f"{KML}when"))
        assert n_when == len(tr.findall(f"{GX}coord")) == len(tr.findall(f"{GX}angles")) == 11
    heading = float(tracks[0].findall(f"{GX}angles")[0].text.split()[0])
    assert math.isclose(heading, 0.0, abs_tol=1e-6)  # leader flies north (psi = 0)


def test_export_bad_input(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "kml", "--out", str(tmp_path / "x.kml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert not (tmp_path / "x.kml").exists()


@pytest.mark.parametrize("fmt", ["acmi", "kml"])
def test_export_never_replaces_a_file_formflight_did_not_write(run_dir, tmp_path, capsys, fmt):
    """A user's file at --out stays untouched (exit 2, one line) unless --force; an earlier export is replaced."""
    mine = tmp_path / f"precious.{fmt}"
    mine.write_text("my notes\n")
    assert main(["export", str(run_dir), "--format", fmt, "--out", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "formflight did not write it" in err and "--force" in err
    assert mine.read_text() == "my notes\n"
    ours = tmp_path / f"ours.{fmt}"
    assert main(["export", str(run_dir), "--format", fmt, "--out", str(ours)]) == 0
    first = ours.read_text()
    assert main(["export", str(run_dir), "--format", fmt, "--out", str(ours), "--rate-hz", "1"]) == 0  # replaced
    assert ours.read_text() != first
    assert main(["export", str(run_dir), "--format", fmt, "--out", str(mine), "--force"]) == 0
    assert mine.read_text() != "my notes\n"


def test_export_says_the_rate_it_wrote_and_warns_about_the_extension(run_dir, tmp_path, capsys):
    """--rate-hz above the run's 20 Hz writes 20 Hz and says so; 7 Hz is not a whole number of 0.05 s samples (3
    of them: 6.67 Hz); an ACMI file named .kml is written with a warning."""
    capsys.readouterr()
    assert main(["export", str(run_dir), "--format", "acmi", "--out", str(tmp_path / "f.acmi"),
                 "--rate-hz", "1000"]) == 0
    cap = capsys.readouterr()
    assert "(20 Hz; --rate-hz 1000 is above the run's own 20 Hz)" in cap.out
    assert sum(ln.startswith("#") for ln in (tmp_path / "f.acmi").read_text().splitlines()) == 201
    assert main(["export", str(run_dir), "--format", "kml", "--out", str(tmp_path / "f.kml"), "--rate-hz", "7"]) == 0
    assert "(6.66667 Hz; --rate-hz 7 is not a whole number of the run's samples)" in capsys.readouterr().out
    assert main(["export", str(run_dir), "--format", "acmi", "--out", str(tmp_path / "x.kml")]) == 0
    cap = capsys.readouterr()
    assert "--out " in cap.err and "for --format acmi: Tacview looks for a .acmi file" in cap.err
    assert "(10 Hz)" in cap.out
