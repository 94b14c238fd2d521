"""What each agent knows, step by step: its own estimate and its parents' states over the links.

The model is documented in :mod:`fwformation.config.links` and :mod:`fwformation.config.sensors`;
this module runs it. :class:`Knowledge` holds every array of the run (the
link schedule, the message ring, each edge's view, the filters' states and
gains, the random streams, the recording block) and two compiled steps around
the controller's, called by :func:`fwformation.sim.loop.simulate`'s generic loop and,
the same kernels, by :mod:`fwformation.backends.jsbsim.lane`:

* :func:`know_before` (step ``k``, before the controller): each agent's
  estimate from its true state (filter prediction, GNSS fixes fused, the
  attitude error), each edge's view of its parent (the newest message received,
  carried to now along its twist by the exact SE(3) exponential), and the
  fallback commands of the followers whose data is too old;
* the controller (:func:`fwformation.formation.kernels._step`) on the estimates, with
  the views and the fallbacks;
* :func:`know_after`: what each agent broadcasts this step (its estimate and
  its twist) into the message ring, the controller's perceived errors into the
  recording, and the slot errors against the *true* states in their place
  (the recorded ``pos_err_m``, ``att_err_rad``; the slot attitude is the one the
  controller computed).

The kernels take the run's arrays as one tuple (:meth:`Knowledge.arrays`);
without links or sensors :func:`fwformation.sim.loop.simulate` does not build any
of this, and the run is exactly what it was.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.config.links import link_schedule
from fwformation.config.sensors import SENSOR_STREAM, filter_design
from fwformation.geometry.kernels import mm as _mm
from fwformation.geometry.kernels import mtm as _mtm
from fwformation.geometry.kernels import mtv as _mtv
from fwformation.geometry.kernels import mv as _mv
from fwformation.geometry.kernels import norm as _norm
from fwformation.geometry.kernels import se3_exp as _se3_exp
from fwformation.geometry.kernels import se3_log as _se3_log
from fwformation.geometry.kernels import so3_log as _so3_log
from fwformation.geometry.kernels import sub as _sub
from fwformation.sim import argtable as _at

__all__ = ["Knowledge", "know_before", "know_after", "inner_loop_inputs", "normal_fill", "KNOWLEDGE_COLUMNS"]

# ki: the int control array of the kernels
(_KI_K, _KI_E, _KI_H, _KI_LINKS, _KI_GNSS, _KI_ATT, _KI_FALLBACK, _KI_M, _KI_J, _KI_TAKE, _KI_FUSE, _KI_Q,
 _KI_ATTJ, _KI_ROOT, _KI_ACTIVE) = range(15)
_KI_LEN = 16
# kf: the float parameters
_KF_DT, _KF_SIG_DV, _KF_SIG_ATT, _KF_ATT_PER, _KF_KP = range(5)
_KF_LEN = 8
# est: the recording block's columns
_EST_POS, _EST_ATT, _EST_PE_SEEN, _EST_AE_SEEN = range(4)
KNOWLEDGE_COLUMNS = ("est_pos_err_m", "est_att_err_rad", "pos_err_seen_m", "att_err_seen_rad")


# ------------------------------------------------------------------ random numbers
# xoshiro256** (Blackman and Vigna) on four uint64 words per agent, and normal deviates by the
# Ziggurat method of Marsaglia and Tsang (2000) with 128 layers; the layer comes from the low 7 bits
# of a 64-bit draw and the abscissa from its high 32 (independent bits, as Doornik 2005 advises).
def _ziggurat_tables():
    m1 = 2147483648.0
    dn = 3.442619855899
    tn = dn
    vn = 9.91256303526217e-3
    kn, wn, fn = np.zeros(128), np.zeros(128), np.zeros(128)
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = (dn / q) * m1
    kn[1] = 0.0
    wn[0] = q / m1
    wn[127] = dn / m1
    fn[0] = 1.0
    fn[127] = math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = (dn / tn) * m1
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


_ZKN, _ZWN, _ZFN = _ziggurat_tables()
_ZR = 3.442619855899
_U64 = np.uint64


@njit(cache=True, error_model="numpy")
def _rotl(x, k):
    return (x << _U64(k)) | (x >> _U64(64 - k))


@njit(cache=True, inline="always", error_model="numpy")
def _next64(s0, s1, s2, s3):
    """xoshiro256**: the next output and the new state (four uint64, kept in registers by the callers)."""
    out = _rotl(s1 * _U64(5), 7) * _U64(9)
    t = s1 << _U64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return out, s0, s1, s2, s3


@njit(cache=True, inline="always", error_model="numpy")
def _uniform(s0, s1, s2, s3):
    """Uniform on (0, 1) from 53 random bits (never 0 or 1), and the new state."""
    u, s0, s1, s2, s3 = _next64(s0, s1, s2, s3)
    return (float(u >> _U64(11)) + 0.5) * (1.0 / 9007199254740992.0), s0, s1, s2, s3


@njit(cache=True, error_model="numpy")
def _normal(s0, s1, s2, s3):
    """A standard normal deviate (Ziggurat) and the new state."""
    while True:
        u, s0, s1, s2, s3 = _next64(s0, s1, s2, s3)
        iz = int(u & _U64(127))
        hz = np.int64(u >> _U64(32))
        if hz >= 2147483648:
            hz -= 4294967296
        if abs(hz) < _ZKN[iz]:
            return hz * _ZWN[iz], s0, s1, s2, s3
        x = hz * _ZWN[iz]
        if iz == 0:  # the tail beyond r (Marsaglia's exponential method)
            while True:
                a, s0, s1, s2, s3 = _uniform(s0, s1, s2, s3)
                b, s0, s1, s2, s3 = _uniform(s0, s1, s2, s3)
                x = -math.log(a) / _ZR
                y = -math.log(b)
                if y + y >= x * x:
                    break
            return (_ZR + x if hz > 0 else -_ZR - x), s0, s1, s2, s3
        a, s0, s1, s2, s3 = _uniform(s0, s1, s2, s3)
        if _ZFN[iz] + a * (_ZFN[iz - 1] - _ZFN[iz]) < math.exp(-0.5 * x * x):
            return x, s0, s1, s2, s3


@njit(cache=True, inline="always", error_model="numpy")
def _normal3(s, i, scale0, scale1, scale2):
    """Three scaled normal deviates from agent ``i``'s stream ``s[i]`` (uint64 (N, 4))."""
    s0, s1, s2, s3 = s[i, 0], s[i, 1], s[i, 2], s[i, 3]
    x, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
    y, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
    z, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
    s[i, 0], s[i, 1], s[i, 2], s[i, 3] = s0, s1, s2, s3
    return scale0 * x, scale1 * y, scale2 * z


@njit(cache=True, error_model="numpy")
def normal_fill(state, out):
    """Fill ``out`` (1-D) with standard normal deviates from stream 0 of ``state`` (uint64 (1, 4)):
    the generator the estimators use, exposed for its tests."""
    s0, s1, s2, s3 = state[0, 0], state[0, 1], state[0, 2], state[0, 3]
    for j in range(out.shape[0]):
        out[j], s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
    state[0, 0], state[0, 1], state[0, 2], state[0, 3] = s0, s1, s2, s3


# ------------------------------------------------------------------ the kernels
@njit(cache=True, error_model="numpy")
def _estimate(k, ki, kf, g, kfx, prev, pend, samp, gains, sig, rng, attN, sensed, g_seen):
    """Every agent's estimate at step k (see fwformation.config.sensors), written to ``g_seen``.

    What happens this step is decided first from the schedule alone (the fixes to fuse before and
    after this step's fix is taken, whether one is taken, whether the attitude error is drawn
    anew); then one pass over the agents does each one's whole step: the prediction, the fusions,
    the fix, the attitude error, its estimated configuration (each agent's arithmetic, and the order
    of its random stream, are those of a pass per stage: the agents do not interact)."""
    n = g.shape[0]
    dt = kf[_KF_DT]
    gnss, att = ki[_KI_GNSS] != 0, ki[_KI_ATT] != 0
    Q = ki[_KI_Q]
    f0 = f1 = f2 = t0 = t1 = 0
    take = False
    if gnss:  # fuse the fixes due now, take the one of this step, fuse it if it is due now too
        f0 = f1 = ki[_KI_FUSE]
        t0 = t1 = ki[_KI_TAKE]
        while f1 < t0 and samp[f1, 1] <= k:
            f1 += 1
        take = t0 < ki[_KI_J] and samp[t0, 0] == k
        if take:
            t1 = t0 + 1
        f2 = f1
        while f2 < t1 and samp[f2, 1] <= k:
            f2 += 1
        ki[_KI_FUSE], ki[_KI_TAKE] = f2, t1
    draw = att and k >= math.ceil(ki[_KI_ATTJ] * kf[_KF_ATT_PER] - 1e-6)
    if draw:
        ki[_KI_ATTJ] += 1
    sdv, sa = kf[_KF_SIG_DV], kf[_KF_SIG_ATT]
    for i in range(n):
        on = sensed[i]
        if gnss and on:
            if k == 0:  # a fix at t = 0: the initial error drawn from P_0
                ep = _normal3(rng, i, sig[0, 0], sig[1, 0], sig[2, 0])
                ev = _normal3(rng, i, sig[0, 1], sig[1, 1], sig[2, 1])
                for a in range(3):
                    kfx[i, a] = g[i, a, 3] + ep[a]
                    kfx[i, 3 + a] = prev[i, 3 + a] + ev[a]
                    prev[i, a] = g[i, a, 3]
            else:
                n3 = _normal3(rng, i, sdv, sdv, sdv)
                for a in range(3):
                    v = (g[i, a, 3] - prev[i, a]) / dt  # the step's mean velocity
                    kfx[i, 3 + a] += v - prev[i, 3 + a] + n3[a]  # the accelerometer's increment
                    kfx[i, a] += dt * kfx[i, 3 + a]
                    prev[i, a] = g[i, a, 3]
                    prev[i, 3 + a] = v
            for j in range(f0, f1):
                _fuse(i, k, j, t0, Q, dt, kfx, pend, samp, gains)
            if take:
                q = t0 % Q
                for c in range(6):
                    pend[i, q, c] = kfx[i, c]  # the estimate at the fix's time of validity
                np_ = _normal3(rng, i, sig[0, 0], sig[1, 0], sig[2, 0])
                nv = _normal3(rng, i, sig[0, 1], sig[1, 1], sig[2, 1])
                for a in range(3):
                    pend[i, q, 6 + a] = g[i, a, 3] + np_[a]
                    pend[i, q, 9 + a] = prev[i, 3 + a] + nv[a]
            for j in range(f1, f2):
                _fuse(i, k, j, t1, Q, dt, kfx, pend, samp, gains)
        if draw and on:
            w = _normal3(rng, i, sa, sa, sa)
            R, _p = _se3_exp(w, (0.0, 0.0, 0.0))
            for c in range(9):
                attN[i, c] = R[c]
            attN[i, 9] = _norm(w)
        if att and on:
            R = _mm((g[i, 0, 0], g[i, 0, 1], g[i, 0, 2], g[i, 1, 0], g[i, 1, 1], g[i, 1, 2],
                     g[i, 2, 0], g[i, 2, 1], g[i, 2, 2]),
                    (attN[i, 0], attN[i, 1], attN[i, 2], attN[i, 3], attN[i, 4], attN[i, 5],
                     attN[i, 6], attN[i, 7], attN[i, 8]))
            for a in range(3):
                for b in range(3):
                    g_seen[i, a, b] = R[3 * a + b]
        else:
            for a in range(3):
                for b in range(3):
                    g_seen[i, a, b] = g[i, a, b]
        for a in range(3):  # (the bottom row (0, 0, 0, 1) is written once, by Knowledge)
            g_seen[i, a, 3] = kfx[i, a] if gnss and on else g[i, a, 3]


@njit(cache=True, error_model="numpy", inline="always")
def _fuse(i, k, j, taken, Q, dt, kfx, pend, samp, gains):
    """Fuse fix ``j`` (taken at ``s``) into agent ``i``'s filter at step ``k``: the innovation against
    the estimate at ``s``, the correction carried to now and into the fixes still waiting (those taken
    after ``s``, up to ``taken``)."""
    s = samp[j, 0]
    q = j % Q
    for a in range(3):
        nu_p = pend[i, q, 6 + a] - pend[i, q, a]
        nu_v = pend[i, q, 9 + a] - pend[i, q, 3 + a]
        dp = gains[j, a, 0] * nu_p + gains[j, a, 1] * nu_v
        dv = gains[j, a, 2] * nu_p + gains[j, a, 3] * nu_v
        kfx[i, a] += dp + (k - s) * dt * dv
        kfx[i, 3 + a] += dv
        for jj in range(j + 1, taken):
            qq = jj % Q
            pend[i, qq, a] += dp + (samp[jj, 0] - s) * dt * dv
            pend[i, qq, 3 + a] += dv


@njit(cache=True, error_model="numpy")
def _views(k, ki, kf, recv, edges, hist, pv, pstep, pv_s):
    """Each edge's view of its parent at step k: live (the message of this very step), or the newest
    message received carried to now, ``g_s exp((k - s) dt xi_s)``; once built, advanced one step at a
    time by the message's own ``exp(dt xi_s)`` (the same exponential: they commute)."""
    dt = kf[_KF_DT]
    H = ki[_KI_H]
    for e in range(edges.shape[0]):
        s = recv[k, e]
        if s == k:
            pv[e, 18] = 1.0
            continue
        pv[e, 18] = 0.0
        if s != pv_s[e]:
            p = edges[e, 1]
            h = s % H
            R = (hist[h, p, 0], hist[h, p, 1], hist[h, p, 2], hist[h, p, 3], hist[h, p, 4], hist[h, p, 5],
                 hist[h, p, 6], hist[h, p, 7], hist[h, p, 8])
            pos = (hist[h, p, 9], hist[h, p, 10], hist[h, p, 11])
            w = (hist[h, p, 12], hist[h, p, 13], hist[h, p, 14])
            v = (hist[h, p, 15], hist[h, p, 16], hist[h, p, 17])
            a = (k - s) * dt
            RE, pE = _se3_exp((a * w[0], a * w[1], a * w[2]), (a * v[0], a * v[1], a * v[2]))
            Rv = _mm(R, RE)
            pp = _mv(R, pE)
            RS, pS = _se3_exp((dt * w[0], dt * w[1], dt * w[2]), (dt * v[0], dt * v[1], dt * v[2]))
            for c in range(9):
                pv[e, c] = Rv[c]
                pstep[e, c] = RS[c]
            for c in range(3):
                pv[e, 9 + c] = pp[c] + pos[c]
                pstep[e, 9 + c] = pS[c]
                pv[e, 12 + c] = w[c]
                pv[e, 15 + c] = v[c]
            pv_s[e] = s
        else:  # g <- g exp(dt xi_s)
            R = (pv[e, 0], pv[e, 1], pv[e, 2], pv[e, 3], pv[e, 4], pv[e, 5], pv[e, 6], pv[e, 7], pv[e, 8])
            RS = (pstep[e, 0], pstep[e, 1], pstep[e, 2], pstep[e, 3], pstep[e, 4], pstep[e, 5],
                  pstep[e, 6], pstep[e, 7], pstep[e, 8])
            pp = _mv(R, (pstep[e, 9], pstep[e, 10], pstep[e, 11]))
            Rv = _mm(R, RS)
            for c in range(9):
                pv[e, c] = Rv[c]
            for c in range(3):
                pv[e, 9 + c] += pp[c]


@njit(cache=True, error_model="numpy")
def _fallbacks(k, ki, kf, down, hold, last_cmd, dagf, gs):
    """The followers whose data is too old fly their fallback: ``hold`` rows (see fwformation.formation.kernels._step)."""
    n = hold.shape[0]
    mode = ki[_KI_FALLBACK]
    kp = kf[_KF_KP]
    for i in range(n):
        if not down[k, i]:
            hold[i, 0] = 0.0
            continue
        if hold[i, 0] == 0.0:  # entering the fallback: the last command computed
            for c in range(6):
                hold[i, 1 + c] = last_cmd[i, c]
            hold[i, 7] = 0.0
            hold[i, 0] = 1.0
        if mode == 2:  # level: roll and pitch to zero at the gain kp, the heading held, the last speed
            R = (gs[i, 0, 0], gs[i, 0, 1], gs[i, 0, 2], gs[i, 1, 0], gs[i, 1, 1], gs[i, 1, 2],
                 gs[i, 2, 0], gs[i, 2, 1], gs[i, 2, 2])
            psi = math.atan2(R[3], R[0])
            c, s = math.cos(psi), math.sin(psi)
            Rz = (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
            w = _so3_log(_mtm(Rz, R))
            wx, wy, wz = -kp * w[0], -kp * w[1], -kp * w[2]
            wn = math.sqrt(wx * wx + wy * wy + wz * wz)
            alpha = dagf[i, 3]
            sat = 0.0
            if wn > alpha:
                f = alpha / wn
                wx, wy, wz = wx * f, wy * f, wz * f
                sat = 1.0
            hold[i, 1], hold[i, 2], hold[i, 3] = wx, wy, wz
            hold[i, 5] = hold[i, 6] = 0.0
            hold[i, 7] = sat


@njit(cache=True, error_model="numpy")
def know_before(k, kt, g):
    """Step ``k`` before the controller (see the module docstring); returns the configurations the
    controller must use (the estimates, or ``g`` itself without sensors)."""
    (ki, kf, recv, edges, eoff, down, hist, pv, pstep, pv_s, hold, kfx, prev, pend, samp, gains, sig, rng64,
     attN, sensed, g_seen, est, last_cmd, dagi, dagf) = kt
    rng = rng64.view(np.uint64)
    sensors = ki[_KI_GNSS] != 0 or ki[_KI_ATT] != 0
    gs = g
    if sensors:
        _estimate(k, ki, kf, g, kfx, prev, pend, samp, gains, sig, rng, attN, sensed, g_seen)
        gs = g_seen
    if ki[_KI_LINKS] != 0:
        _views(k, ki, kf, recv, edges, hist, pv, pstep, pv_s)
        _fallbacks(k, ki, kf, down, hold, last_cmd, dagf, gs)
    return gs


@njit(cache=True, inline="always", error_model="numpy")
def _angle(R):
    """The rotation angle of R (row-major 9-tuple), ``atan2(|axial|, (tr R - 1) / 2)``; below 0.2 rad
    (a formation's attitude errors) by the arctangent's series to t^15 (relative error < 3e-12)."""
    ax0, ax1, ax2 = 0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])
    s = math.sqrt(ax0 * ax0 + ax1 * ax1 + ax2 * ax2)
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)
    if c > 0.0 and s < 0.2 * c:
        t = s / c
        t2 = t * t
        return t * (1.0 - t2 * (1 / 3 - t2 * (1 / 5 - t2 * (1 / 7 - t2 * (1 / 9 - t2 * (1 / 11 - t2 * (1 / 13 - t2 / 15)))))))
    return math.atan2(s, c)


@njit(cache=True, error_model="numpy")
def _slot_error(RL, pL, Rb, pb, Ri, pi):
    """|p_CF| and the angle of R_CF of g_CF = g_bar^-1 g_L^-1 g_i (the position in the order of
    fwformation.formation.kernels._control: the same rounding)."""
    R_LF = _mtm(RL, Ri)
    p_LF = _mtv(RL, _sub(pi, pL))
    R_CF = _mtm(Rb, R_LF)
    p_CF = _mtv(Rb, _sub(p_LF, pb))
    return _norm(p_CF), _angle(R_CF)


@njit(cache=True, error_model="numpy")
def know_after(k, kt, g, gs, g_ref, src, cmd, R_bar, pe, ae):
    """Step ``k`` after the controller: the broadcasts into the ring, the perceived errors and the
    estimates' errors into the recording, and ``pe``, ``ae`` replaced by the errors against the true
    states (``g``; the true virtual parent of each follower from its true parents)."""
    (ki, kf, recv, edges, eoff, down, hist, pv, pstep, pv_s, hold, kfx, prev, pend, samp, gains, sig, rng64,
     attN, sensed, g_seen, est, last_cmd, dagi, dagf) = kt
    n = g.shape[0]
    links = ki[_KI_LINKS] != 0
    if links and recv[k, edges.shape[0]] != 0:  # only a step some edge sends at: no view reads another
        h = k % ki[_KI_H]
        for i in range(n):
            for a in range(3):
                for b in range(3):
                    hist[h, i, 3 * a + b] = gs[i, a, b]
                hist[h, i, 9 + a] = gs[i, a, 3]
            for c in range(6):
                hist[h, i, 12 + c] = src[i, c]
    # the last command, read only by a follower entering its fallback at the next step (the schedule knows)
    nxt = links and k < down.shape[0] - 1
    r = k % est.shape[1]  # the recording block is the recorder's chunk: a ring of its rows
    for i in range(n):
        if nxt and down[k + 1, i]:
            for c in range(6):
                last_cmd[i, c] = cmd[i, c]
        est[_EST_PE_SEEN, r, i] = pe[i]
        est[_EST_AE_SEEN, r, i] = ae[i]
        d0, d1, d2 = gs[i, 0, 3] - g[i, 0, 3], gs[i, 1, 3] - g[i, 1, 3], gs[i, 2, 3] - g[i, 2, 3]
        est[_EST_POS, r, i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        est[_EST_ATT, r, i] = attN[i, 9] if ki[_KI_ATT] != 0 and sensed[i] else 0.0
    _true_errors(ki, g, g_ref, R_bar, dagi, dagf, pe, ae)


@njit(cache=True, error_model="numpy")
def _true_errors(ki, g, g_ref, R_bar, dagi, dagf, pe, ae):
    """``pe``, ``ae`` (N,): the slot errors against the true states ``g`` (the root against the
    reference, each follower against the true virtual parent of its true parents), with the slot
    attitudes ``R_bar`` the controller computed."""
    n = g.shape[0]
    root = ki[_KI_ROOT]
    I3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    for i in range(n):
        Ri = (g[i, 0, 0], g[i, 0, 1], g[i, 0, 2], g[i, 1, 0], g[i, 1, 1], g[i, 1, 2], g[i, 2, 0], g[i, 2, 1], g[i, 2, 2])
        pi = (g[i, 0, 3], g[i, 1, 3], g[i, 2, 3])
        if i == root:
            RL = (g_ref[0, 0, 0], g_ref[0, 0, 1], g_ref[0, 0, 2], g_ref[0, 1, 0], g_ref[0, 1, 1], g_ref[0, 1, 2],
                  g_ref[0, 2, 0], g_ref[0, 2, 1], g_ref[0, 2, 2])
            pe[i], ae[i] = _slot_error(RL, (g_ref[0, 0, 3], g_ref[0, 1, 3], g_ref[0, 2, 3]), I3, (0.0, 0.0, 0.0), Ri, pi)
            continue
        p0 = dagi[i, 1]
        RG = (g[p0, 0, 0], g[p0, 0, 1], g[p0, 0, 2], g[p0, 1, 0], g[p0, 1, 1], g[p0, 1, 2],
              g[p0, 2, 0], g[p0, 2, 1], g[p0, 2, 2])
        pG = (g[p0, 0, 3], g[p0, 1, 3], g[p0, 2, 3])
        for jj in range(1, dagi[i, 0]):
            pj = dagi[i, 1 + jj]
            lam = dagf[i, 6 + jj - 1]
            Rj = (g[pj, 0, 0], g[pj, 0, 1], g[pj, 0, 2], g[pj, 1, 0], g[pj, 1, 1], g[pj, 1, 2],
                  g[pj, 2, 0], g[pj, 2, 1], g[pj, 2, 2])
            Rh = _mtm(RG, Rj)
            ph = _mtv(RG, _sub((g[pj, 0, 3], g[pj, 1, 3], g[pj, 2, 3]), pG))
            Xw, Xv = _se3_log(Rh, ph)
            RE, pE = _se3_exp((lam * Xw[0], lam * Xw[1], lam * Xw[2]), (lam * Xv[0], lam * Xv[1], lam * Xv[2]))
            pp = _mv(RG, pE)
            pG = (pp[0] + pG[0], pp[1] + pG[1], pp[2] + pG[2])
            RG = _mm(RG, RE)
        Rb = (R_bar[i, 0, 0], R_bar[i, 0, 1], R_bar[i, 0, 2], R_bar[i, 1, 0], R_bar[i, 1, 1], R_bar[i, 1, 2],
              R_bar[i, 2, 0], R_bar[i, 2, 1], R_bar[i, 2, 2])
        pe[i], ae[i] = _slot_error(RG, pG, Rb, (dagf[i, 0], dagf[i, 1], dagf[i, 2]), Ri, pi)


@njit(cache=True, error_model="numpy")
def inner_loop_inputs(raw, R_path, c_v, c_euler, flown, kt, raw_m, Rp_m):
    """The 6-DOF inner loop's inputs as the aircraft estimates them: ``raw_m`` = ``raw`` with the
    velocity (ft/s) moved by the filter's present velocity error and the Euler angles of the body
    attitude turned by the attitude error; ``Rp_m`` the flight-path frames turned likewise."""
    ki, attN, kfx, prev, sensed = kt[0], kt[18], kt[11], kt[12], kt[19]
    gnss, att = ki[_KI_GNSS] != 0, ki[_KI_ATT] != 0
    ft = 0.3048
    for j in range(raw.shape[0]):
        i = flown[j]
        for c in range(raw.shape[1]):
            raw_m[j, c] = raw[j, c]
        for a in range(3):
            for b in range(3):
                Rp_m[j, a, b] = R_path[j, a, b]
        if not sensed[i]:
            continue
        if gnss:
            for a in range(3):
                raw_m[j, c_v + a] += (kfx[i, 3 + a] - prev[i, 3 + a]) / ft
        if att:
            N = (attN[i, 0], attN[i, 1], attN[i, 2], attN[i, 3], attN[i, 4], attN[i, 5], attN[i, 6], attN[i, 7], attN[i, 8])
            ph, th, ps = raw[j, c_euler], raw[j, c_euler + 1], raw[j, c_euler + 2]
            cf, sf, ct, st, cp, sp = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
            Rb = _mm((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * st * cf,
                      sp * ct, cp * cf + sp * st * sf, -cp * sf + sp * st * cf,
                      -st, ct * sf, ct * cf), N)
            raw_m[j, c_euler] = math.atan2(Rb[7], Rb[8])
            raw_m[j, c_euler + 1] = -math.asin(min(1.0, max(-1.0, Rb[6])))
            raw_m[j, c_euler + 2] = math.atan2(Rb[3], Rb[0])
            Rp = _mm((R_path[j, 0, 0], R_path[j, 0, 1], R_path[j, 0, 2], R_path[j, 1, 0], R_path[j, 1, 1],
                      R_path[j, 1, 2], R_path[j, 2, 0], R_path[j, 2, 1], R_path[j, 2, 2]), N)
            for a in range(3):
                for b in range(3):
                    Rp_m[j, a, b] = Rp[3 * a + b]


@njit(cache=True, error_model="numpy")
def _ages(table, edges, down_b, start, rows, dt, ages, down):
    """The recorded link columns of steps ``start .. rows-1``: ``ages[j]`` (rows - start, N) the age of each
    agent's parent ``j`` data, s (NaN: no such parent), ``down`` the fallback flag as 0/1."""
    for q in range(rows - start):
        k = start + q
        for j in range(ages.shape[0]):
            for i in range(ages.shape[2]):
                ages[j, q, i] = np.nan
        for e in range(edges.shape[0]):
            ages[edges[e, 2], q, edges[e, 0]] = (k - table[k, e]) * dt
        for i in range(down.shape[1]):
            down[q, i] = 1.0 if down_b[k, i] else 0.0


# ------------------------------------------------------------------ the generic loop's entries
# Numba unboxes every array of an argument tuple on every call, about 0.1 us an array: 3 us for the
# 25 of :meth:`Knowledge.arrays`, twice a step. The generic loop's entries take the tuple as one
# integer instead, the address of a table that describes each of its arrays once for the run
# (``_TSLOT`` int64 per array: data address, then its shape; the readers of fwformation.sim.argtable),
# as the JSBSim lane does with its own arguments; only the step's fresh arrays (the configurations, the controller's outputs) are
# passed as arrays. The kernels are the same, on the same arrays: the results are too.
_TSLOT = 4
#: the tuple's arrays: (dtype letter, dimensions), in its order
_TKINDS = ("i1 f1 i2 i2 i1 b2 f3 f2 f2 i1 f2 f2 f2 f3 i2 f3 f2 i2 f2 b1 f3 f3 f2 i2 f2").split()
_TDTYPES = {"i": np.int64, "f": np.float64, "b": np.bool_}


@njit(cache=True, inline="always", error_model="numpy")
def _kt_of(addr):
    """The kernels' tuple (:meth:`Knowledge.arrays`) from the table at ``addr`` (its order: ``_TKINDS``)."""
    t = _at.table(addr, _TSLOT * 25)
    return (_at.i1(t, 0), _at.f1(t, 4), _at.i2(t, 8), _at.i2(t, 12), _at.i1(t, 16), _at.b2(t, 20), _at.f3(t, 24),
            _at.f2(t, 28), _at.f2(t, 32), _at.i1(t, 36), _at.f2(t, 40), _at.f2(t, 44), _at.f2(t, 48), _at.f3(t, 52),
            _at.i2(t, 56), _at.f3(t, 60), _at.f2(t, 64), _at.i2(t, 68), _at.f2(t, 72), _at.b1(t, 76), _at.f3(t, 80),
            _at.f3(t, 84), _at.f2(t, 88), _at.i2(t, 92), _at.f2(t, 96))


@njit(cache=True, error_model="numpy")
def _before_at(k, addr, g):
    """:func:`know_before` on the tuple the table at ``addr`` describes."""
    return know_before(k, _kt_of(addr), g)


@njit(cache=True, error_model="numpy")
def _after_at(k, addr, g, gs, g_ref, src, cmd, R_bar, pe, ae):
    """:func:`know_after` on the tuple the table at ``addr`` describes."""
    know_after(k, _kt_of(addr), g, gs, g_ref, src, cmd, R_bar, pe, ae)


def _table_of(arrays) -> np.ndarray:
    """The table of the kernels' tuple (int64, ``_TSLOT`` per array); the arrays must outlive it."""
    tab = np.zeros(_TSLOT * len(_TKINDS), dtype=np.int64)
    for a, (kind, x) in enumerate(zip(_TKINDS, arrays)):
        want = _TDTYPES[kind[0]]
        if x.dtype != want or x.ndim != int(kind[1]) or not x.flags.c_contiguous:  # pragma: no cover - built here
            raise TypeError(f"knowledge array {a}: want a C-contiguous {want.__name__} array of {kind[1]} "
                            f"dimensions, got {x.dtype} {x.shape}")
        tab[_TSLOT * a] = x.ctypes.data
        tab[_TSLOT * a + 1:_TSLOT * a + 1 + x.ndim] = x.shape
    return tab


# ------------------------------------------------------------------ the run's arrays
def _entry_point(dispatcher, args):
    """The compiled function for ``args``' types, called without Numba's dispatcher: its typing of
    the 25-array tuple costs several microseconds a call, the entry point about one. The generic
    loop always passes the same types (C-contiguous float64 arrays, int64 step); anything
    unexpected falls back to the dispatcher."""
    try:
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        dispatcher.compile(sig)  # or load it from the cache; without running it
        return dispatcher.overloads[sig].entry_point
    except Exception:  # pragma: no cover - numba internals moved: the dispatcher is correct, only slower
        return dispatcher



def _dummy_arrays():
    """The kernels' tuple with nothing in it (the fast lane without links or sensors: never read)."""
    i8, b1 = np.int64, np.bool_
    return (np.zeros(_KI_LEN, i8), np.zeros(_KF_LEN), np.zeros((1, 1), i8), np.zeros((1, 3), i8), np.zeros(1, i8),
            np.zeros((1, 1), b1), np.zeros((1, 1, 18)), np.zeros((0, 19)), np.zeros((1, 12)), np.zeros(1, i8),
            np.zeros((0, 8)), np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((1, 1, 12)), np.zeros((1, 2), i8),
            np.zeros((1, 3, 4)), np.zeros((3, 2)), np.zeros((1, 4), i8), np.zeros((1, 10)), np.zeros(1, b1),
            np.zeros((1, 4, 4)), np.zeros((4, 1, 1)), np.zeros((1, 6)), np.zeros((1, 2), i8), np.zeros((1, 7)))


class Knowledge:
    """Links and own-state estimation of one run (see the module docstring).

    Parameters
    ----------
    scn : Scenario
        With ``links`` and/or ``sensors``.
    sensed : array (N,) bool, optional
        The agents that estimate their state (default all; a JSBSim virtual
        root is the exact reference and knows it).
    """

    def __init__(self, scn, sensed=None):
        self.scn = scn
        dag = scn.dag
        n, K, dt = dag.n, scn.n_steps, scn.dt_s
        self.n, self.K, self.dt = n, K, dt
        self.links = scn.links
        self.sensors = scn.sensors
        M = max(1, max(len(p) for p in dag.parents))
        self.M = M
        ki = np.zeros(_KI_LEN, dtype=np.int64)
        kf = np.zeros(_KF_LEN)
        ki[_KI_K], ki[_KI_M], ki[_KI_ROOT], ki[_KI_ACTIVE] = K, M, dag.root, 1
        kf[_KF_DT], kf[_KF_KP] = dt, scn.controller.kp
        # the DAG and the limits, for the true errors and the level fallback
        W = max(1, M - 1)
        rows_i, rows_f = [], []  # built as lists, one array each (a numpy row assignment per agent costs ~1 us)
        for k, (par, a) in enumerate(zip(dag.parents, scn.agents)):
            rows_i.append([len(par), *par] + [0] * (M - len(par)))
            lim = scn.limits_of(k)
            w = [float(x) for x in a.weights]
            rows_f.append([*(float(x) for x in a.offset_m),
                           *((lim.alpha_radps, lim.v_min_mps, lim.v_max_mps) if lim else (np.inf, -np.inf, np.inf)),
                           *w] + [0.0] * (W - len(w)))
        dagi = np.array(rows_i, dtype=np.int64).reshape(n, 1 + M)
        dagf = np.array(rows_f, dtype=np.float64).reshape(n, 6 + W)
        # links
        d = _dummy_arrays()
        self.schedule = None
        recv, edges, eoff, down, hist, pv, pstep, pv_s, hold = d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10]
        if self.links is not None:
            sch = link_schedule(self.links, dag, dt, K, scn.seed)
            self.schedule = sch
            E = len(sch.edges)
            ki[_KI_LINKS], ki[_KI_E], ki[_KI_H] = 1, E, sch.history
            ki[_KI_FALLBACK] = {"hold": 1, "level": 2}[self.links.fallback]
            recv, edges, eoff, down = sch.table, sch.edges, sch.eoff, sch.down
            hist = np.zeros((sch.history, n, 18))
            pv = np.zeros((E, 19))
            pstep = np.zeros((E, 12))
            pv_s = np.full(E, -1, dtype=np.int64)
            hold = np.zeros((n, 8))
        # sensors
        self.design = None
        kfx, prev, pend, samp, gains, sig = d[11], d[12], d[13], d[14], d[15], d[16]
        rng = d[17]
        attN = np.zeros((n, 10))
        attN[:, [0, 4, 8]] = 1.0
        self.sensed = np.ones(n, dtype=np.bool_) if sensed is None else np.asarray(sensed, dtype=np.bool_)
        g_seen = np.zeros((n, 4, 4)) if self.sensors is not None else d[20]
        g_seen[:, 3, 3] = 1.0  # the estimates' bottom row, (0, 0, 0, 1) for the whole run
        if self.sensors is not None:
            sp = self.sensors
            ss = np.random.SeedSequence([int(scn.seed), SENSOR_STREAM])
            rng = np.random.Generator(np.random.PCG64(ss)).integers(0, 2**63 - 1, size=(n, 4), dtype=np.int64)
            rng[rng == 0] = 1  # xoshiro's state must not be all zero
            kfx, prev = np.zeros((n, 6)), np.zeros((n, 6))
            if sp.gnss is not None:
                des = filter_design(sp, dt, K)
                self.design = des
                ki[_KI_GNSS], ki[_KI_J] = 1, len(des.samples)
                samp, gains = des.samples, np.ascontiguousarray(des.gains)
                sig = np.array([[a, b] for a, b in zip(sp.gnss.sigma_pos_m, sp.gnss.sigma_vel_mps)], dtype=float)
                kf[_KF_SIG_DV] = sp.accel_noise_mps2_rthz * math.sqrt(dt)
                # fixes taken but not fused yet, at most: the ring of their stored estimates
                if len(samp):
                    taken = np.searchsorted(samp[:, 0], np.arange(K + 1), side="right")
                    fused = np.searchsorted(samp[:, 1], np.arange(K + 1), side="right")
                    ki[_KI_Q] = int((taken - fused).max()) + 2
                else:
                    ki[_KI_Q] = 1
                pend = np.zeros((n, int(ki[_KI_Q]), 12))
            if sp.attitude is not None:
                ki[_KI_ATT] = 1
                kf[_KF_SIG_ATT] = sp.attitude.sigma_rad
                kf[_KF_ATT_PER] = 1.0 / (sp.attitude.rate_hz * dt)
        # the recording block, one (C, N) plane per column (recorded as views, no copies): the whole run
        # (C = K + 1) until :meth:`chunk` makes it the streaming recorder's chunk, a ring of C steps
        self.est = np.zeros((len(KNOWLEDGE_COLUMNS), K + 1, n))
        self._sq = np.zeros((2, n))  # the sums of the squared estimate errors of the steps handed over
        self._sq_rows = 0
        self._arrays = (ki, kf, recv, edges, eoff, down, hist, pv, pstep, pv_s, hold, kfx, prev, pend, samp, gains,
                        sig, rng, attN, self.sensed, g_seen, self.est, np.zeros((n, 6)), dagi, dagf)
        self._tabulate()

    # ------------------------------------------------------------ the loop's side
    def chunk(self, rows: int) -> None:
        """Keep the recording block as a ring of ``rows`` steps (a streaming recorder's chunk: it hands
        steps ``j rows .. (j + 1) rows - 1`` over before the kernels write step ``(j + 1) rows``); call it
        before the run's first step. ``rows`` >= K + 1 keeps the whole run."""
        rows = int(min(max(1, rows), self.K + 1))
        if rows != self.est.shape[1]:
            self.est = np.zeros((len(KNOWLEDGE_COLUMNS), rows, self.n))
            self._arrays = self._arrays[:21] + (self.est,) + self._arrays[22:]
            self._tabulate()

    def _tabulate(self) -> None:
        """The table of :meth:`arrays` for the generic loop's entries (``self._addr`` its address; the
        arrays it describes are held by ``self._arrays`` for as long as it is used)."""
        self._table = _table_of(self._arrays)
        self._addr = int(self._table.ctypes.data)
        self._before = self._after = None

    def arrays(self) -> tuple:
        """The kernels' tuple (what :func:`know_before` and :func:`know_after` take)."""
        return self._arrays

    def start(self, g0: np.ndarray, v0_ned: np.ndarray) -> None:
        """Before step 0: the true initial velocities (N, 3), NED m/s (the filters start from them)."""
        if self.sensors is not None:
            self._arrays[12][:, 3:] = v0_ned

    def before(self, k: int, g: np.ndarray):
        """Generic loop: ``(configurations for the controller, views argument or None)`` at step ``k``."""
        args = (k, self._addr, np.ascontiguousarray(g, dtype=np.float64))
        if self._before is None:
            self._before = _entry_point(_before_at, args)
        gs = self._before(*args)
        views = (self._arrays[4], self._arrays[7], self._arrays[10]) if self.links is not None else None
        return gs, views

    def after(self, k: int, g, gs, g_ref, src, out) -> None:
        """Generic loop: after the controller's step ``k``; ``out`` (ControlOutput) gets the true errors."""
        f64 = np.ascontiguousarray
        args = (k, self._addr, f64(g, dtype=np.float64), f64(gs, dtype=np.float64),
                f64(g_ref, dtype=np.float64).reshape(1, 4, 4), f64(src, dtype=np.float64),
                f64(out.cmd, dtype=np.float64), f64(out.R_bar, dtype=np.float64), out.pos_err_m, out.att_err_rad)
        if self._after is None:
            self._after = _entry_point(_after_at, args)
        self._after(*args)

    # ------------------------------------------------------------ the recording's side
    def columns(self, rows: int, start: int = 0) -> dict:
        """The recorded columns (name -> (rows - start, N)) of steps ``start .. rows-1``: each parent's
        data age and the fallback flag (links), the estimates' errors (sensors), the controller's
        perceived slot errors. ``start``: a streaming recorder asks for its chunk only."""
        out = {}
        n = self.n
        m = rows - start
        if self.schedule is not None:
            sch = self.schedule
            ages = np.empty((self.M, m, n))
            down = np.empty((m, n))
            _ages(sch.table, sch.edges, sch.down, start, rows, self.dt, ages, down)
            for j in range(self.M):
                out[f"parent{j + 1}_age_s"] = ages[j]
            out["link_down"] = down
        C = self.est.shape[1]
        a = start % C
        if a + m > C:
            raise ValueError(f"steps {start}..{rows - 1} are not one chunk of the recording block ({C} steps)")
        names = KNOWLEDGE_COLUMNS if self.sensors is not None else KNOWLEDGE_COLUMNS[2:]
        for name in names:
            out[name] = self.est[KNOWLEDGE_COLUMNS.index(name), a:a + m]
        if self.sensors is not None and start == self._sq_rows and m > 0:  # each step once, for the summary
            e = self.est[:2, a:a + m]
            self._sq += np.sum(e * e, axis=1)
            self._sq_rows = rows
        return out

    def summary(self, rows: int) -> dict:
        """``summary.json``'s ``links`` and ``estimates`` blocks over the first ``rows`` steps."""
        out = {}
        ids = self.scn.dag.ids
        if self.schedule is not None:
            sch = self.schedule
            stats = sch.edge_stats(rows)
            out["links"] = {
                "message": "formation state message, 49-byte payload (fwformation/links.py)",
                "edges": [{"from": ids[int(p)], "to": ids[int(k)], **st} for (k, p, _j), st in zip(sch.edges, stats)],
                "fallback_s": {ids[k]: round(float(sch.down[:rows, k].sum()) * self.dt, 6)
                               for k in range(self.n) if self.scn.dag.parents[k]},
            }
        if self.sensors is not None and rows:
            if rows <= self.est.shape[1]:  # the block holds every step
                e = self.est[:, :rows]
                pos = [np.sqrt(np.mean(e[_EST_POS, :, k] ** 2)) for k in range(self.n)]
                att = [np.sqrt(np.mean(e[_EST_ATT, :, k] ** 2)) for k in range(self.n)]
            else:  # a ring: the sums of the chunks handed over (the same to rounding, ~1e-16 relative)
                if self._sq_rows < rows:
                    raise ValueError(f"the summary of {rows} steps needs them handed over first ({self._sq_rows} were)")
                pos, att = np.sqrt(self._sq[0] / self._sq_rows), np.sqrt(self._sq[1] / self._sq_rows)
            est = {"agents": {ids[k]: {"est_pos_err_rms_m": float(pos[k]),
                                       "est_att_err_rms_deg": float(np.degrees(att[k]))}
                              for k in range(self.n)}}
            if self.design is not None:
                ks = np.arange(rows // 2, rows)
                est["predicted_est_pos_err_rms_m_2nd_half"] = self.design.position_rms_m(ks)
            out["estimates"] = est
        return out
