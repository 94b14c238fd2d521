"""The JSBSim fast lane (fwformation.backends.jsbsim.lane) records exactly what simulate's generic loop records.

Same kernels in the same order on a deterministic FDM: every recorded number
must be bit-identical, for the configurations the lane handles (commanded or
measured parent twists, an aircraft or a virtual root, several FDM steps per
control step, a time-varying reference whose slot-rate table is refilled
mid-run) and for a run that ends in a fault.
"""

from __future__ import annotations

import numpy as np
import pytest


from fwformation.sim import loop as sim  # noqa: E402
from fwformation.backends.jsbsim.backend import JSBSimBackend  # noqa: E402
from fwformation.config.scenario import load_scenario  # noqa: E402

from helpers import THREE, lane_spy, write  # noqa: E402

pytestmark = pytest.mark.jsbsim

TURNING = THREE.replace("  omega: [-0.008, 0.0, 0.08]", "  omega: [-0.008, 0.0, '0.08 + 0.02*sin(0.5*t)']")


def _both(scn, monkeypatch=None):
    with lane_spy() as used:
        generic = sim.simulate(scn, JSBSimBackend(), lane=False)
        laned = sim.simulate(scn, JSBSimBackend())
    assert used == [True], "the lane was not taken"
    return generic, laned


def _identical(a, b):
    assert (a.status, a.message, a.fault_agent, a.n_rows) == (b.status, b.message, b.fault_agent, b.n_rows)
    assert np.array_equal(a.t, b.t)
    for name in ("g", "cmd", "active", "pos_err_m", "att_err_rad"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert list(a.extras) == list(b.extras)
    for name in a.extras:
        assert np.array_equal(a.extras[name], b.extras[name], equal_nan=True), name


@pytest.mark.parametrize("text", [
    THREE,
    THREE.replace("inner_loop: path}", "inner_loop: path, leader: virtual, parent_twist: measured}"),
    THREE.replace("fdm_hz: 100,", "fdm_hz: 150,"),  # three FDM steps per control step
    THREE.replace("inner_loop: path}", "inner_loop: energy, leader_air: vertical, leader_air_recovery: formation_power, "
                  "leader_air_recovery_s: 5}") + "environment: {turbulence: moderate, sigma_mps: 2.5}\n",
], ids=["commanded", "virtual-measured", "k3", "leader-air-formation-power"])
def test_lane_is_bit_identical_to_the_generic_loop(tmp_path, text):
    scn = load_scenario(write(tmp_path, text)).with_duration(1.5)
    a, b = _both(scn)
    assert a.status == "ok" and a.n_rows == 76
    _identical(a, b)


def test_lane_refills_the_slot_rate_table(tmp_path, monkeypatch):
    monkeypatch.setattr(sim._SlotRates, "CHUNK", 7)  # a refill every 7 steps
    scn = load_scenario(write(tmp_path, TURNING)).with_duration(1.0)
    assert not scn.reference.is_constant(scn.duration_s)
    a, b = _both(scn)
    assert a.status == "ok" and np.abs(a.cmd[:, 0, 2] - 0.08).max() > 1e-3  # the reference does turn
    _identical(a, b)


def test_lane_ends_on_a_fault_with_the_same_rows_and_message(tmp_path, monkeypatch):
    orig = JSBSimBackend.start

    def start(self, scn, g0):
        st = orig(self, scn, g0)
        self.alpha_stall[1] = 0.0  # F1 "stalls" as soon as its alpha is positive
        return st

    monkeypatch.setattr(JSBSimBackend, "start", start)
    scn = load_scenario(write(tmp_path, THREE)).with_duration(1.0)
    a, b = _both(scn)
    assert a.status == "fault" and a.fault_agent == "F1" and "stalled" in a.message
    _identical(a, b)


def test_no_lane_with_an_on_step_hook_or_the_numpy_engine(tmp_path):
    scn = load_scenario(write(tmp_path, THREE)).with_duration(0.2)
    with lane_spy() as seen:
        rec = sim.simulate(scn, JSBSimBackend(), on_step=lambda *a: None)
        assert rec.status == "ok" and seen == []  # not even asked
        rec = sim.simulate(scn, JSBSimBackend(), engine="numpy")
        assert rec.status == "ok" and seen == [False]


def test_ctrl_c_in_the_lane_keeps_the_rows_like_the_generic_loop(tmp_path, monkeypatch):
    orig = JSBSimBackend.start

    def start(self, scn, g0):
        st = orig(self, scn, g0)
        calls = {"n": 0}
        first = self._runs[0]

        def run():
            calls["n"] += 1
            if calls["n"] == 40:  # the 40th FDM step of the first aircraft
                raise KeyboardInterrupt
            return first()

        self._runs = [run] + self._runs[1:]
        return st

    monkeypatch.setattr(JSBSimBackend, "start", start)
    scn = load_scenario(write(tmp_path, THREE)).with_duration(1.0)
    a, b = _both(scn)
    assert a.status == "interrupted" and a.n_rows == 20  # 2 FDM steps a control step: rows 0..19, step 19 unfinished
    _identical(a, b)
