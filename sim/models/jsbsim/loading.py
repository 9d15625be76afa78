"""Finding and loading JSBSim aircraft: search directories, the shipped models, a quiet FGFDMExec."""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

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


def _search_dirs(aircraft_dirs: Sequence[str | Path] | None) -> list[Path]:
    return [Path(d).resolve() for d in (aircraft_dirs or ())] + [AIRCRAFT_DIR]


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

    The XML is looked up in the user's directories, then formflight's ``aircraft/``, then JSBSim's shipped
    aircraft; the autopilot configuration only in the first two. Raises :class:`ModelLoadError` listing the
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
    sources += [(AIRCRAFT_DIR, "formflight aircraft/"), (_jsbsim_root() / "aircraft", "JSBSim shipped")]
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


def load_fdm(name: str, xml_dir: Path, physics_hz: float) -> jsbsim.FGFDMExec:
    """One quiet FGFDMExec with the model loaded; engines/systems from JSBSim's tree (own ones in <name>/Engines)."""
    root = _jsbsim_root()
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
