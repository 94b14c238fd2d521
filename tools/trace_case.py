#!/usr/bin/env python3
"""Why one random formation of ``tools/robustness.py`` flies badly: the per-follower, per-axis trace.

    python tools/robustness.py ... --json FILE          # find the bad case (airframe, case index)
    python tools/trace_case.py --airframe J3Cub --case 3 --weather moderate [--seed 1] [--loop energy]
                               [--override '{"energy": {...}}'] [--backend-set JSON] [--npz FILE]

Flies case ``--case`` of ``--airframe`` (the same draw as the benchmark's, seed words ``[seed,
airframe index, case]``) and prints, for every follower, the second-half RMS of its slot error
split into the slot frame's axes (along-track x, cross-track y, vertical z: the error
``(g_G gbar)^-1 g`` the controller itself measures), and for the worst follower: the RMS of
airspeed minus ground speed and of their rates (how much of the air's motion the aircraft
sees), the fraction of the second half the throttle sits at 0 or 1, the bank at its limit, alpha
beyond the operating limit, and the RMS gust against the airframe's speed; then the throttle's
time held at full (an energy deficit) and at idle (an excess) with each one's longest spell, and
the strongest 10 s mean up- and downdraft against the airframe's full-power climb and idle
descent at its speed (its ``limits`` tables), with the lowest airspeed against the protection floor;
and for the root (what its followers have to follow): its ground-speed range against the reference's,
the RMS of its climb rate about its mean, and its throttle's range and time at 0 and 1.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))


def trace(data: dict, overrides: dict | None = None) -> dict:
    """Fly the scenario mapping ``data`` on JSBSim; per-follower slot errors (T, N, 3) and the extras."""
    import fwformation.sim.loop as loop
    from fwformation.backends import get_backend
    from fwformation.config.scenario import parse_scenario
    from fwformation.formation.controller import FormationController
    from fwformation.formation.topology import convex_combination_twist
    from fwformation.geometry.lie import se3_from_rp, se3_inv

    import robustness

    if overrides:
        robustness._override_airframes(overrides)
    errs = []

    class Traced(FormationController):
        def step(self, g_ref, xi_ref, g, xi_measured=None, slot_rates=None, views=None):
            out = super().step(g_ref, xi_ref, g, xi_measured, slot_rates, views)
            e_all = np.full((self.n, 3), np.nan)
            src = xi_measured if xi_measured is not None else out.cmd
            for idx, par, lam, pbar, _phi, _ident in self.groups:
                gs, xs = g[par], src[par]
                gG = gs[:, 0] if par.shape[1] == 1 else convex_combination_twist(gs, xs, lam, self.method)[0]
                e = se3_inv(gG @ se3_from_rp(out.R_bar[idx], pbar)) @ g[idx]
                e_all[idx] = e[:, :3, 3]
            errs.append(e_all)
            return out

    loop.make_controller = lambda scn, engine="auto": Traced(scn)
    scn = parse_scenario(copy.deepcopy(data), data["name"])
    rec = loop.simulate(scn, get_backend("jsbsim"), lane=False, on_step=lambda *a: None)
    return {"scn": scn, "rec": rec, "e": np.array(errs[:rec.n_rows])}


def main(argv=None) -> int:
    import robustness

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--airframe", required=True)
    ap.add_argument("--case", type=int, required=True)
    ap.add_argument("--weather", default="moderate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loop", default="energy")
    ap.add_argument("--field", default="coherent")
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--override", metavar="JSON")
    ap.add_argument("--backend-set", metavar="JSON", help="keys set in the case's backend section (as robustness.py's)")
    ap.add_argument("--npz", metavar="FILE", help="save the traces (t, slot errors, extras)")
    args = ap.parse_args(argv)
    ai = list(robustness.AIRFRAMES).index(args.airframe) if args.airframe in robustness.AIRFRAMES else None
    if ai is None:
        others = sorted({"t6texan2", "c172r", args.airframe} - set(robustness.AIRFRAMES))
        ai = len(robustness.AIRFRAMES) + others.index(args.airframe)
    kind = "helix" if args.case % 2 == 0 else "sturn"
    data = robustness.random_scenario([args.seed, ai, args.case], args.airframe, kind, args.duration)
    data["backend"]["inner_loop"] = args.loop
    data["environment"] = robustness.environment(args.weather, args.field)
    if args.backend_set:
        data["backend"].update(json.loads(args.backend_set))
    res = trace(data, json.loads(args.override) if args.override else None)
    rec, e, scn = res["rec"], res["e"], res["scn"]
    t = rec.t
    half = t >= t[-1] / 2
    print(f"{args.airframe} case {args.case} ({kind}), {args.weather}, {args.loop}: status {rec.status} "
          f"{rec.message}; reference v {data['reference']['v']} m/s, omega {data['reference']['omega']}")
    print("follower  rms total  along  cross  vertical (m, 2nd half)")
    worst, wv = None, -1.0
    for j, a in enumerate(scn.agents):
        if j == scn.dag.root:
            continue
        r = np.sqrt(np.nanmean(e[half, j] ** 2, axis=0))
        tot = float(np.sqrt((r ** 2).sum()))
        print(f"  {a.id:6s}  {tot:7.3f}  {r[0]:6.3f} {r[1]:6.3f} {r[2]:6.3f}   parents {a.parents}")
        if tot > wv:
            worst, wv = j, tot
    ex = rec.extras
    v = np.linalg.norm(np.diff(rec.g[:, :, :3, 3], axis=0), axis=-1) / np.diff(t)[:, None]
    va = ex["airspeed_mps"][1:]
    h = half[1:]
    d = va[:, worst] - v[:, worst]
    thr = ex["cmd_throttle"][:, worst]
    bank = ex["body_roll"][:, worst]
    from fwformation.backends.jsbsim.airframe import find_airframe
    lim = find_airframe(args.airframe).limits
    wind = np.stack([ex["wind_n"], ex["wind_e"], ex["wind_d"]], axis=-1)[:, worst]
    gust = wind - wind[half].mean(axis=0)
    print(f"worst {scn.agents[worst].id}: airspeed - ground speed rms {np.sqrt(np.mean((d[h] - d[h].mean()) ** 2)):.2f} m/s; "
          f"gust rms (n, e, d) {np.sqrt(np.mean(gust[half] ** 2, axis=0)).round(2)} m/s at V {np.mean(v[h, worst]):.1f} m/s; "
          f"throttle at 0/1 {np.mean((thr[half] <= 0.001) | (thr[half] >= 0.999)):.2f}; "
          f"bank at limit {np.mean(np.abs(bank[half]) >= 0.98 * lim['max_bank_rad']):.2f}; "
          f"alpha > operating {np.mean(ex['alpha_rad'][half, worst] > lim['alpha_max_rad']):.2f}; "
          f"speed error rms {np.sqrt(np.mean((v[h, worst] - rec.cmd[1:, worst, 3][h]) ** 2)):.2f} m/s")
    # the saturation's direction and its longest spell (s), over the whole run: an energy deficit (throttle at
    # 1) or an excess (at 0) that the airframe cannot cover, and the vertical gust against its climb / descent
    dts = float(np.median(np.diff(t)))
    for name, sat in (("full", thr >= 0.999), ("idle", thr <= 0.001)):
        longest = run = 0
        for x in sat:
            run = run + 1 if x else 0
            longest = max(longest, run)
        print(f"  throttle at {name}: {np.mean(sat[half]):.2f} of the 2nd half, longest spell {longest * dts:.1f} s")
    w_d = wind[:, 2]
    w_lp = np.convolve(w_d, np.ones(max(int(round(10.0 / dts)), 1)) / max(int(round(10.0 / dts)), 1), mode="same")
    vm = float(np.mean(v[h, worst]))
    from fwformation.backends.jsbsim.energy import energy_limits
    el = energy_limits(lim, find_airframe(args.airframe).data)
    climb = float(np.interp(vm, [el[f"climb_v{k}"] for k in range(4)], [el[f"climb_r{k}"] for k in range(4)]))
    desc = float(np.interp(vm, [el[f"descent_v{k}"] for k in range(4)], [el[f"descent_r{k}"] for k in range(4)]))
    print(f"  vertical wind (down +) 10 s mean: max {w_lp.max():.2f}, min {w_lp.min():.2f} m/s; the airframe's "
          f"full-power climb {climb:.2f} m/s and idle descent {desc:.2f} m/s at {vm:.1f} m/s; airspeed min "
          f"{float(np.min(ex['airspeed_mps'][:, worst])):.1f} m/s (floor {el['va_floor']:.1f})")
    # the root: what its followers have to follow (its speed swing and its climb), and how it uses its throttle
    # (the stops it holds: 0 and 1, or its power reserve's; energy.power_reserve / parent_priority)
    r0 = scn.dag.root
    if r0 in getattr(rec, "flown", range(len(scn.agents))) and "cmd_throttle" in ex:
        tr = ex["cmd_throttle"][:, r0][half]
        vr, vz = v[h, r0], -np.diff(rec.g[:, r0, 2, 3])[h] / np.diff(t)[h]
        print(f"root {scn.agents[r0].id}: ground speed {vr.min():.1f}..{vr.max():.1f} m/s (reference "
              f"{data['reference']['v']} m/s), climb rate about its mean rms {np.std(vz):.2f} m/s; throttle "
              f"{tr.min():.2f}..{tr.max():.2f}, at 0 / 1 {np.mean(tr <= 0.001):.2f} / {np.mean(tr >= 0.999):.2f} of the 2nd half")
    if args.npz:
        np.savez(args.npz, t=t, e=e, v=v, cmd=rec.cmd, **{k: np.asarray(x) for k, x in ex.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
