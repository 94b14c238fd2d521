"""``fwformation tune``: inner-loop data for a JSBSim propeller aircraft, identified and designed, no hand work.

:func:`tune` runs, on the open-loop model (:mod:`fwformation.backends.jsbsim.identify`):

1. **checks**: the model loads, has exactly one engine (the inner loop drives one throttle), and
   its surfaces answer;
2. **trim over the speed range**: straight-and-level trims every 2.5 m/s (with the engine
   started before or after the initial conditions, whichever trims more speeds); the envelope
   runs from 1.2 times the lowest trimmed speed to where the trim throttle reaches 0.8;
   **stall**: a slow pull at the design speed finds the alpha of the lift's peak; the operating
   alpha limit is 0.06 rad below it, the airframe's minimum (``min_airspeed_mps``) the lowest
   trim or where the 1 g trim reaches that limit;
3. **engine**: at the design speed (35 % into the envelope) the thrust per unit throttle and its
   63 % lag, and the full-power and idle thrust over the envelope: the climb rate full power gives
   (``climb_rate_table``) and the descent it can hold at idle;
4. **roll mode, short period, yaw**: the roll-rate time constant and gain per aileron, the
   short period's natural frequency, damping and load factor per elevator, the yaw rate and
   sideslip per rudder, and the drag that sideslip adds (:func:`slip_design`: the energy loop's
   forward slip below idle, where the model has drag due to sideslip);

then designs the gains by loop shaping (:func:`design`): a PI roll-rate loop whose zero cancels
the roll mode, crossing at ``omega_p = clip(1/tau_r, 3, 8)`` rad/s, a bank loop 2.5 times slower;
an integral-dominated load-factor loop crossing at half the short period's frequency with
its zero there, pitch damping matched to it; yaw damping and sideslip loops at a loop gain of
0.3; the energy loop's ``te_ff = m g / (dT/dthrottle)`` with the speed bandwidth
``v_bw = min(1.5, 0.8 / t63)`` the engine's lag allows. Last it flies a check (:func:`verify`):
three aircraft in a level turn on the energy loop for 30 s; a fault or a slot error that does
not settle is a :class:`~fwformation.errors.SimulationFault`.

Errors: a model that cannot be loaded, has no single engine, or does not trim over a speed range
raises :class:`~fwformation.errors.AirframeError` (the CLI's exit 2); one the designed loop
cannot fly raises :class:`~fwformation.errors.SimulationFault` (exit 3).
"""

from __future__ import annotations

import copy
import logging
import math
import tempfile
from pathlib import Path

import numpy as np
import yaml

from fwformation.backends.jsbsim import identify
from fwformation.backends.jsbsim.airframe import Airframe, bare_stock_airframe, load_fdm
from fwformation.constants import GRAVITY_MPS2
from fwformation.errors import AirframeError, SimulationFault

__all__ = ["tune", "design", "slip_design", "verify", "write_yaml"]

log = logging.getLogger(__name__)

SCAN_MPS = np.arange(10.0, 122.5, 5.0)
STEP_MPS = 2.5
THROTTLE_HI = 0.8  # the envelope's top: where the level trim needs this much throttle
LO_FACTOR = 1.2  # the envelope's bottom: this many times the minimum trimmed speed
MAX_BANK_RAD = math.radians(30.0)
MAX_LOAD_FACTOR = 2.0
G = GRAVITY_MPS2
#: loop shaping: the roll-rate loop's crossover range (rad/s), the load-factor loop's crossover as a
#: fraction of the short period's natural frequency
ROLL_CROSSOVER_RADPS = (3.0, 8.0)
N_CROSSOVER = 0.5
#: the forward slip below idle: at most this sideslip (rad, about 14 deg), and at most what this much rudder
#: holds (the rest is for the yaw loop); none where it buys less than this much descent at the design speed
SLIP_MAX_RAD = 0.25
SLIP_RUDDER = 0.5
SLIP_MIN_DESCENT_MPS = 0.3


def _with(af: Airframe, **data) -> Airframe:
    d = copy.deepcopy(af.data)
    d.update(data)
    return Airframe(af.name, af.model, af.aircraft_dir, af.engine_dir, af.systems_dir, d)


def _check_model(af: Airframe) -> float:
    """The model loads with one engine; returns its mass (kg)."""
    fdm = load_fdm(af, identify.DT_S)
    pm = fdm.get_property_manager()
    if pm.get_node("propulsion/engine/thrust-lbs", False) is None:
        raise AirframeError(f"{af.name}: no engine: a formation needs thrust to hold its speed (a glider cannot be tuned)")
    if pm.get_node("propulsion/engine[1]/thrust-lbs", False) is not None:
        n = sum(pm.get_node(f"propulsion/engine[{i}]/thrust-lbs", False) is not None for i in range(16))
        raise AirframeError(f"{af.name}: {n} engines: the inner loop drives one throttle (fcs/throttle-cmd-norm)")
    for prop in ("fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm"):
        if pm.get_node(prop, False) is None:
            raise AirframeError(f"{af.name}: no {prop}: not a conventional JSBSim FCS")
    try:
        fdm.run_ic()  # the mass with its fuel and payload, as flown
    except Exception as exc:  # the bindings raise on a model whose systems do not initialise
        raise AirframeError(f"{af.name}: JSBSim cannot initialise it: {exc}") from None
    return float(fdm["inertia/mass-slugs"]) * 14.593903


def _usable(points):
    return [p for p in points if p.throttle <= 0.98 and -0.1 < p.alpha_rad < 0.35]


def trims(af: Airframe):
    """The engine-start mode that trims the most speeds, and the fine trim sweep with it."""
    best = None
    for after_ic in (False, True):
        a = _with(af, engine_start=True, engine_start_after_ic=after_ic)
        pts, _ = identify.trim_sweep(a, SCAN_MPS)
        pts = _usable(pts)
        if best is None or len(pts) > len(best[1]):
            best = (a, pts)
    a, coarse = best
    if len(coarse) < 2:
        raise AirframeError(f"{af.name}: no straight-and-level trim between {SCAN_MPS[0]:g} and {SCAN_MPS[-1]:g} m/s "
                            "(with its engine started before or after the initial conditions): it cannot be flown")
    lo = max(coarse[0].airspeed_mps - 5.0, SCAN_MPS[0])
    hi = coarse[-1].airspeed_mps + 5.0
    fine, _ = identify.trim_sweep(a, np.arange(lo, hi + 1e-9, STEP_MPS))
    fine = _usable(fine)
    # the longest run of consecutive speeds that trim
    runs, cur = [], []
    for p in fine:
        if cur and p.airspeed_mps - cur[-1].airspeed_mps > STEP_MPS + 1e-6:
            runs.append(cur)
            cur = []
        cur.append(p)
    if cur:
        runs.append(cur)
    run = max(runs, key=len) if runs else []
    if len(run) < 4 or run[-1].airspeed_mps < 1.4 * run[0].airspeed_mps:
        span = f"{run[0].airspeed_mps:g}-{run[-1].airspeed_mps:g} m/s" if run else "nowhere"
        raise AirframeError(f"{af.name}: trims only {span}: no speed range to fly a formation in")
    return a, run


def _interp_speed_at_throttle(run, thr):
    v = np.array([p.airspeed_mps for p in run])
    t = np.array([p.throttle for p in run])
    top = int(np.argmin(t))  # the throttle curve's bottom: above it the throttle rises with speed
    vv, tt = v[top:], t[top:]
    if tt[-1] < thr:
        return float(vv[-1])
    k = int(np.argmax(tt >= thr))
    if k == 0:
        return float(vv[0])
    return float(vv[k - 1] + (thr - tt[k - 1]) * (vv[k] - vv[k - 1]) / (tt[k] - tt[k - 1]))


def identify_model(af: Airframe) -> dict:
    """Everything :func:`design` needs, measured on the model (SI units)."""
    m = _check_model(af)
    af, run = trims(af)
    v_min = run[0].airspeed_mps
    lo = math.ceil(2.0 * LO_FACTOR * v_min) / 2.0
    hi = math.floor(2.0 * min(_interp_speed_at_throttle(run, THROTTLE_HI), run[-1].airspeed_mps)) / 2.0
    if not hi > 1.25 * lo:
        raise AirframeError(f"{af.name}: its envelope {lo:g}-{hi:g} m/s (from 1.2 x its {v_min:g} m/s minimum to a "
                            f"{THROTTLE_HI:g} trim throttle) is too narrow to fly a formation in")
    vd = lo + 0.35 * (hi - lo)
    eng = identify.thrust_response(af, vd)
    climb = []
    for v in np.linspace(lo, hi, 4):
        e = identify.thrust_response(af, float(v), seconds=6.0)
        climb.append([round(float(v), 2), round((e["full_thrust_N"] - e["trim_thrust_N"]) * v / (m * G), 3)])
    idle = _idle_thrust(af, vd)
    descent = max((eng["trim_thrust_N"] - idle) * vd / (m * G), 0.0)
    dtable = []
    for v in np.linspace(lo, hi, 4):
        e = identify.thrust_response(af, float(v), seconds=2.0)
        dtable.append([round(float(v), 2), round(max((e["trim_thrust_N"] - _idle_thrust(af, float(v))) * v / (m * G), 0.0), 3)])
    st = identify.stall(af, vd)
    roll = identify.roll_mode(af, vd)
    sp = identify.short_period(af, vd)
    yaw = identify.yaw_mode(af, vd)
    slip = identify.slip_drag(af, vd)
    # the lift slope in g per rad of alpha at the design speed, from the trims around it
    a_v = np.array([p.alpha_rad for p in run])
    v_v = np.array([p.airspeed_mps for p in run])
    cl = 1.0 / v_v**2  # proportional to the lift coefficient of a 1 g trim
    k = int(np.argmin(np.abs(v_v - vd)))
    k0, k1 = max(k - 1, 0), min(k + 1, len(run) - 1)
    dcl_da = (cl[k0] - cl[k1]) / max(a_v[k0] - a_v[k1], 1e-6)
    n_per_alpha = float(dcl_da / (1.0 / vd**2))
    return {"airframe": af, "mass_kg": m, "trims": run, "min_airspeed_mps": v_min, "envelope_mps": (lo, hi),
            "design_speed_mps": vd, "engine": eng, "climb_rate_table": climb, "descent_rate_table": dtable, "idle_thrust_N": idle,
            "descent_rate_mps": descent, "roll": roll, "short_period": sp, "yaw": yaw, "slip": slip,
            "n_per_alpha": n_per_alpha,
            "stall": st,
            "alpha_at_min_rad": run[0].alpha_rad}


def _idle_thrust(af, airspeed):
    fdm, _tp = identify._trimmed(af, airspeed)
    identify._frozen(fdm)
    fdm["fcs/throttle-cmd-norm"] = 0.0
    for _ in range(600):
        fdm.run()
    return float(fdm["propulsion/engine/thrust-lbs"] * identify.LBF)


def design(ident: dict) -> dict:
    """The airframe data (``limits``, ``autopilot``, ``energy`` and the rest) from an :func:`identify_model` result."""
    af = ident["airframe"]
    m, vd = ident["mass_kg"], ident["design_speed_mps"]
    lo, hi = ident["envelope_mps"]
    eng, roll, sp, yaw = ident["engine"], ident["roll"], ident["short_period"], ident["yaw"]
    # the operating alpha limit 0.06 rad below the lift's peak in a slow pull (0.03 below the largest alpha the
    # elevator reaches, where it runs out first: the stall is beyond it), the fault 0.1 rad beyond that
    st = ident["stall"]
    a_cl = st["alpha_clmax_rad"]
    alpha_max = a_cl - (0.03 if st["elevator_limited"] else 0.06)
    alpha_stall = a_cl + 0.1 if st["elevator_limited"] else a_cl
    # the minimum speed: the lowest trim, or where the 1 g trim reaches the operating alpha limit
    run = ident["trims"]
    v_min = ident["min_airspeed_mps"]
    if run[0].alpha_rad > alpha_max:
        a = np.array([p.alpha_rad for p in run])[::-1]
        v = np.array([p.airspeed_mps for p in run])[::-1]
        v_min = float(np.interp(alpha_max, a, v))
    # --- roll: PI whose zero cancels the roll mode, crossing at omega_p; the bank loop 2.5 x slower
    tau_r, k_p = max(roll["tau_s"], 0.02), abs(roll["p_per_aileron"])
    w_p = float(np.clip(1.0 / tau_r, *ROLL_CROSSOVER_RADPS))
    p_kp, p_ki = w_p * tau_r / k_p, w_p / k_p
    bank_kp = float(np.clip(w_p / 2.5, 1.5, 5.0))
    p_max = 0.5 * k_p
    # --- load factor: integral-dominated, crossing at a third of the short period, its zero there
    wn, k_n = sp["omega_n_radps"], abs(sp["n_per_elevator"])
    n_ki = N_CROSSOVER * wn / k_n
    n_kp = n_ki / wn
    q_kd = 0.3 * n_kp * vd / G
    # --- yaw: loop gains of 0.3 on the yaw rate and the sideslip
    r_kd = 0.3 / max(abs(yaw["r_per_rudder"]), 1e-3)
    beta_kp = 0.3 / max(abs(yaw["beta_per_rudder"]), 1e-3)
    # --- speed and energy
    t63 = eng["t63_s"]
    te_ff = m * G / eng["thrust_per_throttle_N"]
    v_bw = float(min(1.5, 0.8 / t63))
    climb_vd = float(np.interp(vd, *np.array(ident["climb_rate_table"]).T))
    slip_max, slip_span = slip_design(ident)
    lim = {
        "max_bank_rad": round(MAX_BANK_RAD, 4), "max_load_factor": MAX_LOAD_FACTOR,
        "alpha_max_rad": round(alpha_max, 4), "alpha_stall_rad": round(alpha_stall, 4), "alpha_min_rad": -0.1,
        "min_airspeed_mps": round(v_min, 2),
        "airspeed_envelope_mps": [lo, hi], "overspeed_mps": round(1.15 * hi, 1),
        "max_climb_rate_mps": round(climb_vd, 2), "climb_rate_table": ident["climb_rate_table"],
        "max_descent_rate_mps": round(ident["descent_rate_mps"], 2), "descent_rate_table": ident["descent_rate_table"],
    }
    r4 = lambda x: float(f"{x:.4g}")  # noqa: E731
    ap = {"bank_kp": r4(bank_kp), "p_max": r4(p_max), "p_kp": r4(p_kp), "p_ki": r4(p_ki), "n_kp": r4(n_kp),
          "n_ki": r4(n_ki), "q_kd": r4(q_kd), "beta_kp": r4(beta_kp), "r_kd": r4(r_kd), "acc_ki": 0.2, "acc_i_max": 2.0,
          # the path loop's throttle is the energy loop's in level flight: PI on the speed, feedback on V_dot
          "thr_kp": r4(2.0 * te_ff * v_bw / G), "thr_ki": r4(0.15 * te_ff * v_bw / G), "thr_climb_ff": r4(te_ff),
          "thr_kd": r4(te_ff / G),
          "rate_p_kp": r4(p_kp), "rate_p_ki": r4(p_ki), "rate_q_kp": r4(n_kp * vd / G), "rate_q_ki": r4(n_ki * vd / G),
          "rate_r_kp": r4(r_kd), "rate_r_ki": r4(0.5 * r_kd)}
    energy = {"schedule_airspeed_mps": round(vd, 2), "airspeed_margin_mps": 1.0, "te_ff": r4(te_ff), "v_bw": r4(v_bw),
              "te_kp": r4(te_ff), "te_ki": r4(0.15 * te_ff), "acc_ki": 0.6, "alpha_kp": r4(max(ident["n_per_alpha"], 1.0))}
    if slip_max > 0.0:
        energy.update(slip_max=r4(slip_max), slip_span=r4(slip_span))
    tr = [{"airspeed_mps": p.airspeed_mps, "alpha_rad": round(p.alpha_rad, 4), "pitch_trim_norm": round(p.pitch_trim_norm, 4),
           "throttle": round(p.throttle, 4)} for p in ident["trims"]]
    return {"model": af.model, "stock": True, "engine_start": True,
            "engine_start_after_ic": bool(af.data.get("engine_start_after_ic")),
            "prespin_propeller": bool(af.data.get("prespin_propeller", False)), "mass_kg": round(m, 2),
            "surfaces": copy.deepcopy(af.data["surfaces"]), "throttle": copy.deepcopy(af.data["throttle"]),
            "limits": lim, "autopilot": ap, "energy": energy, "trims": tr}


def slip_design(ident: dict) -> tuple:
    """The forward slip below idle, ``(slip_max rad, slip_span throttle)`` from :func:`identify.slip_drag`'s steps.

    ``slip_max`` is the smaller of :data:`SLIP_MAX_RAD` and the sideslip :data:`SLIP_RUDDER` of rudder
    holds; ``slip_span`` the throttle whose thrust equals the drag that sideslip adds (``dD /
    (dT/dthrottle)``), so that the energy loop's command continues below idle at the same gain. ``(0,
    0)`` (no slip) where that drag buys less than :data:`SLIP_MIN_DESCENT_MPS` of descent at the design
    speed (``dD V / (m g)``): a model without drag due to sideslip (the Beard & McLain Aerosonde).
    """
    sl = ident["slip"]
    b, d, rud = (np.asarray(sl[k], dtype=float) for k in ("beta_rad", "drag_N", "rudder"))
    by_rud, by_b = np.argsort(rud), np.argsort(b)
    b_max = min(SLIP_MAX_RAD, float(np.interp(SLIP_RUDDER, rud[by_rud], b[by_rud])))
    drag = float(np.interp(b_max, np.concatenate(([0.0], b[by_b])), np.concatenate(([0.0], d[by_b]))))
    gain = drag * ident["design_speed_mps"] / (ident["mass_kg"] * G)
    if not (b_max > 0.0 and gain >= SLIP_MIN_DESCENT_MPS):
        return 0.0, 0.0
    return b_max, drag / ident["engine"]["thrust_per_throttle_N"]


#: the check flight: three aircraft, a level turn at a fifth of the bank limit, initial errors of ~5 m
def verification_scenario(data: dict, aircraft: str, duration: float = 30.0) -> dict:
    """The scenario mapping :func:`verify` flies (at the design speed of ``data``)."""
    v = float(data["energy"]["schedule_airspeed_mps"])
    lo, hi = data["limits"]["airspeed_envelope_mps"]
    r = G * math.tan(0.2 * data["limits"]["max_bank_rad"]) / v
    return {
        "name": f"tune-check-{data['model']}", "duration": duration, "dt": 0.02,
        "reference": {"v": v, "omega": [0.0, 0.0, round(r, 5)], "initial": {"position": [0, 0, -300], "euler_deg": [0, 0, 0]}},
        "controller": {"kp": 0.5, "ka": 0.3},
        "limits": {"leader": {"alpha": 1.0, "v": [v - 1.0, v + 1.0]}, "follower": {"alpha": 0.5, "v": [lo, hi]}},
        "backend": {"fdm_hz": 100, "aircraft": aircraft, "inner_loop": "energy"},
        "agents": [{"id": "L", "parents": []},
                   {"id": "F1", "parents": ["L"], "offset": [-18, -18, 0], "initial_error": {"position": [4, -3, 2]}},
                   {"id": "F2", "parents": ["L"], "offset": [-18, 18, 0], "initial_error": {"position": [-3, 4, -2]}}],
    }


def verify(data: dict, duration: float = 30.0, bound_m: float = 1.0) -> dict:
    """Fly :func:`verification_scenario` with ``data``; the worst follower's RMS over the second half.

    Raises
    ------
    SimulationFault
        The run faulted (stall, overspeed, ground...), or the slot error over its second half
        exceeds ``bound_m``.
    """
    from fwformation.backends import get_backend
    from fwformation.config.scenario import parse_scenario
    from fwformation.sim.loop import simulate

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{data['model']}.yaml"
        write_yaml(data, path)
        scn = parse_scenario(verification_scenario(data, str(path), duration), "<tune check>")
        rec = simulate(scn, get_backend("jsbsim"))
    if rec.status != "ok":
        raise SimulationFault(f"{data['model']}: the tuned inner loop cannot fly the check formation: {rec.message} "
                              f"at t = {rec.fault_time_s:.1f} s", rec.fault_agent)
    half = rec.n_rows // 2
    rms = float(np.sqrt((rec.pos_err_m[half:, 1:] ** 2).mean(axis=0)).max())
    if not rms <= bound_m:
        raise SimulationFault(f"{data['model']}: the tuned inner loop does not hold the check formation: "
                              f"{rms:.2f} m RMS over the second half (more than {bound_m:g} m)")
    return {"worst_rms_2nd_half_m": rms, "duration_s": duration}


def tune(model: str, check: bool = True) -> tuple:
    """Identify ``model`` (a stock JSBSim aircraft) and design its inner-loop data.

    Returns
    -------
    (data, report)
        ``data``: the airframe YAML mapping; ``report``: what was identified and, with
        ``check``, the check flight's result.

    Raises
    ------
    AirframeError
        It cannot be loaded, has no single engine, or does not trim over a speed range.
    SimulationFault
        The designed loop cannot fly the check formation.
    """
    af = bare_stock_airframe(model)
    ident = identify_model(af)
    data = design(ident)
    report = {k: v for k, v in ident.items() if k not in ("airframe", "trims")}
    report["trimmed_mps"] = [ident["trims"][0].airspeed_mps, ident["trims"][-1].airspeed_mps]
    if check:
        report["check"] = verify(data)
    return data, report


def _plain(x):
    """Numpy scalars and tuples as plain Python numbers and lists (for the safe YAML dumper)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def write_yaml(data: dict, path, report: dict | None = None) -> Path:
    """Write the airframe data as YAML, with what was identified as a comment header."""
    path = Path(path)
    head = [f"# Inner-loop data for JSBSim's stock {data['model']}, written by `fwformation tune {data['model']}`",
            "# (fwformation/backends/jsbsim/tune.py): identified on the open-loop model, gains by loop shaping,",
            "# limits from the trim data; nothing here is tuned by hand. SI units, angles in rad."]
    if report:
        e, r, s, y = report["engine"], report["roll"], report["short_period"], report["yaw"]
        head += [
            f"# identified: trims {report['trimmed_mps'][0]:g}-{report['trimmed_mps'][1]:g} m/s, mass {report['mass_kg']:.1f} kg,"
            f" design speed {report['design_speed_mps']:.1f} m/s;",
            f"#   thrust {e['thrust_per_throttle_N']:.1f} N per unit throttle, lag (63 %) {e['t63_s']:.2f} s;"
            f" roll mode {r['tau_s']:.2f} s, {r['p_per_aileron']:.2f} rad/s per aileron;",
            f"#   short period {s['omega_n_radps']:.2f} rad/s, damping {s['zeta']:.2f}, {s['n_per_elevator']:.2f} g per elevator;"
            f" yaw {y['r_per_rudder']:.2f} rad/s and {y['beta_per_rudder']:.2f} rad per rudder",
        ]
        sl = report.get("slip")
        if sl:
            pairs = ", ".join(f"{d:+.0f} N at {b:.3f} rad" for b, d in zip(sl["beta_rad"], sl["drag_N"]))
            head.append(f"#   drag due to sideslip (rudder {', '.join(f'{u:g}' for u in sl['rudder'])}): {pairs}")
        if "check" in report:
            head.append(f"# check flight (3 aircraft, level turn, 30 s): worst follower {report['check']['worst_rms_2nd_half_m']:.3f} m"
                        " RMS over the second half")
    text = "\n".join(head) + "\n" + yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=120)
    path.write_text(text, encoding="utf-8")
    return path
