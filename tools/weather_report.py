#!/usr/bin/env python3
"""The formation in weather: paper_5_helix on JSBSim in calm air, a crosswind and three turbulence
severities, with the coherent field (one for every aircraft) beside JSBSim's own (one per aircraft).

    python tools/weather_report.py [--duration S] [--seeds N] [--altitudes 100,600] [--json FILE] [--quick]

Per case and altitude it flies ``paper_5_helix`` (its reference moved to the altitude) for
``--duration`` seconds (default 120) with seeds 0..N-1 (default 3; calm and crosswind once: they
have no randomness) and prints the worst follower's RMS slot error over the second half (median
and largest over the seeds), the worst whole-run RMS, and what the followers felt: their
zero-mean gust correlation with the root's (the mean and the smallest over the followers and the
horizontal components, and the smallest vertical one; the median over the seeds;
:mod:`fwformation.analysis.windplot`) and the largest RMS of a
follower's gust relative to the root's.

The reference climbs (2.4 m/s): over 120 s from 100 m it reaches 390 m, and the coherent field
takes the MIL-spec values at the mean altitude (about 240 m; 750 m from 600 m).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fwformation.backends import get_backend  # noqa: E402
from fwformation.analysis.windplot import gust_statistics  # noqa: E402
from fwformation.config.scenario import bundled_dir, parse_scenario  # noqa: E402
from fwformation.sim.loop import simulate  # noqa: E402

CASES = [
    # label, environment, seeded
    ("calm", {}, False),
    ("5 m/s crosswind", {"wind_ned": [0.0, 5.0, 0.0]}, False),
    ("light, coherent", {"turbulence": "light"}, True),
    ("light, jsbsim", {"turbulence": "light", "turbulence_field": "jsbsim"}, True),
    ("moderate, coherent", {"turbulence": "moderate"}, True),
    ("moderate, jsbsim", {"turbulence": "moderate", "turbulence_field": "jsbsim"}, True),
    ("severe, coherent", {"turbulence": "severe"}, True),
    ("severe, jsbsim", {"turbulence": "severe", "turbulence_field": "jsbsim"}, True),
]


BACKEND_SET: dict = {}  # --backend-set (experiments)


def scenario(altitude_m: float, duration_s: float, env: dict, seed: int):
    import yaml

    path = bundled_dir("scenarios") / "paper_5_helix.yaml"
    data = yaml.safe_load(path.read_text())
    data = copy.deepcopy(data)
    data["duration"] = float(duration_s)
    data["seed"] = int(seed)
    data["reference"]["initial"]["position"][2] = -float(altitude_m)
    if env:
        data["environment"] = dict(env)
    if BACKEND_SET:
        data.setdefault("backend", {}).update(BACKEND_SET)
    return parse_scenario(data, f"paper_5_helix@{altitude_m:g}m")


def one(scn) -> dict:
    t0 = time.perf_counter()
    rec = simulate(scn, get_backend("jsbsim"))
    pe = rec.pos_err_m
    fol = [k for k in range(len(rec.ids)) if k != rec.root]
    half = len(rec.t) // 2
    out = {"status": rec.status, "message": rec.message, "t_end_s": float(rec.t[-1]) if rec.n_rows else 0.0,
           "wall_s": time.perf_counter() - t0,
           "worst_rms_2nd_half_m": float(np.sqrt((pe[half:, fol] ** 2).mean(axis=0)).max()) if rec.n_rows > 2 else None,
           "worst_rms_m": float(np.sqrt((pe[:, fol] ** 2).mean(axis=0)).max()) if rec.n_rows > 1 else None}
    st = gust_statistics(scn, rec) if scn.environment.turbulence != "none" else None
    if st:
        fs = [st[rec.ids[k]] for k in fol if rec.ids[k] in st]
        out["min_corr_horizontal"] = float(min(min(f["corr_with_root"][:2]) for f in fs))
        out["mean_corr_horizontal"] = float(np.mean([f["corr_with_root"][:2] for f in fs]))
        out["min_corr_vertical"] = float(min(f["corr_with_root"][2] for f in fs))
        out["max_relative_gust_rms_mps"] = float(max(max(f["relative_gust_rms_mps"]) for f in fs))
        out["gust_rms_mps"] = st[rec.ids[rec.root]]["gust_rms_mps"]
        out["followers"] = {rec.ids[k]: st[rec.ids[k]] for k in fol if rec.ids[k] in st}
    return out


def envelope_verdict(scn) -> str:
    """``fwformation check --backend jsbsim``'s verdict on the scenario (its mean wind included): "feasible", or
    "infeasible: " and the first reason (a turbulent case is judged on its mean wind, as ``check`` does)."""
    from fwformation.backends.jsbsim.airframe import envelope_report

    rep = envelope_report(scn)
    if rep.feasible:
        return "feasible"
    bad = [a for a in rep.agents if a.problems]
    more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
    return f"infeasible: {bad[0].id}: {bad[0].problems[0]}{more}"


def _fmt(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--altitudes", default="100,600", help="comma-separated reference altitudes, m")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--quick", action="store_true", help="10 s, one seed, 100 m, calm and moderate only")
    ap.add_argument("--markdown", action="store_true", help="also print the table as the docs' markdown")
    ap.add_argument("--backend-set", metavar="JSON", help="for experiments: keys set in every run's backend section")
    ap.add_argument("--cases", help="for experiments: only these cases, '|'-separated labels (e.g. 'severe, coherent')")
    args = ap.parse_args(argv)
    if (args.backend_set or args.cases) and args.markdown:
        raise SystemExit("--backend-set and --cases are for experiments: no --markdown (the docs' table) with them")
    if args.backend_set:
        BACKEND_SET.update(json.loads(args.backend_set))
    alts = [100.0] if args.quick else [float(a) for a in args.altitudes.split(",")]
    dur = 10.0 if args.quick else args.duration
    nseeds = 1 if args.quick else args.seeds
    cases = [c for c in CASES if c[0] in ("calm", "moderate, coherent", "moderate, jsbsim")] if args.quick else CASES
    if args.cases:
        want = set(args.cases.split("|"))
        cases = [c for c in cases if c[0] in want]
        if len(cases) != len(want):
            raise SystemExit(f"--cases: unknown case among {sorted(want)}; the cases are {[c[0] for c in CASES]}")
    res: dict = {"duration_s": dur, "seeds": nseeds, "altitudes_m": alts, "cases": {}}
    head = (f"{'alt m':>6} {'case':<20}{'worst RMS 2nd half m':>22}{'(max)':>8}{'whole-run m':>13}"
            f"{'corr h mean/min':>16}{'corr v min':>11}{'rel gust m/s':>13}{'gust rms m/s':>15}  status")
    print(f"paper_5_helix on JSBSim, {dur:g} s, seeds 0..{nseeds - 1} (median over the seeds; max of the worst RMS)")
    print(head)
    md = []
    for alt in alts:
        for label, env, seeded in cases:
            runs = [one(scenario(alt, dur, env, s)) for s in (range(nseeds) if seeded else [0])]
            key = f"{alt:g} m, {label}"
            res["cases"][key] = runs
            verdict = envelope_verdict(scenario(alt, dur, env, 0))
            res.setdefault("check", {})[key] = verdict

            def med(name):
                v = [r[name] for r in runs if r.get(name) is not None]
                return float(np.median(v)) if v else None

            worst = [r["worst_rms_2nd_half_m"] for r in runs if r["worst_rms_2nd_half_m"] is not None]
            status = ",".join(sorted({r["status"] if r["status"] == "ok" else f"{r['status']}@{r['t_end_s']:.0f}s"
                                      for r in runs}))
            g = [r["gust_rms_mps"] for r in runs if r.get("gust_rms_mps")]
            grms = "-" if not g else "/".join(f"{x:.1f}" for x in np.median(np.array(g), axis=0))
            print(f"{alt:6g} {label:<20}{_fmt(med('worst_rms_2nd_half_m')):>22}{_fmt(max(worst) if worst else None):>8}"
                  f"{_fmt(med('worst_rms_m')):>13}"
                  f"{_fmt(med('mean_corr_horizontal'), '+.2f') + ' / ' + _fmt(med('min_corr_horizontal'), '+.2f'):>16}"
                  f"{_fmt(med('min_corr_vertical'), '+.2f'):>11}{_fmt(med('max_relative_gust_rms_mps'), '.2f'):>13}"
                  f"{grms:>15}  {status}", flush=True)
            if verdict != "feasible":
                print(f"{'':6} {'':<20}check --backend jsbsim: {verdict}", flush=True)
            md.append(f"| {alt:g} m | {label} | {_fmt(med('worst_rms_2nd_half_m'))} / {_fmt(max(worst) if worst else None)} m"
                      f" | {_fmt(med('worst_rms_m'))} m"
                      f" | {_fmt(med('mean_corr_horizontal'), '+.2f')} / {_fmt(med('min_corr_horizontal'), '+.2f')}"
                      f" | {_fmt(med('min_corr_vertical'), '+.2f')} | {_fmt(med('max_relative_gust_rms_mps'), '.2f')}"
                      f" | {grms.replace('/', ' / ')} | {status.replace('fault@', 'fault at ')} |"
                      f" {'yes' if verdict == 'feasible' else '**no**'} |")
    if args.markdown:
        print()
        print("| altitude | case | worst RMS 2nd half (median / max) | whole-run RMS | gust corr. with root, horizontal "
              "(mean / min) | vertical (min) | relative gust RMS | gust RMS u/v/w | status | feasible (`check`) |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        print("\n".join(md))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
