#!/usr/bin/env python
"""Record runs with links and sensors, or compare them with a recording made earlier.

The bundled scenarios have neither (tools/golden.py covers them); an optimisation of
fwformation/sim/knowledge.py must leave these alone too:

    python tools/knowledge_golden.py record /tmp/kg        # before the change
    python tools/knowledge_golden.py compare /tmp/kg       # after it: exit 0 when every CSV is the same

Five runs through ``fwformation run`` (the CSV streamed in chunks, ``summary.json``): the bench
swarm of tools/bench.py at N = 60 for 3 s with the bench's links, sensors and both, with heavy
loss, an outage and the ``hold`` fallback, and ``paper_5_helix`` for 8 s on both backends with
links, sensors, an outage and the ``level`` fallback. ``compare`` reports each CSV ``same`` (bit
for bit) or not, and for ``summary.json`` the largest relative difference of any number (the wall
times and the source path apart); it fails unless every CSV is the same and every summary number
is within ``--rtol`` (default 0).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench import BENCH_LINKS, BENCH_SENSORS, swarm_dict  # noqa: E402


def cases() -> dict:
    """name -> (scenario mapping, backend)."""
    helix = yaml.safe_load((HERE.parent / "scenarios" / "paper_5_helix.yaml").read_text())
    swarm = swarm_dict(60, duration=3.0)
    first = swarm["agents"][1]["id"]
    return {
        "swarm60_both": ({**swarm, "links": BENCH_LINKS, "sensors": BENCH_SENSORS}, "kinematic"),
        "swarm60_links": ({**swarm, "links": BENCH_LINKS}, "kinematic"),
        "swarm60_sensors": ({**swarm, "sensors": BENCH_SENSORS}, "kinematic"),
        "swarm60_hold": ({**swarm, "links": {**BENCH_LINKS, "timeout_s": 0.3, "loss": 0.3,
                                             "edges": [{"from": "L", "to": first, "outages": [[0.5, 1.5]]}]}},
                         "kinematic"),
        "helix_level": ({**helix, "duration": 8.0,
                         "links": {**BENCH_LINKS, "timeout_s": 0.5, "fallback": "level",
                                   "edges": [{"from": "L", "to": "F1", "outages": [[2.0, 5.0]]}]},
                         "sensors": BENCH_SENSORS}, "both"),
    }


def record(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    bad = 0
    for name, (d, backend) in cases().items():
        p = out / f"{name}.yaml"
        p.write_text(yaml.safe_dump(d))
        cmd = [sys.executable, "-c", "import sys; from fwformation.cli import main; sys.exit(main(sys.argv[1:]))",
               "run", str(p), "--backend", backend, "--out", str(out / name), "--no-plots"]
        r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ | {"MPLBACKEND": "Agg"})
        print(f"{name}: exit {r.returncode}", file=sys.stderr)
        bad += r.returncode != 0
    return bad


def _leaves(o, path=""):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _leaves(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, o


def compare(ref: Path, rtol: float) -> int:
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"knowledge-golden-now-{os.getpid()}"
    record(tmp)
    bad = 0
    for f in sorted(ref.rglob("*.csv")):
        g = tmp / f.relative_to(ref)
        same = g.exists() and f.read_bytes() == g.read_bytes()
        print(f"{f.relative_to(ref)}: {'same' if same else 'DIFFERENT'}")
        bad += not same
    for f in sorted(ref.rglob("summary.json")):
        a = dict(_leaves(json.loads(f.read_text())))
        b = dict(_leaves(json.loads((tmp / f.relative_to(ref)).read_text())))
        worst, where = 0.0, ""
        for k, x in a.items():
            if "wall" in k or k == ".source" or x == b.get(k):
                continue
            y = b.get(k)
            if isinstance(x, float) and isinstance(y, float):
                d = abs(x - y) / max(abs(x), 1e-300)
            else:
                d = float("inf")
            if d > worst:
                worst, where = d, k
        ok = worst <= rtol
        print(f"{f.relative_to(ref)}: " + ("same" if worst == 0 else f"largest relative difference {worst:.2g} ({where})"))
        bad += not ok
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("action", choices=("record", "compare"))
    ap.add_argument("dir", type=Path)
    ap.add_argument("--rtol", type=float, default=0.0, help="largest relative difference of a summary number")
    a = ap.parse_args(argv)
    return record(a.dir) if a.action == "record" else compare(a.dir, a.rtol)


if __name__ == "__main__":
    sys.exit(main())
