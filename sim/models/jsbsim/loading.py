"""Finding and loading JSBSim aircraft: search directories, the shipped models, a quiet FGFDMExec."""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from xml.sax.saxutils import escape

import jsbsim

from aircraft import AIRCRAFT_DIR
from sim.models.jsbsim import props as jp

AUTOPILOT_FILE = "autopilot.toml"


class ModelLoadError(ValueError):
    """The aircraft cannot be found or loaded (bad input: names the aircraft and lists the available ones)."""


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C++ writes to fd 1 (JSBSim prints "Sorry, udot doesn't appear to be trimmable" at any debug level)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real fd 1 (embedded interpreters): just run
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


#: environment variable naming the user's aircraft directory (see :func:`user_aircraft_dir`)
USER_AIRCRAFT_ENV = "FORMFLIGHT_AIRCRAFT_DIR"


def user_aircraft_dir() -> Path:
    """Where ``formflight aircraft setup`` writes configurations by default, and a search directory after
    formflight's own: ``$FORMFLIGHT_AIRCRAFT_DIR``, else ``$XDG_DATA_HOME/formflight/aircraft`` (default
    ``~/.local/share/formflight/aircraft``). Never formflight's package folder (site-packages in an installed copy).
    """
    env = os.environ.get(USER_AIRCRAFT_ENV)
    if env:
        return Path(env).expanduser().resolve()
    data = os.environ.get("XDG_DATA_HOME") or str(Path("~/.local/share").expanduser())
    return (Path(data) / "formflight" / "aircraft").resolve()


def _search_dirs(aircraft_dirs: Sequence[str | Path] | None) -> list[Path]:
    """--aircraft-dir entries, formflight's aircraft/, then the user's aircraft directory (which therefore never
    changes what a built-in scenario flies).
    """
    dirs = [Path(d).resolve() for d in (aircraft_dirs or ())] + [AIRCRAFT_DIR]
    user = user_aircraft_dir()
    return dirs if user in dirs else [*dirs, user]


def _jsbsim_root() -> Path:
    return Path(jsbsim.get_default_root_dir())


def available_aircraft(aircraft_dirs: Sequence[str | Path] | None = None) -> list[str]:
    """Aircraft the JSBSim model can fly: those with an ``autopilot.toml`` in a search directory and a JSBSim XML
    either beside it or among the models shipped with JSBSim (sorted names).
    """
    shipped = _jsbsim_root() / "aircraft"
    names: set[str] = set()
    for d in _search_dirs(aircraft_dirs):
        if not d.is_dir():
            continue
        for sub in d.iterdir():
            if (sub / AUTOPILOT_FILE).is_file() and (
                (sub / f"{sub.name}.xml").is_file() or (shipped / sub.name / f"{sub.name}.xml").is_file()
            ):
                names.add(sub.name)
    return sorted(names)


def resolve_aircraft(name: str, aircraft_dirs: Sequence[str | Path] | None = None) -> tuple[Path, Path]:
    """Locate an aircraft: (directory holding ``<name>/<name>.xml``, path of its ``autopilot.toml``).

    The XML is looked up in the user's directories, then formflight's ``aircraft/``, then the user aircraft
    directory (:func:`user_aircraft_dir`), then JSBSim's shipped aircraft; the autopilot configuration in all but
    the last. Raises :class:`ModelLoadError` listing the
    available aircraft when either is missing.
    """
    dirs = _search_dirs(aircraft_dirs)
    config = next((d / name / AUTOPILOT_FILE for d in dirs if (d / name / AUTOPILOT_FILE).is_file()), None)
    xml_dirs = [*dirs, _jsbsim_root() / "aircraft"]
    xml_dir = next((d for d in xml_dirs if (d / name / f"{name}.xml").is_file()), None)
    if config is None and xml_dir is not None:
        dir_opt = "".join(f" --aircraft-dir {d}" for d in (aircraft_dirs or ()))
        raise ModelLoadError(
            f"aircraft {name!r} has a JSBSim model ({xml_dir / name}) but no autopilot configuration; create it "
            f"with `formflight aircraft setup {name}{dir_opt}`"
        )
    if config is None or xml_dir is None:
        what = "JSBSim model" if xml_dir is None else f"autopilot configuration ({AUTOPILOT_FILE})"
        raise ModelLoadError(
            f"unknown aircraft {name!r} (no {what} found); available: {', '.join(available_aircraft(aircraft_dirs))}"
            f"; to add one see aircraft/README.md"
        )
    return xml_dir, config


def catalogue(aircraft_dirs: Sequence[str | Path] | None = None) -> list[tuple[str, str, str]]:
    """Every aircraft with a JSBSim XML in the user's directories, formflight's aircraft/ or JSBSim's shipped
    models: (name, where the XML comes from, path of its autopilot.toml or ""), sorted by name.
    """
    rows: dict[str, tuple[str, str, str]] = {}
    sources = [(Path(d).resolve(), f"user dir {d}") for d in (aircraft_dirs or ())]
    sources += [(AIRCRAFT_DIR, "formflight aircraft/"), (user_aircraft_dir(), "user aircraft dir"),
                (_jsbsim_root() / "aircraft", "JSBSim shipped")]
    for d, label in sources:
        if not d.is_dir():
            continue
        for sub in sorted(d.iterdir()):
            if sub.name in rows or not (sub / f"{sub.name}.xml").is_file():
                continue
            rows[sub.name] = (sub.name, label, "")
    configured = {n: str(d / n / AUTOPILOT_FILE) for d in reversed(_search_dirs(aircraft_dirs)) if d.is_dir()
                  for n in (s.name for s in d.iterdir()) if (d / n / AUTOPILOT_FILE).is_file()}
    for n, path in configured.items():
        if n in rows:
            rows[n] = (n, rows[n][1], path)
    return sorted(rows.values())


def find_xml_dir(name: str, aircraft_dirs: Sequence[str | Path] | None) -> Path:
    """The directory holding ``<name>/<name>.xml`` (search directories, then JSBSim's own); ModelLoadError if none."""
    for d in [*_search_dirs(aircraft_dirs), _jsbsim_root() / "aircraft"]:
        if (d / name / f"{name}.xml").is_file():
            return d
    raise ModelLoadError(f"unknown aircraft {name!r} (no {name}/{name}.xml found); available: "
                         f"{', '.join(available_aircraft(aircraft_dirs))}")


@functools.cache
def _scratch_dir() -> Path:
    """A private temporary directory for JSBSim's own output files, removed when the process exits."""
    path = Path(tempfile.mkdtemp(prefix="formflight-jsbsim-"))
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path


_COMMENT = re.compile(r"<!--.*?-->", re.S)
_FIRST_SYSTEM = re.compile(r"<system[\s/>]")


def with_system(xml_text: str, system_path: Path) -> str:
    """An aircraft document with ``<system file=system_path/>`` added as its first system.

    JSBSim loads every ``<system>`` before ``<autopilot>`` and ``<flight_control>`` and runs them in that order,
    so the added system's outputs (the surface commands) reach the aircraft's own control laws in the same tick.
    """
    tag = f'<system file="{escape(str(system_path), {chr(34): "&quot;"})}"/>\n  '
    masked = _COMMENT.sub(lambda mt: " " * len(mt.group()), xml_text)
    found = _FIRST_SYSTEM.search(masked)
    at = found.start() if found else masked.rfind("</fdm_config>")
    if at < 0:
        raise ModelLoadError("aircraft XML has no </fdm_config> end tag; it is not a JSBSim aircraft file")
    return xml_text[:at] + tag + xml_text[at:]


@functools.cache
def _aircraft_copy(name: str, xml_dir: Path, system_path: Path) -> Path:
    """A private aircraft directory holding ``<name>/`` with the system included (cached per process).

    Every other entry of the aircraft's directory is linked (copied where links are unavailable), so the
    model's relative file references still resolve; nothing is written outside formflight's scratch directory.
    """
    src = xml_dir / name
    root = Path(tempfile.mkdtemp(prefix="aircraft-", dir=_scratch_dir()))
    dst = root / name
    dst.mkdir()
    for entry in src.iterdir():
        if entry.name == f"{name}.xml":
            continue
        try:
            (dst / entry.name).symlink_to(entry.resolve(), target_is_directory=entry.is_dir())
        except OSError:
            if entry.is_dir():
                shutil.copytree(entry, dst / entry.name)
            else:
                shutil.copy2(entry, dst / entry.name)
    text = (src / f"{name}.xml").read_text(encoding="utf-8", errors="surrogateescape")
    (dst / f"{name}.xml").write_text(with_system(text, system_path), encoding="utf-8", errors="surrogateescape")
    return root


def write_system_file(xml_text: str) -> Path:
    """Store a generated system document in the scratch directory (named by its content) and return its path."""
    digest = hashlib.sha256(xml_text.encode()).hexdigest()[:16]
    path = _scratch_dir() / f"system-{digest}.xml"
    if not path.is_file():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(xml_text, encoding="utf-8")
        tmp.replace(path)
    return path


def load_fdm(name: str, xml_dir: Path, physics_hz: float, system_path: Path | None = None) -> jsbsim.FGFDMExec:
    """One quiet FGFDMExec with the model loaded; engines/systems from JSBSim's tree (own ones in <name>/Engines).

    system_path : a JSBSim system file to add to the aircraft (a private copy of its directory includes it).
    """
    root = _jsbsim_root()
    if system_path is not None:
        xml_dir = _aircraft_copy(name, xml_dir.resolve(), system_path.resolve())
    # JSBSim prints a banner and load reports unless the class-wide debug level is lowered before instances exist
    jsbsim.FGJSBBase().debug_lvl = 0  # type: ignore[no-untyped-call]
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    # an aircraft XML may declare <output> files (c172x writes JSBout172B.csv): they go to formflight's own
    # scratch directory, removed at exit, never into the user's working directory
    fdm.set_output_path(str(_scratch_dir()))
    if not fdm.load_model_with_paths(name, str(xml_dir), str(root / "engine"), str(root / "systems")):
        raise ModelLoadError(f"JSBSim could not load aircraft {name!r} from {xml_dir / name}; check the XML "
                             "(engine files go in <name>/Engines/ or JSBSim's engine/ directory)")
    fdm.disable_output()
    fdm.set_dt(1.0 / physics_hz)
    return fdm


def start_engines(fdm: jsbsim.FGFDMExec) -> None:
    """Start the engines (piston engines, e.g. c172p, also need mixture and magnetos; harmless on electric ones)."""
    pm = fdm.get_property_manager()
    if pm.hasNode(jp.MIXTURE_CMD):
        fdm[jp.MIXTURE_CMD] = 1.0
    if pm.hasNode(jp.MAGNETO_CMD):
        fdm[jp.MAGNETO_CMD] = 3
    fdm[jp.SET_RUNNING] = -1
    full = Path(fdm.get_full_aircraft_path())
    for i, pitch in enumerate(fine_pitch_stops_deg(full, full.name, Path(fdm.get_engine_path()))):
        if pitch is not None:
            fdm[jp.PROP_CONSTANT_SPEED_MODE.format(i=i)] = 0.0
            fdm[jp.PROP_BLADE_ANGLE_DEG.format(i=i)] = pitch


@functools.cache
def fine_pitch_stops_deg(model_dir: Path, name: str, engine_dir: Path) -> tuple[float | None, ...]:
    """Per engine, the fine-pitch stop of a variable-pitch propeller (``<minpitch>`` of its thruster file), or None.

    A variable-pitch propeller is flown in manual pitch at that stop (the take-off setting): at JSBSim's default
    advance (0) its governor holds minimum RPM at coarse pitch, which left c182 and pa28 with a fraction of their
    power, and JSBSim's trim does not converge with the governor working (fcs/advance-cmd-norm 0.6-1).
    A stop at or below 0 deg (a reversing range, pc7) is left to the model.
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(model_dir / f"{name}.xml").getroot()
    except (OSError, ET.ParseError):
        return ()
    out: list[float | None] = []
    for engine in root.iter("engine"):
        thruster = engine.find("thruster")
        pitch = None
        file = thruster.get("file") if thruster is not None else None
        if file:
            for cand in (model_dir / "Engines" / f"{file}.xml", engine_dir / f"{file}.xml"):
                if cand.is_file():
                    try:
                        prop = ET.parse(cand).getroot()
                    except ET.ParseError:
                        break
                    lo, hi = prop.findtext("minpitch"), prop.findtext("maxpitch")
                    if prop.tag == "propeller" and lo and hi and 0.0 < float(lo) < float(hi):  # not a reversing stop
                        pitch = float(lo)
                    break
        out.append(pitch)
    return tuple(out)
