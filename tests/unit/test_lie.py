"""Tests for fwformation.geometry.lie against independent references.

References used (none of them re-implements the module's closed forms):
scipy.linalg.expm / logm, the block-matrix identity
``expm([[A, I], [0, 0]]) = [[e^A, int_0^1 e^{sA} ds], [0, I]]`` for the
Jacobians, the Lie bracket built from matrix commutators, central
differences, and group identities.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm, logm

from fwformation.geometry import lie

FAST = settings(max_examples=100, deadline=None)
MEDIUM = settings(max_examples=60, deadline=None)

# rotation angles that straddle the series switch (0.2), the near-pi switch
# (2.6) and pi itself
SPECIAL_ANGLES = [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.19, 0.2 - 1e-12, 0.2, 0.2 + 1e-12, 0.21,
                  1.0, 2.0, 2.6 - 1e-9, 2.6 + 1e-9, 3.0, np.pi - 1e-6, np.pi - 1e-9, np.pi]


# ------------------------------------------------------------------ helpers
def _unit(a):
    return a / np.linalg.norm(a)


unit3 = (
    st.tuples(*(st.floats(-1.0, 1.0),) * 3)
    .map(np.array)
    .filter(lambda a: np.linalg.norm(a) > 1e-2)
    .map(_unit)
)
vec3 = st.tuples(*(st.floats(-50.0, 50.0),) * 3).map(np.array)


def angle_strategy(hi=np.pi - 1e-6):
    return st.one_of(st.floats(0.0, hi), st.sampled_from([a for a in SPECIAL_ANGLES if a <= hi]))


def skew(w):
    """Independent hat: the matrix of b -> w x b, column by column."""
    return np.column_stack([np.cross(w, e) for e in np.eye(3)])


def twist_matrix(xi):
    X = np.zeros((4, 4))
    X[:3, :3] = skew(xi[:3])
    X[:3, 3] = xi[3:]
    return X


def ad_matrix(xi):
    """The 6x6 matrix of ad_xi, column k = vee([xi^, e_k^]) from matrix commutators."""
    A = twist_matrix(xi)
    cols = []
    for k in range(6):
        E = twist_matrix(np.eye(6)[k])
        C = A @ E - E @ A
        cols.append(np.concatenate([[C[2, 1], C[0, 2], C[1, 0]], C[:3, 3]]))
    return np.column_stack(cols)


def int_exp(A):
    """int_0^1 expm(s A) ds via the block-matrix exponential (Van Loan)."""
    n = A.shape[0]
    B = np.zeros((2 * n, 2 * n))
    B[:n, :n] = A
    B[:n, n:] = np.eye(n)
    return expm(B)[:n, n:]


def rand_g(rng, angle=None, scale=20.0):
    w = _unit(rng.normal(size=3)) * (rng.uniform(0, np.pi) if angle is None else angle)
    return lie.se3_from_rp(expm(skew(w)), rng.normal(size=3) * scale)


def rot_pi(n):
    """The exact rotation by pi about unit n: 2 n n^T - I (symmetric)."""
    return 2.0 * np.outer(n, n) - np.eye(3)


# ------------------------------------------------------------------ hat/vee
@FAST
@given(vec3, vec3)
def test_hat_is_cross_product(a, b):
    np.testing.assert_allclose(lie.hat(a) @ b, np.cross(a, b), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(lie.hat(a), skew(a))


@FAST
@given(vec3, vec3)
def test_hat_vee_inverse(w, v):
    xi = np.concatenate([w, v])
    np.testing.assert_array_equal(lie.vee(lie.hat(w)), w)
    np.testing.assert_array_equal(lie.vee(lie.hat(xi)), xi)
    X = lie.hat(xi)
    assert X.shape == (4, 4)
    np.testing.assert_array_equal(X[3], 0.0)
    np.testing.assert_array_equal(X[:3, :3], -X[:3, :3].T)
    np.testing.assert_array_equal(lie.hat(lie.vee(X)), X)


def test_vee_projects_onto_skew_part():
    A = np.arange(9.0).reshape(3, 3) ** 1.5
    S = 0.5 * (A - A.T)
    np.testing.assert_allclose(lie.hat(lie.vee(A)), S, atol=1e-14)


# ---------------------------------------------------------------------- exp
@pytest.mark.parametrize("theta", SPECIAL_ANGLES + [3.5, 5.0, 2 * np.pi - 0.1])
def test_so3_se3_exp_match_expm_at_special_angles(theta):
    rng = np.random.default_rng(int(theta * 1e6) % 2**32)
    for _ in range(10):
        w = _unit(rng.normal(size=3)) * theta
        v = rng.normal(size=3) * 20
        xi = np.concatenate([w, v])
        np.testing.assert_allclose(lie.so3_exp(w), expm(skew(w)), rtol=0, atol=1e-14)
        np.testing.assert_allclose(lie.se3_exp(xi), expm(twist_matrix(xi)), rtol=0, atol=1e-13)


@MEDIUM
@given(unit3, st.floats(0.0, 2 * np.pi), vec3)
def test_exp_matches_expm_random(n, theta, v):
    w = n * theta
    xi = np.concatenate([w, v])
    R = lie.so3_exp(w)
    # scipy's expm is itself only good to ~1e-13 beyond pi
    np.testing.assert_allclose(R, expm(skew(w)), rtol=0, atol=1e-14 if theta <= np.pi else 3e-13)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(lie.se3_exp(xi), expm(twist_matrix(xi)), rtol=0,
                               atol=1e-12 if theta <= np.pi else 1e-11)


def test_exp_of_zero_is_identity():
    np.testing.assert_array_equal(lie.so3_exp(np.zeros(3)), np.eye(3))
    np.testing.assert_array_equal(lie.se3_exp(np.zeros(6)), np.eye(4))
    # pure translation: exp((0, v)) = (I, v)
    v = np.array([1.0, -2.0, 3.0])
    g = lie.se3_exp(np.concatenate([np.zeros(3), v]))
    np.testing.assert_array_equal(g[:3, 3], v)


def test_exp_closed_form_rotation_about_z():
    # by hand: exp(t e3^) = [[cos t, -sin t, 0], [sin t, cos t, 0], [0, 0, 1]];
    # a screw along z with v = (0, 0, h) translates h along the axis
    for t in [1e-7, 0.15, 0.25, 1.3, 3.0]:
        c, s = np.cos(t), np.sin(t)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        np.testing.assert_allclose(lie.so3_exp([0, 0, t]), Rz, atol=1e-15)
        g = lie.se3_exp([0, 0, t, 0, 0, 2.5])
        np.testing.assert_allclose(g[:3, 3], [0, 0, 2.5], atol=1e-15)
        # body velocity (v, 0, 0) with yaw rate t: a circle of radius v/t
        v = 7.0
        g = lie.se3_exp([0, 0, t, v, 0, 0])
        # 1 - cos t written as 2 sin^2(t/2) to avoid cancellation in the reference
        np.testing.assert_allclose(g[:3, 3], [v / t * s, v / t * 2 * np.sin(t / 2) ** 2, 0], rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------------- log
@pytest.mark.parametrize("theta", SPECIAL_ANGLES)
def test_exp_log_round_trip_special_angles(theta):
    rng = np.random.default_rng(1 + int(theta * 1e6) % 2**31)
    for _ in range(20):
        n = _unit(rng.normal(size=3))
        R = rot_pi(n) if theta == np.pi else expm(skew(theta * n))
        g = lie.se3_from_rp(R, rng.normal(size=3) * 30)
        w = lie.so3_log(R)
        assert np.linalg.norm(w) <= np.pi + 1e-12
        assert np.linalg.norm(w) == pytest.approx(theta, abs=1e-9)
        np.testing.assert_allclose(expm(skew(w)), R, rtol=0, atol=1e-13)
        xi = lie.se3_log(g)
        np.testing.assert_allclose(expm(twist_matrix(xi)), g, rtol=0, atol=1e-11)


@FAST
@given(unit3, angle_strategy(), vec3)
def test_log_exp_round_trip(n, theta, v):
    xi = np.concatenate([n * theta, v])
    np.testing.assert_allclose(lie.so3_log(expm(skew(n * theta))), n * theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lie.se3_log(expm(twist_matrix(xi))), xi, rtol=0, atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(unit3, st.floats(1e-3, np.pi - 0.05))
def test_so3_log_matches_scipy_logm(n, theta):
    R = expm(skew(n * theta))
    L = np.real(logm(R))
    np.testing.assert_allclose(lie.so3_log(R), [L[2, 1], L[0, 2], L[1, 0]], rtol=0, atol=1e-10)


@MEDIUM
@given(unit3, st.floats(0.0, 1e-8), vec3, st.booleans())
def test_log_exp_near_pi(n, eps, p, exact_pi):
    # rotation angles within 1e-8 of pi, and exactly pi
    R = rot_pi(n) if exact_pi else expm(skew(n * (np.pi - eps)))
    g = lie.se3_from_rp(R, p)
    w = lie.so3_log(R)
    assert np.linalg.norm(w) == pytest.approx(np.pi - (0 if exact_pi else eps), abs=1e-9)
    # the axis is n up to sign
    assert abs(abs(_unit(w) @ n) - 1.0) < 1e-12
    np.testing.assert_allclose(lie.so3_exp(w), R, rtol=0, atol=1e-13)
    np.testing.assert_allclose(expm(twist_matrix(lie.se3_log(g))), g, rtol=0, atol=1e-11)


# ------------------------------------------------------------------ batches
def test_batched_calls_equal_elementwise():
    rng = np.random.default_rng(7)
    xi = rng.normal(size=(5, 7, 6))
    xi[..., :3] *= 1.2
    # mix in the awkward branches: zero, tiny, near pi, beyond the 2.6 switch
    xi[0, 0, :3] = 0.0
    xi[0, 1, :3] = [1e-9, 0, 0]
    xi[1, 2, :3] = _unit(rng.normal(size=3)) * (np.pi - 1e-9)
    xi[2, 3, :3] = _unit(rng.normal(size=3)) * 2.9
    xi[3, 4, :3] = _unit(rng.normal(size=3)) * 0.199999
    w = xi[..., :3]
    G = lie.se3_exp(xi)
    R = lie.so3_exp(w)
    funcs_vec = {
        "hat": lie.hat, "so3_exp": lie.so3_exp, "se3_exp": lie.se3_exp,
        "so3_left_jacobian": lie.so3_left_jacobian, "so3_right_jacobian": lie.so3_right_jacobian,
        "so3_left_jacobian_inv": lie.so3_left_jacobian_inv,
        "so3_right_jacobian_inv": lie.so3_right_jacobian_inv,
        "se3_left_jacobian": lie.se3_left_jacobian, "se3_right_jacobian": lie.se3_right_jacobian,
        "se3_left_jacobian_inv": lie.se3_left_jacobian_inv,
        "se3_right_jacobian_inv": lie.se3_right_jacobian_inv,
    }
    for name, f in funcs_vec.items():
        arg = w if name.startswith("so3") else xi
        out = f(arg)
        assert out.shape[:2] == (5, 7), name
        for i in range(5):
            for j in range(7):
                np.testing.assert_allclose(out[i, j], f(arg[i, j]), rtol=0, atol=1e-14, err_msg=name)
    funcs_mat = {"so3_log": (lie.so3_log, R), "vee3": (lie.vee, R), "se3_log": (lie.se3_log, G),
                 "se3_inv": (lie.se3_inv, G), "adjoint": (lie.adjoint, G), "vee4": (lie.vee, G)}
    for name, (f, arg) in funcs_mat.items():
        out = f(arg)
        assert out.shape[:2] == (5, 7), name
        for i in range(5):
            for j in range(7):
                np.testing.assert_allclose(out[i, j], f(arg[i, j]), rtol=0, atol=1e-14, err_msg=name)
    # and the batch is right, not merely self-consistent
    for i in range(5):
        for j in range(7):
            np.testing.assert_allclose(G[i, j], expm(twist_matrix(xi[i, j])), atol=1e-12)


def test_se3_from_rp_broadcasts():
    R = lie.so3_exp(np.array([0.1, 0.2, 0.3]))
    p = np.arange(12.0).reshape(4, 3)
    g = lie.se3_from_rp(R, p)
    assert g.shape == (4, 4, 4)
    for k in range(4):
        np.testing.assert_array_equal(g[k, :3, :3], R)
        np.testing.assert_array_equal(g[k, :3, 3], p[k])
        np.testing.assert_array_equal(g[k, 3], [0, 0, 0, 1])


# ------------------------------------------------------------- inverse, Ad
@FAST
@given(st.integers(0, 2**32 - 1))
def test_se3_inv(seed):
    g = rand_g(np.random.default_rng(seed))
    gi = lie.se3_inv(g)
    np.testing.assert_allclose(gi @ g, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(g @ gi, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(gi, np.linalg.inv(g), atol=1e-12)


@FAST
@given(st.integers(0, 2**32 - 1))
def test_adjoint_conjugation_and_homomorphism(seed):
    rng = np.random.default_rng(seed)
    g1, g2 = rand_g(rng), rand_g(rng)
    xi = rng.normal(size=6) * 3
    lhs = lie.hat(lie.adjoint(g1) @ xi)
    rhs = g1 @ twist_matrix(xi) @ np.linalg.inv(g1)
    np.testing.assert_allclose(lhs, rhs, atol=1e-11)
    np.testing.assert_allclose(lie.adjoint(g1 @ g2), lie.adjoint(g1) @ lie.adjoint(g2), atol=1e-11)
    np.testing.assert_allclose(lie.adjoint(lie.se3_inv(g1)), np.linalg.inv(lie.adjoint(g1)), atol=1e-10)


@FAST
@given(unit3, st.floats(0.0, 3.1), vec3)
def test_adjoint_of_exp_is_exp_of_ad(n, theta, v):
    xi = np.concatenate([n * theta, v / 10])
    np.testing.assert_allclose(lie.adjoint(lie.se3_exp(xi)), expm(ad_matrix(xi)), atol=1e-11)


# ---------------------------------------------------------------- Jacobians
def _num_jacobian(f_exp, f_log, f_inv, xi, side, h=1e-6):
    """Column k by central differences: d/dd log(exp(xi)^-1 exp(xi + d e_k)) (``side`` "right") or
    d/dd log(exp(xi + d e_k) exp(xi)^-1) ("left")."""
    g0i = f_inv(f_exp(xi))
    n = xi.shape[0]
    J = np.zeros((n, n))
    for k in range(n):
        d = np.zeros(n)
        d[k] = h
        gp, gm = f_exp(xi + d), f_exp(xi - d)
        if side == "right":
            J[:, k] = (f_log(g0i @ gp) - f_log(g0i @ gm)) / (2 * h)
        else:
            J[:, k] = (f_log(gp @ g0i) - f_log(gm @ g0i)) / (2 * h)
    return J


def _num_right_jacobian(f_exp, f_log, f_inv, xi):
    return _num_jacobian(f_exp, f_log, f_inv, xi, "right")


def _num_left_jacobian(f_exp, f_log, f_inv, xi):
    return _num_jacobian(f_exp, f_log, f_inv, xi, "left")


_se3 = (lambda x: expm(twist_matrix(x)), lie.se3_log, np.linalg.inv)
_so3 = (lambda x: expm(skew(x)), lie.so3_log, np.transpose)

JAC_ANGLES = [0.0, 1e-9, 1e-4, 0.1, 0.19, 0.2, 0.21, 0.5, 1.0, 2.0, 2.5, 2.7, 3.0]


@pytest.mark.parametrize("theta", JAC_ANGLES)
def test_se3_jacobians_central_differences(theta):
    rng = np.random.default_rng(11 + int(theta * 1000))
    for _ in range(4):
        xi = np.concatenate([_unit(rng.normal(size=3)) * theta, rng.normal(size=3) * 3])
        np.testing.assert_allclose(lie.se3_right_jacobian(xi), _num_right_jacobian(*_se3, xi),
                                   rtol=0, atol=2e-7)
        np.testing.assert_allclose(lie.se3_left_jacobian(xi), _num_left_jacobian(*_se3, xi),
                                   rtol=0, atol=2e-7)
        w = xi[:3]
        np.testing.assert_allclose(lie.so3_right_jacobian(w), _num_right_jacobian(*_so3, w),
                                   rtol=0, atol=1e-8)
        np.testing.assert_allclose(lie.so3_left_jacobian(w), _num_left_jacobian(*_so3, w),
                                   rtol=0, atol=1e-8)


@MEDIUM
@given(unit3, angle_strategy(3.0), vec3)
def test_jacobians_equal_integral_of_exp_ad(n, theta, v):
    # J_l = int_0^1 exp(s ad_xi) ds, J_r = int_0^1 exp(-s ad_xi) ds (exact, via expm)
    xi = np.concatenate([n * theta, v / 10])
    ad = ad_matrix(xi)
    np.testing.assert_allclose(lie.se3_left_jacobian(xi), int_exp(ad), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lie.se3_right_jacobian(xi), int_exp(-ad), rtol=0, atol=1e-12)
    W = skew(n * theta)
    np.testing.assert_allclose(lie.so3_left_jacobian(n * theta), int_exp(W), rtol=0, atol=1e-14)
    np.testing.assert_allclose(lie.so3_right_jacobian(n * theta), int_exp(-W), rtol=0, atol=1e-14)


@MEDIUM
@given(unit3, angle_strategy(3.0), vec3)
def test_jacobian_inverses_and_left_right_identity(n, theta, v):
    xi = np.concatenate([n * theta, v / 10])
    w = xi[:3]
    I3, I6 = np.eye(3), np.eye(6)
    np.testing.assert_allclose(lie.se3_left_jacobian_inv(xi) @ lie.se3_left_jacobian(xi), I6, atol=1e-11)
    np.testing.assert_allclose(lie.se3_right_jacobian_inv(xi) @ lie.se3_right_jacobian(xi), I6, atol=1e-11)
    np.testing.assert_allclose(lie.so3_left_jacobian_inv(w) @ lie.so3_left_jacobian(w), I3, atol=1e-12)
    np.testing.assert_allclose(lie.so3_right_jacobian_inv(w) @ lie.so3_right_jacobian(w), I3, atol=1e-12)
    # J_l(xi) = Ad_{exp(xi)} J_r(xi), and the same on SO(3)
    np.testing.assert_allclose(lie.se3_left_jacobian(xi),
                               lie.adjoint(lie.se3_exp(xi)) @ lie.se3_right_jacobian(xi), atol=1e-12)
    np.testing.assert_allclose(lie.so3_left_jacobian(w),
                               lie.so3_exp(w) @ lie.so3_right_jacobian(w), atol=1e-14)


SERIES_ANGLES = [1e-8, 0.05, 0.12, 0.17, 0.19, 0.1999999]


@pytest.mark.parametrize("theta", SERIES_ANGLES)
def test_coefficient_series_to_machine_precision(theta):
    """On the series branch (angle < 0.2) every closed form matches its exact reference to a few ulp.

    The references (expm, the Van Loan integral and a numerical matrix inverse)
    are accurate to ~1e-16 here, so a wrong series coefficient shows up. (Just
    above 0.2 the direct forms lose ~1e-14 to cancellation, which is expected.)
    """
    rng = np.random.default_rng(int(theta * 1e7))
    for _ in range(5):
        w = _unit(rng.normal(size=3)) * theta
        W = skew(w)
        Jl = int_exp(W)
        np.testing.assert_allclose(lie.so3_exp(w), expm(W), rtol=0, atol=2e-16 * 4)
        np.testing.assert_allclose(lie.so3_left_jacobian(w), Jl, rtol=0, atol=1e-15)
        np.testing.assert_allclose(lie.so3_left_jacobian_inv(w), np.linalg.inv(Jl), rtol=0, atol=1e-15)
        np.testing.assert_allclose(lie.so3_right_jacobian_inv(w), np.linalg.inv(Jl.T), rtol=0, atol=1e-15)
        xi = np.concatenate([w, _unit(rng.normal(size=3))])
        ad = ad_matrix(xi)
        J6 = int_exp(ad)
        np.testing.assert_allclose(lie.se3_left_jacobian(xi), J6, rtol=0, atol=2e-15)
        np.testing.assert_allclose(lie.se3_left_jacobian_inv(xi), np.linalg.inv(J6), rtol=0, atol=2e-15)
        np.testing.assert_allclose(lie.se3_exp(xi), expm(twist_matrix(xi)), rtol=0, atol=1e-15)
        np.testing.assert_allclose(lie.se3_log(expm(twist_matrix(xi))), xi, rtol=0, atol=2e-15)


def test_jacobian_at_zero_is_identity():
    np.testing.assert_array_equal(lie.se3_left_jacobian(np.zeros(6)), np.eye(6))
    np.testing.assert_array_equal(lie.se3_right_jacobian_inv(np.zeros(6)), np.eye(6))
    np.testing.assert_array_equal(lie.so3_left_jacobian_inv(np.zeros(3)), np.eye(3))


# -------------------------------------------------------------- shape errors
@pytest.mark.parametrize(
    "func, arg, shape_text",
    [
        (lie.hat, np.zeros(4), r"\(4,\)"),
        (lie.hat, np.float64(1.0), r"\(\)"),
        (lie.vee, np.zeros((3, 4)), r"\(3, 4\)"),
        (lie.vee, np.zeros(3), r"\(3,\)"),
        (lie.so3_exp, np.zeros(6), r"\(6,\)"),
        (lie.so3_exp, np.zeros((2, 4)), r"\(2, 4\)"),
        (lie.se3_exp, np.zeros(3), r"\(3,\)"),
        (lie.so3_log, np.eye(4), r"\(4, 4\)"),
        (lie.se3_log, np.eye(3), r"\(3, 3\)"),
        (lie.se3_inv, np.zeros((4, 3)), r"\(4, 3\)"),
        (lie.adjoint, np.eye(3), r"\(3, 3\)"),
        (lie.se3_left_jacobian, np.zeros(5), r"\(5,\)"),
        (lie.se3_right_jacobian_inv, np.zeros((2, 3)), r"\(2, 3\)"),
        (lie.so3_left_jacobian, np.zeros(6), r"\(6,\)"),
        (lie.so3_right_jacobian_inv, np.zeros(2), r"\(2,\)"),
    ],
)
def test_shape_errors_name_the_shape(func, arg, shape_text):
    with pytest.raises(ValueError, match=shape_text):
        func(arg)


def test_se3_from_rp_shape_errors():
    with pytest.raises(ValueError, match=r"\(4,\)"):
        lie.se3_from_rp(np.eye(3), np.zeros(4))
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        lie.se3_from_rp(np.eye(2), np.zeros(3))
