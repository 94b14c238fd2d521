"""The ``energy`` inner loop: total-energy speed and height control on the flight-path frame.

One implementation: the scalar kernel :func:`energy_step` (one aircraft, one FDM
step, compiled with Numba), batched by :func:`energy_autopilot` for the backend
and the fast lane, and wrapped for numpy callers by :class:`EnergyAutopilot`.
There is no second copy to keep equal.

The controlled frame is the flight-path frame, as for ``path``
(:mod:`fwformation.backends.jsbsim.autopilot`): the kinematic controller's
``omega_y, omega_z`` are the path's turn rates, its ``v`` the speed along the
path. What changes is how speed and flight path share the two controls, as
ArduPlane's and PX4's TECS share them (Lambregts' total energy control):

* **Demands.** The speed demand ``v_dem`` is the command, kept where the
  airspeed stays inside ``[va_floor, va_ceiling]`` (**airspeed protection**:
  ``va_floor`` is the airframe's minimum plus a margin); the acceleration
  demand ``vdot_dem = clip(v_bw (v_dem - V), +-vdot_max)``, ``v_bw`` the speed
  loop's design bandwidth (1/s), plus the commanded speed's own rate (``v_ff``,
  filtered: the kinematic frame changes its speed at once). The flight-path demand is the vertical part
  of the commanded turn, ``gamma_dot_dem = a_n . u / V`` (``u`` the upward
  normal of the path in its vertical plane), limited so that the path angle
  stays within the climb and descent the airframe can hold
  (``sin gamma <= climb_max(V_a) / V``, ``>= -descent_max(V_a) / V``, tables over airspeed, approached at the
  rate ``climb_k``).
* **Throttle on the total energy rate.** The specific energy rate
  ``E_dot = V_dot / g + sin gamma`` (dimensionless: the total energy's rate
  over ``m g V``) is demanded as ``vdot_dem / g + sin gamma`` (plus a lead
  ``te_climb_lead cos(gamma) gamma_dot_dem`` for the climb being commanded);
  the throttle is the level trim throttle at the present airspeed (the airframe's
  ``trims``, offset through this aircraft's own trim at the start: a wind that
  changes the airspeed around a turn changes the drag) plus ``te_ff E_dot_dem`` (``te_ff = m g / (dT/dthrottle)``,
  the throttle a unit of ``E_dot`` needs) plus PI on ``E_dot_dem - E_dot``
  (``te_kp``, ``te_ki``): with a perfect model the speed follows
  ``V_dot = v_bw (v_dem - V)``, a first-order loop of bandwidth ``v_bw``. Optionally
  (``wind_ff``, default 0) the rate of ``V_a - V`` (where the path turns through a wind the
  air accelerates at a constant ground speed) is fed forward too: it helps little in a steady
  wind and feeds the gusts in turbulence.
* **The climb through the air** (``air_ff``, default 1). The thrust works against the air, so
  the feed-forward's climb term is the climb relative to the air, ``sin gamma_a`` (the air
  velocity ``V_a (cos a cos b, sin b, sin a cos b)`` in the body axes), with the updraft
  ``V sin gamma - V_a sin gamma_a`` low-passed (0.5 s): holding a level path over the ground in
  an updraft ``w`` is a descent through the air, and the throttle comes back at once by
  ``te_ff w / V_a`` instead of after the speed error it makes. The PI still acts on the
  (ground-referenced) energy error. ``air_ff = 0`` is the inertial climb.
* **The elevator's trim scheduled with airspeed** (``elev_ff``, default 1): the level-flight
  pitch trim at the present airspeed (the airframe's ``trims``) less the one at the aircraft's
  start, fed forward to the elevator, so the load-factor integrator does not have to follow a
  speed change (the slots on the outside of an S-turn change speed all the time).
* **Pitch (normal acceleration) on the energy distribution.** The path rate
  demand gets ``-dist_k w_s (vdot_dem - V_dot) / g``: with the speed weight
  ``w_s = w_speed`` (0: the path has priority, as the formation wants) in normal
  flight, ``w_s = 2`` (**airspeed priority**) below ``va_floor``, and ``w_s = w_conflict``
  (default 1: speed and height share the deficit, TECS's balanced weighting) when the
  throttle is saturated in the direction the energy error asks for, for more than about a
  second. In a deficit (the throttle held at full) the weight rises from ``w_conflict`` towards
  2 with the fraction of the speed margin spent, ``(va_dem - V_a) / (va_dem - va_floor)`` times
  ``w_edge`` (default 1: linear, reaching the protection's 2 at the floor, so the weight is
  continuous there): a speed given up integrates into along-track error and, below the
  best-climb speed, costs climb, so the further the airspeed has gone the more of what is left
  of the deficit goes into height. In an excess (held at idle) it stays ``w_conflict``: a faster
  airframe sinks faster at idle (the idle descent rises with airspeed), the excess limits itself.
  Below ``va_floor`` the path rate is
  also capped at ``us_k (V_a - va_floor) / V`` (a push, never a pull).
* **A power reserve for the parents** (``power_reserve``, ``parent_priority`` and
  ``climb_reserve``, each default 0; formation practice: the lead flies at reduced power so that its
  wingmen have some left). An aircraft's share ``s`` is its height in the DAG over the DAG's height
  (:func:`reserve_shares`: 1 the root, 0 a leaf), in its ``lims`` row as ``dag_share``. The
  throttle stays within ``[r t, 1 - r (1 - t)]`` with ``r = s power_reserve`` and ``t`` the level
  trim throttle at the present airspeed (all of it below ``va_floor``); in a saturation the speed
  weight moves from ``w_conflict`` towards 2 by ``s parent_priority`` before the ``w_edge`` rise;
  the climb and descent limits are ``1 - s climb_reserve`` of the tables'. Measured on the
  benchmark (docs/flight_control.md): a small reserve (5 %) lowers the moderate-turbulence errors
  a little on the tuning seeds and not on the held-out one, and ends two of three severe-turbulence
  weather runs in a fault; larger ones and the other two raise the errors (a parent at reduced power
  moves more with the gusts, and an agent between the root and the leaves is a follower too: its
  reserve is its own slot error). So all three are off by default.
* **Bank limit.** Where the bank the turn needs is beyond the limit, the load
  factor is only what holds the path's vertical demand at the limiting bank
  (a turn that cannot be had is not turned into a climb).
* **Alpha limiter.** The load-factor command is held within
  ``n_z + alpha_kp (alpha_max - alpha)`` and ``n_z + alpha_kp (alpha_min - alpha)``:
  at the limit the load-factor loop's integrator settles at ``alpha = alpha_max``.
* **Lateral**: as ``path`` (bank onto the required specific force, PI roll
  rate, sideslip and yaw damping), with the rate of the commanded bank fed
  forward (``bank_ff``): the bank follows a turning command without the lag
  of the proportional bank law.
* **Anti-windup on every integrator**: roll rate, load factor and energy
  integrators do not grow while their output is saturated in the direction
  that would make it worse; the normal-acceleration integrator is frozen while
  the load factor, the alpha limiter, the path-angle limit or the bank limit
  clip the command, and clamped to ``acc_i_max``.
* **Gains scheduled with dynamic pressure** ``qbar = rho(h) V_a^2 / 2`` (ISA
  density): ``s_q = qbar_ref / qbar`` (clamped to ``[sched_lo, sched_hi]``)
  multiplies the gains that turn a moment into a deflection (load factor,
  sideslip), ``s_v = sqrt(s_q)`` (about ``V_ref / V_a``) the rate gains (roll
  rate, pitch and yaw damping); the integrators integrate the scheduled error,
  so a change of speed does not step a surface.

Array layouts (M aircraft): ``raw`` and ``cols`` as the backend's read-out
(:mod:`fwformation.backends.jsbsim.kernels`); ``gains`` (M, len(GAINS)),
``lims`` (M, len(LIMITS)), ``trims`` (M, 4) roll, pitch, yaw trims and the trim
throttle, ``integ`` (M, N_INTEG): see :data:`INTEG`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.constants import FT_M, GRAVITY_MPS2
from fwformation.geometry.kernels import euler_R

__all__ = ["GAINS", "LIMITS", "INTEG", "DEFAULTS", "energy_step", "energy_autopilot", "EnergyAutopilot",
           "energy_gains", "energy_limits", "isa_density", "lift_bank", "reserve_shares"]

FT = FT_M

#: the gains, in the order of a ``gains`` row (units in the module docstring and docs/flight_control.md)
GAINS = ("bank_kp", "bank_ff", "p_kp", "p_ki", "p_max", "beta_kp", "r_kd",
         "n_kp", "n_ki", "q_kd", "acc_ki", "acc_i_max", "alpha_kp",
         "v_bw", "vdot_max", "te_ff", "te_kp", "te_ki", "te_climb_lead", "w_speed", "dist_k", "climb_k", "us_k",
         "qbar_ref", "sched_lo", "sched_hi", "v_ff", "wind_ff", "air_ff", "elev_ff", "w_conflict", "w_edge",
         "power_reserve", "parent_priority", "climb_reserve", "slip_max", "slip_span")
#: the limits, in the order of a ``lims`` row: rad, g, rad, rad, m/s, m/s, then the climb, descent, trim-throttle
#: and trim-elevator tables over airspeed (m/s; m/s, m/s, throttle, elevator norm) and the offsets of the last two
LIMITS = ("max_bank", "max_n", "alpha_max", "alpha_min", "va_floor", "va_ceiling",
          "climb_v0", "climb_v1", "climb_v2", "climb_v3", "climb_r0", "climb_r1", "climb_r2", "climb_r3",
          "descent_v0", "descent_v1", "descent_v2", "descent_v3", "descent_r0", "descent_r1", "descent_r2", "descent_r3",
          "thr_v0", "thr_v1", "thr_v2", "thr_v3", "thr_t0", "thr_t1", "thr_t2", "thr_t3", "thr_offset",
          "pt_v0", "pt_v1", "pt_v2", "pt_v3", "pt_t0", "pt_t1", "pt_t2", "pt_t3", "pt_offset", "dag_share")
#: points of the climb and descent tables a ``lims`` row carries (airspeeds, then rates)
N_TABLE = 4
#: the integrator and filter states, in the order of an ``integ`` row
INTEG = ("i_p", "i_n", "i_E", "i_acc_n", "i_acc_e", "i_acc_d", "bank_prev", "bank_rate", "started", "v_cmd_prev",
         "v_cmd_rate", "thr_saturated", "air_minus_ground", "air_minus_ground_rate", "updraft")
N_INTEG = len(INTEG)

#: gains an airframe's ``energy:`` section may leave out (the rest it must give)
DEFAULTS = {"bank_ff": 1.0, "te_climb_lead": 0.0, "w_speed": 0.0, "dist_k": 0.15, "climb_k": 2.0, "us_k": 1.0,
            "vdot_max": 3.0, "alpha_kp": 5.0, "sched_lo": 0.25, "sched_hi": 4.0, "acc_ki": 0.2, "acc_i_max": 2.0,
            "v_ff": 1.0, "wind_ff": 0.0, "air_ff": 1.0, "elev_ff": 1.0, "w_conflict": 1.0, "w_edge": 1.0,
            "power_reserve": 0.0, "parent_priority": 0.0, "climb_reserve": 0.0, "slip_max": 0.0, "slip_span": 0.3}
#: shared with the ``path`` loop's ``autopilot:`` section when ``energy:`` does not give them
FROM_PATH = ("bank_kp", "p_kp", "p_ki", "p_max", "beta_kp", "r_kd", "n_kp", "n_ki", "q_kd", "acc_ki", "acc_i_max")

_RHO0 = 1.225  # kg/m^3, ISA sea level
_BANK_RATE_TAU_S = 0.1  # low-pass of the commanded bank's rate
_SPEED_RATE_TAU_S = 0.2  # low-pass of the commanded speed's rate
_SATURATED_TAU_S = 1.0  # low-pass of the throttle's saturation: a conflict is a saturation that persists
_WIND_RATE_TAU_S = 3.0  # low-pass of the rate of (airspeed - ground speed): the mean wind's, not the gusts'
_UPDRAFT_TAU_S = 0.5  # low-pass of the vertical wind the throttle's feed-forward takes off the climb


@njit(cache=True, error_model="numpy")
def isa_density(h_m):
    """ISA troposphere density (kg/m^3) at altitude ``h_m`` (m), held below 0 and above 5 km.

    ``rho0 (1 - 2.25577e-5 h)^4.25588`` to its cubic term (the binomial series): within 0.1 %
    below 3 km, 1 % at 5 km; a power costs a logarithm and an exponential per aircraft and step,
    and the gain schedule needs a percent."""
    x = 2.25577e-5 * min(max(h_m, 0.0), 5000.0)
    n = 4.25588
    return _RHO0 * (1.0 - x * (n - x * (n * (n - 1.0) / 2.0 - x * n * (n - 1.0) * (n - 2.0) / 6.0)))


@njit(cache=True, error_model="numpy")
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True, error_model="numpy")
def _table(lm, j, c, v):
    """Piecewise-linear interpolation in the 4-point table at ``lm[j, c:c + 8]`` (speeds, then values), held at its ends."""
    if v <= lm[j, c]:
        return lm[j, c + N_TABLE]
    for k in range(1, N_TABLE):
        v0, v1 = lm[j, c + k - 1], lm[j, c + k]
        if v <= v1:
            w = (v - v0) / (v1 - v0) if v1 > v0 else 1.0
            return lm[j, c + N_TABLE + k - 1] + w * (lm[j, c + N_TABLE + k] - lm[j, c + N_TABLE + k - 1])
    return lm[j, c + 2 * N_TABLE - 1]


@njit(cache=True, error_model="numpy")
def _pi_scaled(err, integ, kp, ki, s, dt, lo, hi, ff):
    """PI with the scheduled error ``s err`` and clamping anti-windup: (output, integrator, saturated)."""
    u_free = ff + kp * s * err + ki * integ
    u = _clip(u_free, lo, hi)
    grow = (u_free > hi and err > 0) or (u_free < lo and err < 0)
    if not grow:
        integ = integ + s * err * dt
    return u, integ, u != u_free


@njit(cache=True, error_model="numpy")
def lift_bank(a0, a1, a2, x0, x1, x2, bz0, bz1, bz2):
    """The specific force the lift must give for a normal acceleration, and the bank that turns the lift onto it.

    The flight-path-frame step both path-frame loops (``path``: :mod:`fwformation.backends.jsbsim.kernels`,
    and ``energy``) share: one source.

    Parameters
    ----------
    a0, a1, a2 : float
        The demanded acceleration normal to the path, NED, m/s^2.
    x0, x1, x2 : float
        The path's unit tangent (the flight-path frame's x), NED.
    bz0, bz1, bz2 : float
        The body z axis (down through the floor), NED.

    Returns
    -------
    fn0, fn1, fn2 : float
        The specific force normal to the path the lift must give: ``a_n - (g - (g . x) x)``, NED, m/s^2.
    l0, l1, l2 : float
        The present lift direction: ``-z_b`` less its part along ``x``, normalised.
    fnn : float
        ``|f_n|``, m/s^2.
    d_bank : float
        The rotation about ``x`` that takes the lift direction onto ``f_n`` (rad, + right wing down);
        0 where ``|f_n| <= 1e-6``.
    """
    g0 = GRAVITY_MPS2
    gx = g0 * x2  # grav . x with grav = (0, 0, g)
    fn0 = a0 - (0.0 - gx * x0)
    fn1 = a1 - (0.0 - gx * x1)
    fn2 = a2 - (g0 - gx * x2)
    zd = bz0 * x0 + bz1 * x1 + bz2 * x2
    l0, l1, l2 = -(bz0 - zd * x0), -(bz1 - zd * x1), -(bz2 - zd * x2)
    ln = max(math.sqrt(l0 * l0 + l1 * l1 + l2 * l2), 1e-9)
    l0, l1, l2 = l0 / ln, l1 / ln, l2 / ln
    fnn = math.sqrt(fn0 * fn0 + fn1 * fn1 + fn2 * fn2)
    fden = max(fnn, 1e-9)
    f0, f1, f2 = fn0 / fden, fn1 / fden, fn2 / fden
    c0, c1, c2 = l1 * f2 - l2 * f1, l2 * f0 - l0 * f2, l0 * f1 - l1 * f0
    d_bank = math.atan2(x0 * c0 + x1 * c1 + x2 * c2, l0 * f0 + l1 * f1 + l2 * f2)
    if not fnn > 1e-6:
        d_bank = 0.0
    return fn0, fn1, fn2, l0, l1, l2, fnn, d_bank


@njit(cache=True, inline="always", error_model="numpy")  # inlined: no call, no array arguments passed
def energy_step(g, lm, tr, st, j, vx, vy, vz, va, h_m, ph, th, ps, p, q, r, alpha, beta, nz,
                ax, ay, az, R, wy, wz, v_cmd, dt, out):
    """One FDM step of the energy loop for one aircraft.

    Parameters
    ----------
    g, lm, tr : arrays, shapes (M, len(GAINS)), (M, len(LIMITS)), (M, 4)
        Gains, limits and trims (roll, pitch, yaw norm, trim throttle) of the M aircraft.
    st : array, shape (M, N_INTEG)
        Their integrators and filters (row ``j`` updated in place).
    j : int
        The aircraft: row ``j`` of the arrays (whole arrays and an index, not row views: a view costs
        a reference count in and out, a third of the step).
    vx, vy, vz : float
        Inertial velocity, NED, m/s.
    va, h_m : float
        True airspeed (m/s) and altitude above sea level (m).
    ph, th, ps, p, q, r, alpha, beta, nz : float
        Euler angles (rad), body rates (rad/s), alpha and beta (rad), load factor along body -z.
    ax, ay, az : float
        The filtered inertial acceleration, NED, m/s^2.
    R : array, shape (M, 3, 3)
        The flight-path frames (columns x along the velocity, y, z in NED).
    wy, wz, v_cmd : float
        The commanded path turn rates (rad/s) and speed (m/s).
    dt : float
        The FDM step, s.
    out : array, shape (>= 8,)
        Written: aileron, elevator, rudder, throttle commands, then the bank command (rad), the
        load-factor command, the speed demand (m/s) and 1.0 where the airspeed protection or
        priority acted (else 0.0).
    """
    g0 = GRAVITY_MPS2
    bank_kp, bank_ff, p_kp, p_ki, p_max, beta_kp, r_kd = g[j, 0], g[j, 1], g[j, 2], g[j, 3], g[j, 4], g[j, 5], g[j, 6]
    n_kp, n_ki, q_kd, acc_ki, acc_i_max, alpha_kp = g[j, 7], g[j, 8], g[j, 9], g[j, 10], g[j, 11], g[j, 12]
    v_bw, vdot_max, te_ff, te_kp, te_ki, te_lead, w_speed, dist_k, climb_k, us_k = (
        g[j, 13], g[j, 14], g[j, 15], g[j, 16], g[j, 17], g[j, 18], g[j, 19], g[j, 20], g[j, 21], g[j, 22])
    qbar_ref, sched_lo, sched_hi, v_ff, wind_ff, air_ff, elev_ff, w_conflict, w_edge = (
        g[j, 23], g[j, 24], g[j, 25], g[j, 26], g[j, 27], g[j, 28], g[j, 29], g[j, 30], g[j, 31])
    # this aircraft's place in the formation: its height in the DAG over the DAG's (1 the root, 0 a leaf;
    # EnergyAutopilot.set_reserve_share), and what the airframe gives a parent for its followers
    share = lm[j, 8 + 8 * N_TABLE]
    reserve, parent_priority, climb_reserve = g[j, 32] * share, g[j, 33] * share, g[j, 34] * share
    max_bank, max_n, alpha_max, alpha_min, va_floor, va_ceiling = (
        lm[j, 0], lm[j, 1], lm[j, 2], lm[j, 3], lm[j, 4], lm[j, 5])
    V = math.sqrt(vx * vx + vy * vy + vz * vz)
    Vd = max(V, 1.0)
    # --- gain schedule on the dynamic pressure
    qbar = 0.5 * isa_density(h_m) * va * va
    s_q = _clip(qbar_ref / max(qbar, 1e-3), sched_lo, sched_hi)
    s_v = math.sqrt(s_q)
    # --- body axes in NED (columns of Rz Ry Rx)
    bx0, by0, bz0, bx1, by1, bz1, bx2, by2, bz2 = euler_R(ph, th, ps)
    x0, x1, x2 = R[j, 0, 0], R[j, 1, 0], R[j, 2, 0]
    y0, y1, y2 = R[j, 0, 1], R[j, 1, 1], R[j, 2, 1]
    z0, z1, z2 = R[j, 0, 2], R[j, 1, 2], R[j, 2, 2]
    # --- the commanded normal acceleration and its vertical part
    an0 = V * (wz * y0 - wy * z0)
    an1 = V * (wz * y1 - wy * z1)
    an2 = V * (wz * y2 - wy * z2)
    sin_g = _clip(-x2, -1.0, 1.0)
    cos_g = math.sqrt(max(1.0 - sin_g * sin_g, 0.0))
    # upward normal of the path in its vertical plane: up - (up . x) x, up = (0, 0, -1)
    u0, u1, u2 = -sin_g * x0, -sin_g * x1, -1.0 - sin_g * x2
    un = max(math.sqrt(u0 * u0 + u1 * u1 + u2 * u2), 1e-9)
    u0, u1, u2 = u0 / un, u1 / un, u2 / un
    gdot_dem = (an0 * u0 + an1 * u1 + an2 * u2) / Vd
    # --- speed demand with the airspeed protection
    va_dem = _clip(va + (v_cmd - V), va_floor, va_ceiling)
    v_dem = V + (va_dem - va)
    protect = va_dem != va + (v_cmd - V)
    # the commanded speed's own rate, fed forward (the kinematic frame changes its speed at once)
    if st[j, 8] == 0.0:
        st[j, 9], st[j, 10] = v_cmd, 0.0
    st[j, 10] += (dt / (_SPEED_RATE_TAU_S + dt)) * (_clip((v_cmd - st[j, 9]) / dt, -vdot_max, vdot_max) - st[j, 10])
    st[j, 9] = v_cmd
    vdot_ff = 0.0 if protect else v_ff * st[j, 10]
    vdot_dem = _clip(v_bw * (v_dem - V) + vdot_ff, -vdot_max, vdot_max)
    vdot = ax * x0 + ay * x1 + az * x2
    # --- path-angle limits: the climb and descent the airframe can hold at this speed (approached at
    # climb_k; the angle's error taken as the error of its sine over its cosine, first order)
    cg = max(cos_g, 0.1)
    climb_max = _table(lm, j, 6, va) * (1.0 - climb_reserve)
    descent_max = _table(lm, j, 6 + 2 * N_TABLE, va) * (1.0 - climb_reserve)
    g_hi = climb_k * (min(climb_max / Vd, 1.0) - sin_g) / cg
    g_lo = climb_k * (-min(descent_max / Vd, 1.0) - sin_g) / cg
    gdot = _clip(gdot_dem, g_lo, g_hi)
    path_limited = gdot != gdot_dem
    # --- throttle on the total energy rate. The thrust works against the air: where the path turns through
    # a wind the airspeed changes at a constant ground speed, and that acceleration relative to the air
    # (the rate of va - V, filtered to the mean wind's) is fed forward
    if st[j, 8] == 0.0:
        st[j, 12], st[j, 13] = va - V, 0.0
    st[j, 13] += (dt / (_WIND_RATE_TAU_S + dt)) * (((va - V) - st[j, 12]) / dt - st[j, 13])
    st[j, 12] = va - V
    e_dem = vdot_dem / g0 + sin_g + te_lead * cos_g * gdot
    e_err = e_dem - (vdot / g0 + sin_g)
    # the thrust climbs through the air: its feed-forward takes the climb relative to the air (``air_ff`` 1), the
    # inertial climb V sin(gamma) less the updraft (V sin gamma - V_a sin gamma_a, filtered), gamma_a from the air
    # velocity V_a (cos a cos b, sin b, sin a cos b) in the body axes
    ca, cb = math.cos(alpha), math.cos(beta)
    sin_ga = _clip(-(bx2 * ca * cb + by2 * math.sin(beta) + bz2 * math.sin(alpha) * cb), -1.0, 1.0)
    w_up = V * sin_g - va * sin_ga
    if st[j, 8] == 0.0:
        st[j, 14] = w_up
    st[j, 14] += (dt / (_UPDRAFT_TAU_S + dt)) * (w_up - st[j, 14])
    e_ff = e_dem + air_ff * ((V * sin_g - st[j, 14]) / max(va, 1.0) - sin_g)
    # the level trim throttle at this airspeed (the airframe's trims; offset to this aircraft's own trim at the start)
    thr_trim = _table(lm, j, 6 + 4 * N_TABLE, va) + lm[j, 6 + 6 * N_TABLE]
    thr_free = thr_trim + te_ff * (e_ff + wind_ff * st[j, 13] / g0) + te_kp * e_err + te_ki * st[j, 2]
    # the power reserve: an aircraft its followers fly on keeps the fraction ``reserve`` of its excess power (trim
    # to full throttle) and of its deficit (trim to idle) for them; below the protection floor it has it all
    under = va < va_floor
    if under:
        reserve = 0.0
    tt = _clip(thr_trim, 0.0, 1.0)
    thr_hi = 1.0 - reserve * (1.0 - tt)
    thr_lo = reserve * tt
    thr = _clip(thr_free, thr_lo, thr_hi)
    # the drag of a sideslip below idle (``slip_max`` > 0): the throttle's range continued by ``slip_span`` of
    # commanded sideslip, as a forward slip loses height without gaining speed (an airbrake on a negative throttle)
    slip_max, slip_span = g[j, 35], max(g[j, 36], 1e-3)
    lo_ext = thr_lo - (slip_span if (slip_max > 0.0 and not under) else 0.0)
    slip = slip_max * _clip((thr_lo - thr_free) / slip_span, 0.0, 1.0) if lo_ext < thr_lo else 0.0
    thr_sat = (thr_free > thr_hi and e_err > 0) or (thr_free < lo_ext and e_err < 0)
    if not thr_sat:
        st[j, 2] += e_err * dt
    # --- pitch on the energy distribution; airspeed priority on a conflict: below the floor, or while the
    # throttle stays saturated the way the energy error asks (a gust's moment of saturation is no conflict)
    # signed: +1 held at full throttle (an energy deficit), -1 held at idle (an excess)
    sat_dir = (1.0 if thr_free > thr_hi else -1.0) if thr_sat else 0.0
    st[j, 11] += (dt / (_SATURATED_TAU_S + dt)) * (sat_dir - st[j, 11])
    # in a deficit (throttle held at full) the speed weight rises from w_conflict towards 2 with the fraction of the
    # speed margin spent, of the way from the demanded airspeed down to the floor (``w_edge``); in an excess (held
    # at idle) it stays w_conflict: a faster airframe sinks faster at idle, the excess limits itself
    w_c = w_conflict + (2.0 - w_conflict) * parent_priority
    if st[j, 11] > 0.0:
        spent = _clip((va_dem - va) / max(va_dem - va_floor, 0.5), 0.0, 1.0)
        w_c = w_c + (2.0 - w_c) * min(w_edge * spent, 1.0)
    w_s = 2.0 if under else w_speed + (w_c - w_speed) * _clip((abs(st[j, 11]) - 0.3) / 0.4, 0.0, 1.0)
    gdot = gdot - dist_k * w_s * (vdot_dem - vdot) / g0
    if under:
        gdot = min(gdot, us_k * (va - va_floor) / Vd)
    d_up = Vd * (gdot - gdot_dem)  # the change of the vertical normal acceleration, m/s^2
    an0, an1, an2 = an0 + d_up * u0, an1 + d_up * u1, an2 + d_up * u2
    # --- specific force the lift must give, with the normal-acceleration integral
    i0, i1, i2 = st[j, 3], st[j, 4], st[j, 5]
    fa0, fa1, fa2 = an0 + i0, an1 + i1, an2 + i2
    fn0, fn1, fn2, l0, l1, l2, fnn, d_bank = lift_bank(fa0, fa1, fa2, x0, x1, x2, bz0, bz1, bz2)
    phi = math.atan2(by2, bz2)
    phi_free = phi + d_bank
    phi_cmd = _clip(phi_free, -max_bank, max_bank)
    bank_limited = phi_cmd != phi_free
    # --- the commanded bank's own rate (bank of f_n about the velocity, from the vertical), fed forward
    r0, r1, r2 = x1 * u2 - x2 * u1, x2 * u0 - x0 * u2, x0 * u1 - x1 * u0  # x cross u: right, horizontal
    bank_fn = math.atan2(fn0 * r0 + fn1 * r1 + fn2 * r2, fn0 * u0 + fn1 * u1 + fn2 * u2)
    if st[j, 8] == 0.0:
        st[j, 6], st[j, 7], st[j, 8] = bank_fn, 0.0, 1.0
    dbank = bank_fn - st[j, 6]
    if dbank > math.pi:
        dbank -= 2.0 * math.pi
    elif dbank < -math.pi:
        dbank += 2.0 * math.pi
    st[j, 6] = bank_fn
    k_f = dt / (_BANK_RATE_TAU_S + dt)
    st[j, 7] += k_f * (_clip(dbank / dt, -p_max, p_max) - st[j, 7])
    rate_ff = bank_ff * st[j, 7]
    if (phi_cmd >= max_bank and rate_ff > 0) or (phi_cmd <= -max_bank and rate_ff < 0) or not fnn > 1e-6:
        rate_ff = 0.0
    p_cmd = _clip(bank_kp * (phi_cmd - phi) + rate_ff, -p_max, p_max)
    w0, w1, w2 = (x1 * fa2 - x2 * fa1) / Vd, (x2 * fa0 - x0 * fa2) / Vd, (x0 * fa1 - x1 * fa0) / Vd
    p_ff = w0 * bx0 + w1 * bx1 + w2 * bx2
    q_ref = w0 * by0 + w1 * by1 + w2 * by2
    r_ref = w0 * bz0 + w1 * bz1 + w2 * bz2
    ail, st[j, 0], _s = _pi_scaled(p_cmd + p_ff - p, st[j, 0], p_kp, p_ki, s_v, dt, -1.0 - tr[j, 0], 1.0 - tr[j, 0], 0.0)
    # --- load factor with the alpha limiter
    n_free = (fn0 * l0 + fn1 * l1 + fn2 * l2) / g0
    if bank_limited:  # the turn cannot be had: pull only what holds the path's vertical demand at this bank
        lu = l0 * u0 + l1 * u1 + l2 * u2
        if lu > 0.3:
            n_free = min(n_free, (fn0 * u0 + fn1 * u1 + fn2 * u2) / (g0 * lu))
    n_cmd = _clip(n_free, 0.0, max_n)
    n_cmd = _clip(n_cmd, nz + alpha_kp * (alpha_min - alpha), nz + alpha_kp * (alpha_max - alpha))
    n_limited = n_cmd != n_free
    n_err = n_cmd - nz
    # + elevator is nose down: the PI acts on -n_err
    # the level trim elevator at this airspeed less the start's (the airframe's trims), fed forward (``elev_ff``)
    ele_ff = elev_ff * (_table(lm, j, 7 + 6 * N_TABLE, va) + lm[j, 7 + 8 * N_TABLE])
    ele, st[j, 1], _s = _pi_scaled(-n_err, st[j, 1], n_kp, n_ki, s_q, dt, -1.0 - tr[j, 1], 1.0 - tr[j, 1],
                                q_kd * s_v * (q - q_ref) + ele_ff)
    rud = _clip(-beta_kp * s_q * (beta - slip) + r_kd * s_v * (r - r_ref), -1.0 - tr[j, 2], 1.0 - tr[j, 2])
    # --- the normal-acceleration integral: what the loops leave (frozen while a limit clips the command)
    if not (n_limited or bank_limited or path_limited or under):
        ad = vdot
        am0, am1, am2 = ax - ad * x0, ay - ad * x1, az - ad * x2
        i0 += acc_ki * (an0 - am0) * dt
        i1 += acc_ki * (an1 - am1) * dt
        i2 += acc_ki * (an2 - am2) * dt
        idx = i0 * x0 + i1 * x1 + i2 * x2
        i0, i1, i2 = i0 - idx * x0, i1 - idx * x1, i2 - idx * x2
        st[j, 3] = _clip(i0, -acc_i_max, acc_i_max)
        st[j, 4] = _clip(i1, -acc_i_max, acc_i_max)
        st[j, 5] = _clip(i2, -acc_i_max, acc_i_max)
    out[0], out[1], out[2], out[3] = ail, ele, rud, thr
    out[4], out[5], out[6] = phi_cmd, n_cmd, v_dem
    out[7] = 1.0 if (protect or under or w_s > w_speed) else 0.0


@njit(cache=True, error_model="numpy")
def energy_autopilot(raw, c_v, c_h, c_euler, c_pqr, c_vt, c_alpha, c_beta, c_nz, a_est, R_path, cmd,
                     gains, lims, trims, integ, dt, surf):
    """:func:`energy_step` for every aircraft of the backend's read-out ``raw``; writes ``surf`` (M, 4) and ``integ``."""
    out = np.empty(8)
    for j in range(raw.shape[0]):
        energy_step(gains, lims, trims, integ, j,
                    raw[j, c_v] * FT, raw[j, c_v + 1] * FT, raw[j, c_v + 2] * FT, raw[j, c_vt] * FT, raw[j, c_h] * FT,
                    raw[j, c_euler], raw[j, c_euler + 1], raw[j, c_euler + 2],
                    raw[j, c_pqr], raw[j, c_pqr + 1], raw[j, c_pqr + 2],
                    raw[j, c_alpha], raw[j, c_beta], raw[j, c_nz],
                    a_est[j, 0], a_est[j, 1], a_est[j, 2], R_path, cmd[j, 1], cmd[j, 2], cmd[j, 3], dt, out)
        surf[j, 0], surf[j, 1], surf[j, 2], surf[j, 3] = out[0], out[1], out[2], out[3]


# ------------------------------------------------------------------ packing an airframe's data
def energy_gains(af_data: dict) -> dict:
    """An airframe's energy-loop gains: its ``energy:`` section, then the shared ``autopilot:`` gains, then :data:`DEFAULTS`.

    ``te_ff`` defaults to the path loop's ``thr_climb_ff`` (the same number: throttle per unit
    ``sin gamma``), ``qbar_ref`` to the dynamic pressure at sea level at ``schedule_airspeed_mps``.

    Raises
    ------
    KeyError
        A gain that is in none of them (the message names it).
    """
    en = dict(af_data.get("energy") or {})
    ap = af_data.get("autopilot") or {}
    out = {}
    for name in GAINS:
        if name in en:
            out[name] = float(en[name])
        elif name == "qbar_ref" and "schedule_airspeed_mps" in en:
            out[name] = 0.5 * _RHO0 * float(en["schedule_airspeed_mps"]) ** 2
        elif name == "te_ff" and "thr_climb_ff" in ap:
            out[name] = float(ap["thr_climb_ff"])
        elif name in FROM_PATH and name in ap:
            out[name] = float(ap[name])
        elif name in DEFAULTS:
            out[name] = float(DEFAULTS[name])
        else:
            raise KeyError(f"energy.{name}: the energy inner loop needs it (no default)")
    return out


def energy_limits(limits: dict, af_data: dict | None = None) -> dict:
    """An airframe's energy-loop limits from its ``limits:`` section (SI units, rad).

    ``va_floor`` is ``min_airspeed_mps`` (the 1 g level-flight minimum) plus the
    ``energy.airspeed_margin_mps`` (default 1 m/s), else 95 % of the envelope's
    minimum; ``va_ceiling`` the envelope's maximum; ``alpha_min`` ``alpha_min_rad``
    (default -0.1 rad); the climb and descent rates over airspeed as the check uses them
    (``climb_rate_table`` / ``descent_rate_table`` resampled at :data:`N_TABLE` speeds, else the
    constants ``max_climb_rate_mps`` / ``max_descent_rate_mps``); the level trim throttle and pitch
    trim (elevator norm) over airspeed from the airframe's ``trims`` (zeros without them; their
    offsets are set per aircraft by :class:`EnergyAutopilot`).
    """
    en = (af_data or {}).get("energy") or {}
    lo, hi = (float(x) for x in limits.get("airspeed_envelope_mps", (0.0, 1e9)))
    if "min_airspeed_mps" in limits:
        floor = float(limits["min_airspeed_mps"]) + float(en.get("airspeed_margin_mps", 1.0))
    else:
        floor = 0.95 * lo
    out = {"max_bank": float(limits["max_bank_rad"]), "max_n": float(limits["max_load_factor"]),
           "alpha_max": float(limits["alpha_max_rad"]), "alpha_min": float(limits.get("alpha_min_rad", -0.1)),
           "va_floor": floor, "va_ceiling": hi}
    for kind, scalar in (("climb", "max_climb_rate_mps"), ("descent", "max_descent_rate_mps")):
        table = limits.get(f"{kind}_rate_table")
        if table:
            t = np.asarray(table, dtype=float)
            vs = np.linspace(t[0, 0], t[-1, 0], N_TABLE)
            rs = np.interp(vs, t[:, 0], t[:, 1])
        else:
            vs = np.linspace(lo, max(hi, lo + 1.0), N_TABLE)
            rs = np.full(N_TABLE, float(limits.get(scalar, 1e9)))
        for k in range(N_TABLE):
            out[f"{kind}_v{k}"], out[f"{kind}_r{k}"] = float(vs[k]), float(rs[k])
    rows = [r for r in ((af_data or {}).get("trims") or []) if "airspeed_mps" in r and "throttle" in r]
    if len(rows) >= 2:
        t = np.array(sorted((float(r["airspeed_mps"]), float(r["throttle"])) for r in rows))
        vs = np.linspace(t[0, 0], t[-1, 0], N_TABLE)
        ts = np.interp(vs, t[:, 0], t[:, 1])
    else:  # no trims: the trim throttle of the start, at every speed
        vs, ts = np.linspace(lo, max(hi, lo + 1.0), N_TABLE), np.zeros(N_TABLE)
    for k in range(N_TABLE):
        out[f"thr_v{k}"], out[f"thr_t{k}"] = float(vs[k]), float(ts[k])
    out["thr_offset"] = 0.0  # set per aircraft from its own trim (EnergyAutopilot)
    rows = [r for r in ((af_data or {}).get("trims") or []) if "airspeed_mps" in r and "pitch_trim_norm" in r]
    if len(rows) >= 2:
        t = np.array(sorted((float(r["airspeed_mps"]), float(r["pitch_trim_norm"])) for r in rows))
        vs = np.linspace(t[0, 0], t[-1, 0], N_TABLE)
        ts = np.interp(vs, t[:, 0], t[:, 1])
    else:  # no trims: no elevator schedule
        vs, ts = np.linspace(lo, max(hi, lo + 1.0), N_TABLE), np.zeros(N_TABLE)
    for k in range(N_TABLE):
        out[f"pt_v{k}"], out[f"pt_t{k}"] = float(vs[k]), float(ts[k])
    out["pt_offset"] = 0.0  # set per aircraft from its own trim airspeed (EnergyAutopilot)
    out["dag_share"] = 0.0  # set per aircraft from its place in the DAG (EnergyAutopilot.set_reserve_share)
    return out


def reserve_shares(parents) -> np.ndarray:
    """Each agent's share of its airframe's ``power_reserve`` (and ``parent_priority``, ``climb_reserve``): its
    height in the DAG over the DAG's height.

    The height of an agent is the longest chain of followers below it (0 for an agent nobody follows,
    a leaf); the DAG's height is the largest. The root (or the agent with the longest chain below it)
    keeps the whole ``power_reserve``, a leaf none: the reserve is for the followers, and every level of
    them needs a margin above what its parents use.

    Parameters
    ----------
    parents : sequence of sequences of int
        The parents of each agent (``Dag.parents``).

    Returns
    -------
    numpy.ndarray, shape (N,)
        ``height / max(height)`` in [0, 1]; zeros for a DAG without followers.
    """
    n = len(parents)
    children = [[] for _ in range(n)]
    for k, ps in enumerate(parents):
        for p in ps:
            children[int(p)].append(k)
    height = np.zeros(n, dtype=int)
    for _ in range(n):  # relax: at most n passes over a DAG of n agents
        new = np.array([1 + max((height[c] for c in ch), default=-1) for ch in children], dtype=int)
        if np.array_equal(new, height):
            break
        height = new
    top = int(height.max()) if n else 0
    return height / top if top > 0 else np.zeros(n)


class EnergyAutopilot:
    """The energy loop batched over M aircraft for numpy callers: a thin wrapper of :func:`energy_step`.

    Parameters
    ----------
    data : list of dict
        Each aircraft's airframe data (the whole YAML mapping: ``energy:``, ``autopilot:``, ``limits:``).
    trims : dict of arrays, shape (M,)
        ``roll``, ``pitch``, ``yaw`` trims (norm) and the trim ``throttle``.
    dt_s : float
        The FDM step, s.
    """

    GAINS = GAINS

    def __init__(self, data: list, trims: dict, dt_s: float):
        self.dt = float(dt_s)
        self.m = len(data)
        gs = [energy_gains(d) for d in data]
        ls = [energy_limits(d["limits"], d) for d in data]
        self.gains = np.array([[g[n] for n in GAINS] for g in gs], dtype=float).reshape(self.m, len(GAINS))
        self.lims = np.array([[lim[n] for n in LIMITS] for lim in ls], dtype=float).reshape(self.m, len(LIMITS))
        self.trims = np.stack([np.asarray(trims[k], dtype=float) for k in ("roll", "pitch", "yaw", "throttle")],
                              axis=1).reshape(self.m, 4)
        self.integ = np.zeros((self.m, N_INTEG))
        # the trim-throttle schedule passes through this aircraft's own trim (its altitude, its weight)
        va0 = trims.get("airspeed")
        kv, kt, ko = (LIMITS.index(n) for n in ("thr_v0", "thr_t0", "thr_offset"))
        for j in range(self.m):
            if va0 is None:  # no trim airspeed given: no schedule, the trim throttle at every speed
                self.lims[j, kt:kt + N_TABLE] = 0.0
                self.lims[j, ko] = self.trims[j, 3]
                continue
            vs, ts = self.lims[j, kv:kv + N_TABLE], self.lims[j, kt:kt + N_TABLE]
            self.lims[j, ko] = self.trims[j, 3] - float(np.interp(float(va0[j]), vs, ts))
        # the elevator schedule is 0 at this aircraft's own trim airspeed (its trim is the start's)
        pv, pt, po = (LIMITS.index(n) for n in ("pt_v0", "pt_t0", "pt_offset"))
        for j in range(self.m):
            if va0 is None:
                self.lims[j, pt:pt + N_TABLE] = 0.0
                self.lims[j, po] = 0.0
            else:
                self.lims[j, po] = -float(np.interp(float(va0[j]), self.lims[j, pv:pv + N_TABLE], self.lims[j, pt:pt + N_TABLE]))

    def set_reserve_share(self, share) -> None:
        """Put each aircraft's power reserve in effect: ``power_reserve`` times its ``share`` (shape (M,), in [0, 1]).

        The share is the aircraft's place in the formation (:func:`reserve_shares`: 1 for the root, 0
        for a leaf); the throttle then stays within ``[r t, 1 - r (1 - t)]``, ``r`` the reserve and ``t`` the
        level trim throttle at the present airspeed, except below the airspeed protection's floor.
        """
        share = np.asarray(share, dtype=float).reshape(self.m)  # until set: 0, a lone aircraft has no followers
        self.lims[:, LIMITS.index("dag_share")] = np.clip(share, 0.0, 1.0)

    def update(self, meas, R_path, omega_cmd, v_cmd):
        """One step for every aircraft (see :meth:`fwformation.backends.jsbsim.autopilot.PathAutopilot.update`).

        ``meas`` is a :class:`~fwformation.backends.jsbsim.autopilot.Measurement` with
        ``altitude_m`` (sea level when it is None). Returns the
        :class:`~fwformation.backends.jsbsim.autopilot.SurfaceCommand` and a dict of diagnostics:
        the bank and load-factor commands, the speed demand and where the protection acted.
        """
        from fwformation.backends.jsbsim.autopilot import SurfaceCommand
        from fwformation.geometry.frames import R_to_euler

        m = self.m
        out = np.empty(8)
        res = np.empty((m, 8))
        v = np.asarray(meas.v_ned, dtype=float)
        a = np.asarray(meas.a_ned, dtype=float)
        h = np.zeros(m) if getattr(meas, "altitude_m", None) is None else np.asarray(meas.altitude_m, dtype=float)
        eul = R_to_euler(np.asarray(meas.R_body, dtype=float))
        R = np.ascontiguousarray(R_path, dtype=float)
        for j in range(m):
            energy_step(self.gains, self.lims, self.trims, self.integ, j, v[j, 0], v[j, 1], v[j, 2],
                        float(meas.airspeed[j]), float(h[j]), eul[j, 0], eul[j, 1], eul[j, 2],
                        meas.pqr[j, 0], meas.pqr[j, 1], meas.pqr[j, 2], float(meas.alpha[j]), float(meas.beta[j]),
                        float(meas.nz[j]), a[j, 0], a[j, 1], a[j, 2], R,
                        float(omega_cmd[j, 1]), float(omega_cmd[j, 2]), float(v_cmd[j]), self.dt, out)
            res[j] = out
        return (SurfaceCommand(res[:, 0], res[:, 1], res[:, 2], res[:, 3]),
                {"bank_cmd_rad": res[:, 4], "n_cmd": res[:, 5], "v_dem_mps": res[:, 6], "protected": res[:, 7] > 0})
