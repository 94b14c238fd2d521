"""Tests for fwformation.formation.feasibility (paper Lemma 2, Theorem 1, Corollary 1, Theorem 2).

The slot is checked through quantities the module does not compute the same
way: ``Ad_{g_bar^-1} xi_L`` from ``lie.adjoint`` (the conjugation the paper
starts from, the virtual-leader velocity), ``np.cross`` for ``tau``, finite differences for the
P-RTI rotation rate, and hand-worked numbers for the special cases.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fwformation.formation import feasibility as fz
from fwformation.geometry import frames
from fwformation.geometry import lie

FAST = settings(max_examples=150, deadline=None)

omega_st = st.tuples(*(st.floats(-0.5, 0.5),) * 3).map(np.array)
pbar_st = st.tuples(*(st.floats(-50.0, 50.0),) * 3).map(np.array)
speed_st = st.floats(10.0, 30.0)
roll_st = st.floats(-np.pi, np.pi)


def tau_of(omega, v, p):
    return np.cross(omega, p) + v


def ad_inv_twist(R_bar, p_bar, omega, v):
    """Ad_{g_bar^-1} xi_L via lie.adjoint (independent of the module's formula)."""
    g_bar = lie.se3_from_rp(R_bar, p_bar)
    return lie.adjoint(lie.se3_inv(g_bar)) @ np.concatenate([omega, v])


# ------------------------------------------------------- Lemma 2 / Theorem 1
@FAST
@given(omega_st, speed_st, pbar_st, roll_st)
def test_feasible_attitude_satisfies_lemma2_and_flies_forward(omega, v, p, phi_bar):
    vL = np.array([v, 0.0, 0.0])
    tau = tau_of(omega, vL, p)
    assume(np.linalg.norm(tau) > 1e-3)
    R_bar, (phi, theta, psi) = fz.feasible_attitude(omega, vL, p, phi_bar)
    # a proper rotation built from the returned angles, with the requested free roll
    np.testing.assert_allclose(R_bar.T @ R_bar, np.eye(3), atol=1e-14)
    assert np.linalg.det(R_bar) == pytest.approx(1.0, abs=1e-13)
    assert phi == pytest.approx(phi_bar, abs=0)
    # (R_bar is built from the direction cosines of tau, the angles are their atan2: to rounding)
    np.testing.assert_allclose(R_bar, frames.euler_to_R(phi, theta, psi), rtol=0, atol=1e-15)
    # Lemma 2: the residual vanishes
    np.testing.assert_allclose(fz.nonholonomic_residual(omega, vL, p, R_bar), 0.0,
                               atol=1e-12 * (1 + np.linalg.norm(tau)))
    # positive airspeed: R_bar^T tau = (|tau|, 0, 0)
    body = R_bar.T @ tau
    assert body[0] == pytest.approx(np.linalg.norm(tau), rel=1e-12)
    assert body[0] > 0
    np.testing.assert_allclose(R_bar[:, 0], tau / np.linalg.norm(tau), atol=1e-12)
    # the follower's required twist from the adjoint has v_y = v_z = 0
    xi_F = ad_inv_twist(R_bar, p, omega, vL)
    np.testing.assert_allclose(xi_F[4:], 0.0, atol=1e-11 * (1 + np.linalg.norm(tau)))
    assert xi_F[3] == pytest.approx(np.linalg.norm(tau), rel=1e-12)
    assert fz.required_airspeed(omega, vL, p) == pytest.approx(np.linalg.norm(tau), rel=1e-14)
    # and slot_twist (no P-RTI term) is that same twist
    np.testing.assert_allclose(fz.slot_twist(omega, vL, R_bar, p), xi_F, atol=1e-11)


@FAST
@given(st.tuples(*(st.floats(-40.0, 40.0),) * 3).map(np.array), roll_st, st.booleans())
def test_theorem1_kernel_closed_form(tau, phi_bar, paper):
    """The one implementation of Theorem 1 (the scalar kernel both the numpy API and the compiled
    controller call), judged by its defining properties: a proper rotation whose body x-axis is
    ``tau / |tau|`` (so ``R_bar^T tau = (|tau|, 0, 0)``, Lemma 2), whose roll about that axis is the
    free ``phi_bar`` (``R_bar = R_bar(0) R_x(phi_bar)``, the wing of ``R_bar(0)`` level in the parent's
    frame), with the positive-airspeed branch unless ``paper`` (eqs. (27)-(28): ``cos psi >= 0``)."""
    from fwformation.formation.laws import feasible_attitude as kernel
    n = np.linalg.norm(tau)
    assume(n > 1e-3 and (not paper or abs(tau[0]) > 1e-3))
    R9, ct, st_, cp, sp = kernel(*tau, np.cos(phi_bar), np.sin(phi_bar), paper)
    R = np.array(R9).reshape(3, 3)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
    x_axis = tau / n if not paper or tau[0] > 0 else -tau / n  # the printed form flies backwards when tau_x < 0
    np.testing.assert_allclose(R[:, 0], x_axis, atol=1e-13)
    np.testing.assert_allclose(R.T @ tau, [np.sign(x_axis @ tau) * n, 0, 0], atol=1e-12 * n)
    R0 = np.array(kernel(*tau, 1.0, 0.0, paper)[0]).reshape(3, 3)
    assert R0[2, 1] == pytest.approx(0.0, abs=1e-15)  # zero roll: the body y-axis horizontal
    c, s_ = np.cos(phi_bar), np.sin(phi_bar)
    np.testing.assert_allclose(R, R0 @ np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]]), atol=1e-14)
    # the returned cosines and sines are those of the Euler angles R_bar is made of
    assert ct ** 2 + st_ ** 2 == pytest.approx(1.0, abs=1e-15) and cp ** 2 + sp ** 2 == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(R, frames.euler_to_R(phi_bar, np.arctan2(st_, ct), np.arctan2(sp, cp)), atol=1e-14)
    if paper:
        assert cp >= 0.0


def test_compiled_controller_slot_attitude_is_theorem1():
    """The compiled controller's ``R_bar`` of each one-parent follower, against Theorem 1 from the
    parent's twist in closed form (``tau = omega_P x p_bar + v_P`` by ``np.cross``): the body x-axis
    along ``tau``, the roll the configured one; not against the numpy controller."""
    from fwformation.config.scenario import bundled_dir, load_scenario
    from fwformation.formation.ideal import initial_configurations
    from fwformation.formation.kernels import FastFormationController
    scn = load_scenario(bundled_dir("scenarios") / "paper_5_helix.yaml")
    rng = np.random.default_rng(5)
    g = initial_configurations(scn) @ lie.se3_exp(rng.normal(scale=[0.1, 0.1, 0.1, 3, 3, 3], size=(scn.dag.n, 6)))
    xi = rng.normal(scale=[0.05] * 3 + [2, 0.5, 0.5], size=(scn.dag.n, 6)) + [0, 0, 0, 20, 0, 0]
    out = FastFormationController(scn).step(scn.reference.g0, scn.reference.twist(0.0), g, xi)
    checked = 0
    for k, (par, a) in enumerate(zip(scn.dag.parents, scn.agents)):
        if len(par) != 1 or a.attitude == "identity":
            continue
        tau = tau_of(xi[par[0], :3], xi[par[0], 3:], np.asarray(a.offset_m, dtype=float))
        Rb = out.R_bar[k]
        np.testing.assert_allclose(Rb[:, 0], tau / np.linalg.norm(tau), atol=1e-13)
        R0 = frames.euler_to_R(0.0, np.arctan2(-tau[2], np.hypot(tau[0], tau[1])), np.arctan2(tau[1], tau[0]))
        np.testing.assert_allclose(Rb, R0 @ frames.euler_to_R(a.phi_bar_rad, 0.0, 0.0), atol=1e-13)
        checked += 1
    assert checked >= 2


@FAST
@given(omega_st, speed_st, pbar_st, roll_st)
def test_paper_form_agrees_when_tau_x_positive(omega, v, p, phi_bar):
    vL = np.array([v, 0.0, 0.0])
    tau = tau_of(omega, vL, p)
    assume(tau[0] > 1e-2)
    R_a, _ = fz.feasible_attitude(omega, vL, p, phi_bar)
    R_p, _ = fz.feasible_attitude(omega, vL, p, phi_bar, form="paper")
    np.testing.assert_allclose(R_p, R_a, atol=1e-10)


def test_theorem1_free_roll_keeps_feasibility():
    omega, vL, p = np.array([0.05, -0.03, 0.1]), np.array([22.0, 0, 0]), np.array([-15.0, 30.0, 4.0])
    tau = tau_of(omega, vL, p)
    for phi_bar in np.linspace(-3.0, 3.0, 7):
        R_bar, _ = fz.feasible_attitude(omega, vL, p, phi_bar)
        np.testing.assert_allclose(R_bar.T @ tau, [np.linalg.norm(tau), 0, 0], atol=1e-12)


def test_paper_form_flies_backwards_when_tau_x_negative():
    """Eqs. (27)-(28) with plain arctan pick the branch with v_F^x = -|tau|.

    Level right turn omega = (0, 0, 0.2) rad/s at v = 20 m/s (radius 100 m),
    slot 150 m to the right (inside the turn, past the centre): by hand,
    omega x p = (0, 0, 0.2) x (0, 150, 0) = (-30, 0, 0), tau = (-10, 0, 0);
    with a little out-of-plane offset so all three components are non-zero.
    """
    omega, vL = np.array([0.0, 0.0, 0.2]), np.array([20.0, 0, 0])
    np.testing.assert_allclose(fz.slot_velocity(omega, vL, [0.0, 150.0, 0.0]), [-10.0, 0.0, 0.0], atol=1e-13)
    cases = [
        (omega, np.array([0.0, 150.0, 0.0])),  # tau = (-10, 0, 0)
        (omega + [0.01, -0.02, 0.0], np.array([0.0, 150.0, 0.0])),  # tau = (-10, 0, 1.5)
        (omega + [0.01, -0.02, 0.0], np.array([10.0, 150.0, -8.0])),
    ]
    for om, p in cases:
        tau = tau_of(om, vL, p)
        assert tau[0] < 0
        R_paper, _ = fz.feasible_attitude(om, vL, p, 0.3, form="paper")
        body = R_paper.T @ tau
        # still satisfies the nonholonomic constraint ...
        np.testing.assert_allclose(body[1:], 0.0, atol=1e-12)
        # ... but the slot flies backwards
        assert body[0] == pytest.approx(-np.linalg.norm(tau), rel=1e-12)
        # the corrected branch flies forwards at the same speed
        R_fix, (_, _, psi) = fz.feasible_attitude(om, vL, p, 0.3)
        assert (R_fix.T @ tau)[0] == pytest.approx(np.linalg.norm(tau), rel=1e-12)
        assert abs(psi) > np.pi / 2  # the slot heads "backwards" relative to the parent


def test_hovering_slot_raises():
    # tau = (0, 0, 0.1) x (0, 200, 0) + (20, 0, 0) = (-20, 0, 0) + (20, 0, 0) = 0
    omega, vL, p = np.array([0.0, 0.0, 0.1]), np.array([20.0, 0, 0]), np.array([0.0, 200.0, 0.0])
    np.testing.assert_allclose(fz.slot_velocity(omega, vL, p), 0.0, atol=1e-13)
    with pytest.raises(ValueError, match="does not move"):
        fz.feasible_attitude(omega, vL, p)
    with pytest.raises(ValueError):
        fz.feasible_attitude(omega, vL, p, form="paper")
    # a single hovering slot in a batch is enough
    with pytest.raises(ValueError):
        fz.feasible_attitude(np.stack([omega, omega]), vL, np.stack([p, p + [0, 10.0, 0]]))


def test_bad_form_raises():
    with pytest.raises(ValueError, match="form"):
        fz.feasible_attitude([0, 0, 0.1], [20, 0, 0], [0, 10, 0], form="arctan")


def test_feasible_attitude_batched():
    rng = np.random.default_rng(2)
    omega = rng.uniform(-0.2, 0.2, size=(4, 3, 3))
    vL = np.zeros((4, 3, 3))
    vL[..., 0] = rng.uniform(10, 30, size=(4, 3))
    p = rng.uniform(-50, 50, size=(4, 3, 3))
    phi = rng.uniform(-3, 3, size=(4, 3))
    R, (a, b, c) = fz.feasible_attitude(omega, vL, p, phi)
    assert R.shape == (4, 3, 3, 3) and a.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            Rij, _ = fz.feasible_attitude(omega[i, j], vL[i, j], p[i, j], phi[i, j])
            np.testing.assert_allclose(R[i, j], Rij, atol=1e-15)
    res = fz.nonholonomic_residual(omega, vL, p, R)
    assert res.shape == (4, 3, 2)
    np.testing.assert_allclose(res, 0.0, atol=1e-11)


def test_eq32_comes_from_difference_not_sum():
    """Proof of Theorem 1: (30) cos(phi) - (31) sin(phi) gives eq. (32) (up to sign), '+' does not.

    (30) and (31) are the rows e2^T R^T tau and e3^T R^T tau; eq. (32) is
    sin(psi) tau_x - cos(psi) tau_y = 0, free of theta and phi.
    """
    rng = np.random.default_rng(4)
    plus_err = 0.0
    for _ in range(20):
        phi, theta, psi = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        tau = rng.normal(size=3)
        R = frames.euler_to_R(phi, theta, psi)
        eq30, eq31 = R[:, 1] @ tau, R[:, 2] @ tau
        eq32 = np.sin(psi) * tau[0] - np.cos(psi) * tau[1]
        assert eq30 * np.cos(phi) - eq31 * np.sin(phi) == pytest.approx(-eq32, abs=1e-12)
        plus_err = max(plus_err, abs(eq30 * np.cos(phi) + eq31 * np.sin(phi) + eq32))
    assert plus_err > 0.1


def test_theorem1_where_eqs_27_28_are_zero_over_zero():
    """tau_x = tau_y = 0 (a slot that moves along the parent's z axis): eq. (28) is arctan(0/0), against the
    paper's remark that the construction has no singularity. The attitude exists (theta = -+pi/2, psi free) and
    both forms give it: R_bar^T tau = (|tau|, 0, 0), checked by the matrix product."""
    omega, vL, p = np.array([0.0, 0.2, 0.0]), np.array([20.0, 0.0, 0.0]), np.array([50.0, 0.0, -100.0])
    tau = tau_of(omega, vL, p)
    np.testing.assert_allclose(tau, [0.0, 0.0, -10.0], atol=1e-12)  # (omega x p)_x = 0.2 (-100) cancels v; _z = -0.2 * 50
    for form in ("atan2", "paper"):
        R, (_, theta, _) = fz.feasible_attitude(omega, vL, p, 0.0, form)
        np.testing.assert_allclose(R.T @ tau, [10.0, 0.0, 0.0], atol=1e-12)
        assert float(theta) == pytest.approx(np.pi / 2)


def test_theorem1_part3_a_time_varying_twist_can_keep_the_formation_rti():
    """Part 3 says a time-varying leader twist makes the pattern P-RTI; it need not: omega = (0, 0, 0.1 t),
    v = 20 + 5 t and a slot straight below (p_bar = (0, 0, -7)) give tau = (20 + 5 t, 0, 0), so R_bar = I at
    every t (RTI)."""
    for t in np.linspace(0.0, 10.0, 11):
        R, _ = fz.feasible_attitude([0.0, 0.0, 0.1 * t], [20.0 + 5.0 * t, 0.0, 0.0], [0.0, 0.0, -7.0])
        np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


# ---------------------------------------------------------------- Corollary 1
def test_identity_slot_along_rotation_axis_exact_vs_paper():
    # p_bar parallel to omega with omega_x != 0: omega x p = 0, so R_bar = I is feasible
    omega = np.array([0.1, 0.2, 0.3])
    p = 40.0 * omega
    vL = np.array([20.0, 0, 0])
    assert bool(fz.identity_feasible(omega, p)) is True
    assert bool(fz.identity_feasible(omega, p, v_L=vL)) is True
    assert bool(fz.identity_feasible(omega, p, rule="paper")) is False  # only sufficient
    # and it really is feasible: Lemma 2 residual of R_bar = I is zero
    np.testing.assert_allclose(fz.nonholonomic_residual(omega, vL, p, np.eye(3)), 0.0, atol=1e-14)
    xi_F = ad_inv_twist(np.eye(3), p, omega, vL)
    np.testing.assert_allclose(xi_F[4:], 0.0, atol=1e-14)


def test_identity_not_feasible_generic_and_backwards():
    omega, p = np.array([0.05, 0.0, 0.1]), np.array([0.0, 30.0, 5.0])
    assert not fz.identity_feasible(omega, p)
    assert not fz.identity_feasible(omega, p, rule="paper")
    assert np.linalg.norm(fz.nonholonomic_residual(omega, [20.0, 0, 0], p, np.eye(3))) > 1.0
    # paper rule (omega_x = p_x = 0) holds, but the slot flies backwards (tau_x = -10):
    omega, p, vL = np.array([0.0, 0.0, 0.2]), np.array([0.0, 150.0, 0.0]), np.array([20.0, 0, 0])
    assert fz.identity_feasible(omega, p, rule="paper")
    assert fz.identity_feasible(omega, p)  # the constraint alone
    assert not fz.identity_feasible(omega, p, v_L=vL)  # but not forward flight


@FAST
@given(omega_st, pbar_st, speed_st, st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)))
def test_identity_under_a_parent_that_slips_sideways(omega, p, v, lateral):
    """A virtual parent's exact twist has v_y, v_z != 0 (Lemma 1's second claim fails): R_bar = I is decided by
    the whole tau = omega x p + v, checked against Ad_{g_bar^-1} xi_L (lie.adjoint) with R_bar = I."""
    assume(np.max(np.abs(lateral)) > 1e-3)
    vL = np.array([v, *lateral])
    cancel = np.array([v, *(-np.cross(omega, p)[1:])])  # a parent whose slip cancels the turn's at the slot
    for parent in (vL, cancel):
        xi_F = ad_inv_twist(np.eye(3), p, omega, parent)
        truth = bool(np.max(np.abs(xi_F[4:])) <= 1e-9 and xi_F[3] > 1e-9)
        assert bool(fz.identity_feasible(omega, p, v_L=parent)) == truth
    # a slot on the turn's axis: (omega x p)_{y,z} = 0 (the nonholonomic parent's rule passes), but the slip is left
    axis = 37.0 * omega
    assert bool(fz.identity_feasible(omega, axis)) and not fz.identity_feasible(omega, axis, v_L=vL)
    # the slip cancelled by the turn: the lateral terms of omega x p alone would refuse it
    assume(np.max(np.abs(np.cross(omega, p)[1:])) > 1e-6 and cancel[0] + np.cross(omega, p)[0] > 1e-6)
    assert not fz.identity_feasible(omega, p) and fz.identity_feasible(omega, p, v_L=cancel)


def test_check_refuses_an_identity_slot_its_virtual_parent_slips_from(capsys, tmp_path):
    """paper_5_helix's F3 (virtual parent a quarter of the way from F1 to L) with ``attitude: identity`` on the
    virtual parent's turn axis: omega_G x p_bar = 0, but the virtual parent slips sideways, so R_bar = I makes F3
    slip too. The virtual parent's twist here is the numerical derivative of Definition 2's g_G(t) (the rigid
    helix: g_L(t) = exp(t xi_L)), not the module's formula; `check` must say infeasible with that slip."""
    from fwformation.config.scenario import bundled_dir, load_scenario
    from fwformation.formation import topology
    from fwformation.formation.ideal import ideal_formation
    from helpers import run_cli, write

    src = (bundled_dir("scenarios") / "paper_5_helix.yaml").read_text()
    scn = load_scenario(bundled_dir("scenarios") / "paper_5_helix.yaml")
    xi_L = scn.reference.twist(np.zeros(1))[0]
    h = ideal_formation(scn, xi_L)[0]
    k1, kL = scn.dag.index("F1"), scn.dag.index("L")

    def g_G(t):
        g_L = lie.se3_exp(t * xi_L)
        return topology.convex_combination(np.stack([g_L @ h[k1], g_L @ h[kL]]), [0.25])

    dt = 1e-4
    xi_G = lie.vee(np.linalg.inv(g_G(0.0)) @ (g_G(dt) - g_G(-dt)) / (2 * dt))
    w, u = xi_G[:3], xi_G[3:]
    assert np.max(np.abs(u[1:])) > 1e-3  # the virtual parent really slips: mm/s, not round-off
    p = 20.0 * w / np.linalg.norm(w)  # on its turn axis: omega_G x p_bar = 0
    line = "  - {id: F3, parents: [F1, L], weights: [0.25], offset: [-22, -22, 0],"
    assert line in src
    text = src.replace(line, "  - {id: F3, parents: [F1, L], weights: [0.25], offset: [%r, %r, %r], attitude: identity,"
                       % tuple(float(x) for x in p))
    code, out, err = run_cli(capsys, "check", write(tmp_path, text))
    assert code == 1, (out, err)
    tau = np.cross(w, p) + u
    assert f"the slot moves sideways at ({tau[1]:.3g}, {tau[2]:.3g}) m/s in the parent's y, z" in out, out
    assert "attitude: identity is not feasible" in out and "F3" in out


VIRTUAL_SPEED = """\
name: virtual-parent-speed
duration: 10.0
dt: 0.01
reference:
  v: 15.83
  omega: [-0.2225, -0.0172, -0.1215]
  initial: {position: [0, 0, -300], euler_deg: [0, 0, 0]}
controller: {kp: 0.5, ka: 0.3}
limits:
  leader:   {alpha: 0.26, v: [15, 17]}
  follower: {alpha: 1.0, v: [17, 20]}
agents:
  - {id: L, parents: []}
  - {id: F1, parents: [L], offset: [24.88, -6.09, -29.58]}
  - {id: F2, parents: [L], offset: [-33.89, -37.04, 38.19]}
  - {id: F3, parents: [F1, F2], weights: [0.4219], offset: [-5, 0, 0], limits: {alpha: 1.0, v: [10, 30]}}
"""


def test_theorem2_widens_the_parent_range_to_what_a_virtual_parent_flies(capsys, tmp_path):
    """Two parents at 18.41 and 18.21 m/s in a rigid turning formation: their virtual parent (Definition 2) flies
    at 14.95 m/s, outside both (the numerical derivative of g_G(t), independent of the module's twist), so
    Theorem 2's c2 for its child must use that speed, not only the parents' limits [17, 20]."""
    import json

    from fwformation.config.scenario import load_scenario
    from fwformation.formation import topology
    from fwformation.formation.ideal import ideal_formation
    from helpers import run_cli, write

    path = write(tmp_path, VIRTUAL_SPEED)
    scn = load_scenario(path)
    xi_L = scn.reference.twist(np.zeros(1))[0]
    h = ideal_formation(scn, xi_L)[0]

    def g_G(t):
        g_L = lie.se3_exp(t * xi_L)
        return topology.convex_combination(np.stack([g_L @ h[1], g_L @ h[2]]), [0.4219])

    dt = 1e-4
    xi_G = lie.vee(np.linalg.inv(g_G(0.0)) @ (g_G(dt) - g_G(-dt)) / (2 * dt))
    speed_G = float(np.linalg.norm(xi_G[3:]))
    parents = [float(fz.required_airspeed(xi_L[:3], xi_L[3:], scn.agents[k].offset_m)) for k in (1, 2)]
    assert speed_G < min(parents) - 3.0 and min(parents) > 17.0  # below the parents and their limits
    code, out, err = run_cli(capsys, "check", path, "--json")
    assert code == 0, err
    f3 = json.loads(out)["agents"][3]
    # c2 = min(beta_L_lo - beta_F_lo, beta_F_hi - beta_L_hi) / alpha with beta_L = (|v_G|, 20), alpha the leader's
    assert f3["theorem2_c2_m"] == pytest.approx(min(speed_G - 10.0, 30.0 - 20.0) / 0.26, rel=1e-5)


def test_theorem2_in_a_prti_formation_uses_the_parents_own_turn_rate(capsys):
    """In a P-RTI formation a follower turns faster than the leader's bound (Theorem 2's part 1 fails there), so its
    children's c2 divides by the parent's own largest turn rate: paper_10_table1_6dof's F1 turns at up to
    0.1509 rad/s against the leader's 0.15, and F3's c2 is min(20.5 - 17, 33 - 29.5) / that."""
    import json

    from helpers import run_cli

    code, out, err = run_cli(capsys, "check", "paper_10_table1_6dof", "--json")
    assert code == 0, err
    a = {x["id"]: x for x in json.loads(out)["agents"]}
    alpha_L, w_F1 = a["L"]["limits"][0], a["F1"]["omega_required_radps"]
    assert w_F1 > alpha_L + 5e-4
    assert a["F3"]["theorem2_c2_m"] == pytest.approx(min(20.5 - 17.0, 33.0 - 29.5) / w_F1, rel=1e-9)
    assert a["F1"]["theorem2_c2_m"] == pytest.approx(min(24.0 - 20.5, 29.5 - 26.0) / alpha_L, rel=1e-9)  # the root


def test_identity_feasible_bad_rule():
    with pytest.raises(ValueError, match="rule"):
        fz.identity_feasible([0, 0, 0.1], [1, 2, 3], rule="approx")


@FAST
@given(omega_st, pbar_st, st.sampled_from(["still", "planar", "axis", "random"]), speed_st)
def test_identity_paper_rule_implies_exact_rule(omega, p, case, v):
    if case == "still":
        omega = np.zeros(3)
    elif case == "planar":  # omega_x = p_x = 0 exactly
        omega, p = omega * [0, 1, 1], p * [0, 1, 1]
    elif case == "axis":  # p along omega: feasible, but the paper's rule needs omega_x = 0
        p = omega * 37.0
    paper = bool(fz.identity_feasible(omega, p, rule="paper"))
    exact = bool(fz.identity_feasible(omega, p))
    if case in ("still", "planar"):
        assert paper
    if paper and (np.all(omega == 0) or (omega[0] == 0 and p[0] == 0)):
        assert exact  # the paper's condition is sufficient ...
    if case == "axis":
        assert exact  # ... but not necessary
    # exact rule <=> R_bar = I gives v_y = v_z = 0 in Ad_{g_bar^-1} xi_L (lie.adjoint)
    vL = np.array([v, 0.0, 0.0])
    lateral = np.max(np.abs(ad_inv_twist(np.eye(3), p, omega, vL)[4:]))
    if exact:
        assert lateral <= 1e-9 + 1e-12
    else:
        assert lateral > 1e-9 - 1e-12


def test_identity_feasible_batched():
    omega = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.05, 0.0, 0.1]])
    p = np.array([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0], [0.0, 30.0, 5.0]])
    np.testing.assert_array_equal(fz.identity_feasible(omega, p), [True, True, False])
    np.testing.assert_array_equal(fz.identity_feasible(omega, p, rule="paper"), [False, True, False])


# ---------------------------------------------------------------- Theorem 2
def test_max_separation_closed_form():
    # min(35 - 25, 15 - 10) / 0.25 = 5 / 0.25 = 20
    assert fz.max_separation(0.25, (15.0, 25.0), (10.0, 35.0)) == pytest.approx(20.0)
    # min(28 - 25, 15 - 10) / 0.2 = 3 / 0.2 = 15
    assert fz.max_separation(0.2, (15.0, 25.0), (10.0, 28.0)) == pytest.approx(15.0)
    assert fz.max_separation(0.0, (15.0, 25.0), (10.0, 28.0)) == float("inf")


@pytest.mark.parametrize(
    "alpha, beta_L, beta_F",
    [
        (0.2, (15.0, 25.0), (16.0, 30.0)),  # follower's low bound above the leader's
        (0.2, (15.0, 25.0), (10.0, 24.0)),  # follower's high bound below the leader's
        (0.2, (25.0, 15.0), (10.0, 30.0)),  # leader bounds reversed
        (0.2, (15.0, 25.0), (0.0, 30.0)),  # zero lower bound
        (0.2, (15.0, 25.0), (15.0, 30.0)),  # equal, not strict
        (-0.1, (15.0, 25.0), (10.0, 30.0)),  # negative angular bound
    ],
)
def test_max_separation_rejects_bad_bounds(alpha, beta_L, beta_F):
    with pytest.raises(ValueError):
        fz.max_separation(alpha, beta_L, beta_F)


BOUNDS = [
    (0.2, (15.0, 25.0), (10.0, 28.0)),  # c2 = 15, set by the upper bounds
    (0.2, (15.0, 25.0), (12.0, 35.0)),  # c2 = 15, set by the lower bounds
    (0.35, (18.0, 22.0), (12.0, 26.0)),  # c2 = 4 / 0.35, both tight
]


@pytest.mark.parametrize("alpha, beta_L, beta_F", BOUNDS)
@settings(max_examples=100, deadline=None)
@given(
    axis=st.tuples(*(st.floats(-1, 1),) * 3).map(np.array).filter(lambda a: np.linalg.norm(a) > 1e-3),
    wfrac=st.floats(0.0, 1.0),
    pdir=st.tuples(*(st.floats(-1, 1),) * 3).map(np.array).filter(lambda a: np.linalg.norm(a) > 1e-3),
    pfrac=st.floats(0.0, 1.0),
    vfrac=st.floats(0.0, 1.0),
)
def test_theorem2_airspeed_within_follower_bounds(alpha, beta_L, beta_F, axis, wfrac, pdir, pfrac, vfrac):
    c2 = fz.max_separation(alpha, beta_L, beta_F)
    omega = axis / np.linalg.norm(axis) * alpha * wfrac
    p = pdir / np.linalg.norm(pdir) * c2 * pfrac
    vL = np.array([beta_L[0] + vfrac * (beta_L[1] - beta_L[0]), 0.0, 0.0])
    speed = fz.required_airspeed(omega, vL, p)
    assert speed == pytest.approx(np.linalg.norm(np.cross(omega, p) + vL), rel=1e-14)
    assert beta_F[0] - 1e-9 <= speed <= beta_F[1] + 1e-9
    # Theorem 2 part 1 (RTI slot): |omega_F| = |omega_L|
    R_bar, _ = fz.feasible_attitude(omega, vL, p)
    xi_F = fz.slot_twist(omega, vL, R_bar, p)
    assert np.linalg.norm(xi_F[:3]) == pytest.approx(np.linalg.norm(omega), rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(xi_F, ad_inv_twist(R_bar, p, omega, vL), atol=1e-11)


@pytest.mark.parametrize("alpha, beta_L, beta_F", BOUNDS)
def test_theorem2_bound_is_tight(alpha, beta_L, beta_F):
    """At |p_bar| = c2 with the worst alignment the speed hits a bound; 0.1 % further it leaves the range."""
    c2 = fz.max_separation(alpha, beta_L, beta_F)
    omega = np.array([0.0, 0.0, alpha])
    upper_tight = np.isclose(c2, (beta_F[1] - beta_L[1]) / alpha)
    lower_tight = np.isclose(c2, (beta_L[0] - beta_F[0]) / alpha)
    assert upper_tight or lower_tight
    # (0, 0, a) x (0, -r, 0) = (a r, 0, 0): a slot on the outside of the turn
    if upper_tight:
        vL = np.array([beta_L[1], 0.0, 0.0])
        at = fz.required_airspeed(omega, vL, [0.0, -c2, 0.0])
        out = fz.required_airspeed(omega, vL, [0.0, -c2 * 1.001, 0.0])
        assert at == pytest.approx(beta_F[1], abs=1e-12)
        assert out > beta_F[1] + 1e-4
    if lower_tight:
        vL = np.array([beta_L[0], 0.0, 0.0])
        at = fz.required_airspeed(omega, vL, [0.0, c2, 0.0])
        out = fz.required_airspeed(omega, vL, [0.0, c2 * 1.001, 0.0])
        assert at == pytest.approx(beta_F[0], abs=1e-12)
        assert out < beta_F[0] - 1e-4


def test_theorem2_straight_flight_any_distance():
    # omega_L = 0: v_F^x = v_L^x whatever the slot (the c1 case)
    for p in ([1e4, -3e3, 500.0], [0.0, 0.0, 0.0], [-7.0, 2.0, 1.0]):
        assert fz.required_airspeed([0, 0, 0], [21.0, 0, 0], p) == pytest.approx(21.0, rel=1e-15)


# ------------------------------------------------------------------- P-RTI
def test_prti_slot_turns_faster_than_parent():
    """Theorem 2 part 1 fails for a P-RTI slot (time-varying parent twist).

    Parent: omega_L(t) = (0, 0, alpha cos t), |omega_L| <= alpha = 0.2 rad/s,
    v_L = 20 m/s; slot p_bar = (40, 0, 0) ahead of the parent. Then
    tau = (20, 40 alpha cos t, 0), psi_bar(t) = atan(0.4 cos t), and at
    t = pi/2 (omega_L = 0) the slot yaws at |d psi_bar/dt| = 0.4 rad/s = 2 alpha.
    The follower's true rate is R_bar^T omega_L + (R_bar^T dR_bar/dt)^vee.
    """
    alpha, v, p = 0.2, 20.0, np.array([40.0, 0.0, 0.0])
    vL = np.array([v, 0.0, 0.0])

    def omega_L(t):
        return np.array([0.0, 0.0, alpha * np.cos(t)])

    def R_bar(t):
        return fz.feasible_attitude(omega_L(t), vL, p, 0.0)[0]

    h = 1e-5
    worst = 0.0
    for t in np.linspace(0.0, np.pi, 41):
        assert np.linalg.norm(omega_L(t)) <= alpha + 1e-15
        R = R_bar(t)
        RtdR = R.T @ (R_bar(t + h) - R_bar(t - h)) / (2 * h)
        np.testing.assert_allclose(RtdR + RtdR.T, 0.0, atol=1e-8)  # skew, as it must be
        xi_bar = np.concatenate([lie.vee(RtdR), np.zeros(3)])
        # without xi_bar: Theorem 2 part 1 holds by construction
        xi_rti = fz.slot_twist(omega_L(t), vL, R, p)
        assert np.linalg.norm(xi_rti[:3]) == pytest.approx(np.linalg.norm(omega_L(t)), abs=1e-15)
        # with it: the real requirement
        xi_true = fz.slot_twist(omega_L(t), vL, R, p, xi_bar=xi_bar)
        np.testing.assert_allclose(xi_true[:3], R.T @ omega_L(t) + lie.vee(RtdR), atol=1e-12)
        worst = max(worst, np.linalg.norm(xi_true[:3]))
    # by hand at t = pi/2: d/dt atan(0.4 cos t) = -0.4 sin t / (1 + 0.16 cos^2 t) = -0.4
    R = R_bar(np.pi / 2)
    rate = lie.vee(R.T @ (R_bar(np.pi / 2 + h) - R_bar(np.pi / 2 - h)) / (2 * h))
    np.testing.assert_allclose(rate, [0.0, 0.0, -0.4], atol=1e-8)
    assert worst > alpha * 1.9  # |omega_F| exceeds alpha_L = alpha_F


def test_slot_twist_shapes_and_errors():
    R = np.eye(3)
    assert fz.slot_twist([0, 0, 0.1], [20, 0, 0], R, [0, 10, 0]).shape == (6,)
    with pytest.raises(ValueError, match=r"\(5,\)"):
        fz.slot_twist([0, 0, 0.1], [20, 0, 0], R, [0, 10, 0], xi_bar=np.zeros(5))
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        fz.nonholonomic_residual([0, 0, 0.1], [20, 0, 0], [0, 10, 0], np.eye(4))
    with pytest.raises(ValueError, match=r"\(2,\)"):
        fz.slot_velocity([0, 0.1], [20, 0, 0], [0, 10, 0])
