"""Tests for fwformation.formation.control (paper Theorem 3, eqs. 43-50) and saturation.

References: scipy's logm/expm and plain matrix conjugation for the standard
velocity of eq. (43), lie.so3_log / lie.adjoint for eqs. (46)-(49) and
Lemma 2, hand-worked angles, central differences of ``g_C(t) = g_L(t) g_bar(t)``
for the P-RTI feed-forward, and a closed-loop simulation on SE(3).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm, logm

from fwformation.formation import control as ct
from fwformation.formation import feasibility as fz
from fwformation.geometry import lie
from helpers import twist_matrix  # noqa: E402  (built by hand, independent of fwformation.geometry.lie)

FAST = settings(max_examples=100, deadline=None)
seeds = st.integers(0, 2**32 - 1)
lam_st = st.tuples(st.floats(-40.0, 40.0), st.floats(-40.0, 40.0), st.floats(-40.0, 40.0)).map(np.array)
E1, E2, E3 = np.eye(3)


def vee4(X):
    return np.array([X[2, 1], X[0, 2], X[1, 0], X[0, 3], X[1, 3], X[2, 3]])


def rand_pose(rng, max_angle=1.0, scale=30.0):
    w = rng.normal(size=3)
    w *= rng.uniform(0, max_angle) / np.linalg.norm(w)
    return expm(twist_matrix(np.r_[w, rng.normal(size=3) * scale]))


def in_so3(R):
    return np.allclose(R.T @ R, np.eye(3), atol=1e-14) and abs(np.linalg.det(R) - 1.0) < 1e-14


# ------------------------------------------------------------ eqs. (46)-(49)
@FAST
@given(lam_st)
def test_rotation_z_and_y_are_rotations_onto_n_and_m(L):
    n = np.array([L[0], L[1], 0.0])
    m = np.array([L[0], 0.0, L[2]])
    assume(np.linalg.norm(n) > 1e-6 and np.linalg.norm(m) > 1e-6)
    Rz, Ry = ct.rotation_z(L), ct.rotation_y(L)
    assert in_so3(Rz) and in_so3(Ry)
    np.testing.assert_allclose(Rz @ E1, n / np.linalg.norm(n), atol=1e-14)
    np.testing.assert_allclose(Ry @ E1, m / np.linalg.norm(m), atol=1e-14)
    # about body z and body y respectively
    np.testing.assert_allclose(Rz @ E3, E3, atol=0)
    np.testing.assert_allclose(Ry @ E2, E2, atol=0)
    # eq. (46) as printed: [n/|n|, n_perp/|n_perp|, e3] with n_perp = e3 x n
    n_perp = np.cross(E3, n)
    np.testing.assert_allclose(Rz, np.column_stack([n, n_perp, E3 * np.linalg.norm(n)]) / np.linalg.norm(n),
                               atol=1e-14)
    # the proper R_y: [m/|m|, e2, (m/|m|) x e2]
    mh = m / np.linalg.norm(m)
    np.testing.assert_allclose(Ry, np.column_stack([mh, E2, np.cross(mh, E2)]), atol=1e-14)


@FAST
@given(lam_st)
def test_paper_rotation_y_is_a_reflection(L):
    assume(abs(L[0]) + abs(L[2]) > 1e-6)
    P = ct.paper_rotation_y(L)
    np.testing.assert_allclose(P.T @ P, np.eye(3), atol=1e-14)  # orthogonal ...
    assert np.linalg.det(P) == pytest.approx(-1.0, abs=1e-14)  # ... but det -1 (eq. 48 defect)
    m = np.array([L[0], 0.0, L[2]])
    m_perp = np.cross(E2, m)
    np.testing.assert_allclose(P, np.column_stack([m, E2 * np.linalg.norm(m), m_perp]) / np.linalg.norm(m),
                               atol=1e-14)
    # it differs from the proper rotation exactly in the sign of the third column
    np.testing.assert_allclose(P[:, 2], -ct.rotation_y(L)[:, 2], atol=1e-14)


@FAST
@given(lam_st)
def test_additional_angular_velocity_is_sum_of_logs(L):
    # off the branch cut (rotation by exactly pi has two logarithms)
    assume(abs(np.arctan2(L[1], L[0])) < np.pi - 1e-6 and abs(np.arctan2(-L[2], L[0])) < np.pi - 1e-6)
    w = ct.additional_angular_velocity(L)
    expected = lie.so3_log(ct.rotation_y(L)) + lie.so3_log(ct.rotation_z(L))
    np.testing.assert_allclose(w, expected, atol=1e-12)
    assert w[0] == 0.0


def test_additional_angular_velocity_by_hand():
    # Lambda = (3, 3, 0): n is 45 deg to the right (towards body y): yaw +pi/4, no pitch
    np.testing.assert_allclose(ct.additional_angular_velocity([3.0, 3.0, 0.0]), [0, 0, np.pi / 4], atol=1e-15)
    # Lambda = (1, 0, -1): m points up (body -z) at 45 deg: pitch up, +pi/4 about y
    np.testing.assert_allclose(ct.additional_angular_velocity([1.0, 0.0, -1.0]), [0, np.pi / 4, 0], atol=1e-15)
    np.testing.assert_allclose(lie.so3_exp([0, np.pi / 4, 0]) @ E1, [1 / np.sqrt(2), 0, -1 / np.sqrt(2)],
                               atol=1e-15)
    # along e1 already: no correction
    np.testing.assert_array_equal(ct.additional_angular_velocity([20.0, 0.0, 0.0]), 0.0)
    # zero n or m: identity rotation, documented
    np.testing.assert_array_equal(ct.additional_angular_velocity([0.0, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(ct.rotation_z([0.0, 0.0, 5.0]), np.eye(3), atol=0)
    np.testing.assert_allclose(ct.rotation_y([0.0, 5.0, 0.0]), np.eye(3), atol=0)


# ------------------------------------------------------------- Theorem 3
def reference_standard_velocity(g_L, xi_L, g_F, g_bar, k_p):
    """Eq. (43) with scipy's logm and explicit conjugation g^-1 xi^ g."""
    g_LF = np.linalg.inv(g_L) @ g_F
    X = np.real(logm(np.linalg.inv(g_bar) @ g_LF))
    ad = np.linalg.inv(g_LF) @ twist_matrix(xi_L) @ g_LF
    return vee4(-k_p * X + ad)


@FAST
@given(seeds, st.floats(0.1, 3.0), st.floats(0.0, 3.0))
def test_rti_control_structure(seed, k_p, k_a):
    rng = np.random.default_rng(seed)
    g_L, g_bar = rand_pose(rng), rand_pose(rng, scale=40.0)
    g_F = g_L @ g_bar @ rand_pose(rng, max_angle=1.5, scale=10.0)
    xi_L = np.r_[rng.normal(size=3) * 0.2, rng.uniform(10, 30), 0.0, 0.0]
    Xi = reference_standard_velocity(g_L, xi_L, g_F, g_bar, k_p)
    np.testing.assert_allclose(ct.standard_velocity(g_L, xi_L, g_F, g_bar, k_p), Xi, atol=1e-8)
    out = ct.rti_control(g_L, xi_L, g_F, g_bar, k_p, k_a)
    assert out.shape == (6,)
    # eq. (44): nonholonomic, forward speed Lambda_x
    assert out[4] == 0.0 and out[5] == 0.0
    assert out[3] == pytest.approx(Xi[3], abs=1e-8)
    # eq. (50): omega_F = Omega + k_a (log R_y + log R_z)
    L = Xi[3:]
    assume(abs(np.arctan2(L[1], L[0])) < np.pi - 1e-4 and abs(np.arctan2(-L[2], L[0])) < np.pi - 1e-4)
    Omega_AD = lie.so3_log(ct.rotation_y(L)) + lie.so3_log(ct.rotation_z(L))
    np.testing.assert_allclose(out[:3], Xi[:3] + k_a * Omega_AD, atol=1e-7)


@FAST
@given(
    st.tuples(*(st.floats(-0.3, 0.3),) * 3).map(np.array),
    st.floats(10.0, 30.0),
    st.tuples(*(st.floats(-50.0, 50.0),) * 3).map(np.array),
    st.floats(-np.pi, np.pi),
    seeds,
)
def test_rti_control_at_equilibrium_is_lemma_maintain_twist(omega, v, p, phi, seed):
    vL = np.array([v, 0.0, 0.0])
    assume(np.linalg.norm(np.cross(omega, p) + vL) > 1e-2)
    R_bar, _ = fz.feasible_attitude(omega, vL, p, phi)
    g_bar = lie.se3_from_rp(R_bar, p)
    g_L = rand_pose(np.random.default_rng(seed), max_angle=3.0, scale=1000.0)
    xi_L = np.r_[omega, vL]
    xi_F = ct.rti_control(g_L, xi_L, g_L @ g_bar, g_bar, 1.5, 2.0)
    expected = lie.adjoint(lie.se3_inv(g_bar)) @ xi_L  # Lemma (xi_F = Ad_{g_bar^-1} xi_L)
    np.testing.assert_allclose(expected[4:], 0.0, atol=1e-10)
    np.testing.assert_allclose(xi_F, expected, rtol=0, atol=1e-9)


def test_rti_control_closed_loop_converges():
    omega, v, p = np.array([0.0, 0.02, 0.1]), 20.0, np.array([-20.0, -20.0, 0.0])
    vL = np.array([v, 0.0, 0.0])
    xi_L = np.r_[omega, vL]
    R_bar, _ = fz.feasible_attitude(omega, vL, p)
    g_bar = lie.se3_from_rp(R_bar, p)
    g_L = lie.se3_from_rp(np.eye(3), [0.0, 0.0, -300.0])
    # perturbed start: 5 m off the slot and 10 deg off its attitude
    axis = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)
    pert = lie.se3_from_rp(lie.so3_exp(np.radians(10.0) * axis), [3.0, 0.0, 4.0])
    g_F = g_L @ g_bar @ pert
    dt, steps = 0.01, 6000
    step_L = lie.se3_exp(dt * xi_L)
    err = np.empty(steps + 1)
    rot_err = np.empty(steps + 1)
    err[0] = np.linalg.norm(g_F[:3, 3] - (g_L @ g_bar)[:3, 3])
    assert err[0] == pytest.approx(5.0, rel=1e-12)
    for k in range(steps):
        xi_F = ct.rti_control(g_L, xi_L, g_F, g_bar, 1.0, 1.0)
        assert xi_F[4] == 0.0 and xi_F[5] == 0.0
        g_L = g_L @ step_L
        g_F = g_F @ lie.se3_exp(dt * xi_F)
        g_C = g_L @ g_bar
        err[k + 1] = np.linalg.norm(g_F[:3, 3] - g_C[:3, 3])
        rot_err[k + 1] = np.linalg.norm(lie.so3_log(g_C[:3, :3].T @ g_F[:3, :3]))
    assert err[-1] < 1e-3
    assert rot_err[-1] < 1e-4
    assert err[4000] < err[1000] < err[0]  # 40 s vs 10 s vs start
    assert np.max(err[3000:]) < 0.1 * np.max(err[:1000])


def test_rti_control_batched_equals_elementwise():
    rng = np.random.default_rng(12)
    shape = (3, 4)
    g_L = np.stack([rand_pose(rng) for _ in range(12)]).reshape(shape + (4, 4))
    g_bar = np.stack([rand_pose(rng) for _ in range(12)]).reshape(shape + (4, 4))
    g_F = np.stack([rand_pose(rng) for _ in range(12)]).reshape(shape + (4, 4))
    xi_L = rng.normal(size=shape + (6,))
    xi_bar = rng.normal(size=shape + (6,)) * 0.1
    k_p = rng.uniform(0.5, 2, size=shape)
    k_a = rng.uniform(0.5, 2, size=shape)
    out = ct.rti_control(g_L, xi_L, g_F, g_bar, k_p, k_a)
    out_ff = ct.rti_control(g_L, xi_L, g_F, g_bar, k_p, k_a, xi_bar=xi_bar)
    assert out.shape == shape + (6,)
    for i in range(3):
        for j in range(4):
            args = (g_L[i, j], xi_L[i, j], g_F[i, j], g_bar[i, j], k_p[i, j], k_a[i, j])
            np.testing.assert_allclose(out[i, j], ct.rti_control(*args), atol=1e-13)
            np.testing.assert_allclose(out_ff[i, j], ct.rti_control(*args, xi_bar=xi_bar[i, j]), atol=1e-13)
    # scalar gains broadcast over the batch
    np.testing.assert_allclose(ct.rti_control(g_L, xi_L, g_F, g_bar, 1.0, 1.0),
                               ct.rti_control(g_L, xi_L, g_F, g_bar, np.ones(shape), np.ones(shape)), atol=0)


def test_prti_feedforward_matches_derivative_of_virtual_leader():
    """With xi_bar, eq. (43) makes g_CF = g_C^-1 g_F obey g_CF^-1 dg_CF/dt = -k_p log(g_CF) exactly.

    P-RTI slot: the parent's twist varies, R_bar(t) follows Theorem 1, and the
    virtual leader g_C(t) = g_L(t) g_bar(t) is integrated and differentiated
    numerically. At g_F = g_C the command is the true twist of g_C; off the slot
    the closed loop in exponential coordinates is X_dot = -k_p X (Bullo's log
    feedback, B_X X = X), which needs the feed-forward carried by Ad_{g_CF^-1}.
    """
    omega0, vL = np.array([0.0, 0.02, 0.1]), np.array([20.0, 0.0, 0.0])
    p = np.array([40.0, -10.0, 5.0])
    k_p = 0.8

    def omega_L(t):
        return omega0 * np.array([1.0, np.cos(0.5 * t), np.cos(t)])

    def g_bar(t):
        return lie.se3_from_rp(fz.feasible_attitude(omega_L(t), vL, p, 0.1)[0], p)

    def g_L(t, n=400):
        # integrate g_dot = g xi^ with the midpoint rule, fine enough for the check below
        g = np.eye(4)
        dt = t / n
        for k in range(n):
            g = g @ expm(dt * twist_matrix(np.r_[omega_L((k + 0.5) * dt), vL]))
        return g

    t, h = 2.0, 1e-3
    gC = [g_L(t + s) @ g_bar(t + s) for s in (-h, 0.0, h)]
    xi_C_num = vee4(np.linalg.inv(gC[1]) @ (gC[2] - gC[0]) / (2 * h))
    gb = g_bar(t)
    xi_bar = vee4(np.linalg.inv(gb) @ (g_bar(t + 1e-6) - g_bar(t - 1e-6)) / 2e-6)
    assert np.abs(xi_bar[:3]).max() > 1e-2 and np.abs(xi_bar[3:]).max() < 1e-9  # P-RTI: R_bar moves
    xi_L = np.r_[omega_L(t), vL]
    gLt = gC[1] @ np.linalg.inv(gb)

    # on the slot: the command is the virtual leader's twist
    with_ff = ct.standard_velocity(gLt, xi_L, gC[1], gb, k_p, xi_bar=xi_bar)
    without = ct.standard_velocity(gLt, xi_L, gC[1], gb, k_p)
    np.testing.assert_allclose(with_ff, xi_C_num, atol=2e-5)
    assert np.abs(without - xi_C_num).max() > 1e-2

    # off the slot (8 m, 20 deg): the error dynamics are exactly X_dot = -k_p X
    pert = expm(twist_matrix(np.r_[np.radians(20.0) * np.array([0.6, -0.8, 0.0]), 4.0, -6.0, 4.0]))
    g_F0 = gC[1] @ pert
    X0 = vee4(np.real(logm(pert)))
    for xb, should_match in ((xi_bar, True), (None, False)):
        xi_F = ct.standard_velocity(gLt, xi_L, g_F0, gb, k_p, xi_bar=xb)
        g_F = [g_F0 @ expm(s * twist_matrix(xi_F)) for s in (-h, 0.0, h)]
        g_CF = [np.linalg.inv(c) @ f for c, f in zip(gC, g_F)]
        xi_CF = vee4(np.linalg.inv(g_CF[1]) @ (g_CF[2] - g_CF[0]) / (2 * h))
        if should_match:
            np.testing.assert_allclose(xi_CF, -k_p * X0, atol=5e-5)
        else:
            assert np.abs(xi_CF + k_p * X0).max() > 1e-2


# ---------------------------------------------------------------- saturate
def test_saturate_clips_and_flags():
    lim = ct.Limits(alpha_radps=0.5, v_min_mps=12.0, v_max_mps=30.0)
    xi = np.array([
        [0.3, -0.4, 1.2, 20.0, 1.0, -2.0],  # |omega| = 1.3 > 0.5
        [0.1, 0.2, 0.2, 20.0, 0.0, 0.0],  # nothing active
        [0.0, 0.0, 0.1, 5.0, 0.0, 0.0],  # too slow
        [0.0, 0.0, 0.1, 45.0, 0.0, 0.0],  # too fast
        [0.0, 0.0, 0.0, -3.0, 0.0, 0.0],  # backwards
    ])
    out, active = ct.saturate(xi, lim)
    assert out.shape == xi.shape and active.shape == (5,)
    np.testing.assert_array_equal(active, [True, False, True, True, True])
    np.testing.assert_allclose(out[0, :3], np.array([0.3, -0.4, 1.2]) * 0.5 / 1.3, atol=1e-15)
    np.testing.assert_array_equal(out[1], xi[1])
    np.testing.assert_allclose(out[:, 3], [20.0, 20.0, 12.0, 30.0, 12.0])
    np.testing.assert_array_equal(out[:, 4:], 0.0)
    # tuple limits give the same answer
    out2, active2 = ct.saturate(xi, (0.5, 12.0, 30.0))
    np.testing.assert_array_equal(out2, out)
    np.testing.assert_array_equal(active2, active)


@FAST
@given(st.tuples(*(st.floats(-5.0, 5.0),) * 6).map(np.array), st.floats(0.05, 2.0),
       st.floats(5.0, 15.0), st.floats(20.0, 40.0))
def test_saturate_keeps_direction(xi, alpha, vmin, vmax):
    out, active = ct.saturate(xi, ct.Limits(alpha, vmin, vmax))
    w, wo = xi[:3], out[:3]
    wn = np.linalg.norm(w)
    assert np.linalg.norm(wo) <= alpha * (1 + 1e-12)
    if wn > alpha:
        assert np.linalg.norm(wo) == pytest.approx(alpha, rel=1e-12)
        np.testing.assert_allclose(np.cross(w, wo), 0.0, atol=1e-12)
        assert w @ wo > 0
        assert active
    else:
        np.testing.assert_array_equal(wo, w)
    assert vmin <= out[3] <= vmax
    if vmin <= xi[3] <= vmax:
        assert out[3] == xi[3]
    else:
        assert active
    assert bool(active) == bool(wn > alpha or not (vmin <= xi[3] <= vmax))
    np.testing.assert_array_equal(out[4:], 0.0)


def test_saturate_at_the_angular_bound():
    alpha = 0.4
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    for factor, flagged in ((1.0, False), (1.0 - 1e-9, False), (1.0 + 1e-9, True), (1.005, True), (1.5, True)):
        xi = np.r_[axis * alpha * factor, 20.0, 0.0, 0.0]
        out, active = ct.saturate(xi, (alpha, 10.0, 30.0))
        assert bool(active) is flagged, factor
        assert np.linalg.norm(out[:3]) == pytest.approx(alpha * min(factor, 1.0), rel=1e-13)
        np.testing.assert_allclose(out[:3] / np.linalg.norm(out[:3]), axis, atol=1e-15)
    # v_x exactly on a bound is not active
    _, active = ct.saturate(np.array([0, 0, 0, 30.0, 0, 0]), (alpha, 10.0, 30.0))
    assert not active


def test_saturate_per_element_limits():
    xi = np.array([[0, 0, 1.0, 25.0, 0, 0], [0, 0, 1.0, 25.0, 0, 0]])
    out, active = ct.saturate(xi, (np.array([2.0, 0.5]), np.array([10.0, 10.0]), np.array([30.0, 20.0])))
    np.testing.assert_allclose(out[:, 2], [1.0, 0.5])
    np.testing.assert_allclose(out[:, 3], [25.0, 20.0])
    np.testing.assert_array_equal(active, [False, True])


def test_control_shape_errors():
    with pytest.raises(ValueError, match=r"\(5,\)"):
        ct.saturate(np.zeros(5), (1.0, 10.0, 20.0))
    with pytest.raises(ValueError, match=r"\(2,\)"):
        ct.additional_angular_velocity(np.zeros(2))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        ct.rti_control(np.eye(3), np.zeros(6), np.eye(4), np.eye(4), 1.0, 1.0)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        ct.rti_control(np.eye(4), np.zeros(3), np.eye(4), np.eye(4), 1.0, 1.0)


def test_theorem3_alone_commands_backwards_flight_the_saturation_does_not():
    """Theorem 3 gives no positive airspeed: a follower 60 m ahead of its slot behind a straight, level leader at
    20 m/s (R_bar = I, g_CF a pure translation by 60 m along x) is commanded v_x = 20 - k_p 60 = -10 m/s in closed
    form; the input saturation (Theorem 2's limits) is what keeps the command flyable."""
    xi_L = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0])
    g_bar = lie.se3_from_rp(np.eye(3), np.array([-10.0, 10.0, 0.0]))
    g_F = g_bar @ lie.se3_exp(np.array([0.0, 0.0, 0.0, 60.0, 0.0, 0.0]))
    u = ct.rti_control(np.eye(4), xi_L, g_F, g_bar, 0.5, 0.3)
    assert u[3] == pytest.approx(20.0 - 0.5 * 60.0, abs=1e-9)
    sat, active = ct.saturate(u, (0.6, 10.0, 35.0))
    assert bool(active) and sat[3] == pytest.approx(10.0) and np.linalg.norm(sat[:3]) <= 0.6 + 1e-12
