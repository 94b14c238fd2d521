"""tools/cosim_replay.py: the co-simulation's recorded inputs, written to the same aircraft with no other
project code, fly the same flight bit for bit (so its timing splits JSBSim's cost of the manoeuvre from
fwformation's)."""

from __future__ import annotations

import pytest

from helpers import run_tool, timed_rows

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]


@pytest.mark.parametrize("extra", [[], ["--turbulence"]])
def test_the_replay_is_the_cosimulations_flight(extra):
    out = run_tool("cosim_replay.py", "--n", 3, "--duration", 0.5, "--rounds", 1, *extra)
    assert "the replayed flight's final states equal the co-simulation's (60 FDM steps, 3 aircraft" in out, out
    timed_rows(out, ("bare (trimmed, no writes)", "replay (the same flight)", "co-simulation"), hi=1000)  # us per aircraft-step
