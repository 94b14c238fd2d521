"""The JSBSim co-simulation's fast lane: between two rounds of ``run()``, one compiled call.

:func:`fwformation.sim.simulate` is the one loop for every backend, and in
it each control step costs a controller call, a backend call (three compiled
kernels and the Python around them) and a dozen small array writes for the
recorder: about 35 µs at N = 10, most of it Python, against JSBSim's own
~45 µs for ten small aircraft. When the JSBSim backend runs the compiled
``path`` inner loop with direct property I/O and nobody needs the state
between steps (no ``on_step`` hook), ``simulate`` hands the loop to
:func:`run_lane` instead: the Python that is left per FDM step is the FDMs'
``run()`` calls (as in a bare JSBSim loop) and one call of :func:`_tick`, which

1. reads every aircraft's state through the node pointers, carries the path
   frames, scans for faults (:func:`fwformation.fastap.direct_after_run`);
2. at the end of a control step: assembles the agents' state, advances the
   reference (and a virtual root), checks it is finite, runs the formation
   controller for the next step (:func:`fwformation.fastctrl._step`) and
   records the row;
3. runs the inner loop and writes the surfaces for the next FDM step.

The arithmetic is the same kernels' in the same order, so a run in the lane
is bit-identical to the same run through ``simulate``'s generic loop
(``tests/test_fastlane.py``). ``FGFDMExec::Run`` stays a Python call, where
the bindings turn a C++ exception into a Python one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .fastap import (C_V, assemble_state, direct_autopilot_write, direct_after_run)
from .fastctrl import _integrate_one, _step

__all__ = ["run_lane", "LANE_OK", "LANE_DONE", "LANE_BACKEND_FAULT", "LANE_NOT_FINITE", "LANE_INFEASIBLE"]

LANE_OK, LANE_DONE, LANE_BACKEND_FAULT, LANE_NOT_FINITE, LANE_INFEASIBLE = 0, 1, 2, 3, 4

# ctr (int64): step k, substep s, rows recorded, FDM steps per control step, last step K, rates table start,
# agent of a fault, root, path mode, measured parent twists, virtual root
_K, _S, _ROWS, _KSUB, _KLAST, _RSTART, _WHO, _ROOT, _PATH, _MEAS, _VIRT = range(11)


@njit(cache=True, error_model="numpy")
def _control_and_record(ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                        g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all):
    """Step ``ctr[_K]``'s controller on the state ``g`` and its row; returns a LANE_ code."""
    k = ctr[_K]
    n = g.shape[0]
    for i in range(n):
        for a in range(4):
            for b in range(4):
                if not math.isfinite(g[i, a, b]):
                    ctr[_WHO] = i
                    return LANE_NOT_FINITE
    src = xi if ctr[_MEAS] else cmd
    bad = _step(order, ia, fa, cfg, cf, R_prev, rates[k - ctr[_RSTART]], g_ref, xi_ref[k], g, src,
                cmd, craw, active, pe, ae, R_bar)
    if bad >= 0:
        ctr[_WHO] = bad
        return LANE_INFEASIBLE
    for i in range(n):
        for a in range(3):
            for b in range(3):
                R_prev[i, a, b] = R_bar[i, a, b]
    cfg[4] = 1
    for i in range(n):
        for a in range(4):
            for b in range(4):
                g_all[k, i, a, b] = g[i, a, b]
        for c in range(6):
            cmd_all[k, i, c] = cmd[i, c]
        act_all[k, i] = active[i]
        pe_all[k, i] = pe[i]
        ae_all[k, i] = ae[i]
        for c in range(ex.shape[1]):
            ex_all[k, i, c] = ex[i, c]
    ctr[_ROWS] = k + 1
    return LANE_DONE if k == ctr[_KLAST] else LANE_OK


@njit(cache=True)
def _flown_commands(cmd, flown, cmd_f):
    for j in range(flown.shape[0]):
        for c in range(6):
            cmd_f[j, c] = cmd[flown[j], c]


@njit(cache=True, error_model="numpy")
def _assemble(ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin_ecef, ecef_to_ned,
              g_m, xi_m, ex_m, g_virtual, g, xi, ex):
    """The agents' state (g, xi, ex) from the aircraft's (and a virtual root's)."""
    m = flown.shape[0]
    wx = np.empty(m)
    for j in range(m):
        wx[j] = cmd_f[j, 0]
    c = cols_state
    assemble_state(raw, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], R_path, a_est, wx, surf,
                   origin_ecef, ecef_to_ned, ctr[_PATH] == 1, g_m, xi_m, ex_m)
    for j in range(m):
        i = flown[j]
        for a in range(4):
            for b in range(4):
                g[i, a, b] = g_m[j, a, b]
        for q in range(6):
            xi[i, q] = xi_m[j, q]
        for q in range(ex_m.shape[1]):
            ex[i, q] = ex_m[j, q]
    if ctr[_VIRT]:
        r = ctr[_ROOT]
        out = np.empty((4, 4))
        _integrate_one(g_virtual, cmd[r], fpar[2], out)
        for a in range(4):
            for b in range(4):
                g_virtual[a, b] = out[a, b]
                g[r, a, b] = out[a, b]
        for q in range(6):
            xi[r, q] = cmd[r, q]


@njit(cache=True, error_model="numpy")
def _tick(ctr, fpar, get_fn, set_fn, rptr, wptr, raw, cols, cols_state, v_prev, a_est, R_path, alpha_stall, overspeed,
          gains, lims, trims, integ, surf, cmd_f, flown, origin_ecef, ecef_to_ned, g_m, xi_m, ex_m, g_virtual,
          order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae, g_ref, xi_ref, rates, g, xi, ex,
          g_all, cmd_all, act_all, pe_all, ae_all, ex_all):
    """After the FDMs' ``run()``: see the module docstring. Returns a LANE_ code."""
    h, tau, dt = fpar[0], fpar[1], fpar[2]
    more = ctr[_S] + 1 < ctr[_KSUB]
    code = direct_after_run(get_fn, set_fn, rptr, wptr, raw, cols, v_prev, a_est, R_path, h, tau, alpha_stall,
                            overspeed, cmd_f, gains, lims, trims, integ, surf, more)
    if code != 0:
        return LANE_BACKEND_FAULT
    if more:
        ctr[_S] += 1
        return LANE_OK
    # the control step is complete: the new state, the reference, the next command
    _assemble(ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin_ecef, ecef_to_ned,
              g_m, xi_m, ex_m, g_virtual, g, xi, ex)
    k = ctr[_K]
    out = np.empty((4, 4))
    _integrate_one(g_ref[0], xi_ref[k], dt, out)
    for a in range(4):
        for b in range(4):
            g_ref[0, a, b] = out[a, b]
    ctr[_K] = k + 1
    ctr[_S] = 0
    if ctr[_K] - ctr[_RSTART] >= rates.shape[0]:
        return LANE_OK  # the caller refills the slot-rate table, then calls _begin_step
    return _begin_step(ctr, fpar, set_fn, wptr, raw, cols, a_est, R_path, gains, lims, trims, integ, surf,
                       cmd_f, flown, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                       g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all)


@njit(cache=True, error_model="numpy")
def _begin_step(ctr, fpar, set_fn, wptr, raw, cols, a_est, R_path, gains, lims, trims, integ, surf,
                cmd_f, flown, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all):
    """Controller and row of step ``ctr[_K]``, then the first FDM step's inner loop and write."""
    code = _control_and_record(ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                               g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all)
    if code != LANE_OK:
        return code
    _flown_commands(cmd, flown, cmd_f)
    direct_autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, fpar[0], surf)
    return LANE_OK


def run_lane(backend, ctrl, state, g_ref, xi_ref, rates_at, rec, progress=None):
    """Fly the whole run in the lane; returns ``(rows recorded, error)``.

    ``backend`` is a started :class:`~fwformation.backends.jsbsim.JSBSimBackend`
    whose ``lane_ready`` is true, ``ctrl`` a fresh
    :class:`~fwformation.fastctrl.FastFormationController`, ``state`` the
    backend's first state, ``g_ref`` the reference's first pose,
    ``rates_at(k) -> (table, start)`` the slot-rate table (T, N, 3) that holds
    step ``k`` from row ``start``, and ``rec`` the recorder's arrays
    ``(g_all, cmd_all, act_all, pe_all, ae_all, ex_all)``, filled row by row.
    ``error`` is None, the :class:`~fwformation.sim.SimulationFault` that ended
    the run, or the KeyboardInterrupt; the rows recorded before it are kept.
    """
    from .sim import SimulationFault

    be = backend
    n, m = be.n, be.m
    K = rec[0].shape[0] - 1
    g = np.array(state.g, dtype=np.float64)
    xi = np.zeros((n, 6)) if state.xi is None else np.array(state.xi, dtype=np.float64)
    ex = np.array(state.extras.values, dtype=np.float64)
    get_fn, set_fn, rptr, wptr = be._direct
    gains, lims, trims, integ = be._ap
    table, start = rates_at(0)
    ctr = np.zeros(11, dtype=np.int64)
    ctr[_KSUB], ctr[_KLAST], ctr[_RSTART] = be.k, K, start
    ctr[_ROOT] = be.scn.dag.root
    ctr[_PATH] = be.kind == "path"
    ctr[_MEAS] = be.scn.backend.parent_twist == "measured"
    ctr[_VIRT] = be.virtual
    fpar = np.array([be.h, be.tau_s, be.dt])
    flown = np.array(be.flown, dtype=np.int64)
    cmd_f = np.zeros((m, 6))
    g_m, xi_m, ex_m = np.empty((m, 4, 4)), np.empty((m, 6)), np.empty((m, ex.shape[1]))
    g_virtual = np.array(be.g_virtual, dtype=np.float64)
    cl = (ctrl.order, ctrl._ia, ctrl._fa, ctrl._cfg.copy(), ctrl._cf, ctrl._R_prev.copy(), np.zeros((n, 3, 3)),
          np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(n, dtype=np.bool_), np.zeros(n), np.zeros(n))
    g_ref = np.array(g_ref, dtype=np.float64).reshape(1, 4, 4)
    bk = (be.raw, be.cols_fused, be.cols_state, be.v_prev, be.a_est, be.R_path, be.alpha_stall, be.overspeed,
          gains, lims, trims, integ, be.surf, cmd_f, flown, be._origin_ecef, be._ecef_to_ned, g_m, xi_m, ex_m, g_virtual)
    head = (be.raw, be.cols_fused, be.a_est, be.R_path, gains, lims, trims, integ, be.surf, cmd_f, flown)

    def begin():
        return _begin_step(ctr, fpar, set_fn, wptr, *head, *cl, g_ref, xi_ref, table, g, xi, ex, *rec)

    runs = be._runs
    try:
        code = begin()
        done = int(ctr[_ROWS])
        while code == LANE_OK:
            for run in runs:
                run()
            code = _tick(ctr, fpar, get_fn, set_fn, rptr, wptr, *bk, *cl, g_ref, xi_ref, table, g, xi, ex, *rec)
            if code == LANE_OK and ctr[_S] == 0 and ctr[_K] - ctr[_RSTART] >= table.shape[0]:
                table, start = rates_at(int(ctr[_K]))
                ctr[_RSTART] = start
                code = begin()
            if progress is not None and ctr[_ROWS] - done >= 100:
                progress(int(ctr[_ROWS] - done))
                done = int(ctr[_ROWS])
        if code == LANE_BACKEND_FAULT:
            be._check_faults()  # raises, saying what and who
        ids = be.scn.dag.ids
        if code == LANE_NOT_FINITE:
            raise SimulationFault("the state is not finite (NaN)", ids[int(ctr[_WHO])])
        if code == LANE_INFEASIBLE:
            raise SimulationFault(
                "omega_L x p_bar + v_L = 0: the slot does not move, no fixed-wing attitude is feasible",
                ids[int(ctr[_WHO])])
    except (SimulationFault, KeyboardInterrupt) as exc:
        return int(ctr[_ROWS]), exc
    return int(ctr[_ROWS]), None
