"""Replay exports of a run directory: Tacview ACMI 2.2 (text) and Google Earth KML (gx:Track).

Positions go through sim.frames (paper -> NED -> WGS-84 about the scenario origin); angles are written in
degrees as each format wants. Files are written to a temporary name and renamed when complete.
"""

from __future__ import annotations

import math
import os
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from guidance.attitude import bank_and_load_factor
from guidance.constants import G_MPS2
from sim.files import chmod_like_new_file
from sim.frames import GeoOrigin, course_from_psi, geodetic_from_ned, ned_from_paper
from sim.output.atomic import OutputError, check_out_file
from sim.results import SimResult, load_resolved_scenario, load_result, uav_name
from sim.state import PSI, THETA, FloatArray

FORMATS = ("acmi", "kml")


#: the comment line after the XML declaration of every KML formflight writes (how it knows its own files)
KML_MARK = "<!-- written by formflight export -->"


def _geo(res: SimResult, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return geodetic_from_ned(ned_from_paper(res.x[..., :3]), origin)


def _attitude_deg(res: SimResult, g_mps2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll (6-DOF telemetry if present, else the lift-vector bank of the command), pitch ~ theta, yaw = course."""
    phi = res.extra.get("phi_rad")
    if phi is None or not np.isfinite(phi[1:]).any():
        phi, _ = bank_and_load_factor(res.u_cmd_mps2, g_mps2)
    else:
        phi = np.where(np.isfinite(phi), phi, 0.0)
    yaw = np.degrees(np.asarray(course_from_psi(res.x[..., PSI]))) % 360.0
    return np.degrees(phi), np.degrees(res.x[..., THETA]), yaw


def _origin(scn: dict[str, Any]) -> GeoOrigin:
    o = scn.get("origin", {})
    return GeoOrigin(float(o.get("lat_deg", 0.0)), float(o.get("lon_deg", 0.0)), float(o.get("alt_m", 0.0)))


def _atomic_write(path: Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        chmod_like_new_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def sample_every(t_s: FloatArray, rate_hz: float) -> tuple[int, float]:
    """Samples of the run per exported frame for ``rate_hz``, and the rate that gives [Hz]: a whole number of the
    run's samples (at most the run's own rate).
    """
    dt = float(t_s[1] - t_s[0]) if len(t_s) > 1 else 1.0
    every = max(1, int(round(1.0 / (rate_hz * dt))))
    return every, 1.0 / (every * dt)


def acmi_text(res: SimResult, scn: dict[str, Any], *, rate_hz: float = 10.0, start: datetime | None = None) -> str:
    """Tacview ACMI 2.2: one object per UAV (leader and followers grouped), formation switches as events."""
    origin = _origin(scn)
    lat, lon, alt = _geo(res, origin)
    roll, pitch, yaw = _attitude_deg(res, float(scn.get("scenario", {}).get("g_mps2", G_MPS2)))
    t0 = (start or datetime(2026, 1, 1, tzinfo=UTC)).strftime("%Y-%m-%dT%H:%M:%SZ")
    name = str(scn.get("scenario", {}).get("name", "formflight")).replace(",", "\\,")
    lines = [
        "FileType=text/acmi/tacview",
        "FileVersion=2.2",
        f"0,ReferenceTime={t0},ReferenceLongitude={origin.lon_deg:.7f},ReferenceLatitude={origin.lat_deg:.7f},"
        f"Title={name},DataSource=formflight",
    ]
    dt = float(res.t_s[1] - res.t_s[0]) if len(res.t_s) > 1 else 1.0
    every, _ = sample_every(res.t_s, rate_hz)
    events = {int(round(ev.t_s / dt)): ev.formation for ev in res.events}
    n = res.n_uav
    for k in range(0, len(res.t_s), every):
        lines.append(f"#{res.t_s[k]:.2f}")
        for i in range(n):
            oid = f"{i + 1:x}"
            t_field = (
                f"T={lon[k, i] - origin.lon_deg:.7f}|{lat[k, i] - origin.lat_deg:.7f}|{alt[k, i]:.2f}|"
                f"{roll[k, i]:.1f}|{pitch[k, i]:.1f}|{yaw[k, i]:.1f}"
            )
            if k == 0:
                role = "Leader" if i == 0 else "Follower"
                color = "Red" if i == 0 else "Blue"
                lines.append(
                    f"{oid},{t_field},Type=Air+FixedWing,Name={uav_name(i)},Pilot={role},Color={color},"
                    "Group=formflight formation"
                )
            else:
                lines.append(f"{oid},{t_field}")
        for kk in range(k, min(k + every, len(res.t_s))):
            if kk in events:
                lines.append(f"0,Event=Message|1|formation {events[kk]} commanded")
    return "\n".join(lines) + "\n"


def kml_text(res: SimResult, scn: dict[str, Any], *, rate_hz: float = 2.0, start: datetime | None = None) -> str:
    """KML with one gx:Track per UAV (absolute altitude), openable in Google Earth."""
    origin = _origin(scn)
    lat, lon, alt = _geo(res, origin)
    roll, pitch, yaw = _attitude_deg(res, float(scn.get("scenario", {}).get("g_mps2", G_MPS2)))
    t0 = (start or datetime(2026, 1, 1, tzinfo=UTC)).timestamp()
    every, _ = sample_every(res.t_s, rate_hz)
    ks = range(0, len(res.t_s), every)
    name = escape(str(scn.get("scenario", {}).get("name", "formflight")))
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        KML_MARK,
        '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2"><Document>',
        f"<name>{name}</name>",
    ]
    for i in range(res.n_uav):
        out.append(
            f"<Placemark><name>{uav_name(i)}{' (leader)' if i == 0 else ''}</name><gx:Track>"
            "<altitudeMode>absolute</altitudeMode>"
        )
        for k in ks:
            when = datetime.fromtimestamp(t0 + float(res.t_s[k]), UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
            out.append(f"<when>{when}</when>")
        for k in ks:
            out.append(f"<gx:coord>{lon[k, i]:.7f} {lat[k, i]:.7f} {alt[k, i]:.2f}</gx:coord>")
        for k in ks:
            out.append(f"<gx:angles>{yaw[k, i]:.1f} {pitch[k, i]:.1f} {roll[k, i]:.1f}</gx:angles>")
        out.append("</gx:Track></Placemark>")
    out.append("</Document></kml>")
    return "\n".join(out) + "\n"


def written_by_formflight(path: Path) -> bool:
    """True when ``path`` starts like an ACMI or KML file this module writes (so an export may replace it)."""
    with open(path, "rb") as fh:
        head = fh.read(4096).decode("utf-8", errors="replace")
    return head.startswith("FileType=text/acmi/tacview") and "DataSource=formflight" in head or (
        head.startswith("<?xml") and KML_MARK in head
    )


def export_run(
    run_dir: Path | str, fmt: str, out: Path | str, *, rate_hz: float | None = None, force: bool = False
) -> tuple[Path, float, float]:
    """Write ``run_dir``'s trajectories as ``fmt`` (acmi or kml) to ``out``; return it, the rate written [Hz]
    (:func:`sample_every`: the nearest whole number of the run's samples per frame) and the run's own rate [Hz].

    An existing ``out`` is replaced only if formflight wrote it (:func:`written_by_formflight`) or with ``force``.
    """
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"--rate-hz {rate_hz}: must be a positive number")
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out {out}: is a directory; give a file name, e.g. {out / f'run.{fmt}'}")
    try:
        check_out_file(out, ours=written_by_formflight, force=force)
    except OutputError as exc:
        raise ValueError(str(exc)) from None
    res = load_result(run_dir)
    scn = load_resolved_scenario(run_dir)
    rate = rate_hz or (10.0 if fmt == "acmi" else 2.0)
    text = acmi_text(res, scn, rate_hz=rate) if fmt == "acmi" else kml_text(res, scn, rate_hz=rate)
    try:
        return _atomic_write(out, text), sample_every(res.t_s, rate)[1], sample_every(res.t_s, math.inf)[1]
    except OSError as exc:  # a read-only or missing parent, a full disk: name the target, not the temporary file
        raise ValueError(f"--out {out}: cannot write ({exc.strerror or exc}); choose a writable file path") from None
