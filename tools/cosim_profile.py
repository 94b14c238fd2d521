"""Where the JSBSim co-simulation's compiled call spends its time: each piece timed on its own.

Runs the bench's co-simulation (``tools/bench.py`` section 5: N Aerosondes at 120 Hz, the controller
every FDM step) and, from inside the fast lane (its progress callback, mid-run, on the live FDMs and
the lane's own arrays), times

1. every property read one by one (``getDoubleValue`` on one column of nodes for every aircraft),
   the writes, and each kernel of the compiled call (path frame, fault scan, inner loop, wind sample,
   state assembly, controller and row), each repeated in a compiled loop, fastest of ``--repeats``,
   CPU time, per aircraft (hot caches: what the arithmetic costs);
2. the FDMs' ``run()`` loop bare, and with each piece called once between two rounds of ``run()``
   (through a ctypes C function, as the lane calls its entry), interleaved: what the piece costs in
   the loop, cache losses included, by difference from the bare loop.

The run itself is spoilt by the timing (the FDMs fly on without their controller for a while): this
tool measures, it does not simulate. ``python tools/cosim_profile.py [--n 10] [--turbulence]
[--links] [--sensors]``.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
from pathlib import Path

import numpy as np
from numba import cfunc, njit, types

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from fwformation.backends import atmosphere as atm  # noqa: E402
from fwformation.backends.jsbsim import direct_io as dio  # noqa: E402
from fwformation.backends.jsbsim import kernels as K  # noqa: E402
from fwformation.backends.jsbsim import lane as L  # noqa: E402
from fwformation.backends.jsbsim.layout import READ  # noqa: E402


from llvmlite import ir  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


import mmap  # noqa: E402

# a machine-code function "vzeroupper; ret" (x86-64), to test whether dirty upper AVX state slows the code after it
_VZ_PAGE = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
_VZ_PAGE.write(bytes([0xC5, 0xF8, 0x77, 0xC3]))
VZ_ADDR = ctypes.addressof(ctypes.c_char.from_buffer(_VZ_PAGE))


@intrinsic
def _call_void(typingctx, fn):
    sig = types.void(types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=False)
def _rep_inner_vz(r, vz, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf):
    for _ in range(r):
        _call_void(vz)
        K.inner_loop(raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf)


@njit(cache=False)
def _rep_read_col(r, get_fn, rptr, c, out):
    s = 0.0
    for _ in range(r):
        for j in range(rptr.shape[0]):
            s += dio._call_get(get_fn, rptr[j, c])
    out[0] = s


@njit(cache=False)
def _rep_read(r, get_fn, rptr, raw):
    for _ in range(r):
        dio.read_nodes(get_fn, rptr, raw)


@njit(cache=False)
def _rep_write(r, set_fn, wptr, surf):
    for _ in range(r):
        dio.write_nodes(set_fn, wptr, surf)


@njit(cache=False)
def _rep_frame(r, raw, cols, v_prev, a_est, R_path, cmd_f, h, tau):
    for _ in range(r):
        K.path_frame_update(raw, cols[K.C_V], v_prev, a_est, R_path, cmd_f[:, 0], h, tau)


@njit(cache=False)
def _rep_fault(r, raw, cols, alpha_stall, overspeed):
    s = 0
    for _ in range(r):
        s += K.fault_scan(raw, cols[K.C_AGL], cols[K.C_GEAR], cols[K.C_ALPHA], cols[K.C_VT], alpha_stall, overspeed)[0]
    return s


@njit(cache=False)
def _rep_inner(r, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf):
    for _ in range(r):
        K.inner_loop(raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf)


@njit(cache=False)
def _rep_wind(r, par, lo, hi, raw, cs, origin, e2n, t, out):
    for q in range(r):
        atm.wind_update(par, lo, hi, raw, cs[0], cs[1], cs[2], origin, e2n, t + q * 1e-6, out)


@njit(cache=False)
def _rep_assemble(r, ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin, e2n,
                  g_m, xi_m, ex_m, g_virtual, g, xi, ex, wind_rec):
    for _ in range(r):
        L._assemble(ctr, fpar, flown, raw, cols_state, R_path, a_est, cmd, cmd_f, surf, origin, e2n,
                    g_m, xi_m, ex_m, g_virtual, g, xi, ex, wind_rec)


@njit(cache=False)
def _rep_control(r, ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                 g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt):
    k0, rows0 = ctr[L._K], ctr[L._ROWS]
    s = 0
    for _ in range(r):
        ctr[L._K] = k0
        s += L._control_and_record(ctr, fpar, order, ia, fa, cfg, cf, R_prev, R_bar, craw, cmd, active, pe, ae,
                                   g_ref, xi_ref, rates, g, xi, ex, g_all, cmd_all, act_all, pe_all, ae_all, ex_all, kt)
    ctr[L._K], ctr[L._ROWS] = k0, rows0
    return s


@njit(cache=False)
def _t_inner(r, addr):
    t = L._table(addr)
    raw, cols, a_est, R_path, cmd_f = L._f2(t, 6), L._i1(t, 7), L._f2(t, 10), L._f3(t, 11), L._f2(t, 19)
    gains, lims, trims, integ, surf, fpar = L._f2(t, 14), L._f2(t, 15), L._f2(t, 16), L._f2(t, 17), L._f2(t, 18), L._f1(t, 1)
    for _ in range(r):
        K.inner_loop(raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, fpar[0], surf)


@njit(cache=False)
def _t_assemble(r, addr):
    t = L._table(addr)
    for _ in range(r):
        L._assemble(L._i1(t, 0), L._f1(t, 1), L._i1(t, 20), L._f2(t, 6), L._i1(t, 8), L._f3(t, 11), L._f2(t, 10),
                    L._f2(t, 35), L._f2(t, 19), L._f2(t, 18), L._f1(t, 21), L._f2(t, 22), L._f3(t, 23), L._f2(t, 24),
                    L._f2(t, 25), L._f2(t, 26), L._f3(t, 42), L._f2(t, 43), L._f2(t, 44), L._f2(t, 57))


@njit(cache=False)
def _t_control(r, addr):
    t = L._table(addr)
    ctr = L._i1(t, 0)
    k0, rows0 = ctr[L._K], ctr[L._ROWS]
    s = 0
    for _ in range(r):
        ctr[L._K] = k0
        s += L._control_and_record(ctr, L._f1(t, 1), L._i1(t, 27), L._i2(t, 28), L._f2(t, 29), L._i1(t, 30),
                                   L._f1(t, 31), L._f3(t, 32), L._f3(t, 33), L._f2(t, 34), L._f2(t, 35), L._b1(t, 36),
                                   L._f1(t, 37), L._f1(t, 38), L._f3(t, 39), L._f2(t, 40), L._f3(t, 41), L._f3(t, 42),
                                   L._f2(t, 43), L._f2(t, 44), L._f4(t, 45), L._f3(t, 46), L._b2(t, 47), L._f2(t, 48),
                                   L._f2(t, 49), L._f3(t, 50), L._kt(t))
    ctr[L._K], ctr[L._ROWS] = k0, rows0
    return s


@njit(cache=False)
def _t_wind(r, addr):
    t = L._table(addr)
    raw, cs = L._f2(t, 6), L._i1(t, 8)
    for q in range(r):
        atm.wind_update(L._f1(t, 51), L._g4(t, 52), L._g4(t, 53), raw, cs[0], cs[1], cs[2], L._f1(t, 21),
                        L._f2(t, 22), 1.0 + q * 1e-6, L._f2(t, 55))


_SNAPSHOT = []


def _restore():
    for x, v in _SNAPSHOT:
        x[...] = v


def _time(fn, repeats, reps):
    """Fastest of ``repeats`` CPU times of ``fn(reps)``, per call; every array of the lane restored before each
    (a piece repeated thousands of times on one state drifts: the acceleration filter decays to denormals)."""
    best = float("inf")
    for _ in range(repeats):
        _restore()
        c0 = time.process_time()
        fn(reps)
        best = min(best, time.process_time() - c0)
    return best / reps


_SIG = types.int64(types.int64)


@cfunc(_SIG, cache=False)
def _c_noop(addr):
    return 0


@cfunc(_SIG, cache=False)
def _c_read(addr):
    t = L._table(addr)
    dio.read_nodes(t[L._SLOT * 2], L._i2(t, 4), L._f2(t, 6))
    return 0


@cfunc(_SIG, cache=False)
def _c_after_run(addr):
    """Read, path frame, fault scan (no inner loop)."""
    t = L._table(addr)
    raw, cols = L._f2(t, 6), L._i1(t, 7)
    dio.read_nodes(t[L._SLOT * 2], L._i2(t, 4), raw)
    K.path_frame_update(raw, cols[K.C_V], L._f2(t, 9), L._f2(t, 10), L._f3(t, 11), L._f2(t, 19)[:, 0],
                        L._f1(t, 1)[0], L._f1(t, 1)[1])
    return K.fault_scan(raw, cols[K.C_AGL], cols[K.C_GEAR], cols[K.C_ALPHA], cols[K.C_VT], L._f1(t, 12),
                        L._f1(t, 13))[0]


@cfunc(_SIG, cache=False)
def _c_inner_write(addr):
    t = L._table(addr)
    K.direct_autopilot_write(t[L._SLOT * 3], L._i2(t, 5), L._f2(t, 6), L._i1(t, 7), L._f2(t, 10), L._f3(t, 11),
                             L._f2(t, 19), L._f2(t, 14), L._f2(t, 15), L._f2(t, 16), L._f2(t, 17), L._f1(t, 1)[0],
                             L._f2(t, 18))
    return 0


@cfunc(_SIG, cache=False)
def _c_assemble(addr):
    t = L._table(addr)
    L._assemble(L._i1(t, 0), L._f1(t, 1), L._i1(t, 20), L._f2(t, 6), L._i1(t, 8), L._f3(t, 11), L._f2(t, 10),
                L._f2(t, 35), L._f2(t, 19), L._f2(t, 18), L._f1(t, 21), L._f2(t, 22), L._f3(t, 23), L._f2(t, 24),
                L._f2(t, 25), L._f2(t, 26), L._f3(t, 42), L._f2(t, 43), L._f2(t, 44), L._f2(t, 57))
    return 0


@cfunc(_SIG, cache=False)
def _c_control(addr):
    t = L._table(addr)
    ctr = L._i1(t, 0)
    k0, rows0 = ctr[L._K], ctr[L._ROWS]
    s = L._control_and_record(ctr, L._f1(t, 1), L._i1(t, 27), L._i2(t, 28), L._f2(t, 29), L._i1(t, 30),
                              L._f1(t, 31), L._f3(t, 32), L._f3(t, 33), L._f2(t, 34), L._f2(t, 35), L._b1(t, 36),
                              L._f1(t, 37), L._f1(t, 38), L._f3(t, 39), L._f2(t, 40), L._f3(t, 41), L._f3(t, 42),
                              L._f2(t, 43), L._f2(t, 44), L._f4(t, 45), L._f3(t, 46), L._b2(t, 47), L._f2(t, 48),
                              L._f2(t, 49), L._f3(t, 50), L._kt(t))
    ctr[L._K], ctr[L._ROWS] = k0, rows0
    return s


@cfunc(_SIG, cache=False)
def _c_wind(addr):
    t = L._table(addr)
    raw, cs = L._f2(t, 6), L._i1(t, 8)
    atm.wind_update(L._f1(t, 51), L._g4(t, 52), L._g4(t, 53), raw, cs[0], cs[1], cs[2], L._f1(t, 21),
                    L._f2(t, 22), 1.0, L._f2(t, 55))
    dio.write_nodes(t[L._SLOT * 3], L._i2(t, 54), L._f2(t, 55))
    return 0


@cfunc(_SIG, cache=False)
def _c_all(addr):
    """Every piece of a control step, as the lane's tick runs them (the wind when the run has one)."""
    t = L._table(addr)
    _c_after_run(addr)
    if L._f1(t, 1)[3] != 0.0:
        _c_wind(addr)
    _c_assemble(addr)
    _c_control(addr)
    _c_inner_write(addr)
    return 0


def in_loop(addr, runs, m, fpar, repeats, steps):
    """Table 2: the FDMs' run() loop with one piece between rounds, interleaved, fastest of ``repeats``."""
    variants = {"bare run() loop": None, "+ ctypes call of an empty C function": _c_noop,
                "+ read all": _c_read, "+ read, path frame, fault scan": _c_after_run,
                "+ inner loop and write": _c_inner_write, "+ state assembly": _c_assemble,
                "+ controller and row": _c_control, "+ all of a control step": _c_all}
    if fpar[3] != 0.0:
        variants["+ wind sample and write"] = _c_wind
    calls = {k: (None if f is None else f.ctypes) for k, f in variants.items()}
    best = {k: (float("inf"), float("inf")) for k in variants}
    _SNAPSHOT_R = [(x, x.copy()) for x, _v in _SNAPSHOT]
    for _ in range(repeats):
        for k, fn in calls.items():
            for x, v in _SNAPSHOT_R:
                x[...] = v
            t_run = t_call = 0.0
            for _s in range(steps):
                t0 = time.perf_counter()
                for run in runs:
                    run()
                t1 = time.perf_counter()
                if fn is not None:
                    fn(addr)
                t_call += time.perf_counter() - t1
                t_run += t1 - t0
            best[k] = (min(best[k][0], t_run), min(best[k][1], t_call))
    per = steps * m
    print(f"2. in the loop: {steps} rounds of run() with one piece after each, interleaved, fastest of {repeats},")
    print("   wall time per aircraft-step: run(), the call after it, and their sum beyond the bare loop's")
    b = best["bare run() loop"][0] + best["bare run() loop"][1]
    out = {}
    for k, (r, c) in best.items():
        out[k] = (r / per, c / per)
        print(f"   {k:40s} run() {r / per * 1e6:6.2f} us  call {c / per * 1e6:6.3f} us  +{(r + c - b) / per * 1e6:6.3f} us")
    return out


def profile(args_list, be, repeats, reps, loop_steps, addr=None):
    """The two tables of the module docstring, from the lane's argument list ``args_list``."""
    a = args_list
    ctr, fpar, get_fn, set_fn, rptr, wptr, raw, cols, cols_state = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8]
    v_prev, a_est, R_path, alpha_stall, overspeed, gains, lims, trims, integ, surf, cmd_f = a[9:20]
    origin, e2n = a[21], a[22]
    par, lo, hi, wptr_wind, wind_fps = a[51], a[52], a[53], a[54], a[55]
    m = raw.shape[0]
    h, tau = fpar[0], fpar[1]
    _SNAPSHOT[:] = [(x, x.copy()) for x in a if isinstance(x, np.ndarray)]
    out1 = np.zeros(1)
    rows = []
    # warm-up (compile)
    _rep_read_col(1, get_fn, rptr, 0, out1)
    for c, name in enumerate(READ):
        t = _time(lambda r, c=c: _rep_read_col(r, get_fn, rptr, c, out1), repeats, reps)
        rows.append((f"read {name}", t / m))
    raw0 = raw.copy()
    pieces = {
        "read all (read_nodes)": lambda r: _rep_read(r, get_fn, rptr, raw),
        "write surfaces (write_nodes)": lambda r: _rep_write(r, set_fn, wptr, surf),
        "path frame update": lambda r: _rep_frame(r, raw, cols, v_prev, a_est, R_path, cmd_f, h, tau),
        "fault scan": lambda r: _rep_fault(r, raw, cols, alpha_stall, overspeed),
        "inner loop": lambda r: _rep_inner(r, raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, h, surf),
    }
    if fpar[3] != 0.0:
        pieces["wind sample (wind_update)"] = lambda r: _rep_wind(r, par, lo, hi, raw, cols_state, origin, e2n, 1.0,
                                                                  wind_fps)
        pieces["write wind (write_nodes)"] = lambda r: _rep_write(r, set_fn, wptr_wind, wind_fps)
    pieces["inner loop, vzeroupper first"] = lambda r: _rep_inner_vz(r, VZ_ADDR, raw, cols, a_est, R_path, cmd_f, gains, lims,
                                                                     trims, integ, h, surf)
    for nm, x in zip(("raw", "cols", "a_est", "R_path", "cmd_f", "gains", "lims", "trims", "integ", "surf"),
                     (raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, surf)):
        print(f"   {nm:8s} {x.ctypes.data:#x} mod 4096 {x.ctypes.data % 4096:5d} mod 64 {x.ctypes.data % 64:3d} {x.nbytes}")
    cp = [x.copy() for x in (raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, surf)]
    pieces["inner loop, copied arrays"] = lambda r: _rep_inner(r, cp[0], cp[1], cp[2], cp[3], cp[4], cp[5], cp[6],
                                                               cp[7], cp[8], h, cp[9])
    live = [raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, surf]
    for i, nm in enumerate(("raw", "cols", "a_est", "R_path", "cmd_f", "gains", "lims", "trims", "integ", "surf")):
        v = list(live)
        v[i] = v[i].copy()
        pieces[f"inner loop, {nm} copied"] = lambda r, v=v: _rep_inner(r, *v[:9], h, v[9])
    kt = tuple(a[58:83])
    ctr0 = ctr.copy()
    pieces["state assembly"] = lambda r: _rep_assemble(r, ctr, fpar, a[20], raw, cols_state, R_path, a_est, a[35],
                                                       cmd_f, surf, origin, e2n, a[23], a[24], a[25], a[26], a[42],
                                                       a[43], a[44], a[57])
    pieces["controller and row"] = lambda r: _rep_control(r, ctr, fpar, *a[27:51], kt)
    state = {k: a[k].copy() for k in (9, 10, 11, 17, 26, 32, 33, 35, 42, 43, 44)}
    if addr is not None:  # the lane's own array types (C-contiguous carrays from its table)
        pieces["inner loop (lane types)"] = lambda r: _t_inner(r, addr)
        pieces["state assembly (lane types)"] = lambda r: _t_assemble(r, addr)
        pieces["controller and row (lane types)"] = lambda r: _t_control(r, addr)
        if fpar[3] != 0.0:
            pieces["wind sample (lane types)"] = lambda r: _t_wind(r, addr)
    for name, fn in pieces.items():
        fn(1)
        rows.append((name, _time(fn, repeats, reps) / m))
    raw[:] = raw0
    for k, v in state.items():
        a[k][...] = v
    ctr[:] = ctr0
    _restore()
    if addr is not None:
        runs = be._runs
        in_loop(addr, runs, m, fpar, max(3, repeats // 2), loop_steps)
        _restore()
    print(f"1. pieces on their own (hot caches), CPU, fastest of {repeats} x {reps}, per aircraft:")
    for name, t in rows:
        print(f"   {name:40s} {t * 1e9:8.1f} ns")
    return rows


def main(argv=None) -> int:
    """Parse the options, run the co-simulation, profile from inside it."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--turbulence", action="store_true")
    ap.add_argument("--links", action="store_true")
    ap.add_argument("--sensors", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--loop-steps", type=int, default=240)
    o = ap.parse_args(argv)
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    import bench  # noqa: E402

    from fwformation.backends import get_backend
    from fwformation.config.scenario import BackendSpec, parse_scenario
    from fwformation.sim.loop import simulate

    dt = 1.0 / bench.JSBSIM_HZ
    d = bench.swarm_dict(o.n, duration=600 * dt, dt=dt, spacing=15.0, omega=(0.0, 0.0, 0.02), v=23.0,
                         leader_limits=(0.3, 20.0, 26.0), follower_limits=(0.5, 18.0, 32.0))
    d["backend"] = {"fdm_hz": bench.JSBSIM_HZ, "aircraft": "aerosonde", "inner_loop": BackendSpec().inner_loop,
                    "leader": "aircraft"}
    if o.turbulence:
        d["environment"] = dict(bench.TURBULENCE_ENV)
    if o.links:
        d["links"] = bench.BENCH_LINKS
    if o.sensors:
        d["sensors"] = bench.BENCH_SENSORS
    scn = parse_scenario(d, "<cosim profile>")
    captured = {}
    orig = L._argument_table

    def capture(args):
        flat = []
        for name, kind in L.ARGS:  # the table's order, the knowledge tuple expanded
            flat += list(args[name]) if kind == "kt" else [args[name]]
        captured["args"] = flat
        captured["tab"], keep = orig(args)
        return captured["tab"], keep

    L._argument_table = capture
    be = get_backend("jsbsim")
    done = {"x": False}

    def progress(_n):
        if done["x"] or "args" not in captured:
            return
        done["x"] = True
        if os.environ.get("COSIM_PROFILE_DUMP"):
            import pickle
            with open(os.environ["COSIM_PROFILE_DUMP"], "wb") as fh:
                pickle.dump([x.copy() if isinstance(x, np.ndarray) else x for x in captured["args"]], fh)
        profile(captured["args"], be, o.repeats, o.reps, o.loop_steps, int(captured["tab"].ctypes.data))

    rec = simulate(scn, be, progress=progress)
    L._argument_table = orig
    lt = getattr(be, "lane_times", None)
    if lt:
        print(f"lane: {lt}")
    print(f"run status: {rec.status}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
