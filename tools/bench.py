#!/usr/bin/env python
"""Benchmark fwformation on this machine: one table, optionally JSON.

Usage::

    python tools/bench.py [--json FILE] [--quick] [--repeats R]

Every timing is the median of ``R`` repeated runs (default 5; ``--quick``: 2)
measured in this process after a warm-up run, so Numba's compile (or cache
load) time is never counted; every comparison is a ratio of two figures
measured in the same invocation. ``--quick`` uses tiny sizes (the smoke test,
``tests/integration/test_bench.py``); its figures are not meaningful.

Sections

1. Kinematic: ``simulate(scn, KinematicBackend())`` (controller, exact
   integration, in-memory recording) on a generated formation of N = 10, 100,
   1000 agents (``swarm_dict``): column heads in a wedge behind the root, in
   altitude layers, a chain of up to 5 behind the root and every head, every
   third chain agent with two parents (weights 0.5), at most 7 DAG levels;
   constant-twist reference omega = (-0.01, 0, 0.05) rad/s, v = 20 m/s; 8 m
   spacing; fixed pseudo-random initial errors (~1 m, ~2 deg); it converges. Agent-steps/s is the loop's: the time between the first and the
   last call of ``simulate``'s progress callback (every 100 steps), so the
   one-off set-up (initial states, tables, recording arrays) is excluded; the
   whole call (set-up included) and the set-up alone (a 1-step call) are
   reported beside it. Each figure also from process CPU time.
2. ``paper_10_table1`` (10 UAVs, 100 s at dt = 0.01): ``simulate`` only, no
   plots, no start-up; the numpy reference engine on the first 10 s, scaled
   by 10, as a ratio.
3. CLI start-up: ``fwformation --help`` and ``fwformation check
   paper_5_helix`` as subprocesses, beside ``python -c pass``.
4. Peak memory: tracemalloc's peak during ``simulate`` for N = 1000 and a
   fixed number of steps, split into the recording (which grows with the
   steps) and the rest; JSBSim: resident-set growth per loaded and trimmed
   aircraft.
5. JSBSim: N = 1, 5, 10, 20 instances of ``aircraft/aerosonde`` at 120 Hz,
   the cost of ``fdm.run()`` alone per aircraft-step (no project code; the
   co-simulation's own aircraft, loaded and trimmed in their slots by the
   backend's ``start``, so that the bare loop flies where and as the
   co-simulation does: ``--where`` shows why), and the full co-simulation's cost per aircraft-step (``simulate``
   with that backend, its ``start`` excluded; the controller at the FDM rate,
   and at 40 Hz) and the ratios co-sim / bare; at N = 10 also the co-simulation with moderate
   coherent turbulence (one field for the ten aircraft, sampled at each every FDM step; its
   synthesis is part of ``start`` and excluded like the trims).
6. Links and estimators (issue 11): the same kinematic swarm (N = 1000) with
   ``links:`` (every edge 20 Hz, 0.1 s latency, 0.02 s jitter, 5 % loss and
   Gilbert-Elliott bursts p_enter 0.01, p_exit 0.3), with ``sensors:`` (GNSS
   10 Hz, 1 m, 0.1 m/s, 0.05 s latency; attitude error 0.3 deg at 10 Hz) and
   with both, each run interleaved with a plain one: the ratios of the loop
   (progress callback) and of the whole call (set-up and the recorded columns
   in); and the JSBSim co-simulation at N = 10 (120 Hz) with links, and with
   links and sensors, against the bare JSBSim loop timed just before it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import random
import shutil
import statistics
import subprocess
import sys
import time
import tracemalloc
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: issue 5's targets
TARGET_AGENT_STEPS_PER_S = 1_000_000  # at N = 1000, one core
TARGET_PAPER10_S = 0.3
TARGET_HELP_S = 0.3
TARGET_COSIM_OVER_BARE = 1.3  # at N = 10
JSBSIM_HZ = 120.0
#: the co-simulation row with turbulence: one coherent field for the ten aircraft (issue 15)
TURBULENCE_ENV = {"turbulence": "moderate", "turbulence_field": "coherent"}
#: the bare loop beside it with JSBSim's own turbulence of the same severity on every aircraft (its Milspec
#: model, per aircraft: what the coherent field replaces), for the ratio to a bare JSBSim in turbulence
JSBSIM_TURBULENCE_ENV = {"turbulence": "moderate", "turbulence_field": "jsbsim"}


# ------------------------------------------------------------ the scenario
def swarm_dict(n: int, duration: float = 10.0, dt: float = 0.01, spacing: float = 8.0,
               omega=(-0.01, 0.0, 0.05), v: float = 20.0, seed: int = 0,
               leader_limits=(0.3, 15.0, 25.0), follower_limits=(0.6, 5.0, 60.0), rows: int = 5) -> dict:
    """A scenario mapping (the YAML format) with ``n`` agents.

    Layout: column heads in a wedge behind the root (head ``(c, l)`` at
    ``(-s|c|, s c, s l)`` in the root's body frame, ``s`` the spacing), in
    as many altitude layers ``l`` as make the block about as tall as wide; a
    chain of up to ``rows`` agents behind the root and every head (filled
    row by row), each ``s`` behind the one
    ahead; every third chain agent that has a column to its right has two
    parents, the one ahead and the one ahead in that column (weight 0.5), with
    the offset that puts it back in its column. The DAG is at most ``rows +
    1`` levels deep whatever ``n``: the P-RTI finite-difference feed-forward
    (the kinematic default) makes chains deeper than about 10 levels diverge
    (measured: a chain of 8 converges, of 12 does not), and a benchmark should
    time a formation that flies, not one that saturates.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    s = float(spacing)
    nheads = max(0, math.ceil((n - 1 - rows) / (rows + 1)))  # the root heads the centre column
    half = max(1, math.ceil(math.sqrt(nheads + 1) / 2))
    layers = max(0, math.ceil((nheads + 1) / (2 * half + 1) / 2))
    heads = sorted(((c, l) for c in range(-half, half + 1) for l in range(-layers, layers + 1) if (c, l) != (0, 0)),
                   key=lambda h: (abs(h[0]) + abs(h[1]), abs(h[1]), -h[0], h[1]))[:nheads]
    agents = [{"id": "L", "parents": []}]
    grid: dict = {(0, 0, 0): "L"}  # (row, c, l) -> id
    rng = random.Random(seed)  # fixed initial errors, ~1 m and ~2 deg per axis

    def add(key, parents, offset, weights=None):
        aid = "A{}_{}_{}".format(*key)
        err = {"position": [round(rng.gauss(0, 1.0), 3) for _ in range(3)],
               "euler_deg": [round(rng.gauss(0, 2.0), 3) for _ in range(3)]}
        a = {"id": aid, "parents": parents, "offset": offset, "initial_error": err}
        if weights:
            a["weights"] = weights
        agents.append(a)
        grid[key] = aid

    for c, l in heads:
        if len(agents) >= n:
            break
        add((0, c, l), ["L"], [-s * abs(c), s * c, s * l])
    for r in range(1, rows + 1):
        for c, l in [(0, 0)] + heads:
            if len(agents) >= n:
                break
            ahead = grid[(r - 1, c, l)]
            right = grid.get((r - 1, c + 1, l))
            if right is not None and (r + c) % 3 == 0:
                # the virtual parent is midway between the two; put the agent back in its column
                dx = -s / 2 if c >= 0 else -1.5 * s
                add((r, c, l), [ahead, right], [dx, -s / 2, 0.0], [0.5])
            else:
                add((r, c, l), [ahead], [-s, 0.0, 0.0])
    return {
        "name": f"bench-swarm-{n}",
        "duration": float(duration),
        "dt": float(dt),
        "seed": int(seed),
        "reference": {"v": float(v), "omega": [float(x) for x in omega],
                      "initial": {"position": [0.0, 0.0, -300.0], "euler_deg": [0.0, 0.0, 0.0]}},
        "controller": {"kp": 0.5, "ka": 1.0},
        "limits": {"leader": {"alpha": leader_limits[0], "v": list(leader_limits[1:])},
                   "follower": {"alpha": follower_limits[0], "v": list(follower_limits[1:])}},
        "agents": agents,
    }


def swarm_scenario(n: int, **kw):
    from fwformation.config.scenario import parse_scenario

    return parse_scenario(swarm_dict(n, **kw), f"<bench swarm {n}>")


# ------------------------------------------------------------------ helpers
def median_time(fn, repeats: int) -> tuple[float, list, float]:
    """Median wall time, every wall time, and the median CPU time of this process.

    CPU time beside wall time shows how much of a figure is waiting for a
    core on a shared machine (wall / CPU > 1 on an idle core means contention).
    """
    ts, cs = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return statistics.median(ts), ts, statistics.median(cs)


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "numba": _version("numba"),
        "jsbsim": _version("jsbsim"),
        "fwformation": _version("fwformation"),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def _rss_bytes() -> int:
    """Resident set size now (Linux /proc), else 0."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


# -------------------------------------------------------------- 1 kinematic
class _Clock:
    """A ``progress`` callback for ``simulate``: wall and CPU time at every call.

    ``simulate`` calls it every 100 steps from inside its loop, so the time
    between the first and the last call is the loop alone (set-up excluded)."""

    def __init__(self):
        self.marks = []  # (wall, cpu, steps done since the previous call)

    def __call__(self, done):
        self.marks.append((time.perf_counter(), time.process_time(), done))

    def loop(self):
        if len(self.marks) < 2:
            return None
        (w0, c0, _), (w1, c1, _) = self.marks[0], self.marks[-1]
        return w1 - w0, c1 - c0, sum(m[2] for m in self.marks[1:])


def bench_kinematic(sizes, steps_of, repeats):
    """``simulate`` calls of K steps, timed whole and, through the progress
    callback, the loop alone; and 1-step calls (the set-up: initial states,
    controller tables, recording arrays)."""
    from fwformation.backends.kinematic import KinematicBackend
    from fwformation.sim.loop import simulate

    rows = []
    for n in sizes:
        k = steps_of(n)
        scn = swarm_scenario(n, duration=k * 0.01)
        one = scn.with_duration(0.01)
        warm = simulate(scn.with_duration(min(k, 5) * 0.01), KinematicBackend())
        if warm.status != "ok":
            raise RuntimeError(f"bench swarm {n}: {warm.status}: {warm.message}")
        wholes, cpus, loops, loop_cpus = [], [], [], []
        steps_timed = None
        for _ in range(repeats):
            clock = _Clock()
            c0, t0 = time.process_time(), time.perf_counter()
            rec = simulate(scn, KinematicBackend(), progress=clock)
            wholes.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            if rec.status != "ok":
                raise RuntimeError(f"bench swarm {n}: {rec.status}: {rec.message}")
            lp = clock.loop()
            if lp is not None:
                loops.append(lp[0])
                loop_cpus.append(lp[1])
                steps_timed = lp[2]
        setup, _, setup_cpu = median_time(lambda: simulate(one, KinematicBackend()), repeats)
        med, cpu = statistics.median(wholes), statistics.median(cpus)
        if steps_timed:  # the loop from inside
            loop, loop_cpu, m = statistics.median(loops), statistics.median(loop_cpus), steps_timed
            how = f"progress callback, {m} of {k} steps"
        else:  # too few steps for two callbacks: whole minus set-up
            loop, loop_cpu, m = max(med - setup, 1e-9), max(cpu - setup_cpu, 1e-9), k - 1
            how = "whole call minus 1-step call"
        rows.append({"n": n, "steps": k, "runs": repeats, "median_s": med, "times_s": wholes, "setup_s": setup,
                     "loop_s": loop, "loop_steps": m, "loop_measured": how,
                     "agent_steps_per_s": n * m / loop,
                     "us_per_agent_step": loop / (n * m) * 1e6,
                     "agent_steps_per_s_whole_call": n * k / med,
                     "cpu_s": cpu, "setup_cpu_s": setup_cpu, "loop_cpu_s": loop_cpu,
                     "agent_steps_per_cpu_s": n * m / loop_cpu})
    return rows


# ---------------------------------------------------------- 2 paper table 1
def bench_paper10(repeats, quick):
    from fwformation.backends.kinematic import KinematicBackend
    from fwformation.config.scenario import bundled_dir, load_scenario
    from fwformation.sim.loop import simulate

    scn = load_scenario(bundled_dir("scenarios") / "paper_10_table1.yaml")
    if quick:
        scn = scn.with_duration(1.0)
    simulate(scn.with_duration(0.1), KinematicBackend())  # warm-up (compile / cache load)
    med, ts, cpu = median_time(lambda: simulate(scn, KinematicBackend()), repeats)
    part = min(scn.duration_s, 0.2 if quick else 10.0)
    short = scn.with_duration(part)
    simulate(short.with_duration(0.1), KinematicBackend(), engine="numpy")
    med_np, ts_np, cpu_np = median_time(lambda: simulate(short, KinematicBackend(), engine="numpy"), repeats)
    numpy_full = med_np * scn.duration_s / part
    return {
        "duration_s": scn.duration_s, "dt_s": scn.dt_s, "steps": scn.n_steps, "agents": scn.dag.n,
        "runs": repeats, "numba_s": med, "numba_times_s": ts, "numba_cpu_s": cpu,
        "realtime_factor": scn.duration_s / med,
        "numpy_measured_duration_s": part, "numpy_measured_s": med_np, "numpy_times_s": ts_np,
        "numpy_s_scaled": numpy_full, "numpy_over_numba": numpy_full / med,
        "numpy_cpu_over_numba_cpu": cpu_np * scn.duration_s / part / cpu,
    }


# ----------------------------------------------------------------- 3 CLI
def _cli_cmd():
    """The installed console script beside this interpreter (not a version manager's shim,
    which adds its own start-up), else the one on PATH, else ``python -m fwformation.cli.app``."""
    here = Path(sys.executable).parent / "fwformation"
    if here.is_file():
        return [str(here)]
    exe = shutil.which("fwformation")
    if exe:
        return [exe]
    return [sys.executable, "-m", "fwformation.cli.app"]


def bench_cli(repeats):
    env = dict(os.environ)
    env.pop("FWFORMATION_DEBUG", None)

    def run(cmd, ok=(0,)):
        def f():
            r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=REPO)
            if r.returncode not in ok:
                raise RuntimeError(f"{' '.join(cmd)} exited {r.returncode}: {r.stderr.decode()[-500:]}")
        f()  # warm the file cache
        return median_time(f, repeats)[:2]

    cli = _cli_cmd()
    py, py_ts = run([sys.executable, "-c", "pass"])
    hp, hp_ts = run(cli + ["--help"])
    ck, ck_ts = run(cli + ["check", "paper_5_helix"], ok=(0, 1))
    return {"runs": repeats, "command": cli, "python_startup_s": py, "help_s": hp, "check_s": ck,
            "help_times_s": hp_ts, "check_times_s": ck_ts, "help_over_python": hp / py}


# -------------------------------------------------------------- 4 memory
def bench_memory(n, steps):
    import numpy as np

    from fwformation.backends.kinematic import KinematicBackend
    from fwformation.sim.loop import simulate

    scn = swarm_scenario(n, duration=steps * 0.01)
    simulate(scn.with_duration(0.02), KinematicBackend())  # warm-up outside the trace
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    rec = simulate(scn, KinematicBackend())
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    arrays = [rec.t, rec.g, rec.cmd, rec.active, rec.pos_err_m, rec.att_err_rad, *rec.extras.values()]
    rec_bytes = int(sum(np.asarray(a).nbytes for a in arrays))
    rows = rec.n_rows
    per1000 = 1000.0 / n
    return {
        "n": n, "steps": steps, "rows": rows,
        "measured": "tracemalloc peak of Python/numpy allocations during simulate() (Numba-internal temporaries not traced)",
        "peak_bytes": peak,
        "recording_bytes": rec_bytes,
        "peak_bytes_per_1000_agents": peak * per1000,
        "recording_bytes_per_1000_agents_per_step": rec_bytes / rows * per1000,
        "other_bytes_per_1000_agents": max(peak - rec_bytes, 0) * per1000,
    }


# --------------------------------------------------------------- 5 JSBSim
class _TimedBackend:
    """Wraps a backend to time its ``start`` (trim, set-up), which the co-sim figure excludes."""

    def __init__(self, inner):
        self._inner = inner
        self.start_s = 0.0
        self.name = inner.name

    def start(self, scenario, g0):
        t0 = time.perf_counter()
        try:
            return self._inner.start(scenario, g0)
        finally:
            self.start_s += time.perf_counter() - t0

    def step(self, commands):
        return self._inner.step(commands)

    def close(self):
        return self._inner.close()

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _cosim_scenario(n, duration, per_control=1, environment=None, extra=None):
    """The bench's co-simulation scenario: ``n`` Aerosondes at 120 Hz, the controller every ``per_control`` FDM steps."""
    dt = per_control / JSBSIM_HZ
    steps = int(round(duration / dt))
    d = swarm_dict(n, duration=steps * dt, dt=dt, spacing=15.0, omega=(0.0, 0.0, 0.02), v=23.0,
                   leader_limits=(0.3, 20.0, 26.0), follower_limits=(0.5, 18.0, 32.0))
    from fwformation.config.scenario import BackendSpec, parse_scenario

    # the default inner loop (energy since issue 14), as a user's run flies it
    d["backend"] = {"fdm_hz": JSBSIM_HZ, "aircraft": "aerosonde", "inner_loop": BackendSpec().inner_loop, "leader": "aircraft"}
    if environment:
        d["environment"] = dict(environment)
    d.update(extra or {})
    return parse_scenario(d, f"<bench co-sim {n}>")


def _bare_fleet(n, environment=None):
    """The bare loop's aircraft: the co-simulation's own ``n`` Aerosondes, loaded and trimmed by the
    JSBSim backend's ``start`` on the calm co-sim scenario (the same airframe file, place, height, airspeed
    and headings as the co-simulation flies), then stepped with no project code between the ``run()``
    calls. Returns ``(backend, runs)``; the caller closes the backend.

    The place matters: JSBSim's ``run()`` costs about 6 % less at 0 deg N 0 deg E than at the scenarios'
    default origin (47.4 deg N, 8.5 deg E), the same aircraft in the same trim
    (``python tools/bench.py --where``), so a bare loop flown elsewhere than the co-simulation would bias
    the ratio. Open loop, the fleet stays near its trim over the bench's few seconds. ``environment``: the
    scenario's (e.g. :data:`JSBSIM_TURBULENCE_ENV`, JSBSim's own turbulence on every aircraft)."""
    be = started_backend(_cosim_scenario(n, 1.0, environment=environment))
    return be, [f.run for f in be.fdms]


def started_backend(scn):
    """A JSBSim backend started on ``scn`` (its aircraft loaded and trimmed in their slots), not flown."""
    from fwformation.backends import get_backend
    from fwformation.formation.ideal import initial_configurations

    be = get_backend("jsbsim")
    be.start(scn, initial_configurations(scn))
    return be


def _cosim(n, duration, per_control=1, environment=None, extra=None):
    """Full co-simulation cost per aircraft-step, the backend's ``start`` (load,
    trim) excluded: ``simulate`` on a swarm of ``n`` Aerosondes at 120 Hz with
    the controller every ``per_control`` FDM steps (1: at the FDM rate, as the
    bundled scenarios run it at their 100 Hz; 3: a 40 Hz guidance loop).
    Seconds per aircraft-step of the loop (between the first and the last
    progress call, as for the kinematic figures) and of the whole call
    (set-up and teardown in, ``start`` out), with the fast lane's split."""
    from fwformation.backends import get_backend
    from fwformation.sim.loop import simulate

    scn = _cosim_scenario(n, duration, per_control, environment, extra)

    def once():
        b = _TimedBackend(get_backend("jsbsim"))
        clock = _Clock()
        t0 = time.perf_counter()
        rec = simulate(scn, b, progress=clock)
        wall = time.perf_counter() - t0 - b.start_s
        if rec.status != "ok":
            raise RuntimeError(f"co-sim N={n}: {rec.status}: {rec.message} ({rec.fault_agent})")
        flown = len(getattr(b, "flown", range(n)))
        per_control = int(getattr(b, "k", 1))
        whole = wall / (flown * (rec.n_rows - 1) * per_control)
        lp = clock.loop()  # the loop alone, between the first and the last progress call (set-up, teardown out)
        loop = lp[0] / (flown * lp[2] * per_control) if lp and lp[2] else whole
        lt = getattr(b, "lane_times", None)
        split = None
        if lt and lt["fdm_steps"]:
            per = flown * lt["fdm_steps"]
            split = {"run_s": lt["run_s"] / per, "compiled_s": lt["tick_s"] / per}
        return loop, whole, split

    once()  # warm-up (and Numba's compile)
    return once  # each call: (loop, whole call, split; split None: the generic loop ran)


def _rss_probe(n: int) -> dict:
    """Run in a fresh interpreter (``--rss-probe N``): RSS before, after one, after N trimmed aircraft."""
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sys.path.insert(0, str(HERE))
    from check_aircraft import load_aerosonde, trim_level  # noqa: E402

    out = {"rss0": _rss_bytes()}
    keep = []
    for i in range(n):
        f = load_aerosonde(1.0 / JSBSIM_HZ)
        trim_level(f, 25.0, 100.0)
        for _ in range(120):
            f.run()
        keep.append(f)
        if i == 0:
            out["rss1"] = _rss_bytes()
    out["rssn"] = _rss_bytes()
    out["n"] = n
    return out


def bench_jsbsim(sizes, steps, repeats, cosim_duration):
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sys.path.insert(0, str(HERE))
    from check_aircraft import load_aerosonde, trim_level  # noqa: E402

    from fwformation.backends import BACKENDS

    nmax = max(sizes)
    fdms = []
    t0 = time.perf_counter()
    for _ in range(nmax):
        f = load_aerosonde(1.0 / JSBSIM_HZ)
        trim_level(f, 25.0, 100.0)
        fdms.append(f)
    load_s = (time.perf_counter() - t0) / nmax
    probe = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--rss-probe", str(nmax)],
                           capture_output=True, text=True)
    rss = None
    if probe.returncode == 0:
        pr = json.loads(probe.stdout.strip().splitlines()[-1])
        rss = (pr["rssn"] - pr["rss1"]) / (nmax - 1) if nmax > 1 else pr["rss1"] - pr["rss0"]
    rows = []
    have = "jsbsim" in BACKENDS
    note = None if have else "n/a (6-DOF backend not yet merged)"
    for n in sizes:
        level = [f.run for f in fdms[:n]]  # trimmed level at 0 deg N 0 deg E: the bare loop of sessions before
        fleet_be, group, row_error = None, level, None
        if have:
            try:
                fleet_be, group = _bare_fleet(n)  # the co-simulation's own aircraft, where it flies them
            except Exception as exc:  # report, do not die
                row_error = f"{type(exc).__name__}: {exc}"

        def loop(runs=group):
            for _ in range(steps):
                for run in runs:
                    run()

        loop()  # warm-up
        loop(level)
        row = {"n": n, "steps": steps, "runs": repeats,
               "cosim_s_per_aircraft_step": None, "cosim_over_bare": None, "cosim_error": None,
               "cosim_40hz_s_per_aircraft_step": None, "cosim_40hz_over_bare": None}
        co_once = co40_once = turb_once = None
        turb_be = turb_runs = None
        if have:
            try:
                co_once = _cosim(n, cosim_duration)
                co40_once = _cosim(n, cosim_duration, per_control=3)
                if n == 10:  # the same with the coherent turbulence field on (fwformation.atmosphere)
                    turb_once = _cosim(n, cosim_duration, environment=TURBULENCE_ENV)
                    turb_be, turb_runs = _bare_fleet(n, JSBSIM_TURBULENCE_ENV)
            except Exception as exc:  # report, do not die
                row["cosim_error"] = f"{type(exc).__name__}: {exc}"
        if row_error and not row["cosim_error"]:
            row["cosim_error"] = f"bare fleet: {row_error}"
        # interleaved: each co-sim run beside a bare loop timed just before it, so that the VM's
        # drifts in speed (up to 2x over minutes here) hit both sides of every ratio alike
        bares, cpus, cos, co40s, wholes, splits, ratios, ratios40 = [], [], [], [], [], [], [], []
        turbs, ratios_turb, splits_turb = [], [], []
        bare_turbs, ratios_turb_jsb = [], []
        if turb_runs is not None:
            loop(turb_runs)  # warm-up
        levels = []
        for _ in range(repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            loop()
            bare_r = (time.perf_counter() - t0) / (steps * n)
            bares.append(bare_r)
            cpus.append((time.process_time() - c0) / (steps * n))
            t0 = time.perf_counter()
            loop(level)
            levels.append((time.perf_counter() - t0) / (steps * n))
            if co_once is not None:
                co, whole, split = co_once()
                co40 = co40_once()[0]
                cos.append(co)
                co40s.append(co40)
                wholes.append(whole)
                splits.append(split)
                ratios.append(co / bare_r)
                ratios40.append(co40 / bare_r)
            if turb_once is not None:
                tu, _whole, split_turb = turb_once()
                turbs.append(tu)
                splits_turb.append(split_turb)
                ratios_turb.append(tu / bare_r)
            if turb_runs is not None:
                t0 = time.perf_counter()
                loop(turb_runs)
                bt = (time.perf_counter() - t0) / (steps * n)
                bare_turbs.append(bt)
                ratios_turb_jsb.append(turbs[-1] / bt)
        for be_ in (fleet_be, turb_be):
            if be_ is not None:
                be_.close()
        med = statistics.median
        row.update({"bare_s_per_aircraft_step": med(bares), "bare_times_s": [b * steps * n for b in bares],
                    "bare_cpu_s_per_aircraft_step": med(cpus),
                    "bare_fleet": "the co-simulation's aircraft (backend start)" if fleet_be is not None else
                    "trimmed level at 0 deg N 0 deg E (no JSBSim backend)",
                    # the same loop on aircraft trimmed level at 25 m/s, 100 m, 0 deg N 0 deg E (the bare loop
                    # before this bench flew the co-simulation's own aircraft), interleaved with the one above
                    "bare_level_equator_s_per_aircraft_step": med(levels)})
        if cos:
            row["cosim_s_per_aircraft_step"] = med(cos)
            row["cosim_whole_call_s_per_aircraft_step"] = med(wholes)
            row["cosim_over_bare"] = med(ratios)
            row["cosim_over_bare_runs"] = ratios
            row["cosim_runs_s_per_aircraft_step"] = cos
            # the fastest of each side: noise on a shared VM only ever adds time, so the minima are the
            # steadiest estimate of what the code costs (the median of the pairs above is the headline)
            row["cosim_over_bare_fastest"] = min(cos) / min(bares)
            row["cosim_40hz_s_per_aircraft_step"] = med(co40s)
            row["cosim_40hz_over_bare"] = med(ratios40)
        if turbs:
            row["cosim_turbulence_s_per_aircraft_step"] = med(turbs)
            row["cosim_turbulence_over_bare"] = med(ratios_turb)
            row["cosim_turbulence_over_bare_runs"] = ratios_turb
            row["cosim_turbulence_over_bare_fastest"] = min(turbs) / min(bares)
            row["cosim_turbulence_environment"] = dict(TURBULENCE_ENV)
        if bare_turbs:  # bare JSBSim with its own turbulence (same severity, per aircraft), interleaved
            row["bare_jsbsim_turbulence_s_per_aircraft_step"] = med(bare_turbs)
            row["bare_jsbsim_turbulence_over_bare"] = med(bt / b for bt, b in zip(bare_turbs, bares))
            row["cosim_turbulence_over_bare_jsbsim_turbulence"] = med(ratios_turb_jsb)
            row["bare_jsbsim_turbulence_environment"] = dict(JSBSIM_TURBULENCE_ENV)
            if all(splits_turb):
                row["cosim_turbulence_run_s_per_aircraft_step"] = med(sp["run_s"] for sp in splits_turb)
                row["cosim_turbulence_compiled_s_per_aircraft_step"] = med(sp["compiled_s"] for sp in splits_turb)
        if cos and all(splits):  # inside the co-sim (fast lane): JSBSim's run() calls, the compiled calls, the rest
            row["cosim_run_s_per_aircraft_step"] = med(sp["run_s"] for sp in splits)
            row["cosim_compiled_s_per_aircraft_step"] = med(sp["compiled_s"] for sp in splits)
            row["cosim_other_s_per_aircraft_step"] = max(
                row["cosim_s_per_aircraft_step"] - row["cosim_run_s_per_aircraft_step"]
                - row["cosim_compiled_s_per_aircraft_step"], 0.0)
        rows.append(row)
    return {
        "rate_hz": JSBSIM_HZ, "model": "aircraft/aerosonde", "trim": "the co-simulation's own aircraft, trimmed by its backend in their slots (23 m/s, 300 m, 47.4 N 8.5 E)",
        "cosim_available": have, "cosim_note": note,
        "load_and_trim_s_per_aircraft": load_s,
        "rss_bytes_per_aircraft": rss,
        "rss_measured": f"VmRSS growth from the first to the last of {nmax} loaded and trimmed aircraft, "
                        f"per aircraft, in a fresh interpreter",
        "rows": rows,
    }


# ------------------------------------------------------ 6 links and estimators
#: issue 11's targets: links + estimators at most 10 % of a kinematic run at N = 1000; the co-sim with links <= 1.3x bare
TARGET_KNOWLEDGE_OVERHEAD = 0.10
BENCH_LINKS = {"rate_hz": 20, "latency_s": 0.1, "jitter_s": 0.02, "loss": 0.05,
               "burst_loss": {"p_enter": 0.01, "p_exit": 0.3}}
BENCH_SENSORS = {"gnss": {"rate_hz": 10, "sigma_pos_m": 1.0, "sigma_vel_mps": 0.1, "latency_s": 0.05},
                 "attitude": {"sigma_deg": 0.3, "rate_hz": 10}}
KNOWLEDGE_VARIANTS = {"links": {"links": BENCH_LINKS}, "sensors": {"sensors": BENCH_SENSORS},
                      "links+sensors": {"links": BENCH_LINKS, "sensors": BENCH_SENSORS}}


def bench_knowledge(n, steps, repeats, jsb_n, jsb_steps, cosim_duration):
    """Section 6: interleaved plain / with-knowledge runs; ratios per pair, their median and the fastest-run ratio."""
    from fwformation.backends.kinematic import KinematicBackend
    from fwformation.config.scenario import parse_scenario
    from fwformation.sim.loop import simulate

    d = swarm_dict(n, duration=steps * 0.01)
    scns = {"plain": parse_scenario(d, "<bench swarm>")}
    scns.update({k: parse_scenario({**d, **v}, f"<bench swarm {k}>") for k, v in KNOWLEDGE_VARIANTS.items()})
    for scn in scns.values():
        simulate(scn.with_duration(min(steps, 5) * 0.01), KinematicBackend())  # warm-up (compile or cache load)

    def once(scn):
        clock = _Clock()
        t0 = time.perf_counter()
        rec = simulate(scn, KinematicBackend(), progress=clock)
        whole = time.perf_counter() - t0
        if rec.status != "ok":
            raise RuntimeError(f"bench knowledge: {rec.status}: {rec.message}")
        lp = clock.loop()
        return (lp[0] / lp[2] if lp and lp[2] else whole / steps), whole / (steps + 1)

    runs = {k: [] for k in scns}
    for _ in range(repeats):
        for k, scn in scns.items():
            runs[k].append(once(scn))
    med = statistics.median
    kin = {"n": n, "steps": steps, "edges": int(sum(len(p) for p in scns["plain"].dag.parents)),
           "plain_loop_s_per_step": med(r[0] for r in runs["plain"]),
           "plain_whole_s_per_step": med(r[1] for r in runs["plain"]), "variants": {}}
    for k in KNOWLEDGE_VARIANTS:
        loop_r = [a[0] / b[0] for a, b in zip(runs[k], runs["plain"])]
        whole_r = [a[1] / b[1] for a, b in zip(runs[k], runs["plain"])]
        kin["variants"][k] = {
            "loop_s_per_step": med(r[0] for r in runs[k]), "whole_s_per_step": med(r[1] for r in runs[k]),
            "loop_ratio": med(loop_r), "whole_ratio": med(whole_r), "loop_ratios": loop_r,
            "loop_ratio_fastest": min(r[0] for r in runs[k]) / min(r[0] for r in runs["plain"]),
            "whole_ratio_fastest": min(r[1] for r in runs[k]) / min(r[1] for r in runs["plain"])}
    out = {"kinematic": kin, "links": BENCH_LINKS, "sensors": BENCH_SENSORS, "jsbsim": None}
    from fwformation.backends import BACKENDS

    if "jsbsim" not in BACKENDS:
        return out
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    fleet_be, runs_bare = _bare_fleet(jsb_n)  # the co-simulation's own aircraft, where it flies them

    def bare():
        t0 = time.perf_counter()
        for _ in range(jsb_steps):
            for run in runs_bare:
                run()
        return (time.perf_counter() - t0) / (jsb_steps * jsb_n)

    bare()
    cos = {"co-sim": _cosim(jsb_n, cosim_duration)}
    cos.update({k: _cosim(jsb_n, cosim_duration, extra=KNOWLEDGE_VARIANTS[k]) for k in ("links", "links+sensors")})
    jr = {k: [] for k in cos}
    jt = {k: [] for k in cos}
    js = {k: [] for k in cos}
    bares = []
    for _ in range(repeats):
        for k, fn in cos.items():
            b = bare()
            bares.append(b)
            c, _whole, split = fn()
            jr[k].append(c / b)
            jt[k].append(c)
            if split:
                js[k].append(split)
    fleet_be.close()
    out["jsbsim"] = {"n": jsb_n, "rate_hz": JSBSIM_HZ, "bare_s_per_aircraft_step": med(bares),
                     "rows": {k: {"s_per_aircraft_step": med(jt[k]), "over_bare": med(jr[k]), "over_bare_runs": jr[k],
                                  "over_bare_fastest": min(jt[k]) / min(bares),
                                  # the fast lane's split, fastest run: JSBSim's run() and the compiled call
                                  "run_s_per_aircraft_step": min((x["run_s"] for x in js[k]), default=None),
                                  "compiled_s_per_aircraft_step": min((x["compiled_s"] for x in js[k]), default=None)}
                              for k in cos}}
    return out


def bench_where(repeats: int, n: int = 10, steps: int = 300) -> dict:
    """JSBSim's ``run()`` cost by place and wind: ``n`` Aerosondes trimmed level (23 m/s, 300 m, heading 0) at
    0 deg N 0 deg E, at the scenarios' default origin, and there in a steady 5 m/s wind (trimmed in it),
    the loops interleaved ``repeats`` times;
    microseconds per aircraft-step, median and fastest (why the bare loop flies where the co-simulation does)."""
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sys.path.insert(0, str(HERE))
    from check_aircraft import load_aerosonde, trim_level  # noqa: E402

    from fwformation.constants import ORIGIN_LAT_DEG, ORIGIN_LON_DEG

    origin = f"{ORIGIN_LAT_DEG:.1f} N {ORIGIN_LON_DEG:.1f} E (default origin)"
    places = {"0 N 0 E": (0.0, 0.0, None), origin: (ORIGIN_LAT_DEG, ORIGIN_LON_DEG, None),
              # the same in a steady 5 m/s wind from the west, trimmed in it: what JSBSim's own step costs in a wind
              f"{origin}, 5 m/s wind": (ORIGIN_LAT_DEG, ORIGIN_LON_DEG, (0.0, 5.0, 0.0))}
    fleets = {}
    for name, (lat, lon, wind) in places.items():
        runs = []
        for _ in range(n):
            f = load_aerosonde(1.0 / JSBSIM_HZ)
            trim_level(f, 23.0, 300.0, 0.0, lat, lon, wind_ned_mps=wind)
            runs.append(f.run)
        fleets[name] = runs
    times = {name: [] for name in places}
    for rep in range(repeats + 1):
        for name, runs in fleets.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                for run in runs:
                    run()
            if rep:  # the first round warms up
                times[name].append((time.perf_counter() - t0) / (steps * n) * 1e6)
    return {name: {"median_us": statistics.median(v), "fastest_us": min(v), "runs_us": v} for name, v in times.items()}


# ------------------------------------------------------------------ report
def _fmt_rate(x):
    return f"{x:,.0f}"


def print_report(res: dict) -> None:
    m = res["machine"]
    R = res["config"]["repeats"]
    print(f"fwformation bench{' --quick (tiny sizes, figures not meaningful)' if res['config']['quick'] else ''}")
    print(f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['platform']}")
    print(f"         Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, jsbsim {m['jsbsim']}"
          f"; load average at start {', '.join(f'{x:.2f}' for x in m['load_average'] or [])}")
    end = m.get("load_average_end")
    if end:
        print(f"         load average at end {', '.join(f'{x:.2f}' for x in end)} (on {m['cores_usable']} usable cores)")
    print(f"every time: median of {R} runs after a warm-up (Numba compile excluded); ratios from this run")
    print()
    if "kinematic" in res:
        print("1. Kinematic: simulate() + KinematicBackend, generated wedge/chain DAG, constant twist")
        print("   agent-steps/s: the loop alone (timed from simulate's progress callback, every 100 steps);")
        print("   whole call: N x steps / the whole simulate() call, set-up (initial states etc.) included")
        print("   (CPU column: the same from process CPU time, i.e. without waiting for a core)")
        print(f"   {'N':>6} {'steps':>6} {'whole s':>9} {'set-up s':>9} {'agent-steps/s':>14} {'us/agent-step':>14}"
              f" {'whole call':>12} {'CPU':>12}")
        for r in res["kinematic"]:
            print(f"   {r['n']:6d} {r['steps']:6d} {r['median_s']:9.4f} {r['setup_s']:9.4f} "
                  f"{_fmt_rate(r['agent_steps_per_s']):>14} {r['us_per_agent_step']:14.3f} "
                  f"{_fmt_rate(r['agent_steps_per_s_whole_call']):>12} {_fmt_rate(r['agent_steps_per_cpu_s']):>12}")
        big = max(res["kinematic"], key=lambda r: r["n"])
        ok = big["agent_steps_per_s"] >= TARGET_AGENT_STEPS_PER_S
        verdict = "not judged (--quick)" if big["n"] != 1000 else ("met" if ok else "MISSED")
        print(f"   target >= {_fmt_rate(TARGET_AGENT_STEPS_PER_S)} agent-steps/s at N = 1000: "
              f"{verdict} (N = {big['n']}: {_fmt_rate(big['agent_steps_per_s'])})")
        print()
    if "paper_10_table1" in res:
        p = res["paper_10_table1"]
        print(f"2. paper_10_table1: {p['agents']} UAVs, {p['duration_s']:g} s at dt {p['dt_s']:g} ({p['steps']} steps), simulate() only")
        verdict = "not judged (--quick)" if res["config"]["quick"] else \
            ("met" if p["numba_s"] <= TARGET_PAPER10_S else "MISSED")
        print(f"   numba engine  {p['numba_s']:8.3f} s   {p['realtime_factor']:8.0f} x real time   "
              f"target <= {TARGET_PAPER10_S} s: {verdict}   (CPU {p['numba_cpu_s']:.3f} s)")
        print(f"   numpy engine  {p['numpy_s_scaled']:8.3f} s   (measured on {p['numpy_measured_duration_s']:g} s, scaled)"
              f"   numpy / numba = {p['numpy_over_numba']:.1f}")
        print()
    if "cli" in res:
        c = res["cli"]
        print(f"3. CLI start-up (subprocess wall time, median of {c['runs']}; {c['command'][-1]})")
        print(f"   python -c pass                     {c['python_startup_s']:7.3f} s")
        print(f"   fwformation --help                 {c['help_s']:7.3f} s   target <= {TARGET_HELP_S} s: "
              f"{'met' if c['help_s'] <= TARGET_HELP_S else 'MISSED'}")
        print(f"   fwformation check paper_5_helix    {c['check_s']:7.3f} s")
        print()
    if "memory" in res:
        mm = res["memory"]
        print(f"4. Peak memory (tracemalloc, simulate() with N = {mm['n']}, {mm['steps']} steps)")
        print(f"   per 1000 kinematic agents: peak {mm['peak_bytes_per_1000_agents'] / 2**20:.2f} MiB = "
              f"recording {mm['recording_bytes_per_1000_agents_per_step'] / 1024:.1f} KiB/step x {mm['rows']} rows "
              f"+ {mm['other_bytes_per_1000_agents'] / 2**20:.2f} MiB other")
        if "jsbsim" in res and res["jsbsim"]["rss_bytes_per_aircraft"] is not None:
            print(f"   per JSBSim aircraft (RSS growth per loaded, trimmed instance, fresh interpreter): "
                  f"{res['jsbsim']['rss_bytes_per_aircraft'] / 2**20:.2f} MiB")
        print()
    if "jsbsim" in res:
        j = res["jsbsim"]
        print(f"5. JSBSim Aerosonde at {j['rate_hz']:g} Hz ({j['trim']}; load + trim {j['load_and_trim_s_per_aircraft']:.2f} s each)")
        print("   us per aircraft-step; co-sim = simulate() with the controller at 120 Hz (every FDM step)")
        print("   and at 40 Hz (every 3rd), start-up excluded; ratios to the bare fdm.run() loop")
        print(f"   {'N':>4} {'bare':>8} {'co-sim 120 Hz':>14} {'ratio':>7} {'co-sim 40 Hz':>13} {'ratio':>7}")
        for r in j["rows"]:
            if r["cosim_s_per_aircraft_step"] is None:
                co = j["cosim_note"] or ("error (see JSON)" if r.get("cosim_error") else "n/a")
                print(f"   {r['n']:4d} {r['bare_s_per_aircraft_step'] * 1e6:8.1f} {co:>14}")
                continue
            print(f"   {r['n']:4d} {r['bare_s_per_aircraft_step'] * 1e6:8.1f} {r['cosim_s_per_aircraft_step'] * 1e6:14.1f}"
                  f" {r['cosim_over_bare']:7.2f} {r['cosim_40hz_s_per_aircraft_step'] * 1e6:13.1f}"
                  f" {r['cosim_40hz_over_bare']:7.2f}")
        lv = [f"{r['n']}: {r['bare_level_equator_s_per_aircraft_step'] * 1e6:.1f}" for r in j["rows"]
              if r.get("bare_level_equator_s_per_aircraft_step")]
        if lv:
            print(f"   (the bare loop on aircraft trimmed level at 25 m/s, 100 m, 0 N 0 E instead, us: {', '.join(lv)};"
                  f" JSBSim steps faster there: --where)")
        r10 = [r for r in j["rows"] if r["n"] == 10 and r["cosim_over_bare"] is not None]
        if r10 and r10[0].get("cosim_run_s_per_aircraft_step"):
            r = r10[0]
            print(f"   where the co-sim's {r['cosim_s_per_aircraft_step'] * 1e6:.1f} us go at N = 10 (120 Hz): JSBSim's run() "
                  f"{r['cosim_run_s_per_aircraft_step'] * 1e6:.1f} (bare loop {r['bare_s_per_aircraft_step'] * 1e6:.1f}), "
                  f"the compiled call {r['cosim_compiled_s_per_aircraft_step'] * 1e6:.2f}, "
                  f"the rest {r['cosim_other_s_per_aircraft_step'] * 1e6:.2f} (medians; tools/cosim_profile.py: "
                  f"the compiled call's pieces)")
        if r10:
            v = r10[0]["cosim_over_bare"]
            print(f"   target co-sim/bare <= {TARGET_COSIM_OVER_BARE} at N = 10 (controller at 120 Hz): "
                  f"{'met' if v <= TARGET_COSIM_OVER_BARE else 'MISSED'} ({v:.2f}, the median of "
                  f"{len(r10[0]['cosim_over_bare_runs'])} interleaved pairs; fastest co-sim / fastest bare "
                  f"{r10[0]['cosim_over_bare_fastest']:.2f}; at 40 Hz {r10[0]['cosim_40hz_over_bare']:.2f})")
            if r10[0].get("cosim_turbulence_over_bare") is not None:
                v = r10[0]["cosim_turbulence_over_bare"]
                print(f"   with moderate coherent turbulence (one field, sampled at each aircraft every FDM step): "
                      f"{r10[0]['cosim_turbulence_s_per_aircraft_step'] * 1e6:.1f} us, {v:.2f}x bare "
                      f"(target <= {TARGET_COSIM_OVER_BARE}: {'met' if v <= TARGET_COSIM_OVER_BARE else 'MISSED'}; "
                      f"fastest / fastest {r10[0]['cosim_turbulence_over_bare_fastest']:.2f})")
                if r10[0].get("cosim_turbulence_over_bare_jsbsim_turbulence") is not None:
                    print(f"   (bare JSBSim with its own moderate turbulence on every aircraft, Milspec, incoherent: "
                          f"{r10[0]['bare_jsbsim_turbulence_s_per_aircraft_step'] * 1e6:.1f} us, "
                          f"{r10[0]['bare_jsbsim_turbulence_over_bare']:.3f}x the calm bare loop; the co-sim with the "
                          f"coherent field over it: {r10[0]['cosim_turbulence_over_bare_jsbsim_turbulence']:.2f}x)")
                if r10[0].get("cosim_turbulence_run_s_per_aircraft_step") is not None:
                    print(f"   (with turbulence: JSBSim's run() {r10[0]['cosim_turbulence_run_s_per_aircraft_step'] * 1e6:.1f}, "
                          f"the compiled call {r10[0]['cosim_turbulence_compiled_s_per_aircraft_step'] * 1e6:.2f})")
        print()
    if "knowledge" in res:
        kw = res["knowledge"]
        kin = kw["kinematic"]
        print(f"6. Links and estimators: the swarm of section 1, N = {kin['n']} ({kin['edges']} edges), {kin['steps']} steps,")
        print("   each variant run interleaved with a plain run; ratios to the plain run (median of the pairs; fastest/fastest)")
        print(f"   plain: loop {kin['plain_loop_s_per_step'] * 1e6:.0f} us/step, whole call {kin['plain_whole_s_per_step'] * 1e6:.0f} us/step")
        print(f"   {'variant':<15}{'loop us/step':>13}{'ratio':>8}{'fastest':>9}{'whole call':>12}{'ratio':>8}")
        for k, v in kin["variants"].items():
            print(f"   {k:<15}{v['loop_s_per_step'] * 1e6:13.0f}{v['loop_ratio']:8.3f}{v['loop_ratio_fastest']:9.3f}"
                  f"{v['whole_s_per_step'] * 1e6:12.0f}{v['whole_ratio']:8.3f}")
        both = kin["variants"]["links+sensors"]
        verdict = "not judged (--quick)" if res["config"]["quick"] else (
            "met" if both["whole_ratio"] - 1 <= TARGET_KNOWLEDGE_OVERHEAD else "MISSED")
        print(f"   target: links + estimators cost <= {TARGET_KNOWLEDGE_OVERHEAD:.0%} of a kinematic run at N = 1000: {verdict} "
              f"(+{(both['whole_ratio'] - 1) * 100:.0f} % whole call, +{(both['loop_ratio'] - 1) * 100:.0f} % loop)")
        j = kw["jsbsim"]
        if j:
            print(f"   JSBSim co-sim at N = {j['n']} ({j['rate_hz']:g} Hz, controller every FDM step) over bare JSBSim "
                  f"({j['bare_s_per_aircraft_step'] * 1e6:.1f} us/aircraft-step):")
            for k, v in j["rows"].items():
                split = ""
                if v.get("compiled_s_per_aircraft_step"):
                    split = (f"; fast lane: run() {v['run_s_per_aircraft_step'] * 1e6:.2f} us, the compiled call "
                             f"{v['compiled_s_per_aircraft_step'] * 1e6:.3f} us (fastest run)")
                print(f"   {k:<15}{v['s_per_aircraft_step'] * 1e6:8.2f} us{v['over_bare']:8.3f}  "
                      f"(fastest/fastest {v['over_bare_fastest']:.3f}){split}")
            v = j["rows"]["links"]["over_bare"]
            verdict = "not judged (--quick)" if res["config"]["quick"] else ("met" if v <= TARGET_COSIM_OVER_BARE else "MISSED")
            print(f"   target: the co-sim with links <= {TARGET_COSIM_OVER_BARE}x bare at N = 10: {verdict} ({v:.2f})")
        print()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for the smoke test")
    ap.add_argument("--repeats", type=int, help="runs per timing (default 5, --quick 2)")
    ap.add_argument("--rss-probe", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--where", action="store_true",
                    help="only JSBSim's run() cost at 0 N 0 E against the default origin (why the bare loop flies "
                         "the co-simulation's own aircraft), and there in a steady wind")
    ap.add_argument("--skip", nargs="*", default=[], choices=("kinematic", "paper", "cli", "memory", "jsbsim", "knowledge"),
                    help="sections to leave out")
    args = ap.parse_args(argv)
    if args.where:
        w = bench_where(args.repeats or 6)
        for name, v in w.items():
            print(f"{name:<40} run() {v['median_us']:.2f} us per aircraft-step (median), {v['fastest_us']:.2f} fastest")
        a, b, c = (v["median_us"] for v in w.values())
        print(f"the default origin / 0 N 0 E: {b / a:.3f}; in the wind / calm at the default origin: {c / b:.3f}")
        if args.json:
            Path(args.json).write_text(json.dumps(w, indent=1))
        return 0
    if args.rss_probe:
        print(json.dumps(_rss_probe(args.rss_probe)))
        return 0
    quick = args.quick
    R = args.repeats or (2 if quick else 5)
    res: dict = {"machine": machine(), "config": {"quick": quick, "repeats": R, "argv": sys.argv[1:]}}
    errors: dict = {}

    def section(key, name, fn):
        """Run one section; a failure is recorded (and makes the exit status 1), the rest still runs."""
        if name in args.skip:
            return
        try:
            res[key] = fn()
        except Exception as exc:  # report and go on: one broken section must not hide the others
            errors[key] = f"{type(exc).__name__}: {exc}"
            print(f"bench: section {key} failed: {errors[key]}", file=sys.stderr)

    sizes = (10, 30) if quick else (10, 100, 1000)
    steps_of = (lambda n: 201) if quick else (lambda n: {10: 3000, 100: 1000}.get(n, 500))
    section("kinematic", "kinematic", lambda: bench_kinematic(sizes, steps_of, R))
    section("paper_10_table1", "paper", lambda: bench_paper10(R, quick))
    section("cli", "cli", lambda: bench_cli(2 if quick else 5))
    section("memory", "memory", lambda: bench_memory(50 if quick else 1000, 10 if quick else 100))
    section("jsbsim", "jsbsim", lambda: bench_jsbsim((1, 2) if quick else (1, 5, 10, 20), 24 if quick else 600, R,
                                                     0.5 if quick else 5.0))
    section("knowledge", "knowledge", lambda: bench_knowledge(30 if quick else 1000, 201 if quick else 500, R,
                                                              2 if quick else 10, 24 if quick else 600, 0.5 if quick else 5.0))
    res["machine"]["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    if errors:
        res["errors"] = errors
    t = {}
    if "kinematic" in res:
        big = max(res["kinematic"], key=lambda r: r["n"])
        t["kinematic_agent_steps_per_s_at_1000"] = {
            "target": TARGET_AGENT_STEPS_PER_S, "value": big["agent_steps_per_s"] if big["n"] == 1000 else None}
    if "paper_10_table1" in res and not quick:
        t["paper_10_table1_s"] = {"target": TARGET_PAPER10_S, "value": res["paper_10_table1"]["numba_s"]}
    if "cli" in res:
        t["help_s"] = {"target": TARGET_HELP_S, "value": res["cli"]["help_s"]}
    if "jsbsim" in res:
        r10 = [r for r in res["jsbsim"]["rows"] if r["n"] == 10]
        t["cosim_over_bare_at_10"] = {"target": TARGET_COSIM_OVER_BARE,
                                      "value": r10[0]["cosim_over_bare"] if r10 else None}
        t["cosim_turbulence_over_bare_at_10"] = {"target": TARGET_COSIM_OVER_BARE,
                                                 "value": r10[0].get("cosim_turbulence_over_bare") if r10 else None}
    if "knowledge" in res:
        both = res["knowledge"]["kinematic"]["variants"]["links+sensors"]
        t["knowledge_overhead_at_1000"] = {"target": TARGET_KNOWLEDGE_OVERHEAD,
                                           "value": both["whole_ratio"] - 1 if not quick else None}
        if res["knowledge"]["jsbsim"]:
            t["cosim_links_over_bare_at_10"] = {"target": TARGET_COSIM_OVER_BARE,
                                                "value": res["knowledge"]["jsbsim"]["rows"]["links"]["over_bare"]}
    res["targets"] = t
    print_report(res)
    for key, msg in errors.items():
        print(f"{key}: FAILED: {msg}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
