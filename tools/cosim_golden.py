#!/usr/bin/env python
"""Record the bench's JSBSim co-simulations, or compare them with a recording made earlier.

The bundled scenarios (tools/golden.py) fly no coherent turbulence and no 40 Hz
controller; a change to the fast lane (fwformation/backends/jsbsim/lane.py), its
kernels or the turbulence sampler must leave these alone too:

    python tools/cosim_golden.py record /tmp/cg        # before the change
    python tools/cosim_golden.py compare /tmp/cg       # after it: exit 0 when every array is the same

Five runs of ``simulate`` (in memory, the fast lane) on the co-simulation of ``tools/bench.py``
section 5 (N = 10 Aerosondes at 120 Hz, 240 control steps): calm, moderate coherent turbulence
with the controller at 120 Hz and at 40 Hz, turbulence with the bench's links and sensors, and
a time-varying reference with a virtual root (the exact P-RTI feed-forward). Every numeric array
of each recording (time, poses, commands, errors, the extras with the wind) is saved;
``compare`` reports each ``same`` (bit for bit) or its largest absolute difference.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # bench; fwformation is whichever PYTHONPATH gives (record on one tree, compare on another)

import bench  # noqa: E402


def cases() -> dict:
    """name -> (environment, extra scenario keys, FDM steps per control step, time-varying reference)."""
    turb = bench.TURBULENCE_ENV
    return {"calm": (None, {}, 1, False), "turbulence": (turb, {}, 1, False), "turbulence_40hz": (turb, {}, 3, False),
            "turbulence_links_sensors": (turb, {"links": bench.BENCH_LINKS, "sensors": bench.BENCH_SENSORS}, 1, False),
            "varying_virtual_root": (None, {}, 1, True)}


def run(name: str) -> dict:
    """The numeric arrays of one case's recording."""
    from fwformation.backends import get_backend
    from fwformation.config.scenario import BackendSpec, parse_scenario
    from fwformation.sim.loop import simulate

    env, extra, per, varying = cases()[name]
    dt = per / bench.JSBSIM_HZ
    d = bench.swarm_dict(10, duration=240 * dt, dt=dt, spacing=15.0, omega=(0.0, 0.0, 0.02), v=23.0,
                         leader_limits=(0.3, 20.0, 26.0), follower_limits=(0.5, 18.0, 32.0))
    d["backend"] = {"fdm_hz": bench.JSBSIM_HZ, "aircraft": "aerosonde", "inner_loop": BackendSpec().inner_loop,
                    "leader": "virtual" if varying else "aircraft"}
    if varying:
        d["reference"]["omega"] = [0.0, 0.0, "0.02 + 0.01*sin(0.5*t)"]
    if env:
        d["environment"] = dict(env)
    d.update(extra)
    rec = simulate(parse_scenario(d, f"<cosim golden {name}>"), get_backend("jsbsim"))
    if rec.status != "ok":
        raise RuntimeError(f"{name}: {rec.status}: {rec.message}")
    out = {k: v for k, v in vars(rec).items() if isinstance(v, np.ndarray) and v.dtype.kind in "fbi"}
    for col, v in dict(getattr(rec, "extras", None) or {}).items():  # name -> (T, N): attitude, air data, wind...
        out[f"extras.{col}"] = np.asarray(v)
    return out


def main(argv=None) -> int:
    """Record or compare; the exit status is 0 when everything compared is the same."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("action", choices=("record", "compare"))
    ap.add_argument("dir", type=Path)
    o = ap.parse_args(argv)
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    o.dir.mkdir(parents=True, exist_ok=True)
    bad = 0
    for name in cases():
        arrays = run(name)
        path = o.dir / f"{name}.npz"
        if o.action == "record":
            np.savez(path, **arrays)
            print(f"{name}: recorded {len(arrays)} arrays")
            continue
        if not path.exists():
            print(f"{name}: no recording at {path}")
            bad += 1
            continue
        old = np.load(path)
        for k in sorted(set(old.files) | set(arrays)):
            if k not in old.files or k not in arrays:
                print(f"{name}/{k}: only in {'the new run' if k in arrays else 'the recording'}")
                bad += 1
            elif np.array_equal(old[k], arrays[k], equal_nan=True):
                print(f"{name}/{k}: same")
            else:
                a, b = old[k], arrays[k]
                diff = float(np.nanmax(np.abs(a.astype(float) - b.astype(float)))) if a.shape == b.shape else float("nan")
                print(f"{name}/{k}: DIFFERENT (largest difference {diff:.3g}, shapes {a.shape} {b.shape})")
                bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
