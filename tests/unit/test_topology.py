"""Tests for fwformation.formation.topology: the DAG, the geometric convex combination and its twist.

The virtual parent's twist is checked against central differences of
``g_G(t) = convex_combination(g_k(t))`` with parents moving along
``g_k(t) = g_k0 exp(t xi_k)`` (scipy's expm), and against closed forms
for a rigid two-parent formation.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from fwformation.formation import feasibility as fz
from fwformation.geometry import lie
from fwformation.formation import topology as tp
from helpers import twist_matrix  # noqa: E402  (built by hand, independent of fwformation.geometry.lie)

FAST = settings(max_examples=60, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rand_pose(rng, max_angle=1.2, scale=40.0):
    w = rng.normal(size=3)
    w *= rng.uniform(0, max_angle) / np.linalg.norm(w)
    return lie.se3_from_rp(expm(twist_matrix(np.r_[w, 0, 0, 0]))[:3, :3], rng.normal(size=3) * scale)


def assert_in_se3(g, atol=1e-12):
    R = g[..., :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)
    np.testing.assert_array_equal(g[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], g[..., 3, :].shape))


# ----------------------------------------------------------------- the DAG
def wedge():
    # listed out of order on purpose: children before parents
    ids = ["D", "C", "L", "A", "B"]
    parents = [["C", "L"], ["A", "B"], [], ["L"], ["L"]]
    return ids, parents


def test_build_dag_wedge_levels_and_order():
    ids, parents = wedge()
    dag = tp.build_dag(ids, parents)
    assert dag.n == 5
    assert dag.ids == tuple(ids)
    assert dag.root == ids.index("L")
    # levels by longest path: L 0; A, B 1; C 2 (two parents); D 3 (parents C and L)
    expected = {"L": 0, "A": 1, "B": 1, "C": 2, "D": 3}
    assert {a: int(dag.level[dag.index(a)]) for a in ids} == expected
    assert [sorted(ids[i] for i in lv) for lv in dag.levels] == [["L"], ["A", "B"], ["C"], ["D"]]
    # parents in the listed order (the order of Definition 2)
    assert dag.parents[dag.index("C")] == (dag.index("A"), dag.index("B"))
    assert dag.parents[dag.index("D")] == (dag.index("C"), dag.index("L"))
    # a topological order: root first, every agent after all of its parents, all agents once
    order = list(dag.order)
    assert order[0] == dag.root
    assert sorted(order) == list(range(5))
    pos = {k: i for i, k in enumerate(order)}
    for k, plist in enumerate(dag.parents):
        for j in plist:
            assert pos[j] < pos[k]


def test_build_dag_chain_and_star():
    dag = tp.build_dag(["a", "b", "c"], [[], ["a"], ["b"]])
    assert list(dag.level) == [0, 1, 2] and dag.order == (0, 1, 2)
    dag = tp.build_dag(["hub", "x", "y", "z"], [[], ["hub"], ["hub"], ["hub"]])
    assert list(dag.level) == [0, 1, 1, 1]
    assert len(dag.levels) == 2


@pytest.mark.parametrize(
    "ids, parents, path, text",
    [
        (["L", "A", "B"], [[], ["B"], ["A"]], "agents[1].parents", "A -> B -> A"),
        (["L", "A", "B", "C"], [[], ["L", "C"], ["A"], ["B"]], "agents[1].parents", "A -> B -> C -> A"),
        (["L", "A"], [[], ["X"]], "agents[1].parents[0]", "unknown parent 'X'"),
        (["L", "M", "A"], [[], [], ["L"]], "agents", "several roots"),
        (["L", "A", "A"], [[], ["L"], ["L"]], "agents[2].id", "duplicate agent id 'A'"),
        (["L", "A", "B"], [[], ["L"], ["B"]], "agents[2].parents[0]", "itself"),
        (["L", "A", "B"], [[], ["L"], ["L", "A", "L"]], "agents[2].parents[2]", "listed twice"),
    ],
)
def test_build_dag_errors(ids, parents, path, text):
    with pytest.raises(tp.TopologyError) as info:
        tp.build_dag(ids, parents)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.path == path
    assert text in str(err)
    assert str(err).startswith(path + ":")


def test_build_dag_cycle_without_any_root():
    with pytest.raises(tp.TopologyError, match="A -> B -> A"):
        tp.build_dag(["A", "B"], [["B"], ["A"]])


def test_build_dag_error_path_prefix():
    with pytest.raises(tp.TopologyError) as info:
        tp.build_dag(["L", "A"], [[], ["nope"]], path="scenario.agents")
    assert info.value.path == "scenario.agents[1].parents[0]"


@pytest.mark.parametrize("parents", [[[]], [[], ["L"], ["A"]]])
def test_build_dag_length_mismatch_is_a_topology_error(parents):
    # was an IndexError (longer list) or a misleading "not reachable" (shorter) before 17fa244
    with pytest.raises(tp.TopologyError) as info:
        tp.build_dag(["L", "A"], parents)
    assert info.value.path == "agents"


# ------------------------------------------------------- convex combination
@FAST
@given(seeds)
def test_convex_combination_endpoints(seed):
    rng = np.random.default_rng(seed)
    g1, g2, g3 = rand_pose(rng), rand_pose(rng), rand_pose(rng)
    gs = np.stack([g1, g2])
    np.testing.assert_allclose(tp.convex_combination(gs, [0.0]), g1, atol=1e-12)
    np.testing.assert_allclose(tp.convex_combination(gs, [1.0]), g2, atol=1e-10)
    gs3 = np.stack([g1, g2, g3])
    np.testing.assert_allclose(tp.convex_combination(gs3, [0.0, 0.0]), g1, atol=1e-12)
    np.testing.assert_allclose(tp.convex_combination(gs3, [1.0, 0.0]), g2, atol=1e-10)
    np.testing.assert_allclose(tp.convex_combination(gs3, [0.3, 1.0]), g3, atol=1e-10)
    # one parent: itself
    np.testing.assert_allclose(tp.convex_combination(g1[None], []), g1, atol=0)


def test_convex_combination_midpoint_of_translation():
    R = Rz(0.7)
    g1 = lie.se3_from_rp(R, [10.0, -4.0, 2.0])
    g2 = lie.se3_from_rp(R, [30.0, 8.0, -6.0])
    g = tp.convex_combination(np.stack([g1, g2]), [0.5])
    np.testing.assert_allclose(g[:3, :3], R, atol=1e-14)
    np.testing.assert_allclose(g[:3, 3], [20.0, 2.0, -2.0], atol=1e-12)
    g = tp.convex_combination(np.stack([g1, g2]), [0.25])
    np.testing.assert_allclose(g[:3, 3], [15.0, -1.0, 0.0], atol=1e-12)


def test_convex_combination_common_axis_rotation_interpolates_angle():
    p = np.array([1.0, 2.0, 3.0])
    g1, g2 = lie.se3_from_rp(Rz(-0.4), p), lie.se3_from_rp(Rz(1.6), p)
    for lam in [0.0, 0.1, 0.5, 0.9, 1.0]:
        g = tp.convex_combination(np.stack([g1, g2]), [lam])
        np.testing.assert_allclose(g[:3, :3], Rz(-0.4 + lam * 2.0), atol=1e-13)
        np.testing.assert_allclose(g[:3, 3], p, atol=1e-12)


@FAST
@given(seeds, st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_convex_combination_in_se3_and_left_invariant(seed, l1, l2):
    rng = np.random.default_rng(seed)
    gs = np.stack([rand_pose(rng) for _ in range(3)])
    h = rand_pose(rng, max_angle=3.0, scale=500.0)
    g = tp.convex_combination(gs, [l1, l2])
    assert_in_se3(g)
    np.testing.assert_allclose(tp.convex_combination(h @ gs, [l1, l2]), h @ g, atol=1e-9)


@FAST
@given(seeds, st.floats(0.0, 1.0))
def test_convex_combination_two_parents_is_symmetric(seed, lam):
    rng = np.random.default_rng(seed)
    g1, g2 = rand_pose(rng), rand_pose(rng)
    a = tp.convex_combination(np.stack([g1, g2]), [lam])
    b = tp.convex_combination(np.stack([g2, g1]), [1.0 - lam])
    np.testing.assert_allclose(a, b, atol=1e-10)


def test_convex_combination_of_three_depends_on_the_parents_order():
    """Definition 2 is iterated pairwise, so with three parents their order matters (docs/paper.md, item 7): with
    weights 1/2 then 1/3 (each parent a third) pure translations give the centroid in either order (closed form),
    rotated parents do not; either order is left- and right-invariant."""
    rng = np.random.default_rng(3)
    ps = rng.normal(size=(3, 3)) * 30.0
    moved = np.stack([lie.se3_from_rp(np.eye(3), p) for p in ps])
    for order in ([0, 1, 2], [2, 1, 0]):
        np.testing.assert_allclose(tp.convex_combination(moved[order], [0.5, 1 / 3])[:3, 3], ps.mean(axis=0), atol=1e-9)
    gs = np.stack([rand_pose(rng) for _ in range(3)])
    a = tp.convex_combination(gs, [0.5, 1 / 3])
    b = tp.convex_combination(gs[::-1], [0.5, 1 / 3])
    assert np.linalg.norm(a[:3, 3] - b[:3, 3]) > 1e-2
    h = rand_pose(rng, max_angle=3.0, scale=300.0)
    for g, order in ((a, gs), (b, gs[::-1])):
        np.testing.assert_allclose(tp.convex_combination(h @ order, [0.5, 1 / 3]), h @ g, atol=1e-9)
        np.testing.assert_allclose(tp.convex_combination(order @ h, [0.5, 1 / 3]), g @ h, atol=1e-9)


def test_convex_combination_batched_and_errors():
    rng = np.random.default_rng(9)
    gs = np.stack([np.stack([rand_pose(rng) for _ in range(3)]) for _ in range(4)])  # (4, 3, 4, 4)
    lam = rng.uniform(size=(4, 2))
    out = tp.convex_combination(gs, lam)
    assert out.shape == (4, 4, 4)
    for i in range(4):
        np.testing.assert_allclose(out[i], tp.convex_combination(gs[i], lam[i]), atol=1e-14)
    xis = rng.normal(size=(4, 3, 6))
    gG, xiG = tp.convex_combination_twist(gs, xis, lam)
    assert gG.shape == (4, 4, 4) and xiG.shape == (4, 6)
    for i in range(4):
        g_i, x_i = tp.convex_combination_twist(gs[i], xis[i], lam[i])
        np.testing.assert_allclose(gG[i], g_i, atol=1e-14)
        np.testing.assert_allclose(xiG[i], x_i, atol=1e-12)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        tp.convex_combination(gs[0], [0.5])  # 3 parents need 2 coefficients
    with pytest.raises(ValueError):
        tp.convex_combination(np.eye(4), [])
    with pytest.raises(ValueError, match="method"):
        tp.convex_combination_twist(gs[0], xis[0], lam[0], method="paper")


# ---------------------------------------------------- the virtual parent's twist
def numeric_twist(g0s, xis, lams, h=1e-5):
    """vee(g_G^-1 dg_G/dt) at t = 0 for parents g_k(t) = g_k0 exp(t xi_k)."""
    def gG(t):
        gs = np.stack([g @ expm(t * twist_matrix(x)) for g, x in zip(g0s, xis)])
        return tp.convex_combination(gs, lams)

    dg = (gG(h) - gG(-h)) / (2 * h)
    return lie.vee(np.linalg.inv(gG(0.0)) @ dg)


def rand_twists(rng, m):
    xis = rng.normal(size=(m, 6))
    xis[:, :3] *= 0.3
    xis[:, 3:] *= 10.0
    return xis


@pytest.mark.parametrize("m", [2, 3])
@settings(max_examples=25, deadline=None)
@given(seed=seeds)
def test_exact_twist_matches_numerical_derivative(m, seed):
    rng = np.random.default_rng(seed)
    g0s = np.stack([rand_pose(rng) for _ in range(m)])
    xis = rand_twists(rng, m)
    lams = rng.uniform(0.15, 0.85, size=m - 1)
    num = numeric_twist(g0s, xis, lams)
    gG, exact = tp.convex_combination_twist(g0s, xis, lams)
    np.testing.assert_allclose(gG, tp.convex_combination(g0s, lams), atol=1e-12)
    np.testing.assert_allclose(exact, num, rtol=0, atol=1e-6 * (1 + np.abs(num).max()))


@pytest.mark.parametrize("m", [2, 3])
def test_linear_twist_of_lemma1_is_wrong_in_general(m):
    rng = np.random.default_rng(100 + m)
    g0s = np.stack([rand_pose(rng) for _ in range(m)])
    xis = rand_twists(rng, m)
    lams = np.full(m - 1, 0.5)
    num = numeric_twist(g0s, xis, lams)
    _, exact = tp.convex_combination_twist(g0s, xis, lams, method="exact")
    _, linear = tp.convex_combination_twist(g0s, xis, lams, method="linear")
    np.testing.assert_allclose(exact, num, atol=1e-6 * (1 + np.abs(num).max()))
    assert np.abs(linear - num).max() > 1e-3
    # the linear form is the paper's Lemma 1, iterated
    expected = xis[0]
    for k in range(1, m):
        expected = (1 - lams[k - 1]) * expected + lams[k - 1] * xis[k]
    np.testing.assert_allclose(linear, expected, atol=1e-15)


@pytest.mark.parametrize(
    "m, lams",
    [(2, [0.0]), (2, [1.0]), (3, [0.0, 0.0]), (3, [1.0, 0.0]), (3, [0.0, 1.0]), (3, [1.0, 1.0])],
)
def test_linear_twist_exact_at_endpoint_coefficients(m, lams):
    rng = np.random.default_rng(7)
    g0s = np.stack([rand_pose(rng) for _ in range(m)])
    xis = rand_twists(rng, m)
    num = numeric_twist(g0s, xis, lams)
    _, exact = tp.convex_combination_twist(g0s, xis, lams)
    _, linear = tp.convex_combination_twist(g0s, xis, lams, method="linear")
    tol = 1e-6 * (1 + np.abs(num).max())
    np.testing.assert_allclose(exact, num, atol=tol)
    np.testing.assert_allclose(linear, num, atol=tol)
    # and g_G is then the parent the coefficients select, with its own twist
    k = 0
    for j, lam in enumerate(lams):
        if lam == 1.0:
            k = j + 1
    np.testing.assert_allclose(linear, xis[k], atol=1e-14)


@settings(max_examples=25, deadline=None)
@given(seeds, st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_linear_twist_exact_for_coincident_parents(seed, l1, l2):
    # all parents at the same pose, different twists: g_G moves with the convex combination
    rng = np.random.default_rng(seed)
    g = rand_pose(rng)
    g0s = np.stack([g, g, g])
    xis = rand_twists(rng, 3)
    num = numeric_twist(g0s, xis, [l1, l2])
    _, exact = tp.convex_combination_twist(g0s, xis, [l1, l2])
    _, linear = tp.convex_combination_twist(g0s, xis, [l1, l2], method="linear")
    tol = 1e-6 * (1 + np.abs(num).max())
    np.testing.assert_allclose(linear, num, atol=tol)
    np.testing.assert_allclose(exact, linear, atol=1e-12)


def rigid_two_parent_turn():
    """Parent 1 turns and climbs; parent 2 holds a feasible RTI slot of parent 1."""
    omega1, v1 = np.array([0.02, -0.03, 0.12]), np.array([20.0, 0.0, 0.0])
    p_bar = np.array([-15.0, 40.0, -10.0])
    R_bar, _ = fz.feasible_attitude(omega1, v1, p_bar, 0.2)
    g_bar = lie.se3_from_rp(R_bar, p_bar)
    xi1 = np.r_[omega1, v1]
    xi2 = lie.adjoint(lie.se3_inv(g_bar)) @ xi1  # Lemma 2: nonholonomic
    g1 = lie.se3_from_rp(Rz(0.4), [100.0, -20.0, -300.0])
    return g1, g1 @ g_bar, g_bar, xi1, xi2


def test_virtual_parent_of_nonholonomic_parents_slips_sideways():
    """Lemma 1's second claim holds only for the linear form."""
    g1, g2, g_bar, xi1, xi2 = rigid_two_parent_turn()
    np.testing.assert_allclose(xi2[4:], 0.0, atol=1e-12)  # both parents are nonholonomic
    gs, xis = np.stack([g1, g2]), np.stack([xi1, xi2])
    # parent 2 really stays in its slot: g1(t)^-1 g2(t) = g_bar
    for t in (0.5, 2.0):
        g1t = g1 @ expm(t * twist_matrix(xi1))
        g2t = g2 @ expm(t * twist_matrix(xi2))
        np.testing.assert_allclose(np.linalg.inv(g1t) @ g2t, g_bar, atol=1e-9)
    num = numeric_twist(gs, xis, [0.5])
    _, exact = tp.convex_combination_twist(gs, xis, [0.5])
    _, linear = tp.convex_combination_twist(gs, xis, [0.5], method="linear")
    np.testing.assert_allclose(exact, num, atol=1e-6 * (1 + np.abs(num).max()))
    # closed form: g_G = g1 e with e = exp(0.5 log g_bar) constant, so xi_G = Ad_{e^-1} xi1
    e = expm(0.5 * twist_matrix(lie.se3_log(g_bar)))
    np.testing.assert_allclose(exact, lie.adjoint(np.linalg.inv(e)) @ xi1, atol=1e-10)
    assert np.abs(exact[4:]).max() > 1e-3  # the virtual parent is not nonholonomic
    np.testing.assert_allclose(linear[4:], 0.0, atol=1e-12)  # the paper's form says it is
    assert np.abs(linear - exact).max() > 1e-3
