"""Scenarios over a DEM: [terrain] map = "dem" with dem_path (relative to the scenario file), composition of peaks,
cylinders and boxes on any map, the terrain in full in scenario.resolved.json, bad DEM files exit 2 with one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planner.dem import write_hgt
from scenarios import SCENARIO_DIR
from sim.cli import main
from sim.mission import plan_for
from sim.scenario import load_scenario

VALLEY = SCENARIO_DIR / "dem_valley.toml"


def _edited(tmp_path: Path, src: Path, old: str, new: str, name: str = "s.toml") -> Path:
    text = src.read_text()
    assert old in text, old
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("formflight: error: "), err
    assert "Traceback" not in cap.err
    return err


def test_builtin_dem_scenario_is_on_the_dem_at_the_site_altitude() -> None:
    scn = load_scenario("dem_valley")
    tm = scn.terrain_map()
    assert tm.dem is not None and tm.base is None and len(tm.boxes) == 1 and len(tm.cylinders) == 1
    assert "2 voids filled" in tm.dem.source and "flat-earth error" in tm.dem.source
    # y = 0 is the site (480 m AMSL): the valley floor at the origin is within the roughness of y = 0
    assert abs(float(tm.height_m(0.0, 0.0))) < 6.0
    assert float(tm.height_m(1500.0, 500.0)) > 500.0  # the ridge (its top ~1080 m AMSL)
    plan = plan_for(scn)
    raw = [leg.raw_formation for leg in plan.legs]
    assert 2 in raw and raw[0] == 1 and raw[-1] == 1  # the pass is flown in F2 only


def test_relative_dem_path_is_from_the_scenario_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sub = tmp_path / "site"
    sub.mkdir()
    src = (SCENARIO_DIR / "dem" / "valley_N47E008.tif").read_bytes()
    (sub / "tiles").mkdir()
    (sub / "tiles" / "v.tif").write_bytes(src)
    p = _edited(sub, VALLEY, 'dem_path = "dem/valley_N47E008.tif"', 'dem_path = ["tiles/v.tif"]')
    monkeypatch.chdir(tmp_path)
    scn = load_scenario(p)
    assert scn.terrain.dem_paths() == (str(sub / "tiles" / "v.tif"),)
    assert scn.terrain_map().dem is not None


def test_one_table_extends_the_paper_map_and_changes_the_plan(tmp_path: Path) -> None:
    """A single [[terrain.cylinders]] table on paper-default: the default map plus a mast in the gap."""
    src = SCENARIO_DIR / "paper_mission.toml"
    mast = "\n[[terrain.cylinders]]\nx_m = 1000.0\nz_m = 1000.0\nradius_m = 15.0\nheight_m = 600.0\n"
    p = _edited(tmp_path, src, 'map = "paper-default"\n', 'map = "paper-default"\n' + mast)
    base, extended = load_scenario(src), load_scenario(p)
    tm = extended.terrain_map()
    assert len(tm.peaks) == 12 and len(tm.cylinders) == 3 and tm.base == base.terrain_map().base
    a, b = plan_for(base), plan_for(extended)
    assert float(tm.height_m(1000.0, 1000.0)) == 600.0
    pts = np.array([leg.start_m for leg in b.legs])
    assert b.length_m != pytest.approx(a.length_m, abs=1.0) or not np.allclose(
        pts, np.array([leg.start_m for leg in a.legs])
    )


def test_resolved_json_writes_the_terrain_in_full(tmp_path: Path) -> None:
    from sim.scenario.load import parse_scenario

    scn = load_scenario(SCENARIO_DIR / "paper_mission.toml")
    data = scn.resolved_dump()
    ter = data["terrain"]
    assert ter["map"] == "custom" and len(ter["peaks"]) == 12 and len(ter["cylinders"]) == 2
    assert ter["base"]["amplitude_m"] == 4.0
    again = parse_scenario(json.loads(json.dumps(data))).terrain_map()
    x, z = np.meshgrid(np.linspace(-100, 2100, 57), np.linspace(-100, 2100, 61))
    np.testing.assert_array_equal(again.height_m(x, z), scn.terrain_map().height_m(x, z))
    dem = load_scenario("dem_valley").resolved_dump()["terrain"]
    assert dem["map"] == "dem" and Path(dem["dem_path"]).is_absolute() and len(dem["boxes"]) == 1


def _tile(tmp_path: Path, name: str = "N47E008.hgt", n: int = 1201) -> Path:
    return write_hgt(tmp_path / name, np.full((n, n), 480.0))


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("size", "is not an SRTM tile"),
        ("missing", "DEM file not found"),
        ("outside", "is outside the DEM"),
        ("under", "is under the ground"),
        ("no_path", "needs dem_path"),
        ("void", "void nodes"),
    ],
)
def test_bad_dem_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, match: str
) -> None:
    tile = _tile(tmp_path)
    new = f'dem_path = "{tile.name}"'
    if case == "size":
        bad = tmp_path / "N47E009.hgt"
        bad.write_bytes(tile.read_bytes()[: 2 * 1201 * 1200])
        new = f'dem_path = "{bad.name}"'
    elif case == "missing":
        new = 'dem_path = "N12E034.hgt"'
    elif case == "no_path":
        new = ""
    elif case == "void":
        h = np.full((1201, 1201), 480.0)
        h[714, 667] = np.nan  # 47.405 N, 8.556 E: inside the planning box
        write_hgt(tile, h)
    p = _edited(tmp_path, VALLEY, 'dem_path = "dem/valley_N47E008.tif"', new)
    if case == "outside":
        p = _edited(tmp_path, p, "lat_deg = 47.397742", "lat_deg = 46.5", "s2.toml")
    if case == "void":
        p = _edited(tmp_path, p, 'void = "fill"', 'void = "refuse"', "s2.toml")
    if case == "under":
        p = _edited(tmp_path, p, "alt_m = 480.0", "alt_m = 300.0", "s2.toml")  # ground 180 m above the start
        p = _edited(tmp_path, p, "position_m = [0.0, 100.0, 0.0]", "position_m = [0.0, 150.0, 0.0]", "s3.toml")
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out)]) == 2
    assert match in _one_line_error(capsys)
    assert not out.exists()


def test_exports_use_one_datum_and_fly_above_the_dem_ground() -> None:
    """KML and ACMI altitudes are origin.alt_m + y (AMSL), and above the DEM's own AMSL heights at the exported
    lat/lon (read from the GeoTIFF directly, not through the scenario frame): placement and export agree."""
    import re

    from planner.dem import read_geotiff
    from sim.output.export import acmi_text, kml_text
    from sim.runner import run_scenario

    scn = load_scenario("dem_valley")
    out = run_scenario(scn)
    data = scn.resolved_dump()
    kml = kml_text(out.result, data)
    coords = np.array([[float(v) for v in c.split()] for c in re.findall(r"<gx:coord>([^<]+)</gx:coord>", kml)])
    assert len(coords) > 100
    lon, lat, alt = coords.T
    r = read_geotiff(SCENARIO_DIR / "dem" / "valley_N47E008.tif")
    fr, fc = (r.north_deg - lat) / r.dlat_deg, (lon - r.west_deg) / r.dlon_deg
    i, j = np.floor(fr).astype(int), np.floor(fc).astype(int)
    tr, tc = fr - i, fc - j
    v = r.values.astype(float)
    ground = (
        v[i, j] * (1 - tr) * (1 - tc)
        + v[i + 1, j] * tr * (1 - tc)
        + v[i, j + 1] * (1 - tr) * tc
        + v[i + 1, j + 1] * tr * tc
    )
    assert np.all(alt - ground > 20.0), float(np.min(alt - ground))
    y = out.result.x[..., 1]
    assert alt.min() >= scn.origin.alt_m + y.min() - 0.01 and alt.max() <= scn.origin.alt_m + y.max() + 0.01
    from sim.mavlink.convert import global_from_paper

    lat_e7, lon_e7, mav_alt = global_from_paper(out.result.x[..., :3], scn.geo_origin())  # MAVLink global frames
    np.testing.assert_allclose(mav_alt, scn.origin.alt_m + y, atol=1e-9)
    assert abs(lat_e7[0, 0] / 1e7 - scn.origin.lat_deg) < 1e-6 and abs(lon_e7[0, 0] / 1e7 - scn.origin.lon_deg) < 1e-6
    acmi = acmi_text(out.result, data)
    acmi_alt = np.array([float(m) for m in re.findall(r"T=[^|]+\|[^|]+\|([-0-9.]+)\|", acmi)])
    assert acmi_alt.size > 100 and abs(acmi_alt.min() - (480.0 + y.min())) < 0.01


def test_hillshade_top_view_is_north_up_east_right() -> None:
    """A block in the north-east corner of the box appears top right of the figure (bright, high colours)."""
    from planner.terrain import Box, TerrainMap
    from sim.output.terrain_plots import terrain_top_figure

    tm = TerrainMap(base=None, boxes=(Box(1500.0, 2000.0, 1500.0, 2000.0, 500.0),))
    fig = terrain_top_figure(tm, alt0_m=480.0, grid_n=100)
    ax = fig.axes[0]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # the rendered pixels, as a reader sees them (rows from the top of the figure)
    rgb = np.asarray(canvas.buffer_rgba())[..., :3].mean(axis=-1) / 255.0
    bb = ax.get_window_extent()
    top, bottom = int(rgb.shape[0] - bb.y1), int(rgb.shape[0] - bb.y0)
    left, right = int(bb.x0), int(bb.x1)
    h3, w3 = (bottom - top) // 3, (right - left) // 3
    ne = rgb[top + 5 : top + h3, right - w3 : right - 5].mean()
    nw = rgb[top + 5 : top + h3, left + 5 : left + w3].mean()
    se = rgb[bottom - h3 : bottom - 5, right - w3 : right - 5].mean()
    assert ne > nw + 0.2 and ne > se + 0.2, (ne, nw, se)
    assert ax.get_xlabel().startswith("east") and ax.get_ylabel().startswith("north")
