"""tools/cosim_profile.py: every piece of the fast lane's compiled call can still be timed on its own (the tool
calls the lane's kernels with the lane's own argument table: a kernel whose parameters change breaks it)."""

from __future__ import annotations

import pytest

from helpers import run_tool, timed_rows

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]


@pytest.mark.parametrize("extra", [[], ["--turbulence"]])
def test_the_profile_times_every_piece(extra):
    out = run_tool("cosim_profile.py", "--n", 3, "--repeats", 1, "--reps", 20, *extra)
    assert "run status: ok" in out, out[-2000:]
    timed_rows(out, ("read all (read_nodes)", "inner loop (lane types)", "controller and row (lane types)",
                     "sum (a control step at every FDM step)"), hi=1e6)  # ns per aircraft
