"""The acceleration autopilot as a JSBSim ``<system>``: its inner loops run in C++ at every physics tick.

:func:`system_xml` writes :meth:`guidance.autopilot.FleetAutopilot.step_rows` (the Python reference) as one
JSBSim channel of ``fcs_function`` components, with every constant taken from
:class:`guidance.autopilot.LoopConstants` (the one source of loop constants: the generator refuses a constant it
does not mirror) and the trim tables of the airframe's ``autopilot.toml``. Loaded into each FDM, it reads the
aircraft's state, writes the surface and throttle commands every ``execrate`` physics ticks (a clock channel
counts them, so the first update falls on the first tick, as in the reference), and needs from
Python only the trajectory-frame specific-force command (:data:`AX_CMD`, :data:`AY_CMD`, :data:`AZ_CMD`), once
per guidance step. The operations are those of the reference, in its order, so the arithmetic agrees to the last
bit; what differs is timing: JSBSim runs its systems after integrating the state and before the auxiliary values
(airspeed, alpha, beta, Nz) are refreshed, so the system sees body rates and attitude one tick fresher than the
Python loop, and those four values as old as it does.

A generated file also works on its own in JSBSim or FlightGear: include it with ``<system file="..."/>``, set
:data:`BASE_PROPS` (trimmed controls minus the table values; 0 is close at the schedule speed), the state
(:data:`STATE_PROPS`, e.g. the speed reference to the trimmed speed), then :data:`ENABLE` to 1 and write the
three command properties.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from xml.sax.saxutils import escape

from guidance.autopilot import AutopilotParams, LoopConstants
from sim.frames import FT_TO_M
from sim.models.jsbsim import props as jp

#: the channel runs only while this is 1 (0 at load: JSBSim's trim must not see the autopilot)
ENABLE = "formflight/autopilot-on"
#: below the physics rate: the tick within the autopilot period (0..execrate-1; the loops run on the tick that
#: makes it 0) and the flag that runs them. Set PHASE to execrate - 1 for an update on the next tick, as the
#: Python loop does at the start of a run (JSBSim's own channel execrate would put it on the last tick).
PHASE, DUE = "formflight/autopilot-phase", "formflight/autopilot-due"
#: commands written by Python once per guidance step: specific force in the trajectory frame [m/s^2]
AX_CMD, AY_CMD, AZ_CMD = "formflight/ax-cmd-mps2", "formflight/ay-cmd-mps2", "formflight/az-cmd-mps2"
#: constant parts of the outputs, per aircraft from its trim (FleetAutopilot.reset): elevator, aileron,
#: throttle, rudder
BASE_PROPS = ("formflight/base-elevator", "formflight/base-aileron", "formflight/base-throttle",
              "formflight/base-rudder")
#: the loop's state (FleetAutopilot.step_rows' per-aircraft list, same order): integrators (elevator, aileron,
#: thrust), speed reference [m/s], slew-limited throttle, shaped load-factor demand, bank demand [rad]
STATE_PROPS = ("formflight/integ-elevator", "formflight/integ-aileron", "formflight/integ-throttle",
               "formflight/speed-ref-mps", "formflight/throttle", "formflight/n-cmd", "formflight/phi-cmd-rad")
#: file name stem of a generated system (JSBSim adds .xml)
SYSTEM_NAME = "formflight_autopilot"

_I_E, _I_A, _I_T, _VREF, _THR, _NCMD, _PHIC = STATE_PROPS
#: the configuration's tables (AutopilotParams) the system mirrors
_TABLES = {"trim_speeds_mps", "trim_throttle", "trim_elevator", "trim_bank_rad"}


def _v(x: float) -> str:
    return f"<value>{float(x)!r}</value>"


def _p(name: str) -> str:
    """The value of a property or of a component (a component's reference may be inlined, see _resolve)."""
    return f"<property>{_ref(name)}</property>"


def _op(tag: str, *args: str) -> str:
    return f"<{tag}>{''.join(args)}</{tag}>"


def _neg(name: str) -> str:
    """The negated value of a property (JSBSim's "-name" read: no extra operation)."""
    return f"<property>-{_ref(name)}</property>"


def _signed(name: str, sign: float) -> str:
    """sign * value for sign +-1, as a (possibly negated) property read."""
    return _p(name) if sign > 0 else _neg(name)


@dataclass(frozen=True, slots=True)
class _Comp:
    """One fcs_function: its property name, function body, extra output properties and constant clip range."""

    name: str
    fn: str
    outputs: tuple[str, ...]
    clip: tuple[float, float] | None


def _clamp(x: str, lo: float | str, hi: float | str) -> str:
    """min(max(x, lo), hi): the reference's ``lo if x < lo else (hi if x > hi else x)`` for finite x."""
    lo_s = lo if isinstance(lo, str) else _v(lo)
    hi_s = hi if isinstance(hi, str) else _v(hi)
    return _op("min", _op("max", x, lo_s), hi_s)


def _interp(key: str, xs: tuple[float, ...], ys: tuple[float, ...]) -> str:
    """np.interp as a JSBSim table: linear between the points, constant beyond the ends (JSBSim forms the
    interpolation as (key - x0) / (x1 - x0) * (y1 - y0) + y0: within an ulp of the reference's).
    """
    rows = "".join(f"{x!r} {y!r}\n" for x, y in zip(xs, ys, strict=True))
    return (f'<table><independentVar lookup="row">{_ref(key)}</independentVar>'
            f"<tableData>\n{rows}</tableData></table>")


#: a reference to another component's value, resolved (inlined or read as a property) by :func:`_resolve`
_REF = "\x00"


def _ref(name: str) -> str:
    return f"{_REF}{name}{_REF}"


_REF_RE = re.compile(f"{_REF}([^{_REF}]*){_REF}")
_PROP_REF_RE = re.compile(f"<property>{_REF}([^{_REF}]*){_REF}</property>")


def _resolve(comps: list[_Comp]) -> list[_Comp]:
    """Inline every component read once (as a value, not a table key) by a later one, where no component in
    between writes a state it reads; resolve the other references to property names.

    Each JSBSim component and property read costs a virtual call and a property write per tick: a single-use
    intermediate is cheaper as a sub-expression of its user. The result computes the same values.
    """
    names = {c.name for c in comps}
    writes = [set(c.outputs) for c in comps]
    uses: dict[str, list[tuple[int, bool]]] = {n: [] for n in names}
    for i, c in enumerate(comps):
        value_refs = _PROP_REF_RE.findall(c.fn)
        all_refs = _REF_RE.findall(c.fn)
        for ref in all_refs:
            if ref in uses:  # as_value: every reference of this component is a plain value read
                uses[ref].append((i, value_refs.count(ref) == all_refs.count(ref)))
    final: dict[str, str] = {}
    reads: dict[str, set[str]] = {}
    inline: set[str] = set()
    out = []
    for i, c in enumerate(comps):
        name, fn = c.name, c.fn
        rd: set[str] = set()

        def sub_value(mt: re.Match[str], rd: set[str] = rd) -> str:
            ref = mt.group(1)
            if ref in inline:
                rd |= reads[ref]
                return final[ref]
            rd.add(ref)
            return f"<property>{ref}</property>"

        def sub_key(mt: re.Match[str], rd: set[str] = rd) -> str:  # table keys: always a property name
            rd.add(mt.group(1))
            return mt.group(1)

        text = _REF_RE.sub(sub_key, _PROP_REF_RE.sub(sub_value, fn))
        final[name], reads[name] = text, rd
        u = uses[name]
        if not c.outputs and c.clip is None and len(u) == 1 and u[0][1]:
            user = u[0][0]
            if not any(w & rd for w in writes[i + 1:user]):
                inline.add(name)
                continue
        out.append(_Comp(name, text, c.outputs, c.clip))
    return out


class _Used:
    """LoopConstants read through attribute access that records every name (the generator must use them all)."""

    def __init__(self, k: LoopConstants) -> None:
        self._k = k
        self.used: set[str] = set()

    def __getattr__(self, name: str) -> float:
        self.used.add(name)
        return float(getattr(self._k, name))


def system_xml(params: AutopilotParams, g_mps2: float, *, dt_s: float, execrate: int = 1) -> str:
    """The autopilot of ``params`` as a JSBSim system document (the text of a ``<system>`` file).

    Parameters
    ----------
    params : the airframe's autopilot configuration (``autopilot.toml``).
    g_mps2 : gravity of the lift-vector inversion and the feedforwards [m/s^2].
    dt_s : autopilot period [s], ``execrate`` physics steps (integrators and the speed reference advance by it).
    execrate : physics ticks per autopilot update (1: every tick; 4 at 120 Hz: the 30 Hz reference rate).

    Raises ValueError if a :class:`LoopConstants` field has no place in the system (a loop the generator does
    not mirror) or for a non-positive period.
    """
    if not (dt_s > 0.0 and math.isfinite(dt_s)) or execrate < 1:
        raise ValueError(f"autopilot system dt_s={dt_s} must be > 0 and execrate={execrate} >= 1")
    k = _Used(LoopConstants.from_params(params, g_mps2))
    ft = FT_TO_M
    comps: list[_Comp] = []

    def comp(name: str, fn: str, *outputs: str, clip: tuple[float, float] | None = None) -> str:
        comps.append(_Comp(name, fn, outputs, clip))
        return name

    # measurements, as the fleet's read computes them (sim.models.jsbsim.fleet._read_fast)
    m = "formflight/m/"
    v_air = comp(m + "v-air-mps", _op("max", _op("product", _p(jp.VT[0]), _v(ft)), _v(1.0)))
    # ground speed and flight-path angle from the NED ground velocity, in ft/s (the ratio is unit-free; the
    # speed differs from the reference's metric sum of squares by rounding only)
    vg_fps = comp(m + "vg-fps", _op("sqrt", _op("sum", *(_op("product", _p(c), _p(c)) for c in (
        jp.V_NORTH[0], jp.V_EAST[0], jp.V_DOWN[0])))))
    vg = comp(m + "vg-mps", _op("product", _p(vg_fps), _v(ft)))
    gamma = comp(m + "gamma-rad", _op("asin", _clamp(_op("quotient", _neg(jp.V_DOWN[0]), _op(
        "max", _p(vg_fps), _v(1e-6 / ft))), -1.0, 1.0)))
    phi, theta, p_, q_, r_, nz, beta = (jp.PHI[0], jp.THETA[0], jp.P[0], jp.Q[0], jp.R[0], jp.NZ[0], jp.BETA[0])
    a = "formflight/ap/"
    ratio = comp(a + "sched-ratio", _op("quotient", _v(k.v_sched), _p(v_air)))
    sched_exp = k.sched_exp
    raw = (_op("product", _p(ratio), _p(ratio)) if sched_exp == 2.0
           else _op("pow", _p(ratio), _v(sched_exp)))
    sched = comp(a + "sched", raw, clip=(k.sched_lo, k.sched_hi))
    g_over_v = comp(a + "g-over-v", _op("quotient", _v(k.g), _p(v_air)))
    cos_phi = comp(a + "cos-phi", _op("cos", _p(phi)))
    # 1. lift-vector inversion and envelope limits; with a trimmed-bank table the demand is offset by the bank
    # the airframe flies straight at
    bank_max = k.bank_max
    tab_v = tuple(float(v) for v in params.trim_speeds_mps)
    tab_bank = tuple(float(v) for v in getattr(params, "trim_bank_rad", ()))
    phi_cmd = _op("atan2", _p(AZ_CMD), _op("max", _p(AY_CMD), _v(0.5)))
    phi_t = comp(a + "bank-table", _interp(v_air, tab_v, tab_bank)) if tab_bank else None
    if phi_t is not None:
        phi_cmd = _op("sum", phi_cmd, _p(phi_t))
    comp(a + "phi-cmd", phi_cmd, _PHIC, clip=(-bank_max, bank_max))
    n_raw = _op("quotient", _p(AY_CMD), _op("product", _v(k.g), _op("max", _p(cos_phi), _v(k.cos_bank_max))))
    bank = _op("product", _op("max", _op("abs", _p(_PHIC)), _op("abs", _p(phi))), _v(k.inv_push_bank))
    n_lo = _op("sum", _v(k.n_min), _op("product", _v(k.n_floor_span), _op("min", bank, _v(1.0))))
    n_lim = comp(a + "n-limited", _op("min", _op("max", n_raw, n_lo), _v(k.n_max)))
    n_gain = min(1.0, dt_s / k.n_tau)
    comp(a + "n-shaped", _op("sum", _p(_NCMD), _op("product", _op("difference", _p(n_lim), _p(_NCMD)), _v(n_gain))),
         _NCMD)
    # 2. normal channel
    n_err = comp(a + "n-err", _op("difference", _p(_NCMD), _p(nz)))
    q_c = comp(a + "q-cmd", _op("product", _p(g_over_v), _op(
        "sum", _op("difference", _p(_NCMD), _op("product", _op("cos", _p(gamma)), _p(cos_phi))),
        _op("product", _v(k.k_n), _p(n_err)))), clip=(-k.q_max, k.q_max))
    e_e = comp(a + "err-elevator", _op("sum", _op("difference", _p(q_c), _p(q_)),
                                      _op("product", _v(k.k_nz), _p(n_err))))
    # 3. lateral channel
    p_max = k.p_max
    p_c = comp(a + "p-cmd", _op("product", _v(k.k_phi), _op("difference", _p(_PHIC), _p(phi))),
               clip=(-p_max, p_max))
    e_a = comp(a + "err-aileron", _op("difference", _p(p_c), _p(p_)))
    # 5. speed channel: V_ref follows the commanded dV/dt within V +- lead
    lead = k.lead
    v_next = _op("sum", _p(_VREF), _op("product", _op("difference", _p(AX_CMD),
                                                      _op("product", _v(k.g), _op("sin", _p(gamma)))), _v(dt_s)))
    lo = _op("max", _op("difference", _p(vg), _v(lead)), _v(k.v_min))
    hi = _op("min", _op("sum", _p(vg), _v(lead)), _v(k.v_max))
    comp(a + "speed-ref", _op("min", _op("max", v_next, lo), hi), _VREF)
    e_t = comp(a + "err-speed", _op("difference", _p(_VREF), _p(vg)))
    # PI channels: out = base + feedforwards + k (kp err + integ), k = sign * schedule (1 for thrust)
    # k = sign * schedule: the sign (+-1) is the property read's sign
    k_e = _signed(sched, k.sign_e)
    k_a = _signed(sched, k.sign_a)
    elev_tab = comp(a + "elevator-table", _interp(v_air, tab_v, tuple(float(v) for v in params.trim_elevator)))
    thr_tab = comp(a + "throttle-table", _interp(_VREF, tab_v, tuple(float(v) for v in params.trim_throttle)))
    b_e, b_a, b_t, b_r = BASE_PROPS
    pi_e = _op("product", k_e, _op("sum", _op("product", _v(k.kp_e), _p(e_e)), _p(_I_E)))
    ff_e = _op("product", k_e, _op("product", _v(k.ff_e), _op("difference", _p(_NCMD), _v(1.0))))
    o_e = comp(a + "out-elevator", _op("sum", _op("sum", _p(b_e), pi_e), _op("sum", _p(elev_tab), ff_e)))
    pi_a = _op("product", k_a, _op("sum", _op("product", _v(k.kp_a), _p(e_a)), _p(_I_A)))
    o_a = comp(a + "out-aileron", _op("sum", _op("sum", _p(b_a), pi_a),
                                      _op("product", _v(k.ff_a), _p(ratio), _p(p_c))))
    pi_t = _op("sum", _op("product", _v(k.kp_t), _p(e_t)), _p(_I_T))
    o_t = comp(a + "out-speed", _op("sum", _op("sum", _p(b_t), pi_t),
                                    _op("sum", _p(thr_tab), _op("product", _v(k.ff_t), _p(AX_CMD)))))
    c_e = comp(a + "elevator", _p(o_e), jp.ELEVATOR_CMD, clip=(k.lo_e, k.hi_e))
    c_a = comp(a + "aileron", _p(o_a), jp.AILERON_CMD, clip=(k.lo_a, k.hi_a))
    c_t = comp(a + "speed-out", _p(o_t), clip=(k.lo_t, k.hi_t))

    # conditional integration: no increment where the output saturates and the increment pushes further
    def integ(name: str, state: str, err: str, dki: float, imax: float, out: str, clipped: str,
              gain: str | None) -> None:
        d = _op("product", _p(err), _v(dki))
        cond = _op("product", _op("difference", _p(out), _p(clipped)), d, *((gain,) if gain else ()))
        comp(a + name, _op("ifthen", _op("le", cond, _v(0.0)), _clamp(_op("sum", _p(state), d), -imax, imax),
                           _p(state)), state)

    integ("integ-elevator", _I_E, e_e, k.ki_e * dt_s, k.imax_e, o_e, c_e, k_e)
    integ("integ-aileron", _I_A, e_a, k.ki_a * dt_s, k.imax_a, o_a, c_a, k_a)
    integ("integ-speed", _I_T, e_t, k.ki_t * dt_s, k.imax_t, o_t, c_t, None)
    # 4. coordinated-turn rudder with sideslip feedback
    # (turn rate from the bank beyond the trimmed one, which flies straight)
    bank_turn = _p(phi) if phi_t is None else _op("difference", _p(phi), _p(phi_t))
    yaw_right = _op("sum", _op("product", _v(k.k_r), _op("difference", _op(
        "product", _p(g_over_v), _op("sin", bank_turn), _op("cos", _p(theta))), _p(r_))),
        _op("product", _v(k.k_beta), _p(beta)))
    comp(a + "rudder", _op("sum", _p(b_r), _op("product", _signed(sched, k.sign_r), yaw_right)), jp.RUDDER_CMD,
         clip=(k.lo_r, k.hi_r))
    # thrust below idle goes to the speed brake; throttle slew limit (motor spool-up)
    step_max = k.thr_rate * dt_s
    thr_min = k.thr_min
    comp(a + "throttle", _op("sum", _p(_THR), _clamp(_op("difference", _op("max", _p(c_t), _v(thr_min)), _p(_THR)),
                                                     -step_max, step_max)), _THR, jp.THROTTLE_CMD)
    comp(a + "speedbrake", _op("ifthen", _op("lt", _p(c_t), _v(thr_min)), _op(
        "product", _op("difference", _v(thr_min), _p(c_t)), _v(k.brake_per)), _v(0.0)), jp.SPEEDBRAKE_CMD)

    comps = _resolve(comps)
    tables = {f.name for f in fields(params) if isinstance(getattr(params, f.name), tuple)}
    if tables - _TABLES:
        raise ValueError(f"autopilot system: configuration tables {sorted(tables - _TABLES)} are not mirrored in the "
                         "JSBSim system; add them to sim/models/jsbsim/autopilot_system.py")
    missing = {f.name for f in fields(LoopConstants)} - k.used
    if missing:
        raise ValueError(f"autopilot system: LoopConstants {sorted(missing)} are not mirrored in the JSBSim "
                         "system; add them to sim/models/jsbsim/autopilot_system.py")
    decl = [(ENABLE, 0.0), (AX_CMD, 0.0), (AY_CMD, float(g_mps2)), (AZ_CMD, 0.0)]
    if execrate > 1:
        decl += [(PHASE, float(execrate - 1)), (DUE, 0.0)]
    decl += [(name, 0.0) for name in BASE_PROPS]
    decl += [(name, 0.0) for name in STATE_PROPS]
    decl[decl.index((_NCMD, 0.0))] = (_NCMD, 1.0)
    decl[decl.index((_VREF, 0.0))] = (_VREF, k.v_sched)
    lines = [
        '<?xml version="1.0"?>',
        f'<system name="{SYSTEM_NAME}">',
        "  <!-- Generated by formflight (sim/models/jsbsim/autopilot_system.py) from "
        f"{escape(params.__class__.__name__)} / autopilot.toml: the acceleration autopilot of "
        "guidance/autopilot.py (FleetAutopilot.step_rows). Inputs: the three formflight/*-cmd-mps2 "
        "specific-force commands (trajectory frame: x along the velocity, y up, z right); set "
        f"{ENABLE} to 1 after trimming. Do not edit: regenerate it. -->",
    ]
    lines += [f'  <property value="{v!r}">{name}</property>' for name, v in decl]
    if execrate > 1:  # a clock channel: the loops run every execrate-th tick, the first on the tick after PHASE
        last = float(execrate - 1)
        lines += [
            f'  <channel name="formflight autopilot clock" execute="{ENABLE}">',
            '    <fcs_function name="formflight/ap/phase">',
            f"      <function><ifthen><ge><property>{PHASE}</property>{_v(last)}</ge>{_v(0.0)}"
            f"<sum><property>{PHASE}</property>{_v(1.0)}</sum></ifthen></function>",
            f"      <output>{PHASE}</output>",
            "    </fcs_function>",
            '    <fcs_function name="formflight/ap/due">',
            f"      <function><eq><property>{PHASE}</property>{_v(0.0)}</eq></function>",
            f"      <output>{DUE}</output>",
            "    </fcs_function>",
            "  </channel>",
        ]
    gate = DUE if execrate > 1 else ENABLE
    lines.append(f'  <channel name="formflight inner loops" execute="{gate}">')
    for c in comps:
        lines.append(f'    <fcs_function name="{c.name}">')
        lines.append(f"      <function>{c.fn}</function>")
        if c.clip is not None:
            lines.append(f"      <clipto><min>{c.clip[0]!r}</min><max>{c.clip[1]!r}</max></clipto>")
        lines += [f"      <output>{o}</output>" for o in c.outputs]
        lines.append("    </fcs_function>")
    lines += ["  </channel>", "</system>", ""]
    return "\n".join(lines)
