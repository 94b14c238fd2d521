"""The ``path`` inner loop and the flight-path frame update, compiled with Numba.

The same arithmetic as :class:`fwformation.backends.jsbsim.autopilot.PathAutopilot` and the
JSBSim backend's path-frame propagation, aircraft by aircraft in scalar code,
one compiled call per FDM step instead of some two hundred small numpy
operations. ``tests/equivalence/test_fastap.py`` checks it against the numpy reference
step by step (surfaces and integrators to 1e-12). The numpy classes stay the
readable definition; the backend uses this module when Numba is present.

Array layouts (M aircraft):

* ``raw`` (M, R): the backend's property read-out (``backends.jsbsim._READ``), the
  columns a kernel needs passed as indices (``c_v`` ...; the fused kernels take them
  as one ``cols`` array, positions ``C_V`` ...);
* ``gains`` (M, len(PathAutopilot.GAINS)) in that order;
* ``lims`` (M, 3): max bank (rad), max load factor, operating alpha limit (rad);
* ``trims`` (M, 4): roll, pitch, yaw trims (norm) and the trim throttle;
* ``integ`` (M, 6): roll-rate, load-factor and throttle integrators, then the
  normal-acceleration integrator (3, world frame).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fwformation.constants import FT_M
from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.backends.jsbsim.autopilot import GRAVITY_MPS2
from fwformation.backends.jsbsim.direct_io import read_nodes, write_nodes
from fwformation.backends.jsbsim.energy import energy_autopilot, lift_bank  # lift_bank: one source for both loops
from fwformation.geometry.kernels import euler_R
from fwformation.sim.pi import pi_step

__all__ = ["path_autopilot", "inner_loop", "LOOP_PATH", "LOOP_ENERGY", "path_frame_update", "pack_gains", "assemble_state", "fault_scan",
           "direct_autopilot_write", "direct_after_run"]

FT = FT_M  # numba freezes it as a constant


def pack_gains(autopilot) -> tuple:
    """The arrays the kernel wants, from a :class:`~fwformation.backends.jsbsim.autopilot.PathAutopilot`."""
    g = autopilot.g
    gains = np.stack([g[n] for n in autopilot.GAINS], axis=1).astype(float)
    lims = np.stack([autopilot.max_bank, autopilot.max_n, autopilot.alpha_max], axis=1).astype(float)
    t = autopilot.trim
    trims = np.stack([t["roll"], t["pitch"], t["yaw"], t["throttle"]], axis=1).astype(float)
    integ = np.zeros((autopilot.m, 6))
    integ[:, 0] = autopilot.i_p
    integ[:, 1] = autopilot.i_n
    integ[:, 2] = autopilot.i_thr
    integ[:, 3:] = autopilot.i_acc
    return gains, lims, trims, integ


@njit(cache=True, error_model="numpy")
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True, error_model="numpy")
def path_autopilot(raw, c_v, c_euler, c_pqr, c_alpha, c_beta, c_nz, a_est, R_path, cmd,
                   gains, lims, trims, integ, dt, surf):
    """One step of the path inner loop for every aircraft; writes ``surf`` (M, 4) and ``integ``."""
    g0 = GRAVITY_MPS2
    for j in range(raw.shape[0]):
        (bank_kp, p_kp, p_ki, p_max, n_kp, n_ki, q_kd, beta_kp, r_kd,
         acc_ki, acc_i_max, thr_kp, thr_ki, thr_climb_ff, thr_kd) = (
            gains[j, 0], gains[j, 1], gains[j, 2], gains[j, 3], gains[j, 4], gains[j, 5], gains[j, 6],
            gains[j, 7], gains[j, 8], gains[j, 9], gains[j, 10], gains[j, 11], gains[j, 12], gains[j, 13],
            gains[j, 14])
        vx, vy, vz = raw[j, c_v] * FT, raw[j, c_v + 1] * FT, raw[j, c_v + 2] * FT
        V = math.sqrt(vx * vx + vy * vy + vz * vz)
        ph, th, ps = raw[j, c_euler], raw[j, c_euler + 1], raw[j, c_euler + 2]
        # body axes in NED (columns of Rz Ry Rx)
        bx0, by0, bz0, bx1, by1, bz1, bx2, by2, bz2 = euler_R(ph, th, ps)
        x0, x1, x2 = R_path[j, 0, 0], R_path[j, 1, 0], R_path[j, 2, 0]
        y0, y1, y2 = R_path[j, 0, 1], R_path[j, 1, 1], R_path[j, 2, 1]
        z0, z1, z2 = R_path[j, 0, 2], R_path[j, 1, 2], R_path[j, 2, 2]
        wy, wz = cmd[j, 1], cmd[j, 2]
        an0 = V * (wz * y0 - wy * z0)
        an1 = V * (wz * y1 - wy * z1)
        an2 = V * (wz * y2 - wy * z2)
        ax, ay, az = a_est[j, 0], a_est[j, 1], a_est[j, 2]
        ad = ax * x0 + ay * x1 + az * x2
        am0, am1, am2 = ax - ad * x0, ay - ad * x1, az - ad * x2
        i0 = integ[j, 3] + acc_ki * (an0 - am0) * dt
        i1 = integ[j, 4] + acc_ki * (an1 - am1) * dt
        i2 = integ[j, 5] + acc_ki * (an2 - am2) * dt
        idx = i0 * x0 + i1 * x1 + i2 * x2
        i0, i1, i2 = i0 - idx * x0, i1 - idx * x1, i2 - idx * x2
        i0, i1, i2 = _clip(i0, -acc_i_max, acc_i_max), _clip(i1, -acc_i_max, acc_i_max), _clip(i2, -acc_i_max, acc_i_max)
        integ[j, 3], integ[j, 4], integ[j, 5] = i0, i1, i2
        an0, an1, an2 = an0 + i0, an1 + i1, an2 + i2
        fn0, fn1, fn2, l0, l1, l2, fnn, d_bank = lift_bank(an0, an1, an2, x0, x1, x2, bz0, bz1, bz2)
        phi = math.atan2(by2, bz2)
        phi_cmd = _clip(phi + d_bank, -lims[j, 0], lims[j, 0])
        p_cmd = _clip(bank_kp * (phi_cmd - phi), -p_max, p_max)
        vd = max(V, 1.0)
        w0, w1, w2 = (x1 * an2 - x2 * an1) / vd, (x2 * an0 - x0 * an2) / vd, (x0 * an1 - x1 * an0) / vd
        p_ff = w0 * bx0 + w1 * bx1 + w2 * bx2
        q_ref = w0 * by0 + w1 * by1 + w2 * by2
        r_ref = w0 * bz0 + w1 * bz1 + w2 * bz2
        p, q, r = raw[j, c_pqr], raw[j, c_pqr + 1], raw[j, c_pqr + 2]
        p_err = p_cmd + p_ff - p
        ail, integ[j, 0] = pi_step(p_err, integ[j, 0], p_kp, p_ki, dt, -1.0 - trims[j, 0], 1.0 - trims[j, 0], 0.0)
        n_cmd = _clip((fn0 * l0 + fn1 * l1 + fn2 * l2) / g0, 0.0, lims[j, 1])
        nz = raw[j, c_nz]
        if raw[j, c_alpha] > lims[j, 2]:
            n_cmd = min(n_cmd, nz)
        n_err = n_cmd - nz
        ele, integ[j, 1] = pi_step(-n_err, integ[j, 1], n_kp, n_ki, dt, -1.0 - trims[j, 1], 1.0 - trims[j, 1], q_kd * (q - q_ref))
        rud = _clip(-beta_kp * raw[j, c_beta] + r_kd * (r - r_ref), -1.0 - trims[j, 2], 1.0 - trims[j, 2])
        ff = trims[j, 3] + thr_climb_ff * (-x2) - thr_kd * ad  # ad: the along-path acceleration
        thr, integ[j, 2] = pi_step(cmd[j, 3] - V, integ[j, 2], thr_kp, thr_ki, dt, 0.0, 1.0, ff)
        surf[j, 0], surf[j, 1], surf[j, 2], surf[j, 3] = ail, ele, rud, thr


@njit(cache=True, error_model="numpy")
def path_frame_update(raw, c_v, v_prev, a_est, R_path, wx, h, tau):
    """After an FDM step: filtered acceleration, and the path frame carried onto the new velocity, rolled by ``wx h``."""
    k_f = h / (tau + h)
    for j in range(raw.shape[0]):
        vx, vy, vz = raw[j, c_v] * FT, raw[j, c_v + 1] * FT, raw[j, c_v + 2] * FT
        a_est[j, 0] += k_f * ((vx - v_prev[j, 0]) / h - a_est[j, 0])
        a_est[j, 1] += k_f * ((vy - v_prev[j, 1]) / h - a_est[j, 1])
        a_est[j, 2] += k_f * ((vz - v_prev[j, 2]) / h - a_est[j, 2])
        v_prev[j, 0], v_prev[j, 1], v_prev[j, 2] = vx, vy, vz
        vn = max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-9)
        n0, n1, n2 = vx / vn, vy / vn, vz / vn
        o0, o1, o2 = R_path[j, 0, 0], R_path[j, 1, 0], R_path[j, 2, 0]
        y0, y1, y2 = R_path[j, 0, 1], R_path[j, 1, 1], R_path[j, 2, 1]
        # minimal rotation o -> n applied to y (Rodrigues)
        k0, k1, k2 = o1 * n2 - o2 * n1, o2 * n0 - o0 * n2, o0 * n1 - o1 * n0
        s = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
        if s > 1e-15:
            c = o0 * n0 + o1 * n1 + o2 * n2
            k0, k1, k2 = k0 / s, k1 / s, k2 / s
            ang = math.atan2(s, c)
            ca, sa = math.cos(ang), math.sin(ang)
            kv = k0 * y0 + k1 * y1 + k2 * y2
            cx0, cx1, cx2 = k1 * y2 - k2 * y1, k2 * y0 - k0 * y2, k0 * y1 - k1 * y0
            y0, y1, y2 = (y0 * ca + cx0 * sa + k0 * kv * (1 - ca), y1 * ca + cx1 * sa + k1 * kv * (1 - ca),
                          y2 * ca + cx2 * sa + k2 * kv * (1 - ca))
        roll = wx[j] * h
        zz0, zz1, zz2 = n1 * y2 - n2 * y1, n2 * y0 - n0 * y2, n0 * y1 - n1 * y0
        cr, sr = math.cos(roll), math.sin(roll)
        y0, y1, y2 = cr * y0 + sr * zz0, cr * y1 + sr * zz1, cr * y2 + sr * zz2
        yd = y0 * n0 + y1 * n1 + y2 * n2
        y0, y1, y2 = y0 - yd * n0, y1 - yd * n1, y2 - yd * n2
        yn = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        y0, y1, y2 = y0 / yn, y1 / yn, y2 / yn
        R_path[j, 0, 0], R_path[j, 1, 0], R_path[j, 2, 0] = n0, n1, n2
        R_path[j, 0, 1], R_path[j, 1, 1], R_path[j, 2, 1] = y0, y1, y2
        R_path[j, 0, 2] = n1 * y2 - n2 * y1
        R_path[j, 1, 2] = n2 * y0 - n0 * y2
        R_path[j, 2, 2] = n0 * y1 - n1 * y0


_WGS84_A = 6378137.0
_WGS84_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


@njit(cache=True, error_model="numpy")
def assemble_state(raw, c_lat, c_lon, c_h, c_v, c_euler, c_pqr, c_vt, c_alpha, c_beta, c_nz, wind_fps,
                   R_path, a_est, wx, surf, origin_ecef, ecef_to_ned, path_mode, g, xi, extras):
    """The backend's state for every aircraft: controlled frames ``g`` (M, 4, 4) in the shared NED
    frame, measured twists ``xi`` (M, 6) and the 14 extra columns (M, 14), written in place (the
    last three: the wind ``wind_fps`` (M, 3) NED ft/s, in m/s).

    Positions go geodetic -> WGS-84 ECEF -> NED about the origin, as :mod:`fwformation.geometry.frames`
    does; the frame is the path frame (``path_mode``) or the body frame.
    """
    for j in range(raw.shape[0]):
        lat, lon, hm = raw[j, c_lat], raw[j, c_lon], raw[j, c_h] * FT
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        nrad = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * sl * sl)
        ex = (nrad + hm) * cl * co - origin_ecef[0]
        ey = (nrad + hm) * cl * so - origin_ecef[1]
        ez = (nrad * (1.0 - _WGS84_E2) + hm) * sl - origin_ecef[2]
        for i in range(3):
            g[j, i, 3] = ecef_to_ned[i, 0] * ex + ecef_to_ned[i, 1] * ey + ecef_to_ned[i, 2] * ez
        g[j, 3, 0] = g[j, 3, 1] = g[j, 3, 2] = 0.0
        g[j, 3, 3] = 1.0
        vx, vy, vz = raw[j, c_v] * FT, raw[j, c_v + 1] * FT, raw[j, c_v + 2] * FT
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        ph, th, ps = raw[j, c_euler], raw[j, c_euler + 1], raw[j, c_euler + 2]
        if path_mode:
            for a in range(3):
                for b in range(3):
                    g[j, a, b] = R_path[j, a, b]
            ax, ay, az = a_est[j, 0], a_est[j, 1], a_est[j, 2]
            s2 = max(speed, 1e-6) ** 2
            w0, w1, w2 = (vy * az - vz * ay) / s2, (vz * ax - vx * az) / s2, (vx * ay - vy * ax) / s2
            xi[j, 0] = wx[j]
            xi[j, 1] = R_path[j, 0, 1] * w0 + R_path[j, 1, 1] * w1 + R_path[j, 2, 1] * w2
            xi[j, 2] = R_path[j, 0, 2] * w0 + R_path[j, 1, 2] * w1 + R_path[j, 2, 2] * w2
            xi[j, 3] = speed
        else:
            (g[j, 0, 0], g[j, 0, 1], g[j, 0, 2], g[j, 1, 0], g[j, 1, 1], g[j, 1, 2],
             g[j, 2, 0], g[j, 2, 1], g[j, 2, 2]) = euler_R(ph, th, ps)
            xi[j, 0], xi[j, 1], xi[j, 2] = raw[j, c_pqr], raw[j, c_pqr + 1], raw[j, c_pqr + 2]
            xi[j, 3] = g[j, 0, 0] * vx + g[j, 1, 0] * vy + g[j, 2, 0] * vz
        xi[j, 4] = 0.0
        xi[j, 5] = 0.0
        extras[j, 0], extras[j, 1] = ph, th
        extras[j, 2] = (ps + math.pi) % (2.0 * math.pi) - math.pi
        extras[j, 3] = raw[j, c_vt] * FT
        extras[j, 4], extras[j, 5], extras[j, 6] = raw[j, c_alpha], raw[j, c_beta], raw[j, c_nz]
        for q in range(4):
            extras[j, 7 + q] = surf[j, q]
        for q in range(3):
            extras[j, 11 + q] = wind_fps[j, q] * FT


@njit(cache=True, error_model="numpy")
def fault_scan(raw, c_agl, c_gear, c_alpha, c_vt, alpha_stall, overspeed):
    """The first fault: (0, -1) none, (1, j) not finite, (2, j) ground contact, (3, j) stall, (4, j) overspeed."""
    m, ncol = raw.shape
    for j in range(m):
        for c in range(ncol):
            if not math.isfinite(raw[j, c]):
                return 1, j
    for j in range(m):
        if raw[j, c_agl] <= 0.0 or raw[j, c_gear] != 0.0:
            return 2, j
    for j in range(m):
        if raw[j, c_alpha] > alpha_stall[j]:
            return 3, j
    for j in range(m):
        if raw[j, c_vt] * FT > overspeed[j]:
            return 4, j
    return 0, -1


# ------------------------------------------------------------------ one call per FDM step (direct property I/O)
#: positions in the ``cols`` argument of the fused kernels below (the backend fills it from its layout);
#: the last, ``C_LOOP``, is not a column but the inner loop's kind (``LOOP_PATH``, ``LOOP_ENERGY``)
C_V, C_EULER, C_PQR, C_ALPHA, C_BETA, C_NZ, C_AGL, C_GEAR, C_VT, C_LOOP = range(10)  # C_AGL: the h-sl column
LOOP_PATH, LOOP_ENERGY = 0, 1


@njit(cache=True, error_model="numpy")
def inner_loop(raw, cols, a_est, R_path, cmd, gains, lims, trims, integ, h, surf):
    """The inner loop ``cols[C_LOOP]`` names (the ``path`` loop, or the energy loop of
    :mod:`fwformation.backends.jsbsim.energy`) for every aircraft; writes ``surf`` and ``integ``."""
    if cols.shape[0] > C_LOOP and cols[C_LOOP] == LOOP_ENERGY:
        energy_autopilot(raw, cols[C_V], cols[C_AGL], cols[C_EULER], cols[C_PQR], cols[C_VT], cols[C_ALPHA],
                         cols[C_BETA], cols[C_NZ], a_est, R_path, cmd, gains, lims, trims, integ, h, surf)
    else:
        path_autopilot(raw, cols[C_V], cols[C_EULER], cols[C_PQR], cols[C_ALPHA], cols[C_BETA], cols[C_NZ],
                       a_est, R_path, cmd, gains, lims, trims, integ, h, surf)


@njit(cache=True, error_model="numpy")
def direct_autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd, gains, lims, trims, integ, h, surf):
    """The inner loop (:func:`inner_loop`) from ``raw``, its surfaces written to the FDMs through ``wptr``
    (:mod:`fwformation.backends.jsbsim.direct_io`): what comes before the FDMs' ``run()``."""
    inner_loop(raw, cols, a_est, R_path, cmd, gains, lims, trims, integ, h, surf)
    write_nodes(set_fn, wptr, surf)


@njit(cache=True, error_model="numpy")
def direct_after_run(get_fn, set_fn, rptr, wptr, raw, cols, v_prev, a_est, R_path, h, tau, alpha_stall, overspeed,
                     cmd, gains, lims, trims, integ, surf, more):
    """What comes after the FDMs' ``run()``: read every state through ``rptr``, carry the path frames,
    scan for faults; with ``more`` (another FDM step follows in this control step) also the next
    inner-loop step and its write. Returns the fault scan's code (0: none)."""
    read_nodes(get_fn, rptr, raw)
    path_frame_update(raw, cols[C_V], v_prev, a_est, R_path, cmd[:, 0], h, tau)  # a view: no copy per step
    code, _j = fault_scan(raw, cols[C_AGL], cols[C_GEAR], cols[C_ALPHA], cols[C_VT], alpha_stall, overspeed)
    if more:
        direct_autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd, gains, lims, trims, integ, h, surf)
    return code
