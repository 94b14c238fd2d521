"""The JSBSim co-simulation's fast lane: between two rounds of ``run()``, one compiled call.

:func:`fwformation.sim.loop.simulate` is the one loop for every backend, and in
it each control step costs a controller call, a backend call (three compiled
kernels and the Python around them) and a dozen small array writes for the
recorder: about 35 µs at N = 10, most of it Python, against JSBSim's own
~45 µs for ten small aircraft. When the JSBSim backend runs the compiled
``path`` inner loop with direct property I/O and nobody needs the state
between steps (no ``on_step`` hook), ``simulate`` hands the loop to
:func:`run_lane` instead: the Python that is left per FDM step is the FDMs'
``run()`` calls (as in a bare JSBSim loop) and one call of the compiled entry
point (``_entry``, below, generated from :data:`ARGS`) into :func:`_tick`, which

1. reads every aircraft's state through the node pointers, carries the path
   frames, scans for faults (:func:`fwformation.backends.jsbsim.kernels.direct_after_run`);
2. at the end of a control step: assembles the agents' state, advances the
   reference (and a virtual root), checks it is finite, runs the formation
   controller for the next step (:func:`fwformation.formation.kernels._step`) and
   records the row;
3. runs the inner loop and writes the surfaces for the next FDM step.

The arithmetic is the same kernels' in the same order, so a run in the lane
is bit-identical to the same run through ``simulate``'s generic loop
(``tests/equivalence/test_fastlane.py``). ``FGFDMExec::Run`` stays a Python call, where
the bindings turn a C++ exception into a Python one.
"""

from __future__ import annotations

import math
from time import perf_counter

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.backends.atmosphere import wind_update
from fwformation.backends.jsbsim.direct_io import read_nodes, write_nodes
from fwformation.backends.jsbsim.kernels import C_EULER, C_V, assemble_state, direct_after_run, direct_autopilot_write
from fwformation.formation.kernels import _integrate_one, _step
from fwformation.sim.argtable import b1 as _b1, b2 as _b2, f1 as _f1, f2 as _f2, f3 as _f3, f4 as _f4, g4 as _g4  # noqa: F401
from fwformation.sim.argtable import i1 as _i1, i2 as _i2, table  # noqa: F401  - the readers the generated entry calls
from fwformation.sim.airmass import N_PAR, N_ST, air_advance, air_frame, air_twist, recovery_throttle
from fwformation.sim.recorder import ROWS_SLOT
from fwformation.sim.knowledge import _KI_ACTIVE, _KI_ATT, _KI_GNSS, inner_loop_inputs, know_after, know_before

__all__ = ["run_lane"]

# what the compiled calls return: go on (an FDM step inside a control step, or a step begun), the last row
# is recorded, a backend fault, a non-finite state, an infeasible slot, a control step completed and the
# next one begun, the feed-forward and reference tables must be refilled before the next step begins, a row
# that does not fit the recorder's buffer (a bug: the caller hands the buffer off before it is full)
LANE_OK, LANE_DONE, LANE_BACKEND_FAULT, LANE_NOT_FINITE, LANE_INFEASIBLE, LANE_ROW, LANE_REFILL, LANE_OVERFLOW = range(8)

# ctr (int64): step k, substep s, rows recorded, FDM steps per control step, last step K, tables' start step,
# agent of a fault, root, path mode, measured parent twists, virtual root, the step in the recorder buffer's row 0
_K, _S, _ROWS, _KSUB, _KLAST, _RSTART, _WHO, _ROOT, _PATH, _MEAS, _VIRT, _ROW0 = range(12)
assert _ROWS == ROWS_SLOT  # the recorder reads the steps recorded there (Recorder.rows_now)


@njit(cache=True, error_model="numpy")
def _control_and_record(ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                        g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt, src_ff,
                        air_par, air_st, air_xi, air_g, air_xc):
    """Step ``ctr[_K]``'s controller on the state ``g`` and its row; returns a LANE_ code.
    ``kt``: the links' and estimators' arrays (fwformation.sim.knowledge; inactive: none); ``src_ff`` (N, 6):
    the scratch the exact P-RTI feed-forward's reported twists go to (allocated once per run, not per step);
    ``air_*``: the root's air-mass reference (fwformation.sim.airmass), its twist of the step in ``air_xi``, the
    reference and twist its law is given in ``air_g`` (1, 4, 4) and ``air_xc``."""
    k = ctr[_K]
    n = g.shape[0]
    r = k - ctr[_ROW0]  # the row of the recorder's buffer
    if r < 0 or r >= g_all.shape[0]:
        return LANE_OVERFLOW
    for i in range(n):
        for a in range(4):
            for b in range(4):
                if not math.isfinite(g[i, a, b]):
                    ctr[_WHO] = i
                    return LANE_NOT_FINITE
    if ctr[_MEAS]:
        src = xi
    elif cfg[5]:  # exact P-RTI feed-forward: the twists the agents report, filled by _step
        src = src_ff
    else:
        src = cmd
    know = kt[0][_KI_ACTIVE] != 0
    gs = know_before(k, kt, g) if know else g
    xk = xi_ref[k - ctr[_RSTART]]
    gr = g_ref
    if air_par[0] != 0.0:  # the root's reference riding the air (fwformation.sim.airmass), and the law's frame of it
        air_twist(air_par, air_st, g_ref[0], xk, ex[ctr[_ROOT], int(air_par[4])],
                  recovery_throttle(air_par, ex, ctr[_ROOT]), air_xi)
        air_frame(air_par, air_st, g_ref[0], air_xi, air_g[0], air_xc)
        gr, xk = air_g, air_xc
    bad = _step(order, ia, fa, cfg, cf, R_prev, rates[k - ctr[_RSTART]], gr, xk, gs, src,
                cmd, craw, active, pe, ae, R_bar, kt[4], kt[7], kt[10])
    if bad >= 0:
        ctr[_WHO] = bad
        return LANE_INFEASIBLE
    if know:
        know_after(k, kt, g, gs, gr, src, cmd, R_bar, pe, ae)
    for i in range(n):
        for a in range(3):
            for b in range(3):
                R_prev[i, a, b] = R_bar[i, a, b]
    cfg[4] = 1
    for i in range(n):
        for a in range(4):
            for b in range(4):
                g_all[r, i, a, b] = g[i, a, b]
        for c in range(6):
            cmd_all[r, i, c] = cmd[i, c]
        act_all[r, i] = active[i]
        pe_all[r, i] = pe[i]
        ae_all[r, i] = ae[i]
        for c in range(ex.shape[1]):
            ex_all[r, i, c] = ex[i, c]
    ctr[_ROWS] = k + 1
    return LANE_DONE if k == ctr[_KLAST] else LANE_OK


@njit(cache=True)
def _flown_commands(cmd, flown, cmd_f):
    for j in range(flown.shape[0]):
        for c in range(6):
            cmd_f[j, c] = cmd[flown[j], c]


@njit(cache=True, error_model="numpy")
def _assemble(ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin_ecef, ecef_to_ned,
              g_m, xi_m, ex_m, g_virtual, g, xi, ex, wind_rec, out):
    """The agents' state (g, xi, ex) from the aircraft's (and a virtual root's); ``out`` (4, 4): scratch."""
    m = flown.shape[0]
    c = cols_state
    assemble_state(raw, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], wind_rec, R_path, a_est, cmd_f[:, 0], surf,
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
        _integrate_one(g_virtual, cmd[r], fpar[2], out)
        for a in range(4):
            for b in range(4):
                g_virtual[a, b] = out[a, b]
                g[r, a, b] = out[a, b]
        for q in range(6):
            xi[r, q] = cmd[r, q]


@njit(cache=True, error_model="numpy")
def _sensing(kt):
    """Whether the inner loop flies on estimates (fwformation.sim.knowledge, sensors)."""
    ki = kt[0]
    return ki[_KI_ACTIVE] != 0 and (ki[_KI_GNSS] != 0 or ki[_KI_ATT] != 0)


@njit(cache=True, error_model="numpy")
def _autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf, flown,
                     kt, raw_m, Rp_m):
    """The inner loop and its write, on the true state or (sensors) on the aircraft's estimate of it."""
    if _sensing(kt):
        inner_loop_inputs(raw, R_path, cols[C_V], cols[C_EULER], flown, kt, raw_m, Rp_m)
        direct_autopilot_write(set_fn, wptr, raw_m, cols, a_est, Rp_m, cmd_f, gains, lims, trims, integ, h, surf)
    else:
        direct_autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf)


@njit(cache=True, error_model="numpy")
def _tick(ctr, fpar, get_fn, set_fn, rptr, wptr, raw, cols, cols_state, v_prev, a_est, R_path, alpha_stall, overspeed,
          gains, lims, trims, integ, surf, cmd_f, flown, origin_ecef, ecef_to_ned, g_m, xi_m, ex_m, g_virtual,
          order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae, g_ref, xi_ref, rates, g, xi, ex,
          g_all, cmd_all, act_all, pe_all, ae_all, ex_all, atm_par, atm_lo, atm_hi, wptr_wind, wind_fps, tw_ptr,
          wind_rec, kt, raw_m, Rp_m, tmp44, src_ff, air_par, air_st, air_xi, air_g, air_xc):
    """After the FDMs' ``run()``: see the module docstring. Returns a LANE_ code."""
    h, tau, dt = fpar[0], fpar[1], fpar[2]
    more = ctr[_S] + 1 < ctr[_KSUB]
    sensing = _sensing(kt)
    code = direct_after_run(get_fn, set_fn, rptr, wptr, raw, cols, v_prev, a_est, R_path, h, tau, alpha_stall,
                            overspeed, cmd_f, gains, lims, trims, integ, surf, more and not sensing)
    if code != 0:
        return LANE_BACKEND_FAULT
    if fpar[3] != 0.0:  # the wind at every aircraft now, for the next FDM step (fwformation.backends.atmosphere)
        steps = ctr[_K] * ctr[_KSUB] + ctr[_S] + 1
        wind_update(atm_par, atm_lo, atm_hi, raw, cols_state[0], cols_state[1], cols_state[2], origin_ecef,
                    ecef_to_ned, steps * h, wind_fps)
        write_nodes(set_fn, wptr_wind, wind_fps)
    if more:
        if sensing:  # the next FDM step's inner loop on the estimates
            _autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf, flown,
                             kt, raw_m, Rp_m)
        ctr[_S] += 1
        return LANE_OK
    # the control step is complete: the new state, the reference, the next command
    if fpar[4] != 0.0:  # JSBSim's own turbulence: record its total wind of the step just flown
        read_nodes(get_fn, tw_ptr, wind_rec)
    _assemble(ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin_ecef, ecef_to_ned,
              g_m, xi_m, ex_m, g_virtual, g, xi, ex, wind_rec, tmp44)
    k = ctr[_K]
    out = tmp44
    if air_par[0] != 0.0:  # the reference rode the air this step (air_xi: its twist, fwformation.sim.airmass)
        _integrate_one(g_ref[0], air_xi, dt, out)
        air_advance(air_par, air_st)
    else:
        _integrate_one(g_ref[0], xi_ref[k - ctr[_RSTART]], dt, out)
    for a in range(4):
        for b in range(4):
            g_ref[0, a, b] = out[a, b]
    ctr[_K] = k + 1
    ctr[_S] = 0
    if ctr[_K] - ctr[_RSTART] >= rates.shape[0]:
        return LANE_REFILL  # the caller refills the feed-forward and reference tables, then calls _begin_step
    code = _begin_step(ctr, fpar, set_fn, wptr, raw, cols, a_est, R_path, gains, lims, trims, integ, surf,
                       cmd_f, flown, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                       g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt, raw_m, Rp_m,
                       src_ff, air_par, air_st, air_xi, air_g, air_xc)
    return LANE_ROW if code == LANE_OK else code


@njit(cache=True, error_model="numpy")
def _begin_step(ctr, fpar, set_fn, wptr, raw, cols, a_est, R_path, gains, lims, trims, integ, surf,
                cmd_f, flown, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt, raw_m, Rp_m, src_ff,
                air_par, air_st, air_xi, air_g, air_xc):
    """Controller and row of step ``ctr[_K]``, then the first FDM step's inner loop and write."""
    code = _control_and_record(ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                               g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt,
                               src_ff, air_par, air_st, air_xi, air_g, air_xc)
    if code != LANE_OK:
        return code
    _flown_commands(cmd, flown, cmd_f)
    _autopilot_write(set_fn, wptr, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, fpar[0], surf, flown,
                     kt, raw_m, Rp_m)
    return LANE_OK


# ------------------------------------------------------------------ the entry point and its argument table
# Numba's dispatcher checks the type of every argument on every call: about 90 ns an array, 4-5 µs for
# _tick's 85, as much as a tenth of the whole step at N = 10. The entry point below takes two integers, the
# address of a table that describes every array once for the run (per argument its data address and shape,
# packed: _OFFS) and a flag; its dispatcher checks two integers (~0.2 µs a call, against ~0.7 µs for a
# ctypes call of a C function, both measured by tools/cosim_profile.py).
#
# ARGS is the one list of the arguments of _tick, in its order: (name, kind), the kind "s" an address (an
# integer) or dtype letter and dimensions ("f2": float64, 2-D; "i" int64, "b" bool, "g" float32), "kt" the
# knowledge tuple (fwformation.sim.knowledge), its arrays' kinds taken from its empty tuple. The table is
# filled from it by name (_argument_table), the entry's unpacking is generated from it (_entry_source), and at
# import both are checked against the parameter names of _tick and _begin_step: adding an array means adding
# it to ARGS and to the kernel's parameters by the same name, and anything else fails at import.
ARGS = (
    ("ctr", "i1"), ("fpar", "f1"), ("get_fn", "s"), ("set_fn", "s"), ("rptr", "i2"), ("wptr", "i2"),
    ("raw", "f2"), ("cols", "i1"), ("cols_state", "i1"), ("v_prev", "f2"), ("a_est", "f2"), ("R_path", "f3"),
    ("alpha_stall", "f1"), ("overspeed", "f1"), ("gains", "f2"), ("lims", "f2"), ("trims", "f2"),
    ("integ", "f2"), ("surf", "f2"), ("cmd_f", "f2"), ("flown", "i1"), ("origin_ecef", "f1"),
    ("ecef_to_ned", "f2"), ("g_m", "f3"), ("xi_m", "f2"), ("ex_m", "f2"), ("g_virtual", "f2"),
    # the compiled formation controller's arrays (FastFormationController) and its outputs
    ("order", "i1"), ("ia", "i2"), ("fa", "f2"), ("cfg", "i1"), ("cf", "f1"), ("R_prev", "f3"), ("R_bar", "f3"),
    ("craw", "f2"), ("cmd", "f2"), ("active", "b1"), ("pe", "f1"), ("ae", "f1"),
    # the reference, its twist and feed-forward tables (replaced when they are refilled), the agents' state
    ("g_ref", "f3"), ("xi_ref", "f2"), ("rates", "f3"), ("g", "f3"), ("xi", "f2"), ("ex", "f2"),
    # the recorder's buffers
    ("g_all", "f4"), ("cmd_all", "f3"), ("act_all", "b2"), ("pe_all", "f2"), ("ae_all", "f2"), ("ex_all", "f3"),
    # the atmosphere (fwformation.backends.atmosphere) and the wind's nodes
    ("atm_par", "f1"), ("atm_lo", "g4"), ("atm_hi", "g4"), ("wptr_wind", "i2"), ("wind_fps", "f2"),
    ("tw_ptr", "i2"), ("wind_rec", "f2"),
    # links and estimators, then the inner loop's estimated inputs
    ("kt", "kt"), ("raw_m", "f2"), ("Rp_m", "f3"),
    # scratch, allocated once per run: a 4x4 (the reference's and a virtual root's step), the exact
    # feed-forward's reported twists (N, 6)
    ("tmp44", "f2"), ("src_ff", "f2"),
    # the root's air-mass reference (fwformation.sim.airmass): parameters, state, the step's twist
    ("air_par", "f1"), ("air_st", "f1"), ("air_xi", "f1"), ("air_g", "f3"), ("air_xc", "f1"),
)
_DTYPES = {"i": np.int64, "f": np.float64, "b": np.bool_, "g": np.float32}
_LETTER = {np.dtype(v): k for k, v in _DTYPES.items()}


def _kt_kinds() -> tuple:
    """The knowledge tuple's kinds, from its empty version (fwformation.sim.knowledge)."""
    from fwformation.sim.knowledge import _dummy_arrays

    return tuple(f"{_LETTER[x.dtype]}{x.ndim}" for x in _dummy_arrays())


def _flat_args() -> tuple:
    """ARGS with the knowledge tuple expanded: ((name, kind, slot), ...), one slot per array or address."""
    out = []
    for name, kind in ARGS:
        if kind == "kt":
            out += [(f"{name}[{q}]", k) for q, k in enumerate(_kt_kinds())]
        else:
            out.append((name, kind))
    return tuple((name, kind, a) for a, (name, kind) in enumerate(out))


_FLAT = _flat_args()
_SLOT_OF = {name: a for name, _kind, a in _FLAT}
_KIND_OF = {name: kind for name, kind, _a in _FLAT}
_NARGS = len(_FLAT)
#: where each argument of _FLAT starts in the table: an address takes one int64, an array its data address and its
#: shape (1 + ndim), packed one after the other (the table is read whole at every call: the fewer cache lines the better)
_OFFS = tuple(int(x) for x in np.cumsum([0] + [1 if k == "s" else 1 + int(k[1]) for _n, k, _a in _FLAT])[:-1])
_TABLE_LEN = _OFFS[-1] + (1 if _FLAT[-1][1] == "s" else 1 + int(_FLAT[-1][1][1]))


@njit(cache=True)
def _table(addr):
    return table(addr, _TABLE_LEN)


_READERS = {"f1", "f2", "f3", "f4", "g4", "i1", "i2", "b1", "b2"}


def _unpack(name: str) -> str:
    """The source text that makes argument ``name`` of ARGS from the table ``t``."""
    kind = dict(ARGS).get(name)
    if kind == "kt":
        return "(" + ", ".join(_unpack(f"{name}[{q}]") for q in range(len(_kt_kinds()))) + ")"
    kind, a = _KIND_OF[name], _SLOT_OF[name]
    if kind == "s":
        return f"t[{_OFFS[a]}]"
    if kind not in _READERS:
        raise TypeError(f"fast lane argument {name}: no reader for kind {kind!r}")
    return f"_{kind}(t, {_OFFS[a]})"


def _params(fn) -> list:
    import inspect

    return list(inspect.signature(getattr(fn, "py_func", fn)).parameters)


def _entry_source() -> str:
    """The entry point's source, generated from ARGS, checked against the kernels' parameter names."""
    tick, begin = _params(_tick), _params(_begin_step)
    names = [name for name, _kind in ARGS]
    if tick != names:
        raise TypeError(f"fast lane: _tick's parameters {tick} are not ARGS's names {names}")
    missing = [p for p in begin if p not in names]
    if missing:
        raise TypeError(f"fast lane: _begin_step's parameters {missing} are not in ARGS")
    return ("def _entry(addr, begin):\n"
            "    t = _table(addr)\n"
            "    if begin:\n"
            f"        return _begin_step({', '.join(_unpack(p) for p in begin)})\n"
            f"    return _tick({', '.join(_unpack(p) for p in tick)})\n")


# compiled under this file's name, so that Numba caches it (the cache is stamped with this file; ARGS lives here)
exec(compile(_entry_source(), __file__, "exec"), globals())  # defines _entry  # noqa: S102
_entry = njit(cache=True, error_model="numpy")(_entry)  # noqa: F821
_entry.__doc__ = """``_begin_step`` (``begin`` != 0) or ``_tick`` on the arguments the table at ``addr`` describes
(generated from :data:`ARGS`). One function for both: compiling it (once per machine, then cached) is most
of the lane's first-run cost, and ``_tick`` holds ``_begin_step`` anyway."""


def _fill_slot(tab, a, kind, x, name="?"):
    """Describe argument ``a`` of _FLAT (an array of ``kind``, or an address for ``s``) in the table."""
    o = _OFFS[a]
    if kind == "s":
        tab[o] = int(x)
        return
    want = _DTYPES[kind[0]]
    if not isinstance(x, np.ndarray) or x.dtype != want or x.ndim != int(kind[1]) or not x.flags.c_contiguous:
        got = f"{x.dtype} {x.shape} (contiguous: {x.flags.c_contiguous})" if isinstance(x, np.ndarray) else type(x).__name__
        raise TypeError(f"fast lane argument {a} ({name}): want a C-contiguous {want.__name__} array of {kind[1]} "
                        f"dimensions, got {got}")
    tab[o] = x.ctypes.data
    tab[o + 1:o + 1 + x.ndim] = x.shape


def _argument_table(args: dict) -> tuple[np.ndarray, list]:
    """``(table, arrays)`` from ``args`` (ARGS's names to arrays, ``kt`` a tuple); ``arrays`` keeps them alive."""
    if set(args) != {name for name, _kind in ARGS}:
        raise TypeError(f"fast lane: arguments {sorted(set(args) ^ {n for n, _k in ARGS})} missing or unknown")
    tab = np.zeros(_TABLE_LEN, dtype=np.int64)
    keep = []
    for name, kind in ARGS:
        x = args[name]
        if kind == "kt":
            if len(x) != len(_kt_kinds()):
                raise TypeError(f"fast lane: {len(x)} arrays in {name} for {len(_kt_kinds())}")
            for q, y in enumerate(x):
                _fill_slot(tab, _SLOT_OF[f"{name}[{q}]"], _KIND_OF[f"{name}[{q}]"], y, f"{name}[{q}]")
                keep.append(y)
        else:
            _fill_slot(tab, _SLOT_OF[name], kind, x, name)
            keep.append(x)
    return tab, keep


def run_lane(backend, ctrl, state, g_ref, tables_at, rec, progress=None, know=None, flush=None, flush_every=None,
             last_step=None, counters=None, air=None):
    """Fly the whole run in the lane; returns ``(rows recorded, error)``.

    ``backend`` is a started :class:`~fwformation.backends.jsbsim.backend.JSBSimBackend`
    whose ``lane_ready`` is true, ``ctrl`` a fresh
    :class:`~fwformation.formation.kernels.FastFormationController`, ``state`` the
    backend's first state, ``g_ref`` the reference's first pose,
    ``tables_at(k) -> (feed-forward (L, N, 3) slot rates or (L, N, 12) exact, reference twists (L, 6), start)``
    the tables that hold step ``k`` from row ``start`` (its ``constant`` attribute true when the
    reference does not vary), and ``rec`` the recorder's buffers ``(g_all, cmd_all, act_all,
    pe_all, ae_all, ex_all)`` (a leading dimension of steps), filled row by row; ``know`` the
    run's :class:`~fwformation.sim.knowledge.Knowledge` (links, estimators) or None. With
    ``flush``, the buffers hold ``flush_every`` steps: when they are full the lane calls
    ``flush(rows)`` (a streaming recorder's hand-off), which returns the step now in buffer row 0.
    ``last_step`` is K (default: the buffers' length - 1). ``counters``: an int64 array of at
    least 12 to use as the lane's counters (the recorder's, so that it knows the steps recorded
    at any moment). ``air``: the run's :class:`~fwformation.sim.airmass.LeaderAir` (its state is
    updated in place) or None. ``error`` is None, the :class:`~fwformation.errors.SimulationFault` that
    ended the run, the KeyboardInterrupt, or the recorder's OutputError; the rows recorded
    before it are kept.
    Afterwards ``backend.lane_times`` holds the wall time spent in the FDMs'
    ``run()`` calls and in the compiled calls, and the FDM steps flown.
    """
    from fwformation.errors import OutputError, SimulationFault

    be = backend
    n, m = be.n, be.m
    K = rec[0].shape[0] - 1 if last_step is None else int(last_step)
    g = np.array(state.g, dtype=np.float64)
    xi = np.zeros((n, 6)) if state.xi is None else np.array(state.xi, dtype=np.float64)
    ex = np.array(state.extras.values, dtype=np.float64)
    get_fn, set_fn, rptr, wptr = be._direct
    gains, lims, trims, integ = be._ap
    table, xi_table, start = tables_at(0)
    ctr = np.zeros(12, dtype=np.int64) if counters is None else counters
    ctr[:] = 0
    ctr[_KSUB], ctr[_KLAST], ctr[_RSTART] = be.k, K, start
    ctr[_ROOT] = be.scn.dag.root
    ctr[_PATH] = getattr(be, "path_frame", be.kind == "path")
    ctr[_MEAS] = be.scn.backend.parent_twist == "measured"
    ctr[_VIRT] = be.virtual
    fpar = np.array([be.h, be.tau_s, be.dt, 1.0 if be.atm_on else 0.0, 1.0 if be.read_total_wind else 0.0])
    flown = np.array(be.flown, dtype=np.int64)
    cmd_f = np.zeros((m, 6))
    g_m, xi_m, ex_m = np.empty((m, 4, 4)), np.empty((m, 6)), np.empty((m, ex.shape[1]))
    g_virtual = np.array(be.g_virtual, dtype=np.float64)
    cl = (ctrl.order, ctrl._ia, ctrl._fa, ctrl._cfg.copy(), ctrl._cf, ctrl._R_prev.copy(), np.zeros((n, 3, 3)),
          np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(n, dtype=np.bool_), np.zeros(n), np.zeros(n))
    # the exact feed-forward's reported twists (cfg[5]) unless the parents' twists are measured or
    # there is no table (a constant reference: the generic loop then passes the commands, too)
    cl[3][5] = ctrl.prti == 3 and not ctr[_MEAS] and not getattr(tables_at, "constant", True)
    g_ref = np.array(g_ref, dtype=np.float64).reshape(1, 4, 4)
    c64 = np.ascontiguousarray
    from fwformation.sim.knowledge import _dummy_arrays

    kt = know.arrays() if know is not None else _dummy_arrays()
    table = c64(table, dtype=np.float64)
    xi_table = c64(xi_table, dtype=np.float64)
    args = dict(
        ctr=ctr, fpar=fpar, get_fn=get_fn, set_fn=set_fn, rptr=rptr, wptr=wptr, raw=be.raw, cols=be.cols_fused,
        cols_state=be.cols_state, v_prev=be.v_prev, a_est=be.a_est, R_path=be.R_path, alpha_stall=be.alpha_stall,
        overspeed=be.overspeed, gains=gains, lims=lims, trims=trims, integ=integ, surf=be.surf, cmd_f=cmd_f,
        flown=flown, origin_ecef=c64(be._origin_ecef, dtype=np.float64),
        ecef_to_ned=c64(be._ecef_to_ned, dtype=np.float64), g_m=g_m, xi_m=xi_m, ex_m=ex_m, g_virtual=g_virtual,
        **dict(zip(("order", "ia", "fa", "cfg", "cf", "R_prev", "R_bar", "craw", "cmd", "active", "pe", "ae"), cl)),
        g_ref=g_ref, xi_ref=xi_table, rates=table, g=g, xi=xi, ex=ex,
        **dict(zip(("g_all", "cmd_all", "act_all", "pe_all", "ae_all", "ex_all"), rec)),
        atm_par=be.atm_par, atm_lo=be.atm_lo, atm_hi=be.atm_hi,
        wptr_wind=getattr(be, "wptr_wind", np.zeros((m, 3), dtype=np.int64)), wind_fps=be.wind_fps,
        tw_ptr=getattr(be, "tw_ptr", np.zeros((m, 3), dtype=np.int64)), wind_rec=be.wind_rec,
        kt=kt, raw_m=np.zeros_like(be.raw), Rp_m=np.zeros_like(be.R_path),
        tmp44=np.zeros((4, 4)), src_ff=np.zeros((n, 6)),
        air_par=air.par if air is not None else np.zeros(N_PAR), air_st=air.st if air is not None else np.zeros(N_ST),
        air_xi=air.xi if air is not None else np.zeros(6), air_g=air.g_ctrl if air is not None else np.zeros((1, 4, 4)),
        air_xc=air.xi_ctrl if air is not None else np.zeros(6))
    tab, _keep = _argument_table(args)  # _keep holds every array alive while the table points at it
    addr = int(tab.ctypes.data)
    entry = _entry
    runs = be._runs
    every = int(flush_every) if flush is not None else K + 2
    t_run = t_tick = 0.0  # where the time goes (two clock reads per FDM step, ~0.2 µs): backend.lane_times
    try:
        code = entry(addr, 1)
        done = next_report = int(ctr[_ROWS])
        next_report += 100
        next_flush = every
        if code == LANE_OK and ctr[_ROWS] >= next_flush:
            ctr[_ROW0] = flush(int(ctr[_ROWS]))
            next_flush = int(ctr[_ROW0]) + every
        t0 = perf_counter()
        while code == LANE_OK:
            for run in runs:
                run()
            t1 = perf_counter()
            code = entry(addr, 0)
            t2 = perf_counter()
            t_run += t1 - t0
            t_tick += t2 - t1
            t0 = t2  # the clock read that ends this step's call starts the next step's run() (the few bytecodes of
            # this loop between them, ~0.01 µs per aircraft-step at N = 10, are counted with run())
            if code == LANE_OK:  # the next FDM step of this control step
                continue
            if code == LANE_REFILL:
                table, xi_table, start = tables_at(int(ctr[_K]))
                table = args["rates"] = c64(table, dtype=np.float64)  # args: holds them alive
                xi_table = args["xi_ref"] = c64(xi_table, dtype=np.float64)
                _fill_slot(tab, _SLOT_OF["rates"], _KIND_OF["rates"], table, "rates")
                _fill_slot(tab, _SLOT_OF["xi_ref"], _KIND_OF["xi_ref"], xi_table, "xi_ref")
                ctr[_RSTART] = start
                if ctr[_ROWS] >= next_flush:
                    ctr[_ROW0] = flush(int(ctr[_ROWS]))
                    next_flush = int(ctr[_ROW0]) + every
                code = entry(addr, 1)
                t0 = perf_counter()  # the hand-offs here and below are neither run() nor the compiled call
            elif code == LANE_ROW:
                code = LANE_OK
            if code == LANE_OK and ctr[_ROWS] >= next_flush:  # a row was recorded and filled the buffers: hand them off
                ctr[_ROW0] = flush(int(ctr[_ROWS]))
                next_flush = int(ctr[_ROW0]) + every
                t0 = perf_counter()
            if progress is not None and ctr[_ROWS] >= next_report:
                progress(int(ctr[_ROWS]) - done)
                done = int(ctr[_ROWS])
                next_report = done + 100
                t0 = perf_counter()
        if code == LANE_BACKEND_FAULT:
            be._check_faults()  # raises, saying what and who
        ids = be.scn.dag.ids
        if code == LANE_NOT_FINITE:
            raise SimulationFault("the state is not finite (NaN)", ids[int(ctr[_WHO])])
        if code == LANE_INFEASIBLE:
            raise SimulationFault(
                "omega_L x p_bar + v_L = 0: the slot does not move, no fixed-wing attitude is feasible",
                ids[int(ctr[_WHO])])
        if code == LANE_OVERFLOW:
            raise RuntimeError(f"fast lane: step {int(ctr[_K])} does not fit the recorder's buffer (from step {int(ctr[_ROW0])})")
    except (SimulationFault, KeyboardInterrupt, OutputError) as exc:
        return int(ctr[_ROWS]), exc
    finally:
        be.lane_times = {"run_s": t_run, "tick_s": t_tick, "fdm_steps": int(ctr[_K]) * be.k + int(ctr[_S])}
    return int(ctr[_ROWS]), None
