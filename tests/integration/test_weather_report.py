"""tools/weather_report.py: the weather table's cases and what ``check`` says of them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[2] / "tools"

pytestmark = pytest.mark.jsbsim


@pytest.fixture(scope="module")
def wr():
    sys.path.insert(0, str(TOOLS))
    try:
        import weather_report
    finally:
        sys.path.remove(str(TOOLS))
    return weather_report


def test_the_crosswind_case_is_one_check_calls_infeasible(wr):
    # paper_5_helix in a 5 m/s wind from the side: downwind, F4's slot needs 21.3 m/s over the ground, 16.4 m/s
    # through the air, below the Aerosonde's 18 m/s (the energy loop's airspeed protection holds the floor, so the
    # slot runs ahead): the table says so beside its figures
    cw = {c[0]: c[1] for c in wr.CASES}["5 m/s crosswind"]
    v = wr.envelope_verdict(wr.scenario(100.0, 120.0, cw, 0))
    assert v.startswith("infeasible: F2:") or v.startswith("infeasible: F4:"), v
    assert "below the airframe's 18 m/s" in v, v
    assert wr.envelope_verdict(wr.scenario(100.0, 120.0, {}, 0)) == "feasible"
    # the turbulent cases are judged on their mean wind, as `check` does: calm mean wind, feasible
    assert wr.envelope_verdict(wr.scenario(600.0, 120.0, {c[0]: c[1] for c in wr.CASES}["moderate, coherent"], 0)) == "feasible"


@pytest.mark.parametrize("argv", [["--markdown", "--cases", "calm"], ["--markdown", "--backend-set", '{"leader_air": "none"}']])
def test_experiment_options_cannot_print_the_docs_table(wr, argv):
    with pytest.raises(SystemExit, match="for experiments"):
        wr.main(argv)
    assert not wr.BACKEND_SET  # refused before anything was set
