"""The leader's air-mass reference (fwformation.sim.airmass) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fwformation.geometry.lie import se3_exp
from fwformation.sim.airmass import air_advance, air_frame, air_twist


def _par(w_mean=0.0, recovery=None, dt=0.01, tau=0.0):
    return np.array([1.0, w_mean, 0.0 if recovery is None else 1.0 / recovery, dt, 13.0, dt / (tau + dt)])


def _fly(par, w, steps, g=None, xi=None):
    """The reference integrated with the air twist for ``steps`` steps of a constant vertical wind ``w``."""
    g = np.eye(4) if g is None else g.copy()
    xi = np.zeros(6) if xi is None else xi
    st, out = np.zeros(5), np.zeros(6)
    for _ in range(steps):
        air_twist(par, st, g, xi, w, out)
        g = g @ se3_exp(par[3] * out)
        air_advance(par, st)
    return g, st


def test_the_twist_is_the_world_vertical_velocity_in_the_reference_axes():
    rng = np.random.default_rng(3)
    g = se3_exp(rng.normal(size=6))
    xi = rng.normal(size=6)
    st, out = np.zeros(5), np.zeros(6)
    air_twist(_par(w_mean=0.4), st, g, xi, 1.9, out)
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
    st, out = np.zeros(5), np.zeros(6)
    g = np.eye(4)
    air_twist(par, st, g, np.zeros(6), 0.0, out)  # starts on the wind it first sees
    for _ in range(int(tau / dt)):
        air_twist(par, st, g, np.zeros(6), 2.0, out)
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
    par = _par()
    par = np.append(par, 1.0)  # tilt on
    st, g_out, xo = np.zeros(7), np.zeros((4, 4)), np.zeros(6)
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
    st, g_out, xo = np.zeros(7), np.zeros((4, 4)), np.zeros(6)
    par = np.append(_par(), 0.0)
    for _ in range(2):
        air_frame(par, st, g, xi, g_out, xo)
        assert np.array_equal(g_out, g) and np.array_equal(xo, xi)
