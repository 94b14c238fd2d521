"""The formation controller step compiled with Numba: the same mathematics as
:class:`fwformation.sim.FormationController`, agent by agent in topological
order, in one compiled call per control step.

Why a compiled kernel: the numpy reference implementation is batched per DAG
level, but a level of a chain holds one agent and every SE(3) operation on a
4x4 matrix costs a few microseconds of numpy call overhead; a step of
``paper_10_table1`` took about 3.5 ms. Compiled scalar code does the same work
in a few microseconds per agent (see ``tools/bench.py``). The numpy version
stays the documented API and the reference: ``tests/test_fastctrl.py`` checks
the two agree to 1e-10 on random states and over whole runs.

Numba compiles on first use and caches the machine code beside this file
(``cache=True``), so only the first run on a machine pays the compile time.
If Numba is missing the simulator falls back to the numpy controller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .sim import ControlOutput, SimulationFault

__all__ = ["FastFormationController"]

_SER = 0.2  # same series switch as fwformation.lie
_NEAR_PI = 2.6


@njit(cache=True)
def _coef_abcd(t):
    if t < _SER:
        t2 = t * t
        a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72)))
        b = 0.5 - t2 / 24 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))
        c = 1 / 6 - t2 / 120 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))
        d = 1 / 12 + t2 / 720 + t2**2 / 30240 + t2**3 / 1209600 + t2**4 / 47900160
    else:
        s, co = math.sin(t), math.cos(t)
        a = s / t
        b = (1 - co) / (t * t)
        c = (t - s) / (t * t * t)
        d = 1 / (t * t) - s / (2 * t * (1 - co))
    return a, b, c, d


@njit(cache=True)
def _coef_q(t):
    if t < _SER:
        t2 = t * t
        c1 = 1 / 6 - t2 / 120 + t2**2 / 5040 - t2**3 / 362880 + t2**4 / 39916800
        c2 = 1 / 24 - t2 / 720 + t2**2 / 40320 - t2**3 / 3628800 + t2**4 / 479001600
        c3 = 1 / 120 - t2 / 2520 + t2**2 / 120960 - t2**3 / 9979200 + t2**4 / 1245404160
    else:
        s, co = math.sin(t), math.cos(t)
        c1 = (t - s) / t**3
        c2 = (t * t + 2 * co - 2) / (2 * t**4)
        c3 = (2 * t - 3 * s + t * co) / (2 * t**5)
    return c1, c2, c3


@njit(cache=True)
def _hat(w):
    W = np.zeros((3, 3))
    W[0, 1], W[0, 2] = -w[2], w[1]
    W[1, 0], W[1, 2] = w[2], -w[0]
    W[2, 0], W[2, 1] = -w[1], w[0]
    return W


@njit(cache=True)
def _norm3(w):
    return math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])


@njit(cache=True)
def _so3_log(R):
    ax = np.empty(3)
    ax[0] = 0.5 * (R[2, 1] - R[1, 2])
    ax[1] = 0.5 * (R[0, 2] - R[2, 0])
    ax[2] = 0.5 * (R[1, 0] - R[0, 1])
    s = _norm3(ax)
    cth = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    th = math.atan2(s, cth)
    if th <= _NEAR_PI:
        a = _coef_abcd(th)[0]
        return ax / a
    S = 0.5 * (R + R.T)
    for i in range(3):
        S[i, i] -= cth
    j = 0
    for i in range(1, 3):
        if S[i, i] > S[j, j]:
            j = i
    den = math.sqrt(max((1.0 - cth) * S[j, j], 1e-300))
    n = S[:, j] / den
    if n[0] * ax[0] + n[1] * ax[1] + n[2] * ax[2] < 0:
        n = -n
    return th * n


@njit(cache=True)
def _se3_exp(xi):
    w = xi[:3]
    a, b, c, _ = _coef_abcd(_norm3(w))
    W = _hat(w)
    W2 = W @ W
    g = np.eye(4)
    V = np.eye(3) + b * W + c * W2
    g[:3, :3] = np.eye(3) + a * W + b * W2
    g[:3, 3] = V @ xi[3:]
    return g


@njit(cache=True)
def _se3_log(g):
    out = np.empty(6)
    w = _so3_log(g[:3, :3].copy())
    d = _coef_abcd(_norm3(w))[3]
    W = _hat(w)
    Vi = np.eye(3) - 0.5 * W + d * (W @ W)
    out[:3] = w
    out[3:] = Vi @ g[:3, 3]
    return out


@njit(cache=True)
def _inv(g):
    h = np.eye(4)
    Rt = g[:3, :3].T.copy()
    h[:3, :3] = Rt
    h[:3, 3] = -(Rt @ g[:3, 3])
    return h


@njit(cache=True)
def _ad(g, xi):
    """Ad_g xi = (R w, p x R w + R v)."""
    R = g[:3, :3]
    p = g[:3, 3]
    out = np.empty(6)
    Rw = R @ xi[:3]
    Rv = R @ xi[3:]
    out[:3] = Rw
    out[3] = p[1] * Rw[2] - p[2] * Rw[1] + Rv[0]
    out[4] = p[2] * Rw[0] - p[0] * Rw[2] + Rv[1]
    out[5] = p[0] * Rw[1] - p[1] * Rw[0] + Rv[2]
    return out


@njit(cache=True)
def _q_block(w, v):
    c1, c2, c3 = _coef_q(_norm3(w))
    W, P = _hat(w), _hat(v)
    WP, PW = W @ P, P @ W
    WPW = WP @ W
    W2 = W @ W
    return 0.5 * P + c1 * (WP + PW + WPW) + c2 * (W2 @ P + P @ W2 - 3.0 * WPW) + c3 * (WPW @ W + W @ WPW)


@njit(cache=True)
def _jr(xi):
    """SE(3) right Jacobian J_r(xi) = J_l(-xi)."""
    w, v = -xi[:3], -xi[3:]
    _, b, c, _ = _coef_abcd(_norm3(w))
    W = _hat(w)
    J = np.eye(3) + b * W + c * (W @ W)
    out = np.zeros((6, 6))
    out[:3, :3] = J
    out[3:, 3:] = J
    out[3:, :3] = _q_block(w, v)
    return out


@njit(cache=True)
def _jr_inv(xi):
    w, v = -xi[:3], -xi[3:]
    d = _coef_abcd(_norm3(w))[3]
    W = _hat(w)
    Ji = np.eye(3) - 0.5 * W + d * (W @ W)
    out = np.zeros((6, 6))
    out[:3, :3] = Ji
    out[3:, 3:] = Ji
    out[3:, :3] = -(Ji @ _q_block(w, v) @ Ji)
    return out


@njit(cache=True)
def _euler_R(phi, th, psi):
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    R = np.empty((3, 3))
    R[0, 0] = cp * ct
    R[0, 1] = -sp * cf + cp * st * sf
    R[0, 2] = sp * sf + cp * st * cf
    R[1, 0] = sp * ct
    R[1, 1] = cp * cf + sp * st * sf
    R[1, 2] = -cp * sf + sp * st * cf
    R[2, 0] = -st
    R[2, 1] = ct * sf
    R[2, 2] = ct * cf
    return R


@njit(cache=True)
def _control(gL, xiL, gi, gbar, kp, ka, xibar, use_xibar, alpha, vmin, vmax, cmd, raw):
    """Theorem 3 and saturation; writes cmd and raw; returns (active, pos_err, att_err)."""
    gLF = _inv(gL) @ gi
    gCF = _inv(gbar) @ gLF
    X = _se3_log(gCF)
    Xi = -kp * X + _ad(_inv(gLF), xiL)
    if use_xibar:
        Xi += _ad(_inv(gCF), xibar)
    lx, ly, lz = Xi[3], Xi[4], Xi[5]
    raw[0] = Xi[0]
    raw[1] = Xi[1] + ka * math.atan2(-lz, lx)
    raw[2] = Xi[2] + ka * math.atan2(ly, lx)
    raw[3] = lx
    raw[4] = 0.0
    raw[5] = 0.0
    wn = _norm3(raw[:3])
    active = False
    scale = 1.0
    if wn > alpha:
        scale = alpha / wn
        active = True
    for q in range(3):
        cmd[q] = raw[q] * scale
    v = min(max(lx, vmin), vmax)
    if v != lx:
        active = True
    cmd[3] = v
    cmd[4] = 0.0
    cmd[5] = 0.0
    pe = _norm3(gCF[:3, 3])
    ae = _norm3(_so3_log(gCF[:3, :3].copy()))
    return active, pe, ae


@njit(cache=True)
def _step(order, root, nparents, parents, lambdas, pbar, phi, ident, alpha, vmin, vmax,
          kp, ka, exact, prti, paper_form, dt, have_prev, R_prev,
          g_ref, xi_ref, g, src_measured, use_measured,
          cmd, raw, active, pe, ae, R_bar):
    """One control step for every agent; returns -1, or the agent whose slot cannot move."""
    n = g.shape[0]
    xibar = np.zeros(6)
    for k in order:
        if k == root:
            gbar = np.eye(4)
            a, p, e = _control(g_ref, xi_ref, g[k], gbar, kp, ka, xibar, False,
                               alpha[k], vmin[k], vmax[k], cmd[k], raw[k])
            active[k], pe[k], ae[k] = a, p, e
            for i in range(3):
                for j in range(3):
                    R_bar[k, i, j] = 1.0 if i == j else 0.0
            continue
        p0 = parents[k, 0]
        gG = g[p0].copy()
        xG = src_measured[p0].copy() if use_measured else cmd[p0].copy()
        for jj in range(1, nparents[k]):
            pj = parents[k, jj]
            lam = lambdas[k, jj - 1]
            xj = src_measured[pj] if use_measured else cmd[pj]
            h = _inv(gG) @ g[pj]
            X = _se3_log(h)
            E = _se3_exp(lam * X)
            if exact:
                xi_h = xj - _ad(_inv(h), xG)
                xdot = _jr_inv(X) @ xi_h
                xG = _ad(_inv(E), xG) + lam * (_jr(lam * X) @ xdot)
            else:
                xG = (1.0 - lam) * xG + lam * xj
            gG = gG @ E
        pb = pbar[k]
        tx = xG[1] * pb[2] - xG[2] * pb[1] + xG[3]
        ty = xG[2] * pb[0] - xG[0] * pb[2] + xG[4]
        tz = xG[0] * pb[1] - xG[1] * pb[0] + xG[5]
        if math.sqrt(tx * tx + ty * ty + tz * tz) < 1e-9:
            return k
        if ident[k]:
            Rb = np.eye(3)
        else:
            if paper_form:
                psi = math.atan(ty / tx) if tx != 0.0 else math.copysign(math.pi / 2, ty)
                den = math.cos(psi) * tx + math.sin(psi) * ty
                th = -math.atan(tz / den) if den != 0.0 else -math.copysign(math.pi / 2, tz)
            else:
                psi = math.atan2(ty, tx)
                th = math.atan2(-tz, math.sqrt(tx * tx + ty * ty))
            Rb = _euler_R(phi[k], th, psi)
        R_bar[k] = Rb
        gbar = np.eye(4)
        gbar[:3, :3] = Rb
        gbar[:3, 3] = pb
        use_xb = False
        if prti and have_prev:
            xibar[:3] = _so3_log(R_prev[k].T @ Rb) / dt
            xibar[3:] = 0.0
            use_xb = True
        a, p, e = _control(gG, xG, g[k], gbar, kp, ka, xibar, use_xb,
                           alpha[k], vmin[k], vmax[k], cmd[k], raw[k])
        active[k], pe[k], ae[k] = a, p, e
    return -1


@njit(cache=True)
def _integrate(g, cmd, dt, out):
    for k in range(g.shape[0]):
        out[k] = g[k] @ _se3_exp(dt * cmd[k])


class FastFormationController:
    """Drop-in replacement for :class:`fwformation.sim.FormationController` (same ``step``)."""

    def __init__(self, scenario):
        self.scn = scenario
        dag = scenario.dag
        n = dag.n
        c = scenario.controller
        m = max(1, max(len(p) for p in dag.parents))
        self.order = np.array(dag.order, dtype=np.int64)
        self.root = int(dag.root)
        self.nparents = np.array([len(p) for p in dag.parents], dtype=np.int64)
        self.parents = np.zeros((n, m), dtype=np.int64)
        self.lambdas = np.zeros((n, max(1, m - 1)))
        for k, p in enumerate(dag.parents):
            self.parents[k, : len(p)] = p
            w = scenario.agents[k].weights
            self.lambdas[k, : len(w)] = w
        self.pbar = np.array([a.offset_m for a in scenario.agents], dtype=float)
        self.phi = np.array([a.phi_bar_rad for a in scenario.agents], dtype=float)
        self.ident = np.array([a.attitude == "identity" for a in scenario.agents])
        lims = [scenario.limits_of(k) for k in range(n)]
        self.alpha = np.array([l.alpha_radps if l else np.inf for l in lims])
        self.vmin = np.array([l.v_min_mps if l else -np.inf for l in lims])
        self.vmax = np.array([l.v_max_mps if l else np.inf for l in lims])
        self.kp, self.ka = float(c.kp), float(c.ka)
        self.exact = c.virtual_parent_twist == "exact"
        self.prti = c.prti_feedforward == "finite_difference"
        self.paper_form = c.attitude_form == "paper"
        self.dt = float(scenario.dt_s)
        self.n = n
        self._none6 = np.zeros((n, 6))
        self.reset()

    def reset(self):
        self._R_prev = np.zeros((self.n, 3, 3))
        self._have_prev = False

    def step(self, g_ref, xi_ref, g, xi_measured=None) -> ControlOutput:
        n = self.n
        cmd = np.zeros((n, 6))
        raw = np.zeros((n, 6))
        active = np.zeros(n, dtype=np.bool_)
        pe = np.zeros(n)
        ae = np.zeros(n)
        R_bar = np.zeros((n, 3, 3))
        use_meas = xi_measured is not None
        bad = _step(self.order, self.root, self.nparents, self.parents, self.lambdas, self.pbar, self.phi,
                    self.ident, self.alpha, self.vmin, self.vmax, self.kp, self.ka, self.exact, self.prti,
                    self.paper_form, self.dt, self._have_prev, self._R_prev,
                    np.ascontiguousarray(g_ref, dtype=float), np.ascontiguousarray(xi_ref, dtype=float),
                    np.ascontiguousarray(g, dtype=float),
                    np.ascontiguousarray(xi_measured, dtype=float) if use_meas else self._none6, use_meas,
                    cmd, raw, active, pe, ae, R_bar)
        if bad >= 0:
            raise SimulationFault(
                "omega_L x p_bar + v_L = 0: the slot does not move, no fixed-wing attitude is feasible",
                self.scn.agents[bad].id,
            )
        self._R_prev = R_bar
        self._have_prev = True
        return ControlOutput(cmd, raw, active, pe, ae, R_bar)


def integrate(g: np.ndarray, cmd: np.ndarray, dt: float) -> np.ndarray:
    """``g_k exp(dt cmd_k^)`` for every agent, compiled: (N, 4, 4), (N, 6) -> (N, 4, 4)."""
    out = np.empty_like(g)
    _integrate(np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(cmd, dtype=float), float(dt), out)
    return out
