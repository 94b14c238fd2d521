"""tools/cosim_replay.py: the co-simulation's recorded inputs, written to the same aircraft with no other
project code, fly the same flight bit for bit (so its timing splits JSBSim's cost of the manoeuvre from
fwformation's)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "cosim_replay.py"

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]


@pytest.mark.parametrize("extra", [[], ["--turbulence"]])
def test_the_replay_is_the_cosimulations_flight(extra):
    r = subprocess.run([sys.executable, str(TOOL), "--n", "3", "--duration", "0.5", "--rounds", "1", *extra],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "the replayed flight's final states equal the co-simulation's (60 FDM steps, 3 aircraft" in r.stdout, r.stdout
    for row in ("bare (trimmed, no writes)", "replay (the same flight)", "co-simulation"):
        line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith(row))
        us = float(line.strip()[len(row):].split()[0])
        assert 0 < us < 1000, line  # microseconds per aircraft-step
