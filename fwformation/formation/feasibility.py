"""Formation feasibility: Lemma 2, Theorem 1, Corollary 1 and Theorem 2 of the paper.

All functions are pure and batched over leading dimensions. Notation: the
(virtual) parent moves with the body twist ``(omega_L, v_L)``; the follower's
slot is ``g_bar = (R_bar, p_bar)`` in the parent's body frame; and

    tau = omega_L x p_bar + v_L                         (the paper's tau_Ad)

is the velocity, in the parent's body frame, of the point the follower must
occupy. Lemma 1 / Lemma 2: the slot is nonholonomically feasible iff
``R_bar^T tau`` lies along the body x-axis, and the follower's airspeed is
then ``v_F^x = e1 . R_bar^T tau``.

Corrections to the paper (each has a test in ``tests/unit/test_feasibility.py``):

* Theorem 1, eqs. (27)-(28) use plain ``arctan``. When ``tau_x < 0`` that
  picks ``psi_bar`` off by pi and gives ``v_F^x = -|tau|``: a slot that flies
  backwards. :func:`feasible_attitude` uses ``psi = atan2(tau_y, tau_x)``,
  ``theta = atan2(-tau_z, hypot(tau_x, tau_y))`` so ``v_F^x = |tau| > 0`` always;
  ``form="paper"`` keeps the printed formulas for comparison. Both are the scalar kernel
  :func:`fwformation.formation.laws.feasible_attitude` (the one source, which the compiled
  controller calls too); :func:`feasible_attitude` is its batched wrapper.
* In the proof of Theorem 1, eq. (32) is obtained from (30) cos(phi) **minus**
  (31) sin(phi), not plus; the result (32) itself is right.
* Corollary 1 (``omega_L = 0`` or ``omega_L^x = p_bar^x = 0``) is neither necessary
  (it misses slots along the rotation axis) nor sufficient (it admits slots that hover or
  fly backwards). The exact condition for ``R_bar = I`` is ``tau_y = tau_z = 0`` with
  ``tau_x > 0``; for a nonholonomic parent ``tau_{y,z} = (omega_L x p_bar)_{y,z}``, but a
  virtual parent slips sideways and only the whole ``tau`` decides.
  :func:`identity_feasible` checks the exact one by default and the paper's with ``rule="paper"``.
* Theorem 2, part 1 (``|omega_F| = |omega_L|``) holds only for an RTI slot. For a
  P-RTI slot (time-varying parent twist) the follower also turns with
  ``R_bar^T dR_bar/dt``, so ``|omega_F|`` can exceed ``alpha_L``;
  :func:`slot_twist` returns the full required twist and the scenario check uses it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.formation import laws
from fwformation.geometry.lie import check_matrices, check_vectors

__all__ = [
    "slot_velocity",
    "required_airspeed",
    "feasible_attitude",
    "nonholonomic_residual",
    "identity_feasible",
    "max_separation",
    "slot_twist",
]

_TAU_EPS = 1e-9  # m/s: below this |tau| the slot does not move and R_bar is undefined


def slot_velocity(omega_L, v_L, p_bar) -> np.ndarray:
    """``tau = omega_L x p_bar + v_L`` (the paper's ``tau_Ad``), shape (..., 3), parent body frame, m/s."""
    omega_L = check_vectors(omega_L, 3, "omega_L")
    v_L = check_vectors(v_L, 3, "v_L")
    p_bar = check_vectors(p_bar, 3, "p_bar")
    return np.cross(omega_L, p_bar) + v_L


def required_airspeed(omega_L, v_L, p_bar) -> np.ndarray:
    """The follower's speed in a feasible slot, ``|tau|`` (m/s), shape (...)."""
    return np.linalg.norm(slot_velocity(omega_L, v_L, p_bar), axis=-1)


def feasible_attitude(omega_L, v_L, p_bar, phi_bar=0.0, form: str = "atan2"):
    """The relative attitude of Theorem 1 that makes the slot nonholonomically feasible.

    Parameters
    ----------
    omega_L, v_L : array, shape (..., 3)
        The parent's body twist (rad/s, m/s).
    p_bar : array, shape (..., 3)
        The slot position in the parent's body frame (m).
    phi_bar : float or array, shape (...)
        The free relative roll (rad).
    form : {"atan2", "paper"}
        ``"atan2"`` (default) gives the branch with positive airspeed;
        ``"paper"`` evaluates eqs. (27)-(28) as printed (plain arctan).

    Returns
    -------
    R_bar : array, shape (..., 3, 3)
    (phi, theta, psi) : tuple of arrays, shape (...)

    Raises
    ------
    ValueError
        When ``tau = omega_L x p_bar + v_L = 0`` (the slot would hover).
    """
    tau = slot_velocity(omega_L, v_L, p_bar)
    if np.any(np.linalg.norm(tau, axis=-1) < _TAU_EPS):
        raise ValueError(
            "omega_L x p_bar + v_L = 0: the slot does not move, no fixed-wing attitude is feasible"
        )
    if form not in ("atan2", "paper"):
        raise ValueError(f"form must be 'atan2' or 'paper', got {form!r}")
    shape = tau.shape[:-1]
    phi = np.broadcast_to(np.asarray(phi_bar, dtype=float), shape).copy()
    m = int(np.prod(shape, dtype=np.int64))
    R = np.empty((m, 3, 3))
    ang = np.empty((m, 2))
    # the roll's cosine and sine by numpy, as the compiled controller's tables hold them
    _attitude_all(np.ascontiguousarray(tau, dtype=np.float64).reshape(m, 3), np.cos(phi).reshape(m),
                  np.sin(phi).reshape(m), form == "paper", R, ang)
    return R.reshape(shape + (3, 3)), (phi, ang[:, 0].reshape(shape), ang[:, 1].reshape(shape))


@njit(cache=True, error_model="numpy")
def _attitude_all(tau, cphi, sphi, paper, R, ang):
    """:func:`fwformation.formation.laws.feasible_attitude` for every row; ``ang`` (m, 2) gets
    ``(theta, psi)`` from their cosines and sines."""
    for i in range(tau.shape[0]):
        Rb, ct, st, cp, sp = laws.feasible_attitude(tau[i, 0], tau[i, 1], tau[i, 2], cphi[i], sphi[i], paper)
        for a in range(3):
            for b in range(3):
                R[i, a, b] = Rb[3 * a + b]
        ang[i, 0] = math.atan2(st, ct)
        ang[i, 1] = math.atan2(sp, cp)


def nonholonomic_residual(omega_L, v_L, p_bar, R_bar) -> np.ndarray:
    """Lemma 2, eq. (26): ``[e2 e3]^T R_bar^T (omega_L x p_bar + v_L)``, shape (..., 2), m/s."""
    R_bar = check_matrices(R_bar, 3, "R_bar")
    tau = slot_velocity(omega_L, v_L, p_bar)
    return np.einsum("...ji,...j->...i", R_bar, tau)[..., 1:]


def identity_feasible(omega_L, p_bar, v_L=None, rule: str = "exact", tol: float = 1e-9):
    """Whether ``R_bar = I`` is feasible for the slot (Corollary 1).

    ``R_bar = I`` is feasible iff the slot's velocity ``tau = omega_L x p_bar + v_L`` (Lemma 2) has no
    component along the parent's y and z axes, and points forward. For a nonholonomic parent
    (``v_L = (v, 0, 0)``) that is ``(omega_L x p_bar)_{y,z} = 0``; a virtual parent of several
    (Definition 2) also slips sideways (its exact twist, :func:`fwformation.formation.topology`'s, has
    ``v_L^{y,z} != 0``), and then only the whole ``tau`` decides.

    Parameters
    ----------
    omega_L, p_bar : array, shape (..., 3)
    v_L : array, shape (..., 3), optional
        The parent's linear velocity (m/s, its body frame). With it, the exact rule tests
        ``tau_{y,z} = 0`` and forward flight ``tau_x > 0``; without it the parent is taken as
        nonholonomic and only ``(omega_L x p_bar)_{y,z} = 0`` is tested.
    rule : {"exact", "paper"}
        ``"exact"``: the rule above (necessary and sufficient); ``"paper"``: Corollary 1 as printed,
        ``omega_L = 0`` or ``omega_L^x = p_bar^x = 0``, which is neither necessary (a slot on the turn's
        axis is feasible) nor sufficient (it admits slots whose ``tau_x <= 0``: hovering or backwards).
    tol : float
        Absolute tolerance in m/s (exact) or rad/s and m (paper).

    Returns
    -------
    bool array, shape (...)
    """
    omega_L = check_vectors(omega_L, 3, "omega_L")
    p_bar = check_vectors(p_bar, 3, "p_bar")
    if rule == "paper":
        still = np.all(np.abs(omega_L) <= tol, axis=-1)
        planar = (np.abs(omega_L[..., 0]) <= tol) & (np.abs(p_bar[..., 0]) <= tol)
        return still | planar
    if rule != "exact":
        raise ValueError(f"rule must be 'exact' or 'paper', got {rule!r}")
    if v_L is None:
        w = np.cross(omega_L, p_bar)
        return np.all(np.abs(w[..., 1:]) <= tol, axis=-1)
    tau = slot_velocity(omega_L, v_L, p_bar)
    return np.all(np.abs(tau[..., 1:]) <= tol, axis=-1) & (tau[..., 0] > tol)


def max_separation(alpha_L, beta_L, beta_F) -> float:
    """Theorem 2: the largest slot distance ``c2`` (m) that keeps the follower's speed in range.

    Parameters
    ----------
    alpha_L : float
        The parent's angular-speed bound ``|omega_L| <= alpha_L`` (rad/s).
    beta_L, beta_F : (float, float)
        ``(lo, hi)`` airspeed bounds of the parent and the follower (m/s).

    Returns
    -------
    float
        ``min((beta_F_hi - beta_L_hi), (beta_L_lo - beta_F_lo)) / alpha_L``, or
        ``inf`` when ``alpha_L = 0`` (a straight line: any distance, the c1 case).

    Raises
    ------
    ValueError
        Unless ``0 < beta_F_lo < beta_L_lo < beta_L_hi < beta_F_hi`` and ``alpha_L >= 0``.
    """
    lo_l, hi_l = (float(x) for x in beta_L)
    lo_f, hi_f = (float(x) for x in beta_F)
    if not (0.0 < lo_f < lo_l < hi_l < hi_f):
        raise ValueError(
            "Theorem 2 needs 0 < beta_F_lo < beta_L_lo < beta_L_hi < beta_F_hi, got "
            f"beta_L=({lo_l:g}, {hi_l:g}), beta_F=({lo_f:g}, {hi_f:g})"
        )
    if alpha_L < 0:
        raise ValueError(f"alpha_L must be >= 0, got {alpha_L:g}")
    if alpha_L == 0:
        return float("inf")
    return min(hi_f - hi_l, lo_l - lo_f) / float(alpha_L)


def slot_twist(omega_L, v_L, R_bar, p_bar, xi_bar=None) -> np.ndarray:
    """The twist a follower needs to hold the slot exactly (Lemma 1 plus the P-RTI term).

    ``xi_F = Ad_{g_bar^-1} xi_L + xi_bar`` with ``Ad_{g_bar^-1} xi_L =
    (R_bar^T omega_L, R_bar^T tau)`` (the virtual leader's velocity in the paper) and ``xi_bar =
    (g_bar^-1 d g_bar / dt)^vee``, which is zero for an RTI slot and is the
    term the paper leaves out for a P-RTI one.

    Returns
    -------
    array, shape (..., 6)
    """
    R_bar = check_matrices(R_bar, 3, "R_bar")
    tau = slot_velocity(omega_L, v_L, p_bar)
    omega = np.einsum("...ji,...j->...i", R_bar, check_vectors(omega_L, 3, "omega_L"))
    v = np.einsum("...ji,...j->...i", R_bar, tau)
    xi = np.concatenate([omega, v], axis=-1)
    if xi_bar is not None:
        xi = xi + check_vectors(xi_bar, 6, "xi_bar")
    return xi
