"""The leader's air-mass reference (fwformation.sim.airmass) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fwformation.geometry.lie import se3_exp
from fwformation.sim.airmass import N_PAR, N_ST, SATURATED_TAU_S, air_advance, air_frame, air_twist, recovery_throttle


def _par(w_mean=0.0, recovery=None, dt=0.01, tau=0.0, tilt=False, spare_power=False):
    """The parameter row (fwformation.sim.airmass): the wind in column 13, the throttle in 14 of a made-up extras row."""
    return np.array([1.0, w_mean, 0.0 if recovery is None else 1.0 / recovery, dt, 13.0, dt / (tau + dt),
                     1.0 if tilt else 0.0, 1.0 if spare_power else 0.0, 14.0, dt / (SATURATED_TAU_S + dt)])


def _fly(par, w, steps, g=None, xi=None, thr=0.5, st=None):
    """The reference integrated with the air twist for ``steps`` steps of a constant vertical wind ``w`` and the
    root's throttle ``thr``."""
    g = np.eye(4) if g is None else g.copy()
    xi = np.zeros(6) if xi is None else xi
    st = np.zeros(N_ST) if st is None else st
    out = np.zeros(6)
    for _ in range(steps):
        air_twist(par, st, g, xi, w, thr, out)
        g = g @ se3_exp(par[3] * out)
        air_advance(par, st)
    return g, st


def test_the_twist_is_the_world_vertical_velocity_in_the_reference_axes():
    rng = np.random.default_rng(3)
    g = se3_exp(rng.normal(size=6))
    xi = rng.normal(size=6)
    st, out = np.zeros(N_ST), np.zeros(6)
    air_twist(_par(w_mean=0.4), st, g, xi, 1.9, 0.5, out)
    u = 1.9 - 0.4
    assert st[1] == pytest.approx(u)
    np.testing.assert_allclose(out[:3], xi[:3], rtol=0, atol=0)  # the rotation is the reference's
    np.testing.assert_allclose(g[:3, :3] @ (out[3:] - xi[3:]), [0.0, 0.0, u], atol=1e-12)


def test_a_steady_gust_moves_the_reference_by_its_integral():
    par = _par(w_mean=0.5, dt=0.01)
    g, st = _fly(par, 2.5, 500)  # 5 s of a 2 m/s downdraft over the steady 0.5
    assert g[2, 3] == pytest.approx(2.0 * 5.0, rel=1e-9)  # down by 10 m, NED
    assert st[0] == pytest.approx(10.0, rel=1e-9)
    assert st[2] == pytest.approx(10.0, rel=1e-9)
    np.testing.assert_allclose(g[:3, :3], np.eye(3), atol=1e-12)


def test_the_steady_vertical_wind_alone_moves_nothing():
    g, st = _fly(_par(w_mean=-1.2, recovery=30.0, tau=3.0), -1.2, 300)
    assert g[2, 3] == 0.0 and st[0] == 0.0


def test_recovery_is_first_order_towards_the_scenario_path():
    T, dt, w = 20.0, 0.01, 1.5
    g, st = _fly(_par(recovery=T, dt=dt), w, 4000)  # 40 s
    # d' = w - d / T (forward Euler): d_k = w T (1 - (1 - dt/T)^k)
    want = w * T * (1.0 - (1.0 - dt / T) ** 4000)
    assert st[0] == pytest.approx(want, rel=1e-9)
    assert want == pytest.approx(w * T * (1.0 - math.exp(-2.0)), rel=2e-3)
    assert g[2, 3] == pytest.approx(want, rel=1e-9)


def test_the_low_pass_lags_a_step_of_wind_by_its_time_constant():
    tau, dt = 3.0, 0.01
    par = _par(tau=tau, dt=dt)
    st, out = np.zeros(N_ST), np.zeros(6)
    g = np.eye(4)
    air_twist(par, st, g, np.zeros(6), 0.0, 0.5, out)  # starts on the wind it first sees
    for _ in range(int(tau / dt)):
        air_twist(par, st, g, np.zeros(6), 2.0, 0.5, out)
    # a first-order lag reaches 1 - 1/e of a step after one time constant
    assert st[3] == pytest.approx(2.0 * (1.0 - math.exp(-1.0)), rel=5e-3)
    assert out[5] == pytest.approx(st[3], rel=1e-12)


def test_a_turning_climbing_reference_keeps_its_own_motion_and_gains_the_air():
    """With a twist of its own the reference ends where its twist takes it, shifted by the air's integral."""
    xi = np.array([0.0, 0.01, 0.05, 25.0, 0.0, 0.0])
    g_nominal, _ = _fly(_par(), 0.0, 1000, xi=xi)
    g_air, st = _fly(_par(), 1.0, 1000, xi=xi)
    # the vertical velocity is added in the world frame: exact for the translation along the world z
    np.testing.assert_allclose(g_air[:3, :3], g_nominal[:3, :3], atol=1e-12)
    np.testing.assert_allclose(g_air[:3, 3] - g_nominal[:3, 3], [0.0, 0.0, 10.0], atol=0.05)
    assert st[0] == pytest.approx(10.0)


def test_the_tilted_frame_points_along_the_velocity_it_rides_at():
    rng = np.random.default_rng(7)
    g = se3_exp(rng.normal(size=6))
    xi = np.array([0.01, -0.02, 0.05, 24.0, 0.3, 1.7])  # riding: a vertical part in the body axes
    par = _par(tilt=True)
    st, g_out, xo = np.zeros(N_ST), np.zeros((4, 4)), np.zeros(6)
    air_frame(par, st, g, xi, g_out, xo)
    th = -math.atan2(1.7, 24.0)
    Ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    np.testing.assert_allclose(g_out[:3, :3], g[:3, :3] @ Ry, atol=1e-14)
    np.testing.assert_allclose(g_out[:3, 3], g[:3, 3], atol=0)
    # the same world velocity, now along the frame's x (and its y part kept)
    np.testing.assert_allclose(g_out[:3, :3] @ xo[3:], g[:3, :3] @ xi[3:], atol=1e-12)
    np.testing.assert_allclose(xo[3:], [math.hypot(24.0, 1.7), 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(g_out[:3, :3] @ xo[:3], g[:3, :3] @ xi[:3], atol=1e-12)  # the first step: no tilt rate
    # the next step's tilt rate is the finite difference, added about the frame's y
    xi2 = xi.copy()
    xi2[5] = 2.2
    air_frame(par, st, g, xi2, g_out, xo)
    th2 = -math.atan2(2.2, 24.0)
    Ry2 = np.array([[math.cos(th2), 0, math.sin(th2)], [0, 1, 0], [-math.sin(th2), 0, math.cos(th2)]])
    np.testing.assert_allclose(xo[:3], Ry2.T @ xi2[:3] + [0.0, (th2 - th) / par[3], 0.0], atol=1e-12)


def test_without_the_tilt_the_frame_is_the_reference():
    g = se3_exp(np.array([0.1, -0.2, 0.3, 5.0, 6.0, -7.0]))
    xi = np.array([0.01, -0.02, 0.05, 24.0, 0.3, 1.7])
    st, g_out, xo = np.zeros(N_ST), np.zeros((4, 4)), np.zeros(6)
    par = _par()
    for _ in range(2):
        air_frame(par, st, g, xi, g_out, xo)
        assert np.array_equal(g_out, g) and np.array_equal(xo, xi)


# ------------------------------------------------------------------ the recovery with spare power only
def _recovered(d0, thr, steps, T=20.0, dt=0.01, spare_power=True):
    """The offset after ``steps`` steps from ``d0`` in still air with the root's throttle held at ``thr``."""
    st = np.zeros(N_ST)
    st[0] = d0
    _fly(_par(recovery=T, dt=dt, spare_power=spare_power), 0.0, steps, thr=thr, st=st)
    return st


def _gated_recurrence(d0, stop, steps, T=20.0, dt=0.01):
    """The same by hand: the saturation s_k = 1 - (1 - a)^(k+1) (a = dt / (1 s + dt), filtered before it is used),
    the recovery d_k / T scaled by 1 - s_k while the throttle is at the stop it would push against."""
    a = dt / (SATURATED_TAU_S + dt)
    d, s = d0, 0.0
    for _ in range(steps):
        s += a * (1.0 - s)
        d += dt * (-(d / T) * ((1.0 - s) if stop else 1.0))
    return d


@pytest.mark.parametrize("d0, thr, paused", [
    (10.0, 1.0, True),    # below the path at full throttle: climbing back is what it has no power for
    (10.0, 0.0, False),   # below the path at idle: the climb back costs nothing it needs
    (-10.0, 0.0, True),   # above the path at idle: the descent back is what it cannot make
    (-10.0, 1.0, False),
    (10.0, 0.5, False),   # off the stops: the recovery as always
])
def test_the_recovery_pauses_at_the_throttle_stop_it_would_push_against(d0, thr, paused):
    steps = 1000  # 10 s, half the recovery time
    st = _recovered(d0, thr, steps)
    assert st[0] == pytest.approx(_gated_recurrence(d0, paused, steps), rel=1e-12)
    free = d0 * (1.0 - 0.01 / 20.0) ** steps  # the recovery that never pauses (first order, forward Euler)
    if paused:
        assert abs(st[0]) > 0.93 * abs(d0) > abs(free)  # it waited (but for the saturation filter's first second)
    else:
        assert st[0] == pytest.approx(free, rel=1e-12)


def test_always_ignores_the_throttle():
    a = _recovered(10.0, 1.0, 700, spare_power=False)
    b = _recovered(10.0, 0.5, 700, spare_power=False)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("mode, throttles, want", [
    (0.0, [1.0, 0.3, 0.0], 0.5),    # always: no pause, whatever the throttles
    (1.0, [0.7, 1.0, 0.0], 0.7),    # spare power: the root's own (row 0 here)
    (2.0, [0.7, 0.4, 0.99], 1.0),   # the formation's: one aircraft at full pauses the climb back
    (2.0, [0.7, 0.01, 0.5], 0.0),   # one at idle pauses the descent back
    (2.0, [0.7, 0.01, 0.99], 1.0),  # both: full first (the climb back is the costly one)
    (2.0, [0.7, 0.5, 0.9], 0.5),    # nobody at a stop
])
def test_the_throttle_the_pause_reads(mode, throttles, want):
    par = _par(spare_power=True)
    par[7] = mode
    ex = np.zeros((len(throttles), 16))
    ex[:, 14] = throttles  # the throttle column of _par
    assert recovery_throttle(par, ex, 0) == want
