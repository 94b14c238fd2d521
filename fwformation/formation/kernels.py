"""The formation controller step compiled with Numba: the same mathematics as
:class:`fwformation.formation.controller.FormationController`, agent by agent in topological
order, in one compiled call per control step.

Why a compiled kernel: the numpy reference implementation is batched per DAG
level, but a level of a chain holds one agent and every SE(3) operation on a
4x4 matrix costs a few microseconds of numpy call overhead; a step of
``paper_10_table1`` takes about 3.5 ms that way. The kernel works on scalars:
vectors are 3-tuples, rotations row-major 9-tuples, configurations (R, p)
pairs, and the 4x4/6x6 products of the reference (inverse, adjoint, the SE(3)
Jacobians and their coupling block) are applied to vectors in closed form, so
nothing is allocated per agent and a controller step costs a fraction of a
microsecond per agent (``tools/bench.py``). Theorem 3 and the saturation are
the scalar kernels of :mod:`fwformation.formation.laws`, which the numpy API
(:mod:`fwformation.formation.control`) wraps too, and so is Theorem 1's slot
attitude (wrapped by :func:`fwformation.formation.feasibility.feasible_attitude`);
for the rest (the virtual parents over the DAG) the numpy controller stays the
readable reference:
``tests/equivalence/test_fastctrl.py`` checks the two agree to 1e-10 on random
states and over whole runs.

Numba compiles on first use and caches the machine code beside this file
(``cache=True``), so only the first run on a machine pays the compile time.
If Numba is missing the simulator falls back to the numpy controller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.errors import SimulationFault
from fwformation.formation import laws as _laws
from fwformation.formation.controller import ControlOutput

__all__ = ["FastFormationController", "integrate", "integrate_one"]

# the scalar SE(3) algebra: the one implementation, shared with fwformation.geometry.lie
from fwformation.geometry.kernels import (  # noqa: E402
    coef_a as _coef_a,
    coef_bc as _coef_bc,
    coef_abc as _coef_abc,
    coef_d as _coef_d,
    coef_q as _coef_q,
    cross as _cross,
    dot as _dot,
    norm as _norm,
    add as _add,
    sub as _sub,
    scale as _scale,
    mv as _mv,
    mtv as _mtv,
    mm as _mm,
    mtm as _mtm,
    rot as _rot,
    pos as _pos,
    vec as _vec,
    store as _store,
    jl as _jl,
    jli as _jli,
    q_apply as _q_apply,
    so3_log as _so3_log,
    se3_log as _se3_log,
    se3_exp as _se3_exp,
    ad_inv as _ad_inv,
    SER as _SER,
    NEAR_PI as _NEAR_PI,
    I3 as _I3,
    Z3 as _Z3,
)


@njit(cache=True, error_model="numpy")
def _control(RL, pL, wL, vL, Ri, pi, Rb, pb, kp, ka, wb, vb, use_xibar, alpha, vmin, vmax, k,
             cmd, raw, active, pe, ae):
    """Theorem 3 and saturation for agent k (:mod:`fwformation.formation.laws`, the one source);
    writes cmd[k], raw[k], active[k], pe[k], ae[k]. ``(wb, vb)`` is the slot's own twist (P-RTI
    feed-forward), used when ``use_xibar``."""
    Ow, Lv, p_CF, Xw = _laws.standard_velocity(RL, pL, wL, vL, Ri, pi, Rb, pb, kp, wb, vb, use_xibar)
    (r0, r1, r2), lx = _laws.nonholonomic(Ow, Lv, ka)
    raw[k, 0] = r0
    raw[k, 1] = r1
    raw[k, 2] = r2
    raw[k, 3] = lx
    raw[k, 4] = 0.0
    raw[k, 5] = 0.0
    c0, c1, c2, v, act = _laws.saturate(r0, r1, r2, lx, alpha, vmin, vmax)
    cmd[k, 0] = c0
    cmd[k, 1] = c1
    cmd[k, 2] = c2
    cmd[k, 3] = v
    cmd[k, 4] = 0.0
    cmd[k, 5] = 0.0
    active[k] = act
    pe[k] = _norm(p_CF)
    ae[k] = _norm(Xw)


# columns of the packed per-agent tables (FastFormationController._ia, ._fa)
_IA_NPAR, _IA_IDENT, _IA_PAR = 0, 1, 2
_FA_PBAR, _FA_PHI, _FA_ALPHA, _FA_VMIN, _FA_VMAX, _FA_CPHI, _FA_SPHI, _FA_LAM = 0, 3, 4, 5, 6, 7, 8, 9


@njit(cache=True, error_model="numpy")
def _parent(g, src, pv, eoff, k, jj, p):
    """Parent ``jj`` of agent ``k`` (agent ``p``) as ``k`` sees it: ``(R, p, omega, v)``. Its present
    configuration and twist (``g``, ``src``), unless a link gives ``k`` its own view of it
    (``pv`` row ``eoff[k] + jj``: R row-major 0-8, p 9-11, omega 12-14, v 15-17, live flag 18)."""
    if pv.shape[0] > 0:
        e = eoff[k] + jj
        if pv[e, 18] == 0.0:
            return ((pv[e, 0], pv[e, 1], pv[e, 2], pv[e, 3], pv[e, 4], pv[e, 5], pv[e, 6], pv[e, 7], pv[e, 8]),
                    (pv[e, 9], pv[e, 10], pv[e, 11]), (pv[e, 12], pv[e, 13], pv[e, 14]), (pv[e, 15], pv[e, 16], pv[e, 17]))
    return _rot(g, p), _pos(g, p), _vec(src, p, 0), _vec(src, p, 3)


@njit(cache=True, error_model="numpy")
def _step(order, ia, fa, cfg, cf, R_prev, rates, g_ref, xi_ref, g, src, cmd, raw, active, pe, ae, R_bar,
          eoff, pv, hold):
    """One control step for every agent; returns -1, or the agent whose slot cannot move.

    ``cfg`` = (root, exact, prti, paper_form, have_prev, write_src) and ``cf`` =
    (kp, ka, dt), packed: every argument costs Numba's dispatcher time. ``src``
    is the parents' twists: measured ones, or ``cmd`` itself (each parent's
    command of this step, written before its children read it), or, with
    ``write_src`` (``prti`` 3, exact), a scratch array this step fills with each
    agent's command less its step correction ``rates[k, 6:12]`` as soon as the
    command is known. ``rates`` is the feed-forward table's row: (N, 3) slot
    rates for ``prti`` 2, (N, 12) for 3. ``g_ref`` is (1, 4, 4); ``R_prev`` the
    previous step's ``R_bar``.

    Links (:mod:`fwformation.sim.knowledge`; empty arrays: none): ``pv`` (E, 19)
    each edge's view of its parent (see :func:`_parent`), ``eoff`` (N,) each
    agent's first edge, ``hold`` (N, 8) ``[flag, command (6), saturated]``: a
    follower whose flag is set flies that command (its fallback) instead of
    the formation law, reports it as its twist, its perceived errors NaN and
    its ``R_bar`` the last one.
    """
    root, exact, prti, paper_form, have_prev = cfg[0], cfg[1] != 0, cfg[2], cfg[3] != 0, cfg[4] != 0
    write_src = cfg[5] != 0
    kp, ka, dt = cf[0], cf[1], cf[2]
    links = pv.shape[0] > 0
    for k in order:
        if k == root:
            _control(_rot(g_ref, 0), _pos(g_ref, 0), (xi_ref[0], xi_ref[1], xi_ref[2]),
                     (xi_ref[3], xi_ref[4], xi_ref[5]), _rot(g, k), _pos(g, k), _I3, _Z3,
                     kp, ka, _Z3, _Z3, False, fa[k, _FA_ALPHA], fa[k, _FA_VMIN], fa[k, _FA_VMAX], k,
                     cmd, raw, active, pe, ae)
            for i in range(3):
                for j in range(3):
                    R_bar[k, i, j] = 1.0 if i == j else 0.0
            if write_src:
                for c in range(6):
                    src[k, c] = cmd[k, c] - rates[k, 6 + c]
            continue
        if links and hold[k, 0] != 0.0:  # the fallback: a command given from outside
            for c in range(6):
                cmd[k, c] = hold[k, 1 + c]
                raw[k, c] = hold[k, 1 + c]
            active[k] = hold[k, 7] != 0.0
            pe[k] = math.nan
            ae[k] = math.nan
            for i in range(3):
                for j in range(3):
                    R_bar[k, i, j] = R_prev[k, i, j] if have_prev else (1.0 if i == j else 0.0)
            if write_src:  # not on its slot: no step correction to take off
                for c in range(6):
                    src[k, c] = cmd[k, c]
            continue
        p0 = ia[k, _IA_PAR]
        RG, pG, xGw, xGv = _parent(g, src, pv, eoff, k, 0, p0)
        for jj in range(1, ia[k, _IA_NPAR]):
            pj = ia[k, _IA_PAR + jj]
            lam = fa[k, _FA_LAM + jj - 1]
            Rj, pjp, xjw, xjv = _parent(g, src, pv, eoff, k, jj, pj)
            Rh = _mtm(RG, Rj)  # h = g_G^-1 g_j
            ph = _mtv(RG, _sub(pjp, pG))
            Xw, Xv = _se3_log(Rh, ph)
            Ew, Ev = _scale(lam, Xw), _scale(lam, Xv)
            RE, pE = _se3_exp(Ew, Ev)
            if exact:
                # xi_h = xi_j - Ad_{h^-1} xi_G; x_dot = J_r(X)^-1 xi_h, J_r(X) = J_l(-X)
                aw, av = _ad_inv(Rh, ph, xGw, xGv)
                hw = _sub(xjw, aw)
                hv = _sub(xjv, av)
                nw, nv = _scale(-1.0, Xw), _scale(-1.0, Xv)
                d = _coef_d(_norm(nw))
                xdw = _jli(nw, hw, d)
                xdv = _jli(nw, _sub(hv, _q_apply(nw, nv, xdw)), d)
                # xi_G <- Ad_{E^-1} xi_G + lam J_r(lam X) x_dot
                bw, bv = _ad_inv(RE, pE, xGw, xGv)
                mw, mv = _scale(-1.0, Ew), _scale(-1.0, Ev)
                b, c = _coef_bc(_norm(mw))
                jw = _jl(mw, xdw, b, c)
                jv = _add(_jl(mw, xdv, b, c), _q_apply(mw, mv, xdw))
                xGw = _add(bw, _scale(lam, jw))
                xGv = _add(bv, _scale(lam, jv))
            else:
                xGw = _add(_scale(1.0 - lam, xGw), _scale(lam, xjw))
                xGv = _add(_scale(1.0 - lam, xGv), _scale(lam, xjv))
            pG = _add(_mv(RG, pE), pG)  # g_G <- g_G E
            RG = _mm(RG, RE)
        pb = _vec(fa, k, _FA_PBAR)
        tx, ty, tz = _add(_cross(xGw, pb), xGv)
        if math.sqrt(tx * tx + ty * ty + tz * tz) < 1e-9:
            return k
        if ia[k, _IA_IDENT]:
            Rb = _I3
        else:  # Theorem 1 (fwformation.formation.laws, the one source)
            Rb, _ct, _st, _cp, _sp = _laws.feasible_attitude(tx, ty, tz, fa[k, _FA_CPHI], fa[k, _FA_SPHI], paper_form)
        for i in range(3):
            for j in range(3):
                R_bar[k, i, j] = Rb[3 * i + j]
        # prti: 0 none (the paper's virtual-leader velocity), 1 finite difference of R_bar, 2 the rigid
        # ideal formation's slot rate, 3 exact (the chord of the exact ideal trajectory over the step)
        use_xb = (prti == 1 and have_prev) or prti >= 2
        wb = _Z3
        vb = _Z3
        if prti == 1 and have_prev:
            r = _so3_log(_mtm(_rot(R_prev, k), Rb))  # R_prev^T R_bar
            wb = (r[0] / dt, r[1] / dt, r[2] / dt)
        elif prti == 2:
            wb = (rates[k, 0], rates[k, 1], rates[k, 2])
        elif prti == 3:
            wb = (rates[k, 0], rates[k, 1], rates[k, 2])
            vb = (rates[k, 3], rates[k, 4], rates[k, 5])
        _control(RG, pG, xGw, xGv, _rot(g, k), _pos(g, k), Rb, pb, kp, ka, wb, vb, use_xb,
                 fa[k, _FA_ALPHA], fa[k, _FA_VMIN], fa[k, _FA_VMAX], k, cmd, raw, active, pe, ae)
        if write_src:
            for c in range(6):
                src[k, c] = cmd[k, c] - rates[k, 6 + c]
    return -1


@njit(cache=True, error_model="numpy")
def _integrate(g, cmd, dt, out):
    for k in range(g.shape[0]):
        RE, pE = _se3_exp((dt * cmd[k, 0], dt * cmd[k, 1], dt * cmd[k, 2]),
                          (dt * cmd[k, 3], dt * cmd[k, 4], dt * cmd[k, 5]))
        R = _rot(g, k)
        _store(out, k, _mm(R, RE), _add(_mv(R, pE), _pos(g, k)))


def _f64(x):
    return np.ascontiguousarray(x, dtype=np.float64)


#: ``_step``'s link arguments when there are no links: no edges, nobody held
_NO_VIEWS = (np.zeros(0, dtype=np.int64), np.zeros((0, 19)), np.zeros((0, 8)))


class FastFormationController:
    """Drop-in replacement for :class:`fwformation.formation.controller.FormationController` (same ``step``).

    ``compiled`` is true: a backend with a compiled lane (:meth:`JSBSimBackend.fast_lane
    <fwformation.backends.jsbsim.backend.JSBSimBackend.fast_lane>`) may run this controller's
    kernels inside it.
    """

    compiled = True

    def __init__(self, scenario):
        self.scn = scenario
        dag = scenario.dag
        n = dag.n
        c = scenario.controller
        m = max(1, max(len(p) for p in dag.parents))
        self.order = np.array(dag.order, dtype=np.int64)
        self.root = int(dag.root)
        # per-agent tables, packed to keep the compiled call's argument list short
        ia = np.zeros((n, _IA_PAR + m), dtype=np.int64)
        fa = np.zeros((n, _FA_LAM + max(1, m - 1)))
        lims = [scenario.limits_of(k) for k in range(n)]
        for k, (p, a, lim) in enumerate(zip(dag.parents, scenario.agents, lims)):
            ia[k, _IA_NPAR] = len(p)
            ia[k, _IA_IDENT] = a.attitude == "identity"
            ia[k, _IA_PAR:_IA_PAR + len(p)] = p
            fa[k, _FA_PBAR:_FA_PBAR + 3] = a.offset_m
            fa[k, _FA_PHI] = a.phi_bar_rad
            fa[k, _FA_CPHI] = np.cos(a.phi_bar_rad)
            fa[k, _FA_SPHI] = np.sin(a.phi_bar_rad)
            fa[k, _FA_ALPHA] = lim.alpha_radps if lim else np.inf
            fa[k, _FA_VMIN] = lim.v_min_mps if lim else -np.inf
            fa[k, _FA_VMAX] = lim.v_max_mps if lim else np.inf
            fa[k, _FA_LAM:_FA_LAM + len(a.weights)] = a.weights
        self._ia, self._fa = ia, fa
        self.kp, self.ka = float(c.kp), float(c.ka)
        self.exact = c.virtual_parent_twist == "exact"
        self.prti = {"none": 0, "finite_difference": 1, "ideal": 2, "exact": 3}[c.prti_feedforward]
        self.paper_form = c.attitude_form == "paper"
        self.dt = float(scenario.dt_s)
        self.n = n
        self.reset()

    def reset(self):
        """Forget the previous step (the slots' last rotations and rates) so the next :meth:`step` starts a run afresh."""
        self._R_prev = np.zeros((self.n, 3, 3))
        self._zero_rates = np.zeros((self.n, 12))
        self._cfg = np.array([self.root, self.exact, self.prti, self.paper_form, False, False], dtype=np.int64)
        self._cf = np.array([self.kp, self.ka, self.dt])

    def step(self, g_ref, xi_ref, g, xi_measured=None, slot_rates=None, views=None) -> ControlOutput:
        """As :meth:`fwformation.formation.controller.FormationController.step`; ``views`` ``(eoff, pv, hold)``: see :func:`_step`."""
        n = self.n
        eoff, pv, hold = _NO_VIEWS if views is None else views
        cmd = np.empty((n, 6))
        raw = np.empty((n, 6))
        active = np.empty(n, dtype=np.bool_)
        pe = np.empty(n)
        ae = np.empty(n)
        R_bar = np.empty((n, 3, 3))
        write_src = self.prti == 3 and slot_rates is not None and xi_measured is None
        if xi_measured is not None:
            src = _f64(xi_measured)
        elif write_src:
            src = np.empty((n, 6))
        else:
            src = cmd
        self._cfg[5] = write_src
        rates = self._zero_rates if slot_rates is None else _f64(slot_rates)
        bad = _step(self.order, self._ia, self._fa, self._cfg, self._cf, self._R_prev, rates,
                    _f64(g_ref).reshape(1, 4, 4), _f64(xi_ref), _f64(g), src, cmd, raw, active, pe, ae, R_bar,
                    eoff, pv, hold)
        if bad >= 0:
            raise SimulationFault(
                "omega_L x p_bar + v_L = 0: the slot does not move, no fixed-wing attitude is feasible",
                self.scn.agents[bad].id,
            )
        self._R_prev = R_bar
        self._cfg[4] = True  # have_prev
        return ControlOutput(cmd, raw, active, pe, ae, R_bar, src if write_src else None)


def integrate(g: np.ndarray, cmd: np.ndarray, dt: float) -> np.ndarray:
    """``g_k exp(dt cmd_k^)`` for every agent, compiled: (N, 4, 4), (N, 6) -> (N, 4, 4)."""
    out = np.empty_like(g, dtype=np.float64)
    _integrate(_f64(g), _f64(cmd), float(dt), out)
    return out


@njit(cache=True, error_model="numpy")
def _integrate_one(g, xi, dt, out):
    RE, pE = _se3_exp((dt * xi[0], dt * xi[1], dt * xi[2]), (dt * xi[3], dt * xi[4], dt * xi[5]))
    R = (g[0, 0], g[0, 1], g[0, 2], g[1, 0], g[1, 1], g[1, 2], g[2, 0], g[2, 1], g[2, 2])
    Rn = _mm(R, RE)
    pn = _add(_mv(R, pE), (g[0, 3], g[1, 3], g[2, 3]))
    for i in range(3):
        out[i, 0] = Rn[3 * i]
        out[i, 1] = Rn[3 * i + 1]
        out[i, 2] = Rn[3 * i + 2]
        out[i, 3] = pn[i]
        out[3, i] = 0.0
    out[3, 3] = 1.0


def integrate_one(g: np.ndarray, xi: np.ndarray, dt: float) -> np.ndarray:
    """``g exp(dt xi^)`` for one configuration: (4, 4), (6,) -> (4, 4) (the reference's step)."""
    out = np.empty((4, 4))
    _integrate_one(_f64(g), _f64(xi), float(dt), out)
    return out
