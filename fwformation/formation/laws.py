"""The paper's slot attitude (Theorem 1), control law (Theorem 3) and the input saturation, once:
scalar Numba kernels.

The only implementation of these formulas. :mod:`fwformation.formation.control` and
:func:`fwformation.formation.feasibility.feasible_attitude` are the batched numpy API over them
(their functions loop over the batch in compiled code and call these), and the compiled
controller step (:func:`fwformation.formation.kernels._step`) calls them agent by agent;
``NUMBA_DISABLE_JIT=1`` runs the same source as Python. The independent oracles (scipy's
``logm``, the rotations ``R_y``, ``R_z`` of eqs. (46)-(48), the closed-loop convergence; for
Theorem 1 Lemma 2's residual, the adjoint's virtual-leader velocity, the body x-axis along
``tau``) are in ``tests/unit/test_control.py`` and ``tests/unit/test_feasibility.py``.

Conventions of :mod:`fwformation.geometry.kernels`: vectors are 3-tuples, rotations row-major
9-tuples, twists ``(omega, v)`` in the body frame (FRD), rad/s and m/s.
"""

from __future__ import annotations

import math

from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.geometry.kernels import ad_inv, add, euler_cs, mtm, mtv, scale, se3_log, sub

__all__ = ["feasible_attitude", "standard_velocity", "omega_ad", "nonholonomic", "saturate"]


@njit(cache=True, error_model="numpy")
def feasible_attitude(tx, ty, tz, cphi, sphi, paper):
    """Theorem 1's slot attitude for the slot velocity ``tau = (tx, ty, tz)`` (m/s, parent body frame).

    ``R_bar = R_z(psi) R_y(theta) R_x(phi_bar)``, which turns the body x-axis onto ``tau`` (Lemma 2:
    ``R_bar^T tau = (|tau|, 0, 0)``), with the free roll ``phi_bar`` given by its cosine and sine.
    The corrected branch (``paper`` false): ``psi = atan2(ty, tx)``, ``theta = atan2(-tz, hypot(tx,
    ty))``, whose cosines and sines are the direction cosines of ``tau`` (no trigonometry:
    ``cos psi = tx / h``, ``sin psi = ty / h``, ``cos theta = h / |tau|``, ``sin theta = -tz / |tau|``,
    ``h = hypot(tx, ty)``; ``psi = 0`` when ``h = 0``). ``paper`` true: eqs. (27)-(28) as printed,
    ``psi = arctan(ty / tx)``, ``theta = -arctan(tz / (cos psi tx + sin psi ty))`` (pi/2 with the
    numerator's sign where a denominator vanishes), the branch that flies backwards when ``tx < 0``.
    The caller checks ``|tau| > 0`` (a slot that does not move has no feasible attitude).

    Returns
    -------
    R_bar : 9-tuple
        Row-major, slot body frame to the parent's body frame.
    (cos theta, sin theta, cos psi, sin psi) : floats
    """
    if paper:
        psi = math.atan(ty / tx) if tx != 0.0 else math.copysign(math.pi / 2, ty)
        cp, sp = math.cos(psi), math.sin(psi)
        den = cp * tx + sp * ty
        th = -math.atan(tz / den) if den != 0.0 else -math.copysign(math.pi / 2, tz)
        ct, st = math.cos(th), math.sin(th)
    else:
        h = math.sqrt(tx * tx + ty * ty)
        tn = math.sqrt(h * h + tz * tz)
        cp, sp = (tx / h, ty / h) if h > 0.0 else (1.0, 0.0)
        ct, st = h / tn, -tz / tn
    return euler_cs(cphi, sphi, ct, st, cp, sp), ct, st, cp, sp


@njit(cache=True, error_model="numpy")
def standard_velocity(RL, pL, wL, vL, Ri, pi, Rb, pb, kp, wb, vb, use_xibar):
    """The fully actuated law of eq. (43) for one follower.

    ``Xi = -k_p log(g_bar^-1 g_LF)^vee + Ad_{g_LF^-1} xi_L`` (``+ Ad_{g_CF^-1} xi_bar`` when
    ``use_xibar``: the P-RTI feed-forward), ``g_LF = g_L^-1 g_i``, ``g_CF = g_bar^-1 g_LF``.

    Parameters
    ----------
    RL, pL, wL, vL : 9-tuple, 3-tuples
        The (virtual) parent's attitude (body to NED), position (NED, m) and body twist.
    Ri, pi : 9-tuple, 3-tuple
        The follower's attitude and position.
    Rb, pb : 9-tuple, 3-tuple
        The slot ``g_bar`` in the parent's body frame (m).
    kp : float
        The logarithmic-feedback gain, 1/s.
    wb, vb : 3-tuples
        The slot's own body twist ``xi_bar`` (read only when ``use_xibar``).
    use_xibar : bool

    Returns
    -------
    Omega, Lambda : 3-tuples
        ``Xi = (Omega, Lambda)``, rad/s and m/s, the follower's body frame.
    p_CF : 3-tuple
        The position of ``g_CF`` (the slot error's translation, m).
    X_omega : 3-tuple
        The rotation part of ``log(g_CF)`` (the slot error's rotation vector, rad).
    """
    R_LF = mtm(RL, Ri)  # g_LF = g_L^-1 g_i
    p_LF = mtv(RL, sub(pi, pL))
    R_CF = mtm(Rb, R_LF)  # g_CF = g_bar^-1 g_LF
    p_CF = mtv(Rb, sub(p_LF, pb))
    Xw, Xv = se3_log(R_CF, p_CF)
    aw, av = ad_inv(R_LF, p_LF, wL, vL)
    Ow = sub(aw, scale(kp, Xw))
    Lv = sub(av, scale(kp, Xv))
    if use_xibar:
        bw, bv = ad_inv(R_CF, p_CF, wb, vb)
        Ow = add(Ow, bw)
        Lv = add(Lv, bv)
    return Ow, Lv, p_CF, Xw


@njit(cache=True, error_model="numpy")
def omega_ad(lx, ly, lz):
    """``Omega_AD = log(R_y)^vee + log(R_z)^vee`` of eq. (49) for ``Lambda = (lx, ly, lz)`` (m/s):
    ``(0, atan2(-lz, lx), atan2(ly, lx))``, rad (0 where ``n`` or ``m`` vanishes)."""
    return 0.0, math.atan2(-lz, lx), math.atan2(ly, lx)


@njit(cache=True, error_model="numpy")
def nonholonomic(Ow, Lv, ka):
    """Eqs. (44) and (50): ``omega_F = Omega + k_a Omega_AD(Lambda)``, ``v_F = (Lambda_x, 0, 0)``.

    Returns
    -------
    omega_F : 3-tuple
        rad/s (``omega_F[0] = Omega[0]``: ``Omega_AD`` has no roll part).
    v_x : float
        ``Lambda_x``, m/s.
    """
    lx, ly, lz = Lv
    _r, a1, a2 = omega_ad(lx, ly, lz)
    return (Ow[0], Ow[1] + ka * a1, Ow[2] + ka * a2), lx


@njit(cache=True, error_model="numpy")
def saturate(w0, w1, w2, vx, alpha, vmin, vmax):
    """Theorem 2's input bounds on one command: ``omega`` scaled onto ``|omega| <= alpha`` (its
    direction kept), ``v_x`` clipped to ``[vmin, vmax]``.

    Returns
    -------
    (w0, w1, w2, v, active)
        The saturated command (rad/s, m/s) and whether any bound was active.
    """
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    act = False
    s = 1.0
    if wn > alpha:
        s = alpha / wn
        act = True
    v = min(max(vx, vmin), vmax)
    if v != vx:
        act = True
    return w0 * s, w1 * s, w2 * s, v, act
