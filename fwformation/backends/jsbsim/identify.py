"""A JSBSim airframe identified from short simulated manoeuvres: what ``fwformation tune`` designs on.

Every function loads the airframe afresh (:func:`~fwformation.backends.jsbsim.airframe.load_fdm`),
trims it straight and level with JSBSim's full trim
(:func:`~fwformation.backends.jsbsim.airframe.trim_level`) and measures one thing,
SI units:

* :func:`trim_sweep`: the trim (alpha, elevator, throttle, thrust) over a range of airspeeds;
  where the trim fails, or needs more than the operating alpha or full throttle, the speed is out;
* :func:`thrust_response`: with the equations of motion frozen (the airframe held at its trim
  speed), a throttle step: the thrust per unit of throttle and the 63 % rise time (the engine's and
  propeller's lag); the full-throttle thrust, from which the climb rate full power gives;
* :func:`roll_mode`: an aileron step from trim: the roll-rate response's time constant and its
  steady rate per unit aileron;
* :func:`short_period`: an elevator step from trim: the pitch-rate response's natural frequency
  and damping ratio (from its overshoot and peak time), and the load factor per unit elevator;
* :func:`slip_drag`: rudder steps from trim: the sideslip each holds and the drag it adds (what a
  forward slip gives the energy loop below idle).

None of them needs our inner loops; they are the open-loop airframe. Every failure raises
:class:`~fwformation.errors.AirframeError` with what could not be measured.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from fwformation.backends.jsbsim.airframe import _INTEGRATORS, FT, LBF, load_fdm, trim_level
from fwformation.constants import GRAVITY_MPS2
from fwformation.errors import AirframeError

__all__ = ["TrimPoint", "trim_sweep", "thrust_response", "roll_mode", "short_period", "yaw_mode", "slip_drag", "stall",
           "mass_kg"]

log = logging.getLogger(__name__)

ALTITUDE_M = 300.0
DT_S = 0.01


@dataclass(frozen=True)
class TrimPoint:
    """A straight-and-level trim: airspeed m/s, alpha rad, pitch-trim and throttle norm, thrust N."""

    airspeed_mps: float
    alpha_rad: float
    pitch_trim_norm: float
    throttle: float
    thrust_N: float


def _trimmed(af, airspeed_mps, altitude_m=ALTITUDE_M):
    fdm = load_fdm(af, DT_S)
    after_ic = bool(af.data.get("engine_start_after_ic"))
    if af.data.get("engine_start") and not after_ic:
        fdm["propulsion/set-running"] = -1
    try:
        tp = trim_level(fdm, airspeed_mps, altitude_m, 0.0, prespin=bool(af.data.get("prespin_propeller", True)),
                        start_engines=after_ic)
    except Exception as exc:  # jsbsim.TrimFailureError and friends
        raise AirframeError(f"{af.name}: no straight-and-level trim at {airspeed_mps:g} m/s: {exc}") from None
    return fdm, tp


def mass_kg(af) -> float:
    """The airframe's mass as JSBSim loaded it (kg)."""
    fdm = load_fdm(af, DT_S)
    return float(fdm["inertia/mass-slugs"]) * 14.593903


def trim_sweep(af, speeds_mps, altitude_m: float = ALTITUDE_M) -> tuple:
    """Trim at every speed; returns ``(points, failures)``: the :class:`TrimPoint` s that trimmed and
    a list of ``(speed, reason)`` for those that did not."""
    points, failures = [], []
    for v in speeds_mps:
        try:
            fdm, tp = _trimmed(af, float(v), altitude_m)
        except AirframeError as exc:
            failures.append((float(v), str(exc)))
            continue
        points.append(TrimPoint(float(v), math.radians(tp["alpha_deg"]), float(tp["pitch_trim_norm"]),
                                float(tp["throttle"]), float(tp["thrust_N"])))
    return points, failures


def _frozen(fdm):
    for p in _INTEGRATORS:
        fdm[p] = 0


def thrust_response(af, airspeed_mps: float, step: float = 0.1, seconds: float = 8.0,
                    altitude_m: float = ALTITUDE_M) -> dict:
    """The engine at a trim speed, the airframe held there (equations of motion frozen).

    Returns ``thrust_per_throttle_N`` (the thrust change over a throttle step of ``step``, per unit
    throttle), ``t63_s`` (the time to 63 % of it), ``trim_thrust_N``, ``trim_throttle`` and
    ``full_thrust_N`` (at full throttle, settled).
    """
    fdm, tp = _trimmed(af, airspeed_mps, altitude_m)
    _frozen(fdm)
    thr0 = float(fdm["fcs/throttle-cmd-norm"])
    n = int(round(seconds / DT_S))
    for _ in range(100):
        fdm.run()
    t0 = fdm["propulsion/engine/thrust-lbs"] * LBF
    up = min(thr0 + step, 1.0) if thr0 + step <= 1.0 else thr0 - step
    fdm["fcs/throttle-cmd-norm"] = up
    thrust = np.empty(n)
    for i in range(n):
        fdm.run()
        thrust[i] = fdm["propulsion/engine/thrust-lbs"] * LBF
    d = thrust[-1] - t0
    if not abs(d) > 1e-6:
        raise AirframeError(f"{af.name}: the thrust does not answer the throttle at {airspeed_mps:g} m/s")
    t63 = (int(np.argmax((thrust - t0) / d >= 1.0 - math.exp(-1.0))) + 1) * DT_S
    fdm["fcs/throttle-cmd-norm"] = 1.0
    for _ in range(n):
        fdm.run()
    full = fdm["propulsion/engine/thrust-lbs"] * LBF
    return {"thrust_per_throttle_N": float(d / (up - thr0)), "t63_s": float(t63), "trim_thrust_N": float(t0),
            "trim_throttle": thr0, "full_thrust_N": float(full)}


def _step_response(af, airspeed_mps, prop, rate_prop, amount, seconds, altitude_m):
    fdm, _tp = _trimmed(af, airspeed_mps, altitude_m)
    fdm[prop] = amount
    n = int(round(seconds / DT_S))
    out = np.empty((n, 3))
    for i in range(n):
        fdm.run()
        out[i] = fdm[rate_prop], fdm["accelerations/Nz"], fdm["aero/alpha-rad"]
    return out


def roll_mode(af, airspeed_mps: float, aileron: float = 0.1, seconds: float = 1.5,
              altitude_m: float = ALTITUDE_M) -> dict:
    """An aileron step of ``aileron`` (norm) from trim: ``tau_s`` the roll-rate response's time to 63 %
    of its peak over the first ``seconds``, ``p_per_aileron`` that peak rate per unit aileron (rad/s)."""
    r = _step_response(af, airspeed_mps, "fcs/aileron-cmd-norm", "velocities/p-rad_sec", aileron, seconds, altitude_m)
    p = r[:, 0]
    k = int(np.argmax(np.abs(p)))
    peak = p[k]
    if not abs(peak) > 1e-4:
        raise AirframeError(f"{af.name}: the aileron does not roll it at {airspeed_mps:g} m/s")
    tau = (int(np.argmax(p / peak >= 1.0 - math.exp(-1.0))) + 1) * DT_S
    return {"tau_s": float(tau), "p_per_aileron": float(peak / aileron)}


def _second_order_step(t, k, wn, zeta):
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    return k * (1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * t)))


def short_period(af, airspeed_mps: float, elevator: float = -0.05, seconds: float = 1.5,
                 altitude_m: float = ALTITUDE_M) -> dict:
    """An elevator step of ``elevator`` (norm; negative: trailing edge up, nose up) from trim.

    The angle of attack over the first ``seconds`` (the short period; the phugoid is much slower;
    alpha's response to the elevator has no numerator zero, the pitch rate's has) is fitted with a
    second-order step response ``k (1 - e^{-zeta wn t} (cos wd t + zeta / sqrt(1 - zeta^2)
    sin wd t))`` (least squares, ``0.05 <= zeta <= 0.99``): ``omega_n_radps``, ``zeta``, the fit's
    RMS residual over the peak (``fit_residual``). ``n_per_elevator``: the load factor's change, over
    the last third of the window, per unit elevator.
    """
    from scipy.optimize import curve_fit

    r = _step_response(af, airspeed_mps, "fcs/elevator-cmd-norm", "velocities/q-rad_sec", elevator, seconds, altitude_m)
    nz = r[:, 1]
    fdm0, tp0 = _trimmed(af, airspeed_mps, altitude_m)
    q = r[:, 2] - math.radians(tp0["alpha_deg"])  # the alpha response (named q below: the fitted signal)
    t = (np.arange(len(q)) + 1) * DT_S
    peak = q[int(np.argmax(np.abs(q)))]
    if not abs(peak) > 1e-5:
        raise AirframeError(f"{af.name}: the elevator does not pitch it at {airspeed_mps:g} m/s")
    t_p = (int(np.argmax(np.abs(q))) + 1) * DT_S
    try:
        (k, wn, zeta), _ = curve_fit(_second_order_step, t, q, p0=(q[-1] or peak, math.pi / t_p, 0.5),
                                     bounds=([-np.inf, 0.1, 0.05], [np.inf, 200.0, 0.99]), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise AirframeError(f"{af.name}: no short-period fit at {airspeed_mps:g} m/s: {exc}") from None
    resid = float(np.sqrt(np.mean((q - _second_order_step(t, k, wn, zeta)) ** 2)) / abs(peak))
    dn = float(np.mean(nz[2 * len(nz) // 3:]) - 1.0)
    return {"omega_n_radps": float(wn), "zeta": float(zeta), "fit_residual": resid,
            "n_per_elevator": float(dn / elevator)}


def yaw_mode(af, airspeed_mps: float, rudder: float = 0.05, seconds: float = 1.0,
             altitude_m: float = ALTITUDE_M) -> dict:
    """A rudder step of ``rudder`` (norm) from trim: ``r_per_rudder`` (rad/s) and ``beta_per_rudder``
    (rad), each the response's mean over the last half of ``seconds``, per unit rudder."""
    fdm, _tp = _trimmed(af, airspeed_mps, altitude_m)
    fdm["fcs/rudder-cmd-norm"] = rudder
    n = int(round(seconds / DT_S))
    out = np.empty((n, 2))
    for i in range(n):
        fdm.run()
        out[i] = fdm["velocities/r-rad_sec"], fdm["aero/beta-rad"]
    r, beta = out[n // 2:].mean(axis=0)
    if not (abs(r) > 1e-5 or abs(beta) > 1e-5):
        raise AirframeError(f"{af.name}: the rudder does not yaw it at {airspeed_mps:g} m/s")
    return {"r_per_rudder": float(r / rudder), "beta_per_rudder": float(beta / rudder)}


def slip_drag(af, airspeed_mps: float, rudders=(0.1, 0.2, 0.3, 0.5), seconds: float = 1.5,
              altitude_m: float = ALTITUDE_M) -> dict:
    """Rudder steps from trim: the sideslip each one holds and the drag it adds.

    For each rudder (norm) a fresh trim, the step, and over the last third of ``seconds`` the mean
    ``|beta|`` (rad) and the wind-axis drag (JSBSim's ``forces/fwx-aero-lbs``) less the trim's (N).
    The airframe flies free (it yaws and rolls a little); the drag is the model's own function of
    sideslip and alpha, which moves little in that time. Returns ``rudder``, ``beta_rad`` and
    ``drag_N`` (lists in the order of ``rudders``) and ``trim_drag_N``.
    """
    n = int(round(seconds / DT_S))
    betas, drags, d0 = [], [], None
    for rud in rudders:
        fdm, _tp = _trimmed(af, airspeed_mps, altitude_m)
        d0 = float(fdm["forces/fwx-aero-lbs"]) * LBF
        fdm["fcs/rudder-cmd-norm"] = float(rud)
        out = np.empty((n, 2))
        for i in range(n):
            fdm.run()
            out[i] = abs(fdm["aero/beta-rad"]), fdm["forces/fwx-aero-lbs"] * LBF
        b, d = out[2 * n // 3:].mean(axis=0)
        betas.append(float(b))
        drags.append(float(d) - d0)
    return {"rudder": [float(r) for r in rudders], "beta_rad": betas, "drag_N": drags, "trim_drag_N": d0}


def stall(af, airspeed_mps: float, rate_per_s: float = -0.25, seconds: float = 6.0,
          altitude_m: float = ALTITUDE_M) -> dict:
    """A slow pull from trim (the elevator ramped nose-up at ``rate_per_s`` norm per second) until the lift
    coefficient stops rising: ``alpha_clmax_rad`` and ``cl_max`` at the lift's peak (``CL = n_z m g /
    (qbar S)``), or, when the elevator runs out first, the largest alpha reached (``elevator_limited``)."""
    fdm, _tp = _trimmed(af, airspeed_mps, altitude_m)
    mg = float(fdm["inertia/weight-lbs"]) * LBF
    s = float(fdm["metrics/Sw-sqft"]) * FT * FT
    n = int(round(seconds / DT_S))
    e0 = float(fdm["fcs/elevator-cmd-norm"])
    alpha, cl = np.empty(n), np.empty(n)
    for i in range(n):
        fdm["fcs/elevator-cmd-norm"] = max(e0 + rate_per_s * (i + 1) * DT_S, -1.0)
        fdm.run()
        qs = float(fdm["aero/qbar-psf"]) * (LBF / (FT * FT)) * s
        alpha[i] = fdm["aero/alpha-rad"]
        cl[i] = fdm["accelerations/Nz"] * mg / max(qs, 1e-6)
    k = int(np.argmax(cl))
    peaked = k < n - 1 and cl[k] > cl[-1] + 0.02
    return {"alpha_clmax_rad": float(alpha[k] if peaked else alpha.max()), "cl_max": float(cl[k]),
            "elevator_limited": not peaked}
