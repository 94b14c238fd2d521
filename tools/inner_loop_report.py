#!/usr/bin/env python3
"""How far real flight dynamics pull the formation from the paper's kinematic ideal.

    python tools/inner_loop_report.py [--json FILE] [--duration S] [--quick] [--scenarios A,B] [--loops energy]

Flies the bundled paper scenarios on the kinematic backend and on JSBSim with
the inner loops (``energy``, ``path``, ``rate``), calm and in moderate
turbulence, and with the parents' twists commanded or measured, and prints
per case the worst follower's RMS slot error over the second half of the run,
the worst whole-run RMS, and the ratio of the 6-DOF to the kinematic
whole-run RMS. ``paper_10_table1`` is also run through
``fwformation check --backend jsbsim`` first: where the airframe cannot fly
the reference, that is said before any number.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fwformation.backends.jsbsim.airframe import find_airframe  # noqa: E402
from fwformation.backends import get_backend  # noqa: E402
from fwformation.formation.ideal import check_scenario, envelope_check  # noqa: E402
from fwformation.config.scenario import bundled_dir, load_scenario  # noqa: E402
from fwformation.sim.loop import simulate  # noqa: E402

CASES = [
    # label, backend overrides, environment overrides
    ("energy, calm", {"inner_loop": "energy"}, {}),
    ("energy, calm, measured parent twist", {"inner_loop": "energy", "parent_twist": "measured"}, {}),
    ("energy, moderate turbulence", {"inner_loop": "energy"}, {"turbulence": "moderate"}),  # the coherent field
    ("energy, moderate, JSBSim's own turbulence", {"inner_loop": "energy"},
     {"turbulence": "moderate", "turbulence_field": "jsbsim"}),
    ("energy, 5 m/s crosswind", {"inner_loop": "energy"}, {"wind_ned_mps": (0.0, 5.0, 0.0)}),
    ("path, calm", {"inner_loop": "path"}, {}),
    ("path, calm, measured parent twist", {"inner_loop": "path", "parent_twist": "measured"}, {}),
    ("path, moderate turbulence", {"inner_loop": "path"}, {"turbulence": "moderate"}),  # the coherent field
    ("path, moderate, JSBSim's own turbulence", {"inner_loop": "path"},
     {"turbulence": "moderate", "turbulence_field": "jsbsim"}),  # one generator per aircraft (incoherent)
    ("path, 5 m/s crosswind", {"inner_loop": "path"}, {"wind_ned_mps": (0.0, 5.0, 0.0)}),
    ("rate, calm", {"inner_loop": "rate"}, {}),
]


def metrics(rec):
    pe = rec.pos_err_m
    fol = [k for k in range(len(rec.ids)) if k != rec.root]
    half = len(rec.t) // 2
    return {
        "status": rec.status,
        "message": rec.message,
        "t_end_s": float(rec.t[-1]) if rec.n_rows else 0.0,
        "worst_rms_2nd_half_m": float(np.sqrt((pe[half:, fol] ** 2).mean(axis=0)).max()) if rec.n_rows > 1 else None,
        "worst_rms_m": float(np.sqrt((pe[:, fol] ** 2).mean(axis=0)).max()) if rec.n_rows else None,
        "root_rms_2nd_half_m": float(np.sqrt((pe[half:, rec.root] ** 2).mean())) if rec.n_rows > 1 else None,
        "per_follower_rms_2nd_half_m": {rec.ids[k]: float(np.sqrt((pe[half:, k] ** 2).mean())) for k in fol} if rec.n_rows > 1 else {},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--duration", type=float, help="override every scenario's duration (s)")
    ap.add_argument("--quick", action="store_true", help="paper_5_helix only, 10 s, path calm and rate calm")
    ap.add_argument("--scenarios", help="comma-separated bundled scenarios (default: paper_5_helix, paper_5_line, "
                                        "paper_10_table1)")
    ap.add_argument("--loops", help="comma-separated inner loops to fly (default: every case's; the kinematic "
                                    "reference is always flown)")
    args = ap.parse_args(argv)
    names = ["paper_5_helix"] if args.quick else ["paper_5_helix", "paper_5_line", "paper_10_table1"]
    if args.scenarios:
        names = [n.strip() for n in args.scenarios.split(",") if n.strip()]
    cases = [c for c in CASES if c[0] in ("energy, calm", "path, calm", "rate, calm")] if args.quick else CASES
    if args.loops:
        keep = {x.strip() for x in args.loops.split(",")}
        cases = [c for c in cases if c[1]["inner_loop"] in keep]
    out = {}
    print(f"{'scenario':<17}{'case':<42}{'status':<8}{'worst RMS 2nd half m':>21}{'worst RMS m':>13}{'x kinematic':>12}{'wall s':>8}")
    for name in names:
        scn = load_scenario(bundled_dir("scenarios") / f"{name}.yaml")
        if args.duration or args.quick:
            scn = scn.with_duration(10.0 if args.quick else args.duration)
        rep = envelope_check(scn, check_scenario(scn), lambda k: find_airframe(scn.agents[k].aircraft or scn.backend.aircraft).limits)
        problems = [f"{a.id}: {p}" for a in rep.agents for p in a.problems]
        out[name] = {"jsbsim_check_problems": problems, "cases": {}}
        if problems:
            print(f"{name}: `check --backend jsbsim` finds the airframe cannot fly it: {problems[0]} ({len(problems)} problems)")
        t0 = time.perf_counter()
        kin = metrics(simulate(scn, get_backend("kinematic")))
        out[name]["kinematic"] = kin
        print(f"{name:<17}{'kinematic':<42}{kin['status']:<8}{kin['worst_rms_2nd_half_m']:>21.3g}{kin['worst_rms_m']:>13.3g}{'1':>12}{time.perf_counter() - t0:>8.1f}")
        for label, bk, ek in cases:
            s = dataclasses.replace(scn, backend=dataclasses.replace(scn.backend, **bk),
                                    environment=dataclasses.replace(scn.environment, **ek))
            t0 = time.perf_counter()
            m = metrics(simulate(s, get_backend("jsbsim")))
            m["wall_s"] = time.perf_counter() - t0
            ratio = m["worst_rms_m"] / kin["worst_rms_m"] if m["worst_rms_m"] is not None else None
            m["ratio_to_kinematic"] = ratio
            out[name]["cases"][label] = m
            r2 = "-" if m["worst_rms_2nd_half_m"] is None else f"{m['worst_rms_2nd_half_m']:.3g}"
            r1 = "-" if m["worst_rms_m"] is None else f"{m['worst_rms_m']:.3g}"
            rr = "-" if ratio is None else f"{ratio:.2f}"
            st = m["status"] if m["status"] == "ok" else f"{m['status']}@{m['t_end_s']:.0f}s"
            print(f"{name:<17}{label:<42}{st:<8}{r2:>21}{r1:>13}{rr:>12}{m['wall_s']:>8.1f}")
            if m["status"] != "ok":
                print(f"    {m['message']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
