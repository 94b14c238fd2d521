"""Where the JSBSim co-simulation's compiled call spends its time: each piece timed on its own.

Runs the bench's co-simulation (``tools/bench.py`` section 5: N Aerosondes at 120 Hz, the controller
every FDM step) and, from inside the fast lane (its first progress callback, mid-run, on the live FDMs
and the lane's own arrays and table), times every property read one by one (``getDoubleValue`` on one
column of nodes for every aircraft), the writes, and each kernel of the compiled call (path frame, fault
scan, inner loop, wind sample, state assembly, controller and recorder row), each repeated in a compiled
loop, every array restored before each repeat, fastest of ``--repeats``, CPU time, per aircraft. The
caches are hot here: this is what the arithmetic costs; what the same call costs between JSBSim's
``run()`` calls (caches shared with JSBSim) is the lane's own split, ``backend.lane_times``, which
``tools/bench.py`` prints.

``python tools/cosim_profile.py [--n 10] [--turbulence] [--links] [--sensors]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from fwformation.backends import atmosphere as atm  # noqa: E402
from fwformation.backends.jsbsim import direct_io as dio  # noqa: E402
from fwformation.backends.jsbsim import kernels as K  # noqa: E402
from fwformation.backends.jsbsim import lane as L  # noqa: E402
from fwformation.backends.jsbsim.layout import READ  # noqa: E402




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


def _read(names) -> str:
    """The source that reads the lane's arguments ``names`` from its table ``t``, by name, as the lane's entry
    point does (fwformation.backends.jsbsim.lane._unpack): a kernel's new parameter cannot shift them."""
    return ", ".join(L._unpack(n) for n in names)


def _params(fn, rename=None) -> list:
    rename = rename or {}
    return [rename.get(p, p) for p in L._params(fn)]


_ns = {k: getattr(L, k) for k in ("_f1", "_f2", "_f3", "_f4", "_g4", "_i1", "_i2", "_b1", "_b2", "_table", "_K", "_ROWS",
                                   "_assemble", "_control_and_record")}
_ns["inner_loop"], _ns["wind_update"] = K.inner_loop, atm.wind_update
_SRC = f"""
def _t_inner(r, addr):
    t = _table(addr)
    raw, cols, a_est, R_path, cmd_f = {_read(["raw", "cols", "a_est", "R_path", "cmd_f"])}
    gains, lims, trims, integ, surf, fpar = {_read(["gains", "lims", "trims", "integ", "surf", "fpar"])}
    for _ in range(r):
        inner_loop(raw, cols, a_est, R_path, cmd_f, gains, lims, trims, integ, fpar[0], surf)


def _t_assemble(r, addr):
    t = _table(addr)
    for _ in range(r):
        _assemble({_read(_params(L._assemble, {"out": "tmp44"}))})


def _t_control(r, addr):
    t = _table(addr)
    ctr = {L._unpack("ctr")}
    k0, rows0 = ctr[_K], ctr[_ROWS]
    s = 0
    for _ in range(r):
        ctr[_K] = k0
        s += _control_and_record({_read(_params(L._control_and_record))})
    ctr[_K], ctr[_ROWS] = k0, rows0
    return s


def _t_wind(r, addr):
    t = _table(addr)
    raw, cs, par, lo, hi, origin, to_ned, out = {_read(["raw", "cols_state", "atm_par", "atm_lo", "atm_hi", "origin_ecef",
                                                      "ecef_to_ned", "wind_fps"])}
    for q in range(r):
        wind_update(par, lo, hi, raw, cs[0], cs[1], cs[2], origin, to_ned, 1.0 + q * 1e-6, out)
"""
exec(_SRC, _ns)  # compiled below; the lane's entry point is generated the same way
_t_inner, _t_assemble, _t_control, _t_wind = (njit(cache=False)(_ns[f]) for f in ("_t_inner", "_t_assemble", "_t_control",
                                                                                  "_t_wind"))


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


def profile(args_list, repeats, reps, addr=None):
    """The table of the module docstring, from the lane's arguments ``args_list`` (the table's order) and its table
    at ``addr``."""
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
    }
    if fpar[3] != 0.0:
        pieces["write wind (write_nodes)"] = lambda r: _rep_write(r, set_fn, wptr_wind, wind_fps)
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
    _restore()
    print(f"1. pieces on their own (hot caches), CPU, fastest of {repeats} x {reps}, per aircraft:")
    for name, t in rows:
        print(f"   {name:40s} {t * 1e9:8.1f} ns")
    total = sum(t for name, t in rows if not name.startswith("read "))
    print(f"   {'sum (a control step at every FDM step)':40s} {total * 1e9:8.1f} ns")
    return rows


def entry_calls(calls: int = 100000, repeats: int = 7) -> dict:
    """Section 2: a call of a compiled function of two integers through Numba's dispatcher (the lane's entry)
    against a ctypes call of a ``numba.cfunc`` C function of the same two integers (the lane's entry before
    issue 15's performance pass), fastest of ``repeats`` x ``calls``, wall time per call."""
    from numba import cfunc, types

    @cfunc(types.int64(types.int64, types.int64))
    def c_fn(addr, begin):
        return addr + begin

    @njit
    def n_fn(addr, begin):
        return addr + begin

    out = {}
    for name, fn in (("Numba dispatcher, two int64", n_fn), ("ctypes call of a C function", c_fn.ctypes)):
        fn(1, 0)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn(123456789, 0)
            best = min(best, time.perf_counter() - t0)
        out[name] = best / calls
    print(f"2. the entry call, fastest of {repeats} x {calls}, per call:")
    for name, t in out.items():
        print(f"   {name:40s} {t * 1e9:8.1f} ns")
    return out


def main(argv=None) -> int:
    """Parse the options, run the co-simulation, profile from inside it."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--turbulence", action="store_true")
    ap.add_argument("--links", action="store_true")
    ap.add_argument("--sensors", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--reps", type=int, default=2000)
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
        profile(captured["args"], o.repeats, o.reps, int(captured["tab"].ctypes.data))

    rec = simulate(scn, be, progress=progress)
    L._argument_table = orig
    lt = getattr(be, "lane_times", None)
    if lt:
        print(f"lane: {lt}")
    print(f"run status: {rec.status}")
    entry_calls()
    return 0


if __name__ == "__main__":
    sys.exit(main())
