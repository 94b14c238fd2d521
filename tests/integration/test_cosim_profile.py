"""tools/cosim_profile.py: every piece of the fast lane's compiled call can still be timed on its own (the tool
calls the lane's kernels with the lane's own argument table: a kernel whose parameters change breaks it)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "cosim_profile.py"

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]


@pytest.mark.parametrize("extra", [[], ["--turbulence"]])
def test_the_profile_times_every_piece(extra):
    r = subprocess.run([sys.executable, str(TOOL), "--n", "3", "--repeats", "1", "--reps", "20", *extra],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "run status: ok" in r.stdout, r.stdout[-2000:]
    for piece in ("read all (read_nodes)", "inner loop (lane types)", "controller and row (lane types)",
                  "sum (a control step at every FDM step)"):
        line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith(piece))
        ns = float(line.strip()[len(piece):].split()[0])
        assert 0 < ns < 1e6, line
