"""The autopilot as a generated JSBSim system: the generator mirrors every loop constant, the aircraft copy
includes it first, and JSBSim loads it for every configured aircraft."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from guidance.autopilot import LoopConstants, load_autopilot_params
from sim.models.jsbsim import autopilot_system as aps
from sim.models.jsbsim import loading
from sim.models.jsbsim import props as jp

pytestmark = pytest.mark.jsbsim


def _params(name: str = "formflight_uav"):
    return load_autopilot_params(loading.resolve_aircraft(name)[1])


def test_every_loop_constant_appears_in_the_system() -> None:
    """Each LoopConstants value (or what the loop derives from it) is written into the XML."""
    xml = aps.system_xml(_params(), 9.8, dt_s=1 / 120)
    root = ET.fromstring(xml)
    assert root.tag == "system"
    k = LoopConstants.from_params(_params(), 9.8)
    text = xml
    for name in ("bank_max", "n_max", "q_max", "p_max", "k_phi", "kp_e", "kp_a", "kp_t", "imax_e", "imax_a",
                 "imax_t", "ff_e", "k_r", "k_beta", "lo_e", "hi_e", "lo_a", "hi_a", "lo_r", "hi_r", "v_min", "v_max"):
        assert repr(abs(getattr(k, name))) in text, name
    # the outputs are JSBSim's normalised commands, in the fleet's write order
    outs = {o.text for o in root.iter("output")}
    assert set(jp.CONTROL_PROPS) <= outs
    assert set(aps.STATE_PROPS) <= outs


def test_a_loop_constant_the_generator_does_not_use_is_refused(monkeypatch) -> None:
    """Adding a constant to the Python loop without mirroring it in the system fails at generation."""

    @dataclasses.dataclass(frozen=True)
    class Extended(LoopConstants):  # type: ignore[misc]
        new_gain: float = 1.0

        @classmethod
        def from_params(cls, p, g_mps2):  # type: ignore[no-untyped-def,override]
            base = LoopConstants.from_params(p, g_mps2)
            return cls(**{f.name: getattr(base, f.name) for f in dataclasses.fields(LoopConstants)})

    monkeypatch.setattr(aps, "LoopConstants", Extended)
    with pytest.raises(ValueError, match="new_gain.*not mirrored"):
        aps.system_xml(_params(), 9.8, dt_s=1 / 120)


def test_the_rate_and_period_are_validated() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        aps.system_xml(_params(), 9.8, dt_s=0.0)
    with pytest.raises(ValueError, match="outer_execrate=6 a whole multiple of execrate"):
        aps.system_xml(_params(), 9.8, dt_s=4 / 120, execrate=4, outer_execrate=6)
    xml = aps.system_xml(_params(), 9.8, dt_s=4 / 120, execrate=4)
    channels = [(c.get("name"), c.get("execute")) for c in ET.fromstring(xml).iter("channel")]
    assert channels == [("formflight autopilot clock", None), ("formflight outer loops", aps.OUTER_DUE),
                        ("formflight inner loops", aps.INNER_DUE)]
    # the fleet's file: no clock (it sets the flags), the inner loops every tick on the switch alone
    fleet = aps.system_xml(_params(), 9.8, dt_s=1 / 120, outer_execrate=4, clock=False)
    assert [(c.get("name"), c.get("execute")) for c in ET.fromstring(fleet).iter("channel")] == [
        ("formflight outer loops", aps.OUTER_DUE), ("formflight inner loops", aps.ENABLE)]
    assert aps.PHASE not in fleet and aps.INNER_DUE not in fleet


def test_the_system_goes_before_the_aircraft_systems_and_not_into_a_comment() -> None:
    doc = ('<fdm_config>\n  <!-- <system file="old"/> -->\n  <metrics/>\n  <system file="electrical"/>\n'
           "  <flight_control/>\n</fdm_config>\n")
    out = loading.with_system(doc, Path("/x/ap.xml"))
    assert out.index('<system file="/x/ap.xml"/>') < out.index('<system file="electrical"/>')
    assert out.index('<system file="/x/ap.xml"/>') > out.index("-->")
    bare = loading.with_system("<fdm_config>\n  <metrics/>\n</fdm_config>\n", Path("/x/ap.xml"))
    assert bare.index('<system file="/x/ap.xml"/>') < bare.index("</fdm_config>")
    ET.fromstring(out)
    with pytest.raises(loading.ModelLoadError, match="fdm_config"):
        loading.with_system("<html/>", Path("/x/ap.xml"))


@pytest.mark.parametrize("name", ["formflight_uav", "c172p"])
def test_jsbsim_loads_the_system_into_a_private_copy(name: str) -> None:
    """The copy lives in formflight's scratch directory; the aircraft's own directory is untouched."""
    xml_dir = loading.resolve_aircraft(name)[0]
    before = sorted(p.name for p in (xml_dir / name).iterdir())
    path = loading.write_system_file(aps.system_xml(_params(name), 9.8, dt_s=1 / 120))
    fdm = loading.load_fdm(name, xml_dir, 120.0, path)
    assert fdm[aps.ENABLE] == 0.0
    assert Path(fdm.get_full_aircraft_path()).resolve() != (xml_dir / name).resolve()
    assert sorted(p.name for p in (xml_dir / name).iterdir()) == before


def test_the_scenario_key_and_its_rate_default() -> None:
    """jsbsim.autopilot is validated; the loops run at the physics rate unless autopilot_hz says otherwise."""
    from pydantic import ValidationError

    from sim.scenario.schema import JsbsimSection

    assert (JsbsimSection().autopilot, JsbsimSection().autopilot_hz) == ("system", 120.0)
    assert JsbsimSection(physics_hz=60.0).autopilot_hz == 60.0
    assert JsbsimSection(physics_hz=240.0, autopilot_hz=120.0).autopilot_hz == 120.0
    with pytest.raises(ValidationError, match="'system' or 'python'"):
        JsbsimSection(autopilot="c++")


def test_a_physics_rate_override_carries_the_autopilot_rate_along() -> None:
    """--set jsbsim.physics_hz acts as a [jsbsim] table setting only physics_hz: loops at the physics rate stay."""
    from sim.scenario import ScenarioError, load_scenario, with_overrides

    scn = load_scenario("paper_scenario1")
    assert scn.jsbsim.autopilot_hz == scn.jsbsim.physics_hz == 120.0
    for hz in (60.0, 240.0):
        j = with_overrides(scn, **{"jsbsim.physics_hz": hz}).jsbsim
        assert (j.physics_hz, j.autopilot_hz) == (hz, hz)
    j = with_overrides(scn, **{"jsbsim.physics_hz": 240.0, "jsbsim.autopilot_hz": 120.0}).jsbsim
    assert (j.physics_hz, j.autopilot_hz) == (240.0, 120.0)
    slow = with_overrides(scn, **{"jsbsim.autopilot_hz": 30.0})  # loops below the physics rate keep their rate
    assert with_overrides(slow, **{"jsbsim.physics_hz": 240.0}).jsbsim.autopilot_hz == 30.0
    with pytest.raises(ScenarioError, match=r"physics_hz = 100 Hz .*e.g. 100, 50, 33.333333, 25 with 100"):
        with_overrides(slow, **{"jsbsim.physics_hz": 100.0, "scenario.model": "jsbsim"})
