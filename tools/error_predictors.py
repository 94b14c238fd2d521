#!/usr/bin/env python3
"""What predicts a random formation's error: its calm-air margins against its error in a weather.

    python tools/error_predictors.py RUN.json [RUN2.json ...] --airframe J3Cub --weather moderate
                                     [--inner-loop energy] [--split 'climb_margin / sigma_w=1.5'] [--json FILE]

The files are ``tools/robustness.py --json`` outputs. Each random formation of
``--airframe`` flown in ``--weather`` is drawn again from its seed (the
generator is deterministic: ``numpy.random.default_rng([seed, a, i])``, no
flight needed), and ``check --backend jsbsim``'s report in calm air gives its
margins (the least over the slots and the run, m/s):

* ``climb_margin``: the full-power climb at the slot's airspeed less the slot's climb;
* ``descent_margin``: the idle descent at the slot's airspeed (the steepest that does not gain
  speed) less the slot's descent;
* ``slow_margin``: the lowest slot airspeed less the envelope's minimum;
* ``fast_margin``: the envelope's maximum less the highest slot airspeed;
* ``sigma_w``: the vertical gusts' RMS (MIL-HDBK-1797) at the reference's mean altitude, in the
  weather flown (the field's own; 0 without turbulence);
* ``climb_margin / sigma_w``, ``descent_margin / sigma_w``: the margins in units of that RMS
  (turbulent weather only), and ``power_margin / sigma_w`` the lesser of the two: what a
  downdraft (climb) or an updraft (descent) of that many RMS takes away.

It prints, for each, Spearman's rank correlation with the worst follower's
second-half RMS error and its two-sided p-value (``scipy.stats.spearmanr``),
over the formations that flew to the end. The formations are the ones the
benchmark drew; a correlation found here says what to test on other seeds, it
is not itself a result on held-out cases.

``--split NAME=VALUE`` also gives the benchmark's statistics (``tools/robustness.py``'s
median, p90 with its 95 % bounds, max, faults, and the goal's verdict) for the
formations with the predictor at or above ``VALUE`` and for those below it. A
threshold is tested on formations it was not chosen on.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import robustness  # noqa: E402

PREDICTORS = ("climb_margin", "descent_margin", "slow_margin", "fast_margin", "sigma_w", "climb_margin / sigma_w",
              "descent_margin / sigma_w", "power_margin / sigma_w")


def formation_margins(data: dict, weather: str, field: str = "coherent") -> dict:
    """A scenario mapping's calm-air margins (m/s) and its vertical gusts' RMS in ``weather`` (see the docstring)."""
    from fwformation.backends.atmosphere import scenario_turbulence
    from fwformation.backends.jsbsim.airframe import envelope_report, find_airframe
    from fwformation.config.scenario import parse_scenario

    calm = copy.deepcopy(data)
    calm["environment"] = {}
    scn = parse_scenario(calm, calm.get("name", "formation"))
    rep = envelope_report(scn)
    lo, hi = (float(x) for x in find_airframe(data["backend"]["aircraft"]).limits["airspeed_envelope_mps"])
    flown = [a for a in rep.agents if a.climb_margin_mps is not None]
    wx = copy.deepcopy(data)
    wx["environment"] = robustness.environment(weather, field)
    params, _ = scenario_turbulence(parse_scenario(wx, wx.get("name", "formation")))
    sigma_w = params.sigma_w_mps if params is not None else 0.0
    climb = min(a.climb_margin_mps for a in flown)
    descent = min(a.descent_margin_mps for a in flown)

    def ratio(x):
        return x / sigma_w if sigma_w > 0 else None

    return {"climb_margin": climb, "descent_margin": descent,
            "slow_margin": min(a.v_required_mps[0] for a in flown) - lo,
            "fast_margin": hi - max(a.v_required_mps[1] for a in flown),
            "sigma_w": sigma_w,
            "climb_margin / sigma_w": ratio(climb), "descent_margin / sigma_w": ratio(descent),
            "power_margin / sigma_w": ratio(min(climb, descent))}


def collect(files, airframe: str, weather: str, inner_loop: str = "energy") -> list[dict]:
    """One row per random formation of ``airframe`` flown in ``weather`` with ``inner_loop`` in the files:
    its seed, case, kind, error (None when the run did not fly to the end) and margins.

    Raises
    ------
    ValueError
        A file is not a ``tools/robustness.py --json`` output, or holds the same formation twice.
    """
    rows, seen = [], set()
    for f in files:
        try:
            doc = json.loads(Path(f).read_text())
            args, results = doc["args"], doc["results"]
            index = robustness.seed_index([a for a in args["airframes"].split(",") if a])
            duration, field = float(args["duration"]), args.get("field", "coherent")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"{f}: not a robustness --json output ({type(e).__name__}: {e})") from e
        for r in results:
            if (r.get("kind") == "named" or r.get("airframe") != airframe or r.get("weather") != weather
                    or r.get("inner_loop") != inner_loop or r.get("status") in ("infeasible", "thin")):
                continue
            seed = int(r.get("seed", args.get("seed", 0)))
            key = (seed, r["case"])
            if key in seen:
                raise ValueError(f"{f}: {airframe} seed {seed} case {r['case']} is in an earlier file too")
            seen.add(key)
            data = robustness.random_scenario([seed, index[airframe], r["case"]], airframe, r["kind"], duration)
            err = r["worst_rms_2nd_half_m"] if r["status"] == "ok" else None
            rows.append({"seed": seed, "case": r["case"], "kind": r["kind"], "status": r["status"], "error_m": err,
                         "time_to_1m_s": r.get("worst_time_to_1m_s"), **formation_margins(data, weather, field)})
    return rows


def correlations(rows: list[dict]) -> dict:
    """Spearman's rho and its p-value of each predictor with the error, over the rows that have both."""
    from scipy.stats import spearmanr

    out = {}
    for name in PREDICTORS:
        pairs = [(r[name], r["error_m"]) for r in rows if r.get(name) is not None and r["error_m"] is not None]
        if len(pairs) < 3 or len({p[0] for p in pairs}) < 2:
            out[name] = {"n": len(pairs), "rho": None, "p": None}
            continue
        x, y = np.array(pairs).T
        res = spearmanr(x, y)
        rho, p = float(res.statistic), float(res.pvalue)
        out[name] = {"n": len(pairs), "rho": rho if math.isfinite(rho) else None, "p": p if math.isfinite(p) else None}
    return out


def split(rows: list[dict], name: str, value: float, weather: str, inner_loop: str = "energy") -> dict:
    """The benchmark's statistics and goal cell (``tools/robustness.py``) for the rows with ``name`` at or above
    ``value`` (``"at or above"``) and below it (``"below"``); a row without the predictor is in neither."""
    out = {}
    for side, keep in (("at or above", lambda x: x >= value), ("below", lambda x: x < value)):
        sel = [{"status": r["status"], "worst_rms_2nd_half_m": r["error_m"], "worst_time_to_1m_s": r["time_to_1m_s"],
                "case": r["case"]} for r in rows if r.get(name) is not None and keep(r[name])]
        st = robustness._stats(sel)
        out[side] = {**st, "goal": robustness.goal_text(weather, inner_loop, st)}
    return out


def _split_arg(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    name = name.strip()
    if not sep or name not in PREDICTORS:
        raise argparse.ArgumentTypeError(f"NAME=VALUE with NAME one of {', '.join(PREDICTORS)}, got {text!r}")
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"VALUE must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"VALUE must be finite, got {value!r}")
    return name, v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("files", nargs="+", metavar="RUN.json", help="tools/robustness.py --json outputs")
    ap.add_argument("--airframe", required=True)
    ap.add_argument("--weather", required=True)
    ap.add_argument("--inner-loop", default="energy")
    ap.add_argument("--split", type=_split_arg, metavar="NAME=VALUE",
                    help="also the statistics at or above and below VALUE of predictor NAME")
    ap.add_argument("--json", metavar="FILE", help="also write the rows and the correlations to FILE")
    args = ap.parse_args(argv)
    try:
        rows = collect(args.files, args.airframe, args.weather, args.inner_loop)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: no {args.airframe} formation flown in {args.weather} with {args.inner_loop} in "
              f"{', '.join(args.files)}", file=sys.stderr)
        return 2
    corr = correlations(rows)
    faults = sum(r["error_m"] is None for r in rows)
    print(f"{args.airframe}, {args.weather}, {args.inner_loop}: {len(rows)} formations"
          + (f" ({faults} not flown to the end, left out)" if faults else ""))
    print(f"{'predictor (calm-air margins, m/s)':<36} {'n':>4} {'Spearman rho':>13} {'p':>9}")
    for name, c in corr.items():
        rho = "-" if c["rho"] is None else f"{c['rho']:+.3f}"
        p = "-" if c["p"] is None else f"{c['p']:.2g}"
        print(f"{name:<36} {c['n']:>4} {rho:>13} {p:>9}")
    doc = {"rows": rows, "correlations": corr}
    if args.split:
        name, value = args.split
        doc["split"] = {"predictor": name, "value": value, **split(rows, name, value, args.weather, args.inner_loop)}
        print(f"\nsplit at {name} = {value:g}:")
        for side in ("at or above", "below"):
            st = doc["split"][side]
            if not st["runs"]:
                print(f"  {side:<12} no formation")
                continue
            bounds = ("-" if st["p90_lower_m"] is None and st["p90_upper_m"] is None else
                      f"{robustness._fmt(st['p90_lower_m'], '.2f', '')} .. {robustness._fmt(st['p90_upper_m'], '.2f', '')} m")
            print(f"  {side:<12} {st['runs']:>4} formations, {st['faults']} faults: median / p90 / max "
                  f"{robustness._fmt(st['median_m'], '.3f', '')} / {robustness._fmt(st['p90_m'], '.3f', '')} / "
                  f"{robustness._fmt(st['max_m'], '.3f', '')} m, p90 bounds {bounds}; {st['goal']}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
