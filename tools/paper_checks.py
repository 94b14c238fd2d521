#!/usr/bin/env python3
"""Reproduce the README's figures on the paper's scenarios and on its corrections.

    python tools/paper_checks.py [--json FILE]

For each bundled paper scenario (kinematic backend): every follower's final
and second-half RMS slot error with the default (corrected) controller, and
the same run with one correction switched back to the paper's form:

* ``virtual_parent_twist: linear``  (Lemma 1's linear combination of twists)
* ``prti_feedforward: none``        (the paper's virtual-leader velocity, without the slot's own twist)

* ``prti_feedforward: ideal``       (the rigid formation's slot rates, the default before issue 12)

Also the Theorem 1 branch check: how many random slots the paper's plain
arctan sends backwards (v_F^x < 0), against atan2; and (issue 12, P-RTI):

* the error against ``dt``: the 7-agent S-turn of the issue (a chain of six
  levels with one two-parent node) and a 12-level chain, every follower's
  second-half RMS slot error with each ``prti_feedforward``: started in
  formation for 40 s at dt 0.04 ... 0.0025 s (the discretisation's floor, and
  its observed order), and as the issue measured it, 160 s from an initial
  error at dt 0.01 and 0.002 s;
* Table I explained: the jumps of the exact ideal formation at the switches
  between its segments (level by level), the error up to the first switch of a
  run started in formation, and the default run's second-half RMS and final error.

``--quick`` runs the dt study for 20 s at three step sizes only.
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
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import chain_text as _chain_text, sturn_text  # noqa: E402

from fwformation.backends import get_backend  # noqa: E402
from fwformation.formation.feasibility import feasible_attitude, slot_velocity  # noqa: E402
from fwformation.config.scenario import bundled_dir, load_scenario  # noqa: E402
from fwformation.sim.loop import simulate  # noqa: E402

VARIANTS = {
    "corrected (default)": {},
    "paper Lemma 1 twist": {"virtual_parent_twist": "linear"},
    "paper (no P-RTI slot twist)": {"prti_feedforward": "none"},
    "rigid slot rates (old ideal)": {"prti_feedforward": "ideal"},
}

# the S-turn (L, then A..F a chain of six levels, D with two parents), 160 s from initial errors
STURN = sturn_text(160.0, initial_errors=True)


def chain_text(levels: int = 12) -> str:
    """The S-turn's reference flown by a chain of ``levels`` followers (the first one 1.5 m off its slot)."""
    return _chain_text(levels, 160.0, name="chain-12", first_error=True)


def _text_scenario(text: str):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "s.yaml"
        p.write_text(text, encoding="utf-8")
        return load_scenario(p)


def _second_half_rms(rec) -> np.ndarray:
    pe = rec.pos_err_m
    return np.sqrt((pe[len(rec.t) // 2:] ** 2).mean(axis=0))


def _in_formation(scn):
    return dataclasses.replace(scn, agents=tuple(
        dataclasses.replace(a, initial_position_error_m=(0, 0, 0), initial_attitude_error_rad=(0, 0, 0)) for a in scn.agents))


def _runs(base, dts, modes=("exact", "ideal", "finite_difference")) -> dict:
    res = {}
    for mode in modes:
        res[mode] = {}
        for dt in dts:
            scn = dataclasses.replace(base, dt_s=dt, controller=dataclasses.replace(base.controller, prti_feedforward=mode))
            rec = simulate(scn, get_backend("kinematic"))
            rms = _second_half_rms(rec)
            fol = [k for k in range(len(rec.ids)) if k != rec.root]
            res[mode][dt] = {"status": rec.status, "per_follower_m": {rec.ids[k]: float(rms[k]) for k in fol},
                             "final_max_m": float(rec.pos_err_m[-1, fol].max())}
    return res


def dt_study(quick: bool = False) -> dict:
    """Every follower's second-half RMS against dt, per feed-forward, on the S-turn and the 12-level chain:
    ``order`` started in formation (the discretisation's floor alone), ``issue`` the issue's protocol
    (160 s from the initial errors, dt 0.01 and 0.002 s)."""
    out = {}
    for label, text in (("s-turn (7 agents, 6 levels)", STURN), ("chain of 12", chain_text())):
        base = _text_scenario(text)
        dts = (0.04, 0.02, 0.01) if quick else (0.04, 0.02, 0.01, 0.005, 0.0025)
        dur = 20.0 if quick else 40.0
        out[label] = {"order": {"duration_s": dur, "results": _runs(_in_formation(base).with_duration(dur), dts)}}
        if not quick:
            out[label]["issue"] = {"duration_s": base.duration_s, "results": _runs(base, (0.01, 0.002))}
    return out


def _print_dt_study(study: dict) -> None:
    for label, blocks in study.items():
        for kind, block in blocks.items():
            how = "started in formation" if kind == "order" else "from the initial errors (the issue's protocol)"
            print(f"\nP-RTI: {label}, {block['duration_s']:g} s {how}: second-half RMS slot error (m) of every "
                  "follower (level order)" + ("; order: log2 of the worst follower's ratio per halving of dt" if kind == "order" else ""))
            for mode, by_dt in block["results"].items():
                dts = sorted(by_dt, reverse=True)
                for dt in dts:
                    r = by_dt[dt]
                    vals = " ".join(f"{v:9.2e}" for v in r["per_follower_m"].values())
                    bad = "" if r["status"] == "ok" and r["final_max_m"] < 1.0 else f"  ({r['status']}, final {r['final_max_m']:.3g} m: diverged)"
                    print(f"  {mode:<18} dt {dt:<6g} {vals}{bad}")
                if kind == "order":
                    worst = [max(by_dt[dt]["per_follower_m"].values()) for dt in dts]
                    orders = [np.log(worst[i] / worst[i + 1]) / np.log(dts[i] / dts[i + 1]) for i in range(len(dts) - 1)]
                    print(f"  {mode:<18} order {' '.join(f'{o:5.2f}' for o in orders)}")


def table1_explained() -> dict:
    """Where Table I's remaining error comes from: the ideal formation jumps at the switches."""
    from fwformation.formation.prti import prti_formation
    from fwformation.geometry.lie import so3_log

    scn = load_scenario(bundled_dir("scenarios") / "paper_10_table1.yaml")
    lv = scn.dag.level
    ref = scn.reference
    jumps = {}
    for seg in ref.segments[:-1]:
        tb = seg.until_s
        i = int(ref.segment_index(np.array([tb]))[0])
        a, b = prti_formation(scn, [tb], [i]), prti_formation(scn, [tb], [i + 1])
        att = np.linalg.norm(so3_log(np.swapaxes(a.R_bar[0], -1, -2) @ b.R_bar[0]), axis=-1)
        pos = np.linalg.norm(a.h[0, :, :3, 3] - b.h[0, :, :3, 3], axis=-1)
        jumps[tb] = {int(level): {"R_bar_jump_rad": float(att[lv == level].max()), "slot_position_jump_m": float(pos[lv == level].max())}
                     for level in range(1, int(lv.max()) + 1)}
    still = dataclasses.replace(scn, agents=tuple(dataclasses.replace(a, initial_position_error_m=(0, 0, 0), initial_attitude_error_rad=(0, 0, 0))
                                                  for a in scn.agents))
    rec0 = simulate(still, get_backend("kinematic"))
    k20 = int(round(ref.segments[0].until_s / scn.dt_s))
    out = {"jumps": jumps, "in_formation_max_before_first_switch_m": float(rec0.pos_err_m[:k20, 1:].max()),
           "in_formation_final_max_m": float(rec0.pos_err_m[-1, 1:].max())}
    for mode in ("exact", "ideal"):
        rec = simulate(dataclasses.replace(scn, controller=dataclasses.replace(scn.controller, prti_feedforward=mode)), get_backend("kinematic"))
        rms = _second_half_rms(rec)
        out[mode] = {"rms_2nd_half_by_level_m": {int(level): float(rms[lv == level].max()) for level in range(1, int(lv.max()) + 1)},
                     "final_max_m": float(rec.pos_err_m[-1, 1:].max())}
    return out


def _print_table1(t1: dict) -> None:
    print("\nTable I explained: the exact ideal formation jumps where a derivative of the reference twist does")
    for tb, by_level in t1["jumps"].items():
        print(f"  switch at t = {tb:g} s: " + ", ".join(
            f"level {lv}: R_bar {j['R_bar_jump_rad']:.4f} rad, slot {j['slot_position_jump_m']:.3f} m" for lv, j in by_level.items()))
    print(f"  started in formation: max error before the first switch {t1['in_formation_max_before_first_switch_m']:.2e} m, "
          f"final {t1['in_formation_final_max_m']:.2e} m")
    for mode in ("exact", "ideal"):
        r = t1[mode]
        print(f"  default run, {mode:<6}: second-half RMS by level " + ", ".join(f"{lv}: {v:.3g}" for lv, v in r["rms_2nd_half_by_level_m"].items())
              + f" m; final max {r['final_max_m']:.2e} m")


def run(name: str, variant: dict) -> dict:
    scn = load_scenario(bundled_dir("scenarios") / f"{name}.yaml")
    scn = dataclasses.replace(scn, controller=dataclasses.replace(scn.controller, **variant))
    t0 = time.perf_counter()
    rec = simulate(scn, get_backend("kinematic"))
    wall = time.perf_counter() - t0
    pe = rec.pos_err_m
    half = len(rec.t) // 2
    fol = [k for k in range(len(rec.ids)) if k != rec.root]
    return {
        "wall_s": wall,
        "final_max_m": float(pe[-1, fol].max()),
        "rms_2nd_half_max_m": float(np.sqrt((pe[half:, fol] ** 2).mean(axis=0)).max()),
        "per_follower_final_m": {rec.ids[k]: float(pe[-1, k]) for k in fol},
    }


def arctan_branch(n: int = 100000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    w = rng.uniform(-0.3, 0.3, size=(n, 3))
    v = np.zeros((n, 3))
    v[:, 0] = rng.uniform(15, 30, size=n)
    v_all = v
    p = rng.uniform(-150, 150, size=(n, 3))
    tau = slot_velocity(w, v, p)
    keep = np.linalg.norm(tau, axis=-1) > 1e-6
    w, v, p, tau = w[keep], v[keep], p[keep], tau[keep]
    out = {}
    for form in ("atan2", "paper"):
        R, _ = feasible_attitude(w, v, p, 0.0, form)
        vx = np.einsum("...ji,...j->...i", R, tau)[:, 0]
        out[form] = {"backwards_frac": float(np.mean(vx < 0)), "min_vx_mps": float(vx.min())}
    out["tau_x_negative_frac"] = float(np.mean(tau[:, 0] < 0))

    def ball(radius):  # uniform in the ball's volume
        x = rng.normal(size=(n, 3))
        return radius * x / np.linalg.norm(x, axis=1, keepdims=True) * rng.uniform(0, 1, size=(n, 1)) ** (1 / 3)

    out["tau_x_negative_frac_ball"] = float(np.mean(slot_velocity(ball(0.3), v_all, ball(150.0))[:, 0] < 0))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--quick", action="store_true", help="the dt study for 20 s at three step sizes")
    args = ap.parse_args(argv)
    results = {"scenarios": {}, "theorem1_branch": arctan_branch()}
    # warm up the compiled kernel so the wall times are run times
    simulate(load_scenario(bundled_dir("scenarios") / "paper_5_line.yaml").with_duration(0.1), get_backend("kinematic"))
    print(f"{'scenario':<18}{'controller':<38}{'final max m':>13}{'RMS 2nd half m':>16}{'wall s':>8}")
    for name in ("paper_5_line", "paper_5_helix", "paper_10_table1"):
        results["scenarios"][name] = {}
        for label, variant in VARIANTS.items():
            r = run(name, variant)
            results["scenarios"][name][label] = r
            print(f"{name:<18}{label:<38}{r['final_max_m']:>13.3g}{r['rms_2nd_half_max_m']:>16.3g}{r['wall_s']:>8.2f}")
    b = results["theorem1_branch"]
    print(
        f"Theorem 1 on 1e5 random slots (each component of p in +-150 m and of w in +-0.3 rad/s, uniform; "
        f"v 15-30 m/s): tau_x < 0 in "
        f"{100 * b['tau_x_negative_frac']:.2f} %; paper arctan flies backwards in {100 * b['paper']['backwards_frac']:.2f} % "
        f"(min v_F^x {b['paper']['min_vx_mps']:.1f} m/s), atan2 in {100 * b['atan2']['backwards_frac']:.2f} %; "
        f"with p and w uniform in balls of 150 m and 0.3 rad/s, tau_x < 0 in {100 * b['tau_x_negative_frac_ball']:.2f} %"
    )
    results["table1_explained"] = table1_explained()
    _print_table1(results["table1_explained"])
    results["prti_dt_study"] = dt_study(args.quick)
    _print_dt_study(results["prti_dt_study"])
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
