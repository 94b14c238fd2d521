"""The energy inner loop's kernel against closed forms and a linearised closed loop (issue 14, part 2).

No JSBSim here: the kernel (fwformation.backends.jsbsim.energy.energy_step) is
driven with synthetic measurements or closed around a point-mass model whose
linearisation is written out by hand and solved with scipy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fwformation.backends.jsbsim.airframe import find_airframe
from fwformation.backends.jsbsim.energy import (GAINS, INTEG, LIMITS, N_INTEG, energy_gains, energy_limits,
                                                energy_step, isa_density)

G = 9.80665
AF = find_airframe("aerosonde")
GI = {n: i for i, n in enumerate(GAINS)}
LI = {n: i for i, n in enumerate(LIMITS)}
SI = {n: i for i, n in enumerate(INTEG)}


TRIMS = np.array([0.0, -0.2, 0.0, 0.2])


def _gains(**over):
    g = energy_gains(AF.data)
    g.update(over)
    return np.array([g[n] for n in GAINS])


def _lims(schedule=False, **over):
    """The Aerosonde's limits; without ``schedule`` the trim throttle is TRIMS' at every airspeed."""
    lim = energy_limits(AF.limits, AF.data)
    if not schedule:
        lim.update({f"thr_t{k}": 0.0 for k in range(4)}, thr_offset=TRIMS[3])
    # the elevator schedule through the start's trim at 24 m/s, as EnergyAutopilot sets it
    lim["pt_offset"] = -float(np.interp(24.0, [lim[f"pt_v{k}"] for k in range(4)], [lim[f"pt_t{k}"] for k in range(4)]))
    lim.update(over)
    return np.array([lim[n] for n in LIMITS])




def _step(st, g=None, lm=None, V=24.0, va=None, h=0.0, att=None, pqr=(0.0, 0.0, 0.0), alpha=0.06,
          beta=0.0, nz=1.0, acc=(0.0, 0.0, 0.0), wy=0.0, wz=0.0, v_cmd=None, dt=0.01):
    """One kernel step, level flight heading north (path frame = NED axes, body = path + attitude;
    by default wings level, pitched by ``alpha``: level through still air)."""
    att = (0.0, alpha, 0.0) if att is None else att
    out = np.zeros(8)
    energy_step((_gains() if g is None else g)[None], (_lims() if lm is None else lm)[None], TRIMS[None],
                st.reshape(1, -1), 0, V, 0.0, 0.0, V if va is None else va, h, *att, *pqr, alpha, beta, nz, *acc,
                np.eye(3)[None], wy, wz, V if v_cmd is None else v_cmd, dt, out)
    return out


def test_isa_density():
    assert isa_density(0.0) == pytest.approx(1.225)
    assert isa_density(1000.0) == pytest.approx(1.1117, rel=1e-3)  # ISA table (the cubic series: 0.1 % below 3 km)
    assert isa_density(3000.0) == pytest.approx(0.9091, rel=1e-3)
    assert isa_density(5000.0) == pytest.approx(0.7364, rel=1e-2)


# ----------------------------------------------------------------- the speed loop, linearised
M_KG, T_PER_THR_N = 13.5, 13.5 * G / 1.5  # te_ff = m g / (dT/dthr) = 1.5, the Aerosonde's


def _closed_loop(v_bw, te_kp, te_ki, tau_s, drag_slope, dv=1.0, t_end=8.0, dt=0.002):
    """The kernel's throttle around a point mass with a first-order thrust lag: V(t) after a speed step dv."""
    g = _gains(v_bw=v_bw, te_kp=te_kp, te_ki=te_ki, te_ff=M_KG * G / T_PER_THR_N)
    st = np.zeros(N_INTEG)
    V0 = 24.0
    V, T = V0, TRIMS[3] * T_PER_THR_N  # trimmed: T0 = D0
    D0 = T
    ts = np.arange(0.0, t_end, dt)
    out = np.empty(len(ts))
    for i, _t in enumerate(ts):
        vdot = (T - D0 - drag_slope * (V - V0)) / M_KG
        o = _step(st, g=g, V=V, acc=(vdot, 0.0, 0.0), v_cmd=V0 + dv, dt=dt)
        out[i] = V
        T += dt * (T_PER_THR_N * o[3] - T) / tau_s
        V += dt * vdot
    return ts, out


def _linear(v_bw, te_kp, te_ki, tau_s, drag_slope, ts, dv=1.0):
    """The same loop written out by hand: x = (dV, dT, I), thr = thr0 + te_ff E_dem + kp e + ki I,
    E_dem = v_bw (dv - dV) / g, e = E_dem - dV_dot / g, tau dT_dot = T_per_thr (thr - thr0) - dT."""
    te_ff = M_KG * G / T_PER_THR_N

    def f(_t, x):
        dV, dT, integ = x
        vdot = (dT - drag_slope * dV) / M_KG
        e_dem = v_bw * (dv - dV) / G
        e = e_dem - vdot / G
        thr = te_ff * e_dem + te_kp * e + te_ki * integ
        return [vdot, (T_PER_THR_N * thr - dT) / tau_s, e]

    sol = solve_ivp(f, (0.0, ts[-1]), [0.0, 0.0, 0.0], t_eval=ts, rtol=1e-9, atol=1e-12)
    return 24.0 + sol.y[0]


@pytest.mark.parametrize("tau_s,drag_slope", [(0.55, 0.0), (0.55, 1.5), (0.1, 1.5)])
def test_speed_step_follows_the_linearised_total_energy_loop(tau_s, drag_slope):
    ts, v = _closed_loop(1.5, 1.5, 0.5, tau_s, drag_slope)
    lin = _linear(1.5, 1.5, 0.5, tau_s, drag_slope, ts)
    assert np.abs(v - lin).max() < 0.02  # m/s, on a 1 m/s step: the kernel is the loop of the design
    # no steady error, with drag too (the energy integral): the linear loop settles on the command
    assert _linear(1.5, 1.5, 0.5, tau_s, drag_slope, np.array([0.0, 60.0]))[-1] == pytest.approx(25.0, abs=1e-3)


def test_speed_step_has_the_design_bandwidth_when_the_thrust_is_quick():
    # thrust lag 20 ms, no drag slope: V follows V_dot = v_bw (v_cmd - V), t63 = 1 / v_bw
    for v_bw in (0.8, 1.5, 2.5):
        ts, v = _closed_loop(v_bw, 1.5, 0.5, 0.02, 0.0)
        t63 = ts[np.argmax(v >= 24.0 + (1 - math.exp(-1)))]
        assert t63 == pytest.approx(1.0 / v_bw, rel=0.05), v_bw


# ----------------------------------------------------------------- limits and protection
FREE_CLIMB = _gains(climb_k=1e3)  # the path-angle limit out of the way: the alpha limiter alone


def test_alpha_limiter_caps_the_load_factor_command_at_the_limit():
    lm = _lims()
    a_max, k = lm[LI["alpha_max"]], _gains()[GI["alpha_kp"]]
    # a hard pull (wy > 0: the path pitches up, FRD) at alpha above the limit: n_cmd = nz + k (alpha_max - alpha)
    o = _step(np.zeros(N_INTEG), g=FREE_CLIMB, alpha=a_max + 0.03, nz=1.4, wy=0.5)
    assert o[5] == pytest.approx(1.4 + k * (-0.03), abs=1e-12)
    # below the limit the same pull is let through up to nz + k (alpha_max - alpha)
    o = _step(np.zeros(N_INTEG), g=FREE_CLIMB, alpha=a_max - 0.01, nz=1.4, wy=0.5)
    assert o[5] == pytest.approx(1.4 + k * 0.01, abs=1e-12)
    # a gentle command is not touched
    o = _step(np.zeros(N_INTEG), alpha=0.05, nz=1.0, wy=0.01)
    assert o[5] == pytest.approx(1.0 + 24.0 * 0.01 / G, abs=1e-9)


def test_alpha_limiter_holds_alpha_at_the_limit_in_closed_loop():
    """A quasi-static airframe (nz = alpha / alpha_1g, nz lagging the elevator by 0.1 s): asked for
    2 g, the load-factor integrator settles where alpha = alpha_max."""
    lm = _lims()
    a_max = lm[LI["alpha_max"]]
    alpha_1g = 0.16  # rad per g
    st = np.zeros(N_INTEG)
    nz, dt = 1.0, 0.01
    alphas = []
    for _ in range(1500):
        alpha = alpha_1g * nz
        o = _step(st, g=FREE_CLIMB, alpha=alpha, nz=nz, wy=0.6, dt=dt)  # 2.5 g asked
        n_target = 1.0 - 2.0 * o[1]  # - elevator pulls: 2 g per unit of elevator about trim
        nz += dt * (n_target - nz) / 0.1
        alphas.append(alpha)
    alphas = np.array(alphas)
    assert alphas.max() < a_max + 0.02
    assert alphas[-300:] == pytest.approx(a_max, abs=2e-3)
    # without the limiter (alpha_max far away) the same command takes alpha to 2 g worth
    st = np.zeros(N_INTEG)
    nz = 1.0
    for _ in range(1500):
        o = _step(st, g=FREE_CLIMB, lm=_lims(alpha_max=1.0), alpha=alpha_1g * nz, nz=nz, wy=0.6, dt=dt)
        nz += dt * (1.0 - 2.0 * o[1] - nz) / 0.1
    assert alpha_1g * nz > a_max + 0.05


def test_airspeed_protection_keeps_the_demand_above_the_floor_and_pushes_below_it():
    floor = _lims()[LI["va_floor"]]
    assert floor == pytest.approx(16.0 + 1.0)  # min_airspeed_mps + airspeed_margin_mps
    o = _step(np.zeros(N_INTEG), V=20.0, v_cmd=10.0)
    assert o[6] == pytest.approx(floor) and o[7] == 1.0
    # with a 3 m/s headwind the airspeed is 3 m/s above the ground speed: the floor is on the airspeed
    o = _step(np.zeros(N_INTEG), V=16.0, va=19.0, v_cmd=10.0)
    assert o[6] == pytest.approx(floor - 3.0)
    # below the floor a commanded climb becomes a push: n_cmd under the 1 g the level path needs
    climb = dict(wy=0.1, alpha=0.2, nz=1.0)
    above = _step(np.zeros(N_INTEG), V=20.0, **climb)
    below = _step(np.zeros(N_INTEG), V=floor - 1.0, **climb)
    assert above[5] > 1.05 and above[7] == 0.0
    assert below[5] < 1.0 and below[7] == 1.0


def _rate_table(kind):
    lm = _lims()
    return (np.array([lm[LI[f"{kind}_v{k}"]] for k in range(4)]), np.array([lm[LI[f"{kind}_r{k}"]] for k in range(4)]))


def _pitched(gam, wy):
    c, s = math.cos(gam), math.sin(gam)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # x pitched by gam (up for gam > 0)
    out = np.zeros(8)
    energy_step(_gains()[None], _lims()[None], TRIMS[None], np.zeros((1, N_INTEG)), 0, 24.0 * c, 0.0, -24.0 * s, 24.0,
                0.0, 0.0, gam + 0.05, 0.0, 0.0, 0.0, 0.0, 0.06, 0.0, 1.0, 0.0, 0.0, 0.0, R[None], wy, 0.0, 24.0, 0.01, out)
    return out[5], c


def test_the_climb_and_descent_tables_are_the_airframes():
    # the kernel's 4-point tables resample the airframe's measured ones over its envelope
    for kind in ("climb", "descent"):
        vs, rs = _rate_table(kind)
        t = np.array(AF.limits[f"{kind}_rate_table"])
        assert vs[0] == t[0, 0] and vs[-1] == t[-1, 0]
        assert rs == pytest.approx(np.interp(vs, t[:, 0], t[:, 1]))


def test_path_angle_limit_stops_a_climb_beyond_what_the_thrust_holds():
    vs, rs = _rate_table("climb")
    gam = math.asin(np.interp(24.0, vs, rs) / 24.0) + 0.05  # already steeper than full power holds at 24 m/s
    n, c = _pitched(gam, 0.05)
    # asked to pitch further up, it pulls less than the cos(gamma) g that holds the path angle
    assert n < c
    # a dive beyond the idle glide: asked to steepen it, it pulls more than cos(gamma)
    vs, rs = _rate_table("descent")
    gam = -math.asin(np.interp(24.0, vs, rs) / 24.0) - 0.05
    n, c = _pitched(gam, -0.05)
    assert n > c


# ----------------------------------------------------------------- anti-windup and the schedule
def test_every_integrator_stops_in_saturation():
    st = np.zeros(N_INTEG)
    # a speed demand far above: the throttle saturates at 1 and the energy integrator stops
    for _ in range(5):
        o = _step(st, v_cmd=60.0, acc=(0.0, 0.0, 0.0))
    i_e = st[SI["i_E"]]
    for _ in range(200):
        o = _step(st, v_cmd=60.0)
    assert o[3] == 1.0 and st[SI["i_E"]] == i_e
    # roll rate far from the command: the aileron saturates, its integrator stops
    st = np.zeros(N_INTEG)
    for _ in range(100):
        o = _step(st, pqr=(-3.0, 0.0, 0.0))
    i_p = st[SI["i_p"]]
    for _ in range(200):
        o = _step(st, pqr=(-3.0, 0.0, 0.0))
    assert o[0] == pytest.approx(1.0 - TRIMS[0]) and st[SI["i_p"]] == i_p
    # load factor far below the command: the elevator saturates, its integrator stops
    st = np.zeros(N_INTEG)
    for _ in range(300):
        o = _step(st, nz=-2.0, alpha=0.0)
    i_n = st[SI["i_n"]]
    for _ in range(200):
        o = _step(st, nz=-2.0, alpha=0.0)
    assert o[1] == pytest.approx(-1.0 - TRIMS[1]) and st[SI["i_n"]] == i_n
    # the normal-acceleration integral does not learn while the alpha limiter clips the command
    st = np.zeros(N_INTEG)
    for _ in range(300):
        _step(st, wy=0.5, alpha=0.3, nz=1.5)
    assert np.all(st[SI["i_acc_n"]:SI["i_acc_d"] + 1] == 0.0)
    st = np.zeros(N_INTEG)
    for _ in range(300):
        _step(st, wy=0.05, alpha=0.08, nz=1.0)  # unclipped: it learns the unmet 1.2 m/s^2 (upwards: -z)
    assert st[SI["i_acc_d"]] < -0.5


def test_surface_gains_scale_with_dynamic_pressure():
    g = _gains()
    qref = g[GI["qbar_ref"]]
    v_ref = math.sqrt(2 * qref / 1.225)
    assert v_ref == pytest.approx(24.0)

    def ele_and_ail(va):
        lm = _lims(va_ceiling=1e3)  # no speed protection at 10x the speed
        o = _step(np.zeros(N_INTEG), lm=lm, V=va, nz=0.9, alpha=0.05, pqr=(0.1, 0.0, 0.0), dt=1e-9)  # integrators ~ 0
        o0 = _step(np.zeros(N_INTEG), lm=lm, V=va, nz=1.0, alpha=0.05, dt=1e-9)
        return o[1] - o0[1], o[0] - o0[0]

    e1, a1 = ele_and_ail(v_ref)
    e2, a2 = ele_and_ail(2 * v_ref)  # qbar x 4
    assert e2 / e1 == pytest.approx(0.25, rel=1e-6)  # load-factor gain ~ 1/qbar
    assert a2 / a1 == pytest.approx(0.5, rel=1e-6)  # rate gain ~ 1/sqrt(qbar) ~ 1/V
    # the schedule is clamped: at 10x the speed the load-factor gain is sched_lo, not 1/100
    e3, _ = ele_and_ail(10 * v_ref)
    assert e3 / e1 == pytest.approx(g[GI["sched_lo"]], rel=1e-6)


def test_the_trim_throttle_follows_the_airframes_trims_with_airspeed():
    """At zero errors the throttle is the level trim's at the airspeed (a wind that slows the air around a
    turn lowers the drag): the difference between two airspeeds is the trims' difference."""
    from fwformation.backends.jsbsim.energy import EnergyAutopilot

    ap = EnergyAutopilot([AF.data], {"roll": [0.0], "pitch": [-0.2], "yaw": [0.0], "throttle": [0.25],
                                     "airspeed": [25.0]}, 0.01)
    t = np.array(sorted((r["airspeed_mps"], r["throttle"]) for r in AF.data["trims"]))

    def thr(va, V):  # ground speed V on its command, the air va
        out = np.zeros(8)
        energy_step(ap.gains, ap.lims, ap.trims, np.zeros((1, N_INTEG)), 0, V, 0.0, 0.0, va, 0.0, 0.0, 0.06, 0.0,
                    0.0, 0.0, 0.0, 0.06, 0.0, 1.0, 0.0, 0.0, 0.0, np.eye(3)[None], 0.0, 0.0, V, 0.01, out)
        return out[3]

    assert thr(25.0, 25.0) == pytest.approx(0.25, abs=1e-12)  # through the aircraft's own trim
    assert thr(30.0, 25.0) - thr(20.0, 25.0) == pytest.approx(np.interp(30, *t.T) - np.interp(20, *t.T), abs=1e-9)


# ----------------------------------------------------------------- the flight-path-frame step both loops share
@pytest.mark.parametrize("gam, a_turn, a_up, phi", [(0.0, 3.0, 0.0, 0.0), (0.2, -4.0, 1.5, 0.3), (-0.1, 2.0, -1.0, -0.4)])
def test_lift_bank_is_the_bank_that_turns_the_lift_onto_the_required_force(gam, a_turn, a_up, phi):
    from fwformation.backends.jsbsim.energy import lift_bank

    # path pitched by gam, heading north; its right (horizontal) and upward normals
    x = np.array([math.cos(gam), 0.0, -math.sin(gam)])
    right, up = np.array([0.0, 1.0, 0.0]), np.array([-math.sin(gam), 0.0, -math.cos(gam)])
    a = a_turn * right + a_up * up
    # the body z axis banked by phi about x (wings level: z = -up)
    bz = math.cos(phi) * -up + math.sin(phi) * -right
    fn0, fn1, fn2, l0, l1, l2, fnn, d_bank = lift_bank(*a, *x, *bz)
    # closed form: the lift must give a + g cos(gam) up, whose bank from the vertical is atan2(a_turn, a_up + g cos gam)
    f = a + G * math.cos(gam) * up
    assert np.allclose([fn0, fn1, fn2], f, atol=1e-12)
    assert fnn == pytest.approx(np.linalg.norm(f), rel=1e-12)
    assert np.allclose([l0, l1, l2], -bz, atol=1e-12)
    assert d_bank == pytest.approx(math.atan2(a_turn, a_up + G * math.cos(gam)) - phi, abs=1e-12)
    # no force to give (a free fall along the path's normal): no bank change
    assert lift_bank(*(-G * math.cos(gam) * up), *x, *bz)[-1] == 0.0



def test_the_throttle_feeds_forward_the_climb_through_the_air_not_over_the_ground():
    """``air_ff``: level over the ground in an updraft ``w`` the aircraft descends through the air at
    ``sin gamma_a = -w / V_a``; the throttle's feed-forward is ``te_ff sin gamma_a`` lower than with the
    inertial climb (0), once the updraft's filter has settled; ``air_ff = 0`` is the inertial climb."""
    w, V, theta = 1.5, 24.0, 0.05
    va = math.hypot(V, w)
    gam_a = -math.atan2(w, V)

    def throttle(air_ff):
        st = np.zeros(N_INTEG)
        g = _gains(air_ff=air_ff, te_ki=0.0)
        for _ in range(500):  # 5 s: the 0.5 s filter of the updraft has settled
            o = _step(st, g=g, V=V, va=va, att=(0.0, theta, 0.0), alpha=theta - gam_a)
        return o[3]

    te_ff = energy_gains(AF.data)["te_ff"]
    assert throttle(1.0) - throttle(0.0) == pytest.approx(te_ff * math.sin(gam_a), rel=1e-6)
    # no wind: the air's path is the ground's, the two agree
    st0, st1 = np.zeros(N_INTEG), np.zeros(N_INTEG)
    for _ in range(50):
        o0 = _step(st0, g=_gains(air_ff=0.0), att=(0.0, 0.06, 0.0), alpha=0.06)
        o1 = _step(st1, g=_gains(air_ff=1.0), att=(0.0, 0.06, 0.0), alpha=0.06)
    assert o1[3] == pytest.approx(o0[3], abs=1e-12)


def test_the_elevator_follows_the_airframes_level_trims_with_airspeed():
    """``elev_ff``: the elevator gets the level-flight pitch trim at the present airspeed less the one at
    the aircraft's own trim airspeed (the airframe's ``trims``, resampled at four speeds)."""
    rows = sorted((r["airspeed_mps"], r["pitch_trim_norm"]) for r in AF.data["trims"])
    t = np.array(rows)
    vs = np.linspace(t[0, 0], t[-1, 0], 4)
    ts = np.interp(vs, t[:, 0], t[:, 1])
    for va in (19.0, 22.0, 27.5, 33.0):
        e0 = _step(np.zeros(N_INTEG), g=_gains(elev_ff=0.0), V=va, va=va)[1]
        e1 = _step(np.zeros(N_INTEG), g=_gains(elev_ff=1.0), V=va, va=va)[1]
        assert e1 - e0 == pytest.approx(np.interp(va, vs, ts) - np.interp(24.0, vs, ts), abs=1e-12)  # start: 24 m/s
    # the wrapper zeroes it at the aircraft's own trim airspeed
    from fwformation.backends.jsbsim.energy import EnergyAutopilot

    ap = EnergyAutopilot([AF.data], {"roll": [0.0], "pitch": [-0.2], "yaw": [0.0], "throttle": [0.2],
                                     "airspeed": [24.0]}, 0.01)
    k = LIMITS.index("pt_v0")
    assert np.interp(24.0, ap.lims[0, k:k + 4], ap.lims[0, k + 4:k + 8]) + ap.lims[0, LI["pt_offset"]] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("w_conflict", [1.0, 2.0])
def test_a_persistently_saturated_throttle_shifts_the_pitch_to_the_speed_by_the_conflict_weight(w_conflict):
    """Throttle at 1 for seconds (an energy deficit): the path rate loses ``dist_k w_s (vdot_dem - V_dot) / g``
    with ``w_s = w_conflict``: at level flight the load-factor command is ``1 - V dist_k w_s vdot_dem / g^2``."""
    st = np.zeros(N_INTEG)
    g = _gains(w_conflict=w_conflict, w_edge=0.0, acc_ki=0.0)  # no normal-acceleration integral: the push as commanded
    for _ in range(400):  # 4 s of a speed demand far above: the throttle stays at 1
        o = _step(st, g=g, v_cmd=24.0 + 10.0)
    assert o[3] == 1.0 and o[7] == 1.0
    gg = energy_gains(AF.data)
    assert 1.0 - o[5] == pytest.approx(24.0 * gg["dist_k"] * w_conflict * gg["vdot_max"] / G ** 2, rel=0.02)
    # a moment of saturation is no conflict: after 0.2 s the path keeps its priority
    st = np.zeros(N_INTEG)
    for _ in range(20):
        o = _step(st, g=g, v_cmd=24.0 + 10.0)
    assert o[5] == pytest.approx(1.0, abs=1e-9) and o[7] == 0.0


@pytest.mark.parametrize("w_edge", [0.5, 1.0, 2.0])
def test_in_a_deficit_the_speed_weight_rises_with_the_fraction_of_the_speed_margin_spent(w_edge):
    """Throttle held at 1 with the airspeed 10 m/s below the demand (34 m/s, the Aerosonde's floor 17 m/s): the
    fraction of the margin spent is ``(34 - 24) / (34 - 17)``, the weight ``w_conflict + (2 - w_conflict)
    min(w_edge 10/17, 1)``, and the load-factor command ``1 - V dist_k w_s vdot_max / g^2`` at level flight."""
    lim = energy_limits(AF.limits, AF.data)
    va_dem = 24.0 + 10.0
    assert va_dem < lim["va_ceiling"]  # no protection: the demand as commanded
    st = np.zeros(N_INTEG)
    g = _gains(w_conflict=1.0, w_edge=w_edge, acc_ki=0.0)
    for _ in range(400):
        o = _step(st, g=g, v_cmd=va_dem)
    assert o[3] == 1.0 and o[7] == 1.0
    gg = energy_gains(AF.data)
    w_s = 1.0 + (2.0 - 1.0) * min(w_edge * (va_dem - 24.0) / (va_dem - lim["va_floor"]), 1.0)
    assert 1.0 - o[5] == pytest.approx(24.0 * gg["dist_k"] * w_s * gg["vdot_max"] / G ** 2, rel=0.02)


def test_in_an_excess_the_speed_weight_stays_the_conflict_weight():
    """Throttle held at idle (the demand 4 m/s below, an energy excess): ``w_edge`` does not act, the pull is
    ``n - 1 = V dist_k w_conflict |vdot_dem| / g^2`` with ``vdot_dem = -min(4 v_bw, vdot_max)``."""
    gg = energy_gains(AF.data)
    vdot_dem = -min(4.0 * gg["v_bw"], gg["vdot_max"])
    for w_edge in (0.0, 2.0):
        st = np.zeros(N_INTEG)
        g = _gains(w_conflict=1.0, w_edge=w_edge, acc_ki=0.0)
        for _ in range(400):
            o = _step(st, g=g, v_cmd=24.0 - 4.0)
        assert o[3] == 0.0 and o[7] == 1.0
        assert o[5] - 1.0 == pytest.approx(24.0 * gg["dist_k"] * 1.0 * -vdot_dem / G ** 2, rel=0.02)


# ----------------------------------------------------------------- the power reserve for the parents
@pytest.mark.parametrize("reserve", [0.0, 0.2, 0.5])
@pytest.mark.parametrize("dv", [10.0, -4.0])
def test_the_power_reserve_keeps_the_throttle_within_its_share_of_the_excess_power(reserve, dv):
    """An aircraft keeping the reserve ``r``: a demand far above (below) holds the throttle at
    ``1 - r (1 - t)`` (at ``r t``), ``t`` the level trim throttle (0.2 here), not at 1 (0); the energy
    integrator does not wind up against the reduced stop (anti-windup at the new limit)."""
    t = TRIMS[3]
    st = np.zeros(N_INTEG)
    g = _gains(power_reserve=reserve, acc_ki=0.0)
    for _ in range(400):  # 4 s: held at the stop
        o = _step(st, g=g, lm=_lims(dag_share=1.0), v_cmd=24.0 + dv)
    expected = 1.0 - reserve * (1.0 - t) if dv > 0 else reserve * t
    assert o[3] == pytest.approx(expected, abs=1e-12)
    assert st[SI["i_E"]] == 0.0  # the error asked beyond the stop from the first step: nothing integrated
    assert st[SI["thr_saturated"]] * np.sign(dv) > 0.9  # held at the reduced stop counts as saturated (the conflict)
    # the same demand within the range: the reserve does not touch the throttle
    st0, st1 = np.zeros(N_INTEG), np.zeros(N_INTEG)
    for _ in range(50):
        o0 = _step(st0, g=_gains(power_reserve=0.0), v_cmd=24.0 + 0.02 * np.sign(dv))
        o1 = _step(st1, g=_gains(power_reserve=reserve), lm=_lims(dag_share=1.0), v_cmd=24.0 + 0.02 * np.sign(dv))
    thr_in = o1[3]
    assert thr_in == o0[3] and reserve * t < thr_in < 1.0 - reserve * (1.0 - t)


def test_below_the_airspeed_floor_the_reserve_is_given_up():
    """Airspeed protection first: below the floor (Aerosonde 17 m/s) the throttle may reach full power."""
    lim = energy_limits(AF.limits, AF.data)
    va = lim["va_floor"] - 0.5
    st = np.zeros(N_INTEG)
    for _ in range(100):
        o = _step(st, g=_gains(power_reserve=0.5), lm=_lims(dag_share=1.0), V=va, va=va, v_cmd=va + 5.0)
    assert o[3] == 1.0


def test_reserve_shares_are_the_heights_in_the_dag_over_its_height():
    """The root keeps the whole reserve, a leaf none, an agent between them its height (longest chain of
    followers below it) over the root's: checked on a DAG drawn by hand and on random DAGs against a
    brute-force longest path."""
    from fwformation.backends.jsbsim.energy import reserve_shares

    # 0 -> 1, 2; 1, 2 -> 3; 3 -> 4; 1 -> 5: heights 3, 2, 2, 1, 0, 0
    assert np.allclose(reserve_shares([(), (0,), (0,), (1, 2), (3,), (1,)]), np.array([3, 2, 2, 1, 0, 0]) / 3)
    assert np.array_equal(reserve_shares([()]), np.zeros(1))  # a lone aircraft has no followers

    def longest_below(parents, i):
        kids = [k for k, ps in enumerate(parents) if i in ps]
        return 0 if not kids else 1 + max(longest_below(parents, k) for k in kids)

    rng = np.random.default_rng(14)
    for _ in range(30):
        n = int(rng.integers(2, 9))
        parents = [()] + [tuple(sorted(set(rng.integers(0, k, size=int(rng.integers(1, 3))).tolist())))
                          for k in range(1, n)]
        h = np.array([longest_below(parents, i) for i in range(n)], dtype=float)
        assert np.allclose(reserve_shares(parents), h / h.max())


@pytest.mark.parametrize("share", [0.5, 1.0])
def test_a_parents_speed_weight_in_a_saturation_moves_to_the_airspeed_priority_by_its_share(share):
    """``parent_priority p``: held at full throttle, an aircraft of DAG share ``s`` weighs the speed with
    ``w_conflict + (2 - w_conflict) p s`` (``w_edge 0``): the load-factor command at level flight is
    ``1 - V dist_k w_s vdot_max / g^2``; a leaf (``s = 0``) keeps ``w_conflict``."""
    gg = energy_gains(AF.data)
    for p, s in ((0.5, share), (1.0, share), (1.0, 0.0)):
        st = np.zeros(N_INTEG)
        g = _gains(w_conflict=1.0, w_edge=0.0, parent_priority=p, power_reserve=0.0, acc_ki=0.0)  # held at 1
        for _ in range(400):
            o = _step(st, g=g, lm=_lims(dag_share=s), v_cmd=24.0 + 10.0)
        assert o[3] == 1.0
        w_s = 1.0 + (2.0 - 1.0) * p * s
        assert 1.0 - o[5] == pytest.approx(24.0 * gg["dist_k"] * w_s * gg["vdot_max"] / G ** 2, rel=0.02)


@pytest.mark.parametrize("reserve", [0.25, 0.5])
def test_the_climb_reserve_narrows_a_parents_path_angle_limit(reserve):
    """``climb_reserve c``: a root climbing at 75 % of the full-power climb (within its limit, beyond
    ``(1 - c)`` of it) is pulled back at ``climb_k ((1 - c) climb(V) / V - sin gamma) / cos gamma``: the
    load-factor command is ``cos gamma + V gamma_dot / g`` (wings level, no speed error); a leaf is not."""
    vs, rs = _rate_table("climb")
    climb = float(np.interp(24.0, vs, rs))
    gam = math.asin(0.75 * climb / 24.0)
    c, s = math.cos(gam), math.sin(gam)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    gg = energy_gains(AF.data)

    def n_cmd(share):
        out = np.zeros(8)
        energy_step(_gains(climb_reserve=reserve)[None], _lims(dag_share=share)[None], TRIMS[None],
                    np.zeros((1, N_INTEG)), 0, 24.0 * c, 0.0, -24.0 * s, 24.0, 0.0, 0.0, gam + 0.05, 0.0, 0.0, 0.0,
                    0.0, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0, R[None], 0.0, 0.0, 24.0, 0.01, out)
        return out[5]

    gdot = gg["climb_k"] * ((1.0 - reserve) * climb / 24.0 - s) / c
    assert n_cmd(1.0) == pytest.approx(c + 24.0 * gdot / G, abs=1e-9)
    assert n_cmd(0.0) == pytest.approx(c, abs=1e-9)  # within its own limit: the path holds


# ----------------------------------------------------------------- the forward slip below idle
def _free_throttle(v_cmd):
    """The throttle the loop asks for before its clip, seen by shifting the trim throttle by ``c`` until the command is
    inside the stops (it is affine in the trim throttle, which nothing else reads without a reserve): one step from
    a fresh state."""
    for c in np.arange(-1.0, 6.0, 0.25):
        o = _step(np.zeros(N_INTEG), g=_gains(acc_ki=0.0), lm=_lims(thr_offset=TRIMS[3] + c), v_cmd=v_cmd)
        if 0.0 < o[3] < 1.0:
            return o[3] - c
    raise AssertionError("no shift of the trim throttle brings the command inside its stops")


@pytest.mark.parametrize("dv", [0.3, 1.0, 2.0, 6.0])
def test_below_idle_the_command_continues_as_a_sideslip_for_its_drag(dv):
    """The rudder differs from the loop without the slip by ``beta_kp s_q slip``, ``slip = slip_max
    clip((thr_lo - thr_free) / slip_span, 0, 1)``: the throttle's range continued below idle."""
    slip_max, span = 0.2, 0.3
    thr_free = _free_throttle(24.0 - dv)
    gg = energy_gains(AF.data)
    on = _step(np.zeros(N_INTEG), g=_gains(acc_ki=0.0, slip_max=slip_max, slip_span=span), v_cmd=24.0 - dv)
    off = _step(np.zeros(N_INTEG), g=_gains(acc_ki=0.0), v_cmd=24.0 - dv)
    s_q = min(max(gg["qbar_ref"] / (0.5 * isa_density(0.0) * 24.0 ** 2), gg["sched_lo"]), gg["sched_hi"])
    slip = slip_max * min(max((0.0 - thr_free) / span, 0.0), 1.0)
    assert on[2] - off[2] == pytest.approx(gg["beta_kp"] * s_q * slip, rel=1e-9, abs=1e-12)
    assert np.array_equal(np.delete(on, 2), np.delete(off, 2))  # the rest of the step is the same
    if thr_free >= 0.0:
        assert on[2] == off[2]


def test_within_the_slip_range_the_energy_integrator_runs_and_beyond_it_stops():
    """Anti-windup at the continued range's end: a small excess (within ``slip_span`` below idle) is no saturation,
    the energy integrator integrates and no conflict builds; without the slip it is held at idle from the start."""
    dv = 0.5
    assert -0.3 < _free_throttle(24.0 - dv) < 0.0
    st_on, st_off = np.zeros(N_INTEG), np.zeros(N_INTEG)
    for _ in range(30):
        _step(st_on, g=_gains(acc_ki=0.0, slip_max=0.2, slip_span=0.3), v_cmd=24.0 - dv)
        _step(st_off, g=_gains(acc_ki=0.0), v_cmd=24.0 - dv)
    assert st_on[SI["i_E"]] < 0.0 and st_on[SI["thr_saturated"]] == 0.0
    a = 0.01 / (1.0 + 0.01)  # the saturation's 1 s low-pass: held at idle for all 30 steps
    assert st_off[SI["i_E"]] == 0.0 and st_off[SI["thr_saturated"]] == pytest.approx(-(1.0 - (1.0 - a) ** 30), rel=1e-9)
    st = np.zeros(N_INTEG)
    for _ in range(100):  # far beyond the range: saturated again
        _step(st, g=_gains(acc_ki=0.0, slip_max=0.2, slip_span=0.3), v_cmd=24.0 - 6.0)
    assert st[SI["i_E"]] == 0.0 and st[SI["thr_saturated"]] < -0.5


def test_below_the_airspeed_floor_there_is_no_slip():
    lim = energy_limits(AF.limits, AF.data)
    va = lim["va_floor"] - 0.5
    on = _step(np.zeros(N_INTEG), g=_gains(slip_max=0.2), V=va, va=va, v_cmd=va - 8.0)
    off = _step(np.zeros(N_INTEG), g=_gains(), V=va, va=va, v_cmd=va - 8.0)
    assert np.array_equal(on, off)
