"""Compare two checkouts' speed on this machine: ``tools/bench.py`` run on each in turn, as ratios.

    python tools/bench_compare.py OLD_TREE [NEW_TREE] [--rounds 3] [--skip memory cli] [--own-bench]

Each round runs the bench of NEW_TREE (default: this checkout) on OLD_TREE's package and on
NEW_TREE's, one after the other, in alternating order (the machine's speed drifts: interleaving
keeps the pairs close, alternating keeps a drift within a round from favouring one tree),
and reports per figure the median over the rounds of NEW / OLD for times (below 1: faster now) and
OLD / NEW for rates. A restructure must not be slower: every ratio within the rounds' spread of 1.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

FIGURES = {  # name: (path into the bench JSON, "time" | "rate")
    "kinematic N=1000, agent-steps/s": (("kinematic", -1, "agent_steps_per_s"), "rate"),
    "paper_10_table1 simulate, s": (("paper_10_table1", "numba_s"), "time"),
    "fwformation --help, s": (("cli", "help_s"), "time"),
    "fwformation check paper_5_helix, s": (("cli", "check_s"), "time"),
    "JSBSim co-sim / bare, N=10": (("jsbsim", "rows", 2, "cosim_over_bare"), "time"),
}


def _get(d, path):
    for p in path:
        if isinstance(p, int):
            if not isinstance(d, list) or not d:
                return None
            d = d[p] if -len(d) <= p < len(d) else None
        else:
            d = d.get(p) if isinstance(d, dict) else None
        if d is None:
            return None
    return d if isinstance(d, (int, float)) else None


def _bench(tree: Path, bench: Path, skip) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        out = fh.name
    env = os.environ | {"PYTHONPATH": str(tree), "MPLBACKEND": "Agg"}
    cmd = [sys.executable, str(bench), "--json", out, "--repeats", "3"] + (["--skip", *skip] if skip else [])
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=tempfile.gettempdir())
    return json.loads(Path(out).read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path, nargs="?", default=HERE)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--skip", nargs="*", default=["memory"])
    ap.add_argument("--own-bench", action="store_true",
                    help="run each tree's own tools/bench.py (for an OLD tree whose layout NEW's bench cannot import; "
                         "the two must measure the same workloads and write the same JSON keys)")
    a = ap.parse_args(argv)
    benches = {t: (t if a.own_bench else a.new) / "tools" / "bench.py" for t in (a.old, a.new)}
    ratios = {k: [] for k in FIGURES}
    for r in range(a.rounds):
        if r % 2 == 0:  # the order alternates (ABBA...): a drift of the machine within a round favours neither tree
            old, new = _bench(a.old, benches[a.old], a.skip), _bench(a.new, benches[a.new], a.skip)
        else:
            new, old = _bench(a.new, benches[a.new], a.skip), _bench(a.old, benches[a.old], a.skip)
        for name, (path, kind) in FIGURES.items():
            o, n = _get(old, path), _get(new, path)
            if o and n:
                ratios[name].append(n / o if kind == "time" else o / n)
        print(f"round {r + 1}/{a.rounds} done", file=sys.stderr)
    print(f"new = {a.new}, old = {a.old}; ratio new/old in cost (below 1: the new tree is faster)")
    for name, rs in ratios.items():
        if rs:
            print(f"  {name:36s} median {statistics.median(rs):.3f}  (rounds: {', '.join(f'{x:.3f}' for x in rs)})")
        else:
            print(f"  {name:36s} not measured")
    return 0


if __name__ == "__main__":
    sys.exit(main())
