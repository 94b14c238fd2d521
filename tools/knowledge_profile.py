#!/usr/bin/env python
"""Where the links' and estimators' time goes: each compiled piece timed alone, per control step.

Usage::

    python tools/knowledge_profile.py [--n 1000] [--steps 300] [--repeats 7]

On the benchmark swarm of tools/bench.py (N agents, its edges) with the
bench's links and sensors (tools/bench.py section 6): a real run of ``--steps``
steps fills the message ring; then each piece replays steps 0 .. steps on a
fresh copy of the run's arrays (the same deliveries and fixes), inside one
compiled loop (no dispatcher, no Python), on the run's last state; the
fastest of ``--repeats`` is reported in microseconds per control step,
beside the controller step itself (``formation.kernels._step`` on the same state):

* the estimators (filter prediction with the accelerometer's deviates, GNSS
  fixes, the attitude error, the estimated configurations);
* the links' views (each edge's parent carried to now) and the fallbacks;
* the broadcast ring and the recording block (``know_after`` less the next);
* the slot errors against the true states (the true virtual parents), alone;
* the two kernels (``know_before``, ``know_after``) one after the other in one compiled loop, and
  the loop's two calls per step from Python (``Knowledge.before``/``after``: the argument
  conversion and the compiled entry points, which take the kernels' arrays as one table address),
  and the same calls with the 25-array tuple unboxed at each call (the entries before the table),
  interleaved, on the same state: what the calls cost beyond the compiled loop is the Python side.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    from numba import njit

    from bench import BENCH_LINKS, BENCH_SENSORS, swarm_dict
    from fwformation.sim import knowledge as kw
    from fwformation.backends.kinematic import KinematicBackend
    from fwformation.formation.kernels import FastFormationController, _step
    from fwformation.config.scenario import parse_scenario
    from fwformation.sim.loop import simulate

    n = args.n
    scn = parse_scenario({**swarm_dict(n, duration=args.steps * 0.01), "links": BENCH_LINKS, "sensors": BENCH_SENSORS},
                         "profile")
    rec = simulate(scn, KinematicBackend())  # the message ring filled, a real state, the kernels compiled
    g = np.ascontiguousarray(rec.g[-1])
    ring = rec.knowledge.arrays()[6]

    def fresh():
        kn = kw.Knowledge(scn)
        kn.start(g, np.zeros((n, 3)))
        kn.arrays()[6][:] = ring
        return kn.arrays()
    ctrl = FastFormationController(scn)
    gref = np.ascontiguousarray(scn.reference.g0).reshape(1, 4, 4)
    xi = np.ascontiguousarray(scn.reference.twist(np.zeros(1))[0])
    cmd = np.ascontiguousarray(rec.cmd[-1])
    R_bar = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    pe, ae = np.zeros(n), np.zeros(n)

    @njit
    def run(which, kt, g, gref, xi, cmd, R_bar, pe, ae, order, ia, fa, cfg, cf, R_prev, rates, m):
        (ki, kf, recv, edges, eoff, down, hist, pv, pstep, pv_s, hold, kfx, prev, pend, samp, gains, sig, rng64,
         attN, sensed, g_seen, est, last_cmd, dagi, dagf) = kt
        rng = rng64.view(np.uint64)
        c2, raw = cmd.copy(), cmd.copy()
        active = np.zeros(g.shape[0], dtype=np.bool_)
        for k in range(m + 1):
            if which == 0:
                _step(order, ia, fa, cfg, cf, R_prev, rates, gref, xi, g, c2, c2, raw, active, pe, ae, R_bar,
                      eoff[:0], pv[:0], hold[:0])
            elif which == 1:
                kw._estimate(k, ki, kf, g, kfx, prev, pend, samp, gains, sig, rng, attN, sensed, g_seen)
            elif which == 2:
                kw._views(k, ki, kf, recv, edges, hist, pv, pstep, pv_s)
            elif which == 3:
                kw._fallbacks(k, ki, kf, down, hold, last_cmd, dagf, g)
            elif which == 4:
                kw.know_after(k, kt, g, g_seen, gref, cmd, cmd, R_bar, pe, ae)
            elif which == 5:
                kw._true_errors(ki, g, gref, R_bar, dagi, dagf, pe, ae)

    names = ["controller step (formation/kernels._step, for scale)", "estimators", "links: views", "links: fallbacks",
             "after (know_after): ring, recording, true-state slot errors", "  of which: the true-state slot errors"]
    a = (ctrl.order, ctrl._ia, ctrl._fa, ctrl._cfg, ctrl._cf, ctrl._R_prev, np.zeros((n, 3)))
    out = {}
    for which in range(6):
        run(which, fresh(), g, gref, xi, cmd, R_bar, pe, ae, *a, 1)
        best = min(_timed(lambda kt: run(which, kt, g, gref, xi, cmd, R_bar, pe, ae, *a, args.steps), fresh())
                   for _ in range(args.repeats))
        out[names[which]] = best / (args.steps + 1) * 1e6
    # the two kernels together, one step after the other, in one compiled loop: what the calls from
    # Python cost beyond this is the Python side alone (the pieces above share the cache less)
    @njit
    def together(kt, g, gref, cmd, R_bar, pe, ae, m):
        for k in range(m + 1):
            gs = kw.know_before(k, kt, g)
            kw.know_after(k, kt, g, gs, gref, cmd, cmd, R_bar, pe, ae)
    together(fresh(), g, gref, cmd, R_bar, pe, ae, 1)

    # the loop's own two calls per step, from Python, as simulate makes them: through the table's
    # entries (Knowledge.before/after), and through the tuple's (the 25 arrays unboxed each call,
    # as before the table), interleaved
    from fwformation.formation.controller import ControlOutput

    def calls(kn, legacy=False):
        gg = g.copy()
        if legacy:
            kt = kn.arrays()
            b = kw._entry_point(kw.know_before, (0, kt, gg))
            f64 = np.ascontiguousarray
        t0 = time.perf_counter()
        for k in range(args.steps + 1):
            o = ControlOutput(cmd, cmd, np.zeros(n, dtype=bool), pe.copy(), ae.copy(), R_bar, None)
            if legacy:
                gs = b(k, kt, f64(gg, dtype=np.float64))
                a_args = (k, kt, f64(gg, dtype=np.float64), f64(gs, dtype=np.float64),
                          f64(gref[0], dtype=np.float64).reshape(1, 4, 4), f64(cmd, dtype=np.float64),
                          f64(o.cmd, dtype=np.float64), f64(o.R_bar, dtype=np.float64), o.pos_err_m, o.att_err_rad)
                if k == 0:
                    a = kw._entry_point(kw.know_after, a_args)
                a(*a_args)
            else:
                gs, _views = kn.before(k, gg)
                kn.after(k, gg, gs, gref[0], cmd, o)
        return time.perf_counter() - t0

    def fresh_kn():
        kn = kw.Knowledge(scn)
        kn.start(g, np.zeros((n, 3)))
        kn.arrays()[6][:] = ring
        return kn
    calls(fresh_kn())
    calls(fresh_kn(), True)
    best = {"table": [], "tuple": [], "together": []}
    for _ in range(args.repeats):  # interleaved: the machine's load falls on all three alike
        best["table"].append(calls(fresh_kn()))
        best["tuple"].append(calls(fresh_kn(), True))
        best["together"].append(_timed(lambda kt: together(kt, g, gref, cmd, R_bar, pe, ae, args.steps), fresh()))
    per = {key: min(v) / (args.steps + 1) * 1e6 for key, v in best.items()}
    kernels = sum(out[names[w]] for w in (1, 2, 3, 4))
    out["the two kernels together, one compiled loop"] = per["together"]
    out["  beyond the pieces alone (the pieces sharing the cache)"] = per["together"] - kernels
    out["the loop's two calls from Python, whole (table entries, now)"] = per["table"]
    out["  of which the Python side (beyond the compiled loop) "] = per["table"] - per["together"]
    out["the loop's two calls from Python, whole (tuple entries, before)"] = per["tuple"]
    out["  of which the Python side (beyond the compiled loop)"] = per["tuple"] - per["together"]
    E = int(sum(len(p) for p in scn.dag.parents))
    multi = int(sum(len(p) > 1 for p in scn.dag.parents))
    print(f"N = {n} agents, {E} edges, {multi} followers with two parents; fastest of {args.repeats}, us per control step;"
          f" load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} now")
    for name, us in out.items():
        print(f"  {name:<62} {us:8.1f}")
    return 0


def _timed(fn, kt):
    t0 = time.perf_counter()
    fn(kt)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
