"""The energy inner loop has one implementation; the ways of running it record the same flight.

The scalar kernel (fwformation.backends.jsbsim.energy.energy_step) is the only
definition. The backend runs it batched and compiled (with the bindings' property
I/O or the direct one, inside the fast lane or not) or through the numpy wrapper
(``use_compiled=False``): the lane must be bit-identical to the generic loop, and
the wrapper equal to the compiled loop to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from fwformation.backends.jsbsim.backend import JSBSimBackend
from fwformation.config.scenario import load_scenario
from fwformation.sim import loop as sim

from helpers import THREE, lane_spy, write

pytestmark = pytest.mark.jsbsim

ENERGY = THREE.replace("inner_loop: path}", "inner_loop: energy}")


def _arrays(rec):
    return [rec.g, rec.cmd, rec.pos_err_m] + [rec.extras[k] for k in rec.extras]


@pytest.mark.parametrize("text", [ENERGY, ENERGY.replace("inner_loop: energy}", "inner_loop: energy, leader: virtual, parent_twist: measured}")],
                         ids=["commanded", "virtual-measured"])
def test_energy_lane_is_bit_identical_to_the_generic_loop(tmp_path, text):
    scn = load_scenario(write(tmp_path, text)).with_duration(1.5)
    with lane_spy() as taken:
        generic = sim.simulate(scn, JSBSimBackend(), lane=False)
        laned = sim.simulate(scn, JSBSimBackend())
    assert taken == [True] and generic.status == laned.status == "ok" and generic.n_rows == 76
    for a, b in zip(_arrays(generic), _arrays(laned)):
        assert np.array_equal(a, b, equal_nan=True)


def test_numpy_wrapper_flies_what_the_compiled_loop_flies(tmp_path):
    scn = load_scenario(write(tmp_path, ENERGY)).with_duration(1.0)
    compiled = sim.simulate(scn, JSBSimBackend(direct_io=False), lane=False)
    wrapped = sim.simulate(scn, JSBSimBackend(use_compiled=False))
    assert compiled.status == wrapped.status == "ok"
    # the wrapper goes through R_body -> Euler angles and back: round-off, not a second formula
    for a, b in zip(_arrays(compiled), _arrays(wrapped)):
        assert np.allclose(a, b, rtol=0, atol=1e-7, equal_nan=True)
    assert np.abs(compiled.extras["cmd_throttle"] - compiled.extras["cmd_throttle"][0]).max() > 1e-3  # it did fly
