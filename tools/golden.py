"""Record the bundled scenarios' outputs, or compare them with a recording made earlier.

A restructure or an optimisation must leave the results alone; this is the check:

    python tools/golden.py record /tmp/golden          # before the change
    python tools/golden.py compare /tmp/golden         # after it: exit 0 when every CSV is the same
    python tools/golden.py diff DIR_A DIR_B            # any two recordings made earlier (CSVs only)

Each bundled scenario is flown on the kinematic backend and on JSBSim twice (the fast lane, and the
generic loop through the bindings: ``FWFORMATION_JSBSIM_DIRECT=0``). ``compare`` reports, per file,
``same`` (bit for bit) or the largest absolute and relative differences of the numeric cells over
the columns both recordings have (the column of the largest; ``--columns`` lists every differing
column's; columns a later version added are named, not compared), and fails unless every cell is
within ``--atol + --rtol |recorded|`` (default 0: bit for bit; ``--tol`` is ``--atol``).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(p.stem for p in (REPO / "scenarios").glob("*.yaml"))
RUNS = (("both", {}), ("jsbsim-bindings", {"FWFORMATION_JSBSIM_DIRECT": "0"}))


def record(out: Path, scenarios) -> None:
    for name in scenarios:
        for tag, env in RUNS:
            d = out / name / tag
            backend = "both" if tag == "both" else "jsbsim"
            # `fwformation.cli.main` in every layout the package has had, so an old checkout records too
            cmd = [sys.executable, "-c", "import sys; from fwformation.cli import main; sys.exit(main(sys.argv[1:]))", "run", name, "--backend", backend, "--out", str(d), "--no-plots"]
            r = subprocess.run(cmd, env=os.environ | env | {"MPLBACKEND": "Agg"}, capture_output=True, text=True)
            print(f"{name} {tag}: exit {r.returncode}", file=sys.stderr)


def _diffs(a: Path, b: Path, atol: float, rtol: float):
    """Per column both files have (by name): the largest absolute difference and the largest
    ``|a - b| / |a|`` over its cells, and whether every cell is within ``atol + rtol |a|``; the
    columns only the new file has. None for the first when the files cannot be compared cell by
    cell (other rows, a column only the old one has, text against a number)."""
    with a.open() as fa, b.open() as fb:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
    if not ra or not rb or len(ra) != len(rb):
        return None, []
    ha, hb = ra[0], rb[0]
    if not set(ha) <= set(hb):
        return None, []
    cols = [(i, hb.index(h)) for i, h in enumerate(ha)]
    added = [h for h in hb if h not in ha]
    worst = {}  # column -> [abs, rel, ok]
    for x, y in zip(ra[1:], rb[1:]):
        for i, j in cols:
            u, v = x[i], y[j]
            if u == v:
                continue
            try:
                fu, fv = float(u), float(v)
            except ValueError:
                return None, added
            d = abs(fu - fv)
            if d == 0.0:
                continue
            w = worst.setdefault(ha[i], [0.0, 0.0, True])
            w[0] = max(w[0], d)
            w[1] = max(w[1], d / abs(fu) if fu != 0.0 else float("inf"))
            w[2] = w[2] and d <= atol + rtol * abs(fu)
    return worst, added


def compare(ref: Path, scenarios, atol: float, rtol: float = 0.0, columns: bool = False) -> int:
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"golden-now-{os.getpid()}"
    record(tmp, scenarios)
    return diff(ref, tmp, atol, rtol, columns)


def diff(ref: Path, now: Path, atol: float, rtol: float = 0.0, columns: bool = False) -> int:
    """Compare every CSV under ``ref`` with the one at the same place under ``now`` (any two
    recordings: this tool's, ``tools/knowledge_golden.py``'s); 1 when one differs beyond the tolerance."""
    bad = 0
    for f in sorted(ref.rglob("*.csv")):
        rel = f.relative_to(ref)
        g = now / rel
        if not g.exists():
            print(f"{rel}: missing now"); bad += 1
            continue
        if f.read_bytes() == g.read_bytes():
            print(f"{rel}: same")
            continue
        worst, added = _diffs(f, g, atol, rtol)
        extra = f" (new columns: {', '.join(added)})" if added else ""
        if worst is None:
            print(f"{rel}: not comparable cell by cell{extra}  FAIL"); bad += 1
            continue
        ok = all(w[2] for w in worst.values())
        bad += not ok
        if not worst:
            print(f"{rel}: same in every old column{extra}")
            continue
        top = max(worst, key=lambda c: worst[c][0])
        print(f"{rel}: max |difference| {worst[top][0]:.3g} ({top}), max relative "
              f"{max(w[1] for w in worst.values()):.3g}, {len(worst)} columns differ{extra}" + ("" if ok else "  FAIL"))
        if columns:
            for c, (d, r, cok) in sorted(worst.items(), key=lambda kv: -kv[1][0]):
                print(f"    {c:<28} abs {d:9.3g}  rel {r:9.3g}" + ("" if cok else "  FAIL"))
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("record", "compare", "diff"))
    ap.add_argument("dir", type=Path)
    ap.add_argument("other", type=Path, nargs="?", help="diff: the second recording (compared with dir)")
    ap.add_argument("--scenario", action="append", help="only these (default: every bundled scenario)")
    ap.add_argument("--atol", "--tol", type=float, default=0.0, dest="atol",
                    help="largest absolute difference of a cell compare accepts (default 0)")
    ap.add_argument("--rtol", type=float, default=0.0,
                    help="and relative to the recorded value: a cell passes within atol + rtol |recorded| (default 0)")
    ap.add_argument("--columns", action="store_true", help="list every differing column's largest differences")
    a = ap.parse_args(argv)
    names = a.scenario or SCENARIOS
    if a.what == "record":
        record(a.dir, names)
        return 0
    if a.what == "diff":
        if a.other is None:
            ap.error("diff needs two directories")
        return diff(a.dir, a.other, a.atol, a.rtol, a.columns)
    return compare(a.dir, names, a.atol, a.rtol, a.columns)


if __name__ == "__main__":
    sys.exit(main())
