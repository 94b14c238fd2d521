#!/usr/bin/env python
"""The JSBSim co-simulation's cost split by a replay: the same flight with no project code but its inputs.

    python tools/cosim_replay.py [--n 10] [--turbulence] [--duration 5] [--rounds 5]

``tools/bench.py`` compares the co-simulation with bare JSBSim stepping: aircraft trimmed in their slots
and left alone. But a controlled aircraft is not a trimmed one: its surfaces move every step (and in
turbulence its wind does), and JSBSim's own step may cost more for that. This tool separates the two:

1. it flies the bench's co-simulation (N Aerosondes at 120 Hz, the controller every FDM step, the
   default inner loop) once with every aircraft's ``run()`` wrapped to record the surface commands (and,
   with ``--turbulence``, the wind) that the fast lane wrote before it, and the aircraft's state after it;
2. it starts the same aircraft again (the backend's ``start``: the same trims) and replays the flight:
   per FDM step one compiled call writes the recorded inputs through direct property I/O (as the lane
   does), then the ``run()`` calls. JSBSim is deterministic, so the replay is the same flight: its
   states are checked against the recorded ones, bit for bit;
3. it times, interleaved over ``--rounds``: the bare loop (the same aircraft trimmed, no writes), the
   replay, and the co-simulation (the lane's own split of ``run()`` and the compiled call), in microseconds
   per aircraft-step.

The replay's cost over the bare loop is JSBSim flying the manoeuvre plus the minimal input writes any
controller needs; the co-simulation's cost over the replay is the rest of fwformation (the compiled
controller, inner loop, reads, recording) and what it costs JSBSim's caches.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from fwformation.backends.jsbsim.direct_io import write_nodes  # noqa: E402

_STATE = ("position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-ft", "velocities/u-fps",
          "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad")


@njit(cache=False)
def _write_step(set_fn, wptr, values, k, wptr_wind, winds, with_wind):
    """Write step ``k``'s recorded surfaces (and wind) to every aircraft."""
    write_nodes(set_fn, wptr, values[k])
    if with_wind:
        write_nodes(set_fn, wptr_wind, winds[k])


def _record(scn, n):
    """Fly the co-simulation once, recording each FDM step's inputs and each aircraft's state after it."""
    from fwformation.backends import get_backend
    from fwformation.sim.loop import simulate

    be = get_backend("jsbsim")
    surf, wind, state = [], [], []
    orig_start = be.start

    def start(s, g0):
        st = orig_start(s, g0)
        runs = be._runs
        fdms = be.fdms

        def wrapped(j, run):
            def call():
                if j == 0:
                    surf.append(be.surf.copy())
                    wind.append(be.wind_fps.copy())
                run()
                if j == n - 1:
                    state.append([[f[p] for p in _STATE] for f in fdms])
            return call

        be._runs = [wrapped(j, r) for j, r in enumerate(runs)]
        return st

    be.start = start
    rec = simulate(scn, be)
    if rec.status != "ok":
        raise RuntimeError(f"co-simulation: {rec.status}: {rec.message}")
    return np.array(surf), np.array(wind), np.array(state)


def main(argv=None) -> int:
    """Parse the options, record, check the replay, time the three loops."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--turbulence", action="store_true", help="the bench's moderate coherent turbulence")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    ap.add_argument("--rounds", type=int, default=5)
    o = ap.parse_args(argv)
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    import bench  # noqa: E402

    from fwformation.backends import get_backend
    from fwformation.sim.loop import simulate

    env = bench.TURBULENCE_ENV if o.turbulence else None
    scn = bench._cosim_scenario(o.n, o.duration, 1, env)
    surf, wind, state = _record(scn, o.n)
    steps = len(surf)
    with_wind = bool(o.turbulence)

    def replay(be, check=False):
        set_fn, wptr = be._direct[1], be._direct[3]
        runs = be._runs
        _write_step(set_fn, wptr, surf, 0, be.wptr_wind, wind, with_wind)  # compile outside the clock
        t0 = time.perf_counter()
        for k in range(steps):
            _write_step(set_fn, wptr, surf, k, be.wptr_wind, wind, with_wind)
            for run in runs:
                run()
        dt = time.perf_counter() - t0
        if check:
            got = np.array([[f[p] for p in _STATE] for f in be.fdms])
            if not np.array_equal(got, state[-1]):
                worst = float(np.max(np.abs(got - state[-1])))
                raise RuntimeError(f"the replay is not the co-simulation's flight (largest state difference {worst:g})")
        return dt / (steps * o.n)

    def bare(be):
        runs = be._runs
        t0 = time.perf_counter()
        for _ in range(steps):
            for run in runs:
                run()
        return (time.perf_counter() - t0) / (steps * o.n)

    be = bench.started_backend(scn)
    replay(be, check=True)  # the same flight, bit for bit, or an error
    be.close()
    print(f"replay check: the replayed flight's final states equal the co-simulation's ({steps} FDM steps, "
          f"{o.n} aircraft{', coherent turbulence' if with_wind else ''})")
    rows = {"bare": [], "replay": [], "co-sim": [], "run": [], "compiled": []}
    for _ in range(o.rounds):
        be = bench.started_backend(scn)
        rows["bare"].append(bare(be))
        be.close()
        be = bench.started_backend(scn)
        rows["replay"].append(replay(be))
        be.close()
        be = get_backend("jsbsim")
        simulate(scn, be)
        lt = be.lane_times
        per = lt["fdm_steps"] * o.n
        rows["run"].append(lt["run_s"] / per)
        rows["compiled"].append(lt["tick_s"] / per)
        rows["co-sim"].append((lt["run_s"] + lt["tick_s"]) / per)
    med = {k: statistics.median(v) for k, v in rows.items()}
    ratio = lambda a, b: statistics.median(x / y for x, y in zip(rows[a], rows[b]))  # noqa: E731
    print(f"us per aircraft-step, median of {o.rounds} interleaved rounds (the co-simulation: the lane's run() "
          f"and compiled call, its hand-offs out):")
    print(f"   bare (trimmed, no writes)   {med['bare'] * 1e6:6.2f}")
    print(f"   replay (the same flight)    {med['replay'] * 1e6:6.2f}   {ratio('replay', 'bare'):.3f}x bare")
    print(f"   co-simulation               {med['co-sim'] * 1e6:6.2f}   {ratio('co-sim', 'bare'):.3f}x bare, "
          f"{ratio('co-sim', 'replay'):.3f}x the replay (run() {med['run'] * 1e6:.2f}, compiled {med['compiled'] * 1e6:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
