"""``fwformation vehicle`` flies the same inner loop as the co-simulation (issue 14): the scenario's, else the default."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from fwformation.backends.jsbsim.airframe import find_airframe  # noqa: E402
from fwformation.backends.jsbsim.autopilot import PathAutopilot  # noqa: E402
from fwformation.backends.jsbsim.energy import EnergyAutopilot  # noqa: E402
from fwformation.cli.vehicle import MavlinkVehicle  # noqa: E402
from fwformation.config.scenario import BackendSpec  # noqa: E402

pytestmark = pytest.mark.jsbsim

ORIGIN = (47.397742, 8.545594, 0.0)


def _vehicle(**kw):
    return MavlinkVehicle(None, 1, find_airframe("aerosonde"), np.array([0.0, 0.0, -300.0]), 0.3, 24.0, ORIGIN, 100.0, **kw)


def test_the_default_is_the_cosimulations_energy_loop_and_it_holds_level_flight():
    veh = _vehicle()
    assert BackendSpec().inner_loop == "energy" and veh.inner_loop == "energy"
    assert isinstance(veh.ap, EnergyAutopilot)
    h0 = -veh.position()[2]
    for _ in range(300):  # 3 s with no target: wings level, level flight at the start speed
        veh.step()
    v = veh.v_ned()
    assert -veh.position()[2] == pytest.approx(h0, abs=0.5)
    assert float(np.linalg.norm(v)) == pytest.approx(24.0, abs=0.3)
    assert math.atan2(v[1], v[0]) == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize("loop, kind", [("path", PathAutopilot), ("energy", EnergyAutopilot),
                                        ("rate", EnergyAutopilot)])
def test_the_scenarios_loop_is_flown_and_a_body_rate_one_falls_back_to_the_default(loop, kind):
    # attitude targets need a flight-path-frame loop: "rate" (body rates) falls back to the default
    veh = _vehicle(inner_loop=loop)
    assert isinstance(veh.ap, kind)
