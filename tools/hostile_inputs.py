#!/usr/bin/env python
"""Every class of bad, hostile or unlucky input through the real CLI: its exit code, its line, its time.

    python tools/hostile_inputs.py [--markdown] [--quick]

Each case runs ``python -m fwformation.cli ...`` in a subprocess (a few through a runner that
patches one thing first: a NaN-producing backend, a bug, a broken aircraft model) in a fresh
temporary directory, and checks the exit code against docs/cli.md's table. Prints one row per
case: the class, the exit code expected and got, the wall time of the whole command (imports
included) and the first line it printed on stderr. ``--markdown`` prints the table docs/cli.md
shows. Exit 0 when every case got its expected code. ``--quick`` leaves out the 100,000-agent
chain (about 20 s to parse) and the signals.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "fwformation.cli"]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SMALL  # noqa: E402  - the tests' small helix scenario (tests/helpers.py re-exports it)

THREE = SMALL.replace("v: 20.0", "v: 24.0").replace("omega: [-0.01, 0.0, 0.1]", "omega: [-0.008, 0.0, 0.08]") \
    .replace("v: [19, 21]", "v: [23.5, 24.5]").replace("follower: {alpha: 0.5, v: [14, 26]}", "follower: {alpha: 0.5, v: [19, 29]}") \
    .replace("dt: 0.02", "dt: 0.01").replace("initial: {position: [0, 0, -100]", "initial: {position: [0, 0, -120]")

BOMB = "".join(f"{c}: &{c} [{', '.join([f'*{p}'] * 9) if p else ', '.join(['lol'] * 9)}]\n"
               for p, c in zip([None, *"abcdefgh"], "abcdefghi")) + SMALL.replace("parents: [L], offset: [-15", "parents: [*i], offset: [-15")

RUNNER = """
import sys, numpy as np
from pathlib import Path
what = sys.argv[1]
if what == "nan":
    from fwformation import backends
    from fwformation.backends.kinematic import KinematicBackend
    class Faulty(KinematicBackend):
        def step(self, commands):
            st = super().step(commands)
            self.k = getattr(self, "k", 0) + 1
            if self.k == 30:
                st.g[1, 0, 3] = np.nan
            return st
    backends.get_backend = lambda name, **kw: Faulty()
elif what == "bug":
    from fwformation.sim import loop
    def broken(*a, **k):
        raise ZeroDivisionError("a bug")
    loop.simulate = broken
elif what == "aircraft":
    from fwformation.backends.jsbsim import airframe
    root = Path(sys.argv[2])
    airframe.bundled_dir = lambda kind: root
from fwformation.cli import main
sys.exit(main(sys.argv[3:]))
"""


def _chain(n: int) -> str:
    head = ["name: chain", "duration: 0.1", "dt: 0.02", "reference:", "  v: 20.0", "  omega: [0, 0, 0]",
            "  initial: {position: [0, 0, -100]}", "agents:", "  - {id: A0, parents: []}"]
    return "\n".join(head + [f"  - {{id: A{i}, parents: [A{i - 1}], offset: [-10, 0, 0]}}" for i in range(1, n)]) + "\n"


def cases(tmp: Path, quick: bool):
    """(class, expected exit, argv or callable(tmp) -> (argv, env extras, on_start)) in the docs' order."""
    def f(name, text):
        p = tmp / name
        p.write_text(text, encoding="utf-8")
        return str(p)

    ok = f("ok.yaml", SMALL)
    out = str(tmp / "o")
    count = iter(range(1, 1000))
    sub = lambda old, new: f(f"s{next(count)}.yaml", SMALL.replace(old, new, 1))  # noqa: E731
    fifo = tmp / "pipe.yaml"
    os.mkfifo(fifo)
    (tmp / "adir").mkdir()
    (tmp / "latin1.yaml").write_bytes(SMALL.encode().replace(b"small", b"sm\xe4ll"))
    yield "a valid run", 0, ["run", ok, "--out", out, "--no-plots"]
    yield "check: a feasible scenario", 0, ["check", ok]
    yield "check: an infeasible slot", 1, ["check", sub("follower: {alpha: 0.5, v: [14, 26]}", "follower: {alpha: 0.5, v: [20.5, 21]}")]
    yield "run: an infeasible slot (without --allow-infeasible)", 2, ["run", sub("follower: {alpha: 0.5, v: [14, 26]}", "follower: {alpha: 0.5, v: [20.5, 21]}"), "--out", out]
    yield "a missing file", 2, ["check", str(tmp / "nope.yaml")]
    yield "a directory", 2, ["check", str(tmp / "adir")]
    yield "a FIFO (would block)", 2, ["check", str(fifo)]
    yield "a device (/dev/zero)", 2, ["check", "/dev/zero"]
    yield "a file over 10 MB", 2, ["check", f("big.yaml", SMALL + "#" * 10_500_000 + "\n")]
    yield "the same, --max-scenario-mb 11", 0, ["check", str(tmp / "big.yaml"), "--max-scenario-mb", "11"]
    yield "not UTF-8", 2, ["check", str(tmp / "latin1.yaml")]
    yield "YAML syntax", 2, ["check", sub("agents:", "agents: [")]
    yield "YAML tags (!!python/object)", 2, ["check", sub("name: small", "name: !!python/object/apply:os.system ['true']")]
    yield f"an alias bomb ({len(BOMB.encode())} bytes, 387 M strings)", 2, ["run", f("bomb.yaml", BOMB), "--out", out]
    yield "a recursive alias", 2, ["check", sub("parents: [L], offset: [-15", "parents: &r [*r], offset: [-15")]
    yield "nesting 200 deep", 2, ["check", sub("name: small", "name: " + "[" * 200 + "]" * 200)]
    merged = SMALL.replace("follower: {alpha: 0.5, v: [14, 26]}", "follower: &lim {alpha: 0.5, v: [14, 26]}") \
        .replace("weights: [0.5],", "weights: [0.5], limits: {<<: *lim, alpha: 0.45},")
    yield "a merge key (<<: *x)", 0, ["check", f("merge.yaml", merged)]
    yield "an unknown key", 2, ["check", sub("controller: {kp: 0.8", "controller: {kq: 0.8")]
    yield "a wrong type", 2, ["check", sub("dt: 0.02", "dt: fast")]
    yield "a 400-digit integer", 2, ["check", sub("kp: 0.8", "kp: " + "9" * 400)]
    yield "a 5000-digit seed in the file", 2, ["check", f("seed.yaml", SMALL + "seed: " + "9" * 5000 + "\n")]
    yield "a number too large (1e300)", 2, ["check", sub("kp: 0.8", "kp: 1e300")]
    yield "NaN", 2, ["check", sub("kp: 0.8", "kp: .nan")]
    yield "a 4 MB value", 2, ["check", sub("name: small", "name: " + "x" * 4_000_000)]
    yield "a parent that is a list", 2, ["check", sub("parents: [L], offset: [-15", "parents: [[L]], offset: [-15")]
    yield "an id with a newline", 2, ["check", sub("{id: F1,", '{id: "F\\n1",')]
    yield "an id starting with = (a formula)", 2, ["check", sub("{id: F1,", '{id: "=1+2",')]
    yield "an id with a terminal escape", 2, ["check", sub("{id: F1,", '{id: "\\e[31mF1",')]
    yield "an id of 65 characters", 2, ["check", sub("{id: F1,", "{id: " + "F" * 65 + ",")]
    yield "a cycle", 2, ["check", sub("parents: [L], offset: [-15", "parents: [F2], offset: [-15")]
    yield "an unknown parent", 2, ["check", sub("parents: [L], offset: [-15", "parents: [X], offset: [-15")]
    yield "a chain of 2,000 agents", 0, ["check", f("chain2k.yaml", _chain(2000))]
    if not quick:
        yield "a chain of 100,000 agents (check)", 0, ["check", f("chain100k.yaml", _chain(100_000))]
    yield "a scenario name that is a path (/tmp/victim)", 0, ["run", sub("name: small", "name: /tmp/victim"), "--no-plots"]
    yield "an aircraft that is a path", 2, ["check", f("air.yaml", SMALL + "backend: {aircraft: /etc/passwd}\n"), "--backend", "jsbsim"]
    yield "duration: 1e9 (5e10 steps)", 2, ["run", sub("duration: 2.0", "duration: 1e9"), "--out", out]
    yield "a run over --max-output (3e8 rows)", 2, ["run", ok, "--duration", "2e6", "--out", out]
    yield "--duration 1e-9 (below dt)", 2, ["run", ok, "--duration", "1e-9", "--out", out]
    yield "--duration half a step at 1e7 steps", 2, ["run", ok, "--duration", "200000.01", "--out", out]
    yield "--seed 1.5", 2, ["run", ok, "--seed", "1.5", "--out", out]
    yield "--seed of 5000 digits", 2, ["run", ok, "--seed", "9" * 5000, "--out", out]
    yield "--backend warp", 2, ["run", ok, "--backend", "warp", "--out", out]
    yield "--acmi-rate 1e-300", 2, ["run", ok, "--acmi", str(tmp / "a.acmi"), "--acmi-rate", "1e-300", "--out", out]
    yield "--acmi into a missing directory", 2, ["run", ok, "--acmi", str(tmp / "none" / "a.acmi"), "--out", out]
    yield "--acmi onto a FIFO", 2, ["run", ok, "--acmi", str(fifo), "--out", out]
    yield "--acmi onto the run's summary.json", 2, ["run", ok, "--acmi", str(tmp / "o" / "summary.json"), "--out", out]
    yield "--out that is a file", 2, ["run", ok, "--out", str(tmp / "latin1.yaml")]
    yield "--out locked by another run", 2, "locked"
    # found by fuzzing (each was exit 4, a hang, a lost input or a run that said ok)
    yield "a denormal sensor rate (5e-324 Hz)", 2, ["run", sub("dt: 0.02", "dt: 0.02\nsensors: {gnss: {rate_hz: 5.0e-324}}"), "--out", out]
    yield "a link latency of three years", 2, ["run", sub("dt: 0.02", "dt: 0.02\nlinks: {latency_s: 1.0e+8, timeout_s: 2.0e+8}"), "--out", out]
    yield "backend.fdm_hz: 1e9 (would step for ever)", 2, ["check", sub("dt: 0.02", "dt: 0.02\nbackend: {fdm_hz: 1.0e+9}")]
    (tmp / "big_af.yaml").write_text("mass_kg: " + "9" * 400 + "\n")
    yield "an airframe file with a 400-digit number", 2, ["check", f("af.yaml", SMALL + f"backend: {{aircraft: {tmp / 'big_af.yaml'}}}\n"),
                                                          "--backend", "jsbsim"]
    yield "a path component of 300 characters", 2, ["run", ok, "--out", str(tmp / ("a" * 300))]
    yield "--acmi onto the scenario being run", 2, ["run", ok, "--acmi", ok, "--out", out]
    yield "sweep --set agents[\u00b2] (a superscript digit)", 2, ["sweep", ok, "--set", "agents[\u00b2].offset=1", "--dry-run", "--out", out]
    yield "sweep --seeds 200000 (a 900 MB plan)", 2, ["sweep", ok, "--seeds", "200000", "--dry-run", "--out", out]
    yield "a signing key that is a FIFO (would block)", 2, ["vehicle", "--url", "udpout:127.0.0.1:9", "--signing-key", str(fifo)]
    yield "vehicle --mode 99999999999", 2, ["vehicle", "--url", "udpout:127.0.0.1:9", "--mode", "99999999999"]
    broken = tmp / "aircraft"
    shutil.copytree(REPO / "aircraft" / "aerosonde", broken / "aerosonde")
    three = f("three.yaml", THREE)
    yield "a malformed aircraft XML", 2, ("aircraft", str(broken), ["run", three, "--backend", "jsbsim", "--out", out])
    yield "vehicle --heading nan", 2, ["vehicle", "--url", "udpout:127.0.0.1:9", "--heading", "nan"]
    yield "vehicle --airspeed 500", 2, ["vehicle", "--url", "udpout:127.0.0.1:9", "--airspeed", "500"]
    yield "a state that goes NaN mid-run", 3, ("nan", "", ["run", ok, "--out", out, "--no-plots"])
    yield "a full disk (1 MB tmpfs)", 3, "diskfull"
    yield "a bug (an exception nobody expected)", 4, ("bug", "", ["run", ok, "--out", out, "--no-plots"])
    if not quick:
        yield "SIGINT (Ctrl-C) mid-run", 130, ("signal", signal.SIGINT)
        yield "SIGTERM mid-run", 143, ("signal", signal.SIGTERM)


def run_case(tmp: Path, spec):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    if spec == "locked":
        sys.path.insert(0, str(REPO))
        from fwformation.io.rundir import open_run_dir

        held = open_run_dir(tmp / "held")
        try:
            r = subprocess.run(CLI + ["run", str(tmp / "ok.yaml"), "--out", str(tmp / "held")], capture_output=True, text=True, env=env)
        finally:
            held.release()
        return r.returncode, r.stderr, time.perf_counter() - t0
    if spec == "diskfull":
        mnt = tmp / "mnt"
        mnt.mkdir()
        m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True, text=True)
        if m.returncode != 0:
            return None, f"skipped: cannot mount a tmpfs here ({m.stderr.strip() or 'not root'})", 0.0
        try:
            r = subprocess.run(CLI + ["run", str(tmp / "ok.yaml"), "--duration", "200", "--no-plots", "--out", str(mnt / "o")],
                               capture_output=True, text=True, env=env)
        finally:
            subprocess.run(["umount", str(mnt)], capture_output=True)
        return r.returncode, "\n".join(ln for ln in r.stderr.splitlines() if not ln.startswith("WARNING")), time.perf_counter() - t0
    if isinstance(spec, tuple) and spec[0] == "signal":
        p = subprocess.Popen(CLI + ["run", str(tmp / "ok.yaml"), "--duration", "30", "--realtime", "--no-plots", "--progress", "on",
                                    "--out", str(tmp / f"sig{spec[1]}")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        for line in p.stderr:
            if "100/1500" in line:
                os.kill(p.pid, spec[1])
                break
        _, err = p.communicate(timeout=60)
        first = next((ln for ln in err.splitlines() if ln.startswith("interrupted:")), "")
        return p.returncode, first, time.perf_counter() - t0
    if isinstance(spec, tuple):
        what, arg, argv = spec
        if what == "aircraft":
            (Path(arg) / "aerosonde" / "aerosonde.xml").write_text("<fdm_config><broken")
        runner = tmp / "runner.py"
        runner.write_text(RUNNER)
        r = subprocess.run([sys.executable, str(runner), what, arg or "-"] + argv, capture_output=True, text=True, env=env)
        err = "\n".join(ln for ln in r.stderr.splitlines() if not ln.startswith("WARNING"))
        return r.returncode, err, time.perf_counter() - t0
    r = subprocess.run(CLI + spec, capture_output=True, text=True, env=env, cwd=tmp, timeout=600)
    return r.returncode, r.stderr if r.stderr.strip() else r.stdout.strip().splitlines()[-1:][0] if r.stdout.strip() else "", \
        time.perf_counter() - t0


def bomb_ms() -> float:
    """How long load_scenario takes to refuse the alias bomb, in this process (ms, median of 5)."""
    import statistics

    sys.path.insert(0, str(REPO))
    from fwformation.config.scenario import ScenarioError, load_scenario

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "bomb.yaml"
        p.write_text(BOMB)
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            try:
                load_scenario(p)
            except ScenarioError:
                pass
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print docs/cli.md's table")
    ap.add_argument("--quick", action="store_true", help="leave out the 100,000-agent chain and the signals")
    a = ap.parse_args(argv)
    bad = 0
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for what, expect, spec in cases(tmp, a.quick):
            code, text, wall = run_case(tmp, spec)
            line = (text.strip().splitlines() or [""])[0]
            for p in (str(tmp) + "/",):
                line = line.replace(p, "")
            line = line if len(line) <= 150 else line[:147] + "..."
            status = "skipped" if code is None else ("ok" if code == expect else "WRONG")
            bad += status == "WRONG"
            rows.append((what, expect, code, wall, line, status))
            if not a.markdown:
                print(f"{status:7} {what:55} expect {expect:3} got {code!s:4} {wall:6.2f} s  {line}", flush=True)
    if a.markdown:
        print("| input | exit | time | what it says |")
        print("|---|---|---|---|")
        for what, expect, code, wall, line, status in rows:
            shown = line.replace("|", "\\|")
            cell = f"`` {shown} ``" if shown else ""
            print(f"| {what} | {expect if status != 'WRONG' else f'{code} (expected {expect})'} | "
                  f"{'-' if status == 'skipped' else f'{wall:.2f} s'} | {cell} |")
    print(f"{len(rows) - bad}/{len(rows)} as documented" + (f"; {bad} WRONG" if bad else ""), file=sys.stderr)
    print(f"the alias bomb, in-process: load_scenario refused it in {bomb_ms():.1f} ms (median of 5)", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
