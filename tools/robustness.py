#!/usr/bin/env python3
"""How well the 6-DOF formation holds on formations nobody tuned for: a seeded robustness benchmark.

    python tools/robustness.py [--cases N] [--airframes A,B] [--weather W,...] [--inner-loop L,...]
                               [--field jsbsim] [--workers 2 | --scheduler tcp://HOST:8786] [--duration 80]
                               [--seed 0 | --seed 5,6,7,8] [--progress auto|on|off]
                               [--json FILE] [--write-docs docs/flight_control.md] [--named] [--gust-margin]
    python tools/robustness.py --pool A.json B.json     # the table of earlier --json outputs together

For every airframe (default ``aerosonde, c172p, J3Cub``) it draws ``N`` random
formations inside the airframe's envelope (:func:`random_scenario`, seeded:
case ``i`` of airframe ``a`` is ``numpy.random.default_rng([seed, a, i])``, the
same formation in every weather, for every inner loop and whichever other airframes
are in the run: :func:`seed_index`):

* 4-7 aircraft, a random DAG (each follower takes one parent, or with
  probability 0.4 two, among the last three agents before it; random convex
  weights; at most three follower levels, as the paper's 10-UAV example),
  slots 15-40 m from their virtual parent, behind it, up to 3 m up or down,
  no two slots closer than 8 m;
* the reference is, alternately, a climbing helix (constant twist; bank
  15-50 % of the airframe's limit, climb 0-40 % of its full-power climb) or a
  level sinusoidal S-turn (time-varying twist; peak bank 10-30 % of the limit,
  period 30-60 s), at a speed in the middle of the envelope;
* drawn again until ``fwformation check --backend jsbsim`` finds every slot
  feasible with no thin margin in calm air (every slot's airspeed more than
  5 % inside the envelope, bank and climb within 80 %); in the crosswind each
  formation is checked again in its wind (a slot's airspeed moves round the
  turn), and one the check calls infeasible there is not flown: it is counted
  apart (``+N infeasible`` in the table's runs) and left out of the statistics;
  in turbulence each run records the slots whose climb or descent margin ``check``
  warns is below 1.5 sigma_w of the vertical gusts (``gust_thin``), and with
  ``--gust-margin`` such a formation is not flown in that weather (``+N below the
  gust margin``);
* ``kp 0.5, ka 0.3``, 80 s at dt = 0.01 s, JSBSim at 100 Hz, seeded initial
  errors (2 m per axis, 1-3 deg).

It flies each in each weather: ``calm``, ``crosswind`` (a steady 5 m/s wind
from the east, ``wind_ned [0, -5, 0]``), ``light`` and ``moderate`` turbulence.
The turbulence field is a parameter (``--field``, an entry of :data:`FIELDS`):
``coherent`` (the default) is fwformation's own field, one frozen von Karman
turbulence field per run that every aircraft flies through
(``docs/atmosphere.md``); ``jsbsim`` is JSBSim's own MIL-F-8785C Dryden model,
one independent gust history per aircraft (not coherent across the formation). It reports per airframe and weather the
median, 90th percentile and maximum over the cases of the worst follower's
RMS slot error over the second half of the run, the number of runs that ended
in a fault, and the worst follower's time to 1 m (the first time after which
its error stays below 1 m; median and max, ``never`` when some follower never
stays below it). ``--named`` adds the cases of ``tools/cases/`` (the
near-stall case with ``ka 1.0`` and ``0.3``) and ``paper_5_helix``.

Each row gives the p90's distribution-free 95 % bounds and issue 14's goal
for its weather (:data:`GOALS`) with a verdict, ``holds``, ``fails`` or
``open`` (:mod:`fwformation.analysis.stats`). Several seeds (``--seed
5,6,7,8``) pool their formations in one table; ``--pool`` tables earlier
``--json`` outputs together and refuses a formation counted twice.

The runs go to ``--workers`` processes (default 2), or with ``--scheduler`` to a
Dask cluster's workers (as ``fwformation sweep --scheduler``). ``--write-docs FILE``
replaces the table between ``<!-- robustness:begin -->`` and
``<!-- robustness:end -->`` in FILE with this run's.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fwformation.analysis.stats import cases_for_upper_bound, goal_verdict, quantile_bounds  # noqa: E402
from fwformation.analysis.sweep import SweepError, check_scheduler_address  # noqa: E402
from fwformation.cli.progress import progress_bar  # noqa: E402
from fwformation.formation.envelope import GUST_POWER_MARGIN  # noqa: E402

AIRFRAMES = ("aerosonde", "c172p", "J3Cub")
WEATHER = ("calm", "crosswind", "light", "moderate")
#: turbulence fields: name -> function(level) -> the scenario's ``environment`` entries for that level
FIELDS = {"coherent": lambda level: {"turbulence": level, "turbulence_field": "coherent"},
          "jsbsim": lambda level: {"turbulence": level, "turbulence_field": "jsbsim"}}
DOC_BEGIN, DOC_END = "<!-- robustness:begin -->", "<!-- robustness:end -->"
#: issue 14's goals per weather: (p90 at most, max at most; None: no goal), metres of the worst follower's 2nd-half RMS
GOALS = {"calm": (0.1, 0.3), "light": (0.5, None), "moderate": (1.5, 3.0)}
#: the confidence of the p90's bounds and of the goal's verdict (fwformation.analysis.stats)
CONFIDENCE = 0.95


def environment(weather: str, field: str = "jsbsim") -> dict:
    """The scenario's ``environment`` section for a weather name, with the given turbulence field."""
    if weather == "calm":
        return {}
    if weather == "crosswind":
        return {"wind_ned": [0.0, -5.0, 0.0]}
    if field not in FIELDS:
        raise ValueError(f"unknown turbulence field {field!r} (known: {', '.join(FIELDS)})")
    return FIELDS[field](weather)


# ------------------------------------------------------------------ the generator
# the seed indices of the other airframes the docs' tables fly (their places in the docs' five-airframe runs)
TABLE_AIRFRAMES = {"c172r": 3, "t6texan2": 4}


def seed_index(airframes) -> dict:
    """Each airframe's index ``a`` in its formations' seeds ``[seed, a, i]``, the same whichever others are in the
    run: the bundled ones (:data:`AIRFRAMES`) by their place there, those of the docs' tables by
    :data:`TABLE_AIRFRAMES`, any other by its name (``5 + crc32(name) mod 10**6``)."""
    import zlib

    def index(af):
        if af in AIRFRAMES:
            return AIRFRAMES.index(af)
        if af in TABLE_AIRFRAMES:
            return TABLE_AIRFRAMES[af]
        return len(AIRFRAMES) + len(TABLE_AIRFRAMES) + zlib.crc32(af.encode()) % 10**6

    out = {af: index(af) for af in airframes}
    clash = [(a, b) for a in out for b in out if a < b and out[a] == out[b]]
    if clash:
        raise ValueError(f"airframes {clash[0][0]!r} and {clash[0][1]!r} would draw the same formations")
    return out


MAX_LEVEL = 3  # the deepest follower level (the root is level 0), as in the paper's 10-UAV example


def _dag(rng, n):
    """Parents and weights for agents 1..n-1 (agent 0 the root): one parent, or two with probability 0.4,
    among the last three agents before it that are above :data:`MAX_LEVEL`."""
    out = []
    level = [0]
    for i in range(1, n):
        cands = [k for k in range(i) if level[k] < MAX_LEVEL][-3:]
        if len(cands) >= 2 and rng.random() < 0.4:
            par = sorted(rng.choice(cands, size=2, replace=False).tolist())
            out.append((par, [round(float(rng.uniform(0.25, 0.75)), 3)]))
        else:
            par = [int(rng.choice(cands))]
            out.append((par, []))
        level.append(1 + max(level[p] for p in par))
    return out


def _offset(rng):
    r = rng.uniform(15.0, 40.0)
    a = math.radians(rng.uniform(110.0, 250.0))
    return [round(r * math.cos(a), 2), round(r * math.sin(a), 2), round(float(rng.uniform(-3.0, 3.0)), 2)]


def _reference(rng, kind, lim, speed):
    g0 = 9.80665
    bmax = float(lim["max_bank_rad"])
    sign = 1 if rng.random() < 0.5 else -1
    if kind == "helix":
        turn = g0 * math.tan(rng.uniform(0.15, 0.5) * bmax) / speed * sign
        climb = rng.uniform(0.0, 0.4) * float(lim.get("max_climb_rate_mps", 2.0))
        gam = math.asin(climb / speed)
        omega = [round(-turn * math.sin(gam), 6), 0.0, round(turn * math.cos(gam), 6)]
        return {"v": round(speed, 3), "omega": omega,
                "initial": {"position": [0, 0, -300], "euler_deg": [0, round(math.degrees(gam), 5), 0]}}
    turn = g0 * math.tan(rng.uniform(0.1, 0.3) * bmax) / speed * sign
    period = rng.uniform(30.0, 60.0)
    return {"v": round(speed, 3), "omega": [0.0, 0.0, f"{turn:.6f}*sin(2*pi*t/{period:.3f})"],
            "initial": {"position": [0, 0, -300], "euler_deg": [0, 0, 0]}}


def random_scenario(seed_words, airframe: str, kind: str, duration: float = 80.0, weather: str = "calm",
                    field: str = "jsbsim", max_tries: int = 200) -> dict:
    """A random formation inside ``airframe``'s envelope (see the module docstring), as a scenario mapping.

    ``seed_words`` seed ``numpy.random.default_rng``; the draw is repeated until
    ``check --backend jsbsim`` (in ``weather``'s wind) finds it feasible with no thin margin.

    Raises
    ------
    RuntimeError
        No acceptable formation in ``max_tries`` draws.
    """
    from fwformation.backends.jsbsim.airframe import find_airframe
    from fwformation.config.scenario import parse_scenario
    from fwformation.formation.ideal import check_scenario, envelope_check, ideal_formation

    lim = find_airframe(airframe).limits
    lo, hi = lim["airspeed_envelope_mps"]
    rng = np.random.default_rng(seed_words)
    for _ in range(max_tries):
        n = int(rng.integers(4, 8))
        speed = float(rng.uniform(lo + 0.25 * (hi - lo), lo + 0.55 * (hi - lo)))
        agents = [{"id": "L", "parents": []}]
        for i, (par, w) in enumerate(_dag(rng, n), start=1):
            a = {"id": f"F{i}", "parents": ["L" if p == 0 else f"F{p}" for p in par], "offset": _offset(rng),
                 "initial_error": {"position_sigma_m": 2.0, "attitude_sigma_deg": [1.0, 1.0, 3.0]}}
            if w:
                a["weights"] = w
            agents.append(a)
        data = {
            "name": f"random-{airframe}-{kind}", "duration": duration, "dt": 0.01,
            "seed": int(rng.integers(0, 2**31 - 1)),
            "reference": _reference(rng, kind, lim, speed),
            "controller": {"kp": 0.5, "ka": 0.3},
            "limits": {"leader": {"alpha": 1.0, "v": [round(speed - 1.0, 3), round(speed + 1.0, 3)]},
                       "follower": {"alpha": 0.5, "v": [float(lo), float(hi)]}},
            "backend": {"fdm_hz": 100, "aircraft": airframe},
            "environment": environment(weather, field),
            "agents": agents,
        }
        scn = parse_scenario(copy.deepcopy(data), data["name"])
        h, _, _, _ = ideal_formation(scn, scn.reference.twist(0.0))
        p = h[:, :3, 3]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 1e9
        if d.min() < 8.0:
            continue
        rep = envelope_check(scn, check_scenario(scn), lambda k: lim)
        if rep.feasible and not any(a.warnings for a in rep.agents):
            return data
    raise RuntimeError(f"no acceptable random formation for {airframe} in {max_tries} draws")


# ------------------------------------------------------------------ one run
def _override_airframes(overrides: dict) -> None:
    """For experiments (``--override``): every airframe's data updated section by section in this process."""
    from fwformation.backends.jsbsim import backend
    from fwformation.backends.jsbsim.airframe import find_airframe

    def patched(name):
        af = find_airframe(name)
        for section, values in overrides.items():
            af.data.setdefault(section, {}).update(values)
        return af

    backend.find_airframe = patched


def fly(task: dict) -> dict:
    """Fly one scenario mapping on JSBSim; the worst follower's metrics (runs in a worker process)."""
    from fwformation.backends import get_backend
    from fwformation.config.scenario import parse_scenario
    from fwformation.io.report import follower_metrics
    from fwformation.sim.loop import simulate

    data = copy.deepcopy(task["data"])
    if task["inner_loop"] != "kinematic":
        data["backend"]["inner_loop"] = task["inner_loop"]
    data["environment"] = environment(task["weather"], task["field"])
    if task.get("ka") is not None:
        data["controller"]["ka"] = task["ka"]
    if task.get("backend_set"):
        data["backend"].update(task["backend_set"])
    scn = parse_scenario(data, data["name"])
    if task.get("overrides"):
        _override_airframes(task["overrides"])
    t0 = time.perf_counter()
    head = {k: task[k] for k in ("airframe", "weather", "inner_loop", "case", "kind", "label")}
    if "seed" in task:
        head["seed"] = task["seed"]
    env = scn.environment
    if task["kind"] != "named" and task["inner_loop"] != "kinematic" and (any(env.wind_ned_mps) or env.turbulence != "none"):
        # drawn feasible in calm air; in a steady wind a slot's airspeed moves round the turn (downwind slower):
        # what `check --backend jsbsim` calls infeasible in this wind is not flown, and is counted apart. In
        # turbulence, the slots `check` warns have less climb or descent margin than GUST_POWER_MARGIN sigma_w are
        # recorded, and with --gust-margin that formation is not flown either
        from fwformation.backends.jsbsim.airframe import envelope_report, gust_margin_warnings

        rep = envelope_report(scn, gust_warnings=False)
        head["gust_thin"] = gust_margin_warnings(scn, rep)
        if not rep.feasible:
            why = next((f"{a.id}: {p}" for a in rep.agents for p in a.problems), "infeasible")
            return {**head, "agents": scn.dag.n, "status": "infeasible", "message": why, "t_end_s": 0.0,
                    "worst_rms_2nd_half_m": None, "worst_time_to_1m_s": None, "wall_s": time.perf_counter() - t0}
        if task.get("gust_margin") and head["gust_thin"]:
            why = (f"{', '.join(head['gust_thin'])}: climb or descent margin below {GUST_POWER_MARGIN:g} sigma_w "
                   f"(check --backend jsbsim warns)")
            return {**head, "agents": scn.dag.n, "status": "thin", "message": why, "t_end_s": 0.0,
                    "worst_rms_2nd_half_m": None, "worst_time_to_1m_s": None, "wall_s": time.perf_counter() - t0}
    # "kinematic": the same formation on the paper's kinematic model, the floor the controller itself leaves
    rec = simulate(scn, get_backend("kinematic" if task["inner_loop"] == "kinematic" else "jsbsim"))
    m = follower_metrics(rec)
    fol = [v for k, v in m.items() if v["role"] == "follower"]
    rms = [v["pos_err_rms_2nd_half_m"] for v in fol]
    t1 = [v["time_to_1m_s"] for v in fol]
    return {**head, "agents": scn.dag.n, "status": rec.status, "message": rec.message,
            "t_end_s": float(rec.t[-1]) if rec.n_rows else 0.0,
            "worst_rms_2nd_half_m": max(rms) if rec.status == "ok" and all(r is not None for r in rms) else None,
            "worst_time_to_1m_s": None if rec.status != "ok" or any(t is None for t in t1) else max(t1),
            "wall_s": time.perf_counter() - t0}


def run_all(tasks: list, workers: int, bar=None, scheduler: str | None = None) -> list:
    """:func:`fly` on every task, on ``workers`` processes (1: in this one) or on the workers of a running Dask
    scheduler (``tcp://HOST:8786``, fwformation installed on each: the version is checked); the results in the
    tasks' order. ``bar``, a progress bar (``fwformation.cli.progress``) or None, advances as each run ends."""
    results = [None] * len(tasks)

    def collect(futures, completed):  # futures: {future: task index}
        for fut in completed(list(futures)):
            results[futures[fut]] = fut.result()
            if bar is not None:
                bar.update(1)

    try:
        if scheduler:
            import cloudpickle
            from distributed import as_completed as dask_completed

            from fwformation.analysis.sweep import dask_client

            if __name__ != "__main__":  # a module of tools/, not installed on the workers: its functions go by value
                cloudpickle.register_pickle_by_value(sys.modules[__name__])
            with dask_client(scheduler=scheduler) as client:
                collect({client.submit(fly, t, pure=False): i for i, t in enumerate(tasks)}, dask_completed)
        elif workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                collect({pool.submit(fly, t): i for i, t in enumerate(tasks)}, as_completed)
        else:
            for i, t in enumerate(tasks):
                results[i] = fly(t)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return results


def _named_tasks(loops, field, duration):
    from fwformation.config.scenario import bundled_dir

    import yaml

    out = []
    for label, path, ka in (("near-stall, ka 1.0", ROOT / "tools/cases/near_stall.yaml", 1.0),
                            ("near-stall, ka 0.3", ROOT / "tools/cases/near_stall.yaml", 0.3),
                            ("paper_5_helix", bundled_dir("scenarios") / "paper_5_helix.yaml", None)):
        data = yaml.safe_load(path.read_text())
        data.setdefault("backend", {})
        for loop in loops:
            out.append({"data": data, "airframe": data["backend"].get("aircraft", "aerosonde"), "weather": "calm",
                        "inner_loop": loop, "field": field, "case": -1, "kind": "named", "label": label, "ka": ka})
    return out


# ------------------------------------------------------------------ statistics and the table
def _stats(rows):
    ok = [r for r in rows if r["status"] == "ok" and r["worst_rms_2nd_half_m"] is not None]
    rms = np.array([r["worst_rms_2nd_half_m"] for r in ok])
    t1 = [r["worst_time_to_1m_s"] for r in ok]
    t1v = np.array([t for t in t1 if t is not None])
    bounds = quantile_bounds(rms, 0.9, CONFIDENCE) if len(rms) else None
    return {
        "runs": len(rows), "faults": sum(r["status"] == "fault" for r in rows),
        "infeasible": sum(r["status"] == "infeasible" for r in rows),
        "thin": sum(r["status"] == "thin" for r in rows),
        "median_m": float(np.median(rms)) if len(rms) else None,
        "p90_m": float(np.percentile(rms, 90)) if len(rms) else None,
        "p90_lower_m": bounds.lower if bounds else None, "p90_upper_m": bounds.upper if bounds else None,
        "rms_m": [float(x) for x in rms],
        "max_m": float(rms.max()) if len(rms) else None,
        "t1m_median_s": float(np.median(t1v)) if len(t1v) else None,
        "t1m_max_s": (float(t1v.max()) if len(t1v) == len(t1) else "never") if len(t1) else None,
        "worst_case": max(ok, key=lambda r: r["worst_rms_2nd_half_m"])["case"] if ok else None,
    }


def _fmt(x, spec=".3f", unit=" m"):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    return f"{x:{spec}}{unit}"


def goal_text(weather: str, loop: str, st: dict) -> str:
    """The table's goal cell: issue 14's p90 goal for ``weather`` with its verdict at :data:`CONFIDENCE` (from the
    p90's distribution-free bounds: ``holds``, ``fails``, or ``open`` when the cases do not decide it), and the max
    goal (``met`` or ``not met`` on these cases); ``-`` for the kinematic floor and a weather without a goal."""
    goal = GOALS.get(weather)
    if goal is None or loop == "kinematic":
        return "-"
    if st["faults"]:  # the goals include "no fault in any run"
        return f"p90 <= {goal[0]:g} m: **fails** ({st['faults']} fault{'s' if st['faults'] != 1 else ''})"
    if not st["rms_m"]:
        return "-"
    p90_goal, max_goal = goal
    out = f"p90 <= {p90_goal:g} m: **{goal_verdict(st['rms_m'], p90_goal, 0.9, CONFIDENCE)}**"
    if max_goal is not None:
        out += f"; max <= {max_goal:g} m: {'met' if st['max_m'] <= max_goal else '**not met**'}"
    return out


def table(results, loops) -> str:
    """The markdown table: per airframe, weather and inner loop."""
    lines = [f"| airframe | weather | inner loop | runs | median | p90 | p90, {100 * CONFIDENCE:g} % bounds | max | faults | "
             "time to 1 m, median / max | goal |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = []
    for r in results:
        k = (r["airframe"], r["weather"], r["inner_loop"])
        if r["kind"] != "named" and k not in keys:
            keys.append(k)
    for af, w, loop in keys:
        st = _stats([r for r in results if (r["airframe"], r["weather"], r["inner_loop"]) == (af, w, loop) and r["kind"] != "named"])
        label = "(no weather)" if loop == "kinematic" else w
        lo, up = st["p90_lower_m"], st["p90_upper_m"]
        bnd = "-" if not st["rms_m"] else f"{_fmt(lo, '.2f', '')} .. {_fmt(up, '.2f', '') if up is not None else '?'} m"
        apart = [f"+{st['infeasible']} infeasible"] * bool(st["infeasible"])
        apart += [f"+{st['thin']} below the gust margin"] * bool(st["thin"])
        runs = f"{st['runs'] - st['infeasible'] - st['thin']} ({', '.join(apart)})" if apart else st["runs"]
        lines.append(f"| {af} | {label} | `{loop}` | {runs} | {_fmt(st['median_m'])} | {_fmt(st['p90_m'])} | {bnd} | "
                     f"**{_fmt(st['max_m'])}** | {st['faults']} | {_fmt(st['t1m_median_s'], '.1f', ' s')} / "
                     f"{_fmt(st['t1m_max_s'], '.1f', ' s')} | {goal_text(w, loop, st)} |")
    lines += ["", f"(The p90's bounds are distribution-free one-sided {100 * CONFIDENCE:g} % confidence bounds from the order "
              "statistics, `fwformation.analysis.stats`: `?` where the cases are too few for an upper bound, fewer than "
              f"{cases_for_upper_bound(0.9, CONFIDENCE)}. A p90 goal **holds** when the upper bound is within it, **fails** "
              "when the lower bound is beyond it, and is **open** otherwise: more cases would decide it. The max goal is "
              "whether these cases' largest error is within it.)"]
    named = [r for r in results if r["kind"] == "named"]
    if named:
        lines += ["", "| named case (calm) | inner loop | worst follower, 2nd-half RMS | status |", "|---|---|---|---|"]
        for r in named:
            lines.append(f"| {r['label']} | `{r['inner_loop']}` | {_fmt(r['worst_rms_2nd_half_m'])} | {r['status']} |")
    kinds = {}
    for r in results:
        if r["kind"] in ("helix", "sturn") and r["weather"] == "calm":
            kinds.setdefault((r["airframe"], r["inner_loop"], r["kind"]), []).append(r)
    if kinds:
        lines += ["", "| calm, by reference | inner loop | helix: median / max | S-turn: median / max |", "|---|---|---|---|"]
        for af in dict.fromkeys(k[0] for k in kinds):
            for loop in loops:
                h = _stats(kinds.get((af, loop, "helix"), []))
                s = _stats(kinds.get((af, loop, "sturn"), []))
                if h["runs"] or s["runs"]:
                    lines.append(f"| {af} | `{loop}` | {_fmt(h['median_m'])} / {_fmt(h['max_m'])} | "
                                 f"{_fmt(s['median_m'])} / {_fmt(s['max_m'])} |")
    return "\n".join(lines)


def write_docs(path: Path, text: str) -> None:
    doc = path.read_text(encoding="utf-8")
    if DOC_BEGIN not in doc or DOC_END not in doc:
        raise SystemExit(f"{path}: no {DOC_BEGIN} ... {DOC_END} markers")
    head, rest = doc.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    path.write_text(f"{head}{DOC_BEGIN}\n{text}\n{DOC_END}{tail}", encoding="utf-8")


def _pool(files) -> int:
    """``--pool``: the table of several ``--json`` outputs' results together (the same formation twice is refused);
    2 with one line on standard error for a file that is not such an output."""
    results, seen, loops = [], set(), []
    for f in files:
        try:
            doc = json.loads(Path(f).read_text())
            rows = doc["results"]
            seed = doc.get("args", {}).get("seed")
            for r in rows:
                _ = (r["airframe"], r["weather"], r["inner_loop"], r["case"], r["kind"], r["label"], r["status"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            print(f"error: {f}: not a robustness --json output ({type(e).__name__}: {e})", file=sys.stderr)
            return 2
        for r in rows:
            s = r.get("seed", seed)
            s = int(s) if isinstance(s, str) and s.strip().isdigit() else s  # a one-seed run's args say "0"
            key = (s, r["airframe"], r["weather"], r["inner_loop"], r["case"], r["kind"])
            if key in seen and r["kind"] != "named":
                print(f"error: {f}: {r['label']} ({r['weather']}, {r['inner_loop']}, seed {key[0]}) is in an earlier "
                      "file too: the same formation counted twice", file=sys.stderr)
                return 2
            seen.add(key)
            results.append(r)
            if r["inner_loop"] not in loops:
                loops.append(r["inner_loop"])
    print(table(results, loops) + f"\n\n({len(results)} runs pooled from {', '.join(files)})")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--cases", type=int, default=12, help="random formations per airframe (default 12)")
    ap.add_argument("--airframes", default=",".join(AIRFRAMES))
    ap.add_argument("--weather", default=",".join(WEATHER))
    ap.add_argument("--inner-loop", default="energy", help="inner loops to compare, comma-separated (default energy; "
                    "'kinematic' flies the kinematic model instead: the floor the formation controller leaves)")
    ap.add_argument("--field", default="coherent", choices=sorted(FIELDS),
                    help="the turbulence field: coherent (one field for the whole formation, the default) or jsbsim "
                    "(JSBSim's own Dryden, independent per aircraft)")
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--seed", default="0", help="the seed, or several comma-separated (5,6,7,8): their formations pooled")
    ap.add_argument("--workers", type=int, default=2, help="local processes (default 2)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="run on a running Dask scheduler's workers instead, "
                    "e.g. tcp://HOST:8786 (fwformation installed on each; the tools are sent with the runs)")
    ap.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                    help="progress bar over the runs on stderr (auto: when it is a terminal)")
    ap.add_argument("--named", action="store_true", help="also the near-stall case (ka 1.0, 0.3) and paper_5_helix")
    ap.add_argument("--gust-margin", action="store_true",
                    help=f"in turbulence, fly only the formations whose every slot keeps {GUST_POWER_MARGIN:g} sigma_w of "
                    "climb and of descent margin (the others, which `check --backend jsbsim` warns about, are counted apart)")
    ap.add_argument("--override", metavar="JSON", help='for experiments: airframe data changed in every run, '
                    'e.g. \'{"energy": {"v_bw": 2.0}}\' (not for the docs table)')
    ap.add_argument("--backend-set", metavar="JSON",
                    help='for experiments: keys set in every run\'s backend section, e.g. \'{"leader_air": "none"}\'')
    ap.add_argument("--ka", type=float, metavar="KA",
                    help="for experiments: the formation controller's ka in every random case instead of 0.3 "
                         "(not for the docs table)")
    ap.add_argument("--data", action="append", default=[], metavar="NAME=FILE",
                    help="fly airframe NAME's formations with the data in FILE (e.g. a `fwformation tune` output), "
                    "to compare it with NAME's own on the same formations; repeatable")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--pool", nargs="+", metavar="FILE", help="print the table of earlier --json outputs pooled "
                    "(e.g. two seeds' runs), flying nothing")
    ap.add_argument("--write-docs", metavar="FILE", help="put the table into FILE between the robustness markers")
    args = ap.parse_args(argv)
    if args.pool:
        return _pool(args.pool)
    if args.scheduler:
        try:
            check_scheduler_address(args.scheduler)  # refused before any formation is drawn
        except SweepError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:
        seeds = [int(x) for x in args.seed.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seed: integers, comma-separated, got {args.seed!r}")
    if not seeds:
        ap.error("--seed: at least one seed")
    airframes = [a for a in args.airframes.split(",") if a]
    weather = [w for w in args.weather.split(",") if w]
    loops = [x for x in args.inner_loop.split(",") if x]
    overrides = json.loads(args.override) if args.override else None
    backend_set = json.loads(args.backend_set) if args.backend_set else None
    if (overrides or args.ka is not None or backend_set) and args.write_docs:
        raise SystemExit("--override, --backend-set and --ka are for experiments: no --write-docs with them")
    index = seed_index(airframes)
    order = [(index[af], af) for af in AIRFRAMES if af in airframes]
    order += [(index[af], af) for af in dict.fromkeys(airframes) if af not in AIRFRAMES]
    tasks = []
    for seed, (ai, af) in ((seed, x) for x in order for seed in seeds):
        for i in range(args.cases):
            kind = "helix" if i % 2 == 0 else "sturn"
            data = random_scenario([seed, ai, i], af, kind, args.duration)
            label = f"{af}-{i}" if len(seeds) == 1 else f"{af}-s{seed}-{i}"
            for w in weather:
                for loop in loops:
                    if loop == "kinematic" and w != weather[0]:
                        continue  # the kinematic model flies no weather: once is enough
                    tasks.append({"data": data, "airframe": af, "weather": w, "inner_loop": loop, "field": args.field,
                                  "case": i, "seed": seed, "kind": kind, "label": label, "ka": args.ka,
                                  "gust_margin": args.gust_margin})
    if args.named:
        tasks += _named_tasks(loops, args.field, args.duration)
    swap = dict(item.split("=", 1) for item in args.data)
    for t in tasks:
        t["overrides"] = overrides
        t["backend_set"] = backend_set
        if t["airframe"] in swap and t["inner_loop"] != "kinematic":
            t["data"] = copy.deepcopy(t["data"])
            t["data"]["backend"]["aircraft"] = swap[t["airframe"]]
            t["airframe"] = f"{t['airframe']} ({Path(swap[t['airframe']]).name})"
    t0 = time.perf_counter()
    where = f"the Dask scheduler {args.scheduler}" if args.scheduler else f"{args.workers} processes"
    print(f"{len(tasks)} runs on {where} (turbulence field: {args.field})", file=sys.stderr, flush=True)
    try:
        results = run_all(tasks, args.workers, progress_bar(len(tasks), args.progress, unit="run"), args.scheduler)
    except OSError as exc:  # an address nobody answers at (the local pool's own failures are not input errors)
        if not args.scheduler:
            raise
        print(f"error: --scheduler: cannot reach the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 2
    except SweepError as exc:  # not an address, or workers with another fwformation
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    for r in results:
        if r["status"] not in ("ok", "thin"):  # the formations below the gust margin are counted in the table
            print(f"  {r['label']} {r['weather']} {r['inner_loop']}: {r['status']} at {r['t_end_s']:.1f} s: {r['message']}",
                  file=sys.stderr)
    text = table(results, loops)
    cmd = "python tools/robustness.py " + " ".join(argv if argv is not None else sys.argv[1:])
    what = {"coherent": "one coherent von Karman field per run for the whole formation, MIL-HDBK-1797 intensities",
            "jsbsim": "JSBSim's own MIL-F-8785C Dryden, independent per aircraft"}[args.field]
    footer = (f"\n\n({len(results)} runs of {args.duration:g} s, turbulence field `{args.field}` ({what}), seed "
              f"{args.seed}, {wall / 60:.1f} min on {where}; `{cmd.strip()}`)")
    print(text + footer)
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "results": results}, indent=1) + "\n")
    if args.write_docs:
        write_docs(Path(args.write_docs), text + footer)
    return 0


if __name__ == "__main__":
    sys.exit(main())
