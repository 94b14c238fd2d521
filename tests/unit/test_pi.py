"""The one PI law (fwformation.sim.pi): closed forms, the anti-windup rule, the batch against the scalar."""

from __future__ import annotations

import numpy as np
import pytest

from fwformation.io.throttle import ThrottleLoop
from fwformation.sim.pi import pi_step, pi_step_batch


def test_unsaturated_constant_error_integrates_linearly():
    # e constant, limits far: integ_k = k e dt, u_k = ff + kp e + ki (k-1) e dt (the integrator is used before it grows)
    e, kp, ki, dt, ff = 0.3, 0.5, 0.2, 0.01, 0.1
    integ = 0.0
    for k in range(1, 51):
        u, integ = pi_step(e, integ, kp, ki, dt, -10.0, 10.0, ff)
        assert u == pytest.approx(ff + kp * e + ki * (k - 1) * e * dt, abs=1e-14)
        assert integ == pytest.approx(k * e * dt, abs=1e-14)


def test_no_windup_against_a_limit_and_unwinding_from_it():
    # pushed beyond hi: the output sits at hi and the integrator holds; an error of the other sign integrates at once
    u, i1 = pi_step(2.0, 0.5, 1.0, 1.0, 0.1, 0.0, 1.0, 0.0)
    assert (u, i1) == (1.0, 0.5)
    u, i2 = pi_step(-0.1, i1, 1.0, 1.0, 0.1, 0.0, 1.0, 0.0)
    assert u == pytest.approx(-0.1 + 0.5) and i2 == pytest.approx(0.5 - 0.01)
    u, i3 = pi_step(-3.0, 0.0, 1.0, 1.0, 0.1, 0.0, 1.0, 0.0)
    assert (u, i3) == (0.0, 0.0)


def test_batch_is_the_scalar_kernel_element_by_element():
    rng = np.random.default_rng(7)
    m = 40
    err, integ, kp, ki, ff = (rng.normal(size=m) for _ in range(5))
    lo = -rng.uniform(0.1, 1.0, m)
    hi = rng.uniform(0.1, 1.0, m)
    u, i_new = pi_step_batch(err, integ, kp, ki, 0.02, lo, hi, ff)
    for j in range(m):
        assert (u[j], i_new[j]) == pi_step(err[j], integ[j], kp[j], ki[j], 0.02, lo[j], hi[j], ff[j])
    u0, _ = pi_step_batch(err, integ, kp, ki, 0.02, 0.0, 1.0)  # scalars broadcast, ff defaults to 0
    assert np.all((u0 >= 0.0) & (u0 <= 1.0))
    with pytest.raises(ValueError):
        pi_step_batch(np.zeros((2, 2)), 0.0, 1.0, 1.0, 0.1, 0.0, 1.0)


def test_throttle_loop_is_trim_plus_pi_plus_climb_feed_forward():
    data = {"autopilot": {"thr_kp": 0.4, "thr_ki": 0.15, "thr_climb_ff": 1.5},
            "trims": [{"airspeed_mps": 30.0, "throttle": 0.6}, {"airspeed_mps": 20.0, "throttle": 0.4}]}
    loop = ThrottleLoop(data)
    # at v_cmd = 25 the trim table interpolates to 0.5; e = 1 m/s, climb sine 0.02: 0.5 + 0.4 + 0.03 on the first step
    assert loop.update(25.0, 24.0, 0.02, 0.1) == pytest.approx(0.5 + 0.4 * 1.0 + 1.5 * 0.02, abs=1e-15)
    assert loop.i == pytest.approx(0.1)
    assert loop.update(25.0, 24.0, 0.02, 0.1) == pytest.approx(0.93 + 0.15 * 0.1, abs=1e-15)
    assert loop.update(40.0, 10.0, 0.0, 0.1) == 1.0 and loop.i == pytest.approx(0.2)  # saturated: no windup
